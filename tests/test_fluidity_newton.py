"""The monolithic Newton of the nonlocal fluidity (hopperfem.fluidity_newton): the pointwise
derivatives it adds against differences, its Jacobian against finite differences of its residual
(plane and axisymmetric, local and dilatant law), the same solution as the staggered scheme on the
reduced standard wedge, and a named failure with its history."""

import numpy as np
import pytest

from hopperfem.boundaries import OUTLET, TOP, WALL
from hopperfem.flow import CoulombFriction, FlowProblem, SolverOptions, Surcharge, TractionFree
from hopperfem.fluidity import (FluidityOptions, FluidityProblem, Nonlocal, NonlocalMuI, NonlocalMuPhiI,
                                cooperativity_length, friction_of_rate, inertial_number_of_mu,
                                inverse_xi_squared, local_fluidity, local_fluidity_with_derivatives,
                                nonlocal_from_dict, solve_nonlocal)
from hopperfem.fluidity_newton import CoupledFluidity
from hopperfem.linalg import superlu_solver
from hopperfem.material import Regularization
from hopperfem.nonlinear import ContinuationDriver, SolveDivergedError

from test_fluidity import DILATANT, LAW, wedge_discharges
from test_flow_newton import box


def test_pointwise_derivatives_of_the_fluidity_coefficients_match_differences():
    rng = np.random.default_rng(3)
    mu = np.concatenate([rng.uniform(0.2, 0.7, 400), [LAW.mu_s, LAW.mu_2, np.inf, np.nan]])
    pressure = np.concatenate([rng.uniform(1.0, 3000.0, 400), [100.0, 100.0, 0.0, -5.0]])
    g_loc, d_mu, d_p = local_fluidity_with_derivatives(mu, pressure, LAW)
    assert np.array_equal(g_loc, local_fluidity(mu, pressure, LAW), equal_nan=True)
    c, c_mu = inverse_xi_squared(mu, LAW, 0.5, 0.01)
    assert np.allclose(c, 1.0 / cooperativity_length(np.where(np.isfinite(mu), np.minimum(mu, LAW.mu_2), LAW.mu_2),
                                                     LAW.mu_s, LAW.grain_diameter, 0.5, 0.01) ** 2, rtol=1e-14)
    h = 1e-7
    # away from the kinks (mu_s, mu_2, the cap |mu - mu_s| = (A d / xi_max)^2)
    smooth = (np.abs(mu - LAW.mu_s) > 1e-3) & (np.abs(mu - LAW.mu_2) > 1e-3) \
        & (np.abs(np.abs(mu - LAW.mu_s) - (0.5e-3 / 0.01) ** 2) > 1e-3)
    smooth &= np.isfinite(mu)
    m, p = mu[smooth], pressure[smooth]
    fd_mu = (local_fluidity(m + h, p, LAW) - local_fluidity(m - h, p, LAW)) / (2 * h)
    fd_p = (local_fluidity(m, p * (1 + h), LAW) - local_fluidity(m, p * (1 - h), LAW)) / (2 * h * p)
    fd_c = (inverse_xi_squared(m + h, LAW, 0.5, 0.01)[0] - inverse_xi_squared(m - h, LAW, 0.5, 0.01)[0]) / (2 * h)
    assert np.allclose(d_mu[smooth], fd_mu, rtol=1e-6, atol=1e-6 * np.abs(fd_mu).max())
    assert np.allclose(d_p[smooth], fd_p, rtol=1e-6, atol=1e-9 * np.abs(fd_p).max())
    assert np.allclose(c_mu[smooth], fd_c, rtol=1e-6, atol=1e-6 * np.abs(fd_c).max())
    assert np.all(d_mu[mu <= LAW.mu_s] == 0) and np.all(c_mu[~np.isfinite(mu)] == 0)


@pytest.mark.parametrize("law", [LAW, DILATANT], ids=["local", "dilatant"])
def test_the_correction_derivative_of_the_viscosity_matches_differences(law):
    rng = np.random.default_rng(4)
    gamma_sq = rng.uniform(0, 50, (30, 6)) ** 2
    pressure = rng.uniform(-20, 2000, (30, 6))
    reg = Regularization(0.3, 1e-3, 1e3)
    correction = rng.uniform(-20, 50, (30, 6))  # both branches: creep (delta mu_s >= rate) and flow
    kind = NonlocalMuPhiI if law is DILATANT else NonlocalMuI
    exact = kind(law, correction).correction_derivative(gamma_sq, pressure, reg)
    h = 1e-6
    fd = (kind(law, correction + h).viscosity(gamma_sq, pressure, reg).eta
          - kind(law, correction - h).viscosity(gamma_sq, pressure, reg).eta) / (2 * h)
    assert np.max(np.abs(fd - exact)) < 1e-5 * np.max(np.abs(exact))


@pytest.mark.parametrize("kink_width", [0.0, 0.01], ids=["exact_kink", "smoothed_kink"])
@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
@pytest.mark.parametrize("law", [LAW, DILATANT], ids=["local", "dilatant"])
def test_the_coupled_jacobian_matches_finite_differences_of_the_coupled_residual(law, axisymmetric, kink_width):
    """Every block (flow, fluidity g, correction h) in every direction, on a state with flowing,
    creeping (mu < mu_s) and negative-correction points, coupling 0.7; with the exact and the
    smoothed yield kink."""
    mesh = box(3)
    bcs = {WALL: CoulombFriction(0.3, slip_velocity=0.01), OUTLET: TractionFree(), TOP: Surcharge(50.0)}
    options = SolverOptions(axisymmetric=axisymmetric)
    problem = FlowProblem(mesh, law, bcs, options)
    driver = ContinuationDriver(problem, superlu_solver, options)
    fluid = FluidityProblem(mesh, axisymmetric, options.intorder, 2)
    coupled = CoupledFluidity(driver, fluid, law, 0.5, 0.01, Regularization(0.5, 0.1, 1e3), 1.0, kink_width)
    coupled.coupling = 0.7
    rng = np.random.default_rng(1)
    flow_state = np.concatenate([rng.normal(scale=0.02, size=problem.n_u), 100 + rng.normal(scale=30, size=problem.n_p)])
    z = np.concatenate([driver.TT @ (flow_state - driver.lift), rng.uniform(1, 20, coupled.n_g),
                        rng.uniform(-5, 5, coupled.n_g)])
    r_m, r_g, r_h, jac, local = coupled.linearize(z)
    mu = local["mu"]
    assert np.any(mu < law.mu_s) and np.any(mu > law.mu_s)
    n_y, n_g = coupled.n_y, coupled.n_g
    parts = (slice(0, n_y), slice(n_y, n_y + n_g), slice(n_y + n_g, None))

    def residual(state):
        return np.concatenate(coupled.residual(state)[:3])

    assert np.allclose(residual(z), np.concatenate([r_m, r_g, r_h]), rtol=0, atol=1e-14 * np.abs(residual(z)).max())
    scales = (np.concatenate([np.full(problem.n_u, 0.02), np.full(problem.n_p, 30.0)]), 5.0, 2.0)
    h = 1e-6
    for k, part in enumerate(parts):
        direction = np.zeros_like(z)
        size = part.indices(z.size)[1] - part.indices(z.size)[0]
        step = driver.TT @ (scales[0] * rng.normal(size=problem.n_u + problem.n_p)) if k == 0 else \
            scales[k] * rng.normal(size=size)
        direction[part] = step
        fd = (residual(z + h * direction) - residual(z - h * direction)) / (2 * h)
        exact = jac @ direction
        for rows in parts:
            scale = max(np.linalg.norm(exact[rows]), 1e-300)
            assert np.linalg.norm(fd[rows] - exact[rows]) < 1e-6 * scale, (k, rows)


def test_monolithic_newton_gives_the_staggered_solution_on_the_reduced_standard_wedge():
    """The reduced standard wedge of test_fluidity (glass beads, A = 0.2): both schemes solve the
    same discrete equations, so their discharges agree within the staggered scheme's tolerance, and
    Newton's last two steps each cut the momentum residual more than a hundredfold (measured: 3.9e-4,
    2.1e-6, 7.5e-9)."""
    w_local, staggered = wedge_discharges(0.2, element_size=0.016, outlet_element_size=0.004)
    _, newton = wedge_discharges(0.2, FluidityOptions(scheme="newton"), element_size=0.016,
                                 outlet_element_size=0.004)
    assert newton.converged and [r.stage for r in newton.history] == ["fluidity-newton"] * len(newton.history)
    assert newton.discharge_rate == pytest.approx(staggered.discharge_rate, rel=1e-4)
    assert abs(newton.discharge_rate / w_local - 1) > 1e-3  # the nonlocal model changed the discharge
    g_s, g_n = staggered.fluidity, newton.fluidity
    assert np.linalg.norm(g_n - g_s) < 1e-3 * np.linalg.norm(g_s)
    last = [r.relative_residual for r in newton.history[-3:]]
    assert last[1] < 1e-2 * last[0] and last[2] < 1e-2 * last[1] and last[2] <= 1e-8
    # the final momentum solve at the converged correction needs no further iteration
    assert newton.flow_iterations[-1] <= 1


def test_a_monolithic_newton_that_runs_out_of_iterations_says_where_with_its_history():
    with pytest.raises(SolveDivergedError, match=r"continuation in the coupling stopped at .*what to try") as err:
        wedge_discharges(0.2, FluidityOptions(scheme="newton", max_iterations=3), element_size=0.016,
                         outlet_element_size=0.004)
    assert 0 < len(err.value.history) <= 3
    assert {r.stage for r in err.value.history} == {"fluidity-newton"}
    with pytest.raises(ValueError, match="scheme = 'monolithic'"):
        FluidityOptions(scheme="monolithic")


# ------------------------------------------------------------------ the smoothed yield kink

CALIBRATED = dict(mu_s=0.398, mu_2=2.778, I_0=6.153, grain_diameter=3e-3, particle_density=2500.0)
"""The DEM calibration of benchmarks/law_cost.py (its module docstring)."""


def test_the_smoothed_friction_solves_its_equation_tends_to_the_exact_kink_and_has_its_derivatives():
    rng = np.random.default_rng(5)
    rate = rng.uniform(0.05, 50.0, 3000)
    scale = np.where(rng.random(3000) < 0.05, 0.0, rng.uniform(1.0, 300.0, 3000))
    delta = rng.uniform(-20.0, 40.0, 3000)
    args = (LAW.mu_s, LAW.mu_2, LAW.I_0)
    k = 0.01
    mu, d_rate, d_scale = friction_of_rate(rate, scale, delta, *args, k)
    inside = mu < LAW.mu_2 - 1e-9
    inertial = inertial_number_of_mu(np.where(inside, mu, 0.0), *args, k)
    residual = scale * inertial + delta * mu - rate
    assert np.all(np.abs(residual[inside]) <= 1e-9 * rate[inside])
    h = 1e-6
    for arg, exact in ((0, d_rate), (1, d_scale)):
        up, down = [rate, scale, delta], [rate, scale, delta]
        step = h * np.maximum(np.abs([rate, scale, delta][arg]), 1.0)
        up = [a + step if j == arg else a for j, a in enumerate(up)]
        down = [a - step if j == arg else a for j, a in enumerate(down)]
        fd = (friction_of_rate(*up, *args, k)[0] - friction_of_rate(*down, *args, k)[0]) / (2 * step)
        smooth = inside & (mu > 1e-3) & (scale > 0)  # the rate scale sqrt(p+ / rho_s) / d is >= 0
        assert np.allclose(exact[smooth], fd[smooth], rtol=1e-5, atol=1e-7 * np.abs(fd[smooth]).max())
    # a vanishing width gives the closed form of the exact kink (away from the kink itself)
    exact_mu = friction_of_rate(rate, scale, delta, *args)[0]
    tiny = friction_of_rate(rate, scale, delta, *args, 1e-7)[0]
    assert np.max(np.abs(tiny - exact_mu)) < 1e-5
    # below mu_s the smoothed law flows a little: I_loc > 0 there, the exact one 0
    assert inertial_number_of_mu(np.array([LAW.mu_s - 0.05]), *args, k)[0] > 0
    assert inertial_number_of_mu(np.array([LAW.mu_s - 0.05]), *args)[0] == 0


def test_smoothed_fluidity_coefficients_and_viscosity_have_their_derivatives():
    rng = np.random.default_rng(6)
    mu = rng.uniform(0.2, 0.7, 500)
    pressure = rng.uniform(1.0, 3000.0, 500)
    k, h = 0.01, 1e-7
    g, d_mu, d_p = local_fluidity_with_derivatives(mu, pressure, LAW, k)
    fd_mu = (local_fluidity(mu + h, pressure, LAW, k) - local_fluidity(mu - h, pressure, LAW, k)) / (2 * h)
    fd_p = (local_fluidity(mu, pressure * (1 + h), LAW, k) - local_fluidity(mu, pressure * (1 - h), LAW, k)) \
        / (2 * h * pressure)
    away = np.abs(mu - LAW.mu_2) > 1e-3
    assert np.all(g[mu < LAW.mu_s] > 0)  # the smoothed law's creep below mu_s
    assert np.allclose(d_mu[away], fd_mu[away], rtol=1e-6, atol=1e-6 * np.abs(fd_mu).max())
    assert np.allclose(d_p, fd_p, rtol=1e-6, atol=1e-9 * np.abs(fd_p).max())
    gamma_sq = rng.uniform(0, 50, (30, 6)) ** 2
    p = rng.uniform(-20, 2000, (30, 6))
    reg = Regularization(0.3, 1e-3, 1e3)
    correction = rng.uniform(-20, 50, (30, 6))
    law = NonlocalMuI(LAW, correction, kink_width=k)
    exact = law.correction_derivative(gamma_sq, p, reg)
    fd = (NonlocalMuI(LAW, correction + 1e-6, kink_width=k).viscosity(gamma_sq, p, reg).eta
          - NonlocalMuI(LAW, correction - 1e-6, kink_width=k).viscosity(gamma_sq, p, reg).eta) / 2e-6
    assert np.max(np.abs(fd - exact)) < 1e-5 * np.max(np.abs(exact))
    v = law.viscosity(gamma_sq, p, reg)
    fd_g = (law.viscosity(gamma_sq * (1 + h), p, reg).eta - law.viscosity(gamma_sq * (1 - h), p, reg).eta) \
        / (2 * h * gamma_sq)
    assert np.max(np.abs(fd_g - v.d_gamma_sq)) < 1e-5 * np.max(np.abs(v.d_gamma_sq))
    with pytest.raises(ValueError, match="kink_width = -0.1"):
        Nonlocal(A=0.5, kink_width=-0.1)
    assert nonlocal_from_dict({"A": 0.5, "kink_width": 0.01})[0].kink_width == 0.01


def calibrated_wedge(kink_width, scheme, size):
    """The law_cost benchmark's wedge30 (calibrated local law, Coulomb wall 0.288), A = 0.5."""
    from hopperfem.cases import load_case
    from hopperfem.flow import hopper_conditions, solve_steady
    from hopperfem.material import MuI

    case = load_case("wedge30")
    old = case.mesh_options
    case = case.with_mesh_options(element_size=size, outlet_element_size=old.outlet_element_size
                                  / old.element_size * size, refinement_distance=None)
    mesh = case.geometry.mesh(case.mesh_options)
    bcs, options = hopper_conditions(0.288), SolverOptions()
    law = MuI(**CALIBRATED, solid_fraction=0.574)
    local = solve_steady(mesh, law, bcs, options)
    return local, solve_nonlocal(mesh, law, Nonlocal(A=0.5, kink_width=kink_width), bcs, options,
                                 FluidityOptions(scheme=scheme), local_result=local)


@pytest.mark.slow
def test_the_smoothed_kink_lets_newton_solve_the_calibrated_wedge_that_fails_without_it():
    """About 40 s. The 7.6k-unknown wedge of benchmarks/law_cost.py: without the smoothing the
    monolithic Newton stops below coupling 1 (law_cost_newton.md); with kink_width 0.01 it
    converges (measured: 75 iterations, W 17.9918 kg/(s m) against 18.2360 local)."""
    with pytest.raises(SolveDivergedError, match="continuation in the coupling stopped"):
        calibrated_wedge(0.0, "newton", 0.004)
    local, result = calibrated_wedge(0.01, "newton", 0.004)
    assert result.converged and result.history[-1].relative_residual < 1e-8
    assert 0.95 < result.discharge_rate / local.discharge_rate < 1.0

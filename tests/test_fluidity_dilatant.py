"""The nonlocal fluidity on the dilatant mu(I)-Phi(I) law (fluidity.NonlocalMuPhiI) and the step
control of the staggered scheme: the law's local limit and derivatives, the Newton Jacobian, the
creep decay of a sheared dilatant layer with gravity (Kamrin & Koval 2012) with the flowing top at
the local fluidity of its confinement (the local limit A -> 0 on both laws: test_fluidity), and the halving of a correction
update whose momentum solve fails."""

import numpy as np
import pytest

from hopperfem import post
from hopperfem.boundaries import OUTLET, TOP, WALL
from hopperfem.flow import CoulombFriction, FlowProblem, SolverOptions, Surcharge, TractionFree
from hopperfem.fluidity import (FluidityOptions, Nonlocal, NonlocalMuI, NonlocalMuPhiI, frozen_correction_law,
                                local_fluidity, solve_nonlocal)
from hopperfem.material import MuPhiI, Regularization
from hopperfem.nonlinear import SolveDivergedError

from test_fluidity import DILATANT, GRAVITY, column_profile, shear_layer
from test_flow_newton import box, random_state, residual_difference


# ------------------------------------------------------------------ the law


def test_dilatant_law_without_correction_is_the_dilatant_law_and_its_derivatives_match_differences():
    rng = np.random.default_rng(0)
    gamma_sq = rng.uniform(0, 100, (40, 6)) ** 2
    pressure = rng.uniform(-50, 2000, (40, 6))  # p_eff > 0 also in tension
    reg = Regularization(0.3, 1e-3, 1e3)
    zero = NonlocalMuPhiI(DILATANT)
    for method in ("viscosity", "bulk_viscosity", "density"):
        a, b = getattr(zero, method)(gamma_sq, pressure, reg), getattr(DILATANT, method)(gamma_sq, pressure, reg)
        for name in vars(b):
            assert np.allclose(getattr(a, name), getattr(b, name), rtol=1e-12, atol=0), (method, name)
    h = 1e-6
    for correction in (rng.uniform(0, 50, (40, 6)), rng.uniform(-20, 50, (40, 6))):
        law = NonlocalMuPhiI(DILATANT, correction)
        v = law.viscosity(gamma_sq, pressure, reg)
        # the friction is NonlocalMuI's at the confinement p_eff
        p_eff = DILATANT.confinement(pressure)[0]
        assert np.allclose(v.eta, NonlocalMuI(DILATANT.mu_law, correction).viscosity(gamma_sq, p_eff, reg).eta,
                           rtol=1e-12)
        fd_g = (law.viscosity(gamma_sq * (1 + h), pressure, reg).eta
                - law.viscosity(gamma_sq * (1 - h), pressure, reg).eta) / (2 * h * gamma_sq)
        fd_p = (law.viscosity(gamma_sq, pressure + h * 100, reg).eta
                - law.viscosity(gamma_sq, pressure - h * 100, reg).eta) / (2 * h * 100)
        assert np.max(np.abs(fd_g - v.d_gamma_sq)) < 1e-6 * np.max(np.abs(v.d_gamma_sq))
        assert np.max(np.abs(fd_p - v.d_pressure)) < 1e-6 * np.max(np.abs(v.d_pressure))
    # the dilatancy path keeps the correction; bad laws are named
    path = NonlocalMuPhiI(DILATANT, correction).dilatancy_path(0.5)
    assert path.law == DILATANT.dilatancy_path(0.5) and path.correction is correction
    assert isinstance(frozen_correction_law(DILATANT.mu_law), NonlocalMuI)
    with pytest.raises(ValueError, match="must be a hopperfem.material.MuPhiI"):
        NonlocalMuPhiI(DILATANT.mu_law)
    with pytest.raises(ValueError, match="MuI or MuPhiI"):
        frozen_correction_law("glass")


@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
def test_jacobian_with_the_nonlocal_dilatant_law_matches_finite_difference_of_residual(axisymmetric):
    mesh = box(3)
    bcs = {WALL: CoulombFriction(0.3, slip_velocity=0.01), OUTLET: TractionFree(), TOP: Surcharge(50.0)}
    options = SolverOptions(axisymmetric=axisymmetric, pressure_jump_stabilization=2.5)
    law = MuPhiI(mu_s=0.38, mu_2=0.64, I_0=0.279, grain_diameter=3e-3, particle_density=2500.0, phi_max=0.6,
                 I_phi=0.8)
    probe = FlowProblem(mesh, law, bcs, options)
    rng = np.random.default_rng(1)
    material = NonlocalMuPhiI(law, rng.uniform(-5.0, 20.0, probe.assembler.dx.shape))
    problem = FlowProblem(mesh, material, bcs, options)
    assert problem.dilatant
    reg = Regularization(epsilon=0.5, eta_min=0.1, eta_max=1e3)
    x, _ = random_state(problem, rng)
    x[problem.n_u:] = 100.0 + rng.normal(scale=80.0, size=problem.n_p)
    _, jac = problem.linearize(x, reg, 1.0, newton=True)
    n_u = problem.n_u
    for direction in (np.concatenate([rng.normal(scale=0.05, size=n_u), np.zeros(problem.n_p)]),
                      np.concatenate([np.zeros(n_u), rng.normal(scale=80.0, size=problem.n_p)])):
        fd = residual_difference(problem, x, direction, reg)
        exact = jac @ direction
        for rows in (slice(0, n_u), slice(n_u, None)):
            assert np.linalg.norm(fd[rows] - exact[rows]) < 1e-6 * np.linalg.norm(exact[rows])


# ------------------------------------------------------------------ the coupled solve


def edge_pressure(result, z):
    """The P1 pressure along the layer's left edge at heights ``z``."""
    mesh = result.mesh
    left = np.flatnonzero(np.abs(mesh.p[0]) < 1e-12)
    order = np.argsort(mesh.p[1, left])
    return np.interp(z, mesh.p[1, left[order]], result.pressure[left[order]])


def test_creep_fluidity_of_a_dilatant_layer_decays_at_the_local_rate_and_its_top_flows_at_the_local_fluidity():
    """The sheared layer with gravity of test_fluidity's creep test, with the dilatant law: its
    flowing top dilates, so the weight and the pressure are not the lithostatic ones of
    phi_max and mu = tau / p is taken from the solved pressure. Below the depth where mu < mu_s
    the fluidity decays as exp(-∫ dz / xi) (Kamrin & Koval 2012, the same WKB window and 3 %
    as there); in the flowing top it is the local fluidity g_loc(tau / p_eff, p_eff) of the
    confinement, within 2 %."""
    A, top_pressure, mu_top, mu_bottom = 0.5, 1e4, 0.45, 0.32
    tau = mu_top * top_pressure
    height = (tau / mu_bottom - top_pressure) / (DILATANT.bulk_density * GRAVITY)
    mesh, bcs, _ = shear_layer(height, 200, top_pressure, tau)
    result = solve_nonlocal(mesh, DILATANT, Nonlocal(A=A), bcs, SolverOptions(inertia=False),
                            FluidityOptions(relaxation=1.0, anderson_depth=0))
    assert isinstance(result.flow.material, NonlocalMuPhiI)
    phi = post.quadrature_fields(result.flow)["solid_fraction"]
    assert phi.max() == pytest.approx(0.6, abs=1e-3) and phi.min() < 0.55  # the top dilates
    z, g = column_profile(result.fluidity_basis, result.fluidity, mesh)
    assert np.all(g > 0)
    z_mid = 0.5 * (z[2:] + z[:-2])
    rate = (np.log(g[2:]) - np.log(g[:-2])) / (z[2:] - z[:-2])
    mu = tau / edge_pressure(result.flow, z_mid)
    xi = A * DILATANT.grain_diameter / np.sqrt(np.maximum(DILATANT.mu_s - mu, 1e-12))
    window = (mu < DILATANT.mu_s - 0.03) & (z_mid > 3 * xi)
    assert window.sum() > 100
    assert np.max(np.abs(rate[window] * xi[window] - 1.0)) < 0.03
    assert g[window.nonzero()[0][-1]] / g[window.nonzero()[0][0]] > 1e10
    top = (z > height - 0.02) & (z < height - 0.008)
    p_eff = DILATANT.confinement(edge_pressure(result.flow, z[top]))[0]
    assert np.allclose(g[top], local_fluidity(tau / p_eff, p_eff, DILATANT), rtol=0.02)


# ------------------------------------------------------------------ step control


def failing_momentum_solves(monkeypatch, limit):
    """Make every momentum solve of an outer iteration whose correction differs from the last
    solved one by more than ``limit`` (max |delta change|) fail as a diverged solve; returns the
    list of those differences, one per attempt."""
    import hopperfem.flow as flow

    attempts, solved = [], [0.0]
    real = flow.solve_steady

    def solve(mesh, material, *args, **kwargs):
        if kwargs.get("initial") is not None:
            size = float(np.max(np.abs(material.correction - solved[-1])))
            attempts.append(size)
            if size > limit:
                raise SolveDivergedError("test: the momentum solve fails above the limit", [], (0, 0.0, 1.0))
            solved.append(material.correction)
        return real(mesh, material, *args, **kwargs)

    monkeypatch.setattr(flow, "solve_steady", solve)
    return attempts


def step_control_layer():
    top_pressure, tau = 2000.0, 0.44 * 2000.0
    height = (tau / 0.36 - top_pressure) / (DILATANT.mu_law.bulk_density * GRAVITY)
    return shear_layer(height, 30, top_pressure, tau)


def test_a_failed_momentum_solve_halves_the_correction_update_and_the_scheme_still_converges(monkeypatch):
    """With relaxation 1 the first update is the whole correction; momentum solves whose update
    exceeds a third of it fail, so the step control halves the first update twice (to a quarter)
    and goes on; each iteration starts again from its whole update; the converged state is the one
    without failures."""
    mesh, bcs, _ = step_control_layer()
    law, options = DILATANT.mu_law, SolverOptions(inertia=False)
    fo = FluidityOptions(relaxation=1.0, anderson_depth=0)
    updates = failing_momentum_solves(monkeypatch, np.inf)  # records the updates, fails none
    reference = solve_nonlocal(mesh, law, Nonlocal(A=0.4), bcs, options, fo)
    assert reference.step_halvings == [] and max(updates[1:], default=0.0) < updates[0] / 3
    first_update = updates[0]
    attempts = failing_momentum_solves(monkeypatch, first_update / 3)
    result = solve_nonlocal(mesh, law, Nonlocal(A=0.4), bcs, options, fo)
    assert result.step_halvings[:2] == [1, 1]
    # each iteration starts from its whole update: the second is halved again (3/4 of the first)
    assert result.step_halvings[2] == 2
    assert attempts[:3] == pytest.approx([first_update, first_update / 2, first_update / 4], rel=1e-9)
    assert np.allclose(result.flow.velocity, reference.flow.velocity, rtol=1e-4, atol=1e-4 * reference.flow.velocity.max())


def test_a_momentum_solve_that_fails_at_every_step_says_so_with_the_outer_history(monkeypatch):
    mesh, bcs, _ = step_control_layer()
    failing_momentum_solves(monkeypatch, 0.0)
    with pytest.raises(SolveDivergedError, match=r"outer iteration 1 failed at a step of 0\.125 .*what to try") as err:
        solve_nonlocal(mesh, DILATANT.mu_law, Nonlocal(A=0.4), bcs, SolverOptions(inertia=False),
                       FluidityOptions(relaxation=1.0, anderson_depth=0, step_halvings=3))
    assert [h.stage for h in err.value.history] == ["fluidity"]
    with pytest.raises(ValueError, match="step_halvings = -1"):
        FluidityOptions(step_halvings=-1)
    with pytest.raises(ValueError, match="momentum_ptc_iterations = 1.5"):
        FluidityOptions(momentum_ptc_iterations=1.5)

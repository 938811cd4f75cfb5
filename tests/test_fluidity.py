"""Nonlocal granular fluidity: the creep decay of a sheared layer with gravity (Kamrin & Koval
2012), the local limit A -> 0, manufactured solutions of the fluidity problem (plane and
axisymmetric), the law's derivatives and the Newton Jacobian, case-file keys."""

import math

import numpy as np
import pytest
from skfem import MeshTri

from hopperfem.boundaries import OUTLET, TOP, WALL
from hopperfem.flow import (CoulombFriction, FlowProblem, NoSlip, ParallelFlow, SolverOptions,
                            Surcharge, Traction, TractionFree, solve_steady)
from hopperfem.fluidity import (FluidityOptions, FluidityProblem, Nonlocal, NonlocalMuI,
                                cooperativity_length, friction_of_rate, inertial_number_of_mu,
                                local_fluidity, nonlocal_from_dict, solve_nonlocal)
from hopperfem.material import MuI, MuPhiI, Regularization, mu_of_I

from test_flow_newton import box, random_state, residual_difference

LAW = MuI(mu_s=0.38, mu_2=0.64, I_0=0.279, grain_diameter=1e-3, particle_density=2500.0,
          solid_fraction=0.6)
GRAVITY = 9.81
DILATANT = MuPhiI(mu_s=0.38, mu_2=0.64, I_0=0.279, grain_diameter=1e-3, particle_density=2500.0, phi_max=0.6,
                  I_phi=0.8)
"""LAW's friction, grains and static density with Phi = phi_max / (1 + I / 0.8) (the nonlocal model
on the dilatant law: also tests/test_fluidity_dilatant.py)."""


def shear_layer(height, n_layers, top_pressure, top_shear):
    """A layer ``0 <= z <= height`` (one column of cells), no slip at the bottom, the traction
    ``(top_shear, -top_pressure)`` on the top, the lithostatic pressure on the periodic-like
    sides, gravity along -z: ``tau = top_shear`` everywhere, ``p = P0 + rho g (H - z)``."""
    mesh = MeshTri.init_tensor(np.linspace(0, 2 * height / n_layers, 2),
                               np.linspace(0, height, n_layers + 1)).with_defaults()
    rho_g = LAW.bulk_density * GRAVITY

    def lithostatic(x):
        return top_pressure + rho_g * (height - x[1])

    bcs = {"bottom": NoSlip(),
           "top": Traction(lambda x, n: np.array([top_shear + 0 * x[0], -top_pressure + 0 * x[0]])),
           "left": ParallelFlow(lithostatic), "right": ParallelFlow(lithostatic)}
    return mesh, bcs, lithostatic


def column_profile(basis, dofs, mesh):
    """Nodal values of a scalar P2 field on the left edge ``x = 0``, sorted by z."""
    on_edge = np.flatnonzero(np.abs(basis.doflocs[0]) < 1e-12)
    order = np.argsort(basis.doflocs[1, on_edge])
    return basis.doflocs[1, on_edge[order]], dofs[on_edge[order]]


def test_creep_fluidity_decays_at_the_local_rate_one_over_xi_in_a_sheared_layer_with_gravity():
    """Kamrin & Koval 2012: below the depth where mu = tau / p drops under mu_s, the steady
    fluidity decays as exp(-∫ dz / xi). xi varies with depth here (p grows with depth), so the
    local rate -d ln g / dz is compared with 1 / xi(z) where xi varies slowly (WKB correction
    xi'/2 below 1.5 %) and more than 3 xi above the bottom (the Neumann condition there)."""
    A, top_pressure, mu_top, mu_bottom = 0.5, 1e4, 0.45, 0.32
    tau = mu_top * top_pressure
    height = (tau / mu_bottom - top_pressure) / (LAW.bulk_density * GRAVITY)  # 0.276 m
    mesh, bcs, lithostatic = shear_layer(height, 200, top_pressure, tau)
    result = solve_nonlocal(mesh, LAW, Nonlocal(A=A), bcs, SolverOptions(inertia=False),
                            FluidityOptions(relaxation=1.0, anderson_depth=0))
    # mu is statically determined: without relaxation the staggered scheme is done after two
    # outer iterations (the first is the local solve, whose state is far from the coupled one)
    assert [h.relative_residual < 1e-5 for h in result.history] == [False, True]
    assert result.history[0].relative_residual > 1e-5 and result.fluidity_changes[1] < 1e-4
    z, g = column_profile(result.fluidity_basis, result.fluidity, mesh)
    assert np.all(g > 0)
    z_mid = 0.5 * (z[2:] + z[:-2])
    # the decay rate with depth y = H - z: -d ln g / dy = d ln g / dz
    rate = (np.log(g[2:]) - np.log(g[:-2])) / (z[2:] - z[:-2])
    mu = tau / lithostatic(np.array([0 * z_mid, z_mid]))
    xi = A * LAW.grain_diameter / np.sqrt(np.maximum(LAW.mu_s - mu, 1e-12))
    window = (mu < LAW.mu_s - 0.03) & (z_mid > 3 * xi)
    assert window.sum() > 100
    assert np.max(np.abs(rate[window] * xi[window] - 1.0)) < 0.03
    # g decays over orders of magnitude in that window and the flowing zone obeys the local law
    assert g[window.nonzero()[0][-1]] / g[window.nonzero()[0][0]] > 1e10
    top = (z > height - 0.02) & (z < height - 0.008)  # flowing, more than 3 xi below the top
    g_local = local_fluidity(tau / lithostatic(np.array([0 * z, z])), lithostatic(np.array([0 * z, z])), LAW)
    assert np.allclose(g[top], g_local[top], rtol=0.02)


@pytest.mark.parametrize("law", [LAW, DILATANT], ids=["mu_of_I", "mu_phi_of_I"])
def test_vanishing_A_recovers_the_local_solution(law):
    top_pressure, tau = 2000.0, 0.44 * 2000.0
    height = (tau / 0.36 - top_pressure) / (LAW.bulk_density * GRAVITY)
    mesh, bcs, _ = shear_layer(height, 30, top_pressure, tau)
    options = SolverOptions(inertia=False)
    local = solve_steady(mesh, law, bcs, options)
    u_local = local.velocity[0::2]
    exact_zero = solve_nonlocal(mesh, law, Nonlocal(A=0.0), bcs, options)
    assert np.allclose(exact_zero.flow.velocity, local.velocity, rtol=1e-9, atol=1e-12)
    differences = []
    for A in (0.4, 0.1, 0.025):  # about A^1.4
        # stress-controlled layer: no relaxation needed (two outer iterations)
        result = solve_nonlocal(mesh, law, Nonlocal(A=A), bcs, options,
                                FluidityOptions(relaxation=1.0, anderson_depth=0), local_result=local)
        differences.append(np.max(np.abs(result.flow.velocity[0::2] - u_local)) / np.max(u_local))
    assert differences[0] > differences[1] > differences[2], differences
    assert differences[-1] < 0.005, differences
    assert differences[0] > 0.01, differences  # the nonlocal model does change the flow


def manufactured(axisymmetric):
    """g = 2 + cos(pi x) cos(pi z) on [0, 1]^2 (dg/dn = 0 on every side, and on the axis), with
    1 / xi^2 = c = 1 + x^2 z: the source g_loc = g - lap(g) / c."""

    def exact(x):
        return 2.0 + np.cos(np.pi * x[0]) * np.cos(np.pi * x[1])

    def inverse_xi_sq(x):
        return 1.0 + x[0] ** 2 * x[1]

    def laplacian(x):
        lap = -2.0 * np.pi**2 * np.cos(np.pi * x[0]) * np.cos(np.pi * x[1])
        if axisymmetric:
            lap = lap - np.pi * np.sin(np.pi * x[0]) / x[0] * np.cos(np.pi * x[1])
        return lap

    return exact, inverse_xi_sq, laplacian


@pytest.mark.parametrize("order, expected", [(1, 2.0), (2, 3.0)], ids=["P1", "P2"])
@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
def test_fluidity_problem_converges_at_the_optimal_rate_on_a_manufactured_solution(axisymmetric, order, expected):
    exact, inverse_xi_sq, laplacian = manufactured(axisymmetric)
    sizes, errors = [], []
    for n in (4, 8, 16, 32):
        mesh = MeshTri.init_tensor(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
        problem = FluidityProblem(mesh, axisymmetric, intorder=6, order=order)
        x = np.asarray(problem.basis.global_coordinates())
        c = inverse_xi_sq(x)
        g = problem.solve(exact(x) - laplacian(x) / c, c)
        error = problem.interpolate(g) - exact(x)
        weight = problem.basis.dx * (x[0] if axisymmetric else 1.0)
        errors.append(math.sqrt(np.sum(error**2 * weight)))
        sizes.append(1.0 / n)
    rate = np.polyfit(np.log(sizes), np.log(errors), 1)[0]
    assert abs(rate - expected) < 0.15, (rate, errors)


def test_inverse_local_law_and_the_frozen_correction_law():
    mu = np.array([0.2, 0.38, 0.4, 0.5, 0.63, 0.64, 0.9])
    inertial = inertial_number_of_mu(mu, LAW.mu_s, LAW.mu_2, LAW.I_0)
    assert np.all(inertial[:2] == 0) and np.all(np.isinf(inertial[-2:]))
    assert np.allclose(mu_of_I(inertial[2:5], LAW.mu_s, LAW.mu_2, LAW.I_0), mu[2:5], rtol=1e-13)
    # the frozen-correction friction solves rate = s I(mu) + delta mu, both branches
    rng = np.random.default_rng(3)
    rate, scale = rng.uniform(0.01, 100, 2000), rng.uniform(0.01, 900, 2000)
    for delta in (np.zeros(2000), rng.uniform(0, 50, 2000), rng.uniform(-20, 50, 2000)):
        m, _, _ = friction_of_rate(rate, scale, delta, LAW.mu_s, LAW.mu_2, LAW.I_0)
        balance = scale * inertial_number_of_mu(m, LAW.mu_s, LAW.mu_2, LAW.I_0) + delta * m
        assert np.allclose(balance, rate, rtol=1e-10)
    xi = cooperativity_length(np.array([0.38, 0.39, 0.28]), LAW.mu_s, 1e-3, 0.5, 0.01)
    assert np.allclose(xi, [0.01, 0.5e-3 / 0.1, 0.5e-3 / math.sqrt(0.1)])


def test_nonlocal_law_without_correction_is_the_local_law_and_its_derivatives_match_differences():
    rng = np.random.default_rng(0)
    gamma_sq = rng.uniform(0, 100, (40, 6)) ** 2
    pressure = rng.uniform(-50, 2000, (40, 6))
    reg = Regularization(0.3, 1e-3, 1e3)
    local, zero = LAW.viscosity(gamma_sq, pressure, reg), NonlocalMuI(LAW).viscosity(gamma_sq, pressure, reg)
    for name in ("eta", "d_gamma_sq", "d_pressure"):
        assert np.allclose(getattr(zero, name), getattr(local, name), rtol=1e-12, atol=0)
    h = 1e-6
    for correction in (rng.uniform(0, 50, (40, 6)), rng.uniform(-20, 50, (40, 6))):
        law = NonlocalMuI(LAW, correction)
        v = law.viscosity(gamma_sq, pressure, reg)
        fd_g = (law.viscosity(gamma_sq * (1 + h), pressure, reg).eta
                - law.viscosity(gamma_sq * (1 - h), pressure, reg).eta) / (2 * h * gamma_sq)
        fd_p = (law.viscosity(gamma_sq, pressure * (1 + h), reg).eta
                - law.viscosity(gamma_sq, pressure * (1 - h), reg).eta) / (2 * h * pressure)
        assert np.max(np.abs(fd_g - v.d_gamma_sq)) < 1e-6 * np.max(np.abs(v.d_gamma_sq))
        assert np.max(np.abs(fd_p - v.d_pressure)) < 1e-6 * np.max(np.abs(v.d_pressure))
    with pytest.raises(ValueError, match="cell quadrature points"):
        NonlocalMuI(LAW, np.zeros((3, 6))).viscosity(gamma_sq, pressure, reg)


@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
def test_jacobian_with_the_nonlocal_law_matches_finite_difference_of_residual(axisymmetric):
    mesh = box(3)
    bcs = {WALL: CoulombFriction(0.3, slip_velocity=0.01), OUTLET: TractionFree(), TOP: Surcharge(50.0)}
    options = SolverOptions(axisymmetric=axisymmetric)
    probe = FlowProblem(mesh, LAW, bcs, options)
    rng = np.random.default_rng(1)
    material = NonlocalMuI(LAW, rng.uniform(-5.0, 20.0, probe.assembler.dx.shape))
    problem = FlowProblem(mesh, material, bcs, options)
    reg = Regularization(epsilon=0.5, eta_min=0.1, eta_max=1e3)
    x, direction = random_state(problem, rng)
    _, jac = problem.linearize(x, reg, 1.0, newton=True)
    fd = residual_difference(problem, x, direction, reg)
    exact = jac @ direction
    assert np.linalg.norm(fd - exact) < 1e-6 * np.linalg.norm(exact)


def test_case_file_nonlocal_table_is_validated():
    model, options = nonlocal_from_dict({"A": 0.5, "xi_max": 0.03, "relaxation": 0.5})
    assert model == Nonlocal(A=0.5, xi_max=0.03) and options.relaxation == 0.5
    assert Nonlocal(A=0.5).length_cap(3e-3) == pytest.approx(0.03)
    with pytest.raises(ValueError, match="missing key 'A'"):
        nonlocal_from_dict({"xi_max": 0.03})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['a'\]"):
        nonlocal_from_dict({"a": 0.5})
    with pytest.raises(ValueError, match="A = -1"):
        nonlocal_from_dict({"A": -1})
    with pytest.raises(ValueError, match="xi_max = 0"):
        nonlocal_from_dict({"A": 0.5, "xi_max": 0})
    with pytest.raises(ValueError, match="relaxation = 2"):
        nonlocal_from_dict({"A": 0.5, "relaxation": 2})
    with pytest.raises(ValueError, match="must be a table"):
        nonlocal_from_dict(0.5)
    with pytest.raises(ValueError, match="must be a hopperfem.material.MuI"):
        NonlocalMuI("glass")
    assert FluidityOptions().order == 2


def wedge_discharges(A, fluidity_options=FluidityOptions(), **mesh_changes):
    """``(W_local, result)`` on the standard wedge (no-slip walls, glass beads of 3 mm)."""
    from hopperfem.cases import load_case
    from hopperfem.flow import hopper_conditions
    from hopperfem.material import GLASS_BEADS_3MM

    case = load_case("wedge30")
    if mesh_changes:
        case = case.with_mesh_options(**mesh_changes)
    mesh, bcs, options = case.mesh(), hopper_conditions(), SolverOptions()
    local = solve_steady(mesh, GLASS_BEADS_3MM, bcs, options, geometry=case.geometry)
    result = solve_nonlocal(mesh, GLASS_BEADS_3MM, Nonlocal(A=A), bcs, options, fluidity_options,
                            geometry=case.geometry, local_result=local)
    return local.discharge_rate, result


def nonlocal_wedge(A, **mesh_changes):
    """`wedge_discharges` summarized: "W_local", "W" [kg/(s m)], "ratio" W / W_local, "converged",
    "outer_iterations", the last coupled "relative_residual" and relative change of g
    ("fluidity_change"), the fluidity's smallest value over its largest ("undershoot", P2 dips
    below 0 where g_loc has its kink) and "cpu_seconds" of the process for both solves."""
    import time

    cpu = time.process_time()
    w_local, result = wedge_discharges(A, **mesh_changes)
    g = result.fluidity
    return {"A": A, "mesh_changes": mesh_changes, "W_local": float(w_local), "W": float(result.discharge_rate),
            "ratio": float(result.discharge_rate / w_local), "converged": bool(result.converged),
            "outer_iterations": len(result.history), "relative_residual": float(result.history[-1].relative_residual),
            "fluidity_change": float(result.fluidity_changes[-1]),
            "finite": bool(np.all(np.isfinite(g))), "undershoot": float(g.min() / g.max()),
            "cpu_seconds": time.process_time() - cpu}


NONLOCAL_WEDGES = {"reduced": {"element_size": 0.016, "outlet_element_size": 0.004},
                   "coarse": {"element_size": 0.008, "outlet_element_size": 0.002}, "default": {}}
"""The wedge30 meshes of the standard-wedge tests (mesh option changes; default: the case's)."""


def test_nonlocal_solve_converges_on_the_standard_wedge_reduced():
    """Reduced twin of the two slow standard-wedge tests: the wedge30 geometry on a 16 mm mesh
    (outlet 4 mm), A = 0.2, against the local law's solution on the same mesh. Same bounds as the
    full test: converged to 1e-4, 1.0 < W / W_local < 1.05; the P2 undershoot of the fluidity at
    the kink of g_loc is larger on this mesh: > -6 % of the maximum. Measured values:
    benchmarks/results/verification_fluidity.json (docs/fluidity.md)."""
    r = nonlocal_wedge(0.2, **NONLOCAL_WEDGES["reduced"])
    assert r["converged"] and r["relative_residual"] <= 1e-4
    assert r["finite"] and r["undershoot"] > -0.06
    assert 1.0 < r["ratio"] < 1.05


@pytest.mark.slow
def test_nonlocal_solve_converges_on_a_coarse_standard_wedge():
    """About 60 s alone, 200 s on a loaded machine: in the slow set."""
    r = nonlocal_wedge(0.2, **NONLOCAL_WEDGES["coarse"])
    assert r["converged"] and r["relative_residual"] <= 1e-4
    # P2 undershoots a little where g_loc has its kink (mu = mu_s)
    assert r["finite"] and r["undershoot"] > -0.02
    assert 0.9 < r["ratio"] < 1.1


@pytest.mark.slow
def test_nonlocal_solve_converges_on_the_standard_wedge():
    r = nonlocal_wedge(0.2, **NONLOCAL_WEDGES["default"])
    assert r["converged"] and r["relative_residual"] <= 1e-4
    assert 1.0 < r["ratio"] < 1.05


def test_nonlocal_fields_are_written_for_paraview_and_plotted(tmp_path):
    """The fluidity field reaches the VTU file: at the vertices of the flowing top of a sheared
    layer it is the local fluidity of the imposed stress (within 2 %), and it decays below."""
    import meshio

    from hopperfem import post

    top_pressure, tau = 2000.0, 0.44 * 2000.0
    height = (tau / 0.36 - top_pressure) / (LAW.bulk_density * GRAVITY)
    mesh, bcs, lithostatic = shear_layer(height, 30, top_pressure, tau)
    result = solve_nonlocal(mesh, LAW, Nonlocal(A=0.4), bcs, SolverOptions(inertia=False),
                            FluidityOptions(relaxation=1.0, anderson_depth=0))
    path = post.export_fields(result.flow, tmp_path / "fields.vtu", extra=result.vertex_fields())
    data = meshio.read(path).point_data
    assert set(data) >= {"fluidity", "local_fluidity", "cooperativity_length", "velocity"}
    z = mesh.p[1]
    p = lithostatic(mesh.p)
    g_local = local_fluidity(tau / p, p, LAW)
    flowing = (z > 0.7 * height) & (z < height - 3 * LAW.grain_diameter)
    assert flowing.sum() >= 4
    assert np.allclose(data["fluidity"][flowing], g_local[flowing], rtol=0.02)
    assert data["fluidity"][np.argmin(z)] < 0.05 * data["fluidity"][np.argmax(z)]  # creeping base
    with pytest.raises(ValueError, match="one value per mesh vertex"):
        post.export_fields(result.flow, tmp_path / "bad.vtu", extra={"g": np.ones(3)})
    assert result.plot(tmp_path / "fluidity.png").stat().st_size > 1000

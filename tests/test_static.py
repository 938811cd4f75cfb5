"""Static elastic-plastic fill solver: exact column, Janssen bins, load stepping, bad input."""

import math

import numpy as np
import pytest
from skfem import MeshTri

from hopperfem.boundaries import TOP
from hopperfem.conditions import WallContact
from hopperfem.elastoplastic import ElastoPlasticMaterial
from hopperfem.static import (
    Discretization,
    FillOptions,
    StaticSolveError,
    load_static_result,
    solve_static,
)
from hopperfem.validate import JANSSEN_BIN, bin_mesh, janssen_bin

RHO, G = 1500.0, 9.81
ELASTIC = ElastoPlasticMaterial(10e6, 0.3, 60.0, bulk_density=RHO)  # never reaches yield here
FRICTIONLESS = WallContact(wall_friction=0.0)


def column_errors(n, order, axisymmetric, penalty=1e3):
    """Relative L2 errors (sigma_zz, sigma_xx, u) of a frictionless elastic column under gravity."""
    W, H = 0.2, 1.0
    mesh = bin_mesh(W, H, n, 5 * n, axisymmetric)
    options = FillOptions(n_load_steps=1, element_order=order, penalty=penalty,
                          axisymmetric=axisymmetric)
    result = solve_static(mesh, ELASTIC, FRICTIONLESS, options)
    z = result.quadrature_points[1]
    nu, E = ELASTIC.poisson_ratio, ELASTIC.youngs_modulus
    s_zz = -RHO * G * (H - z)
    s_xx = nu / (1.0 - nu) * s_zz
    oedometric = E * (1 - nu) / ((1 + nu) * (1 - 2 * nu))
    u_z = -RHO * G / oedometric * (H * z - z**2 / 2)  # eps_zz = sigma_zz / M, u_z(0) = 0
    u = np.asarray(result.basis.interpolate(result.displacement))
    w = result.basis.dx

    def rel(err, ref):
        return math.sqrt(np.sum(err**2 * w) / np.sum(ref**2 * w))

    return (
        rel(result.stress[1] - s_zz, s_zz),
        rel(result.stress[0] - s_xx, s_xx),
        rel(np.hypot(u[0], u[1] - u_z), u_z),
        result,
    )


def fitted_rate(hs, errors):
    return np.polyfit(np.log(hs), np.log(errors), 1)[0]


def column_p1_rates(axisymmetric):
    """Fitted L2 rates (sigma_zz, sigma_xx, u) of the P1 column on 4, 8, 16 cells across, and the
    finest mesh's sigma_zz error."""
    ns = [4, 8, 16]
    errs = np.array([column_errors(n, 1, axisymmetric, penalty=1e7)[:3] for n in ns])
    hs = 1.0 / np.array(ns)
    return {"rates": [float(fitted_rate(hs, errs[:, k])) for k in range(3)],
            "finest_stress_error": float(errs[-1, 0])}


@pytest.mark.parametrize("axisymmetric", [False, True])
def test_linear_column_converges_with_p1_rates(axisymmetric):
    c = column_p1_rates(axisymmetric)
    stress_zz, stress_xx, displacement = c["rates"]
    assert stress_zz == pytest.approx(1.0, abs=0.1)  # stress: O(h)
    assert stress_xx == pytest.approx(1.0, abs=0.1)
    assert displacement == pytest.approx(2.0, abs=0.15)  # displacement: O(h^2)
    assert c["finest_stress_error"] < 0.02


def column_p2_penalty_errors(axisymmetric):
    """The P2 column's errors (sigma_zz, sigma_xx, u, result) at wall penalty 1e5 and 1e7."""
    return column_errors(4, 2, axisymmetric, penalty=1e5), column_errors(4, 2, axisymmetric, penalty=1e7)


@pytest.mark.parametrize("axisymmetric", [False, True])
def test_linear_column_is_exact_with_p2_up_to_the_penalty(axisymmetric):
    """The exact column (u_x = 0, u_z quadratic) lies in P2: the only error is the wall penalty,
    which falls as 1/penalty; sigma_zz = -rho g (H - z), sigma_xx = nu/(1-nu) sigma_zz."""
    e5, e7 = column_p2_penalty_errors(axisymmetric)
    for a, b in zip(e5[:3], e7[:3]):
        assert b < 1e-6
        assert a / b == pytest.approx(100.0, rel=0.05)
    hoop = e7[3].stress[2]  # sigma_yy (plane) / sigma_tt (axisymmetric) also nu/(1-nu) sigma_zz
    z = e7[3].quadrature_points[1]
    np.testing.assert_allclose(hoop, -0.3 / 0.7 * RHO * G * (1.0 - z), atol=1e-4 * RHO * G)


def test_layer_filling_of_an_elastic_column_equals_one_gravity_step():
    """Linear superposition: activating layers one by one gives the same final stress."""
    mesh = bin_mesh(0.2, 1.0, 3, 12, False)
    once = solve_static(mesh, ELASTIC, FRICTIONLESS, FillOptions(penalty=1e7))
    layered = solve_static(mesh, ELASTIC, FRICTIONLESS, FillOptions(penalty=1e7, n_layers=4,
                                                                    layer_cohesion=0.0))
    assert len({r.stage for r in layered.history}) == 4
    np.testing.assert_allclose(layered.stress, once.stress, atol=1e-6 * RHO * G)


def janssen_deviations(axisymmetric, phi, n_layers=0):
    """`janssen_bin` against Janssen with K from theory, over z > 0.15 H (away from the glued
    bottom): the maximum deviations of the wall normal stress and of the mean vertical stress, of
    their saturation values ("normal", "vertical"); the mean deep wall normal stress (depth > 4
    Janssen lengths) against the saturation rho g R_h / mu_w, which does not depend on K
    ("deep", relative); the largest |tau_w / (mu_w sigma_n) - 1| where the wall slips (z > 0.1 H,
    "slip"); the FE stress ratio mean(sigma_n / sigma_v) ("fe_ratio", for information) and the
    fraction of the bin at yield ("plastic"); "janssen" is `janssen_bin`'s dict."""
    j = janssen_bin(axisymmetric, phi, n_layers)
    z, vertical, normal, shear, K = j["z"], j["vertical"], j["normal"], j["shear"], j["K"]
    H, mu_w, hydraulic_radius = JANSSEN_BIN["height"], j["wall_friction"], j["hydraulic_radius"]
    rho_g = JANSSEN_BIN["bulk_density"] * JANSSEN_BIN["g"]
    slipping = z > 0.1 * H
    wall_saturation = rho_g * hydraulic_radius / mu_w  # independent of K
    away_from_plug = z > 0.15 * H
    deep = (H - z > 4 * hydraulic_radius / (mu_w * K)) & away_from_plug
    return {
        "K": K,
        "normal": float(np.max(np.abs(normal - K * j["janssen_vertical"])[away_from_plug]) / wall_saturation),
        "vertical": float(np.max(np.abs(vertical - j["janssen_vertical"])[away_from_plug])
                          / (wall_saturation / K)),
        "deep": float(np.mean(normal[deep]) / wall_saturation - 1),
        "slip": float(np.max(np.abs(shear[slipping] / (mu_w * normal[slipping]) - 1))),
        "fe_ratio": float(np.mean((normal / vertical)[away_from_plug])),
        "plastic": float(j["result"].plastic_zone().mean()),
        "janssen": j,
    }


JANSSEN_CASES = [(False, 30.0, 0, 0.035, 0.07), (True, 60.0, 0, 0.03, 0.015), (False, 30.0, 8, 0.04, 0.07)]
"""(axisymmetric, phi [deg], n_layers, tolerance of the wall normal and of the mean vertical
stress deviation) of `test_tall_bin_follows_janssen`."""


@pytest.mark.parametrize("axisymmetric, phi, n_layers, normal_tolerance, vertical_tolerance", JANSSEN_CASES)
def test_tall_bin_follows_janssen(axisymmetric, phi, n_layers, normal_tolerance, vertical_tolerance):
    """Gravity at once (plane: the bin yields; axisymmetric: elastic), and a cohesionless plane
    bin filled in 8 layers, against Janssen with K from theory: Jaky's 1 - sin(phi) where the bin
    yields, nu / (1 - nu) where it stays elastic. The measured deviations are recorded in
    benchmarks/results/verification_static.json (docs/static.md)."""
    d = janssen_deviations(axisymmetric, phi, n_layers)
    j, K = d["janssen"], d["K"]
    H, mu_w, hydraulic_radius = JANSSEN_BIN["height"], j["wall_friction"], j["hydraulic_radius"]
    rho_g = JANSSEN_BIN["bulk_density"] * JANSSEN_BIN["g"]
    assert d["slip"] < 0.01  # the wall slips everywhere but at the glued bottom: tau_w = mu_w sigma_n
    assert j["elastic"] == axisymmetric
    print(f"K = {K:.3f}: max deviation wall normal {d['normal']:.4f}, vertical {d['vertical']:.4f}")
    assert d["normal"] < normal_tolerance
    assert d["vertical"] < vertical_tolerance
    assert H * mu_w * K / hydraulic_radius > 4.5  # tall enough to saturate
    assert abs(d["deep"]) < 0.02
    # the weight not carried by the walls arrives at the bottom
    assert j["vertical"][H - j["z"] > 0.8 * H].max() < 0.5 * rho_g * H


def jacobian_difference():
    """``(relative error, plastic points)``: the global Jacobian (bulk + contact + friction)
    applied to a random direction against the central difference of the residual on the free
    dofs, at a state with plastic points."""
    mesh = bin_mesh(0.2, 0.4, 3, 6, False)
    material = ElastoPlasticMaterial(1e6, 0.3, 30.0, dilatancy_angle_deg=10.0, cohesion=100.0,
                                     bulk_density=RHO)
    disc = Discretization(mesh, material, WallContact.from_angle(20.0), FillOptions())
    from hopperfem.elastoplastic import PlasticState, return_map

    ne, nq = disc.weights.shape
    state = PlasticState.zeros((ne, nq))
    state.stress[:3] = -3000.0
    active = np.ones(ne, dtype=bool)
    u_ref = np.zeros((2,) + disc.normal.shape[1:])
    rng = np.random.default_rng(0)
    du = 1e-4 * rng.standard_normal(disc.n_dofs)
    du[disc.dirichlet] = 0.0

    def residual(du):
        stress, tangent, new = return_map(disc.strain(du, active), state, material)
        f_c, k_c = disc.contact(du, u_ref, active[disc.wall_element])
        return disc.internal_force(stress, active) + f_c, disc.stiffness(tangent, active) + k_c, new

    r, K, new = residual(du)
    free = disc.free_dofs(active)
    v = rng.standard_normal(disc.n_dofs)
    v[disc.dirichlet] = 0.0
    h = 1e-9
    fd = (residual(du + h * v)[0] - residual(du - h * v)[0]) / (2 * h)
    return float(np.linalg.norm((fd - K @ v)[free]) / np.linalg.norm(fd[free])), int(np.count_nonzero(new.mode == 1))


def test_jacobian_matches_finite_difference_of_the_residual():
    error, plastic = jacobian_difference()
    assert plastic > 20  # the check covers plastic points
    assert error < 1e-6


def test_newton_converges_in_one_step_on_a_linear_problem():
    mesh = bin_mesh(0.2, 1.0, 3, 6, False)
    result = solve_static(mesh, ELASTIC, WallContact(0.0, unilateral_contact=False),
                          FillOptions(n_load_steps=1))
    assert [len(r.residuals) for r in result.history] == [2]  # initial residual + one step


def test_failed_load_step_is_cut_and_retried():
    calls = []

    def flaky(matrix, rhs):  # the first solve of the run fails
        from scipy.sparse.linalg import spsolve

        calls.append(1)
        if len(calls) == 1:
            return np.full_like(rhs, np.nan)
        return spsolve(matrix.tocsc(), rhs)

    mesh = bin_mesh(0.2, 1.0, 2, 4, False)
    result = solve_static(mesh, ELASTIC, FRICTIONLESS, FillOptions(n_load_steps=1),
                          linear_solver=flaky)
    failed = [r for r in result.history if not r.converged]
    assert len(failed) == 1 and "non-finite" in failed[0].reason
    assert [(r.load_from, r.load_to) for r in result.history if r.converged] == [(0.0, 0.5),
                                                                                 (0.5, 1.0)]
    direct = solve_static(mesh, ELASTIC, FRICTIONLESS, FillOptions(n_load_steps=1))
    np.testing.assert_allclose(result.stress, direct.stress, atol=1e-6 * RHO * G)


def test_a_step_that_keeps_failing_names_the_step_and_the_reason():
    def broken(matrix, rhs):
        return np.full_like(rhs, np.nan)

    mesh = bin_mesh(0.2, 1.0, 2, 4, False)
    with pytest.raises(StaticSolveError, match=r"load step 1 of 3 .*after 2 cuts.*non-finite") as err:
        solve_static(mesh, ELASTIC, WallContact(), FillOptions(n_load_steps=3, max_step_cuts=2),
                     linear_solver=broken)
    assert len(err.value.history) == 3


def test_too_few_newton_iterations_report_the_residuals():
    mesh = bin_mesh(0.2, 1.0, 2, 8, False)
    material = ElastoPlasticMaterial(10e6, 0.3, 25.0, bulk_density=RHO)
    with pytest.raises(StaticSolveError, match=r"Newton did not reach rtol .* in 1 iterations"):
        solve_static(mesh, material, WallContact.from_angle(20.0),
                     FillOptions(max_newton_iterations=1, max_step_cuts=1))


@pytest.mark.parametrize(
    "field, value",
    [
        ("axisymmetric", 1),
        ("gravity", 0.0),
        ("n_layers", -1),
        ("n_load_steps", 0),
        ("element_order", 3),
        ("penalty", 0.0),
        ("slip_regularization", -1.0),
        ("max_step_cuts", -1),
        ("layer_cohesion", -0.1),
        ("n_cohesion_steps", 0),
    ],
)
def test_bad_options_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        FillOptions(**{field: value})


def test_bad_wall_conditions_name_the_field():
    with pytest.raises(ValueError, match="wall_friction"):
        WallContact(wall_friction=-0.1)
    for angle in (90.0, -5.0):
        with pytest.raises(ValueError, match="wall_friction_angle_deg"):
            WallContact.from_angle(angle)
    mesh = bin_mesh(0.2, 1.0, 2, 4, False)
    with pytest.raises(ValueError, match="conditions must be a hopperfem.conditions.WallContact"):
        solve_static(mesh, ELASTIC, FillOptions())


def test_mesh_without_required_boundaries_is_rejected():
    mesh = bin_mesh(0.2, 1.0, 2, 4, False)
    with pytest.raises(ValueError, match="axis"):
        solve_static(mesh, ELASTIC, options=FillOptions(axisymmetric=True))
    bare = MeshTri.init_tensor(np.linspace(0, 1, 3), np.linspace(0, 1, 3))
    with pytest.raises(ValueError, match="wall"):
        solve_static(bare.with_boundaries({TOP: lambda p: p[1] > 0.99}), ELASTIC)


def test_saved_state_restarts_identically(tmp_path):
    mesh = bin_mesh(0.2, 0.6, 3, 6, True)
    material = ElastoPlasticMaterial(5e6, 0.25, 30.0, dilatancy_angle_deg=5.0, bulk_density=RHO)
    result = solve_static(mesh, material, WallContact.from_angle(15.0), FillOptions(axisymmetric=True))
    back = load_static_result(result.save(tmp_path / "filled.npz"))
    np.testing.assert_array_equal(back.stress, result.stress)
    np.testing.assert_array_equal(back.displacement, result.displacement)
    np.testing.assert_array_equal(back.wall.normal_stress, result.wall.normal_stress)
    assert back.material == material and back.axisymmetric and back.conditions == result.conditions
    np.testing.assert_array_equal(back.quadrature_points, result.quadrature_points)


def test_quadratic_mesh_gives_the_linear_mesh_result_and_restarts(tmp_path):
    """Straight-sided MeshTri2 (what the geometry module makes with order = 2) = MeshTri."""
    from skfem import MeshTri2

    linear = bin_mesh(0.2, 0.6, 3, 6, True)
    quadratic = MeshTri2.from_mesh(linear).with_boundaries(linear.boundaries)
    material = ElastoPlasticMaterial(5e6, 0.25, 30.0, bulk_density=RHO)
    wall, options = WallContact.from_angle(15.0), FillOptions(axisymmetric=True)
    a = solve_static(linear, material, wall, options)
    b = solve_static(quadratic, material, wall, options)
    np.testing.assert_allclose(b.stress, a.stress, atol=1e-8 * RHO * G)
    np.testing.assert_allclose(b.axis_vertical_stress()[1], a.axis_vertical_stress()[1],
                               atol=1e-8 * RHO * G)
    back = load_static_result(b.save(tmp_path / "q.npz"))
    assert isinstance(back.mesh, MeshTri2)
    np.testing.assert_array_equal(back.stress, b.stress)

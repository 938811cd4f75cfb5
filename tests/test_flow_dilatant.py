"""The dilatant mu(I)-Phi(I) law (material.MuPhiI) in the steady solver: the law's limits and
derivatives, the Jacobian against finite differences, the incompressible limit, the dilatant
Bagnold layer, manufactured solutions with a variable density (optimal Taylor–Hood rates), the
discharge with the local density and the exported solid fraction."""

import dataclasses
import math

import numpy as np
import pytest
from skfem import MeshTri

from hopperfem import kinematics, post
from hopperfem.boundaries import OUTLET, TOP, WALL
from hopperfem.flow import (CoulombFriction, FlowProblem, NoSlip, ParallelFlow, SolverOptions,
                            SolveDivergedError, Surcharge, Symmetry, Traction, TractionFree, Velocity,
                            solve_steady)
from hopperfem.material import MuI, MuPhiI, Regularization, material_from_dict

from test_flow_mms import axi_fields, central_difference, errors, plane_fields
from test_flow_newton import box, residual_difference

GLASS = dict(mu_s=0.38, mu_2=0.64, I_0=0.279, grain_diameter=1e-3, particle_density=2500.0)


# ------------------------------------------------------------------ the law


def test_solid_fraction_is_phi_max_when_static_and_the_floor_without_confinement():
    m = MuPhiI(**GLASS, phi_max=0.6, I_phi=1.5, I_max=2.0, pressure_floor=0.0)  # the raw law
    reg = Regularization(epsilon=1e-9)
    rate = np.array([1e-6, 1.0, 10.0, 1.0, 1.0])
    p = np.array([1e4, 1e3, 1e3, 0.0, -10.0])
    rho = m.density(rate**2, p, reg).rho
    assert rho[0] == pytest.approx(2500.0 * 0.6, rel=1e-6)  # I -> 0: phi_max, the static cap
    assert rho[0] > rho[1] > rho[2] > rho[3]  # dilates as I grows
    floor = 2500.0 * 0.6 / (1.0 + 2.0 / 1.5)  # Phi(I_max) of the positive form
    assert rho[3] == pytest.approx(floor) and rho[4] == pytest.approx(floor)
    assert m.phi_floor == pytest.approx(floor / 2500.0)
    # below the cap the law is phi_max / (1 + I / I_phi): half of phi_max at I = I_phi (cap 1.3 %)
    i_half = np.array([0.3])
    assert m.solid_fraction(i_half)[0] == pytest.approx(0.6 / 1.2, rel=2e-4)


def test_the_density_pressure_floor_confines_like_p0_at_zero_pressure_and_vanishes_at_depth():
    m = MuPhiI(**GLASS, phi_max=0.6, I_phi=1.5)  # the default floor: the weight of one grain layer
    from hopperfem.constants import STANDARD_GRAVITY
    p0 = 2500.0 * 0.6 * STANDARD_GRAVITY * 1e-3
    assert m.density_pressure_floor == pytest.approx(p0)
    raw = dataclasses.replace(m, pressure_floor=0.0)
    reg = Regularization(epsilon=1e-9)
    rate_sq = np.full(4, 30.0**2)
    # p_eff(0) = p0 and p_eff(p0 (1 + sqrt 5) / 2) ... the hyperbola through (0, p0) with p_eff -> p
    p_eff = np.array([p0, p0 * 1.618033988749895])
    at = m.density(rate_sq[:2], np.array([0.0, p0]), reg).rho
    np.testing.assert_allclose(at, raw.density(rate_sq[:2], p_eff, reg).rho, rtol=1e-9)
    deep = np.array([100.0 * p0, 1000.0 * p0])  # I changes by (p0 / p)^2 / 2 there
    np.testing.assert_allclose(m.density(rate_sq[2:], deep, reg).rho, raw.density(rate_sq[2:], deep, reg).rho,
                               rtol=1e-4)
    # in tension the solid fraction keeps falling smoothly towards phi_floor, never below
    tension = m.density(np.full(3, 30.0**2), np.array([-p0, -10 * p0, -1e4 * p0]), reg).rho
    assert np.all(np.diff(tension) < 0) and tension[-1] >= 2500.0 * m.phi_floor
    assert m.bulk_friction == 1.0  # the default bulk stress zeta = p_eff / g (Heyman et al. 2017)


@pytest.mark.parametrize("floor", [None, 0.0], ids=["floor", "raw"])
@pytest.mark.parametrize("kw", [dict(I_phi=0.8), dict(phi_slope=0.25)], ids=["positive", "linear"])
def test_density_derivatives_match_finite_differences(kw, floor):
    m = MuPhiI(**GLASS, phi_max=0.6, pressure_floor=floor, **kw)
    reg = Regularization(epsilon=0.1)
    rng = np.random.default_rng(3)
    gsq, p = rng.uniform(0.1, 400.0, 20), rng.uniform(0.5, 3000.0, 20)
    p[:2] = [-3.0, 0.0]
    d = m.density(gsq, p, reg)
    h = 1e-6
    fd_g = (m.density(gsq * (1 + h), p, reg).rho - m.density(gsq * (1 - h), p, reg).rho) / (2 * h * gsq)
    dp = h * np.maximum(np.abs(p), 1.0)
    fd_p = (m.density(gsq, p + dp, reg).rho - m.density(gsq, p - dp, reg).rho) / (2 * dp)
    np.testing.assert_allclose(d.d_gamma_sq, fd_g, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(d.d_pressure[2:], fd_p[2:], rtol=1e-5)
    if floor == 0.0:  # unconfined: the floor Phi(I_max), constant
        assert np.all(d.d_pressure[:2] == 0.0) and np.all(d.d_gamma_sq[:2] == 0.0)
    else:  # p_eff > 0 everywhere: smooth through p = 0
        np.testing.assert_allclose(d.d_pressure[:2], fd_p[:2], rtol=1e-5)
    zeta, h_p = m.bulk_viscosity(gsq, p, reg), 1e-6 * np.maximum(np.abs(p), 1.0)
    fd_zeta = (m.bulk_viscosity(gsq, p + h_p, reg).eta - m.bulk_viscosity(gsq, p - h_p, reg).eta) / (2 * h_p)
    np.testing.assert_allclose(zeta.d_pressure[2:], fd_zeta[2:], rtol=1e-5)


@pytest.mark.parametrize("kwargs, name", [
    (dict(phi_slope=0.4), "phi_slope"),  # 0.4 * I_max 2 > phi_max: negative Phi below the cap
    (dict(phi_slope=-0.1), "phi_slope"),
    (dict(I_phi=0.0), "I_phi"),
    (dict(I_phi=1.0, phi_slope=0.1), "exactly one"),
    (dict(), "exactly one"),
    (dict(I_phi=1.0, phi_max=1.2), "phi_max"),
    (dict(I_phi=1.0, I_max=0.0), "I_max"),
    (dict(I_phi=1.0, mu_2=0.2), "mu_2"),
    (dict(I_phi=1.0, bulk_friction=-1.0), "bulk_friction"),
])
def test_bad_dilatant_parameters_raise_naming_the_parameter(kwargs, name):
    base = {**GLASS, "phi_max": 0.6, **kwargs}
    with pytest.raises(ValueError, match=name):
        MuPhiI(**base)


def test_case_file_table_builds_the_dilatant_law_and_round_trips():
    spec = {"law": "mu_phi_of_I", **GLASS, "phi_max": 0.59, "phi_slope": 0.25}
    m = material_from_dict(spec)
    assert isinstance(m, MuPhiI) and m.dilatancy == "linear" and m.phi_floor == pytest.approx(0.09)
    assert material_from_dict(m.parameters()) == m
    with pytest.raises(ValueError, match="mu_phi_of_I"):
        material_from_dict({"law": "mu_phi_of_I", **GLASS, "phi_max": 0.59, "I_phi": 1.0, "a": 2})


# ------------------------------------------------------------------ discrete problem


@pytest.mark.parametrize("stabilization", [0.0, 2.5], ids=["galerkin", "pressure_jumps"])
@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
def test_dilatant_jacobian_matches_finite_difference_of_residual(axisymmetric, stabilization):
    material = MuPhiI(**{**GLASS, "grain_diameter": 3e-3}, phi_max=0.6, I_phi=0.8, bulk_friction=1.0)
    bcs = {WALL: CoulombFriction(0.3, slip_velocity=0.01), OUTLET: TractionFree(), TOP: Surcharge(50.0)}
    problem = FlowProblem(box(3), material, bcs, SolverOptions(axisymmetric=axisymmetric,
                                                               pressure_jump_stabilization=stabilization))
    assert (problem.pressure_jumps is not None) == (stabilization > 0)
    reg = dataclasses.replace(material.default_regularization(), epsilon=0.5)
    rng = np.random.default_rng(1)
    n_u, n_p = problem.n_u, problem.n_p
    x = np.concatenate([rng.normal(scale=0.05, size=n_u), 100.0 + rng.normal(scale=80.0, size=n_p)])
    _, jac = problem.linearize(x, reg, 1.0, newton=True)
    for direction in (np.concatenate([rng.normal(scale=0.05, size=n_u), np.zeros(n_p)]),
                      np.concatenate([np.zeros(n_u), rng.normal(scale=80.0, size=n_p)])):
        fd = residual_difference(problem, x, direction, reg)
        exact = jac @ direction
        for rows in (slice(0, n_u), slice(n_u, None)):  # momentum and continuity rows
            assert np.linalg.norm(fd[rows] - exact[rows]) < 1e-6 * np.linalg.norm(exact[rows])
    # the density's pressure derivative is in the continuity rows: a (p, p) block exists
    assert abs(jac[n_u:, n_u:]).max() > 0


THETA = math.radians(25.0)
G, H = 9.81, 0.02


def layer(phi, ny=40):
    """The inclined layer of test_flow_exact's Bagnold test, ends at the hydrostatic pressure
    of the solid fraction ``phi``."""
    mesh = MeshTri.init_tensor(np.linspace(0, 0.004, 3), np.linspace(0, H, ny + 1)).with_defaults()
    rho = phi * GLASS["particle_density"]

    def hydrostatic(x):
        return rho * G * math.cos(THETA) * (H - x[1])

    bcs = {"bottom": NoSlip(), "top": TractionFree(), "left": ParallelFlow(hydrostatic),
           "right": ParallelFlow(hydrostatic)}
    return mesh, bcs


LAYER_OPTIONS = SolverOptions(gravity=G, gravity_direction=(math.sin(THETA), -math.cos(THETA)))


def velocity_x(result):
    return result.velocity[result.velocity_basis.nodal_dofs[0]]


def test_constant_solid_fraction_reproduces_the_incompressible_mu_of_i_solution():
    # Phi = phi_max: no dilatancy; the raw law (p+, no bulk stress) is MuI's (the floor p0
    # would confine the layer's free surface, where MuI has p+)
    material = MuPhiI(**GLASS, phi_max=0.6, phi_slope=0.0, pressure_floor=0.0, bulk_friction=0.0)
    mesh, bcs = layer(0.6)
    reference = solve_steady(mesh, MuI(**GLASS, solid_fraction=0.6), bcs, LAYER_OPTIONS)
    result = solve_steady(mesh, material, bcs, LAYER_OPTIONS)
    u_ref = velocity_x(reference)
    # the deviatoric stress differs only by the discrete div u (Taylor–Hood is weakly div-free)
    assert np.max(np.abs(velocity_x(result) - u_ref)) < 1e-3 * u_ref.max()
    assert np.max(np.abs(result.pressure - reference.pressure)) < 1e-4 * reference.pressure.max()


def dilatant_layer(options=LAYER_OPTIONS):
    """The dilatant layer solved from the incompressible Bagnold state at the analytic density
    (the inclined layer's ParallelFlow ends fix the pressure, so the constant-density start of
    the dilatancy path would be an inconsistent layer). The law is the raw one
    (``pressure_floor=0``, ``bulk_friction=0``; with the bulk stress this layer's Newton falls back to
    pseudo-time steps, which diverge): the analytic layer has a uniform Phi(I_theta) up to its free surface,
    where p -> 0; with the default floor p0 the density of the top p < 5 p0 (a fifth of this
    layer) is that of p_eff, and the ends' hydrostatic pressure of a uniform Phi no longer holds."""
    material = MuPhiI(**GLASS, phi_max=0.6, phi_slope=0.4, I_max=1.0, pressure_floor=0.0,
                      bulk_friction=0.0)
    mu = math.tan(THETA)
    inertial = material.I_0 * (mu - material.mu_s) / (material.mu_2 - mu)  # mu(I) = tan(theta)
    phi = 0.6 - 0.4 * inertial  # Phi(I) linear, uniform in depth
    mesh, bcs = layer(phi)
    start = solve_steady(mesh, MuI(**GLASS, solid_fraction=phi), bcs, LAYER_OPTIONS)
    result = solve_steady(mesh, material, bcs, options, initial=(start.velocity, start.pressure))
    return result, inertial, phi


def test_dilatant_bagnold_layer_has_the_uniform_solid_fraction_of_mu_of_i_equal_tan_theta():
    result, _, phi = dilatant_layer()
    q = post.quadrature_fields(result)
    below_surface = q["z"] < H - 0.05 * H  # the top 5 %: p -> 0, regularized I
    assert np.max(np.abs(q["solid_fraction"][below_surface] - phi)) < 0.02 * phi
    assert phi < 0.6 - 0.05  # the dilation is more than the tolerance


@pytest.mark.xfail(strict=True, reason="measured 3.0 % (2 % required): the discrete shear rate is "
                   "uniformly ~3 % low (tau/p = 0.4646 against tan 25° = 0.4663, the layer's "
                   "stresses 0.7-1.2 % below its weight) and 7.3 % with 4 elements along the "
                   "layer instead of 2: the flat mu(I) and the density feedback amplify the ends' "
                   "discretization error; not resolved")
def test_dilatant_bagnold_velocity_profile_matches_within_two_percent():
    check_bagnold_velocity(LAYER_OPTIONS)


def test_stabilized_dilatant_bagnold_velocity_profile_matches_within_two_percent():
    """With the pressure-jump stabilization (hopperfem.stabilization, gamma 2.5) the layer's
    velocity is within 2 % of Bagnold's profile (measured 0.23 %; 3.0 % without it)."""
    check_bagnold_velocity(dataclasses.replace(LAYER_OPTIONS, pressure_jump_stabilization=2.5))


def check_bagnold_velocity(options):
    result, inertial, phi = dilatant_layer(options)
    z = result.mesh.p[1]
    prefactor = 2.0 / 3.0 * inertial / GLASS["grain_diameter"] * math.sqrt(phi * G * math.cos(THETA))
    exact = prefactor * (H**1.5 - (H - z) ** 1.5)
    assert np.max(np.abs(velocity_x(result) - exact)) < 0.02 * exact.max()


# ------------------------------------------------------------------ manufactured solutions

MMS_MATERIAL = MuPhiI(0.38, 0.64, 0.279, grain_diameter=0.1, particle_density=1.0, phi_max=0.6,
                      I_phi=0.5, bulk_friction=1.0)
MMS_REG = dataclasses.replace(MMS_MATERIAL.default_regularization(1.0), epsilon=1.0)
GRAVITY = (0.0, -1.0)


def mms_state(fields, axisymmetric, x):
    """Velocity, gradient, density and stress 4-vector of the exact fields through the law."""
    u, g, p = fields(x)
    d = kinematics.strain(g, u, x, axisymmetric)
    dev = kinematics.deviator(d)
    gsq = kinematics.shear_rate_squared(dev)
    eta = MMS_MATERIAL.viscosity(gsq, p, MMS_REG).eta
    zeta = MMS_MATERIAL.bulk_viscosity(gsq, p, MMS_REG).eta  # the optional bulk stress, on here
    rho = MMS_MATERIAL.density(gsq, p, MMS_REG).rho
    # sigma = -p I + 2 eta D' + zeta (tr D) I
    return u, g, rho, kinematics.stress(dev, p - zeta * kinematics.trace(d), eta)


def mms_momentum_source(fields, axisymmetric):
    def stress(y):
        return list(mms_state(fields, axisymmetric, y)[3])

    def f(x):
        u, g, rho, s = mms_state(fields, axisymmetric, x)
        XX, ZZ, TT, XZ = kinematics.XX, kinematics.ZZ, kinematics.TT, kinematics.XZ
        ds_dx, ds_dy = central_difference(stress, x, 0), central_difference(stress, x, 1)
        div = np.array([ds_dx[XX] + ds_dy[XZ], ds_dx[XZ] + ds_dy[ZZ]])
        if axisymmetric:
            div = div + np.array([(s[XX] - s[TT]) / x[0], s[XZ] / x[0]])
        conv = np.einsum("j...,ij...->i...", u, g)
        return rho * conv - div - rho * np.array(GRAVITY)[:, None, None]
    return f


def mms_mass_source(fields, axisymmetric):
    def flux(y):
        u, _, rho, _ = mms_state(fields, axisymmetric, y)
        return list(rho * u)

    def s(x):
        value = central_difference(flux, x, 0)[0] + central_difference(flux, x, 1)[1]
        if axisymmetric:
            u, _, rho, _ = mms_state(fields, axisymmetric, x)
            value = value + rho * u[0] / x[0]
        return value
    return s


def mms_traction(fields, axisymmetric):
    def t(x, n):
        return kinematics.traction(mms_state(fields, axisymmetric, x)[3], n)
    return t


def mms_run(axisymmetric, n, radius=math.pi / 2):
    """Errors on a perturbed n x n mesh of the unit square (plane) or of ``[0, radius] x [0, 1]``
    (axisymmetric; ``radius = pi / 2``, where ``u_r = r cos r pi cos(pi z)`` vanishes: like the
    plane fields, no flux through any boundary). The plane case is solved as a user would (the
    dilatancy path); the axisymmetric one by Newton from the exact fields' interpolant: the
    path's constant-density start, with the mass source of the variable density, has no
    steady state there (its pseudo-time stage does not converge in 300 steps, measured)."""
    fields = axi_fields if axisymmetric else plane_fields
    mesh = MeshTri.init_tensor(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1)).with_defaults()
    rng = np.random.default_rng(n)
    interior = np.setdiff1d(np.arange(mesh.p.shape[1]), mesh.boundary_nodes())
    points = mesh.p.copy()
    if axisymmetric:
        points[0] *= radius
    points[:, interior] += rng.uniform(-0.2, 0.2, size=(2, interior.size)) / n
    mesh = MeshTri(points, mesh.t).with_boundaries(
        {name: mesh.boundaries[name] for name in ("left", "right", "top", "bottom")})

    def exact_velocity(x):
        return fields(x)[0]

    bcs = {"bottom": Velocity(exact_velocity), "right": Velocity(exact_velocity),
           "top": Traction(mms_traction(fields, axisymmetric)),
           "left": Symmetry() if axisymmetric else Velocity(exact_velocity)}
    options = SolverOptions(axisymmetric=axisymmetric, gravity=1.0, gravity_direction=GRAVITY,
                            epsilon=MMS_REG.epsilon, epsilon_steps=1, rtol=1e-11)
    initial = None
    if axisymmetric:
        from skfem import Basis, ElementTriP2, ElementVector
        ub = Basis(mesh, ElementVector(ElementTriP2()), intorder=options.intorder)
        u0 = np.empty(ub.N)
        u0[0::2], u0[1::2] = fields(ub.doflocs[:, 0::2])[0]
        initial = (u0, fields(mesh.p)[2])
    result = solve_steady(mesh, MMS_MATERIAL, bcs, options,
                          body_force=mms_momentum_source(fields, axisymmetric),
                          mass_source=mms_mass_source(fields, axisymmetric), initial=initial)
    return errors(result, fields, axisymmetric)


def fitted_rates(axisymmetric, sizes, **kw):
    errs = np.array([mms_run(axisymmetric, n, **kw) for n in sizes])
    rates = [-np.polyfit(np.log(sizes), np.log(errs[:, k]), 1)[0] for k in range(3)]
    print("errors", errs, "rates", rates)
    return rates


@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
def test_taylor_hood_rates_with_a_variable_density(axisymmetric):
    # measured: plane 2.88, 1.94, 2.14; axisymmetric 2.81, 1.96, 1.97 (density 0.37-0.6 rho_s)
    rates = fitted_rates(axisymmetric, np.array([4, 8, 16]))
    assert rates[0] == pytest.approx(3.0, abs=0.35)
    assert rates[1] == pytest.approx(2.0, abs=0.3)
    assert rates[2] == pytest.approx(2.0, abs=0.35)


@pytest.mark.xfail(strict=True, reason=(
    "measured (axisymmetric on [0, 1] x [0, 1], u_r(r = 1) != 0: a flux through a Velocity "
    "boundary, where the continuity's outflow term takes the density of the one-sided velocity "
    "gradient; Newton from the exact interpolant): 4x4 does not converge, 8 / 16 converge with "
    "u L2 8.3e-3 / 7.8e-3, p L2 4.2e-2 / 4.1e-2 (no convergence); the continuity residual of the "
    "exact interpolant decays as h^3 at the r = 1 nodes against h^4 inside; not resolved"))
def test_taylor_hood_rates_with_a_flux_through_a_velocity_boundary():
    rates = fitted_rates(True, np.array([4, 8, 16]), radius=1.0)
    assert rates[0] == pytest.approx(3.0, abs=0.35)
    assert rates[1] == pytest.approx(2.0, abs=0.3)
    assert rates[2] == pytest.approx(2.0, abs=0.35)


FINE_MESHES_DEGRADE = pytest.mark.xfail(strict=True, reason=(
    "measured on 16/32/64: plane rates 2.07 / 1.19 / 0.89, axisymmetric 2.38 / 1.46 / 1.28 (the "
    "64 mesh: errors concentrated at a corner where the velocity vanishes, axisymmetric p error "
    "0.030 at (pi / 2, 0) against 0.012 on 32); not resolved"))


@pytest.mark.slow
@FINE_MESHES_DEGRADE
@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
def test_taylor_hood_rates_with_a_variable_density_fine(axisymmetric):
    rates = fitted_rates(axisymmetric, np.array([16, 32, 64]))
    assert rates[0] == pytest.approx(3.0, abs=0.25)
    assert rates[1] == pytest.approx(2.0, abs=0.2)
    assert rates[2] == pytest.approx(2.0, abs=0.3)


# ------------------------------------------------------------------ outputs


def test_discharge_with_the_local_density_equals_the_inflow_and_the_solid_fraction_is_exported(tmp_path):
    result, _, phi = dilatant_layer()
    outflow = post.discharge_rate(result, "right")
    net = sum(post.discharge_rate(result, name) for name in ("left", "right", "top", "bottom"))
    assert outflow > 0 and abs(net) < 1e-8 * outflow  # mass is conserved with the local density
    # the mass flux carries the dilated density rho_s Phi(I), not the static rho_s phi_max
    profile = post.velocity_profile(result, (0.004, 0.0), (0.004, H), n_points=401)
    volume_flux = np.trapezoid(profile["velocity"][:, 0], profile["distance"])
    assert outflow / volume_flux == pytest.approx(2500.0 * phi, rel=0.01)
    vf = post.vertex_fields(result)
    assert np.all(vf["solid_fraction"] <= 0.6 + 1e-9)
    assert np.median(vf["solid_fraction"]) == pytest.approx(phi, rel=0.01)
    import meshio
    written = meshio.read(post.export_fields(result, tmp_path / "fields.vtu"))
    assert "solid_fraction" in written.point_data and "density" in written.point_data
    assert post.plot_fields(result, tmp_path / "fields.png").stat().st_size > 0


def small_wedge():
    from hopperfem.geometry import MeshOptions, WedgeHopper
    return WedgeHopper(30.0, 0.02, 0.06, 0.03, 0.012).mesh(
        MeshOptions(element_size=0.008, outlet_element_size=0.004))


def test_dilatant_wedge_discharges_less_than_the_incompressible_one_and_dilates_at_the_outlet():
    from hopperfem.flow import hopper_conditions
    mesh, bcs = small_wedge(), hopper_conditions(0.3)
    material = MuPhiI(**{**GLASS, "grain_diameter": 3e-3}, phi_max=0.6, I_phi=5.0)  # mild
    result = solve_steady(mesh, material, bcs, SolverOptions())
    incompressible = solve_steady(mesh, material.mu_law, bcs, SolverOptions())
    net = sum(post.discharge_rate(result, name) for name in mesh.boundaries)
    assert abs(net) < 1e-8 * result.discharge_rate
    # the walls carry a small flux of the local density (no-penetration holds in the mean)
    assert result.discharge_rate == pytest.approx(-post.discharge_rate(result, TOP), rel=1e-4)
    # measured 13.39 against 18.87 kg/(m s): the dilated outlet region carries less mass
    assert result.discharge_rate < 0.75 * incompressible.discharge_rate
    vf = post.vertex_fields(result)
    outlet = np.unique(mesh.facets[:, mesh.boundaries[OUTLET]])
    # measured 0.496-0.527 on the outlet (the floor p0 confines it: 0.43 without)
    assert np.max(vf["solid_fraction"][outlet]) < 0.55 < 0.59 < np.max(vf["solid_fraction"])


CALIBRATED = dict(mu_s=0.398, mu_2=2.778, I_0=6.153, grain_diameter=3e-3, particle_density=2500.0)
"""The DEM rheometer calibration (benchmarks/results/calibration.json): mu(I) and Phi(I)."""


def test_calibrated_dilatant_wedge_converges_conserves_mass_and_discharges_less_than_phi_max():
    from hopperfem.flow import hopper_conditions
    mesh, bcs = small_wedge(), hopper_conditions(0.288)
    material = MuPhiI(**CALIBRATED, phi_max=0.597, I_phi=2.92)
    result = solve_steady(mesh, material, bcs, SolverOptions())
    local = solve_steady(mesh, MuI(**CALIBRATED, solid_fraction=0.597), bcs, SolverOptions())
    assert result.converged and result.history[-1].relative_residual <= 1e-8
    # the fill enters through the free top: what leaves through the outlet came in there
    inflow = -post.discharge_rate(result, TOP)
    assert result.discharge_rate == pytest.approx(inflow, rel=1e-4)
    assert abs(sum(post.discharge_rate(result, name) for name in mesh.boundaries)) < 1e-8 * inflow
    # lower density at the outlet: less mass than the local law at phi_max
    q = post.quadrature_fields(result)
    outlet_phi = np.mean(q["solid_fraction"][q["z"] < 0.1 * 0.02])
    print("W", result.discharge_rate, local.discharge_rate, "outlet phi", outlet_phi)
    assert result.discharge_rate < 0.85 * local.discharge_rate
    assert outlet_phi < 0.9 * 0.597


def test_strongly_dilatant_wedge_reaches_a_steady_state():
    from hopperfem.flow import hopper_conditions
    material = MuPhiI(**{**GLASS, "grain_diameter": 3e-3}, phi_max=0.6, I_phi=1.0)
    result = solve_steady(small_wedge(), material, hopper_conditions(0.3), SolverOptions())
    assert result.converged and result.history[-1].relative_residual <= 1e-8
    assert 0.0 < result.discharge_rate == pytest.approx(-post.discharge_rate(result, TOP), rel=1e-4)


@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
def test_vectorized_dilatant_residual_equals_the_skfem_forms(axisymmetric):
    from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector, asm
    from hopperfem import forms
    ub = Basis(box(3), ElementVector(ElementTriP2()), intorder=4)
    pb = ub.with_element(ElementTriP1())
    rng = np.random.default_rng(0)
    u, p = rng.normal(size=ub.N), rng.normal(size=pb.N)
    eta, rho, zeta = (rng.uniform(1, 2, ub.dx.shape) for _ in range(3))
    fast = forms.VectorizedAssembler(ub, pb, axisymmetric, dilatant=True)
    r_u, r_p = fast.dilatant_residual(u, p, eta, rho, 0.7, (0.3, -1.0), zeta=zeta)
    kw = dict(uk=ub.interpolate(u), pk=pb.interpolate(p), eta=eta, rho=rho, zeta=zeta, inertia=0.7,
              gx=0.3, gy=-1.0)
    r_u_ref = asm(forms.dilatant_momentum_residual(axisymmetric), ub, **kw)
    r_p_ref = asm(forms.dilatant_continuity_residual(axisymmetric), pb, uk=kw["uk"], rho=rho)
    assert np.abs(r_u - r_u_ref).max() < 1e-10 * np.abs(r_u_ref).max()
    assert np.abs(r_p - r_p_ref).max() < 1e-10 * np.abs(r_p_ref).max()

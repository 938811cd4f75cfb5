"""Conservation and exactness of the coarse-grained fields on synthetic configurations."""

import numpy as np
import pytest

from _averaging_synthetic import RHO_S, cubic_lattice, grid, random_cloud
from dem.averaging import Axisymmetric, Kernel, DepthAveraged, coarse_grain
from dem.snapshot import Snapshot

D = 0.002  # particle diameter [m]


@pytest.mark.parametrize("name", ["gaussian", "lucy", "heaviside"])
def test_integrated_density_equals_total_mass_open_cloud(name):
    snap = random_cloud(300, [0, 0, 0], [0.02, 0.02, 0.02], radius=D / 2, seed=1, contacts=False)
    k = Kernel(name, D)
    c = k.cutoff * 1.02
    pts, dv = grid(np.full(3, -c), np.full(3, 0.02 + c), 60)
    res = coarse_grain(snap, pts, "cartesian", k, fields=("density", "momentum"), outside="nan")
    m = snap.mass.sum()
    assert np.nansum(res.fields["density"]) * dv / m == pytest.approx(1.0, abs=5e-3)
    p_total = np.nansum(res.fields["momentum"], axis=0) * dv
    p_exact = (snap.mass[:, None] * snap.v).sum(axis=0)
    assert np.allclose(p_total, p_exact, atol=5e-3 * np.abs(snap.mass[:, None] * snap.v).sum(axis=0).max())


def test_integrated_density_equals_total_mass_periodic_box():
    """Periodic in all directions: the grid tiles the box exactly, ghosts carry the images."""
    L = 0.016
    snap = random_cloud(400, [0, 0, 0], [L, L, L], radius=D / 2, seed=2, contacts=False,
                        periodic=(True, True, True))
    pts, dv = grid(np.zeros(3), np.full(3, L), 24)
    res = coarse_grain(snap, pts, "cartesian", Kernel("gaussian", D), fields=("density",))
    assert res.fields["density"].sum() * dv / snap.mass.sum() == pytest.approx(1.0, abs=1e-4)


def test_integrated_density_equals_total_mass_plane_and_axisymmetric():
    snap = random_cloud(300, [-0.01, 0, -0.01], [0.01, 0.008, 0.01], radius=D / 2, seed=3,
                        contacts=False)
    k = Kernel("gaussian", D)
    c = k.cutoff * 1.02
    pts, da = grid(np.array([-0.01 - c, -0.01 - c]), np.array([0.01 + c, 0.01 + c]), 150)
    res = coarse_grain(snap, pts, DepthAveraged(depth=0.008), k, fields=("density",), outside="nan")
    assert np.nansum(res.fields["density"]) * da * 0.008 / snap.mass.sum() == pytest.approx(1, abs=2e-3)
    rmax = np.hypot(0.01, 0.01) + c
    pts, da = grid(np.array([0.0, -0.01 - c]), np.array([rmax, 0.01 + c]), 200)
    res = coarse_grain(snap, pts, "axisymmetric", k, fields=("density",), outside="nan")
    total = np.nansum(res.fields["density"] * 2 * np.pi * pts[:, 0]) * da
    assert total / snap.mass.sum() == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("name,width,tol_point,tol_mean", [
    ("gaussian", D, 1e-2, 1e-3), ("lucy", D, 1e-3, 2e-4),
    ("gaussian", D / 2, 0.1, 1e-2), ("heaviside", 2 * D, 0.05, 5e-3)])
def test_cubic_lattice_gives_exact_bulk_density_and_solid_fraction(name, width, tol_point, tol_mean):
    """Simple cubic lattice of touching spheres: ρ_b = ρ_s π/6, φ = π/6 away from the edges.

    Point values oscillate with the lattice period (amplitude depends on kernel and w/d, see
    docs/averaging.md); their mean over random points converges to the exact bulk value.
    """
    n_side = 16
    snap = cubic_lattice(n_side, D, D / 2, velocity=(0.1, 0.0, -0.2))
    k = Kernel(name, width)
    edge = k.cutoff + D
    hi = (n_side - 1) * D
    rng = np.random.default_rng(4)
    pts = edge + (hi - 2 * edge) * rng.random((200, 3))
    res = coarse_grain(snap, pts, "cartesian", k, fields=("density", "solid_fraction", "velocity"))
    phi = res.fields["solid_fraction"]
    assert np.allclose(phi, np.pi / 6, rtol=tol_point)
    assert phi.mean() == pytest.approx(np.pi / 6, rel=tol_mean)
    assert np.allclose(res.fields["density"], RHO_S * phi, rtol=1e-12)
    assert np.allclose(res.fields["velocity"], [0.1, 0.0, -0.2], atol=1e-12)


def _contact_total(snap):
    fb = np.einsum("ci,cj->ij", snap.force, snap.branch)
    if snap.has_wall_contacts:
        fb_w = np.einsum("ci,cj->ij", snap.wall_force, snap.x[snap.wall_i] - snap.wall_point)
    else:
        fb_w = np.zeros((3, 3))
    return fb, fb_w


def test_integrated_contact_stress_equals_sum_of_force_branch_products():
    """∫ σ_c dV = Σ f ⊗ b and ∫ σ_w dV = Σ f_k ⊗ (x_i − c_k): the built-in total check."""
    L = 0.014
    snap = random_cloud(500, [0, 0, 0], [L, L, L], radius=D / 2, seed=5,
                        walls=[(2, 0.0), (0, L)])
    assert len(snap.force) > 100 and len(snap.wall_i) > 10
    k = Kernel("gaussian", D)
    c = k.cutoff * 1.02
    pts, dv = grid(np.full(3, -c - D), np.full(3, L + c + D), 36)
    res = coarse_grain(snap, pts, "cartesian", k, fields=("contact_stress", "wall_contact_stress",
                                                           "wall_traction"), outside="nan")
    fb, fb_w = _contact_total(snap)
    tot = np.nansum(res.fields["contact_stress"], axis=0) * dv
    tot_w = np.nansum(res.fields["wall_contact_stress"], axis=0) * dv
    assert np.allclose(tot, fb, atol=5e-3 * np.abs(fb).max())
    assert np.allclose(tot_w, fb_w, atol=5e-3 * np.abs(fb_w).max())
    t_w = np.nansum(res.fields["wall_traction"], axis=0) * dv
    assert np.allclose(t_w, snap.wall_force.sum(axis=0), atol=5e-3 * np.abs(snap.wall_force).sum())


def test_integrated_contact_stress_periodic_contacts_crossing_the_box():
    L = 0.012
    snap = random_cloud(400, [0, 0, 0], [L, L, L], radius=D / 2, seed=6,
                        periodic=(True, True, True))
    crossing = np.abs(snap.x[snap.pair_i] - snap.x[snap.pair_j]).max(axis=1) > 0.5 * L
    assert crossing.sum() > 5
    pts, dv = grid(np.zeros(3), np.full(3, L), 24)
    res = coarse_grain(snap, pts, "cartesian", Kernel("lucy", D / 2), fields=("contact_stress",))
    fb, _ = _contact_total(snap)
    assert np.allclose(res.fields["contact_stress"].sum(axis=0) * dv, fb, atol=1e-6 * np.abs(fb).max())


def _net_contact_force(snap):
    F = np.zeros_like(snap.x)
    np.add.at(F, snap.pair_i, snap.force)
    np.add.at(F, snap.pair_j, -snap.force)
    if snap.has_wall_contacts:
        np.add.at(F, snap.wall_i, snap.wall_force)
    return F


def _force_density_oracle(snap, pts, coords, k):
    """Σ_i F_i ψ(x_i): the momentum field of a copy whose velocities are F_i / m_i."""
    F = _net_contact_force(snap)
    proxy = Snapshot(0.0, snap.x, F / snap.mass[:, None], snap.radius, snap.mass,
                     box_lo=snap.box_lo, box_hi=snap.box_hi, periodic=snap.periodic)
    return coarse_grain(proxy, pts, coords, k, fields=("momentum",), outside="nan").fields["momentum"]


def _stress_and_traction(snap, pts, coords, k):
    r = coarse_grain(snap, pts, coords, k, fields=("contact_stress", "wall_contact_stress",
                                                   "wall_traction"), outside="nan")
    return r.fields["contact_stress"] + r.fields["wall_contact_stress"], r.fields["wall_traction"]


def test_divergence_of_contact_stress_is_minus_contact_force_density_cartesian():
    """−∇·σ + t_w = Σ_i F_i φ(r − x_i) for ANY network (line-integral identity), by FD."""
    L = 0.014
    snap = random_cloud(500, [0, 0, 0], [L, L, L], radius=D / 2, seed=7, walls=[(2, 0.0)])
    k = Kernel("lucy", D)
    rng = np.random.default_rng(8)
    pts = rng.random((40, 3)) * L
    pts[:5, 2] = rng.random(5) * 0.5 * D  # some points right at the wall
    h = 0.02 * D
    div = np.zeros((len(pts), 3))
    for b in range(3):
        e = np.zeros(3)
        e[b] = h
        sp, _ = _stress_and_traction(snap, pts + e, "cartesian", k)
        sm, _ = _stress_and_traction(snap, pts - e, "cartesian", k)
        div += (sp[:, :, b] - sm[:, :, b]) / (2 * h)
    _, tw = _stress_and_traction(snap, pts, "cartesian", k)
    lhs = -div + tw
    rhs = _force_density_oracle(snap, pts, "cartesian", k)
    scale = np.abs(rhs).max()
    assert np.abs(lhs - rhs).max() < 3e-3 * scale


def test_divergence_identity_plane_and_axisymmetric():
    L = 0.014
    snap = random_cloud(500, [-L / 2, -L / 2, 0], [L / 2, L / 2, L], radius=D / 2, seed=9,
                        walls=[(2, 0.0)])
    k = Kernel("lucy", D)
    h = 0.02 * D
    rng = np.random.default_rng(10)
    # plane: (x, z)
    pts = np.column_stack([rng.uniform(-L / 2, L / 2, 30), rng.uniform(0, L, 30)])
    plane = DepthAveraged(depth=L)
    div = np.zeros((len(pts), 3))
    for b, col in ((0, 0), (2, 1)):
        e = np.zeros(2)
        e[col] = h
        sp, _ = _stress_and_traction(snap, pts + e, plane, k)
        sm, _ = _stress_and_traction(snap, pts - e, plane, k)
        div += (sp[:, :, b] - sm[:, :, b]) / (2 * h)
    _, tw = _stress_and_traction(snap, pts, plane, k)
    rhs = _force_density_oracle(snap, pts, plane, k)
    assert np.abs(-div + tw - rhs).max() < 3e-3 * np.abs(rhs).max()
    # axisymmetric: (r, z), r away from the axis by more than h
    pts = np.column_stack([rng.uniform(0.1 * D, L / 2, 30), rng.uniform(0, L, 30)])
    axi = Axisymmetric()
    er = np.array([h, 0.0])
    ez = np.array([0.0, h])
    s0, tw = _stress_and_traction(snap, pts, axi, k)
    srp, _ = _stress_and_traction(snap, pts + er, axi, k)
    srm, _ = _stress_and_traction(snap, pts - er, axi, k)
    szp, _ = _stress_and_traction(snap, pts + ez, axi, k)
    szm, _ = _stress_and_traction(snap, pts - ez, axi, k)
    dr = (srp - srm) / (2 * h)
    dz = (szp - szm) / (2 * h)
    r = pts[:, 0]
    div_r = dr[:, 0, 0] + dz[:, 0, 2] + (s0[:, 0, 0] - s0[:, 1, 1]) / r
    div_z = dr[:, 2, 0] + dz[:, 2, 2] + s0[:, 2, 0] / r
    rhs = _force_density_oracle(snap, pts, axi, k)
    scale = np.abs(rhs).max()
    assert np.abs(-div_r + tw[:, 0] - rhs[:, 0]).max() < 3e-3 * scale
    assert np.abs(-div_z + tw[:, 2] - rhs[:, 2]).max() < 3e-3 * scale


def test_kinetic_stress_and_temperature_of_a_thermal_cloud():
    """Velocities N(U, s²) i.i.d.: V → U, kinetic stress → ρ s² I, T → s² (statistically)."""
    rng = np.random.default_rng(11)
    n = 20000
    L = 0.04
    x = rng.random((n, 3)) * L
    s_v, U = 0.3, np.array([1.0, -0.5, 0.2])
    v = U + s_v * rng.normal(size=(n, 3))
    r = np.full(n, D / 2)
    m = RHO_S * 4 / 3 * np.pi * r**3
    snap = Snapshot(0.0, x, v, r, m, box_lo=np.zeros(3), box_hi=np.full(3, L),
                    periodic=np.ones(3, bool))
    pts, _ = grid(np.zeros(3), np.full(3, L), 4)
    res = coarse_grain(snap, pts, "cartesian", Kernel("gaussian", 2 * D),
                       fields=("density", "velocity", "kinetic_stress", "granular_temperature"))
    assert np.allclose(res.fields["velocity"].mean(axis=0), U, atol=0.02)
    assert res.fields["granular_temperature"].mean() == pytest.approx(s_v**2, rel=0.05)
    kin = res.fields["kinetic_stress"].mean(axis=0) / res.fields["density"].mean()
    assert np.allclose(kin, s_v**2 * np.eye(3), atol=0.1 * s_v**2)


def test_batch_means_error_matches_scatter_of_repeated_experiments():
    """Estimated standard error of V̄ ≈ the actual scatter of V̄ over independent repeats."""
    rng = np.random.default_rng(12)
    n, L = 400, 0.02
    x = rng.random((n, 3)) * L
    r = np.full(n, D / 2)
    m = RHO_S * 4 / 3 * np.pi * r**3
    pts, _ = grid(np.full(3, 0.25 * L), np.full(3, 0.75 * L), 3)
    means, errs = [], []
    for rep in range(20):
        snaps = [Snapshot(float(t), x, 0.1 * rng.normal(size=(n, 3)), r, m) for t in range(20)]
        res = coarse_grain(snaps, pts, "cartesian", Kernel("gaussian", D),
                           fields=("velocity",), n_batches=10)
        means.append(res.fields["velocity"])
        errs.append(res.errors["velocity"])
    scatter = np.std(np.array(means), axis=0, ddof=1)
    estimate = np.mean(np.array(errs), axis=0)
    ratio = estimate.mean() / scatter.mean()
    assert 0.8 < ratio < 1.2


def test_strain_rate_of_a_linear_shear_flow_is_exact():
    """v = (γ̇ z, 0, 0) on a cubic lattice: L_xz = γ̇, all else 0, |γ̇| = γ̇.

    The lattice makes the kernel-weighted centre of mass sit at the point up to the lattice
    oscillation (measured 1e-4 for Lucy at w = 1.5 d, 4e-3 at w = d), so the gradient of the CG
    velocity is the imposed rate.
    """
    rate = 4.0
    snap = cubic_lattice(20, D, D / 2)
    snap.v[:, 0] = rate * snap.x[:, 2]
    rng = np.random.default_rng(13)
    pts = rng.uniform(8 * D, 11 * D, (10, 3))
    res = coarse_grain(snap, pts, "cartesian", Kernel("lucy", 1.5 * D),
                       fields=("velocity_gradient", "shear_rate"))
    Lg = res.fields["velocity_gradient"]
    assert np.allclose(Lg[:, 0, 2], rate, rtol=1e-3)
    Lg[:, 0, 2] = 0.0
    assert np.abs(Lg).max() < 1e-3 * rate
    assert np.allclose(res.fields["shear_rate"], rate, rtol=1e-3)


def test_strain_rate_of_radial_flow_in_axisymmetric_coordinates():
    """v = a (x, y, 0) on a lattice: V_r = a r, so D_rr = D_θθ = a (hoop term), also on the axis."""
    a = 3.0
    snap = cubic_lattice(20, D, D / 2, origin=(-9.5 * D, -9.5 * D, 0.0))
    snap.v[:, :2] = a * snap.x[:, :2]
    pts = np.column_stack([[0.0, 0.0005, 0.002, 0.006], np.full(4, 9.5 * D)])
    res = coarse_grain(snap, pts, "axisymmetric", Kernel("lucy", 1.5 * D), fields=("strain_rate",))
    Dm = res.fields["strain_rate"]
    assert np.allclose(Dm[:, 0, 0], a, rtol=2e-3)
    assert np.allclose(Dm[:, 1, 1], a, rtol=2e-3)
    assert np.abs(Dm[:, 2, 2]).max() < 2e-3 * a


@pytest.mark.parametrize("coords", ["cartesian", "plane", "axisymmetric"])
@pytest.mark.parametrize("name", ["gaussian", "lucy"])
def test_analytic_velocity_gradient_equals_finite_difference_of_the_cg_velocity(coords, name):
    """The kernel-gradient ∇V equals central differences of the CG velocity field.

    δ = w/100 for Lucy (C² kernel); δ = w/10⁴ for the Gaussian, whose kink at the cutoff puts
    kinks into the field. The plane kernel ψ(ρ²) is a linearly interpolated table (slope
    piecewise constant): 1e-3 there, 2e-4 elsewhere."""
    rng = np.random.default_rng(15)
    R = 0.01
    snap = random_cloud(600, [-R, -R, 0], [R, R, 2 * R], radius=D / 2, seed=16, contacts=False,
                        periodic=(False, coords == "plane", False))
    snap.v[:] = rng.normal(size=snap.v.shape)  # a rough field: the test is about the derivative
    k = Kernel(name, D)
    if coords == "cartesian":
        pts = rng.uniform([-0.5 * R, -0.5 * R, 0.5 * R], [0.5 * R, 0.5 * R, 1.5 * R], (8, 3))
        dirs = [(0, 0), (1, 1), (2, 2)]  # (point column, derivative direction)
    else:
        pts = np.column_stack([rng.uniform(0.1 * R if coords == "axisymmetric" else -0.5 * R,
                                           0.5 * R, 8), rng.uniform(0.5 * R, 1.5 * R, 8)])
        dirs = [(0, 0), (1, 2)]
    Lg = coarse_grain(snap, pts, coords, k, fields=("velocity_gradient",)).fields["velocity_gradient"]
    delta = (1e-4 if name == "gaussian" else 1e-2) * D
    tol = 1e-3 if (name == "gaussian" and coords == "plane") else 2e-4
    for col, b in dirs:
        e = np.zeros(pts.shape[1])
        e[col] = delta
        vp = coarse_grain(snap, pts + e, coords, k, fields=("velocity",)).fields["velocity"]
        vm = coarse_grain(snap, pts - e, coords, k, fields=("velocity",)).fields["velocity"]
        fd = (vp - vm) / (2 * delta)
        assert np.allclose(Lg[:, :, b], fd, rtol=tol, atol=tol * np.abs(fd).max()), (col, b)


def test_heaviside_velocity_gradient_uses_differences_of_the_binned_field():
    """Heaviside (sphere bins): central differences over h = w; linear shear on a lattice."""
    rate = 4.0
    snap = cubic_lattice(20, D, D / 2)
    snap.v[:, 0] = rate * snap.x[:, 2]
    pts = np.full((1, 3), 9.5 * D)
    res = coarse_grain(snap, pts, "cartesian", Kernel("heaviside", 2 * D), fields=("velocity_gradient",))
    assert res.fields["velocity_gradient"][0, 0, 2] == pytest.approx(rate, rel=1e-6)


@pytest.mark.parametrize("name", ["gaussian", "lucy", "heaviside"])
def test_wall_traction_integrates_to_total_wall_force_beyond_the_particles(name):
    """Traction reaches a cutoff beyond the wall, where the density is already zero: those points
    are not 'outside' and keep their values (regression: they were set to NaN)."""
    snap = random_cloud(200, [0, 0, 0], [0.01, 0.006, 0.01], radius=D / 2, seed=17,
                        periodic=(False, True, False), walls=[(2, 0.0)])
    k = Kernel(name, D / 2)
    c = k.cutoff
    pts, da = grid(np.array([-c, -1.05 * c]), np.array([0.01 + c, 1.05 * c]), (120, 60))
    res = coarse_grain(snap, pts, "plane", k, fields=("wall_traction", "density"), outside="nan")
    assert np.any(res.fields["density"] == 0.0)  # the grid reaches where no particle is
    total = np.nansum(res.fields["wall_traction"], axis=0) * da * 0.006
    assert np.allclose(total, snap.wall_force.sum(axis=0), atol=3e-3 * np.abs(snap.wall_force).sum())

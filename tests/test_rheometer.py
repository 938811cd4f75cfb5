"""DEM rheometer: named errors, the steady-state criterion, the barostat on a static packing, one
sheared point (coarse-grained stress against the cell virial), and (slow) pressure independence
and the published frictional-sphere values."""

import math

import numpy as np
import pytest

from dem.rheometer import (RheometerCell, RheometerError, ShearCell, ShearProtocol, autocorrelation_time,
                           flow_curve, mean_and_error, shear_rate_for, steadiness)


def test_bad_state_and_cell_get_named_errors():
    with pytest.raises(RheometerError, match="inertial_number"):
        shear_rate_for(0.0, 100.0, 3e-3, 2500.0)
    with pytest.raises(RheometerError, match="inertial_number"):
        shear_rate_for(-1e-3, 100.0, 3e-3, 2500.0)
    with pytest.raises(RheometerError, match="pressure"):
        shear_rate_for(0.1, 0.0, 3e-3, 2500.0)
    with pytest.raises(RheometerError, match="Lees–Edwards stencil"):
        ShearCell(length_x=3.0)
    with pytest.raises(RheometerError, match="n_particles"):
        ShearCell(n_particles=100)  # a dense cell only ~2 d high
    with pytest.raises(RheometerError, match="barostat_time"):
        ShearProtocol(barostat_time=1.0)
    with pytest.raises(RheometerError, match="pressure"):
        flow_curve([0.1], -5.0)


def test_shear_rate_sets_the_inertial_number():
    # I = gamma_dot d / sqrt(P / rho_s): 0.1 * sqrt(400 / 2500) / 3e-3
    assert shear_rate_for(0.1, 400.0, 3e-3, 2500.0) == pytest.approx(0.1 * 0.4 / 3e-3, rel=1e-12)


def test_steadiness_flags_a_trend_and_passes_noise():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 400)
    flat = 0.4 + 0.01 * rng.standard_normal(t.size)
    ok, tr = steadiness(t, {"mu": flat}, {"mu": 0.02}, {})
    assert ok and tr["mu"]["steady"]
    assert tr["mu"]["tau"] == pytest.approx(0.5, abs=0.3)  # white noise: τ_int = 1/2
    ramp = 0.4 + 0.1 * t + 0.002 * rng.standard_normal(t.size)  # +0.1 across the window
    ok, tr = steadiness(t, {"mu": ramp}, {"mu": 0.02}, {})
    assert not ok and tr["mu"]["change"] == pytest.approx(0.1, rel=0.05)
    # a relative tolerance: the energy may drift by 25 %
    e = 1.0 + 0.1 * t
    assert steadiness(t, {"energy": e}, {}, {"energy": 0.25})[0]
    # too few independent samples: white noise of 400 samples has 400 independent ones
    assert not steadiness(t, {"mu": flat}, {"mu": 0.02}, {}, {"mu": 1000.0})[0]


def ar1(rng, n, a, size=None):
    """AR(1) series x_k = a x_{k-1} + noise (stationary start): τ_int = (1 + a) / (2 (1 - a))."""
    shape = (size, n) if size else (n,)
    e = rng.standard_normal(shape)
    x = np.empty(shape)
    x[..., 0] = e[..., 0] / math.sqrt(1 - a * a)
    for k in range(1, n):
        x[..., k] = a * x[..., k - 1] + e[..., k]
    return x


def test_autocorrelation_time_of_an_ar1_series():
    rng = np.random.default_rng(1)
    a = 0.95
    exact = (1 + a) / (2 * (1 - a))  # 19.5 samples
    taus = [autocorrelation_time(ar1(rng, 20000, a)) for _ in range(4)]
    assert np.mean(taus) == pytest.approx(exact, rel=0.15)
    # a straight-line trend is removed before τ_int is estimated
    x = ar1(rng, 20000, a)
    assert autocorrelation_time(x + np.linspace(0, 50, x.size)) == pytest.approx(autocorrelation_time(x), rel=1e-6)


def test_correlated_errors_cover_the_truth_and_trends_are_not_false_alarms():
    """200 AR(1) series (τ_int = 19.5 samples, 2000 samples, zero mean, no trend): the mean lies
    within 2 errors in ~95 % of them and the trend test flags few; with the samples' correlation
    ignored (τ_int = 1/2) the error would be ~6 times too small and most series 'drift'."""
    rng = np.random.default_rng(2)
    xs = ar1(rng, 2000, 0.95, size=200)
    t = np.arange(2000.0)
    inside, flagged, naive_inside = 0, 0, 0
    for x in xs:
        m, err, tau = mean_and_error(x)
        inside += abs(m) <= 2 * err
        naive_inside += abs(m) <= 2 * np.std(x) / math.sqrt(x.size)
        flagged += not steadiness(t, {"x": x}, {}, {})[0]
    assert 0.88 <= inside / 200 <= 0.99
    assert naive_inside / 200 < 0.6  # the uncorrected error does not cover the truth
    assert flagged / 200 <= 0.06


def test_protocol_windows_in_strain_capped_in_inertial_times():
    pr = ShearProtocol(settle_strain=0.3, settle_inertial_times=20.0, settle_max_inertial_times=60.0,
                       window_strain=0.6, window_inertial_times=20.0, window_max_inertial_times=120.0)
    t_i = 2e-3
    # I = 0.1 (rate 0.1 / t_i): 0.6 strain = 6 t_i < the floor 20 t_i
    assert pr.window_time(0.1 / t_i, t_i) == pytest.approx(20 * t_i)
    # I = 0.01: 0.6 strain = 60 t_i (in strain); settle 0.3 strain = 30 t_i
    assert pr.window_time(0.01 / t_i, t_i) == pytest.approx(60 * t_i)
    assert pr.settle_time(0.01 / t_i, t_i) == pytest.approx(30 * t_i)
    # I = 0.001: 600 t_i in strain, capped at 120 t_i (settle 300 -> 60 t_i)
    assert pr.window_time(0.001 / t_i, t_i) == pytest.approx(120 * t_i)
    assert pr.settle_time(0.001 / t_i, t_i) == pytest.approx(60 * t_i)
    # no cap: the strain window
    assert ShearProtocol(window_max_inertial_times=None).window_time(0.001 / t_i, t_i) == pytest.approx(600 * t_i)
    with pytest.raises(RheometerError, match="max_window_factor"):
        ShearProtocol(max_window_factor=0.5)
    with pytest.raises(RheometerError, match="window_max_inertial_times"):
        ShearProtocol(window_max_inertial_times=-1.0)


def test_a_point_that_cannot_become_steady_is_extended_to_the_cap_and_flagged():
    """A criterion no run meets (100 000 independent samples of μ and φ): the window is extended
    in chunks until max_window_factor windows are recorded, then the point is flagged with the
    failing series named; a criterion met at once records one window."""
    base = dict(settle_strain=0.0, settle_inertial_times=2.0, compress_inertial_times=25.0, window_strain=0.0,
                window_inertial_times=2.0, barostat_time=15.0, n_snapshots=4, n_batches=3,
                extend_fraction=0.5, max_window_factor=2.0)
    rc = RheometerCell(ShearCell(), 400.0, ShearProtocol(**base, min_independent=1e5))
    pt = rc.measure(0.5)
    assert not pt.steady and not pt.trends["mu"]["steady"] and not pt.trends["phi"]["steady"]
    window_strain = 0.5 * 2.0  # I x window in t_i
    assert pt.recorded_strain == pytest.approx(2.0 * window_strain, rel=1e-6)
    assert pt.strain == pytest.approx(window_strain, rel=0.05)
    rc.protocol = ShearProtocol(**base, min_independent=0.0, mu_tolerance=10.0, phi_tolerance=10.0,
                                energy_tolerance=100.0)
    pt = rc.measure(0.5)
    assert pt.steady and pt.recorded_strain == pytest.approx(window_strain, rel=1e-6)


FAST = ShearProtocol(settle_strain=0.2, settle_inertial_times=30.0, compress_inertial_times=120.0,
                     window_strain=0.3, window_inertial_times=15.0, barostat_time=15.0, n_snapshots=6,
                     n_batches=3)


def test_barostat_brings_a_static_packing_to_the_imposed_pressure():
    """No shear: from the loose random start the barostat compresses the cell until the virial
    σ_zz equals P; after 4 relaxation times it is within 5 % of P (time-averaged over one more),
    and the packing is dense (φ > 0.55)."""
    P = 400.0
    rc = RheometerCell(ShearCell(n_particles=400), P, FAST)
    rc.run(4 * FAST.barostat_time * rc.t_i)
    rec = []
    rc.run(1 * FAST.barostat_time * rc.t_i, record=rec)
    szz = np.array([r[4] for r in rec])
    assert np.mean(szz) == pytest.approx(P, rel=0.05)
    assert rc.solid_fraction() > 0.55


def check_point_against_the_cell_virial(pt, P: float, inertial: float):
    """The bounds shared by the coarse-graining test and its reduced twin: μ of frictional spheres
    (0.3-0.7), φ dense, p within 25 % of P, the coarse-grained μ, φ, p against the cell virial
    (4 combined errors, at least 0.05 in μ and 0.02 in φ), I the imposed one at the measured p."""
    assert 0.3 < pt.mu < 0.7
    assert 0.5 < pt.phi < 0.64
    assert pt.pressure == pytest.approx(P, rel=0.25)
    assert pt.mu_cg == pytest.approx(pt.mu, abs=max(4 * math.hypot(pt.mu_err, pt.mu_cg_err), 0.05))
    assert pt.phi_cg == pytest.approx(pt.phi, abs=max(4 * math.hypot(pt.phi_err, pt.phi_cg_err), 0.02))
    assert pt.pressure_cg == pytest.approx(pt.pressure, rel=0.25)
    assert pt.I == pytest.approx(inertial * math.sqrt(P / pt.pressure), rel=1e-9)


@pytest.mark.slow
def test_one_sheared_point_coarse_graining_matches_the_cell_virial():
    """At I = 0.1: μ in the range of frictional spheres (0.3-0.7), φ dense, the measured p near
    P, and the mid-plane coarse-grained μ, φ (the project's averaging) agree with the whole-cell
    virial/volume values."""
    P = 400.0
    rc = RheometerCell(ShearCell(n_particles=400), P, FAST)
    pt = rc.measure(0.1)
    check_point_against_the_cell_virial(pt, P, 0.1)
    assert set(pt.trends) == {"mu", "phi", "energy"}


@pytest.mark.slow
def test_mu_is_flat_in_pressure_at_fixed_I():
    """Rigid limit: μ(I = 0.05) at P and 4 P agree within their errors (+ 0.03)."""
    mus = []
    for P in (200.0, 800.0):
        pts = flow_curve([0.05], P, ShearCell(n_particles=500))
        mus.append(pts[0])
    a, b = mus
    assert a.mu == pytest.approx(b.mu, abs=3 * math.hypot(a.mu_err, b.mu_err) + 0.03)


@pytest.mark.slow
def test_frictional_spheres_match_gdr_midi():
    """Interparticle friction 0.4, stiff grains (κ = E*/P ~ 1e4): μ_s ≈ 0.38 (GDR MiDi 2004; da
    Cruz et al. 2005 report μ_s = 0.38 for friction 0.4) within 0.05, φ_max in 0.58-0.61,
    a in 0.1-0.45 from the dense points."""
    from coupling_studies.calibration import fit_mu_I, fit_phi
    from dem.params import Material

    mat = Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5, friction=0.4)
    I = (0.002, 0.005, 0.01, 0.03, 0.1, 0.3)
    pts = flow_curve(I, 250.0, ShearCell(material=mat, n_particles=500))
    st = [p for p in pts if p.steady]
    assert len(st) >= 5
    c = fit_mu_I([p.I for p in st], [p.mu for p in st], [max(p.mu_err, 1e-3) for p in st]).constants
    assert c.mu_s == pytest.approx(0.38, abs=0.05)
    f = fit_phi([p.I for p in st], [p.phi for p in st], [max(p.phi_err, 1e-3) for p in st], "linear", 0.3)
    assert 0.58 <= f.phi_max <= 0.61
    assert 0.1 <= f.second <= 0.45


# ------------------------------------------------------------------ reduced twins (default run)
# The three slow tests above at 200 grains in a 5 × 3.5 d cell and the short FAST protocol
# (about 10 s of CPU a point). Measured at the commit that added them (1 thread, numba):
#   P = 200 Pa, I = 0.05: μ 0.391 ± 0.016, μ_cg 0.420 ± 0.027, φ 0.5838 ± 0.0016, φ_cg 0.5945 ± 0.0034
#   P = 800 Pa, I = 0.05: μ 0.421 ± 0.013, μ_cg 0.520 ± 0.026, φ 0.5938 ± 0.0008, φ_cg 0.5881 ± 0.0026
#   friction 0.4, P = 250 Pa, I = 0.03: μ 0.370 ± 0.014 (steady, seed 1)

SMALL_CELL = dict(length_x=5.0, length_y=3.5, n_particles=200)


@pytest.fixture(scope="module")
def small_cell_points_at_two_pressures():
    return {P: RheometerCell(ShearCell(**SMALL_CELL), P, FAST).measure(0.05) for P in (200.0, 800.0)}


def test_mu_is_flat_in_pressure_at_fixed_I_reduced(small_cell_points_at_two_pressures):
    """Reduced twin of test_mu_is_flat_in_pressure_at_fixed_I (same rule: μ(I = 0.05) at P and
    4 P agree within 3 combined errors + 0.03; measured 0.391 vs 0.421, 0.030 apart against
    0.092 allowed), both points steady."""
    a, b = small_cell_points_at_two_pressures[200.0], small_cell_points_at_two_pressures[800.0]
    assert a.steady and b.steady
    assert a.mu == pytest.approx(b.mu, abs=3 * math.hypot(a.mu_err, b.mu_err) + 0.03)


def test_one_sheared_point_coarse_graining_matches_the_cell_virial_reduced(small_cell_points_at_two_pressures):
    """Reduced twin of test_one_sheared_point_coarse_graining_matches_the_cell_virial, same
    bounds, on both pressures of the small cell at I = 0.05: μ of frictional spheres (0.3-0.7), φ
    dense, the measured p within 25 % of P, and the mid-plane coarse-grained μ, φ, p (the
    project's averaging) against the whole-cell virial/volume values (4 combined errors, at
    least 0.05 in μ, 0.02 in φ; measured worst: μ 0.099 apart at 800 Pa against 0.116 allowed,
    φ 0.0107 at 200 Pa against 0.015)."""
    for P, pt in small_cell_points_at_two_pressures.items():
        check_point_against_the_cell_virial(pt, P, 0.05)


def test_frictional_spheres_match_gdr_midi_reduced():
    """Reduced twin of test_frictional_spheres_match_gdr_midi: one quasi-static point instead of
    the fitted flow curve, over four packing seeds. Interparticle friction 0.4, κ ~ 1e4, I = 0.03:
    the mean μ of the steady seeds within 0.05 of the published μ_s = 0.38 (GDR MiDi 2004; da
    Cruz et al. 2005); μ rises by only ~0.02-0.03 from μ_s at I = 0.03, and one 200-grain point
    scatters by ~0.03 between seeds (the mean of three or four by ~0.02), hence 0.05. At least
    three of the four seeds steady: a single short realization is chaotic (its trajectory, and
    so its steadiness, depends on the CPU's floating-point code: seed 1 was steady at μ 0.370 on
    the machine that added the test and not steady after 1.35 strain, μ 0.320, on an AMD EPYC on
    2026-12-18, where seeds 2-4 gave 0.396, 0.367, 0.435, steady). φ of every steady seed in the
    dense range 0.57-0.61 (φ_max 0.58-0.61 published, minus a I ~ 0.01; measured 0.590-0.593)."""
    from dem.params import Material

    mat = Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5, friction=0.4)
    pts = [RheometerCell(ShearCell(material=mat, seed=seed, **SMALL_CELL), 250.0, FAST).measure(0.03)
           for seed in (1, 2, 3, 4)]
    steady = [p for p in pts if p.steady]
    assert len(steady) >= 3, [(p.mu, p.steady) for p in pts]
    assert np.mean([p.mu for p in steady]) == pytest.approx(0.38, abs=0.05)
    assert all(0.57 <= p.phi <= 0.61 for p in steady)

"""DEM rheometer: named errors, the steady-state criterion, the barostat on a static packing, one
sheared point (coarse-grained stress against the cell virial), and (slow) pressure independence
and the published frictional-sphere values."""

import math

import numpy as np
import pytest

from dem.rheometer import (RheometerCell, RheometerError, ShearCell, ShearProtocol, flow_curve,
                           shear_rate_for, steadiness)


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
    ok, tr = steadiness(t, {"mu": flat}, 6, {"mu": 0.02}, {})
    assert ok and tr["mu"]["steady"]
    ramp = 0.4 + 0.1 * t + 0.002 * rng.standard_normal(t.size)  # +0.1 across the window
    ok, tr = steadiness(t, {"mu": ramp}, 6, {"mu": 0.02}, {})
    assert not ok and tr["mu"]["change"] == pytest.approx(0.1 * (5 / 6), rel=0.1)
    # a relative tolerance: the energy may drift by 25 %
    e = 1.0 + 0.1 * t
    assert steadiness(t, {"energy": e}, 6, {}, {"energy": 0.25})[0]


FAST = ShearProtocol(settle_strain=0.2, settle_inertial_times=30.0, compress_inertial_times=120.0,
                     window_strain=0.3, window_inertial_times=15.0, barostat_time=15.0, n_snapshots=6,
                     n_batches=3)


def test_barostat_brings_a_static_packing_to_the_imposed_pressure():
    """No shear: from the loose random start the barostat compresses the cell until the virial
    σ_zz equals P; after 8 relaxation times it is within 5 % of P (time-averaged), and the
    packing is dense (φ > 0.55)."""
    P = 400.0
    rc = RheometerCell(ShearCell(n_particles=400), P, FAST)
    rc.run(8 * FAST.barostat_time * rc.t_i)
    rec = []
    rc.run(2 * FAST.barostat_time * rc.t_i, record=rec)
    szz = np.array([r[4] for r in rec])
    assert np.mean(szz) == pytest.approx(P, rel=0.05)
    assert rc.solid_fraction() > 0.55


@pytest.mark.slow
def test_one_sheared_point_coarse_graining_matches_the_cell_virial():
    """At I = 0.1: μ in the range of frictional spheres (0.3-0.7), φ dense, the measured p near
    P, and the mid-plane coarse-grained μ, φ agree with the whole-cell virial/volume values."""
    P = 400.0
    rc = RheometerCell(ShearCell(n_particles=400), P, FAST)
    pt = rc.measure(0.1)
    assert 0.3 < pt.mu < 0.7
    assert 0.5 < pt.phi < 0.64
    assert pt.pressure == pytest.approx(P, rel=0.25)
    assert pt.mu == pytest.approx(pt.mu_cell, abs=max(4 * pt.mu_err, 0.05))
    assert pt.phi == pytest.approx(pt.phi_cell, abs=max(4 * pt.phi_err, 0.02))
    assert pt.I == pytest.approx(0.1 * math.sqrt(P / pt.pressure), rel=1e-9)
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

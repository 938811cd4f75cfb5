"""mu(I) fit recovers known constants; the rough base of the inclined layer has the intended shape."""

import math

import numpy as np
import pytest

from coupling_studies.calibration import InclinedLayerOptions, corrugated_base, fit_mu_I, mu_of_I


def test_fit_recovers_glass_bead_constants_from_exact_data():
    I = np.geomspace(0.005, 2.0, 12)
    fit = fit_mu_I(I, mu_of_I(I, 0.38, 0.64, 0.279), source="synthetic")
    c = fit.constants
    assert c.mu_s == pytest.approx(0.38, abs=1e-6)
    assert c.mu_2 == pytest.approx(0.64, abs=1e-6)
    assert c.I_0 == pytest.approx(0.279, rel=1e-5)
    assert fit.rms_residual < 1e-8


def test_fit_uncertainties_cover_the_truth_with_noisy_data():
    rng = np.random.default_rng(5)
    I = np.geomspace(0.01, 1.0, 10)
    sigma = 0.005
    hits = 0
    for _ in range(40):
        mu = mu_of_I(I, 0.38, 0.64, 0.279) + sigma * rng.standard_normal(I.size)
        c = fit_mu_I(I, mu, np.full(I.size, sigma)).constants
        hits += abs(c.mu_s - 0.38) < 2.5 * c.mu_s_err
        assert c.mu_2 > c.mu_s and c.I_0 > 0
    # a 2.5-sigma interval should contain mu_s in ~99 % of the fits; a wrong error scale fails this
    assert hits >= 34


def test_fit_needs_three_points():
    with pytest.raises(ValueError, match="at least 3"):
        fit_mu_I([0.1, 0.2], [0.4, 0.45])


def test_corrugated_base_is_a_field_of_pyramids_covering_the_box():
    d, h = 3e-3, 1.5e-3
    base = corrugated_base(10 * d, 4 * d, d, h)
    c = base.corners
    assert c.shape == (10 * 4 * 4, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1).sum()
    # each pyramid of square base d and height h has lateral area 2 d sqrt(h^2 + d^2/4)
    assert area == pytest.approx(40 * 2 * d * math.sqrt(h**2 + d**2 / 4), rel=1e-12)
    assert np.ptp(base.vertices[:, 0]) == pytest.approx(10 * d)
    assert base.vertices[:, 2].max() == pytest.approx(h)


def test_bad_calibration_options_name_the_field():
    with pytest.raises(ValueError, match="angles_deg"):
        InclinedLayerOptions(angles_deg=())
    with pytest.raises(ValueError, match="layer_height"):
        InclinedLayerOptions(layer_height=1.0)


def test_inclined_layer_flows_with_stress_ratio_near_tan_theta_reduced():
    """Reduced twin of the slow inclined-layer test, same bounds: a 6 x 4 d box, 6 d layer,
    0.1 s settling and 0.25 s of flow at 24 deg: the layer flows (I > 1e-2, mean speed > 1 cm/s)
    and tau_bar/p is within 25 % of tan(theta), exact for steady uniform flow (measured 0.424
    against 0.445, -4.8 %; 3 s CPU / 26 s wall at load 10)."""
    from coupling_studies.calibration import run_inclined_layer

    o = InclinedLayerOptions(length_x=6.0, length_y=4.0, layer_height=6.0, angles_deg=(24.0,), run_time=0.25,
                             settle_time=0.1, n_snapshots=4, n_threads=1)
    arrays, meta = run_inclined_layer(o)
    assert arrays["I"][0] > 1e-2 and arrays["mean_speed"][0] > 0.01
    assert arrays["mu"][0] == pytest.approx(math.tan(math.radians(24.0)), rel=0.25)
    assert arrays["level_I"].size >= 3


@pytest.mark.slow
def test_inclined_layer_flows_with_stress_ratio_near_tan_theta():
    """A short DEM inclined-layer run: the layer at 24 deg flows, and the measured tau_bar/p is close
    to tan(theta) (exact for steady uniform flow; the layer is still accelerating, so within 25 %)."""
    pytest.importorskip("dem.simulation")
    from coupling_studies.calibration import run_inclined_layer

    o = InclinedLayerOptions(angles_deg=(24.0,), run_time=0.4, settle_time=0.15, n_snapshots=4, n_threads=1)
    arrays, meta = run_inclined_layer(o)
    assert arrays["I"][0] > 1e-2 and arrays["mean_speed"][0] > 0.01
    assert arrays["mu"][0] == pytest.approx(math.tan(math.radians(24.0)), rel=0.25)
    assert arrays["level_I"].size >= 3


# ----------------------------------------------------------------------------- rheometer calibration

from coupling_studies.calibration import RheometerCalibrationOptions, fit_phi  # noqa: E402
from hopperfem.material import phi_of_I, phi_of_I_linear  # noqa: E402


def test_phi_fits_recover_known_constants():
    I = np.geomspace(1e-3, 2.0, 12)
    lin = fit_phi(I, phi_of_I_linear(I, 0.6, 0.25), form="linear", I_max=0.3)
    assert lin.phi_max == pytest.approx(0.6, abs=1e-6) and lin.second == pytest.approx(0.25, abs=1e-5)
    assert lin.I_range[1] <= 0.3
    pos = fit_phi(I, phi_of_I(I, 0.6, 1.7), form="positive")
    assert pos.phi_max == pytest.approx(0.6, abs=1e-6) and pos.second == pytest.approx(1.7, rel=1e-5)
    assert np.all(pos.predict(np.array([0.0, 2.0, 50.0])) > 0)


def test_phi_fit_names_bad_input():
    with pytest.raises(ValueError, match="form"):
        fit_phi([0.1, 0.2, 0.3], [0.6, 0.58, 0.56], form="cubic")
    with pytest.raises(ValueError, match="at least 3"):
        fit_phi([0.1, 0.2, 0.5], [0.6, 0.58, 0.5], form="linear", I_max=0.3)


def test_unsteady_points_are_left_out_of_the_fits():
    from coupling_studies.calibration import _fit_all

    I = np.geomspace(1e-3, 2.0, 10)
    pts = [{"I": i, "mu": float(mu_of_I(i, 0.38, 0.64, 0.279)), "mu_err": 1e-3,
            "phi": float(phi_of_I(i, 0.6, 1.5)), "phi_err": 1e-3, "steady": True} for i in I]
    pts[3] = dict(pts[3], mu=0.9, phi=0.3, steady=False)  # a wild, flagged point
    fits, notes = _fit_all(pts, 0.3)
    assert fits["mu"].constants.mu_s == pytest.approx(0.38, abs=1e-6)
    assert fits["phi_positive"].phi_max == pytest.approx(0.6, abs=1e-6)
    assert notes == []
    pts[3]["steady"] = True  # fitted silently, the wild point would move the constants
    assert abs(_fit_all(pts, 0.3)[0]["mu"].constants.mu_s - 0.38) > 1e-3


def test_calibration_options_name_bad_values():
    from dem.rheometer import RheometerError

    with pytest.raises(RheometerError, match="inertial_number"):
        RheometerCalibrationOptions(inertial_numbers=(0.0, 0.1, 1.0))
    with pytest.raises(RheometerError, match="pressure"):
        RheometerCalibrationOptions(pressure=-1.0)
    with pytest.raises(ValueError, match="inertial_numbers"):
        RheometerCalibrationOptions(inertial_numbers=(0.1, 1.0))


def test_calibrate_command_reads_the_case_tables(tmp_path):
    from hopperfem.commands.calibrate import options_for

    f = tmp_path / "c.toml"
    f.write_text('[dem]\nfriction = 0.4\nwall_friction = 0.25\n[calibration]\npressure = 300.0\n'
                 'inertial_numbers = [0.01, 0.1, 1.0]\nseeds = [7]\n')
    o = options_for(str(f), quick=True)
    assert o.cell.material.friction == 0.4 and o.wall.wall_friction == 0.25
    assert o.pressure == 300.0 and o.inertial_numbers == (0.01, 0.1, 1.0) and o.seeds == (7,)
    f.write_text('[dem]\nfrictoin = 0.4\n')
    with pytest.raises(ValueError, match="frictoin"):
        options_for(str(f))
    assert len(options_for("wedge30").inertial_numbers) >= 10


@pytest.mark.slow
def test_quick_calibration_command_writes_json_and_plot(tmp_path):
    import json

    from hopperfem.cli import main

    assert main(["calibrate", "--quick", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "calibration.json").read_text())
    for k in ("mu_s", "mu_2", "I_0", "mu_s_err", "phi_max", "phi_a", "phi_max_err", "phi_a_err",  # None if a fit failed
              "wall_friction", "wall_friction_err", "points", "h_stop", "material", "cell", "commit"):
        assert k in res, k
    assert {"I", "mu", "phi", "mu_err", "phi_err", "steady"} <= set(res["points"][0])
    assert (tmp_path / "calibration.png").stat().st_size > 1000


def test_cached_calibration_is_keyed_by_the_parameters(tmp_path, monkeypatch):
    import coupling_studies.calibration as cal
    from coupling_studies.cache import RunCache

    calls = []
    monkeypatch.setattr(cal, "rheometer_calibration", lambda o, progress=None: calls.append(o) or {"mu_s": 0.4})
    cache = RunCache(tmp_path)
    o = RheometerCalibrationOptions()
    assert cal.cached_rheometer_calibration(o, cache) == ({"mu_s": 0.4}, False)
    assert cal.cached_rheometer_calibration(o, cache) == ({"mu_s": 0.4}, True)
    cal.cached_rheometer_calibration(RheometerCalibrationOptions(pressure=250.0), cache)
    assert len(calls) == 2


def test_mu_fit_range_stops_where_the_jop_form_departs_from_the_data():
    """Exact Jop data (μ_s 0.38, μ_2 0.64, I_0 0.279) up to I = 0.5 and a straight rise beyond
    (0.2 per unit I above the law at I = 0.5, errors 0.003): the fit range ends at 0.5 and
    recovers the constants; exact data over the whole range fit everywhere (no note)."""
    from coupling_studies.calibration import fit_mu_I_range

    I = np.geomspace(1e-3, 2.0, 14)
    mu = mu_of_I(I, 0.38, 0.64, 0.279)
    err = np.full(I.size, 3e-3)
    fit, note = fit_mu_I_range(I, mu, err)
    assert note == "" and fit.I_range == pytest.approx((I[0], I[-1]))
    bent = np.where(I > 0.5, mu + 0.2 * (I - 0.5) + 0.02, mu)
    fit, note = fit_mu_I_range(I, bent, err)
    assert fit.I_range[1] == pytest.approx(I[I <= 0.5].max())
    assert "fits I <=" in note
    c = fit.constants
    assert c.mu_s == pytest.approx(0.38, abs=1e-3) and c.mu_2 == pytest.approx(0.64, abs=0.02)
    b, b_err = fit.initial_slope()
    assert b == pytest.approx((0.64 - 0.38) / 0.279, rel=0.05)


def _synthetic_result(values: dict, per_seed: dict, threads=1):
    out = {"options": {"n_threads": threads}, "per_seed": per_seed}
    for k, (v, e) in values.items():
        out[k], out[k + "_err"] = v, e
    return out


def test_reproducibility_verdicts():
    from coupling_studies.calibration import reproducibility

    seed_a = {"mu_s": 0.400, "mu_s_err": 0.005, "mu_2": 1.0, "mu_2_err": 0.1, "I_0": 1.0, "I_0_err": 0.1,
              "phi_max": 0.590, "phi_max_err": 0.002}
    seed_b = dict(seed_a, mu_s=0.415, phi_max=0.592, mu_2=1.1)  # mu_s 0.015 apart: beyond ± 0.01
    res = _synthetic_result({"mu_s": (0.407, 0.006), "mu_2": (1.05, 0.1), "I_0": (1.0, 0.1),
                             "phi_max": (0.591, 0.002)}, {"1": seed_a, "2": seed_b})
    other = _synthetic_result({"mu_s": (0.409, 0.006), "mu_2": (1.06, 0.1), "I_0": (1.5, 0.1),
                               "phi_max": (0.5905, 0.002)}, {}, threads=2)
    r = reproducibility(res, other)
    by = {c["compared"]: c for c in r["checks"]}
    assert by["mu_s: seed 1 vs seed 2"]["verdict"] == "MISSED"
    assert by["phi_max: seed 1 vs seed 2"]["verdict"] == "MET"
    assert by["mu_s: threads 1 vs threads 2"]["verdict"] == "MET"
    assert by["I_0: threads 1 vs threads 2"]["verdict"] == "MISSED"  # 40 % apart
    assert r["summary"] == {"mu_s": "MISSED", "mu_2": "MET", "I_0": "MISSED", "phi_max": "MET"}


def test_recorded_calibration_matches_its_options_ignoring_threads(tmp_path):
    import dataclasses
    import json

    from coupling_studies.calibration import recorded_calibration
    from coupling_studies.report import to_jsonable
    from dem.params import Material
    from dem.rheometer import ShearCell

    o = RheometerCalibrationOptions()
    f = tmp_path / "calibration.json"
    f.write_text(json.dumps(to_jsonable({"mu_s": 0.4, "options": o.to_dict()})))
    assert recorded_calibration(o, f)["mu_s"] == 0.4
    assert recorded_calibration(dataclasses.replace(o, n_threads=2), f)["mu_s"] == 0.4
    other = dataclasses.replace(o, cell=ShearCell(material=Material(youngs_modulus=5e6, poisson_ratio=0.3,
                                                                     density=2500.0, restitution=0.5, friction=0.4)))
    assert recorded_calibration(other, f) is None
    assert recorded_calibration(dataclasses.replace(o, seeds=(1,)), f) is None
    assert recorded_calibration(o, tmp_path / "absent.json") is None


def test_the_recorded_calibration_is_the_default_protocol():
    """benchmarks/results/calibration.json was recorded with the default options: the lookup
    finds it for them (any thread count) and not for another grain material."""
    import dataclasses

    from coupling_studies.calibration import recorded_calibration
    from dem.params import Material
    from dem.rheometer import ShearCell

    rec = recorded_calibration(RheometerCalibrationOptions())
    assert rec is not None and rec["mu_s"] is not None and "benchmark" in rec
    assert recorded_calibration(RheometerCalibrationOptions(n_threads=2)) is not None
    mat = Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5, friction=0.4)
    assert recorded_calibration(dataclasses.replace(RheometerCalibrationOptions(), cell=ShearCell(material=mat))) is None


def test_h_stop_bisects_the_height_range(monkeypatch):
    """The bracket logic of `h_stop` with a layer that flows iff h >= 6.2 d (no DEM): ends, then
    the halvings; a flowing h_min ends the angle after one layer."""
    from coupling_studies import calibration as cal
    from dem.rheometer import ShearCell

    runs = []

    def fake(angle, h, *args):
        runs.append((angle, h))
        thr = 6.2 if angle < 25 else 2.0
        return {"h_over_d": h, "flows": h >= thr, "mean_speed": 0.1, "mean_speed_half": 0.1, "launch_speed": None}

    monkeypatch.setattr(cal, "_h_stop_layer", fake)
    rows = cal.h_stop((23.0, 30.0), (3.0, 12.0), ShearCell(), bisections=2)
    assert [h for a, h in runs if a == 23.0] == [3.0, 12.0, 7.5, 5.25]
    assert (rows[0]["below"], rows[0]["above"], rows[0]["h_over_d"]) == (5.25, 7.5, 6.375)
    assert rows[0]["monotone"]
    assert [h for a, h in runs if a == 30.0] == [3.0]
    assert (rows[1]["below"], rows[1]["above"], rows[1]["h_over_d"]) == (None, 3.0, None)
    with pytest.raises(ValueError, match="heights"):
        cal.h_stop((23.0,), (3.0, 5.0, 8.0), ShearCell(), bisections=2)


def test_h_stop_options_name_bad_values():
    with pytest.raises(ValueError, match="h_stop_bisections"):
        RheometerCalibrationOptions(h_stop_bisections=-1)
    with pytest.raises(ValueError, match="h_stop_heights"):
        RheometerCalibrationOptions(h_stop_heights=(3.0, 5.0, 8.0))
    with pytest.raises(ValueError, match="h_stop_base_roughness"):
        RheometerCalibrationOptions(h_stop_base_roughness=0.0)
    assert RheometerCalibrationOptions().h_stop_polydispersity_value == RheometerCalibrationOptions().cell.polydispersity


def test_seed_spread_is_pooled_over_neighbouring_inertial_numbers():
    """Two seeds that agree by chance at one I get the spread pooled with the neighbouring I
    values, not zero; with pool = 0 they keep their own (tiny) error."""
    from coupling_studies.calibration import include_seed_spread

    def pts():
        out = []
        for t, (a, b) in zip((0.01, 0.1, 1.0), ((0.40, 0.42), (0.41, 0.41), (0.50, 0.52))):
            for seed, mu in ((1, a), (2, b)):
                out.append({"target_I": t, "seed": seed, "mu": mu, "mu_err": 1e-4, "phi": 0.58, "phi_err": 1e-4,
                            "steady": True})
        return out

    own = pts()
    include_seed_spread(own, pool=0, error_model="pooled")
    assert own[2]["mu_err"] == pytest.approx(1e-4)  # the chance agreement at I = 0.1
    pooled = pts()
    include_seed_spread(pooled, pool=1, error_model="pooled")
    var = np.var([0.40, 0.42], ddof=1)  # the same at I = 0.01 and 1.0, 0 at 0.1: 3 dof
    assert pooled[2]["mu_err"] == pytest.approx(math.sqrt(2 * var / 3))
    assert pooled[2]["mu_seed_spread_dof"] == 3
    assert pooled[0]["mu_err"] == pytest.approx(math.sqrt(var / 2))  # the end: its own and one neighbour
    assert pooled[2]["mu_own_err"] == pytest.approx(1e-4)


def test_reanalysis_with_the_recorded_error_model_reproduces_the_recorded_fits(monkeypatch):
    """`reanalyse` of the recorded calibration with the error model its ``analysis`` block names
    gives back its recorded constants: the analysis is the run's. The Φ(I) fits and μ_w come back
    bitwise; the Jop fit of μ(I) is an iterative least-squares optimization whose last digits
    depend on the CPU and the BLAS it runs on (measured 2026-12-18 on an AMD EPYC: within 2e-8 of
    the recorded constants, bitwise on the machine that recorded them), so it is compared to 1e-6."""
    from coupling_studies import calibration as cal

    import json
    from pathlib import Path

    rec = json.loads((Path(cal.__file__).resolve().parents[1] / cal.RECORDED_CALIBRATION).read_text())
    analysis = rec.get("analysis", {})
    monkeypatch.setattr(cal, "SEED_SPREAD_POOL", analysis.get("seed_spread_pool", 0))
    monkeypatch.setattr(cal.include_seed_spread, "__defaults__", (analysis.get("seed_spread_pool", 0), None, 0.3))
    again = cal.reanalyse(rec, error_model=analysis.get("error_model", "pooled"))
    for k in ("mu_s", "mu_s_err", "mu_2", "I_0", "phi_max", "phi_max_err", "phi_a", "I_phi", "wall_friction"):
        # the errors of the run's own analysis (*_run_err where --reproducibility widened them)
        recorded = rec.get(k[:-len("_err")] + "_run_err", rec[k]) if k.endswith("_err") else rec[k]
        if k in ("mu_s", "mu_s_err", "mu_2", "I_0"):
            assert again[k] == pytest.approx(recorded, rel=1e-6), k
        else:
            assert again[k] == recorded, k
    assert "realization_errors" not in again and "mu_s_run_err" not in again


# ----------------------------------------------------------------------------- error model of the points

def _synthetic_seeds(rng, n_seeds, factor_dense, factor_fast, own=0.01, targets=None):
    """Points of ``n_seeds`` seeds on the Jop law (μ_s 0.39, μ_2 0.97, I_0 0.78) whose scatter is
    ``factor`` times their stated own error (own × the factor of their range)."""
    from coupling_studies.calibration import DEFAULT_INERTIAL_NUMBERS

    targets = DEFAULT_INERTIAL_NUMBERS if targets is None else targets
    pts = []
    for seed in range(1, n_seeds + 1):
        for t in targets:
            f = factor_dense if t <= 0.3 else factor_fast
            pts.append({"target_I": t, "I": t, "seed": seed, "steady": True,
                        "mu": float(mu_of_I(t, 0.39, 0.97, 0.78) + rng.normal(0, f * own)), "mu_err": own,
                        "phi": float(0.59 - 0.15 * t + rng.normal(0, f * own / 5)), "phi_err": own / 5})
    return pts


def test_seed_scale_factor_recovers_the_factor_by_which_own_errors_miss_the_scatter():
    """Six seeds whose μ scatter 2 times their own errors at I <= 0.3 and 1 time above (the
    factors measured over four realizations of the default cell): the scale factors of the two
    ranges come back within their sampling error (45 and 15 degrees of freedom), and the points'
    errors become own × factor, never below own."""
    from coupling_studies.calibration import include_seed_spread, seed_scale_factors

    rng = np.random.default_rng(1)
    pts = _synthetic_seeds(rng, 6, 2.0, 1.0)
    f = seed_scale_factors(pts, dense_I_max=0.3)
    assert f["mu"]["dense"]["dof"] == 5 * 9 and f["mu"]["fast"]["dof"] == 5 * 3
    assert 1.6 < f["mu"]["dense"]["S"] < 2.4
    assert 0.6 < f["mu"]["fast"]["S"] < 1.5
    used = include_seed_spread(pts, error_model="scaled")
    for p in pts:
        r = "dense" if p["target_I"] <= 0.3 else "fast"
        assert p["mu_err"] == pytest.approx(0.01 * used["mu"][r]["used"]) and p["mu_err"] >= p["mu_own_err"]
    one = _synthetic_seeds(rng, 1, 2.0, 1.0)  # one seed: nothing to compare, errors unchanged
    include_seed_spread(one, error_model="scaled")
    assert all(p["mu_err"] == p["mu_own_err"] for p in one)
    with pytest.raises(ValueError, match="error_model"):
        include_seed_spread(one, error_model="nonsense")


def test_scaled_errors_make_the_mu_s_error_cover_its_scatter_over_realizations():
    """Two seeds whose dense-range points scatter 2 times their own errors: over 40 realizations
    the fitted μ_s lies within its stated one-sigma error of the true 0.39 about 68 % of the time
    (measured 28 of 40) with the scaled error model: the errors neither miss the scatter (a
    coverage below one half) nor double-count it (a coverage near 1, as own × S widened again by
    χ²/dof would give). Oracle: the known generating law and noise."""
    from coupling_studies.calibration import fit_mu_I, include_seed_spread

    rng = np.random.default_rng(11)
    hits, n = 0, 40
    for _ in range(n):
        pts = _synthetic_seeds(rng, 2, 2.0, 1.0)
        include_seed_spread(pts, error_model="scaled")
        fit = fit_mu_I([p["I"] for p in pts], [p["mu"] for p in pts], [p["mu_err"] for p in pts])
        hits += abs(fit.constants.mu_s - 0.39) <= fit.constants.mu_s_err
    assert 0.5 <= hits / n <= 0.88, hits


def test_fit_errors_are_the_points_errors_and_not_narrowed_by_a_small_chi2():
    """A weighted straight-line fit of exact data (χ² = 0) has the parameter errors of the points'
    errors, (XᵀWX)⁻¹ (the weighted least-squares oracle computed here with numpy), not zero as
    curve_fit's absolute_sigma=False gives; data scattering 3 times their errors widen them 3 times."""
    I = np.array([0.001, 0.005, 0.02, 0.05, 0.1, 0.2, 0.3])
    sig = np.array([3e-3, 3e-3, 2e-3, 2e-3, 1e-3, 1e-3, 1e-3])
    X = np.column_stack([np.ones_like(I), -I])
    cov = np.linalg.inv(X.T @ np.diag(sig**-2) @ X)
    exact = fit_phi(I, 0.59 - 0.15 * I, sig, "linear", 0.3)
    assert exact.phi_max == pytest.approx(0.59, abs=1e-9)
    assert exact.phi_max_err == pytest.approx(math.sqrt(cov[0, 0]), rel=1e-4)
    assert exact.second_err == pytest.approx(math.sqrt(cov[1, 1]), rel=1e-4)
    # residuals orthogonal to the model (so the fit is unchanged) with chi2/dof = 9
    r = np.array([1, -1, -1, 1, 1, -1, 0.0])
    W = np.diag(sig**-2)
    r = r - X @ np.linalg.solve(X.T @ W @ X, X.T @ W @ r)  # project out the model directions
    r *= 3.0 / math.sqrt(np.sum((r / sig) ** 2) / (I.size - 2))
    wide = fit_phi(I, 0.59 - 0.15 * I + r, sig, "linear", 0.3)
    assert wide.phi_max == pytest.approx(0.59, abs=1e-6)
    assert wide.phi_max_err == pytest.approx(3 * math.sqrt(cov[0, 0]), rel=1e-3)


def test_reproducibility_of_several_runs_reports_the_spread_over_realizations():
    """A run against a threads-2 run and a run with other seeds: each run's seeds are compared,
    the combined fits against the first run, labelled by what differs; the spread of the six
    per-seed μ_s values is their standard deviation beside the rms of their stated errors."""
    from coupling_studies.calibration import reproducibility

    def run(threads, seeds, mu_s_values, err=0.005):
        per = {str(s): {"mu_s": m, "mu_s_err": err, "mu_2": 1.0, "mu_2_err": 0.05, "I_0": 0.8, "I_0_err": 0.05,
                        "phi_max": 0.59, "phi_max_err": 0.001} for s, m in zip(seeds, mu_s_values)}
        out = {"options": {"n_threads": threads, "seeds": list(seeds)}, "per_seed": per,
               "mu_s": float(np.mean(mu_s_values)), "mu_s_err": err / math.sqrt(2), "mu_2": 1.0, "mu_2_err": 0.04,
               "I_0": 0.8, "I_0_err": 0.04, "phi_max": 0.59, "phi_max_err": 0.0007}
        return out

    a, b, c = run(1, (1, 2), (0.390, 0.396)), run(2, (1, 2), (0.388, 0.392)), run(1, (3, 4), (0.401, 0.409))
    r = reproducibility(a, [b, c])
    by = {x["compared"]: x for x in r["checks"]}
    assert by["mu_s: threads 1 vs threads 2"]["verdict"] == "MET"
    assert by["mu_s: seeds 1,2 vs seeds 3,4"]["difference"] == pytest.approx(0.012)
    assert by["mu_s: seeds 1,2 vs seeds 3,4"]["verdict"] == "MISSED"  # 0.012 apart: beyond ± 0.01
    assert by["mu_s: seed 3 vs seed 4 (seeds 3,4)"]["verdict"] == "MET"
    assert r["summary"]["mu_s"] == "MISSED" and r["summary"]["phi_max"] == "MET"
    s = r["realizations"]["mu_s"]["seeds"]
    vals = [0.390, 0.396, 0.388, 0.392, 0.401, 0.409]
    assert s["n"] == 6 and s["sd"] == pytest.approx(np.std(vals, ddof=1))
    assert s["rms_stated_err"] == pytest.approx(0.005) and s["ratio"] == pytest.approx(np.std(vals, ddof=1) / 0.005)
    assert [o["label"] for o in r["others"]] == ["threads 2", "seeds 3,4"]


def test_widened_errors_cover_the_spread_over_the_runs_realizations():
    """Three runs of two seeds whose per-seed μ_s scatter more than their stated 0.002 (values
    0.390 … 0.420): widened, a per-seed error is the standard deviation of the six values, a
    run's the larger of its own and sd/√2, never smaller than before; the checks with widened
    errors find the seeds 0.03 apart MISSED by the target and the runs' combined values MET;
    the errors before are kept as *_run_err."""
    from coupling_studies.calibration import reproducibility, widen_to_realizations

    def run(threads, seeds, vals, err=0.002):
        per = {str(s): {"mu_s": v, "mu_s_err": err} for s, v in zip(seeds, vals)}
        return {"options": {"n_threads": threads, "seeds": list(seeds)}, "per_seed": per,
                "mu_s": float(np.mean(vals)), "mu_s_err": 0.02}

    a, b, c = run(1, (1, 2), (0.390, 0.402)), run(2, (1, 2), (0.395, 0.399)), run(1, (3, 4), (0.390, 0.420))
    vals = [0.390, 0.402, 0.395, 0.399, 0.390, 0.420]
    sd = np.std(vals, ddof=1)
    rep = reproducibility(a, [b, c], widen=True)
    w = rep["widened"]
    assert w["per_seed"]["1"]["mu_s_err"] == pytest.approx(sd) and w["per_seed"]["1"]["mu_s_run_err"] == 0.002
    assert w["mu_s_err"] == pytest.approx(max(0.02, sd / math.sqrt(2))) and w["mu_s_run_err"] == 0.02
    by = {x["compared"]: x for x in rep["checks"]}
    assert by["mu_s: seed 3 vs seed 4 (seeds 3,4)"]["verdict"] == "MISSED"
    assert by["mu_s: seeds 1,2 vs seeds 3,4"]["verdict"] == "MET"
    assert rep["summary_runs"]["mu_s"] == "MET" and rep["summary_seeds"]["mu_s"] == "MISSED"
    narrow = widen_to_realizations(dict(a, mu_s_err=1e-4), rep["realizations"], ["x"])
    assert narrow["mu_s_err"] == pytest.approx(sd / math.sqrt(2))

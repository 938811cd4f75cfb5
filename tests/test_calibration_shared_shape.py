"""The analysis options of the rheometer calibration (not the default): errors floored at the strain
noise, one μ(I), Φ(I) shape per run with a level per seed (`fit_mu_I_shared`, `fit_phi_shared`,
`analyse_points_shape`), and the reproducibility check by the rule that a shared constant is never
compared between single seeds (`shape_reproducibility`). Oracles: synthetic points drawn from a
known law with known noise and known seed offsets; the default analysis itself."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from coupling_studies import calibration as cal
from hopperfem.material import mu_of_I, phi_of_I_linear

ROOT = Path(__file__).resolve().parents[1]
TARGETS = cal.DEFAULT_INERTIAL_NUMBERS
TRUE = {"mu_s": 0.385, "mu_2": 0.98, "I_0": 0.80, "phi_max": 0.590, "a": 0.15}


def _seed_points(rng, seed, mu_offset=0.0, phi_offset=0.0, sig_mu=0.006, sig_phi=0.0015, I_0=None, strain=None):
    """One seed's 12 points on the known law (its level shifted by the offsets), noise of the
    stated size, the stated errors equal to it."""
    I0 = TRUE["I_0"] if I_0 is None else I_0
    pts = []
    for t in TARGETS:
        mu = mu_of_I(t, TRUE["mu_s"] + mu_offset, TRUE["mu_2"] + mu_offset, I0)
        phi = phi_of_I_linear(t, TRUE["phi_max"] + phi_offset, TRUE["a"]) if t <= 0.3 else 0.59 / (1 + t / 3.0)
        pts.append({"seed": seed, "target_I": t, "I": t, "steady": True, "strain": 1.0 if strain is None else strain,
                    "mu": float(mu + rng.normal(0, sig_mu)), "mu_err": sig_mu,
                    "phi": float(phi + rng.normal(0, sig_phi)), "phi_err": sig_phi})
    return pts


def _arrays(pts):
    return (np.array([p["I"] for p in pts]), np.array([p["mu"] for p in pts]), np.array([p["mu_err"] for p in pts]),
            np.array([p["seed"] for p in pts]))


def test_floor_errors_raise_the_short_windows_errors_to_the_strain_noise():
    pts = [{"seed": 1, "target_I": 0.005, "strain": 0.25, "mu_err": 0.001, "phi_err": 0.0001, "mu_own_err": 0.002},
           {"seed": 1, "target_I": 0.02, "strain": 4.0, "mu_err": 0.006, "phi_err": 0.002},
           {"seed": 1, "target_I": 0.86, "strain": 0.01, "mu_err": 0.001, "phi_err": 0.0001}]
    cal.floor_errors(pts, 0.3, 0.009, 0.0025)
    assert pts[0]["mu_err"] == pytest.approx(0.018) and pts[0]["mu_window_err"] == 0.002  # own error kept
    assert pts[0]["phi_err"] == pytest.approx(0.005) and "mu_own_err" not in pts[0]
    assert pts[1]["mu_err"] == 0.006 and pts[1]["phi_err"] == 0.002  # own above the floor 0.0045, 0.00125
    assert pts[2]["mu_err"] == 0.001  # above the dense range: not floored
    short = [{"seed": 1, "target_I": 0.005, "strain": 0.25, "mu_err": 0.001, "phi_err": 0.0001}]
    cal.floor_errors(short, 0.3, 0.009, 0.0025, phi_min_strain=1.0)  # φ's noise flat below one strain
    assert short[0]["phi_err"] == pytest.approx(0.0025) and short[0]["mu_err"] == pytest.approx(0.018)
    with pytest.raises(ValueError, match="mu_floor"):
        cal.floor_errors(short, 0.3, -1.0, 0.0025)
    with pytest.raises(ValueError, match="strain"):
        cal.floor_errors([{"seed": 2, "target_I": 0.01, "strain": 0.0, "mu_err": 0.01, "phi_err": 0.001}])


def test_shared_shape_fit_recovers_the_law_and_each_seeds_offset_within_its_errors():
    """Two seeds on one Jop law, seed 2's level 0.012 above seed 1's: the joint fit gives back
    μ_s of each seed, Δ = μ_2 − μ_s and I_0 within 3 stated errors, and over 40 draws the stated
    errors describe the scatter: the levels and their difference lie within one stated error about
    68 % of the time (measured 25 and 26 of 40; the difference's error from the joint covariance,
    smaller than the hypot of the two levels' errors because the shared shape's uncertainty moves
    both)."""
    rng = np.random.default_rng(5)
    hit_level, hit_diff, n = 0, 0, 40
    for _ in range(n):
        pts = _seed_points(rng, 1) + _seed_points(rng, 2, mu_offset=0.012)
        I, mu, err, seeds = _arrays(pts)
        f = cal.fit_mu_I_shared(I, mu, err, seeds)
        C = np.array(f["covariance"])
        e1, e2 = math.sqrt(C[0, 0]), math.sqrt(C[1, 1])
        assert abs(f["mu_s"][1] - TRUE["mu_s"]) < 3 * e1 and abs(f["mu_s"][2] - TRUE["mu_s"] - 0.012) < 3 * e2
        assert abs(f["delta"] - (TRUE["mu_2"] - TRUE["mu_s"])) < 3 * math.sqrt(C[2, 2])
        assert abs(f["I_0"] - TRUE["I_0"]) < 3 * math.sqrt(C[3, 3])
        d_err = cal._pair_errors([1, 2], C)["1-2"]
        assert d_err < math.hypot(e1, e2)
        hit_level += abs(f["mu_s"][1] - TRUE["mu_s"]) <= e1
        hit_diff += abs(f["mu_s"][2] - f["mu_s"][1] - 0.012) <= d_err
    assert 0.5 <= hit_level / n <= 0.88 and 0.5 <= hit_diff / n <= 0.88, (hit_level, hit_diff)


def test_shared_phi_fit_recovers_each_seeds_phi_max_and_the_common_slope():
    rng = np.random.default_rng(8)
    pts = _seed_points(rng, 3) + _seed_points(rng, 4, phi_offset=-0.004)
    I = np.array([p["I"] for p in pts])
    f = cal.fit_phi_shared(I, [p["phi"] for p in pts], [p["phi_err"] for p in pts], [p["seed"] for p in pts],
                           "linear", 0.3)
    C = np.array(f["covariance"])
    assert abs(f["phi_max"][3] - 0.590) < 3 * math.sqrt(C[0, 0])
    assert abs(f["phi_max"][4] - 0.586) < 3 * math.sqrt(C[1, 1])
    assert abs(f["second"] - TRUE["a"]) < 3 * math.sqrt(C[2, 2])
    with pytest.raises(ValueError, match="form"):
        cal.fit_phi_shared(I, I, I, [1] * I.size, "cubic")


def test_shared_analysis_of_a_run_reports_the_levels_and_the_run_constants():
    """`analyse_points_shape`: the run's μ_s is the mean of the seeds' levels, μ_2 = μ_s + Δ, the
    shared constants are not in ``per_seed``; "dense_slope" fits each seed's μ_s and b on I ≤ 0.3
    with I_0 held and recovers the true ones (b = (μ_2 − μ_s)/I_0) within 3 errors."""
    rng = np.random.default_rng(3)
    pts = _seed_points(rng, 1, mu_offset=-0.005) + _seed_points(rng, 2, mu_offset=0.005)
    r = cal.analyse_points_shape(pts, 0.3, "shared", error_floor=None)
    lv = [r["per_seed"][s]["mu_s"] for s in ("1", "2")]
    assert r["mu_s"] == pytest.approx(np.mean(lv)) and abs(r["mu_s"] - TRUE["mu_s"]) < 3 * r["mu_s_err"]
    assert abs(lv[1] - lv[0] - 0.010) < 3 * r["seed_pair_errors"]["1-2"]["mu_s"]
    assert abs(r["mu_2"] - TRUE["mu_2"]) < 3 * r["mu_2_err"] and abs(r["I_0"] - TRUE["I_0"]) < 3 * r["I_0_err"]
    assert "mu_2" not in r["per_seed"]["1"] and "I_0" not in r["per_seed"]["1"]
    assert r["analysis"]["per_seed_constants"] == ["mu_s", "phi_max"]
    d = cal.analyse_points_shape(pts, 0.3, "dense_slope", error_floor=None)
    b_true = (TRUE["mu_2"] - TRUE["mu_s"]) / TRUE["I_0"]
    for s, off in (("1", -0.005), ("2", 0.005)):
        f = d["per_seed"][s]
        assert abs(f["mu_s"] - TRUE["mu_s"] - off) < 3 * f["mu_s_err"] and abs(f["mu_b"] - b_true) < 3 * f["mu_b_err"]
    with pytest.raises(ValueError, match="shape"):
        cal.analyse_points_shape(pts, 0.3, "free")
    # errors stated 3 times too small (seeds without offsets: the factor compares the seeds at each
    # I, so an offset would enter it too): the default analysis' between-seed scale factor (about
    # 3) widens them before the joint fit, and the levels' errors are those of the true noise
    same = _seed_points(rng, 1) + _seed_points(rng, 2)
    right = cal.analyse_points_shape(same, 0.3, "shared", error_floor=None)
    small = [dict(p, mu_err=p["mu_err"] / 3, phi_err=p["phi_err"] / 3) for p in same]
    s = cal.analyse_points_shape(small, 0.3, "shared", error_floor=None)
    assert 2.0 < s["analysis"]["scale_factors"]["mu"]["dense"]["used"] < 4.5
    assert s["per_seed"]["1"]["mu_s_err"] > 0.6 * right["per_seed"]["1"]["mu_s_err"]


def test_per_seed_option_without_a_floor_is_the_default_analysis_of_the_record():
    """The option path with shape "per_seed" and no floor is the default analysis: on the recorded
    calibration_seeds34.json it gives the fits that `reanalyse` gives, bitwise."""
    rec = json.loads((ROOT / "benchmarks/results/calibration_seeds34.json").read_text())
    ref = cal.reanalyse(rec)
    opt = cal.analyse_points_shape(rec["points"], 0.3, "per_seed", error_floor=None)
    for k in ("mu_s", "mu_s_err", "mu_2", "I_0", "phi_max", "phi_max_err", "phi_a"):
        assert opt[k] == ref[k], k
    for s in ("3", "4"):
        assert opt["per_seed"][s]["mu_s"] == ref["per_seed"][s]["mu_s"]


def _run(rng, threads, seeds, offsets, I_0=None):
    pts = []
    for s, off in zip(seeds, offsets):
        pts += _seed_points(rng, s, mu_offset=off, I_0=I_0)
    return {"options": {"n_threads": threads, "seeds": list(seeds), "dense_I_max": 0.3}, "points": pts}


def test_shape_reproducibility_compares_single_seeds_only_in_what_they_determine():
    """Three runs of the known law; run C's seeds 0.03 apart in level (as the recorded seeds 3
    and 4 were in their per-seed μ_s): under the shared shape the seed checks find C's μ_s
    MISSED and A's MET; μ_2 and I_0 get a "shared" row per seed pair that never counts; every
    pair of runs is compared in all four constants; the same seed at 1 vs 2 threads in μ_s and
    φ_max. A run whose I_0 is 40 % lower misses the I_0 target between runs."""
    rng = np.random.default_rng(21)
    A = _run(rng, 1, (1, 2), (0.0, 0.002))
    B = _run(rng, 2, (1, 2), (0.001, -0.001))
    C = _run(rng, 1, (3, 4), (0.015, -0.015))
    rep = cal.shape_reproducibility([("A", A), ("B", B), ("C", C)], "shared", error_floor=None)
    by = {c["compared"]: c for c in rep["checks"]}
    assert by["mu_s: C seed 3 vs seed 4"]["verdict"] == "MISSED"
    assert by["mu_s: A seed 1 vs seed 2"]["verdict"] == "MET"
    assert by["mu_2: A seed 1 vs seed 2"]["verdict"] == "shared" and by["I_0: C seed 3 vs seed 4"]["verdict"] == "shared"
    assert {"mu_s: A vs B", "I_0: A vs C", "mu_2: B vs C", "phi_max: B vs C"} <= set(by)
    assert "mu_s: seed 1, A (threads 1) vs B (threads 2)" in by and "mu_2: seed 1, A (threads 1) vs B (threads 2)" not in by
    assert rep["summary"]["seeds"]["mu_s"] == "MISSED" and rep["summary"]["seeds"]["mu_2"] is None
    assert rep["summary"]["all"] == "MISSED"
    D = _run(rng, 1, (5, 6), (0.0, 0.0), I_0=0.48)
    rep2 = cal.shape_reproducibility([("A", A), ("D", D)], "shared", error_floor=None)
    assert {c["compared"]: c for c in rep2["checks"]}["I_0: A vs D"]["verdict"] == "MISSED"
    per = cal.shape_reproducibility([("A", A), ("B", B)], "per_seed", error_floor=None)
    assert {c["compared"]: c for c in per["checks"]}["I_0: A seed 1 vs seed 2"]["verdict"] in ("MET", "MISSED")


def test_command_prints_the_option_checks_and_leaves_the_files_alone(tmp_path, capsys):
    """``--reproducibility A B --shape shared --floor-errors`` prints the checks (the shared
    constants as not compared) and writes nothing; ``--reanalyse F --shape shared`` re-analyses F
    in place with the option and drops the default analysis' per-seed-spread keys."""
    rng = np.random.default_rng(2)
    files = []
    for name, run in (("a", _run(rng, 1, (1, 2), (0.0, 0.0))), ("b", _run(rng, 2, (1, 2), (0.0, 0.0)))):
        f = tmp_path / f"{name}.json"
        f.write_text(json.dumps(run))
        files.append(f)
    before = [f.read_text() for f in files]
    assert cal.main(["--reproducibility", *map(str, files), "--shape", "shared", "--floor-errors"]) == 0
    out = capsys.readouterr().out
    assert "mu_2: a seed 1 vs seed 2: shared (not compared)" in out and "mu_s: a vs b:" in out
    assert "error floor {'mu': 0.009, 'phi': 0.0025}" in out
    assert [f.read_text() for f in files] == before
    rec = cal.reanalyse(dict(json.loads(before[0]), mu_s_seed_spread=1.0, h_stop=[]), shape="shared")
    assert rec["analysis"]["shape"] == "shared" and "mu_s_seed_spread" not in rec and rec["analysis"]["error_floor"] is None

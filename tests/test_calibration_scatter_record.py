"""docs/calibration.md's section on the per-seed scatter states the numbers of
benchmarks/results/calibration_scatter.json at the digits it shows, and calibration_scatter.md is
that JSON rendered by benchmarks/calibration_scatter.py (no DEM run)."""

import importlib.util
import json
import math
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _record():
    return json.loads((RESULTS / "calibration_scatter.json").read_text())


def _section():
    text = (ROOT / "docs" / "calibration.md").read_text()
    start = text.index("### What sets the per-seed scatter")
    return " ".join(text[start:text.index("### Why the protocol and the errors changed", start)].split())


def _analysis(curve, floor, together):
    (a,) = [a for a in curve["analyses"] if a["mu_floor"] == floor and (len(a["grouping"]) == 1) == together]
    return a


def test_markdown_record_is_the_json_rendered():
    spec = importlib.util.spec_from_file_location("calibration_scatter", ROOT / "benchmarks" / "calibration_scatter.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert (RESULTS / "calibration_scatter.md").read_text() == mod.markdown(_record())


def test_docs_section_states_the_record():
    r, s = _record(), _section()
    e1a, e1b, e1c = (r["long_runs"][k] for k in ("e1a", "e1b", "e1c"))
    blk = lambda run, B: next(b for b in run["blocks"] if b["block_strain"] == B)  # noqa: E731
    recorded, floor, above = (next(v for v in r["refits"] if v["variant"].startswith(k))
                              for k in ("as recorded", "errors floored", "points at target I ≥ 0.007"))
    base = r["flow_curves"]["default (recorded)"]
    L = r["flow_curves"]["L"]
    Lp, Lt, Lc = _analysis(L, 0.009, False), _analysis(L, 0.009, True), _analysis(L, None, False)
    bp = _analysis(base, 0.009, False)
    cost = lambda c: sum(x["recorded_inertial_times"] for x in c["cost"]) / len(c["cost"])  # noqa: E731
    want = [
        f"{blk(e1a, 0.125)['sd_mu']:.4f} at γ = 0.125",
        f"{blk(e1a, 1.0)['sd_mu']:.4f} at 1; the six 6-strain means scatter by {e1a['sd_of_seed_means']['mu']:.4f}",
        f"(lag-1 correlation {blk(e1a, 0.25)['lag1_corr_mu']:.2f})",
        f"× √γ {blk(e1b, 0.125)['sd_mu_sqrt_strain']:.4f} at γ = 0.125, {blk(e1b, 1.0)['sd_mu_sqrt_strain']:.4f} at 1, "
        f"the four 1.5-strain means {e1b['sd_of_seed_means']['mu']:.4f} apart",
        f"scatters by {blk(e1c, 1.0)['sd_mu']:.4f} over 1 strain (the 1/√N of 4 times the grains gives "
        f"{blk(e1a, 1.0)['sd_mu'] / 2:.4f})",
        f"from {recorded['mu_s_sd']:.4f} to {floor['mu_s_sd']:.4f} and of φ_max from "
        f"{recorded['phi_max_sd']:.4f} to {floor['phi_max_sd']:.4f}",
        f"I < 0.007 gives {above['mu_s_sd']:.4f}",
        "per-seed μ_s " + ", ".join(f"{Lp['per_seed'][k]['mu_s']:.4f}" for k in sorted(Lp["per_seed"], key=int)),
        f"standard deviation {Lp['sd']['mu_s']:.4f}, {Lt['sd']['mu_s']:.4f} when the four are analysed together",
        f"φ_max standard deviation {Lp['sd']['phi_max']:.4f}, I_0 {100 * Lp['sd']['I_0_relative']:.0f} %",
        "the pairs give μ_s " + " and ".join(f"{c['mu_s']:.4f}" for c in Lp["combined"]),
        f"current errors scatter by {Lc['sd']['mu_s']:.4f}",
        f"{cost(L):.0f} recorded t_i per seed against {cost(base):.0f}",
        f"L gives {Lp['sd']['mu_s']:.4f} against ~0.004",
        # two independent single-seed runs of standard deviation s differ by at most 0.01 with the
        # probability erf(0.01 / (2 s)): at L's s and at the target's 0.004
        f"(two single seeds then agree within 0.01 in about {100 * math.erf(0.01 / (2 * Lp['sd']['mu_s'])):.0f} % of "
        f"trials, not {100 * math.erf(0.01 / (2 * 0.004)):.0f} %)",
        f"at {100 * (cost(L) / cost(base) - 1):.0f} % more simulated time",
        "becomes " + " / ".join(f"{c['mu_s']:.4f}" for c in bp["combined"]),
        "L's pairs " + " / ".join(f"{c['mu_s']:.4f}" for c in Lp["combined"]),
    ]
    if "L2" in r["flow_curves"]:
        L2 = r["flow_curves"]["L2"]
        p2, t2 = _analysis(L2, 0.009, False), _analysis(L2, 0.009, True)
        want += ["L2's per-seed μ_s " + ", ".join(f"{p2['per_seed'][k]['mu_s']:.4f}" for k in sorted(p2["per_seed"], key=int)),
                 f"standard deviation {p2['sd']['mu_s']:.4f} in pairs, {t2['sd']['mu_s']:.4f} together",
                 f"{cost(L2):.0f} recorded t_i per seed",
                 f"{Lp['sd']['mu_s']:.4f} and {p2['sd']['mu_s']:.4f} are one spread of about "
                 f"{math.sqrt((Lp['sd']['mu_s'] ** 2 + p2['sd']['mu_s'] ** 2) / 2):.3f}",
                 f"L2 {p2['sd']['mu_s']:.4f} at {100 * (cost(L2) / cost(base) - 1):.0f} % more",
                 "standard deviation of " + ", ".join(f"{r['flow_curves'][k]['common_shape']['sd']:.4f} ({n})" for k, n in
                                                     (("default (recorded)", "default points"), ("L", "L")))
                 + f" and {L2['common_shape']['sd']:.4f} (L2)"]
    no37 = next(v for v in r["refits"] if "without the I = 0.37 point" in v["variant"])
    p37 = next(v for v in r["point_scatter"] if v["target_I"] == 0.37)
    want.append(f"it scatters by {100 * recorded['I_0_relative_sd']:.0f} % with the recorded and with the floored errors "
                f"and by {100 * no37['I_0_relative_sd']:.0f} % without the I = 0.37 point (which itself scatters "
                f"{p37['ratio']:.1f} times its own errors)")
    assert f"{100 * floor['I_0_relative_sd']:.0f}" == f"{100 * recorded['I_0_relative_sd']:.0f}"
    low = [v for v in r["point_scatter"] if v["target_I"] <= 0.008]
    mid = [v for v in r["point_scatter"] if 0.0125 <= v["target_I"] <= 0.032]
    want.append(f"scatter by {min(v['sd_mu'] for v in low):.3f}–{max(v['sd_mu'] for v in low):.3f} "
                f"({min(v['sd_mu'] for v in mid):.3f}–{max(v['sd_mu'] for v in mid):.3f} at I = 0.0125–0.032), "
                f"{min(v['ratio'] for v in low):.1f}–{max(v['ratio'] for v in low):.1f} times their own errors")
    missing = [w for w in want if w not in s]
    assert not missing, "docs/calibration.md's scatter section does not say (the record does):\n" + "\n".join(missing)


def test_record_carries_what_the_section_compares():
    r = _record()
    assert set(r["long_runs"]) >= {"e1a", "e1b", "e1c"} and {"default (recorded)", "L"} <= set(r["flow_curves"])
    for curve in r["flow_curves"].values():
        assert {a["mu_floor"] for a in curve["analyses"]} == {None, 0.009, 0.012}
        assert len(curve["seeds"]) >= 4 and all(len(a["per_seed"]) == len(curve["seeds"]) for a in curve["analyses"])

"""Issue 15's reproducibility under the analysis options of the rheometer calibration (floored
errors, one μ(I), Φ(I) shape per run): the record benchmarks/results/calibration_shared_shape.json
and .md (docs/calibration.md, "Floored errors and a shared shape").

    python benchmarks/calibration_shared_shape.py [--out benchmarks/results]

No DEM run: the stored points of the three recorded default runs (A calibration.json: seeds 1, 2,
1 thread; B calibration_threads2.json: seeds 1, 2, 2 threads; C calibration_seeds34.json: seeds 3,
4, 1 thread) and of the scatter study's schedules L and L2 (calibration_scatter.json, seeds 1–4, 1
thread) are re-analysed by `coupling_studies.calibration.shape_reproducibility` under each analysis
of `VARIANTS`, beside the recorded verdicts of the default analysis (calibration.json's
``reproducibility`` block, errors widened to the six realizations).

The test runs of `TEST_RUNS`, recorded after the analyses and the rule were fixed and their verdicts
on A, B, C seen, are evaluated when their files are present: the record's "independent_tests"
holds, per test run X, every analysis unchanged on A, B, C and X: the checks that involve X (its
two seeds; A, B, C against X; a seed X shares with a run of another thread count), the summary
over the four runs and their spread. A, B and C's own checks ("variants") include no test run.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
RUNS = (("A", "calibration.json"), ("B", "calibration_threads2.json"), ("C", "calibration_seeds34.json"))
#: the independent test runs, recorded after the analyses of `variants` and the rule were fixed and
#: their verdicts on A, B, C seen; they chose nothing. (label, file, what it is). Each is evaluated
#: (section "independent_tests") when its file is present.
TEST_RUNS = (
    ("D", "calibration_seeds56.json", "the default protocol with new seeds"),
    ("E", "calibration_rerun_machine2.json",
     "the default command (A's seeds and thread count) re-run on another machine and installation, where the DEM's "
     "trajectories, and so its points, are another realization"),
)


def variants():
    """(key, label, shape, error floor, scale factors, computed before any verdict was seen) of the
    analyses compared. All but "shared_no_scale" multiply the (floored) errors by the default
    analysis' between-seed scale factors (`include_seed_spread`)."""
    from coupling_studies.calibration import STRAIN_NOISE_FLOOR as F

    return [
        ("current", "default analysis (per-seed fits, own errors × scale factor), errors as each run states them",
         "per_seed", None, True, True),
        ("floored", "per-seed fits, errors floored (μ 0.009/√γ, φ 0.0025/√γ)", "per_seed", F, True, True),
        ("shared_no_scale", "shared shape, errors floored, without the scale factors (the option's first version)",
         "shared", F, False, True),
        ("shared", "shared shape, errors floored, with the scale factors (the candidate)", "shared", F, True, False),
        ("dense_slope", "per-seed μ_s and b on I ≤ 0.3 with I_0 of the shared fit, errors floored", "dense_slope", F,
         True, True),
        ("shared_unfloored", "shared shape, errors not floored", "shared", None, True, False),
        ("shared_phi_floor", "shared shape, only φ's errors floored (0.0025/√γ)", "shared", {"mu": 0.0, "phi": F["phi"]},
         True, False),
        ("shared_phi_flat", "shared shape, errors floored with φ's floor flat below one strain (0.0025/√max(γ, 1))",
         "shared", dict(F, phi_min_strain=1.0), True, False),
    ]


def _recorded_runs():
    return [(label, json.loads((RESULTS / f).read_text())) for label, f in RUNS]


def _test_runs():
    """[(label, calibration dict, file, what)] of the recorded independent test runs."""
    return [(label, json.loads((RESULTS / f).read_text()), f, what) for label, f, what in TEST_RUNS
            if (RESULTS / f).exists()]


def _involves(name: str, label: str) -> bool:
    """Whether the check ``name`` ("mu_s: A vs D", "phi_max: D seed 5 vs seed 6") compares run ``label``."""
    return label in re.split(r"[ ,()]+", name.split(": ", 1)[1])


def independent_test(runs, test, file: str, what: str) -> dict:
    """Each analysis of `variants` (unchanged, with the rule unchanged) on the recorded runs plus the
    test run: the checks that involve the test run (its two seeds; every recorded run against it),
    their summary, the summary of all four runs' checks, the realizations over the four runs, and
    the test run's constants."""
    from coupling_studies.calibration import shape_check_summary, shape_reproducibility

    label, r = test
    out = {"what": (f"run {label} ({what}: seeds {', '.join(map(str, r['options']['seeds']))}, "
                    f"{r['options']['n_threads']} thread) recorded after the analyses and the rule were fixed and "
                    "their verdicts on A, B, C seen: a test set that chose nothing; each analysis unchanged"),
           "run": {"label": label, "file": file, "commit": r.get("commit"), "date": r.get("date"),
                   "threads": r["options"]["n_threads"], "seeds": r["options"]["seeds"],
                   "steady_points": r.get("steady_points"), "benchmark": r.get("benchmark")},
           "variants": {}}
    for key, name, shape, floor, scale, before in variants():
        full = shape_reproducibility(runs + [test], shape, floor, scale)
        checks = [c for c in full["checks"] if _involves(c["compared"], label)]
        summary = shape_check_summary(checks)
        spread = {}
        for k in full["targets"]:
            v = [x[k] for x in full["runs"]]
            spread[k] = {"runs": [x["label"] for x in full["runs"]], "values": v, "errors": [x[k + "_err"] for x in full["runs"]],
                         "range": max(v) - min(v), "mean": sum(v) / len(v)}
        out["variants"][key] = {"label": name, "computed_before_verdicts": before, "checks": checks, "summary": summary,
                                "summary_four_runs": full["summary"], "realizations": full["realizations"],
                                "spread": spread, "run": next(x for x in full["runs"] if x["label"] == label)}
    return out


def _scatter_runs(tag):
    """The scatter study's flow curves ``tag`` as two runs of two seeds (1, 2 and 3, 4; 1 thread),
    their points with their own errors."""
    sc = json.loads((RESULTS / "calibration_scatter.json").read_text())["flow_curves"][tag]
    out = []
    for seeds in ((1, 2), (3, 4)):
        pts = [dict(p) for p in sc["points"] if p["seed"] in seeds]
        out.append((f"{tag} {seeds[0]},{seeds[1]}", {"options": {"n_threads": 1, "seeds": list(seeds), "dense_I_max": 0.3},
                                                     "points": pts}))
    return out


def _slim(rep):
    """A `shape_reproducibility` result without the per-point data (the runs' constants, per-seed
    values, checks, summary, realizations)."""
    return {k: rep[k] for k in ("shape", "error_floor", "scale", "per_seed_constants", "rule", "targets", "checks", "summary",
                                "realizations", "runs")}


def record(out_dir) -> dict:
    from coupling_studies.calibration import (reanalyse, shape_reproducibility,
                                              widen_to_realizations)
    from coupling_studies.report import to_jsonable
    from hopperfem.provenance import markdown_line, provenance  # noqa: F401  (markdown_line: markdown())

    runs = _recorded_runs()
    rec = {"provenance": provenance(ROOT),
           "what": ("Issue 15's reproducibility target under analysis options of the rheometer calibration (errors "
                    "floored at the strain noise, one mu(I), Phi(I) shape per run with a level per seed), by the rule "
                    "below, from the stored points of the three recorded default runs and of the scatter study's "
                    "schedules L and L2"),
           "command": "python benchmarks/calibration_shared_shape.py --out benchmarks/results",
           "runs": {label: {"file": f, "commit": r.get("commit"), "date": r.get("date"),
                            "threads": r["options"]["n_threads"], "seeds": r["options"]["seeds"]}
                    for (label, f), (_, r) in zip(RUNS, runs)},
           "variants": {}}
    for key, label, shape, floor, scale, before in variants():
        rec["variants"][key] = dict(label=label, computed_before_verdicts=before,
                                    **_slim(shape_reproducibility(runs, shape, floor, scale)))
    A = runs[0][1]
    rep = A["reproducibility"]
    rec["recorded_default"] = {
        "errors": rep["errors"], "summary_runs": rep["summary_runs"], "summary_seeds": rep["summary_seeds"],
        "checks": [{k: c[k] for k in ("compared", "a", "b", "difference", "target", "combined_err", "verdict")}
                   for c in rep["checks"]],
        "constants": {k: A[k] for k in ("mu_s", "mu_s_err", "mu_2", "mu_2_err", "I_0", "I_0_err", "mu_b", "mu_b_err",
                                        "phi_max", "phi_max_err", "phi_a", "phi_a_err", "phi_max_positive",
                                        "phi_max_positive_err", "I_phi", "I_phi_err")},
        "nonlocal_A": {k: A["nonlocal_A"].get(k) for k in ("A", "A_err")}}
    # what the default calibration (A) would become under each shared analysis: the option
    # re-analysis of its points, and its errors widened to the six realizations' per-seed levels
    # as --reproducibility widens the default's
    from coupling_studies.calibration import realization_spread

    keys = ("mu_s", "mu_2", "I_0", "mu_b", "phi_max", "phi_a", "phi_max_positive", "I_phi")
    rec["default_would_become"] = {}
    for key, label, shape, floor, scale, _ in variants():
        if shape != "shared" or not scale:
            continue
        new, *others = [reanalyse(r, shape=shape, error_floor=floor) for _, r in runs]
        spread = realization_spread([(lab, r) for lab, r in zip(("A", "B", "C"), [new] + others)])
        wide = widen_to_realizations(new, spread, ["A", "B", "C"])
        rec["default_would_become"][key] = {
            "analysis": label, "constants": {k: new[k] for k in keys} | {k + "_err": new[k + "_err"] for k in keys},
            "widened_errors": {k: wide[k + "_err"] for k in keys if wide.get(k + "_err") is not None},
            "widened": list(wide["realization_errors"]["constants"]),
            "mu_I_range": new["mu_I_range"], "mu_chi2_reduced": new["mu_chi2_reduced"],
            "phi_positive_chi2_reduced": new["analysis"]["phi_positive_chi2_reduced"],
            "nonlocal_A": {k: wide["nonlocal_A"].get(k) for k in ("A", "A_err")},
            "wall_friction": new["wall_friction"], "wall_friction_err": new["wall_friction_err"]}
    tests = _test_runs()
    if tests:
        rec["independent_tests"] = {label: independent_test(runs, (label, r), f, what) for label, r, f, what in tests}
    rec["scatter_study"] = {}
    for tag in ("L", "L2"):
        sr = _scatter_runs(tag)
        rec["scatter_study"][tag] = {key: _slim(shape_reproducibility(sr, shape, floor, scale))
                                     for key, _, shape, floor, scale, _ in variants()}
    out = Path(out_dir)
    (out / "calibration_shared_shape.json").write_text(json.dumps(to_jsonable(rec), indent=1))
    (out / "calibration_shared_shape.md").write_text(markdown(json.loads(json.dumps(to_jsonable(rec)))))
    return rec


def _fmt(v, d):
    return "—" if v is None else f"{v:.{d}f}"


DIGITS = {"mu_s": 4, "mu_2": 3, "I_0": 3, "mu_b": 3, "phi_max": 4, "phi_a": 3, "phi_max_positive": 4, "I_phi": 3}


def markdown(r: dict) -> str:
    from hopperfem.provenance import markdown_line

    L = []
    w = L.append
    w("# Calibration: issue 15's reproducibility under floored errors and a shared shape")
    w("")
    w(markdown_line(r["provenance"]))
    w("")
    w(r["what"] + ". No DEM run: the stored points re-analysed.")
    w("")
    w(f"Command: `{r['command']}`")
    w("")
    w("Runs: " + "; ".join(f"{k} `{v['file']}` (seeds {', '.join(map(str, v['seeds']))}, {v['threads']} thread"
                           f"{'s' if v['threads'] > 1 else ''}, commit {v['commit'][:7]})" for k, v in r["runs"].items()))
    w("")
    rule = r["variants"]["shared"]["rule"]
    w(f"Rule (written before the verdicts were computed): {rule}.")
    w("")
    w("## Constants per run and per seed")
    w("")
    w("| analysis | run | μ_s | μ_2 | I_0 | φ_max | a | φ_max (positive form) | I_φ | μ(I) χ²/dof | per seed μ_s | "
      "per seed φ_max |")
    w("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key, v in r["variants"].items():
        for run in v["runs"]:
            seeds = sorted(run["per_seed"], key=int)
            w(f"| {key} | {run['label']} | {run['mu_s']:.4f} ± {run['mu_s_err']:.4f} | {run['mu_2']:.3f} ± "
              f"{run['mu_2_err']:.3g} | {run['I_0']:.3f} ± {run['I_0_err']:.3g} | {run['phi_max']:.4f} ± "
              f"{run['phi_max_err']:.4f} | {run['phi_a']:.3f} | {run['phi_max_positive']:.4f} ± "
              f"{run['phi_max_positive_err']:.4f} | {run['I_phi']:.3f} | {run['mu_chi2_reduced']:.2f} | "
              + ", ".join(f"{s}: {run['per_seed'][s]['mu_s']:.4f} ± {run['per_seed'][s]['mu_s_err']:.4f}" for s in seeds)
              + " | " + ", ".join(f"{s}: {run['per_seed'][s]['phi_max']:.4f} ± {run['per_seed'][s]['phi_max_err']:.4f}"
                                  for s in seeds) + " |")
    w("")
    w("Analyses: " + "; ".join(f"**{k}**: {v['label']}" + ("" if v["computed_before_verdicts"] else
                                                             " (added after the first verdicts were seen)")
                               for k, v in r["variants"].items())
      + ". The first verdicts seen were those of current, floored, shared_no_scale and dense_slope (without the "
        "scale factors then); the scale factors were added to the shared analyses because the positive Φ(I) form "
        "fitted with χ²/dof 54 on run A without them.")
    w("")
    w("## Checks (MET / MISSED under the rule; 'shared': not a per-seed constant of that analysis)")
    w("")
    names = [c["compared"] for c in r["variants"]["current"]["checks"]]
    keys = list(r["variants"])
    w("Each cell: difference (target; 2 one-sigma errors of the difference) verdict.")
    w("")
    _checks_table(r["variants"], names, w)
    w("")
    w("| summary | " + " | ".join(keys) + " |")
    w("|---|" + "---|" * len(keys))
    for lv in ("seeds", "same seed", "runs"):
        w(f"| {lv} | " + " | ".join(", ".join(f"{c} {v['summary'][lv][c]}" for c in v["summary"][lv]
                                              if v["summary"][lv][c] is not None) for v in r["variants"].values()) + " |")
    w("| all | " + " | ".join(v["summary"]["all"] for v in r["variants"].values()) + " |")
    w("")
    rd = r["recorded_default"]
    w(f"Recorded verdicts of the default analysis (calibration.json's reproducibility block, errors {rd['errors']}): "
      f"runs {rd['summary_runs']}, single seeds {rd['summary_seeds']}.")
    w("")
    w("## Spread over the realizations against the stated errors")
    w("")
    w("| analysis | constant | per-seed sd (n) | rms stated per-seed error | ratio | sd of the run values | rms run error |")
    w("|---|---|---|---|---|---|---|")
    for key, v in r["variants"].items():
        for c, row in v["realizations"].items():
            s, u = row.get("seeds"), row.get("runs")
            d = DIGITS.get(c, 3) + 1
            w(f"| {key} | {c} | " + ("shared | — | —" if s is None else
                                     f"{s['sd']:.{d}f} ({s['n']}) | {s['rms_stated_err']:.{d}f} | {s['ratio']:.2f}")
              + f" | {u['sd']:.{d}f} | {u['rms_stated_err']:.{d}f} |")
    w("")
    for t in r.get("independent_tests", {}).values():
        _markdown_test(t, w)
    w("## The default calibration (A) under the shared analyses")
    w("")
    w("Its errors as stated, and widened (w.) to the spread of the six realizations' per-seed levels as "
      "`--reproducibility` widens the default's (" + ", ".join(next(iter(r["default_would_become"].values()))["widened"])
      + "); the recorded default is widened.")
    w("")
    nbs = r["default_would_become"]
    w("| constant | now (recorded) | " + " | ".join(nbs) + " |")
    w("|---|---|" + "---|" * len(nbs))
    rd = r["recorded_default"]
    now = rd["constants"]
    for k, d in DIGITS.items():
        cells = []
        for nb in nbs.values():
            wid = nb["widened_errors"].get(k)
            cells.append(f"{nb['constants'][k]:.{d}f} ± {nb['constants'][k + '_err']:.{d}f}"
                         + ("" if wid is None or round(wid, d) == round(nb["constants"][k + "_err"], d)
                            else f" (w. {wid:.{d}f})"))
        w(f"| {k} | {now[k]:.{d}f} ± {now[k + '_err']:.{d}f} | " + " | ".join(cells) + " |")
    na = rd["nonlocal_A"]
    w(f"| nonlocal A (w.) | {_fmt(na['A'], 3)} ± {_fmt(na['A_err'], 3)} | "
      + " | ".join(f"{_fmt(nb['nonlocal_A']['A'], 3)} ± {_fmt(nb['nonlocal_A']['A_err'], 3)}" for nb in nbs.values()) + " |")
    w("| μ(I) range, χ²/dof | | " + " | ".join(f"{nb['mu_I_range'][0]:.3g} … {nb['mu_I_range'][1]:.3g}, "
                                               f"{nb['mu_chi2_reduced']:.2f}" for nb in nbs.values()) + " |")
    w("| positive-form χ²/dof | | " + " | ".join(f"{nb['phi_positive_chi2_reduced']:.2f}" for nb in nbs.values()) + " |")
    w(f"| μ_w | {next(iter(nbs.values()))['wall_friction']:.3f} ± {next(iter(nbs.values()))['wall_friction_err']:.3f} "
      "| unchanged (wall cell) |" + " |" * (len(nbs) - 1))
    w("")
    w("## The scatter study's schedules L and L2 (seeds 1–4, 1 thread, in pairs 1,2 and 3,4)")
    w("")
    w("| schedule | analysis | per seed μ_s | per seed φ_max | seed checks | the two pairs' μ_s, I_0 | MISSED between "
      "the pairs |")
    w("|---|---|---|---|---|---|---|")
    for tag, vv in r["scatter_study"].items():
        for key, v in vv.items():
            ps = {s: f for run in v["runs"] for s, f in run["per_seed"].items()}
            seeds = sorted(ps, key=int)
            sc = [c for c in v["checks"] if c["level"] == "seeds" and c["verdict"] != "shared"
                  and c["compared"].split(":")[0] in ("mu_s", "phi_max")]
            w(f"| {tag} | {key} | " + ", ".join(f"{ps[s]['mu_s']:.4f}" for s in seeds) + " | "
              + ", ".join(f"{ps[s]['phi_max']:.4f}" for s in seeds) + " | "
              + "; ".join(f"{c['compared'].split(':')[0]} {c['compared'].split(': ')[1]}: {c['difference']:+.4f} "
                          f"{c['verdict']}" for c in sc) + " | "
              + ", ".join(f"{run['mu_s']:.4f}, {run['I_0']:.3f}" for run in v["runs"]) + " | "
              + (", ".join(f"{c['compared'].split(':')[0]} ({c['difference']:+.4g}, "
                           f"{'beyond the target' if not c['within_target'] else 'beyond 2σ'})" for c in v["checks"]
                           if c["level"] == "runs" and c["verdict"] == "MISSED") or "none") + " |")
    w("")
    return "\n".join(L)


def _checks_table(variants: dict, names, w) -> None:
    """The table of checks ``names`` (rows) under each analysis of ``variants`` (columns); a cell:
    difference (target; 2 one-sigma errors of the difference) verdict."""
    keys = list(variants)
    w("| check | " + " | ".join(keys) + " |")
    w("|---|" + "---|" * len(keys))
    by = {k: {c["compared"]: c for c in v["checks"]} for k, v in variants.items()}
    for n in names:
        cells = []
        for k in keys:
            c = by[k].get(n)
            if c is None:
                cells.append("—")
            elif c["verdict"] == "shared":
                cells.append("shared")
            else:
                d = 4 if n.split(":")[0] in ("mu_s", "phi_max") else 3
                cells.append(f"{c['difference']:+.{d}f} ({c['target']:.{d}f}; {2 * c['combined_err']:.{d}f}) {c['verdict']}")
        w(f"| {n} | " + " | ".join(cells) + " |")


def _markdown_test(t: dict, w) -> None:
    """The section of one independent test run (``record``'s "independent_tests")."""
    run = t["run"]
    lab = run["label"]
    b = run.get("benchmark") or {}
    w(f"## Independent test: run {lab} `{run['file']}` (seeds {', '.join(map(str, run['seeds']))}, {run['threads']} "
      f"thread{'s' if run['threads'] > 1 else ''}, commit {run['commit'][:7]}, {run['date']})")
    w("")
    env = b.get("environment")
    w(t["what"] + "." + (f" `{b['command']}`: {b['cpu_seconds']:.0f} s CPU, {b['wall_seconds']:.0f} s wall"
                         if b else "")
      + (f" on {env['cpu']} ({env['cpus']} cores), Python {env['python']}, "
         + ", ".join(f"{k} {v}" for k, v in env["packages"].items()) if env else "") + (f"; {run['steady_points']['steady']} of {run['steady_points']['total']} "
                                          "points steady." if run.get("steady_points") else "."))
    w("")
    w("| analysis | μ_s | μ_2 | I_0 | φ_max | a | φ_max (positive form) | I_φ | μ(I) χ²/dof | per seed μ_s | per seed φ_max |")
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    for key, v in t["variants"].items():
        x = v["run"]
        seeds = sorted(x["per_seed"], key=int)
        w(f"| {key} | {x['mu_s']:.4f} ± {x['mu_s_err']:.4f} | {x['mu_2']:.3f} ± {x['mu_2_err']:.3g} | {x['I_0']:.3f} ± "
          f"{x['I_0_err']:.3g} | {x['phi_max']:.4f} ± {x['phi_max_err']:.4f} | {x['phi_a']:.3f} | "
          f"{x['phi_max_positive']:.4f} ± {x['phi_max_positive_err']:.4f} | {x['I_phi']:.3f} | {x['mu_chi2_reduced']:.2f} | "
          + ", ".join(f"{s}: {x['per_seed'][s]['mu_s']:.4f} ± {x['per_seed'][s]['mu_s_err']:.4f}" for s in seeds) + " | "
          + ", ".join(f"{s}: {x['per_seed'][s]['phi_max']:.4f} ± {x['per_seed'][s]['phi_max_err']:.4f}" for s in seeds)
          + " |")
    w("")
    w(f"Checks that involve run {lab}, by the same rule. Each cell: difference (target; 2 one-sigma errors of the "
      "difference) verdict.")
    w("")
    keys = list(t["variants"])
    _checks_table(t["variants"], [c["compared"] for c in t["variants"]["current"]["checks"]], w)
    w("")
    w("| summary | " + " | ".join(keys) + " |")
    w("|---|" + "---|" * len(keys))
    for lv in ("seeds", "same seed", "runs"):
        if all(v["summary"][lv][c] is None for v in t["variants"].values() for c in v["summary"][lv]):
            continue
        w(f"| {lab}: {lv} | " + " | ".join(", ".join(f"{c} {v['summary'][lv][c]}" for c in v["summary"][lv]
                                                  if v["summary"][lv][c] is not None) for v in t["variants"].values()) + " |")
    w(f"| {lab}: all | " + " | ".join(v["summary"]["all"] for v in t["variants"].values()) + " |")
    w("| all four runs' checks | " + " | ".join(v["summary_four_runs"]["all"] for v in t["variants"].values()) + " |")
    w("")
    w("The four runs' constants (" + ", ".join(next(iter(t["variants"].values()))["spread"]["mu_s"]["runs"])
      + "): range (max − min; for μ_2, I_0 also relative to the mean), standard deviation of the run values, rms "
        "stated run error.")
    w("")
    w("| analysis | constant | values | range | sd of the runs | rms run error |")
    w("|---|---|---|---|---|---|")
    for key, v in t["variants"].items():
        for c, sp in v["spread"].items():
            d = DIGITS.get(c, 3)
            u = v["realizations"][c]["runs"]
            rel = "" if c in ("mu_s", "phi_max") else f" ({100 * sp['range'] / sp['mean']:.0f} %)"
            w(f"| {key} | {c} | " + ", ".join(f"{x:.{d}f}" for x in sp["values"]) + f" | {sp['range']:.{d}f}{rel} | "
              f"{u['sd']:.{d + 1}f} | {u['rms_stated_err']:.{d + 1}f} |")
    w("")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(RESULTS))
    a = ap.parse_args(argv)
    record(a.out)
    print(f"wrote {Path(a.out) / 'calibration_shared_shape.json'} and .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

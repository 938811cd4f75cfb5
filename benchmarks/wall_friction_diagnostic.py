"""What the wall normal stress misfit points to: the FEM with the wall friction its DEM hopper mobilises.

The comparison's FEM takes its wall friction from the wall-friction cell (`hopperfem calibrate`,
mu_w of the calibration), never from the hopper it is compared with. Its DEM hopper wall mobilises
less: tau_w / sigma_n averaged over the hopper wall (`metrics.wall.dem_hopper_wall_friction`, a
diagnostic of every comparison). This script solves the dilatant law again on the same hoppers
with that mobilised value as mu_w and reports both solves' misfits side by side. The second solve
uses a number measured in the DEM hopper itself: it is a diagnostic, not a prediction.

Hoppers: the default main job (`hopperfem compare`, wedge30) and every hopper of the recorded
outlet study (`--study`), each with its DEM run read from a RunCache (``--cache`` for the main job,
``--study-cache`` for the study; a hopper whose run is not cached is computed there, the main job's
in ~2 minutes, the study's up to ~6). The prediction's solve is checked against the record it
repeats (the main job's `compare_wedge30.json`, the study's rows) before its row is written.

Usage::

    PYTHONPATH=. python benchmarks/wall_friction_diagnostic.py --cache results/cache \\
        --study-cache results/cache

Writes ``benchmarks/results/wall_friction_diagnostic.json`` and ``.md`` (``--record STEM``).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"
MODEL = "dilatant"


def _solve(pre, mu_w: float) -> dict:
    from coupling_studies.hopper_comparison import model_results

    p = dataclasses.replace(pre, cp=dataclasses.replace(pre.cp, wall_friction=float(mu_w)))
    res, _ = model_results(p, MODEL)
    w, v = res["metrics"]["wall"], res["metrics"]["velocity"]
    return {"mu_w": float(mu_w), "W_fem": res["discharge"]["fem"], "ratio": res["discharge"]["fem"] / pre.W_dem,
            "wall_normal_l2": w["normal_relative_l2_hopper"],
            "wall_normal_mean_difference": w["normal_mean_difference_hopper"],
            "wall_shear_l2": w["shear_relative_l2_hopper"],
            "velocity_l2": v["velocity_relative_l2_flowing"]}


def _hopper(name: str, pre, expected: dict | None) -> dict:
    """Both solves of one prepared hopper; ``expected``: the record's prediction (W_fem and the
    wall normal misfit) that the first solve must repeat."""
    t0 = time.perf_counter()
    row = {"hopper": name, "W_dem": pre.W_dem, "W_dem_err": pre.W_dem_err,
           "mu_w_cell": float(pre.cp.wall_friction), "mu_w_hopper": pre.mu_w_hopper, "error": None}
    try:
        row["cell"] = _solve(pre, pre.cp.wall_friction)
    except Exception as exc:  # a failed prediction: as the record has it
        row["error"] = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
        return row
    if expected is not None:
        for k in ("W_fem", "wall_normal_l2"):
            if abs(row["cell"][k] - expected[k]) > 1e-9 * max(1.0, abs(expected[k])):
                raise RuntimeError(f"{name}: the prediction's {k} {row['cell'][k]!r} is not the record's "
                                   f"{expected[k]!r}: the code or the DEM run differs from the record's")
    try:
        row["hopper_mobilised"] = _solve(pre, pre.mu_w_hopper)
    except Exception as exc:
        row["error"] = f"with the mobilised mu_w: {type(exc).__name__}: {str(exc).splitlines()[0]}"
    row["seconds"] = time.perf_counter() - t0
    return row


def main_job_row(cache: str) -> dict:
    from coupling_studies.hopper_comparison import ComparisonOptions, prepare

    rec = json.loads((RESULTS / "compare_wedge30.json").read_text())
    pre = prepare(rec["case"], ComparisonOptions.for_mode(quick=False, progress=False, cache_dir=cache))
    d = rec["discharge"]
    if pre.W_dem != d["dem"]:
        raise RuntimeError(f"the cached DEM run's rate {pre.W_dem!r} is not compare_wedge30.json's {d['dem']!r}")
    return _hopper("main job wedge30", pre, {"W_fem": d["fem"], "wall_normal_l2":
                                             rec["metrics"]["wall"]["normal_relative_l2_hopper"]})


def study_rows(study: dict, cache: str, progress=print) -> list[dict]:
    from benchmarks.study_hoppers import study_hopper, study_parameters
    from coupling_studies.hopper_comparison import prepare
    from coupling_studies.studies.outlet_cases import BASE_CASES

    par = study_parameters(study)
    rows = []
    for r in study["rows"]:
        if r["model"] != MODEL:
            continue
        g = r["geometry"]
        _, opts = study_hopper(r, par, cache)
        pre = prepare(BASE_CASES[g], opts)
        name = f"study {g} D/d {r['D_over_d']:.1f}"
        expected = None if r["error"] else {"W_fem": r["W_fem"], "wall_normal_l2": r["wall_normal_l2"]}
        row = _hopper(name, pre, expected)
        row["D_over_d"] = r["D_over_d"]
        rows.append(row)
        progress(f"{name}: done")
    return rows


def _md_row(r) -> str:
    if "cell" not in r:
        return f"| {r['hopper']} | {r['mu_w_cell']:.3f} | {r['mu_w_hopper']:.3f} | no solution ({r['error']}) | | | |"
    c, h = r["cell"], r.get("hopper_mobilised")

    def pair(k, f):
        return f"{c[k]:{f}} / " + (f"{h[k]:{f}}" if h else "—")
    return (f"| {r['hopper']} | {r['mu_w_cell']:.3f} | {r['mu_w_hopper']:.3f} | {pair('ratio', '.3f')} | "
            f"{pair('wall_normal_l2', '.3f')} | {pair('wall_normal_mean_difference', '+.3f')} | "
            f"{pair('wall_shear_l2', '.3f')} | {pair('velocity_l2', '.3f')} |")


def main(argv=None) -> int:
    from benchmarks.study_hoppers import record_parser, write_record
    from hopperfem.provenance import provenance

    ap = record_parser(__doc__, "wall_friction_diagnostic")
    a = ap.parse_args(argv)
    prov = provenance()
    t0 = time.perf_counter()
    rows = [main_job_row(a.cache)]
    print(f"{rows[0]['hopper']}: done", flush=True)
    study = json.loads(Path(a.study).read_text())
    if a.study_cache:
        rows += study_rows(study, a.study_cache, progress=lambda s: print(s, flush=True))
    out = {"provenance": prov, "model": MODEL, "study_commit": study["commit"] if a.study_cache else None,
           "main_job_commit": json.loads((RESULTS / "compare_wedge30.json").read_text())["provenance"]["commit"],
           "wall_time_s": time.perf_counter() - t0, "rows": rows}
    write_record(a.record, out, "The dilatant law with the wall friction the DEM hopper mobilises",
                 "Each hopper solved twice: with the wall cell's mu_w (the prediction, as recorded) and with the DEM "
                 "hopper wall's mean tau_w/sigma_n (a diagnostic: a number from the hopper itself). Pairs are "
                 "cell / mobilised.",
                 ["hopper", "mu_w cell", "mu_w mobilised", "W_FEM/W_DEM", "wall normal L2",
                  "wall normal mean (FEM-DEM)/DEM", "wall shear L2", "velocity L2"],
                 [_md_row(r) for r in rows])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The wall friction at steady sliding (`coupling_studies.wall_cell.steady_wall_friction`) beside
the calibration's tilted wall cell and the friction the DEM hoppers' walls mobilise.

Runs the steady cell at its default slip numbers (S = V/√(P/ρ_s) from 0.01 to 1) for the
calibration's grain and particle-wall friction: at the calibration's pressure (500 Pa) with four
seeds, at 2000 Pa (pressure independence, two seeds) and with a layer twice as high (12 d, two
seeds). Each run is one process (``--processes``, default 2); the numbers do not depend on it.
The tilted cell's levels are read from the recorded ``calibration.json`` and the hoppers'
mobilised friction from ``wall_contacts.json`` (nothing of them is re-run).

Usage::

    PYTHONPATH=. python benchmarks/wall_cell_steady.py [--processes 2] [--record STEM]
    PYTHONPATH=. python benchmarks/wall_cell_steady.py --plot-only [--record STEM]

Writes ``benchmarks/results/wall_cell_steady.json`` and ``.md`` (the default STEM) and the plot
``STEM/figures/levels.png`` (`coupling_studies.wall_cell.plot_steady_wall` of every level, with
the hoppers' walls at their rolling fraction from ``wall_contacts.json``); ``--plot-only``
re-draws the plot from the recorded JSON without running anything.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"

#: (label, pressure [Pa], layer height [d], seeds)
RUNS = (("P 500 Pa, 6 d", 500.0, 6.0, (1, 2, 3, 4)),
        ("P 2000 Pa, 6 d", 2000.0, 6.0, (1, 2)),
        ("P 500 Pa, 12 d", 500.0, 12.0, (1, 2)))


def _one(job):
    from coupling_studies.wall_cell import SteadyWallOptions, steady_wall_friction
    from dem.rheometer import ShearCell

    label, pressure, height, seed = job
    t0, c0 = time.perf_counter(), time.process_time()
    res = steady_wall_friction(SteadyWallOptions(pressure=pressure, layer_height=height), ShearCell(), seeds=(seed,),
                               progress=lambda m: print(f"  [{label}] {m}", flush=True))
    return label, seed, res["levels"], time.perf_counter() - t0, time.process_time() - c0


def main(argv=None) -> int:
    from coupling_studies.wall_cell import ROLLING_STATE, SteadyWallOptions, level_summary
    from hopperfem.provenance import markdown_line, provenance

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--record", default=str(RESULTS / "wall_cell_steady"))
    ap.add_argument("--plot-only", action="store_true", help="re-draw STEM/figures/levels.png from STEM.json")
    a = ap.parse_args(argv)
    if a.plot_only:
        plot(json.loads(Path(a.record + ".json").read_text()), a.record)
        return 0
    prov = provenance()
    jobs = [(label, p, h, s) for label, p, h, seeds in RUNS for s in seeds]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.processes) as pool:
        done = list(pool.map(_one, jobs))
    wall = time.perf_counter() - t0
    runs = []
    for label, p, h, seeds in RUNS:
        mine = [r for r in done if r[0] == label]
        levels = [lv for r in mine for lv in r[2]]
        runs.append({"label": label, "pressure": p, "layer_height": h, "seeds": list(seeds), "levels": levels,
                     "summary": level_summary(levels), "cpu_seconds": float(sum(r[4] for r in mine)),
                     "wall_seconds_per_seed": [float(r[3]) for r in mine]})
    cal = json.loads((RESULTS / "calibration.json").read_text())
    contacts = json.loads((RESULTS / "wall_contacts.json").read_text())
    tilted = [{k: lv[k] for k in ("angle_deg", "mu_w", "mu_w_err", "slip_velocity", "slip_number", "normal_stress")}
              for lv in cal["wall_cell"]["levels"]]
    mobilised = [{"hopper": r["hopper"], "upward": r["upward"], "magnitude": r["magnitude"]} for r in contacts["rows"]]
    out = {"provenance": prov, "options": dataclasses.asdict(SteadyWallOptions()),
           "rolling_state_threshold": ROLLING_STATE, "runs": runs, "wall_seconds": wall, "processes": a.processes,
           "tilted_cell": {"commit": cal["commit"], "levels": tilted, "wall_friction": cal["wall_friction"]},
           "hopper_mobilised": {"commit": contacts["provenance"]["commit"], "rows": mobilised}}
    Path(a.record + ".json").write_text(json.dumps(out, indent=1))
    Path(a.record + ".md").write_text(markdown(out, markdown_line(prov)))
    plot(out, a.record)
    print(markdown(out, markdown_line(prov)))
    return 0


def plot(rec: dict, stem: str) -> None:
    """``stem/figures/levels.png``: the record's levels (every run) and the hoppers' walls at their
    rolling fraction."""
    from coupling_studies.wall_cell import plot_steady_wall

    path = Path(stem) / "figures" / "levels.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    contacts = json.loads((RESULTS / "wall_contacts.json").read_text())["rows"]
    hoppers = [{"label": r["hopper"], "rolling_fraction": r["rolling_fraction"], "mu_w": r["upward"]}
               for r in contacts if "rolling_fraction" in r]
    plot_steady_wall([lv for run in rec["runs"] for lv in run["levels"]], path, hoppers,
                     title="steady wall cell: 500 and 2000 Pa, 6 and 12 d layers; DEM hopper walls")


def markdown(rec: dict, prov_line: str) -> str:
    """The record's tables: every level, the summary per run, the tilted cell and the hoppers."""
    L = ["# Wall friction at steady sliding", "", prov_line, "",
         "Steady wall cell (coupling_studies.wall_cell.steady_wall_friction): particle-wall friction "
         f"{rec['options']['wall_friction']}, slip number S = V / sqrt(P/rho_s); state 'rolling' when the first layer's "
         f"rolling fraction exceeds {rec['rolling_state_threshold']}. {rec['processes']} processes, "
         f"{rec['wall_seconds']:.0f} s wall in all.", "",
         "| run | seed | S | mu_w | mu_w (drive) | slip velocity m/s | rolling fraction | state | steady | window t_i |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for run in rec["runs"]:
        for lv in run["levels"]:
            L.append(f"| {run['label']} | {lv['seed']} | {lv['slip_number_target']:g} | {lv['mu_w']:.3f} ± "
                     f"{lv['mu_w_err']:.3f} | {lv['mu_w_drive']:.3f} | {lv['slip_velocity']:.4f} | "
                     f"{lv['rolling_fraction']:.2f} | {lv['state']} | {'yes' if lv['steady'] else 'NO'} | "
                     f"{lv['window_inertial_times']:.0f} |")
    L += ["", "| run | steady levels | rolling share | mu_w all (sd) | rolling: n, mean (sd), range | "
              "sliding: n, mean (sd), range | CPU s |", "|---|---|---|---|---|---|---|"]

    def cell(s):
        if not s["n"]:
            return "0"
        sd = f" ({s['sd']:.3f})" if s["sd"] is not None else ""
        return f"{s['n']}, {s['mean']:.3f}{sd}, {s['min']:.3f}–{s['max']:.3f}"

    for run in rec["runs"]:
        s = run["summary"]
        sd = f" ({s['all']['sd']:.3f})" if s["all"].get("sd") is not None else ""
        L.append(f"| {run['label']} | {s['n_steady']}/{s['n_levels']} | {s['rolling_share']:.2f} | "
                 f"{s['all']['mean']:.3f}{sd} | {cell(s['rolling'])} | {cell(s['sliding'])} | "
                 f"{run['cpu_seconds']:.0f} |")
    t = rec["tilted_cell"]
    L += ["", f"Tilted cell (recorded calibration.json, commit {t['commit'][:7]}; the calibration's wall_friction "
              f"{t['wall_friction']:.3f}):", "", "| tilt deg | mu_w | slip velocity m/s | slip number |", "|---|---|---|---|"]
    L += [f"| {lv['angle_deg']:g} | {lv['mu_w']:.3f} ± {lv['mu_w_err']:.3f} | {lv['slip_velocity']:.3f} | "
          f"{lv['slip_number']:.2f} |" for lv in t["levels"]]
    h = rec["hopper_mobilised"]
    L += ["", f"DEM hopper walls (wall_contacts.json, commit {h['commit'][:7]}):", "",
          "| hopper | sum F_t,up / sum F_n | sum abs(F_t) / sum F_n |", "|---|---|---|"]
    L += [f"| {r['hopper']} | {r['upward']:.3f} | {r['magnitude']:.3f} |" for r in h["rows"]]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())

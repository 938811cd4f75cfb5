"""Steady-solve scaling on the standard 30-degree wedge and cone (glass beads, no-slip walls).

For each case and mesh size (outlet refinement ratio of the case kept) one solve runs in a fresh
subprocess, which reports unknowns, iterations, assembly and linear-solve time and its peak
resident memory. Writes benchmarks/results/flow_scaling.json and .md with the fitted exponent
of total time vs unknowns.

    python benchmarks/flow_scaling.py [--sizes 0.004 0.002 0.0014 0.001] [--cases wedge30 cone30]
        [--solvers pardiso superlu] [--superlu-min-size 0.002]

Each row reports wall and process CPU time (the machine may be shared: CPU time is the
load-independent figure). ``--solvers`` defaults to PARDISO (when pypardiso is installed) and
SuperLU; ``--superlu-min-size`` skips SuperLU below that mesh size (it is the slow one).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _one(case_name, size, wall, solver_name, queue):
    from hopperfem.cases import load_case
    from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady
    from hopperfem.material import GLASS_BEADS_3MM

    case = load_case(case_name)
    old = case.mesh_options
    case = case.with_mesh_options(element_size=size, outlet_element_size=old.outlet_element_size / old.element_size * size,
                                  refinement_distance=None)
    try:
        queue.put(_measure(case_name, case, size, wall, solver_name))
    except Exception as exc:  # report the failure instead of hanging the parent
        queue.put({"case": case_name, "size": size, "solver": solver_name, "error": f"{type(exc).__name__}: {str(exc)[:300]}"})


def _measure(case_name, case, size, wall, solver_name):
    from hopperfem.conditions import wall_keywords
    from hopperfem.flow import SolverOptions, hopper_conditions, linear_solver_by_name, solve_steady
    from hopperfem.material import GLASS_BEADS_3MM

    t0 = time.perf_counter()
    mesh = case.mesh()
    t_mesh = time.perf_counter() - t0
    axi = bool(case.geometry.axisymmetric)
    c0, t1 = time.process_time(), time.perf_counter()
    result = solve_steady(mesh, GLASS_BEADS_3MM, hopper_conditions(**wall_keywords(wall), axisymmetric=axi),
                          SolverOptions(axisymmetric=axi), linear_solver=linear_solver_by_name(solver_name))
    cpu, wall_time = time.process_time() - c0, time.perf_counter() - t1
    hist = result.history
    return ({
        "case": case_name, "solver": solver_name, "size": size, "outlet_size": case.mesh_options.outlet_element_size, "wall": wall,
        "n_unknowns": result.n_unknowns, "n_elements": int(mesh.t.shape[1]),
        "linear_solves": len(hist),
        "ptc_iterations": sum(h.stage == "ptc" for h in hist),
        "newton_iterations": sum(h.stage == "newton" for h in hist),
        "mesh_time": t_mesh, "setup_time": result.timings["setup"],
        "assembly_time": result.timings["assembly"], "linear_solve_time": result.timings["linear_solve"],
        "solve_total_time": result.timings["total"], "solve_wall_time": wall_time, "solve_cpu_time": cpu,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "discharge_rate": result.discharge_rate,
    })


def _median_row(runs):
    """The first run with every time (and the peak memory) replaced by the median over runs."""
    if any("error" in r for r in runs):
        return next(r for r in runs if "error" in r)
    import statistics

    row = dict(runs[0])
    for key in row:
        if key.endswith("_time") or key == "peak_rss_mb":
            row[key] = statistics.median(r[key] for r in runs)
    row["repeats"] = len(runs)
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[0.004, 0.002, 0.0014, 0.001])
    parser.add_argument("--cases", nargs="+", default=["wedge30", "cone30"])
    parser.add_argument("--wall", default="no_slip")
    parser.add_argument("--repeat", type=int, default=1, help="runs per row; times are medians")
    parser.add_argument("--solvers", nargs="+", default=None, help="pardiso and/or superlu")
    parser.add_argument("--superlu-min-size", type=float, default=0.0,
                        help="run SuperLU only for mesh sizes >= this [m]")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "flow_scaling"))
    args = parser.parse_args(argv)
    wall = args.wall if args.wall in ("no_slip", "free_slip") else float(args.wall)
    import os

    from hopperfem.linalg import pardiso_available

    solvers = args.solvers or (["pardiso", "superlu"] if pardiso_available() else ["superlu"])
    ctx = mp.get_context("spawn")
    load_before = os.getloadavg()
    rows = []
    for solver_name in solvers:
        for case in args.cases:
            for size in args.sizes:
                if solver_name == "superlu" and size < args.superlu_min_size:
                    continue
                runs = []
                for _ in range(max(1, args.repeat)):
                    queue = ctx.Queue()
                    proc = ctx.Process(target=_one, args=(case, size, wall, solver_name, queue))
                    proc.start()
                    runs.append(queue.get())
                    proc.join()
                    if "error" in runs[-1]:
                        break
                row = _median_row(runs)
                rows.append(row)
                print(json.dumps(row), flush=True)
    import numpy as np

    fits = {}
    failed = [r for r in rows if "error" in r]
    rows = [r for r in rows if "error" not in r]
    for solver_name in solvers:
        for case in args.cases:
            sel = [r for r in rows if r["case"] == case and r["solver"] == solver_name]
            if len(sel) >= 2:
                n = np.log([r["n_unknowns"] for r in sel])
                fits[f"{case} {solver_name}"] = {
                    key: float(np.polyfit(n, np.log([r[key] for r in sel]), 1)[0])
                    for key in ("solve_total_time", "solve_cpu_time", "assembly_time", "linear_solve_time")}
    report = {"machine": {"platform": platform.platform(), "python": platform.python_version(),
                          "cpus": mp.cpu_count(), "load_average_before": load_before,
                          "load_average_after": os.getloadavg()},
              "rows": rows, "failed": failed, "time_exponent_vs_unknowns": fits}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(report, indent=2))
    lines = ["| case | solver | size [m] | unknowns | PTC | Newton | assembly [s] | linear solve [s] | "
             "total wall [s] | total CPU [s] | peak RSS [MB] | W |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['solver']} | {r['size']:.4g} | {r['n_unknowns']} | {r['ptc_iterations']} | "
                     f"{r['newton_iterations']} | {r['assembly_time']:.2f} | {r['linear_solve_time']:.2f} | "
                     f"{r['solve_total_time']:.2f} | {r['solve_cpu_time']:.2f} | {r['peak_rss_mb']:.0f} | "
                     f"{r['discharge_rate']:.5g} |")
    for r in failed:
        lines.append(f"| {r['case']} | {r.get('solver')} | {r['size']:.4g} | failed: {r['error'][:80]} |")
    lines.append("")
    lines.append(f"Machine: {mp.cpu_count()} CPUs; load average (1, 5, 15 min) before "
                 f"{tuple(round(x, 1) for x in load_before)}, after "
                 f"{tuple(round(x, 1) for x in os.getloadavg())} (other jobs shared the machine).")
    lines.append("")
    for case, fit in fits.items():
        lines.append(f"- {case}: wall time ~ unknowns^{fit['solve_total_time']:.2f}, CPU "
                     f"^{fit['solve_cpu_time']:.2f} (assembly ^{fit['assembly_time']:.2f}, linear solve "
                     f"^{fit['linear_solve_time']:.2f})")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

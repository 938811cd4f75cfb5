"""Steady-solve scaling on the standard 30-degree wedge and cone (glass beads, no-slip walls).

For each case and mesh size (outlet refinement ratio of the case kept) one solve runs in a fresh
subprocess, which reports unknowns, iterations, assembly and linear-solve time and its peak
resident memory. Writes benchmarks/results/flow_scaling.json and .md with the fitted exponent
of total time vs unknowns.

    python benchmarks/flow_scaling.py [--sizes 0.004 0.002 0.0014 0.001] [--cases wedge30 cone30]
        [--solvers pardiso superlu] [--superlu-min-size 0.002] [--sequence] [--profile]
        [--compare-tree DIR --compare-label LABEL]

Solvers: ``pardiso`` (the symbolic analysis reused while the sparsity pattern stays),
``pardiso_fresh`` (the analysis redone for every matrix: what calling ``pypardiso`` did),
``superlu``. ``--sequence`` adds, for each solver, the mesh-sequenced solve
(:func:`hopperfem.sequencing.solve_sequence`, three levels, factor 2, the row's mesh the
finest): its times include the coarse levels. ``--profile`` writes a cProfile summary (top
functions by internal time) into each row.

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


def _one(case_name, size, wall, solver_name, queue, sequence=False, profile=False, tree=None):
    if tree is not None:  # the hopperfem of another source tree (--compare-tree)
        sys.path.insert(0, str(tree))
    from hopperfem.cases import load_case
    from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady
    from hopperfem.material import GLASS_BEADS_3MM

    case = load_case(case_name)
    old = case.mesh_options
    case = case.with_mesh_options(element_size=size, outlet_element_size=old.outlet_element_size / old.element_size * size,
                                  refinement_distance=None)
    try:
        queue.put(_measure(case_name, case, size, wall, solver_name, sequence, profile))
    except Exception as exc:  # report the failure instead of hanging the parent
        queue.put({"case": case_name, "size": size, "solver": solver_name, "error": f"{type(exc).__name__}: {str(exc)[:300]}"})


def _linear_solver(name):
    from hopperfem.linalg import PardisoSolver, linear_solver_by_name

    return PardisoSolver(reuse_analysis=False) if name == "pardiso_fresh" else linear_solver_by_name(name)


def _profile_summary(profiler, n=12):
    import io
    import pstats

    stream = io.StringIO()
    stats = pstats.Stats(profiler, stream=stream)
    rows = []
    for (path, line, func), (cc, nc, tt, ct, _) in sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:n]:
        rows.append({"function": f"{Path(path).name}:{line}({func})", "calls": nc,
                     "tottime": round(tt, 3), "cumtime": round(ct, 3)})
    return rows


def _measure(case_name, case, size, wall, solver_name, sequence=False, profile=False):
    import cProfile

    from hopperfem.conditions import wall_keywords
    from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady
    from hopperfem.material import GLASS_BEADS_3MM
    from hopperfem.sequencing import mesh_ladder, solve_sequence

    t0 = time.perf_counter()
    options = case.mesh_options
    if options.refinement_distance is None:
        options = type(options)(**{**options.__dict__,
                                   "refinement_distance": options.resolved_refinement_distance(case.geometry)})
    meshes = mesh_ladder(case.geometry, options, 3 if sequence else 1, 2.0)
    mesh = meshes[-1]
    t_mesh = time.perf_counter() - t0
    axi = bool(case.geometry.axisymmetric)
    bcs = hopper_conditions(**wall_keywords(wall), axisymmetric=axi)
    solver = _linear_solver(solver_name)
    profiler = cProfile.Profile(time.process_time) if profile else None
    c0, t1 = time.process_time(), time.perf_counter()
    if profiler:
        profiler.enable()
    if sequence:
        results = solve_sequence(meshes, GLASS_BEADS_3MM, bcs, SolverOptions(axisymmetric=axi), solver)
    else:
        results = [solve_steady(mesh, GLASS_BEADS_3MM, bcs, SolverOptions(axisymmetric=axi),
                                linear_solver=solver)]
    if profiler:
        profiler.disable()
    cpu, wall_time = time.process_time() - c0, time.perf_counter() - t1
    result = results[-1]
    hist = [h for r in results for h in r.history]
    timings = {key: sum(r.timings[key] for r in results) for key in result.timings}
    return ({
        "case": case_name, "solver": solver_name, "sequenced": bool(sequence), "size": size,
        "outlet_size": case.mesh_options.outlet_element_size, "wall": wall,
        "level_unknowns": [r.n_unknowns for r in results],
        "level_linear_solves": [len(r.history) for r in results],
        "profile_top": _profile_summary(profiler) if profiler else None,
        "n_unknowns": result.n_unknowns, "n_elements": int(mesh.t.shape[1]),
        "linear_solves": len(hist), "factorizations": getattr(solver, "factorizations", None),
        "ptc_iterations": sum(h.stage == "ptc" for h in hist),
        "newton_iterations": sum(h.stage == "newton" for h in hist),
        "mesh_time": t_mesh, "setup_time": timings["setup"],
        "assembly_time": timings["assembly"], "linear_solve_time": timings["linear_solve"],
        "solve_total_time": timings["total"], "solve_wall_time": wall_time, "solve_cpu_time": cpu,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "discharge_rate": result.discharge_rate,
    })


def _median_row(runs):
    """The first run with every time (and the peak memory) replaced by the median over runs;
    the per-repeat wall and CPU times kept beside them."""
    if any("error" in r for r in runs):
        return next(r for r in runs if "error" in r)
    import statistics

    row = dict(runs[0])
    for key in row:
        if key.endswith("_time") or key == "peak_rss_mb":
            row[key] = statistics.median(r[key] for r in runs)
    row["repeats"] = len(runs)
    row["repeat_wall_times"] = [r["solve_wall_time"] for r in runs]
    row["repeat_cpu_times"] = [r["solve_cpu_time"] for r in runs]
    row.pop("repeat", None)
    return row


def _medians(rows):
    """One row per (case, size, solver, sequenced): medians over the repeats (interleaved)."""
    groups = {}
    for r in rows:
        groups.setdefault((r.get("code"), r["case"], r["size"], r["solver"], r.get("sequenced")), []).append(r)
    return [_median_row(runs) for runs in groups.values()]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[0.004, 0.002, 0.0014, 0.001])
    parser.add_argument("--cases", nargs="+", default=["wedge30", "cone30"])
    parser.add_argument("--wall", default="no_slip")
    parser.add_argument("--repeat", type=int, default=1, help="runs per row; times are medians")
    parser.add_argument("--solvers", nargs="+", default=None, help="pardiso and/or superlu")
    parser.add_argument("--superlu-min-size", type=float, default=0.0,
                        help="run SuperLU only for mesh sizes >= this [m]")
    parser.add_argument("--sequence", action="store_true",
                        help="also the mesh-sequenced solve (3 levels, factor 2) per solver")
    parser.add_argument("--profile", action="store_true", help="cProfile summary in each row")
    parser.add_argument("--compare-tree", default=None,
                        help="another source tree whose hopperfem runs every row too (before/after)")
    parser.add_argument("--compare-label", default="before",
                        help="the code label of the --compare-tree rows (this tree's rows: 'current')")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "flow_scaling"))
    args = parser.parse_args(argv)
    wall = args.wall if args.wall in ("no_slip", "free_slip") else float(args.wall)
    import os

    from hopperfem.linalg import pardiso_available

    solvers = args.solvers or (["pardiso", "superlu"] if pardiso_available() else ["superlu"])
    from hopperfem.provenance import markdown_line, provenance

    record = provenance()
    ctx = mp.get_context("spawn")
    load_before = os.getloadavg()
    rows = []
    modes = [False, True] if args.sequence else [False]
    trees = [(args.compare_label, Path(args.compare_tree).resolve())] if args.compare_tree else []
    trees.append(("current", None))
    for case in args.cases:
        for size in args.sizes:
            for repeat in range(max(1, args.repeat)):  # the variants of one row side by side
                for solver_name in solvers:
                    if solver_name == "superlu" and size < args.superlu_min_size:
                        continue
                    for sequence in modes:
                        for label, tree in trees:
                            queue = ctx.Queue()
                            proc = ctx.Process(target=_one, args=(case, size, wall, solver_name, queue,
                                                                  sequence, args.profile, tree))
                            proc.start()
                            run = queue.get()
                            proc.join()
                            run.setdefault("sequenced", sequence)
                            run["code"] = label
                            run["repeat"] = repeat
                            rows.append(run)
                            print(json.dumps({k: v for k, v in run.items() if k != "profile_top"}),
                                  flush=True)
    rows = _medians(rows)
    import numpy as np

    fits = {}
    failed = [r for r in rows if "error" in r]
    rows = [r for r in rows if "error" not in r]
    keys = ("solve_total_time", "solve_cpu_time", "assembly_time", "linear_solve_time")
    for label, _ in trees:
        for solver_name in solvers:
            for case in args.cases:
                for sequence in modes:
                    sel = [r for r in rows if r["case"] == case and r["solver"] == solver_name
                           and r["sequenced"] == sequence and r.get("code") == label]
                    if len(sel) >= 2:
                        n = np.log([r["n_unknowns"] for r in sel])
                        fits[f"{label}: {case} {solver_name}{' sequenced' if sequence else ''}"] = {
                            key: float(np.polyfit(n, np.log([r[key] for r in sel]), 1)[0]) for key in keys}
    compared = None
    if args.compare_tree:
        from hopperfem.provenance import git_commit

        compared = {"label": args.compare_label, "tree": str(Path(args.compare_tree).resolve()),
                    "commit": git_commit(Path(args.compare_tree)) if (Path(args.compare_tree) / ".git").exists()
                    else (Path(args.compare_tree) / "COMMIT").read_text().strip()
                    if (Path(args.compare_tree) / "COMMIT").exists() else None}
    report = {"provenance": record, "compared_tree": compared, "command": "python benchmarks/flow_scaling.py " + " ".join(argv or sys.argv[1:]),
              "machine": {"platform": platform.platform(), "python": platform.python_version(),
                          "cpus": mp.cpu_count(), "load_average_before": load_before,
                          "load_average_after": os.getloadavg()},
              "rows": rows, "failed": failed, "time_exponent_vs_unknowns": fits}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(report, indent=2))
    lines = ["| code | case | solver | sequenced | size [m] | unknowns | PTC | Newton | assembly [s] | linear solve [s] | "
             "total wall [s] | total CPU [s] | peak RSS [MB] | W |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.get('code', 'current')} | {r['case']} | {r['solver']} | {'yes' if r['sequenced'] else 'no'} | {r['size']:.4g} | "
                     f"{r['n_unknowns']} | {r['ptc_iterations']} | "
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
    lines.append("")
    lines.append(markdown_line(record))
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

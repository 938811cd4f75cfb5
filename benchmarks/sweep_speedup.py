"""Wall time of a 16-case steady-FEM sweep on a LocalCluster with 1 and 2 workers.

Usage (from the repository root)::

    PYTHONPATH=. python benchmarks/sweep_speedup.py [--repeats R] [--quick]

Each run uses a fresh cache, so every case is computed; the wall time includes starting and
closing the LocalCluster.  With R > 1 the median over repeats is reported (1 and 2 workers
alternate within each repeat, so both see the same machine load).  Writes
``benchmarks/results/sweep_speedup.json`` and ``.md`` with the machine load beside the times;
on a machine shared with other jobs the speed-up is bounded by the free cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coupling_studies.studies.cases import hopper_flow_case  # noqa: E402
from coupling_studies.sweep import ClusterOptions, grid, run_sweep  # noqa: E402
from hopperfem.provenance import markdown_line, provenance  # noqa: E402


def benchmark_cases(quick: bool = False) -> list[dict]:
    """16 small cases: wedge and cone × 4 half-angles × 2 wall frictions (4 with --quick)."""
    axes = grid(geometry=["wedge", "cone"], half_angle_deg=[20.0, 35.0, 50.0, 65.0],
                wall_friction_deg=[10.0, 20.0])
    if quick:
        axes = axes[::4]
    common = dict(outlet_size=0.02, bin_size=0.06, bin_height=0.01, material={"law": "glass_beads"},
                  mesh_size=0.006, outlet_mesh_size=0.003, solver={}, criterion={}, depth=0.012)
    return [{**c, **common} for c in axes]


def one_run(cases, n_workers: int) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        start = time.perf_counter()
        result = run_sweep(hopper_flow_case, cases, cache, progress=False,
                           cluster=ClusterOptions(n_workers=n_workers, processes=True),
                           description=f"bench{n_workers}")
        wall = time.perf_counter() - start
    return {"wall_time_s": wall, "n_failed": len(result.failed),
            "case_times_s": [r.elapsed_s for r in result.results],
            "discharge_rates": [r.value["discharge_rate"] if r.ok else None for r in result.results],
            "errors": [r.error for r in result.failed]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="4 cases instead of 16 (smoke test)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "sweep_speedup"))
    args = parser.parse_args(argv)
    cases = benchmark_cases(args.quick)
    runs = {1: [], 2: []}
    load_before = os.getloadavg()
    for repeat in range(args.repeats):
        for n in (1, 2):
            run = one_run(cases, n)
            runs[n].append(run)
            print(f"repeat {repeat}: {n} worker(s): {run['wall_time_s']:.1f} s, "
                  f"{run['n_failed']} failed", flush=True)
    load_after = os.getloadavg()
    t1 = statistics.median(r["wall_time_s"] for r in runs[1])
    t2 = statistics.median(r["wall_time_s"] for r in runs[2])
    w1, w2 = runs[1][0]["discharge_rates"], runs[2][0]["discharge_rates"]
    diffs = [abs(a - b) / abs(a) for a, b in zip(w1, w2) if a is not None and b is not None]
    summary = {
        "n_cases": len(cases), "repeats": args.repeats,
        "wall_time_1_worker_s": t1, "wall_time_2_workers_s": t2, "speedup": t1 / t2,
        "median_case_time_1_worker_s": statistics.median(runs[1][0]["case_times_s"]),
        "median_case_time_2_workers_s": statistics.median(runs[2][0]["case_times_s"]),
        "max_relative_difference_discharge_1_vs_2": max(diffs) if diffs else None,
        "failed": {n: sum(r["n_failed"] for r in runs[n]) for n in runs},
        "cpu_count": os.cpu_count(), "load_average_before": load_before,
        "load_average_after": load_after, "python": platform.python_version(),
        "cases": cases, "runs": runs,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    prov = provenance()
    out.with_suffix(".json").write_text(json.dumps({"provenance": prov, **summary}, indent=1))
    out.with_suffix(".md").write_text(
        f"# Sweep speed-up ({len(cases)} steady FEM cases, LocalCluster)\n\n"
        f"| workers | wall time [s] | median case time [s] |\n|---|---|---|\n"
        f"| 1 | {t1:.1f} | {summary['median_case_time_1_worker_s']:.1f} |\n"
        f"| 2 | {t2:.1f} | {summary['median_case_time_2_workers_s']:.1f} |\n\n"
        f"Speed-up 1 -> 2 workers: **{t1 / t2:.2f}** (median of {args.repeats} repeat(s)).\n\n"
        f"Machine: {os.cpu_count()} CPUs; load average (1, 5, 15 min) before "
        f"{tuple(round(x, 1) for x in load_before)}, after {tuple(round(x, 1) for x in load_after)}."
        f" Largest relative difference of a discharge rate between the two runs: "
        f"{summary['max_relative_difference_discharge_1_vs_2']}.\n\n{markdown_line(prov)}\n")
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Cold start: how much of a first run is numba compilation.

Each workload runs twice in a fresh process with ``NUMBA_CACHE_DIR`` pointed at one new, empty
directory: the first run compiles every kernel it meets and writes the cache (cold), the second
loads it (warm, what every later run of a checkout costs). The compilation is the difference of
the two CPU times (user + system of the child process, robust on a shared machine; wall times are
given beside). Workloads:

* ``simulation``: one 1-thread `dem.simulation.Simulation` (125 grains in a box, 20 steps): the
  kernels every DEM run needs;
* ``compare_quick``: ``hopperfem compare --quick --model dilatant --no-cache``: the kernel
  families of the main job (DEM hopper with recycling, averaging, the dilatant law's compiled
  element blocks) on a tiny case, so its run time beyond compilation is small.

Usage::

    PYTHONPATH=. python benchmarks/compile_time.py                      # both workloads
    PYTHONPATH=. python benchmarks/compile_time.py --workloads simulation
    PYTHONPATH=. python benchmarks/compile_time.py --repeats 3 --baseline /path/to/other/checkout

``--baseline``: a checkout of another commit measured alternately with this one (this, baseline,
this, ...), each workload ``--repeats`` times; each side reports the repeat of median compilation.

Writes ``benchmarks/results/compile_time.json`` and ``compile_time.md`` (with the parameters).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"

SIMULATION_SNIPPET = """
import numpy as np
from dem.params import Material, SimulationParams
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import WallSet
rng = np.random.default_rng(11)
g = np.stack(np.meshgrid(np.arange(5), np.arange(5), np.arange(5), indexing="ij"), -1).reshape(-1, 3)
x = (g - np.array([2.0, 2.0, 0.0])) * 0.0045 + np.array([0, 0, 0.004]) + rng.uniform(-3e-4, 3e-4, g.shape)
st = ParticleState.monodisperse(x, 0.002, 2500.0, v=rng.normal(scale=0.1, size=x.shape))
mat = Material(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=2500.0, restitution=0.5, friction=0.5)
lo, hi = (-0.015, -0.015, 0.0), (0.015, 0.015, 0.05)
params = SimulationParams(dt=1e-5, box_lo=lo, box_hi=hi, n_threads=1)
sim = Simulation(st, [mat], params, walls=WallSet.box(lo, hi, open_faces=("z+",)))
sim.run(20)
"""

WORKLOADS = {
    "simulation": [sys.executable, "-c", SIMULATION_SNIPPET],
    "compare_quick": [sys.executable, "-c", "import sys; from hopperfem.cli import main; sys.exit(main())",
                      "compare", "--quick", "--model", "dilatant", "--no-cache", "--no-progress"],
}


COMMANDS = {"simulation": "python -c <one 1-thread Simulation, 125 grains, 20 steps>",
            "compare_quick": "hopperfem compare --quick --model dilatant --no-cache --no-progress"}


def timed_child(cmd: list[str], env: dict, cwd: Path) -> dict:
    """Run ``cmd`` to completion; its wall time and the CPU time (user + system) it used."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"workload {cmd[:4]} failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu}


def measure(name: str, root: Path = ROOT) -> dict:
    with tempfile.TemporaryDirectory(prefix="numba_cold_") as cache, \
            tempfile.TemporaryDirectory(prefix="compile_run_") as work:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, NUMBA_NUM_THREADS="1",
                   DEM_COMPILE_NOTICE="0", PYTHONPATH=str(root), HOPPERFEM_CACHE=str(Path(work) / "cache"))
        cold = timed_child(WORKLOADS[name], env, Path(work))
        print(f"{name} ({root}): cold {cold['cpu_s']:.1f} s CPU ({cold['wall_s']:.1f} s wall)", flush=True)
        warm = timed_child(WORKLOADS[name], env, Path(work))
        print(f"{name} ({root}): warm {warm['cpu_s']:.1f} s CPU ({warm['wall_s']:.1f} s wall)", flush=True)
    return {"workload": name, "command": COMMANDS[name],
            "cold": cold, "warm": warm, "compile_cpu_s": cold["cpu_s"] - warm["cpu_s"]}


def median_repeat(runs: list[dict]) -> dict:
    """The run of median compilation (odd counts; the lower middle one otherwise), with every
    repeat's compilation beside it."""
    ordered = sorted(runs, key=lambda r: r["compile_cpu_s"])
    return dict(ordered[(len(ordered) - 1) // 2], repeats_compile_cpu_s=[r["compile_cpu_s"] for r in runs])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workloads", nargs="+", choices=sorted(WORKLOADS), default=["simulation", "compare_quick"])
    ap.add_argument("--out", type=Path, default=RESULTS / "compile_time")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--baseline", type=Path, help="another checkout, measured alternately with this one")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats = {args.repeats} must be >= 1")
    if args.baseline is not None and not (args.baseline / "dem" / "simulation.py").is_file():
        ap.error(f"--baseline = {args.baseline} is not a checkout of this project (no dem/simulation.py)")

    from hopperfem.provenance import git_commit, markdown_line, provenance

    prov = provenance()
    load0 = os.getloadavg()
    runs = {name: [] for name in args.workloads}
    base_runs = {name: [] for name in args.workloads}
    for _ in range(args.repeats):
        for name in args.workloads:
            runs[name].append(measure(name))
            if args.baseline is not None:
                base_runs[name].append(measure(name, args.baseline.resolve()))
    results = [median_repeat(runs[name]) for name in args.workloads]
    meta = {"machine": platform.node(), "python": platform.python_version(), "cpus": os.cpu_count(),
            "loadavg_start": load0, "loadavg_end": os.getloadavg(), "numba_threads": 1, "repeats": args.repeats}
    record = {"provenance": prov, "meta": meta, "results": results}
    if args.baseline is not None:
        record["baseline"] = {"commit": git_commit(args.baseline),
                              "results": [median_repeat(base_runs[name]) for name in args.workloads]}
    args.out.with_suffix(".json").write_text(json.dumps(record, indent=2))
    lines = ["# numba compilation on an empty cache (cold start)", "", markdown_line(prov), "",
             f"Machine: {meta['cpus']} cores, load {load0[0]:.1f} at the start, {meta['loadavg_end'][0]:.1f} at the end; "
             "one numba thread. Cold = a fresh process on an empty `NUMBA_CACHE_DIR`; warm = the same "
             "command again on the cache the cold run wrote. Compilation = cold − warm CPU time"
             + (f"; each side the repeat of median compilation of {args.repeats}." if args.repeats > 1 else "."), "",
             "| code | workload | command | cold CPU s (wall) | warm CPU s (wall) | compilation, CPU s | per repeat |",
             "|---|---|---|---|---|---|---|"]
    sides = [(prov["commit"][:7] + ("-dirty" if prov["commit"].endswith("-dirty") else ""), results)]
    if args.baseline is not None:
        sides.append((record["baseline"]["commit"][:7] + " (baseline)", record["baseline"]["results"]))
    for code, rows in sides:
        for r in rows:
            per = ", ".join(f"{c:.1f}" for c in r["repeats_compile_cpu_s"])
            lines.append(f"| {code} | {r['workload']} | `{r['command']}` | {r['cold']['cpu_s']:.1f} "
                         f"({r['cold']['wall_s']:.1f}) | {r['warm']['cpu_s']:.1f} ({r['warm']['wall_s']:.1f}) | "
                         f"**{r['compile_cpu_s']:.1f}** | {per} |")
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

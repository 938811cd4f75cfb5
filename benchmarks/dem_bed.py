"""Settled-bed throughput benchmark: the project's DEM against LIGGGHTS on the same bed.

The bed of the DEM issue: N monodisperse spheres (d = 4 mm, rho = 2500 kg/m^3, E = 5 MPa,
nu = 0.3, e = 0.5, mu = 0.5 particle and wall, no rolling friction, `hertz_mindlin`), resting
in a box of five planar walls (open top, as the LIGGGHTS deck), gravity, dt = 1e-5 s. After a
200-step untimed warm-up (which also compiles the kernels), ``--steps`` steps are timed; this is
repeated ``--repeats`` times, interleaving our 1-thread run, our 2-thread run and serial LIGGGHTS
runs so all see the same machine load. LIGGGHTS runs at each skin of ``--liggghts-skins`` (in
particle diameters; the peer deck's own is 0.5 d, ours 0.25 d) and is credited with its faster
one (the smaller median wall time). Medians are reported, and per repeat the ratio of our run to
the credited LIGGGHTS run of the same repeat. ``--busy K`` keeps K extra processes spinning for
the whole run (to measure threads with the other core busy).

Both sides start from the same packing: N = 5000 from the peer file
``caseA_n5000_settled_xyz.csv.gz``; other N from the LIGGGHTS settle run's dump (the peer deck
``caseA_settle.in`` with box side L = 0.06 sqrt(N / 5000) m); without LIGGGHTS the bed is
packed with `dem.insertion.random_packing` and settled by our own engine.

Two throughput figures are recorded, both in particle-steps per second:

* ``wall``: N x steps / elapsed wall time (what a user waits for);
* ``cpu``: N x steps / CPU time of the process (robust when other jobs share the machine;
  for LIGGGHTS the CPU time of an identical run with zero timed steps is subtracted, which
  removes start-up, restart reading and the warm-up). The 2-thread figure is only meaningful
  in wall time; its CPU figure shows the parallel overhead.

Usage::

    PYTHONPATH=. python benchmarks/dem_bed.py                       # N = 5000 and 20000, 3 repeats
    PYTHONPATH=. python benchmarks/dem_bed.py --sizes 5000 --repeats 1 --steps 500   # quick look

Writes ``benchmarks/results/dem_bed.json`` and ``dem_bed.md`` (with the parameters used).
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PEER_DIR = ROOT.parent / "shared" / "peers" / "liggghts_bed"
if not PEER_DIR.is_dir():
    PEER_DIR = Path("/work/shared/peers/liggghts_bed")
RESULTS = ROOT / "benchmarks" / "results"

RADIUS = 0.002
DENSITY = 2500.0
HEIGHT = 0.25  # box height of the deck [m]
DT = 1e-5
WARMUP = 200


def box_side(n: int) -> float:
    """Box side giving the same bed height as the deck's N = 5000 in 0.06 m (0.12 m for 20000)."""
    return 0.06 * float(np.sqrt(n / 5000.0))


# ------------------------------------------------------------------------------------ LIGGGHTS
def liggghts_binary() -> str | None:
    return shutil.which("liggghts")


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


NEIGHBOR_LINE = re.compile(r"^neighbor\s+\S+\s+bin\s*$", re.MULTILINE)


def _prepare_scratch(scratch: Path) -> None:
    """Copy the peer decks; the timed deck's skin becomes the variable ``skin`` [m]."""
    scratch.mkdir(parents=True, exist_ok=True)
    (scratch / "scratch").mkdir(exist_ok=True)
    for name in ("caseA_settle.in", "common_materials.in"):
        shutil.copyfile(PEER_DIR / name, scratch / name)
    deck = (PEER_DIR / "caseA_time.in").read_text()
    if len(NEIGHBOR_LINE.findall(deck)) != 1:
        raise RuntimeError(f"{PEER_DIR / 'caseA_time.in'}: expected one 'neighbor <skin> bin' line")
    (scratch / "caseA_time.in").write_text(NEIGHBOR_LINE.sub("neighbor        ${skin} bin", deck))


def liggghts_settle(exe: str, scratch: Path, n: int, settle_steps: int) -> Path:
    """Run the deck's fill + settle once (cached in scratch); returns the settled dump file."""
    tag = f"n{n}"
    dump = scratch / "scratch" / f"caseA_{tag}_settled.dump"
    restart = scratch / "scratch" / f"caseA_{tag}.restart"
    if dump.is_file() and restart.is_file():
        return dump
    L = box_side(n)
    print(f"[liggghts] settling N={n} in L={L:.4g} m ({settle_steps} steps)...", flush=True)
    subprocess.run([exe, "-in", "caseA_settle.in", "-var", "N", str(n), "-var", "L", f"{L:.6g}",
                    "-var", "rolling", "off", "-var", "crf", "0.0", "-var", "tag", tag,
                    "-var", "nsettle", str(settle_steps), "-log", f"scratch/log.settle.{tag}",
                    "-screen", "/dev/null"], cwd=scratch, check=True)
    return dump


def read_liggghts_dump(path: Path) -> np.ndarray:
    """Positions (n, 3) sorted by atom id from a LIGGGHTS custom dump (id x y z ...)."""
    lines = path.read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if s.startswith("ITEM: ATOMS"))
    cols = lines[k].split()[2:]
    data = np.array([[float(v) for v in s.split()] for s in lines[k + 1:] if s.strip()])
    ids = data[:, cols.index("id")].astype(int)
    xyz = data[:, [cols.index("x"), cols.index("y"), cols.index("z")]]
    return xyz[np.argsort(ids)]


def liggghts_time(exe: str, scratch: Path, n: int, steps: int, skin: float) -> dict:
    """One serial timed run of the deck with neighbour skin ``skin`` [m]: loop wall time, net CPU
    time of the timed steps and the number of listed pairs at the end."""
    tag = f"n{n}"
    L = box_side(n)

    def run(nsteps):
        log = scratch / "scratch" / f"log.time.{tag}.{nsteps}.skin{skin:.6g}"
        c0 = _children_cpu()
        subprocess.run([exe, "-in", "caseA_time.in", "-var", "L", f"{L:.6g}", "-var", "rolling", "off",
                        "-var", "crf", "0.0", "-var", "tag", tag, "-var", "nsteps", str(nsteps),
                        "-var", "skin", f"{skin:.6g}",
                        "-log", str(log.relative_to(scratch)), "-screen", "/dev/null"],
                       cwd=scratch, check=True)
        cpu = _children_cpu() - c0
        text = log.read_text()
        loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", text)
        pairs = re.findall(r"Total # of neighbors = (\d+)", text)
        return cpu, loops, pairs

    cpu_full, loops, pairs = run(steps)
    cpu_zero, _, _ = run(0)
    loop_wall, procs, nsteps, natoms = loops[-1]
    if int(nsteps) != steps or int(natoms) != n:
        raise RuntimeError(f"LIGGGHTS timed run reports {nsteps} steps with {natoms} atoms, expected {steps}, {n}")
    return {"wall_s": float(loop_wall), "cpu_s": max(cpu_full - cpu_zero, 1e-9), "atoms": int(natoms),
            "listed_pairs": int(pairs[-1]) if pairs else None}


# ------------------------------------------------------------------------------------- our DEM
def material():
    from dem.params import Material

    return Material(youngs_modulus=5e6, poisson_ratio=0.3, density=DENSITY, restitution=0.5, friction=0.5)


def make_simulation(x: np.ndarray, n_threads: int):
    from dem.params import SimulationParams
    from dem.simulation import Simulation
    from dem.state import ParticleState
    from dem.walls import WallSet

    L = box_side(len(x))
    lo, hi = (-L / 2, -L / 2, 0.0), (L / 2, L / 2, HEIGHT)
    params = SimulationParams(dt=DT, box_lo=lo, box_hi=hi, contact_model="hertz_mindlin",
                              rolling_model="off", n_threads=n_threads)
    state = ParticleState.monodisperse(np.ascontiguousarray(x), radius=RADIUS, density=DENSITY)
    return Simulation(state, [material()], params, walls=WallSet.box(lo, hi, open_faces=("z+",)))


def own_settle(n: int, settle_steps: int, seed: int = 1) -> np.ndarray:
    """Pack N spheres at random in the box and let our engine settle them (no LIGGGHTS)."""
    from dem.insertion import Box, random_packing

    L = box_side(n)
    region = Box((-L / 2, -L / 2, 0.0), (L / 2, L / 2, HEIGHT - 0.005))
    x = random_packing(region, np.full(n, RADIUS), seed=seed)
    sim = make_simulation(x, n_threads=2)
    print(f"[ours] settling N={n} ({settle_steps} steps)...", flush=True)
    sim.run(settle_steps, progress=True)
    return sim.state.x.copy()


def ours_time(sim, steps: int) -> dict:
    n = sim.state.n_particles
    w0, c0 = time.perf_counter(), time.process_time()
    sim.run(steps)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    if sim.state.n_particles != n:
        raise RuntimeError(f"particles lost during the timed run: {n} -> {sim.state.n_particles}")
    return {"wall_s": wall, "cpu_s": cpu, "contacts": int(sim.n_touching),
            "listed_pairs": int(sim.nlist.n_pairs)}


def initial_packing(n: int, exe: str | None, scratch: Path, settle_steps: int) -> tuple[np.ndarray, str]:
    peer = PEER_DIR / "caseA_n5000_settled_xyz.csv.gz"
    if n == 5000 and peer.is_file():
        with gzip.open(peer, "rt") as fh:
            data = np.loadtxt(fh, delimiter=",", skiprows=1)
        return data[np.argsort(data[:, 0]), 1:4], "peer file caseA_n5000_settled_xyz.csv.gz"
    if exe is not None:
        return read_liggghts_dump(liggghts_settle(exe, scratch, n, settle_steps)), "LIGGGHTS settle dump"
    return own_settle(n, settle_steps), "own RSA packing settled by dem"


# ----------------------------------------------------------------------------------------- main
def median(values):
    return float(np.median(np.asarray(values, dtype=float)))


def summarize(n, steps, runs):
    out = {}
    for key, recs in runs.items():
        walls = [r["wall_s"] for r in recs]
        cpus = [r["cpu_s"] for r in recs]
        out[key] = {"wall_s": walls, "cpu_s": cpus,
                    "psps_wall": n * steps / median(walls), "psps_cpu": n * steps / median(cpus)}
        for extra in ("contacts", "listed_pairs"):
            if recs[-1].get(extra) is not None:
                out[key][extra] = recs[-1][extra]
    return out


def credit_liggghts(res):
    """Name of the LIGGGHTS run (one per skin) with the smaller median wall time, or None."""
    keys = [k for k in res if k.startswith("liggghts_serial_skin")]
    if not keys:
        return None
    return min(keys, key=lambda k: median(res[k]["wall_s"]))


def ratios(res):
    """Ratios of medians (throughputs), and per repeat the same ratio within that repeat."""
    r, per = {}, {}
    for two, tag in (("ours_2", ""), ("ours_2_fixed", "_fixed")):
        if "ours_1" in res and two in res:
            r[f"speedup_2_threads{tag}_wall"] = res[two]["psps_wall"] / res["ours_1"]["psps_wall"]
            per[f"speedup_2_threads{tag}_wall"] = [a / b for a, b in zip(res["ours_1"]["wall_s"], res[two]["wall_s"])]
    best = credit_liggghts(res)
    if best is not None:
        lig = res[best]
        for key in ("ours_1", "ours_2"):
            if key in res:
                r[f"{key}_over_liggghts_wall"] = res[key]["psps_wall"] / lig["psps_wall"]
                r[f"{key}_over_liggghts_cpu"] = res[key]["psps_cpu"] / lig["psps_cpu"]
                per[f"{key}_over_liggghts_wall"] = [b / a for a, b in zip(res[key]["wall_s"], lig["wall_s"])]
                per[f"{key}_over_liggghts_cpu"] = [b / a for a, b in zip(res[key]["cpu_s"], lig["cpu_s"])]
    return r, per, best


def markdown(report) -> str:
    lines = ["# DEM settled-bed benchmark", "",
             f"Run {report['date_utc']} on {report['machine']['cpus']} CPUs; load average before/after "
             f"{report['machine']['load_before']} / {report['machine']['load_after']}; numba threading layer "
             f"{report['machine'].get('threading_layer')}. "
             f"Extra spinning processes: {report['machine'].get('busy_processes', 0)}. "
             f"{report['params']['steps']} timed steps, median of {report['params']['repeats']}; "
             "particle-steps per second (wall = elapsed, cpu = process CPU time). `ours_2`: n_threads = 2 "
             "with the thread count of each block measured (`dem._threading.WorkerPace`: 1 or 2 threads, "
             "the faster); `ours_2_fixed`: always 2 threads. Ratios per repeat compare runs of the same "
             "repeat (interleaved).", "",
             "| N | run | wall [p-steps/s] | cpu [p-steps/s] | contacts |",
             "|---|---|---|---|---|"]
    lines[-2] = "| N | run | wall [p-steps/s] | cpu [p-steps/s] | contacts | listed pairs |"
    lines[-1] = "|---|---|---|---|---|---|"
    for n, res in report["results"].items():
        for key, r in res["runs"].items():
            mark = " (credited)" if key == res.get("liggghts_credited") else ""
            lines.append(f"| {n} | {key}{mark} | {r['psps_wall']:.3g} | {r['psps_cpu']:.3g} | "
                         f"{r.get('contacts', '')} | {r.get('listed_pairs', '')} |")
    lines += ["", "| N | ratio | of medians | per repeat | target |", "|---|---|---|---|---|"]
    targets = {"ours_1_over_liggghts_wall": "≥ 2.0", "ours_1_over_liggghts_cpu": "≥ 2.0",
               "speedup_2_threads_wall": "≥ 1.8 idle, ≥ 1 busy"}
    for n, res in report["results"].items():
        for k, v in res["ratios"].items():
            per = ", ".join(f"{p:.2f}" for p in res["ratios_per_repeat"].get(k, []))
            lines.append(f"| {n} | {k} | {v:.2f} | {per} | {targets.get(k, '')} |")
    lines += ["", f"Packings: " + "; ".join(f"N={n}: {res['packing']}" for n, res in report["results"].items()), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 20000])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--settle-steps", type=int, default=40000)
    ap.add_argument("--scratch", type=Path, default=Path("/tmp/hopperfem_dem_bed"))
    ap.add_argument("--no-liggghts", action="store_true")
    ap.add_argument("--out", type=Path, default=RESULTS / "dem_bed")
    ap.add_argument("--liggghts-skins", type=float, nargs="+", default=[0.5, 0.25],
                    help="LIGGGHTS neighbour skins in particle diameters (credited with the faster)")
    ap.add_argument("--fixed-threads", action="store_true",
                    help="also time each multi-thread run with its thread count fixed (Simulation.pace = None)")
    ap.add_argument("--busy", type=int, default=0,
                    help="extra processes that spin for the whole run (the other core busy)")
    ap.add_argument("--threading-layer", choices=["default", "workqueue", "omp", "tbb"], default="default",
                    help="numba threading layer for the multi-thread runs (TBB spins badly on a loaded machine)")
    ap.add_argument("--omp-wait-policy", choices=["default", "passive", "active"], default="default",
                    help="OMP_WAIT_POLICY for --threading-layer omp: 'default' = libgomp's spin-then-sleep "
                         "(best on a quiet machine; 'passive' sleeps at once and costs ~0.2 ms per step in "
                         "thread wake-ups, use it only when other jobs share the cores)")
    args = ap.parse_args(argv)
    if args.threading_layer != "default":
        os.environ["NUMBA_THREADING_LAYER"] = args.threading_layer
        if args.threading_layer == "omp" and args.omp_wait_policy != "default":
            os.environ["OMP_WAIT_POLICY"] = args.omp_wait_policy

    import numba

    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    try:
        return _run(args, numba)
    finally:
        for p in busy:
            p.kill()
            p.wait()


def _run(args, numba) -> int:
    exe = None if args.no_liggghts else liggghts_binary()
    if exe is not None:
        _prepare_scratch(args.scratch)
    report = {
        "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version(), "numba": numba.__version__,
                    "numba_threads": numba.config.NUMBA_NUM_THREADS,
                    "load_before": [round(v, 2) for v in os.getloadavg()],
                    "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY"),
                    "busy_processes": args.busy, "fixed_threads_also": args.fixed_threads},
        "params": {"radius": RADIUS, "density": DENSITY, "youngs_modulus": 5e6, "poisson_ratio": 0.3,
                   "restitution": 0.5, "friction": 0.5, "rolling": "off", "model": "hertz_mindlin",
                   "dt": DT, "warmup_steps": WARMUP, "steps": args.steps, "repeats": args.repeats,
                   "threads": args.threads, "box_height": HEIGHT, "liggghts": exe,
                   "liggghts_skins_d": args.liggghts_skins, "our_skin_d": 0.25},
        "results": {},
    }
    for n in args.sizes:
        x0, source = initial_packing(n, exe, args.scratch, args.settle_steps)
        if exe is not None:
            liggghts_settle(exe, args.scratch, n, args.settle_steps)  # the restart the timed deck reads
        sims = {}
        for nt in args.threads:
            sims[f"ours_{nt}"] = make_simulation(x0.copy(), nt)
            if args.fixed_threads and nt > 1:  # also without the measured thread choice
                sims[f"ours_{nt}_fixed"] = make_simulation(x0.copy(), nt)
                sims[f"ours_{nt}_fixed"].pace = None
        for sim in sims.values():
            sim.run(WARMUP)  # compile + warm-up, untimed
        runs: dict[str, list] = {key: [] for key in sims}
        skins = [(f"liggghts_serial_skin{s:g}d", s * 2 * RADIUS) for s in args.liggghts_skins]
        if exe is not None:
            for key, _ in skins:
                runs[key] = []
        for rep in range(args.repeats):
            for key, sim in sims.items():
                r = ours_time(sim, args.steps)
                runs[key].append(r)
                print(f"N={n} rep {rep} {key}: wall {r['wall_s']:.2f} s, cpu {r['cpu_s']:.2f} s", flush=True)
            if exe is not None:
                order = skins if rep % 2 == 0 else skins[::-1]  # alternate which skin runs first
                for key, skin in order:
                    r = liggghts_time(exe, args.scratch, n, args.steps, skin)
                    runs[key].append(r)
                    print(f"N={n} rep {rep} LIGGGHTS serial skin {skin:g} m: loop {r['wall_s']:.2f} s, "
                          f"cpu {r['cpu_s']:.2f} s, {r['listed_pairs']} listed pairs", flush=True)
        res = summarize(n, args.steps, runs)
        rat, per, best = ratios(res)
        report["results"][str(n)] = {"packing": source, "box_side": box_side(n), "runs": res, "ratios": rat,
                                     "ratios_per_repeat": per, "liggghts_credited": best}
        print(json.dumps({"ratios": rat, "per_repeat": per, "credited": best}, indent=1), flush=True)
        report["machine"].setdefault("load_after_each_size", []).append([round(v, 2) for v in os.getloadavg()])
        write_report(args, numba, report)
    write_report(args, numba, report)
    print(markdown(report))
    return 0


def write_report(args, numba, report) -> None:
    """Write the JSON and Markdown results (after each size, so a long run keeps what it did)."""
    report["machine"]["load_after"] = [round(v, 2) for v in os.getloadavg()]
    try:
        report["machine"]["threading_layer"] = numba.threading_layer()
    except ValueError:  # no parallel region ran
        report["machine"]["threading_layer"] = None
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from hopperfem.provenance import markdown_line, provenance

    prov = provenance()
    args.out.with_suffix(".json").write_text(json.dumps({"provenance": prov, **report}, indent=1))
    args.out.with_suffix(".md").write_text(markdown(report) + "\n" + markdown_line(prov) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())

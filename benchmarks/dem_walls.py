"""Triangle-mesh walls against analytic walls: the step cost of the same settled conical hopper
with its wall as the analytic cone + cylinder and as the geometry's triangulated surface (the
surface an STL of the hopper holds; ``--n-around`` facets a ring), timed side by side.

A 30° conical hopper (outlet ``--outlet``, bin ``--bin`` x ``--height``) is filled with
``--grains`` glass spheres d = 4 mm (E = 5 MPa, e = 0.5, mu = 0.5, dt = 3e-5 s) by
`dem.hopper.pour_in_layers` with the analytic walls, once (the filled state is cached in
``--cache``). Two simulations start from that state: one with the analytic walls, one with the
triangle mesh (same analytic plug). After ``--warmup`` untimed steps (the mesh copy re-settles
against its facets, which are inscribed in the cone), ``--repeats`` segments of ``--steps``
steps alternate between the two so both see the same machine load; medians and per-repeat
ratios are reported, of wall-clock time and of the process's CPU time (the robust figure on a
shared machine: one thread), with the wall contacts and list builds of each.

Usage::

    PYTHONPATH=. python benchmarks/dem_walls.py                         # 15,000 grains, 48 facets a ring
    PYTHONPATH=. python benchmarks/dem_walls.py --grains 5000 --bin 0.08 --height 0.07 --repeats 3

Writes ``benchmarks/results/dem_walls.json`` and ``dem_walls.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"

RADIUS = 0.002
DT = 3e-5


def geometry(args):
    from hopperfem.geometry import ConicalHopper

    return ConicalHopper(half_angle_deg=30, outlet_diameter=args.outlet, bin_diameter=args.bin,
                         bin_height=args.height)


def glass():
    from dem.params import Material

    return Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5, friction=0.5)


def filled_state(args) -> dict:
    """The poured and settled hopper (analytic walls) as a state dict, cached on disk; then
    ``--extra-settle`` seconds more with the plug closed (pouring stops when the rms speed is
    low, while the last grains may still be falling onto the bed), also cached."""
    stem = f"cone_n{args.grains}_D{args.outlet:g}_B{args.bin:g}_H{args.height:g}"
    cache = Path(args.cache) / f"{stem}_extra{args.extra_settle:g}.npz"
    if cache.is_file():
        with np.load(cache, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    poured = poured_state(args, Path(args.cache) / f"{stem}.npz")
    if args.extra_settle > 0:
        sim = simulation(args, poured, "analytic")
        print(f"settling {args.extra_settle:g} s more ...", flush=True)
        sim.run(int(round(args.extra_settle / DT)))
        s = sim.state
        poured = {"x": s.x.copy(), "v": s.v.copy(), "omega": s.omega.copy()}
    np.savez(cache, **poured)
    return poured


def poured_state(args, cache: Path) -> dict:
    """The hopper filled by `dem.hopper.pour_in_layers` (analytic walls), cached on disk."""
    from dem.hopper import dem_hopper, pour_in_layers

    if cache.is_file():
        with np.load(cache, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    hop = dem_hopper(geometry(args), 2 * RADIUS)
    print(f"filling {args.grains} grains (cached in {cache}) ...", flush=True)
    t0 = time.perf_counter()
    sim = pour_in_layers(hop, glass(), DT, np.full(args.grains, RADIUS), seed=0, n_threads=args.threads,
                         settle_time=args.settle_time, fraction=0.2)
    print(f"filled in {time.perf_counter() - t0:.0f} s", flush=True)
    s = sim.state
    out = {"x": s.x, "v": s.v, "omega": s.omega}
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, **out)
    return out


def simulation(args, filled: dict, walls: str):
    from dem.hopper import dem_hopper
    from dem.simulation import Simulation
    from dem.state import ParticleState

    hop = dem_hopper(geometry(args), 2 * RADIUS, walls=walls, n_around=args.n_around if walls == "mesh" else None)
    state = ParticleState.monodisperse(filled["x"].copy(), radius=RADIUS, density=2500.0)
    state.v[:] = filled["v"]
    state.omega[:] = filled["omega"]
    params = hop.simulation_params(DT, n_threads=args.threads)
    return Simulation(state, [glass()], params, walls=hop.walls, discharge=hop.discharge("recycle"),
                      allow_overlap=0.9)


def wall_contacts(sim) -> int:
    snap = sim.snapshot()
    return int(len(snap.wall_i))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=15000)
    ap.add_argument("--outlet", type=float, default=0.02, help="outlet diameter [m]")
    ap.add_argument("--bin", type=float, default=0.10, help="bin diameter [m]")
    ap.add_argument("--height", type=float, default=0.10, help="bin height [m]")
    ap.add_argument("--n-around", type=int, default=48, help="mesh facets a ring")
    ap.add_argument("--settle-time", type=float, default=0.25, help="settling per poured layer [s]")
    ap.add_argument("--extra-settle", type=float, default=0.3, help="settling after the pour [s]")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cache", default="/tmp/hopperfem_dem_walls")
    ap.add_argument("--out", default=str(RESULTS / "dem_walls"))
    args = ap.parse_args(argv)
    filled = filled_state(args)
    speed = np.linalg.norm(filled["v"], axis=1)
    print(f"bed: rms speed {np.sqrt(np.mean(speed ** 2)):.2g} m/s, max {speed.max():.2g} m/s", flush=True)
    load_before = [round(v, 2) for v in os.getloadavg()]
    sims = {kind: simulation(args, filled, kind) for kind in ("analytic", "mesh")}
    for sim in sims.values():
        sim.run(args.warmup)
    rows: dict[str, list] = {k: [] for k in sims}
    cpu: dict[str, list] = {k: [] for k in sims}
    builds = {k: s.n_rebuilds for k, s in sims.items()}
    for rep in range(args.repeats):
        for kind, sim in sims.items():
            t0, c0 = time.perf_counter(), time.process_time()
            sim.run(args.steps)
            rows[kind].append(1e3 * (time.perf_counter() - t0) / args.steps)
            cpu[kind].append(1e3 * (time.process_time() - c0) / args.steps)
        print(f"repeat {rep + 1}/{args.repeats}: " + ", ".join(
            f"{k} {rows[k][-1]:.3f} ms/step (cpu {cpu[k][-1]:.3f})" for k in rows), flush=True)
    builds = {k: s.n_rebuilds - builds[k] for k, s in sims.items()}
    med = {k: statistics.median(v) for k, v in rows.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    per = [m / a for a, m in zip(rows["analytic"], rows["mesh"])]
    per_cpu = [m / a for a, m in zip(cpu["analytic"], cpu["mesh"])]
    contacts = {k: wall_contacts(s) for k, s in sims.items()}
    n_tri = int(sum(len(t) for t in [sims["mesh"].wall_arrays.tri]))
    report = {"date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()), "cpus": os.cpu_count(),
              "load_before": load_before, "load_after": [round(v, 2) for v in os.getloadavg()],
              "params": vars(args), "n_particles": int(sims["mesh"].state.n_particles), "triangles": n_tri,
              "ms_per_step": rows, "median_ms_per_step": med, "ratio_mesh_to_analytic": med["mesh"] / med["analytic"],
              "ratio_per_repeat": per, "cpu_ms_per_step": cpu, "median_cpu_ms_per_step": med_cpu,
              "ratio_mesh_to_analytic_cpu": med_cpu["mesh"] / med_cpu["analytic"], "ratio_per_repeat_cpu": per_cpu,
              "wall_contacts": contacts, "list_builds_timed": builds, "max_speed_m_s": float(speed.max())}
    from hopperfem.provenance import markdown_line, provenance

    prov = provenance()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"provenance": prov, **report}, indent=1))
    lines = [f"# Triangle-mesh vs analytic hopper walls ({report['date_utc']} UTC)", "",
             f"30° cone, outlet {args.outlet * 1e3:g} mm, bin {args.bin * 1e3:g} mm x {args.height * 1e3:g} mm, "
             f"{report['n_particles']} settled spheres d = 4 mm (pour, then {args.extra_settle:g} s more; max speed "
             f"{report['max_speed_m_s']:.2g} m/s), dt = {DT:g} s, {args.threads} thread(s); mesh "
             f"{n_tri} triangles ({args.n_around} facets a ring); {args.repeats} interleaved segments of "
             f"{args.steps} steps after {args.warmup}; load average before/after {load_before} / "
             f"{report['load_after']} on {report['cpus']} CPUs.", "",
             "| walls | median wall [ms/step] | per repeat | median CPU [ms/step] | per repeat | wall contacts | list builds (timed) |",
             "|---|---|---|---|---|---|---|"]
    for k in rows:
        lines.append(f"| {k} | {med[k]:.3f} | {', '.join(f'{v:.3f}' for v in rows[k])} | {med_cpu[k]:.3f} | "
                     f"{', '.join(f'{v:.3f}' for v in cpu[k])} | {contacts[k]} | {builds[k]} |")
    lines += ["", f"mesh / analytic, CPU time: **{report['ratio_mesh_to_analytic_cpu']:.2f}** (ratio of medians); "
              "per repeat " + ", ".join(f"{p:.2f}" for p in per_cpu) + "; wall-clock: "
              f"{report['ratio_mesh_to_analytic']:.2f}, per repeat " + ", ".join(f"{p:.2f}" for p in per)
              + " (target ≤ 1.3)", "", markdown_line(prov), ""]
    out.with_suffix(".md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Discharge throughput: the cost of a DEM step while a hopper discharges, against the same
filled hopper at rest, timed side by side.

A 30° conical hopper (bin 80 mm, 70 mm high; the geometry of the slow cone-Beverloo test) is
filled with 5000 glass spheres d = 4 mm (E = 5 MPa, e = 0.5, mu = 0.5, dt = 3e-5 s) and settled
once per outlet. Two copies of that state are made through a restart file: one keeps the plug
closed (the bed at rest: the list is rarely rebuilt, the settled-bed cost of
`benchmarks/dem_bed.py`), the other opens it, recycles the grains that leave onto the bed and
runs ``--transient`` seconds untimed. Then ``--repeats`` timed segments of ``--segment`` seconds
alternate between the two, so both see the same machine load; medians are reported, with the
neighbour-list builds per 1000 steps and the discharge rate.

The ratio discharge/rest is what a discharge costs beyond the settled-bed throughput: the list
rebuilds forced by fast grains and by grains leaving, and the recycling itself.

Usage::

    PYTHONPATH=. python benchmarks/dem_discharge.py                  # D = 20 and 40 mm, 5 repeats
    PYTHONPATH=. python benchmarks/dem_discharge.py --outlets 0.04 --repeats 3 --threads 2

Writes ``benchmarks/results/dem_discharge.json`` and ``dem_discharge.md`` (with the parameters).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"

RADIUS = 0.002
DT = 3e-5
N_GRAINS = 5000


def filled_cone(outlet: float, threads: int, seed: int):
    from dem.hopper import dem_hopper, pour_in_layers
    from dem.params import Material
    from hopperfem.geometry import ConicalHopper

    glass = Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5, friction=0.5)
    geom = ConicalHopper(half_angle_deg=30, outlet_diameter=outlet, bin_diameter=0.08, bin_height=0.07)
    hop = dem_hopper(geom, 2 * RADIUS)
    sim = pour_in_layers(hop, glass, DT, np.full(N_GRAINS, RADIUS), seed=seed, discharge="recycle",
                      n_threads=threads)
    return sim


def list_builds(sim) -> float:
    """Neighbour-list builds so far (NaN for code older than the counter, to time old commits)."""
    return getattr(sim, "n_rebuilds", math.nan)


def timed(sim, steps: int) -> dict:
    b0, m0, t0 = list_builds(sim), sim.discharged_mass, sim.time
    start = time.perf_counter()
    sim.run(steps)
    wall = time.perf_counter() - start
    return {"ms_per_step": 1e3 * wall / steps, "rebuilds_per_1000": 1e3 * (list_builds(sim) - b0) / steps,
            "rate_kg_s": (sim.discharged_mass - m0) / (sim.time - t0)}


def bench_outlet(outlet: float, args) -> dict:
    from dem.hopper import PLUG
    from dem.simulation import Simulation

    sim = filled_cone(outlet, args.threads, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "filled.npz"
        sim.save_restart(path)
        rest, flow = Simulation.from_restart(path), Simulation.from_restart(path)
    flow.open_plug(PLUG)
    flow.run(int(round(args.transient / DT)))
    rest.run(200)  # warm-up of the copy's kernels
    steps = int(round(args.segment / DT))
    rows = {"rest": [], "discharge": []}
    for k in range(args.repeats):
        rows["rest"].append(timed(rest, steps))
        rows["discharge"].append(timed(flow, steps))
        print(f"D = {outlet * 1e3:.0f} mm, repeat {k + 1}/{args.repeats}: rest "
              f"{rows['rest'][-1]['ms_per_step']:.3f} ms/step, discharge "
              f"{rows['discharge'][-1]['ms_per_step']:.3f} ms/step "
              f"({rows['discharge'][-1]['rebuilds_per_1000']:.0f} builds/1000 steps)", flush=True)
    med = {side: {key: statistics.median(r[key] for r in rs) for key in rs[0]} for side, rs in rows.items()}
    return {"outlet_m": outlet, "steps_per_segment": steps, "runs": rows, "median": med,
            "ratio_discharge_to_rest": med["discharge"]["ms_per_step"] / med["rest"]["ms_per_step"],
            "n_escaped": flow.n_escaped}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--outlets", type=float, nargs="+", default=[0.02, 0.04], help="outlet diameters [m]")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--segment", type=float, default=0.03, help="timed segment [s] of simulated time")
    ap.add_argument("--transient", type=float, default=0.1, help="untimed discharge start-up [s]")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=str(RESULTS / "dem_discharge"))
    args = ap.parse_args(argv)
    for name in ("repeats", "threads"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} = {getattr(args, name)} must be >= 1")
    for name in ("segment", "transient"):
        if not getattr(args, name) > 0:
            ap.error(f"--{name} = {getattr(args, name)} s must be > 0")
    results = [bench_outlet(D, args) for D in args.outlets]
    meta = {"date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()), "machine": platform.node(),
            "python": platform.python_version(), "grains": N_GRAINS, "diameter_m": 2 * RADIUS, "dt_s": DT,
            "threads": args.threads, "repeats": args.repeats, "segment_s": args.segment,
            "transient_s": args.transient, "hopper": "30° cone, bin 80 mm x 70 mm, recycling"}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from hopperfem.provenance import markdown_line, provenance

    prov = provenance()
    out.with_suffix(".json").write_text(json.dumps({"provenance": prov, "meta": meta, "results": results}, indent=2))
    lines = [f"# DEM discharge throughput ({meta['date_utc']} UTC, {args.threads} thread(s))", "",
             f"{meta['hopper']}, {N_GRAINS} spheres d = 4 mm, dt = {DT:g} s; {args.repeats} interleaved "
             f"segments of {args.segment:g} s after a {args.transient:g} s transient; medians.", "",
             "| outlet D [mm] | rest [ms/step] | discharge [ms/step] | discharge / rest | list builds per 1000 steps (rest / discharge) | rate [kg/s] |",
             "|---|---|---|---|---|---|"]
    for r in results:
        m = r["median"]
        lines.append(f"| {r['outlet_m'] * 1e3:.0f} | {m['rest']['ms_per_step']:.3f} | "
                     f"{m['discharge']['ms_per_step']:.3f} | {r['ratio_discharge_to_rest']:.2f} | "
                     f"{m['rest']['rebuilds_per_1000']:.1f} / {m['discharge']['rebuilds_per_1000']:.1f} | "
                     f"{m['discharge']['rate_kg_s']:.3f} |")
    out.with_suffix(".md").write_text("\n".join(lines + ["", markdown_line(prov)]) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Cross-check of the project's DEM against LIGGGHTS 3.8 on the same small cone hopper
(`dem.liggghts.crosscheck`), serial; writes benchmarks/results/liggghts_crosscheck.json.

    python benchmarks/liggghts_crosscheck.py [--particles N] [--out FILE] [--scratch DIR]

The hopper is the standard case cone30; grains and contact law are the hopper comparison's
(``DemHopperOptions``: d = 3 mm, E = 5 MPa, nu = 0.3, e = 0.5, mu = 0.5, particle-wall
mu = 0.3, hertz_mindlin, dt = 0.35 x Rayleigh time).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def crosscheck_options(n_particles: int | None = None, settle_time: float = 0.4, discharge_time: float = 0.6):
    from hopperfem.cases import load_case
    from hopperfem.commands.liggghts import deck_options
    from dem.hopper import hopper_capacity

    case = load_case("cone30")
    o = deck_options(case)
    n = n_particles if n_particles is not None else hopper_capacity(case.geometry, o.diameter, o.bed_fraction)
    return case, dataclasses.replace(o, n_particles=n, settle_time=settle_time, discharge_time=discharge_time,
                                     window_start=0.5 * discharge_time, n_dumps=2)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int)
    ap.add_argument("--settle-time", type=float, default=0.4)
    ap.add_argument("--discharge-time", type=float, default=0.6)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "liggghts_crosscheck.json"))
    ap.add_argument("--scratch", default="/tmp/liggghts_crosscheck")
    args = ap.parse_args(argv)
    from dem.liggghts.crosscheck import cross_check

    case, o = crosscheck_options(args.particles, args.settle_time, args.discharge_time)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    start = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    res = cross_check(case.geometry, o, args.scratch, progress=False)
    end = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    res = {"study": "cone30 in the project's DEM and in LIGGGHTS 3.8 (exported deck), serial, removal",
           "commit": commit + ("+uncommitted" if dirty else ""), "date": f"{start} to {end}",
           "case": "cone30", "options": o.to_dict(), **res}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1, default=float) + "\n")
    for k in ("project", "liggghts"):
        r = res[k]
        print(f"{k:9s}: W = {r['rate']:.5f} +- {r['rate_error']:.5f} kg/s, rho_b = {r['bulk_density']:.1f} +- "
              f"{r['bulk_density_error']:.1f} kg/m^3, {r['cpu_per_particle_step'] * 1e6:.3f} us CPU/particle-step")
    print(json.dumps({k: res[k] for k in ("rate_difference", "bulk_density_difference")}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

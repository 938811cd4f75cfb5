"""``hopperfem calibrate``: the DEM calibration of the continuum constants (rheometer, wall cell,
h_stop) for a case's grain material; writes calibration.json and calibration.png."""

from __future__ import annotations

import argparse

HELP = ("Calibrate mu(I), Phi(I), wall friction and h_stop from DEM cells (Lees-Edwards "
        "rheometer); writes DIR/calibration.json and DIR/calibration.png.")

#: keys of a case file's optional ``[dem]`` table (SI units) and their defaults: the project's
#: DEM grain (the same as the comparison's DEM side)
DEM_KEYS = {"diameter": 3e-3, "particle_density": 2500.0, "youngs_modulus": 5e6, "poisson_ratio": 0.3,
            "restitution": 0.5, "friction": 0.5, "wall_friction": 0.3, "contact_model": "hertz_mindlin"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--case", default="default",
        help="standard case name (its grains are the project's DEM default) or a .toml file whose "
             "optional [dem] table sets " + ", ".join(DEM_KEYS) + " and [calibration] table sets "
             "pressure [Pa], inertial_numbers, seeds, wall_cell (tilted | steady), wall_slip_numbers",
    )
    parser.add_argument("--quick", action="store_true",
                        help="reduced calibration (one seed, 5 points, short windows; about a minute of CPU)")
    parser.add_argument("--out", default="results/calibration", help="output folder")
    parser.add_argument("--threads", type=int, default=1, help="DEM threads (default 1)")
    parser.add_argument("--processes", type=int, default=1,
                        help="run the seeds' flow curves in this many processes (default 1; the same numbers, "
                             "less wall time on a machine with free cores)")


def _case_tables(case: str) -> tuple[dict, dict]:
    """([dem], [calibration]) tables of a case file, or empty ones for a standard case name."""
    from pathlib import Path

    if not case.endswith(".toml"):
        from hopperfem.cases import load_case

        load_case(case)  # a ValueError names the known cases
        return {}, {}
    import tomllib

    path = Path(case)
    if not path.is_file():
        raise ValueError(f"--case {case!r}: no such file")
    from hopperfem.cases import check_sections

    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{case}: not valid TOML: {exc}") from None
    check_sections(data, path.stem, path)
    dem, cal = dict(data.get("dem", {})), dict(data.get("calibration", {}))
    unknown = set(dem) - set(DEM_KEYS)
    if unknown:
        raise ValueError(f"{case}: [dem] keys {sorted(unknown)} unknown; allowed: {sorted(DEM_KEYS)}")
    unknown = set(cal) - set(CALIBRATION_KEYS)
    if unknown:
        raise ValueError(f"{case}: [calibration] keys {sorted(unknown)} unknown; allowed: "
                         + ", ".join(CALIBRATION_KEYS))
    if cal.get("wall_cell", "tilted") not in WALL_CELLS:
        raise ValueError(f"{case}: [calibration] wall_cell = {cal['wall_cell']!r} must be one of {list(WALL_CELLS)}")
    return dem, cal


#: the keys of a case file's [calibration] table
CALIBRATION_KEYS = ("pressure", "inertial_numbers", "seeds", "wall_cell", "wall_slip_numbers")
#: ``wall_cell``: "tilted" (driving levels, the default) or "steady" (controlled slip velocity at
#: the calibration's pressure, over its seeds; coupling_studies.wall_cell)
WALL_CELLS = ("tilted", "steady")
#: the steady wall cell's slip numbers with --quick
QUICK_SLIP_NUMBERS = (0.1, 1.0)


def options_for(case: str, quick: bool = False, n_threads: int = 1):
    """The `coupling_studies.calibration.RheometerCalibrationOptions` of a case."""
    import dataclasses

    from coupling_studies.calibration import (RheometerCalibrationOptions, SteadyWallOptions, WallFrictionOptions,
                                              quick_options)
    from dem.params import Material
    from dem.rheometer import ShearCell

    dem, cal = _case_tables(case)
    g = {**DEM_KEYS, **dem}
    for key, value in dem.items():
        if key != "contact_model" and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ValueError(f"{case}: [dem] {key} = {value!r} must be a number "
                             f"(e.g. {key} = {DEM_KEYS[key]!r})")
    material = Material(youngs_modulus=float(g["youngs_modulus"]), poisson_ratio=float(g["poisson_ratio"]),
                        density=float(g["particle_density"]), restitution=float(g["restitution"]),
                        friction=float(g["friction"]))
    cell = ShearCell(material=material, diameter=float(g["diameter"]), contact_model=str(g["contact_model"]))
    kw = {"cell": cell, "n_threads": int(n_threads)}
    for k in ("pressure", "inertial_numbers", "seeds"):
        if k in cal:
            kw[k] = tuple(cal[k]) if isinstance(cal[k], list) else cal[k]
    base = quick_options(**kw) if quick else RheometerCalibrationOptions(**kw)
    if cal.get("wall_cell", "tilted") == "steady":
        steady = {"wall_friction": float(g["wall_friction"]), "pressure": float(base.pressure)}
        if "wall_slip_numbers" in cal:
            steady["slip_numbers"] = tuple(cal["wall_slip_numbers"])
        elif quick:
            steady["slip_numbers"] = QUICK_SLIP_NUMBERS
        if quick:
            steady.update(settle_min=30.0, window_min=50.0, window_slip=10.0, max_window_factor=2.0)
        return dataclasses.replace(base, wall=SteadyWallOptions(**steady))
    wall = base.wall if base.wall is not None else WallFrictionOptions()
    return dataclasses.replace(base, wall=dataclasses.replace(wall, wall_friction=float(g["wall_friction"])))


def run(args: argparse.Namespace) -> int:
    import time

    from coupling_studies.calibration import rheometer_calibration, write_calibration
    from hopperfem.commands import result_folder

    if args.threads < 1:
        raise ValueError(f"--threads = {args.threads} must be >= 1")
    if args.processes < 1:
        raise ValueError(f"--processes = {args.processes} must be >= 1")
    opts = options_for(args.case, args.quick, args.threads)
    t0 = time.perf_counter()
    print(f"calibrate: {len(opts.inertial_numbers)} inertial numbers x {len(opts.seeds)} seeds at "
          f"P = {opts.pressure:g} Pa, {opts.cell.n_particles} grains", flush=True)
    with result_folder(args.out):  # writable before the cells run; no empty folder left on failure
        res = rheometer_calibration(opts, progress=lambda msg: print("  " + msg, flush=True),
                                    processes=args.processes)
        res["benchmark"] = benchmark_block(res, args)
        pj, pp = write_calibration(res, args.out)
    fmt = lambda k: f"{res[k]:.4g} ± {res[k + '_err']:.2g}" if res.get(k) is not None else "n/a"  # noqa: E731
    print(f"mu_s {fmt('mu_s')}  mu_2 {fmt('mu_2')}  I_0 {fmt('I_0')}  phi_max {fmt('phi_max')}  "
          f"a {fmt('phi_a')}  mu_w {fmt('wall_friction')}")
    for note in res["notes"]:
        print("note: " + note)
    t = res["timing"]
    print(f"{res['steady_points']['steady']} of {res['steady_points']['total']} points steady; "
          f"{t['cpu_seconds']:.0f} s CPU, {t['wall_seconds']:.0f} s wall")
    print(f"wrote {pj} and {pp} ({time.perf_counter() - t0:.0f} s)")
    return 0


def benchmark_block(res: dict, args: argparse.Namespace) -> dict:
    """The run's cost as recorded in benchmarks/results/calibration.json: command, CPU (this
    process and its worker processes) and wall time, commit, date, load of the machine, and the
    machine and library versions (`hopperfem.environment`: the DEM's realization depends on them)."""
    import os

    from hopperfem.environment import environment

    t = res["timing"]
    cmd = "hopperfem calibrate" + (" --quick" if args.quick else "") + (
        f" --case {args.case}" if args.case != "default" else "") + (
        f" --threads {args.threads}" if args.threads != 1 else "") + (
        f" --processes {args.processes}" if args.processes != 1 else "")
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {"command": cmd, "cpu_seconds": round(t["cpu_seconds"], 2), "wall_seconds": round(t["wall_seconds"], 2),
            "threads": args.threads, "processes": args.processes, "stages": t["stages"],
            "commit": res.get("commit"), "date": res.get("date"), "load_average_at_end": load,
            "cpus": os.cpu_count(), "environment": environment()}

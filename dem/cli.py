"""``dem run case.toml``: the DEM command line (TOML becomes dataclasses here and only here).

Case file layout (SI units; every table maps onto the dataclass of the same name)::

    [simulation]            # dem.params.SimulationParams
    dt = 1e-5
    box_lo = [-0.03, -0.03, 0.0]
    box_hi = [0.03, 0.03, 0.25]
    contact_model = "hertz_mindlin"     # or "zhu_yu"
    rolling_model = "off"               # "cdt", "epsd", "zhu_yu"
    n_threads = 1

    [[materials]]           # dem.params.Material, one table per material (index = order)
    youngs_modulus = 5e6
    poisson_ratio = 0.3
    particle_density = 2500.0           # the grain density [kg/m^3] (the key `density` is refused)
    restitution = 0.5
    friction = 0.5

    [particles]             # either a file ...
    file = "bed.csv"        #   columns x, y, z [, radius]; header line allowed
    radius = 0.002          #   used when the file has no radius column
    material = 0
    velocity = [0.0, 0.0, -1.0]         # initial velocity of the inserted grains [m/s] (default 0)
    # ... or a random overlap-free packing (dem.insertion.random_packing):
    # packing = { region = "box", lo = [...], hi = [...], n = 2000, radius = 0.002, seed = 1 }
    #   region = "cylinder": radius_region, z_min, z_max; radius_max for polydisperse radii

    [walls]                 # dem.walls
    box = { lo = [...], hi = [...], open_faces = ["z+"] }
    planes = [ { point = [0, 0, 0], normal = [0, 0, 1], name = "plug" } ]
    cylinders = [ { axis_point = [0,0,0], axis = [0,0,1], radius = 0.05, t_min = 0.0, t_max = 0.3 } ]
    cones = [ { axis_point = [0,0,0], axis = [0,0,1], t_min = 0, t_max = 0.1, radius_min_t = 0.01, radius_max_t = 0.1 } ]
    meshes = [ { file = "hopper.stl", name = "hopper" } ]

    [discharge]             # dem.params.Discharge (optional)
    mode = "remove"
    outlet_z = -0.01

    [run]
    steps = 20000
    output_every = 2000     # VTU + snapshot every so many steps (0 = only at the end)
    restart_every = 0
    open_plug_at = 10000    # step at which the wall named `plug` is switched off (-1 = never)
    plug = "plug"
    out = "dem_out"         # relative to the case file
    stop_time = 2.0         # stop early once the simulated time reaches this [s] (optional)
    min_grains = 100        # stop early once fewer grains remain (optional; 0 = never)
    record = "full"         # "full": VTU + snapshot every output_every; "light": the time series only
    record_every = 500      # steps between rows of the time series (default: output_every, else 1000)
    outlet_plane_z = 0.0    # [m] "above the outlet" in the time series means z > this

Outputs in ``out``: ``series.csv`` (the light time series of `dem.hopper.series_row`: time,
n_particles, n_above_outlet, discharged_mass), ``discharge.csv`` (time, mass, count),
``case.json`` (the parameters as read, for the record), ``restart_<step>.npz``; with
``record = "full"`` also ``particles_<step>.vtu`` (ParaView) and ``snapshot_<step>.npz``
(dem.snapshot.Snapshot). Unknown keys and bad values are refused naming the key.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path


def _load_toml(path: Path) -> dict:
    import tomllib

    with open(path, "rb") as fh:
        return tomllib.load(fh)


def _table(case: dict, name: str, required: bool = True) -> dict:
    if name not in case:
        if required:
            raise ValueError(f"case file: missing [{name}] table")
        return {}
    value = case[name]
    if not isinstance(value, dict):
        raise ValueError(f"case file: [{name}] must be a table")
    return value


def _build(cls, kw: dict, where: str):
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(kw) - names
    if unknown:
        raise ValueError(f"case file: unknown key(s) {sorted(unknown)} in [{where}]; allowed: {sorted(names)}")
    return cls(**kw)


def build_walls(spec: dict):
    """WallSet from the [walls] table."""
    from dem.walls import Cone, Cylinder, Plane, TriangleMesh, WallSet

    walls = WallSet()
    if "box" in spec:
        b = spec["box"]
        box = WallSet.box(b["lo"], b["hi"], open_faces=tuple(b.get("open_faces", ())), material=b.get("material", 0))
        for e in box.entries:
            walls.add(e.shape, name=e.name, material=e.material)
    for key, cls in (("planes", Plane), ("cylinders", Cylinder), ("cones", Cone)):
        for k, item in enumerate(spec.get(key, [])):
            item = dict(item)
            name, material = item.pop("name", None), item.pop("material", 0)
            active = item.pop("active", True)
            walls.add(_build(cls, item, f"walls.{key}[{k}]"), name=name, material=material, active=active)
    for k, item in enumerate(spec.get("meshes", [])):
        item = dict(item)
        walls.add(TriangleMesh.from_file(item["file"]), name=item.get("name"), material=item.get("material", 0))
    unknown = set(spec) - {"box", "planes", "cylinders", "cones", "meshes"}
    if unknown:
        raise ValueError(f"case file: unknown key(s) {sorted(unknown)} in [walls]")
    return walls


def build_particles(spec: dict, materials, base: Path, walls):
    """ParticleState from the [particles] table."""
    import numpy as np

    from dem.state import ParticleState

    unknown = set(spec) - {"file", "radius", "material", "packing", "velocity"}
    if unknown:
        raise ValueError(f"case file: unknown key(s) {sorted(unknown)} in [particles]; allowed: "
                         "['file', 'material', 'packing', 'radius', 'velocity']")
    mat = int(spec.get("material", 0))
    if not 0 <= mat < len(materials):
        raise ValueError(f"case file: particles.material = {mat} is not a material index")
    density = materials[mat].particle_density
    velocity = spec.get("velocity", (0.0, 0.0, 0.0))
    try:
        velocity = np.array([float(c) for c in velocity], dtype=np.float64)
    except (TypeError, ValueError):
        velocity = np.zeros(0)
    if velocity.shape != (3,) or not np.all(np.isfinite(velocity)):
        raise ValueError(f"case file: particles.velocity = {spec.get('velocity')!r} must be 3 finite numbers [m/s]")
    if "file" in spec:
        path = (base / spec["file"]).resolve()
        data = np.loadtxt(path, delimiter="," if path.suffix == ".csv" else None, ndmin=2,
                          skiprows=1 if path.suffix == ".csv" else 0)
        if data.shape[1] not in (3, 4):
            raise ValueError(f"case file: particles.file {path} must have 3 (x y z) or 4 (x y z r) columns")
        radius = data[:, 3] if data.shape[1] == 4 else float(spec["radius"])
        return ParticleState.spheres(data[:, :3], radius, density, material=mat,
                                     v=np.tile(velocity, (len(data), 1)))
    if "packing" in spec:
        from dem import insertion

        p = dict(spec["packing"])
        n, r = int(p["n"]), float(p["radius"])
        if "radius_max" in p:
            radii = insertion.polydisperse_radii(n, r, float(p["radius_max"]), seed=int(p.get("seed", 0)))
        else:
            radii = np.full(n, r)
        kind = p.get("region", "box")
        if kind == "box":
            region = insertion.Box(p["lo"], p["hi"])
        elif kind == "cylinder":
            region = insertion.CylinderRegion(p["radius_region"], p["z_min"], p["z_max"])
        else:
            raise ValueError(f"case file: particles.packing.region = {kind!r}; choose 'box' or 'cylinder'")
        x = insertion.random_packing(region, radii, seed=int(p.get("seed", 0)), walls=walls)
        return ParticleState.spheres(x, radii, density, material=mat, v=np.tile(velocity, (len(x), 1)))
    raise ValueError("case file: [particles] needs `file` or `packing`")


def run_case(path: Path, out: Path | None = None, threads: int | None = None, progress: bool = True) -> Path:
    import numpy as np

    from dem.params import Discharge, Material, SimulationParams
    from dem.simulation import Simulation

    path = Path(path)
    case = _load_toml(path)
    sim_kw = dict(_table(case, "simulation"))
    if threads is not None:
        sim_kw["n_threads"] = threads
    params = _build(SimulationParams, sim_kw, "simulation")
    mats = case.get("materials")
    if not mats or not isinstance(mats, list):
        raise ValueError("case file: needs at least one [[materials]] table")
    for k, m in enumerate(mats):
        if "density" in m:
            raise ValueError(f"case file: materials[{k}].density is not a key; write particle_density "
                             "(the grain density [kg/m^3])")
    materials = [_build(Material, m, f"materials[{k}]") for k, m in enumerate(mats)]
    walls = build_walls(_table(case, "walls", required=False))
    state = build_particles(_table(case, "particles"), materials, path.parent, walls)
    dis = _table(case, "discharge", required=False)
    discharge = _build(Discharge, dis, "discharge") if dis else None
    run = RunSettings.from_table(_table(case, "run"))
    out = Path(out) if out is not None else path.parent / run.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "case.json").write_text(json.dumps(dict(
        source=str(path), simulation=asdict(params), materials=[asdict(m) for m in materials],
        discharge=asdict(discharge) if discharge else None, run=asdict(run), n_particles=state.n_particles),
        indent=2))

    sim = Simulation(state, materials, params, walls=walls if len(walls) else None, discharge=discharge)
    _run_loop(sim, run, out, progress)
    rec = sim.discharge_record()
    np.savetxt(out / "discharge.csv", rec, delimiter=",", header="time_s,mass_kg,count", comments="")
    print(f"dem: {sim.step_count} steps, t = {sim.time:.6g} s, {sim.state.n_particles} particles, "
          f"{sim.n_discharged} discharged ({sim.discharged_mass:.6g} kg), {sim.n_escaped} escaped; "
          f"results in {out}")
    return out


RECORD_MODES = ("full", "light")


@dataclass(frozen=True)
class RunSettings:
    """The [run] table (see the module docstring); every value checked, naming the key."""

    steps: int = 0
    output_every: int = 0
    restart_every: int = 0
    open_plug_at: int = -1
    plug: str = "plug"
    out: str = "dem_out"
    stop_time: float | None = None
    min_grains: int = 0
    record: str = "full"
    record_every: int | None = None
    outlet_plane_z: float = 0.0

    def __post_init__(self):
        for name in ("steps", "output_every", "restart_every", "min_grains"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise ValueError(f"case file: run.{name} = {v!r} must be an integer >= 0")
        if not (isinstance(self.open_plug_at, int) and self.open_plug_at >= -1):
            raise ValueError(f"case file: run.open_plug_at = {self.open_plug_at!r} must be an integer >= -1")
        if self.record not in RECORD_MODES:
            raise ValueError(f"case file: run.record = {self.record!r} must be one of {RECORD_MODES}")
        if self.record_every is not None and not (isinstance(self.record_every, int) and self.record_every >= 1):
            raise ValueError(f"case file: run.record_every = {self.record_every!r} must be an integer >= 1")
        if self.stop_time is not None and not (isinstance(self.stop_time, (int, float)) and self.stop_time > 0):
            raise ValueError(f"case file: run.stop_time = {self.stop_time!r} must be > 0 [s]")
        if not isinstance(self.outlet_plane_z, (int, float)):
            raise ValueError(f"case file: run.outlet_plane_z = {self.outlet_plane_z!r} must be a number [m]")

    @classmethod
    def from_table(cls, table: dict) -> "RunSettings":
        return _build(cls, dict(table), "run")

    @property
    def series_every(self) -> int:
        """Steps between rows of the time series."""
        if self.record_every is not None:
            return self.record_every
        return self.output_every or 1000


def _run_loop(sim, run: RunSettings, out: Path, progress: bool):
    """Advance to run.steps in chunks ending at every output, restart, series and plug mark;
    stop early at run.stop_time or below run.min_grains; write series.csv."""
    import numpy as np

    from dem.hopper import SERIES_COLUMNS, series_row

    full = run.record == "full"

    def write(s):
        tag = f"{s.step_count:09d}"
        s.write_vtu(out / f"particles_{tag}.vtu")
        s.snapshot().save(out / f"snapshot_{tag}.npz")

    every = {k: v for k, v in (("output", run.output_every if full else 0), ("restart", run.restart_every),
                               ("series", run.series_every)) if v}
    series = [series_row(sim, run.outlet_plane_z)]
    if full:
        write(sim)
    done, stopped = 0, False
    while done < run.steps and not stopped:
        marks = [run.steps] + [(done // v + 1) * v for v in every.values()]
        if run.open_plug_at > done:
            marks.append(run.open_plug_at)
        target = min(marks)
        sim.run(target - done, progress=progress)
        done = target
        stopped = bool((run.stop_time is not None and sim.time >= run.stop_time)
                       or (run.min_grains and sim.state.n_particles < run.min_grains))
        last = done == run.steps or stopped
        if done == run.open_plug_at:
            sim.set_wall_active(run.plug, False)
        if done % run.series_every == 0 or last:
            series.append(series_row(sim, run.outlet_plane_z))
        if full and (run.output_every and done % run.output_every == 0 or last):
            write(sim)
        if run.restart_every and done % run.restart_every == 0 or last:
            sim.save_restart(out / f"restart_{sim.step_count:09d}.npz")
    np.savetxt(out / "series.csv", np.array(series, dtype=float).reshape(-1, len(SERIES_COLUMNS)), delimiter=",",
               header=",".join(SERIES_COLUMNS), comments="")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dem", description="numba DEM for hoppers")
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a case file (TOML)")
    r.add_argument("case", type=Path)
    r.add_argument("--out", type=Path, default=None, help="output folder (default: [run].out)")
    r.add_argument("--threads", type=int, default=None, help="override simulation.n_threads")
    r.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        if args.command == "run":
            run_case(args.case, args.out, args.threads, progress=not args.no_progress)
    except ValueError as err:
        print(f"dem: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

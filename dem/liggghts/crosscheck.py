"""The same small hopper in the project's DEM and in LIGGGHTS through the exported deck.

Both engines run one protocol, serially: ``n_particles`` grains placed at random (solid
fraction ``fill_fraction``) in the bin above the transition, settled with the outlet closed
for ``settle_time``, then discharged with removal below ``outlet_z`` for ``discharge_time``.
Compared: the discharge rate (`dem.hopper.discharge_rate` over the same window after opening,
batch-means error of 4 sub-windows) and the settled bulk density (`dem.hopper.bulk_density`
in the bin slice of `dem.hopper.measure_discharge`; error from 4 sub-slices in z). The cost
per particle-step of each engine: its wall time (LIGGGHTS: the sum of its "Loop time"s; the
project: settling + discharge, compilation excluded) and its CPU time (LIGGGHTS: the child
process' user + system time, set-up and file output included) over the particle-steps.
Walls: the project's analytic cone and cylinder; LIGGGHTS the geometry's STL (faceted).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

from dem.hopper import bulk_density, dem_hopper, discharge_rate
from dem.liggghts.deck import DeckOptions, write_deck
from dem.liggghts.results import read_run


def _density_with_error(snapshot_x, mass, geometry, diameter, periodic_y, depth=None, n_slices=4):
    """Bulk density over the measure_discharge slice and its error from n_slices sub-slices."""
    from types import SimpleNamespace

    r = 0.5 * diameter
    zt, b = geometry.transition_height, 0.5 * geometry.bin_size
    top = float(np.percentile(snapshot_x[:, 2], 95))
    z0, z1 = zt + 4 * r, max(top - 4 * r, zt + 8 * r)
    state = SimpleNamespace(x=snapshot_x, mass=mass)
    box_lo, box_hi = (0.0, 0.0, 0.0), (0.0, depth or 0.0, 0.0)
    view = SimpleNamespace(state=state, params=SimpleNamespace(periodic=(False, periodic_y, False),
                                                               box_lo=box_lo, box_hi=box_hi))
    rho = bulk_density(view, z0, z1, b - 4 * r)
    edges = np.linspace(z0, z1, n_slices + 1)
    parts = [bulk_density(view, a, c, b - 4 * r) for a, c in zip(edges[:-1], edges[1:])]
    return rho, float(np.std(parts, ddof=1) / math.sqrt(n_slices)), parts


def particle_steps(n0: int, n_settle_steps: int, record, t_open: float, dt: float, n_discharge_steps: int) -> float:
    """Particle-steps of a run: ``n0`` grains for the settling steps, then n0 minus the grains
    discharged by each discharge step's time (the record's count, a step function)."""
    rec = np.asarray(record, dtype=float).reshape(-1, 3)
    t = t_open + dt * np.arange(1, n_discharge_steps + 1)
    k = np.searchsorted(rec[:, 0], t, side="right")
    gone = np.where(k > 0, rec[np.maximum(k - 1, 0), 2], 0.0)
    return float(n0 * n_settle_steps + np.sum(n0 - gone))


def run_project(geometry, options: DeckOptions, insertion_z, seed: int = 1, progress: bool = False) -> dict:
    """The protocol in the project's DEM (analytic walls, one thread)."""
    from dem.insertion import CylinderRegion, random_packing
    from dem.params import Discharge
    from dem.simulation import Simulation
    from dem.state import ParticleState
    from dem.liggghts.deck import project_time_step

    d, r = options.diameter, 0.5 * options.diameter
    outlet_z = -options.outlet_depth * d
    hop = dem_hopper(geometry, d, walls="analytic", headroom=insertion_z[1] + 10 * d - geometry.top_height,
                     material=1, outlet_z=outlet_z)
    n = options.n_particles
    region = CylinderRegion(0.5 * geometry.bin_size - 0.5 * d, insertion_z[0], insertion_z[1])
    x = random_packing(region, np.full(n, r), seed=seed, walls=hop.walls)
    dt = project_time_step(options.grain, r, options.rayleigh_fraction)
    params = hop.simulation_params(dt, rayleigh_fraction=options.rayleigh_fraction, n_threads=1)
    state = ParticleState.monodisperse(x, r, options.grain.density)
    sim = Simulation(state, options.materials, params, walls=hop.walls,
                     discharge=Discharge(mode="remove", outlet_z=outlet_z), pairs=options.pairs)
    n_settle = max(1, int(round(options.settle_time / dt)))
    n_dis = max(1, int(round(options.discharge_time / dt)))
    t0 = time.perf_counter()
    sim.run(1)  # compile outside the timing
    t_compile = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    sim.run(n_settle - 1, progress=progress)
    t_settle = time.perf_counter() - t0
    settled_x, settled_m = sim.state.x.copy(), sim.state.mass.copy()
    n_settled = sim.state.n_particles
    sim.open_plug("plug")
    t_open = sim.time
    t0 = time.perf_counter()
    sim.run(n_dis, progress=progress)
    t_dis = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {"cpu_seconds": cpu, "record": sim.discharge_record(), "t_open": t_open, "dt": dt, "settled_x": settled_x,
            "settled_mass": settled_m, "n_settled": n_settled, "n_escaped": int(sim.n_escaped),
            "seconds": {"compile": t_compile, "settle": t_settle, "discharge": t_dis},
            "particle_steps": particle_steps(n, n_settle - 1, sim.discharge_record(), t_open, dt, n_dis)}


def run_liggghts(geometry, options: DeckOptions, directory, timeout: float = 3600) -> dict:
    """The protocol in LIGGGHTS through the exported deck (serial)."""
    exe = shutil.which("liggghts")
    if exe is None:
        raise RuntimeError("LIGGGHTS is not installed (apt-get install liggghts)")
    deck = write_deck(geometry, directory, options, case_name="crosscheck")
    import resource

    t0 = time.perf_counter()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([str(deck.directory / "run.sh"), "1", "-screen", "/dev/null"], capture_output=True,
                          text=True, timeout=timeout)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    seconds = time.perf_counter() - t0
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    log = (deck.directory / "log.liggghts").read_text(errors="replace")
    if proc.returncode != 0 or "ERROR" in log:
        raise RuntimeError(f"LIGGGHTS failed: {proc.stderr[-1000:]} {log[-2000:]}")
    loops = [(float(a), int(b), int(c)) for a, b, c in
             __import__("re").findall(r"Loop time of ([\d.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms", log)]
    run = read_run(deck.directory, contacts=False)
    return {"deck": deck, "run": run, "seconds": seconds, "cpu_seconds": cpu, "loops": loops,
            "loop_seconds": sum(l[0] for l in loops), "particle_steps": liggghts_particle_steps(run, loops)}


def liggghts_particle_steps(run, loops) -> float:
    """Particle-steps of an exported run from its log's loops ((seconds, steps, atoms at the end)
    of in.fill's two runs, then in.discharge's) and its discharge record."""
    n0 = int(run.settled.n_particles)
    n_fill = sum(l[1] for l in loops[:2])
    n_dis = sum(l[1] for l in loops[2:])
    return particle_steps(n0, n_fill, run.discharge_record, run.t_open, run.dt, n_dis)


def cross_check(geometry, options: DeckOptions, directory, seed: int = 1, rate_window_start: float = 0.1,
                progress: bool = False) -> dict:
    """Run both engines; return the rates, bulk densities, their errors and costs (JSON-ready)."""
    lig = run_liggghts(geometry, options, Path(directory) / "liggghts")
    z_ins = tuple(lig["deck"].parameters["insertion_region_z"])
    ours = run_project(geometry, options, z_ins, seed=seed, progress=progress)
    d = options.diameter
    out = {}
    for name, rec, t_open, x, m in (
            ("project", ours["record"], ours["t_open"], ours["settled_x"], ours["settled_mass"]),
            ("liggghts", lig["run"].discharge_record, lig["run"].t_open, lig["run"].settled.x, lig["run"].settled.mass)):
        t0, t1 = t_open + rate_window_start, t_open + options.discharge_time
        rate, err = discharge_rate(rec, t0, t1)
        rho, rho_err, _ = _density_with_error(x, m, geometry, d, periodic_y=not geometry.axisymmetric,
                                              depth=getattr(geometry, "depth", None))
        out[name] = {"rate": rate, "rate_error": err, "rate_window": [t0, t1],
                     "bulk_density": rho, "bulk_density_error": rho_err, "n_settled": int(len(x))}
    out["project"].update(seconds=ours["seconds"], cpu_seconds=ours["cpu_seconds"],
                          particle_steps=ours["particle_steps"], n_escaped=ours["n_escaped"],
                          wall_per_particle_step=(ours["seconds"]["settle"] + ours["seconds"]["discharge"])
                          / ours["particle_steps"],
                          cpu_per_particle_step=ours["cpu_seconds"] / ours["particle_steps"])
    out["liggghts"].update(seconds=lig["seconds"], cpu_seconds=lig["cpu_seconds"], loop_seconds=lig["loop_seconds"],
                           particle_steps=lig["particle_steps"],
                           wall_per_particle_step=lig["loop_seconds"] / lig["particle_steps"],
                           cpu_per_particle_step=lig["cpu_seconds"] / lig["particle_steps"])
    for key, err_key in (("rate", "rate_error"), ("bulk_density", "bulk_density_error")):
        a, b = out["project"][key], out["liggghts"][key]
        sigma = math.hypot(out["project"][err_key], out["liggghts"][err_key])
        out[f"{key}_difference"] = {"relative": (b - a) / a, "absolute": b - a, "combined_error": sigma,
                                    "in_sigmas": abs(b - a) / sigma if sigma > 0 else math.inf}
    out["dt"] = ours["dt"]
    out["n_particles"] = options.n_particles
    return out

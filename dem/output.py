"""DEM output: snapshots with per-contact data, particle VTU files, restart files."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from dem.snapshot import Snapshot
from dem.space import min_image_array

RESTART_VERSION = 1


def make_snapshot(sim) -> Snapshot:
    """Fill a `dem.snapshot.Snapshot` from the last step of ``sim`` (contacts touching now).

    force[c] is on pair_i[c] by pair_j[c]; branch = x_i - x_j (minimum image); contact point
    at the middle of the overlap on the line of centres. Wall contacts from the wall slots."""
    s, nl = sim.state, sim.nlist
    n = s.n_particles
    m = nl.n_pairs
    rows = np.repeat(np.arange(n), np.diff(nl.start))
    fr = nl.hist[:m, 6:9]
    touching = nl.touch[:m] != 0
    pi = rows[touching]
    pj = nl.j_index[:m][touching]
    branch = min_image_array(s.x[pi] - s.x[pj], np.subtract(sim.params.box_hi, sim.params.box_lo),
                             sim.params.periodic, sim.lees_edwards_shift)
    dist = np.linalg.norm(branch, axis=1)
    normal = branch / dist[:, None] if len(dist) else branch
    delta = s.radius[pi] + s.radius[pj] - dist
    point = s.x[pi] - (s.radius[pi] - 0.5 * delta)[:, None] * normal
    wi, ws = np.nonzero(sim.wkey >= 0)
    key_base = sim.wall_arrays.tri.shape[0] + 1
    return Snapshot(
        time=sim.time, x=s.x.copy(), v=s.v.copy(), omega=s.omega.copy(), radius=s.radius.copy(),
        mass=s.mass.copy(), box_lo=np.asarray(sim.params.box_lo), box_hi=np.asarray(sim.params.box_hi),
        periodic=np.asarray(sim.params.periodic), pair_i=pi.astype(np.int64), pair_j=pj.astype(np.int64),
        contact_point=point, force=fr[touching].copy(), branch=branch,
        wall_i=wi.astype(np.int64), wall_id=(sim.wkey[wi, ws] // key_base).astype(np.int64),
        wall_point=sim.whist[wi, ws, 9:12].copy(), wall_force=sim.whist[wi, ws, 6:9].copy(),
    )


def write_particles_vtu(path, sim) -> Path:
    """Particles as VTU vertices (ParaView: Glyph filter, scale by 'radius')."""
    import meshio

    s = sim.state
    n = s.n_particles
    mesh = meshio.Mesh(
        points=s.x,
        cells=[("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))],
        point_data={"radius": s.radius, "velocity": s.v, "omega": s.omega, "mass": s.mass,
                    "id": s.ids.astype(np.float64), "material": s.material.astype(np.float64),
                    "force": sim.f.copy()},
    )
    path = Path(path)
    meshio.write(path, mesh, file_format="vtu")
    return path


def _json(obj) -> np.ndarray:
    return np.array(json.dumps(obj))


def save_restart(sim, path) -> Path:
    """Everything needed to continue ``sim`` bit-for-bit: state, forces, neighbour list with
    contact history, wall slots, counters, random state, parameters, materials and walls."""
    path = Path(path)
    s, nl, wa = sim.state, sim.nlist, sim.wall_arrays
    data = dict(
        version=np.array(RESTART_VERSION),
        x=s.x, v=s.v, omega=s.omega, radius=s.radius, mass=s.mass, inertia=s.inertia,
        material=s.material, ids=s.ids, f=sim.f, t=sim.t,
        nl_start=nl.start, nl_j=nl.j_index[: nl.n_pairs], nl_hist=nl.hist[: nl.n_pairs], nl_touch=nl.touch[: nl.n_pairs], nl_xref=nl.x_ref,
        wkey=sim.wkey, whist=sim.whist, wcand=sim._wcand,
        wall_kind=wa.kind, wall_params=wa.params, wall_tri=wa.tri, wall_active=wa.active,
        wall_grid_start=wa.grid_start, wall_grid_items=wa.grid_items, wall_material=wa.material,
        discharge_log=sim.discharge_record(),
        meta=_json(dict(
            time=sim.time, step_count=sim.step_count, n_escaped=sim.n_escaped,
            escape_log=sim.escape_log, discharged_mass=sim.discharged_mass,
            n_discharged=sim.n_discharged, nl_builds=nl.n_builds, skin=sim.skin, wcap=sim.wcap,
            cb_cap=sim._cb_cap, ccap=sim.ccap, wall_names=sim.wall_names,
            params=asdict(sim.params), materials=[asdict(m) for m in sim.materials],
            pairs=[asdict(p) for p in sim.pairs],
            discharge=asdict(sim.discharge) if sim.discharge is not None else None,
            rng=sim._rng.bit_generator.state, drop_z=sim._drop_z, last_sort=sim._last_sort,
        )),
    )
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **data)
    return path


def load_restart(path, walls=None):
    """Rebuild a `Simulation` from `save_restart` output; continues the identical trajectory.

    walls (WallSet | None) - pass the original WallSet to keep name-based switching; its arrays
    must equal the stored ones. None = walls rebuilt from the stored arrays."""
    from dem.params import Discharge, Material, PairProperties, SimulationParams
    from dem.simulation import Simulation
    from dem.state import ParticleState
    from dem.walls import WallArrays

    with np.load(path, allow_pickle=False) as f:
        d = {k: f[k] for k in f.files}
    if int(d["version"]) != RESTART_VERSION:
        raise ValueError(f"restart file {path}: version {int(d['version'])} != {RESTART_VERSION}")
    meta = json.loads(str(d["meta"]))
    params = SimulationParams(**meta["params"])
    materials = [Material(**m) for m in meta["materials"]]
    pairs = [PairProperties(**p) for p in meta["pairs"]]
    discharge = Discharge(**meta["discharge"]) if meta["discharge"] is not None else None
    stored = WallArrays(d["wall_kind"], d["wall_params"], d["wall_tri"], d["wall_active"].astype(np.bool_),
                        d["wall_grid_start"], d["wall_grid_items"], d["wall_material"])
    if walls is not None:
        wa = walls.arrays()
        for name in ("kind", "params", "tri", "material"):
            if not np.array_equal(getattr(wa, name), getattr(stored, name)):
                raise ValueError(f"restart file {path}: the given walls differ from the stored ones ({name})")
        wa.active[:] = stored.active
        wall_arg = walls
    else:
        wall_arg = stored
    state = ParticleState(x=d["x"], v=d["v"], omega=d["omega"], radius=d["radius"], mass=d["mass"],
                          inertia=d["inertia"], material=d["material"], ids=d["ids"])
    sim = Simulation.__new__(Simulation)
    # construct without the initial force evaluation, then overwrite the dynamic data
    sim._restore(state, materials, params, wall_arg, discharge, pairs, meta["wall_names"], skin=meta["skin"])
    sim.f[:] = d["f"]
    sim.t[:] = d["t"]
    nl = sim.nlist
    nl.start = d["nl_start"].astype(np.int64)
    m = int(nl.start[-1])
    nl.capacity = max(m, 1)
    nl.j_index = np.ascontiguousarray(d["nl_j"], dtype=np.int64) if m else np.zeros(1, np.int64)
    nl.hist = np.ascontiguousarray(d["nl_hist"]) if m else np.zeros((1, d["nl_hist"].shape[1]))
    nl.touch = np.ascontiguousarray(d["nl_touch"], dtype=np.uint8) if m else np.zeros(1, np.uint8)
    nl.x_ref = d["nl_xref"].copy()
    nl.n_builds = meta["nl_builds"]
    sim._chunks = nl.chunks(sim.n_threads)
    sim._alloc_force_buffers()
    sim.wcap = meta["wcap"]
    sim.wkey = d["wkey"].copy()
    sim.whist = d["whist"].copy()
    sim._wcand = d["wcand"].copy()
    sim.ccap = meta["ccap"]
    sim._cb_cap = meta["cb_cap"]
    sim._alloc_contact_buffers()
    sim.time = meta["time"]
    sim.step_count = meta["step_count"]
    sim.n_escaped = meta["n_escaped"]
    sim.escape_log = [tuple(e) for e in meta["escape_log"]]
    sim.discharged_mass = meta["discharged_mass"]
    sim.n_discharged = meta["n_discharged"]
    sim.discharge_log = [tuple(r) for r in d["discharge_log"].tolist()]
    sim._rng.bit_generator.state = meta["rng"]
    sim._drop_z = meta["drop_z"]
    sim._last_sort = meta["last_sort"]
    sim._active_seen = sim.wall_arrays.active.copy()
    return sim

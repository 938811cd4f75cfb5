"""DEM output: snapshots with per-contact data, particle VTU files, restart files."""

from __future__ import annotations

import json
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


def save_restart(sim, path) -> Path:
    """Write `Simulation.state_dict` to a compressed ``.npz`` file (arrays as arrays, the rest as
    one JSON string ``meta``, and the format ``version``)."""
    path = Path(path)
    state = sim.state_dict()
    with open(path, "wb") as fh:
        np.savez_compressed(fh, version=np.array(RESTART_VERSION), meta=np.array(json.dumps(state["meta"])),
                            **state["arrays"])
    return path


def load_restart(path, walls=None):
    """Rebuild a `Simulation` from `save_restart` output (`Simulation.from_state_dict`); it
    continues the identical trajectory. walls: as `Simulation.from_state_dict`."""
    from dem.simulation import Simulation

    with np.load(path, allow_pickle=False) as f:
        d = {k: f[k] for k in f.files}
    version = int(d.pop("version"))
    if version != RESTART_VERSION:
        raise ValueError(f"restart file {path}: version {version} != {RESTART_VERSION}")
    meta = json.loads(str(d.pop("meta")))
    try:
        return Simulation.from_state_dict({"arrays": d, "meta": meta}, walls)
    except ValueError as err:
        raise ValueError(f"restart file {path}: {err}") from None

"""Checkpoints of a transient run: everything needed to continue it, in one ``.npz`` file."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from hopperfem.conditions import WallContact
from hopperfem.elastoplastic import ElastoPlasticMaterial, PlasticState
from hopperfem.transient import TransientOptions, TransientProblem, TransientState
from hopperfem.transient_history import History


def save_checkpoint(path, problem, state, history, options) -> Path:
    """Write everything needed to continue the run (state, history, all parameters) to ``.npz``."""
    path = Path(path)
    mesh = problem.mesh
    boundaries = {f"boundary_{k}": v for k, v in (mesh.boundaries or {}).items()}
    np.savez_compressed(
        path, p=mesh.p, t=mesh.t, problem=json.dumps(problem.parameters()),
        options=json.dumps(dataclasses.asdict(options)),
        time=state.time, step=state.step, time_step=state.time_step, velocity=state.velocity,
        stress=state.plastic.stress, plastic_strain=state.plastic.plastic_strain,
        eq_plastic_strain=state.plastic.eq_plastic_strain, mode=state.plastic.mode,
        wall_normal=state.wall_normal, wall_shear=state.wall_shear,
        history=json.dumps(history.to_dict()),
        history_wall_normal=np.array(history.wall_normal),
        history_wall_shear=np.array(history.wall_shear),
        filling_wall_normal=(history.filling_wall_normal if history.filling_wall_normal is not None
                             else np.zeros(0)),
        **boundaries)
    return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")


def load_checkpoint(path):
    """``(problem, state, history, options)`` from :func:`save_checkpoint`."""
    from skfem import MeshTri

    from hopperfem.material import material_from_dict

    data = np.load(path, allow_pickle=False)
    boundaries = {k[len("boundary_"):]: data[k] for k in data.files if k.startswith("boundary_")}
    mesh = MeshTri(data["p"], data["t"]).with_boundaries(boundaries)
    par = json.loads(str(data["problem"]))
    viscous = None if par["viscous"] is None else material_from_dict(par["viscous"])
    geometry = None
    if par.get("geometry") is not None:
        import hopperfem.geometry as geometries

        spec = dict(par["geometry"])
        geometry = getattr(geometries, spec.pop("kind"))(**spec)
    problem = TransientProblem(
        mesh, ElastoPlasticMaterial(**par["material"]), viscous,
        WallContact(par["wall_friction"], par["unilateral_contact"]),
        axisymmetric=par["axisymmetric"], gravity=par["gravity"],
        wall_stiffness=par["wall_stiffness"],
        intorder=par["intorder"], continuous_pressure=par.get("continuous_pressure", True),
        geometry=geometry)
    state = TransientState(
        float(data["time"]), int(data["step"]), float(data["time_step"]), data["velocity"],
        PlasticState(data["stress"], data["plastic_strain"], data["eq_plastic_strain"], data["mode"]),
        data["wall_normal"], data["wall_shear"])
    h = json.loads(str(data["history"]))
    history = History(rows=h["rows"], wall_z=None if h["wall_z"] is None else np.array(h["wall_z"]),
                      wall_normal=list(data["history_wall_normal"]),
                      wall_shear=list(data["history_wall_shear"]), steps=h["steps"],
                      filling_wall_normal=data["filling_wall_normal"] if data["filling_wall_normal"].size
                      else None)
    options = json.loads(str(data["options"]))
    return problem, state, history, TransientOptions(**options)


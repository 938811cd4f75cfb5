"""The time series of a transient run (:class:`History`), one row per recorded step, and the
steady-state test of :func:`hopperfem.transient.march`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hopperfem.boundaries import WALL
from hopperfem.elastoplastic import pressure


@dataclass
class History:
    """Time series written by :func:`march` (one row every ``record_interval`` steps)."""

    rows: list = field(default_factory=list)  # dicts of scalars
    wall_z: np.ndarray | None = None  # (n,) heights of the right-hand wall points [m]
    wall_normal: list = field(default_factory=list)  # per row, (n,) [Pa]
    wall_shear: list = field(default_factory=list)
    steps: list = field(default_factory=list)  # every attempted step: dict
    filling_wall_normal: np.ndarray | None = None

    def column(self, name) -> np.ndarray:
        return np.array([r[name] for r in self.rows])

    def to_dict(self) -> dict:
        return {"rows": self.rows, "wall_z": None if self.wall_z is None else self.wall_z.tolist(),
                "steps": self.steps}


def wall_side(problem):
    """Indices (flattened wall points) of the right-hand wall (plane: x > 0), sorted by z."""
    x, z = problem.wall_x[0].ravel(), problem.wall_x[1].ravel()
    keep = np.flatnonzero(x > 0 if not problem.axisymmetric else np.ones_like(x, dtype=bool))
    return keep[np.argsort(z[keep], kind="stable")]


def transition_height(problem) -> float:
    """z [m] of the bin/hopper transition: the geometry's when the problem has one, else the
    wall vertex where the (right-hand) mesh wall turns most."""
    if problem.geometry is not None:
        return float(problem.geometry.transition_height)
    mesh = problem.mesh
    facets = mesh.boundaries[WALL]
    a, b = mesh.p[:, mesh.facets[0, facets]], mesh.p[:, mesh.facets[1, facets]]
    right = (a[0] + b[0]) > 0
    a, b = a[:, right], b[:, right]
    lower = np.where(a[1] <= b[1], 0, 1)
    lo = np.where(lower == 0, a, b)
    hi = np.where(lower == 0, b, a)
    order = np.argsort(lo[1])
    lo, hi = lo[:, order], hi[:, order]
    d = hi - lo
    angle = np.arctan2(d[0], d[1])
    if angle.size < 2:
        return float(hi[1].max())
    k = int(np.argmax(np.abs(np.diff(angle))))
    return float(hi[1, k])


def record(problem, state, history, *, step_info=None):
    """Append one history row (and the wall profile) for ``state``."""
    side = wall_side(problem)
    if history.wall_z is None:
        history.wall_z = problem.wall_x[1].ravel()[side]
    t_n = state.wall_normal.ravel()[side]
    u = state.velocity
    U, _ = problem.velocity_at_quadrature(u)
    zt = transition_height(problem)
    band = 2.0 * float(np.median(problem.element_size))
    near = np.abs(history.wall_z - zt) <= band
    p = pressure(state.plastic.stress)
    row = {
        "step": state.step, "time": state.time, "time_step": state.time_step,
        "discharge_rate": problem.discharge_rate(u),
        "kinetic_energy": problem.kinetic_energy(u),
        "max_speed": float(np.sqrt((U**2).sum(axis=0)).max()),
        "transition_wall_normal_stress": float(t_n[near].mean()) if near.any() else float("nan"),
        "transition_wall_normal_stress_max": float(t_n[near].max()) if near.any() else float("nan"),
        "max_wall_normal_stress": float(t_n.max()) if t_n.size else float("nan"),
        "z_of_max_wall_normal_stress": float(history.wall_z[np.argmax(t_n)]) if t_n.size else float("nan"),
        "mean_pressure": float(np.sum(p * problem.weights) / np.sum(problem.weights)),
        "yielded_fraction": float(np.mean(state.plastic.mode != 0)),
    }
    if step_info:
        row.update(step_info)
    history.rows.append(row)
    history.wall_normal.append(t_n.copy())
    history.wall_shear.append(state.wall_shear.ravel()[side].copy())
    return row



def is_steady(history: History, options) -> bool:
    """Whether discharge rate and kinetic energy varied by less than ``options.steady_tolerance``
    (relative) over the last ``options.steady_window`` after the outlet opened."""
    rows = [r for r in history.rows if r["time"] > options.outlet_open_time]
    if not rows or rows[-1]["time"] - rows[0]["time"] < 2.0 * options.steady_window:
        return False
    t_end = rows[-1]["time"]
    window = [r for r in rows if r["time"] >= t_end - options.steady_window]
    if len(window) < 3:
        return False
    for name in ("discharge_rate", "kinetic_energy"):
        v = np.array([r[name] for r in window])
        scale = max(abs(v).max(), 1e-300)
        if (v.max() - v.min()) / scale > options.steady_tolerance:
            return False
    return True


"""The FEM side of the DEM-vs-FEM comparison: the steady μ(I) flow on the comparison's mesh with
the mapped parameters, read through `hopperfem.post` (vertex fields, wall stresses, discharge).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class FemOptions:
    """The FEM side: mesh sizes [m] (None = the case's), solver continuation."""

    mesh_size: float | None = None
    outlet_size: float | None = None
    epsilon_steps: int = 3
    rtol: float = 1e-8

    def to_dict(self):
        return asdict(self)


def solve_fem(geometry, mesh, cp, o: FemOptions, progress: bool = False):
    """Steady μ(I) flow with the mapped continuum parameters ``cp``
    (`coupling_studies.mapping.ContinuumParameters`); Coulomb wall friction μ_w."""
    from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady
    from hopperfem.material import MuI

    material = MuI(mu_s=cp.mu_I.mu_s, mu_2=cp.mu_I.mu_2, I_0=cp.mu_I.I_0, grain_diameter=cp.grain_diameter,
                   particle_density=cp.particle_density, solid_fraction=cp.bulk_density / cp.particle_density)
    bcs = hopper_conditions(cp.wall_friction, axisymmetric=geometry.axisymmetric)
    options = SolverOptions(axisymmetric=geometry.axisymmetric, epsilon_steps=o.epsilon_steps, rtol=o.rtol,
                            progress=progress)
    return solve_steady(mesh, material, bcs, options)


def fem_discharge_rate(result) -> float:
    """The FEM discharge rate through the outlet [kg/s, or kg/(s m) plane] (`hopperfem.post`)."""
    from hopperfem import post

    return float(post.discharge_rate(result))


def fem_vertex_fields(result) -> dict:
    """FEM fields at the mesh vertices (`hopperfem.post.vertex_fields`) under the comparison's
    names: velocity (n, 2) [m/s], speed, pressure [Pa], shear_rate [1/s], shear_stress τ̄ [Pa],
    friction τ̄/p (NaN where p <= 0) and, for μ(I), inertial_number."""
    from hopperfem import post

    v = post.vertex_fields(result)
    out = {"velocity": v["velocity"], "speed": v["speed"], "pressure": v["pressure"],
           "shear_rate": v["shear_rate"], "shear_stress": v["tau_bar"]}
    with np.errstate(divide="ignore", invalid="ignore"):
        out["friction"] = np.where(out["pressure"] > 0, out["shear_stress"] / out["pressure"], np.nan)
    if "inertial_number" in v:
        out["inertial_number"] = np.where(out["pressure"] > 0, v["inertial_number"], np.nan)
    return out


def fem_wall_stress(result, geometry, s_stations):
    """FEM wall normal (compressive) and shear (upward, on the material) stress [Pa] at the arc
    lengths ``s_stations`` [m]: `hopperfem.post.wall_stresses` at the wall's facet quadrature
    points, placed by arc length (``geometry.wall_coordinate``), interpolated per side and
    averaged over the two walls of a plane hopper. post's shear uses the tangent (-n_z, n_x),
    which points up the right-hand wall and down the left one, so the left one's sign flips."""
    from hopperfem import post

    ws = post.wall_stresses(result)
    x, z = np.asarray(ws["x"]), np.asarray(ws["z"])
    s = geometry.wall_coordinate(np.column_stack([x, z]))
    normal = np.asarray(ws["normal_stress"])
    shear = np.where(x < 0, -1.0, 1.0) * np.asarray(ws["shear_stress"])
    sides = [np.ones(len(x), bool)] if geometry.axisymmetric else [x > 0, x < 0]
    res_n, res_t = [], []
    for sel in sides:
        order = np.argsort(s[sel])
        res_n.append(np.interp(s_stations, s[sel][order], normal[sel][order]))
        res_t.append(np.interp(s_stations, s[sel][order], shear[sel][order]))
    return np.mean(res_n, axis=0), np.mean(res_t, axis=0)

"""The FEM case function of the sweeps: one steady hopper flow from plain parameters.

``hopper_flow_case`` is top level and takes only JSON-able keywords, so dask can ship it to
worker processes by reference and the sweep cache can hash its parameters.  gmsh is not
thread-safe: run it on process workers (``ClusterOptions(processes=True)``, the default).
"""

from __future__ import annotations

import math
import time

GEOMETRIES = ("wedge", "cone")


def build_geometry(geometry: str, half_angle_deg: float, outlet_size: float, bin_size: float,
                   bin_height: float, depth: float = 0.012):
    """A WedgeHopper (``"wedge"``, plane) or ConicalHopper (``"cone"``, axisymmetric)."""
    from hopperfem.geometry import ConicalHopper, WedgeHopper

    if geometry == "wedge":
        return WedgeHopper(half_angle_deg=half_angle_deg, outlet_width=outlet_size,
                           bin_width=bin_size, bin_height=bin_height, depth=depth)
    if geometry == "cone":
        return ConicalHopper(half_angle_deg=half_angle_deg, outlet_diameter=outlet_size,
                             bin_diameter=bin_size, bin_height=bin_height)
    raise ValueError(f"geometry = {geometry!r} must be one of {GEOMETRIES}")


def hopper_flow_case(
    geometry: str,
    half_angle_deg: float,
    outlet_size: float,
    bin_size: float,
    bin_height: float,
    wall_friction_deg: float | None,
    material: dict,
    mesh_size: float,
    outlet_mesh_size: float,
    solver: dict | None = None,
    criterion: dict | None = None,
    depth: float = 0.012,
) -> dict:
    """Solve one steady hopper flow and return its discharge rate and flow pattern.

    geometry : "wedge" (plane strain) or "cone" (axisymmetric); half_angle_deg 90 = flat silo
    outlet_size, bin_size : outlet and bin width (wedge) or diameter (cone) [m]
    bin_height : height of the vertical bin above the transition [m]
    wall_friction_deg : Coulomb wall friction angle φ_w [deg] (μ_w = tan φ_w); None = no slip
    material : table for :func:`hopperfem.material.material_from_dict`
    mesh_size, outlet_mesh_size : element sizes [m] (capped at the outlet size)
    solver : keywords of :class:`hopperfem.flow.SolverOptions` (axisymmetric is set here)
    criterion : keywords of :class:`coupling_studies.flow_pattern.FlowPatternCriterion`

    Returns discharge_rate [kg/s] (cone) or [kg/(s m)] (wedge, per unit depth), the flow
    pattern fields, and solver statistics.  Raises if the solve diverges (the sweep records it).
    """
    from coupling_studies.flow_pattern import FlowPatternCriterion, classify_flow
    from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady
    from hopperfem.geometry import MeshOptions
    from hopperfem.material import material_from_dict

    start = time.perf_counter()
    geom = build_geometry(geometry, half_angle_deg, outlet_size, bin_size, bin_height, depth)
    size = min(mesh_size, outlet_size)
    mesh = geom.mesh(MeshOptions(element_size=size, outlet_element_size=min(outlet_mesh_size, size)))
    law = material_from_dict(material)
    wall_friction = None if wall_friction_deg is None else math.tan(math.radians(wall_friction_deg))
    conditions = hopper_conditions(wall_friction, axisymmetric=geom.axisymmetric)
    options = SolverOptions(**{**(solver or {}), "axisymmetric": geom.axisymmetric})
    result = solve_steady(mesh, law, conditions, options)
    try:
        pattern = classify_flow(result, geom, FlowPatternCriterion(**(criterion or {})))
        pattern_fields = {"flow_pattern": pattern.pattern,
                          "wall_to_axis_ratio": pattern.wall_to_axis_ratio,
                          "stagnant_wall_fraction": pattern.stagnant_wall_fraction,
                          "level_ratios": list(pattern.ratios), "classification_error": None}
    except ValueError as exc:  # keep the expensive solve; say why it is unclassified
        pattern_fields = {"flow_pattern": "unclassified", "wall_to_axis_ratio": None,
                          "stagnant_wall_fraction": None, "level_ratios": None,
                          "classification_error": str(exc)}
    return {
        "discharge_rate": result.discharge_rate,
        "discharge_rate_unit": "kg/s" if geom.axisymmetric else "kg/(s m)",
        **pattern_fields,
        "bulk_density": law.bulk_density,
        "grain_diameter": getattr(law, "grain_diameter", None),
        "n_vertices": int(mesh.p.shape[1]),
        "n_unknowns": result.n_unknowns,
        "iterations": len(result.history),
        "epsilon": result.regularization.epsilon,
        "converged": bool(result.converged),
        "solve_time_s": time.perf_counter() - start,
    }

"""Mesh sequencing of the steady flow: a ladder of meshes, coarsest first, each finer mesh's
solve started from the coarser solution.

The coarsest mesh is solved cold (:func:`hopperfem.flow.solve_steady`: Stokes start,
continuation in the regularization, pseudo-time steps, Newton). Every finer mesh starts from the
previous solution (``solve_steady(coarse=)``): the viscosity of the coarse fields interpolated
onto it (:func:`hopperfem.flow.transfer_fields`) is frozen in one Stokes solve, then Newton at
the final regularization (falling back to pseudo-time steps when a line search fails). The
interpolated velocity itself is a poor start: in the nearly rigid zones a small error in the
rate is a large viscous stress (its residual was 1.3 R_ref on the wedge30 4 mm mesh from 8 mm,
against 0.5 after the Stokes solve, and Newton from it fell back to 182 pseudo-time steps,
against 5 from the Stokes solve).

:func:`mesh_ladder` makes the meshes of a hopper (every size of the finest
:class:`~hopperfem.geometry.MeshOptions` multiplied by ``factor ** k``);
:func:`solve_sequence` solves on a given list of meshes.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Mapping, Sequence

from hopperfem.flow import SolverOptions, SteadyResult, solve_steady
from hopperfem.linalg import default_linear_solver
from hopperfem.nonlinear import WHAT_TO_TRY, SolveDivergedError

WARM_PTC_ITERATIONS = 30
"""Pseudo-time steps allowed to a level started from the coarser solution before it is solved cold."""


def mesh_ladder(geometry, finest, levels: int = 3, factor: float = 2.0) -> list:
    """Meshes of ``geometry``, coarsest first, the last made with ``finest`` (MeshOptions);
    level ``k`` from the end has every element size (``element_size``, ``outlet_element_size``,
    ``wall_element_size``) multiplied by ``factor ** k`` (``refinement_distance`` kept), the
    element size bounded by the outlet width (diameter) and the others by the element size.

    levels : int >= 1 · factor : float > 1
    """
    if isinstance(levels, bool) or int(levels) != levels or levels < 1:
        raise ValueError(f"levels = {levels!r} is outside the allowed range: an integer >= 1")
    if not factor > 1:
        raise ValueError(f"factor = {factor!r} is outside the allowed range: > 1")
    meshes = []
    for k in range(int(levels) - 1, -1, -1):
        scale = factor ** k
        element = min(finest.element_size * scale, geometry.outlet_size)
        sizes = {name: min(getattr(finest, name) * scale, element)
                 for name in ("outlet_element_size", "wall_element_size")
                 if getattr(finest, name) is not None}
        sizes["element_size"] = element
        if finest.refinement_distance is None:
            sizes["refinement_distance"] = finest.resolved_refinement_distance(geometry)
        meshes.append(geometry.mesh(dataclasses.replace(finest, **sizes)))
    return meshes


def solve_sequence(meshes: Sequence, material, boundary_conditions: Mapping[str, object],
                   options: SolverOptions = SolverOptions(), linear_solver: Callable | None = None,
                   *, geometry=None, log: list | None = None) -> list[SteadyResult]:
    """Solve on every mesh of ``meshes`` (coarsest first), each from the previous solution.

    A level whose start from the coarser solution fails (at most :data:`WARM_PTC_ITERATIONS`
    pseudo-time steps) is solved cold. Returns the results, one per mesh. Raises
    :class:`SolveDivergedError` naming the mesh level that failed, both starts, and what to try
    (:data:`hopperfem.nonlinear.WHAT_TO_TRY`).

    log : optional list that gets one dict per attempted solve: ``level``, ``elements``,
        ``start`` ("coarse" or "cold"), ``converged``, ``linear_solves``, ``cpu_time`` and
        ``wall_time`` [s], ``discharge_rate`` (None when failed) and ``message`` (the failure's
        first line, "" when converged).
    """
    meshes = list(meshes)
    if not meshes:
        raise ValueError("meshes is empty: give at least one mesh")
    solver = linear_solver or default_linear_solver()
    # the start from the coarser solution gets few pseudo-time steps (5 on wedge30); when it
    # fails the level is solved cold (on the plane silo of issue 21, 2W = 1.10, the start from
    # the coarser solution diverged slowly in pseudo-time where the cold start converges)
    warm_options = dataclasses.replace(options, max_ptc_iterations=min(options.max_ptc_iterations,
                                                                        WARM_PTC_ITERATIONS))
    results: list[SteadyResult] = []

    def attempt(level, mesh, start, level_options, coarse):
        c0, t0 = time.process_time(), time.perf_counter()
        entry = {"level": level, "elements": int(mesh.t.shape[1]), "start": start}
        try:
            result = solve_steady(mesh, material, boundary_conditions, level_options, solver,
                                  coarse=coarse, geometry=geometry)
            entry.update(converged=True, linear_solves=len(result.history), message="",
                         discharge_rate=getattr(result, "discharge_rate", None))
            return result
        except SolveDivergedError as exc:
            entry.update(converged=False, linear_solves=len(exc.history), discharge_rate=None,
                         message=str(exc).splitlines()[0])
            raise
        finally:
            entry.update(cpu_time=time.process_time() - c0, wall_time=time.perf_counter() - t0)
            if log is not None:
                log.append(entry)

    for level, mesh in enumerate(meshes):
        warm_failure = None
        if results:
            try:
                results.append(attempt(level, mesh, "coarse", warm_options, results[-1]))
                continue
            except SolveDivergedError as exc:
                warm_failure = str(exc).splitlines()[0]
        try:
            results.append(attempt(level, mesh, "cold", options, None))
        except SolveDivergedError as exc:
            head = str(exc).splitlines()[0]
            before = ("" if warm_failure is None else
                      f"from the level {level - 1} solution: {warm_failure.split('; what to try')[0]}; then ")
            raise SolveDivergedError(
                f"mesh level {level} of {len(meshes)} ({mesh.t.shape[1]} elements) failed "
                f"{before}from a cold start: {head}" + ("" if WHAT_TO_TRY in head else f"; {WHAT_TO_TRY}"),
                exc.history, exc.last_step, exc.state) from exc
    return results

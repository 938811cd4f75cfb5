"""Mesh options: global size, refinement toward the outlet (and walls), element order."""

from __future__ import annotations

from dataclasses import dataclass

from hopperfem.geometry.shapes import Hopper, checked_float


@dataclass(frozen=True)
class MeshOptions:
    """How to mesh a hopper's 2D domain.

    Parameters
    ----------
    element_size : float [m]  > 0, target element edge length away from the outlet; must not exceed
        the outlet width/diameter of the geometry it is used with (checked by
        :func:`check_mesh_options`).
    outlet_element_size : float or None [m]  in (0, element_size]; upper bound of the element
        size at the outlet: gmsh targets ``0.9 outlet_element_size`` within a distance
        ``outlet_element_size`` of it. ``None`` means ``element_size`` (no refinement).
    refinement_distance : float or None [m]  > 0; distance over which the element size then
        grows linearly from ``outlet_element_size`` to ``element_size``.  ``None`` means
        ``outlet + 3 (element_size - outlet_element_size)`` (size gradient at most 1/3), resolved per geometry
        by :meth:`resolved_refinement_distance`.
    wall_element_size : float or None [m]  in (0, element_size]; upper bound of the element size along the
        walls (same rule as ``outlet_element_size``, same ``refinement_distance``).  ``None``: no wall
        refinement.
    symmetric : bool  plane hoppers only: mesh the half x >= 0 and mirror it, so the mesh is
        exactly symmetric about x = 0 (still the full width, no axis boundary).
    order : int  1 (linear triangles, ``skfem.MeshTri``) or 2 (quadratic triangles,
        ``skfem.MeshTri2``).
    """

    element_size: float
    outlet_element_size: float | None = None
    refinement_distance: float | None = None
    order: int = 1
    wall_element_size: float | None = None
    symmetric: bool = False

    def __post_init__(self) -> None:
        size = checked_float("element_size", self.element_size)
        if not size > 0.0:
            raise ValueError(f"element_size = {size!r} m is outside the allowed range (0, inf)")
        object.__setattr__(self, "element_size", size)
        outlet = (size if self.outlet_element_size is None
                  else checked_float("outlet_element_size", self.outlet_element_size))
        if not 0.0 < outlet <= size:
            raise ValueError(
                f"outlet_element_size = {outlet!r} m is outside the allowed range (0, element_size = {size!r}]"
            )
        object.__setattr__(self, "outlet_element_size", outlet)
        if self.refinement_distance is not None:
            dist = checked_float("refinement_distance", self.refinement_distance)
            if not dist > 0.0:
                raise ValueError(
                    f"refinement_distance = {dist!r} m is outside the allowed range (0, inf)"
                )
            object.__setattr__(self, "refinement_distance", dist)
        if self.wall_element_size is not None:
            wall = checked_float("wall_element_size", self.wall_element_size)
            if not 0.0 < wall <= size:
                raise ValueError(
                    f"wall_element_size = {wall!r} m is outside the allowed range (0, element_size = {size!r}]"
                )
            object.__setattr__(self, "wall_element_size", wall)
        if not isinstance(self.symmetric, bool):
            raise ValueError(f"symmetric = {self.symmetric!r} must be true or false")
        if isinstance(self.order, bool) or self.order not in (1, 2):
            raise ValueError(f"order = {self.order!r} is not an allowed element order (1 or 2)")

    def resolved_refinement_distance(self, geometry: Hopper) -> float:
        """The refinement distance [m] used for ``geometry`` (explicit or the default)."""
        if self.refinement_distance is not None:
            return self.refinement_distance
        return geometry.outlet_size + 3.0 * (self.element_size - self.outlet_element_size)


def check_mesh_options(geometry: Hopper, options: MeshOptions) -> None:
    """Raise ``ValueError`` when ``options`` cannot mesh ``geometry`` (before gmsh runs)."""
    if not isinstance(options, MeshOptions):
        raise ValueError(f"options = {options!r} must be a MeshOptions")
    if options.symmetric and geometry.axisymmetric:
        raise ValueError(
            "symmetric = True applies to plane hoppers only (an axisymmetric mesh is a half already)"
        )
    limit = geometry.outlet_size
    if options.element_size > limit:
        raise ValueError(
            f"element_size = {options.element_size!r} m is outside the allowed range (0, {limit!r}] "
            f"(it may not exceed the outlet {'diameter' if geometry.axisymmetric else 'width'})"
        )

"""The wall profile that every continuum result gives (``result.wall_profile()``).

One shape for the steady, static and transient results: the wall normal stress (the wall
pressure on the material, compression positive) and the wall shear stress (on the material,
along the wall tangent that points away from the outlet) at the wall points of the right-hand
wall (``x >= 0``; the whole wall when axisymmetric), ordered along the wall, with their arc
length from the outlet edge and the hopper/bin split taken from the hopper geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WallProfile:
    """Wall stresses along the wall, each (n,), ordered by arc length.

    s : [m] arc length along the wall profile from the outlet edge
    x, z : [m] position (x >= 0)
    normal_stress : [Pa] wall pressure on the material, compression positive
    shear_stress : [Pa] wall shear on the material along the tangent pointing away from the outlet
    in_hopper : bool, on the inclined hopper wall (False: on the vertical bin wall)
    """

    s: np.ndarray
    x: np.ndarray
    z: np.ndarray
    normal_stress: np.ndarray
    shear_stress: np.ndarray
    in_hopper: np.ndarray


def wall_profile(x, z, normal_stress, shear_stress, geometry=None) -> WallProfile:
    """A :class:`WallProfile` from wall points (any order, both walls of a plane hopper).

    With a hopper ``geometry`` (:mod:`hopperfem.geometry`) the arc length and the hopper/bin split
    are the geometry's (:meth:`wall_frames`, :meth:`in_hopper`); without one the points are
    ordered by ``z``, ``s`` is the distance along them from the lowest point and ``in_hopper``
    is True everywhere (no geometry to split the wall)."""
    x, z = (np.asarray(a, dtype=float).ravel() for a in (x, z))
    normal_stress = np.asarray(normal_stress, dtype=float).ravel()
    shear_stress = np.asarray(shear_stress, dtype=float).ravel()
    keep = x >= -1e-12 * max(np.ptp(x), 1e-300)
    x, z, normal_stress, shear_stress = x[keep], z[keep], normal_stress[keep], shear_stress[keep]
    if geometry is not None:
        s = geometry.wall_frames(np.column_stack([x, z]))[0]
        order = np.argsort(s, kind="stable")
        s = s[order]
        in_hopper = geometry.in_hopper(s)
    else:
        order = np.lexsort((x, z))
        step = np.hypot(np.diff(x[order]), np.diff(z[order]))
        s = np.concatenate([[0.0], np.cumsum(step)])
        in_hopper = np.ones(s.size, dtype=bool)
    return WallProfile(s=s, x=x[order], z=z[order], normal_stress=normal_stress[order],
                       shear_stress=shear_stress[order], in_hopper=in_hopper)

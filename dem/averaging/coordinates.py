"""Which directions the coarse-grained fields resolve (one axis of the coarse-graining).

=============== =================== =========================== ============================
name            points              components of vectors       field is
=============== =================== =========================== ============================
cartesian       (x, y, z)           (x, y, z)                   the 3D kernel sum
plane           (x, z)              (x, y, z)                   the 3D field averaged over y
axisymmetric    (r, z), r ≥ 0       (r, θ, z) about the z axis  the 3D field averaged over θ
=============== =================== =========================== ============================

The reduced fields are *exact* averages of the 3D coarse-grained field, not a separate 2D kernel:

* plane: ψ(x, z) = (1/L_y) ∫ φ dy over the whole line (the y-average of the y-periodic 3D field;
  for a slab between walls it keeps the kernel mass that spills past the walls, so mass is
  conserved). L_y is the ``depth`` (default: the periodic box length in y).
* axisymmetric: the θ-average, about the vertical axis through x = y = 0, of the 3D field's
  cylindrical components (vectors and tensors are rotated into the local (r, θ, z) basis before
  averaging; this is why the kernel moments ⟨φ⟩, ⟨φ cos Δθ⟩, ⟨φ cos 2Δθ⟩ appear in the loops).
  It is regular on the axis.

Hence, for any data, averaging the cartesian result over y (or θ) reproduces the plane
(or axisymmetric) result up to quadrature error; ``tests/test_averaging_coordinates.py`` checks it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CARTESIAN, PLANE, AXISYMMETRIC = 0, 1, 2


def _in_xz(first: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Resolved 3-vectors (first, 0, z) of the plane and axisymmetric systems: first = x or r."""
    out = np.zeros((len(z), 3))
    out[:, 0] = first
    out[:, 2] = z
    return out


@dataclass(frozen=True)
class Cartesian:
    """Fields resolved in x, y, z."""

    code = CARTESIAN
    name = "cartesian"
    point_names = ("x", "y", "z")
    component_names = ("x", "y", "z")

    def resolved(self, x: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(x, dtype=np.float64)

    def point_to_internal(self, points: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(points, dtype=np.float64)

    def volume_element(self, points: np.ndarray) -> np.ndarray:
        """dV per unit d(point coordinates): 1."""
        return np.ones(len(points))


@dataclass(frozen=True)
class DepthAveraged:
    """Fields resolved in (x, z), averaged over the depth y.

    Parameters
    ----------
    depth : float [m] or None
        L_y. ``None``: the snapshot's periodic box length in y (required to be periodic and finite).
    """

    depth: float | None = None
    code = PLANE
    name = "plane"
    point_names = ("x", "z")
    component_names = ("x", "y", "z")

    def __post_init__(self):
        if self.depth is not None:
            d = float(self.depth)
            if not (math.isfinite(d) and d > 0):
                raise ValueError(f"DepthAveraged.depth = {self.depth!r} [m] must be finite and > 0")
            object.__setattr__(self, "depth", d)

    def resolved(self, x: np.ndarray) -> np.ndarray:
        return _in_xz(x[:, 0], x[:, 2])

    def point_to_internal(self, points: np.ndarray) -> np.ndarray:
        return _in_xz(points[:, 0], points[:, 1])

    def volume_element(self, points: np.ndarray) -> np.ndarray:
        """dV per dx dz: the depth."""
        if self.depth is None:
            raise ValueError("DepthAveraged.depth is None; resolve it from the snapshot first")
        return np.full(len(points), self.depth)


@dataclass(frozen=True)
class Axisymmetric:
    """Fields resolved in (r, z) about the vertical z axis through x = y = 0, averaged over θ."""

    code = AXISYMMETRIC
    name = "axisymmetric"
    point_names = ("r", "z")
    component_names = ("r", "theta", "z")

    def resolved(self, x: np.ndarray) -> np.ndarray:
        return _in_xz(np.hypot(x[:, 0], x[:, 1]), x[:, 2])

    def point_to_internal(self, points: np.ndarray) -> np.ndarray:
        return _in_xz(points[:, 0], points[:, 1])

    def volume_element(self, points: np.ndarray) -> np.ndarray:
        """dV per dr dz: 2π r."""
        return 2.0 * np.pi * np.asarray(points)[:, 0]


Coordinates = Cartesian | DepthAveraged | Axisymmetric

_BY_NAME = {"cartesian": Cartesian, "plane": DepthAveraged, "axisymmetric": Axisymmetric}


def coordinates_from(coordinates) -> Coordinates:
    """Canonicalise a name or an instance; unknown names raise listing the allowed ones."""
    if isinstance(coordinates, (Cartesian, DepthAveraged, Axisymmetric)):
        return coordinates
    if isinstance(coordinates, str):
        try:
            return _BY_NAME[coordinates]()
        except KeyError:
            raise ValueError(
                f"coordinates = {coordinates!r} is not known; allowed: {sorted(_BY_NAME)}"
            ) from None
    raise ValueError(
        f"coordinates must be a name {sorted(_BY_NAME)} or a Cartesian/DepthAveraged/Axisymmetric instance, "
        f"got {type(coordinates).__name__}"
    )


def cylindrical_basis(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors e_r, e_θ (each (n, 3)) at 3D positions x; θ = 0 on the axis."""
    theta = np.arctan2(x[:, 1], x[:, 0])
    c, s = np.cos(theta), np.sin(theta)
    z = np.zeros_like(c)
    return np.stack([c, s, z], axis=1), np.stack([-s, c, z], axis=1)


def to_cylindrical_vectors(x: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Components (a_r, a_θ, a_z) of vectors vec (n, 3) attached at positions x (n, 3)."""
    e_r, e_t = cylindrical_basis(x)
    return np.stack([np.einsum("ij,ij->i", vec, e_r), np.einsum("ij,ij->i", vec, e_t), vec[:, 2]], axis=1)

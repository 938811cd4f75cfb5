"""Coarse-graining of DEM snapshots into continuum fields (DESIGN §5).

Three independent axes (as in MercuryDPM's coarse-graining):

* coordinates — which directions are resolved: :class:`Cartesian` (x, y, z), :class:`DepthAveraged`
  (x, z; averaged over the periodic depth y), :class:`Axisymmetric` (r, z; averaged over θ);
* kernel — :class:`Kernel` ("gaussian" cut at 3w, "lucy", "heaviside"), width w = per-direction
  standard deviation, default the mean particle diameter;
* fields — :data:`FIELDS` (density, velocity, stresses, wall traction, strain rate, p, τ̄, μ, I…).

Call :func:`coarse_grain` (snapshots, points, coordinates, kernel, fields) → :class:`CoarseGrained`
with ``.fields`` and ``.errors`` (batch means). Stresses are compression-positive here;
:func:`to_continuum_stress` converts to the continuum's tension-positive convention.
"""

from .coarse_grain import (
    CoarseGrained,
    TimeVolumeAverage,
    VolumeAverage,
    WeightedTimeVolumeAverage,
    coarse_grain,
)
from .coordinates import Axisymmetric, Cartesian, DepthAveraged, coordinates_from
from .fields import FIELDS, to_continuum_stress
from .kernels import Kernel
from .liggghts import read_liggghts
from .output import plot_field, plot_profile, regular_grid, write_vtu

__all__ = [
    "Axisymmetric", "Cartesian", "CoarseGrained", "FIELDS", "Kernel", "DepthAveraged", "TimeVolumeAverage",
    "VolumeAverage", "WeightedTimeVolumeAverage", "coarse_grain", "coordinates_from",
    "plot_field", "plot_profile", "read_liggghts", "regular_grid", "to_continuum_stress",
    "write_vtu",
]

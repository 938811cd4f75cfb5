"""Mass flow or funnel flow, read off a steady velocity field.

Criterion (one documented choice).  In the converging hopper section, at ``n_levels`` heights
``z`` evenly spaced between ``level_range[0]`` and ``level_range[1]`` times the transition
height ``z_t`` (away from the outlet, where everything moves, and from the bin corner), compare
the speed at the axis, ``|u|(0, z)``, with the speed near the wall, ``|u|(x, z)`` at
``x = (1 - wall_offset) x_w(z)`` with ``x_w(z) = outlet/2 + z tan(alpha)`` the wall position
(both walls of a wedge; the one wall of the axisymmetric meridian).  A level where

    near-wall speed < stagnant_ratio * axis speed

has a *stagnant zone touching the wall* (`hopperfem.post.stagnant` with the axis speed of the
level as reference).  The hopper is in **mass flow** if no sampled level
has one, otherwise in **funnel flow**.  ``wall_to_axis_ratio`` (the smallest ratio over the
levels) is the continuous index; the mass-flow boundary of a sweep is where it crosses
``stagnant_ratio``.  Defaults: levels 0.2–0.9 z_t, 8 levels, wall offset 10 % of the local
half-width, stagnant ratio 0.1.

The criterion is about the hopper section; for a flat-bottomed silo (no converging section)
the levels are taken in the bin between ``level_range`` times half the bin width (or the bin
height, if smaller) above the floor instead, which finds the dead zones in the corners.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from hopperfem.post import stagnant as is_stagnant

MASS_FLOW = "mass"
FUNNEL_FLOW = "funnel"


@dataclasses.dataclass(frozen=True)
class FlowPatternCriterion:
    """Parameters of the mass/funnel classification (see the module docstring).

    stagnant_ratio : float in (0, 1)     near-wall / axis speed below which the wall is stagnant
    wall_offset : float in (0, 0.5)      near-wall sample, fraction of local half-width inside
    level_range : (float, float) in (0, 1), increasing   sampled heights / z_t
    n_levels : int >= 1
    """

    stagnant_ratio: float = 0.1
    wall_offset: float = 0.1
    level_range: tuple[float, float] = (0.2, 0.9)
    n_levels: int = 8

    def __post_init__(self):
        if not 0 < self.stagnant_ratio < 1:
            raise ValueError(f"stagnant_ratio = {self.stagnant_ratio!r} must be in (0, 1)")
        if not 0 < self.wall_offset < 0.5:
            raise ValueError(f"wall_offset = {self.wall_offset!r} must be in (0, 0.5)")
        lo, hi = self.level_range
        if not 0 < lo < hi < 1:
            raise ValueError(f"level_range = {self.level_range!r} must satisfy 0 < low < high < 1")
        if not (isinstance(self.n_levels, int) and self.n_levels >= 1):
            raise ValueError(f"n_levels = {self.n_levels!r} must be an integer >= 1")


@dataclasses.dataclass(frozen=True)
class FlowPattern:
    """Result of the classification.

    pattern : "mass" or "funnel" · wall_to_axis_ratio : min near-wall/axis speed ratio [-]
    stagnant_wall_fraction : fraction of sampled wall levels that are stagnant [-]
    levels : (n,) sampled heights [m] · ratios : (n,) ratio per level (min over both walls)
    axis_speed, wall_speed : (n,) speeds [m/s] · criterion : the parameters used
    """

    pattern: str
    wall_to_axis_ratio: float
    stagnant_wall_fraction: float
    levels: tuple[float, ...]
    ratios: tuple[float, ...]
    axis_speed: tuple[float, ...]
    wall_speed: tuple[float, ...]
    criterion: FlowPatternCriterion

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def sample_points(geometry, criterion: FlowPatternCriterion = FlowPatternCriterion()):
    """Heights ``z`` (n,) [m] and the axis and near-wall points ``(2, n)`` (x|r, z) [m].

    For a wedge the near-wall points of both walls are returned: ``(wall_right, wall_left)``.
    """
    lo, hi = criterion.level_range
    fractions = np.linspace(lo, hi, criterion.n_levels)
    if geometry.is_flat:
        z = fractions * min(0.5 * geometry.bin_size, geometry.top_height)
    else:
        z = fractions * geometry.transition_height
    x_wall = geometry.wall_half_width(z)
    x_near = (1.0 - criterion.wall_offset) * x_wall
    axis = np.vstack([np.zeros_like(z), z])
    walls = [np.vstack([x_near, z])]
    if not geometry.axisymmetric:
        walls.append(np.vstack([-x_near, z]))
    return z, axis, walls


def classify_velocity(
    velocity_at: Callable[[np.ndarray], np.ndarray], geometry,
    criterion: FlowPatternCriterion = FlowPatternCriterion(),
) -> FlowPattern:
    """Classify the flow given ``velocity_at(points (2, n)) -> (2, n)`` [m/s]."""
    z, axis, walls = sample_points(geometry, criterion)
    axis_speed = np.hypot(*velocity_at(axis))
    if not np.all(np.isfinite(axis_speed)) or np.any(axis_speed <= 0):
        raise ValueError(f"axis speed {axis_speed.tolist()} must be finite and > 0: no flow to "
                         "classify")
    wall_speed = np.min([np.hypot(*velocity_at(w)) for w in walls], axis=0)
    ratios = wall_speed / axis_speed
    stagnant = is_stagnant(wall_speed, axis_speed, criterion.stagnant_ratio)
    return FlowPattern(
        pattern=FUNNEL_FLOW if stagnant.any() else MASS_FLOW,
        wall_to_axis_ratio=float(ratios.min()),
        stagnant_wall_fraction=float(stagnant.mean()),
        levels=tuple(map(float, z)), ratios=tuple(map(float, ratios)),
        axis_speed=tuple(map(float, axis_speed)), wall_speed=tuple(map(float, wall_speed)),
        criterion=criterion,
    )


def fem_velocity_sampler(velocity_basis, velocity_dofs: np.ndarray):
    """``velocity_at(points (2, n)) -> (2, n)`` for a skfem vector basis and its DOFs.

    ``basis.probes`` returns the rows of all first components, then all second components.
    """
    def velocity_at(points):
        values = velocity_basis.probes(np.asarray(points, dtype=float)) @ velocity_dofs
        return values.reshape(2, -1)
    return velocity_at


def classify_flow(result, geometry, criterion: FlowPatternCriterion = FlowPatternCriterion()
                  ) -> FlowPattern:
    """Classify a :class:`hopperfem.flow.SteadyResult` on ``geometry`` (its hopper)."""
    return classify_velocity(fem_velocity_sampler(result.velocity_basis, result.velocity),
                             geometry, criterion)


def boundary_half_angle(half_angles, ratios, threshold: float) -> float | None:
    """Half-angle [deg] where the ratio first falls below ``threshold`` (linear interpolation).

    ``half_angles`` increasing; returns None if the ratio never crosses the threshold (all mass
    or all funnel flow in the swept range).
    """
    h = np.asarray(half_angles, dtype=float)
    r = np.asarray(ratios, dtype=float)
    order = np.argsort(h)
    h, r = h[order], r[order]
    for i in range(len(h) - 1):
        if r[i] >= threshold > r[i + 1]:
            return float(h[i] + (r[i] - threshold) / (r[i] - r[i + 1]) * (h[i + 1] - h[i]))
    return None

"""Overlap-free particle insertion: random sequential packing in a region, batches for pouring
in layers, and the overlap check applied to any initial packing.

Regions (frozen dataclasses, all SI, z up):

* `Box(lo, hi)`
* `RevolvedRegion(z, radius, center)` — a solid of revolution about a vertical axis with a
  piecewise-linear radius profile; `CylinderRegion`, `ConeRegion` and the conical-hopper
  interior are special cases.
* `WedgeRegion(z, half_width, y_min, y_max, x_center)` — a planar (slab) region whose half width
  |x - x_center| <= W(z) is piecewise linear in z, extruded over y in [y_min, y_max]: the
  interior of a plane wedge hopper (its depth direction may be periodic).

A sphere counts as inside when its whole volume is inside (distance from the centre to the region
boundary >= radius), except across periodic axes.

Random sequential addition (RSA) cannot exceed its jamming fraction (about 0.38 for equal
spheres; in practice ~0.3 in reasonable time), so a request above ``RSA_MAX_FRACTION`` of the
region volume is refused with a ValueError that suggests pouring in layers
(`layer_batches`): insert a batch, let the simulation settle it, insert the next.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from dem.neighbors import stencil_cell, min_image
from dem.walls import WallSet, mesh_contacts, wall_contact, MESH

RSA_MAX_FRACTION = 0.33  # refused above this (RSA jams at ~0.38; slow well before)

REGION_BOX = 0
REGION_REVOLVED = 1
REGION_WEDGE = 2


# --------------------------------------------------------------------------------------- regions
def _vec(value, n, name, owner):
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} must be {n} finite numbers, got {value!r}")
    return arr


def _profile(z, r, owner, rname):
    z = np.asarray(z, dtype=np.float64).reshape(-1)
    r = np.asarray(r, dtype=np.float64).reshape(-1)
    if z.size < 2 or z.shape != r.shape:
        raise ValueError(f"{owner}.z and {owner}.{rname} must have the same length >= 2, got {z.size} and {r.size}")
    if not (np.all(np.isfinite(z)) and np.all(np.diff(z) > 0)):
        raise ValueError(f"{owner}.z must be finite and strictly increasing, got {z.tolist()}")
    if not (np.all(np.isfinite(r)) and np.all(r >= 0) and np.any(r > 0)):
        raise ValueError(f"{owner}.{rname} must be finite, >= 0 and not all 0, got {r.tolist()}")
    return z, r


@dataclass(frozen=True)
class Box:
    """Axis-aligned box lo <= x <= hi [m]."""

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self):
        lo, hi = _vec(self.lo, 3, "lo", "Box"), _vec(self.hi, 3, "hi", "Box")
        if not np.all(hi > lo):
            raise ValueError(f"Box.hi must exceed Box.lo on every axis, got lo={lo.tolist()}, hi={hi.tolist()}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def volume(self) -> float:
        return float(np.prod(self.hi - self.lo))

    def bounds(self):
        return self.lo.copy(), self.hi.copy()

    def encode(self):
        p = np.zeros(8)
        p[0:3], p[3:6] = self.lo, self.hi
        return REGION_BOX, p, np.zeros(2), np.zeros(2)


@dataclass(frozen=True)
class RevolvedRegion:
    """Solid of revolution about the vertical axis through (center[0], center[1]):
    radius(z) piecewise linear through the points (z[k], radius[k]); flat bottom and top."""

    z: np.ndarray
    radius: np.ndarray
    center: tuple = (0.0, 0.0)

    def __post_init__(self):
        z, r = _profile(self.z, self.radius, "RevolvedRegion", "radius")
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "center", tuple(_vec(self.center, 2, "center", "RevolvedRegion")))

    def volume(self) -> float:
        z, r = self.z, self.radius
        h = np.diff(z)
        return float(np.sum(np.pi * h * (r[:-1] ** 2 + r[:-1] * r[1:] + r[1:] ** 2) / 3.0))

    def bounds(self):
        rm = float(self.radius.max())
        cx, cy = self.center
        return np.array([cx - rm, cy - rm, self.z[0]]), np.array([cx + rm, cy + rm, self.z[-1]])

    def encode(self):
        p = np.zeros(8)
        p[0], p[1] = self.center
        return REGION_REVOLVED, p, self.z.copy(), self.radius.copy()


def CylinderRegion(radius, z_min, z_max, center=(0.0, 0.0)) -> RevolvedRegion:
    """Vertical cylinder of the given radius between z_min and z_max [m]."""
    return RevolvedRegion([z_min, z_max], [radius, radius], center)


def ConeRegion(z_min, z_max, radius_bottom, radius_top, center=(0.0, 0.0)) -> RevolvedRegion:
    """Vertical cone frustum: radius_bottom at z_min, radius_top at z_max [m]."""
    return RevolvedRegion([z_min, z_max], [radius_bottom, radius_top], center)


@dataclass(frozen=True)
class WedgeRegion:
    """Slab |x - x_center| <= half_width(z) (piecewise linear through (z[k], half_width[k])),
    y_min <= y <= y_max, flat bottom and top."""

    z: np.ndarray
    half_width: np.ndarray
    y_min: float
    y_max: float
    x_center: float = 0.0

    def __post_init__(self):
        z, w = _profile(self.z, self.half_width, "WedgeRegion", "half_width")
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "half_width", w)
        if not (np.isfinite(self.y_min) and np.isfinite(self.y_max) and self.y_max > self.y_min):
            raise ValueError(f"WedgeRegion.y_max must be finite and > y_min, got y_min={self.y_min!r}, y_max={self.y_max!r}")

    def volume(self) -> float:
        return float(np.sum(np.diff(self.z) * (self.half_width[:-1] + self.half_width[1:])) * (self.y_max - self.y_min))

    def bounds(self):
        wm = float(self.half_width.max())
        return (np.array([self.x_center - wm, self.y_min, self.z[0]]),
                np.array([self.x_center + wm, self.y_max, self.z[-1]]))

    def encode(self):
        p = np.zeros(8)
        p[0], p[1], p[2] = self.x_center, self.y_min, self.y_max
        return REGION_WEDGE, p, self.z.copy(), self.half_width.copy()


Region = Box | RevolvedRegion | WedgeRegion


# ------------------------------------------------------------------------------- numba kernels
@njit(cache=True)
def _profile_clearance(rho, z, zs, rs):
    """Signed clearance of the meridian point (rho, z) inside the profile region: the distance to
    the boundary (profile polyline, bottom and top caps), negative outside."""
    m = zs.shape[0]
    if z < zs[0] or z > zs[m - 1]:
        return -1.0
    # inside the radial profile?
    k = 0
    while k < m - 2 and z > zs[k + 1]:
        k += 1
    r_at = rs[k] + (rs[k + 1] - rs[k]) * (z - zs[k]) / (zs[k + 1] - zs[k])
    if rho > r_at:
        return -1.0
    best = min(z - zs[0], zs[m - 1] - z)
    for k in range(m - 1):
        dr, dz = rs[k + 1] - rs[k], zs[k + 1] - zs[k]
        s = ((rho - rs[k]) * dr + (z - zs[k]) * dz) / (dr * dr + dz * dz)
        s = min(max(s, 0.0), 1.0)
        d = math.sqrt((rho - rs[k] - s * dr) ** 2 + (z - zs[k] - s * dz) ** 2)
        best = min(best, d)
    return best


@njit(cache=True)
def region_clearance(kind, p, zs, rs, periodic, x0, x1, x2):
    """Distance from the point to the region boundary (>= 0 inside, < 0 outside) [m];
    periodic axes never limit it."""
    if kind == REGION_BOX:
        best = np.inf
        xs = (x0, x1, x2)
        for a in range(3):
            if periodic[a]:
                continue
            best = min(best, xs[a] - p[a], p[3 + a] - xs[a])
        return best
    if kind == REGION_REVOLVED:
        rho = math.sqrt((x0 - p[0]) ** 2 + (x1 - p[1]) ** 2)
        return _profile_clearance(rho, x2, zs, rs)
    # wedge slab
    c = _profile_clearance(abs(x0 - p[0]), x2, zs, rs)
    if not periodic[1]:
        c = min(c, x1 - p[1], p[2] - x1)
    return c


@njit(cache=True)
def _cell_of(v, lo, h, n):
    c = int(math.floor((v - lo) / h))
    return min(max(c, 0), n - 1)


@njit(cache=True)
def _overlaps_any(x0, x1, x2, r, x, radius, head, nxt, lo, h, dims, periodic, period, tolerance):
    """True when the sphere (x, r) overlaps (by more than tolerance [m]) a sphere in the grid."""
    c0 = _cell_of(x0, lo[0], h[0], dims[0])
    c1 = _cell_of(x1, lo[1], h[1], dims[1])
    c2 = _cell_of(x2, lo[2], h[2], dims[2])
    for d in range(27):
        cell = _neighbour_cell(c0, c1, c2, dims, periodic, d)
        if cell < 0:
            continue
        q = head[cell]
        while q >= 0:
            dx = min_image(x0 - x[q, 0], period[0], periodic[0])
            dy = min_image(x1 - x[q, 1], period[1], periodic[1])
            dz = min_image(x2 - x[q, 2], period[2], periodic[2])
            s = r + radius[q] - tolerance
            if dx * dx + dy * dy + dz * dz < s * s:
                return True
            q = nxt[q]
    return False


@njit(cache=True, inline="always")
def _neighbour_cell(c0, c1, c2, dims, periodic, d):
    """Flat index of the d-th cell (0..26; the first axis slowest) of the 3x3x3 stencil around
    cell (c0, c1, c2), or -1 where the stencil leaves a non-periodic grid."""
    i = stencil_cell(c0, dims[0], periodic[0], d // 9)
    j = stencil_cell(c1, dims[1], periodic[1], (d // 3) % 3)
    k = stencil_cell(c2, dims[2], periodic[2], d % 3)
    if i < 0 or j < 0 or k < 0:
        return -1
    return (i * dims[1] + j) * dims[2] + k


@njit(cache=True)
def _insert_into_grid(q, x, head, nxt, lo, h, dims):
    c = ((_cell_of(x[q, 0], lo[0], h[0], dims[0]) * dims[1] + _cell_of(x[q, 1], lo[1], h[1], dims[1]))
         * dims[2] + _cell_of(x[q, 2], lo[2], h[2], dims[2]))
    nxt[q] = head[c]
    head[c] = q


@njit(cache=True)
def _wall_clearance(wk, wp, wt, wact, wgs, wgi, xq, r, buf_t, buf_f, buf_d, buf_n, buf_p):
    best = np.inf
    for w in range(wk.shape[0]):
        if not wact[w]:
            continue
        if wk[w] == MESH:
            got = mesh_contacts(wp, wt, wgs, wgi, w, xq, r, 0.0, buf_t, buf_f, buf_d, buf_n, buf_p)
            if got != 0:
                return -1.0
        else:
            d, _, _, _, _, _, _ = wall_contact(wk, wp, wt, w, xq, r)
            best = min(best, -d)
    return best


@njit(cache=True)
def _rsa(kind, p, zs, rs, periodic, period, sample_lo, sample_hi, x, radius, n_fixed,
         head, nxt, lo, h, dims, seed, max_attempts,
         wk, wp, wt, wact, wgs, wgi):
    """Place spheres n_fixed.. in order by random sequential addition. Returns the number of
    spheres placed in total (n_fixed + placed); stops at the first sphere that fails
    ``max_attempts`` times."""
    np.random.seed(seed)
    for q in range(n_fixed):
        _insert_into_grid(q, x, head, nxt, lo, h, dims)
    xq = np.empty(3)
    buf_t = np.empty(16, np.int64)
    buf_f = np.empty(16, np.int64)
    buf_d = np.empty(16)
    buf_n = np.empty((16, 3))
    buf_p = np.empty((16, 3))
    n = x.shape[0]
    for q in range(n_fixed, n):
        r = radius[q]
        placed = False
        for _ in range(max_attempts):
            for a in range(3):
                if periodic[a]:
                    xq[a] = sample_lo[a] + np.random.random() * (sample_hi[a] - sample_lo[a])
                else:
                    span = sample_hi[a] - sample_lo[a] - 2.0 * r
                    if span < 0.0:
                        return q
                    xq[a] = sample_lo[a] + r + np.random.random() * span
            if region_clearance(kind, p, zs, rs, periodic, xq[0], xq[1], xq[2]) < r:
                continue
            if _overlaps_any(xq[0], xq[1], xq[2], r, x, radius, head, nxt, lo, h, dims,
                             periodic, period, 0.0):
                continue
            if wk.shape[0] > 0 and _wall_clearance(wk, wp, wt, wact, wgs, wgi, xq, r,
                                                   buf_t, buf_f, buf_d, buf_n, buf_p) < 0.0:
                continue
            x[q, 0], x[q, 1], x[q, 2] = xq[0], xq[1], xq[2]
            _insert_into_grid(q, x, head, nxt, lo, h, dims)
            placed = True
            break
        if not placed:
            return q
    return n


@njit(cache=True)
def _worst_overlap(x, radius, head, nxt, lo, h, dims, periodic, period):
    """(largest overlap / min radius of the pair, i, j) over all pairs; (0, -1, -1) if none."""
    worst, wi, wj = 0.0, -1, -1
    for q in range(x.shape[0]):
        c0 = _cell_of(x[q, 0], lo[0], h[0], dims[0])
        c1 = _cell_of(x[q, 1], lo[1], h[1], dims[1])
        c2 = _cell_of(x[q, 2], lo[2], h[2], dims[2])
        for d in range(27):
            cell = _neighbour_cell(c0, c1, c2, dims, periodic, d)
            if cell < 0:
                continue
            s = head[cell]
            while s >= 0:
                if s > q:
                    dx = min_image(x[q, 0] - x[s, 0], period[0], periodic[0])
                    dy = min_image(x[q, 1] - x[s, 1], period[1], periodic[1])
                    dz = min_image(x[q, 2] - x[s, 2], period[2], periodic[2])
                    ov = radius[q] + radius[s] - math.sqrt(dx * dx + dy * dy + dz * dz)
                    rel = ov / min(radius[q], radius[s])
                    if rel > worst:
                        worst, wi, wj = rel, q, s
                s = nxt[s]
    return worst, wi, wj


# ----------------------------------------------------------------------------- Python drivers
def _grid(lo, hi, cell, periodic):
    """Cell grid over [lo, hi] with cells >= cell; along periodic axes the cells tile the period."""
    span = hi - lo
    dims = np.maximum(np.floor(span / cell).astype(np.int64), 1)
    if np.prod(dims.astype(float)) > 5e7:
        raise ValueError(f"insertion grid would have {int(np.prod(dims.astype(float)))} cells "
                         f"(region {span.tolist()} m, particle diameter {cell} m): region far too large")
    h = span / dims
    return dims, h


def _periodic_setup(periodic, period, lo, hi):
    periodic = np.zeros(3, dtype=np.bool_) if periodic is None else np.asarray(periodic, dtype=np.bool_).reshape(3)
    per = np.zeros(3)
    if periodic.any():
        if period is None:
            raise ValueError("period must be given (3 lengths [m]) when periodic axes are set")
        per = _vec(period, 3, "period", "random_packing")
        for a in np.flatnonzero(periodic):
            if per[a] <= 0:
                raise ValueError(f"period[{a}] must be > 0 on a periodic axis, got {per[a]}")
            hi[a] = lo[a] + per[a]
    return periodic, per, lo, hi


def _check_radii(radii, owner):
    r = np.ascontiguousarray(np.asarray(radii, dtype=np.float64).reshape(-1))
    if r.size == 0:
        raise ValueError(f"{owner}: radii must not be empty")
    if not (np.all(np.isfinite(r)) and np.all(r > 0)):
        raise ValueError(f"{owner}: radii must be finite and > 0 (min {r.min()!r})")
    return r


def polydisperse_radii(n: int, radius_min: float, radius_max: float, seed: int = 0) -> np.ndarray:
    """n radii uniform in [radius_min, radius_max] [m] (equal bounds: monodisperse)."""
    if int(n) < 1:
        raise ValueError(f"n must be >= 1, got {n!r}")
    if not (0 < radius_min <= radius_max and np.isfinite(radius_max)):
        raise ValueError(f"radius_min, radius_max must satisfy 0 < radius_min <= radius_max, "
                         f"got {radius_min!r}, {radius_max!r}")
    return np.random.default_rng(seed).uniform(radius_min, radius_max, int(n))


def random_packing(region: Region, radii, *, seed: int = 0, max_attempts: int = 5000,
                   obstacles_x=None, obstacles_radius=None, walls: WallSet | None = None,
                   periodic=None, period=None, max_fraction: float = RSA_MAX_FRACTION) -> np.ndarray:
    """Overlap-free random positions of spheres with the given radii inside ``region``.

    Parameters
    ----------
    region : Box | RevolvedRegion | WedgeRegion
    radii : (n,) [m] radii of the spheres to place (placed largest first; the returned rows
        follow the input order)
    seed : int — the same seed gives the same packing
    max_attempts : random trials per sphere before giving up
    obstacles_x, obstacles_radius : (m, 3), (m,) existing spheres to avoid (e.g. the bed already
        poured)
    walls : optional WallSet; spheres must not touch its active walls either
    periodic, period : (3,) bool and (3,) [m] — periodic axes (region must span the period)
    max_fraction : refuse requests whose solid volume exceeds this fraction of the region volume

    Returns
    -------
    x : (n, 3) float64 [m]

    Raises ValueError naming ``radii`` when the region cannot hold them: a sphere wider than the
    region, a solid fraction above ``max_fraction``, or a sphere that failed ``max_attempts``
    placements (with the count placed so far).
    """
    r = _check_radii(radii, "random_packing")
    if int(max_attempts) < 1:
        raise ValueError(f"max_attempts must be >= 1, got {max_attempts!r}")
    kind, p, zs, rs = region.encode()
    lo, hi = region.bounds()
    periodic, per, lo, hi = _periodic_setup(periodic, period, lo, hi)
    # feasibility: the largest sphere must fit somewhere, the fraction must be reachable
    volume = region.volume()
    fraction = float(np.sum(4.0 / 3.0 * np.pi * r ** 3)) / volume
    if fraction > max_fraction:
        raise ValueError(
            f"radii: {r.size} spheres fill {fraction:.3f} of the region volume {volume:.4g} m^3, "
            f"above the random-packing limit max_fraction={max_fraction}; enlarge the region, "
            f"insert fewer, or pour in layers (layer_batches) and settle between batches")
    widest = 2.0 * float(r.max())
    span = (hi - lo)[~periodic]
    if np.any(span < widest):
        raise ValueError(f"radii: the largest sphere (diameter {widest:.4g} m) is wider than the "
                         f"region extent {span.min():.4g} m")
    if obstacles_x is None:
        ox, orad = np.zeros((0, 3)), np.zeros(0)
    else:
        ox = np.ascontiguousarray(obstacles_x, dtype=np.float64).reshape(-1, 3)
        orad = _check_radii(obstacles_radius, "random_packing obstacles_radius")
        if orad.shape[0] != ox.shape[0]:
            raise ValueError(f"obstacles_radius has {orad.shape[0]} entries for {ox.shape[0]} obstacles")
    order = np.argsort(-r, kind="stable")
    x_all = np.zeros((ox.shape[0] + r.size, 3))
    x_all[: ox.shape[0]] = ox
    rad_all = np.concatenate([orad, r[order]])
    cell = 2.0 * float(rad_all.max())
    g_lo, g_hi = lo.copy(), hi.copy()
    dims, h = _grid(g_lo, g_hi, cell, periodic)
    head = np.full(int(np.prod(dims)), -1, dtype=np.int64)
    nxt = np.full(rad_all.size, -1, dtype=np.int64)
    if walls is not None and len(walls) > 0:
        wa = walls.arrays()
        wargs = (wa.kind, wa.params, wa.tri, wa.active, wa.grid_start, wa.grid_items)
    else:
        wargs = (np.zeros(0, np.int64), np.zeros((0, 16)), np.zeros((0, 3, 3)),
                 np.zeros(0, np.bool_), np.zeros(1, np.int64), np.zeros(0, np.int64))
    got = _rsa(kind, p, zs, rs, periodic, per, lo, hi, x_all, rad_all, ox.shape[0],
               head, nxt, g_lo, h, dims, int(seed), int(max_attempts), *wargs)
    if got < rad_all.size:
        placed = got - ox.shape[0]
        raise ValueError(
            f"radii: placed only {placed} of {r.size} spheres ({max_attempts} attempts for sphere "
            f"{placed + 1}, radius {rad_all[got]:.4g} m); the region is too small for this count "
            f"at random packing (solid fraction requested {fraction:.3f}) — pour in layers instead")
    x = np.empty((r.size, 3))
    x[order] = x_all[ox.shape[0]:]
    return x


def worst_overlap(x, radii, *, periodic=None, period=None):
    """(largest pair overlap divided by the smaller radius, i, j); (0.0, -1, -1) if no pair
    overlaps. x : (n, 3) [m]; radii : (n,) [m]."""
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 3)
    r = _check_radii(radii, "worst_overlap")
    if r.size != x.shape[0]:
        raise ValueError(f"radii has {r.size} entries for {x.shape[0]} positions")
    if not np.all(np.isfinite(x)):
        raise ValueError("x must be finite")
    lo, hi = x.min(axis=0) - r.max(), x.max(axis=0) + r.max()
    periodic, per, lo, hi = _periodic_setup(periodic, period, lo, hi)
    if periodic.any():
        # wrap into [lo, lo + period) along periodic axes for the grid
        x = x.copy()
        for a in np.flatnonzero(periodic):
            x[:, a] = lo[a] + np.mod(x[:, a] - lo[a], per[a])
    dims, h = _grid(lo, hi, 2.0 * float(r.max()), periodic)
    head = np.full(int(np.prod(dims)), -1, dtype=np.int64)
    nxt = np.full(r.size, -1, dtype=np.int64)
    _fill(x, head, nxt, lo, h, dims)
    worst, i, j = _worst_overlap(x, r, head, nxt, lo, h, dims, periodic, per)
    return float(worst), int(i), int(j)


@njit(cache=True)
def _fill(x, head, nxt, lo, h, dims):
    for q in range(x.shape[0]):
        _insert_into_grid(q, x, head, nxt, lo, h, dims)


def check_overlaps(x, radii, tolerance: float = 1e-6, *, periodic=None, period=None) -> None:
    """Raise ValueError naming the pair when two spheres overlap by more than
    ``tolerance`` × the smaller radius (the check that insertion left no overlaps)."""
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be finite and >= 0, got {tolerance!r}")
    worst, i, j = worst_overlap(x, radii, periodic=periodic, period=period)
    if worst > tolerance:
        raise ValueError(f"x: particles {i} and {j} overlap by {worst:.3g} of the smaller radius, "
                         f"above the insertion tolerance {tolerance:g}")


def layer_batches(region: Region, radii, fraction: float = 0.25) -> list[np.ndarray]:
    """Split particle indices into batches that each fit ``region`` at the given solid fraction
    (pouring in layers: insert a batch, settle it with the simulation, insert the next above).
    Returns a list of index arrays covering 0..n-1 in order."""
    r = _check_radii(radii, "layer_batches")
    if not (0 < fraction <= RSA_MAX_FRACTION):
        raise ValueError(f"fraction must be in (0, {RSA_MAX_FRACTION}], got {fraction!r}")
    capacity = fraction * region.volume()
    vol = 4.0 / 3.0 * np.pi * r ** 3
    if vol.max() > capacity:
        raise ValueError(f"radii: one sphere ({vol.max():.3g} m^3) exceeds the batch capacity "
                         f"{capacity:.3g} m^3 of the region at fraction {fraction}")
    batches, start, acc = [], 0, 0.0
    for q in range(r.size):
        if acc + vol[q] > capacity:
            batches.append(np.arange(start, q))
            start, acc = q, 0.0
        acc += vol[q]
    batches.append(np.arange(start, r.size))
    return batches


def points_inside(region: Region, x, radii, *, periodic=None) -> np.ndarray:
    """(n,) bool: each sphere lies entirely inside the region."""
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (x.shape[0],))
    kind, p, zs, rs = region.encode()
    per = np.zeros(3, np.bool_) if periodic is None else np.asarray(periodic, dtype=np.bool_)
    return np.array([region_clearance(kind, p, zs, rs, per, *xi) >= ri for xi, ri in zip(x, r)])


def check_initial_overlap(x, radii, allow_overlap: float = 0.5, *, periodic=None, period=None,
                          source: str = "particles") -> None:
    """ValueError naming the pair, its overlap / smaller radius, centre distance and radii when
    two of the spheres (x (n, 3) [m], radii (n,) [m]) overlap by more than ``allow_overlap`` x
    the smaller radius, ``allow_overlap`` in [0, 1) (so coincident centres, overlap 2, are
    always refused: the force kernels divide by the centre distance)."""
    if not (isinstance(allow_overlap, (int, float)) and 0 <= allow_overlap < 1):
        raise ValueError(f"allow_overlap = {allow_overlap!r} is outside the allowed range [0, 1) "
                         "(overlap / smaller radius)")
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (x.shape[0],))
    if x.shape[0] < 2:
        return
    worst, i, j = worst_overlap(x, r, periodic=periodic, period=period)
    if worst > allow_overlap:
        dist = float(np.linalg.norm(x[i] - x[j]))
        raise ValueError(f"{source}: particles {i} and {j} overlap by {worst:.3g} of the smaller radius "
                         f"(centres {dist:.4g} m apart, radii {r[i]:.4g} and {r[j]:.4g} m), above "
                         f"allow_overlap = {allow_overlap:g}")


@njit(cache=True)
def first_free_spot(cands, r, px, pr, periodic, box_len, start):
    """Index of the first candidate centre of ``cands`` (k, 3) from ``start`` on where a sphere of
    radius ``r`` overlaps none of the spheres (px, pr) (minimum image along the periodic axes, box
    lengths ``box_len``); -1 when none is free. The drop-spot search of recycling (which checks
    the walls of the spot found with `min_clearance`): the same arithmetic, in the same order, as
    the numpy form ``sum((px - cand)**2, axis=1) >= (pr + r)**2``."""
    for c in range(start, cands.shape[0]):
        free = True
        for j in range(px.shape[0]):
            s = 0.0
            for k in range(3):
                dd = px[j, k] - cands[c, k]
                if periodic[k]:
                    dd -= box_len[k] * np.floor(dd / box_len[k] + 0.5)
                s += dd * dd
            reach = pr[j] + r
            if s < reach * reach:
                free = False
                break
        if free:
            return c
    return -1


@njit(cache=True)
def disc_spots(u, centre, radius):
    """(n, 2) points uniform over the disc of ``radius`` about ``centre`` (2,) from the uniform
    numbers ``u`` (n, >= 2): angle ``2 pi u_0``, distance ``radius sqrt(u_1)``. The drop spots of
    recycling into a disc, in the arithmetic and order of the per-point Python form
    ``centre + rr * (cos(ang), sin(ang))`` (libm's cos and sin, as ``math``'s)."""
    n = u.shape[0]
    xy = np.empty((n, 2))
    for k in range(n):
        ang = 2 * np.pi * u[k, 0]
        rr = radius * math.sqrt(u[k, 1])
        xy[k, 0] = centre[0] + rr * math.cos(ang)
        xy[k, 1] = centre[1] + rr * math.sin(ang)
    return xy


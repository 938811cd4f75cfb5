"""Both fields on one set of points, and the error metrics between them.

The DEM-averaged field is the reference; the continuum (FEM) field is compared against it at the
same points (the FEM mesh vertices), each point carrying a quadrature weight (its lumped area,
times 2 pi r for axisymmetric fields) so that sums approximate integrals over the domain.

Metrics (all dimensionless unless stated):

* ``relative_l2(ref, other, w, mask)`` = sqrt(sum w |other - ref|^2) / sqrt(sum w |ref|^2)
  over the masked points. Scaling ``other = (1 + eps) ref`` gives exactly |eps|.
* the *flowing region* is where the reference speed exceeds ``fraction`` of a reference speed
  (default: 5 % of the mean outlet speed of the reference); its complement is *stagnant*.
* stagnant zones are compared by their areas and by the intersection-over-union of the two masks.
* profiles: both fields interpolated (piecewise linear on the point cloud) onto the same line.
* scalar comparisons (discharge rate): relative difference (other - ref) / ref.
"""

from __future__ import annotations

import math

import numpy as np


def _as_values(a, n=None, name="field"):
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"{name} must have shape (n,) or (n, k), got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} has {a.shape[0]} points, expected {n}")
    return a


def nodal_weights(points, triangles, axisymmetric: bool = False):
    """Lumped quadrature weight of each vertex of a linear triangle mesh [m^2, or m^3 if axisymmetric].

    points : (n, 2) [m]  (x, z) or (r, z); triangles : (t, 3) int.  Each vertex gets a third of
    the area of each triangle around it; axisymmetric weights carry 2 pi r (r = vertex radius).
    """
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2), got {p.shape}")
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"triangles must have shape (t, 3), got {t.shape}")
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))
    w = np.zeros(p.shape[0])
    for k in range(3):
        np.add.at(w, t[:, k], area / 3.0)
    if axisymmetric:
        w *= 2.0 * math.pi * np.abs(p[:, 0])
    return w


def relative_l2(reference, other, weights, mask=None) -> float:
    """Weighted relative L2 difference of ``other`` against ``reference`` (scalar or vector fields)."""
    ref = _as_values(reference, name="reference")
    oth = _as_values(other, ref.shape[0], name="other")
    if oth.shape != ref.shape:
        raise ValueError(f"other has shape {oth.shape}, reference {ref.shape}")
    w = np.asarray(weights, dtype=float)
    if w.shape != (ref.shape[0],):
        raise ValueError(f"weights must have shape ({ref.shape[0]},), got {w.shape}")
    m = np.ones(ref.shape[0], dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    m = m & np.all(np.isfinite(ref), axis=1) & np.all(np.isfinite(oth), axis=1)
    if not np.any(m):
        raise ValueError("relative_l2: no points left in the mask with finite values of both fields")
    num = np.sum(w[m] * np.sum((oth[m] - ref[m]) ** 2, axis=1))
    den = np.sum(w[m] * np.sum(ref[m] ** 2, axis=1))
    if den <= 0:
        raise ValueError("relative_l2: the reference field is zero on the mask")
    return float(math.sqrt(num / den))


def relative_difference(reference: float, other: float) -> float:
    """(other - reference) / reference."""
    if not (math.isfinite(reference) and reference != 0.0):
        raise ValueError(f"reference = {reference!r} must be finite and non-zero")
    return float((other - reference) / reference)


def speed(velocity):
    v = _as_values(velocity, name="velocity")
    return np.sqrt(np.sum(v**2, axis=1))


def flowing_mask(reference_speed, threshold: float):
    """Points where the reference speed exceeds ``threshold`` [m/s]."""
    if not (threshold >= 0):
        raise ValueError(f"threshold = {threshold!r} must be >= 0")
    s = np.asarray(reference_speed, dtype=float)
    return np.isfinite(s) & (s > threshold)


def stagnant_zone_metrics(speed_reference, speed_other, weights, threshold: float) -> dict:
    """Areas (or volumes) of the stagnant zones (speed <= threshold) and their overlap.

    Returns fractions of the total weight and the intersection-over-union (1 = same zone; defined
    as 1 when both are empty).
    """
    w = np.asarray(weights, dtype=float)
    total = float(np.sum(w))
    sr = np.asarray(speed_reference, dtype=float)
    so = np.asarray(speed_other, dtype=float)
    a = np.isfinite(sr) & (sr <= threshold)
    b = np.isfinite(so) & (so <= threshold)
    inter = float(np.sum(w[a & b]))
    union = float(np.sum(w[a | b]))
    return {
        "threshold_speed": float(threshold),
        "stagnant_fraction_dem": float(np.sum(w[a])) / total,
        "stagnant_fraction_fem": float(np.sum(w[b])) / total,
        "stagnant_iou": inter / union if union > 0 else 1.0,
    }


def _delaunay(p: np.ndarray):
    """The Delaunay triangulation of the points ``p`` (scipy's, as LinearNDInterpolator builds it),
    kept for the last few point sets: the metrics interpolate a dozen fields on the same FEM
    vertices, and each triangulation cost ~0.4 s."""
    from scipy.spatial import Delaunay

    key = (p.shape, p.tobytes())
    tri = _DELAUNAY_CACHE.get(key)
    if tri is None:
        tri = Delaunay(p)
        if len(_DELAUNAY_CACHE) >= 4:
            _DELAUNAY_CACHE.pop(next(iter(_DELAUNAY_CACHE)))
        _DELAUNAY_CACHE[key] = tri
    return tri


_DELAUNAY_CACHE: dict = {}


def interpolate(points, values, targets):
    """Piecewise-linear interpolation of point values onto target points (NaN outside the hull)."""
    from scipy.interpolate import LinearNDInterpolator

    p = np.ascontiguousarray(points, dtype=float)
    v = np.asarray(values, dtype=float)
    return LinearNDInterpolator(_delaunay(p), v)(np.asarray(targets, dtype=float))


def horizontal_line(z: float, x_min: float, x_max: float, n: int = 41):
    """(n, 2) points on the horizontal segment z = const, x in [x_min, x_max]."""
    if n < 2:
        raise ValueError(f"n = {n!r} must be >= 2")
    x = np.linspace(x_min, x_max, n)
    return np.column_stack([x, np.full(n, float(z))])


def profile_comparison(points, reference, other, line, weights_along=None) -> dict:
    """Both fields on one line; relative L2 along it (uniform weights unless given)."""
    ref = interpolate(points, reference, line)
    oth = interpolate(points, other, line)
    ok = np.isfinite(ref) & np.isfinite(oth)
    if ref.ndim > 1:
        ok = np.all(ok, axis=1)
    w = np.ones(len(line)) if weights_along is None else np.asarray(weights_along, float)
    rl2 = relative_l2(ref, oth, w, ok) if np.any(ok) else float("nan")
    return {"line": np.asarray(line), "reference": ref, "other": oth, "relative_l2": rl2}


def wall_stress_comparison(z, reference, other, mask=None) -> dict:
    """Compare wall stress distributions sampled at the same wall positions.

    Returns the relative L2 over the masked positions (trapezoid weights in z) and the relative
    difference of the mean.
    """
    z = np.asarray(z, dtype=float)
    ref = np.asarray(reference, dtype=float)
    oth = np.asarray(other, dtype=float)
    order = np.argsort(z)
    w = np.zeros_like(z)
    zs = z[order]
    dz = np.diff(zs)
    w[order[:-1]] += 0.5 * dz
    w[order[1:]] += 0.5 * dz
    m = np.ones_like(z, dtype=bool) if mask is None else np.asarray(mask, bool)
    m = m & np.isfinite(ref) & np.isfinite(oth)
    if not np.any(m) or np.sum(w[m]) <= 0:
        return {"relative_l2": float("nan"), "mean_relative_difference": float("nan")}
    mean_ref = float(np.sum(w[m] * ref[m]) / np.sum(w[m]))
    mean_oth = float(np.sum(w[m] * oth[m]) / np.sum(w[m]))
    return {
        "relative_l2": relative_l2(ref, oth, w, m),
        "mean_reference": mean_ref,
        "mean_other": mean_oth,
        "mean_relative_difference": relative_difference(mean_ref, mean_oth) if mean_ref else float("nan"),
    }


def compare_velocity_fields(points, weights, v_reference, v_other, threshold: float) -> dict:
    """Velocity comparison over the flowing region of the reference, plus stagnant zones."""
    vr = _as_values(v_reference, name="v_reference")
    vo = _as_values(v_other, vr.shape[0], name="v_other")
    sr, so = speed(vr), speed(vo)
    flowing = flowing_mask(sr, threshold)
    out = {
        "velocity_relative_l2_flowing": relative_l2(vr, vo, weights, flowing),
        "speed_relative_l2_flowing": relative_l2(sr, so, weights, flowing),
        "flowing_fraction": float(np.sum(np.asarray(weights)[flowing]) / np.sum(weights)),
    }
    out.update(stagnant_zone_metrics(sr, so, weights, threshold))
    return out

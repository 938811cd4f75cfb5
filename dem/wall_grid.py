"""DEM triangle-mesh walls: the uniform grid over a mesh's triangles, the deduplicated contacts of
a particle with one mesh (`mesh_contacts`), all contacts of a particle with every active wall
(`particle_wall_contacts`) and the clearance of spheres from the walls (`min_clearance`), as
``@njit`` kernels on the plain arrays of `dem.walls.WallSet.arrays`; `build_grid` and
`contact_buffers` are their Python-side helpers.

Mesh contact deduplication rule (documented for the core; tested)
------------------------------------------------------------------
For one particle and one mesh, every triangle within reach gives its closest point Q and the
feature Q lies on (face interior, one of 3 edges, one of 3 vertices). A true contact is a local
minimum of the distance over the surface, so a candidate is rejected when

  (a) Q coincides (within ``1e-8 * reach``) with an already accepted contact point (the same
      edge or vertex reported by every triangle that shares it), or
  (b) Q is on an edge or vertex and also lies on another triangle whose own closest point is a
      different point (further than the tolerance from Q), hence strictly closer: Q is then not
      a local minimum and that triangle's contact replaces it. Positions, not distances, are
      compared: near an edge the distances differ only to second order.

Face-interior contacts are always kept. The result does not depend on the triangle order.
A flat mesh therefore gives exactly one contact, like the analytic plane; a concave crease
(a box corner seen from inside) gives one contact per face; a convex edge or vertex gives one.
Tangential history of a mesh contact is keyed by (particle, wall, triangle index).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dem.wall_kernels import (FEATURE_FACE, MESH, closest_point_on_triangle, triangle_contact, wall_contact,
                              wall_contact_xyz)


# ---------------------------------------------------------------------------- triangle-mesh grid
@njit(cache=True)
def _cell(v, origin, h, n):
    c = int(math.floor((v - origin) / h))
    if c < 0:
        return 0
    if c > n - 1:
        return n - 1
    return c


@njit(cache=True)
def _fill_grid(tri, start, count, origin, h, dims, cell_start, items):
    """Register triangles [start, start+count) in every cell their bounding box overlaps.

    With ``cell_start`` all zero on entry, a first call (items of length 0) counts; the Python
    driver turns counts into offsets and a second call fills ``items``.
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    fill = items.shape[0] > 0
    cursor = cell_start.copy() if fill else cell_start
    for t in range(start, start + count):
        lo0 = min(tri[t, 0, 0], tri[t, 1, 0], tri[t, 2, 0])
        lo1 = min(tri[t, 0, 1], tri[t, 1, 1], tri[t, 2, 1])
        lo2 = min(tri[t, 0, 2], tri[t, 1, 2], tri[t, 2, 2])
        hi0 = max(tri[t, 0, 0], tri[t, 1, 0], tri[t, 2, 0])
        hi1 = max(tri[t, 0, 1], tri[t, 1, 1], tri[t, 2, 1])
        hi2 = max(tri[t, 0, 2], tri[t, 1, 2], tri[t, 2, 2])
        for i in range(_cell(lo0, origin[0], h, nx), _cell(hi0, origin[0], h, nx) + 1):
            for j in range(_cell(lo1, origin[1], h, ny), _cell(hi1, origin[1], h, ny) + 1):
                for m in range(_cell(lo2, origin[2], h, nz), _cell(hi2, origin[2], h, nz) + 1):
                    c = (i * ny + j) * nz + m
                    if fill:
                        items[cursor[c]] = t
                        cursor[c] += 1
                    else:
                        cell_start[c + 1] += 1


@njit(cache=True)
def _query_cells(P, w, x0, x1, x2, reach):
    """Cell index ranges of the query box [x - reach, x + reach] in the grid of mesh wall w; ok=False
    when the box misses the grid."""
    ox, oy, oz, h = P[w, 2], P[w, 3], P[w, 4], P[w, 5]
    nx, ny, nz = int(P[w, 6]), int(P[w, 7]), int(P[w, 8])
    ok = not (x0 + reach < ox or x1 + reach < oy or x2 + reach < oz
              or x0 - reach > ox + nx * h or x1 - reach > oy + ny * h or x2 - reach > oz + nz * h)
    return (ok, _cell(x0 - reach, ox, h, nx), _cell(x0 + reach, ox, h, nx),
            _cell(x1 - reach, oy, h, ny), _cell(x1 + reach, oy, h, ny),
            _cell(x2 - reach, oz, h, nz), _cell(x2 + reach, oz, h, nz))


@njit(cache=True)
def _first_visit(P, w, tri, t, i, j, m, lo0, lo1, lo2):
    """True in exactly one of the query cells holding triangle t: the cell of the low corner of
    the intersection of its bounding box with the query box (no 'seen' buffer needed)."""
    r0 = max(min(tri[t, 0, 0], tri[t, 1, 0], tri[t, 2, 0]), lo0)
    r1 = max(min(tri[t, 0, 1], tri[t, 1, 1], tri[t, 2, 1]), lo1)
    r2 = max(min(tri[t, 0, 2], tri[t, 1, 2], tri[t, 2, 2]), lo2)
    return (_cell(r0, P[w, 2], P[w, 5], int(P[w, 6])) == i and _cell(r1, P[w, 3], P[w, 5], int(P[w, 7])) == j
            and _cell(r2, P[w, 4], P[w, 5], int(P[w, 8])) == m)


@njit(cache=True)
def _not_a_local_minimum(P, w, tri, grid_start, grid_items, t_self, x0, x1, x2, reach,
                         qx, qy, qz, tol):
    """True when the edge/vertex point Q of triangle t_self also lies on another triangle whose
    own closest point to x is a different point: then Q is not a local minimum of the distance
    over the surface, i.e. a spurious duplicate of that triangle's contact (rule (b)).

    The distance to x is strictly convex on a triangle, so "a different closest point" already
    means "strictly closer"; comparing positions (not distances, whose difference is only
    second order in the separation near an edge) keeps the test robust."""
    ok, i0, i1, j0, j1, m0, m1 = _query_cells(P, w, x0, x1, x2, reach)
    ny, nz = int(P[w, 7]), int(P[w, 8])
    offset = int(P[w, 9])
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            for m in range(m0, m1 + 1):
                c = offset + (i * ny + j) * nz + m
                for s in range(grid_start[c], grid_start[c + 1]):
                    t = grid_items[s]
                    if t == t_self:
                        continue
                    sx, sy, sz, _ = closest_point_on_triangle(qx, qy, qz, tri, t)
                    if (qx - sx) ** 2 + (qy - sy) ** 2 + (qz - sz) ** 2 > tol * tol:
                        continue  # Q is not on triangle t
                    sx, sy, sz, _ = closest_point_on_triangle(x0, x1, x2, tri, t)
                    if (qx - sx) ** 2 + (qy - sy) ** 2 + (qz - sz) ** 2 > tol * tol:
                        return True  # t's own closest point differs from Q (and is closer)
    return False


@njit(cache=True)
def mesh_contacts(params, tri, grid_start, grid_items, w, x, radius, skin,
                  out_tri, out_feature, out_delta, out_normal, out_point):
    """All deduplicated contacts of a sphere with the triangle mesh wall ``w``.

    A contact is reported when ``delta > -skin``. Fills the first ``n`` entries of the output
    buffers (triangle index into ``tri``, feature code, delta [m], unit normal from wall into
    particle, contact point on the wall) and returns ``n``; returns -1 when the buffers are too
    small (the caller enlarges them and calls again).
    """
    P = params
    reach = radius + skin
    x0, x1, x2 = x[0], x[1], x[2]
    ok, i0, i1, j0, j1, m0, m1 = _query_cells(P, w, x0, x1, x2, reach)
    if not ok:
        return 0
    ny, nz = int(P[w, 7]), int(P[w, 8])
    offset = int(P[w, 9])
    lo0, lo1, lo2 = x0 - reach, x1 - reach, x2 - reach
    tol = 1e-8 * reach
    capacity = out_tri.shape[0]
    n = 0
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            for m in range(m0, m1 + 1):
                c = offset + (i * ny + j) * nz + m
                for s in range(grid_start[c], grid_start[c + 1]):
                    t = grid_items[s]
                    if not _first_visit(P, w, tri, t, i, j, m, lo0, lo1, lo2):
                        continue
                    d, vx, vy, vz, qx, qy, qz, feature = triangle_contact(tri, t, x0, x1, x2, radius)
                    if d <= -skin:
                        continue
                    if feature != FEATURE_FACE and _not_a_local_minimum(
                            P, w, tri, grid_start, grid_items, t, x0, x1, x2, reach, qx, qy, qz, tol):
                        continue
                    duplicate = False  # rule (a): same point already reported by a neighbour
                    for a in range(n):
                        if ((qx - out_point[a, 0]) ** 2 + (qy - out_point[a, 1]) ** 2
                                + (qz - out_point[a, 2]) ** 2) <= tol * tol:
                            duplicate = True
                            break
                    if duplicate:
                        continue
                    if n >= capacity:
                        return -1
                    out_tri[n] = t
                    out_feature[n] = feature
                    out_delta[n] = d
                    out_normal[n, 0], out_normal[n, 1], out_normal[n, 2] = vx, vy, vz
                    out_point[n, 0], out_point[n, 1], out_point[n, 2] = qx, qy, qz
                    n += 1
    return n


@njit(cache=True)
def mesh_candidates(params, tri, grid_start, grid_items, w, x0, x1, x2, radius, skin, out, n0, code):
    """Append to ``out[n0:]`` the triangles of mesh wall ``w`` within the skin of the sphere
    (overlap > -skin), each as ``code + t`` (t its index in ``tri``), in ascending order; returns
    the new length, or -1 when ``out`` is full. Used at list builds: until the next build no
    other triangle can touch the sphere (it moves less than skin/2)."""
    P = params
    reach = radius + skin
    ok, i0, i1, j0, j1, m0, m1 = _query_cells(P, w, x0, x1, x2, reach)
    if not ok:
        return n0
    ny, nz = int(P[w, 7]), int(P[w, 8])
    offset = int(P[w, 9])
    lo0, lo1, lo2 = x0 - reach, x1 - reach, x2 - reach
    n = n0
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            for m in range(m0, m1 + 1):
                c = offset + (i * ny + j) * nz + m
                for s in range(grid_start[c], grid_start[c + 1]):
                    t = grid_items[s]
                    if not _first_visit(P, w, tri, t, i, j, m, lo0, lo1, lo2):
                        continue
                    d = triangle_contact(tri, t, x0, x1, x2, radius)[0]
                    if d <= -skin:
                        continue
                    if n >= out.shape[0]:
                        return -1
                    k = n  # insertion into the sorted run out[n0:n]
                    while k > n0 and out[k - 1] > code + t:
                        out[k] = out[k - 1]
                        k -= 1
                    out[k] = code + t
                    n += 1
    return n


@njit(cache=True)
def listed_mesh_contacts(tri, cand, q0, q1, code, x0, x1, x2, radius, skin,
                         out_tri, out_feature, out_delta, out_normal, out_point):
    """The contacts (overlap > -skin) of a sphere with one mesh, from its triangles listed at the
    last list build (``cand[q0:q1]``, entries ``code + t`` ascending, `mesh_candidates`): the
    deduplication of `mesh_contacts` (rules (a), (b)) on the listed triangles only. Every
    triangle that holds a contact point Q lies within the skin of the sphere since that build,
    so it is listed, and the contacts are those of `mesh_contacts`, in ascending triangle order
    (rule (a) keeps the lowest triangle). Output buffers and return value as `mesh_contacts`;
    the buffers must hold every listed triangle (-1 otherwise).

    Pass 1 puts every listed triangle's closest point in the buffers; pass 2 marks the rejected
    rows (feature set negative); pass 3 packs the kept rows to the front. Rule (b) then reads
    each other triangle's closest point from pass 1 and tests "Q lies on triangle s" only when
    Q is inside s's bounding box."""
    m = q1 - q0
    if m > out_tri.shape[0]:
        return -1
    tol = 1e-8 * (radius + skin)
    tol2 = tol * tol
    for a in range(m):
        t = cand[q0 + a] - code
        d, vx, vy, vz, qx, qy, qz, feature = triangle_contact(tri, t, x0, x1, x2, radius)
        out_tri[a] = t
        out_feature[a] = feature
        out_delta[a] = d
        out_normal[a, 0], out_normal[a, 1], out_normal[a, 2] = vx, vy, vz
        out_point[a, 0], out_point[a, 1], out_point[a, 2] = qx, qy, qz
    for a in range(m):
        if out_delta[a] <= -skin:
            out_feature[a] = -1 - out_feature[a]
            continue
        qx, qy, qz = out_point[a, 0], out_point[a, 1], out_point[a, 2]
        reject = False
        if out_feature[a] != FEATURE_FACE:  # rule (b)
            for b in range(m):
                if b == a:
                    continue
                if ((qx - out_point[b, 0]) ** 2 + (qy - out_point[b, 1]) ** 2
                        + (qz - out_point[b, 2]) ** 2) <= tol2:
                    continue  # s's own closest point is Q: no objection from s
                s = out_tri[b]
                if (qx < min(tri[s, 0, 0], tri[s, 1, 0], tri[s, 2, 0]) - tol
                        or qx > max(tri[s, 0, 0], tri[s, 1, 0], tri[s, 2, 0]) + tol
                        or qy < min(tri[s, 0, 1], tri[s, 1, 1], tri[s, 2, 1]) - tol
                        or qy > max(tri[s, 0, 1], tri[s, 1, 1], tri[s, 2, 1]) + tol
                        or qz < min(tri[s, 0, 2], tri[s, 1, 2], tri[s, 2, 2]) - tol
                        or qz > max(tri[s, 0, 2], tri[s, 1, 2], tri[s, 2, 2]) + tol):
                    continue  # Q is not on triangle s
                sx, sy, sz, _ = closest_point_on_triangle(qx, qy, qz, tri, s)
                if (qx - sx) ** 2 + (qy - sy) ** 2 + (qz - sz) ** 2 <= tol2:
                    reject = True  # Q on s, whose own closest point differs (and is closer)
                    break
        if not reject:  # rule (a): the same point kept already for an earlier triangle
            for b in range(a):
                if out_feature[b] >= 0 and ((qx - out_point[b, 0]) ** 2 + (qy - out_point[b, 1]) ** 2
                                            + (qz - out_point[b, 2]) ** 2) <= tol2:
                    reject = True
                    break
        if reject:
            out_feature[a] = -1 - out_feature[a]
    n = 0
    for a in range(m):
        if out_feature[a] < 0:
            continue
        if n < a:
            out_tri[n] = out_tri[a]
            out_feature[n] = out_feature[a]
            out_delta[n] = out_delta[a]
            for k in range(3):
                out_normal[n, k] = out_normal[a, k]
                out_point[n, k] = out_point[a, k]
        n += 1
    return n


@njit(cache=True)
def particle_wall_contacts(kind, params, tri, active, grid_start, grid_items, x, radius, skin,
                           out_wall, out_tri, out_feature, out_delta, out_normal, out_point):
    """Every contact (``delta > -skin``) of one sphere with every active wall.

    Output buffers as in `mesh_contacts` plus ``out_wall`` (wall index); ``out_tri`` is -1 for
    analytic walls. Returns the number of contacts, or -1 if the buffers are too small.
    """
    n = 0
    capacity = out_wall.shape[0]
    x0, x1, x2 = x[0], x[1], x[2]
    for w in range(kind.shape[0]):
        if not active[w]:
            continue
        if kind[w] == MESH:
            got = mesh_contacts(params, tri, grid_start, grid_items, w, x, radius, skin,
                                out_tri[n:], out_feature[n:], out_delta[n:],
                                out_normal[n:], out_point[n:])
            if got < 0:
                return -1
            for a in range(n, n + got):
                out_wall[a] = w
            n += got
        else:
            d, nx, ny, nz, px, py, pz = wall_contact_xyz(kind, params, tri, w, x0, x1, x2, radius)
            if d <= -skin:
                continue
            if n >= capacity:
                return -1
            out_wall[n] = w
            out_tri[n] = -1
            out_feature[n] = FEATURE_FACE
            out_delta[n] = d
            out_normal[n, 0], out_normal[n, 1], out_normal[n, 2] = nx, ny, nz
            out_point[n, 0], out_point[n, 1], out_point[n, 2] = px, py, pz
            n += 1
    return n


@njit(cache=True)
def min_clearance(kind, params, tri, active, grid_start, grid_items, x, radius, out):
    """out[i] = smallest (distance - radius[i]) of sphere i to any active wall [m].

    Negative means the sphere overlaps a wall (or, for an analytic wall, lies behind it).
    Used by insertion and by tests; +inf when there are no active walls.
    """
    buf_tri = np.empty(64, np.int64)
    buf_feat = np.empty(64, np.int64)
    buf_d = np.empty(64)
    buf_n = np.empty((64, 3))
    buf_p = np.empty((64, 3))
    for i in range(x.shape[0]):
        best = np.inf
        for w in range(kind.shape[0]):
            if not active[w]:
                continue
            if kind[w] == MESH:
                # skin large enough to see the nearest triangle only near the mesh: use a
                # grid query with reach = radius (clearance < 0 is what matters) plus a margin
                got = mesh_contacts(params, tri, grid_start, grid_items, w, x[i], radius[i],
                                    radius[i], buf_tri, buf_feat, buf_d, buf_n, buf_p)
                if got < 0:
                    got = 64
                for a in range(got):
                    best = min(best, -buf_d[a])
                if got == 0:
                    best = min(best, radius[i])  # farther than one radius: clearance >= radius
            else:
                d, _, _, _, _, _, _ = wall_contact(kind, params, tri, w, x[i], radius[i])
                best = min(best, -d)
        out[i] = best


def contact_buffers(capacity: int):
    """(out_wall, out_tri, out_feature, out_delta, out_normal, out_point) of the given capacity."""
    return (np.empty(capacity, np.int64), np.empty(capacity, np.int64), np.empty(capacity, np.int64),
            np.empty(capacity), np.empty((capacity, 3)), np.empty((capacity, 3)))



def build_grid(corners, tri_offset, max_cells=2_000_000):
    """Uniform grid over the mesh bounding box; cell size ~ the median triangle size."""
    lo = corners.min(axis=(0, 1))
    hi = corners.max(axis=(0, 1))
    diag = float(np.linalg.norm(hi - lo))
    pad = 1e-6 * diag + 1e-12
    lo, hi = lo - pad, hi + pad
    size = np.median(np.ptp(corners, axis=1).max(axis=1))
    h = max(float(size), diag / 256.0, 1e-12)
    while True:
        dims = np.maximum(np.ceil((hi - lo) / h).astype(np.int64), 1)
        if np.prod(dims) <= max_cells:
            break
        h *= 1.5
    n_cells = int(np.prod(dims))
    tri_all = np.ascontiguousarray(corners)
    cell_start = np.zeros(n_cells + 1, dtype=np.int64)
    _fill_grid(tri_all, 0, len(tri_all), lo, h, dims, cell_start, np.zeros(0, np.int64))
    cell_start = np.cumsum(cell_start)
    items = np.empty(cell_start[-1], dtype=np.int64)
    _fill_grid(tri_all, 0, len(tri_all), lo, h, dims, cell_start, items)
    return lo, h, dims.astype(np.float64), cell_start, items + tri_offset

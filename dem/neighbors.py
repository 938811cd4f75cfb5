"""Linked cells + Verlet half list with contact history carried across rebuilds.

Layers: ``@njit`` kernels on plain arrays (binning, count/fill of the half list, history
transfer, brute-force reference) and one Python driver, `NeighborList`, that owns the arrays,
checks input, reallocates on overflow and decides when to rebuild.

The list is a CSR half list: the neighbours ``j > i`` of particle i are
``j_index[start[i]:start[i+1]]`` (all pairs closer than R_i + R_j + skin at build time).
Each entry owns a history row ``hist[k, :]`` (see ``dem.contact``: [0:3] tangential spring,
[3:6] rolling spring, [6:9] last contact force on i, zero when not touching).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

from dem.space import (BOX_HALF_CUT, BOX_SHIFT, BOX_SHIFT_SINCE_BUILD, BOX_STRAIN_SINCE_BUILD,
                       box_array, check_lees_edwards_box, min_image, pair_separation)

N_HIST = 9  # history columns per pair entry


@njit(cache=True)
def _cell_coord(v, lo, h, n, periodic):
    c = int(math.floor((v - lo) / h))
    if periodic:
        c = c % n
    elif c < 0:
        c = 0
    elif c >= n:
        c = n - 1
    return c


@njit(cache=True)
def bin_particles(x, lo, h, dims, periodic, cell_of, cell_start, cell_items):
    """Counting sort of particles by cell (stable: items ascending within a cell).
    cell_start (n_cells + 1,), cell_items (n,), cell_of (n,)."""
    n = x.shape[0]
    n_cells = dims[0] * dims[1] * dims[2]
    for c in range(n_cells + 1):
        cell_start[c] = 0
    for i in range(n):
        cx = _cell_coord(x[i, 0], lo[0], h[0], dims[0], periodic[0])
        cy = _cell_coord(x[i, 1], lo[1], h[1], dims[1], periodic[1])
        cz = _cell_coord(x[i, 2], lo[2], h[2], dims[2], periodic[2])
        c = (cx * dims[1] + cy) * dims[2] + cz
        cell_of[i] = c
        cell_start[c + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    # fill using cell_of as a cursor-free second pass (stable)
    fill = np.empty(n_cells, np.int64)
    for c in range(n_cells):
        fill[c] = cell_start[c]
    for i in range(n):
        c = cell_of[i]
        cell_items[fill[c]] = i
        fill[c] += 1


@njit(cache=True, inline="always")
def stencil_cell(c, n, periodic, k):
    """k-th neighbour cell coordinate (k = 0, 1, 2) of cell c along one axis, or -1."""
    if n < 3:  # every cell once
        return k if k < n else -1
    cc = c + k - 1
    if periodic:
        return cc % n
    if cc < 0 or cc >= n:
        return -1
    return cc


@njit(cache=True)
def _visit_row(i, x, radius, skin, box, periodic, lo, h, dims, cell_of, cell_start, cell_items,
               out_j, out_pos):
    """Count the half-list row of particle i and write its entries from ``out_pos`` on, as far
    as ``out_j`` reaches (an empty ``out_j`` = count only).

    Lees–Edwards: a neighbour cell row across a z face holds images displaced by -/+ shift
    along x, so its x stencil is centred on the cell of x_i +/- shift instead of x_i's."""
    c = cell_of[i]
    cz = c % dims[2]
    cy = (c // dims[2]) % dims[1]
    cx = c // (dims[1] * dims[2])
    shift = box[BOX_SHIFT]
    count = 0
    pos = out_pos
    room = out_j.shape[0]
    for a in range(3):
        for b in range(3):
            by = stencil_cell(cy, dims[1], periodic[1], b)
            if by < 0:
                continue
            for d in range(3):
                dz = stencil_cell(cz, dims[2], periodic[2], d)
                if dz < 0:
                    continue
                cxd = cx
                if shift != 0.0 and dims[2] >= 3:
                    across = cz + d - 1
                    if across < 0:  # the row below: images at x_j - shift
                        cxd = _cell_coord(x[i, 0] + shift, lo[0], h[0], dims[0], True)
                    elif across >= dims[2]:  # the row above: images at x_j + shift
                        cxd = _cell_coord(x[i, 0] - shift, lo[0], h[0], dims[0], True)
                ax = stencil_cell(cxd, dims[0], periodic[0], a)
                if ax < 0:
                    continue
                cell = (ax * dims[1] + by) * dims[2] + dz
                for s in range(cell_start[cell], cell_start[cell + 1]):
                    j = cell_items[s]
                    if j <= i:
                        continue
                    dx, dy, dzz, k = pair_separation(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1],
                                                     x[i, 2] - x[j, 2], box, periodic)
                    cut = radius[i] + radius[j] + skin
                    if dx * dx + dy * dy + dzz * dzz < cut * cut:
                        if pos < room:
                            out_j[pos] = j
                        pos += 1
                        count += 1
    return count


# The callers of `_visit_row` pass the same argument types (the particle index as int64, no
# literal constants), so it compiles once.
@njit(cache=True, parallel=True)
def count_pairs(x, radius, skin, box, periodic, lo, h, dims, cell_of, cell_start, cell_items,
                counts):
    dummy = np.empty(0, np.int64)
    for i in prange(x.shape[0]):
        counts[i] = _visit_row(np.int64(i), x, radius, skin, box, periodic, lo, h, dims, cell_of,
                               cell_start, cell_items, dummy, np.int64(0))


@njit(cache=True, parallel=True)
def fill_pairs(x, radius, skin, box, periodic, lo, h, dims, cell_of, cell_start, cell_items,
               start, j_index):
    for i in prange(x.shape[0]):
        _visit_row(np.int64(i), x, radius, skin, box, periodic, lo, h, dims, cell_of, cell_start,
                   cell_items, j_index, start[i])


@njit(cache=True)
def count_fill_pairs(x, radius, skin, box, periodic, lo, h, dims, cell_of, cell_start, cell_items,
                     start, j_index):
    """Serial count and fill in one pass (the single-thread build): rows in particle order,
    ``start`` (n + 1,) set, entries written as far as ``j_index`` reaches. Returns the number of
    pairs; more than ``j_index.shape[0]`` = overflow (the driver reallocates and fills again)."""
    pos = 0
    start[0] = 0
    for i in range(x.shape[0]):
        pos += _visit_row(np.int64(i), x, radius, skin, box, periodic, lo, h, dims, cell_of,
                          cell_start, cell_items, j_index, np.int64(pos))
        start[i + 1] = pos
    return pos


@njit(cache=True, parallel=True)
def transfer_history(old_start, old_j, old_hist, old_touch, new_to_old, start, j_index, hist, touch,
                     reset):
    """Copy the history of every pair present in both lists (matched by particle pair), zero the
    rest. ``new_to_old`` maps new particle indices to old ones (-1 = new particle); a pair whose
    orientation flipped (old i > old j) gets the negated history (every history column is
    antisymmetric in i <-> j). ``reset[i]`` drops all history of particle i (it was moved)."""
    n = start.shape[0] - 1
    w = hist.shape[1]
    for i in prange(n):
        oi = new_to_old[i]
        for k in range(start[i], start[i + 1]):
            j = j_index[k]
            oj = new_to_old[j]
            for c in range(w):
                hist[k, c] = 0.0
            touch[k] = 0
            if oi < 0 or oj < 0 or reset[i] or reset[j]:
                continue
            lo, hi, sign = oi, oj, 1.0
            if oj < oi:
                lo, hi, sign = oj, oi, -1.0
            for q in range(old_start[lo], old_start[lo + 1]):
                if old_j[q] == hi:
                    if old_touch[q]:
                        for c in range(w):
                            hist[k, c] = sign * old_hist[q, c]
                        touch[k] = 1
                    break


@njit(cache=True)
def max_displacement2(x, x_ref, box, periodic):
    """Largest squared displacement since x_ref [m^2] (Lees–Edwards: of the motion relative to
    the affine shear since the build, see `dem.integrate.drift_chunk_le`)."""
    m = 0.0
    for i in range(x.shape[0]):
        dx, dy, dz, k = pair_separation(x[i, 0] - x_ref[i, 0], x[i, 1] - x_ref[i, 1],
                                        x[i, 2] - x_ref[i, 2], box, periodic)
        m = max(m, dx * dx + dy * dy + dz * dz)
    return m


@njit(cache=True)
def brute_force_pairs(x, radius, skin, box, periodic):
    """Reference O(n^2) list of pairs (i < j) closer than R_i + R_j + skin: (m, 2) int64.
    ``box``: (3,) box lengths, or the (N_BOX,) array of `dem.space` (Lees–Edwards shift)."""
    n = x.shape[0]
    out = []
    le = box.shape[0] > BOX_SHIFT
    for i in range(n):
        for j in range(i + 1, n):
            if le:
                dx, dy, dz, k = pair_separation(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1],
                                                x[i, 2] - x[j, 2], box, periodic)
            else:
                dx = min_image(x[i, 0] - x[j, 0], box[0], periodic[0])
                dy = min_image(x[i, 1] - x[j, 1], box[1], periodic[1])
                dz = min_image(x[i, 2] - x[j, 2], box[2], periodic[2])
            cut = radius[i] + radius[j] + skin
            if dx * dx + dy * dy + dz * dz < cut * cut:
                out.append((i, j))
    res = np.empty((len(out), 2), np.int64)
    for k in range(len(out)):
        res[k, 0] = out[k][0]
        res[k, 1] = out[k][1]
    return res


class NeighborList:
    """Verlet half list over linked cells, with history and overflow-driven reallocation.

    Parameters
    ----------
    skin (float) - [m] list includes pairs closer than R_i + R_j + skin; rebuild needed once a
        particle moved more than skin/2 since the last build.
    box_lo, box_hi ((3,) float) - [m]; periodic axes use this extent (positions wrapped into it).
    periodic ((3,) bool)
    capacity (int) - initial number of pair entries (grown by the driver on overflow).
    shift (float) - [m] Lees–Edwards x offset of the image above the box (``dem.space``);
        0 = plain periodic. ``box`` is the (N_BOX,) array the compiled kernels read: the
        simulation advances its shift in place.
    """

    def __init__(self, skin: float, box_lo, box_hi, periodic, capacity: int = 0, shift: float = 0.0):
        if not (skin > 0 and math.isfinite(skin)):
            raise ValueError(f"NeighborList.skin = {skin!r} must be in (0, inf) m")
        self.skin = float(skin)
        self.box_lo = np.asarray(box_lo, dtype=np.float64)
        self.box_hi = np.asarray(box_hi, dtype=np.float64)
        self.box_len = self.box_hi - self.box_lo
        self.periodic = np.asarray(periodic, dtype=np.bool_)
        self.box = box_array(self.box_len, shift)
        self.capacity = int(capacity)
        self.start = np.zeros(1, np.int64)
        self.j_index = np.zeros(max(self.capacity, 1), np.int64)
        self.hist = np.zeros((max(self.capacity, 1), N_HIST))
        self.touch = np.zeros(max(self.capacity, 1), np.uint8)  # 1 = touching at the last step
        self.x_ref = np.zeros((0, 3))
        self.n_builds = 0
        self.n_overflows = 0

    @property
    def n_pairs(self) -> int:
        return int(self.start[-1])

    def pairs(self) -> np.ndarray:
        """(m, 2) int64 array of listed pairs (i < j)."""
        n = self.start.shape[0] - 1
        i = np.repeat(np.arange(n), np.diff(self.start))
        return np.stack([i, self.j_index[: self.n_pairs]], axis=1)

    def set_box(self, box_lo, box_hi):
        """New box extent (e.g. a barostat changed the height); takes effect in the kernels at
        once (``box`` is updated in place) and in the cell grid at the next build."""
        self.box_lo = np.asarray(box_lo, dtype=np.float64)
        self.box_hi = np.asarray(box_hi, dtype=np.float64)
        self.box_len = self.box_hi - self.box_lo
        self.box[:3] = self.box_len

    @property
    def lees_edwards(self) -> bool:
        """Whether the images across z slide (a nonzero shift or shear velocity)."""
        return bool(self.box[BOX_SHIFT] != 0.0 or self.box[4] != 0.0)

    def _grid(self, x, radius):
        cut = 2.0 * float(radius.max()) + self.skin
        if self.lees_edwards:
            check_lees_edwards_box(self.box_len, self.periodic, cut)
        for k in range(3):
            if self.periodic[k] and self.box_len[k] < 2.0 * cut:
                raise ValueError(f"periodic box length {self.box_len[k]:g} m along axis {k} must be at least "
                                 f"2 x (2 R_max + skin) = {2 * cut:g} m")
        if self.periodic.all():  # the periodic extent (no bounding box of x needed)
            lo, length = self.box_lo, self.box_hi - self.box_lo
        else:
            lo = np.where(self.periodic, self.box_lo, x.min(axis=0) - 1e-9)
            hi = np.where(self.periodic, self.box_hi, x.max(axis=0) + 1e-9)
            length = hi - lo
        size = cut
        limit = max(2 * x.shape[0], 27)
        while True:
            dims = np.maximum(np.floor(length / size).astype(np.int64), 1)
            if int(np.prod(dims)) <= limit:
                break
            size *= 1.26
        if self.lees_edwards and (dims[0] < 3 or dims[2] < 3):
            raise ValueError(f"Lees–Edwards cell grid {tuple(dims)} has fewer than 3 cells along x "
                             "or z (too few particles for the box: use a smaller box)")
        return lo, length / dims, dims

    def needs_rebuild(self, x) -> bool:
        if self.x_ref.shape != x.shape:
            return True
        return max_displacement2(x, self.x_ref, self.box, self.periodic) > (0.5 * self.skin) ** 2

    def build(self, x, radius, old_to_new=None, reset=None):
        """Rebuild for positions ``x`` (n, 3) and radii (n,), carrying history of surviving pairs.

        old_to_new ((n_old,) int64 | None) - map from the previous particle indices to the new
            ones (-1 = removed); None = identity. reset ((n,) bool | None) - drop the history of
            these particles (moved by recycling)."""
        n = x.shape[0]
        old_start, old_j, old_hist, old_touch = self.start, self.j_index, self.hist, self.touch
        n_old = old_start.shape[0] - 1
        if old_to_new is None:
            old_to_new = np.arange(n_old, dtype=np.int64) if n_old == n else np.full(n_old, -1, np.int64)
        old_to_new = np.asarray(old_to_new, dtype=np.int64)
        new_to_old = np.full(n, -1, np.int64)
        valid = old_to_new >= 0
        new_to_old[old_to_new[valid]] = np.nonzero(valid)[0]
        reset = np.zeros(n, np.bool_) if reset is None else np.asarray(reset, dtype=np.bool_)
        if n == 0:
            self.start = np.zeros(1, np.int64)
            self.x_ref = x.copy()
            return
        lo, h, dims = self._grid(x, radius)
        n_cells = int(np.prod(dims))
        cell_of = np.empty(n, np.int64)
        cell_start = np.empty(n_cells + 1, np.int64)
        cell_items = np.empty(n, np.int64)
        bin_particles(x, lo, h, dims, self.periodic, cell_of, cell_start, cell_items)
        args = (x, radius, self.skin, self.box, self.periodic, lo, h, dims, cell_of, cell_start,
                cell_items)
        start = np.empty(n + 1, np.int64)
        j_index = np.empty(self.capacity, np.int64)
        if numba.get_num_threads() == 1:  # one pass; a second one only on overflow
            total = int(count_fill_pairs(*args, start, j_index))
        else:  # count rows in parallel, then fill them at their offsets
            counts = np.empty(n, np.int64)
            count_pairs(*args, counts)
            start[0] = 0
            np.cumsum(counts, out=start[1:])
            total = int(start[-1])
        if total > self.capacity:  # overflow: reallocate and redo the fill
            self.n_overflows += 1
            self.capacity = int(1.25 * total) + 16
            j_index = np.empty(self.capacity, np.int64)
            fill_pairs(*args, start, j_index)
        elif numba.get_num_threads() != 1:
            fill_pairs(*args, start, j_index)
        hist = np.empty((self.capacity, N_HIST))
        touch = np.zeros(self.capacity, np.uint8)
        transfer_history(old_start, old_j, old_hist, old_touch, new_to_old, start, j_index, hist,
                         touch, reset)
        self.start, self.j_index, self.hist, self.touch = start, j_index, hist, touch
        self.x_ref = x.copy()
        self.box[BOX_SHIFT_SINCE_BUILD] = 0.0
        self.box[BOX_STRAIN_SINCE_BUILD] = 0.0
        self.box[BOX_HALF_CUT] = 0.5 * (2.0 * float(radius.max()) + self.skin)
        self.n_builds += 1

    def spatial_order(self, x, radius) -> np.ndarray:
        """Permutation putting particles in cell order (x-major), for memory locality."""
        n = x.shape[0]
        if n == 0:
            return np.zeros(0, np.int64)
        lo, h, dims = self._grid(x, radius)
        cell_of = np.empty(n, np.int64)
        cell_start = np.empty(int(np.prod(dims)) + 1, np.int64)
        cell_items = np.empty(n, np.int64)
        bin_particles(x, lo, h, dims, self.periodic, cell_of, cell_start, cell_items)
        return cell_items

    def chunks(self, n_chunks: int) -> np.ndarray:
        """(n_chunks + 1,) particle-index bounds splitting the pair entries evenly."""
        n = self.start.shape[0] - 1
        if n_chunks <= 1 or n == 0:
            return np.array([0, n], np.int64)
        targets = np.linspace(0, self.n_pairs, n_chunks + 1)
        b = np.searchsorted(self.start, targets).astype(np.int64)
        b[0], b[-1] = 0, n
        return np.maximum.accumulate(np.minimum(b, n))

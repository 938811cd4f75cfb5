"""Force loops over the neighbour list and the wall candidates (layer 2: plain arrays in,
status out, no allocation).

Parallel scheme: the half list is split into ``n_chunks`` contiguous row ranges holding about
equal numbers of pairs (``NeighborList.chunks``). Chunk c accumulates into its own buffers
``f_buf[c]``, ``t_buf[c]``; `finish_loop` then sums the buffers per particle in a fixed order,
adds gravity and the wall contacts. Each pair is evaluated once and both particles get exactly
opposite forces (Newton's third law holds to the last bit); the result depends on ``n_chunks``
but never on thread scheduling, and ``n_chunks = 1`` is the single-thread mode.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange
from numba.extending import overload

from dem.contact import contact_force, rolling_torque
from dem.params import HERTZ_MINDLIN, ROLL_OFF
from dem.space import BOX_SHEAR_VELOCITY, lees_edwards, min_image, pair_separation
from dem.walls import MESH, listed_mesh_contacts, mesh_candidates, wall_contact_xyz

N_WALL_HIST = 12  # wall-slot columns: [0:6] history, [6:9] force on particle, [9:12] contact point

# LLVM fast-math flags for the contact kernels: reassociation, FMA contraction, reciprocal and
# approximate-function rewrites, no signed zeros -- but NOT 'nnan'/'ninf', so non-finite values
# still propagate to the divergence check. Results stay deterministic (restart identity holds);
# they differ from strict IEEE evaluation in the last bits only. Never test finiteness with
# np.isfinite in (or in anything inlined into) such a function: 'reassoc' folds its x - x == 0.
# dem.integrate's kick_chunk uses an ordered comparison against the largest float instead.
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}


@njit(cache=True, inline="always")
def pair_loop(model, rolling, le, x, v, omega, radius, mass, inertia, material, pair_table, dt,
              box_len, periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb):
    """Rows [row_lo, row_hi) of the half list; zeroes then fills the buffers fb, tb (n, 3).
    ``model``, ``rolling``: the contact and rolling codes of `dem.params`; ``le``: the
    Lees–Edwards sliding minimum image and image velocity (``box_len`` the (N_BOX,) box array
    of `dem.space`). Inlined into `pair_chunk`'s variants, where constant codes fold the
    model branches away. Returns the number of touching pairs. Mutates hist (see
    dem.contact) and touch (1 while touching; a pair that stops touching gets its history
    zeroed)."""
    n = x.shape[0]
    for i in range(n):
        for a in range(3):
            fb[i, a] = 0.0
            tb[i, a] = 0.0
    n_touch = 0
    for i in range(row_lo, row_hi):
        xi0, xi1, xi2 = x[i, 0], x[i, 1], x[i, 2]
        ri = radius[i]
        for k in range(start[i], start[i + 1]):
            j = j_index[k]
            img = 0.0
            if le:
                dx, dy, dz, img = pair_separation(xi0 - x[j, 0], xi1 - x[j, 1], xi2 - x[j, 2],
                                                  box_len, periodic)
            else:
                dx = min_image(xi0 - x[j, 0], box_len[0], periodic[0])
                dy = min_image(xi1 - x[j, 1], box_len[1], periodic[1])
                dz = min_image(xi2 - x[j, 2], box_len[2], periodic[2])
            rsum = ri + radius[j]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 >= rsum * rsum:
                if touch[k]:
                    touch[k] = 0
                    for q in range(hist.shape[1]):
                        hist[k, q] = 0.0
                continue
            touch[k] = 1
            h = hist[k]
            n_touch += 1
            d = math.sqrt(d2)
            delta = rsum - d
            msum = mass[i] + mass[j]
            q = 1.0 / (d * rsum * msum)  # one division for 1/d, R* and m*
            inv_d = rsum * msum * q
            nx, ny, nz = dx * inv_d, dy * inv_d, dz * inv_d
            a_i = ri - 0.5 * delta  # |C_i|, C_i = -a_i n ; C_j = +a_j n
            a_j = radius[j] - 0.5 * delta
            # V = v_i - v_j + w_i x C_i - w_j x C_j = v_i - v_j - (a_i w_i + a_j w_j) x n
            sx = a_i * omega[i, 0] + a_j * omega[j, 0]
            sy = a_i * omega[i, 1] + a_j * omega[j, 1]
            sz = a_i * omega[i, 2] + a_j * omega[j, 2]
            if le:  # Lees-Edwards: the image of j moves img x shear velocity faster
                vx = v[i, 0] - v[j, 0] - img * box_len[BOX_SHEAR_VELOCITY] - (sy * nz - sz * ny)
            else:
                vx = v[i, 0] - v[j, 0] - (sy * nz - sz * ny)
            vy = v[i, 1] - v[j, 1] - (sz * nx - sx * nz)
            vz = v[i, 2] - v[j, 2] - (sx * ny - sy * nx)
            r_eff = ri * radius[j] * (d * msum * q)
            m_eff = mass[i] * mass[j] * (d * rsum * q)
            pc = pair_table[material[i], material[j]]
            fx, fy, fz, fn_el = contact_force(model, delta, nx, ny, nz, vx, vy, vz, r_eff,
                                              m_eff, pc, dt, h)
            h[6] = fx
            h[7] = fy
            h[8] = fz
            # friction torques: C_i x F = -a_i n x F ; C_j x (-F) = -a_j n x F
            cx = ny * fz - nz * fy
            cy = nz * fx - nx * fz
            cz = nx * fy - ny * fx
            mx, my, mz = 0.0, 0.0, 0.0
            if rolling != 0:
                i_eff = inertia[i] * inertia[j] / (inertia[i] + inertia[j])
                mx, my, mz = rolling_torque(rolling, fn_el, delta, nx, ny, nz,
                                            omega[i, 0] - omega[j, 0], omega[i, 1] - omega[j, 1],
                                            omega[i, 2] - omega[j, 2], r_eff, i_eff, pc, dt, h)
            fb[i, 0] += fx
            fb[i, 1] += fy
            fb[i, 2] += fz
            fb[j, 0] -= fx
            fb[j, 1] -= fy
            fb[j, 2] -= fz
            tb[i, 0] += -a_i * cx + mx
            tb[i, 1] += -a_i * cy + my
            tb[i, 2] += -a_i * cz + mz
            tb[j, 0] += -a_j * cx - mx
            tb[j, 1] += -a_j * cy - my
            tb[j, 2] += -a_j * cz - mz
    return n_touch


@njit(cache=True, fastmath=FASTMATH)
def _pair_chunk_hertz(x, v, omega, radius, mass, inertia, material, pair_table, dt, box_len,
                      periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb):
    """`pair_loop` for hertz_mindlin without rolling resistance in a plain box (constant codes)."""
    return pair_loop(HERTZ_MINDLIN, ROLL_OFF, False, x, v, omega, radius, mass, inertia, material,
                     pair_table, dt, box_len, periodic, start, j_index, hist, touch, row_lo,
                     row_hi, fb, tb)


@njit(cache=True, fastmath=FASTMATH)
def _pair_chunk_hertz_le(x, v, omega, radius, mass, inertia, material, pair_table, dt, box_len,
                         periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb):
    """`pair_loop` for hertz_mindlin without rolling resistance, Lees–Edwards (constant codes)."""
    return pair_loop(HERTZ_MINDLIN, ROLL_OFF, True, x, v, omega, radius, mass, inertia, material,
                     pair_table, dt, box_len, periodic, start, j_index, hist, touch, row_lo,
                     row_hi, fb, tb)


@njit(cache=True, fastmath=FASTMATH)
def _pair_chunk_any(x, v, omega, radius, mass, inertia, material, pair_table, model, rolling, dt,
                    box_len, periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb):
    """`pair_loop` for any model codes (run-time branches)."""
    return pair_loop(model, rolling, lees_edwards(box_len), x, v, omega, radius, mass, inertia,
                     material, pair_table, dt, box_len, periodic, start, j_index, hist, touch,
                     row_lo, row_hi, fb, tb)


class PlainPairs(NamedTuple):
    """`pair_chunk` variant: hertz_mindlin without rolling resistance in a plain box."""
    code: int = 0


class SlidingPairs(NamedTuple):
    """`pair_chunk` variant: hertz_mindlin without rolling resistance, Lees–Edwards images."""
    code: int = 1


class AnyPairs(NamedTuple):
    """`pair_chunk` variant: any contact and rolling codes (run-time branches)."""
    code: int = 2


def pair_variant(model: int, rolling: int, sliding: bool):
    """The `pair_chunk` variant of a run: `PlainPairs` or `SlidingPairs` (``sliding``:
    `dem.space.lees_edwards` of the box) for the default model (hertz_mindlin, no rolling
    resistance), `AnyPairs` for every other combination. Measured on the settled 5,000-grain
    bed, the loop with run-time model branches costs ~1.7x the constant-code one.

    The variant is passed to the compiled step loops as a value whose numba *type* names it, so
    that a loop compiles (and caches) the one pair kernel it runs, not all three: each costs
    seconds of a cold start (benchmarks/results/compile_time.md). An integer would need
    ``numba.literally``, which retypes the loop on every call from Python."""
    if model == HERTZ_MINDLIN and rolling == ROLL_OFF:
        return SlidingPairs() if sliding else PlainPairs()
    return AnyPairs()


#: The compiled kernel of each variant (`pair_forces` calls them from Python).
PAIR_KERNELS = {PlainPairs: _pair_chunk_hertz, SlidingPairs: _pair_chunk_hertz_le, AnyPairs: _pair_chunk_any}


def pair_chunk(variant, x, v, omega, radius, mass, inertia, material, pair_table, model, rolling, dt,
               box_len, periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb):
    """Rows [row_lo, row_hi) of the half list into fb, tb (`pair_loop`) by the kernel of
    ``variant`` (`pair_variant`); returns the number of touching pairs. Compiled code only (its
    numba implementation is chosen by the type of ``variant``); from Python call
    ``PAIR_KERNELS[type(variant)]``."""
    raise TypeError("pair_chunk runs in compiled code only; from Python call PAIR_KERNELS[type(variant)]")


@overload(pair_chunk)
def _pair_chunk_variant(variant, x, v, omega, radius, mass, inertia, material, pair_table, model, rolling,
                        dt, box_len, periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb):
    kind = getattr(variant, "instance_class", None)
    if kind is PlainPairs:
        def plain(variant, x, v, omega, radius, mass, inertia, material, pair_table, model, rolling, dt,
                  box_len, periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb):
            return _pair_chunk_hertz(x, v, omega, radius, mass, inertia, material, pair_table, dt, box_len,
                                     periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb)
        return plain
    if kind is SlidingPairs:
        def sliding(variant, x, v, omega, radius, mass, inertia, material, pair_table, model, rolling, dt,
                    box_len, periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb):
            return _pair_chunk_hertz_le(x, v, omega, radius, mass, inertia, material, pair_table, dt,
                                        box_len, periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb)
        return sliding
    if kind is AnyPairs:
        def any_codes(variant, x, v, omega, radius, mass, inertia, material, pair_table, model, rolling, dt,
                      box_len, periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb):
            return _pair_chunk_any(x, v, omega, radius, mass, inertia, material, pair_table, model, rolling,
                                   dt, box_len, periodic, start, j_index, hist, touch, row_lo, row_hi, fb, tb)
        return any_codes
    return None  # not a variant: numba reports the failed typing


def pair_forces(x, v, omega, radius, mass, inertia, material, pair_table, model, rolling, dt,
                box_len, periodic, start, j_index, hist, touch, chunk_bounds, f_buf, t_buf):
    """Evaluate every listed pair into the per-chunk buffers f_buf, t_buf (n_chunks, n, 3);
    returns the number of touching pairs. ``box_len``: the (N_BOX,) box array of `dem.space`
    (Lees–Edwards images if it slides). The chunks run one after the other: each writes only
    its own buffers and its rows' history, so the result is that of the parallel step loop
    (`dem.integrate.parallel_advance`), which is the only place they run in parallel (a
    parallel wrapper for this one call per Simulation would cost its own compilation)."""
    variant = pair_variant(model, rolling, lees_edwards(box_len))
    kernel = PAIR_KERNELS[type(variant)]
    codes = (model, rolling) if isinstance(variant, AnyPairs) else ()
    touching = 0
    for c in range(chunk_bounds.shape[0] - 1):
        touching += kernel(x, v, omega, radius, mass, inertia, material, pair_table, *codes, dt,
                           box_len, periodic, start, j_index, hist, touch, chunk_bounds[c],
                           chunk_bounds[c + 1], f_buf[c], t_buf[c])
    return touching


@njit(cache=True)
def _find_slot(wkey, i, key):
    """Slot of ``key`` among particle i's wall slots, or -1."""
    for s in range(wkey.shape[1]):
        if wkey[i, s] == key:
            return s
    return -1


@njit(cache=True)
def _claim_slot(wkey, whist, i, key, used, key_lo, key_hi):
    """A slot for a new contact ``key``: first an unused slot of the same wall (keys in
    [key_lo, key_hi): a contact that moved on to a neighbouring triangle of the same mesh keeps
    its history), else a free slot with zeroed history; -1 if none is left."""
    for s in range(wkey.shape[1]):
        if not used[s] and key_lo <= wkey[i, s] < key_hi:
            wkey[i, s] = key
            return s
    for s in range(wkey.shape[1]):
        if wkey[i, s] < 0:
            wkey[i, s] = key
            for q in range(whist.shape[2]):
                whist[i, s, q] = 0.0
            return s
    return -1


@njit(cache=True, fastmath=FASTMATH)
def _wall_force(i, s, delta, nx, ny, nz, px, py, pz, x, v, omega, radius, mass, inertia, material,
                wall_mat, pair_table, model, rolling, dt, whist, used, hist_tmp):
    """Contact force and torque on particle i from one wall contact (static wall: infinite
    mass and radius); history in slot s (-1: none available, computed without history).
    Returns (f, torque, lost)."""
    lost = 0
    if s >= 0:
        h = whist[i, s]
        used[s] = True
    else:
        h = hist_tmp
        for q in range(h.shape[0]):
            h[q] = 0.0
        lost = 1
    cix = px - x[i, 0]
    ciy = py - x[i, 1]
    ciz = pz - x[i, 2]
    # V = v_i + w_i x C_i
    vx = v[i, 0] + omega[i, 1] * ciz - omega[i, 2] * ciy
    vy = v[i, 1] + omega[i, 2] * cix - omega[i, 0] * ciz
    vz = v[i, 2] + omega[i, 0] * ciy - omega[i, 1] * cix
    pc = pair_table[material[i], wall_mat]
    fx, fy, fz, fn_el = contact_force(model, delta, nx, ny, nz, vx, vy, vz, radius[i], mass[i],
                                      pc, dt, h)
    mx, my, mz = 0.0, 0.0, 0.0
    if rolling != 0:
        mx, my, mz = rolling_torque(rolling, fn_el, delta, nx, ny, nz, omega[i, 0], omega[i, 1],
                                    omega[i, 2], radius[i], inertia[i], pc, dt, h)
    h[6] = fx
    h[7] = fy
    h[8] = fz
    h[9] = px
    h[10] = py
    h[11] = pz
    return (fx, fy, fz, ciy * fz - ciz * fy + mx, ciz * fx - cix * fz + my,
            cix * fy - ciy * fx + mz, lost)


@njit(cache=True, fastmath=FASTMATH)
def finish_loop(lo, hi, f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia, material, gravity,
                pair_table, model, rolling, dt, wcand, wall_kind, wall_params, wall_tri,
                wall_active, grid_start, grid_items, wall_material, wkey, whist, used, mb_tri,
                mb_feat, mb_delta, mb_normal, mb_point, hist_tmp, escaped):
    """Particles [lo, hi): f = sum of pair buffers + m g + wall forces, t likewise.

    Walls tested: the candidates ``wcand[i, :]`` (-1 terminated) found at the last list build
    (`candidates_chunk`: a mesh wall is followed by its listed triangles); wall arrays as
    `dem.walls.WallSet.arrays`, ``mb_*`` the mesh-contact buffers of
    `dem.wall_grid.listed_mesh_contacts`. Wall history is keyed by (wall, triangle) in ``wkey[i, :]``
    (-1 = free; freed when the contact ends). Sets escaped[i] when the centre crossed an
    analytic wall (overlap > radius; no force then). Returns the number of contacts that got no
    slot or buffer (the driver enlarges them)."""
    n_chunks = f_buf.shape[0]
    key_base = wall_tri.shape[0] + 1
    wcap = wkey.shape[1]
    code = wall_kind.shape[0]  # wcand entries >= code are triangles (code + t) of the mesh before
    ncand = wcand.shape[1]
    lost = 0
    for i in range(lo, hi):
        sfx = 0.0
        sfy = 0.0
        sfz = 0.0
        stx = 0.0
        sty = 0.0
        stz = 0.0
        for b in range(n_chunks):
            sfx += f_buf[b, i, 0]
            sfy += f_buf[b, i, 1]
            sfz += f_buf[b, i, 2]
            stx += t_buf[b, i, 0]
            sty += t_buf[b, i, 1]
            stz += t_buf[b, i, 2]
        m = mass[i]
        sfx += m * gravity[0]
        sfy += m * gravity[1]
        sfz += m * gravity[2]
        if wcand[i, 0] >= 0:
            for s in range(wcap):
                used[s] = False
            for q in range(ncand):
                w = wcand[i, q]
                if w < 0:
                    break
                if w >= code or not wall_active[w]:
                    continue
                if wall_kind[w] == MESH:
                    q1 = q + 1
                    while q1 < ncand and wcand[i, q1] >= code:
                        q1 += 1
                    got = listed_mesh_contacts(wall_tri, wcand[i], q + 1, q1, code, x[i, 0], x[i, 1],
                                               x[i, 2], radius[i], 0.0, mb_tri, mb_feat, mb_delta,
                                               mb_normal, mb_point)
                    if got < 0:
                        got = mb_tri.shape[0]
                        lost += 1
                    # pass 1: contacts that keep their (wall, triangle) key; mb_feat (feature
                    # codes, not needed any more) is reused to hold each contact's slot
                    for a in range(got):
                        s = _find_slot(wkey, i, w * key_base + mb_tri[a] + 1)
                        mb_feat[a] = s
                        if s >= 0:
                            used[s] = True
                    # pass 2: new keys adopt a slot of this mesh left unused (moved to a
                    # neighbouring triangle) or a free one
                    for a in range(got):
                        if mb_feat[a] < 0:
                            s = _claim_slot(wkey, whist, i, w * key_base + mb_tri[a] + 1, used,
                                            w * key_base, (w + 1) * key_base)
                            mb_feat[a] = s
                            if s >= 0:
                                used[s] = True
                    for a in range(got):
                        if mb_delta[a] <= 0.0:
                            continue
                        r = _wall_force(i, mb_feat[a], mb_delta[a], mb_normal[a, 0],
                                        mb_normal[a, 1], mb_normal[a, 2], mb_point[a, 0], mb_point[a, 1],
                                        mb_point[a, 2], x, v, omega, radius, mass, inertia, material,
                                        wall_material[w], pair_table, model, rolling, dt, whist,
                                        used, hist_tmp)
                        sfx += r[0]
                        sfy += r[1]
                        sfz += r[2]
                        stx += r[3]
                        sty += r[4]
                        stz += r[5]
                        lost += r[6]
                else:
                    d, nx, ny, nz, px, py, pz = wall_contact_xyz(wall_kind, wall_params, wall_tri, w,
                                                                 x[i, 0], x[i, 1], x[i, 2], radius[i])
                    if d <= 0.0:
                        continue
                    if d > radius[i]:
                        escaped[i] = True
                        continue
                    key = w * key_base
                    s = _find_slot(wkey, i, key)
                    if s < 0:
                        s = _claim_slot(wkey, whist, i, key, used, key, key + 1)
                    if s >= 0:
                        used[s] = True
                    r = _wall_force(i, s, d, nx, ny, nz, px, py, pz, x, v, omega, radius,
                                    mass, inertia, material, wall_material[w], pair_table, model,
                                    rolling, dt, whist, used, hist_tmp)
                    sfx += r[0]
                    sfy += r[1]
                    sfz += r[2]
                    stx += r[3]
                    sty += r[4]
                    stz += r[5]
                    lost += r[6]
            for s in range(wcap):
                if not used[s] and wkey[i, s] >= 0:
                    wkey[i, s] = -1
                    for q in range(whist.shape[2]):
                        whist[i, s, q] = 0.0
        f[i, 0] = sfx
        f[i, 1] = sfy
        f[i, 2] = sfz
        t[i, 0] = stx
        t[i, 1] = sty
        t[i, 2] = stz
    return lost


@njit(cache=True)
def candidates_chunk(lo, hi, x, radius, skin, wall_kind, wall_params, wall_tri, wall_active,
                     grid_start, grid_items, cb_wall, cb_tri, cb_feat, cb_delta, cb_normal, cb_point,
                     wcand):
    """wcand[i, :] = the walls within radius + skin of particle i, in ascending order, each mesh
    wall followed by its triangles within that reach as ``n_walls + t``
    (`dem.wall_grid.mesh_candidates`; -1 padded). Returns the largest number of wall contacts
    of one particle within the skin (meshes deduplicated, `dem.wall_grid.listed_mesh_contacts`),
    or -1 (a buffer too small). ``cb_wall`` is not used (the buffers of
    `dem.wall_grid.particle_wall_contacts`, which this equals for the walls listed)."""
    most = 0
    ccap = wcand.shape[1]
    code = wall_kind.shape[0]
    for i in range(lo, hi):
        for q in range(ccap):
            wcand[i, q] = -1
        x0, x1, x2 = x[i, 0], x[i, 1], x[i, 2]
        n_w = 0
        count = 0
        for w in range(code):
            if not wall_active[w]:
                continue
            if n_w >= ccap:
                return -1
            if wall_kind[w] == MESH:
                n_new = mesh_candidates(wall_params, wall_tri, grid_start, grid_items, w, x0, x1, x2,
                                        radius[i], skin, wcand[i], n_w + 1, code)
                if n_new < 0:
                    return -1
                if n_new > n_w + 1:
                    got = listed_mesh_contacts(wall_tri, wcand[i], n_w + 1, n_new, code, x0, x1, x2,
                                               radius[i], skin, cb_tri, cb_feat, cb_delta, cb_normal,
                                               cb_point)
                    if got < 0:
                        return -1
                    wcand[i, n_w] = w
                    n_w = n_new
                    count += got
            else:
                d = wall_contact_xyz(wall_kind, wall_params, wall_tri, w, x0, x1, x2, radius[i])[0]
                if d > -skin:
                    wcand[i, n_w] = w
                    n_w += 1
                    count += 1
        most = max(most, count)
    return most


@njit(cache=True, parallel=True)
def wall_candidates(x, radius, skin, wall_kind, wall_params, wall_tri, wall_active, grid_start,
                    grid_items, cb_wall, cb_tri, cb_feat, cb_delta, cb_normal, cb_point, wcand):
    """`candidates_chunk` over n_chunks = cb_wall.shape[0] particle ranges in parallel."""
    n = x.shape[0]
    n_cb = cb_wall.shape[0]
    most = np.zeros(n_cb, np.int64)
    for c in prange(n_cb):
        most[c] = candidates_chunk((n * c) // n_cb, (n * (c + 1)) // n_cb, x, radius, skin,
                                   wall_kind, wall_params, wall_tri, wall_active, grid_start,
                                   grid_items, cb_wall[c], cb_tri[c], cb_feat[c], cb_delta[c],
                                   cb_normal[c], cb_point[c], wcand)
    if most.min() < 0:
        return -1
    return most.max()

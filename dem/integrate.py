"""Velocity-Verlet integration of translation and rotation (spheres).

One step of length dt, with f, t the forces/torques at the current positions (``box_len``
arguments are the (N_BOX,) box array of `dem.space`; the drivers advance its Lees–Edwards shift
before each drift):

    v += dt/2 f/m ;  w += dt/2 t/I ;  x += dt v        (`drift_chunk`: first half-kick + drift)
    f, t = forces(x, v, w)                              (dem.forces; gravity is in f)
    v += dt/2 f/m ;  w += dt/2 t/I                      (`kick_chunk`: second half-kick)

Velocity-dependent forces see the half-step velocities, as in LIGGGHTS ``nve/sphere``.
`finish_chunk` fuses, per particle range, the force summation (dem.forces.finish_loop), the
second half-kick and -- inside a multi-step run -- the next step's first half-kick and drift, so
that a step costs two parallel regions; `serial_advance` and `parallel_advance` run whole
blocks of steps compiled. The contact and rolling models are integer codes passed at run time
(one compiled kernel set serves every model). The arithmetic is the same either way, so a run split
into pieces (or restarted) follows the identical trajectory.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

import math

from dem.forces import FASTMATH, finish_loop, pair_chunk
from dem.space import (BOX_SHEAR_VELOCITY, BOX_SHIFT, BOX_SHIFT_SINCE_BUILD,
                       BOX_STRAIN_SINCE_BUILD, BOX_HALF_CUT, advance_shift, lees_edwards,
                       min_image, pair_separation)


@njit(cache=True, fastmath=FASTMATH)
def drift_chunk(lo, hi, x, v, omega, f, t, mass, inertia, dt, box_lo, box_len, periodic, x_ref):
    """First half-kick and drift of particles [lo, hi); wraps periodic axes into the box.
    Returns (max squared displacement since x_ref [m^2], number of particles now outside the
    box along a non-periodic axis). Particles below the outlet are not counted: the Python
    driver handles them at the next list rebuild (`dem.simulation.Simulation._prepare`)."""
    hdt = 0.5 * dt
    dmax = 0.0
    n_out = 0
    for i in range(lo, hi):
        im = hdt / mass[i]
        ii = hdt / inertia[i]
        out = False
        d2 = 0.0
        for a in range(3):
            v[i, a] += im * f[i, a]
            omega[i, a] += ii * t[i, a]
            xa = x[i, a] + dt * v[i, a]
            if periodic[a]:
                if xa < box_lo[a] or xa >= box_lo[a] + box_len[a]:
                    xa -= box_len[a] * np.floor((xa - box_lo[a]) / box_len[a])
            elif xa < box_lo[a] or xa > box_lo[a] + box_len[a]:
                out = True
            x[i, a] = xa
            d = min_image(xa - x_ref[i, a], box_len[a], periodic[a])
            d2 += d * d
        if out:
            n_out += 1
        if d2 > dmax:
            dmax = d2
    return dmax, n_out


@njit(cache=True, fastmath=FASTMATH)
def drift_chunk_le(lo, hi, x, v, omega, f, t, mass, inertia, dt, box_lo, box_len, periodic, x_ref):
    """`drift_chunk` in a Lees–Edwards box (``box_len`` the (N_BOX,) box array of `dem.space`): a particle wrapped
    across a z face also moves by -/+ shift along x and its x velocity by -/+ γ̇ L_z (the shift
    must already be that of the new positions). The displacement is then measured against the
    affine shear since the list build, and the affine change of pair distances is added as
    (|shift since build| / L_z + box strain since build) x half cut-off, so that the returned
    value exceeds (skin/2)^2 whenever some pair may have come within R_i + R_j."""
    hdt = 0.5 * dt
    dmax = 0.0
    n_out = 0
    shift = box_len[BOX_SHIFT]
    s_build = box_len[BOX_SHIFT_SINCE_BUILD]
    for i in range(lo, hi):
        im = hdt / mass[i]
        ii = hdt / inertia[i]
        out = False
        kz = 0.0
        for a in range(3):
            v[i, a] += im * f[i, a]
            omega[i, a] += ii * t[i, a]
            xa = x[i, a] + dt * v[i, a]
            if periodic[a]:
                if xa < box_lo[a] or xa >= box_lo[a] + box_len[a]:
                    k = np.floor((xa - box_lo[a]) / box_len[a])
                    xa -= box_len[a] * k
                    if a == 2:
                        kz = k
            elif xa < box_lo[a] or xa > box_lo[a] + box_len[a]:
                out = True
            x[i, a] = xa
        if kz != 0.0 and (shift != 0.0 or box_len[BOX_SHEAR_VELOCITY] != 0.0):
            xx = x[i, 0] - kz * shift
            v[i, 0] -= kz * box_len[BOX_SHEAR_VELOCITY]
            if xx < box_lo[0] or xx >= box_lo[0] + box_len[0]:
                xx -= box_len[0] * np.floor((xx - box_lo[0]) / box_len[0])
            x[i, 0] = xx
        d2 = 0.0
        if s_build != 0.0 or box_len[BOX_STRAIN_SINCE_BUILD] != 0.0:
            dx, dy, dz, k = pair_separation(x[i, 0] - x_ref[i, 0], x[i, 1] - x_ref[i, 1],
                                            x[i, 2] - x_ref[i, 2], box_len, periodic)
            dx -= s_build * (x_ref[i, 2] - box_lo[2] - 0.5 * box_len[2]) / box_len[2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz) + (
                abs(s_build) / box_len[2] + box_len[BOX_STRAIN_SINCE_BUILD]) * box_len[BOX_HALF_CUT]
            d2 = d * d
        else:
            for a in range(3):
                d = min_image(x[i, a] - x_ref[i, a], box_len[a], periodic[a])
                d2 += d * d
        if out:
            n_out += 1
        if d2 > dmax:
            dmax = d2
    return dmax, n_out


FLOAT_MAX = float(np.finfo(np.float64).max)


@njit(cache=True, inline="always")
def count_true(flags):
    """Number of set entries of a boolean array."""
    n = 0
    for i in range(flags.shape[0]):
        if flags[i]:
            n += 1
    return n


@njit(cache=True)
def kick_chunk(lo, hi, v, omega, f, t, mass, inertia, dt):
    """Second half-kick of particles [lo, hi); returns the first index whose velocity or
    angular velocity is not finite, or -1. The test is an ordered comparison, not np.isfinite:
    this kernel gets inlined into fast-math callers, where 'reassoc' folds isfinite's x - x."""
    hdt = 0.5 * dt
    bad = -1
    for i in range(lo, hi):
        im = hdt / mass[i]
        ii = hdt / inertia[i]
        s = 0.0
        for a in range(3):
            v[i, a] += im * f[i, a]
            omega[i, a] += ii * t[i, a]
            s += v[i, a] + omega[i, a]
        if bad < 0 and not abs(s) <= FLOAT_MAX:  # inf or NaN (NaN compares false)
            bad = i
    return bad


@njit(cache=True, fastmath=FASTMATH)
def finish_chunk(lo, hi, f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia, material,
                 gravity, pair_table, model, rolling, dt, wcand, wall_kind, wall_params, wall_tri,
                 wall_active, grid_start, grid_items, wall_material, wkey, whist, used, mb_tri,
                 mb_feat, mb_delta, mb_normal, mb_point, hist_tmp, escaped, advance, box_lo,
                 box_len, periodic, x_ref):
    """Forces, second half-kick and (if advance) the next first half-kick + drift of [lo, hi):
    `dem.forces.finish_loop`, `kick_chunk` (strict math: it tests finiteness) and `drift_chunk`
    (`drift_chunk_le` when ``box_len`` slides, `dem.space.lees_edwards`), in blocks of 64
    particles that stay in cache across the three passes. Returns (lost wall contacts, first
    non-finite index or -1, max disp^2, n outside the box)."""
    le = lees_edwards(box_len)
    lost, bad, disp, out = 0, -1, 0.0, 0
    for b in range(lo, hi, 64):
        e = min(b + 64, hi)
        lost += finish_loop(b, e, f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia,
                            material, gravity, pair_table, model, rolling, dt, wcand, wall_kind,
                            wall_params, wall_tri, wall_active, grid_start, grid_items,
                            wall_material, wkey, whist, used, mb_tri, mb_feat, mb_delta,
                            mb_normal, mb_point, hist_tmp, escaped)
        bb = kick_chunk(b, e, v, omega, f, t, mass, inertia, dt)
        if bad < 0:
            bad = bb
        if advance:
            if le:
                d2, nl = drift_chunk_le(b, e, x, v, omega, f, t, mass, inertia, dt, box_lo,
                                        box_len, periodic, x_ref)
            else:
                d2, nl = drift_chunk(b, e, x, v, omega, f, t, mass, inertia, dt, box_lo, box_len,
                                     periodic, x_ref)
            disp = max(disp, d2)
            out += nl
    return lost, bad, disp, out


def finish_chunks(f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia, material, gravity,
                  pair_table, model, rolling, dt, wcand, wall_kind, wall_params, wall_tri,
                  wall_active, grid_start, grid_items, wall_material, wkey, whist, used, mb_tri,
                  mb_feat, mb_delta, mb_normal, mb_point, hist_tmp, escaped, advance, box_lo,
                  box_len, periodic, x_ref):
    """`finish_chunk` over n_chunks = used.shape[0] equal particle ranges, one after the other
    (chunk c with the scratch buffers used[c], mb_*[c], hist_tmp[c]): the ranges of
    `parallel_advance`, whose result this equals. Returns (lost, first bad index or -1,
    max disp^2, n outside the box)."""
    n = x.shape[0]
    n_chunks = used.shape[0]
    lost, bad, disp, out = 0, -1, 0.0, 0
    for c in range(n_chunks):
        lc, bc, dc, oc = finish_chunk(
            (n * c) // n_chunks, (n * (c + 1)) // n_chunks, f_buf, t_buf, f, t, x, v, omega,
            radius, mass, inertia, material, gravity, pair_table, model, rolling, dt, wcand,
            wall_kind, wall_params, wall_tri, wall_active, grid_start, grid_items,
            wall_material, wkey, whist, used[c], mb_tri[c], mb_feat[c], mb_delta[c],
            mb_normal[c], mb_point[c], hist_tmp[c], escaped, advance, box_lo, box_len,
            periodic, x_ref)
        lost += lc
        if bad < 0 and bc >= 0:
            bad = bc
        disp = max(disp, dc)
        out += oc
    return lost, bad, disp, out


@njit(cache=True)
def serial_advance(variant, n_max, half_skin2, disp2, n_out, x, v, omega, radius, mass, inertia, material,
                   pair_table, model, rolling, dt, box_lo, box_len, periodic, start, j_index, hist,
                   touch, f_buf, t_buf, f, t, gravity, wcand, wall_kind, wall_params, wall_tri,
                   wall_active, grid_start, grid_items, wall_material, wkey, whist, used, mb_tri,
                   mb_feat, mb_delta, mb_normal, mb_point, hist_tmp, escaped, x_ref):
    """Up to n_max single-thread steps compiled (no Python between steps); the positions are
    already drifted for the first one. Stops before a step that needs the Python driver (list
    rebuild, particles outside the box) and after a step that produced a non-finite velocity,
    a lost wall contact or an escape. Returns (steps, touching pairs, lost, bad index, escapes,
    disp^2, n outside the box); the last step of a full n_max block is not advanced (state
    synchronized), an interrupted block is. Same arithmetic as one `dem.forces.pair_forces`
    and one `finish_chunk` call per step, so a run split into pieces follows the same
    trajectory. ``variant``: the pair kernel (`dem.forces.pair_variant`; its type selects the
    compiled kernel)."""
    n = x.shape[0]
    row0 = np.int64(0)  # typed int64 as in calls from Python (a literal 0 compiles a variant)
    le = lees_edwards(box_len)
    steps, touching, lost, bad, n_esc = 0, 0, 0, -1, 0
    for k in range(n_max):
        if k > 0 and (n_out > 0 or disp2 > half_skin2):
            break
        touching = pair_chunk(variant, x, v, omega, radius, mass, inertia, material, pair_table, model,
                              rolling, dt, box_len, periodic, start, j_index, hist, touch, row0,
                              n, f_buf[0], t_buf[0])
        adv = k < n_max - 1
        if le and adv:  # the drift below moves to the next step's shift
            advance_shift(box_len, dt)
        lost, bad, disp2, n_out = finish_chunk(
            row0, n, f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia, material, gravity,
            pair_table, model, rolling, dt, wcand, wall_kind, wall_params, wall_tri, wall_active,
            grid_start, grid_items, wall_material, wkey, whist, used, mb_tri, mb_feat, mb_delta,
            mb_normal, mb_point, hist_tmp, escaped, adv, box_lo, box_len, periodic, x_ref)
        steps += 1
        n_esc += count_true(escaped)
        if bad >= 0 or lost > 0 or n_esc > 0:
            break
    return steps, touching, lost, bad, n_esc, disp2, n_out


@njit(cache=True, parallel=True)
def parallel_advance(variant, n_max, half_skin2, disp2, n_out, x, v, omega, radius, mass, inertia,
                     material, pair_table, model, rolling, dt, box_lo, box_len, periodic, start,
                     j_index, hist, touch, chunk_bounds, f_buf, t_buf, f, t, gravity, wcand,
                     wall_kind, wall_params, wall_tri, wall_active, grid_start, grid_items,
                     wall_material, wkey, whist, used, mb_tri, mb_feat, mb_delta, mb_normal,
                     mb_point, hist_tmp, escaped, x_ref):
    """The multi-thread counterpart of `serial_advance`: two parallel regions per step (pair
    chunks into their buffers; then per particle range the force sum, walls, kicks and
    drift), no Python between steps. Pairs in chunk_bounds ranges, particles in used.shape[0]
    equal ranges; same arithmetic as calling `dem.forces.pair_forces` and `finish_chunks`
    once per step. Returns (steps, touching, lost, bad, escapes, disp^2, n outside the box).
    ``variant``: as in `serial_advance`."""
    n = x.shape[0]
    le = lees_edwards(box_len)
    n_pc = chunk_bounds.shape[0] - 1
    n_fc = used.shape[0]
    touching_c = np.zeros(n_pc, np.int64)
    lost_c = np.zeros(n_fc, np.int64)
    bad_c = np.zeros(n_fc, np.int64)
    disp_c = np.zeros(n_fc)
    out_c = np.zeros(n_fc, np.int64)
    steps, touching, lost, bad, n_esc = 0, 0, 0, -1, 0
    for k in range(n_max):
        if k > 0 and (n_out > 0 or disp2 > half_skin2):
            break
        for c in prange(n_pc):
            touching_c[c] = pair_chunk(variant, x, v, omega, radius, mass, inertia, material, pair_table,
                                       model, rolling, dt, box_len, periodic, start, j_index,
                                       hist, touch, chunk_bounds[c], chunk_bounds[c + 1],
                                       f_buf[c], t_buf[c])
        adv = k < n_max - 1
        if le and adv:  # the drift below moves to the next step's shift
            advance_shift(box_len, dt)
        for c in prange(n_fc):
            lost_c[c], bad_c[c], disp_c[c], out_c[c] = finish_chunk(
                (n * c) // n_fc, (n * (c + 1)) // n_fc, f_buf, t_buf, f, t, x, v, omega,
                radius, mass, inertia, material, gravity, pair_table, model, rolling, dt,
                wcand, wall_kind, wall_params, wall_tri, wall_active, grid_start,
                grid_items, wall_material, wkey, whist, used[c], mb_tri[c], mb_feat[c],
                mb_delta[c], mb_normal[c], mb_point[c], hist_tmp[c], escaped, adv, box_lo,
                box_len, periodic, x_ref)
        touching = 0
        for c in range(n_pc):
            touching += touching_c[c]
        lost, bad, disp2, n_out = 0, -1, 0.0, 0
        for c in range(n_fc):
            lost += lost_c[c]
            if bad < 0 and bad_c[c] >= 0:
                bad = bad_c[c]
            disp2 = max(disp2, disp_c[c])
            n_out += out_c[c]
        steps += 1
        n_esc += count_true(escaped)
        if bad >= 0 or lost > 0 or n_esc > 0:
            break
    return steps, touching, lost, bad, n_esc, disp2, n_out

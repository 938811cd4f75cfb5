"""Velocity-Verlet integration of translation and rotation (spheres).

One step of length dt, with f, t the forces/torques at the current positions (``box_len``
arguments are the (N_BOX,) box array of `dem.space`; the drivers advance its Lees–Edwards shift
before each drift):

    v += dt/2 f/m ;  w += dt/2 t/I ;  x += dt v        (`drift_chunk`: first half-kick + drift)
    f, t = forces(x, v, w)                              (dem.forces; gravity is in f)
    v += dt/2 f/m ;  w += dt/2 t/I                      (`kick_chunk`: second half-kick)

Velocity-dependent forces see the half-step velocities, as in LIGGGHTS ``nve/sphere``.
`finish_kernels` fuses, per particle range, the force summation (dem.forces.finish_loop), the
second half-kick and -- inside a multi-step run -- the next step's first half-kick and drift, so
that a step costs two parallel regions. The arithmetic is the same either way, so a run split
into pieces (or restarted) follows the identical trajectory.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

import math

from dem.forces import FASTMATH, finish_loop, pair_kernels, pair_loop, per_model
from dem.space import (BOX_SHEAR_VELOCITY, BOX_SHIFT, BOX_SHIFT_SINCE_BUILD,
                       BOX_STRAIN_SINCE_BUILD, BOX_HALF_CUT, advance_shift, min_image,
                       pair_separation)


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


@njit(cache=True, parallel=True)
def kick_drift(x, v, omega, f, t, mass, inertia, dt, box_lo, box_len, periodic, x_ref, n_chunks):
    """`drift_chunk` over n_chunks particle ranges; returns (max disp^2, n outside the box)."""
    n = x.shape[0]
    disp = np.zeros(n_chunks)
    out = np.zeros(n_chunks, np.int64)
    for c in prange(n_chunks):
        disp[c], out[c] = drift_chunk((n * c) // n_chunks, (n * (c + 1)) // n_chunks, x, v, omega,
                                      f, t, mass, inertia, dt, box_lo, box_len, periodic, x_ref)
    return disp.max() if n_chunks else 0.0, out.sum()


@njit(cache=True, parallel=True)
def kick_drift_le(x, v, omega, f, t, mass, inertia, dt, box_lo, box_len, periodic, x_ref, n_chunks):
    """`drift_chunk_le` over n_chunks particle ranges; returns (max disp^2, n outside the box)."""
    n = x.shape[0]
    disp = np.zeros(n_chunks)
    out = np.zeros(n_chunks, np.int64)
    for c in prange(n_chunks):
        disp[c], out[c] = drift_chunk_le((n * c) // n_chunks, (n * (c + 1)) // n_chunks, x, v, omega,
                                      f, t, mass, inertia, dt, box_lo, box_len, periodic, x_ref)
    return disp.max() if n_chunks else 0.0, out.sum()


@njit(cache=True, inline="always")
def finish_step_loop(lo, hi, f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia, material,
                     gravity, pair_table, model, rolling, dt, wcand, walls, wkey, whist, used, mb,
                     hist_tmp, escaped, advance, drift, le=False):
    """Forces, second half-kick and (if advance) the next first half-kick + drift of [lo, hi).
    Returns (lost wall contacts, first non-finite index or -1, max disp^2, n outside the box).
    Inlined: callers pass the model codes as compile-time constants. ``walls`` and ``mb`` as in
    `dem.forces.finish_loop`; ``drift`` = (box_lo, box_len, periodic, x_ref)."""
    box_lo, box_len, periodic, x_ref = drift
    lost, bad, disp, out = 0, -1, 0.0, 0
    for b in range(lo, hi, 64):  # blocks of particles stay in cache across the three passes
        e = min(b + 64, hi)
        lost += finish_loop(b, e, f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia,
                            material, gravity, pair_table, model, rolling, dt, wcand, walls, wkey,
                            whist, used, mb, hist_tmp, escaped)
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


def _make_finish_kernels(model_code, rolling_code, le_code=0):
    """`finish_step_loop` specialized for one (contact, rolling) model pair through closure
    constants (cacheable), and its parallel wrapper over n_chunks = used.shape[0] equal
    particle ranges. The ``model``, ``rolling`` arguments are kept for a uniform signature and
    ignored. (kick_chunk stays a strict-math call inside: it tests finiteness.) ``le_code``:
    Lees–Edwards drift (`drift_chunk_le`)."""
    le_code = bool(le_code)

    @njit(cache=True, fastmath=FASTMATH)
    def finish_chunk(lo, hi, f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia, material,
                     gravity, pair_table, model, rolling, dt, wcand, wall_kind, wall_params,
                     wall_tri, wall_active, grid_start, grid_items, wall_material, wkey, whist,
                     used, mb_tri, mb_feat, mb_delta, mb_normal, mb_point, hist_tmp, escaped,
                     advance, box_lo, box_len, periodic, x_ref):
        return finish_step_loop(lo, hi, f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia,
                                material, gravity, pair_table, model_code, rolling_code, dt, wcand,
                                (wall_kind, wall_params, wall_tri, wall_active, grid_start,
                                 grid_items, wall_material), wkey, whist, used,
                                (mb_tri, mb_feat, mb_delta, mb_normal, mb_point), hist_tmp,
                                escaped, advance, (box_lo, box_len, periodic, x_ref), le_code)

    @njit(cache=False, parallel=True)
    def finish_parallel(f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia, material, gravity,
                        pair_table, model, rolling, dt, wcand, wall_kind, wall_params, wall_tri,
                        wall_active, grid_start, grid_items, wall_material, wkey, whist, used,
                        mb_tri, mb_feat, mb_delta, mb_normal, mb_point, hist_tmp, escaped, advance,
                        box_lo, box_len, periodic, x_ref):
        n = x.shape[0]
        n_chunks = used.shape[0]
        lost = np.zeros(n_chunks, np.int64)
        bad = np.zeros(n_chunks, np.int64)
        disp = np.zeros(n_chunks)
        out = np.zeros(n_chunks, np.int64)
        for c in prange(n_chunks):
            lost[c], bad[c], disp[c], out[c] = finish_chunk(
                (n * c) // n_chunks, (n * (c + 1)) // n_chunks, f_buf, t_buf, f, t, x, v, omega,
                radius, mass, inertia, material, gravity, pair_table, model, rolling, dt, wcand,
                wall_kind, wall_params, wall_tri, wall_active, grid_start, grid_items,
                wall_material, wkey, whist, used[c], mb_tri[c], mb_feat[c], mb_delta[c],
                mb_normal[c], mb_point[c], hist_tmp[c], escaped, advance, box_lo, box_len,
                periodic, x_ref)
        first_bad = -1
        for c in range(n_chunks):
            if bad[c] >= 0:
                first_bad = bad[c]
                break
        return lost.sum(), first_bad, disp.max(), out.sum()

    return finish_chunk, finish_parallel


finish_kernels = per_model(_make_finish_kernels)
"""(serial chunk kernel, parallel wrapper) of the per-particle finish pass for the model
    codes (built once per process)."""


def _make_serial_driver(model_code, rolling_code, le_code=0):
    """A compiled multi-step loop for single-thread runs (no Python between steps), specialized
    for one (contact, rolling) model pair and Lees–Edwards flag through closure constants
    (cacheable)."""
    le_code = bool(le_code)

    @njit(cache=True, fastmath=FASTMATH)
    def advance(n_max, half_skin2, disp2, n_out, x, v, omega, radius, mass, inertia, material,
                pair_table, model, rolling, dt, box_lo, box_len, periodic, start, j_index, hist,
                touch, f_buf, t_buf, f, t, gravity, wcand, wall_kind, wall_params, wall_tri,
                wall_active, grid_start, grid_items, wall_material, wkey, whist, used, mb_tri,
                mb_feat, mb_delta, mb_normal, mb_point, hist_tmp, escaped, x_ref):
        """Up to n_max steps. The positions are already drifted for the first one. Stops before
        a step that needs the Python driver (list rebuild, particles outside the box) and after a step
        that produced a non-finite velocity, a lost wall contact or an escape. Returns (steps,
        touching pairs, lost, bad index, escapes, disp^2, n outside the box); the last step of a full
        n_max block is not advanced (state synchronized), an interrupted block is."""
        n = x.shape[0]
        steps, touching, lost, bad, n_esc = 0, 0, 0, -1, 0
        for k in range(n_max):
            if k > 0 and (n_out > 0 or disp2 > half_skin2):
                break
            touching = pair_loop(model_code, rolling_code, x, v, omega, radius, mass, inertia,
                                 material, pair_table, dt, box_len, periodic, start, j_index, hist,
                                 touch, 0, n, f_buf[0], t_buf[0], le_code)
            if le_code and k < n_max - 1:  # the drift below moves to the next step's shift
                advance_shift(box_len, dt)
            lost, bad, disp2, n_out = finish_step_loop(
                0, n, f_buf, t_buf, f, t, x, v, omega, radius, mass, inertia, material, gravity,
                pair_table, model_code, rolling_code, dt, wcand,
                (wall_kind, wall_params, wall_tri, wall_active, grid_start, grid_items,
                 wall_material), wkey, whist, used, (mb_tri, mb_feat, mb_delta, mb_normal, mb_point),
                hist_tmp, escaped, k < n_max - 1, (box_lo, box_len, periodic, x_ref), le_code)
            steps += 1
            n_esc += count_true(escaped)
            if bad >= 0 or lost > 0 or n_esc > 0:
                break
        return steps, touching, lost, bad, n_esc, disp2, n_out

    return advance


serial_driver = per_model(_make_serial_driver)
"""The compiled multi-step loop for one (contact, rolling) model pair."""


def _make_parallel_driver(model_code, rolling_code, le_code=0):
    """The multi-thread counterpart of `_make_serial_driver`: the whole step loop compiled, two
    parallel regions per step (pair chunks into their buffers; then per particle range the force
    sum, walls, kicks and drift), no Python between steps. Same arithmetic as calling
    `dem.forces.pair_forces` and the `finish_kernels` pass once per step. A closure over the chunk
    kernel's dispatcher cannot be cached: compiled once per process."""
    pair_chunk = pair_kernels(model_code, rolling_code, le_code)[0]
    finish_chunk = finish_kernels(model_code, rolling_code, le_code)[0]
    le_code = bool(le_code)

    @njit(cache=False, parallel=True)
    def advance(n_max, half_skin2, disp2, n_out, x, v, omega, radius, mass, inertia, material,
                pair_table, model, rolling, dt, box_lo, box_len, periodic, start, j_index, hist,
                touch, chunk_bounds, f_buf, t_buf, f, t, gravity, wcand, wall_kind, wall_params,
                wall_tri, wall_active, grid_start, grid_items, wall_material, wkey, whist, used,
                mb_tri, mb_feat, mb_delta, mb_normal, mb_point, hist_tmp, escaped, x_ref):
        """As the serial driver; pairs in chunk_bounds ranges, particles in used.shape[0]
        equal ranges. Returns (steps, touching, lost, bad, escapes, disp^2, n outside the box)."""
        n = x.shape[0]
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
                touching_c[c] = pair_chunk(x, v, omega, radius, mass, inertia, material,
                                           pair_table, dt, box_len, periodic, start, j_index,
                                           hist, touch, chunk_bounds[c], chunk_bounds[c + 1],
                                           f_buf[c], t_buf[c])
            adv = k < n_max - 1
            if le_code and adv:  # the drift below moves to the next step's shift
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

    return advance


parallel_driver = per_model(_make_parallel_driver)
"""The compiled multi-thread step loop for one (contact, rolling) model pair."""

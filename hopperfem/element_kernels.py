"""Compiled (numba) element loops of the steady-flow assembly (dilatant: :func:`dilatant_blocks`).

The vector P2 basis function ``(k, a)`` (local index ``2k + a``) is the scalar P2 function
``N_k`` times the unit vector ``e_a``; in the layout of :mod:`hopperfem.kinematics`
(``xx, zz, tt, xz``) its strain rate has ``xx = δ_a0 ∂_x N_k``, ``zz = δ_a1 ∂_z N_k``,
``tt = δ_a0 hoop_k`` (``N_k / r`` when axisymmetric, else 0) and ``xz = (δ_a0 ∂_z N_k +
δ_a1 ∂_x N_k) / 2``. The kernels evaluate, per element and quadrature point,

    D(phi_i):D(phi_j)        (k, a), (l, b):  δ_ab ∇N_k·∇N_l / 2 + ∂_b N_k ∂_a N_l / 2
                                              + δ_a0 δ_b0 hoop_k hoop_l
    s_i = D(phi_i):D(u)      (k, 0): ∂_x N_k D_xx + ∂_z N_k D_xz + hoop_k D_tt
                             (k, 1): ∂_x N_k D_xz + ∂_z N_k D_zz
    rho (u·∇)phi_j·phi_i     δ_ab N_k (u·∇N_l);  Newton adds N_k N_l ∂_b u_a

in one pass without temporaries (the Jacobian kernel with ``fastmath``: reassociated sums, 2.4x
faster on the 100k-unknown wedge; the residual kernel without it); :class:`hopperfem.forms.VectorizedAssembler` calls them and a
test compares its matrices with ``skfem.asm`` of the readable forms.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=True)
def velocity_blocks(N, dN, hoop, psi, strain, value, grad, w_visc, w_rate, w_press, w_inertia,
                    coupling, newton, inertia, K, C):
    """Fill ``K (ne, 12, 12)`` = ∂R_u/∂u and ``C (ne, 12, 3)`` = ∂R_u/∂p per element.

    N, hoop (ne, 6, nq); dN (ne, 6, 2, nq); psi (ne, 3, nq); strain (4, ne, nq) the rate in
    Mandel components; value (2, ne, nq); grad (2, 2, ne, nq) with grad[a, b] = ∂u_a/∂x_b;
    weights (ne, nq): w_visc = 2 eta dx, w_rate = 8 d eta/d gamma_sq dx, w_press = 2 d eta/dp dx,
    w_inertia = rho inertia dx; coupling (ne, 12, 3) the constant -∫ psi div phi w dx.
    """
    ne, n6, nq = N.shape
    n_p = psi.shape[1]
    half_sqrt2 = 1.0 / np.sqrt(2.0)
    k_loc = np.empty((2 * n6, 2 * n6))
    c_loc = np.empty((2 * n6, n_p))
    gx, gz, hp, nv = np.empty(n6), np.empty(n6), np.empty(n6), np.empty(n6)
    s0, s1, ugn = np.empty(n6), np.empty(n6), np.empty(n6)
    for e in range(ne):
        k_loc[:, :] = 0.0
        for i in range(2 * n6):
            for m in range(n_p):
                c_loc[i, m] = coupling[e, i, m]
        for q in range(nq):
            wv = w_visc[e, q]
            wg = w_rate[e, q] if newton else 0.0
            wi = w_inertia[e, q] if inertia else 0.0
            dxx, dzz, dtt = strain[0, e, q], strain[1, e, q], strain[2, e, q]
            dxz = strain[3, e, q] * half_sqrt2
            ux, uz = value[0, e, q], value[1, e, q]
            g00 = g01 = g10 = g11 = 0.0
            if newton and inertia:
                g00, g01 = grad[0, 0, e, q], grad[0, 1, e, q]
                g10, g11 = grad[1, 0, e, q], grad[1, 1, e, q]
            for k in range(n6):
                gx[k], gz[k], hp[k], nv[k] = dN[e, k, 0, q], dN[e, k, 1, q], hoop[e, k, q], N[e, k, q]
                s0[k] = gx[k] * dxx + gz[k] * dxz + hp[k] * dtt
                s1[k] = gx[k] * dxz + gz[k] * dzz
                ugn[k] = ux * gx[k] + uz * gz[k]
            for k in range(n6):
                vgx, vgz, vh = wv * gx[k], wv * gz[k], wv * hp[k]
                gs0, gs1, wn = wg * s0[k], wg * s1[k], wi * nv[k]
                for l in range(n6):
                    half_gg = 0.5 * (vgx * gx[l] + vgz * gz[l])
                    a = wn * ugn[l]
                    b = wn * nv[l]
                    k_loc[2 * k, 2 * l] += (half_gg + 0.5 * vgx * gx[l] + vh * hp[l]
                                            + gs0 * s0[l] + a + b * g00)
                    k_loc[2 * k, 2 * l + 1] += 0.5 * vgz * gx[l] + gs0 * s1[l] + b * g01
                    k_loc[2 * k + 1, 2 * l] += 0.5 * vgx * gz[l] + gs1 * s0[l] + b * g10
                    k_loc[2 * k + 1, 2 * l + 1] += (half_gg + 0.5 * vgz * gz[l] + gs1 * s1[l]
                                                    + a + b * g11)
            if newton:
                wp = w_press[e, q]
                for k in range(n6):
                    for m in range(n_p):
                        pm = wp * psi[e, m, q]
                        c_loc[2 * k, m] += pm * s0[k]
                        c_loc[2 * k + 1, m] += pm * s1[k]
        for i in range(2 * n6):
            for j in range(2 * n6):
                K[e, i, j] = k_loc[i, j]
            for m in range(n_p):
                C[e, i, m] = c_loc[i, m]


@njit(cache=True)
def momentum_cells(N, dN, hoop, strain, w_visc, p_dx, force, out):
    """Fill ``out (ne, 6, 2)``: ``∫ [(2 eta D - p I):D(phi_(k,a)) + f·phi_(k,a)] w dx`` per element,
    ``w_visc = 2 eta dx``, ``p_dx = p dx``, ``force (2, ne, nq)`` the body force density times dx."""
    ne, n6, nq = N.shape
    half_sqrt2 = 1.0 / np.sqrt(2.0)
    for e in range(ne):
        for k in range(n6):
            out[e, k, 0] = 0.0
            out[e, k, 1] = 0.0
        for q in range(nq):
            wv, pq = w_visc[e, q], p_dx[e, q]
            sxx = wv * strain[0, e, q] - pq
            szz = wv * strain[1, e, q] - pq
            stt = wv * strain[2, e, q] - pq
            sxz = wv * strain[3, e, q] * half_sqrt2
            f0, f1 = force[0, e, q], force[1, e, q]
            for k in range(n6):
                gx, gz, nk = dN[e, k, 0, q], dN[e, k, 1, q], N[e, k, q]
                out[e, k, 0] += nk * f0 + gx * sxx + gz * sxz + hoop[e, k, q] * stt
                out[e, k, 1] += nk * f1 + gx * sxz + gz * szz


@njit(cache=True)
def scatter_add(position, weight, values, out):
    """``out[position[k]] += weight[k] * values[k]`` for every ``k`` in order (the reduced
    Jacobian's data from flattened element blocks; ``np.bincount`` with weights without its
    temporaries)."""
    for k in range(position.size):
        out[position[k]] += weight[k] * values[k]


@njit(cache=True, fastmath=True)
def dilatant_blocks(phi, grads, strain, dev, div, psi, psi_grad, value, grad, dev_u, divu, accel,
                    w_visc, w_bulk, w_inertia, w_rho, w_rate, w_rho_g, w_press, w_rho_p, w_bulk_g,
                    w_bulk_p, dx, newton, inertia, bulk, K, C, PU, PP):
    """Fill the element blocks of the Jacobian of a dilatant law (generic vector basis):
    ``K (ne, nb, nb)`` = ∂R_u/∂u, ``C (ne, nb, 3)`` = ∂R_u/∂p, ``PU (ne, 3, nb)`` = ∂R_p/∂u and,
    for Newton, ``PP (ne, 3, 3)`` = ∂R_p/∂p (the terms of
    :meth:`hopperfem.forms.VectorizedAssembler.dilatant_element_matrices`).

    Basis data (element-major, Mandel strain components): phi (ne, nb, 2, nq), grads
    (ne, nb, 2, 2, nq) with grads[., j, a, b] = ∂phi_ja/∂x_b, strain and its deviator dev
    (ne, nb, 4, nq), div (ne, nb, nq), psi (ne, 3, nq), psi_grad (ne, 3, 2, nq). Fields: value
    (2, ne, nq), grad (2, 2, ne, nq), dev_u = D'(u) (4, ne, nq), divu (ne, nq), accel = inertia
    (u·∇)u - g (2, ne, nq). Weights (ne, nq): w_visc = 2 eta dx, w_bulk = zeta dx, w_inertia =
    rho inertia dx, w_rho = rho dx, w_rate = 8 d eta/d gamma_sq dx, w_rho_g = 4 d rho/d gamma_sq
    dx, w_press = 2 d eta/dp dx, w_rho_p = d rho/dp dx, w_bulk_g = 4 d zeta/d gamma_sq dx,
    w_bulk_p = d zeta/dp dx, dx. With ``s_j = D(phi_j):D'(u)``, ``a_j = phi_j·accel``:
    K_ij = w_visc D'_i:D'_j + w_bulk div_i div_j + w_inertia phi_i·((u·∇)phi_j [+ (phi_j·∇)u])
    [+ (w_rate s_i + w_rho_g a_i + w_bulk_g divu div_i) s_j], C_im = psi_m (-dx div_i [+ w_press
    s_i + w_rho_p a_i + w_bulk_p divu div_i]), PU_mj = w_rho ∇psi_m·phi_j [+ w_rho_g (u·∇psi_m)
    s_j], PP_ml = w_rho_p (u·∇psi_m) psi_l; [...] Newton only.
    """
    ne, nb, nc, nq = strain.shape
    n_p = psi.shape[1]
    s = np.zeros(nb)
    av = np.zeros(nb)
    conv = np.zeros((nb, 2))
    left = np.zeros(nb)
    cvec = np.zeros(nb)
    ugq = np.zeros(n_p)
    for e in range(ne):
        for i in range(nb):
            for j in range(nb):
                K[e, i, j] = 0.0
            for m in range(n_p):
                C[e, i, m] = 0.0
        for m in range(n_p):
            for j in range(nb):
                PU[e, m, j] = 0.0
            if newton:
                for l in range(n_p):
                    PP[e, m, l] = 0.0
        for q in range(nq):
            wv = w_visc[e, q]
            wb = w_bulk[e, q] if bulk else 0.0
            wi = w_inertia[e, q] if inertia else 0.0
            wr = w_rho[e, q]
            d = dx[e, q]
            ux, uz = value[0, e, q], value[1, e, q]
            for j in range(nb):
                if inertia:
                    c0 = grads[e, j, 0, 0, q] * ux + grads[e, j, 0, 1, q] * uz
                    c1 = grads[e, j, 1, 0, q] * ux + grads[e, j, 1, 1, q] * uz
                    if newton:
                        c0 += phi[e, j, 0, q] * grad[0, 0, e, q] + phi[e, j, 1, q] * grad[0, 1, e, q]
                        c1 += phi[e, j, 0, q] * grad[1, 0, e, q] + phi[e, j, 1, q] * grad[1, 1, e, q]
                    conv[j, 0] = c0
                    conv[j, 1] = c1
                if newton:
                    acc = 0.0
                    for c in range(nc):
                        acc += strain[e, j, c, q] * dev_u[c, e, q]
                    s[j] = acc
                    av[j] = phi[e, j, 0, q] * accel[0, e, q] + phi[e, j, 1, q] * accel[1, e, q]
            if newton:
                wg, wrg, wp, wrp = w_rate[e, q], w_rho_g[e, q], w_press[e, q], w_rho_p[e, q]
                wbg = w_bulk_g[e, q] if bulk else 0.0
                wbp = w_bulk_p[e, q] if bulk else 0.0
                dvu = divu[e, q]
                for i in range(nb):
                    left[i] = wg * s[i] + wrg * av[i] + wbg * dvu * div[e, i, q]
                    cvec[i] = -d * div[e, i, q] + wp * s[i] + wrp * av[i] + wbp * dvu * div[e, i, q]
                for m in range(n_p):
                    ugq[m] = psi_grad[e, m, 0, q] * ux + psi_grad[e, m, 1, q] * uz
            else:
                for i in range(nb):
                    cvec[i] = -d * div[e, i, q]
            for i in range(nb):
                a0, a1, a2, a3 = wv * dev[e, i, 0, q], wv * dev[e, i, 1, q], wv * dev[e, i, 2, q], wv * dev[e, i, 3, q]
                bi = wb * div[e, i, q]
                p0, p1 = wi * phi[e, i, 0, q], wi * phi[e, i, 1, q]
                li = left[i] if newton else 0.0
                for j in range(nb):
                    v = (a0 * dev[e, j, 0, q] + a1 * dev[e, j, 1, q] + a2 * dev[e, j, 2, q]
                         + a3 * dev[e, j, 3, q])
                    if bulk:
                        v += bi * div[e, j, q]
                    if inertia:
                        v += p0 * conv[j, 0] + p1 * conv[j, 1]
                    if newton:
                        v += li * s[j]
                    K[e, i, j] += v
                for m in range(n_p):
                    C[e, i, m] += cvec[i] * psi[e, m, q]
            for m in range(n_p):
                g0, g1 = wr * psi_grad[e, m, 0, q], wr * psi_grad[e, m, 1, q]
                um = ugq[m] * wrg if newton else 0.0
                for j in range(nb):
                    v = g0 * phi[e, j, 0, q] + g1 * phi[e, j, 1, q]
                    if newton:
                        v += um * s[j]
                    PU[e, m, j] += v
                if newton:
                    for l in range(n_p):
                        PP[e, m, l] += ugq[m] * wrp * psi[e, l, q]

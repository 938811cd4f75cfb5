"""Pressure-gradient jump stabilization of the dilatant continuity equation.

With a pressure-dependent density the continuity equation ``div(rho u) = 0`` carries the
advective pressure term ``(d rho / d p) u·grad p``. Where it outweighs the pressure control of
the Taylor–Hood pair (near the outlet of a hopper, where the pressure is small and
``d rho / d p`` large, and more so on finer meshes) the Galerkin P1 pressure oscillates from
element to element and Newton stalls along the dilatancy path (docs/flow.md). The continuous
interior penalty of Burman & Hansbo (2004, CMAME 193:1437) damps those oscillations and
vanishes for any pressure whose gradient is continuous:

    s(p, q) = c  sum over interior edges e of  h_e^2 |e| w_e [d p / d n]_e [d q / d n]_e

with ``[.]`` the jump of the (elementwise constant) normal derivative of the P1 fields across
the edge, ``h_e = |e|`` and ``w_e`` the axisymmetric weight ``r`` at the edge midpoint (1 in
plane strain). The continuity residual becomes ``R_p - s(p, .)`` (the sign of a physical
compressibility: :mod:`hopperfem.flow`). The coefficient ``c`` [s/m] is

    c = gamma |Phi'(0)| / (phi_max sqrt(g d))

the density's pressure sensitivity at the confinement of one grain layer
(``rho_s |Phi'(0)| / (rho_s phi_max g d)``) times the free-fall speed over a grain
``sqrt(g d)``: a constant of the law, so the stabilized equations stay smooth and Newton's
Jacobian exact, with ``gamma`` = ``SolverOptions.pressure_jump_stabilization``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp


def p1_gradients(mesh) -> np.ndarray:
    """(ne, 3, 2): the constant gradients of the three P1 hat functions of every triangle."""
    p, t = mesh.p, mesh.t
    x0 = p[:, t[0]]
    jac = np.stack([p[:, t[1]] - x0, p[:, t[2]] - x0], axis=-1).transpose(1, 0, 2)  # (ne, 2, 2)
    reference = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
    return np.einsum("kj,eji->eki", reference, np.linalg.inv(jac))


def gradient_jump_matrix(mesh, axisymmetric: bool) -> sp.csr_matrix:
    """The matrix of ``sum_e h_e^2 |e| w_e [d p/d n][d q/d n]`` on the P1 vertex values
    (symmetric, positive semi-definite, zero on every globally linear field) [m in plane
    strain, m^2 axisymmetric]."""
    p, t = mesh.p, mesh.t
    grads = p1_gradients(mesh)
    inner = np.flatnonzero(mesh.f2t[1] >= 0)
    a, b = mesh.facets[0, inner], mesh.facets[1, inner]
    tangent = p[:, b] - p[:, a]
    length = np.linalg.norm(tangent, axis=0)
    normal = np.array([tangent[1], -tangent[0]]) / length
    weight = length**3 * (0.5 * (p[0, a] + p[0, b]) if axisymmetric else 1.0)
    left, right = mesh.f2t[0, inner], mesh.f2t[1, inner]
    jump = np.concatenate([np.einsum("eki,ie->ek", grads[left], normal),
                           -np.einsum("eki,ie->ek", grads[right], normal)], axis=1)  # (m, 6)
    nodes = np.concatenate([t[:, left].T, t[:, right].T], axis=1)
    rows = np.repeat(nodes, 6, axis=1).ravel()
    cols = np.tile(nodes, (1, 6)).ravel()
    values = (weight[:, None, None] * jump[:, :, None] * jump[:, None, :]).ravel()
    n = p.shape[1]
    return sp.csr_matrix((values, (rows, cols)), shape=(n, n))


def stabilization_coefficient(material, gamma: float, gravity: float) -> float:
    """``c = gamma |Phi'(0)| / (phi_max sqrt(g d))`` [s/m] of a dilatant law (module docstring):
    a :class:`hopperfem.material.MuPhiI`, or a law wrapping one as its ``law``
    (:class:`hopperfem.fluidity.NonlocalMuPhiI`)."""
    law = getattr(material, "law", material)
    slope = abs(float(law._phi_slope(np.array(0.0))))
    return gamma * slope / (law.phi_max * math.sqrt(gravity * law.grain_diameter))


def offset_entries(matrix, offset: int) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, cols)`` of the stored entries of ``matrix`` shifted by ``offset`` (the pressure
    block's place in the full numbering): the sparsity the steady driver reserves for it."""
    coo = matrix.tocoo()
    return coo.row.astype(np.int64) + offset, coo.col.astype(np.int64) + offset

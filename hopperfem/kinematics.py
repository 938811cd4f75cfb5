"""Kinematics of the 2D continuum solvers: the one strain-vector layout, the strain operator
with the axisymmetric hoop term, and ``sigma = -p I + 2 eta D``.

Coordinates are ``(x, z)`` (plane strain, per unit depth) or ``(r, z)`` (axisymmetric, no swirl).
A symmetric tensor is stored as a 4-vector of its tensor components in the order

    (xx, zz, tt, xz)        indices XX, ZZ, TT, XZ

where ``tt`` is the out-of-plane component: the hoop component ``u_r / r`` when axisymmetric,
0 in plane strain (which still carries a ``sigma_tt`` stress). The double contraction
``A:B = sum_k CONTRACTION_WEIGHT[k] A_k B_k`` counts the shear component twice;
multiplying by ``TO_MANDEL`` gives the orthonormal (Mandel) components, in which ``A:B`` is a
plain dot product (the vectorized assembler stores strains that way).

Every solver (steady flow, static fill, transient discharge), the elastic–plastic return
mapping and the post-processing use this layout.
"""

from __future__ import annotations

import math

import numpy as np

XX, ZZ, TT, XZ = 0, 1, 2, 3
"""Positions of the components in a strain or stress 4-vector."""

IDENTITY = np.array([1.0, 1.0, 1.0, 0.0])
"""The unit tensor as a 4-vector."""

CONTRACTION_WEIGHT = np.array([1.0, 1.0, 1.0, 2.0])
"""``A:B = sum_k CONTRACTION_WEIGHT[k] A_k B_k``."""

TO_MANDEL = np.array([1.0, 1.0, 1.0, math.sqrt(2.0)])
"""Tensor components times ``TO_MANDEL`` are orthonormal (Mandel) components."""


def _column(vector, like):
    return np.asarray(vector).reshape((4,) + (1,) * (np.ndim(like) - 1))


def strain(grad, value, x, axisymmetric: bool) -> np.ndarray:
    """``D = sym grad u`` (4, ...) from ``grad[i, j] = du_i / dx_j`` (2, 2, ...), the values
    ``value[i] = u_i`` (2, ...) and the coordinates ``x`` (2, ...) [m]; the ``tt`` component is
    ``u_r / r`` when ``axisymmetric``, else 0. Works on fields, basis functions and their arrays
    alike (a displacement gives the strain, a velocity the strain rate [1/s])."""
    g00, g11 = np.asarray(grad[0][0]), np.asarray(grad[1][1])
    shear = 0.5 * (np.asarray(grad[0][1]) + np.asarray(grad[1][0]))
    u_r = np.asarray(value[0])
    hoop = u_r / np.asarray(x[0]) if axisymmetric else np.zeros(np.broadcast(u_r, g00).shape)
    return np.stack(np.broadcast_arrays(g00, g11, hoop, shear))


def ddot(a, b) -> np.ndarray:
    """``A:B`` of two 4-vectors (4, ...) of symmetric tensors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + 2.0 * a[3] * b[3]


def trace(a) -> np.ndarray:
    """``tr A``; for a strain rate, ``div u`` (with ``u_r / r`` when axisymmetric)."""
    return a[0] + a[1] + a[2]


def deviator(a) -> np.ndarray:
    """``A - tr(A) / 3 I`` (4, ...)."""
    return a - trace(a) / 3.0 * _column(IDENTITY, a)


def shear_rate_squared(d) -> np.ndarray:
    """``|gamma_dot|^2 = 2 D:D`` [1/s^2] (equals ``(du/dy)^2`` in simple shear)."""
    return 2.0 * ddot(d, d)


def stress(d, p, eta) -> np.ndarray:
    """``sigma = -p I + 2 eta D`` (4, ...) [Pa], tension positive; ``p`` [Pa] compression
    positive, ``eta`` [Pa s], both broadcast against ``d[0]``."""
    d = np.asarray(d)
    return -np.asarray(p) * _column(IDENTITY, d) + 2.0 * np.asarray(eta) * d


def traction(s, n) -> np.ndarray:
    """``sigma·n`` (2, ...) of a stress 4-vector ``s`` and in-plane normals ``n`` (2, ...)."""
    return np.array([s[XX] * n[0] + s[XZ] * n[1], s[XZ] * n[0] + s[ZZ] * n[1]])


def weight(x, axisymmetric: bool):
    """Integration weight per radian: ``r = x[0]`` when axisymmetric, else 1 (per unit depth)."""
    return x[0] if axisymmetric else 1.0 + 0.0 * x[0]

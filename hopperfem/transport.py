"""Semi-Lagrangian transport of quadrature-point fields and the objective (Jaumann) rotation,
used by the transient solver (:mod:`hopperfem.transient`) to carry the stress history with the
material on the fixed mesh."""

from __future__ import annotations

import numpy as np


def jaumann_rotate(tensor, theta):
    """Q T Q^T of 4-vectors (xx, zz, tt, xz) by the in-plane rotation angle theta (ne, nq)."""
    c, s = np.cos(theta), np.sin(theta)
    xx, zz, tt, xz = tensor
    # Q = [[c, s], [-s, c]]
    n_xx = c * c * xx + 2 * c * s * xz + s * s * zz
    n_zz = s * s * xx - 2 * c * s * xz + c * c * zz
    n_xz = -c * s * xx + (c * c - s * s) * xz + c * s * zz
    return np.array([n_xx, n_zz, tt, n_xz])


class SemiLagrangianTransport:
    """Element-local linear fits of quadrature values, evaluated at departure points."""

    def __init__(self, mesh, basis):
        from scipy.spatial import cKDTree

        X, W = basis.X, basis.W  # reference quadrature points (2, nq), weights (nq,)
        lam = np.array([1.0 - X[0] - X[1], X[0], X[1]])  # (3, nq) barycentric coordinates
        self.lam = lam
        self.fit = np.linalg.solve((lam * W) @ lam.T, lam * W)  # (3, nq)
        p, t = mesh.p, mesh.t
        self.origin = p[:, t[0]]
        J = np.array([p[:, t[1]] - p[:, t[0]], p[:, t[2]] - p[:, t[0]]]).transpose(1, 0, 2)  # (2,2,ne)
        det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
        self.inv = np.array([[J[1, 1], -J[0, 1]], [-J[1, 0], J[0, 0]]]) / det
        self.tree = cKDTree(p[:, t].mean(axis=1).T)
        self.k = min(8, t.shape[1])

    def locate(self, points):
        """(element, barycentric (3, n), found) of points (2, n)."""
        _, cand = self.tree.query(points.T, self.k)
        cand = cand.reshape(points.shape[1], self.k)
        d = points[:, :, None] - self.origin[:, cand]  # (2, n, k)
        l1 = self.inv[0, 0][cand] * d[0] + self.inv[0, 1][cand] * d[1]
        l2 = self.inv[1, 0][cand] * d[0] + self.inv[1, 1][cand] * d[1]
        l0 = 1.0 - l1 - l2
        inside = (l0 >= -1e-10) & (l1 >= -1e-10) & (l2 >= -1e-10)
        found = inside.any(axis=1)
        pick = np.argmax(inside, axis=1)
        rows = np.arange(points.shape[1])
        elem = cand[rows, pick]
        lam = np.array([l0[rows, pick], l1[rows, pick], l2[rows, pick]])
        return elem, lam, found

    def __call__(self, fields, departure):
        """fields (m, ne, nq) at the quadrature points, departure points (2, ne, nq)."""
        m, ne, nq = fields.shape
        coeff = np.einsum("men,kn->mek", fields, self.fit)  # (m, ne, 3)
        own = np.einsum("mek,kn->men", coeff, self.lam)
        elem, lam, found = self.locate(departure.reshape(2, -1))
        at_departure = np.einsum("mpk,kp->mp", coeff[:, elem, :], lam).reshape(m, ne, nq)
        found = found.reshape(ne, nq)
        if not found.all():  # outside (inflow): the own element's fit at the nearest point in it
            e_own = np.broadcast_to(np.arange(ne)[:, None], (ne, nq))[~found]
            d = departure[:, ~found] - self.origin[:, e_own]
            l1 = self.inv[0, 0][e_own] * d[0] + self.inv[0, 1][e_own] * d[1]
            l2 = self.inv[1, 0][e_own] * d[0] + self.inv[1, 1][e_own] * d[1]
            lam_c = np.maximum(np.array([1.0 - l1 - l2, l1, l2]), 0.0)
            lam_c /= lam_c.sum(axis=0)
            at_departure[:, ~found] = np.einsum("mpk,kp->mp", coeff[:, e_own, :], lam_c)
        return fields + at_departure - own


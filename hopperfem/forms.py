"""Weak forms of steady incompressible viscoplastic flow, plane strain and axisymmetric.

Unknowns: velocity ``u`` (vector P2) and pressure ``p`` (P1), Taylor–Hood. With the weight
``w = 1`` (plane, per unit depth) or ``w = r`` (axisymmetric, per radian; coordinates (r, z)),
the momentum and continuity residuals are

    R_u(v) = ∫ [ rho (u·∇)u·v + 2 eta(|gamma_dot|^2, p) D(u):D(v) - p div v - rho g·v ] w dx
             + ∫_wall mu_w p+ u_t / sqrt(u_t^2 + eps_u^2) v_t w ds  - ∫_natural t·v w ds
    R_p(q) = -∫ q div u w dx

Axisymmetric: ``D`` has the hoop component ``D_tt = u_r / r`` and ``div u = ∂u_r/∂r + u_r/r +
∂u_z/∂z``; ``|gamma_dot|^2 = 2 D:D`` includes it. No swirl. The Coulomb wall friction uses the
pressure as the compressive normal stress (``sigma_n ≈ -p``, exact where ``D_nn = 0``).

Dilatant laws (:func:`hopperfem.material.is_dilatant`, e.g. ``MuPhiI``): the density
``rho(|gamma_dot'|^2, p)`` is a field at the quadrature points, the viscous stress is
``2 eta D' + zeta (tr D) I`` with ``D' = D - (tr D / 3) I`` (hoop component included in the
trace) and the law's bulk viscosity ``zeta``, the rate is ``|gamma_dot'|^2 = 2 D':D'``, and
continuity is mass conservation, integrated by parts so that no derivative of ``rho`` is needed:

    R_u(v) = ∫ [ rho (u·∇)u·v + 2 eta D'(u):D(v) + (zeta div u - p) div v - rho g·v ] w dx + ...
    R_p(q) = ∫ rho u·∇q w dx - ∫_∂Ω q rho u·n w ds  (= -∫ q div(rho u) w dx)

(the weight ``w = r`` turns ``div(rho u)`` into its axisymmetric form). With ``q = 1`` the
discrete outflow ``∫_∂Ω rho u·n w ds`` vanishes exactly: the discharge with the local density
through the outlet equals the inflow.

Strain rates are 4-vectors in the one layout of :mod:`hopperfem.kinematics` (``xx, zz, tt,
xz``; ``tt`` the hoop component, 0 in plane strain); ``D:E`` is ``kinematics.ddot``.
Per-iteration fields (previous velocity, viscosity and its derivatives at the quadrature points)
go in as keyword arguments of ``skfem.asm``; the forms close only over the geometry flag.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.sparse as sp
from skfem import BilinearForm, LinearForm

from hopperfem import element_kernels, kinematics
from hopperfem.kinematics import ddot, weight
from hopperfem.wall_contact import slip_direction


def strain_rate(grad_u, u_value, x, axisymmetric: bool):
    """``D`` (4, ...) in the layout of :mod:`hopperfem.kinematics` (hoop term when axisymmetric)."""
    return kinematics.strain(grad_u, u_value, x, axisymmetric)


def divergence(grad_u, u_value, x, axisymmetric: bool):
    """``div u`` (with ``u_r / r`` when axisymmetric)."""
    return kinematics.trace(kinematics.strain(grad_u, u_value, x, axisymmetric))


def _convection(a_value, grad_b):
    """``(a·∇) b`` as a (2, ...) array."""
    return np.einsum("j...,ij...->i...", a_value, grad_b)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1]


def momentum_residual(axisymmetric: bool) -> LinearForm:
    """Cell part of ``R_u``. Keywords: ``uk`` (velocity field), ``pk`` (pressure field),
    ``eta`` (viscosity at quadrature points), ``rho`` (density), ``inertia`` (0..1 scale of the
    convective term), ``gx``, ``gy`` (gravity components)."""

    @LinearForm
    def form(v, w):
        uk, x = w["uk"], w.x
        du = strain_rate(uk.grad, uk, x, axisymmetric)
        dv = strain_rate(v.grad, v, x, axisymmetric)
        conv = _convection(uk, uk.grad)
        body = w["rho"] * (w["inertia"] * _dot(conv, v) - w["gx"] * v[0]
                           - w["gy"] * v[1])
        return (body + 2.0 * w["eta"] * ddot(du, dv) - w["pk"] * divergence(
            v.grad, v, x, axisymmetric)) * weight(x, axisymmetric)

    return form


def continuity_residual(axisymmetric: bool) -> LinearForm:
    """``R_p``. Keyword: ``uk``."""

    @LinearForm
    def form(q, w):
        uk = w["uk"]
        return -q * divergence(uk.grad, uk, w.x, axisymmetric) * weight(w.x, axisymmetric)

    return form


def deviatoric_strain_rate(grad_u, u_value, x, axisymmetric: bool):
    """``D' = D - (tr D / 3) I`` (4, ...), the rate of the deviatoric stress of dilatant laws."""
    return kinematics.deviator(kinematics.strain(grad_u, u_value, x, axisymmetric))


def dilatant_momentum_residual(axisymmetric: bool) -> LinearForm:
    """Cell part of ``R_u`` of a dilatant law, with the bulk stress ``zeta (div u) I``. Keywords
    as :func:`momentum_residual` with ``rho`` the density and ``zeta`` the bulk viscosity at the
    quadrature points."""

    @LinearForm
    def form(v, w):
        uk, x = w["uk"], w.x
        du = deviatoric_strain_rate(uk.grad, uk, x, axisymmetric)
        dv = strain_rate(v.grad, v, x, axisymmetric)
        conv = _convection(uk, uk.grad)
        body = w["rho"] * (w["inertia"] * _dot(conv, v) - w["gx"] * v[0] - w["gy"] * v[1])
        div_v = divergence(v.grad, v, x, axisymmetric)
        bulk = w["zeta"] * divergence(uk.grad, uk, x, axisymmetric)
        return (body + 2.0 * w["eta"] * ddot(du, dv) + (bulk - w["pk"]) * div_v) * weight(
            x, axisymmetric)

    return form


def dilatant_continuity_residual(axisymmetric: bool) -> LinearForm:
    """Cell part ``∫ rho u·∇q w`` of ``R_p`` of a dilatant law. Keywords ``uk``, ``rho``."""

    @LinearForm
    def form(q, w):
        return w["rho"] * _dot(w["uk"], q.grad) * weight(w.x, axisymmetric)

    return form


def outflow_residual(axisymmetric: bool) -> LinearForm:
    """Boundary part ``-∫ q rho u·n w ds`` of ``R_p`` of a dilatant law (every boundary facet).
    Keywords ``uk``, ``rho`` (facet quadrature points)."""

    @LinearForm
    def form(q, w):
        return -q * w["rho"] * _dot(w["uk"], w.n) * weight(w.x, axisymmetric)

    return form


def outflow_velocity_jacobian(axisymmetric: bool, newton: bool) -> BilinearForm:
    """``∂/∂u`` of :func:`outflow_residual` (trial P2, test P1): ``-q rho du·n`` plus, for
    Newton, ``-q 4 rho_g (D'(u):D(du)) u·n``. Keywords ``uk``, ``rho``, ``rho_g``."""

    @BilinearForm
    def form(du, q, w):
        uk, x = w["uk"], w.x
        value = w["rho"] * _dot(du, w.n)
        if newton:
            d_u = deviatoric_strain_rate(uk.grad, uk, x, axisymmetric)
            d_du = strain_rate(du.grad, du, x, axisymmetric)
            value = value + 4.0 * w["rho_g"] * ddot(d_u, d_du) * _dot(uk, w.n)
        return -q * value * weight(x, axisymmetric)

    return form


def outflow_pressure_jacobian(axisymmetric: bool) -> BilinearForm:
    """``∂/∂p`` of :func:`outflow_residual` (trial P1, test P1): ``-q rho_p dp u·n``."""

    @BilinearForm
    def form(dp, q, w):
        return -q * w["rho_p"] * dp * _dot(w["uk"], w.n) * weight(w.x, axisymmetric)

    return form


def mass_source_load(axisymmetric: bool) -> LinearForm:
    """``∫ s q w`` with the mass source ``s`` [kg/(m^3 s)] (ne, nq) as keyword ``source``
    (manufactured solutions: ``div(rho u) = s``)."""

    @LinearForm
    def form(q, w):
        return w["source"] * q * weight(w.x, axisymmetric)

    return form


def velocity_jacobian(axisymmetric: bool, newton: bool) -> BilinearForm:
    """``∂R_u/∂u``. Newton: full linearization incl. ``8 eta_g (D(u):D(du)) (D(u):D(v))`` and both
    convective terms; Picard (``newton=False``): lagged viscosity and ``(u_k·∇) du`` only.
    Keywords as :func:`momentum_residual` plus ``eta_g`` (``∂eta/∂gamma_sq``)."""

    @BilinearForm
    def form(du, v, w):
        uk, x = w["uk"], w.x
        d_du = strain_rate(du.grad, du, x, axisymmetric)
        d_v = strain_rate(v.grad, v, x, axisymmetric)
        conv = _convection(uk, du.grad)
        value = 2.0 * w["eta"] * ddot(d_du, d_v)
        if newton:
            conv = conv + _convection(du, uk.grad)
            d_u = strain_rate(uk.grad, uk, x, axisymmetric)
            value = value + 8.0 * w["eta_g"] * ddot(d_u, d_du) * ddot(d_u, d_v)
        value = value + w["rho"] * w["inertia"] * _dot(conv, v)
        return value * weight(x, axisymmetric)

    return form


def pressure_coupling(axisymmetric: bool, newton: bool) -> BilinearForm:
    """``∂R_u/∂p`` (trial P1, test P2): ``-dp div v`` plus, for Newton, ``2 eta_p dp D(u):D(v)``."""

    @BilinearForm
    def form(dp, v, w):
        x = w.x
        value = -dp * divergence(v.grad, v, x, axisymmetric)
        if newton:
            uk = w["uk"]
            d_u = strain_rate(uk.grad, uk, x, axisymmetric)
            d_v = strain_rate(v.grad, v, x, axisymmetric)
            value = value + 2.0 * w["eta_p"] * dp * ddot(d_u, d_v)
        return value * weight(x, axisymmetric)

    return form


def divergence_form(axisymmetric: bool) -> BilinearForm:
    """``∂R_p/∂u`` (trial P2, test P1): ``-q div du``."""

    @BilinearForm
    def form(du, q, w):
        return -q * divergence(du.grad, du, w.x, axisymmetric) * weight(w.x, axisymmetric)

    return form


def velocity_mass(axisymmetric: bool) -> BilinearForm:
    """``∫ rho du·v w`` — the pseudo-time term (divided by the pseudo-time step by the caller)."""

    @BilinearForm
    def form(du, v, w):
        return w["rho"] * _dot(du, v) * weight(w.x, axisymmetric)

    return form


def pressure_mass(axisymmetric: bool) -> BilinearForm:
    """``∫ dp q / eta w`` — a viscosity-scaled pressure mass (Schur-complement approximation)."""

    @BilinearForm
    def form(dp, q, w):
        return dp * q / w["eta"] * weight(w.x, axisymmetric)

    return form


# ---------------------------------------------------------------- boundary forms


def _tangent(n):
    return np.array([-n[1], n[0]])


def _wall_slip(w):
    """``(t, phi, dphi)``: the wall tangent and the regularized slip direction of ``uk·t``."""
    t = _tangent(w.n)
    phi, dphi = slip_direction(_dot(w["uk"], t), w["eps_u"])
    return t, phi, dphi


def friction_residual(axisymmetric: bool) -> LinearForm:
    """``∫ mu_w p+ phi(u_t) v_t w ds``. Keywords ``uk``, ``pk`` (on the facet basis), ``mu_w``, ``eps_u``."""

    @LinearForm
    def form(v, w):
        t, phi, _ = _wall_slip(w)
        p_plus = np.maximum(w["pk"], 0.0)
        return w["mu_w"] * p_plus * phi * _dot(v, t) * weight(w.x, axisymmetric)

    return form


def friction_velocity_jacobian(axisymmetric: bool) -> BilinearForm:
    """``∂/∂u`` of :func:`friction_residual`."""

    @BilinearForm
    def form(du, v, w):
        t, _, dphi = _wall_slip(w)
        p_plus = np.maximum(w["pk"], 0.0)
        return w["mu_w"] * p_plus * dphi * _dot(du, t) * _dot(v, t) * weight(
            w.x, axisymmetric)

    return form


def friction_pressure_jacobian(axisymmetric: bool) -> BilinearForm:
    """``∂/∂p`` of :func:`friction_residual` (trial P1 on the facets, test P2)."""

    @BilinearForm
    def form(dp, v, w):
        t, phi, _ = _wall_slip(w)
        active = (w["pk"] > 0).astype(float)
        return w["mu_w"] * active * dp * phi * _dot(v, t) * weight(w.x, axisymmetric)

    return form


def traction_load(axisymmetric: bool) -> LinearForm:
    """``∫ t·v w ds`` with the traction ``t`` (2, nfacets, nqp) given as keyword ``traction``."""

    @LinearForm
    def form(v, w):
        return _dot(w["traction"], v) * weight(w.x, axisymmetric)

    return form


# ---------------------------------------------------------------- vectorized assembly


class VectorizedAssembler:
    """The cell forms above, assembled with batched matrix products over the elements.

    The skfem forms are the readable definition; this class evaluates exactly the same
    integrals (a test compares both) from element-major copies of the basis data: fields at the
    quadrature points are gathered from the element DOFs (the vector P2 basis is the scalar one
    times the unit vectors), the incompressible residual and Jacobian blocks come from the
    compiled element loops of :mod:`hopperfem.element_kernels` (the dilatant Jacobian blocks from
    its generic-basis loop ``dilatant_blocks``; the dilatant residual from sparse interpolation
    products), and the element matrices are returned with their DOF
    maps so that the solver can scatter them straight into a fixed (reduced) sparsity pattern.
    """

    def __init__(self, ubasis, pbasis, axisymmetric: bool, dilatant: bool = False):
        self.axisymmetric = axisymmetric
        self.dilatant = dilatant
        self.extra_entries = {}  # name -> global (rows, cols) of matrices outside the element blocks
        x = np.asarray(ubasis.global_coordinates())
        self.x = x
        self.ne, self.nq = ubasis.dx.shape
        self.dx = ubasis.dx * (x[0] if axisymmetric else 1.0)  # (ne, nq), weight included
        nb = ubasis.Nbfun
        phi = np.stack([np.asarray(ubasis.basis[i][0]) for i in range(nb)])  # (nb, 2, ne, nq)
        grads = np.stack([ubasis.basis[i][0].grad for i in range(nb)])  # (nb, 2, 2, ne, nq)
        strain = self._strain_components(grads, phi)  # (nb, 4, ne, nq)
        div = strain[:, kinematics.XX] + strain[:, kinematics.ZZ] + strain[:, kinematics.TT]
        psi = np.stack([np.asarray(pbasis.basis[k][0]) for k in range(pbasis.Nbfun)])  # (3, ne, nq)
        # element-major copies: (ne, nb, components..., nq)
        self.phi = np.ascontiguousarray(phi.transpose(2, 0, 1, 3))
        self.grads = np.ascontiguousarray(grads.transpose(3, 0, 1, 2, 4))
        self.strain = np.ascontiguousarray(strain.transpose(2, 0, 1, 3))
        self.div = np.ascontiguousarray(div.transpose(1, 0, 2))
        self.psi = np.ascontiguousarray(psi.transpose(1, 0, 2))
        self.udofs, self.pdofs = ubasis.element_dofs, pbasis.element_dofs  # (nb, ne), (3, ne)
        self.n_u, self.n_p = ubasis.N, pbasis.N
        # The vector basis function 2k + a is the scalar P2 function N_k times the unit vector
        # e_a (skfem's ElementVector): the incompressible path works on the scalar N_k, dN_k and
        # the hoop part N_k / r of the strain of (k, x), and precomputes what does not change.
        self.N = np.ascontiguousarray(self.phi[:, 0::2, 0, :])  # (ne, 6, nq)
        self.dN = np.ascontiguousarray(self.grads[:, 0::2, 0, :, :])  # (ne, 6, 2, nq)
        self.hoop = np.ascontiguousarray(self.strain[:, 0::2, kinematics.TT, :])  # (ne, 6, nq)
        if not (np.array_equal(self.phi[:, 1::2, 1], self.N) and not self.phi[:, 0::2, 1].any()
                and not self.phi[:, 1::2, 0].any()):
            raise RuntimeError("internal error: the vector basis is not ordered (node, component)")
        self._u_cells = self.udofs.T[:, 0::2] // 2  # (ne, 6) node numbers of the x components
        if not (np.array_equal(self.udofs.T[:, 0::2], 2 * self._u_cells)
                and np.array_equal(self.udofs.T[:, 1::2], 2 * self._u_cells + 1)):
            raise RuntimeError("internal error: the global velocity DOFs are not interleaved (x, z)")
        self._p_cells = self.pdofs.T  # (ne, 3)
        self._coupling = self._pair(-self.div[:, :, None, :], self.psi[:, :, None, :], self.dx)
        self._patterns = {}
        self._interp = None  # sparse interpolation matrices, built on first use (dilatant laws)
        if dilatant:  # deviatoric basis strains and pressure-basis gradients
            identity = (kinematics.IDENTITY * kinematics.TO_MANDEL)[None, None, :, None]
            self.dev = np.ascontiguousarray(self.strain - self.div[:, :, None, :] / 3.0 * identity)
            psi_grad = np.stack([np.asarray(pbasis.basis[k][0].grad) for k in range(pbasis.Nbfun)])
            self.psi_grad = np.ascontiguousarray(psi_grad.transpose(2, 0, 1, 3))  # (ne, 3, 2, nq)

    def _interpolations(self):
        """Sparse interpolation matrices DOFs -> quadrature values (rows ordered (e, q)) of the
        dilatant residual's transposed products, built once on first use."""
        if self._interp is None:
            interp = {
                "value": [self._interpolation(self.phi[:, :, a], self.udofs, self.n_u) for a in range(2)],
                "strain": [self._interpolation(self.strain[:, :, c], self.udofs, self.n_u) for c in range(4)],
                "div": self._interpolation(self.div, self.udofs, self.n_u),
            }
            if self.dilatant:
                interp["pgrad"] = [self._interpolation(self.psi_grad[:, :, a], self.pdofs, self.n_p)
                                   for a in range(2)]
            self._interp = interp
        return self._interp

    @property
    def _uu(self):
        if "uu" not in self._patterns:
            self._patterns["uu"] = self._pattern(self.udofs, self.udofs, self.n_u, self.n_u)
        return self._patterns["uu"]

    @property
    def _up(self):
        if "up" not in self._patterns:
            self._patterns["up"] = self._pattern(self.udofs, self.pdofs, self.n_u, self.n_p)
        return self._patterns["up"]

    def _block_pattern(self, name):
        if name not in self._patterns:
            dofs = {"u": (self.udofs, self.n_u), "p": (self.pdofs, self.n_p)}
            (rd, nr), (cd, nc) = dofs[name[0]], dofs[name[1]]
            self._patterns[name] = self._pattern(rd, cd, nr, nc)
        return self._patterns[name]

    def scatter(self, name, element_matrices):
        """Sparse matrix of the element blocks of block ``name`` ("uu", "up", "pu", "pp")."""
        return self._scatter(self._block_pattern(name), element_matrices)

    def _interpolation(self, values, dofs, n):
        """Sparse (ne*nq, n) matrix of ``values[e, i, q]`` for the element DOFs ``dofs[i, e]``."""
        ne, nb, nq = values.shape
        rows = np.broadcast_to((np.arange(ne)[:, None, None] * nq + np.arange(nq)[None, None, :]), (ne, nb, nq))
        cols = np.broadcast_to(dofs.T[:, :, None], (ne, nb, nq))
        return sp.csr_matrix((values.ravel(), (rows.ravel(), cols.ravel())), shape=(ne * nq, n))

    def _strain_components(self, grad, value):
        """Strain rates of the basis functions (nb, 4, ne, nq) in orthonormal (Mandel)
        components of the :mod:`hopperfem.kinematics` layout, so that ``D:E`` is a dot product."""
        d = kinematics.strain(np.moveaxis(grad, (1, 2), (0, 1)), np.moveaxis(value, 1, 0), self.x,
                              self.axisymmetric)  # (4, nb, ne, nq)
        return np.moveaxis(d * kinematics.TO_MANDEL[:, None, None, None], 0, 1)

    @staticmethod
    def _pattern(row_dofs, col_dofs, n_rows, n_cols):
        rows = np.broadcast_to(row_dofs.T[:, :, None], (row_dofs.shape[1], row_dofs.shape[0], col_dofs.shape[0]))
        cols = np.broadcast_to(col_dofs.T[:, None, :], rows.shape)
        linear = rows.ravel().astype(np.int64) * n_cols + cols.ravel()
        unique, inverse = np.unique(linear, return_inverse=True)
        indices = (unique % n_cols).astype(np.int32)
        row_of = unique // n_cols
        indptr = np.searchsorted(row_of, np.arange(n_rows + 1)).astype(np.int32)
        return inverse, indptr, indices, (n_rows, n_cols)

    @staticmethod
    def _scatter(pattern, element_matrices):
        inverse, indptr, indices, shape = pattern
        data = np.bincount(inverse, weights=element_matrices.ravel(), minlength=indices.size)
        return sp.csr_matrix((data, indices, indptr), shape=shape)

    def element_entries(self):
        """Global ``(rows, cols)`` of the entries of :meth:`element_matrices` (uu, up, pu blocks);
        pressure indices offset by ``n_u``; and the :attr:`extra_entries` (the
        pressure-jump stabilization of a dilatant law)."""
        u, p = self.udofs.T, self.pdofs.T + self.n_u
        uu = (np.broadcast_to(u[:, :, None], u.shape + (u.shape[1],)),
              np.broadcast_to(u[:, None, :], u.shape + (u.shape[1],)))
        up = (np.broadcast_to(u[:, :, None], u.shape + (p.shape[1],)),
              np.broadcast_to(p[:, None, :], u.shape + (p.shape[1],)))
        pu = (np.broadcast_to(p[:, :, None], p.shape + (u.shape[1],)),
              np.broadcast_to(u[:, None, :], p.shape + (u.shape[1],)))
        entries = {"uu": uu, "up": up, "pu": pu}
        if self.dilatant:
            entries["pp"] = (np.broadcast_to(p[:, :, None], p.shape + (p.shape[1],)),
                             np.broadcast_to(p[:, None, :], p.shape + (p.shape[1],)))
        entries.update(self.extra_entries)
        return entries

    def fields(self, u, p):
        """``(value (2, ne, nq), grad (2, 2, ne, nq), strain (4, ne, nq), pressure (ne, nq))``;
        the strain rate in orthonormal components (:meth:`strain_rate` gives the tensor ones)."""
        cells = self._u_cells
        ux, uz = np.asarray(u)[2 * cells], np.asarray(u)[2 * cells + 1]  # (ne, 6)
        value = np.stack([np.einsum("ek,ekq->eq", ux, self.N), np.einsum("ek,ekq->eq", uz, self.N)])
        grad = np.stack([np.einsum("ek,ekbq->beq", ux, self.dN), np.einsum("ek,ekbq->beq", uz, self.dN)])
        hoop = np.einsum("ek,ekq->eq", ux, self.hoop)
        shear = (0.5 * kinematics.TO_MANDEL[kinematics.XZ]) * (grad[0, 1] + grad[1, 0])
        strain = np.stack([grad[0, 0], grad[1, 1], hoop, shear])
        pressure = np.einsum("ek,ekq->eq", np.asarray(p)[self._p_cells], self.psi)
        return value, grad, strain, pressure

    @staticmethod
    def strain_rate(fields):
        """The strain rate ``D`` (4, ne, nq) [1/s] (:mod:`hopperfem.kinematics` tensor components)
        of :meth:`fields`."""
        return fields[2] / kinematics.TO_MANDEL[:, None, None]

    def scatter_velocity_block(self, element_matrices):
        """Sparse ``(n_u, n_u)`` matrix of element blocks (ne, nb, nb) (e.g. of :meth:`element_matrices`)."""
        return self._scatter(self._uu, element_matrices)

    def scatter_coupling_block(self, element_matrices):
        """Sparse ``(n_u, n_p)`` matrix of element blocks (ne, nb, 3)."""
        return self._scatter(self._up, element_matrices)

    @cached_property
    def _u_cell_dofs(self):
        """The global velocity DOF of every (element, node, component), flattened."""
        return (2 * self._u_cells[:, :, None] + np.arange(2)[None, None, :]).ravel()

    def _scatter_u(self, cell_values):
        """Global velocity vector from per-element values ``(ne, 6, 2)`` (node, component)."""
        return np.bincount(self._u_cell_dofs, weights=cell_values.ravel(), minlength=self.n_u)

    def residual(self, u, p, eta, rho, inertia, gravity, fields=None):
        """Cell part of the momentum residual (without loads)."""
        value, grad, strain, pressure = fields or self.fields(u, p)
        conv = np.einsum("jeq,ijeq->ieq", value, grad)
        force = np.ascontiguousarray(rho * (inertia * conv - np.asarray(gravity)[:, None, None]) * self.dx)
        cells = np.empty((self.ne, self.N.shape[1], 2))
        element_kernels.momentum_cells(self.N, self.dN, self.hoop, np.ascontiguousarray(strain),
                                       np.ascontiguousarray(2.0 * eta * self.dx),
                                       np.ascontiguousarray(pressure * self.dx), force, cells)
        return self._scatter_u(cells)

    @staticmethod
    def _pair(left, right, weight):
        """``K[e, i, j] = sum_{c,q} left[e, i, c, q] right[e, j, c, q] weight[e, q]``."""
        ne, nl, nc, nq = left.shape
        lw = (left * weight[:, None, None, :]).reshape(ne, nl, nc * nq)
        r = right.reshape(ne, right.shape[1], nc * nq)
        return np.matmul(lw, r.transpose(0, 2, 1))

    def element_matrices(self, u, p, eta, eta_g, eta_p, rho, inertia, newton: bool, fields=None):
        """``(K (ne, nb, nb), C (ne, nb, 3))``: element blocks of ``∂R_u/∂u`` and ``∂R_u/∂p``
        (:func:`hopperfem.element_kernels.velocity_blocks`)."""
        value, grad, strain, _ = fields or self.fields(u, p)
        dx = self.dx
        nb = self.strain.shape[1]
        shape = (self.ne, self.nq)

        def weight(a):  # a writable C array (one kernel specialization)
            out = np.empty(shape)
            np.multiply(a, dx, out=out)
            return out

        k = np.empty((self.ne, nb, nb))
        c = np.empty((self.ne, nb, self.psi.shape[1]))
        zero = np.zeros(shape)
        element_kernels.velocity_blocks(
            self.N, self.dN, self.hoop, self.psi, np.ascontiguousarray(strain),
            np.ascontiguousarray(value), np.ascontiguousarray(grad), weight(2.0 * eta),
            weight(8.0 * eta_g) if newton else zero, weight(2.0 * eta_p) if newton else zero,
            weight(rho * inertia) if inertia else zero, self._coupling, bool(newton),
            bool(inertia), k, c)
        return k, c

    def divergence_elements(self):
        """Element blocks (ne, 3, nb) of ``∂R_p/∂u = -∫ q div du w``."""
        return self._pair(self.psi[:, :, None, :], -self.div[:, :, None, :], self.dx)

    def jacobian(self, u, p, eta, eta_g, eta_p, rho, inertia, newton: bool, fields=None):
        """``(A, C)``: ``∂R_u/∂u`` and ``∂R_u/∂p`` as sparse matrices (fixed patterns)."""
        k, c = self.element_matrices(u, p, eta, eta_g, eta_p, rho, inertia, newton, fields)
        return self.scatter_velocity_block(k), self.scatter_coupling_block(c)

    # ------------------------------------------------------------ dilatant laws

    @staticmethod
    def divergence(fields):
        """``div u = tr D`` (ne, nq) of :meth:`fields` (hoop term included when axisymmetric)."""
        strain = fields[2]
        return strain[0] + strain[1] + strain[2]

    @staticmethod
    def deviatoric_strain(fields):
        """``D'`` (4, ne, nq) in orthonormal components of the strain of :meth:`fields`."""
        strain = fields[2]
        identity = (kinematics.IDENTITY * kinematics.TO_MANDEL)[:, None, None]
        return strain - (strain[0] + strain[1] + strain[2]) / 3.0 * identity

    def dilatant_residual(self, u, p, eta, rho, inertia, gravity, fields=None, zeta=None):
        """``(R_u, R_p)`` cell parts of a dilatant law (:func:`dilatant_momentum_residual`,
        :func:`dilatant_continuity_residual`); ``rho`` (ne, nq) the density, ``zeta`` (ne, nq)
        the bulk viscosity of the stress ``zeta (div u) I`` (None: none)."""
        fields = fields or self.fields(u, p)
        value, grad, _, pressure = fields
        conv = np.einsum("jeq,ijeq->ieq", value, grad)
        force = rho * (inertia * conv - np.asarray(gravity)[:, None, None]) * self.dx
        interp = self._interpolations()
        iu = interp
        r = iu["value"][0].T @ force[0].ravel() + iu["value"][1].T @ force[1].ravel()
        visc = 2.0 * eta * self.dx
        dev = self.deviatoric_strain(fields)
        for c in range(4):
            r += iu["strain"][c].T @ (dev[c] * visc).ravel()
        r -= interp["div"].T @ (pressure * self.dx).ravel()
        if zeta is not None:
            r += interp["div"].T @ (zeta * self.divergence(fields) * self.dx).ravel()
        flux = rho * self.dx
        r_p = (interp["pgrad"][0].T @ (value[0] * flux).ravel()
               + interp["pgrad"][1].T @ (value[1] * flux).ravel())
        return r, r_p

    def dilatant_element_matrices(self, u, p, eta, eta_g, eta_p, rho, rho_g, rho_p, inertia,
                                  gravity, newton: bool, fields=None, bulk=None) -> dict:
        """Element blocks ``{"uu", "up", "pu"[, "pp"]}`` of the Jacobian of a dilatant law:
        ``(ne, nb, nb)``, ``(ne, nb, 3)``, ``(ne, 3, nb)``, ``(ne, 3, 3)``. Newton carries
        ``d eta``, ``d rho`` (and the bulk viscosity's ``d zeta``; ``bulk = (zeta, zeta_g,
        zeta_p)`` or None) in ``gamma_sq = 2 D':D'`` (``d gamma_sq = 4 D':D(du)``) and ``p``;
        Picard lags ``eta``, ``zeta`` and ``rho`` (no ``pp`` block). The compiled loop
        :func:`hopperfem.element_kernels.dilatant_blocks` (3.2x the batched products it
        replaced on the wedge30 case mesh, the same blocks to 4e-16)."""
        fields = fields or self.fields(u, p)
        value, grad, _, _ = fields
        dx = self.dx
        shape = (self.ne, self.nq)

        def weight(a):  # a writable C array (one kernel specialization)
            out = np.empty(shape)
            np.multiply(a, dx, out=out)
            return out

        zero = np.zeros(shape)
        nb, n_p = self.strain.shape[1], self.psi.shape[1]
        k, c = np.empty((self.ne, nb, nb)), np.empty((self.ne, nb, n_p))
        pu, pp = np.empty((self.ne, n_p, nb)), np.empty((self.ne, n_p, n_p) if newton else (1, 1, 1))
        accel = inertia * np.einsum("jeq,ijeq->ieq", value, grad) - np.asarray(gravity)[:, None, None]
        has_bulk = bulk is not None
        element_kernels.dilatant_blocks(
            self.phi, self.grads, self.strain, self.dev, self.div, self.psi, self.psi_grad,
            np.ascontiguousarray(value), np.ascontiguousarray(grad),
            np.ascontiguousarray(self.deviatoric_strain(fields)), np.ascontiguousarray(self.divergence(fields)),
            np.ascontiguousarray(accel), weight(2.0 * eta), weight(bulk[0]) if has_bulk else zero,
            weight(rho * inertia) if inertia else zero, weight(rho),
            weight(8.0 * eta_g) if newton else zero, weight(4.0 * rho_g) if newton else zero,
            weight(2.0 * eta_p) if newton else zero, weight(rho_p) if newton else zero,
            weight(4.0 * bulk[1]) if newton and has_bulk else zero,
            weight(bulk[2]) if newton and has_bulk else zero, np.ascontiguousarray(dx),
            bool(newton), bool(inertia), has_bulk, k, c, pu, pp)
        blocks = {"uu": k, "up": c, "pu": pu}
        if newton:
            blocks["pp"] = pp
        return blocks

"""Monolithic Newton for the nonlocal fluidity: momentum and fluidity solved together.

The discrete equations are those of the staggered scheme of :mod:`hopperfem.fluidity` at its
fixed point, written with the fluidity ``g`` and the correction field ``h`` (both in the
fluidity space) as unknowns beside the reduced flow unknowns ``y``:

    R_m(y, h) = 0                                the momentum and continuity of the law with the
                                                 frozen correction ``delta = h`` at the quadrature
                                                 points (:class:`~hopperfem.fluidity.NonlocalMuI`)
    R_g = K g + ∫ c (g - g_loc) v w dx = 0        the fluidity problem, ``c = 1 / xi(mu)^2``
    R_h = K g + ∫ c h v w dx = 0                  ``h = g - P g_loc``: ``P g_loc`` solves
                                                 ``∫ c (P g_loc) v w = ∫ c g_loc v w``, so
                                                 ``M_c h = M_c g - b = -K g``

with ``K`` the Laplacian's stiffness, ``mu = tau_bar / p`` the stress ratio of the state
(:func:`~hopperfem.fluidity.stress_ratio`: a function of ``|gamma_dot|^2``, ``p`` and ``delta``
at each point) and ``g_loc(mu, p)``, ``c(mu)`` as in the staggered scheme. A solution of these
equations is a fixed point of the staggered scheme and the reverse; only the iteration differs.

Newton on ``z = (y, g, h)`` with the full Jacobian: the flow blocks are the driver's
(:class:`hopperfem.nonlinear.ContinuationDriver`, the law at the current correction), the
coupling blocks come from the chain rule through ``mu`` (``d mu / d |gamma_dot|^2``, ``d mu / d p``,
``d mu / d delta``), ``d eta / d delta`` (:meth:`NonlocalMuI.correction_derivative`) and the
derivatives of ``g_loc`` and ``c`` (:func:`~hopperfem.fluidity.local_fluidity_with_derivatives`,
:func:`~hopperfem.fluidity.inverse_xi_squared`). Start: the local solution (``delta = 0``) and
the fluidity it gives (the staggered scheme's first iterate). Globalization: a backtracking line
search on ``|R_m|^2 / R_ref^2 + (|R_g|^2 + |R_h|^2) / G_ref^2`` (``G_ref = |∫ c g_loc v w|`` of the
start). Converged when ``|R_m| <= rtol R_ref``, ``|R_g|, |R_h| <= rtol G_ref`` and the Newton
update of ``g`` and of ``h`` is ``<= change_rtol |g|`` (weighted L2).
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp
from skfem import BilinearForm, LinearForm, asm

from hopperfem import kinematics
from hopperfem.fluidity import (confinement_of, frozen_correction_law, inverse_xi_squared,
                                local_fluidity_with_derivatives, ratio_of_stress)
from hopperfem.nonlinear import IterationRecord, SolveDivergedError


def _assemble(form, *bases, **kwargs):
    """``asm`` without dropping the zeros: the element pattern whatever the coefficients (a
    direct solver then keeps one symbolic analysis over the solve)."""
    coo = form.coo_data(*bases, **kwargs)
    return sp.csr_matrix((coo.data, (coo.indices[0], coo.indices[1])), shape=coo.shape)


class CoupledFluidity:
    """Residual and Jacobian of the monolithic nonlocal problem on ``z = (y, g, h)``.

    driver : :class:`hopperfem.nonlinear.ContinuationDriver` of a
        :class:`hopperfem.flow.FlowProblem` (``driver.problem``) of the law; fluid :
        :class:`hopperfem.fluidity.FluidityProblem` on the same quadrature points; law : the local
        law; A, xi_max, kink_width : the model (:class:`hopperfem.fluidity.Nonlocal`); reg : the
        regularization; inertia : the inertia scale.
    """

    def __init__(self, driver, fluid, law, A: float, xi_max: float, reg, inertia: float,
                 kink_width: float = 0.0):
        self.driver, self.problem, self.fluid = driver, driver.problem, fluid
        self.law, self.A, self.xi_max, self.reg, self.inertia = law, float(A), float(xi_max), reg, inertia
        self.kink_width = float(kink_width)
        self.n_y, self.n_g = driver.T.shape[1], fluid.basis.N
        axi, dilatant = self.problem.options.axisymmetric, self.problem.dilatant

        def rate(v, x):
            d = kinematics.strain(v.grad, v, x, axi)
            return kinematics.deviator(d) if dilatant else d

        @BilinearForm
        def momentum_correction(s, v, w):  # ∂R_u/∂h: ∫ 2 (d eta/d delta) s D_v(u):D_v(v)
            return 2.0 * w["a"] * s * kinematics.ddot(w["d"], rate(v, w.x)) * kinematics.weight(w.x, axi)

        @BilinearForm
        def fluidity_velocity(u, v, w):  # ∫ a (d |gamma_dot|^2 / du) v,  d gamma^2 = 4 D_v:D_v(u)
            return 4.0 * w["a"] * kinematics.ddot(w["d"], rate(u, w.x)) * v * kinematics.weight(w.x, axi)

        @BilinearForm
        def scalar_mass(u, v, w):  # ∫ a u v (pressure and correction columns)
            return w["a"] * u * v * kinematics.weight(w.x, axi)

        @BilinearForm
        def stiffness_plus_mass(u, v, w):  # K + M_a in one pattern
            return ((u.grad[0] * v.grad[0] + u.grad[1] * v.grad[1]) + w["a"] * u * v) * kinematics.weight(w.x, axi)

        @LinearForm
        def source(v, w):
            return w["f"] * v * kinematics.weight(w.x, axi)

        self._forms = dict(mh=momentum_correction, gu=fluidity_velocity, mass=scalar_mass,
                           km=stiffness_plus_mass, source=source)
        self.assembly_time = 0.0
        self.coupling = 1.0  # lambda: the momentum and mu see delta = lambda h (the homotopy)

    # ------------------------------------------------------------------ pointwise quantities

    def split(self, z):
        return z[: self.n_y], z[self.n_y: self.n_y + self.n_g], z[self.n_y + self.n_g:]

    def _local(self, x, h):
        """The quadrature-point quantities of the state ``x`` (full flow DOFs) and correction ``h``."""
        problem, law, reg = self.problem, self.law, self.reg
        h_q = self.fluid.interpolate(h)
        lam = self.coupling
        delta = lam * h_q
        material = frozen_correction_law(law, delta, self.kink_width)
        f = problem.fields(x)
        d_v = problem.viscous_strain_rate(problem.assembler.strain_rate(f))
        gamma_sq = kinematics.shear_rate_squared(d_v)
        pressure = f[3]
        visc = material.viscosity(gamma_sq, pressure, reg)
        d_eta = material.correction_derivative(gamma_sq, pressure, reg)
        conf, d_conf = confinement_of(material, pressure)
        mu = ratio_of_stress(visc.eta, gamma_sq, conf, reg)
        gamma = np.sqrt(gamma_sq)
        positive = conf > 0
        safe = np.where(positive, conf, 1.0)
        excess = visc.eta - reg.eta_min
        active = positive & (excess > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            half_rate = np.where(gamma > 0, 0.5 * excess / np.where(gamma > 0, gamma, 1.0), 0.0)
        mu_g = np.where(active, (visc.d_gamma_sq * gamma + half_rate) / safe, 0.0)
        mu_p = np.where(active, (visc.d_pressure * gamma - np.where(active, mu, 0.0) * d_conf) / safe, 0.0)
        mu_d = np.where(active, lam * d_eta * gamma / safe, 0.0)  # d mu / d h
        g_loc, gl_mu, gl_p = local_fluidity_with_derivatives(mu, conf, law, self.kink_width)
        c, c_mu = inverse_xi_squared(mu, law, self.A, self.xi_max)
        return dict(material=material, d_v=d_v, d_eta=lam * d_eta, mu=mu, mu_g=mu_g, mu_p=mu_p, mu_d=mu_d,
                    g_loc=g_loc, gl_mu=gl_mu, gl_p=gl_p * d_conf, c=c, c_mu=c_mu, pressure=conf, h=h_q)

    # ------------------------------------------------------------------ residual and Jacobian

    def residual(self, z):
        """``(R_m (n_y), R_g (n_g), R_h (n_g), local)``."""
        y, g, h = self.split(z)
        x = self.driver.full(y)
        loc = self._local(x, h)
        self.problem.material = loc["material"]
        r_m = self.driver._residual(y, self.reg, self.inertia)
        r_g, r_h, _ = self._fluidity_residual(g, h, loc)
        return r_m, r_g, r_h, loc

    def _fluidity_residual(self, g, h, loc):
        """``(R_g, R_h, g at the quadrature points)``."""
        t0 = time.perf_counter()
        fluid, src = self.fluid, self._forms["source"]
        kg = fluid.stiffness @ g
        g_q = fluid.interpolate(g)
        r_g = kg + asm(src, fluid.basis, f=loc["c"] * (g_q - loc["g_loc"]))
        r_h = kg + asm(src, fluid.basis, f=loc["c"] * loc["h"])
        self.assembly_time += time.perf_counter() - t0
        return r_g, r_h, g_q

    def linearize(self, z):
        """``(R_m, R_g, R_h, J, local)`` with ``J`` the sparse Jacobian on ``z``."""
        y, g, h = self.split(z)
        x = self.driver.full(y)
        loc = self._local(x, h)
        self.problem.material = loc["material"]
        r_m, j_mm, _ = self.driver._linearize(y, self.reg, self.inertia, newton=True)
        t0 = time.perf_counter()
        r_g, r_h, g_q = self._fluidity_residual(g, h, loc)
        problem, fluid, forms = self.problem, self.fluid, self._forms
        gb, ub, pb = fluid.basis, problem.ubasis, problem.pbasis
        c, c_mu = loc["c"], loc["c_mu"]
        # R_g's pointwise term s_g = c (g - g_loc), R_h's s_h = c h: their derivatives in mu and p
        sg_mu = c_mu * (g_q - loc["g_loc"]) - c * loc["gl_mu"]
        sh_mu = c_mu * loc["h"]
        d_v = loc["d_v"]
        blocks_u = [_assemble(forms["gu"], ub, gb, a=s_mu * loc["mu_g"], d=d_v) for s_mu in (sg_mu, sh_mu)]
        blocks_p = [_assemble(forms["mass"], pb, gb, a=a) for a in (sg_mu * loc["mu_p"] - c * loc["gl_p"],
                                                              sh_mu * loc["mu_p"])]
        j_gg = _assemble(forms["km"], gb, a=c)
        j_gh = _assemble(forms["mass"], gb, a=sg_mu * loc["mu_d"])
        j_hh = _assemble(forms["mass"], gb, a=c + sh_mu * loc["mu_d"])
        j_mh = _assemble(forms["mh"], gb, ub, a=loc["d_eta"], d=d_v)
        # flow columns and rows in the reduced numbering (T has one entry per row)
        j_flow = [self._reduce_columns(sp.hstack([bu, bp]).tocoo()) for bu, bp in zip(blocks_u, blocks_p)]
        j_mh_red = self._reduce_rows(sp.vstack([j_mh, sp.csr_matrix((problem.n_p, self.n_g))]).tocoo())
        jac = sp.bmat([[j_mm, None, j_mh_red],
                       [j_flow[0], j_gg, j_gh],
                       [j_flow[1], fluid.stiffness, j_hh]], format="csr")
        self.assembly_time += time.perf_counter() - t0
        return r_m, r_g, r_h, jac, loc

    def _reduce_columns(self, coo):
        """``B T`` of a block with the full flow numbering in its columns (no entries dropped)."""
        col_of, w = self.driver._col_of, self.driver._weight
        keep = col_of[coo.col] >= 0
        return sp.csr_matrix((coo.data[keep] * w[coo.col[keep]], (coo.row[keep], col_of[coo.col[keep]])),
                             shape=(coo.shape[0], self.n_y))

    def _reduce_rows(self, coo):
        """``T^T B`` of a block with the full flow numbering in its rows (no entries dropped)."""
        col_of, w = self.driver._col_of, self.driver._weight
        keep = col_of[coo.row] >= 0
        return sp.csr_matrix((coo.data[keep] * w[coo.row[keep]], (col_of[coo.row[keep]], coo.col[keep])),
                             shape=(self.n_y, coo.shape[1]))


class _NewtonFailure(Exception):
    pass


def _newton(coupled, z, solver, r_ref, g_ref, tolerances, max_iterations, history, progress):
    """Newton with a backtracking line search from ``z`` at the current coupling; returns
    ``(z, local)`` or raises :class:`_NewtonFailure` (the reason)."""
    rtol_m, rtol_f, change_rtol = tolerances
    fluid = coupled.fluid

    def merit(rm, rg, rh):
        return float(np.linalg.norm(rm) ** 2 / r_ref**2 + (np.linalg.norm(rg) ** 2 + np.linalg.norm(rh) ** 2) / g_ref**2)

    r_m, r_g, r_h, jac, loc = coupled.linearize(z)
    value = merit(r_m, r_g, r_h)
    change = math.inf
    for iteration in range(max_iterations + 1):
        res_m = float(np.linalg.norm(r_m)) / r_ref
        res_f = max(float(np.linalg.norm(r_g)), float(np.linalg.norm(r_h))) / g_ref
        if res_m <= rtol_m and res_f <= rtol_f and change <= change_rtol:
            return z, loc
        if iteration == max_iterations:
            raise _NewtonFailure(f"not converged in {max_iterations} iterations")
        t0 = time.perf_counter()
        try:
            dz = solver(jac, -np.concatenate([r_m, r_g, r_h]))
        except Exception as exc:  # a singular or failed linear solve
            raise _NewtonFailure(f"linear solve failed: {exc}") from exc
        solve_time = time.perf_counter() - t0
        if not np.all(np.isfinite(dz)):
            raise _NewtonFailure("the linear solve returned non-finite values")
        alpha, accepted = 1.0, None
        while alpha >= 1.0 / 16:
            trial = z + alpha * dz
            value_trial = merit(*coupled.residual(trial)[:3])
            if np.isfinite(value_trial) and value_trial <= (1.0 - 1e-4 * alpha) * value:
                accepted = trial
                break
            alpha *= 0.5
        if accepted is None:
            raise _NewtonFailure(f"the line search failed (|R_m|/R_ref = {res_m:.3e}, |R_g|/G_ref = {res_f:.3e})")
        _, dg, dh = coupled.split(alpha * dz)
        change = max(fluid.norm(dg), fluid.norm(dh)) / (fluid.norm(coupled.split(accepted)[1]) or 1.0)
        z = accepted
        r_m, r_g, r_h, jac, loc = coupled.linearize(z)
        value = merit(r_m, r_g, r_h)
        res_m = float(np.linalg.norm(r_m)) / r_ref
        history.append(IterationRecord(len(history) + 1, coupled.reg.epsilon, coupled.coupling, "fluidity-newton",
                                       iteration + 1, res_m * r_ref, res_m, math.inf, alpha, 0.0, solve_time))
        if progress:
            res_f = max(float(np.linalg.norm(r_g)), float(np.linalg.norm(r_h))) / g_ref
            print(f"[fluidity] coupling {coupled.coupling:.4f} newton {iteration + 1:2d} |R_m|/R_ref = {res_m:.3e} "
                  f"|R_g|/G_ref = {res_f:.3e} |dg|/|g| = {change:.3e} alpha = {alpha:g}", flush=True)
    raise _NewtonFailure("unreachable")


def solve_monolithic(coupled: CoupledFluidity, z0, solver, rtol: float, change_rtol: float,
                     max_iterations: int, r_ref: float, progress: bool = False, history=None,
                     momentum_rtol: float | None = None, intermediate_rtol: float = 1e-3,
                     step_iterations: int = 8, first_step: float = 0.25, min_step: float = 1.0 / 256):
    """Newton on ``z`` from the local solution ``z0`` (which solves the coupling ``lambda = 0``
    exactly), by natural continuation in ``lambda`` from 0 to 1: each step Newton from the last
    converged ``z`` (to ``intermediate_rtol``; at ``lambda = 1`` to ``rtol``, ``momentum_rtol``
    and ``change_rtol``) within ``step_iterations``; a failed step is retried at half its size
    (down to ``min_step``), a step that converged in 3 iterations or fewer doubles the next.
    ``max_iterations`` bounds the Newton iterations of the whole solve.

    Returns ``(z, local, history)``; raises :class:`SolveDivergedError` (with the history and
    the last converged iterate as its state)."""
    history = [] if history is None else history
    coupled.coupling = 0.0
    loc = coupled._local(coupled.driver.full(coupled.split(z0)[0]), coupled.split(z0)[2])
    g_ref = float(np.linalg.norm(asm(coupled._forms["source"], coupled.fluid.basis, f=loc["c"] * loc["g_loc"]))) or 1.0
    final = (rtol if momentum_rtol is None else momentum_rtol, rtol, change_rtol)
    loose = (intermediate_rtol, intermediate_rtol, math.inf)
    z, lam, step = z0, 0.0, first_step
    while True:
        target = min(1.0, lam + step)
        coupled.coupling = target
        budget = max_iterations - len(history)
        try:
            if budget <= 0:
                raise _NewtonFailure(f"{max_iterations} Newton iterations in all")
            before = len(history)
            z_new, loc = _newton(coupled, z, solver, r_ref, g_ref, final if target == 1.0 else loose,
                                 min(step_iterations, budget), history, progress)
        except _NewtonFailure as exc:
            step *= 0.5
            if step < min_step or budget <= 0:
                raise SolveDivergedError(
                    f"nonlocal fluidity (monolithic Newton): the continuation in the coupling stopped at "
                    f"{lam:.4g} ({exc}); what to try: scheme = 'staggered', a smaller A or a larger xi_max",
                    history, (len(history), coupled.reg.epsilon, lam), z) from None
            if progress:
                print(f"[fluidity] coupling {target:.4f} failed ({exc}): step {step:g}", flush=True)
            continue
        z, lam = z_new, target
        if lam == 1.0:
            return z, loc, history
        if len(history) - before <= 3:
            step *= 2.0

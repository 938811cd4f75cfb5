"""Nonlinear driver of the steady flow solver: continuation, pseudo-transient steps, Newton.

Per continuation step (regularization ``epsilon`` from ``epsilon_start`` down to ``epsilon``,
inertia ramped over ``inertia_steps``; :func:`continuation_steps`):

1. (first step only) a constant-viscosity Stokes solve as the initial state;
2. pseudo-transient continuation: ``(J_picard + M/dtau) dy = -R`` with the viscosity lagged,
   ``M`` the velocity mass matrix ``rho``, ``dtau`` grown by switched evolution relaxation
   until ``|R| < switch_tolerance * R_ref``;
3. Newton with the full non-symmetric Jacobian and a backtracking line search on ``|R|``;
   a failed line search falls back to pseudo-transient steps. A later continuation step whose
   Newton line search fails is first split in ``epsilon`` (geometric mean, up to two levels).

``R_ref`` is the norm of the reduced residual of the initial state ``x = lift`` (the loads).
Convergence: ``|R| <= rtol * R_ref``. Failure raises :class:`SolveDivergedError` carrying the
history and the last continuation step reached.

The driver works on any problem object with the interface of :class:`hopperfem.flow.FlowProblem`
(``constraints``, ``residual``, ``linearize_parts`` -> ``(R, element blocks by name, boundary
blocks)``, ``assembler``, ``mass``, ``viscosity``, ``fields``, ``mesh``); a block named in
``assembler.element_entries()`` but absent from the element blocks is zero, except ``"pu"``,
which is then the constant divergence block.

:func:`newton` is the plain Newton iteration with a backtracking line search on the free-DOF
residual norm that the static (load steps) and transient (time steps) solvers use per step.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from hopperfem import element_kernels
from hopperfem.constants import STANDARD_GRAVITY
from hopperfem.material import Regularization


@dataclass(frozen=True)
class IterationRecord:
    """One nonlinear iteration."""

    step: int  # continuation step index
    epsilon: float  # [1/s]
    inertia: float  # inertia scale of the step
    stage: str  # "start", "ptc" or "newton"
    iteration: int  # within the stage
    residual: float  # |R| after the iteration
    relative_residual: float  # |R| / R_ref
    pseudo_time_step: float  # dtau [s] (inf for Newton)
    step_length: float  # line-search factor
    assembly_time: float  # [s]
    solve_time: float  # [s]


class SolveDivergedError(RuntimeError):
    """The nonlinear solve failed; ``history`` holds every iteration, ``last_step`` the last
    continuation step reached (``(index, epsilon, inertia)``) and ``state`` the last iterate."""

    def __init__(self, message, history, last_step, state=None):
        lines = [message, f"last continuation step: {last_step}", "residual history (stage, it, |R|/R_ref):"]
        lines += [f"  {r.step} {r.stage} {r.iteration} {r.relative_residual:.3e}" for r in history[-15:]]
        super().__init__("\n".join(lines))
        self.history = list(history)
        self.last_step = last_step
        self.state = state



WHAT_TO_TRY = (
    "what to try: start from a coarser mesh's solution (mesh sequencing: "
    "hopperfem.sequencing.solve_sequence, or solve_steady(coarse=coarse_result)); a plane hopper "
    "on its symmetric half (hopperfem.symmetry.half_mesh, hopper_conditions(symmetric_half=True)); "
    "more continuation steps (SolverOptions.epsilon_steps) or a larger final regularization "
    "(epsilon); a mesh within the size rule of docs/meshing.md; more iterations "
    "(max_ptc_iterations, max_newton_iterations) only if the residual history above still falls")
"""Advice carried by the messages of a steady solve that ran out of iterations."""


def regularization_of(material, options):
    default = material.default_regularization(abs(options.gravity_vector[1]) or STANDARD_GRAVITY)
    return Regularization(
        epsilon=options.epsilon if options.epsilon is not None else default.epsilon,
        eta_min=options.eta_min if options.eta_min is not None else default.eta_min,
        eta_max=options.eta_max if options.eta_max is not None else default.eta_max,
    )


def continuation_steps(reg, options):
    eps_final = reg.epsilon
    eps_start = options.epsilon_start if options.epsilon_start is not None else 100.0 * eps_final
    if options.epsilon_steps == 1:
        epsilons = [eps_final]
    else:
        epsilons = list(np.geomspace(eps_start, eps_final, options.epsilon_steps))
    steps = []
    if options.inertia and options.inertia_steps > 1:
        for k in range(1, options.inertia_steps):
            steps.append((epsilons[0], k / options.inertia_steps))
    full = 1.0 if options.inertia else 0.0
    steps += [(eps, full) for eps in epsilons]
    return steps



class ContinuationDriver:
    """Pseudo-transient continuation and Newton on the reduced unknowns."""

    def __init__(self, problem, solver, options):
        self.problem, self.solver, self.options = problem, solver, options
        self.T = problem.constraints.transform
        self.TT = self.T.T.tocsr()
        self.lift = problem.constraints.lift
        self.history: list[IterationRecord] = []
        self.assembly_time = 0.0
        self.solve_time = 0.0
        self.r_ref = None
        height = np.ptp(problem.mesh.p[1]) + np.ptp(problem.mesh.p[0])
        g = math.hypot(*options.gravity_vector) or STANDARD_GRAVITY
        self.dtau0 = options.pseudo_time_step or 1e-2 * math.sqrt(height / g)
        self.dtau_last = self.dtau0
        self._build_reduction()

    def full(self, y):
        return self.T @ y + self.lift

    def _residual(self, y, reg, inertia, constant=None):
        t0 = time.perf_counter()
        r = self.TT @ self.problem.residual(self.full(y), reg, inertia, constant)
        self.assembly_time += time.perf_counter() - t0
        return r

    def _build_reduction(self):
        """Index maps from the element blocks to the one sparsity pattern of every reduced
        Jacobian ``T^T J T``. Each row of ``T`` has at most one entry (a kept DOF, or one
        component of a wall node's tangential unknown), so an entry ``J_ij`` lands at
        ``(c(i), c(j))`` with weight ``w_i w_j``: the reduced matrix is one ``bincount``, with a
        pattern that never changes (a direct solver reuses its symbolic analysis)."""
        T = self.T.tocsr()
        n_full, n_red = T.shape
        counts = np.diff(T.indptr)
        if counts.max() > 1:
            raise RuntimeError("internal error: a constraint row couples two reduced unknowns")
        col_of = np.full(n_full, -1, dtype=np.int64)
        weight = np.zeros(n_full)
        has = counts == 1
        col_of[has] = T.indices[T.indptr[:-1][has]]
        weight[has] = T.data[T.indptr[:-1][has]]
        self._col_of, self._weight, self._n_red = col_of, weight, n_red
        segments, keys_all = {}, []
        for name, (rows, cols) in self.problem.assembler.element_entries().items():
            keys, w = self._keys(rows.ravel(), cols.ravel())
            segments[name] = (keys, w)
            keys_all.append(keys[keys >= 0])
        diagonal = np.arange(n_red, dtype=np.int64) * (n_red + 1)
        unique = np.sort(np.concatenate(keys_all + [diagonal]))
        unique = unique[np.concatenate([[True], np.diff(unique) != 0])]
        self._unique = unique
        self._indices = (unique % n_red).astype(np.int32)
        self._indptr = np.searchsorted(unique // n_red, np.arange(n_red + 1)).astype(np.int32)
        self._segments = {}
        for name, (keys, w) in segments.items():
            position = np.searchsorted(unique, np.maximum(keys, 0))
            self._segments[name] = (np.where(keys >= 0, position, 0), np.where(keys >= 0, w, 0.0))
        self._pu_data = self._bincount("pu", self.problem.assembler.divergence_elements())
        self._mass_data = self._sparse_data(self.problem.mass, 0, 0)
        # boundary/extra blocks that never change (the problem's ``constant_extras``, e.g. the
        # pressure-jump stabilization): reduced once, added by identity in every linearization
        self._constant_data = {id(m): (m, row, col, self._sparse_data(m, row, col))
                               for m, row, col in getattr(self.problem, "constant_extras", ())}

    def _keys(self, rows, cols):
        rr, cc = self._col_of[rows], self._col_of[cols]
        ok = (rr >= 0) & (cc >= 0)
        keys = np.where(ok, rr * self._n_red + cc, -1)
        return keys, np.where(ok, self._weight[rows] * self._weight[cols], 0.0)

    def _bincount(self, name, blocks, out=None):
        """Add the element blocks ``name`` into the reduced data ``out`` (new zeros if None)."""
        position, w = self._segments[name]
        out = np.zeros(self._unique.size) if out is None else out
        element_kernels.scatter_add(position, w, np.ascontiguousarray(blocks, dtype=np.float64).ravel(), out)
        return out

    def _sparse_data(self, matrix, row_offset, col_offset):
        coo = matrix.tocoo()
        keys, w = self._keys(coo.row.astype(np.int64) + row_offset, coo.col.astype(np.int64) + col_offset)
        ok = keys >= 0
        position = np.searchsorted(self._unique, keys[ok])
        if position.size and (position.max() >= self._unique.size
                              or np.any(self._unique[position] != keys[ok])):
            raise RuntimeError("internal error: Jacobian entry outside the element sparsity pattern")
        return np.bincount(position, weights=w[ok] * coo.data[ok], minlength=self._unique.size)

    def _matrix(self, data):
        return sp.csr_matrix((data, self._indices, self._indptr), shape=(self._n_red, self._n_red))

    def _add_mass(self, j, factor):
        """``j + factor M`` (same pattern)."""
        return self._matrix(j.data + factor * self._mass_data)

    def _linearize(self, y, reg, inertia, newton, constant=None):
        t0 = time.perf_counter()
        r, blocks, extras = self.problem.linearize_parts(self.full(y), reg, inertia, newton, constant)
        r = self.TT @ r
        data = self._pu_data.copy() if "pu" not in blocks else np.zeros(self._unique.size)
        for name, element_matrices in blocks.items():
            self._bincount(name, element_matrices, out=data)
        for matrix, row, col in extras:
            cached = self._constant_data.get(id(matrix))
            if cached is not None and cached[0] is matrix and cached[1:3] == (row, col):
                data += cached[3]
            else:
                data += self._sparse_data(matrix, row, col)
        j = self._matrix(data)
        dt = time.perf_counter() - t0
        self.assembly_time += dt
        return r, j, dt

    def _solve(self, matrix, rhs):
        t0 = time.perf_counter()
        try:
            dy = self.solver(matrix, rhs)
        except Exception as exc:  # a singular or failed linear solve ends the nonlinear solve
            raise _LinearFailure(str(exc)) from exc
        dt = time.perf_counter() - t0
        self.solve_time += dt
        if not np.all(np.isfinite(dy)):
            raise _LinearFailure("linear solve returned non-finite values")
        return dy, dt

    def _solve_pair(self, matrix, rhs, rhs2):
        """``(matrix^-1 rhs, matrix^-1 rhs2, seconds)``: one factorization when the solver has
        ``solve_again`` (:class:`hopperfem.linalg.PardisoSolver`), else two solves."""
        x, ts = self._solve(matrix, rhs)
        again = getattr(self.solver, "solve_again", None)
        if again is None:
            x2, ts2 = self._solve(matrix, rhs2)
            return x, x2, ts + ts2
        t0 = time.perf_counter()
        try:
            x2 = again(rhs2)
        except Exception as exc:
            raise _LinearFailure(str(exc)) from exc
        dt = time.perf_counter() - t0
        self.solve_time += dt
        if not np.all(np.isfinite(x2)):
            raise _LinearFailure("linear solve returned non-finite values")
        return x, x2, ts + dt

    def _record(self, step, reg, inertia, stage, it, res, dtau, alpha, ta, ts):
        rec = IterationRecord(step, reg.epsilon, inertia, stage, it, float(res),
                              float(res / self.r_ref), float(dtau), float(alpha), ta, ts)
        self.history.append(rec)
        if self.options.progress:
            print(f"[flow] step {step} eps={reg.epsilon:.3g} inertia={inertia:.2f} {stage:6s} "
                  f"it {it:3d} |R|/R0={rec.relative_residual:.3e} dtau={dtau:.3g} alpha={alpha:.3g}",
                  flush=True)

    def _initial_viscosity(self, reg):
        if self.options.initial_viscosity is not None:
            return self.options.initial_viscosity
        if math.isfinite(reg.eta_max) and reg.eta_min > 0:
            return math.sqrt(reg.eta_min * reg.eta_max)
        eta, _, _ = self.problem.viscosity(self.problem.fields(self.lift), reg)
        return float(np.median(eta)) or 1.0

    def stokes_start(self, first_step, reg, viscosity=None):
        """Stokes (no inertia) from ``x = lift``: one linear solve, with a constant viscosity, or
        with ``viscosity`` ((ne, nq) [Pa s], e.g. a coarser solution's: a Picard step) frozen."""
        eta0 = self._initial_viscosity(reg) if viscosity is None else viscosity
        y = np.zeros(self.T.shape[1])
        r, j, ta = self._linearize(y, reg, 0.0, newton=True, constant=eta0)
        self.r_ref = float(np.linalg.norm(r)) or 1.0
        try:
            dy, ts = self._solve(j, -r)
        except _LinearFailure as exc:
            raise SolveDivergedError(f"the constant-viscosity start failed: {exc}", self.history,
                                     (0, reg.epsilon, 0.0)) from None
        y = y + dy
        r_new = self._residual(y, reg, 0.0, constant=eta0)
        self._record(0, reg, 0.0, "start", 0, np.linalg.norm(r_new), math.inf, 1.0, ta, ts)
        return y

    def continue_to(self, y, step, reg, inertia, rtol, eps_done, newton_first=False, depth=0):
        """One continuation step from the solution ``y`` at ``eps_done`` (None: no previous step).

        A step that starts with Newton and whose first line search fails is split: the solve
        goes to the geometric mean of the two regularizations first (Newton again, at the
        intermediate tolerance) and then on, up to ``_MAX_SPLITS`` levels deep; after that the
        failed line search falls back to pseudo-time steps as in :meth:`converge`. On fine
        meshes this replaces tens of slowly converging pseudo-time (Picard-like) steps by a
        few Newton steps."""
        can_split = (eps_done is not None and depth < _MAX_SPLITS and self.options.newton
                     and eps_done > reg.epsilon)
        if not can_split:
            return self.converge(y, step, reg, inertia, rtol, newton_first)
        try:
            return self.converge(y, step, reg, inertia, rtol, newton_first, stall=True)
        except NewtonStall:
            pass
        eps_mid = math.sqrt(eps_done * reg.epsilon)
        reg_mid = dataclasses.replace(reg, epsilon=eps_mid)
        rtol_mid = max(self.options.intermediate_rtol, rtol)
        y = self.continue_to(y, step, reg_mid, inertia, rtol_mid, eps_done, newton_first, depth + 1)
        return self.continue_to(y, step, reg, inertia, rtol, eps_mid, newton_first, depth + 1)

    def converge(self, y, step, reg, inertia, rtol, newton_first=False, stall=False, max_newton=None):
        """Drive the residual of one continuation step below ``rtol * R_ref``.

        The first step starts with pseudo-transient continuation; later steps start with
        Newton from the previous solution and fall back to pseudo-time steps (with the last
        pseudo-time step) when the line search fails, or, with ``stall``, raise
        :class:`NewtonStall` when a Newton line search of the step fails. ``max_newton``
        (default ``options.max_newton_iterations``) bounds the Newton iterations of this call."""
        opts = self.options
        if self.r_ref is None:
            self.r_ref = float(np.linalg.norm(self._residual(0 * y, reg, inertia))) or 1.0
        target = rtol * self.r_ref
        switch = opts.switch_tolerance * self.r_ref
        last = (step, reg.epsilon, inertia)
        newton_limit = opts.max_newton_iterations if max_newton is None else int(max_newton)
        ptc_left, newton_left = opts.max_ptc_iterations, newton_limit
        stage = "newton" if ((step > 0 or newton_first) and opts.newton) else "ptc"
        dtau = self.dtau_last if step > 0 else self.dtau0
        it = 0
        try:
            r, j, ta = self._linearize(y, reg, inertia, newton=stage == "newton" or opts.ptc_newton)
            res = np.linalg.norm(r)
            if not np.isfinite(res):
                raise _LinearFailure("non-finite residual")
            while res > target:
                if stage == "ptc":
                    if ptc_left <= 0:
                        raise SolveDivergedError("pseudo-transient continuation did not converge within "
                                                 f"{opts.max_ptc_iterations} iterations; {WHAT_TO_TRY}",
                                                 self.history, last, self.full(y))
                    ptc_left -= 1
                    dy, ts = self._solve(self._add_mass(j, 1.0 / dtau), -r)
                    y = y + dy
                    res_old = res
                    go_newton = opts.newton and res_old < switch
                    r, j, ta = self._linearize(y, reg, inertia, newton=self.options.ptc_newton)
                    res = np.linalg.norm(r)
                    if not np.isfinite(res) or res > opts.divergence_factor * self.r_ref:
                        raise SolveDivergedError(
                            f"pseudo-transient continuation diverged: |R|/R_ref = {res / self.r_ref:.3g} "
                            f"(a steady state may not exist, e.g. free fall through a full-width outlet)",
                            self.history, last, self.full(y))
                    it += 1
                    self._record(step, reg, inertia, "ptc", it, res, dtau, 1.0, ta, ts)
                    ratio = res_old / max(res, 1e-300)
                    # switched evolution relaxation, asymmetric: grow with the square of the
                    # residual reduction (at least 1.2x), hold on a small rise, cut by at least
                    # half on a rise above 5 % (a symmetric rule lets lagged-viscosity steps
                    # settle into a two-cycle that never converges)
                    if ratio >= 1.0:
                        dtau *= min(max(ratio * ratio, 1.2), opts.max_pseudo_time_step_growth)
                    elif ratio < 0.95:
                        dtau *= max(0.5 * ratio, 0.1)
                    self.dtau_last = dtau
                    if go_newton and res < switch:
                        stage, it = "newton", 0
                        r, j, ta = self._linearize(y, reg, inertia, newton=True)
                else:
                    if newton_left <= 0:
                        raise SolveDivergedError("Newton did not converge within "
                                                 f"{newton_limit} iterations; {WHAT_TO_TRY}",
                                                 self.history, last, self.full(y))
                    newton_left -= 1
                    dy, ts = self._solve(j, -r)
                    alpha, y_new, r_new = 1.0, None, None
                    while alpha >= 1.0 / 16:
                        y_try = y + alpha * dy
                        r_try = self._residual(y_try, reg, inertia)
                        res_try = np.linalg.norm(r_try)
                        if np.isfinite(res_try) and res_try <= (1.0 - 1e-4 * alpha) * res:
                            y_new = y_try
                            break
                        alpha *= 0.5
                    it += 1
                    if y_new is None:  # line search failed: back to pseudo-time steps
                        self._record(step, reg, inertia, "newton", it, res, math.inf, 0.0, ta, ts)
                        if stall:
                            raise NewtonStall()
                        stage, it = "ptc", 0
                        switch = min(switch, 0.1 * res)
                        dtau = self.dtau0  # restart pseudo-time cautiously
                        r, j, ta = self._linearize(y, reg, inertia, newton=self.options.ptc_newton)
                        continue
                    y = y_new
                    r, j, ta = self._linearize(y, reg, inertia, newton=True)
                    res = np.linalg.norm(r)
                    self._record(step, reg, inertia, "newton", it, res, math.inf, alpha, ta, ts)
        except _LinearFailure as exc:
            raise SolveDivergedError(f"linear solve failed: {exc}", self.history, last,
                                     self.full(y)) from None
        return y


class _LinearFailure(Exception):
    pass


class NewtonStall(Exception):
    """A Newton line search failed in a step that may be split (``ContinuationDriver.continue_to``,
    the dilatancy path of :func:`hopperfem.flow.solve_steady`)."""


_MAX_SPLITS = 2  # levels of continuation-step splitting before the pseudo-time fallback


@dataclass
class NewtonResult:
    """Outcome of :func:`newton`.

    converged : bool · x : the last accepted iterate · data : what ``evaluate`` returned with the
    residual at ``x`` · residuals : ``|R_free| / reference`` after every evaluation at an
    accepted iterate (the first is the start) · iterations : Newton updates made · reason : why
    it failed ("" when converged).
    """

    converged: bool
    x: np.ndarray
    data: object
    residuals: list
    iterations: int
    reason: str = ""


def newton(evaluate, jacobian, linear_solve, x0, free, reference, rtol, max_iterations, *,
           residual=None, line_search_steps=5, min_step_length=0.1) -> NewtonResult:
    """Newton iteration on the DOFs ``free`` with a backtracking line search.

    evaluate(x) -> (R, data): full residual vector and anything the Jacobian needs;
    jacobian(data) -> sparse full matrix (sliced to ``free`` here); linear_solve(A, b) -> x;
    residual(x) -> R, optional cheaper residual for the line search (then ``evaluate`` is
    called again at the accepted point; without it the line search's evaluation is reused).
    Converged when ``|R_free| <= rtol * reference``. Each update ``x + alpha dx`` takes the
    first ``alpha`` in 1, 1/2, ... (at most ``line_search_steps`` trials) whose residual norm is
    below the current one or with ``alpha < min_step_length``. A non-finite residual or solve
    ends the iteration unconverged; the caller decides (cut the step, raise).
    """
    x = x0
    r, data = evaluate(x)
    norm = float(np.linalg.norm(r[free]))
    residuals = [norm / reference]
    for it in range(max_iterations + 1):
        if not np.isfinite(norm):
            return NewtonResult(False, x, data, residuals, it, "the residual is not finite")
        if norm <= rtol * reference:
            return NewtonResult(True, x, data, residuals, it)
        if it == max_iterations:
            break
        delta = np.zeros_like(x)
        delta[free] = linear_solve(jacobian(data)[free][:, free], -r[free])
        if not np.all(np.isfinite(delta)):
            return NewtonResult(False, x, data, residuals, it,
                                "the linear solve returned non-finite values (singular tangent?)")
        alpha = 1.0
        for _ in range(line_search_steps):
            candidate = x + alpha * delta
            if residual is None:
                evaluated = evaluate(candidate)
                r_c = evaluated[0]
            else:
                r_c = residual(candidate)
            candidate_norm = float(np.linalg.norm(r_c[free]))
            if candidate_norm < norm or alpha < min_step_length:
                break
            alpha *= 0.5
        x = candidate
        r, data = evaluated if residual is None else evaluate(x)
        norm = float(np.linalg.norm(r[free]))
        residuals.append(norm / reference)
    return NewtonResult(False, x, data, residuals, max_iterations,
                        f"Newton did not reach rtol {rtol:g} in {max_iterations} iterations")

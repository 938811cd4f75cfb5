"""Steady viscoplastic flow solver: Taylor–Hood P2/P1, pseudo-transient continuation, Newton.

Entry point: :func:`solve_steady` ``(mesh, material, boundary_conditions, options) -> FlowResult``.

Boundary conditions are a mapping ``{boundary name: condition}`` whose names must be boundaries
of the mesh (``mesh.boundaries``), covering every boundary facet. Kinematic conditions are
imposed strongly through a linear map ``x = T y + lift`` from reduced unknowns ``y``:

* :class:`NoSlip`, :class:`Velocity` -- both velocity components prescribed;
* :class:`FreeSlip`, :class:`Symmetry` (the axis), :class:`CoulombFriction` -- no penetration
  ``u·n = 0``: the normal component of each wall node is eliminated (the node normal is the
  facet-length-weighted mean of its facets' normals, which keeps the wall flux exactly zero;
  where two facets meet at more than 60 degrees the node is fixed);
* :class:`ParallelFlow` -- tangential velocity zero (``u × n = 0``), normal traction given.

Tractions are weak: :class:`TractionFree`, :class:`Surcharge` (compressive normal load),
:class:`Traction` (any given traction) and the Coulomb wall friction
``t_t = -mu_w p+ u_t / sqrt(u_t^2 + eps_u^2)`` (weakly imposed as a boundary integral; the
compressive normal stress is approximated by the pressure).

Nonlinear solve, per continuation step (regularization ``epsilon`` from ``epsilon_start`` down
to ``epsilon``, inertia ramped over ``inertia_steps``):

1. (first step only) a constant-viscosity Stokes solve as the initial state;
2. pseudo-transient continuation: ``(J_picard + M/dtau) dy = -R`` with the viscosity lagged,
   ``M`` the velocity mass matrix ``rho``, ``dtau`` grown by switched evolution relaxation
   (``dtau <- dtau * R_old / R_new``, bounded growth) until ``|R| < switch_tolerance * R_ref``;
3. Newton with the full non-symmetric Jacobian (``∂eta/∂|gamma_dot|^2``, ``∂eta/∂p``, both
   convective terms, friction derivatives) and a backtracking line search on ``|R|``;
   a failed line search falls back to pseudo-transient steps. A later continuation step whose
   Newton line search fails is first split in ``epsilon`` (geometric mean, up to two levels),
   which on fine meshes is far cheaper than the pseudo-time fallback.

``R_ref`` is the norm of the reduced residual of the initial state ``x = lift`` (the loads).
Convergence: ``|R| <= rtol * R_ref``. Failure raises :class:`SolveDivergedError` carrying the
history and the last continuation step reached.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector, FacetBasis, asm

from hopperfem import forms, kinematics
from hopperfem.boundaries import AXIS, OUTLET, TOP, WALL
from hopperfem.constants import STANDARD_GRAVITY
from hopperfem.material import Material, Regularization

# ------------------------------------------------------------------ boundary conditions


@dataclass(frozen=True)
class NoSlip:
    """``u = 0``."""


@dataclass(frozen=True)
class Velocity:
    """``u = value``: a constant 2-tuple [m/s] or a callable ``x (2, n) -> (2, n)``."""

    value: object = (0.0, 0.0)


@dataclass(frozen=True)
class FreeSlip:
    """``u·n = 0``, zero tangential traction."""


@dataclass(frozen=True)
class Symmetry:
    """A symmetry line or the axis ``r = 0``: ``u·n = 0``, zero tangential traction."""


@dataclass(frozen=True)
class CoulombFriction:
    """``u·n = 0`` and ``t_t = -mu_w p+ u_t / sqrt(u_t^2 + slip_velocity^2)``.

    mu_w : float [-] >= 0  wall friction coefficient
    slip_velocity : float [m/s] > 0  regularization ``eps_u`` of the slip direction
    """

    mu_w: float
    slip_velocity: float = 1e-3

    def __post_init__(self):
        if not (math.isfinite(self.mu_w) and self.mu_w >= 0):
            raise ValueError(f"mu_w = {self.mu_w!r} is outside the allowed range: >= 0")
        if not self.slip_velocity > 0:
            raise ValueError(f"slip_velocity = {self.slip_velocity!r} is outside the allowed range: > 0 [m/s]")


@dataclass(frozen=True)
class TractionFree:
    """``sigma·n = 0`` (outlet, free top)."""


@dataclass(frozen=True)
class Surcharge:
    """A compressive normal load ``sigma·n = -pressure n`` [Pa]."""

    pressure: float

    def __post_init__(self):
        if not math.isfinite(self.pressure):
            raise ValueError(f"surcharge pressure = {self.pressure!r} must be finite [Pa]")


@dataclass(frozen=True)
class Traction:
    """``sigma·n = function(x, n)`` with ``x, n`` of shape (2, ...) returning (2, ...) [Pa]."""

    function: Callable


@dataclass(frozen=True)
class ParallelFlow:
    """``u × n = 0`` (flow along the normal only) and normal stress ``-pressure`` [Pa], a float
    or a callable ``x (2, ...) -> (...)``: the end of a fully developed channel or layer."""

    pressure: object = 0.0


_KINEMATIC = (NoSlip, Velocity, FreeSlip, Symmetry, CoulombFriction, ParallelFlow)
_NORMAL_LOADED = (TractionFree, Surcharge, Traction, ParallelFlow)
CONDITIONS = _KINEMATIC + (TractionFree, Surcharge, Traction)


def hopper_conditions(wall: str | float = "no_slip", surcharge: float = 0.0,
                      axisymmetric: bool = False, slip_velocity: float = 1e-3) -> dict:
    """The standard hopper conditions: wall (``"no_slip"``, ``"free_slip"`` or a friction
    coefficient ``mu_w``), traction-free outlet, free or surcharged top, axis symmetry."""
    if wall == "no_slip":
        wall_bc = NoSlip()
    elif wall == "free_slip":
        wall_bc = FreeSlip()
    elif isinstance(wall, (int, float)) and not isinstance(wall, bool):
        wall_bc = CoulombFriction(float(wall), slip_velocity)
    else:
        raise ValueError(f"wall = {wall!r} must be 'no_slip', 'free_slip' or a friction coefficient >= 0")
    bcs = {WALL: wall_bc, OUTLET: TractionFree(), TOP: Surcharge(surcharge) if surcharge else TractionFree()}
    if axisymmetric:
        bcs[AXIS] = Symmetry()
    return bcs


# ------------------------------------------------------------------ options, results, errors


@dataclass(frozen=True)
class SolverOptions:
    """Options of :func:`solve_steady` (SI units).

    axisymmetric : bool                 (r, z) coordinates, r = x[0] >= 0
    gravity : (float, float) [m/s^2]    body acceleration
    inertia : bool                      keep rho (u·∇)u
    epsilon : float | None [1/s]        final rate regularization (None: the material default)
    epsilon_start : float | None [1/s]  first continuation value (None: 100 * epsilon)
    epsilon_steps : int >= 1            number of continuation values (geometric)
    eta_min, eta_max : float | None [Pa s]  viscosity floor and cap (None: material default)
    inertia_steps : int >= 1            inertia ramp factors k/n, k = 1..n, in the first step
    initial_viscosity : float | None [Pa s] constant viscosity of the start (None: sqrt(eta_min eta_max)
                                        bounded by the material's regularized value)
    pseudo_time_step : float | None [s] first dtau (None: 1e-2 sqrt(L/g), L the mesh height)
    max_pseudo_time_step_growth : float > 1
    switch_tolerance : float            relative residual below which Newton takes over (5e-2;
                                        with 1e-2 the 100k-unknown wedge needed 11 more steps)
    rtol : float                        final relative residual
    intermediate_rtol : float           relative residual of intermediate continuation steps
    max_ptc_iterations, max_newton_iterations : int
    divergence_factor : float           stop when |R| exceeds this multiple of R_ref
    newton : bool                       polish with Newton (else pseudo-transient to the end)
    ptc_newton : bool                   pseudo-time steps with the Newton matrix instead of the
                                        lagged-viscosity (Picard) one: about half the iterations
                                        on the standard hoppers, but diverged for mu_w = 1 and the
                                        Bingham channel, hence off by default
    intorder : int                      quadrature order
    progress : bool                     print one line per iteration
    """

    axisymmetric: bool = False
    gravity: tuple[float, float] = (0.0, -STANDARD_GRAVITY)
    inertia: bool = True
    epsilon: float | None = None
    epsilon_start: float | None = None
    epsilon_steps: int = 3
    eta_min: float | None = None
    eta_max: float | None = None
    inertia_steps: int = 1
    initial_viscosity: float | None = None
    pseudo_time_step: float | None = None
    max_pseudo_time_step_growth: float = 3.0
    switch_tolerance: float = 5e-2
    rtol: float = 1e-8
    intermediate_rtol: float = 1e-4
    max_ptc_iterations: int = 300
    divergence_factor: float = 1e4
    max_newton_iterations: int = 30
    newton: bool = True
    ptc_newton: bool = False
    intorder: int = 4
    progress: bool = False

    def __post_init__(self):
        checks = [
            ("epsilon", self.epsilon, self.epsilon is None or self.epsilon > 0, "> 0 [1/s] or None"),
            ("epsilon_start", self.epsilon_start,
             self.epsilon_start is None or self.epsilon_start > 0, "> 0 [1/s] or None"),
            ("epsilon_steps", self.epsilon_steps, int(self.epsilon_steps) >= 1, ">= 1"),
            ("inertia_steps", self.inertia_steps, int(self.inertia_steps) >= 1, ">= 1"),
            ("eta_min", self.eta_min, self.eta_min is None or self.eta_min >= 0, ">= 0 [Pa s] or None"),
            ("eta_max", self.eta_max, self.eta_max is None or self.eta_max > 0, "> 0 [Pa s] or None"),
            ("initial_viscosity", self.initial_viscosity,
             self.initial_viscosity is None or self.initial_viscosity > 0, "> 0 [Pa s] or None"),
            ("pseudo_time_step", self.pseudo_time_step,
             self.pseudo_time_step is None or self.pseudo_time_step > 0, "> 0 [s] or None"),
            ("max_pseudo_time_step_growth", self.max_pseudo_time_step_growth,
             self.max_pseudo_time_step_growth > 1, "> 1"),
            ("switch_tolerance", self.switch_tolerance, 0 < self.switch_tolerance < 1, "in (0, 1)"),
            ("rtol", self.rtol, 0 < self.rtol < 1, "in (0, 1)"),
            ("intermediate_rtol", self.intermediate_rtol, 0 < self.intermediate_rtol < 1, "in (0, 1)"),
            ("max_ptc_iterations", self.max_ptc_iterations, self.max_ptc_iterations >= 0, ">= 0"),
            ("divergence_factor", self.divergence_factor, self.divergence_factor > 1, "> 1"),
            ("max_newton_iterations", self.max_newton_iterations, self.max_newton_iterations >= 0, ">= 0"),
            ("intorder", self.intorder, 2 <= self.intorder <= 10, "in [2, 10]"),
        ]
        for name, value, ok, allowed in checks:
            if not ok:
                raise ValueError(f"{name} = {value!r} is outside the allowed range: {allowed}")
        if len(self.gravity) != 2 or not all(math.isfinite(g) for g in self.gravity):
            raise ValueError(f"gravity = {self.gravity!r} must be two finite numbers [m/s^2]")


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


@dataclass
class FlowResult:
    """The steady flow. ``velocity`` holds the DOFs of ``velocity_basis`` (vector P2),
    ``pressure`` those of ``pressure_basis`` (P1) [m/s, Pa]."""

    mesh: object
    velocity_basis: Basis
    pressure_basis: Basis
    velocity: np.ndarray
    pressure: np.ndarray
    material: Material
    regularization: Regularization
    boundary_conditions: dict
    options: SolverOptions
    history: list
    converged: bool
    timings: dict
    parameters: dict = field(default_factory=dict)
    discharge_rate: float | None = None

    @property
    def n_unknowns(self) -> int:
        return int(self.velocity.size + self.pressure.size)

    @property
    def axisymmetric(self) -> bool:
        return self.options.axisymmetric


# ------------------------------------------------------------------ linear solvers


def _pardiso():
    try:
        import pypardiso
    except ImportError:
        return None
    return pypardiso


def superlu_solver(matrix, rhs):
    """Sparse direct solve with SuperLU (``scipy.sparse.linalg.spsolve``, COLAMD ordering)."""
    return spla.spsolve(sp.csc_matrix(matrix), rhs)


class PardisoSolver:
    """MKL PARDISO (optional dependency ``pypardiso``) that keeps the symbolic analysis while the
    sparsity pattern stays the same (every Newton/pseudo-time matrix of one mesh): only the
    numerical factorization is redone. A solve whose relative residual exceeds ``check_tol``
    is redone with a fresh analysis."""

    def __init__(self, check_tol: float = 1e-8, threads: int = 1):
        pypardiso = _pardiso()
        if pypardiso is None:
            raise ValueError("linear solver 'pardiso' needs the optional package pypardiso")
        self._solver = pypardiso.PyPardisoSolver()
        # MKL's threads made PARDISO 5-8x slower on the 2-core test machine: one thread by default
        try:
            self._solver.libmkl.MKL_Set_Num_Threads(ctypes.c_int(int(threads)))
        except AttributeError:  # an MKL without the setter: leave its default
            pass
        self._pattern = None
        self.check_tol = check_tol

    def _same_pattern(self, a):
        if self._pattern is None:
            return False
        shape, indptr, indices = self._pattern
        return shape == a.shape and np.array_equal(indptr, a.indptr) and np.array_equal(indices, a.indices)

    def __call__(self, matrix, rhs):
        a = sp.csr_matrix(matrix, dtype=float)
        a.sort_indices()
        b = np.asfortranarray(np.asarray(rhs, dtype=float))
        solver = self._solver
        solver._check_A(a)
        reuse = self._same_pattern(a)
        solver.set_phase(23 if reuse else 13)
        x = solver._call_pardiso(a, b)
        scale = np.linalg.norm(b) or 1.0
        if reuse and not np.linalg.norm(a @ x - b) <= self.check_tol * scale:
            solver.set_phase(13)
            x = solver._call_pardiso(a, b)
        self._pattern = (a.shape, a.indptr.copy(), a.indices.copy())
        return x


def pardiso_solver(matrix, rhs):
    """One-off PARDISO solve (a fresh :class:`PardisoSolver`)."""
    return PardisoSolver()(matrix, rhs)


def direct_solver(matrix, rhs):
    """SuperLU, one-off (the default of :func:`solve_steady` is :func:`default_linear_solver`)."""
    return superlu_solver(matrix, rhs)


def default_linear_solver():
    """A :class:`PardisoSolver` when ``pypardiso`` is installed (several times faster here), else SuperLU."""
    return PardisoSolver() if _pardiso() is not None else superlu_solver


def iterative_solver(rtol: float = 1e-10, drop_tol: float = 1e-5, fill_factor: float = 30.0,
                     restart: int = 200, maxiter: int = 20):
    """GMRES preconditioned by an incomplete LU (``spilu``) of the whole matrix. Returns a
    ``solver(matrix, rhs)``; raises ``RuntimeError`` if GMRES does not converge."""

    def solve(matrix, rhs):
        matrix = sp.csc_matrix(matrix)
        ilu = spla.spilu(matrix, drop_tol=drop_tol, fill_factor=fill_factor)
        precond = spla.LinearOperator(matrix.shape, ilu.solve)
        x, info = spla.gmres(matrix, rhs, M=precond, rtol=rtol, restart=restart, maxiter=maxiter)
        if info != 0:
            raise RuntimeError(f"GMRES did not converge (info = {info})")
        return x

    return solve


# ------------------------------------------------------------------ constraints


@dataclass
class _Constraints:
    transform: sp.csr_matrix  # (n_full, n_reduced)
    lift: np.ndarray  # (n_full,)
    pressure_pinned: bool


def _outward_facet_normals(mesh, facets):
    a, b = mesh.p[:, mesh.facets[0, facets]], mesh.p[:, mesh.facets[1, facets]]
    t = b - a
    n = np.array([t[1], -t[0]]) / np.linalg.norm(t, axis=0)
    centre = mesh.p[:, mesh.t[:, mesh.f2t[0, facets]]].mean(axis=1)
    flip = np.sum(n * (0.5 * (a + b) - centre), axis=0) < 0
    n[:, flip] *= -1
    return n


def _validate_boundaries(mesh, bcs, axisymmetric):
    named = dict(mesh.boundaries or {})
    for name, bc in bcs.items():
        if name not in named:
            raise ValueError(
                f"boundary condition for {name!r}: the mesh has no boundary of that name "
                f"(mesh boundaries: {sorted(named)})")
        if not isinstance(bc, CONDITIONS):
            raise ValueError(f"boundary condition for {name!r} = {bc!r} is not one of "
                             f"{[c.__name__ for c in CONDITIONS]}")
    missing = sorted(set(named) - set(bcs))
    if missing:
        raise ValueError(f"mesh boundaries without a boundary condition: {missing} "
                         f"(given: {sorted(bcs)})")
    covered = np.zeros(mesh.facets.shape[1], dtype=bool)
    for name in bcs:
        covered[named[name]] = True
    uncovered = np.setdiff1d(mesh.boundary_facets(), np.nonzero(covered)[0])
    if uncovered.size:
        raise ValueError(f"{uncovered.size} boundary facets belong to no named boundary; "
                         f"name them in mesh.boundaries")
    if axisymmetric:
        r_min = mesh.p[0].min()
        size = np.ptp(mesh.p[0]) + np.ptp(mesh.p[1])
        if r_min < -1e-12 * size:
            raise ValueError(f"axisymmetric mesh has r = {r_min:.3g} < 0: the domain must lie in r >= 0")
        on_axis = mesh.boundary_facets()
        on_axis = on_axis[np.all(np.abs(mesh.p[0, mesh.facets[:, on_axis]]) < 1e-9 * size, axis=0)]
        sym = np.concatenate([named[n] for n, bc in bcs.items() if isinstance(bc, Symmetry)] or [[]])
        if on_axis.size and not np.all(np.isin(on_axis, sym)):
            raise ValueError(f"axisymmetric mesh touches r = 0 but those facets have no Symmetry "
                             f"condition (use boundary {AXIS!r} with Symmetry())")


def _build_constraints(mesh, ubasis, pbasis, bcs) -> _Constraints:
    n_u, n_p = ubasis.N, pbasis.N
    fixed: dict[int, np.ndarray] = {}  # node key -> prescribed velocity
    directions: dict[int, list] = {}  # node key -> constrained unit directions
    node_dofs: dict[int, tuple[int, int]] = {}

    for name, bc in bcs.items():
        if not isinstance(bc, _KINEMATIC):
            continue
        facets = mesh.boundaries[name]
        normals = _outward_facet_normals(mesh, facets)
        # nodes: vertices (key = vertex index) and edge midpoints (key = n_vertices + facet index)
        lengths = np.linalg.norm(mesh.p[:, mesh.facets[1, facets]] - mesh.p[:, mesh.facets[0, facets]], axis=0)
        vert_normals: dict[int, list] = {}
        for k, f in enumerate(facets):
            for v in mesh.facets[:, f]:
                vert_normals.setdefault(int(v), []).append((normals[:, k], lengths[k]))
        nodes = []
        for v, pairs in vert_normals.items():
            node_dofs[v] = tuple(ubasis.nodal_dofs[:, v])
            # length-weighted ("consistent") normal: proportional to ∫ phi_v n ds, so that
            # u_v·n_v = 0 at every node makes the discrete wall flux vanish exactly
            mean = np.sum([n * length for n, length in pairs], axis=0)
            mean /= np.linalg.norm(mean)
            ns = [n for n, _ in pairs]
            corner = min(float(np.dot(n, mean)) for n in ns) < math.cos(math.radians(30.0))
            nodes.append((v, mean, corner))
        for k, f in enumerate(facets):
            key = mesh.p.shape[1] + int(f)
            node_dofs[key] = tuple(ubasis.facet_dofs[:, f])
            nodes.append((key, normals[:, k], False))
        for key, n, corner in nodes:
            if isinstance(bc, (NoSlip, Velocity)):
                if key not in fixed:
                    fixed[key] = _velocity_value(bc, ubasis.doflocs[:, node_dofs[key][0]])
            elif corner:
                fixed.setdefault(key, np.zeros(2))
            elif isinstance(bc, ParallelFlow):
                directions.setdefault(key, []).append(np.array([-n[1], n[0]]))
            else:
                directions.setdefault(key, []).append(np.asarray(n, dtype=float))

    lift = np.zeros(n_u + n_p)
    keep = np.ones(n_u + n_p, dtype=bool)
    rows, cols, vals = [], [], []  # extra columns for rotated nodes
    extra = []
    for key, value in fixed.items():
        dx, dy = node_dofs[key]
        lift[dx], lift[dy] = value
        keep[[dx, dy]] = False
    for key, dirs in directions.items():
        if key in fixed:
            continue
        dx, dy = node_dofs[key]
        c = dirs[0]
        if any(abs(c[0] * d[1] - c[1] * d[0]) > 1e-3 for d in dirs[1:]):
            keep[[dx, dy]] = False  # two different constraints: the node cannot move
            continue
        keep[[dx, dy]] = False
        free = np.array([-c[1], c[0]])  # the one free direction
        extra.append((dx, dy, free))

    pinned = not any(isinstance(bc, _NORMAL_LOADED) for bc in bcs.values())
    if pinned:
        keep[n_u + 0] = False  # pressure fixed at one node; shifted to zero mean after the solve

    kept = np.nonzero(keep)[0]
    rows.extend(kept.tolist())
    cols.extend(range(kept.size))
    vals.extend([1.0] * kept.size)
    col = kept.size
    for dx, dy, free in extra:
        rows += [dx, dy]
        cols += [col, col]
        vals += [free[0], free[1]]
        col += 1
    transform = sp.csr_matrix((vals, (rows, cols)), shape=(n_u + n_p, col))
    return _Constraints(transform, lift, pinned)


def _velocity_value(bc, x):
    if isinstance(bc, NoSlip):
        return np.zeros(2)
    value = bc.value
    if callable(value):
        return np.asarray(value(x.reshape(2, 1)), dtype=float).reshape(2)
    return np.asarray(value, dtype=float).reshape(2)


# ------------------------------------------------------------------ the discrete problem


class FlowProblem:
    """Residual and Jacobians of the discrete problem on full DOF vectors ``x = [u, p]``."""

    def __init__(self, mesh, material, boundary_conditions, options: SolverOptions,
                 body_force: Callable | None = None):
        self.mesh, self.material, self.options = mesh, material, options
        self.bcs = dict(boundary_conditions)
        _validate_boundaries(mesh, self.bcs, options.axisymmetric)
        axi = options.axisymmetric
        self.ubasis = Basis(mesh, ElementVector(ElementTriP2()), intorder=options.intorder)
        self.pbasis = self.ubasis.with_element(ElementTriP1())
        self.n_u, self.n_p = self.ubasis.N, self.pbasis.N
        self.constraints = _build_constraints(mesh, self.ubasis, self.pbasis, self.bcs)
        self.x_quad = np.asarray(self.ubasis.global_coordinates())
        self.rho = material.density
        self.gravity = tuple(float(g) for g in options.gravity)
        self._forms = dict(
            r_u=forms.momentum_residual(axi), r_p=forms.continuity_residual(axi),
            j_newton=forms.velocity_jacobian(axi, True), j_picard=forms.velocity_jacobian(axi, False),
            c_newton=forms.pressure_coupling(axi, True), c_picard=forms.pressure_coupling(axi, False),
            div=forms.divergence_form(axi),
            f_r=forms.friction_residual(axi), f_ju=forms.friction_velocity_jacobian(axi),
            f_jp=forms.friction_pressure_jacobian(axi),
        )
        self.mass = asm(forms.velocity_mass(axi), self.ubasis, rho=self.rho)
        self.divergence = asm(self._forms["div"], self.ubasis, self.pbasis)
        self.assembler = forms.VectorizedAssembler(self.ubasis, self.pbasis, axi)
        self.load = self._natural_load()
        if body_force is not None:
            force = np.asarray(body_force(self.x_quad), dtype=float)
            if force.shape != self.x_quad.shape or not np.all(np.isfinite(force)):
                raise ValueError(f"body_force must return finite values of shape {self.x_quad.shape}, "
                                 f"got {force.shape}")
            self.load = self.load + asm(forms.traction_load(axi), self.ubasis, traction=force)
        self.friction = []
        for name, bc in self.bcs.items():
            if isinstance(bc, CoulombFriction) and bc.mu_w > 0:
                fb_u = FacetBasis(mesh, self.ubasis.elem, facets=mesh.boundaries[name],
                                  intorder=options.intorder)
                self.friction.append((bc, fb_u, fb_u.with_element(ElementTriP1())))

    def _natural_load(self):
        load = np.zeros(self.n_u)
        axi = self.options.axisymmetric
        for name, bc in self.bcs.items():
            if isinstance(bc, (TractionFree, NoSlip, Velocity, FreeSlip, Symmetry, CoulombFriction)):
                continue
            fb = FacetBasis(self.mesh, self.ubasis.elem, facets=self.mesh.boundaries[name],
                            intorder=self.options.intorder)
            x, n = np.asarray(fb.global_coordinates()), fb.normals
            if isinstance(bc, Surcharge):
                traction = -bc.pressure * n
            elif isinstance(bc, ParallelFlow):
                pressure = bc.pressure(x) if callable(bc.pressure) else bc.pressure
                traction = -np.asarray(pressure) * n
            else:
                traction = np.asarray(bc.function(x, n), dtype=float) * np.ones_like(n)
            load += asm(forms.traction_load(axi), fb, traction=traction)
        return load

    def split(self, x):
        return x[: self.n_u], x[self.n_u:]

    def fields(self, x):
        """Quadrature-point fields ``(value, grad, strain 4-vector, pressure)`` of ``x``."""
        return self.assembler.fields(*self.split(x))

    def viscosity(self, fields, reg, constant=None):
        """``(eta, d eta/d gamma_sq, d eta/d p)`` at the quadrature points."""
        pressure = fields[3]
        if constant is not None:
            zero = np.zeros(pressure.shape)
            return np.full(pressure.shape, constant), zero, zero
        gsq = kinematics.shear_rate_squared(self.assembler.strain_rate(fields))
        visc = self.material.viscosity(gsq, pressure, reg)
        return visc.eta, visc.d_gamma_sq, visc.d_pressure

    def residual(self, x, reg, inertia, constant=None):
        """The full residual vector ``[R_u, R_p]``."""
        f = self.fields(x)
        eta, _, _ = self.viscosity(f, reg, constant)
        return self._residual(x, f, eta, inertia)

    def _residual(self, x, f, eta, inertia):
        u, p = self.split(x)
        r_u = self.assembler.residual(u, p, eta, self.rho, inertia, self.gravity, fields=f) - self.load
        for bc, fb_u, fb_p in self.friction:
            r_u += asm(self._forms["f_r"], fb_u, uk=fb_u.interpolate(u), pk=fb_p.interpolate(p),
                       mu_w=bc.mu_w, eps_u=bc.slip_velocity)
        r_p = self.divergence @ u
        return np.concatenate([r_u, r_p])

    def linearize_parts(self, x, reg, inertia, newton, constant=None):
        """``(R, K, C, extras)``: the residual, the element blocks of ``∂R_u/∂u`` (ne, nb, nb) and
        ``∂R_u/∂p`` (ne, nb, 3) (:meth:`forms.VectorizedAssembler.element_matrices`) and the wall
        friction blocks as ``(sparse matrix, row offset, column offset)`` in full numbering."""
        f = self.fields(x)
        eta, eta_g, eta_p = self.viscosity(f, reg, constant)
        residual = self._residual(x, f, eta, inertia)
        u, p = self.split(x)
        k, c = self.assembler.element_matrices(u, p, eta, eta_g, eta_p, self.rho, inertia, newton, fields=f)
        extras = []
        for bc, fb_u, fb_p in self.friction:
            fkw = dict(uk=fb_u.interpolate(u), pk=fb_p.interpolate(p), mu_w=bc.mu_w,
                       eps_u=bc.slip_velocity)
            extras.append((asm(self._forms["f_ju"], fb_u, **fkw), 0, 0))
            if newton:
                extras.append((asm(self._forms["f_jp"], fb_p, fb_u, **fkw), 0, self.n_u))
        return residual, k, c, extras

    def linearize(self, x, reg, inertia, newton, constant=None):
        """``(R, J)`` at ``x`` with ``J`` the full sparse Jacobian; ``newton=False`` gives the
        Picard (lagged viscosity) matrix."""
        residual, k, c, extras = self.linearize_parts(x, reg, inertia, newton, constant)
        a = self.assembler.scatter_velocity_block(k)
        cp = self.assembler.scatter_coupling_block(c)
        for matrix, _, col in extras:
            if col == 0:
                a = a + matrix
            else:
                cp = cp + matrix
        jac = sp.bmat([[a, cp], [self.divergence, None]], format="csr")
        return residual, jac

    def full_mass(self):
        return sp.block_diag([self.mass, sp.csr_matrix((self.n_p, self.n_p))], format="csr")


# ------------------------------------------------------------------ the solver


def _regularization(material, options):
    default = material.default_regularization(abs(options.gravity[1]) or STANDARD_GRAVITY)
    return Regularization(
        epsilon=options.epsilon if options.epsilon is not None else default.epsilon,
        eta_min=options.eta_min if options.eta_min is not None else default.eta_min,
        eta_max=options.eta_max if options.eta_max is not None else default.eta_max,
    )


def _continuation_steps(reg, options):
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


def solve_steady(
    mesh,
    material: Material,
    boundary_conditions: Mapping[str, object],
    options: SolverOptions = SolverOptions(),
    linear_solver: Callable | None = None,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
    body_force: Callable | None = None,
) -> FlowResult:
    """Solve the steady flow; see the module docstring for the algorithm.

    Parameters
    ----------
    mesh : skfem.MeshTri with ``mesh.boundaries`` naming every boundary facet
    material : a law of :mod:`hopperfem.material`
    boundary_conditions : ``{boundary name: condition}``, e.g. :func:`hopper_conditions`
    options : :class:`SolverOptions`
    linear_solver : ``solver(matrix, rhs) -> x`` (default :func:`direct_solver`)
    initial : optional ``(velocity, pressure)`` DOF arrays to start from: skips the Stokes start
        and the continuation, Newton first at the final regularization (see
        :func:`transfer_fields` to start from a coarser mesh's result)
    body_force : optional extra force density ``f(x (2, ne, nq)) -> (2, ne, nq)`` [N/m^3] added to
        ``rho g`` (manufactured solutions)

    Raises
    ------
    ValueError for bad input, :class:`SolveDivergedError` if the nonlinear solve fails.
    """
    if not hasattr(material, "viscosity") or not hasattr(material, "density"):
        raise ValueError(f"material = {material!r} is not a hopperfem.material law")
    if not isinstance(options, SolverOptions):
        raise ValueError(f"options = {options!r} must be a SolverOptions")
    solver = linear_solver or default_linear_solver()
    t_start = time.perf_counter()
    problem = FlowProblem(mesh, material, boundary_conditions, options, body_force)
    reg_final = _regularization(material, options)
    steps = _continuation_steps(reg_final, options)
    driver = _Driver(problem, solver, options)
    t_setup = time.perf_counter() - t_start

    if initial is not None:
        u0, p0 = (np.asarray(a, dtype=float) for a in initial)
        if u0.shape != (problem.n_u,) or p0.shape != (problem.n_p,):
            raise ValueError(f"initial fields have shapes {u0.shape}, {p0.shape}; expected "
                             f"({problem.n_u},), ({problem.n_p},)")
        x = np.concatenate([u0, p0])
        # the columns of T are orthonormal with disjoint supports: T^T is its pseudo-inverse
        y = driver.TT @ (x - problem.constraints.lift)
        first = len(steps) - 1  # a given initial state starts at the final continuation step
    else:
        y = driver.stokes_start(steps[0], reg_final)
        first = 0
    eps_done = None  # epsilon of the last converged continuation step
    for index, (eps, inertia) in enumerate(steps):
        if index < first:
            continue
        reg = dataclasses.replace(reg_final, epsilon=float(eps))
        final = index == len(steps) - 1
        rtol = options.rtol if final else max(options.intermediate_rtol, options.rtol)
        y = driver.continue_to(y, index, reg, inertia, rtol, eps_done,
                               newton_first=initial is not None)
        eps_done = float(eps)

    x = driver.full(y)
    u, p = problem.split(x)
    if problem.constraints.pressure_pinned:
        p = p - _mean(problem, p)
    result = FlowResult(
        mesh=mesh, velocity_basis=problem.ubasis, pressure_basis=problem.pbasis,
        velocity=u.copy(), pressure=p.copy(), material=material, regularization=reg_final,
        boundary_conditions=dict(boundary_conditions), options=options, history=driver.history,
        converged=True,
        timings=dict(setup=t_setup, assembly=driver.assembly_time, linear_solve=driver.solve_time,
                     total=time.perf_counter() - t_start),
    )
    if OUTLET in (mesh.boundaries or {}):
        from hopperfem.post import discharge_rate

        result.discharge_rate = discharge_rate(result)
    result.parameters = result_parameters(result)
    return result


def _mean(problem, p):
    from skfem import Functional

    axi = problem.options.axisymmetric

    @Functional
    def integrand(w):
        return w["p"] * kinematics.weight(w.x, axi)

    @Functional
    def measure(w):
        return kinematics.weight(w.x, axi)

    return asm(integrand, problem.pbasis, p=problem.pbasis.interpolate(p)) / asm(measure, problem.pbasis)


def result_parameters(result: FlowResult) -> dict:
    """Every parameter that made ``result``, JSON-serializable."""

    def bc_dict(bc):
        d = {"type": type(bc).__name__}
        for f in dataclasses.fields(bc):
            v = getattr(bc, f.name)
            d[f.name] = v if isinstance(v, (int, float, str, tuple, list)) else repr(v)
        return d

    return {
        "material": result.material.parameters(),
        "regularization": dataclasses.asdict(result.regularization),
        "solver": {k: (list(v) if isinstance(v, tuple) else v)
                   for k, v in dataclasses.asdict(result.options).items()},
        "boundary_conditions": {name: bc_dict(bc) for name, bc in result.boundary_conditions.items()},
        "mesh": {"n_vertices": int(result.mesh.p.shape[1]), "n_elements": int(result.mesh.t.shape[1]),
                 "elements": "Taylor-Hood P2/P1"},
        "n_unknowns": result.n_unknowns,
        "iterations": len(result.history),
        "timings": result.timings,
    }


class _Driver:
    """Pseudo-transient continuation and Newton on the reduced unknowns."""

    def __init__(self, problem: FlowProblem, solver, options: SolverOptions):
        self.problem, self.solver, self.options = problem, solver, options
        self.T = problem.constraints.transform
        self.TT = self.T.T.tocsr()
        self.lift = problem.constraints.lift
        self.history: list[IterationRecord] = []
        self.assembly_time = 0.0
        self.solve_time = 0.0
        self.r_ref = None
        height = np.ptp(problem.mesh.p[1]) + np.ptp(problem.mesh.p[0])
        g = math.hypot(*options.gravity) or STANDARD_GRAVITY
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

    def _keys(self, rows, cols):
        rr, cc = self._col_of[rows], self._col_of[cols]
        ok = (rr >= 0) & (cc >= 0)
        keys = np.where(ok, rr * self._n_red + cc, -1)
        return keys, np.where(ok, self._weight[rows] * self._weight[cols], 0.0)

    def _bincount(self, name, blocks):
        position, w = self._segments[name]
        return np.bincount(position, weights=w * blocks.ravel(), minlength=self._unique.size)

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
        r, k, c, extras = self.problem.linearize_parts(self.full(y), reg, inertia, newton, constant)
        r = self.TT @ r
        data = self._bincount("uu", k) + self._bincount("up", c) + self._pu_data
        for matrix, row, col in extras:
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

    def stokes_start(self, first_step, reg):
        """Constant-viscosity Stokes (no inertia) from ``x = lift``: one linear solve."""
        eta0 = self._initial_viscosity(reg)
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
        except _NewtonStall:
            pass
        eps_mid = math.sqrt(eps_done * reg.epsilon)
        reg_mid = dataclasses.replace(reg, epsilon=eps_mid)
        rtol_mid = max(self.options.intermediate_rtol, rtol)
        y = self.continue_to(y, step, reg_mid, inertia, rtol_mid, eps_done, newton_first, depth + 1)
        return self.continue_to(y, step, reg, inertia, rtol, eps_mid, newton_first, depth + 1)

    def converge(self, y, step, reg, inertia, rtol, newton_first=False, stall=False):
        """Drive the residual of one continuation step below ``rtol * R_ref``.

        The first step starts with pseudo-transient continuation; later steps start with
        Newton from the previous solution and fall back to pseudo-time steps (with the last
        pseudo-time step) when the line search fails, or, with ``stall``, raise
        :class:`_NewtonStall` when the first Newton line search of the step fails."""
        opts = self.options
        if self.r_ref is None:
            self.r_ref = float(np.linalg.norm(self._residual(0 * y, reg, inertia))) or 1.0
        target = rtol * self.r_ref
        switch = opts.switch_tolerance * self.r_ref
        last = (step, reg.epsilon, inertia)
        ptc_left, newton_left = opts.max_ptc_iterations, opts.max_newton_iterations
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
                                                 f"{opts.max_ptc_iterations} iterations", self.history,
                                                 last, self.full(y))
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
                                                 f"{opts.max_newton_iterations} iterations",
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
                            raise _NewtonStall()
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


class _NewtonStall(Exception):
    """A Newton line search failed in a step that may be split (see ``_Driver.continue_to``)."""


_MAX_SPLITS = 2  # levels of continuation-step splitting before the pseudo-time fallback


LINEAR_SOLVERS = {"default": default_linear_solver, "superlu": lambda: superlu_solver,
                  "pardiso": PardisoSolver, "gmres_ilu": iterative_solver}


def linear_solver_by_name(name: str) -> Callable:
    """A new linear solver: ``"default"``, ``"superlu"``, ``"pardiso"`` or ``"gmres_ilu"``."""
    if name not in LINEAR_SOLVERS:
        raise ValueError(f"linear solver = {name!r} is not one of {sorted(LINEAR_SOLVERS)}")
    return LINEAR_SOLVERS[name]()


def transfer_fields(result: FlowResult, mesh) -> tuple[np.ndarray, np.ndarray]:
    """``(velocity, pressure)`` DOF arrays on ``mesh`` (vector P2, P1) interpolated from
    ``result`` (piecewise linear on the P2 nodes; nearest node outside the old mesh's hull):
    an initial state for :func:`solve_steady` on a finer mesh."""
    from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

    def interpolate(points, values, targets):
        out = LinearNDInterpolator(points, values)(targets)
        bad = ~np.all(np.isfinite(out.reshape(len(targets), -1)), axis=1)
        if bad.any():
            out[bad] = NearestNDInterpolator(points, values)(targets[bad])
        return out

    old_u = result.velocity_basis
    new_u = Basis(mesh, ElementVector(ElementTriP2()), intorder=result.options.intorder)
    velocity = np.column_stack([result.velocity[0::2], result.velocity[1::2]])
    moved = interpolate(old_u.doflocs[:, 0::2].T, velocity, new_u.doflocs[:, 0::2].T)
    u = np.empty(new_u.N)
    u[0::2], u[1::2] = moved[:, 0], moved[:, 1]
    p = interpolate(result.mesh.p.T, result.pressure, mesh.p.T)
    return u, p


def solve_hopper(geometry, mesh_options, material=None, wall: str | float = "no_slip",
                 surcharge: float = 0.0, options: SolverOptions | None = None,
                 linear_solver: Callable | None = None, slip_velocity: float = 1e-3) -> FlowResult:
    """Mesh a :mod:`hopperfem.geometry` hopper and solve its steady discharge.

    ``axisymmetric`` and the boundary conditions follow from the geometry
    (:func:`hopper_conditions`); ``material`` defaults to glass beads of 3 mm."""
    from hopperfem.material import GLASS_BEADS_3MM

    material = GLASS_BEADS_3MM if material is None else material
    options = options or SolverOptions()
    options = dataclasses.replace(options, axisymmetric=bool(geometry.axisymmetric))
    mesh = geometry.mesh(mesh_options)
    bcs = hopper_conditions(wall, surcharge, options.axisymmetric, slip_velocity)
    return solve_steady(mesh, material, bcs, options, linear_solver)

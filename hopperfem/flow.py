"""Steady viscoplastic flow solver: Taylor–Hood P2/P1, pseudo-transient continuation, Newton.

Entry point: :func:`solve_steady` ``(mesh, material, boundary_conditions, options) -> SteadyResult``.

The boundary conditions (``{boundary name: condition}``) are those of :mod:`hopperfem.conditions`,
imposed strongly (kinematic) or weakly (tractions, Coulomb wall friction of
:mod:`hopperfem.wall_contact`). The nonlinear solve -- a constant-viscosity Stokes start,
pseudo-transient continuation, then Newton, stepped down in the regularization -- is
:mod:`hopperfem.nonlinear`; the linear solver is injected (:mod:`hopperfem.linalg`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Mapping

import numpy as np
import scipy.sparse as sp
from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector, FacetBasis, asm

from hopperfem import forms, kinematics, stabilization
from hopperfem.boundaries import OUTLET
from hopperfem.conditions import (  # noqa: F401  (the condition types are part of this API)
    CONDITIONS, CoulombFriction, FreeSlip, NoSlip, ParallelFlow, Surcharge, Symmetry, Traction,
    TractionFree, Velocity, build_constraints, hopper_conditions, validate_boundaries)
from hopperfem.constants import STANDARD_GRAVITY
from hopperfem.linalg import (  # noqa: F401
    PardisoSolver, default_linear_solver, iterative_solver, linear_solver_by_name, superlu_solver)
from hopperfem.material import Material, Regularization, is_dilatant
from hopperfem.nonlinear import (  # noqa: F401
    ContinuationDriver, IterationRecord, NewtonStall, SolveDivergedError, _LinearFailure,
    continuation_steps, regularization_of)
from hopperfem.profiles import WallProfile, wall_profile
from hopperfem.typecheck import check_types

# ------------------------------------------------------------------ options, results, errors


@dataclass(frozen=True)
class SolverOptions:
    """Options of :func:`solve_steady` (SI units).

    axisymmetric : bool                 (r, z) coordinates, r = x[0] >= 0
    gravity : float [m/s^2] >= 0        gravity magnitude, along ``gravity_direction``
    gravity_direction : (float, float)  unit vector, default (0, -1): along -z (verification
                                        channels and inclined layers tilt it); the default
                                        regularization scales use the vertical component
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
    dilatancy_steps : int >= 1          a dilatant law with a ``dilatancy_path`` (``MuPhiI``) is
                                        solved first at constant density ``rho_s phi_max`` (the
                                        whole continuation), then by Newton along its path in
                                        steps of at most 1/n of the dilatancy, n = this (a step
                                        whose Newton fails is halved, down to 1/64; an easy one
                                        lets the next double; a secant predictor; where 1/64
                                        fails, pseudo-arclength continuation takes over):
                                        pseudo-time steps with a pressure-dependent density diverge
    pressure_jump_stabilization : float >= 0  gamma of the pressure-gradient jump penalty of a
                                        dilatant law's continuity equation
                                        (:mod:`hopperfem.stabilization`; 0, the default, is
                                        the plain Galerkin form; incompressible laws never
                                        have it)
    intorder : int                      quadrature order
    progress : bool                     print one line per iteration
    """

    axisymmetric: bool = False
    gravity: float = STANDARD_GRAVITY
    gravity_direction: tuple[float, float] = (0.0, -1.0)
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
    dilatancy_steps: int = 4
    pressure_jump_stabilization: float = 0.0
    intorder: int = 4
    progress: bool = False

    def __post_init__(self):
        check_types(SolverOptions, {f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        checks = [
            ("epsilon", self.epsilon, self.epsilon is None or self.epsilon > 0, "> 0 [1/s] or None"),
            ("epsilon_start", self.epsilon_start,
             self.epsilon_start is None or self.epsilon_start > 0, "> 0 [1/s] or None"),
            ("epsilon_steps", self.epsilon_steps, int(self.epsilon_steps) >= 1, ">= 1"),
            ("inertia_steps", self.inertia_steps, int(self.inertia_steps) >= 1, ">= 1"),
            ("dilatancy_steps", self.dilatancy_steps, int(self.dilatancy_steps) >= 1, ">= 1"),
            ("pressure_jump_stabilization", self.pressure_jump_stabilization,
             math.isfinite(self.pressure_jump_stabilization) and self.pressure_jump_stabilization >= 0,
             "[0, inf)"),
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
        if isinstance(self.gravity, bool) or not (isinstance(self.gravity, (int, float))
                                                   and math.isfinite(self.gravity) and self.gravity >= 0):
            raise ValueError(f"gravity = {self.gravity!r} is outside the allowed range: >= 0 [m/s^2] "
                             "(a magnitude; the direction is gravity_direction)")
        d = tuple(self.gravity_direction)
        if len(d) != 2 or not all(math.isfinite(c) for c in d) or abs(math.hypot(*d) - 1.0) > 1e-12:
            raise ValueError(f"gravity_direction = {self.gravity_direction!r} must be a unit 2-vector")
        object.__setattr__(self, "gravity_direction", d)

    @property
    def gravity_vector(self) -> tuple[float, float]:
        """``gravity * gravity_direction`` [m/s^2]."""
        return (self.gravity * self.gravity_direction[0], self.gravity * self.gravity_direction[1])


@dataclass
class SteadyResult:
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
    geometry: object = None  # the hopper of hopperfem.geometry the mesh was made from, if known
    dilatancy_path: list = field(default_factory=list)  # a dilatant law's path: one dict per attempt

    def wall_profile(self) -> WallProfile:
        """Wall normal and shear stress (``-n·sigma·n``, ``t·sigma·n``) along the right-hand wall
        (:class:`hopperfem.profiles.WallProfile`)."""
        from hopperfem.post import wall_stresses

        ws = wall_stresses(self)
        return wall_profile(ws["x"], ws["z"], ws["normal_stress"], ws["shear_stress"], self.geometry)

    @cached_property
    def problem(self) -> "FlowProblem":
        """The discrete problem of this result (built on first use, then kept: post-processing
        evaluates its fields)."""
        return FlowProblem(self.mesh, self.material, self.boundary_conditions, self.options)

    @property
    def n_unknowns(self) -> int:
        return int(self.velocity.size + self.pressure.size)

    @property
    def axisymmetric(self) -> bool:
        return self.options.axisymmetric


# ------------------------------------------------------------------ the discrete problem


class FlowProblem:
    """Residual and Jacobians of the discrete problem on full DOF vectors ``x = [u, p]``."""

    def __init__(self, mesh, material, boundary_conditions, options: SolverOptions,
                 body_force: Callable | None = None, mass_source: Callable | None = None):
        self.mesh, self.material, self.options = mesh, material, options
        self.dilatant = is_dilatant(material)
        self.bcs = dict(boundary_conditions)
        validate_boundaries(mesh, self.bcs, options.axisymmetric)
        axi = options.axisymmetric
        self.ubasis = Basis(mesh, ElementVector(ElementTriP2()), intorder=options.intorder)
        self.pbasis = self.ubasis.with_element(ElementTriP1())
        self.n_u, self.n_p = self.ubasis.N, self.pbasis.N
        self.constraints = build_constraints(mesh, self.ubasis, self.pbasis, self.bcs)
        self.x_quad = np.asarray(self.ubasis.global_coordinates())
        self.rho = material.bulk_density
        self.gravity = tuple(float(g) for g in options.gravity_vector)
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
        self.assembler = forms.VectorizedAssembler(self.ubasis, self.pbasis, axi, self.dilatant)
        self.load = self._natural_load()
        if body_force is not None:
            force = np.asarray(body_force(self.x_quad), dtype=float)
            if force.shape != self.x_quad.shape or not np.all(np.isfinite(force)):
                raise ValueError(f"body_force must return finite values of shape {self.x_quad.shape}, "
                                 f"got {force.shape}")
            self.load = self.load + asm(forms.traction_load(axi), self.ubasis, traction=force)
        self.mass_load = np.zeros(self.n_p)  # ∫ s q w of a mass source div(rho u) = s
        if mass_source is not None:
            source = np.asarray(mass_source(self.x_quad), dtype=float)
            if source.shape != self.x_quad.shape[1:] or not np.all(np.isfinite(source)):
                raise ValueError(f"mass_source must return finite values of shape "
                                 f"{self.x_quad.shape[1:]}, got {source.shape}")
            self.mass_load = asm(forms.mass_source_load(axi), self.pbasis, source=source)
            if not self.dilatant:  # rho_b div u = s
                self.mass_load = self.mass_load / self.rho
        if self.dilatant:  # the outflow term of the continuity residual, on every boundary facet
            facets = mesh.boundary_facets()  # but the axis, where the weight r vanishes
            if axi:
                facets = facets[np.any(mesh.p[0, mesh.facets[:, facets]] > 0, axis=0)]
            self.outflow_u = FacetBasis(mesh, self.ubasis.elem, facets=facets,
                                        intorder=options.intorder)
            self.outflow_p = self.outflow_u.with_element(ElementTriP1())
        self.pressure_jumps = None  # c S of hopperfem.stabilization, subtracted from R_p
        self.constant_extras = []  # (matrix, row, col) Jacobian blocks that never change
        if self.dilatant and options.pressure_jump_stabilization > 0:
            g = math.hypot(*self.gravity) or STANDARD_GRAVITY
            c = stabilization.stabilization_coefficient(material, options.pressure_jump_stabilization, g)
            if c > 0:
                self.pressure_jumps = c * stabilization.gradient_jump_matrix(mesh, axi)
                self.assembler.extra_entries["pressure_jumps"] = stabilization.offset_entries(
                    self.pressure_jumps, self.n_u)
                self._jump_block = -self.pressure_jumps  # its Jacobian block, made once
                self.constant_extras.append((self._jump_block, self.n_u, self.n_u))
        self.friction = []
        for name, bc in self.bcs.items():
            if isinstance(bc, CoulombFriction) and bc.wall_friction > 0:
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

    def viscous_strain_rate(self, d):
        """The rate the viscous stress ``2 eta D_v`` and the law see: ``D`` (4, ...), or its
        deviator ``D'`` for a dilatant law."""
        return kinematics.deviator(d) if self.dilatant else d

    def shear_rate_squared(self, fields):
        """``2 D_v:D_v`` at the quadrature points (:meth:`viscous_strain_rate`)."""
        return kinematics.shear_rate_squared(self.viscous_strain_rate(self.assembler.strain_rate(fields)))

    def viscosity(self, fields, reg, constant=None):
        """``(eta, d eta/d gamma_sq, d eta/d p)`` at the quadrature points."""
        pressure = fields[3]
        if constant is not None:
            zero = np.zeros(pressure.shape)
            return np.full(pressure.shape, constant), zero, zero
        visc = self.material.viscosity(self.shear_rate_squared(fields), pressure, reg)
        return visc.eta, visc.d_gamma_sq, visc.d_pressure

    def bulk_viscosity(self, fields, reg, constant=None):
        """``(zeta, d zeta/d gamma_sq, d zeta/d p)`` of a dilatant law with a bulk stress
        ``zeta (div u) I`` (``bulk_viscosity`` method), else None (also in the constant start)."""
        if not self.dilatant or constant is not None or not hasattr(self.material, "bulk_viscosity"):
            return None
        visc = self.material.bulk_viscosity(self.shear_rate_squared(fields), fields[3], reg)
        return visc.eta, visc.d_gamma_sq, visc.d_pressure

    def density(self, fields, reg, constant=None):
        """``(rho, d rho/d gamma_sq, d rho/d p)`` at the quadrature points: the law's density of
        a dilatant law, else (and in the constant-viscosity start) the constant ``bulk_density``."""
        if not self.dilatant or constant is not None:
            return self.rho, 0.0, 0.0
        dens = self.material.density(self.shear_rate_squared(fields), fields[3], reg)
        return dens.rho, dens.d_gamma_sq, dens.d_pressure

    def _outflow(self, u, p, reg, constant):
        """Facet fields of the continuity outflow term of a dilatant law (skfem keywords)."""
        fu, fp = self.outflow_u, self.outflow_p
        uk, pk = fu.interpolate(u), fp.interpolate(p)
        kw = dict(uk=uk)
        if constant is not None:
            kw.update(rho=self.rho, rho_g=0.0, rho_p=0.0)
            return kw
        d = kinematics.deviator(kinematics.strain(uk.grad, uk, np.asarray(fu.global_coordinates()),
                                                  self.options.axisymmetric))
        dens = self.material.density(kinematics.shear_rate_squared(d), np.asarray(pk), reg)
        kw.update(rho=dens.rho, rho_g=dens.d_gamma_sq, rho_p=dens.d_pressure)
        return kw

    def residual(self, x, reg, inertia, constant=None):
        """The full residual vector ``[R_u, R_p]``."""
        f = self.fields(x)
        eta, _, _ = self.viscosity(f, reg, constant)
        rho = self.density(f, reg, constant)[0]
        outflow = self._outflow(*self.split(x), reg, constant) if self.dilatant else None
        bulk = self.bulk_viscosity(f, reg, constant)
        return self._residual(x, f, eta, rho, inertia, outflow, bulk)

    def _residual(self, x, f, eta, rho, inertia, outflow=None, bulk=None):
        u, p = self.split(x)
        if self.dilatant:
            r_u, r_p = self.assembler.dilatant_residual(u, p, eta, rho, inertia, self.gravity, fields=f,
                                                        zeta=None if bulk is None else bulk[0])
            r_p = r_p + asm(forms.outflow_residual(self.options.axisymmetric), self.outflow_p,
                            **outflow)
        else:
            r_u = self.assembler.residual(u, p, eta, self.rho, inertia, self.gravity, fields=f)
            r_p = self.divergence @ u
        r_u = r_u - self.load
        if self.pressure_jumps is not None:
            r_p = r_p - self.pressure_jumps @ p
        for bc, fb_u, fb_p in self.friction:
            r_u += asm(self._forms["f_r"], fb_u, uk=fb_u.interpolate(u), pk=fb_p.interpolate(p),
                       mu_w=bc.wall_friction, eps_u=bc.slip_velocity)
        return np.concatenate([r_u, r_p + self.mass_load])

    def linearize_parts(self, x, reg, inertia, newton, constant=None):
        """``(R, blocks, extras)``: the residual, the element blocks ``{"uu": ∂R_u/∂u (ne, nb, nb),
        "up": ∂R_u/∂p (ne, nb, 3)}`` (:meth:`forms.VectorizedAssembler.element_matrices`; a
        dilatant law adds ``"pu"`` (ne, 3, nb) and, for Newton, ``"pp"`` (ne, 3, 3); without
        ``"pu"`` it is the constant divergence block) and the boundary blocks (wall friction,
        outflow) as ``(sparse matrix, row offset, column offset)`` in full numbering."""
        f = self.fields(x)
        eta, eta_g, eta_p = self.viscosity(f, reg, constant)
        u, p = self.split(x)
        extras = []
        if self.dilatant:
            rho, rho_g, rho_p = self.density(f, reg, constant)
            outflow = self._outflow(u, p, reg, constant)
            bulk = self.bulk_viscosity(f, reg, constant)
            residual = self._residual(x, f, eta, rho, inertia, outflow, bulk)
            blocks = self.assembler.dilatant_element_matrices(
                u, p, eta, eta_g, eta_p, rho, rho_g, rho_p, inertia, self.gravity, newton, fields=f,
                bulk=bulk)
            axi = self.options.axisymmetric
            extras.append((asm(forms.outflow_velocity_jacobian(axi, newton), self.outflow_u,
                               self.outflow_p, **outflow), self.n_u, 0))
            if newton:
                extras.append((asm(forms.outflow_pressure_jacobian(axi), self.outflow_p, **outflow),
                               self.n_u, self.n_u))
            if self.pressure_jumps is not None:  # the same object every time (constant_extras)
                extras.append((self._jump_block, self.n_u, self.n_u))
        else:
            residual = self._residual(x, f, eta, self.rho, inertia)
            k, c = self.assembler.element_matrices(u, p, eta, eta_g, eta_p, self.rho, inertia, newton,
                                                   fields=f)
            blocks = {"uu": k, "up": c}
        for bc, fb_u, fb_p in self.friction:
            fkw = dict(uk=fb_u.interpolate(u), pk=fb_p.interpolate(p), mu_w=bc.wall_friction,
                       eps_u=bc.slip_velocity)
            extras.append((asm(self._forms["f_ju"], fb_u, **fkw), 0, 0))
            if newton:
                extras.append((asm(self._forms["f_jp"], fb_p, fb_u, **fkw), 0, self.n_u))
        return residual, blocks, extras

    def linearize(self, x, reg, inertia, newton, constant=None):
        """``(R, J)`` at ``x`` with ``J`` the full sparse Jacobian; ``newton=False`` gives the
        Picard (lagged viscosity) matrix."""
        residual, blocks, extras = self.linearize_parts(x, reg, inertia, newton, constant)
        n = self.n_u + self.n_p
        sparse = {name: self.assembler.scatter(name, b) for name, b in blocks.items()}
        pu = sparse.get("pu", self.divergence)
        jac = sp.bmat([[sparse["uu"], sparse["up"]], [pu, sparse.get("pp")]], format="csr")
        for matrix, row, col in extras:
            m = matrix.tocoo()
            jac = jac + sp.csr_matrix((m.data, (m.row + row, m.col + col)), shape=(n, n))
        return residual, jac.tocsr()

    def full_mass(self):
        return sp.block_diag([self.mass, sp.csr_matrix((self.n_p, self.n_p))], format="csr")


def solve_steady(
    mesh,
    material: Material,
    boundary_conditions: Mapping[str, object],
    options: SolverOptions = SolverOptions(),
    linear_solver: Callable | None = None,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
    body_force: Callable | None = None,
    *,
    geometry=None,
    mass_source: Callable | None = None,
    coarse: SteadyResult | None = None,
) -> SteadyResult:
    """Solve the steady flow; see the module docstring for the algorithm.

    Parameters
    ----------
    mesh : skfem.MeshTri with ``mesh.boundaries`` naming every boundary facet
    material : a law of :mod:`hopperfem.material`
    boundary_conditions : ``{boundary name: condition}``, e.g. :func:`hopper_conditions`
    options : :class:`SolverOptions`
    linear_solver : ``solver(matrix, rhs) -> x`` (default :func:`hopperfem.linalg.default_linear_solver`)
    initial : optional ``(velocity, pressure)`` DOF arrays to start from: skips the Stokes start
        and the continuation, Newton first at the final regularization (see
        :func:`transfer_fields` to start from a coarser mesh's result)
    coarse : optional solution on a coarser mesh of the same domain to start from (mesh
        sequencing, :mod:`hopperfem.sequencing`): the viscosity of its fields interpolated onto
        ``mesh`` (:func:`transfer_fields`) is frozen in one Stokes solve (a Picard step), then
        Newton at the final regularization; not together with ``initial``
    geometry : the hopper the mesh was made from (kept on the result for its wall profile)
    body_force : optional extra force density ``f(x (2, ne, nq)) -> (2, ne, nq)`` [N/m^3] added to
        ``rho g`` (manufactured solutions)
    mass_source : optional ``s(x (2, ne, nq)) -> (ne, nq)`` [kg/(m^3 s)], continuity
        ``div(rho u) = s`` (manufactured solutions; ``div u = s / rho_b`` for incompressible laws)

    Raises
    ------
    ValueError for bad input, :class:`SolveDivergedError` if the nonlinear solve fails.
    """
    if not hasattr(material, "viscosity") or not hasattr(material, "bulk_density"):
        raise ValueError(f"material = {material!r} is not a hopperfem.material law")
    if not isinstance(options, SolverOptions):
        raise ValueError(f"options = {options!r} must be a SolverOptions")
    solver = linear_solver or default_linear_solver()
    t_start = time.perf_counter()
    problem = FlowProblem(mesh, material, boundary_conditions, options, body_force, mass_source)
    reg_final = regularization_of(material, options)
    steps = continuation_steps(reg_final, options)
    driver = ContinuationDriver(problem, solver, options)
    t_setup = time.perf_counter() - t_start
    if coarse is not None and initial is not None:
        raise ValueError("give initial or coarse, not both")
    along_path = (problem.dilatant and hasattr(material, "dilatancy_path") and initial is None
                  and coarse is None)
    if along_path:
        problem.material = material.dilatancy_path(0.0)  # constant density: the continuation

    path_log: list = []  # the dilatancy path's attempts (SteadyResult.dilatancy_path)
    if initial is not None:
        u0, p0 = (np.asarray(a, dtype=float) for a in initial)
        if u0.shape != (problem.n_u,) or p0.shape != (problem.n_p,):
            raise ValueError(f"initial fields have shapes {u0.shape}, {p0.shape}; expected "
                             f"({problem.n_u},), ({problem.n_p},)")
        x = np.concatenate([u0, p0])
        # the columns of T are orthonormal with disjoint supports: T^T is its pseudo-inverse
        y = driver.TT @ (x - problem.constraints.lift)
        first = len(steps) - 1  # a given initial state starts at the final continuation step
    elif coarse is not None:
        x0 = np.concatenate(transfer_fields(coarse, mesh))
        eta0 = problem.viscosity(problem.fields(x0), reg_final)[0]
        y = driver.stokes_start(steps[-1], reg_final, viscosity=eta0)
        first = len(steps) - 1
    else:
        y = driver.stokes_start(steps[0], reg_final)
        first = 0
    y = _continuation(driver, y, steps, first, reg_final, options,
                      newton_first=initial is not None or coarse is not None,
                      last_rtol=options.intermediate_rtol if along_path else None)
    if along_path:
        reg = dataclasses.replace(reg_final, epsilon=float(steps[-1][0]))
        y = _follow_dilatancy(driver, problem, material, y, len(steps) - 1, reg, steps[-1][1], path_log)

    x = driver.full(y)
    u, p = problem.split(x)
    if problem.constraints.pressure_pinned and not problem.dilatant:  # a dilatant law's
        p = p - _mean(problem, p)  # density depends on p itself: no shift
    result = SteadyResult(
        mesh=mesh, velocity_basis=problem.ubasis, pressure_basis=problem.pbasis,
        velocity=u.copy(), pressure=p.copy(), material=material, regularization=reg_final,
        boundary_conditions=dict(boundary_conditions), options=options, history=driver.history,
        converged=True, geometry=geometry, dilatancy_path=path_log,
        timings=dict(setup=t_setup, assembly=driver.assembly_time, linear_solve=driver.solve_time,
                     total=time.perf_counter() - t_start),
    )
    if OUTLET in (mesh.boundaries or {}):
        from hopperfem.post import discharge_rate

        result.discharge_rate = discharge_rate(result)
    result.parameters = result_parameters(result)
    return result


def _continuation(driver, y, steps, first, reg_final, options, newton_first=False, last_rtol=None):
    """The continuation steps ``steps[first:]`` from ``y`` (:meth:`ContinuationDriver.continue_to`);
    the last one to ``options.rtol``, or to ``last_rtol`` when given (the constant-density start
    of the dilatancy path, whose own steps converge the law)."""
    eps_done = None  # epsilon of the last converged continuation step
    for index, (eps, inertia) in enumerate(steps):
        if index < first:
            continue
        reg = dataclasses.replace(reg_final, epsilon=float(eps))
        final = index == len(steps) - 1
        if final:
            rtol = options.rtol if last_rtol is None else max(last_rtol, options.rtol)
        else:
            rtol = max(options.intermediate_rtol, options.rtol)
        y = driver.continue_to(y, index, reg, inertia, rtol, eps_done, newton_first=newton_first)
        eps_done = float(eps)
    return y


_MIN_DILATANCY_STEP = 1.0 / 64
_PATH_NEWTON_ITERATIONS = 12
"""Newton iterations an intermediate step of the dilatancy path gets before it is halved."""
_PATH_EASY_ITERATIONS = 4
"""A path step converged within this many Newton iterations lets the next one grow (x2, up to
``1 / dilatancy_steps``)."""


def _follow_dilatancy(driver, problem, material, y, step, reg, inertia, log=None):
    """Newton along ``material.dilatancy_path(s)``, ``s`` from 0 (solved) to 1, in steps of
    ``1 / options.dilatancy_steps`` at most. A step whose Newton line search fails or that does
    not converge (within :data:`_PATH_NEWTON_ITERATIONS` before the last) is halved, down to
    :data:`_MIN_DILATANCY_STEP`; a step converged within :data:`_PATH_EASY_ITERATIONS` lets
    the next one double (up to the first size). From the second step on Newton starts from the
    secant predictor through the last two converged states when its residual at the new ``s``
    is below that of the last state. Where a step of the smallest size fails after at least one
    converged step, :func:`_arclength_dilatancy` continues (:data:`ARCLENGTH_FALLBACK`); paths
    that converge without it are unchanged. ``log`` gets one dict per attempt. Leaves
    ``problem.material`` the full law."""
    options = problem.options
    log = [] if log is None else log
    largest = 1.0 / options.dilatancy_steps
    size, done, previous = largest, 0.0, None  # previous: (s, y) converged before ``done``
    while done < 1.0:
        fraction = 1.0 if done + size >= 1.0 - 1e-9 else done + size
        problem.material = material.dilatancy_path(fraction)
        final = fraction == 1.0
        rtol = options.rtol if final else max(options.intermediate_rtol, options.rtol)
        start, predicted = y, False
        if previous is not None:  # secant predictor, kept only where it lowers the residual
            guess = y + (fraction - done) / (done - previous[0]) * (y - previous[1])
            res_guess = np.linalg.norm(driver._residual(guess, reg, inertia))
            if np.isfinite(res_guess) and res_guess < np.linalg.norm(driver._residual(y, reg, inertia)):
                start, predicted = guess, True
        entry = {"from": done, "to": fraction, "predictor": predicted}
        h0 = len(driver.history)
        try:
            y_new = driver.converge(start, step, reg, inertia, rtol, newton_first=True, stall=True,
                                    max_newton=None if final else min(options.max_newton_iterations,
                                                                      _PATH_NEWTON_ITERATIONS))
        except (NewtonStall, SolveDivergedError) as exc:
            log.append({**entry, "converged": False, "records": len(driver.history) - h0,
                        "message": type(exc).__name__})
            if fraction - done <= _MIN_DILATANCY_STEP:
                if ARCLENGTH_FALLBACK and done > 0.0:
                    y = _arclength_dilatancy(driver, problem, material, y, done, step, reg, inertia,
                                             fraction - done, log)
                    break
                problem.material = material
                error = SolveDivergedError(
                    f"the dilatancy path stopped at {done:.4g} of the law (Newton failed from there "
                    f"to {fraction:.4g}: {type(exc).__name__})", driver.history,
                    (step, reg.epsilon, inertia), driver.full(y))
                error.dilatancy_path = log
                raise error from None
            size = 0.5 * (fraction - done)
            continue
        iterations = sum(r.stage == "newton" for r in driver.history[h0:])
        log.append({**entry, "converged": True, "records": len(driver.history) - h0,
                    "newton_iterations": iterations})
        previous, y, size = (done, y), y_new, fraction - done
        done = fraction
        if iterations <= _PATH_EASY_ITERATIONS:
            size = min(2.0 * size, largest)
    problem.material = material
    return y


ARCLENGTH_FALLBACK = True
"""Where the step control of :func:`_follow_dilatancy` fails down to its smallest step, continue
by pseudo-arclength (:func:`_arclength_dilatancy`) instead of stopping (tests switch it off)."""
_ARCLENGTH_MAX_STEPS = 200
_ARCLENGTH_MIN_FACTOR = 1.0 / 256  # smallest arclength step, relative to the first


def _pressure_mask(driver, n_u):
    """Reduced unknowns that are pressure DOFs (the constraints never mix u and p)."""
    T = driver.T.tocsr()
    mask = np.zeros(T.shape[1], dtype=bool)
    mask[T[n_u:].indices] = True
    return mask


def _arclength_dilatancy(driver, problem, material, y, s, step, reg, inertia, ds0, log):
    """Pseudo-arclength continuation (Keller) of the dilatancy path from the converged state
    ``(y, s)`` to ``s = 1``, where the natural path's smallest step failed.

    Unknowns ``z = (y, s)``; inner product ``<a, b> = sum_i w_i a_i b_i / n + a_s b_s`` with
    ``w = 1/U^2`` on velocity and ``1/P^2`` on pressure unknowns (``U``, ``P``: the largest
    ``|u|``, ``|p|`` of ``y``). Tangent ``tau ~ (t, 1)``, ``J t = -dR/ds`` (``dR/ds`` by a forward
    difference), oriented along the previous one; predictor ``z + dsigma tau``; corrector Newton on
    ``R(y, s) = 0``, ``<tau, z - z_pred> = 0`` by block elimination (two solves with one
    factorization: ``J a = -R``, ``J b = -dR/ds``), a backtracking line search on ``|R|``, to the
    intermediate tolerance within :data:`_PATH_NEWTON_ITERATIONS`. A failed corrector halves
    ``dsigma`` (down to :data:`_ARCLENGTH_MIN_FACTOR` of the first, which makes the predictor
    advance ``s`` by ``ds0``), one within :data:`_PATH_EASY_ITERATIONS` doubles it. When the
    predictor would pass ``s = 1`` the step ends with Newton at the law itself (``s = 1``, to
    ``rtol``) from the tangent predictor. A tangent with ``ds/dsigma <= 0`` is a fold of the path:
    raised as :class:`SolveDivergedError` naming the turning point. Log entries carry
    ``"arclength": True`` and the tangent's ``ds/dsigma``."""
    options = problem.options
    tol = max(options.intermediate_rtol, options.rtol) * driver.r_ref
    pmask = _pressure_mask(driver, problem.n_u)
    u_scale = float(np.max(np.abs(y[~pmask]), initial=0.0)) or 1.0
    p_scale = float(np.max(np.abs(y[pmask]), initial=0.0)) or 1.0
    weight = np.where(pmask, 1.0 / p_scale**2, 1.0 / u_scale**2) / y.size

    def inner(a, a_s, b, b_s):
        return float(np.dot(weight * a, b)) + a_s * b_s

    def at(fraction):
        problem.material = material.dilatancy_path(min(max(fraction, 0.0), 1.0))

    def r_s(y_, s_, r_):  # dR/ds, forward difference (backward at s = 1)
        h = 1e-6 if s_ + 1e-6 <= 1.0 else -1e-6
        at(s_ + h)
        r2 = driver._residual(y_, reg, inertia)
        at(s_)
        return (r2 - r_) / h

    def fail(message, state):
        problem.material = material
        error = SolveDivergedError(message, driver.history, (step, reg.epsilon, inertia), driver.full(state))
        error.dilatancy_path = log
        return error

    def tangent(y_, s_, previous=None, linearized=None):
        at(s_)
        r, j = linearized if linearized is not None else driver._linearize(y_, reg, inertia, newton=True)[:2]
        t, ts = driver._solve(j, -r_s(y_, s_, r))
        norm = math.sqrt(inner(t, 1.0, t, 1.0))
        tau, tau_s = t / norm, 1.0 / norm
        if previous is not None and inner(tau, tau_s, *previous) < 0:
            tau, tau_s = -tau, -tau_s
        return tau, tau_s

    s_start = s
    try:
        tau, tau_s = tangent(y, s)
        tau_s_start = tau_s
    except _LinearFailure as exc:
        raise fail(f"the dilatancy path stopped at {s:.4g} of the law (pseudo-arclength: the tangent's "
                   f"linear solve failed: {exc})", y) from None
    first = ds0 / tau_s
    dsigma, smallest = first, first * _ARCLENGTH_MIN_FACTOR
    for _ in range(_ARCLENGTH_MAX_STEPS):
        to_end = tau_s > 0 and s + dsigma * tau_s >= 1.0 - 1e-9
        h0 = len(driver.history)
        entry = {"from": s, "arclength": True, "tangent_s": tau_s, "dsigma": dsigma}
        if to_end:  # the law itself, Newton from the tangent predictor
            at(1.0)
            guess = y + ((1.0 - s) / tau_s) * tau
            try:
                y_end = driver.converge(guess, step, reg, inertia, options.rtol, newton_first=True, stall=True,
                                        max_newton=options.max_newton_iterations)
            except (NewtonStall, SolveDivergedError) as exc:
                log.append({**entry, "to": 1.0, "converged": False, "records": len(driver.history) - h0,
                            "message": type(exc).__name__})
                dsigma = 0.5 * min(dsigma, (1.0 - s) / tau_s)
                if dsigma < smallest:
                    raise fail(f"the dilatancy path stopped at {s:.4g} of the law (pseudo-arclength from "
                               f"{s_start:.4g}: Newton at the law failed from every step down to the smallest)",
                               y) from None
                continue
            log.append({**entry, "to": 1.0, "converged": True, "records": len(driver.history) - h0,
                        "newton_iterations": sum(r.stage == "newton" for r in driver.history[h0:])})
            problem.material = material
            return y_end
        y_c, s_c = y + dsigma * tau, s + dsigma * tau_s
        y_p, s_p = y_c.copy(), s_c
        converged, it, reason, linearized = False, 0, "corrector", None
        try:
            while it < _PATH_NEWTON_ITERATIONS:
                if not 0.0 < s_c <= 1.0:
                    reason = f"s = {s_c:.4g} left (0, 1]"
                    break
                at(s_c)
                r, j, ta = driver._linearize(y_c, reg, inertia, newton=True)
                res = float(np.linalg.norm(r))
                constraint = inner(tau, tau_s, y_c - y_p, s_c - s_p)
                if res <= tol and abs(constraint) <= 1e-8:
                    converged, linearized = True, (r, j)
                    break
                a, b, ts = driver._solve_pair(j, -r, -r_s(y_c, s_c, r))
                d_s = -(constraint + inner(tau, 0.0, a, 0.0)) / (tau_s + inner(tau, 0.0, b, 0.0))
                d_y = a + d_s * b
                alpha, accepted = 1.0, False
                while alpha >= 1.0 / 16:
                    s_try = s_c + alpha * d_s
                    if 0.0 < s_try <= 1.0:
                        at(s_try)
                        res_try = float(np.linalg.norm(driver._residual(y_c + alpha * d_y, reg, inertia)))
                        if np.isfinite(res_try) and res_try <= (1.0 - 1e-4 * alpha) * res:
                            accepted = True
                            break
                    alpha *= 0.5
                it += 1
                driver._record(step, reg, inertia, "arclength", it, res_try if accepted else res, math.inf,
                               alpha if accepted else 0.0, ta, ts)
                if not accepted:
                    reason = "line search"
                    break
                y_c, s_c = y_c + alpha * d_y, s_try
        except _LinearFailure as exc:
            reason = f"linear solve: {exc}"
        if converged:
            try:
                tau_new, tau_s_new = tangent(y_c, s_c, (tau, tau_s), linearized)
            except _LinearFailure as exc:
                converged, reason = False, f"tangent: {exc}"
        if not converged:
            log.append({**entry, "to": s_p, "converged": False, "records": len(driver.history) - h0,
                        "message": reason})
            dsigma *= 0.5
            if dsigma < smallest:
                raise fail(f"the dilatancy path stopped at {s:.4g} of the law (pseudo-arclength from "
                           f"{s_start:.4g}: the corrector failed down to the smallest step; last: {reason}; "
                           f"the tangent's ds/dsigma {tau_s_start:.3g} -> {tau_s:.3g}"
                           f"{', turning: a fold close ahead' if tau_s < 0.9 * tau_s_start else ''})", y) from None
            continue
        log.append({**entry, "to": s_c, "converged": True, "records": len(driver.history) - h0,
                    "newton_iterations": it, "tangent_s_after": tau_s_new})
        if tau_s_new <= 0:
            raise fail(f"the dilatancy path turns back at s = {max(s, s_c):.4g} of the law (a fold: "
                       f"pseudo-arclength from {s_start:.4g}, ds/dsigma {tau_s:.3g} -> {tau_s_new:.3g}); the "
                       "steady equations have no solution on this branch beyond it", y_c) from None
        y, s, tau, tau_s = y_c, s_c, tau_new, tau_s_new
        if it <= _PATH_EASY_ITERATIONS:
            dsigma *= 2.0
    raise fail(f"the dilatancy path stopped at {s:.4g} of the law (pseudo-arclength from {s_start:.4g}: "
               f"{_ARCLENGTH_MAX_STEPS} steps)", y)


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


def result_parameters(result: SteadyResult) -> dict:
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



def transfer_fields(result: SteadyResult, mesh) -> tuple[np.ndarray, np.ndarray]:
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


def solve_hopper(geometry, mesh_options, material=None, *, wall_friction: float | None = None,
                 free_slip: bool = False, surcharge: float = 0.0, options: SolverOptions | None = None,
                 linear_solver: Callable | None = None, slip_velocity: float = 1e-3) -> SteadyResult:
    """Mesh a :mod:`hopperfem.geometry` hopper and solve its steady discharge.

    ``axisymmetric`` and the boundary conditions follow from the geometry
    (:func:`hopper_conditions`); ``material`` defaults to glass beads of 3 mm."""
    from hopperfem.material import GLASS_BEADS_3MM

    material = GLASS_BEADS_3MM if material is None else material
    options = options or SolverOptions()
    options = dataclasses.replace(options, axisymmetric=bool(geometry.axisymmetric))
    mesh = geometry.mesh(mesh_options)
    bcs = hopper_conditions(wall_friction, free_slip=free_slip, surcharge=surcharge,
                            axisymmetric=options.axisymmetric, slip_velocity=slip_velocity)
    return solve_steady(mesh, material, bcs, options, linear_solver, geometry=geometry)


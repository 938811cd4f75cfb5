"""Transient viscous elastic–plastic discharge on the fixed (Eulerian) hopper mesh.

The seed's model (DESIGN.md section 3): total stress ``sigma = sigma_ep + sigma_v``.

* ``sigma_ep`` -- isotropic elastic, perfectly plastic Drucker–Prager stress of
  :mod:`hopperfem.elastoplastic` (its return mapping and consistent tangent are reused as they
  are), carried with the material and rotated with the Jaumann rate.
* ``sigma_v = 2 eta_v D`` -- the rate part of a viscous law of :mod:`hopperfem.material`:
  ``eta_v = eta_law - tau_y / sqrt(|gamma_dot|^2 + eps^2)`` with the law's own yield stress
  ``tau_y`` removed (the yield lives in ``sigma_ep``) and its floor ``eta_min`` kept (no cap).
  For ``DruckerPrager(viscous_part=eta)`` this is ``eta_min + eta``; for ``MuI`` it is
  ``eta_min + (mu(I) - mu_s) p / |gamma_dot|``; ``Newtonian``/``Bingham`` give their viscosity.

Unknowns per time step (implicit Euler): the velocity ``u`` (vector P2) and the pressure
increment ``q`` of the step (P1, Taylor–Hood), so the nearly incompressible stiff limit does not
lock. With ``sigma~`` the transported, rotated stress of the previous step at the quadrature
points, the trial strain increment handed to the return mapping is

    d_eps = dt dev D(u) - q / (3 K) I,      i.e. trial = sigma~ + 2 G dt dev D(u) - q I,

and the discrete equations are, for all test functions ``(v, r)``, with ``w = 1`` (plane, per
unit depth) or ``2 pi r`` (axisymmetric: ``D_tt = u_r / r``, ``div u`` with ``u_r / r``):

    ∫ [rho (u - u_n)/dt + rho (u·∇)u]·v + [sigma_ep(u, q) + 2 eta_v D(u)] : D(v) - rho g·v  w dx
      + ∫_wall (t_n v·n - tau v·t) w ds = 0
    -∫ r (div u + q / (K dt)) w dx = 0

Apex points (trial pressure below the apex ``k_dp / mu_dp``): the committed state goes to the
apex as in the static solver (zero stress when cohesionless), so no tension is stored; within
the step the momentum balance sees the trial stress ``-p_trial I`` (deviator dropped), i.e.
the step's tension acts as the incompressibility multiplier, as the steady solver's pressure
does. Without it the zero-stress zone above the outlet dilates freely, there is no density
variable to account for the volume created, and the discharge runs away. The dilatancy angle
must be 0 (isochoric plastic flow: the return mapping does not change the pressure on the
cone).

Stress transport: semi-Lagrangian. Each quadrature point ``x`` is traced back along the last
velocity, ``x_d = x - dt u_n(x)``; the internal variables (stress, plastic strain, equivalent
plastic strain) are fitted per element by a linear polynomial (local L2 fit of the quadrature
values) and the fits are evaluated at ``x_d``; the new value is
``f(x) + [fit(x_d) - fit(x)]``, so the element-scale fit residual is kept and a material at rest
keeps its state exactly. A departure point outside the mesh (inflow through the top, or just
across a wall) takes the own element's fit at the nearest point of that element (barycentric
coordinates clipped): the boundary value is carried in, without extrapolation. The pressure part of the transported stress is then replaced by its L2 projection onto the
continuous P1 space (``continuous_pressure``, on by default): the momentum balance can only
correct a continuous P1 pressure (the increment ``q``), and sub-element pressure modes kept in the
history otherwise accumulate and drive the flow slowly away from the steady state (observed:
the stiff wedge run drifting to +9 % in discharge rate and 28 % in velocity after matching the
steady solver; with the projection it stays at 0.2 %). A state at rest is not transported at all,
so the filled state is kept exactly until the outlet opens. Then the Hughes–Winget rotation ``sigma~ = Q sigma Q^T``,
``Q = (I - dt W/2)^-1 (I + dt W/2)``, ``W`` the spin of ``u_n``, makes the update objective
(Jaumann). Inertia ``rho (u·∇)u`` is Eulerian and implicit (Newton), as in the steady solver.

Walls: the static solver's penalty contact, made incremental. Wall tractions live at the wall
quadrature points (they belong to the fixed wall, not the material): normal pressure
``t_n <- max(0, t_n + kappa dt u·n)`` (bilateral: no max), tangential traction on the material
``tau <- clip(tau - kappa dt u·t, -mu_w |t_n|, mu_w |t_n|)`` (elastic stick, Coulomb slip;
``|t_n|`` so that a bilateral wall in tension keeps the static solver's friction),
``t`` the upward wall tangent. They start from the static state's wall tractions, so the filled
state is an exact equilibrium of the transient equations.

Outlet: closed (``u = 0``, the plug) until ``outlet_open_time``, then traction free. Top:
traction free; the domain stays full (material enters through the top, the continuously fed
hopper of the steady solver). Axis: ``u_r = 0``.

Time step: implicit Euler is unconditionally stable for the elastic waves and the viscous
term; the semi-Lagrangian transport is stable for any step and accurate for a Courant number
``max |u| dt / h`` of order 1. The controller takes ``dt = min(max_time_step,
growth * dt_last, cfl * min(h / |u|), elastic_cfl * h / c_p (if set))`` and halves the step
when Newton fails to converge in ``max_newton_iterations`` (up to ``max_step_cuts`` times, then
:class:`TransientSolveError` with the history). ``h`` is the element diameter, ``c_p`` the
P-wave speed ``sqrt((K + 4G/3) / rho)``.

Module layout: the options, the state, :class:`TransientProblem` (the discrete step equations
with their consistent Jacobian, about 300 lines that belong to one discretization and stay
together), the start states, the time marching and :func:`solve_transient`; the stress
transport is :mod:`hopperfem.transport`, the time series :mod:`hopperfem.transient_history`,
checkpoints :mod:`hopperfem.transient_checkpoint`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import scipy.sparse as sp

from hopperfem import kinematics, wall_contact
from hopperfem.boundaries import AXIS, OUTLET, WALL
from hopperfem.conditions import WallContact
from hopperfem.constants import STANDARD_GRAVITY
from hopperfem.elastoplastic import (
    APEX,
    ElastoPlasticMaterial,
    PlasticState,
    pressure,
    return_map,
)
from hopperfem.linalg import superlu_solver
from hopperfem.material import is_dilatant
from hopperfem.nonlinear import newton
from hopperfem.profiles import WallProfile, wall_profile
from hopperfem.transient_history import (  # noqa: F401  (History, record, is_steady: this API)
    History, is_steady, record, transition_height, wall_side)
from hopperfem.transport import SemiLagrangianTransport, jaumann_rotate

_SHEAR_WEIGHT = kinematics.CONTRACTION_WEIGHT  # a:b = sum(w_k a_k b_k) for (xx, zz, tt, xz)
_IDENTITY = kinematics.IDENTITY


# ------------------------------------------------------------------------------ parameters


@dataclass(frozen=True)
class TransientOptions:
    """Time marching of :func:`march` (SI units).

    end_time (float) - stop at this time [s], > 0
    outlet_open_time (float) - the plug is removed at this time [s], >= 0 (beyond end_time:
        never, the filled state is held)
    initial_time_step (float) - first dt [s], > 0
    max_time_step (float) - [s], >= initial_time_step
    min_time_step (float) - give up below this dt [s], > 0
    cfl (float) - Courant number bound max|u| dt / h of the transport, > 0
    elastic_cfl (float | None) - optional bound c_p dt / h (to resolve elastic waves), > 0
    growth (float) - largest dt ratio between steps, >= 1
    newton_rtol (float) - converged when |R| <= newton_rtol * max(|weight|, |rho M u_n / dt|)
        (free dofs, as force vectors), in (0, 1)
    max_newton_iterations (int) - per attempt, >= 1
    max_step_cuts (int) - dt halvings of one step before giving up, >= 0
    steady_tolerance (float) - steady when discharge rate and kinetic energy vary by less than
        this (relative) over steady_window, > 0
    steady_window (float) - [s], > 0
    stop_at_steady (bool) - end the run once steady (after the outlet opened)
    inertia (bool) - keep rho (u·∇)u (rho du/dt is always kept)
    record_interval (int) - write a history row every this many steps, >= 1
    axisymmetric (bool | None) - :func:`solve_transient` only: None takes the static state's
        (plane when starting at rest); a given value must agree with the static state
    gravity (float | None) - [m/s^2] along -z, :func:`solve_transient` only: None takes the
        static state's (STANDARD_GRAVITY at rest); a given value must agree with it
    """

    end_time: float = 1.0
    outlet_open_time: float = 0.0
    initial_time_step: float = 1e-4
    max_time_step: float = 1e-2
    min_time_step: float = 1e-9
    cfl: float = 1.0
    elastic_cfl: float | None = None
    growth: float = 1.3
    newton_rtol: float = 1e-7
    max_newton_iterations: int = 15
    max_step_cuts: int = 10
    steady_tolerance: float = 2e-3
    steady_window: float = 0.05
    stop_at_steady: bool = True
    inertia: bool = True
    record_interval: int = 1
    axisymmetric: bool | None = None
    gravity: float | None = None

    def __post_init__(self):
        def check(name, ok, allowed):
            if not ok:
                raise ValueError(f"{name} = {getattr(self, name)!r} is outside the allowed range: "
                                 f"{allowed}")

        finite = lambda v: isinstance(v, (int, float)) and math.isfinite(v)  # noqa: E731
        check("end_time", finite(self.end_time) and self.end_time > 0, "> 0 [s]")
        check("outlet_open_time", isinstance(self.outlet_open_time, (int, float))
              and self.outlet_open_time >= 0, ">= 0 [s]")
        check("initial_time_step", finite(self.initial_time_step) and self.initial_time_step > 0,
              "> 0 [s]")
        check("max_time_step", finite(self.max_time_step)
              and self.max_time_step >= self.initial_time_step, ">= initial_time_step [s]")
        check("min_time_step", finite(self.min_time_step)
              and 0 < self.min_time_step <= self.initial_time_step, "(0, initial_time_step] [s]")
        check("cfl", finite(self.cfl) and self.cfl > 0, "> 0")
        check("elastic_cfl", self.elastic_cfl is None or (finite(self.elastic_cfl)
                                                          and self.elastic_cfl > 0), "> 0 or None")
        check("growth", finite(self.growth) and self.growth >= 1, ">= 1")
        check("newton_rtol", finite(self.newton_rtol) and 0 < self.newton_rtol < 1, "(0, 1)")
        check("max_newton_iterations", isinstance(self.max_newton_iterations, int)
              and self.max_newton_iterations >= 1, "integer >= 1")
        check("max_step_cuts", isinstance(self.max_step_cuts, int) and self.max_step_cuts >= 0,
              "integer >= 0")
        check("steady_tolerance", finite(self.steady_tolerance) and self.steady_tolerance > 0, "> 0")
        check("steady_window", finite(self.steady_window) and self.steady_window > 0, "> 0 [s]")
        check("record_interval", isinstance(self.record_interval, int)
              and self.record_interval >= 1, "integer >= 1")
        check("axisymmetric", self.axisymmetric is None or isinstance(self.axisymmetric, bool),
              "True, False or None")
        check("gravity", self.gravity is None or (finite(self.gravity) and self.gravity >= 0),
              ">= 0 [m/s^2] or None")


class DilatantLawNotSupported(ValueError):
    """The transient solver was given a dilatant law (:func:`hopperfem.material.is_dilatant`,
    e.g. ``MuPhiI``) as its viscous part: its density ``rho_s Phi(I)`` is not a transient
    unknown here (docs/transient.md, "Dilatant laws", says what is missing)."""


class TransientSolveError(RuntimeError):
    """A time step failed after ``max_step_cuts`` cuts; ``history`` holds the step records and
    ``state`` the last committed state."""

    def __init__(self, message, history, state=None):
        super().__init__(message)
        self.history = history
        self.state = state


@dataclass
class TransientState:
    """Everything that evolves. Quadrature arrays have shape (..., n_elements, n_points).

    time [s]; step (int); time_step: the dt the next step will try [s];
    velocity : (n_u,) [m/s] DOFs of the P2 velocity;
    plastic : PlasticState, ``plastic.stress`` = sigma_ep (xx, zz, tt, xz) [Pa];
    wall_normal, wall_shear : (n_wall_facets, n_facet_points) [Pa]: wall pressure t_n and
        tangential traction tau on the material along the upward wall tangent.
    """

    time: float
    step: int
    time_step: float
    velocity: np.ndarray
    plastic: PlasticState
    wall_normal: np.ndarray
    wall_shear: np.ndarray

    def copy(self) -> "TransientState":
        return TransientState(self.time, self.step, self.time_step, self.velocity.copy(),
                              self.plastic.copy(), self.wall_normal.copy(), self.wall_shear.copy())


# ------------------------------------------------------------------------------ the problem


class TransientProblem:
    """Discrete operators of one mesh, material, viscous law and wall.

    mesh : skfem.MeshTri with boundaries WALL, OUTLET (and AXIS when axisymmetric) [m]
    material : ElastoPlasticMaterial (dilatancy angle 0)
    viscous : a law of :mod:`hopperfem.material` for sigma_v, or None (sigma_v = 0)
    conditions : :class:`hopperfem.conditions.WallContact` - wall friction mu_w and contact mode
    axisymmetric : bool
    gravity : float [m/s^2] >= 0, acting along -z
    wall_stiffness : float kappa [Pa/m] > 0 (normal and tangential penalty; default
        1e3 E / h, h the mean wall facet length, the static solver's default)
    intorder : int - quadrature order (the static state's)
    geometry : the hopper the mesh was made from, or None; gives the transition height of the
        history rows (else the wall vertex where the mesh's wall turns most)
    continuous_pressure : bool - after each transport, replace the pressure of the stress history
        by its L2 projection onto the continuous P1 space (module docstring)
    """

    def __init__(self, mesh, material, viscous=None, conditions: WallContact = WallContact(), *,
                 axisymmetric=False, gravity=STANDARD_GRAVITY, wall_stiffness=None, intorder=None,
                 continuous_pressure=True, geometry=None):
        from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector, FacetBasis, MeshTri

        if not isinstance(mesh, MeshTri):
            raise ValueError(f"mesh must be a skfem.MeshTri, got {type(mesh).__name__}")
        if not isinstance(material, ElastoPlasticMaterial):
            raise ValueError(f"material must be an ElastoPlasticMaterial, got {type(material).__name__}")
        if material.dilatancy_angle_deg != 0.0:
            raise ValueError(f"dilatancy_angle_deg = {material.dilatancy_angle_deg!r}: the transient "
                             "solver needs isochoric plastic flow (dilatancy_angle_deg = 0)")
        required = {WALL, OUTLET} | ({AXIS} if axisymmetric else set())
        missing = required - set(mesh.boundaries or {})
        if missing:
            raise ValueError(f"mesh boundaries {sorted(mesh.boundaries or {})} lack {sorted(missing)}")
        if viscous is not None:
            if not hasattr(viscous, "viscosity") or not hasattr(viscous, "yield_stress"):
                raise ValueError(f"viscous = {viscous!r} is not a hopperfem.material law")
            if is_dilatant(viscous):
                raise DilatantLawNotSupported(
                    f"viscous = {type(viscous).__name__} (law {viscous.parameters().get('law')!r}) has a "
                    "flow-dependent density, which the transient solver does not carry (one "
                    "bulk_density, no mass equation for rho); use its mu_law (MuPhiI.mu_law, constant "
                    "density rho_s phi_max) or the steady solver (docs/transient.md)")
            if getattr(viscous, "correction", None) is not None:
                raise ValueError(f"viscous = {type(viscous).__name__} carries a frozen nonlocal fluidity "
                                 "correction of the steady solver's quadrature points; the transient solver "
                                 "has no fluidity field (docs/transient.md, 'Nonlocal fluidity'): give the "
                                 "local law")
            if abs(viscous.bulk_density - material.bulk_density) > 1e-6 * material.bulk_density:
                raise ValueError(f"viscous law bulk_density {viscous.bulk_density!r} kg/m^3 differs from the "
                                 f"material density {material.bulk_density!r} kg/m^3")
        if not (math.isfinite(gravity) and gravity >= 0):
            raise ValueError(f"gravity = {gravity!r} m/s^2 must be >= 0")
        if not isinstance(conditions, WallContact):
            raise ValueError(f"conditions must be a hopperfem.conditions.WallContact, got "
                             f"{type(conditions).__name__}")
        self.mesh, self.material, self.viscous = mesh, material, viscous
        self.conditions, self.geometry = conditions, geometry
        self.axisymmetric = bool(axisymmetric)
        self.gravity, self.mu_w = float(gravity), conditions.wall_friction
        self.unilateral = conditions.unilateral_contact
        self.rho = material.bulk_density
        self.intorder = int(intorder or (4 + (1 if axisymmetric else 0)))

        element = ElementVector(ElementTriP2())
        self.ubasis = ub = Basis(mesh, element, intorder=self.intorder)
        self.pbasis = pb = ub.with_element(ElementTriP1())
        self.n_u, self.n_p = ub.N, pb.N
        self.n = self.n_u + self.n_p
        x = np.asarray(ub.global_coordinates())
        self.x_quad = x
        r = x[0] if axisymmetric else None
        self.weights = ub.dx * (2.0 * np.pi * r if axisymmetric else 1.0)
        nb = ub.Nbfun
        self.values = np.stack([np.asarray(ub.basis[k][0]) for k in range(nb)], axis=1)  # (2, nb, ne, nq)
        self.grads = np.stack([np.asarray(ub.basis[k][0].grad) for k in range(nb)], axis=2)
        self.B = kinematics.strain(self.grads, self.values, x, axisymmetric)  # (4, nb, ne, nq)
        self.divB = self.B[0] + self.B[1] + self.B[2]
        self.Bdev = self.B - self.divB[None] / 3.0 * _IDENTITY[:, None, None, None]
        self.psi = np.array([np.asarray(pb.basis[k][0]) for k in range(pb.Nbfun)])
        local = np.vstack([ub.element_dofs, self.n_u + pb.element_dofs])  # (nb + 3, ne)
        self._rows = np.broadcast_to(local[:, None, :], (local.shape[0],) * 2 + local.shape[1:]).ravel()
        self._cols = np.broadcast_to(local[None, :, :], (local.shape[0],) * 2 + local.shape[1:]).ravel()
        self._local = local
        self.gravity_load = self._vector(
            np.concatenate([-self.rho * self.gravity
                            * np.einsum("ieq,eq->ie", self.values[1], self.weights),
                            np.zeros((pb.Nbfun, mesh.t.shape[1]))]))

        fb = FacetBasis(mesh, element, facets=mesh.boundaries[WALL], intorder=self.intorder)
        self.wall_basis = fb
        xw = np.asarray(fb.global_coordinates())
        self.wall_x = xw
        self.wall_weights = fb.dx * (2.0 * np.pi * xw[0] if axisymmetric else 1.0)
        self.normal = fb.normals
        self.up = wall_contact.tangent_away_from_outlet(self.normal, xw)  # the static solver's
        wv = np.array([np.asarray(fb.basis[i][0]) for i in range(fb.Nbfun)]).transpose(1, 0, 2, 3)
        self.wall_vn = np.einsum("aifq,afq->ifq", wv, self.normal)
        self.wall_vt = np.einsum("aifq,afq->ifq", wv, self.up)
        self.wall_dofs = fb.element_dofs
        wd = self.wall_dofs
        self._wrows = np.broadcast_to(wd[:, None, :], (wd.shape[0],) * 2 + wd.shape[1:]).ravel()
        self._wcols = np.broadcast_to(wd[None, :, :], (wd.shape[0],) * 2 + wd.shape[1:]).ravel()
        facet_nodes = mesh.p[:, mesh.facets[:, mesh.boundaries[WALL]]]
        h_wall = np.linalg.norm(facet_nodes[:, 1] - facet_nodes[:, 0], axis=0).mean()
        self.kappa = float(wall_stiffness if wall_stiffness is not None
                           else 1e3 * material.youngs_modulus / h_wall)
        if not (math.isfinite(self.kappa) and self.kappa > 0):
            raise ValueError(f"wall_stiffness = {wall_stiffness!r} Pa/m must be > 0")

        self.outlet_dofs = ub.get_dofs(mesh.boundaries[OUTLET]).all()
        self.axis_dofs = (ub.get_dofs(mesh.boundaries[AXIS]).all("u^1") if axisymmetric
                          else np.zeros(0, dtype=int))
        self.element_size = self._element_diameters()
        self.wave_speed = math.sqrt((material.bulk_modulus + 4.0 * material.shear_modulus / 3.0)
                                    / self.rho)
        self._transport = SemiLagrangianTransport(mesh, ub)
        self.continuous_pressure = bool(continuous_pressure)
        self._mass_local = _gram(self.values * (self.rho * self.weights), self.values)
        self._pressure_mass_local = _gram((self.psi * self.weights)[None], self.psi[None])
        self._reference = None

    # -- helpers ------------------------------------------------------------------------------
    def _element_diameters(self):
        p, t = self.mesh.p, self.mesh.t
        edges = [np.linalg.norm(p[:, t[i]] - p[:, t[(i + 1) % 3]], axis=0) for i in range(3)]
        return np.min(edges, axis=0)

    def _vector(self, local):
        return np.bincount(self._local.ravel(), weights=local.ravel(), minlength=self.n)

    def fixed_dofs(self, outlet_open: bool) -> np.ndarray:
        fixed = [self.axis_dofs] + ([] if outlet_open else [self.outlet_dofs])
        return np.unique(np.concatenate(fixed).astype(int))

    def velocity_at_quadrature(self, u):
        U = np.einsum("aieq,ie->aeq", self.values, u[self.ubasis.element_dofs])
        G = np.einsum("abieq,ie->abeq", self.grads, u[self.ubasis.element_dofs])
        return U, G

    def strain_rate(self, u):
        """(4, ne, nq) D = sym grad u (xx, zz, tt, xz) [1/s]."""
        return np.einsum("aieq,ie->aeq", self.B, u[self.ubasis.element_dofs])

    def viscous_viscosity(self, D, p):
        """eta_v (ne, nq) [Pa s]: the viscous law without its yield part (module docstring)."""
        if self.viscous is None:
            return np.zeros(D.shape[1:])
        gamma_sq = 2.0 * np.einsum("a,aeq->eq", _SHEAR_WEIGHT, D * D)
        reg = dataclasses.replace(self.viscous.default_regularization(self.gravity or STANDARD_GRAVITY),
                                  eta_max=math.inf)
        eta = self.viscous.viscosity(gamma_sq, p, reg).eta
        rate = np.sqrt(gamma_sq + reg.epsilon**2)
        return np.maximum(eta - self.viscous.yield_stress(p) / rate, reg.eta_min)

    def time_step_bound(self, u, options: TransientOptions) -> float:
        """The stability/accuracy bound on dt (module docstring)."""
        U, _ = self.velocity_at_quadrature(u)
        speed = np.sqrt((U**2).sum(axis=0)).max(axis=1)
        bound = options.max_time_step
        if speed.max() > 0:
            bound = min(bound, options.cfl * float(np.min(self.element_size / np.maximum(speed, 1e-300))))
        if options.elastic_cfl is not None:
            bound = min(bound, options.elastic_cfl * float(self.element_size.min()) / self.wave_speed)
        return bound

    # -- one implicit step ----------------------------------------------------------------------
    def transported(self, state: TransientState, dt: float) -> PlasticState:
        """Semi-Lagrangian transport and Jaumann rotation of the internal variables."""
        u = state.velocity
        if not np.any(u):
            return state.plastic.copy()
        U, G = self.velocity_at_quadrature(u)
        ps = state.plastic
        fields = np.concatenate([ps.stress, ps.plastic_strain, ps.eq_plastic_strain[None]])
        moved = self._transport(fields, self.x_quad - dt * U)
        spin = 0.5 * (G[0, 1] - G[1, 0])  # W_xz
        theta = 2.0 * np.arctan(0.5 * dt * spin)
        stress = jaumann_rotate(moved[:4], theta)
        if self.continuous_pressure:  # the pressure history as a continuous P1 field
            p = pressure(stress)
            p_h = np.einsum("keq,ke->eq", self.psi, self.pbasis.project(p)[self.pbasis.element_dofs])
            stress = stress + (p - p_h) * _IDENTITY[:, None, None]
        return PlasticState(stress, jaumann_rotate(moved[4:8], theta), moved[8], ps.mode.copy())

    def evaluate(self, x, u_old, history: PlasticState, wall_n, wall_t, dt, inertia, jacobian=True):
        """Residual (and Jacobian) of the step equations at ``x = [u, q]``."""
        mat = self.material
        K = mat.bulk_modulus
        u, q = x[:self.n_u], x[self.n_u:]
        edofs = self.ubasis.element_dofs
        D = self.strain_rate(u)
        Q = np.einsum("keq,ke->eq", self.psi, q[self.pbasis.element_dofs])
        trD = D[0] + D[1] + D[2]
        d_eps = dt * (D - trD / 3.0 * _IDENTITY[:, None, None]) - (Q / (3.0 * K)) * _IDENTITY[:, None, None]
        stress, tangent, trial = return_map(d_eps, history, mat)
        apex = trial.mode == APEX
        if apex.any():  # within the step, the trial tension is the incompressibility multiplier
            p_trial = pressure(history.stress) - K * (d_eps[0] + d_eps[1] + d_eps[2])
            stress = np.where(apex, -p_trial * _IDENTITY[:, None, None], stress)
            tangent = np.where(apex, K * np.outer(_IDENTITY, _IDENTITY)[:, :, None, None], tangent)
        eta_v = self.viscous_viscosity(D, pressure(stress))
        w = self.weights
        U, G = self.velocity_at_quadrature(u)
        Uo, _ = self.velocity_at_quadrature(u_old)
        accel = self.rho * (U - Uo) / dt
        if inertia:
            accel = accel + self.rho * np.einsum("deq,cdeq->ceq", U, G)
        total = stress + 2.0 * eta_v * D
        r_u = (np.einsum("aeq,aieq->ie", total * _SHEAR_WEIGHT[:, None, None] * w, self.B)
               + np.einsum("ceq,cieq->ie", accel * w, self.values))
        r_p = -np.einsum("keq,eq->ke", self.psi, (trD + Q / (K * dt)) * w)
        residual = self._vector(np.concatenate([r_u, r_p])) - self.gravity_load

        t_n, tau, dn, dt_t, dn_t = self._wall(u, wall_n, wall_t, dt)
        ww = self.wall_weights
        r_w = np.einsum("ifq,fq->if", self.wall_vn, t_n * ww) - np.einsum("ifq,fq->if", self.wall_vt, tau * ww)
        residual[:self.n_u] += np.bincount(self.wall_dofs.ravel(), weights=r_w.ravel(), minlength=self.n_u)
        new_state = (trial, t_n, tau)
        if not jacobian:
            return residual, None, new_state

        Bw = self.B * (_SHEAR_WEIGHT[:, None, None, None] * w)
        TB = dt * np.einsum("abeq,bjeq->ajeq", tangent, self.Bdev) + 2.0 * eta_v * self.B
        k_uu = _gram(Bw, TB) + self._mass_local / dt
        if inertia:
            conv = (np.einsum("deq,cdjeq->cjeq", U, self.grads)
                    + np.einsum("djeq,cdeq->cjeq", self.values, G))
            k_uu += _gram(self.values * (self.rho * w), conv)
        TI = np.einsum("abeq,b->aeq", tangent, _IDENTITY) / (-3.0 * K)
        k_up = _gram(Bw, TI[:, None] * self.psi[None])
        k_pu = -_gram((self.psi * w)[None], self.divB[None])
        k_pp = -self._pressure_mass_local / (K * dt)
        local = _blocks(k_uu, k_up, k_pu, k_pp)
        matrix = sp.csr_matrix((local.ravel(), (self._rows, self._cols)), shape=(self.n, self.n))
        k_w = (np.einsum("ifq,jfq,fq->ijf", self.wall_vn, self.wall_vn, dn * ww)
               - np.einsum("ifq,jfq,fq->ijf", self.wall_vt, self.wall_vt, dt_t * ww)
               - np.einsum("ifq,jfq,fq->ijf", self.wall_vt, self.wall_vn, dn_t * ww))
        matrix = matrix + sp.csr_matrix((k_w.ravel(), (self._wrows, self._wcols)), shape=(self.n, self.n))
        return residual, matrix, new_state

    def _wall(self, u, wall_n, wall_t, dt):
        """Incremental penalty contact with Coulomb slip, and derivatives w.r.t. (u·n, u·t)."""
        ue = u[self.wall_dofs]
        un = np.einsum("ifq,if->fq", self.wall_vn, ue)
        ut = np.einsum("ifq,if->fq", self.wall_vt, ue)
        k = self.kappa * dt
        trial_n = wall_n + k * un
        if self.unilateral:
            on = trial_n > 0.0
            t_n = np.where(on, trial_n, 0.0)
        else:
            on = np.ones_like(trial_n, dtype=bool)
            t_n = trial_n
        dn = np.where(on, k, 0.0)  # d t_n / d u_n
        trial_t = wall_t - k * ut
        # bound mu_w |t_n| (bilateral, as the static solver: the bound in tension too)
        tau, slip, sign = wall_contact.coulomb_return(trial_t, t_n, self.mu_w)
        dt_t = np.where(slip, 0.0, -k)  # d tau / d u_t
        dn_t = np.where(slip, sign * np.sign(t_n) * self.mu_w * dn, 0.0)  # d tau / d u_n
        return t_n, tau, dn, dt_t, dn_t

    def reference_force(self, fixed, u_old, dt) -> float:
        """Scale of the momentum residual: the larger of the weight and rho u_n / dt (as forces)."""
        free = np.setdiff1d(np.arange(self.n_u), fixed)
        U, _ = self.velocity_at_quadrature(u_old)
        inertia = np.einsum("ceq,cieq->ie", self.rho * U / dt * self.weights, self.values)
        inertia = np.bincount(self.ubasis.element_dofs.ravel(), weights=inertia.ravel(),
                              minlength=self.n_u)
        return max(float(np.linalg.norm(self.gravity_load[free])),
                   float(np.linalg.norm(inertia[free])), 1e-300)

    # -- quantities ---------------------------------------------------------------------------
    def discharge_rate(self, u) -> float:
        """Mass flow rate out through the outlet [kg/s] (per unit depth when plane)."""
        from hopperfem.post import discharge_rate

        view = SimpleNamespace(mesh=self.mesh, velocity_basis=self.ubasis, velocity=u,
                               options=SimpleNamespace(intorder=self.intorder),
                               axisymmetric=self.axisymmetric,
                               material=SimpleNamespace(bulk_density=self.rho))
        return discharge_rate(view)

    def kinetic_energy(self, u) -> float:
        U, _ = self.velocity_at_quadrature(u)
        return float(0.5 * self.rho * np.sum((U**2).sum(axis=0) * self.weights))

    def parameters(self) -> dict:
        from hopperfem.static import asdict_material

        return {
            "material": asdict_material(self.material),
            "viscous": None if self.viscous is None else self.viscous.parameters(),
            "axisymmetric": self.axisymmetric, "gravity": self.gravity,
            "wall_friction": self.mu_w, "wall_stiffness": self.kappa,
            "unilateral_contact": self.unilateral, "intorder": self.intorder,
            "continuous_pressure": self.continuous_pressure,
            "geometry": (None if self.geometry is None
                         else {"kind": type(self.geometry).__name__, **dataclasses.asdict(self.geometry)}),
            "elements": "Taylor-Hood P2/P1 (velocity, pressure increment)",
            "n_elements": int(self.mesh.t.shape[1]), "n_unknowns": int(self.n),
            "p_wave_speed": self.wave_speed,
        }


def _gram(a, b):
    """sum over the first and last axes: (c, i, e, q), (c, j, e, q) -> (i, j, e)."""
    c, ni, ne, nq = a.shape
    nj = b.shape[1]
    left = a.transpose(2, 1, 0, 3).reshape(ne, ni, c * nq)
    right = b.transpose(2, 0, 3, 1).reshape(ne, c * nq, nj)
    return np.matmul(left, right).transpose(1, 2, 0)


def _blocks(k_uu, k_up, k_pu, k_pp):
    top = np.concatenate([k_uu, k_up], axis=1)
    bottom = np.concatenate([k_pu, k_pp], axis=1)
    return np.concatenate([top, bottom], axis=0)


# ------------------------------------------------------------------------------ start states


def from_static(static, viscous=None, conditions: WallContact | None = None):
    """``(TransientProblem, TransientState)`` starting at rest from a :class:`StaticResult`.

    The static state must use P2 displacements (``element_order = 2``); its quadrature, wall
    stiffness, wall conditions (unless ``conditions`` are given) and geometry are taken over,
    and the wall tractions start from the static ones.
    """
    from hopperfem.static import Discretization  # the static wall law, not retyped here

    if static.options.element_order != 2:
        raise ValueError(f"static element_order = {static.options.element_order!r}: the transient "
                         "solver starts from a P2 static state (element_order = 2)")
    if not np.all(static.active):
        raise ValueError("the static state has inactive elements; fill the whole hopper first")
    disc = Discretization(static.mesh, static.material, static.conditions, static.options)
    problem = TransientProblem(
        static.mesh, static.material, viscous,
        static.conditions if conditions is None else conditions,
        axisymmetric=static.axisymmetric, gravity=static.options.gravity,
        wall_stiffness=disc.kappa, intorder=static.intorder, geometry=static.geometry)
    _, _, t_n, _, phi, _ = disc.wall_tractions(static.displacement, static.wall_reference,
                                                static.active[disc.wall_element])
    state = TransientState(
        time=0.0, step=0, time_step=0.0, velocity=np.zeros(problem.n_u),
        plastic=static.state.copy(), wall_normal=t_n.copy(),
        wall_shear=-disc.mu_w * t_n * phi)
    return problem, state


def at_rest(problem: TransientProblem, stress=None) -> TransientState:
    """A state at rest with a given sigma_ep (4, ne, nq) (default zero) and zero wall tractions."""
    shape = problem.weights.shape
    plastic = PlasticState.zeros(shape)
    if stress is not None:
        plastic.stress = np.array(np.broadcast_to(stress, plastic.stress.shape), dtype=float)
    nf = problem.normal.shape[1:]
    return TransientState(0.0, 0, 0.0, np.zeros(problem.n_u), plastic, np.zeros(nf), np.zeros(nf))


# ------------------------------------------------------------------------------ marching


def step(problem, state, dt, options: TransientOptions, linear_solver=None):
    """One implicit step of size ``dt``: ``(new_state, info)`` or ``(None, info)`` if Newton failed."""
    solver = linear_solver or superlu_solver
    t_new = state.time + dt
    outlet_open = t_new > options.outlet_open_time
    fixed = problem.fixed_dofs(outlet_open)
    free = np.setdiff1d(np.arange(problem.n), fixed)
    history = problem.transported(state, dt)
    x = np.concatenate([state.velocity, np.zeros(problem.n_p)])
    x[fixed] = 0.0
    reference = problem.reference_force(fixed, state.velocity, dt)

    def evaluate(x):
        res, mat, new = problem.evaluate(x, state.velocity, history, state.wall_normal,
                                         state.wall_shear, dt, options.inertia)
        return res, (mat, new)

    def residual(x):
        return problem.evaluate(x, state.velocity, history, state.wall_normal, state.wall_shear,
                                dt, options.inertia, jacobian=False)[0]

    out = newton(evaluate, lambda data: data[0], solver, x, free, reference, options.newton_rtol,
                 options.max_newton_iterations, residual=residual, line_search_steps=6,
                 min_step_length=0.05)
    if out.converged:
        trial, t_n, tau = out.data[1]
        new_state = TransientState(t_new, state.step + 1, dt, out.x[:problem.n_u].copy(), trial,
                                   t_n, tau)
        return new_state, {"newton_iterations": out.iterations, "residual": out.residuals[-1],
                           "outlet_open": outlet_open}
    return None, {"newton_iterations": len(out.residuals) - 1, "residuals": out.residuals,
                  "outlet_open": outlet_open}


def march(problem, state, options: TransientOptions = TransientOptions(), *, history=None,
          linear_solver=None, progress=False, callback=None, max_steps=None):
    """March from ``state`` to ``options.end_time`` (or steady discharge).

    callback(problem, state, history) is called after every committed step (snapshots,
    checkpoints). ``max_steps`` stops after that many committed steps (for tests and restarts).
    Returns ``(state, history, status)``, status one of "end_time", "steady", "max_steps".
    Raises TransientSolveError when a step fails after ``max_step_cuts`` halvings.
    """
    if not isinstance(options, TransientOptions):
        raise ValueError(f"options must be TransientOptions, got {type(options).__name__}")
    history = history if history is not None else History()
    if not history.rows:
        record(problem, state, history)
        history.filling_wall_normal = history.wall_normal[0].copy()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=options.end_time, initial=state.time, unit="s", desc="discharge",
                   bar_format="{l_bar}{bar}| {n:.4f}/{total:.4f} s [{elapsed}<{remaining}] {postfix}")
    status, n_done = "end_time", 0
    dt = state.time_step or options.initial_time_step
    try:
        while state.time < options.end_time * (1 - 1e-12):
            if max_steps is not None and n_done >= max_steps:
                status = "max_steps"
                break
            dt = min(dt, problem.time_step_bound(state.velocity, options),
                     options.end_time - state.time)
            if state.time < options.outlet_open_time < state.time + dt:
                dt = options.outlet_open_time - state.time  # land on the opening
            for cut in range(options.max_step_cuts + 1):
                t0 = time.perf_counter()
                new, info = step(problem, state, dt, options, linear_solver)
                info.update({"time": state.time, "dt": dt, "cut": cut, "accepted": new is not None,
                             "wall_time": time.perf_counter() - t0})
                history.steps.append({k: v for k, v in info.items() if k != "residuals"})
                if new is not None:
                    break
                dt *= 0.5
                if dt < options.min_time_step:
                    break
            if new is None:
                raise TransientSolveError(
                    f"time step at t = {state.time:.6g} s failed after {cut} cuts (dt = {dt:.3g} s); "
                    f"last residuals {info.get('residuals', [])[-5:]}", history, state)
            fast = info["newton_iterations"] <= 4
            new.time_step = dt * (options.growth if fast else 1.0)
            if new.step % options.record_interval == 0:
                record(problem, new, history, step_info={
                    "newton_iterations": info["newton_iterations"], "dt": dt})
            state = new
            n_done += 1
            dt = state.time_step
            if bar is not None:
                bar.update(state.time - bar.n)
                bar.set_postfix_str(f"dt={dt:.2e} W={history.rows[-1]['discharge_rate']:.4g}")
            if callback is not None:
                callback(problem, state, history)
            if options.stop_at_steady and is_steady(history, options):
                status = "steady"
                break
    finally:
        if bar is not None:
            bar.close()
    return state, history, status


@dataclass
class TransientResult:
    """A transient run: the problem (mesh, material, wall, geometry), the last state, the
    history, why it stopped (``status``: "end_time", "steady" or "max_steps") and the options."""

    problem: TransientProblem
    state: TransientState
    history: History
    status: str
    options: TransientOptions

    @property
    def mesh(self):
        return self.problem.mesh

    @property
    def geometry(self):
        return self.problem.geometry

    def wall_profile(self) -> WallProfile:
        """Wall pressure and shear of the last state along the right-hand wall."""
        p = self.problem
        return wall_profile(p.wall_x[0], p.wall_x[1], self.state.wall_normal, self.state.wall_shear,
                            p.geometry)


def solve_transient(mesh, material: ElastoPlasticMaterial, conditions: WallContact | None = None,
                    options: TransientOptions = TransientOptions(), *, viscous=None, initial=None,
                    geometry=None, linear_solver=None, progress=False, callback=None,
                    max_steps=None) -> TransientResult:
    """Open the outlet and march the discharge (:func:`march`).

    mesh : skfem.MeshTri with boundaries WALL, OUTLET (and AXIS when axisymmetric) [m]
    material : ElastoPlasticMaterial (dilatancy angle 0)
    conditions : WallContact, or None: the static state's (``WallContact()`` at rest)
    options : TransientOptions
    viscous : the rate law of sigma_v (:mod:`hopperfem.material`), or None
    initial : the filled :class:`hopperfem.static.StaticResult` on ``mesh`` with ``material``
        (its stresses and wall tractions are the start), or None: at rest without stress
    geometry : the hopper the mesh was made from (default: the static state's)
    Raises ValueError on inconsistent input, TransientSolveError when a step fails.
    """
    if not isinstance(options, TransientOptions):
        raise ValueError(f"options must be TransientOptions, got {type(options).__name__}")
    if initial is not None:
        if initial.mesh is not mesh:
            raise ValueError("initial: the static state was computed on another mesh object")
        if initial.material != material:
            raise ValueError(f"initial: the static state's material {initial.material!r} differs "
                             f"from material = {material!r}")
        for name, mine in (("axisymmetric", options.axisymmetric), ("gravity", options.gravity)):
            theirs = initial.axisymmetric if name == "axisymmetric" else initial.options.gravity
            if mine is not None and mine != theirs:
                raise ValueError(f"options.{name} = {mine!r} differs from the static state's {theirs!r}")
        if geometry is not None and initial.geometry is None:
            initial = dataclasses.replace(initial, geometry=geometry)
        problem, state = from_static(initial, viscous, conditions)
    else:
        problem = TransientProblem(
            mesh, material, viscous, WallContact() if conditions is None else conditions,
            axisymmetric=bool(options.axisymmetric),
            gravity=STANDARD_GRAVITY if options.gravity is None else options.gravity,
            geometry=geometry)
        state = at_rest(problem)
    state, history, status = march(problem, state, options, linear_solver=linear_solver,
                                   progress=progress, callback=callback, max_steps=max_steps)
    return TransientResult(problem, state, history, status, options)

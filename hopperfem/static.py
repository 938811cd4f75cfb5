"""Static small-strain elastic–plastic Drucker–Prager solver: the filled hopper before discharge.

Unknown: the displacement ``u = (u_x, u_z)`` (``u_r`` in axisymmetry) in vector Lagrange
elements of order 1 or 2 on a triangle mesh with the named boundaries of ``hopperfem.boundaries``.
The material is ``hopperfem.elastoplastic`` (return mapping at the quadrature points of the
displacement basis, consistent tangent, Newton per load step).

Boundary conditions
-------------------
* ``OUTLET`` - the closed plug: ``u = 0`` (the plug is rough and rigid).
* ``AXIS`` (axisymmetric only) - ``u_r = 0``.
* ``TOP`` - traction free (natural).
* ``WALL`` - rigid wall by penalty contact (documented choice; Nitsche was not needed because
  the penalty acts only through the wall gap, which vanishes for the exact solutions tested),
  the law of :mod:`hopperfem.wall_contact` with the wall of the ``conditions`` argument
  (:class:`hopperfem.conditions.WallContact`):
  normal pressure ``t_n = kappa g`` (bilateral, the default) or ``kappa <g>_+``
  (``unilateral_contact=True``) with gap ``g = (u - u_ref) . n`` (``n`` the outward
  normal, ``u_ref`` the displacement when the wall facet became active), ``kappa = penalty E / h``,
  and regularized Coulomb friction ``t_t = -mu_w t_n s / sqrt(s^2 + eps_u^2)`` with tangential
  slip ``s = (u - u_ref) . t`` (DESIGN.md section 3, in displacement instead of velocity).
  ``eps_u = slip_regularization * rho g H^2 / E`` scales with the elastic settlement of a
  column of height ``H``. The wall tangent ``t`` points away from the outlet.

Loading
-------
Either gravity in ``n_load_steps`` equal increments on the whole mesh, or the hopper filled in
``n_layers`` horizontal layers from the outlet up: elements whose highest vertex lies in layer
``k`` are activated (stress free) at stage ``k`` and receive their full weight in that stage; nodes of
inactive elements are held fixed. While filling in layers the cohesion is at least
``layer_cohesion * rho g H`` (the free top of a cohesionless layer sits at the apex of the cone,
where Newton stalls); ``n_cohesion_steps`` final stages take it back to the material's
cohesion at constant load. Each stage is one load step, solved by Newton with the
consistent tangent and a backtracking line search; a step whose Newton fails is cut in half and
retried, up to ``max_step_cuts`` times, after which ``StaticSolveError`` names the step and why.

Result
------
``StaticResult`` holds the mesh, the displacement basis (its quadrature is the one of the
internal variables), the displacement and the ``PlasticState`` at every quadrature point, the
contact reference displacements and the step history: everything a transient solver needs to
restart from the filled state (``StaticResult.save`` / ``load_static_result``).

Module layout (about 700 lines, one solver): options, result (with its post-processing of the
filled state), the discretization and wall law (:class:`Discretization`, shared with the
transient solver), the load stepping and Newton; case parsing is :mod:`hopperfem.cases.fill`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from hopperfem import kinematics, wall_contact
from hopperfem.conditions import WallContact
from hopperfem.profiles import WallProfile, wall_profile
from hopperfem.boundaries import AXIS, OUTLET, WALL
from hopperfem.constants import STANDARD_GRAVITY
from hopperfem.linalg import superlu_solver
from hopperfem.nonlinear import newton
from hopperfem.elastoplastic import (
    APEX,
    ElastoPlasticMaterial,
    PlasticState,
    elastic_tangent,
    pressure,
    return_map,
    tau_bar,
)

_SHEAR_WEIGHT = kinematics.CONTRACTION_WEIGHT  # sigma:eps = sum(w_a sigma_a eps_a)


@dataclass(frozen=True)
class FillOptions:
    """How the filled state is computed (SI units).

    axisymmetric (bool) - (r, z) coordinates, r = x >= 0: forms weighted by 2 pi r, u_r / r in
        the hoop strain; False: plane strain per unit depth
    gravity (float) - g [m/s^2] along -z, > 0
    n_layers (int) - >= 1: fill in that many layers with element activation; 0: gravity load steps
    n_load_steps (int) - gravity increments when ``n_layers == 0``, >= 1
    element_order (int) - 1 or 2 (Lagrange displacement)
    penalty (float) - wall normal stiffness kappa = penalty E / h [-], > 0
    slip_regularization (float) - eps_u / (rho g H^2 / E) [-], > 0
    newton_rtol (float) - converged when |R| <= newton_rtol |F_ext| [-]
    max_newton_iterations (int) - per attempt, >= 1
    max_step_cuts (int) - halvings of a failing load step before giving up, >= 0
    apex_stiffness (float) - Newton matrix at apex points = apex_stiffness * elastic tangent
        instead of the exact zero (keeps the matrix regular; the residual is unchanged) [-], >= 0
    layer_cohesion (float) - layered fills only: the cohesion while filling is at least
        layer_cohesion * rho g H, removed afterwards at constant load [-], >= 0
    n_cohesion_steps (int) - stages that take the filling cohesion back to the material's, >= 1

    The wall (friction coefficient, contact mode) is the conditions argument of
    :func:`solve_static` (:class:`hopperfem.conditions.WallContact`).
    """

    axisymmetric: bool = False
    gravity: float = STANDARD_GRAVITY
    n_layers: int = 0
    n_load_steps: int = 2
    element_order: int = 2
    penalty: float = 1e3
    slip_regularization: float = 1e-3
    newton_rtol: float = 1e-8
    max_newton_iterations: int = 25
    max_step_cuts: int = 6
    apex_stiffness: float = 0.0
    layer_cohesion: float = 0.01
    n_cohesion_steps: int = 4

    def __post_init__(self):
        if not isinstance(self.axisymmetric, bool):
            raise ValueError(f"axisymmetric = {self.axisymmetric!r} must be True or False")
        _positive("gravity", self.gravity, "m/s^2")
        _positive("penalty", self.penalty, "")
        _positive("slip_regularization", self.slip_regularization, "")
        _positive("newton_rtol", self.newton_rtol, "")
        if not (isinstance(self.n_layers, int) and self.n_layers >= 0):
            raise ValueError(f"n_layers = {self.n_layers!r} must be an integer >= 0")
        if not (isinstance(self.n_load_steps, int) and self.n_load_steps >= 1):
            raise ValueError(f"n_load_steps = {self.n_load_steps!r} must be an integer >= 1")
        if self.element_order not in (1, 2):
            raise ValueError(f"element_order = {self.element_order!r} must be 1 or 2")
        if not (isinstance(self.max_newton_iterations, int) and self.max_newton_iterations >= 1):
            raise ValueError(
                f"max_newton_iterations = {self.max_newton_iterations!r} must be an integer >= 1"
            )
        if not (math.isfinite(self.apex_stiffness) and 0.0 <= self.apex_stiffness < 1.0):
            raise ValueError(f"apex_stiffness = {self.apex_stiffness!r} is outside [0, 1)")
        if not (math.isfinite(self.layer_cohesion) and self.layer_cohesion >= 0.0):
            raise ValueError(f"layer_cohesion = {self.layer_cohesion!r} must be >= 0")
        if not (isinstance(self.n_cohesion_steps, int) and self.n_cohesion_steps >= 1):
            raise ValueError(
                f"n_cohesion_steps = {self.n_cohesion_steps!r} must be an integer >= 1")
        if not (isinstance(self.max_step_cuts, int) and self.max_step_cuts >= 0):
            raise ValueError(f"max_step_cuts = {self.max_step_cuts!r} must be an integer >= 0")


def _positive(name, value, unit):
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} = {value!r} {unit} must be > 0".replace("  ", " "))


class StaticSolveError(RuntimeError):
    """A load step failed even after ``max_step_cuts`` cuts; ``history`` holds every attempt."""

    def __init__(self, message: str, history: list):
        super().__init__(message)
        self.history = history


@dataclass
class StepRecord:
    """One Newton attempt: stage (1-based), load fraction range within the stage, residuals."""

    stage: int
    load_from: float
    load_to: float
    residuals: list
    converged: bool
    reason: str = ""


@dataclass
class WallStress:
    """Wall tractions at the wall quadrature points (flattened), compression positive.

    x, z : (n,) [m]  position; normal_stress : (n,) [Pa] wall pressure on the material;
    shear_stress : (n,) [Pa] wall shear on the material along the wall tangent that points away
    from the outlet (upward on inclined and vertical walls, outward on a flat bottom; positive
    when an inclined wall carries weight); slip : (n,) [m] tangential displacement, same sense.
    """

    x: np.ndarray
    z: np.ndarray
    normal_stress: np.ndarray
    shear_stress: np.ndarray
    slip: np.ndarray
    normal: np.ndarray | None = None  # (2, n) outward unit normal
    tangent: np.ndarray | None = None  # (2, n) unit tangent of shear_stress and slip


@dataclass
class StaticResult:
    """The filled state. Arrays on quadrature points have shape (..., n_elements, n_points)."""

    mesh: object
    basis: object  # skfem vector Basis; its quadrature carries ``state``
    intorder: int
    material: ElastoPlasticMaterial
    conditions: WallContact
    options: FillOptions
    displacement: np.ndarray  # (basis.N,) [m]
    state: PlasticState  # (4, ne, nq) stress etc.
    active: np.ndarray  # (ne,) bool
    wall_reference: np.ndarray  # (2, n_wall_facets, nqf) [m]
    wall: WallStress
    history: list = field(default_factory=list)
    geometry: object = None  # the hopper of hopperfem.geometry the mesh was made from, if known

    @property
    def axisymmetric(self) -> bool:
        return self.options.axisymmetric

    def wall_profile(self) -> WallProfile:
        """Wall pressure and shear (penalty tractions, compression positive) along the right-hand
        wall (:class:`hopperfem.profiles.WallProfile`)."""
        w = self.wall
        return wall_profile(w.x, w.z, w.normal_stress, w.shear_stress, self.geometry)

    @property
    def stress(self) -> np.ndarray:
        """(4, ne, nq) [Pa]  (xx, zz, tt, xz) at quadrature points, tension positive."""
        return self.state.stress

    @property
    def quadrature_points(self) -> np.ndarray:
        """(2, ne, nq) [m]."""
        return np.asarray(self.basis.global_coordinates())

    def scalar_basis(self):
        from skfem import Basis

        return Basis(self.mesh, _scalar_element(self.options.element_order), intorder=self.intorder)

    def nodal_stress(self) -> np.ndarray:
        """(4, n_scalar_dofs) [Pa]: L2 projection of the stress onto the scalar Lagrange space."""
        sb = self.scalar_basis()
        return np.array([sb.project(self.stress[a]) for a in range(4)])

    def bulk_wall_stress(self) -> WallStress:
        """Wall stresses from the projected bulk stress, ``-n.sigma.n`` and ``t.sigma.n``, at the
        wall points of ``wall``: smoother than the penalty tractions next to the bin/hopper
        kink, equal to them where the solution is smooth (see docs/static.md)."""
        w = self.wall
        size = np.ptp(self.mesh.p[1])
        inside = np.vstack([w.x, w.z]) - 1e-7 * size * w.normal
        if self.axisymmetric:
            inside[0] = np.maximum(inside[0], 1e-9 * size)
        nodal = self.nodal_stress()
        s = self.probes(inside) @ nodal.T  # (n, 4)
        n, t = w.normal, w.tangent
        sn_x = s[:, 0] * n[0] + s[:, 3] * n[1]
        sn_z = s[:, 3] * n[0] + s[:, 1] * n[1]
        return WallStress(
            x=w.x, z=w.z, normal_stress=-(n[0] * sn_x + n[1] * sn_z),
            shear_stress=t[0] * sn_x + t[1] * sn_z, slip=w.slip, normal=n, tangent=t,
        )

    def yield_ratio(self) -> np.ndarray:
        """(ne, nq) tau_bar / (mu_dp p + k_dp): 1 on the yield surface, < 1 inside."""
        m = self.material
        strength = m.mu_dp * pressure(self.stress) + m.k_dp
        return tau_bar(self.stress) / np.maximum(strength, 1e-12 * m.youngs_modulus)

    def plastic_zone(self, tolerance: float = 1e-6) -> np.ndarray:
        """(ne,) bool: elements with a quadrature point at yield in the filled state."""
        return (self.yield_ratio() >= 1.0 - tolerance).any(axis=1) & self.active

    def axis_vertical_stress(self, n: int = 101):
        """(z, sigma_zz) [m], [Pa] along the axis x = 0 (plane: the centre line)."""
        zmin, zmax = self.mesh.p[1].min(), self.mesh.p[1].max()
        z = np.linspace(zmin, zmax, n)
        x = np.full_like(z, 1e-9 * (zmax - zmin))
        return z, self.sample(self.nodal_stress()[1], x, z)

    def section_vertical_stress(self, z: np.ndarray, n_points: int = 41) -> np.ndarray:
        """Mean vertical stress -sigma_zz [Pa] (compression positive) over horizontal sections.

        z : (m,) [m] heights inside the filled domain. The section's half width is the geometry's
        ``wall_half_width(z)`` (interpolated between the mesh's wall points when the result has
        no geometry). Plane: the average over the section between the walls (assumed symmetric about x = 0); axisymmetric: the area (r-weighted)
        average over the disc of the wall radius.
        """
        z = np.asarray(z, dtype=float)
        if self.geometry is not None:
            half_width = self.geometry.wall_half_width(z)
        else:  # the wall as the mesh has it
            right = self.wall.x > 0
            half_width = np.interp(z, self.wall.z[right], self.wall.x[right])
        s = np.linspace(0.0, 1.0, n_points + 1)
        s = 0.5 * (s[1:] + s[:-1])  # midpoints, away from the walls and the axis
        if self.axisymmetric:
            X, W = np.outer(half_width, s), np.outer(np.ones_like(z), s)
        else:
            X, W = np.outer(half_width, 2.0 * s - 1.0), np.ones((z.size, n_points))
        Z = np.broadcast_to(z[:, None], X.shape)
        s_zz = self.sample(self.nodal_stress()[1], X.ravel(), Z.ravel()).reshape(X.shape)
        return -(s_zz * W).sum(axis=1) / W.sum(axis=1)

    def sample(self, nodal_values: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Scalar nodal field of ``scalar_basis`` at points (x, z)."""
        return self.probes(np.vstack([x, z])) @ nodal_values

    def probes(self, points: np.ndarray):
        """Sparse (n_points, n_scalar_dofs) interpolation matrix at points (2, n) [m].

        skfem cannot locate points in quadratic meshes; their vertices and triangles define the
        same dof numbering on straight-sided triangles, which is used for the search (exact for
        the polygonal hopper domains)."""
        from skfem import Basis, MeshTri

        if not _is_quadratic(self.mesh):
            return self.scalar_basis().probes(points)
        linear = MeshTri(self.mesh.p[:, : self.mesh.t.max() + 1], self.mesh.t)
        return Basis(linear, _scalar_element(self.options.element_order)).probes(points)

    def save(self, path) -> Path:
        """Write everything needed to restart into one ``.npz`` file."""
        path = Path(path)
        mesh = self.mesh
        boundaries = {f"boundary_{k}": v for k, v in (mesh.boundaries or {}).items()}
        np.savez_compressed(
            path,
            p=mesh.doflocs if _is_quadratic(mesh) else mesh.p, t=mesh.t,
            quadratic_mesh=_is_quadratic(mesh), intorder=self.intorder,
            material=json.dumps(asdict_material(self.material)),
            conditions=json.dumps(asdict(self.conditions)),
            options=json.dumps(asdict(self.options)),
            displacement=self.displacement, stress=self.state.stress,
            plastic_strain=self.state.plastic_strain,
            eq_plastic_strain=self.state.eq_plastic_strain, mode=self.state.mode,
            active=self.active, wall_reference=self.wall_reference, **boundaries,
        )
        return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")


def asdict_material(material: ElastoPlasticMaterial) -> dict:
    """The constructor arguments of a material (derived constants left out)."""
    names = ("youngs_modulus", "poisson_ratio", "friction_angle_deg", "dilatancy_angle_deg",
             "cohesion", "bulk_density", "matching")
    return {n: getattr(material, n) for n in names}


def load_static_result(path) -> StaticResult:
    """Inverse of ``StaticResult.save`` (the wall stresses are recomputed, history is empty)."""
    from skfem import MeshTri, MeshTri2

    data = np.load(path, allow_pickle=False)
    boundaries = {k[len("boundary_"):]: data[k] for k in data.files if k.startswith("boundary_")}
    quadratic = "quadratic_mesh" in data.files and bool(data["quadratic_mesh"])
    mesh = (MeshTri2 if quadratic else MeshTri)(data["p"], data["t"])
    if boundaries:
        mesh = mesh.with_boundaries(boundaries)
    material = ElastoPlasticMaterial(**json.loads(str(data["material"])))
    options = FillOptions(**json.loads(str(data["options"])))
    conditions = WallContact(**json.loads(str(data["conditions"])))
    disc = Discretization(mesh, material, conditions, options)
    state = PlasticState(data["stress"], data["plastic_strain"], data["eq_plastic_strain"],
                         data["mode"])
    u = data["displacement"]
    return StaticResult(
        mesh=mesh, basis=disc.basis, intorder=disc.intorder,
        material=material, conditions=conditions, options=options, displacement=u, state=state, active=data["active"],
        wall_reference=data["wall_reference"],
        wall=disc.wall_stress(u, data["wall_reference"], data["active"]), history=[],
    )


def _is_quadratic(mesh) -> bool:
    from skfem import MeshTri2

    return isinstance(mesh, MeshTri2)


def _scalar_element(order):
    from skfem import ElementTriP1, ElementTriP2

    return ElementTriP2() if order == 2 else ElementTriP1()


class Discretization:
    """The static solver's precomputed operators on one mesh, and its wall law.

    Built from the same arguments as :func:`solve_static` (the mesh is checked); public so that
    the transient solver starts from exactly this wall law. Attributes other solvers read:
    ``basis``, ``intorder``, ``n_dofs``, ``weights`` (ne, nq) [m^2 or m^3],
    ``wall_element`` (nf,) the element of each wall facet, ``normal`` and ``up`` (2, nf, nq) the
    outward normal and the wall tangent pointing away from the outlet, ``kappa`` [Pa/m] the
    penalty wall stiffness, ``eps_u`` [m] the slip regularization, ``mu_w`` [-] the wall friction.
    """

    def __init__(self, mesh, material, conditions, options):
        from skfem import Basis, ElementVector, FacetBasis

        axisymmetric = options.axisymmetric
        _check_mesh(mesh, axisymmetric)
        self.mesh, self.material, self.conditions, self.options = mesh, material, conditions, options
        self.axisymmetric = axisymmetric
        order = options.element_order
        self.intorder = 2 * order + (1 if axisymmetric else 0)
        element = ElementVector(_scalar_element(order))
        self.basis = basis = Basis(mesh, element, intorder=self.intorder)
        self.n_dofs = basis.N
        self.dofs = basis.element_dofs  # (nb, ne)
        x = np.asarray(basis.global_coordinates())
        radius = x[0] if axisymmetric else None
        self.weights = basis.dx * (2.0 * np.pi * radius if axisymmetric else 1.0)
        nb = basis.Nbfun
        self.values = np.stack([np.asarray(basis.basis[i][0]) for i in range(nb)], axis=1)
        grads = np.stack([np.asarray(basis.basis[i][0].grad) for i in range(nb)], axis=2)
        self.B = kinematics.strain(grads, self.values, x, axisymmetric)  # (4, nb, ne, nq)
        self.top_z = mesh.p[1, mesh.t].max(axis=0)

        fb = FacetBasis(mesh, element, facets=mesh.boundaries[WALL], intorder=self.intorder)
        self.wall_basis = fb
        self.wall_element = fb.tind  # (nf,)
        self.wall_dofs = fb.element_dofs
        xw = np.asarray(fb.global_coordinates())
        self.wall_x = xw
        self.wall_weights = fb.dx * (2.0 * np.pi * xw[0] if axisymmetric else 1.0)
        self.normal = fb.normals  # (2, nf, nq) outward
        self.up = wall_contact.tangent_away_from_outlet(self.normal, xw)
        self.wall_values = np.array([np.asarray(fb.basis[i][0]) for i in range(fb.Nbfun)]).transpose(
            1, 0, 2, 3)  # (2, nb, nf, nq)
        facet_nodes = mesh.p[:, mesh.facets[:, mesh.boundaries[WALL]]]
        h = np.linalg.norm(facet_nodes[:, 1] - facet_nodes[:, 0], axis=0).mean()
        self.kappa = options.penalty * material.youngs_modulus / h
        height = mesh.p[1].max() - mesh.p[1].min()
        self.eps_u = (options.slip_regularization * material.bulk_density * options.gravity
                      * height**2 / material.youngs_modulus)
        self.mu_w = conditions.wall_friction

        fixed = [basis.get_dofs(mesh.boundaries[OUTLET]).all()]
        if axisymmetric:
            fixed.append(basis.get_dofs(mesh.boundaries[AXIS]).all("u^1"))
        self.dirichlet = np.unique(np.concatenate(fixed))

    # --- fields at quadrature points -------------------------------------------------------
    def strain(self, u, active):
        eps = np.einsum("aieq,ie->aeq", self.B, u[self.dofs])
        return eps * active[None, :, None]

    def wall_displacement(self, u):
        return np.einsum("aifq,if->afq", self.wall_values, u[self.wall_dofs])

    def wall_tractions(self, u, u_ref, wall_active):
        """The penalty contact and regularized friction law at the wall quadrature points.

        u : (n_dofs,) [m] displacement; u_ref : (2, nf, nq) [m] displacement when each wall
        facet became active; wall_active : (nf,) bool. Returns ``(gap, slip, t_n, in_contact,
        phi, dphi)``, each (nf, nq): gap and slip [m], normal pressure t_n [Pa], where the law
        acts, the friction factor phi(slip) in (-1, 1) and d phi / d slip [1/m]; the wall shear
        stress on the material along ``up`` is ``-mu_w t_n phi``.
        """
        d = self.wall_displacement(u) - u_ref
        gap = np.einsum("afq,afq->fq", d, self.normal)
        slip = np.einsum("afq,afq->fq", d, self.up)
        t_n, in_contact = wall_contact.penalty_pressure(gap, self.kappa, self.conditions.unilateral_contact,
                                                        wall_active[:, None])
        phi, dphi = wall_contact.slip_direction(slip, self.eps_u)
        return gap, slip, t_n, in_contact, phi, dphi

    # --- assembly ----------------------------------------------------------------------------
    def _scatter_vector(self, local, dofs):
        return np.bincount(dofs.ravel(), weights=local.ravel(), minlength=self.n_dofs)

    def _scatter_matrix(self, local, dofs):
        nb = dofs.shape[0]
        rows = np.broadcast_to(dofs[:, None, :], (nb, nb, dofs.shape[1]))
        cols = np.broadcast_to(dofs[None, :, :], (nb, nb, dofs.shape[1]))
        return sp.coo_matrix((local.ravel(), (rows.ravel(), cols.ravel())),
                             shape=(self.n_dofs, self.n_dofs)).tocsr()

    def internal_force(self, stress, active):
        w = self.weights * active[:, None]
        local = np.einsum("aeq,aieq->ie", stress * _SHEAR_WEIGHT[:, None, None] * w, self.B)
        return self._scatter_vector(local, self.dofs)

    def stiffness(self, tangent, active):
        w = self.weights * active[:, None]
        DB = np.einsum("abeq,bjeq->ajeq", tangent, self.B)
        local = np.einsum("aieq,ajeq->ije", self.B * (_SHEAR_WEIGHT[:, None, None, None] * w), DB)
        return self._scatter_matrix(local, self.dofs)

    def gravity_load(self, active):
        rho_g = self.material.bulk_density * self.options.gravity
        local = -rho_g * np.einsum("ieq,eq->ie", self.values[1], self.weights * active[:, None])
        return self._scatter_vector(local, self.dofs)

    def contact(self, u, u_ref, wall_active):
        """Contact force vector and its (non-symmetric) Jacobian."""
        _, _, t_n, in_contact, phi, dphi = self.wall_tractions(u, u_ref, wall_active)
        w = self.wall_weights
        vn = np.einsum("aifq,afq->ifq", self.wall_values, self.normal)
        vt = np.einsum("aifq,afq->ifq", self.wall_values, self.up)
        mu = self.mu_w
        force = np.einsum("ifq,fq->if", vn, t_n * w) + np.einsum("ifq,fq->if", vt, mu * t_n * phi * w)
        k_on = np.where(in_contact, self.kappa, 0.0) * w
        local = (
            np.einsum("ifq,jfq,fq->ijf", vn, vn, k_on)
            + np.einsum("ifq,jfq,fq->ijf", vt, vn, mu * phi * k_on)
            + np.einsum("ifq,jfq,fq->ijf", vt, vt, mu * t_n * dphi * w)
        )
        return (self._scatter_vector(force, self.wall_dofs),
                self._scatter_matrix(local, self.wall_dofs))

    def wall_stress(self, u, u_ref, active) -> WallStress:
        wall_active = active[self.wall_element]
        _, slip, t_n, _, phi, _ = self.wall_tractions(u, u_ref, wall_active)
        keep = np.broadcast_to(wall_active[:, None], t_n.shape)
        order = np.argsort(self.wall_x[1][keep], kind="stable")
        pick = lambda a: np.asarray(a)[keep][order]  # noqa: E731
        return WallStress(
            x=pick(self.wall_x[0]), z=pick(self.wall_x[1]), normal_stress=pick(t_n),
            shear_stress=pick(-self.mu_w * t_n * phi), slip=pick(slip),
            normal=np.array([pick(self.normal[0]), pick(self.normal[1])]),
            tangent=np.array([pick(self.up[0]), pick(self.up[1])]),
        )

    def free_dofs(self, active):
        used = np.zeros(self.n_dofs, dtype=bool)
        used[self.dofs[:, active].ravel()] = True
        used[self.dirichlet] = False
        return np.flatnonzero(used)


def _check_mesh(mesh, axisymmetric):
    from skfem import MeshTri

    if not isinstance(mesh, MeshTri):
        raise ValueError(f"mesh must be a skfem.MeshTri (linear triangles), got {type(mesh).__name__}")
    names = set(mesh.boundaries or {})
    required = {WALL, OUTLET} | ({AXIS} if axisymmetric else set())
    missing = required - names
    if missing:
        raise ValueError(
            f"mesh boundaries {sorted(names)} lack the required {sorted(missing)} "
            "(the static solver needs the wall, the closed outlet and, axisymmetric, the axis)"
        )
    if axisymmetric and mesh.p[0].min() < -1e-12 * np.ptp(mesh.p[0]):
        raise ValueError("axisymmetric mesh has points at r < 0; r = x must be >= 0")


def solve_static(
    mesh,
    material: ElastoPlasticMaterial,
    conditions: WallContact = WallContact(),
    options: FillOptions = FillOptions(),
    *,
    geometry=None,
    linear_solver=None,
    progress: bool = False,
) -> StaticResult:
    """Compute the filled state of a hopper under gravity.

    mesh : skfem.MeshTri with boundaries WALL, OUTLET (and AXIS when axisymmetric); x (or r)
        horizontal, z up [m]
    material : ElastoPlasticMaterial
    conditions : WallContact - wall friction mu_w and contact mode (outlet closed, top free)
    options : FillOptions (``options.axisymmetric`` selects the (r, z) forms)
    geometry : the hopper the mesh was made from (kept on the result for its wall profile)
    linear_solver : callable(csr_matrix, rhs) -> solution; :func:`hopperfem.linalg.superlu_solver` by default
    progress : bool - a tqdm bar over the load stages

    Raises ValueError on bad input and StaticSolveError when a load step fails after cuts.
    """
    if not isinstance(material, ElastoPlasticMaterial):
        raise ValueError(f"material must be an ElastoPlasticMaterial, got {type(material).__name__}")
    if not isinstance(conditions, WallContact):
        raise ValueError(f"conditions must be a hopperfem.conditions.WallContact, got "
                         f"{type(conditions).__name__}")
    if not isinstance(options, FillOptions):
        raise ValueError(f"options must be FillOptions, got {type(options).__name__}")
    disc = Discretization(mesh, material, conditions, options)
    solver = linear_solver or superlu_solver
    ne, nq = disc.weights.shape
    n_wall_facets, nqf = disc.normal.shape[1:]

    stages = _stages(disc, options)
    u = np.zeros(disc.n_dofs)
    state = PlasticState.zeros((ne, nq))
    active = np.zeros(ne, dtype=bool)
    u_ref = np.zeros((2, n_wall_facets, nqf))
    load = np.zeros(disc.n_dofs)
    history: list[StepRecord] = []

    iterator = stages
    if progress:
        from tqdm import tqdm

        iterator = tqdm(stages, desc="fill", unit="step")
    for number, (stage_active, stage_load, cohesion) in enumerate(iterator, start=1):
        newly_walled = stage_active[disc.wall_element] & ~active[disc.wall_element]
        u_ref[:, newly_walled] = disc.wall_displacement(u)[:, newly_walled]
        active = stage_active
        u, state = _load_stage(disc, solver, number, len(stages), u, state, active, u_ref,
                               load, stage_load, history, cohesion)
        load = stage_load

    return StaticResult(
        mesh=mesh, basis=disc.basis, intorder=disc.intorder,
        material=material, conditions=conditions, options=options, displacement=u, state=state,
        active=active, wall_reference=u_ref, wall=disc.wall_stress(u, u_ref, active), history=history,
        geometry=geometry,
    )


def _stages(disc, options):
    """List of (active elements, external load at the end of the stage, cohesion range)."""
    ne = disc.weights.shape[0]
    if options.n_layers == 0:
        everything = np.ones(ne, dtype=bool)
        full = disc.gravity_load(everything)
        n = options.n_load_steps
        return [(everything, full * (k / n), None) for k in range(1, n + 1)]
    # an element joins the first layer whose fill level reaches its highest vertex, so every
    # layer has a free top without elements hanging on one edge above the fill level
    edges = np.linspace(disc.mesh.p[1].min(), disc.mesh.p[1].max(), options.n_layers + 1)
    top = disc.top_z - 1e-9 * (edges[-1] - edges[0])
    layer = np.clip(np.searchsorted(edges, top, side="left") - 1, 0, options.n_layers - 1)
    c_true = disc.material.cohesion
    c_fill = max(c_true, options.layer_cohesion * disc.material.bulk_density * options.gravity
                 * (edges[-1] - edges[0]))
    held = None if c_fill == c_true else (c_fill, c_fill)
    stages = []
    for k in range(options.n_layers):
        active = layer <= k
        if active.any() and (not stages or active.sum() > stages[-1][0].sum()):
            stages.append((active, disc.gravity_load(active), held))
    if held is not None:  # remove the filling cohesion at constant load
        n = options.n_cohesion_steps
        levels = c_fill + (c_true - c_fill) * np.arange(n + 1) / n
        for a, b in zip(levels[:-1], levels[1:]):
            stages.append((stages[-1][0], stages[-1][1], (float(a), float(b))))
    return stages


def _load_stage(disc, solver, number, n_stages, u, state, active, u_ref, load_start, load_end,
                history, cohesion=None):
    """Advance from ``load_start`` to ``load_end`` with adaptive cutting of the increment;
    ``cohesion = (c_start, c_end)`` [Pa] varies the material's cohesion along the stage."""
    opts = disc.options
    free = disc.free_dofs(active)
    done, step, cuts = 0.0, 1.0, 0
    while done < 1.0 - 1e-12:
        target = min(1.0, done + step)
        f_ext = load_start + target * (load_end - load_start)
        material = disc.material
        if cohesion is not None:
            c = cohesion[0] + target * (cohesion[1] - cohesion[0])
            material = replace(material, cohesion=max(c, 0.0))
        record = StepRecord(number, done, target, [], False)
        history.append(record)
        ok, u_new, state_new = _newton(disc, solver, u, state, active, u_ref, f_ext, free, record,
                                       material)
        if ok:
            u, state, done = u_new, state_new, target
            step = min(1.0 - done, 2.0 * step) if cuts else 1.0 - done
            continue
        cuts += 1
        if cuts > opts.max_step_cuts:
            tail = ", ".join(f"{r:.3e}" for r in record.residuals[-6:])
            hint = ""
            if opts.n_layers > 0 and opts.layer_cohesion < 0.01:
                hint = (" (the free top of a cohesionless layer sits at the cone apex: a filling "
                        "cohesion, layer_cohesion >= 0.01, or gravity load steps, n_layers = 0, "
                        "usually converge)")
            raise StaticSolveError(
                f"load step {number} of {n_stages} (load fraction {done:.4g} -> {target:.4g}) "
                f"failed after {opts.max_step_cuts} cuts: {record.reason}; last residuals "
                f"[{tail}]{hint}", history)
        step *= 0.5
    return u, state


def _newton(disc, solver, u0, state, active, u_ref, f_ext, free, record, material):
    """Newton (:func:`hopperfem.nonlinear.newton`) with the consistent tangent and backtracking
    on the displacement increment; returns (ok, u, trial state)."""
    opts = disc.options
    wall_active = active[disc.wall_element]
    reference = max(np.linalg.norm(f_ext[free]), 1e-300)

    apex_floor = opts.apex_stiffness * elastic_tangent(material)[:, :, None, None]

    def evaluate(du):
        stress, tangent, trial = return_map(disc.strain(du, active), state, material)
        if opts.apex_stiffness > 0.0:
            tangent = np.where(trial.mode == APEX, apex_floor, tangent)
        f_c, k_c = disc.contact(u0 + du, u_ref, wall_active)
        residual = disc.internal_force(stress, active) + f_c - f_ext
        return residual, (tangent, trial, k_c)

    def jacobian(data):
        tangent, _, k_c = data
        return disc.stiffness(tangent, active) + k_c

    out = newton(evaluate, jacobian, solver, np.zeros_like(u0), free, reference, opts.newton_rtol,
                 opts.max_newton_iterations, line_search_steps=5, min_step_length=0.1)
    record.residuals.extend(out.residuals)
    if out.converged:
        record.converged = True
        return True, u0 + out.x, out.data[1]
    record.reason = out.reason
    return False, u0, state

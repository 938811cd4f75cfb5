"""Small-strain elasticity with Drucker–Prager plasticity on quadrature-point arrays.

Conventions (DESIGN.md section 3): tension-positive stress, pressure ``p = -tr(sigma)/3``,
``tau_bar = sqrt(s:s / 2)``, yield ``f = tau_bar - mu_dp p - k_dp <= 0``.

Stress and strain are 4-component arrays, first axis in the order ``(xx, zz, tt, xz)``:
``tt`` is the out-of-plane component (``yy`` in plane strain, ``theta theta`` in axisymmetry).
All components are *tensor* components (``strain[3]`` is ``eps_xz``, not the engineering
``gamma_xz = 2 eps_xz``). The tangent is the matrix of partial derivatives of that stress vector
with respect to that strain vector, ``tangent[i, j] = d stress[i] / d strain[j]`` (a variation of
``eps_xz`` varies ``eps_zx`` with it), so ``d stress = tangent @ d strain`` holds component-wise
and ``tangent[3, 3] = 2 G`` in the elastic range. The remaining axes are any quadrature-point
shape, e.g. ``(n_elements, n_points)``.

Plastic flow is non-associated: the flow potential is ``g = tau_bar - beta p`` with
``beta`` from the dilatancy angle ``psi`` by the same Mohr–Coulomb matching as ``mu_dp`` from
``phi`` (``hopperfem.drucker_prager``); ``psi = 0`` gives isochoric flow, ``psi = phi`` associated
flow. Perfect plasticity (no hardening), so the return mapping is in closed form:

* cone return, ``dgamma = f_trial / (G + K mu beta)``, ``tau_bar = tau_trial - G dgamma``,
  ``p = p_trial + K beta dgamma``;
* apex return when the cone return would overshoot the apex (``tau_trial < G dgamma``): the
  stress goes to the apex ``sigma = (k_dp / mu_dp) I`` (zero stress when cohesionless), where
  the consistent tangent of perfect plasticity is zero.

``dgamma`` is the increment of the equivalent plastic shear strain ``sqrt(2 e_p:e_p)`` (the
``|gamma_dot|`` measure of DESIGN.md integrated in time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hopperfem.drucker_prager import MATCHINGS, drucker_prager_constants
from hopperfem.kinematics import IDENTITY, TO_MANDEL

ELASTIC, CONE, APEX = 0, 1, 2
"""Values of ``PlasticState.mode``: how the last update ended at each quadrature point."""

_SQRT2 = math.sqrt(2.0)
_IDENTITY = IDENTITY  # the unit tensor in the hopperfem.kinematics layout (xx, zz, tt, xz)
_TO_MANDEL = TO_MANDEL  # tensor components -> Mandel components


@dataclass(frozen=True)
class ElastoPlasticMaterial:
    """Isotropic elastic, perfectly plastic Drucker–Prager granular material.

    youngs_modulus (float) - E [Pa], > 0
    poisson_ratio (float) - nu [-], in (-1, 0.5)
    friction_angle_deg (float) - Mohr–Coulomb internal friction angle phi [deg], in (0, 90)
    dilatancy_angle_deg (float) - psi [deg], in [0, phi]
    cohesion (float) - c [Pa], >= 0
    bulk_density (float) - rho_b [kg/m^3], > 0
    matching (str) - Mohr–Coulomb to Drucker–Prager matching, one of ``MATCHINGS``

    Derived once: ``shear_modulus`` G, ``bulk_modulus`` K, ``mu_dp``, ``k_dp`` and ``beta_dp``
    (the dilatancy coefficient of the flow potential).
    """

    youngs_modulus: float
    poisson_ratio: float
    friction_angle_deg: float
    dilatancy_angle_deg: float = 0.0
    cohesion: float = 0.0
    bulk_density: float = 1500.0
    matching: str = "plane_strain_isochoric"
    shear_modulus: float = field(init=False)
    bulk_modulus: float = field(init=False)
    mu_dp: float = field(init=False)
    k_dp: float = field(init=False)
    beta_dp: float = field(init=False)

    def __post_init__(self):
        E, nu = self.youngs_modulus, self.poisson_ratio
        if not (math.isfinite(E) and E > 0.0):
            raise ValueError(f"youngs_modulus = {E!r} Pa must be > 0")
        if not (-1.0 < nu < 0.5):
            raise ValueError(f"poisson_ratio = {nu!r} is outside the allowed range (-1, 0.5)")
        phi, psi = self.friction_angle_deg, self.dilatancy_angle_deg
        if not (0.0 < phi < 90.0):
            raise ValueError(
                f"friction_angle_deg = {phi!r} deg is outside the allowed range (0, 90)"
            )
        if not (0.0 <= psi <= phi):
            raise ValueError(
                f"dilatancy_angle_deg = {psi!r} deg is outside the allowed range "
                f"[0, friction_angle_deg = {phi!r}] (psi > phi would dissipate negative work)"
            )
        if not (math.isfinite(self.cohesion) and self.cohesion >= 0.0):
            raise ValueError(f"cohesion = {self.cohesion!r} Pa must be >= 0")
        if not (math.isfinite(self.bulk_density) and self.bulk_density > 0.0):
            raise ValueError(f"bulk_density = {self.bulk_density!r} kg/m^3 must be > 0")
        if self.matching not in MATCHINGS:
            raise ValueError(f"matching = {self.matching!r} is not one of {MATCHINGS}")
        mu, k = drucker_prager_constants(math.radians(phi), self.cohesion, self.matching)
        beta = 0.0
        if psi > 0.0:
            beta = drucker_prager_constants(math.radians(psi), 0.0, self.matching)[0]
        derived = {
            "shear_modulus": E / (2.0 * (1.0 + nu)),
            "bulk_modulus": E / (3.0 * (1.0 - 2.0 * nu)),
            "mu_dp": mu,
            "k_dp": k,
            "beta_dp": beta,
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    @property
    def lame_lambda(self) -> float:
        """First Lamé parameter [Pa]."""
        return self.bulk_modulus - 2.0 * self.shear_modulus / 3.0


@dataclass
class PlasticState:
    """Internal variables at quadrature points (arrays are owned, never mutated by ``return_map``).

    stress : (4, *shape) float64 [Pa]  (xx, zz, tt, xz), tension positive
    plastic_strain : (4, *shape) float64 [-]  tensor components, same order
    eq_plastic_strain : (*shape) float64 [-]  accumulated equivalent plastic shear strain
    mode : (*shape) int8  ELASTIC / CONE / APEX: the outcome of the last committed update
    """

    stress: np.ndarray
    plastic_strain: np.ndarray
    eq_plastic_strain: np.ndarray
    mode: np.ndarray

    @classmethod
    def zeros(cls, shape) -> "PlasticState":
        shape = tuple(np.atleast_1d(shape)) if not isinstance(shape, tuple) else shape
        return cls(
            stress=np.zeros((4, *shape)),
            plastic_strain=np.zeros((4, *shape)),
            eq_plastic_strain=np.zeros(shape),
            mode=np.zeros(shape, dtype=np.int8),
        )

    def copy(self) -> "PlasticState":
        return PlasticState(
            self.stress.copy(), self.plastic_strain.copy(), self.eq_plastic_strain.copy(),
            self.mode.copy(),
        )

    def where(self, mask: np.ndarray, other: "PlasticState") -> "PlasticState":
        """This state where ``mask`` (quadrature-point shape) holds, ``other`` elsewhere."""
        return PlasticState(
            np.where(mask, self.stress, other.stress),
            np.where(mask, self.plastic_strain, other.plastic_strain),
            np.where(mask, self.eq_plastic_strain, other.eq_plastic_strain),
            np.where(mask, self.mode, other.mode).astype(np.int8),
        )


def elastic_tangent(material: ElastoPlasticMaterial) -> np.ndarray:
    """(4, 4) isotropic elastic tangent ``d stress / d strain`` in the module's convention [Pa]."""
    lam, G = material.lame_lambda, material.shear_modulus
    C = np.zeros((4, 4))
    C[:3, :3] = lam
    C[:3, :3] += 2.0 * G * np.eye(3)
    C[3, 3] = 2.0 * G
    return C


def pressure(stress: np.ndarray) -> np.ndarray:
    """p = -tr(sigma)/3 [Pa] of 4-component stresses (compression positive)."""
    return -(stress[0] + stress[1] + stress[2]) / 3.0


def tau_bar(stress: np.ndarray) -> np.ndarray:
    """sqrt(s:s / 2) [Pa] of 4-component stresses."""
    s = stress[:3] + pressure(stress)
    return np.sqrt(0.5 * (s[0] ** 2 + s[1] ** 2 + s[2] ** 2 + 2.0 * stress[3] ** 2))


def yield_function(stress: np.ndarray, material: ElastoPlasticMaterial) -> np.ndarray:
    """f = tau_bar - mu_dp p - k_dp [Pa]; admissible where f <= 0."""
    return tau_bar(stress) - material.mu_dp * pressure(stress) - material.k_dp


def project_stress(trial_stress: np.ndarray, material: ElastoPlasticMaterial):
    """Closest-point (in the energy norm of the flow rule) return of trial stresses.

    trial_stress : (4, *shape) float64 [Pa]
    Returns ``(stress, tangent, dgamma, mode)``: stress (4, *shape) [Pa], the consistent tangent
    (4, 4, *shape) [Pa] that multiplies the strain increment of the trial, the plastic
    multiplier (= equivalent plastic shear strain increment) (*shape) and the mode (*shape) int8.
    """
    G, K = material.shear_modulus, material.bulk_modulus
    mu, k, beta = material.mu_dp, material.k_dp, material.beta_dp
    shape = trial_stress.shape[1:]
    ident = _IDENTITY.reshape((4,) + (1,) * len(shape))
    mandel = _TO_MANDEL.reshape(ident.shape)

    p_tr = pressure(trial_stress)
    s_tr = (trial_stress + p_tr * ident) * mandel  # Mandel deviator: dot product = s:s
    norm_tr = np.sqrt(np.sum(s_tr**2, axis=0))
    tau_tr = norm_tr / _SQRT2
    f_tr = tau_tr - mu * p_tr - k

    plastic = f_tr > 0.0
    dgamma_cone = np.where(plastic, f_tr, 0.0) / (G + K * mu * beta)
    apex = plastic & (tau_tr - G * dgamma_cone <= 0.0)
    cone = plastic & ~apex

    safe_norm = np.where(norm_tr > 0.0, norm_tr, 1.0)
    unit = s_tr / safe_norm  # N, unit Mandel deviator
    scale = np.where(cone, 1.0 - G * dgamma_cone / np.where(tau_tr > 0.0, tau_tr, 1.0), 1.0)
    p_new = np.where(cone, p_tr + K * beta * dgamma_cone, p_tr)
    s_new = s_tr * scale
    stress = s_new / mandel - p_new * ident
    stress = np.where(apex, (k / mu) * ident, np.where(cone, stress, trial_stress))
    dgamma = np.where(cone, dgamma_cone, np.where(apex, tau_tr / G, 0.0))

    tangent = _cone_tangent(material, unit, scale, dgamma_cone, cone, shape)
    tangent = np.where(apex, 0.0, tangent)
    mode = np.where(cone, CONE, np.where(apex, APEX, ELASTIC)).astype(np.int8)
    return stress, tangent, dgamma, mode


def _cone_tangent(material, unit, scale, dgamma, cone, shape):
    """Consistent tangent (4, 4, *shape), elastic where ``~cone``; built in Mandel components.

    D = 2G a I_dev + 2G (1 - a) N(x)N + K I(x)I - (sqrt2 G N + K beta I)(x)(sqrt2 G N + K mu I)
        / (G + K mu beta),   a = 1 - G dgamma / tau_trial.
    """
    G, K = material.shear_modulus, material.bulk_modulus
    mu, beta = material.mu_dp, material.beta_dp
    nd = len(shape)
    eye = np.eye(4).reshape((4, 4) + (1,) * nd)
    ii = np.outer(_IDENTITY, _IDENTITY).reshape(eye.shape)
    dev = eye - ii / 3.0
    a = scale
    nn = unit[:, None] * unit[None, :]
    plastic_part = (
        2.0 * G * a * dev
        + 2.0 * G * (1.0 - a) * nn
        + K * ii
        - (_SQRT2 * G * unit + K * beta * _IDENTITY.reshape((4,) + (1,) * nd))[:, None]
        * (_SQRT2 * G * unit + K * mu * _IDENTITY.reshape((4,) + (1,) * nd))[None, :]
        / (G + K * mu * beta)
    )
    elastic = 2.0 * G * dev + K * ii
    d_mandel = np.where(cone, plastic_part, elastic)
    # Mandel -> tensor-component convention: D = S^-1 D_M S with S = diag(1, 1, 1, sqrt2)
    m = _TO_MANDEL
    return d_mandel * (m[None, :] / m[:, None]).reshape((4, 4) + (1,) * nd)


def return_map(strain_increment: np.ndarray, state: PlasticState, material: ElastoPlasticMaterial):
    """Drucker–Prager stress update for a total strain increment at every quadrature point.

    strain_increment : (4, *shape) float64 [-]  tensor components (xx, zz, tt, xz)
    state : PlasticState  converged state at the start of the increment (not modified)
    material : ElastoPlasticMaterial

    Returns ``(stress, tangent, new_state)``: stress (4, *shape) [Pa]; the consistent
    (algorithmic) tangent (4, 4, *shape) [Pa], ``d stress / d strain_increment``, non-symmetric
    when ``psi != phi``; the trial state ``new_state`` to commit once the step has converged.
    Points whose trial stress is admissible are returned exactly elastic: ``stress = state.stress
    + C strain_increment`` and ``tangent = C``.
    """
    strain_increment = np.asarray(strain_increment, dtype=float)
    if strain_increment.shape != state.stress.shape:
        raise ValueError(
            f"strain_increment shape {strain_increment.shape} does not match the state's "
            f"stress shape {state.stress.shape}"
        )
    C = elastic_tangent(material)
    trial = state.stress + np.einsum("ij,j...->i...", C, strain_increment)
    stress, tangent, dgamma, mode = project_stress(trial, material)
    new_state = PlasticState(
        stress=stress,
        plastic_strain=state.plastic_strain + _elastic_compliance(trial - stress, material),
        eq_plastic_strain=state.eq_plastic_strain + dgamma,
        mode=mode,
    )
    return stress, tangent, new_state


def _elastic_compliance(stress: np.ndarray, material: ElastoPlasticMaterial) -> np.ndarray:
    """C^-1 : stress in tensor components (the plastic strain of a stress drop ``trial - stress``)."""
    G, K = material.shear_modulus, material.bulk_modulus
    mean = (stress[0] + stress[1] + stress[2]) / 3.0
    strain = np.empty_like(stress)
    strain[:3] = (stress[:3] - mean) / (2.0 * G) + mean / (3.0 * K)
    strain[3] = stress[3] / (2.0 * G)
    return strain

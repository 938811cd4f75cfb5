"""Constitutive laws of the steady flow solver, as functions on quadrature-point arrays.

Every law gives the effective viscosity of ``sigma = -p I + 2 eta D`` as a function of the
squared shear rate ``gamma_sq = |gamma_dot|^2 = 2 D:D`` [1/s^2] and the pressure ``p`` [Pa]
(compression positive), together with its two partial derivatives, which the Newton Jacobian
needs (``d eta / d gamma_sq`` and ``d eta / d p``; the latter makes the Jacobian non-symmetric).

Regularization (DESIGN.md section 3) -- one documented choice for all laws:

* the rate is regularized as ``g = sqrt(gamma_sq + epsilon^2)``, so a yield-stress law
  ``eta_raw = tau_y / g`` is bounded by ``tau_y / epsilon`` in rigid regions;
* the raw viscosity is then bounded smoothly from below and above,
  ``eta = eta_min + eta_raw * eta_max / (eta_raw + eta_max)``: it tends to ``eta_min + eta_raw``
  for ``eta_raw << eta_max`` and to ``eta_min + eta_max`` for ``eta_raw >> eta_max``. The bounds
  are smooth so that Newton sees a differentiable law (no kink where a hard clip would switch).

The floor of the granular laws is a fraction of the scale ``rho_b sqrt(g) d^{3/2}`` (the scale
the Basilisk mu(I) silo code uses): without it the viscosity vanishes where the pressure
vanishes (free surface, free-fall jet at a traction-free outlet) and the nonlinear solve breaks
down. The floor adds a stress ``eta_min |gamma_dot|`` which the flat mu(I) curve amplifies: with
the full scale as floor the Bagnold rate is 27 % low and the plane Beverloo exponent is 2.1
instead of 1.5 (docs/flow.md), so the default is ``FLOOR_FACTOR = 0.01`` of it; the solves
still converge. The default cap is ``1e5`` times the scale and the default regularization
rate ``epsilon = 1e-3 sqrt(g / d)``.

Laws: :class:`Newtonian`, :class:`Bingham`, :class:`DruckerPrager` (rate-independent yield plus an
optional constant viscous part), :class:`MuI` (Jop, Forterre & Pouliquen 2006) and the dilatant
:class:`MuPhiI` (mu(I) with the density ``rho_s Phi(I)``; such a law also has
``density(gamma_sq, p, reg) -> Density``, see :func:`is_dilatant`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hopperfem.constants import STANDARD_GRAVITY
from hopperfem.drucker_prager import MATCHINGS, drucker_prager_constants
from hopperfem.typecheck import type_error

FLOOR_FACTOR = 1e-2
"""Default floor ``eta_min = FLOOR_FACTOR rho_b sqrt(g) d^{3/2}`` of the granular laws."""

CAP_FACTOR = 1e5
"""Default cap ``eta_max = CAP_FACTOR rho_b sqrt(g) d^{3/2}`` of the granular laws."""


def _require(condition: bool, name: str, value, allowed: str) -> None:
    if not condition:
        raise ValueError(f"{name} = {value!r} is outside the allowed range: {allowed}")


@dataclass(frozen=True)
class Regularization:
    """Bounds applied to every effective viscosity.

    epsilon : float [1/s] > 0   rate regularization, ``g = sqrt(gamma_sq + epsilon^2)``
    eta_min : float [Pa s] >= 0 smooth floor
    eta_max : float [Pa s] > 0  smooth cap (``math.inf`` for none)
    """

    epsilon: float
    eta_min: float = 0.0
    eta_max: float = math.inf

    def __post_init__(self):
        _require(math.isfinite(self.epsilon) and self.epsilon > 0, "epsilon", self.epsilon, "> 0 [1/s]")
        _require(math.isfinite(self.eta_min) and self.eta_min >= 0, "eta_min", self.eta_min, ">= 0 [Pa s]")
        _require(self.eta_max > 0, "eta_max", self.eta_max, "> 0 [Pa s] (math.inf for no cap)")


@dataclass(frozen=True)
class Viscosity:
    """An effective viscosity and its partial derivatives at quadrature points (same shapes)."""

    eta: np.ndarray  # [Pa s]
    d_gamma_sq: np.ndarray  # d eta / d gamma_sq [Pa s^3]
    d_pressure: np.ndarray  # d eta / d p [s]


def bound_viscosity(raw: Viscosity, reg: Regularization) -> Viscosity:
    """Apply the smooth floor and cap of ``reg`` to a raw viscosity (chain rule included)."""
    if math.isinf(reg.eta_max):
        return Viscosity(raw.eta + reg.eta_min, raw.d_gamma_sq, raw.d_pressure)
    denominator = raw.eta + reg.eta_max
    factor = (reg.eta_max / denominator) ** 2
    eta = reg.eta_min + raw.eta * reg.eta_max / denominator
    return Viscosity(eta, factor * raw.d_gamma_sq, factor * raw.d_pressure)


def viscosity_floor(bulk_density: float, grain_diameter: float, gravity: float = STANDARD_GRAVITY) -> float:
    """[Pa s] the granular viscosity scale ``rho_b sqrt(g) d^{3/2}``."""
    return bulk_density * math.sqrt(gravity) * grain_diameter**1.5


def granular_regularization(bulk_density: float, grain_diameter: float,
                            gravity: float = STANDARD_GRAVITY) -> Regularization:
    """The default bounds of the granular laws (module docstring): ``epsilon = 1e-3 sqrt(g / d)``,
    floor ``FLOOR_FACTOR`` and cap ``CAP_FACTOR`` times :func:`viscosity_floor`."""
    scale = viscosity_floor(bulk_density, grain_diameter, gravity)
    return Regularization(epsilon=1e-3 * math.sqrt(gravity / grain_diameter),
                          eta_min=FLOOR_FACTOR * scale, eta_max=CAP_FACTOR * scale)


class Material(Protocol):
    """What the flow solver needs from a constitutive law."""

    @property
    def bulk_density(self) -> float:
        """Bulk density [kg/m^3] (inertia and body force)."""

    def viscosity(self, gamma_sq: np.ndarray, pressure: np.ndarray, reg: Regularization) -> Viscosity:
        """Bounded effective viscosity and derivatives at quadrature points."""

    def default_regularization(self, gravity: float = STANDARD_GRAVITY) -> Regularization:
        """The documented default bounds for this law."""

    def yield_stress(self, pressure: np.ndarray) -> np.ndarray:
        """[Pa] the stress ``tau_bar`` below which the material is rigid (0 for a fluid)."""

    def parameters(self) -> dict:
        """Every parameter, for result summaries."""


def _rate(gamma_sq, reg):
    return np.sqrt(np.asarray(gamma_sq, dtype=float) + reg.epsilon**2)


@dataclass(frozen=True)
class Newtonian:
    """Constant viscosity: ``eta = viscosity`` (the floor/cap of the regularization still apply).

    viscosity : float [Pa s] > 0
    bulk_density : float [kg/m^3] > 0
    """

    viscosity_value: float
    bulk_density: float

    def __post_init__(self):
        _require(self.viscosity_value > 0, "viscosity", self.viscosity_value, "> 0 [Pa s]")
        _require(self.bulk_density > 0, "bulk_density", self.bulk_density, "> 0 [kg/m^3]")

    def viscosity(self, gamma_sq, pressure, reg):
        shape = np.shape(gamma_sq)
        zero = np.zeros(shape)
        return Viscosity(np.full(shape, self.viscosity_value), zero, zero.copy())

    def default_regularization(self, gravity=STANDARD_GRAVITY):
        return Regularization(epsilon=1.0)

    def yield_stress(self, pressure):
        return np.zeros(np.shape(pressure))

    def parameters(self):
        return {"law": "newtonian", "viscosity": self.viscosity_value, "bulk_density": self.bulk_density}


@dataclass(frozen=True)
class Bingham:
    """Bingham plastic: ``eta = tau_y / sqrt(gamma_sq + eps^2) + eta_p``.

    yield_stress_value : float [Pa] >= 0
    plastic_viscosity : float [Pa s] > 0
    bulk_density : float [kg/m^3] > 0
    """

    yield_stress_value: float
    plastic_viscosity: float
    bulk_density: float

    def __post_init__(self):
        _require(self.yield_stress_value >= 0, "yield_stress", self.yield_stress_value, ">= 0 [Pa]")
        _require(self.plastic_viscosity > 0, "plastic_viscosity", self.plastic_viscosity, "> 0 [Pa s]")
        _require(self.bulk_density > 0, "bulk_density", self.bulk_density, "> 0 [kg/m^3]")

    def viscosity(self, gamma_sq, pressure, reg):
        g = _rate(gamma_sq, reg)
        eta = self.yield_stress_value / g + self.plastic_viscosity
        d_g = -0.5 * self.yield_stress_value / g**3
        return bound_viscosity(Viscosity(eta, d_g, np.zeros_like(g)), reg)

    def default_regularization(self, gravity=STANDARD_GRAVITY):
        return Regularization(epsilon=1e-3)

    def yield_stress(self, pressure):
        return np.full(np.shape(pressure), self.yield_stress_value)

    def parameters(self):
        return {
            "law": "bingham",
            "yield_stress": self.yield_stress_value,
            "plastic_viscosity": self.plastic_viscosity,
            "bulk_density": self.bulk_density,
        }


@dataclass(frozen=True)
class DruckerPrager:
    """Rigid-viscoplastic Drucker–Prager: ``eta = (mu_dp p+ + k_dp) / sqrt(gamma_sq + eps^2) + eta_v``.

    friction : float [-] > 0      mu_dp (a DEM-measured tau_bar/p is used here directly)
    cohesion : float [Pa] >= 0    k_dp
    bulk_density : float [kg/m^3] > 0
    viscous_part : float [Pa s] >= 0  constant rate part eta_v
    grain_diameter : float [m] > 0    sets only the default viscosity floor rho_b sqrt(g) d^{3/2}

    Use :meth:`from_friction_angle` to start from a Mohr–Coulomb angle and cohesion; the matching
    is done by :func:`hopperfem.drucker_prager.drucker_prager_constants`.
    """

    friction: float
    cohesion: float
    bulk_density: float
    viscous_part: float = 0.0
    grain_diameter: float = 3e-3

    def __post_init__(self):
        _require(self.friction > 0, "friction", self.friction, "> 0")
        _require(self.cohesion >= 0, "cohesion", self.cohesion, ">= 0 [Pa]")
        _require(self.bulk_density > 0, "bulk_density", self.bulk_density, "> 0 [kg/m^3]")
        _require(self.viscous_part >= 0, "viscous_part", self.viscous_part, ">= 0 [Pa s]")
        _require(self.grain_diameter > 0, "grain_diameter", self.grain_diameter, "> 0 [m]")

    @classmethod
    def from_friction_angle(
        cls,
        friction_angle_deg: float,
        cohesion_mc: float,
        bulk_density: float,
        matching: str = "plane_strain_isochoric",
        **kwargs,
    ) -> "DruckerPrager":
        """From a Mohr–Coulomb friction angle [deg] and cohesion [Pa]; ``matching`` in MATCHINGS."""
        if matching not in MATCHINGS:
            raise ValueError(f"matching = {matching!r} is not one of {MATCHINGS}")
        mu, k = drucker_prager_constants(math.radians(friction_angle_deg), cohesion_mc, matching)
        return cls(friction=mu, cohesion=k, bulk_density=bulk_density, **kwargs)

    def viscosity(self, gamma_sq, pressure, reg):
        g = _rate(gamma_sq, reg)
        p_plus = np.maximum(pressure, 0.0)
        strength = self.friction * p_plus + self.cohesion
        eta = strength / g + self.viscous_part
        d_g = -0.5 * strength / g**3
        d_p = np.where(pressure > 0, self.friction / g, 0.0)
        return bound_viscosity(Viscosity(eta, d_g, d_p), reg)

    def default_regularization(self, gravity=STANDARD_GRAVITY):
        return granular_regularization(self.bulk_density, self.grain_diameter, gravity)

    def yield_stress(self, pressure):
        return self.friction * np.maximum(pressure, 0.0) + self.cohesion

    def parameters(self):
        return {
            "law": "drucker_prager",
            "friction": self.friction,
            "cohesion": self.cohesion,
            "bulk_density": self.bulk_density,
            "viscous_part": self.viscous_part,
            "grain_diameter": self.grain_diameter,
        }


def mu_of_I(inertial_number: np.ndarray, mu_s: float, mu_2: float, I_0: float) -> np.ndarray:
    """The mu(I) friction law ``mu_s + (mu_2 - mu_s) I / (I_0 + I)`` (Jop, Forterre & Pouliquen 2006).

    inertial_number : array [-] >= 0; ``inf`` (the value :func:`inertial_number` gives where
    ``p <= 0``) gives ``mu_2``, 0 gives ``mu_s``.
    """
    return mu_s + (mu_2 - mu_s) * _mu_fraction(inertial_number, I_0)


def mu_of_I_slope(inertial_number: np.ndarray, mu_s: float, mu_2: float, I_0: float) -> np.ndarray:
    """``d mu / d ln I = (mu_2 - mu_s) I_0 I / (I_0 + I)^2`` [-] (0 at ``I = 0`` and ``I = inf``)."""
    f = _mu_fraction(inertial_number, I_0)
    return (mu_2 - mu_s) * f * (1.0 - f)


def _mu_fraction(inertial_number, I_0):
    """``f = I / (I_0 + I)`` in [0, 1], with ``f = 1`` at ``I = inf``."""
    i = np.asarray(inertial_number, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.where(np.isinf(i), 1.0, i / (I_0 + i))


def phi_of_I(inertial_number: np.ndarray, phi_max: float, I_phi: float) -> np.ndarray:
    """Dilatancy law ``Phi(I) = phi_max / (1 + I / I_phi)`` [-]: phi_max at I = 0, positive for
    every I >= 0 (0 at ``I = inf``), slope -phi_max / I_phi at I = 0 (the DEM rheometer fits it up
    to I ~ 2, `coupling_studies.calibration`). inertial_number : array [-] >= 0."""
    i = np.asarray(inertial_number, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.where(np.isinf(i), 0.0, phi_max / (1.0 + i / I_phi))


def phi_of_I_slope(inertial_number: np.ndarray, phi_max: float, I_phi: float) -> np.ndarray:
    """``d Phi / d I = -phi_max / (I_phi (1 + I / I_phi)^2)`` [-] of :func:`phi_of_I` (0 at ``I = inf``)."""
    i = np.asarray(inertial_number, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.where(np.isinf(i), 0.0, -phi_max / (I_phi * (1.0 + i / I_phi) ** 2))


def phi_of_I_linear(inertial_number: np.ndarray, phi_max: float, a: float) -> np.ndarray:
    """Dense-range dilatancy ``Phi(I) = phi_max - a I`` [-] (GDR MiDi 2004; da Cruz et al. 2005);
    negative past I = phi_max / a, so only for the dense range it was fitted on."""
    return phi_max - a * np.asarray(inertial_number, dtype=float)


def phi_of_I_linear_slope(inertial_number: np.ndarray, phi_max: float, a: float) -> np.ndarray:
    """``d Phi / d I = -a`` [-] of :func:`phi_of_I_linear`."""
    return np.full(np.shape(inertial_number), -float(a))


DENSITY_PRESSURE_FLOOR_FACTOR = 1.0
"""Default ``p_0 = DENSITY_PRESSURE_FLOOR_FACTOR rho_s phi_max g d`` of :class:`MuPhiI`'s density
(the weight of one grain layer; :attr:`MuPhiI.density_pressure_floor`)."""

DILATANCY_CAP_EXPONENT = 4
"""Exponent ``n`` of the smooth cap :func:`capped_inertial_number`."""


def capped_inertial_number(inertial_number: np.ndarray, I_max: float) -> tuple[np.ndarray, np.ndarray]:
    """``(I_c, d I_c / d I)`` with ``I_c = I (1 + (I / I_max)^n)^(-1/n)``, ``n`` =
    :data:`DILATANCY_CAP_EXPONENT`: the inertial number that enters Phi(I) in :class:`MuPhiI`.

    ``I_c = I (1 - (I/I_max)^4 / 4 + ...)`` below ``I_max`` (0.4 % lower at ``I = I_max / 2``),
    tends to ``I_max`` as ``I -> inf`` (``p -> 0``: free surface, free-fall jet), smoothly, so the
    solid fraction never drops below ``Phi(I_max)`` and Newton sees a differentiable law.
    inertial_number : array [-] >= 0 (``inf`` allowed); I_max : float [-] > 0.
    """
    i = np.asarray(inertial_number, dtype=float)
    n = DILATANCY_CAP_EXPONENT
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        ratio_n = (i / I_max) ** n
        capped = np.where(i == 0, 0.0, I_max * (1.0 + (I_max / i) ** n) ** (-1.0 / n))
        slope = np.where(np.isinf(ratio_n), 0.0, (1.0 + ratio_n) ** (-1.0 - 1.0 / n))
    return capped, slope


def inertial_number(
    shear_rate: np.ndarray, pressure: np.ndarray, grain_diameter: float, particle_density: float
) -> np.ndarray:
    """``I = |gamma_dot| d / sqrt(p / rho_s)`` [-].

    Convention at ``p <= 0`` (no confinement: free surface, free-fall jet): ``I = inf`` where the
    shear rate is nonzero (the limit ``p -> 0+``, so :func:`mu_of_I` gives ``mu_2``) and
    ``I = 0`` where it is zero.
    shear_rate : [1/s] >= 0; pressure : [Pa] (compression positive); grain_diameter : d [m];
    particle_density : rho_s [kg/m^3] (the grain material, not the bulk).
    """
    shear_rate = np.asarray(shear_rate, dtype=float)
    p_plus = np.maximum(np.asarray(pressure, dtype=float), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        value = shear_rate * grain_diameter * math.sqrt(particle_density) / np.sqrt(p_plus)
    return np.where(shear_rate == 0, 0.0, value)


@dataclass(frozen=True)
class MuIConstants:
    """Constants of the mu(I) law :func:`mu_of_I` (the one dataclass that holds them).

    mu_s : float [-] > 0        static friction coefficient
    mu_2 : float [-] > mu_s     limiting friction at large I
    I_0 : float [-] > 0         inertial-number scale
    mu_s_err, mu_2_err, I_0_err : float [-] >= 0  one-sigma uncertainties of a fit (0: not fitted)
    source : str                where the numbers come from (a fit, a paper)
    """

    mu_s: float
    mu_2: float
    I_0: float
    mu_s_err: float = 0.0
    mu_2_err: float = 0.0
    I_0_err: float = 0.0
    source: str = ""

    def __post_init__(self):
        _require(_finite(self.mu_s) and self.mu_s > 0, "mu_s", self.mu_s, "(0, inf)")
        _require(_finite(self.mu_2) and self.mu_2 > self.mu_s, "mu_2", self.mu_2,
                 f"(mu_s = {self.mu_s}, inf)")
        _require(_finite(self.I_0) and self.I_0 > 0, "I_0", self.I_0, "(0, inf)")
        for name in ("mu_s_err", "mu_2_err", "I_0_err"):
            v = getattr(self, name)
            _require(_finite(v) and v >= 0.0, name, v, "[0, inf)")

    def mu(self, inertial_number_value):
        """mu(I) [-] for scalar or array ``I >= 0`` (:func:`mu_of_I`)."""
        return mu_of_I(inertial_number_value, self.mu_s, self.mu_2, self.I_0)


def _finite(value) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


GLASS_BEADS = MuIConstants(mu_s=0.38, mu_2=0.64, I_0=0.279, source="Jop et al. 2006, glass beads")
"""Glass beads, Jop, Forterre & Pouliquen (Nature 2006), as quoted in DESIGN.md section 3."""

GLASS_BEAD_PARTICLE_DENSITY = 2500.0
"""[kg/m^3] glass."""

GLASS_BEAD_SOLID_FRACTION = 0.6
"""[-] solid fraction of a flowing glass-bead bed (bulk bulk_density 1500 kg/m^3)."""


@dataclass(frozen=True)
class MuI:
    """The mu(I) rheology: ``eta = mu(I) p+ / g``, ``I = g d / sqrt(p+ / rho_s)``, ``g = sqrt(gamma_sq + eps^2)``.

    mu_s : float [-] > 0           static friction coefficient
    mu_2 : float [-] > mu_s        limiting friction at large I
    I_0 : float [-] > 0            inertial-number scale
    grain_diameter : float [m] > 0 d
    particle_density : float [kg/m^3] > 0  rho_s (the grain material)
    solid_fraction : float [-] in (0, 1)   phi; bulk bulk_density ``rho_b = phi rho_s``

    ``mu(I)`` is :func:`mu_of_I` of :func:`inertial_number`, which gives ``I = inf`` and so
    ``mu = mu_2`` at ``p <= 0``. ``bulk_density`` is ``phi rho_s``.
    """

    mu_s: float
    mu_2: float
    I_0: float
    grain_diameter: float
    particle_density: float
    solid_fraction: float = 0.6

    def __post_init__(self):
        _require(self.mu_s > 0, "mu_s", self.mu_s, "> 0")
        _require(_finite(self.mu_2) and self.mu_2 > self.mu_s, "mu_2", self.mu_2, f"> mu_s = {self.mu_s}, finite")
        _require(_finite(self.I_0) and self.I_0 > 0, "I_0", self.I_0, "> 0, finite")
        _require(self.grain_diameter > 0, "grain_diameter", self.grain_diameter, "> 0 [m]")
        _require(self.particle_density > 0, "particle_density", self.particle_density, "> 0 [kg/m^3]")
        _require(0 < self.solid_fraction < 1, "solid_fraction", self.solid_fraction, "in (0, 1)")

    @classmethod
    def from_constants(cls, constants: MuIConstants, grain_diameter: float,
                       particle_density: float, solid_fraction: float) -> "MuI":
        """The law of :class:`MuIConstants` for grains of diameter [m], particle density [kg/m^3]."""
        return cls(constants.mu_s, constants.mu_2, constants.I_0, grain_diameter,
                   particle_density, solid_fraction)

    @property
    def constants(self) -> MuIConstants:
        """The mu(I) constants of this law."""
        return MuIConstants(self.mu_s, self.mu_2, self.I_0)

    @property
    def bulk_density(self) -> float:
        """Bulk density ``phi rho_s`` [kg/m^3]."""
        return self.solid_fraction * self.particle_density

    def friction(self, inertial_number_value):
        """mu(I) for this material."""
        return mu_of_I(inertial_number_value, self.mu_s, self.mu_2, self.I_0)

    def viscosity(self, gamma_sq, pressure, reg):
        g = _rate(gamma_sq, reg)
        p_plus = np.maximum(pressure, 0.0)
        I = inertial_number(g, p_plus, self.grain_diameter, self.particle_density)  # inf at p = 0
        mu = mu_of_I(I, self.mu_s, self.mu_2, self.I_0)
        slope = mu_of_I_slope(I, self.mu_s, self.mu_2, self.I_0)  # d mu / d ln I
        eta = mu * p_plus / g
        # ln I = ln g - ln(p) / 2 + const:  d mu / d g = slope / g,  p d mu / d p = -slope / 2
        d_g = p_plus * (slope - mu) / g**2 / (2.0 * g)
        d_p = np.where(pressure > 0, (mu - 0.5 * slope) / g, 0.0)
        return bound_viscosity(Viscosity(eta, d_g, d_p), reg)

    def default_regularization(self, gravity=STANDARD_GRAVITY):
        return granular_regularization(self.bulk_density, self.grain_diameter, gravity)

    def yield_stress(self, pressure):
        return self.mu_s * np.maximum(pressure, 0.0)

    def parameters(self):
        return {
            "law": "mu_of_I",
            "mu_s": self.mu_s,
            "mu_2": self.mu_2,
            "I_0": self.I_0,
            "grain_diameter": self.grain_diameter,
            "particle_density": self.particle_density,
            "solid_fraction": self.solid_fraction,
            "bulk_density": self.bulk_density,
        }


def glass_beads(grain_diameter: float = 3e-3) -> MuI:
    """Glass beads (Jop, Forterre & Pouliquen 2006): mu_s 0.38, mu_2 0.64, I_0 0.279, rho_s 2500, phi 0.6."""
    return MuI.from_constants(GLASS_BEADS, grain_diameter, GLASS_BEAD_PARTICLE_DENSITY,
                              GLASS_BEAD_SOLID_FRACTION)


GLASS_BEADS_3MM = glass_beads(3e-3)
"""The default material: glass beads of 3 mm."""


@dataclass(frozen=True)
class Density:
    """A density and its partial derivatives at quadrature points (same shapes)."""

    rho: np.ndarray  # [kg/m^3]
    d_gamma_sq: np.ndarray  # d rho / d gamma_sq [kg s^2/m^3]
    d_pressure: np.ndarray  # d rho / d p [s^2/m^2]


def is_dilatant(material) -> bool:
    """Whether ``material`` has a flow-dependent density (a ``density(gamma_sq, p, reg)`` method,
    as :class:`MuPhiI`): the flow solver then solves ``div(rho u) = 0`` with the deviatoric stress."""
    return callable(getattr(material, "density", None))


@dataclass(frozen=True)
class MuPhiI:
    """The dilatant mu(I)-Phi(I) rheology (DESIGN.md section 7): the friction of :class:`MuI` and
    the density ``rho = rho_s Phi(I_c)``.

    mu_s : float [-] > 0           static friction coefficient
    mu_2 : float [-] > mu_s        limiting friction at large I
    I_0 : float [-] > 0            inertial-number scale of mu(I)
    grain_diameter : float [m] > 0 d
    particle_density : float [kg/m^3] > 0  rho_s (the grain material)
    phi_max : float [-] in (0, 1)  solid fraction at I = 0 (static zones)
    I_phi : float [-] > 0          the positive form ``Phi = phi_max / (1 + I / I_phi)``
                                   (:func:`phi_of_I`); give either this or ``phi_slope``
    phi_slope : float [-] >= 0     the dense-range line ``Phi = phi_max - a I``
                                   (:func:`phi_of_I_linear`, ``a = phi_slope``; 0: constant Phi)
    I_max : float [-] > 0          the smooth cap of the inertial number entering Phi
                                   (:func:`capped_inertial_number`, default 2: the DEM rheometer
                                   calibrates Phi up to I ~ 2); the linear form needs
                                   ``phi_slope I_max < phi_max``
    bulk_friction : float [-] >= 0 mu_b of the bulk viscous stress ``zeta (tr D) I``,
                                   ``zeta = mu_b p_eff / g`` (bounded as the viscosity): the
                                   dissipation of volume changes that, by Heyman et al. (2017,
                                   JFM 830), makes the compressible mu(I) equations well posed
                                   for ``mu_b > 1 - 7 mu / 6``; default 1, which meets it for
                                   every mu > 0 (0: ``sigma = -p I + 2 eta D'`` of DESIGN.md
                                   section 7 plus the floor ``eta_min (tr D) I``)
    pressure_floor : float [Pa] >= 0 or None  ``p_0`` of the confinement
                                   ``p_eff = (p + sqrt(p^2 + 4 p_0^2)) / 2`` (:meth:`confinement`)
                                   that every pressure dependence of this law uses (the
                                   inertial number of mu and Phi, the shear and bulk stresses);
                                   None: ``DENSITY_PRESSURE_FLOOR_FACTOR rho_s phi_max g d``, the
                                   weight of one grain layer (:attr:`density_pressure_floor`);
                                   0: the raw law with ``p+``

    Regularization at small pressure (docs/flow.md): a continuum pressure below the weight of
    one grain layer is not resolved, and with ``p+`` the density falls from ``rho_s phi_max`` to
    its floor within ~1e-4 Pa at the free top and the outlet (``I = inf`` at ``p <= 0``), which
    stalls Newton; ``p_eff`` is smooth, ``p_0`` at ``p = 0``, ``p + p_0^2 / p`` for
    ``p >> p_0`` and positive in tension. Both forms of Phi give ``Phi <= phi_max`` (``=
    phi_max`` at I = 0, the cap in static zones) and ``Phi >= phi_floor = Phi(I_max) > 0``. The
    inertial number is that of the viscosity, ``I = g d / sqrt(p_eff / rho_s)`` with the
    regularized rate ``g = sqrt(gamma_sq + eps^2)``; the flow solver passes the deviatoric rate
    ``gamma_sq = 2 D':D'``. ``bulk_density`` (pseudo-time mass, default regularization scale) is
    the static ``rho_s phi_max``.
    """

    mu_s: float
    mu_2: float
    I_0: float
    grain_diameter: float
    particle_density: float
    phi_max: float
    I_phi: float | None = None
    phi_slope: float | None = None
    I_max: float = 2.0
    bulk_friction: float = 1.0
    pressure_floor: float | None = None

    def __post_init__(self):
        if self.pressure_floor is not None:
            _require(_finite(self.pressure_floor) and self.pressure_floor >= 0, "pressure_floor",
                     self.pressure_floor, "[0, inf) [Pa] or None (the default rho_s phi_max g d)")
        _require(_finite(self.phi_max) and 0 < self.phi_max < 1, "phi_max", self.phi_max, "(0, 1)")
        _require(_finite(self.bulk_friction) and self.bulk_friction >= 0, "bulk_friction",
                 self.bulk_friction, "[0, inf)")
        _require(_finite(self.I_max) and self.I_max > 0, "I_max", self.I_max, "(0, inf)")
        if (self.I_phi is None) == (self.phi_slope is None):
            raise ValueError(f"give exactly one of I_phi (Phi = phi_max / (1 + I / I_phi)) and "
                             f"phi_slope (Phi = phi_max - phi_slope I); got I_phi = {self.I_phi!r}, "
                             f"phi_slope = {self.phi_slope!r}")
        if self.I_phi is not None:
            _require(_finite(self.I_phi) and self.I_phi > 0, "I_phi", self.I_phi, "(0, inf)")
        else:
            _require(_finite(self.phi_slope) and self.phi_slope >= 0, "phi_slope", self.phi_slope, "[0, inf)")
            _require(self.phi_slope * self.I_max < self.phi_max, "phi_slope", self.phi_slope,
                     f"[0, phi_max / I_max = {self.phi_max / self.I_max:.6g}) (the linear Phi(I) "
                     f"must stay positive up to the cap I_max = {self.I_max})")
        self.mu_law  # validates the mu(I) parameters

    @property
    def mu_law(self) -> MuI:
        """The mu(I) viscosity of this law (:class:`MuI` with ``solid_fraction = phi_max``)."""
        return MuI(self.mu_s, self.mu_2, self.I_0, self.grain_diameter, self.particle_density,
                   self.phi_max)

    @property
    def dilatancy(self) -> str:
        """``"positive"`` (phi_max / (1 + I / I_phi)) or ``"linear"`` (phi_max - a I)."""
        return "positive" if self.I_phi is not None else "linear"

    @property
    def bulk_density(self) -> float:
        """Static bulk density ``rho_s phi_max`` [kg/m^3]."""
        return self.phi_max * self.particle_density

    @property
    def density_pressure_floor(self) -> float:
        """[Pa] ``p_0`` of the density's confinement ``p_eff`` (:meth:`density`):
        ``pressure_floor``, or by default ``DENSITY_PRESSURE_FLOOR_FACTOR rho_s phi_max g d``
        (standard gravity), the weight of one grain layer."""
        if self.pressure_floor is not None:
            return float(self.pressure_floor)
        return (DENSITY_PRESSURE_FLOOR_FACTOR * self.particle_density * self.phi_max
                * STANDARD_GRAVITY * self.grain_diameter)

    @property
    def phi_floor(self) -> float:
        """[-] the smallest solid fraction, ``Phi(I_max)``."""
        return float(self._phi(np.array(self.I_max)))

    def _phi(self, i):
        if self.I_phi is not None:
            return phi_of_I(i, self.phi_max, self.I_phi)
        return phi_of_I_linear(i, self.phi_max, self.phi_slope)

    def _phi_slope(self, i):
        if self.I_phi is not None:
            return phi_of_I_slope(i, self.phi_max, self.I_phi)
        return phi_of_I_linear_slope(i, self.phi_max, self.phi_slope)

    def dilatancy_path(self, fraction: float) -> "MuPhiI":
        """The law with a fraction in [0, 1] of its dilatancy: the slope ``fraction * a`` (linear),
        ``I_phi / fraction`` (positive form); 0 gives the constant ``Phi = phi_max`` (the
        incompressible :attr:`mu_law` with the deviatoric stress). The steady solver follows it."""
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"fraction = {fraction!r} is outside the allowed range: [0, 1]")
        if fraction == 0.0:
            return dataclasses.replace(self, I_phi=None, phi_slope=0.0)
        if self.I_phi is not None:
            return dataclasses.replace(self, I_phi=self.I_phi / fraction)
        return dataclasses.replace(self, phi_slope=self.phi_slope * fraction)

    def solid_fraction(self, inertial_number_value):
        """Phi(I_c) [-] for ``I >= 0`` (``inf`` gives ``phi_floor``)."""
        return self._phi(capped_inertial_number(inertial_number_value, self.I_max)[0])

    def friction(self, inertial_number_value):
        """mu(I) for this material."""
        return mu_of_I(inertial_number_value, self.mu_s, self.mu_2, self.I_0)

    def viscosity(self, gamma_sq, pressure, reg):
        """The viscosity of :attr:`mu_law` at the confinement ``p_eff`` (:meth:`confinement`):
        ``eta = mu(I) p_eff / g``, ``I = g d / sqrt(p_eff / rho_s)``, bounded by ``reg``."""
        p_eff, dp_eff = self.confinement(pressure)
        visc = self.mu_law.viscosity(gamma_sq, p_eff, reg)
        return Viscosity(visc.eta, visc.d_gamma_sq, visc.d_pressure * dp_eff)

    def confinement(self, pressure) -> tuple[np.ndarray, np.ndarray]:
        """``(p_eff, d p_eff / d p)`` [Pa, -]: the confinement of the density and the bulk stress,
        ``p_eff = (p + sqrt(p^2 + 4 p_0^2)) / 2`` with ``p_0`` = :attr:`density_pressure_floor`
        (smooth, ``p_0`` at ``p = 0``, ``p + p_0^2 / p`` for ``p >> p_0``, positive for every p);
        ``p_0 = 0`` gives ``p+``."""
        pressure = np.asarray(pressure, dtype=float)
        p0 = self.density_pressure_floor
        if p0 == 0:
            return np.maximum(pressure, 0.0), (pressure > 0).astype(float)
        root = np.sqrt(pressure**2 + 4.0 * p0**2)
        p_eff = 0.5 * (pressure + root)
        return p_eff, p_eff / root

    def bulk_viscosity(self, gamma_sq, pressure, reg) -> Viscosity:
        """``zeta = mu_b p_eff / g`` [Pa s] (:meth:`confinement`) of the bulk stress
        ``zeta (tr D) I`` and its derivatives, bounded by ``reg`` as the viscosity: the floor
        ``eta_min`` keeps volume changes dissipative also at ``mu_b = 0`` and ``p = 0``
        (measured: without it the small wedge's dilatancy path with ``I_phi = 5`` stalls at
        1/64 of the law, with it it converges)."""
        g = _rate(gamma_sq, reg)
        p_eff, dp_eff = self.confinement(pressure)
        zeta = self.bulk_friction * p_eff / g
        d_g = -0.5 * zeta / g**2
        d_p = self.bulk_friction * dp_eff / g
        return bound_viscosity(Viscosity(zeta, d_g, d_p), reg)

    def density(self, gamma_sq, pressure, reg) -> Density:
        """``rho = rho_s Phi(I_c(I))`` [kg/m^3] and its derivatives in ``gamma_sq`` and ``p``,
        with ``I = g d / sqrt(p_eff / rho_s)``, ``p_eff`` of :meth:`confinement`."""
        g = _rate(gamma_sq, reg)
        p_eff, dp_eff = self.confinement(pressure)
        confined = p_eff > 0
        I = inertial_number(g, p_eff, self.grain_diameter, self.particle_density)  # inf at p_eff = 0
        capped, cap_slope = capped_inertial_number(I, self.I_max)
        rho = self.particle_density * self._phi(capped)
        # dI/d gamma_sq = I / (2 g^2), dI/dp = -I dp_eff/dp / (2 p_eff); I_c' I -> 0 as I -> inf
        with np.errstate(invalid="ignore"):
            dI = np.where(confined, self.particle_density * self._phi_slope(capped) * cap_slope * I, 0.0)
        safe_p = np.where(confined, p_eff, 1.0)
        return Density(rho, dI / (2.0 * g**2), np.where(confined, -dI * dp_eff / (2.0 * safe_p), 0.0))

    def default_regularization(self, gravity=STANDARD_GRAVITY):
        """That of :attr:`mu_law` (same grains, bulk density ``rho_s phi_max``)."""
        return self.mu_law.default_regularization(gravity)

    def yield_stress(self, pressure):
        """``mu_s p_eff`` [Pa] (:meth:`confinement`)."""
        return self.mu_s * self.confinement(pressure)[0]

    def parameters(self):
        return {
            "law": "mu_phi_of_I",
            "mu_s": self.mu_s,
            "mu_2": self.mu_2,
            "I_0": self.I_0,
            "grain_diameter": self.grain_diameter,
            "particle_density": self.particle_density,
            "phi_max": self.phi_max,
            "I_phi": self.I_phi,
            "phi_slope": self.phi_slope,
            "I_max": self.I_max,
            "bulk_friction": self.bulk_friction,
            "pressure_floor": self.pressure_floor,
            "density_pressure_floor": self.density_pressure_floor,
            "dilatancy": self.dilatancy,
            "phi_floor": self.phi_floor,
            "bulk_density": self.bulk_density,
        }


_DERIVED_KEYS = {"mu_of_I": ("bulk_density",), "glass_beads": ("bulk_density",),
                 "mu_phi_of_I": ("bulk_density", "dilatancy", "phi_floor", "density_pressure_floor")}
"""Keys that :meth:`parameters` writes but :func:`material_from_dict` derives (round trip)."""


def material_from_dict(spec: dict) -> Material:
    """Build a law from a TOML/JSON table with ``law = "mu_of_I" | "mu_phi_of_I" | "drucker_prager" |
    "bingham" | "newtonian"``.

    ``law = "glass_beads"`` gives :func:`glass_beads` (optional ``grain_diameter``).
    Drucker–Prager accepts either ``friction``/``cohesion`` or ``friction_angle_deg``/
    ``cohesion_mc``/``matching``. Unknown keys raise ``ValueError``.
    """
    spec = dict(spec)
    law = spec.pop("law", "glass_beads")
    builders = {
        "glass_beads": lambda **kw: glass_beads(**kw),
        "mu_of_I": MuI,
        "mu_phi_of_I": MuPhiI,
        "newtonian": lambda viscosity, bulk_density: Newtonian(viscosity, bulk_density),
        "bingham": lambda yield_stress, plastic_viscosity, bulk_density: Bingham(
            yield_stress, plastic_viscosity, bulk_density
        ),
    }
    for key in _DERIVED_KEYS.get(law, ()):
        spec.pop(key, None)
    for key, value in spec.items():  # every parameter but Drucker–Prager's matching is a number
        expected = None if key == "matching" or value is None else type_error("float", value)
        if expected:
            raise ValueError(f"material law {law!r}: {key} = {value!r} must be {expected}")
    if law == "mu_phi_of_I":
        spec = {k: v for k, v in spec.items()
                if not (k in ("I_phi", "phi_slope", "pressure_floor") and v is None)}
    if law == "drucker_prager":
        if "friction_angle_deg" in spec:
            return _call(DruckerPrager.from_friction_angle, spec, law)
        return _call(DruckerPrager, spec, law)
    if law not in builders:
        raise ValueError(f"material law = {law!r} is not one of {sorted(builders) + ['drucker_prager']}")
    return _call(builders[law], spec, law)


def _call(builder, spec, law):
    try:
        return builder(**spec)
    except TypeError as exc:
        raise ValueError(f"material law {law!r}: bad parameters {sorted(spec)}: {exc}") from None

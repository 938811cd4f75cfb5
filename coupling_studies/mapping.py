"""DEM parameters become continuum parameters here, and only here.

The DEM describes a material by its grains (diameter d, particle density rho_s, contact law
constants, particle–particle and particle–wall sliding friction) plus what the DEM calibration
cells measured (the solid fraction, the μ(I) and Φ(I) constants of the simple-shear rheometer,
the effective wall friction tau_w / sigma_n of the wall-friction cell). The continuum needs a
bulk density (and, for the dilatant law, Φ(I)), a grain size and particle density for the
inertial number, μ(I) constants, the Drucker–Prager constants of the rate-independent limit, and
a wall friction coefficient. Each number carries the sentence saying where it came from
(``DemMaterial.solid_fraction_source``, ``wall_friction_source``; ``ContinuumParameters.provenance``).

The choices made here (documented in docs/coupling.md):

* bulk density ``rho_b = phi * rho_s`` with ``phi`` the solid fraction given (the comparison
  passes the rheometer's phi_max, the I -> 0 limit of its Phi(I); ``solid_fraction_source`` says
  which); the dilatant law gets Phi(I) itself (``phi_max``, ``I_phi``);
* the inertial number uses the grain diameter and the particle (solid) density:
  ``I = |gamma_dot| d / sqrt(p / rho_s)`` (DESIGN.md section 3);
* ``mu_dp = mu_s`` and ``k_dp = 0``: a friction coefficient measured in the DEM as
  ``tau_bar / p`` is a Drucker–Prager mu already (never ``tan(phi)``); the equivalent
  Mohr–Coulomb angle is reported as ``asin(mu_s)`` (the inverse of the plane-strain isochoric
  matching of ``hopperfem.drucker_prager``) for the wall-stress theory;
* wall friction: the continuum wall friction is the macroscopic ``tau_w / sigma_n`` of a DEM
  wall-friction cell when a measurement is given; otherwise ``min(mu_pw, mu_s)`` — a flat wall
  cannot transmit more shear than the particle–wall sliding limit, and a wall rougher than the
  material fails inside the material instead (the effective wall friction is then the internal
  one).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from hopperfem.drucker_prager import drucker_prager_constants
from hopperfem.material import GLASS_BEADS, MuIConstants  # noqa: F401  (the one mu(I) constants class)


def _require(name: str, value: float, ok: bool, allowed: str) -> None:
    if not ok:
        raise ValueError(f"{name} = {value!r} is outside the allowed range {allowed}")


def _finite(value) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class DemMaterial:
    """What the continuum needs to know about a DEM material and the DEM runs on it.

    diameter : float [m]  grain diameter (mean diameter for a polydisperse sample), > 0
    particle_density : float [kg/m^3]  > 0
    solid_fraction : float [-]  solid fraction of the bulk density, in (0, 0.74]
    particle_friction : float [-]  particle–particle sliding friction, >= 0
    wall_particle_friction : float [-]  particle–wall sliding friction, >= 0
    measured_wall_friction : float | None [-]  macroscopic tau_w / sigma_n of a DEM wall-friction cell
    youngs_modulus, poisson_ratio, restitution : contact-law constants (carried for the record)
    phi_max, I_phi : float | None [-]  Phi(I) = phi_max / (1 + I / I_phi) of the rheometer (the
        dilatant law's density); both or neither
    solid_fraction_source, wall_friction_source, dilatancy_source : str  where those came from
    """

    diameter: float
    particle_density: float
    solid_fraction: float
    particle_friction: float
    wall_particle_friction: float
    measured_wall_friction: float | None = None
    youngs_modulus: float | None = None
    poisson_ratio: float | None = None
    restitution: float | None = None
    phi_max: float | None = None
    I_phi: float | None = None
    solid_fraction_source: str = "given"
    wall_friction_source: str = "tau_w/sigma_n of a DEM wall-friction cell"
    dilatancy_source: str = "given"

    def __post_init__(self):
        _require("diameter", self.diameter, _finite(self.diameter) and self.diameter > 0, "(0, inf) m")
        _require("particle_density", self.particle_density,
                 _finite(self.particle_density) and self.particle_density > 0, "(0, inf) kg/m^3")
        # 0.7405 is the densest packing of equal spheres
        _require("solid_fraction", self.solid_fraction,
                 _finite(self.solid_fraction) and 0.0 < self.solid_fraction <= 0.7405, "(0, 0.7405]")
        _require("particle_friction", self.particle_friction,
                 _finite(self.particle_friction) and self.particle_friction >= 0, "[0, inf)")
        _require("wall_particle_friction", self.wall_particle_friction,
                 _finite(self.wall_particle_friction) and self.wall_particle_friction >= 0, "[0, inf)")
        if self.measured_wall_friction is not None:
            _require("measured_wall_friction", self.measured_wall_friction,
                     _finite(self.measured_wall_friction) and self.measured_wall_friction >= 0,
                     "[0, inf)")
        if (self.phi_max is None) != (self.I_phi is None):
            raise ValueError(f"give both phi_max and I_phi or neither; got phi_max = {self.phi_max!r}, "
                             f"I_phi = {self.I_phi!r}")
        if self.phi_max is not None:
            _require("phi_max", self.phi_max, _finite(self.phi_max) and 0.0 < self.phi_max <= 0.7405, "(0, 0.7405]")
            _require("I_phi", self.I_phi, _finite(self.I_phi) and self.I_phi > 0, "(0, inf)")


@dataclass(frozen=True)
class ContinuumParameters:
    """Continuum material for the hopperfem solvers, with where each number came from.

    bulk_density : float [kg/m^3]
    particle_density : float [kg/m^3]  enters the inertial number
    grain_diameter : float [m]
    mu_I : MuIConstants
    mu_dp, k_dp : float [-], [Pa]  Drucker–Prager constants of the rate-independent limit
    friction_angle : float [rad]  equivalent Mohr–Coulomb angle asin(mu_dp) (plane strain, isochoric)
    wall_friction : float [-]  continuum wall friction coefficient mu_w
    phi_max, I_phi : float | None [-]  Phi(I) of the dilatant law (None: not available)
    provenance : dict[str, str]  one sentence per field
    """

    bulk_density: float
    particle_density: float
    grain_diameter: float
    mu_I: MuIConstants
    mu_dp: float
    k_dp: float
    friction_angle: float
    wall_friction: float
    phi_max: float | None = None
    I_phi: float | None = None
    provenance: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        _require("bulk_density", self.bulk_density, _finite(self.bulk_density) and self.bulk_density > 0,
                 "(0, inf) kg/m^3")
        _require("bulk_density", self.bulk_density, self.bulk_density <= self.particle_density,
                 f"(0, particle_density = {self.particle_density}]")
        _require("grain_diameter", self.grain_diameter,
                 _finite(self.grain_diameter) and self.grain_diameter > 0, "(0, inf) m")
        _require("wall_friction", self.wall_friction,
                 _finite(self.wall_friction) and self.wall_friction >= 0, "[0, inf)")

    @property
    def wall_friction_angle(self) -> float:
        """atan(mu_w) [rad]"""
        return math.atan(self.wall_friction)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["friction_angle_deg"] = math.degrees(self.friction_angle)
        d["wall_friction_angle_deg"] = math.degrees(self.wall_friction_angle)
        return d

    def provenance_table(self) -> dict:
        """``{input: {"value": ..., "source": sentence}}`` for every continuum input."""
        values = {"bulk_density": self.bulk_density, "particle_density": self.particle_density,
                  "grain_diameter": self.grain_diameter, "mu_s": self.mu_I.mu_s, "mu_2": self.mu_I.mu_2,
                  "I_0": self.mu_I.I_0, "mu_dp": self.mu_dp, "k_dp": self.k_dp,
                  "friction_angle_deg": math.degrees(self.friction_angle), "wall_friction": self.wall_friction,
                  "phi_max": self.phi_max, "I_phi": self.I_phi}
        keys = {"mu_s": "mu_I", "mu_2": "mu_I", "I_0": "mu_I", "friction_angle_deg": "friction_angle",
                "phi_max": "dilatancy", "I_phi": "dilatancy"}
        return {k: {"value": v, "source": self.provenance.get(keys.get(k, k), "")} for k, v in values.items()}


def bulk_density(material: DemMaterial) -> float:
    """rho_b = phi * rho_s [kg/m^3]."""
    return material.solid_fraction * material.particle_density


def continuum_wall_friction(material: DemMaterial, mu_s: float) -> tuple[float, str]:
    """The continuum wall friction coefficient and a sentence saying how it was chosen."""
    if material.measured_wall_friction is not None:
        return float(material.measured_wall_friction), material.wall_friction_source
    mu_w = min(material.wall_particle_friction, mu_s)
    which = "particle-wall sliding friction" if mu_w == material.wall_particle_friction else "mu_s"
    return mu_w, f"min(particle-wall sliding friction, mu_s) = {which} (no DEM wall measurement)"


def continuum_parameters(material: DemMaterial, mu_I: MuIConstants) -> ContinuumParameters:
    """Map a DEM material and its μ(I) constants to the continuum (the choices: module docstring)."""
    if not isinstance(material, DemMaterial):
        raise ValueError(f"material must be a DemMaterial, got {type(material).__name__}")
    if not isinstance(mu_I, MuIConstants):
        raise ValueError(f"mu_I must be MuIConstants, got {type(mu_I).__name__}")
    mu_dp, k_dp = mu_I.mu_s, 0.0
    if not mu_dp < 1.0:
        raise ValueError(f"mu_s = {mu_dp} must be < 1 to define an equivalent friction angle asin(mu_s)")
    phi = math.asin(mu_dp)
    # consistency with the project's one Drucker–Prager matching: sin(phi) must give back mu_dp
    check_mu, _ = drucker_prager_constants(phi, 0.0, "plane_strain_isochoric")
    assert abs(check_mu - mu_dp) < 1e-12
    mu_w, wall_note = continuum_wall_friction(material, mu_I.mu_s)
    return ContinuumParameters(
        bulk_density=bulk_density(material),
        particle_density=material.particle_density,
        grain_diameter=material.diameter,
        mu_I=mu_I,
        mu_dp=mu_dp,
        k_dp=k_dp,
        friction_angle=phi,
        wall_friction=mu_w,
        phi_max=material.phi_max,
        I_phi=material.I_phi,
        provenance={
            "bulk_density": f"solid fraction {material.solid_fraction:.4f} ({material.solid_fraction_source}) "
                            "x particle density",
            "particle_density": "DEM particle density",
            "grain_diameter": "DEM grain diameter",
            "mu_I": mu_I.source or "given",
            "mu_dp": "mu_s used directly as the Drucker-Prager mu (tau_bar/p measured in DEM)",
            "k_dp": "cohesionless grains",
            "friction_angle": "asin(mu_s), plane-strain isochoric matching inverted",
            "wall_friction": wall_note,
            "dilatancy": (material.dilatancy_source if material.phi_max is not None
                          else "no Phi(I) given (the dilatant law is not available)"),
        },
    )


def dem_material_from_params(params, solid_fraction: float, measured_wall_friction: float | None = None,
                             diameter: float | None = None) -> DemMaterial:
    """Build a :class:`DemMaterial` from a DEM parameter object (``dem.params``).

    Reads the attributes by name so that this module does not need to import the DEM package:
    ``radius`` or ``diameter``, ``density``, ``friction`` (particle), ``wall_friction``,
    ``youngs_modulus``, ``poisson_ratio``, ``restitution`` where present.
    """

    def first(*names, default=None):
        for n in names:
            if hasattr(params, n) and getattr(params, n) is not None:
                return getattr(params, n)
        return default

    if diameter is None:
        d = first("diameter", "mean_diameter")
        if d is None:
            r = first("radius", "mean_radius")
            if r is None:
                raise ValueError("DEM parameters carry no diameter or radius; pass diameter=")
            d = 2.0 * float(r)
        diameter = float(d)
    rho_s = first("density", "particle_density")
    if rho_s is None:
        raise ValueError("DEM parameters carry no particle density")
    mu_p = first("friction", "particle_friction", "mu", default=0.0)
    mu_pw = first("wall_friction", "wall_particle_friction", default=mu_p)
    return DemMaterial(
        diameter=float(diameter), particle_density=float(rho_s), solid_fraction=float(solid_fraction),
        particle_friction=float(mu_p), wall_particle_friction=float(mu_pw),
        measured_wall_friction=measured_wall_friction,
        youngs_modulus=first("youngs_modulus", "E"), poisson_ratio=first("poisson_ratio", "nu"),
        restitution=first("restitution", "e"),
    )

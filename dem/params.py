"""DEM parameters: materials, contact-model registry, simulation settings.

Everything here is a frozen, validated dataclass; derived constants (effective moduli, the
Rayleigh time, the Hertz collision time, the per-material-pair coefficient table the numba
kernels read) are computed here once and nowhere else.

Symbols documented here and used in the rest of ``dem``:

* ``E`` Young's modulus [Pa], ``nu`` Poisson ratio [-], ``e`` coefficient of restitution [-],
  ``mu`` sliding friction coefficient [-], ``mu_r`` rolling friction coefficient [m for
  ``zhu_yu`` rolling, dimensionless for the LIGGGHTS ``cdt``/``epsd`` forms, see below],
* ``E*``: 1/E* = (1-nu_i^2)/E_i + (1-nu_j^2)/E_j; ``G*``: 1/G* = 2(2-nu_i)(1+nu_i)/E_i + (same j),
* ``R*`` = R_i R_j/(R_i+R_j), ``m*`` = m_i m_j/(m_i+m_j) (a wall has infinite radius and mass).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

from hopperfem.constants import STANDARD_GRAVITY

# --------------------------------------------------------------------------------------------
# Registries: names at the boundary, small integers inside numba code.
# --------------------------------------------------------------------------------------------

CONTACT_MODELS = {"hertz_mindlin": 0, "zhu_yu": 1}
"""Normal + tangential contact laws (see ``dem.contact``)."""

ROLLING_MODELS = {"off": 0, "cdt": 1, "epsd": 2, "zhu_yu": 3}
"""Rolling resistance: LIGGGHTS ``cdt`` (constant directional torque), ``epsd`` (elastic-plastic
spring-dashpot), ``zhu_yu`` (the seed's Table 1: -min(mu_r|f_ne|, mu_r_hat|w_n|) w_n/|w_n|)."""

HERTZ_MINDLIN = CONTACT_MODELS["hertz_mindlin"]
ZHU_YU = CONTACT_MODELS["zhu_yu"]
ROLL_OFF, ROLL_CDT, ROLL_EPSD, ROLL_ZHU_YU = (ROLLING_MODELS[k] for k in ("off", "cdt", "epsd", "zhu_yu"))


def resolve(name: str, registry: dict, what: str) -> int:
    """Small-integer code of ``name`` in ``registry``; ValueError naming the choices."""
    try:
        return registry[name]
    except KeyError:
        raise ValueError(f"{what} = {name!r} is unknown; choose one of {sorted(registry)}") from None


# Column layout of the per-pair coefficient table (``pair_table[mat_i, mat_j, :]``).
PC_E_STAR, PC_G_STAR, PC_BETA, PC_MU, PC_MU_R, PC_CN, PC_CT, PC_DMAX, PC_MU_R_HAT, PC_ETA_R, PC_GN, PC_GT = range(12)
N_PAIR_COEFFS = 12
# PC_GN, PC_GT: hertz_mindlin damping prefactors -2 sqrt(5/6) beta sqrt(2 E*) and ... sqrt(8 G*), so that
# gamma_n = PC_GN sqrt(a m*), gamma_t = PC_GT sqrt(a m*) (one square root per contact).


def check_range(cls: str, name: str, value, ok: bool, allowed: str, error: type = ValueError) -> None:
    """Raise ``error`` (ValueError) naming ``cls.name``, its value and the allowed range unless ``ok``."""
    if not ok:
        raise error(f"{cls}.{name} = {value!r} is outside the allowed range {allowed}")


def check_number(cls: str, obj, names, integer: bool = False) -> None:
    """ValueError naming ``cls.name`` for each attribute of ``obj`` in ``names`` that is neither
    None nor a real number (an integer if ``integer``; bools and strings are refused), before
    any range check compares it."""
    kinds = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    for name in names:
        v = getattr(obj, name)
        if v is not None and (isinstance(v, (bool, np.bool_)) or not isinstance(v, kinds)):
            raise ValueError(f"{cls}.{name} = {v!r} must be {'an integer' if integer else 'a number'}")


@dataclass(frozen=True)
class Material:
    """A particle (or wall) material.

    Parameters
    ----------
    youngs_modulus (float) - E [Pa], > 0; ``inf`` = a rigid material (walls only: E* and G*
        of a pair then come from the other body alone, see `Material.rigid`)
    poisson_ratio (float) - nu [-], in [0, 0.5)
    particle_density (float) - density of the solid grain material rho_s [kg/m^3], > 0 (not a
        bulk density); may be None for a rigid (wall) material only. ``density=`` is accepted
        as an alias keyword and ``.density`` reads it.
    restitution (float | None) - e [-], in (0, 1]; sets the ``hertz_mindlin`` normal/tangential
        damping (``zhu_yu`` ignores it: it uses normal_damping, see `zhu_yu_normal_damping`).
        None = in each pair take the other body's value (0.5 if both are None)
    friction (float | None) - mu, sliding (Coulomb) coefficient [-], >= 0; None as restitution
    rolling_friction (float) - mu_r >= 0: dimensionless for ``cdt``/``epsd`` (torque
        mu_r R* |F_n|), a length [m] for ``zhu_yu`` rolling (torque mu_r |f_ne|)
    normal_damping (float) - c_n of ``zhu_yu`` [-], >= 0 (0 = elastic, restitution 1)
    tangential_damping (float) - c_t of ``zhu_yu`` [-], >= 0
    rolling_viscous (float) - mu_r_hat of ``zhu_yu`` rolling [N m s], >= 0 (inf = pure mu_r|f_ne|)
    rolling_damping (float) - eta_r of ``epsd`` rolling [-], >= 0 (fraction of critical damping)
    """

    youngs_modulus: float
    poisson_ratio: float
    particle_density: float | None = None
    restitution: float | None = 0.5
    friction: float | None = 0.5
    rolling_friction: float = 0.0
    normal_damping: float = 0.0
    tangential_damping: float = 0.0
    rolling_viscous: float = math.inf
    rolling_damping: float = 0.0

    def __post_init__(self):
        c = "Material"
        check_number(c, self, ("youngs_modulus", "poisson_ratio", "particle_density", "restitution", "friction",
                               "rolling_friction", "normal_damping", "tangential_damping", "rolling_viscous",
                               "rolling_damping"))
        check_range(c, "youngs_modulus", self.youngs_modulus, self.youngs_modulus > 0, "(0, inf] Pa (inf = rigid)")
        if self.particle_density is None and not self.is_rigid:
            raise ValueError("Material.particle_density is required (the grain density [kg/m^3])")
        check_range(c, "poisson_ratio", self.poisson_ratio, 0.0 <= self.poisson_ratio < 0.5, "[0, 0.5)")
        if self.particle_density is not None:
            check_range(c, "particle_density", self.particle_density,
                        self.particle_density > 0 and math.isfinite(self.particle_density), "(0, inf) kg/m^3")
        if self.restitution is not None:
            check_range(c, "restitution", self.restitution, 0.0 < self.restitution <= 1.0, "(0, 1] or None")
        if self.friction is not None:
            check_range(c, "friction", self.friction, self.friction >= 0 and math.isfinite(self.friction), "[0, inf) or None")
        check_range(c, "rolling_friction", self.rolling_friction, self.rolling_friction >= 0 and math.isfinite(self.rolling_friction), "[0, inf)")
        check_range(c, "normal_damping", self.normal_damping, self.normal_damping >= 0 and math.isfinite(self.normal_damping), "[0, inf)")
        check_range(c, "tangential_damping", self.tangential_damping, self.tangential_damping >= 0 and math.isfinite(self.tangential_damping), "[0, inf)")
        check_range(c, "rolling_viscous", self.rolling_viscous, self.rolling_viscous >= 0, "[0, inf]")
        check_range(c, "rolling_damping", self.rolling_damping, self.rolling_damping >= 0 and math.isfinite(self.rolling_damping), "[0, inf)")

    @classmethod
    def rigid(cls, restitution: float | None = None, friction: float | None = None, **kw) -> "Material":
        """A rigid wall material: E = inf, so a contact's E* and G* are the particle's alone
        (E* = E/(1 - nu^2), G* = E/(2(2 - nu)(1 + nu))); restitution and friction None (the
        default) = the particle's own values in each contact, a given value is averaged with the
        particle's; the damping and rolling coefficients are always the particle's (`pair_table`)."""
        return cls(youngs_modulus=math.inf, poisson_ratio=kw.pop("poisson_ratio", 0.0),
                   restitution=restitution, friction=friction, **kw)

    @property
    def is_rigid(self) -> bool:
        """E = inf (a wall material; particles cannot be rigid)."""
        return math.isinf(self.youngs_modulus)

    @property
    def shear_modulus(self) -> float:
        """G = E / (2(1 + nu)) [Pa]."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    def rayleigh_time(self, radius: float) -> float:
        """Rayleigh-wave time t_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766) [s]."""
        return math.pi * radius * math.sqrt(self.particle_density / self.shear_modulus) / (0.1631 * self.poisson_ratio + 0.8766)


# ``density``: the documented alias of ``particle_density``, as a constructor keyword and a
# read-only attribute (kept beside the dataclass fields, so asdict/replace see particle_density only).
_material_init = Material.__init__


def _material_init_with_alias(self, *args, density=None, **kw):
    if density is not None:
        if len(args) >= 3 or kw.get("particle_density") is not None:
            raise ValueError(f"Material: give particle_density or its alias density (= {density!r}), not both")
        kw["particle_density"] = density
    _material_init(self, *args, **kw)


_material_init_with_alias.__doc__ = _material_init.__doc__
Material.__init__ = _material_init_with_alias
Material.density = property(lambda self: self.particle_density, doc="Alias of ``particle_density`` [kg/m^3].")


@dataclass(frozen=True)
class PairProperties:
    """Override the mixed coefficients of one material pair (``None`` = keep the mixed value).

    By default restitution, friction and the damping/rolling coefficients of a pair are the
    arithmetic mean of the two materials' values (identical for like materials); a None
    restitution/friction takes the other body's (`pair_value`), and against a rigid material
    (`Material.rigid`) the damping and rolling coefficients are the deformable body's."""

    material_a: int
    material_b: int
    restitution: float | None = None
    friction: float | None = None
    rolling_friction: float | None = None

    def __post_init__(self):
        c = "PairProperties"
        check_range(c, "material_a", self.material_a, self.material_a >= 0, "[0, n_materials)")
        check_range(c, "material_b", self.material_b, self.material_b >= 0, "[0, n_materials)")
        if self.restitution is not None:
            check_range(c, "restitution", self.restitution, 0.0 < self.restitution <= 1.0, "(0, 1]")
        if self.friction is not None:
            check_range(c, "friction", self.friction, self.friction >= 0, "[0, inf)")
        if self.rolling_friction is not None:
            check_range(c, "rolling_friction", self.rolling_friction, self.rolling_friction >= 0, "[0, inf)")


def effective_youngs_modulus(a: Material, b: Material) -> float:
    """E* with 1/E* = (1-nu_a^2)/E_a + (1-nu_b^2)/E_b [Pa] (= E/(2(1-nu^2)) for like materials)."""
    return 1.0 / ((1 - a.poisson_ratio**2) / a.youngs_modulus + (1 - b.poisson_ratio**2) / b.youngs_modulus)


def effective_shear_modulus(a: Material, b: Material) -> float:
    """G* with 1/G* = 2(2-nu_a)(1+nu_a)/E_a + 2(2-nu_b)(1+nu_b)/E_b [Pa]."""
    return 1.0 / (2 * (2 - a.poisson_ratio) * (1 + a.poisson_ratio) / a.youngs_modulus
                  + 2 * (2 - b.poisson_ratio) * (1 + b.poisson_ratio) / b.youngs_modulus)


def pair_value(a: Material, b: Material, name: str) -> float:
    """The mixed value of ``name`` (restitution, friction, ...) for a pair: the arithmetic mean;
    a None value takes the other body's; both None = the Material default."""
    va, vb = getattr(a, name), getattr(b, name)
    if va is None and vb is None:
        return float(Material.__dataclass_fields__[name].default)
    if va is None or vb is None:
        return float(vb if va is None else va)
    return 0.5 * (va + vb)


def zhu_yu_normal_damping(e: float) -> float:
    """The ``zhu_yu`` normal damping c_n whose dashpot equals the ``hertz_mindlin`` one of
    restitution ``e``: c_n sqrt(8 m* E* a) = -2 sqrt(5/6) beta(e) sqrt(2 E* a m*), so
    c_n = -sqrt(5/6) beta(e) (e = 1: 0; e = 0.5: 0.1967). ``zhu_yu`` reads normal_damping only."""
    check_range("zhu_yu_normal_damping", "e", e, 0.0 < e <= 1.0, "(0, 1]")
    return -math.sqrt(5.0 / 6.0) * restitution_beta(e)


def restitution_beta(e: float) -> float:
    """beta = ln e / sqrt(ln^2 e + pi^2) (<= 0; 0 for e = 1)."""
    if e >= 1.0:
        return 0.0
    le = math.log(e)
    return le / math.sqrt(le * le + math.pi**2)


def hertz_collision(material_a: Material, material_b: Material | None, r_eff: float, m_eff: float,
                    impact_speed: float) -> dict:
    """Elastic Hertz impact (Johnson 1985): peak overlap, peak force, contact duration.

    delta_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5), F_max = 4/3 E* sqrt(R*) delta_max^(3/2),
    t_c = 2 delta_max / v * integral_0^1 ds / sqrt(1 - s^(5/2)) = 2.9432 delta_max / v.
    """
    b = material_b if material_b is not None else material_a
    e_star = effective_youngs_modulus(material_a, b)
    d_max = (15.0 * m_eff * impact_speed**2 / (16.0 * e_star * math.sqrt(r_eff))) ** 0.4
    integral = 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)
    return {
        "overlap": d_max,
        "force": 4.0 / 3.0 * e_star * math.sqrt(r_eff) * d_max**1.5,
        "duration": 2.0 * d_max / impact_speed * integral,
    }


def _damping_prefactors(t):
    c = -2.0 * math.sqrt(5.0 / 6.0) * t[..., PC_BETA]
    t[..., PC_GN] = c * np.sqrt(2.0 * t[..., PC_E_STAR])
    t[..., PC_GT] = c * np.sqrt(8.0 * t[..., PC_G_STAR])


def pair_table(materials: Sequence[Material], pairs: Sequence[PairProperties] = ()) -> np.ndarray:
    """(n_mat, n_mat, N_PAIR_COEFFS) float64 table of per-pair constants for the kernels."""
    n = len(materials)
    if n == 0:
        raise ValueError("materials must contain at least one Material")
    t = np.zeros((n, n, N_PAIR_COEFFS))
    for i, a in enumerate(materials):
        for j, b in enumerate(materials):
            if a.is_rigid and b.is_rigid:
                continue  # two walls never touch: the row stays zero

            def mean(name, a=a, b=b):
                """restitution, friction: pair_value; the damping and rolling coefficients of a
                pair with a rigid body are the deformable body's (a rigid one has none)."""
                if name in ("restitution", "friction"):
                    return pair_value(a, b, name)
                if a.is_rigid or b.is_rigid:
                    return getattr(b if a.is_rigid else a, name)
                return 0.5 * (getattr(a, name) + getattr(b, name))

            # a rigid body's Poisson ratio has no meaning: the deformable one's enters delta_max
            nu = b.poisson_ratio if a.is_rigid else a.poisson_ratio if b.is_rigid else 0.5 * (a.poisson_ratio + b.poisson_ratio)
            t[i, j, PC_E_STAR] = effective_youngs_modulus(a, b)
            t[i, j, PC_G_STAR] = effective_shear_modulus(a, b)
            t[i, j, PC_BETA] = restitution_beta(mean("restitution"))
            t[i, j, PC_MU] = mean("friction")
            t[i, j, PC_MU_R] = mean("rolling_friction")
            t[i, j, PC_CN] = mean("normal_damping")
            t[i, j, PC_CT] = mean("tangential_damping")
            t[i, j, PC_DMAX] = (2.0 - nu) / (2.0 * (1.0 - nu))  # delta_max = mu delta_n * this
            t[i, j, PC_MU_R_HAT] = min(a.rolling_viscous, b.rolling_viscous)
            t[i, j, PC_ETA_R] = mean("rolling_damping")
    _damping_prefactors(t)
    for p in pairs:
        if p.material_a >= n or p.material_b >= n:
            raise ValueError(f"PairProperties({p.material_a}, {p.material_b}) refers to a material "
                             f"index outside [0, {n})")
        for (i, j) in ((p.material_a, p.material_b), (p.material_b, p.material_a)):
            if p.restitution is not None:
                t[i, j, PC_BETA] = restitution_beta(p.restitution)
                _damping_prefactors(t)
            if p.friction is not None:
                t[i, j, PC_MU] = p.friction
            if p.rolling_friction is not None:
                t[i, j, PC_MU_R] = p.rolling_friction
    return t


def refuse_rigid_particles(materials: Sequence[Material], material_index) -> None:
    """ValueError naming the material if a particle uses a rigid (wall-only) material."""
    idx = np.asarray(material_index, dtype=np.int64)
    for m in (np.unique(idx) if idx.size else ()):
        if 0 <= m < len(materials) and materials[m].is_rigid:
            raise ValueError(f"materials[{m}] is rigid (youngs_modulus = inf): a wall material, "
                             "particles cannot use it")


def _vec3(name, value, cls="SimulationParams"):
    arr = tuple(float(v) for v in value)
    if len(arr) != 3:
        raise ValueError(f"{cls}.{name} = {value!r} must have 3 components")
    return arr


@dataclass(frozen=True)
class SimulationParams:
    """Time stepping, domain and model choice of one DEM run.

    Parameters
    ----------
    dt (float | None) - time step [s], > 0; None (the default) = ``rayleigh_fraction`` x the
        smallest particle's Rayleigh time (`rayleigh_time_step`), set when the simulation is
        built. A given dt is checked against that limit then (ValueError above it unless
        ``allow_large_dt``).
    box_lo, box_hi ((3,) float) - domain [m]; periodic extent along periodic axes; a particle
        leaving it along a non-periodic axis is removed and counted as escaped (or discharged,
        if it leaves through the outlet, see ``Discharge``).
    gravity ((3,) float) - [m/s^2]
    periodic ((3,) bool) - periodic axes.
    contact_model (str) - a key of ``CONTACT_MODELS``.
    rolling_model (str) - a key of ``ROLLING_MODELS``.
    skin (float | None) - Verlet skin [m] (> 0); None = 0.25 x largest particle diameter.
        The list is rebuilt when a particle has moved more than skin/2.
    rayleigh_fraction (float) - dt / t_R of the default time step and the largest allowed, in
        (0, 1]; default 0.2 (a Hertz impact of the benchmark glass at 1 m/s lasts about 2 t_R,
        so the default resolves it in about ten steps).
    allow_large_dt (bool) - skip the Rayleigh check (the user takes responsibility).
    n_threads (int) - >= 1. Forces are accumulated in n_threads per-thread buffers; results
        depend on n_threads only (not on scheduling); 1 = single-thread mode.
    sort_every (int) - >= 0: reorder particles in cell order (memory locality) at the first
        list build at least this many steps after the last sort (0 = never). Particle indices
        then change; ``ParticleState.ids`` are stable.
    shear_rate (float) - Lees–Edwards shear rate γ̇ [1/s] (``dem.space``): the periodic images
        across the z faces slide along x at ±γ̇ L_z; 0 = plain periodic boundaries. Nonzero
        needs periodic x and z.
    """

    dt: float | None = None
    box_lo: tuple = (-1.0, -1.0, -1.0)
    box_hi: tuple = (1.0, 1.0, 1.0)
    gravity: tuple = (0.0, 0.0, -STANDARD_GRAVITY)
    periodic: tuple = (False, False, False)
    contact_model: str = "hertz_mindlin"
    rolling_model: str = "off"
    skin: float | None = None
    rayleigh_fraction: float = 0.2
    allow_large_dt: bool = False
    n_threads: int = 1
    sort_every: int = 1000
    shear_rate: float = 0.0

    def __post_init__(self):
        c = "SimulationParams"
        check_number(c, self, ("dt", "skin", "rayleigh_fraction", "shear_rate"))
        check_number(c, self, ("n_threads", "sort_every"), integer=True)
        for name in ("contact_model", "rolling_model"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{c}.{name} = {getattr(self, name)!r} must be a name (a string)")
        if self.dt is not None:
            check_range(c, "dt", self.dt, self.dt > 0 and math.isfinite(self.dt), "(0, inf) s or None")
        object.__setattr__(self, "box_lo", _vec3("box_lo", self.box_lo))
        object.__setattr__(self, "box_hi", _vec3("box_hi", self.box_hi))
        object.__setattr__(self, "gravity", _vec3("gravity", self.gravity))
        per = tuple(bool(p) for p in self.periodic)
        if len(per) != 3:
            raise ValueError(f"{c}.periodic = {self.periodic!r} must have 3 components")
        object.__setattr__(self, "periodic", per)
        for k in range(3):
            if not self.box_hi[k] > self.box_lo[k]:
                raise ValueError(f"{c}.box_hi = {self.box_hi} must exceed box_lo = {self.box_lo} on every axis")
        resolve(self.contact_model, CONTACT_MODELS, f"{c}.contact_model")
        resolve(self.rolling_model, ROLLING_MODELS, f"{c}.rolling_model")
        if self.skin is not None:
            check_range(c, "skin", self.skin, self.skin > 0 and math.isfinite(self.skin), "(0, inf) m")
        check_range(c, "rayleigh_fraction", self.rayleigh_fraction, 0 < self.rayleigh_fraction <= 1, "(0, 1]")
        check_range(c, "n_threads", self.n_threads, int(self.n_threads) == self.n_threads and self.n_threads >= 1, "integer >= 1")
        check_range(c, "sort_every", self.sort_every, int(self.sort_every) == self.sort_every and self.sort_every >= 0, "integer >= 0")
        check_range(c, "shear_rate", self.shear_rate, math.isfinite(self.shear_rate), "finite [1/s]")
        if self.shear_rate != 0.0 and not (per[0] and per[2]):
            raise ValueError(f"{c}.shear_rate = {self.shear_rate!r} (Lees–Edwards) needs periodic x and z; "
                             f"periodic = {per}")

    def with_box(self, box_lo, box_hi) -> "SimulationParams":
        """A copy with a new domain, checking only the box (the rest was checked when self was
        built): what `__post_init__` would give, without its cost, for the barostat of
        `dem.simulation.Simulation.scale_box`, which changes the box every few steps."""
        lo, hi = _vec3("box_lo", box_lo), _vec3("box_hi", box_hi)
        for k in range(3):
            if not hi[k] > lo[k]:
                raise ValueError(f"SimulationParams.box_hi = {hi} must exceed box_lo = {lo} on every axis")
        new = object.__new__(SimulationParams)
        new.__dict__.update(self.__dict__, box_lo=lo, box_hi=hi)
        return new

    @property
    def contact_code(self) -> int:
        return CONTACT_MODELS[self.contact_model]

    @property
    def rolling_code(self) -> int:
        return ROLLING_MODELS[self.rolling_model]

    def rayleigh_time_step(self, materials: Sequence[Material], radius: np.ndarray,
                           material_index: np.ndarray) -> float:
        """``rayleigh_fraction`` x the smallest Rayleigh time over the particles present [s]
        (the default dt and the largest allowed); ValueError without particles."""
        refuse_rigid_particles(materials, material_index)
        t_min = math.inf
        for m, mat in enumerate(materials):
            sel = np.asarray(material_index) == m
            if np.any(sel):
                t_min = min(t_min, mat.rayleigh_time(float(np.min(np.asarray(radius)[sel]))))
        if not math.isfinite(t_min):
            raise ValueError("SimulationParams.dt = None (the Rayleigh default) needs at least one particle; "
                             "give dt [s]")
        return self.rayleigh_fraction * t_min

    def check_time_step(self, materials: Sequence[Material], radius: np.ndarray, material_index: np.ndarray):
        """ValueError if dt > rayleigh_fraction x min Rayleigh time over the particles present,
        or if a particle has a rigid material (walls only)."""
        refuse_rigid_particles(materials, material_index)
        if self.allow_large_dt or len(radius) == 0 or self.dt is None:
            return
        limit = self.rayleigh_time_step(materials, radius, material_index)
        t_min = limit / self.rayleigh_fraction
        if self.dt > limit:
            raise ValueError(f"SimulationParams.dt = {self.dt:g} s is above rayleigh_fraction x Rayleigh time "
                             f"= {self.rayleigh_fraction:g} x {t_min:.4g} s = {limit:.4g} s "
                             "(lower dt, or set allow_large_dt=True)")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Discharge:
    """What happens to particles that leave through the outlet.

    Parameters
    ----------
    mode (str) - "remove": delete them and record the discharged mass vs time;
        "recycle": re-insert them on top of the bed (steady state for averaging).
    outlet_z (float) - [m] a particle whose centre falls below this height has left through
        the outlet (the outlet plane or lower, e.g. the box floor under a hopper).
    recycle_lo, recycle_hi ((2,) float) - [m] x-y rectangle where recycled particles are dropped
        (required for "recycle"); the drop height is just above the highest particle there.
    recycle_radius (float | None) - [m] if set, drop inside the circle of this radius around
        the rectangle centre instead (conical hoppers).
    recycle_z (float | None) - [m] drop height of recycled particle centres. None = fixed at
        the first recycling event to the top of the bed in the drop region then (+ 1.05 R).
    recycle_hold (bool) - hold the bed surface at the drop height: a recycled particle is dropped
        in a layer two diameters thick just above the drop height, moving down at 2.5 times the
        speed of the bed top below it, and nowhere else; when none of the random spots tried
        there is free (the bed reaches the layer), it waits outside the domain and is dropped at
        a later list rebuild, first in, first out (`Simulation.n_waiting`). The number of grains
        in the domain then follows the packing of the flowing bed, and its surface stays at the
        drop height. False = the drop height rises past a full band instead (the count is
        constant).
    seed (int) - random seed of the drop positions.
    """

    mode: str = "remove"
    outlet_z: float = 0.0
    recycle_lo: tuple | None = None
    recycle_hi: tuple | None = None
    recycle_radius: float | None = None
    recycle_z: float | None = None
    recycle_hold: bool = False
    seed: int = 12345

    def __post_init__(self):
        check_number("Discharge", self, ("outlet_z", "recycle_radius", "recycle_z"))
        check_number("Discharge", self, ("seed",), integer=True)
        if self.mode not in ("remove", "recycle"):
            raise ValueError(f"Discharge.mode = {self.mode!r} is unknown; choose 'remove' or 'recycle'")
        if not isinstance(self.recycle_hold, (bool, np.bool_)):
            raise ValueError(f"Discharge.recycle_hold = {self.recycle_hold!r} must be True or False")
        object.__setattr__(self, "recycle_hold", bool(self.recycle_hold))
        if not math.isfinite(self.outlet_z):
            raise ValueError(f"Discharge.outlet_z = {self.outlet_z!r} must be finite")
        if self.mode == "recycle":
            if self.recycle_lo is None or self.recycle_hi is None:
                raise ValueError("Discharge.recycle_lo/recycle_hi are required for mode='recycle'")
            lo, hi = tuple(map(float, self.recycle_lo)), tuple(map(float, self.recycle_hi))
            if len(lo) != 2 or len(hi) != 2 or not (hi[0] > lo[0] and hi[1] > lo[1]):
                raise ValueError(f"Discharge.recycle_lo = {self.recycle_lo}, recycle_hi = {self.recycle_hi} "
                                 "must be 2D corners with hi > lo")
            object.__setattr__(self, "recycle_lo", lo)
            object.__setattr__(self, "recycle_hi", hi)
        if self.recycle_radius is not None:
            check_range("Discharge", "recycle_radius", self.recycle_radius, self.recycle_radius > 0, "(0, inf) m")

"""The validation set: ``python -m hopperfem.validate [--slow] [--only NAME ...] [--out DIR]``
(``--table`` prints the README table of the records, ``--stale`` lists records older than a
change to the code they check).

Each validation is a function registered with :func:`validation` that runs the code through its
public API and returns a :class:`Measurement`: the measured value, the reference value and where
the reference comes from, and the tolerance. The runner times it and writes
``benchmarks/results/validation/<name>.json`` with the commit and date of the run
(:mod:`hopperfem.provenance`), the wall time and pass/fail. The README's validation table is
checked against those files by ``tests/test_validate.py``.

The default run holds the fast validations (seconds each); ``--slow`` adds the long ones. Every
slow validation has a ``<name>_reduced`` twin in the default set (coarser mesh, smaller bin,
fewer frictions or fewer grains, its tolerance stated in its record), so the default test run
(``tests/test_validate.py``) fails when the slow check would; ``tests/test_validation_slow.py``
runs the full ones (``pytest -m slow``). A measurement may carry ``conditions`` that must hold
besides its tolerance (steadiness, no escaped grains, a second fitted constant in its published
range) and ``details`` kept in the record. A slow validation may ``require`` a program (LIGGGHTS):
without it the runner skips it and keeps its record.

The DEM validations run their simulations with ``n_threads = 1`` (a DEM result depends on the
thread count, never on scheduling), whatever the machine's core count.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

from hopperfem.provenance import ROOT, provenance

RESULTS_DIR = ROOT / "benchmarks" / "results" / "validation"


@dataclass(frozen=True)
class Measurement:
    """One validation outcome.

    quantity : what was measured, with its unit · measured, reference : values [that unit]
    source : where the reference comes from (paper, exact solution) · tolerance : allowed
    |measured − reference| / |reference| [-] · conditions : {statement: held} that must all
    hold besides (steadiness, no escapes, a second fitted constant in its published range) ·
    details : further measured values kept in the record (fit intervals, per-run values)
    """

    quantity: str
    measured: float
    reference: float
    source: str
    tolerance: float
    conditions: dict = field(default_factory=dict)
    details: dict = field(default_factory=dict)

    @property
    def relative_error(self) -> float:
        return abs(self.measured - self.reference) / abs(self.reference)

    @property
    def passed(self) -> bool:
        return (math.isfinite(self.measured) and self.relative_error <= self.tolerance
                and all(bool(v) for v in self.conditions.values()))


@dataclass(frozen=True)
class Validation:
    name: str
    function: Callable[[], Measurement]
    slow: bool
    description: str
    reduces: str | None = None  # the slow validation this one is the reduced twin of
    requires: tuple[str, ...] = ()  # executables it needs on PATH (e.g. "liggghts")

    def missing(self) -> list[str]:
        """The required executables not on PATH."""
        import shutil

        return [exe for exe in self.requires if shutil.which(exe) is None]


REGISTRY: dict[str, Validation] = {}


def validation(name: str, slow: bool = False, reduces: str | None = None, requires: tuple[str, ...] = ()):
    """Decorator: register ``function() -> Measurement`` under ``name``; ``reduces`` names the
    slow validation a fast one stands in for in the default run; ``requires`` the executables it
    needs (a slow validation only: the default set runs everywhere)."""

    def register(function):
        if name in REGISTRY:
            raise ValueError(f"validation {name!r} is registered twice")
        if reduces is not None and (slow or reduces not in REGISTRY or not REGISTRY[reduces].slow):
            raise ValueError(f"validation {name!r}: reduces = {reduces!r} must name a registered "
                             f"slow validation and {name!r} must be fast")
        if requires and not slow:
            raise ValueError(f"validation {name!r}: requires = {requires!r} is allowed for a slow "
                             "validation only")
        doc = (function.__doc__ or "").strip().splitlines()
        REGISTRY[name] = Validation(name, function, slow, doc[0] if doc else "", reduces, tuple(requires))
        return function

    return register


# ---------------------------------------------------------------------------------- the set


@validation("plane_poiseuille")
def plane_poiseuille() -> Measurement:
    """Newtonian channel flow driven by gravity along x: centreline speed, P2 on 6 × 4 cells."""
    import numpy as np
    from skfem import MeshTri

    from hopperfem.flow import NoSlip, ParallelFlow, SolverOptions, solve_steady
    from hopperfem.material import Newtonian

    eta, rho, g, h = 0.7, 1200.0, 2.0, 0.05
    mesh = MeshTri.init_tensor(np.linspace(0, 0.2, 7), np.linspace(0, h, 5)).with_defaults()
    conditions = {"bottom": NoSlip(), "top": NoSlip(), "left": ParallelFlow(), "right": ParallelFlow()}
    result = solve_steady(mesh, Newtonian(eta, rho), conditions,
                          SolverOptions(gravity=g, gravity_direction=(1.0, 0.0), epsilon_steps=1))
    ux = result.velocity[result.velocity_basis.nodal_dofs[0]]
    return Measurement("centreline speed [m/s]", float(ux.max()), rho * g * h**2 / (8 * eta),
                       "exact: u(y) = rho g y (h - y) / (2 eta), max rho g h^2 / (8 eta)", 1e-9)


@validation("hagen_poiseuille")
def hagen_poiseuille() -> Measurement:
    """Newtonian pipe flow under gravity in axisymmetric (r, z) coordinates: axis speed."""
    import numpy as np
    from skfem import MeshTri

    from hopperfem.flow import NoSlip, ParallelFlow, SolverOptions, Symmetry, solve_steady
    from hopperfem.material import Newtonian

    eta, rho, g, radius = 0.5, 1000.0, 9.81, 0.02
    mesh = MeshTri.init_tensor(np.linspace(0, radius, 5), np.linspace(0, 0.1, 7)).with_defaults()
    conditions = {"left": Symmetry(), "right": NoSlip(), "bottom": ParallelFlow(), "top": ParallelFlow()}
    result = solve_steady(mesh, Newtonian(eta, rho), conditions,
                          SolverOptions(axisymmetric=True, gravity=g, epsilon_steps=1))
    uz = result.velocity[result.velocity_basis.nodal_dofs[1]]
    return Measurement("axis speed [m/s]", float(np.abs(uz).max()), rho * g * radius**2 / (4 * eta),
                       "exact: u_z(r) = -rho g (R^2 - r^2) / (4 eta)", 1e-9)


@validation("janssen_saturated_wall_pressure")
def janssen_saturated_wall_pressure() -> Measurement:
    """Tall elastic cylindrical bin (D = 0.2 m, H = 3 m), φ_w = 20°: deep wall normal stress."""
    import numpy as np
    from skfem import MeshTri

    from hopperfem.boundaries import AXIS, OUTLET, TOP, WALL
    from hopperfem.conditions import WallContact
    from hopperfem.elastoplastic import ElastoPlasticMaterial
    from hopperfem.static import FillOptions, solve_static

    diameter, height, phi_w, nu, rho, g = 0.2, 3.0, 20.0, 0.3, 1500.0, 9.81
    r = 0.5 * diameter
    mesh = MeshTri.init_tensor(np.linspace(0, r, 5), np.linspace(0, height, 91)).with_boundaries({
        WALL: lambda p: np.isclose(p[0], r), OUTLET: lambda p: np.isclose(p[1], 0.0),
        TOP: lambda p: np.isclose(p[1], height), AXIS: lambda p: np.isclose(p[0], 0.0)})
    material = ElastoPlasticMaterial(10e6, nu, 60.0, bulk_density=rho)  # stays elastic
    result = solve_static(mesh, material, WallContact.from_angle(phi_w), FillOptions(axisymmetric=True))
    wall = result.wall_profile()
    mu_w = math.tan(math.radians(phi_w))
    # Janssen length D / (4 mu_w K) with the at-rest K = nu / (1 - nu) of an elastic column; the
    # saturated wall pressure K sigma_v = rho g D / (4 mu_w) does not depend on K
    length = diameter / (4 * mu_w * nu / (1 - nu))
    deep = (wall.z > 0.15 * height) & (height - wall.z > 4 * length)
    return Measurement("saturated wall normal stress [Pa]", float(wall.normal_stress[deep].mean()),
                       rho * g * diameter / (4 * mu_w),
                       "Janssen (1895): sigma_n -> rho g D / (4 mu_w) deep in a tall bin", 0.01)


@validation("hertz_two_sphere_impact")
def hertz_two_sphere_impact() -> Measurement:
    """Two glass spheres (R = 10 mm) meet head on at 0.5 m/s: contact duration, hertz_mindlin."""
    import numpy as np

    from dem.params import Material, SimulationParams, hertz_collision
    from dem.simulation import Simulation
    from dem.state import ParticleState

    radius, v_rel = 0.01, 0.5
    glass = Material(youngs_modulus=4.8e10, poisson_ratio=0.2, particle_density=2800.0,
                     restitution=1.0, friction=0.0)
    x = np.array([[-radius * 1.0001, 0, 0], [radius * 1.0001, 0, 0]])
    v = np.array([[0.5 * v_rel, 0, 0], [-0.5 * v_rel, 0, 0]])
    state = ParticleState.monodisperse(x, radius, glass.particle_density, v=v)
    m = state.mass[0]
    hertz = hertz_collision(glass, glass, radius / 2, m / 2, v_rel)
    params = SimulationParams(dt=hertz["duration"] / 2000, gravity=(0, 0, 0),
                              box_lo=(-0.1, -0.1, -0.1), box_hi=(0.1, 0.1, 0.1))
    sim = Simulation(state, [glass], params)
    touching_steps, started = 0, False
    for _ in range(20000):
        sim.step()
        overlap = 2 * radius - abs(sim.state.x[1, 0] - sim.state.x[0, 0])
        if overlap > 0:
            started = True
            touching_steps += 1
        elif started:
            break
    return Measurement("contact duration [s]", touching_steps * params.dt, hertz["duration"],
                       "Hertz elastic impact (Johnson 1985, Contact Mechanics §11.4): "
                       "t_c = 2.9432 delta_max / v", 0.02)


# ------------------------------------------- filled bins and hoppers against theory, K from theory


def bin_mesh(width: float, height: float, nx: int, nz: int, axisymmetric: bool):
    """Rectangular bin of ``width`` × ``height`` [m], nx × nz cells: plane x in [-W/2, W/2] (walls
    both sides), axisymmetric r in [0, W/2] (the axis on the left)."""
    import numpy as np
    from skfem import MeshTri

    from hopperfem.boundaries import AXIS, OUTLET, TOP, WALL

    half = width / 2
    x = np.linspace(0.0, half, nx + 1) if axisymmetric else np.linspace(-half, half, nx + 1)
    mesh = MeshTri.init_tensor(x, np.linspace(0.0, height, nz + 1))
    boundaries = {
        WALL: lambda p: np.isclose(np.abs(p[0]), half),
        OUTLET: lambda p: np.isclose(p[1], 0.0),
        TOP: lambda p: np.isclose(p[1], height),
    }
    if axisymmetric:
        boundaries[AXIS] = lambda p: np.isclose(p[0], 0.0)
    return mesh.with_boundaries(boundaries)


def janssen_profile(result, width: float, axisymmetric: bool, n_heights: int = 60):
    """Section-averaged vertical stress and wall normal and shear stress (compression positive)
    of a static bin ``result`` at ``n_heights`` heights: (z, mean vertical, wall normal, wall shear)."""
    import numpy as np

    H = result.mesh.p[1].max()
    z = np.linspace(0.02 * H, 0.995 * H, n_heights)
    half = width / 2
    xs = np.linspace(0.0, half, 41)[:-1] + half / 80 if axisymmetric else np.linspace(
        -half, half, 41)[1:-1]
    X, Z = np.meshgrid(xs, z)
    s_zz = result.sample(result.nodal_stress()[1], X.ravel(), Z.ravel()).reshape(X.shape)
    weights = X if axisymmetric else np.ones_like(X)
    mean_vertical = -(s_zz * weights).sum(axis=1) / weights.sum(axis=1)
    right = result.wall.x > 0
    wall_normal = np.interp(z, result.wall.z[right], result.wall.normal_stress[right])
    wall_shear = np.interp(z, result.wall.z[right], result.wall.shear_stress[right])
    return z, mean_vertical, wall_normal, wall_shear


JANSSEN_BIN = {"width": 0.2, "height": 3.0, "wall_friction_angle_deg": 20.0, "youngs_modulus": 10e6,
               "poisson_ratio": 0.3, "bulk_density": 1500.0, "g": 9.81}
"""The tall bin of :func:`janssen_bin` [m, deg, Pa, -, kg/m^3, m/s^2]."""


def janssen_bin(axisymmetric: bool, friction_angle_deg: float, n_layers: int = 0) -> dict:
    """Fill the tall bin :data:`JANSSEN_BIN` (gravity at once, or ``n_layers`` layers) and compare it
    with Janssen's vertical stress for K from theory: Jaky's 1 - sin(phi) where the bin yields,
    nu / (1 - nu) where it stays elastic (less than 1 % of it plastic). Returns the profiles of
    :func:`janssen_profile` ("z", "vertical", "normal", "shear"), "K", "elastic", "wall_friction",
    "hydraulic_radius", "janssen_vertical" (Janssen's sigma_v at z) and "result"."""
    from coupling_studies.wall_stress_theory import (
        elastic_at_rest_stress_ratio,
        jaky_stress_ratio,
        janssen_vertical_stress,
    )
    from hopperfem.conditions import WallContact
    from hopperfem.elastoplastic import ElastoPlasticMaterial
    from hopperfem.static import FillOptions, solve_static

    b = JANSSEN_BIN
    W, H, phi_w = b["width"], b["height"], b["wall_friction_angle_deg"]
    material = ElastoPlasticMaterial(b["youngs_modulus"], b["poisson_ratio"], friction_angle_deg,
                                     bulk_density=b["bulk_density"])
    mesh = bin_mesh(W, H, 4 if (axisymmetric or n_layers) else 6, 90, axisymmetric)
    result = solve_static(mesh, material, WallContact.from_angle(phi_w),
                          FillOptions(n_layers=n_layers, axisymmetric=axisymmetric))
    z, vertical, normal, shear = janssen_profile(result, W, axisymmetric)
    mu_w = math.tan(math.radians(phi_w))
    elastic = bool(result.plastic_zone().mean() < 0.01)
    K = (elastic_at_rest_stress_ratio(material.poisson_ratio) if elastic
         else jaky_stress_ratio(math.radians(friction_angle_deg)))
    hydraulic_radius = W / 4 if axisymmetric else W / 2  # D/4 or W/2
    return {"z": z, "vertical": vertical, "normal": normal, "shear": shear, "K": K,
            "elastic": elastic, "wall_friction": mu_w, "hydraulic_radius": hydraulic_radius,
            "janssen_vertical": janssen_vertical_stress(H - z, hydraulic_radius, b["bulk_density"],
                                                        mu_w, K, g=b["g"]),
            "result": result}


@validation("janssen_plane_bin_jaky")
def janssen_plane_bin_jaky() -> Measurement:
    """Tall plane bin (W = 0.2 m, H = 3 m), φ = 30° (yields), φ_w = 20°: mean wall normal stress."""
    import numpy as np

    j = janssen_bin(False, 30.0)
    if j["elastic"]:
        return Measurement("mean wall normal stress, z > 0.15 H [Pa]", math.nan, 1.0,
                           "the bin stayed elastic: Jaky's K does not apply", 0.0)
    upper = j["z"] > 0.15 * JANSSEN_BIN["height"]  # away from the glued bottom
    return Measurement("mean wall normal stress, z > 0.15 H [Pa]", float(np.mean(j["normal"][upper])),
                       float(np.mean(j["K"] * j["janssen_vertical"][upper])),
                       "Janssen (1895) with Jaky's K = 1 - sin(phi): K sigma_v(z), mean over z", 0.03)


SLICE_MATERIAL = {"youngs_modulus": 5e6, "poisson_ratio": 0.3, "friction_angle_deg": 30.0,
                  "wall_friction_angle_deg": 20.0, "bulk_density": 1500.0, "g": 9.81}
"""The sand of :func:`hopper_fill_against_slice` [Pa, -, deg, deg, kg/m^3, m/s^2]."""


def filled_hopper_wall_stress(z, geometry):
    """Slice-method wall normal stress [Pa] at heights ``z`` [m] of the ``geometry`` filled with
    :data:`SLICE_MATERIAL`, nothing taken from the FE: Janssen in the bin with Jaky's
    K = 1 - sin(phi), the slice equation in the hopper with the EN 1991-4 filling ratio
    F_f = 1 - b / (1 + tan(alpha) / mu_w) (b = 0.2)."""
    from coupling_studies.wall_stress_theory import filling_stress_ratio, hopper_wall_stress

    s = SLICE_MATERIAL
    mu_w = math.tan(math.radians(s["wall_friction_angle_deg"]))
    alpha = math.radians(geometry.half_angle_deg)
    return hopper_wall_stress(
        z, half_angle=alpha, outlet_width=geometry.outlet_size, bin_width=geometry.bin_size,
        fill_height=geometry.top_height, bulk_density=s["bulk_density"], wall_friction=mu_w,
        friction_angle=math.radians(s["friction_angle_deg"]), axisymmetric=geometry.axisymmetric,
        hopper_stress_ratio=filling_stress_ratio(alpha, mu_w), g=s["g"]).normal


def hopper_fill_against_slice(case_name: str, n_layers: int = 0, cohesion: float = 0.0,
                              wall_friction_angle_deg: float | None = None) -> dict:
    """Fill the case ``case_name`` (wedge30, cone30) with :data:`SLICE_MATERIAL` (``cohesion`` [Pa];
    gravity load steps or ``n_layers`` layers; the wall friction angle of the material unless
    ``wall_friction_angle_deg``) and sample the right hopper wall at 15 heights 0.1–0.8 of the
    transition: "z", "normal", "shear" (FE), "predicted" (:func:`filled_hopper_wall_stress`),
    "result", "material", "geometry"."""
    import numpy as np

    from hopperfem.cases import load_case
    from hopperfem.conditions import WallContact
    from hopperfem.elastoplastic import ElastoPlasticMaterial
    from hopperfem.static import FillOptions, solve_static

    s = SLICE_MATERIAL
    case = load_case(case_name)
    geometry = case.geometry
    material = ElastoPlasticMaterial(s["youngs_modulus"], s["poisson_ratio"], s["friction_angle_deg"],
                                     bulk_density=s["bulk_density"], cohesion=cohesion)
    phi_w = s["wall_friction_angle_deg"] if wall_friction_angle_deg is None else wall_friction_angle_deg
    result = solve_static(case.mesh(), material, WallContact.from_angle(phi_w),
                          FillOptions(n_layers=n_layers, axisymmetric=geometry.axisymmetric),
                          geometry=geometry)
    z = np.linspace(0.1 * geometry.transition_height, 0.8 * geometry.transition_height, 15)
    right = result.wall.x > 0
    return {"z": z, "normal": np.interp(z, result.wall.z[right], result.wall.normal_stress[right]),
            "shear": np.interp(z, result.wall.z[right], result.wall.shear_stress[right]),
            "predicted": filled_hopper_wall_stress(z, geometry), "result": result,
            "material": material, "geometry": geometry}


@validation("hopper_wall_stress_slice_cone30")
def hopper_wall_stress_slice_cone30() -> Measurement:
    """cone30 filled in 6 layers, φ = 30°, φ_w = 20°: mean hopper wall normal stress, 0.1–0.8 z_t."""
    import numpy as np

    h = hopper_fill_against_slice("cone30", n_layers=6)
    return Measurement("mean hopper wall normal stress, 0.1-0.8 z_t [Pa]", float(np.mean(h["normal"])),
                       float(np.mean(h["predicted"])),
                       "Walker (1966) / Motzkus (1974) slice method, Janssen bin above, K from "
                       "theory (Jaky; EN 1991-4 filling F_f)", 0.03)


def cone_outlet_flux(element_size: float, outlet_element_size: float) -> Measurement:
    """Steady μ(I) 30° cone (outlet 20 mm, bin 80 × 40 mm), μ_w = 0.3: the outlet mass flux
    rho_b ∫ 2π r |u_z| dr from the velocity profile against the solver's discharge rate."""
    import numpy as np

    from hopperfem import post
    from hopperfem.flow import solve_hopper
    from hopperfem.geometry import ConicalHopper, MeshOptions
    from hopperfem.material import glass_beads

    geometry = ConicalHopper(half_angle_deg=30.0, outlet_diameter=0.02, bin_diameter=0.08,
                             bin_height=0.04)
    material = glass_beads(3e-3)
    result = solve_hopper(geometry, MeshOptions(element_size=element_size,
                                                outlet_element_size=outlet_element_size),
                          material, wall_friction=0.3)
    r_out = 0.5 * geometry.outlet_diameter
    profile = post.velocity_profile(result, (0.0, 0.0), (r_out * (1 - 1e-9), 0.0), 81)
    r, uz = profile["points"][:, 0], profile["velocity"][:, 1]
    flux = material.bulk_density * np.trapezoid(2 * np.pi * r * -uz, r)
    return Measurement("outlet mass flux [kg/s]", float(flux), float(result.discharge_rate),
                       "mass balance: the solver's outlet discharge rate (boundary integral)", 0.01)


@validation("cone_outlet_mass_balance", slow=True)
def cone_outlet_mass_balance() -> Measurement:
    """Steady μ(I) 30° cone: rho_b ∫ 2π r |u_z| dr over the outlet against the solver's rate."""
    return cone_outlet_flux(0.006, 0.002)


@validation("cone_outlet_mass_balance_reduced", reduces="cone_outlet_mass_balance")
def cone_outlet_mass_balance_reduced() -> Measurement:
    """Reduced twin of cone_outlet_mass_balance: mesh 12/4 mm."""
    return cone_outlet_flux(0.012, 0.004)


# ------------------------------------------------- hopper discharge (full: slow; reduced: default)
# Each slow check has a reduced twin (coarser mesh, smaller bin, looser stated tolerance) in the
# default set, so a regression in the full check also turns the default test run red.


def beverloo_exponent(kind: str, outlets, bin_size: float, bin_height: float, element_size: float,
                      outlet_cells: float) -> tuple[float, list[float]]:
    """Fitted exponent n of W ∝ D^n over ``outlets`` [m] for the 30° wedge ("plane") or cone,
    no-slip walls, glass beads (3 mm); mesh ``element_size`` [m], D / ``outlet_cells`` at the outlet."""
    import numpy as np

    from hopperfem.flow import solve_hopper
    from hopperfem.geometry import ConicalHopper, MeshOptions, WedgeHopper

    rates = []
    for outlet in outlets:
        geometry = (WedgeHopper(30.0, outlet, bin_size, bin_height, 0.012) if kind == "plane"
                    else ConicalHopper(30.0, outlet, bin_size, bin_height))
        options = MeshOptions(element_size=element_size, outlet_element_size=outlet / outlet_cells)
        rates.append(float(solve_hopper(geometry, options).discharge_rate))
    return float(np.polyfit(np.log(outlets), np.log(rates), 1)[0]), rates


BEVERLOO_PLANE = "Beverloo et al. (1961), plane slot form: W ∝ D^(3/2) per unit depth"
BEVERLOO_CONE = "Beverloo et al. (1961): W = C rho_b sqrt(g) (D - k d)^(5/2), exponent 5/2"
FULL_OUTLETS = (0.012, 0.018, 0.027, 0.04)
REDUCED_OUTLETS = (0.008, 0.012, 0.018, 0.027)


@validation("beverloo_exponent_wedge30", slow=True)
def beverloo_exponent_wedge30() -> Measurement:
    """Steady μ(I) 30° wedge, bin 0.2 m, outlets 12–40 mm (D/12 at the outlet): exponent of W(D)."""
    n, _ = beverloo_exponent("plane", FULL_OUTLETS, 0.2, 0.05, 0.008, 12)
    return Measurement("exponent of W ∝ D^n [-]", n, 1.5, BEVERLOO_PLANE, 0.1)


@validation("beverloo_exponent_cone30", slow=True)
def beverloo_exponent_cone30() -> Measurement:
    """Steady μ(I) 30° cone, bin 0.2 m, outlets 12–40 mm (D/12 at the outlet): exponent of W(D)."""
    n, _ = beverloo_exponent("cone", FULL_OUTLETS, 0.2, 0.05, 0.008, 12)
    return Measurement("exponent of W ∝ D^n [-]", n, 2.5, BEVERLOO_CONE, 0.08)


@validation("beverloo_exponent_wedge30_reduced", reduces="beverloo_exponent_wedge30")
def beverloo_exponent_wedge30_reduced() -> Measurement:
    """Reduced twin of beverloo_exponent_wedge30: bin 0.1 m, outlets 8–27 mm, mesh 8 mm, D/4 at the outlet."""
    n, _ = beverloo_exponent("plane", REDUCED_OUTLETS, 0.1, 0.03, 0.008, 4)
    return Measurement("exponent of W ∝ D^n [-]", n, 1.5, BEVERLOO_PLANE, 0.1)


@validation("beverloo_exponent_cone30_reduced", reduces="beverloo_exponent_cone30")
def beverloo_exponent_cone30_reduced() -> Measurement:
    """Reduced twin of beverloo_exponent_cone30: bin 0.1 m, outlets 8–27 mm, mesh 8 mm, D/4 at the outlet."""
    n, _ = beverloo_exponent("cone", REDUCED_OUTLETS, 0.1, 0.03, 0.008, 4)
    return Measurement("exponent of W ∝ D^n [-]", n, 2.5, BEVERLOO_CONE, 0.08)


def richardson_discharge(kind: str, sizes) -> tuple[float, float, list[float]]:
    """Discharge rate of the 30° hopper (outlet 20 mm, bin 80 × 60 mm) on three meshes ``sizes``
    [m] (halving, outlet size / 4): (finest rate, Richardson extrapolation, rates)."""
    import numpy as np

    from hopperfem.flow import solve_hopper
    from hopperfem.geometry import ConicalHopper, MeshOptions, WedgeHopper

    geometry = (WedgeHopper(30.0, 0.02, 0.08, 0.06, 0.012) if kind == "plane"
                else ConicalHopper(30.0, 0.02, 0.08, 0.06))
    rates = [float(solve_hopper(geometry, MeshOptions(element_size=s, outlet_element_size=s / 4))
                   .discharge_rate) for s in sizes]
    w1, w2, w3 = rates
    if not abs(w2 - w3) < abs(w1 - w2):
        return w3, math.nan, rates  # not converging: the measurement fails
    order = math.log(abs(w1 - w2) / abs(w2 - w3)) / math.log(sizes[0] / sizes[1])
    return w3, w3 + (w3 - w2) / ((sizes[1] / sizes[2]) ** order - 1.0), rates


@validation("richardson_discharge_wedge30", slow=True)
def richardson_discharge_wedge30() -> Measurement:
    """Wedge discharge rate on meshes 4/2/1 mm: the finest against the Richardson extrapolation."""
    finest, extrapolated, _ = richardson_discharge("plane", (0.004, 0.002, 0.001))
    return Measurement("discharge rate, finest mesh [kg/(s m)]", finest, extrapolated,
                       "Richardson extrapolation of the three meshes (observed order)", 0.005)


@validation("richardson_discharge_cone30_reduced", reduces="richardson_discharge_wedge30")
def richardson_discharge_cone30_reduced() -> Measurement:
    """Reduced twin of richardson_discharge_wedge30: the cone on meshes 16/8/4 mm."""
    finest, extrapolated, _ = richardson_discharge("cone", (0.016, 0.008, 0.004))
    return Measurement("discharge rate, finest mesh [kg/s]", finest, extrapolated,
                       "Richardson extrapolation of the three meshes (observed order)", 0.05)


def stagnant_wall_fractions(frictions, element_size: float, outlet_element_size: float) -> list[float]:
    """Fraction of the lower half of the 30° wedge's hopper wall (outlet 20 mm, bin 80 × 60 mm)
    sliding slower than 1 % of the maximum speed, for each wall friction coefficient [-]."""
    import numpy as np

    from hopperfem import post
    from hopperfem.boundaries import WALL
    from hopperfem.flow import solve_hopper
    from hopperfem.geometry import MeshOptions, WedgeHopper

    geometry = WedgeHopper(30.0, 0.02, 0.08, 0.06, 0.012)
    fractions = []
    for mu_w in frictions:
        result = solve_hopper(geometry, MeshOptions(element_size=element_size,
                                                    outlet_element_size=outlet_element_size),
                              wall_friction=mu_w)
        speed = post.vertex_fields(result)["speed"]
        wall = np.unique(result.mesh.facets[:, result.mesh.boundaries[WALL]])
        lower = result.mesh.p[1, wall] < 0.5 * geometry.transition_height
        fractions.append(float(np.mean(speed[wall][lower] < 0.01 * speed.max())))
    return fractions


def switch_friction(frictions, fractions, threshold: float = 0.25) -> float:
    """The wall friction where the stagnant fraction first exceeds ``threshold`` (linear
    interpolation between the bracketing frictions); nan if it never does."""
    for (m0, f0), (m1, f1) in zip(zip(frictions, fractions), zip(frictions[1:], fractions[1:])):
        if f0 <= threshold < f1:
            return m0 + (m1 - m0) * (threshold - f0) / (f1 - f0)
    return math.nan


SWITCH_SOURCE = ("claim of docs/flow.md: mass flow at mu_w <= 0.4, funnel flow (stagnant wall) at "
                 "mu_w >= 0.6, i.e. the switch in [0.4, 0.6]; no independent reference")


@validation("mass_funnel_switch_wedge30", slow=True)
def mass_funnel_switch_wedge30() -> Measurement:
    """30° wedge, mesh 3/1 mm, μ_w = 0 … 1: friction where a quarter of the lower hopper wall stalls."""
    frictions = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
    fractions = stagnant_wall_fractions(frictions, 0.003, 0.001)
    return Measurement("wall friction of the mass-to-funnel switch [-]",
                       switch_friction(frictions, fractions), 0.5, SWITCH_SOURCE, 0.2)


@validation("mass_funnel_switch_wedge30_reduced", reduces="mass_funnel_switch_wedge30")
def mass_funnel_switch_wedge30_reduced() -> Measurement:
    """Reduced twin of mass_funnel_switch_wedge30: mesh 15/5 mm, μ_w = 0.4 and 0.6 only."""
    frictions = (0.4, 0.6)
    fractions = stagnant_wall_fractions(frictions, 0.015, 0.005)
    return Measurement("wall friction of the mass-to-funnel switch [-]",
                       switch_friction(frictions, fractions), 0.5, SWITCH_SOURCE, 0.2)


def switch_stress_ratio(element_size: float, n_layers: int, end_time: float) -> tuple[float, float]:
    """Fill the 30° wedge (wedge30 case; φ = 30°, c = 20 Pa, φ_w = 20°, E = 1 MPa) in ``n_layers``,
    open the outlet (η_v = 5 Pa s) and march to ``end_time`` [s]: (peak / filling wall normal
    stress at the transition, time of the peak [s])."""
    import numpy as np

    from hopperfem import transient as tr
    from hopperfem.cases import load_case
    from hopperfem.conditions import WallContact
    from hopperfem.elastoplastic import ElastoPlasticMaterial
    from hopperfem.material import DruckerPrager
    from hopperfem.static import FillOptions, solve_static

    mesh = load_case("wedge30").with_mesh_options(element_size=element_size,
                                                  outlet_element_size=element_size / 3).mesh()
    material = ElastoPlasticMaterial(1e6, 0.3, 30.0, cohesion=20.0, bulk_density=1500.0)
    static = solve_static(mesh, material, WallContact.from_angle(20.0), FillOptions(n_layers=n_layers))
    law = DruckerPrager(friction=material.mu_dp, cohesion=material.k_dp, bulk_density=1500.0,
                        viscous_part=5.0)
    problem, state = tr.from_static(static, law)
    options = tr.TransientOptions(end_time=end_time, initial_time_step=1e-4, max_time_step=1e-2,
                                  steady_window=0.1)
    _, history, _ = tr.march(problem, state, options)
    sig, t = history.column("transition_wall_normal_stress"), history.column("time")
    return float(sig.max() / sig[0]), float(t[np.argmax(sig)])


SWITCH_STRESS_SOURCE = ("recorded value of docs/transient.md (2.03 at 6 mm, 6 layers); the "
                        "Jenike–Johanson switch is qualitative, no independent magnitude")


@validation("switch_stress_peak_wedge30", slow=True)
def switch_stress_peak_wedge30() -> Measurement:
    """wedge30 at 6 mm, 6-layer fill, discharge to 0.4 s: peak / filling transition wall stress."""
    ratio, _ = switch_stress_ratio(0.006, 6, 0.4)
    return Measurement("peak / filling wall normal stress at the transition [-]", ratio, 2.0,
                       SWITCH_STRESS_SOURCE, 0.05)


@validation("switch_stress_peak_wedge30_reduced", reduces="switch_stress_peak_wedge30")
def switch_stress_peak_wedge30_reduced() -> Measurement:
    """Reduced twin of switch_stress_peak_wedge30: 20 mm mesh, 2 layers, discharge to 0.025 s."""
    ratio, _ = switch_stress_ratio(0.02, 2, 0.025)
    return Measurement("peak / filling wall normal stress at the transition [-]", ratio, 2.0,
                       SWITCH_STRESS_SOURCE, 0.2)


# ------------------------------------------------ DEM discharge against Beverloo (full: slow)

BEVERLOO_GLASS = {"youngs_modulus": 5e6, "poisson_ratio": 0.3, "density": 2500.0, "restitution": 0.5,
                  "friction": 0.5}
"""The benchmark glass of the DEM discharge validations (hertz_mindlin, no rolling resistance;
friction grain–grain and grain–wall) [Pa, -, kg/m^3, -, -]."""

BEVERLOO_C, BEVERLOO_K_RANGE = 0.58, (1.0, 2.0)
BEVERLOO_DEM_SOURCE = ("Beverloo, Leniger & van de Velde (1961): C = 0.58; review of Nedderman et al. "
                       "(1982): 0.55 < C < 0.65, 1 < k < 2; condition: k's 95 % interval meets [1, 2]")


def dem_discharge(geometry, n_particles: int, seed: int, *, particle_diameter: float = 0.004,
                  dt: float = 3e-5, transient: float = 0.15, window: float = 0.5,
                  n_threads: int = 1) -> dict:
    """Pour ``n_particles`` glass spheres (:data:`BEVERLOO_GLASS`) into ``geometry`` in settled
    layers, open the plug and discharge with recycling (constant head): the rate [kg/s] over
    ``window`` [s] after ``transient`` [s] ("rate"), the rates of the window's two halves
    ("halves"), the bulk density [kg/m^3] of the settled bin ("bulk_density", `dem.hopper.bulk_density`
    in a slice 2 d clear of walls, transition and surface) and the grains that escaped ("escaped")."""
    import numpy as np

    from dem.hopper import PLUG, bulk_density, dem_hopper, discharge_rate, pour_in_layers
    from dem.params import Material

    glass = Material(**BEVERLOO_GLASS)
    r = 0.5 * particle_diameter
    hop = dem_hopper(geometry, particle_diameter)
    sim = pour_in_layers(hop, glass, dt, np.full(n_particles, r), seed=seed, discharge="recycle",
                         n_threads=n_threads)
    zt, b = geometry.transition_height, 0.5 * geometry.bin_size
    bed_top = float(np.percentile(sim.state.x[:, 2], 95))
    rho_b = bulk_density(sim, zt + 4 * r, max(bed_top - 4 * r, zt + 8 * r), b - 4 * r)
    sim.open_plug(PLUG)
    t0 = sim.time + transient
    sim.run(int(round((transient + window) / dt)))
    record = sim.discharge_record()
    t_mid = t0 + 0.5 * window
    halves = discharge_rate(record, t0, t_mid)[0], discharge_rate(record, t_mid, sim.time)[0]
    return {"outlet": geometry.outlet_size, "rate": float(discharge_rate(record, t0, sim.time)[0]),
            "halves": [float(h) for h in halves], "bulk_density": float(rho_b),
            "bed_top": bed_top, "escaped": int(sim.n_escaped)}


def dem_beverloo(make_geometry, outlets, n_particles: int, *, particle_diameter: float = 0.004,
                 transient: float = 0.15, window: float = 0.5, n_threads: int = 1,
                 steady_tolerance: float = 0.25) -> dict:
    """:func:`dem_discharge` for each outlet size in ``outlets`` [m] (``make_geometry(D)``; seed =
    the outlet's index) and the Beverloo fit W = C rho_b sqrt(g) (D − k d)^(5/2)
    (`coupling_studies.beverloo.fit_beverloo`, rho_b the mean measured bulk density), also with the
    exponent free. Returns "runs", "fit", "free" (fit dicts) and "conditions": no escapes; the
    window's halves agree within ``steady_tolerance`` of the rate (steady; at D/d = 5 counting
    noise alone is ~8 %); rates increasing with D; the fit's k interval meets
    :data:`BEVERLOO_K_RANGE`."""
    import numpy as np

    from coupling_studies.beverloo import fit_beverloo

    runs = [dem_discharge(make_geometry(D), n_particles, k, particle_diameter=particle_diameter,
                          transient=transient, window=window, n_threads=n_threads)
            for k, D in enumerate(outlets)]
    rates = np.array([run["rate"] for run in runs])
    rho_b = float(np.mean([run["bulk_density"] for run in runs]))
    fit = fit_beverloo(outlets, rates, particle_diameter, rho_b, outlet="circular")
    try:
        free = fit_beverloo(outlets, rates, particle_diameter, rho_b, outlet="circular",
                            free_exponent=True).to_dict()
    except (ValueError, RuntimeError) as exc:  # too few points for three parameters
        free = {"error": str(exc)}
    k_lo, k_hi = BEVERLOO_K_RANGE
    conditions = {
        "no grain escaped": all(run["escaped"] == 0 for run in runs),
        f"steady: the window's halves agree within {steady_tolerance:g} of the rate":
            all(abs(h1 - h0) < steady_tolerance * run["rate"] for run in runs for h0, h1 in [run["halves"]]),
        "rates increase with D": bool(np.all(np.diff(rates) > 0)),
        f"k's 95 % interval meets [{k_lo:g}, {k_hi:g}]": bool(fit.k_ci[1] >= k_lo and fit.k_ci[0] <= k_hi),
    }
    return {"runs": runs, "fit": fit.to_dict(), "free": free, "conditions": conditions}


def beverloo_measurement(result: dict, tolerance: float) -> Measurement:
    """The fitted Beverloo C of :func:`dem_beverloo` against Beverloo's 0.58, with its k and the
    conditions in the record."""
    fit = result["fit"]
    details = {"k": fit["k"], "k_ci": fit["k_ci"], "C_ci": fit["C_ci"],
               "free_exponent": result["free"].get("exponent"),
               "free_exponent_ci": result["free"].get("exponent_ci"),
               "bulk_density": fit["bulk_density"], "runs": result["runs"]}
    return Measurement("Beverloo C, n = 5/2 [-]", fit["C"], BEVERLOO_C, BEVERLOO_DEM_SOURCE,
                       tolerance, conditions=result["conditions"], details=details)


BEVERLOO_DEM_OUTLETS = (0.020, 0.024, 0.028, 0.032, 0.036, 0.040)  # D/d = 5 ... 10 for d = 4 mm
"""The outlets of both DEM Beverloo validations (cone and flat silo): six sizes over D/d = 5-10,
the span that separates C from k in the fit (four over D/d = 5-8 leave them correlated at 0.99)."""


@validation("dem_beverloo_cone30", slow=True)
def dem_beverloo_cone30() -> Measurement:
    """DEM 30° cone, bin 80 × 70 mm, 5000 spheres d = 4 mm, D = 20–40 mm, 0.5 s windows: Beverloo C."""
    from hopperfem.geometry import ConicalHopper

    result = dem_beverloo(lambda D: ConicalHopper(30.0, D, 0.08, 0.07), BEVERLOO_DEM_OUTLETS, 5000)
    return beverloo_measurement(result, 0.12)


@validation("dem_beverloo_flat_silo", slow=True)
def dem_beverloo_flat_silo() -> Measurement:
    """DEM flat-bottomed silo, bin 80 × 70 mm, 5000 spheres d = 4 mm, D = 20–40 mm, 0.5 s windows: Beverloo C."""
    from hopperfem.geometry import ConicalHopper

    result = dem_beverloo(lambda D: ConicalHopper.flat_silo(D, 0.08, 0.07), BEVERLOO_DEM_OUTLETS, 5000)
    return beverloo_measurement(result, 0.12)


def beverloo_band_measurement(geometry, n_particles: int, *, transient: float = 0.08,
                              window: float = 0.2, tolerance: float = 0.35) -> Measurement:
    """One DEM discharge (:func:`dem_discharge`, seed 0) against Beverloo's rate with the central
    published constants C = 0.58, k = 1.5; conditions: no escapes, steady halves (25 %)."""
    from coupling_studies.beverloo import beverloo_rate

    run = dem_discharge(geometry, n_particles, 0, transient=transient, window=window)
    d = 0.004
    h0, h1 = run["halves"]
    return Measurement(
        "discharge rate [kg/s]", run["rate"],
        float(beverloo_rate(geometry.outlet_size, BEVERLOO_C, 1.5, d, run["bulk_density"])),
        "Beverloo et al. (1961) with C = 0.58, k = 1.5 and the measured rho_b; the published "
        "ranges C 0.55-0.65, k 1-2 span -29 % ... +46 % about it at D/d = 6", tolerance,
        conditions={"no grain escaped": run["escaped"] == 0,
                    "steady: the window's halves agree within 0.25 of the rate":
                        abs(h1 - h0) < 0.25 * run["rate"]},
        details={"run": run})


@validation("dem_beverloo_cone30_reduced", reduces="dem_beverloo_cone30")
def dem_beverloo_cone30_reduced() -> Measurement:
    """Reduced twin of dem_beverloo_cone30: one outlet D = 24 mm (D/d = 6), bin 48 × 40 mm, 1000 spheres, 0.2 s window."""
    from hopperfem.geometry import ConicalHopper

    return beverloo_band_measurement(ConicalHopper(30.0, 0.024, 0.048, 0.04), 1000)


@validation("dem_beverloo_flat_silo_reduced", reduces="dem_beverloo_flat_silo")
def dem_beverloo_flat_silo_reduced() -> Measurement:
    """Reduced twin of dem_beverloo_flat_silo: one outlet D = 24 mm (D/d = 6), bin 48 × 40 mm, 1000 spheres, 0.2 s window."""
    from hopperfem.geometry import ConicalHopper

    return beverloo_band_measurement(ConicalHopper.flat_silo(0.024, 0.048, 0.04), 1000)


# ------------------------------------- coarse-grained stress of a settled DEM column (full: slow)


LOADED_SCRIPTS: set[Path] = set()
"""The checkout scripts :func:`load_script` has loaded in this process (part of a record's code)."""


def load_script(relative_path: str):
    """A script of the checkout (``benchmarks/…``, ``tests/data/…``) as a module, for its public
    functions."""
    import importlib.util

    path = ROOT / relative_path
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    LOADED_SCRIPTS.add(path.resolve())
    return module


def settled_column_generator():
    """`tests/data/make_averaging_settled_column.settled_column` (the generator of the stored
    column, loaded from the checkout): ``settled_column(n, settle_time, seed) -> (snapshot, info)``."""
    return load_script("tests/data/make_averaging_settled_column.py").settled_column


def column_stress_balance(snapshot, diameter: float, g: float = 9.81, nx: int = 16) -> dict:
    """Laterally averaged coarse-grained σ_zz (`dem.averaging.coarse_grain`, plane (x, z) fields,
    Gaussian kernel of width one ``diameter``) of a settled column periodic in x and y, at heights
    3 d above the floor to 4 d below the top grain, and the weight per unit area of the grains
    whose centres lie above each height, g Σ m_i [z_i > z] / A, counted from the particles:
    "z", "sigma_zz", "weight_above" [m, Pa, Pa]."""
    import numpy as np

    from dem.averaging import Kernel, coarse_grain

    L = snapshot.box_hi[0] - snapshot.box_lo[0]
    area = L * (snapshot.box_hi[1] - snapshot.box_lo[1])
    top = float(snapshot.x[:, 2].max())
    zs = np.arange(3 * diameter, top - 4 * diameter, diameter / 4)
    xs = snapshot.box_lo[0] + (np.arange(nx) + 0.5) * L / nx
    points = np.array([[x, z] for z in zs for x in xs])
    r = coarse_grain(snapshot, points, "plane", Kernel("gaussian", diameter), fields=("stress",))
    sigma_zz = r.fields["stress"][:, 2, 2].reshape(len(zs), nx).mean(axis=1)
    weight = np.array([g * snapshot.mass[snapshot.x[:, 2] > z].sum() / area for z in zs])
    return {"z": zs, "sigma_zz": sigma_zz, "weight_above": weight}


COLUMN_SOURCE = ("static force balance on the grains above each plane (periodic column on a "
                 "frictionless floor: the contacts across the plane carry their weight), "
                 "g sum m_i [z_i > z] / A from the particle positions")


def column_measurement(n: int, settle_time: float, seed: int, tolerance: float,
                       lateral_d: float = 8.0) -> Measurement:
    """Re-make the settled column of tests/data/averaging_settled_column.npz with the current DEM
    (``n`` spheres d = 2 mm, ``settle_time`` [s], ``lateral_d`` × ``lateral_d`` diameters) and compare its bulk coarse-grained σ_zz with the
    weight of the grains above (:func:`column_stress_balance`), both averaged over the bulk
    heights; conditions: quasi-static (kinetic energy < 1e-5 M g d), every height within
    2 × tolerance."""
    import numpy as np

    snapshot, info = settled_column_generator()(n=n, settle_time=settle_time, seed=seed,
                                                  lateral_d=lateral_d, progress=False)
    b = column_stress_balance(snapshot, info["diameter"])
    worst = float(np.max(np.abs(b["sigma_zz"] - b["weight_above"]) / b["weight_above"]))
    return Measurement(
        "bulk sigma_zz, mean over 3 d < z < top - 4 d [Pa]", float(np.mean(b["sigma_zz"])),
        float(np.mean(b["weight_above"])), COLUMN_SOURCE, tolerance,
        conditions={"quasi-static: kinetic energy < 1e-5 M g d":
                        info["kinetic_energy"] < 1e-5 * info["potential_scale"],
                    f"every height within {2 * tolerance:g} of the weight above": worst <= 2 * tolerance},
        details={"worst_relative_error": worst, "n_heights": int(len(b["z"])),
                 "kinetic_energy": info["kinetic_energy"], "potential_scale": info["potential_scale"]})


@validation("dem_column_stress_balance", slow=True)
def dem_column_stress_balance() -> Measurement:
    """Settled DEM column, 800 spheres d = 2 mm, 8 d × 8 d periodic, 0.6 s: bulk σ_zz against the weight above."""
    return column_measurement(800, 0.6, 1, 0.01)


@validation("dem_column_stress_balance_reduced", reduces="dem_column_stress_balance")
def dem_column_stress_balance_reduced() -> Measurement:
    """Reduced twin of dem_column_stress_balance: 300 spheres, 5 d × 5 d, 0.4 s settling."""
    return column_measurement(300, 0.4, 3, 0.02, lateral_d=5.0)


# ------------------------------- the project's DEM against LIGGGHTS 3.8 (full: slow, needs liggghts)


@validation("liggghts_crosscheck_cone30", slow=True, requires=("liggghts",))
def liggghts_crosscheck_cone30() -> Measurement:
    """cone30, 4459 spheres d = 3 mm, removal, serial: the project's DEM rate against LIGGGHTS 3.8's."""
    import tempfile

    from dem.liggghts.crosscheck import cross_check

    case, options = load_script("benchmarks/liggghts_crosscheck.py").crosscheck_options()
    with tempfile.TemporaryDirectory(prefix="liggghts_crosscheck_") as scratch:
        res = cross_check(case.geometry, options, scratch)
    rate, density = res["rate_difference"], res["bulk_density_difference"]
    return Measurement(
        "discharge rate, project DEM [kg/s]", res["project"]["rate"], res["liggghts"]["rate"],
        "LIGGGHTS 3.8 on the exported deck (same geometry, grains, hertz tangential history, dt); "
        "tolerance 0.05: 2 combined batch-means errors were 4.1 % in benchmarks/results/"
        "liggghts_crosscheck.json", 0.05,
        conditions={"rate difference < 2 combined standard errors": rate["in_sigmas"] < 2.0,
                    "bulk density difference < 2 combined standard errors": density["in_sigmas"] < 2.0,
                    "no grain escaped (project)": res["project"]["n_escaped"] == 0},
        details={"rate_difference": rate, "bulk_density_difference": density,
                 "project": {k: res["project"][k] for k in ("rate", "rate_error", "bulk_density",
                                                             "bulk_density_error", "cpu_per_particle_step")},
                 "liggghts": {k: res["liggghts"][k] for k in ("rate", "rate_error", "bulk_density",
                                                              "bulk_density_error", "cpu_per_particle_step")},
                 "n_particles": res["n_particles"], "dt": res["dt"]})


LIGGGHTS_COLUMN = ROOT / "tests" / "data" / "liggghts_column"
"""A settled column run by LIGGGHTS 3.8 (column.in there: 800 spheres d = 2 mm, 8 d × 8 d periodic,
frictionless mesh floor, 0.5 s), the final frame dumped."""


def column_height_and_coordination(snapshot) -> tuple[float, float]:
    """Mean centre height [m] and mean contacts per grain [-] of a settled column snapshot."""
    return float(snapshot.x[:, 2].mean()), 2.0 * len(snapshot.pair_i) / snapshot.n_particles


@validation("liggghts_settled_column_reduced", reduces="liggghts_crosscheck_cone30")
def liggghts_settled_column_reduced() -> Measurement:
    """Reduced twin of liggghts_crosscheck_cone30: the recorded LIGGGHTS column re-made by the project's DEM (800 spheres, 0.5 s): mean grain height."""
    from dem.averaging.liggghts import read_liggghts

    c = LIGGGHTS_COLUMN
    (theirs,) = read_liggghts(c / "atoms.dump.gz", c / "pairs.dump.gz", c / "walls.dump.gz",
                              pair_keywords=("pos", "vel", "id", "force", "contactPoint"),
                              wall_keywords=("pos", "vel", "id", "force"), timestep_size=2e-5)
    ours, info = settled_column_generator()(n=800, settle_time=0.5, seed=1, progress=False)
    z_ours, contacts_ours = column_height_and_coordination(ours)
    z_theirs, contacts_theirs = column_height_and_coordination(theirs)
    return Measurement(
        "mean grain centre height of the settled column [m]", z_ours, z_theirs,
        "LIGGGHTS 3.8 run of the same column (tests/data/liggghts_column/column.in; its own random "
        "insertion): tolerance 0.02, about the packing-to-packing spread of 800 grains", 0.02,
        conditions={"contacts per grain within 10 % of LIGGGHTS'": abs(contacts_ours / contacts_theirs - 1) < 0.1,
                    "quasi-static: kinetic energy < 1e-5 M g d":
                        info["kinetic_energy"] < 1e-5 * info["potential_scale"]},
        details={"contacts_per_grain": contacts_ours, "contacts_per_grain_liggghts": contacts_theirs})


# --------------------------------------------------- the DEM rheometer against μ(I) (full: slow)

RHEOMETER_SOURCE = ("mu(I) of glass beads, Jop, Forterre & Pouliquen (2006) constants "
                    "(hopperfem.material.GLASS_BEADS), the dense-flow law compiled by GDR MiDi (2004); "
                    "DEM frictional spheres (friction 0.5) are not glass beads: tolerance {tol:g}")


def rheometer_measurement(points, tolerance: float) -> Measurement:
    """The first `dem.rheometer.RheometerPoint` of ``points``: its coarse-grained μ against the
    glass-bead μ(I) at the measured I; conditions: steady, the measured pressure within 25 % of
    the imposed one."""
    from hopperfem.material import GLASS_BEADS

    point = points[0]
    return Measurement(
        "DEM rheometer friction mu = tau/p at I = 0.1 [-]", float(point.mu),
        float(GLASS_BEADS.mu(point.I)), RHEOMETER_SOURCE.format(tol=tolerance), tolerance,
        conditions={"steady (dem.rheometer's criterion)": bool(point.steady),
                    "measured I within 10 % of the target": abs(point.I / point.target_I - 1) < 0.1},
        details={k: v for k, v in point.to_dict().items() if isinstance(v, (int, float, bool))})


@validation("dem_rheometer_mu_I01", slow=True)
def dem_rheometer_mu_I01() -> Measurement:
    """DEM Lees–Edwards rheometer, default cell (400 spheres) and protocol, P = 400 Pa, I = 0.1: μ."""
    from dem.rheometer import ShearCell, flow_curve

    return rheometer_measurement(flow_curve([0.1], 400.0, ShearCell()), 0.15)


@validation("dem_rheometer_mu_I01_reduced", reduces="dem_rheometer_mu_I01")
def dem_rheometer_mu_I01_reduced() -> Measurement:
    """Reduced twin of dem_rheometer_mu_I01: 200 spheres in 5 × 3.5 d, short settling and window."""
    from dem.rheometer import RheometerCell, ShearCell, ShearProtocol

    protocol = ShearProtocol(settle_strain=0.2, settle_inertial_times=30.0, compress_inertial_times=120.0,
                             window_strain=0.3, window_inertial_times=15.0, barostat_time=15.0,
                             n_snapshots=6, n_batches=3)
    cell = RheometerCell(ShearCell(length_x=5.0, length_y=3.5, n_particles=200), 400.0, protocol)
    return rheometer_measurement([cell.measure(0.1)], 0.25)


# ---------------------------------------------------------------------------------- runner


def select(names: list[str] | None = None, slow: bool = False) -> list[Validation]:
    """The validations to run: ``names`` (any speed), else the fast ones (+ slow with ``slow``)."""
    if names:
        unknown = sorted(set(names) - set(REGISTRY))
        if unknown:
            raise ValueError(f"--only {unknown} unknown; registered: {sorted(REGISTRY)}")
        return [REGISTRY[n] for n in names]
    return [v for v in REGISTRY.values() if slow or not v.slow]


def run(entry: Validation, out_dir: str | Path = RESULTS_DIR) -> dict:
    """Run one validation and write ``<out_dir>/<name>.json``; returns the record."""
    if entry.missing():
        raise RuntimeError(f"validation {entry.name!r} needs {entry.missing()} on PATH")
    record = {"name": entry.name, "description": entry.description, "slow": entry.slow,
              "provenance": provenance()}
    start = time.perf_counter()
    m = entry.function()
    record["code"] = code_fingerprint()
    record.update(asdict(m), measured=float(m.measured), reference=float(m.reference),
                  relative_error=float(m.relative_error), passed=bool(m.passed),
                  wall_time_s=time.perf_counter() - start)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{entry.name}.json").write_text(json.dumps(record, indent=1, default=float) + "\n")
    return record


def source_label(source: str) -> str:
    """The part of a record's source before its first colon outside parentheses (the table's
    short form)."""
    depth = 0
    for i, ch in enumerate(source):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if ch == ":" and depth == 0:
            return source[:i]
    return source


def table_rows(out_dir: str | Path = RESULTS_DIR) -> list[str]:
    """The README's validation table rows, one per recorded ``<name>.json``, sorted by name."""
    rows = []
    for path in sorted(Path(out_dir).glob("*.json")):
        r = json.loads(path.read_text())
        commit = (r["provenance"]["commit"] or "unknown")[:7]
        rows.append(f"| `{r['name']}` | {r['quantity']} | {r['measured']:.6g} | {r['reference']:.6g} "
                    f"({source_label(r['source'])}) | {r['tolerance']:g} | "
                    f"{'PASS' if r['passed'] else 'FAIL'} ({commit}, {r['provenance']['date'][:10]}) |")
    return rows


CHECKED_CODE = ("hopperfem", "dem", "coupling_studies")
"""The packages whose changes can move a recorded validation (``stale_records``)."""


def file_sha(path: Path) -> str:
    """sha256 of a file's bytes (hex), or ``"missing"``."""
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "missing"


def code_fingerprint(root: str | Path = ROOT) -> dict[str, str]:
    """The checkout's source files this process has run so far -> their sha256: every imported
    module of :data:`CHECKED_CODE` and every script :func:`load_script` loaded. Recorded with a
    validation (``"code"``) as the code that made it; it may hold files an earlier validation of
    the same process imported (it errs towards listing too much, never too little, except for code
    run in child processes, which the validations do not use)."""
    root = Path(root).resolve()
    packages = tuple(root / name for name in CHECKED_CODE)
    files = set(LOADED_SCRIPTS)
    for module in list(sys.modules.values()):
        name = getattr(module, "__file__", None)
        if name and name.endswith(".py"):
            path = Path(name).resolve()
            if any(path.is_relative_to(pkg) for pkg in packages):
                files.add(path)
    return {str(p.relative_to(root)): file_sha(p) for p in sorted(files) if p.is_relative_to(root)}


def stale_records(out_dir: str | Path = RESULTS_DIR, root: str | Path = ROOT) -> dict[str, list[str]]:
    """Records older than a change to the code they check: name -> what changed since.

    A record with a ``"code"`` fingerprint (:func:`code_fingerprint`) is stale when one of its
    files differs from the checkout now (listed as ``changed <path>``); an older record without
    one is stale when a commit since its own touches :data:`CHECKED_CODE` (the commits' short
    hashes; a record of a dirty tree counts from its base commit; one whose commit git does not
    know is listed with ``["unknown commit"]``)."""
    import subprocess

    stale = {}
    for path in sorted(Path(out_dir).glob("*.json")):
        record = json.loads(path.read_text())
        if "code" in record:
            changed = [f"changed {rel}" for rel, sha in record["code"].items()
                       if file_sha(Path(root) / rel) != sha]
            if changed:
                stale[record["name"]] = changed
            continue
        commit = str(record["provenance"]["commit"] or "").split("-")[0].split("+")[0]
        result = subprocess.run(["git", "log", "--format=%h", f"{commit}..HEAD", "--", *CHECKED_CODE],
                                cwd=root, capture_output=True, text=True)
        if result.returncode != 0:
            stale[record["name"]] = ["unknown commit"]
        elif result.stdout.split():
            stale[record["name"]] = result.stdout.split()
    return stale


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hopperfem.validate", description=__doc__.splitlines()[0])
    parser.add_argument("--slow", action="store_true", help="include the slow validations")
    parser.add_argument("--only", nargs="+", metavar="NAME", help=f"run these only: {sorted(REGISTRY)}")
    parser.add_argument("--out", default=str(RESULTS_DIR), help="output folder (default %(default)s)")
    parser.add_argument("--table", action="store_true",
                        help="print the README table rows of the recorded results and exit")
    parser.add_argument("--stale", action="store_true",
                        help="list the records older than a change to the code they check and exit")
    args = parser.parse_args(argv)
    if args.stale:
        stale = stale_records(args.out)
        for name, commits in stale.items():
            print(f"{name}: {len(commits)} change(s) since its record: {' '.join(commits[:8])}")
        return 1 if stale else 0
    if args.table:
        print("\n".join(table_rows(args.out)))
        return 0
    try:
        chosen = select(args.only, args.slow)
    except ValueError as exc:
        print(f"python -m hopperfem.validate: error: {exc}", file=sys.stderr)
        return 2
    failed = 0
    for entry in chosen:
        if entry.missing():
            print(f"SKIP {entry.name}: needs {' '.join(entry.missing())} on PATH (its record is kept)")
            continue
        r = run(entry, args.out)
        failed += not r["passed"]
        print(f"{'PASS' if r['passed'] else 'FAIL'} {entry.name}: {r['quantity']} {r['measured']:.6g} vs "
              f"{r['reference']:.6g} (rel. error {r['relative_error']:.2e}, tolerance {r['tolerance']:g}), "
              f"{r['wall_time_s']:.1f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

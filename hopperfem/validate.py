"""The validation set: ``python -m hopperfem.validate [--slow] [--only NAME ...] [--out DIR]``.

Each validation is a function registered with :func:`validation` that runs the code through its
public API and returns a :class:`Measurement`: the measured value, the reference value and where
the reference comes from, and the tolerance. The runner times it and writes
``benchmarks/results/validation/<name>.json`` with the commit and date of the run
(:mod:`hopperfem.provenance`), the wall time and pass/fail. The README's validation table is
checked against those files by ``tests/test_validate.py``.

The default run holds the fast validations (seconds each); ``--slow`` adds the long ones.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from hopperfem.provenance import ROOT, provenance

RESULTS_DIR = ROOT / "benchmarks" / "results" / "validation"


@dataclass(frozen=True)
class Measurement:
    """One validation outcome.

    quantity : what was measured, with its unit · measured, reference : values [that unit]
    source : where the reference comes from (paper, exact solution) · tolerance : allowed
    |measured − reference| / |reference| [-]
    """

    quantity: str
    measured: float
    reference: float
    source: str
    tolerance: float

    @property
    def relative_error(self) -> float:
        return abs(self.measured - self.reference) / abs(self.reference)

    @property
    def passed(self) -> bool:
        return math.isfinite(self.measured) and self.relative_error <= self.tolerance


@dataclass(frozen=True)
class Validation:
    name: str
    function: Callable[[], Measurement]
    slow: bool
    description: str


REGISTRY: dict[str, Validation] = {}


def validation(name: str, slow: bool = False):
    """Decorator: register ``function() -> Measurement`` under ``name``."""

    def register(function):
        if name in REGISTRY:
            raise ValueError(f"validation {name!r} is registered twice")
        doc = (function.__doc__ or "").strip().splitlines()
        REGISTRY[name] = Validation(name, function, slow, doc[0] if doc else "")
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


@validation("cone_outlet_mass_balance", slow=True)
def cone_outlet_mass_balance() -> Measurement:
    """Steady μ(I) 30° cone: rho_b ∫ 2π r |u_z| dr over the outlet against the solver's rate."""
    import numpy as np

    from hopperfem import post
    from hopperfem.flow import solve_hopper
    from hopperfem.geometry import ConicalHopper, MeshOptions
    from hopperfem.material import glass_beads

    geometry = ConicalHopper(half_angle_deg=30.0, outlet_diameter=0.02, bin_diameter=0.08,
                             bin_height=0.04)
    material = glass_beads(3e-3)
    result = solve_hopper(geometry, MeshOptions(element_size=0.006, outlet_element_size=0.002),
                          material, wall_friction=0.3)
    r_out = 0.5 * geometry.outlet_diameter
    profile = post.velocity_profile(result, (0.0, 0.0), (r_out * (1 - 1e-9), 0.0), 81)
    r, uz = profile["points"][:, 0], profile["velocity"][:, 1]
    flux = material.bulk_density * np.trapezoid(2 * np.pi * r * -uz, r)
    return Measurement("outlet mass flux [kg/s]", float(flux), float(result.discharge_rate),
                       "mass balance: the solver's outlet discharge rate (boundary integral)", 0.01)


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
    record = {"name": entry.name, "description": entry.description, "slow": entry.slow,
              "provenance": provenance()}
    start = time.perf_counter()
    m = entry.function()
    record.update(asdict(m), measured=float(m.measured), reference=float(m.reference),
                  relative_error=float(m.relative_error), passed=bool(m.passed),
                  wall_time_s=time.perf_counter() - start)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{entry.name}.json").write_text(json.dumps(record, indent=1) + "\n")
    return record


def table_rows(out_dir: str | Path = RESULTS_DIR) -> list[str]:
    """The README's validation table rows, one per recorded ``<name>.json``, sorted by name."""
    rows = []
    for path in sorted(Path(out_dir).glob("*.json")):
        r = json.loads(path.read_text())
        commit = (r["provenance"]["commit"] or "unknown")[:7]
        rows.append(f"| `{r['name']}` | {r['quantity']} | {r['measured']:.6g} | {r['reference']:.6g} "
                    f"({r['source'].split(':')[0]}) | {r['tolerance']:g} | "
                    f"{'PASS' if r['passed'] else 'FAIL'} ({commit}, {r['provenance']['date'][:10]}) |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hopperfem.validate", description=__doc__.splitlines()[0])
    parser.add_argument("--slow", action="store_true", help="include the slow validations")
    parser.add_argument("--only", nargs="+", metavar="NAME", help=f"run these only: {sorted(REGISTRY)}")
    parser.add_argument("--out", default=str(RESULTS_DIR), help="output folder (default %(default)s)")
    parser.add_argument("--table", action="store_true",
                        help="print the README table rows of the recorded results and exit")
    args = parser.parse_args(argv)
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
        r = run(entry, args.out)
        failed += not r["passed"]
        print(f"{'PASS' if r['passed'] else 'FAIL'} {entry.name}: {r['quantity']} {r['measured']:.6g} vs "
              f"{r['reference']:.6g} (rel. error {r['relative_error']:.2e}, tolerance {r['tolerance']:g}), "
              f"{r['wall_time_s']:.1f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

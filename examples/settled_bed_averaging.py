"""A settled DEM bed averaged onto a line of points: σ_zz(z) against the weight above.

About 300 glass spheres (d = 2 mm) are poured by random sequential addition into a box periodic
in x and y (L = 6 d) over a frictionless floor, settled under gravity with ``dem.Simulation``,
and coarse-grained with a Gaussian kernel (width d) onto a vertical line of heights. Each height
is averaged over a row of points across the periodic cell (``coordinates="plane"`` already
averages over y), so the profile is the laterally averaged bed. In a static bed on a
frictionless floor the vertical stress is the weight of the grains above:
σ_zz(z) = ρ_b g (H − z) with ρ_b the bulk density and H = M / (ρ_b L²).

    python examples/settled_bed_averaging.py        # ~20 s on one core once numba has compiled
"""

from __future__ import annotations

import numpy as np

from dem.averaging import Kernel, coarse_grain
from dem.insertion import Box, random_packing
from dem.params import Material, PairProperties, SimulationParams
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import Plane, WallSet
from hopperfem.constants import STANDARD_GRAVITY

DIAMETER = 0.002        # [m]
PARTICLE_DENSITY = 2500.0  # [kg/m^3]
GRAVITY = STANDARD_GRAVITY  # [m/s^2], along -z (SimulationParams default)


def settled_bed(n_particles: int = 300, lateral_diameters: float = 6.0, settle_time: float = 0.3,
                seed: int = 1):
    """Pour and settle the bed; returns the final ``dem.snapshot.Snapshot`` (with contacts)."""
    L = lateral_diameters * DIAMETER
    grain = Material(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=PARTICLE_DENSITY,
                     restitution=0.3, friction=0.5)
    floor = Material(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=PARTICLE_DENSITY,
                     restitution=0.3, friction=0.0)
    z_top = 0.5 * DIAMETER + n_particles * np.pi / 6 * DIAMETER**3 / (0.28 * L * L)
    radii = np.full(n_particles, DIAMETER / 2)
    x = random_packing(Box((0, 0, 0.5 * DIAMETER), (L, L, z_top)), radii, seed=seed,
                       periodic=(True, True, False), period=(L, L, 0.0))
    walls = WallSet()
    walls.add(Plane((0, 0, 0), (0, 0, 1)), name="floor", material=1)
    params = SimulationParams(dt=2e-5, box_lo=(0, 0, -0.01), box_hi=(L, L, z_top + 0.01),
                              periodic=(True, True, False))
    sim = Simulation(ParticleState.monodisperse(x, radius=DIAMETER / 2, density=PARTICLE_DENSITY),
                     [grain, floor], params, walls=walls,
                     pairs=[PairProperties(0, 1, friction=0.0)])
    sim.run(int(round(settle_time / params.dt)))
    return sim.snapshot()


def stress_profile(snapshot, n_heights: int = 40, n_across: int = 12) -> dict:
    """Laterally averaged density ρ(z) [kg/m^3] and vertical stress σ_zz(z) [Pa, compression
    positive] on ``n_heights`` heights from the floor to the bed top."""
    L = snapshot.box_hi[0] - snapshot.box_lo[0]
    z = np.linspace(0.0, snapshot.x[:, 2].max(), n_heights)
    x = snapshot.box_lo[0] + (np.arange(n_across) + 0.5) * L / n_across
    points = np.array([[xi, zi] for zi in z for xi in x])
    fields = coarse_grain(snapshot, points, "plane", Kernel("gaussian", DIAMETER),
                          fields=("density", "stress")).fields
    across = lambda a: a.reshape(n_heights, n_across).mean(axis=1)
    return {"z": z, "density": across(fields["density"]),
            "sigma_zz": across(fields["stress"][:, 2, 2])}


def hydrostatic_check(snapshot, profile) -> dict:
    """Bulk density [kg/m^3], bed height H = M/(ρ_b L²) [m], the largest deviation of σ_zz from
    ρ_b g (H − z) in the bulk (3 d above the floor to 4 d below the top) relative to ρ_b g H,
    and the floor's contact force per area against the bed's weight per area [Pa]."""
    L = snapshot.box_hi[0] - snapshot.box_lo[0]
    z, rho, szz = profile["z"], profile["density"], profile["sigma_zz"]
    bulk = (z > 3 * DIAMETER) & (z < snapshot.x[:, 2].max() - 4 * DIAMETER)
    rho_b = float(rho[bulk].mean())
    height = float(snapshot.mass.sum() / (rho_b * L * L))
    weight = rho_b * GRAVITY * (height - z)
    return {"bulk_density": rho_b, "solid_fraction": rho_b / PARTICLE_DENSITY, "height": height,
            "max_relative_deviation": float(np.max(np.abs(szz - weight)[bulk]) /
                                            (rho_b * GRAVITY * height)),
            "floor_pressure": float(snapshot.wall_force[:, 2].sum() / L**2),
            "weight_per_area": float(snapshot.mass.sum() * GRAVITY / L**2)}


def main() -> dict:
    snapshot = settled_bed()
    check = hydrostatic_check(snapshot, stress_profile(snapshot))
    for key, value in check.items():
        print(f"{key:24s} {value:.6g}")
    return check


if __name__ == "__main__":
    main()

"""DEM against the continuum on one small wedge hopper: discharge rate per unit depth.

One ``hopperfem.geometry.WedgeHopper`` (30°, outlet 20 mm, bin 50 mm wide and 20 mm high, slab
12 mm deep) serves both models. The DEM pours ~780 glass spheres (d = 3 mm) in layers into the
slab, periodic in depth, opens the outlet and measures the steady rate with recycling
(``dem.hopper.measure_discharge``); its settled bulk density sets the continuum's solid fraction
(``coupling_studies.mapping``), with the glass-bead μ(I) constants and the wall friction the
mapping chooses. The steady μ(I) solve of the same geometry gives the continuum rate.
About 13 s of CPU on one core once numba has compiled the DEM kernels.

    python examples/dem_vs_fem_discharge.py
"""

from __future__ import annotations

from coupling_studies.mapping import DemMaterial, continuum_parameters
from dem.hopper import hopper_capacity, measure_discharge
from dem.params import Material
from hopperfem.flow import solve_hopper
from hopperfem.geometry import MeshOptions, WedgeHopper
from hopperfem.material import GLASS_BEADS, MuI

GEOMETRY = WedgeHopper(half_angle_deg=30.0, outlet_width=0.02, bin_width=0.05, bin_height=0.02,
                       depth=0.012)
DIAMETER = 0.003  # [m]
GLASS = Material(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=2500.0, restitution=0.5,
                 friction=0.5)


def dem_discharge(seed: int = 1, transient: float = 0.1, window: float = 0.15):
    """The DEM run (``dem.hopper.DischargeResult``): rate [kg/s] through the slab over ``window``
    [s] after ``transient`` [s], bulk density of the settled bed."""
    n = int(0.8 * hopper_capacity(GEOMETRY, DIAMETER))
    return measure_discharge(GEOMETRY, GLASS, DIAMETER / 2, n, 2e-5, transient=transient, window=window,
                             seed=seed)


def fem_discharge(bulk_density: float):
    """The continuum rate [kg/(s m)] and the continuum parameters used."""
    grains = DemMaterial(diameter=DIAMETER, particle_density=GLASS.particle_density,
                         solid_fraction=bulk_density / GLASS.particle_density,
                         particle_friction=GLASS.friction, wall_particle_friction=GLASS.friction)
    cp = continuum_parameters(grains, GLASS_BEADS)
    material = MuI.from_constants(cp.mu_I, cp.grain_diameter, cp.particle_density,
                                  grains.solid_fraction)
    result = solve_hopper(GEOMETRY, MeshOptions(element_size=0.005, outlet_element_size=0.002), material,
                          wall_friction=cp.wall_friction)
    return result.discharge_rate, cp


def main(transient: float = 0.1, window: float = 0.15) -> dict:
    """Both rates and their ratio (the DEM's measured over ``window`` [s] after ``transient`` [s])."""
    dem = dem_discharge(transient=transient, window=window)
    fem_rate, cp = fem_discharge(dem.bulk_density)
    numbers = {
        "dem_rate": dem.rate / GEOMETRY.depth,          # [kg/(s m)]
        "dem_rate_error": dem.rate_se / GEOMETRY.depth,  # [kg/(s m)], one standard error
        "dem_bulk_density": dem.bulk_density,           # [kg/m^3]
        "fem_rate": fem_rate,                           # [kg/(s m)]
        "wall_friction": cp.wall_friction,              # [-]
    }
    numbers["fem_over_dem"] = numbers["fem_rate"] / numbers["dem_rate"]
    for key, value in numbers.items():
        print(f"{key:20s} {value:.6g}")
    return numbers


if __name__ == "__main__":
    main()

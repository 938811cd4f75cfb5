"""The scripts in examples/ run and give the numbers they gave when they were written.

Each example is imported from its file (as scikit-fem's docs/examples are), run through its
public functions and pinned to the numbers measured at the commit that added this test; the
tolerances are stated with each. Beside the pinned numbers each test asserts the physics the
example shows, against an independent reference (mass balance, the weight of the bed, Beverloo),
so that a drift of the pinned numbers can be told apart from a wrong result.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

# Deterministic runs (one DEM thread, direct linear solves): what remains is round-off and the
# mesh generator; rtol 1e-3 lets those pass and catches any change of the model or the numerics.
PINNED_RTOL = 1e-3


def load_example(name: str):
    """Import ``examples/<name>.py`` as a module."""
    spec = importlib.util.spec_from_file_location(f"examples_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def cone():
    example = load_example("cone_flow")
    return example, example.solve()


def test_cone_flow_numbers_are_pinned(cone):
    example, result = cone
    wall = result.wall_profile()
    assert result.discharge_rate == pytest.approx(0.185406, rel=PINNED_RTOL)           # kg/s
    assert wall.normal_stress.max() == pytest.approx(711.374, rel=PINNED_RTOL)          # Pa
    assert wall.normal_stress[wall.in_hopper].mean() == pytest.approx(431.024, rel=PINNED_RTOL)
    assert example.outlet_profile(result)["u_z"][0] == pytest.approx(-0.491789, rel=PINNED_RTOL)


def test_cone_flow_physics(cone):
    from coupling_studies.beverloo import beverloo_rate

    example, result = cone
    wall = result.wall_profile()
    assert np.all(wall.normal_stress > 0)                  # the wall pushes on the material
    ratio = np.median(wall.shear_stress[wall.in_hopper] / wall.normal_stress[wall.in_hopper])
    assert 0.5 * example.WALL_FRICTION < ratio <= 1.05 * example.WALL_FRICTION  # sliding, Coulomb
    outlet = example.outlet_profile(result, n_points=41)
    assert np.all(outlet["u_z"] < 0) and np.all(np.diff(-outlet["u_z"]) <= 0)  # fastest on the axis
    # mass balance: rho_b ∫ 2π r |u_z| dr over the outlet equals the solver's discharge rate
    flux = example.MATERIAL.bulk_density * np.trapezoid(2 * np.pi * outlet["r"] * -outlet["u_z"], outlet["r"])
    assert flux == pytest.approx(result.discharge_rate, rel=0.01)
    # a local continuum has no grain-scale offset k d: above Beverloo (C 0.58, k 1.5), within 3x
    beverloo = beverloo_rate(example.GEOMETRY.outlet_diameter, 0.58, 1.5, 3e-3, example.MATERIAL.bulk_density)
    assert 1.0 < result.discharge_rate / beverloo < 3.0


def test_settled_bed_stress_is_the_weight_above():
    example = load_example("settled_bed_averaging")
    snapshot = example.settled_bed()
    check = example.hydrostatic_check(snapshot, example.stress_profile(snapshot))
    # physics: σ_zz = ρ_b g (H − z) in the bulk to 3 % of ρ_b g H; the floor carries the weight
    assert check["max_relative_deviation"] < 0.03
    assert check["floor_pressure"] == pytest.approx(check["weight_per_area"], rel=0.01)
    assert 0.55 < check["solid_fraction"] < 0.65            # a random packing of spheres
    # pinned (a chaotic settling: a change in the order of the force sums moves these by ~1 %)
    assert check["bulk_density"] == pytest.approx(1437.13, rel=PINNED_RTOL)         # kg/m^3
    assert check["height"] == pytest.approx(0.0151807, rel=PINNED_RTOL)             # m
    assert check["max_relative_deviation"] == pytest.approx(0.00198645, abs=5e-4)


def test_dem_vs_fem_continuum_side():
    """The FEM half of the comparison at a fixed bulk density (the fast part, ~3 s)."""
    example = load_example("dem_vs_fem_discharge")
    rate, cp = example.fem_discharge(1500.0)
    assert cp.wall_friction == pytest.approx(0.38)  # min(particle-wall friction 0.5, mu_s 0.38)
    assert rate == pytest.approx(18.1593, rel=PINNED_RTOL)  # kg/(s m)


def test_dem_vs_fem_discharge():
    """The whole example (13 s of CPU once the DEM kernels are compiled, so in the default run):
    DEM and FEM rates, their ratio, both against Beverloo."""
    from coupling_studies.beverloo import beverloo_rate

    example = load_example("dem_vs_fem_discharge")
    numbers = example.main()
    assert numbers["dem_rate"] == pytest.approx(10.3791, rel=PINNED_RTOL)          # kg/(s m)
    assert numbers["dem_bulk_density"] == pytest.approx(1459.70, rel=PINNED_RTOL)  # kg/m^3
    assert numbers["fem_rate"] == pytest.approx(17.6570, rel=PINNED_RTOL)          # kg/(s m)
    assert numbers["wall_friction"] == pytest.approx(0.38)  # min(particle-wall friction 0.5, mu_s 0.38)
    # physics: the DEM rate lies above the flat-bottomed plane Beverloo law (C = 0.555, k = 1.5;
    # the 30° walls speed the flow up: measured 2.1x) and within 3x of it; the continuum, with
    # no grain-scale offset k d, discharges more than the DEM (measured 1.70x) but < 2.5x
    beverloo = beverloo_rate(example.GEOMETRY.outlet_width, 0.555, 1.5, example.DIAMETER,
                             numbers["dem_bulk_density"], exponent=1.5)
    assert 1.0 < numbers["dem_rate"] / beverloo < 3.0
    assert 1.0 < numbers["fem_over_dem"] < 2.5
    # one standard error of the rate (batch means over the window): measured 2.4 %
    assert math.isfinite(numbers["dem_rate_error"]) and numbers["dem_rate_error"] < 0.1 * numbers["dem_rate"]

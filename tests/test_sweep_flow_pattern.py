"""Flow-pattern classification on analytic velocity fields and on FEM-interpolated ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupling_studies.flow_pattern import (
    FUNNEL_FLOW,
    MASS_FLOW,
    FlowPatternCriterion,
    boundary_half_angle,
    classify_velocity,
    fem_velocity_sampler,
)
from hopperfem.geometry import ConicalHopper, MeshOptions, WedgeHopper

WEDGE = WedgeHopper(half_angle_deg=30, outlet_width=0.02, bin_width=0.08, bin_height=0.03,
                    depth=0.012)
CONE = ConicalHopper(half_angle_deg=30, outlet_diameter=0.02, bin_diameter=0.08, bin_height=0.03)


def radial_sink(geometry):
    """Jenike-type radial mass flow toward the virtual apex: |u| = q / distance to the apex."""
    z_apex = -0.5 * geometry.outlet_size / math.tan(math.radians(geometry.half_angle_deg))

    def velocity(points):
        x, z = points[0], points[1] - z_apex
        rho2 = x * x + z * z
        return -0.01 * np.vstack([x, z]) / rho2
    return velocity


def core_jet(geometry, width_fraction=0.3):
    """A central jet of Gaussian profile whose width is 30 % of the local half-width."""
    t = math.tan(math.radians(geometry.half_angle_deg))

    def velocity(points):
        x, z = points
        w = width_fraction * (0.5 * geometry.outlet_size + z * t)
        return np.vstack([np.zeros_like(x), -0.5 * np.exp(-(x / w) ** 2)])
    return velocity


@pytest.mark.parametrize("geometry", [WEDGE, CONE])
def test_radial_sink_is_mass_flow_and_core_jet_is_funnel_flow(geometry):
    mass = classify_velocity(radial_sink(geometry), geometry)
    assert mass.pattern == MASS_FLOW and mass.stagnant_wall_fraction == 0.0
    # on a ray at polar angle beta the speed ratio at equal height is cos(beta_wall)
    beta = math.atan(0.9 * math.tan(math.radians(30)))
    assert mass.wall_to_axis_ratio == pytest.approx(math.cos(beta), rel=1e-9)
    funnel = classify_velocity(core_jet(geometry), geometry)
    assert funnel.pattern == FUNNEL_FLOW and funnel.stagnant_wall_fraction == 1.0
    assert funnel.wall_to_axis_ratio == pytest.approx(math.exp(-9.0), rel=1e-9)


def test_wedge_uses_both_walls():
    """A jet displaced toward the right wall leaves the left wall stagnant: funnel flow."""
    def skewed(points):
        x, z = points
        return np.vstack([np.zeros_like(x), -np.exp(-((x - 0.6 * (0.01 + 0.58 * z)) / 0.01) ** 2)])
    assert classify_velocity(skewed, WEDGE).pattern == FUNNEL_FLOW


def test_fem_sampler_reproduces_a_field_p2_represents_exactly():
    from skfem import Basis, ElementTriP2, ElementVector

    mesh = WEDGE.mesh(MeshOptions(element_size=0.008))
    basis = Basis(mesh, ElementVector(ElementTriP2()))
    dofs = basis.project(lambda x: np.stack([0.3 * x[0] * x[1], -1.0 - 2.0 * x[1] ** 2]))
    points = np.array([[0.0, 0.01], [0.012, 0.03], [-0.02, 0.04]]).T
    values = fem_velocity_sampler(basis, dofs)(points)
    exact = np.vstack([0.3 * points[0] * points[1], -1.0 - 2.0 * points[1] ** 2])
    np.testing.assert_allclose(values, exact, rtol=1e-8, atol=1e-10)


def test_boundary_half_angle_interpolates_the_threshold_crossing():
    assert boundary_half_angle([10, 20, 30, 40], [0.9, 0.5, 0.05, 0.01], 0.1) == pytest.approx(
        20 + (0.5 - 0.1) / (0.5 - 0.05) * 10)
    assert boundary_half_angle([10, 20], [0.9, 0.5], 0.1) is None


def test_criterion_rejects_bad_parameters():
    with pytest.raises(ValueError, match="stagnant_ratio"):
        FlowPatternCriterion(stagnant_ratio=1.5)
    with pytest.raises(ValueError, match="level_range"):
        FlowPatternCriterion(level_range=(0.8, 0.2))


@pytest.mark.parametrize("geometry", [
    WEDGE, CONE,
    ConicalHopper(half_angle_deg=90.0, outlet_diameter=0.02, bin_diameter=0.08, bin_height=0.02),
    WedgeHopper(half_angle_deg=90.0, outlet_width=0.02, bin_width=0.08, bin_height=0.1, depth=0.01),
])
def test_sample_points_lie_inside_the_domain(geometry):
    from coupling_studies.flow_pattern import sample_points

    _, axis, walls = sample_points(geometry)
    for pts in [axis, *walls]:
        assert geometry.contains(pts.T).all()

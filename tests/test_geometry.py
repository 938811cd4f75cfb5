"""Hopper dataclasses: validation messages and exact measures against hand-computed values."""

import math

import numpy as np
import pytest

from hopperfem.boundaries import AXIS, OUTLET, TOP, WALL
from hopperfem.geometry import ConicalHopper, MeshOptions, WedgeHopper, flat_silo

# 45 degrees: z_t = (1.0 - 0.2) / 2 = 0.4, slant = 0.4 * sqrt(2); all values by hand
WEDGE45 = dict(half_angle_deg=45.0, outlet_width=0.2, bin_width=1.0, bin_height=0.5, depth=0.1)
CONE45 = dict(half_angle_deg=45.0, outlet_diameter=0.2, bin_diameter=1.0, bin_height=0.5)


def test_wedge_measures_match_hand_computed_values():
    g = WedgeHopper(**WEDGE45)
    assert not g.axisymmetric and not g.is_flat
    assert g.transition_height == pytest.approx(0.4, rel=1e-14)
    assert g.top_height == pytest.approx(0.9, rel=1e-14)
    # trapezoid (0.2 + 1.0)/2 * 0.4 plus the bin rectangle 1.0 * 0.5
    assert g.area == pytest.approx(0.74, rel=1e-14)
    assert g.volume == pytest.approx(0.074, rel=1e-14)
    lengths = g.boundary_lengths()
    assert set(lengths) == {WALL, OUTLET, TOP}
    assert lengths[WALL] == pytest.approx(2 * (0.4 * math.sqrt(2) + 0.5), rel=1e-14)
    assert lengths[OUTLET] == pytest.approx(0.2, rel=1e-14)
    assert lengths[TOP] == pytest.approx(1.0, rel=1e-14)
    assert g.wall_area == pytest.approx(0.1 * 2 * (0.4 * math.sqrt(2) + 0.5), rel=1e-14)


def test_cone_measures_match_hand_computed_values():
    g = ConicalHopper(**CONE45)
    assert g.axisymmetric
    # frustum pi h (a^2 + a b + b^2) / 3 with a = 0.1, b = 0.5, h = 0.4; cylinder pi b^2 H
    frustum = math.pi * 0.4 * (0.01 + 0.05 + 0.25) / 3
    assert g.volume == pytest.approx(frustum + math.pi * 0.25 * 0.5, rel=1e-14)
    assert g.area == pytest.approx(0.5 * (0.1 + 0.5) * 0.4 + 0.5 * 0.5, rel=1e-14)
    lengths = g.boundary_lengths()
    assert lengths == pytest.approx(
        {WALL: 0.4 * math.sqrt(2) + 0.5, OUTLET: 0.1, TOP: 0.5, AXIS: 0.9}, rel=1e-14
    )
    # lateral frustum area pi (a + b) * slant, cylinder 2 pi b H
    slant = 0.4 * math.sqrt(2)
    assert g.wall_area == pytest.approx(math.pi * 0.6 * slant + 2 * math.pi * 0.5 * 0.5, rel=1e-14)


@pytest.mark.parametrize("angle", [10.0, 30.0, 60.0, 85.0])
def test_transition_lies_on_wall_line_at_half_angle(angle):
    g = WedgeHopper(angle, 0.02, 0.1, 0.05, 0.01)
    (x0, z0), (x1, z1), (x2, z2) = g.wall_polyline()
    assert (x0, z0) == (0.01, 0.0)
    assert math.degrees(math.atan2(x1 - x0, z1 - z0)) == pytest.approx(angle, rel=1e-12)
    assert x1 == x2 == pytest.approx(0.05) and z2 - z1 == pytest.approx(0.05)


def test_flat_silo_is_exactly_ninety_degrees_with_wall_bottom():
    plane = flat_silo(0.02, 0.08, 0.1, depth=0.012)
    axi = flat_silo(0.02, 0.05, 0.05, axisymmetric=True)
    assert plane == WedgeHopper(90, 0.02, 0.08, 0.1, 0.012) and plane.is_flat
    assert isinstance(axi, ConicalHopper) and axi.is_flat
    assert plane.transition_height == 0.0 and plane.top_height == 0.1
    assert plane.area == pytest.approx(0.008, rel=1e-14)
    assert axi.volume == pytest.approx(math.pi * 0.025**2 * 0.05, rel=1e-14)
    # the bottom outside the outlet is wall: 2 * (0.04 - 0.01) flat plus 2 * 0.1 vertical
    assert plane.boundary_lengths()[WALL] == pytest.approx(0.06 + 0.2, rel=1e-14)
    # flat annulus pi (b^2 - a^2) plus cylinder
    assert axi.wall_area == pytest.approx(
        math.pi * (0.025**2 - 0.01**2) + 2 * math.pi * 0.025 * 0.05, rel=1e-14
    )


def test_every_outline_edge_is_named_and_the_outline_is_closed_and_counter_clockwise():
    for g in (WedgeHopper(**WEDGE45), ConicalHopper(**CONE45), flat_silo(0.2, 1, 1, depth=0.1)):
        segments = g.boundary_segments()
        assert {name for name, _, _ in segments} == set(g.boundary_names)
        for (_, _, end), (_, start, _) in zip(segments, segments[1:] + segments[:1]):
            np.testing.assert_array_equal(end, start)
        x = np.array([s for _, s, _ in segments])
        shoelace = 0.5 * np.sum(x[:, 0] * np.roll(x[:, 1], -1) - np.roll(x[:, 0], -1) * x[:, 1])
        assert shoelace == pytest.approx(g.area, rel=1e-12)  # positive: counter-clockwise


def test_contains_accepts_interior_and_rejects_points_outside_the_inclined_wall():
    g = WedgeHopper(**WEDGE45)
    pts = np.array([[0.0, 0.01], [0.29, 0.2], [0.31, 0.2], [-0.31, 0.2], [0.49, 0.6],
                    [0.51, 0.6], [0.0, -0.01], [0.0, 0.91]])
    np.testing.assert_array_equal(g.contains(pts), [1, 1, 0, 0, 1, 0, 0, 0])
    c = ConicalHopper(**CONE45)
    np.testing.assert_array_equal(c.contains([[-0.01, 0.5], [0.01, 0.5]]), [0, 1])


def test_frozen():
    g = WedgeHopper(**WEDGE45)
    with pytest.raises(AttributeError):
        g.bin_width = 2.0


def _assert_names(exc_info, field, value):
    message = str(exc_info.value)
    assert field in message and repr(float(value)) in message and "allowed" in message


@pytest.mark.parametrize("angle", [-5.0, 0.0, 90.0000001, 90.5, 120.0])
def test_bad_half_angle_raises_naming_field_value_and_range(angle):
    for cls, kw in ((WedgeHopper, WEDGE45), (ConicalHopper, CONE45)):
        with pytest.raises(ValueError) as exc:
            cls(**{**kw, "half_angle_deg": angle})
        _assert_names(exc, "half_angle_deg", angle)
        assert "(0, 90)" in str(exc.value)


def test_half_angle_just_below_ninety_is_a_steep_wall_hopper_not_a_silo():
    g = WedgeHopper(**{**WEDGE45, "half_angle_deg": 89.9})
    assert not g.is_flat and 0.0 < g.transition_height < 1e-3


@pytest.mark.parametrize(
    "cls, kw, field",
    [(WedgeHopper, WEDGE45, f) for f in ("outlet_width", "bin_width", "bin_height", "depth")]
    + [(ConicalHopper, CONE45, f) for f in ("outlet_diameter", "bin_diameter", "bin_height")],
)
@pytest.mark.parametrize("value", [0.0, -0.1])
def test_non_positive_size_raises_naming_field(cls, kw, field, value):
    with pytest.raises(ValueError) as exc:
        cls(**{**kw, field: value})
    _assert_names(exc, field, value)


@pytest.mark.parametrize("outlet", [1.0, 1.5])
def test_outlet_not_smaller_than_bin_raises(outlet):
    with pytest.raises(ValueError) as exc:
        WedgeHopper(**{**WEDGE45, "outlet_width": outlet})
    _assert_names(exc, "outlet_width", outlet)
    with pytest.raises(ValueError) as exc:
        ConicalHopper(**{**CONE45, "outlet_diameter": outlet})
    _assert_names(exc, "outlet_diameter", outlet)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), "0.1", True, None])
def test_non_numbers_raise_naming_field(value):
    with pytest.raises(ValueError, match="bin_height"):
        WedgeHopper(**{**WEDGE45, "bin_height": value})


def test_mesh_options_validation_names_each_field():
    cases = [
        (dict(element_size=0.0), "element_size"),
        (dict(element_size=-1e-3), "element_size"),
        (dict(element_size=1e-3, outlet_element_size=2e-3), "outlet_element_size"),
        (dict(element_size=1e-3, outlet_element_size=0.0), "outlet_element_size"),
        (dict(element_size=1e-3, refinement_distance=-1.0), "refinement_distance"),
        (dict(element_size=1e-3, order=3), "order"),
        (dict(element_size=1e-3, wall_element_size=2e-3), "wall_element_size"),
        (dict(element_size=1e-3, wall_element_size=-1.0), "wall_element_size"),
        (dict(element_size=1e-3, order=True), "order"),
    ]
    for kw, field in cases:
        with pytest.raises(ValueError) as exc:
            MeshOptions(**kw)
        assert field in str(exc.value) and "allowed" in str(exc.value)
    assert MeshOptions(1e-3).outlet_element_size == 1e-3  # default: no refinement


def test_wall_coordinate_is_arc_length_from_the_outlet_edge():
    g = WedgeHopper(**WEDGE45)
    slant = 0.4 * math.sqrt(2)
    pts = np.array([[0.1, 0.0], [-0.1, 0.0], [0.3, 0.2], [-0.5, 0.4], [0.5, 0.65], [0.5, 0.9]])
    np.testing.assert_allclose(
        g.wall_coordinate(pts), [0.0, 0.0, slant / 2, slant, slant + 0.25, slant + 0.5], rtol=1e-14
    )
    silo = flat_silo(0.2, 1.0, 0.5, depth=0.1)
    np.testing.assert_allclose(silo.wall_coordinate([[0.3, 0.0], [0.5, 0.1]]), [0.2, 0.5], rtol=1e-14)


def test_wall_half_width_follows_the_hand_computed_45_degree_profile():
    g = WedgeHopper(**WEDGE45)  # x_w = 0.1 + z below z_t = 0.4, 0.5 above
    np.testing.assert_allclose(g.wall_half_width([0.0, 0.2, 0.4, 0.6, 0.9]),
                               [0.1, 0.3, 0.5, 0.5, 0.5], rtol=1e-14)
    assert np.all(flat_silo(0.2, 1.0, 0.5, depth=0.1).wall_half_width([0.0, 0.3]) == 0.5)


def test_wall_frames_give_outward_normals_and_upward_tangents_on_both_walls():
    g = WedgeHopper(**WEDGE45)
    s, n, t, d = g.wall_frames(np.array([[0.3, 0.2], [-0.3, 0.2], [0.5, 0.7], [-0.5, 0.7]]))
    h = math.sqrt(0.5)
    np.testing.assert_allclose(n, [[h, -h], [-h, -h], [1, 0], [-1, 0]], atol=1e-14)
    np.testing.assert_allclose(t, [[h, h], [-h, h], [0, 1], [0, 1]], atol=1e-14)
    np.testing.assert_allclose(d, 0.0, atol=1e-14)
    # a step along the outward normal leaves the domain, one inward stays inside
    p = np.array([[0.3, 0.2], [-0.3, 0.2], [0.5, 0.7], [-0.5, 0.7]])
    assert not g.contains(p + 1e-3 * n).any() and g.contains(p - 1e-3 * n).all()
    np.testing.assert_allclose(g.wall_point(s), np.abs(p) * [1, 1], atol=1e-14)
    assert list(g.in_hopper(s)) == [True, True, False, False]

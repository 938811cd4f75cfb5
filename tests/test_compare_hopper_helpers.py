"""Wall frames, DEM wall-stress binning and DEM discharge rate on synthetic data with known answers."""

import math

import numpy as np
import pytest

from coupling_studies.dem_side import dem_discharge_rate, dem_wall_stress, wall_stations

geometry_mod = pytest.importorskip("hopperfem.geometry")


def wedge():
    return geometry_mod.WedgeHopper(half_angle_deg=30.0, outlet_width=0.02, bin_width=0.08, bin_height=0.06,
                                    depth=0.012)


def test_wall_frames_are_unit_orthogonal_and_point_out_of_the_material():
    g = wedge()
    a = math.radians(30)
    pts = np.array([[0.015, 0.01], [-0.015, 0.01], [0.04, 0.09], [-0.04, 0.09]])
    s, n_out, t_up, dist = g.wall_frames(pts)
    np.testing.assert_allclose(np.sum(n_out * t_up, axis=1), 0.0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(n_out, axis=1), 1.0)
    np.testing.assert_allclose(n_out[0], [math.cos(a), -math.sin(a)], atol=1e-12)
    np.testing.assert_allclose(n_out[1], [-math.cos(a), -math.sin(a)], atol=1e-12)
    np.testing.assert_allclose(n_out[2], [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(t_up[:, 1] > 0, True)
    assert s[2] == pytest.approx(g.hopper_wall_length + (0.09 - g.transition_height))


class _Snap:
    """Just the wall-contact part of a dem.snapshot.Snapshot."""

    def __init__(self, point, force):
        self.wall_point, self.wall_force = point, force
        self.wall_i = np.arange(len(point))
        self.has_wall_contacts = True


def test_uniform_wall_pressure_is_recovered_per_bin():
    # 400 contacts spread evenly over both inclined walls, each pushing with force F along the
    # inward normal and F/4 upward along the wall: sigma_n = N F / (2 depth L), tau = sigma_n / 4
    g = wedge()
    a = math.radians(30)
    L = g.hopper_wall_length
    n_per_side, F = 200, 0.01
    s = (np.arange(n_per_side) + 0.5) / n_per_side * L
    pts, forces = [], []
    for side in (1, -1):
        x = side * (0.01 + s * math.sin(a))
        z = s * math.cos(a)
        n_in = np.array([-side * math.cos(a), 0.0, math.sin(a)])
        t_up = np.array([side * math.sin(a), 0.0, math.cos(a)])
        for xi, zi in zip(x, z):
            pts.append([xi, 0.006, zi])
            forces.append(F * n_in + 0.25 * F * t_up)
    snap = _Snap(np.array(pts), np.array(forces))
    edges = np.linspace(0.0, L, 11)
    out = dem_wall_stress([snap, snap], g, edges, 3e-3, g.depth)
    expected = (2 * n_per_side * F) / (2 * g.depth * L)
    np.testing.assert_allclose(out["normal"], expected, rtol=1e-12)
    np.testing.assert_allclose(out["shear"], 0.25 * expected, rtol=1e-12)


def test_discharge_rate_is_the_slope_per_unit_depth():
    t = np.linspace(0.0, 2.0, 401)
    rec = np.column_stack([t, 0.12 * t + 0.3, 100 * t])
    W, err = dem_discharge_rate(rec, (0.5, 2.0), per_depth=0.012)
    assert W == pytest.approx(0.12 / 0.012, rel=1e-10)
    assert err == pytest.approx(0.0, abs=1e-8)


def test_wall_stations_span_the_wall():
    g = wedge()
    edges, centres, pts = wall_stations(g, 0.009)
    assert edges[0] == 0.0 and edges[-1] == pytest.approx(g.wall_length)
    assert np.all(np.diff(centres) > 0) and pts.shape == (len(centres), 2)


def test_dem_cache_key_holds_the_thread_count_and_not_the_machine_load(monkeypatch):
    """1 and 2 threads sum forces in different orders and so give different (chaotic) runs: they
    must not share a cache entry; the default thread count must not follow the load."""
    import os

    from coupling_studies.dem_side import DemHopperOptions, dem_hopper_parameters

    geom = wedge()
    one = dem_hopper_parameters(geom, DemHopperOptions(n_threads=1))
    two = dem_hopper_parameters(geom, DemHopperOptions(n_threads=2))
    assert one != two
    idle = dem_hopper_parameters(geom, DemHopperOptions())
    monkeypatch.setattr(os, "getloadavg", lambda: (64.0, 64.0, 64.0))
    assert dem_hopper_parameters(geom, DemHopperOptions()) == idle

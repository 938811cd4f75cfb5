"""DEM hoppers from the foundation geometry: analytic walls agree with the triangulated wall
surface, the plug closes the outlet, particles leave only through the outlet with the mass
accounted for, recycling conserves the count, the discharge protocol's series and snapshots.
(The Beverloo fits of a flat silo and of a 30° cone are validations: hopperfem.validate.)"""

import math

import numpy as np
import pytest

from dem.hopper import PLUG, dem_hopper, discharge_rate, hopper_interior, hopper_walls
from dem.insertion import random_packing
from dem.params import Material
from dem.simulation import Simulation
from dem.state import ParticleState
from hopperfem.geometry import ConicalHopper, WedgeHopper

GLASS = Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5, friction=0.5)
CONE = ConicalHopper(half_angle_deg=30, outlet_diameter=0.016, bin_diameter=0.04, bin_height=0.03)
WEDGE = WedgeHopper(half_angle_deg=30, outlet_width=0.012, bin_width=0.04, bin_height=0.03, depth=0.016)
RNG = np.random.default_rng(5)


def interior_points(geom, n, margin):
    """Random points inside the hopper, at least ``margin`` inside the profile (rejection)."""
    a, b, zt, H = 0.5 * geom.outlet_size, 0.5 * geom.bin_size, geom.transition_height, geom.top_height
    pts = []
    while len(pts) < n:
        z = RNG.uniform(0.002, H - 0.002)
        half = min(a + z * math.tan(geom.half_angle), b)
        s = RNG.uniform(-half, half)
        if abs(s) > half - margin:
            continue
        if geom.axisymmetric:
            th = RNG.uniform(0, 2 * np.pi)
            pts.append([abs(s) * math.cos(th), abs(s) * math.sin(th), z])
        else:
            pts.append([s, RNG.uniform(0, geom.depth), z])
    return np.array(pts)


@pytest.mark.parametrize("geom", [CONE, WEDGE], ids=["conical", "wedge"])
def test_analytic_walls_match_the_geometry_wall_surface(geom):
    analytic = hopper_walls(geom, "analytic", plug=False)
    # 128 facets a ring: the sag (6 µm, 0.15 % of the radius) sets the tolerance below; 512 cost 10x more
    mesh = hopper_walls(geom, "mesh", mesh_size=0.002, n_around=128, plug=False)
    r = 0.004
    x = interior_points(geom, 300, margin=0.0)
    ca = analytic.clearance(x, r)
    cm = mesh.clearance(x, r)
    near = ca < r  # the mesh clearance is exact only within one radius of the wall
    assert near.sum() > 50
    sag = 0.5 * geom.bin_size * (1 - math.cos(math.pi / 128)) if geom.axisymmetric else 1e-12
    np.testing.assert_allclose(ca[near], cm[near], atol=2 * sag + 1e-12)
    assert np.all(ca >= -1e-12 - r)  # interior points are never behind a wall


def test_interior_region_volume_equals_the_geometry_volume():
    for geom in (CONE, WEDGE, ConicalHopper.flat_silo(0.02, 0.06, 0.05)):
        assert hopper_interior(geom).volume() == pytest.approx(geom.volume, rel=1e-12)


@pytest.mark.parametrize("geom", [CONE, WEDGE], ids=["conical", "wedge"])
def test_plug_closes_the_outlet_and_opening_it_leaves_the_outlet_free(geom):
    hop = dem_hopper(geom, 0.004)
    centre = np.array([0.0, 0.5 * getattr(geom, "depth", 0.0), 0.0015])
    touching = [c["name"] for c in hop.walls.contacts(centre, 0.002)]
    assert touching == [PLUG]
    hop.walls.set_active(PLUG, False)
    assert hop.walls.contacts(centre, 0.002) == []
    below = centre - np.array([0.0, 0.0, 0.006])  # in the orifice, below the lip
    assert hop.walls.contacts(below, 0.002) == []


def _falling_charge(geom, walls, n):
    hop = dem_hopper(geom, 0.004, walls=walls)
    x = random_packing(hop.interior(0.05), np.full(n, 0.002), seed=1, walls=hop.walls,
                       periodic=hop.periodic, period=hop.period)
    v = np.zeros_like(x)
    v[:, 2] = -1.0
    return hop, ParticleState.monodisperse(x, 0.002, GLASS.density, v=v)


@pytest.mark.parametrize("geom, walls, n", [(CONE, "analytic", 200), (CONE, "mesh", 200),
                                            (WEDGE, "analytic", 130)],
                         ids=["conical-analytic", "conical-mesh", "wedge-analytic"])
def test_particles_leave_only_through_the_outlet_and_mass_is_accounted(geom, walls, n):
    hop, state = _falling_charge(geom, walls, n)
    sim = Simulation(state, [GLASS], hop.simulation_params(4e-5), walls=hop.walls,
                     discharge=hop.discharge("remove"))
    sim.open_plug()
    above = {i: True for i in range(n)}
    crossings = []  # (x, y) where each particle first crossed the outlet plane z = 0

    def track(s):
        for i, xi in zip(s.state.ids.tolist(), s.state.x):
            if above[i] and xi[2] < 0.0:
                above[i] = False
                crossings.append(xi[:2].copy())

    sim.run(600, callback=track, every=1)
    crossings = np.array(crossings)
    assert sim.n_discharged > 5 and sim.n_escaped == 0
    assert sim.state.n_particles + sim.n_discharged == n
    assert sim.discharged_mass == pytest.approx(sim.n_discharged * state.mass[0], rel=1e-12)
    assert len(crossings) >= sim.n_discharged
    # every particle crossed z = 0 through the orifice (within one step's travel, < 0.2 mm)
    half = 0.5 * geom.outlet_size
    if geom.axisymmetric:
        assert np.all(np.hypot(crossings[:, 0], crossings[:, 1]) < half + 2e-4)
    else:
        assert np.all(np.abs(crossings[:, 0]) < half + 2e-4)
    # everything still in the domain is inside the hopper walls
    assert np.all(hop.walls.clearance(sim.state.x, sim.state.radius) > -0.25 * 0.002)


def test_particles_are_discharged_only_once_below_a_deeper_outlet_z():
    outlet_z = -0.012  # 3 d below the outlet plane instead of the default 2 d
    hop = dem_hopper(CONE, 0.004, outlet_z=outlet_z)
    assert hop.box_lo[2] < outlet_z
    x = random_packing(hop.interior(0.05), np.full(200, 0.002), seed=1, walls=hop.walls)
    v = np.zeros_like(x)
    v[:, 2] = -1.0
    state = ParticleState.monodisperse(x, 0.002, GLASS.density, v=v)
    sim = Simulation(state, [GLASS], hop.simulation_params(4e-5), walls=hop.walls,
                     discharge=hop.discharge("recycle"))
    sim.open_plug()
    lowest = []
    sim.run(600, callback=lambda s: lowest.append(float(s.state.x[:, 2].min())), every=1)
    assert sim.n_discharged > 5 and sim.n_escaped == 0
    assert min(lowest) >= outlet_z  # whatever went below it was recycled in the same step
    assert min(lowest) < -0.008  # kept below the default outlet_z = -2 d


@pytest.mark.parametrize("geom", [CONE, WEDGE], ids=["conical", "wedge"])
def test_recycling_area_keeps_the_requested_clearance_from_the_bin_wall(geom):
    hop = dem_hopper(geom, 0.004)
    b = 0.5 * geom.bin_size
    for gap, expected in ((None, 1.5 * 0.004), (0.004, 0.004)):
        dsc = hop.discharge("recycle", wall_clearance=gap)
        if geom.axisymmetric:
            assert dsc.recycle_radius == pytest.approx(b - expected, rel=1e-12)
        else:
            assert dsc.recycle_lo[0] == pytest.approx(-b + expected, rel=1e-12)
            assert dsc.recycle_hi[0] == pytest.approx(b - expected, rel=1e-12)
            assert (dsc.recycle_lo[1], dsc.recycle_hi[1]) == (0.0, geom.depth)  # the whole slab


def test_recycling_conserves_the_particle_count():
    hop, state = _falling_charge(CONE, "analytic", 200)
    sim = Simulation(state, [GLASS], hop.simulation_params(4e-5), walls=hop.walls,
                     discharge=hop.discharge("recycle"))
    sim.open_plug()
    sim.run(600)
    assert sim.n_discharged > 5 and sim.n_escaped == 0
    assert sim.state.n_particles == 200
    assert sorted(sim.state.ids.tolist()) == list(range(200))


def test_fill_pours_in_layers_above_the_settled_bed():
    from dem.hopper import pour_in_layers

    hop = dem_hopper(CONE, 0.004)
    info = {}
    sim = pour_in_layers(hop, GLASS, 4e-5, np.full(160, 0.002), seed=3, fraction=0.02, settle_time=0.25,
                      rms_speed=0.05, info=info)
    assert len(info["batches"]) >= 2 and sum(info["batches"]) == 160
    assert sim.state.n_particles == 160 and sim.n_escaped == 0
    assert hop.walls.is_active(PLUG)
    assert np.all(hop.walls.clearance(sim.state.x, sim.state.radius) > -0.1 * 0.002)
    assert np.all(sim.state.x[:, 2] > 0)


def test_discharge_rate_recovers_a_known_slope():
    t = np.linspace(0.1, 0.5, 40)
    record = np.column_stack([t, 0.3 * t + 0.01, np.arange(40)])
    rate, se = discharge_rate(record, 0.2, 0.5)
    assert rate == pytest.approx(0.3, rel=1e-12)
    assert se < 1e-10
    with pytest.raises(ValueError, match="discharge events"):
        discharge_rate(record, 0.6, 0.7)


@pytest.mark.parametrize("make, field", [
    (lambda: dem_hopper(CONE, 0.02), "particle_diameter"),
    (lambda: dem_hopper(CONE, 0.004, walls="stl"), "walls"),
    (lambda: dem_hopper(CONE, -1.0), "particle_diameter"),
    (lambda: dem_hopper(CONE, 0.004, outlet_z=-0.001), "outlet_z"),
    (lambda: dem_hopper(CONE, 0.004, outlet_z=float("nan")), "outlet_z"),
    (lambda: dem_hopper(CONE, 0.004).discharge("recycle", wall_clearance=0.001), "wall_clearance"),
    (lambda: dem_hopper(WEDGE, 0.004).discharge("recycle", wall_clearance=0.03), "wall_clearance"),
    (lambda: dem_hopper(CONE, 0.004).discharge("recycle", hold_height=-0.01), "hold_height"),
    (lambda: dem_hopper(CONE, 0.004).discharge("recycle", hold_height=1.0), "hold_height"),
    (lambda: dem_hopper(CONE, 0.004).discharge("remove", hold_height=0.03), "hold_height"),
])
def test_bad_hopper_input_raises_naming_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


# The Beverloo fits of a flat silo and of the 30° cone (slow) are the validations
# dem_beverloo_flat_silo and dem_beverloo_cone30 of hopperfem.validate (run by
# tests/test_validation_slow.py, recorded in benchmarks/results/validation/); their reduced
# twins run in the default set (tests/test_validate.py).


def test_discharge_run_with_removal_stops_below_the_grain_count_and_its_series_adds_up():
    from dem.hopper import DischargeProtocol, pour_column, run_discharge

    hop = dem_hopper(CONE, 0.004)
    sim = pour_column(hop, GLASS, 4e-5, np.full(150, 0.002), 0.05, seed=2, discharge="remove",
                      velocity=(0.0, 0.0, -1.0))
    assert np.all(sim.state.v[:, 2] == -1.0)  # the inserted grains' initial velocity
    protocol = DischargeProtocol(settle_time=0.02, transient=0.02, window=1.0, record_interval=0.004,
                                 min_grains=100)
    run = run_discharge(sim, protocol)
    assert run.stopped == "grains"
    assert sim.state.n_particles < 100 and sim.time < run.t_open + 1.02  # stopped before the end time
    s = run.series
    n0 = s["n_particles"][0]
    assert n0 == 150
    # every grain is in the domain or discharged, at every row of the series
    logged = np.searchsorted(run.record[:, 0], s["time"], side="right")  # events up to each row
    assert np.all(np.diff(s["discharged_mass"]) >= 0)
    assert s["discharged_mass"][-1] == pytest.approx(run.record[-1, 1], rel=1e-12)
    assert s["n_particles"][-1] + run.record[-1, 2] == n0
    assert np.all(s["n_above_outlet"] <= s["n_particles"])
    np.testing.assert_array_equal(logged, n0 - s["n_particles"])  # logged at their crossing times
    assert run.series_table().shape == (len(s["time"]), 4)
    assert np.isfinite(run.rate) and run.rate > 0


def test_discharge_run_takes_its_snapshots_inside_the_window():
    from dem.hopper import DischargeProtocol, pour_column, run_discharge

    hop = dem_hopper(CONE, 0.004)
    sim = pour_column(hop, GLASS, 4e-5, np.full(120, 0.002), 0.05, seed=4, discharge="recycle")
    run = run_discharge(sim, DischargeProtocol(transient=0.04, window=0.08, n_snapshots=4))
    assert run.stopped == "time" and len(run.snapshots) == 4
    times = [snap.time for snap in run.snapshots]
    assert run.window[0] < times[0] and times[-1] == pytest.approx(run.window[1], abs=1e-9)
    assert run.window[1] - run.window[0] == pytest.approx(0.08, abs=4e-5)
    assert all(snap.n_particles == 120 for snap in run.snapshots)  # recycling keeps the count


@pytest.mark.parametrize("kw, field", [({"window": 0.0}, "window"), ({"settle_speed": -1.0}, "settle_speed"),
                                       ({"n_snapshots": 1.5}, "n_snapshots"), ({"min_grains": -1}, "min_grains"),
                                       ({"transient": float("nan")}, "transient")])
def test_discharge_protocol_refuses_bad_settings_naming_the_field(kw, field):
    from dem.hopper import DischargeProtocol

    with pytest.raises(ValueError, match=f"DischargeProtocol.{field}"):
        DischargeProtocol(**kw)


def test_discharge_rate_error_is_the_batch_means_error():
    # a staircase with a known rate: the batch slopes differ only by the discreteness
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 1.0, 400))
    m = 0.5 * t + rng.normal(0, 1e-3, t.size)
    rate, se = discharge_rate(np.column_stack([t, m, np.arange(t.size)]), 0.0, 1.0, n_batches=4)
    parts = [np.polyfit(t[(t >= a) & (t <= a + 0.25)], m[(t >= a) & (t <= a + 0.25)], 1)[0]
             for a in (0.0, 0.25, 0.5, 0.75)]
    assert rate == pytest.approx(np.polyfit(t, m, 1)[0], rel=1e-10)
    assert se == pytest.approx(np.std(parts, ddof=1) / 2.0, rel=1e-8)


def test_recycling_with_a_hold_height_holds_the_bed_surface_there():
    """A bed poured above the hold height and discharged with recycling: the grains that find no
    free spot in the drop layer above the hold height wait outside the domain, the poured bed
    comes down and its surface (half its solid fraction) stays within the layer's thickness (two
    diameters) of the hold height over the window, no grain above the layer, and every grain is
    in the domain or waiting."""
    from coupling_studies.dem_side import free_surface_height
    from dem.hopper import DischargeProtocol, column_height, pour_column, run_discharge

    hop = dem_hopper(CONE, 0.004, headroom=0.08)
    n, r = 700, 0.002
    z_hold = CONE.top_height - 0.016
    sim = pour_column(hop, GLASS, 4e-5, np.full(n, r), column_height(CONE, n, 0.004, 0.25), seed=4,
                      discharge="recycle", hold_height=z_hold)
    assert sim.discharge.recycle_hold and sim.discharge.recycle_z == z_hold
    run = run_discharge(sim, DischargeProtocol(settle_time=0.2, max_settle_time=0.5, transient=0.15, window=0.2,
                                               n_snapshots=4))
    assert sim.n_waiting > 0 and sim.state.n_particles + sim.n_waiting == n and sim.n_escaped == 0
    assert run.series["n_particles"][-1] < n
    ids = np.concatenate([sim.state.ids, sim._waiting.ids])
    assert np.array_equal(np.sort(ids), np.arange(n))
    for snap in run.snapshots:
        assert snap.x[:, 2].max() <= z_hold + 4 * r + 1e-12
    surface = free_surface_height(run.snapshots, CONE, 2 * r)
    assert abs(surface - z_hold) < 4 * r, (surface, z_hold)

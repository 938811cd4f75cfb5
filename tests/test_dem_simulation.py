"""Whole-simulation properties: Newton's third law, free fall, energy conservation, rolling
friction, restart, recycling / discharge bookkeeping, divergence and escape reporting."""

import dataclasses
import math

import numpy as np
import pytest

from dem.params import Discharge, Material, SimulationParams
from dem.simulation import Simulation, SimulationDiverged
from dem.snapshot import Snapshot
from dem.state import ParticleState
from dem.walls import Disk, Plane, WallSet

SOFT = dict(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=2500.0)


def random_cluster(n=150, r=0.002, seed=0, poly=False, box=0.02):
    """Spheres on a jittered lattice, slightly overlapping neighbours, random v and w."""
    rng = np.random.default_rng(seed)
    k = int(math.ceil(n ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    x = (g - (k - 1) / 2) * 1.95 * r + rng.normal(scale=0.02 * r, size=(n, 3))
    radii = rng.uniform(0.9 * r, 1.1 * r, n) if poly else np.full(n, r)
    v = rng.normal(scale=0.05, size=(n, 3))
    w = rng.normal(scale=5.0, size=(n, 3))
    return ParticleState.polydisperse(x, radii, SOFT["particle_density"], v=v, omega=w), (-box, -box, -box), (box, box, box)


@pytest.mark.parametrize("model, rolling", [("hertz_mindlin", "epsd"), ("zhu_yu", "zhu_yu")])
def test_newton_third_law_on_every_pair(model, rolling):
    """Without walls and gravity, total force and total torque about the origin vanish to
    rounding, and the per-particle forces equal the sum of the snapshot's pair forces
    (each pair evaluated once, +F on i and -F on j)."""
    st, lo, hi = random_cluster(poly=True)
    mat = Material(**SOFT, restitution=0.5, friction=0.4, rolling_friction=0.05,
                   normal_damping=0.2, tangential_damping=0.2, rolling_viscous=1e-6)
    p = SimulationParams(dt=2e-6, box_lo=lo, box_hi=hi, gravity=(0, 0, 0), contact_model=model,
                         rolling_model=rolling)
    sim = Simulation(st, [mat], p)
    sim.run(30)
    f, t, x = sim.f, sim.t, sim.state.x
    scale = np.abs(f).sum()
    assert sim.n_touching > 100
    assert np.abs(f.sum(axis=0)).max() < 1e-13 * scale
    total_torque = t.sum(axis=0) + np.cross(x, f).sum(axis=0)
    assert np.abs(total_torque).max() < 1e-12 * scale * 0.002
    snap = sim.snapshot()
    rebuilt = np.zeros_like(f)
    np.add.at(rebuilt, snap.pair_i, snap.force)
    np.add.at(rebuilt, snap.pair_j, -snap.force)
    assert np.allclose(rebuilt, f, rtol=0, atol=1e-12 * np.abs(f).max())
    assert np.allclose(snap.branch, x[snap.pair_i] - x[snap.pair_j])


def test_two_threads_follow_the_single_thread_trajectory():
    st, lo, hi = random_cluster(seed=3)
    mat = Material(**SOFT, restitution=0.5, friction=0.4)
    runs = []
    for n_threads in (1, 2):
        p = SimulationParams(dt=2e-6, box_lo=lo, box_hi=hi, n_threads=n_threads)
        sim = Simulation(st.copy(), [mat], p)
        sim.run(200)
        runs.append(sim.state.x.copy())
    assert np.allclose(runs[0], runs[1], rtol=0, atol=1e-12)


def test_free_fall_is_exact():
    st = ParticleState.monodisperse(np.array([[0.0, 0.0, 0.5]]), 0.002, 2500,
                                    v=np.array([[0.1, 0.0, 1.0]]))
    p = SimulationParams(dt=1e-4, box_lo=(-1, -1, -1), box_hi=(1, 1, 1), gravity=(0, 0, -9.81),
                         allow_large_dt=True)
    sim = Simulation(st, [Material(**SOFT)], p)
    sim.run(1000)
    t = sim.time
    assert t == pytest.approx(0.1, rel=1e-12)
    assert sim.state.x[0, 2] == pytest.approx(0.5 + 1.0 * t - 0.5 * 9.81 * t**2, rel=1e-12)
    assert sim.state.v[0, 2] == pytest.approx(1.0 - 9.81 * t, rel=1e-12)
    assert sim.state.x[0, 0] == pytest.approx(0.1 * t, rel=1e-12)


def hertz_energy(x, r, e_star, lo, hi):
    """Elastic energy (8/15) E* sqrt(R*) delta^(5/2) of all sphere-sphere and sphere-face
    overlaps, from positions alone (plain numpy)."""
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    rs = r[:, None] + r[None]
    reff = r[:, None] * r[None] / rs
    iu = np.triu_indices(len(x), 1)
    delta = np.clip(rs - d, 0, None)[iu]
    u = np.sum(8 / 15 * e_star * np.sqrt(reff[iu]) * delta**2.5)
    for k in range(3):
        for dist in (x[:, k] - lo[k], hi[k] - x[:, k]):
            dw = np.clip(r - dist, 0, None)
            u += np.sum(8 / 15 * e_star * np.sqrt(r) * dw**2.5)
    return u


def test_elastic_frictionless_gas_in_a_box_conserves_energy():
    """e = 1, mu = 0, no gravity: 64 spheres in a closed box, ~1000 collisions. Kinetic + Hertz
    elastic energy stays within 1e-3 of its initial value (velocity Verlet, dt ~ t_c/40):
    the stated bound."""
    rng = np.random.default_rng(5)
    r, L = 0.002, 0.012
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g - 1.5) * 0.006 + rng.uniform(-5e-4, 5e-4, (64, 3))
    st = ParticleState.monodisperse(x, r, 2500, v=rng.normal(scale=0.5, size=(64, 3)))
    mat = Material(**SOFT, restitution=1.0, friction=0.0)
    e_star = SOFT["youngs_modulus"] / (2 * (1 - SOFT["poisson_ratio"] ** 2))
    lo, hi = (-L, -L, -L), (L, L, L)
    p = SimulationParams(dt=1e-6, box_lo=lo, box_hi=hi, gravity=(0, 0, 0))
    sim = Simulation(st, [mat], p, walls=WallSet.box(lo, hi))
    total = lambda: sim.kinetic_energy() + hertz_energy(sim.state.x, sim.state.radius, e_star, lo, hi)  # noqa: E731
    e0 = total()
    energies, contacts = [], 0
    for _ in range(100):
        sim.run(200)
        energies.append(total())
        contacts += sim.n_touching
    assert contacts > 100
    assert np.max(np.abs(np.array(energies) / e0 - 1)) < 1e-3
    assert sim.n_escaped == 0 and sim.state.n_particles == 64


@pytest.mark.parametrize("rolling, mu_r, expected", [
    ("cdt", 0.05, lambda g, R: 5 / 7 * 0.05 * g),            # torque mu_r R |F_n|
    ("epsd", 0.05, lambda g, R: 5 / 7 * 0.05 * g),           # same limit torque once saturated
    ("zhu_yu", 1e-4, lambda g, R: 5 / 7 * 1e-4 * g / R),     # torque mu_r |f_ne|, mu_r a length
])
def test_rolling_sphere_decelerates_at_the_torque_law_rate(rolling, mu_r, expected):
    """A sphere rolling without slip on a plane under a resisting torque M decelerates at
    a = M / (R (m + I/R^2)) = 5/7 M/(m R)."""
    R, g = 0.005, 9.81
    mat = Material(youngs_modulus=1e7, poisson_ratio=0.3, density=2500, restitution=0.3,
                   friction=0.8, rolling_friction=mu_r, rolling_viscous=math.inf)
    e_star = 1e7 / (2 * (1 - 0.09))
    m = 4 / 3 * math.pi * R**3 * 2500
    delta_eq = (m * g / (4 / 3 * e_star * math.sqrt(R))) ** (2 / 3)
    v0 = 0.2
    st = ParticleState.monodisperse(np.array([[0, 0, R - delta_eq]]), R, 2500,
                                    v=np.array([[v0, 0, 0]]), omega=np.array([[0, v0 / R, 0]]))
    w = WallSet()
    w.add(Plane((0, 0, 0), (0, 0, 1)))
    contact_model = "zhu_yu" if rolling == "zhu_yu" else "hertz_mindlin"
    p = SimulationParams(dt=2e-6, box_lo=(-1, -1, -0.1), box_hi=(1, 1, 0.1), gravity=(0, 0, -g),
                         rolling_model=rolling, contact_model=contact_model)
    if contact_model == "zhu_yu":
        mat = Material(youngs_modulus=1e7, poisson_ratio=0.3, density=2500, friction=0.8,
                       normal_damping=0.3, tangential_damping=0.3, rolling_friction=mu_r)
    sim = Simulation(st, [mat], p, walls=w)
    sim.run(5000)  # settle the contact and the rolling spring
    ts, vs = [], []
    for _ in range(20):
        sim.run(500)
        ts.append(sim.time)
        vs.append(sim.state.v[0, 0])
    slope = np.polyfit(ts, vs, 1)[0]
    assert vs[-1] > 0  # still rolling
    assert -slope == pytest.approx(expected(g, R), rel=0.02)
    # rolling without slip throughout
    assert sim.state.omega[0, 1] * R == pytest.approx(sim.state.v[0, 0], rel=0.01)


def _pour(n_threads=1, rolling="epsd"):
    rng = np.random.default_rng(11)
    r, L = 0.002, 0.015
    g = np.stack(np.meshgrid(np.arange(6), np.arange(6), np.arange(4), indexing="ij"), -1).reshape(-1, 3)
    x = (g - np.array([2.5, 2.5, 0])) * 0.0045 + np.array([0, 0, 0.004]) + rng.uniform(-3e-4, 3e-4, g.shape)
    st = ParticleState.monodisperse(x, r, 2500, v=rng.normal(scale=0.1, size=x.shape))
    mat = Material(**SOFT, restitution=0.5, friction=0.5, rolling_friction=0.05, rolling_damping=0.3)
    lo, hi = (-L, -L, 0.0), (L, L, 0.05)
    p = SimulationParams(dt=1e-5, box_lo=lo, box_hi=hi, rolling_model=rolling, n_threads=n_threads)
    return Simulation(st, [mat], p, walls=WallSet.box(lo, hi, open_faces=("z+",)))


def test_restart_continues_the_identical_trajectory(tmp_path):
    ref = _pour()
    ref.run(1500)
    ref.save_restart(tmp_path / "r.npz")
    ref.run(800)
    again = Simulation.from_restart(tmp_path / "r.npz")
    again.run(300)
    again.run(500)  # split runs fuse differently but compute the same arithmetic
    assert again.step_count == ref.step_count
    assert ref.nlist.n_builds > 2 and ref.n_touching > 10
    for name in ("x", "v", "omega"):
        a, b = getattr(again.state, name), getattr(ref.state, name)
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))
    assert np.array_equal(again.nlist.hist[: again.nlist.n_pairs], ref.nlist.hist[: ref.nlist.n_pairs])


def _hopper_box(mode, top=0.06):
    """Particles in a box whose floor is a plug over a hole: open the plug and discharge
    (``top``: the height of the walls and the domain)."""
    rng = np.random.default_rng(4)
    r, L = 0.002, 0.012
    g = np.stack(np.meshgrid(np.arange(5), np.arange(5), np.arange(5), indexing="ij"), -1).reshape(-1, 3)
    x = (g - np.array([2, 2, 0])) * 0.0043 + np.array([0, 0, 0.0025]) + rng.uniform(-2e-4, 2e-4, g.shape)
    st = ParticleState.monodisperse(x, r, 2500)
    mat = Material(**SOFT, restitution=0.5, friction=0.3)
    walls = WallSet.box((-L, -L, 0.0), (L, L, top), open_faces=("z+", "z-"))
    walls.add(Plane((0, 0, 0), (0, 0, 1)), name="plug")
    lo, hi = (-L, -L, -0.03), (L, L, top)
    d = Discharge(mode=mode, outlet_z=-0.01, recycle_lo=(-0.008, -0.008), recycle_hi=(0.008, 0.008),
                  recycle_z=0.035)
    p = SimulationParams(dt=1e-5, box_lo=lo, box_hi=hi)
    return Simulation(st, [mat], p, walls=walls, discharge=d)


def test_discharged_mass_equals_removed_particles_times_mass():
    sim = _hopper_box("remove")
    n0, m = sim.state.n_particles, sim.state.mass[0]
    sim.run(1000)
    assert sim.state.n_particles == n0  # plug closed
    sim.open_plug("plug")
    sim.run(5000)
    removed = n0 - sim.state.n_particles
    assert removed > 20
    assert sim.n_escaped == 0
    assert sim.n_discharged == removed
    assert sim.discharged_mass == pytest.approx(removed * m, rel=1e-12)
    rec = sim.discharge_record()
    assert rec[-1, 1] == pytest.approx(sim.discharged_mass) and np.all(np.diff(rec[:, 1]) > 0)


def test_recycling_conserves_particle_count():
    sim = _hopper_box("recycle")
    n0 = sim.state.n_particles
    ids0 = np.sort(sim.state.ids)
    sim.open_plug("plug")
    sim.run(6000)
    assert sim.n_discharged > 20
    assert sim.state.n_particles == n0 and sim.n_escaped == 0
    assert np.array_equal(np.sort(sim.state.ids), ids0)


def test_discharge_record_holds_each_grains_free_fall_crossing_time():
    """Grains falling freely from rest cross outlet_z at t = sqrt(2 h / g). They are taken out at
    the next list rebuild (here forced by a wide skin to come 2-10 ms after both crossings, so
    neither crossing rebuilds the list by itself), yet each is logged at its own crossing time."""
    g, h = 9.81, 0.01
    x = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.004]])
    exact = np.sqrt(2 * (h + x[:, 2]) / g)
    st = ParticleState.monodisperse(x.copy(), 0.002, 2500)
    p = SimulationParams(dt=1e-5, box_lo=(-0.05, -0.05, -0.2), box_hi=(0.05, 0.05, 0.05), skin=0.03)
    sim = Simulation(st, [Material(**SOFT)], p, discharge=Discharge(mode="remove", outlet_z=-h))
    sim.run(3000)
    assert sim.n_discharged == 0 and sim.state.n_particles == 2
    sim.run(3000)
    rec = sim.discharge_record()
    assert rec.shape == (2, 3)
    assert np.allclose(rec[:, 0], exact, rtol=0, atol=1e-9)  # velocity Verlet is exact in free fall
    assert np.array_equal(rec[:, 2], [1, 2]) and rec[-1, 1] == pytest.approx(sim.discharged_mass)
    assert sim.state.n_particles == 0
    assert sim.n_rebuilds == 2  # the first build and the one (displacement) that took both out


@pytest.mark.parametrize("mode", ["remove", "recycle"])
def test_callbacks_and_callers_never_see_a_grain_below_the_outlet(mode):
    sim = _hopper_box(mode)
    sim.run(1000)
    sim.open_plug("plug")
    lowest = []
    sim.run(5000, callback=lambda s: lowest.append(s.state.x[:, 2].min()), every=25)
    assert sim.n_discharged > 20 and len(lowest) == 200
    assert min(lowest) >= sim.discharge.outlet_z
    assert sim.state.x[:, 2].min() >= sim.discharge.outlet_z


def _recycle_noting_gaps(gaps):
    """Simulation._recycle that appends, after each recycling, every dropped grain's smallest gap
    to any other grain (brute force over all of them) to ``gaps``."""
    recycle = Simulation._recycle

    def recycle_and_check(self, idx):
        ids = self.state.ids[idx].copy()
        recycle(self, idx)  # its list rebuild may reorder the particles
        x, r = self.state.x, self.state.radius
        for i in np.nonzero(np.isin(self.state.ids, ids))[0]:
            gap = np.linalg.norm(x - x[i], axis=1) - (r + r[i])
            gap[i] = np.inf
            gaps.append(gap.min())

    return recycle_and_check


def test_recycled_grains_are_dropped_where_they_overlap_no_other_grain(monkeypatch):
    """Every drop spot is checked against all grains that could reach it (the check only looks at
    grains near the drop height): brute force over all pairs right after each recycling."""
    sim = _hopper_box("recycle")
    sim.run(1000)
    sim.open_plug("plug")
    checked = []
    monkeypatch.setattr(Simulation, "_recycle", _recycle_noting_gaps(checked))
    sim.run(6000)
    assert len(checked) > 20 and min(checked) >= 0.0


def test_recycling_past_a_full_drop_band_lifts_the_spot_and_overlaps_nothing(monkeypatch):
    """A fast discharge fills the drop band (the spots near the drop height) with dropped grains;
    recycling then raises the drop height by one diameter at a time, each spot checked against
    every grain. Made to happen here with a band of 4 spots at one height (no lift): every recycled
    grain is dropped where it overlaps no other (brute force), the count is conserved, and drops
    above the band happened."""
    import dem.simulation as simulation

    monkeypatch.setattr(simulation, "_DROP_TRIES", 4)
    monkeypatch.setattr(simulation, "_DROP_LIFTS", 0)
    sim = _hopper_box("recycle", top=0.12)
    n0 = sim.state.n_particles
    sim.run(1000)
    sim.open_plug("plug")
    lifted, checked = [], []
    above = Simulation._drop_above_band

    def above_and_note(self, i, z, *a):
        cand, z2 = above(self, i, z, *a)
        lifted.append(z2 - self._drop_z)
        return cand, z2

    monkeypatch.setattr(Simulation, "_drop_above_band", above_and_note)
    monkeypatch.setattr(Simulation, "_recycle", _recycle_noting_gaps(checked))
    sim.run(6000)
    assert sim.n_discharged > 20 and sim.state.n_particles == n0
    assert len(checked) == sim.n_discharged and min(checked) >= 0.0
    assert len(lifted) > 5 and max(lifted) >= 2 * 0.002 - 1e-12  # at least one diameter above the band


def _held_box(z_hold=0.012):
    """`_hopper_box` recycling with recycle_hold at ``z_hold`` [m], inside the poured bed."""
    sim = _hopper_box("recycle")
    sim.discharge = dataclasses.replace(sim.discharge, recycle_z=z_hold, recycle_hold=True)
    return sim


def test_held_recycling_drops_only_in_the_drop_layer_overlapping_nothing_and_keeps_every_grain(monkeypatch):
    """recycle_hold: a grain is dropped in the drop layer or waits; brute force over all pairs
    after each recycling finds no overlap of a dropped grain; grains waiting + in the domain are
    always all of them (ids included), and once the poured bed above the drop layer has drained
    no grain rises above the layer (two diameters)."""
    sim = _held_box()
    n0 = sim.state.n_particles
    sim.run(1000)
    sim.open_plug("plug")
    gaps, waiting, tops = [], [], []
    held = Simulation._recycle_hold

    def held_and_check(self, idx):
        before, leaving = set(self.state.ids.tolist()), self.state.ids[idx].copy()
        held(self, idx)
        x, r = self.state.x, self.state.radius
        dropped = np.isin(self.state.ids, leaving) | ~np.isin(self.state.ids, list(before))
        assert np.all(x[dropped, 2] >= self._drop_z) and np.all(x[dropped, 2] <= self._drop_z + 4 * r.max())
        for i in np.nonzero(dropped)[0]:
            gap = np.linalg.norm(x - x[i], axis=1) - (r + r[i])
            gap[i] = np.inf
            gaps.append(gap.min())
        waiting.append(self.n_waiting)
        ids = np.concatenate([self.state.ids, self._waiting.ids])
        assert np.array_equal(np.sort(ids), np.arange(n0))

    monkeypatch.setattr(Simulation, "_recycle_hold", held_and_check)
    sim.run(12000, callback=lambda s: tops.append(s.state.x[:, 2].max()), every=50)
    assert sim.n_discharged > 100 and len(gaps) > 50 and min(gaps) >= 0.0
    assert max(waiting) > 20 and sim.state.n_particles + sim.n_waiting == n0
    assert tops[0] > 0.019 and max(tops[-60:]) <= 0.012 + 4 * 0.002 + 1e-12  # the poured bed above has drained


def test_state_dict_copy_continues_a_held_recycling_with_its_waiting_grains():
    sim = _held_box()
    sim.open_plug("plug")
    sim.run(9000)
    assert sim.n_waiting > 0
    again = Simulation.from_state_dict(sim.state_dict())
    assert again.n_waiting == sim.n_waiting
    sim.run(2000)
    again.run(2000)
    assert np.array_equal(again.state.ids, sim.state.ids) and np.array_equal(again.state.x, sim.state.x)
    assert np.array_equal(again._waiting.ids, sim._waiting.ids)


def test_discharge_refuses_a_recycle_hold_that_is_not_a_flag():
    with pytest.raises(ValueError, match="recycle_hold"):
        Discharge(mode="recycle", recycle_lo=(0, 0), recycle_hi=(1, 1), recycle_hold="yes")


def test_recycling_without_room_up_to_the_box_top_names_the_box():
    sim = _hopper_box("recycle")
    sim._drop_z = 0.035
    stay = np.ones(sim.state.n_particles, bool)
    stay[0] = False
    with pytest.raises(RuntimeError, match=r"no free spot .* to the top of the box \(0.06 m\): raise box_hi z"):
        sim._drop_above_band(0, 0.0595, stay, np.array([0]), np.array([-0.008, -0.008]), np.array([0.008, 0.008]),
                             np.zeros(2))


def test_running_leaves_the_callers_position_and_velocity_arrays_untouched():
    x0 = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    v0 = np.array([[0.1, 0.0, 0.0], [0.0, 0.0, -0.1]])
    x, v = x0.copy(), v0.copy()
    st = ParticleState.monodisperse(x, 0.002, 2500, v=v)
    lo, hi = (-0.05, -0.05, -0.05), (0.05, 0.05, 0.05)
    sim = Simulation(st, [Material(**SOFT)], SimulationParams(dt=1e-5, box_lo=lo, box_hi=hi))
    sim.run(100)
    assert not np.allclose(sim.state.x, x0)  # the particles moved ...
    assert np.array_equal(x, x0) and np.array_equal(v, v0)  # ... the caller's arrays did not
    twin = st.copy()
    twin.x[0, 0] = 1.0
    assert st.x[0, 0] != 1.0


def test_nan_velocity_stops_with_step_and_particle_index():
    x = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.0, 0.01, 0]])
    st = ParticleState.monodisperse(x, 0.002, 2500)
    lo, hi = (-0.02, -0.02, -0.02), (0.02, 0.02, 0.02)
    sim = Simulation(st, [Material(**SOFT)], SimulationParams(dt=1e-6, box_lo=lo, box_hi=hi))
    sim.run(3)
    sim.state.omega[np.nonzero(sim.state.ids == 1)[0][0], 1] = np.inf
    with pytest.raises(SimulationDiverged, match=r"step 4: particle index \d+ \(id 1\)") as err:
        sim.run(10)
    assert err.value.step == 4 and err.value.particle_id == 1


def test_escapes_are_counted_not_crashed():
    """One sphere flies out of the open top of the box, one sits behind the floor plane."""
    x = np.array([[0, 0, 0.005], [0.0, 0.005, -0.0015]])
    st = ParticleState.monodisperse(x, 0.001, 2500, v=np.array([[0, 0, 5.0], [0, 0, 0]]))
    lo, hi = (-0.01, -0.01, -0.01), (0.01, 0.01, 0.01)
    walls = WallSet()
    walls.add(Plane((0, 0, 0), (0, 0, 1)))
    sim = Simulation(st, [Material(**SOFT)], SimulationParams(dt=1e-6, box_lo=lo, box_hi=hi, gravity=(0, 0, 0)),
                     walls=walls)
    sim.run(2000)
    assert sim.n_escaped == 2 and sim.state.n_particles == 0
    assert sorted(e[2] for e in sim.escape_log) == ["box", "wall"]


def test_snapshot_round_trip_and_wall_contacts(tmp_path):
    sim = _pour()
    sim.run(2000)
    snap = sim.snapshot()
    assert snap.has_contacts and snap.has_wall_contacts
    # the wall point lies on the floor; pair + wall forces + weight add up to each particle's force
    floor = snap.wall_id == sim.wall_names.index("z-")
    assert floor.sum() > 3 and np.allclose(snap.wall_point[floor, 2], 0.0, atol=1e-15)
    total = snap.mass[:, None] * np.asarray(sim.params.gravity)
    np.add.at(total, snap.pair_i, snap.force)
    np.add.at(total, snap.pair_j, -snap.force)
    np.add.at(total, snap.wall_i, snap.wall_force)
    assert np.allclose(total, sim.f, rtol=0, atol=1e-12 * np.abs(sim.f).max())
    path = snap.save(tmp_path / "s.npz")
    back = Snapshot.load(path)
    assert np.array_equal(back.force, snap.force) and np.array_equal(back.pair_i, snap.pair_i)
    out = sim.write_vtu(tmp_path / "p.vtu")
    import meshio
    assert meshio.read(out).points.shape == (sim.state.n_particles, 3)


def test_bad_input_is_rejected_before_any_kernel():
    st, lo, hi = random_cluster(n=10)
    with pytest.raises(ValueError, match="Rayleigh"):
        Simulation(st, [Material(**SOFT)], SimulationParams(dt=1e-4, box_lo=lo, box_hi=hi))
    with pytest.raises(ValueError, match="material"):
        bad = ParticleState.monodisperse(st.x, 0.002, 2500, material=2)
        Simulation(bad, [Material(**SOFT)], SimulationParams(dt=1e-6, box_lo=lo, box_hi=hi))
    with pytest.raises(ValueError, match="outside SimulationParams box"):
        Simulation(st, [Material(**SOFT)], SimulationParams(dt=1e-6, box_lo=(0, 0, 0), box_hi=(1, 1, 1)))


def _drop_on(walls, v_t=0.0, x0=0.001):
    mat = Material(**SOFT, restitution=0.5, friction=0.3)
    st = ParticleState.monodisperse(np.array([[x0, 0.002, 0.0021]]), 0.002, 2500,
                                    v=np.array([[v_t, 0.0, -0.5]]))
    p = SimulationParams(dt=2e-6, box_lo=(-0.05, -0.05, -0.01), box_hi=(0.05, 0.05, 0.05), gravity=(0, 0, 0))
    sim = Simulation(st, [mat], p, walls=walls)
    sim.run(3000)
    return sim


def _plane_and_mesh_floors():
    from dem.walls import TriangleMesh

    plane = WallSet()
    plane.add(Plane((0, 0, 0), (0, 0, 1)))
    mesh = WallSet()
    verts = np.array([[-0.04, -0.04, 0], [0.04, -0.04, 0], [0.04, 0.04, 0], [-0.04, 0.04, 0]])
    mesh.add(TriangleMesh(verts, np.array([[0, 1, 2], [0, 2, 3]])))
    return plane, mesh


def test_triangle_mesh_floor_acts_like_the_analytic_plane():
    """A flat two-triangle mesh gives the same contact as the plane: same rebound and spin."""
    plane, mesh = _plane_and_mesh_floors()
    a, b = _drop_on(plane), _drop_on(mesh)
    assert a.state.v[0, 2] == pytest.approx(0.25, rel=0.02)
    assert np.allclose(a.state.v, b.state.v, rtol=0, atol=1e-9)
    a, b = _drop_on(plane, v_t=0.3), _drop_on(mesh, v_t=0.3)
    assert abs(a.state.omega[0, 1]) > 1.0
    assert np.allclose(a.state.omega, b.state.omega, rtol=1e-6, atol=1e-9)


def test_sliding_across_a_mesh_edge_keeps_the_tangential_history():
    """The contact moves from one triangle to its coplanar neighbour during a sticking impact:
    the history is handed over (same wall), so the result equals the plane's."""
    plane, mesh = _plane_and_mesh_floors()
    a, b = _drop_on(plane, v_t=0.3, x0=0.0019), _drop_on(mesh, v_t=0.3, x0=0.0019)
    assert np.allclose(a.state.omega, b.state.omega, rtol=1e-6, atol=1e-9)


def test_collision_across_a_periodic_boundary():
    """Two spheres on either side of the periodic x boundary approach through it and rebound
    with the restitution coefficient, as without the boundary."""
    L, r = 0.02, 0.002
    mat = Material(**SOFT, restitution=0.5, friction=0.3)
    x = np.array([[-L / 2 + 0.0021, 0, 0], [L / 2 - 0.0021, 0, 0]])
    st = ParticleState.monodisperse(x, r, 2500, v=np.array([[-0.25, 0, 0], [0.25, 0, 0]]))
    p = SimulationParams(dt=2e-6, box_lo=(-L / 2, -L / 2, -L / 2), box_hi=(L / 2, L / 2, L / 2),
                         periodic=(True, True, True), gravity=(0, 0, 0))
    sim = Simulation(st, [mat], p)
    sim.run(4000)
    v = sim.state.v[np.argsort(sim.state.ids), 0]
    assert v[0] == pytest.approx(0.125, rel=0.02) and v[1] == pytest.approx(-0.125, rel=0.02)
    assert sim.n_escaped == 0 and np.all(np.abs(sim.state.x) <= L / 2)


def test_snapshot_arrays_round_trip_keeps_every_field_and_refuses_unknown_ones():
    from dem.snapshot import Snapshot

    rng = np.random.default_rng(3)
    snap = Snapshot(time=0.25, x=rng.random((4, 3)), v=rng.random((4, 3)), radius=np.full(4, 1e-3),
                    mass=np.full(4, 1e-5), pair_i=np.array([0, 1]), pair_j=np.array([2, 3]),
                    force=rng.random((2, 3)))
    arrays = snap.to_arrays()
    assert "omega" not in arrays and arrays["time"].shape == ()
    back = Snapshot.from_arrays(arrays)
    assert back.time == 0.25 and back.omega is None
    for name, value in arrays.items():
        np.testing.assert_array_equal(getattr(back, name), value)
    with pytest.raises(ValueError, match="unknown field"):
        Snapshot.from_arrays({**arrays, "colour": np.zeros(4)})


def test_state_dict_copy_continues_the_identical_discharge():
    ref = _hopper_box("remove")
    ref.run(300)
    ref.open_plug()
    ref.run(5500)  # the first grains reach the outlet height 10 mm below the plug
    state = ref.state_dict()
    assert set(state) == {"arrays", "meta"} and all(isinstance(v, np.ndarray) for v in state["arrays"].values())
    again = Simulation.from_state_dict(state)
    ref.run(1500)
    again.run(1500)
    assert again.step_count == ref.step_count and again.n_discharged == ref.n_discharged > 0
    np.testing.assert_array_equal(again.state.x, ref.state.x)
    np.testing.assert_array_equal(again.discharge_record(), ref.discharge_record())
    with pytest.raises(ValueError, match="walls differ"):
        Simulation.from_state_dict(state, walls=WallSet.box((-1, -1, -1), (1, 1, 1)))

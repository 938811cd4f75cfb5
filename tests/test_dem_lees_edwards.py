"""Lees–Edwards boundaries: neighbour search and minimum image under the sliding shift against an
independent numpy brute force over explicit sliding images, affine shear without relative
motion, momentum bookkeeping, restart of the shift, named errors."""

import itertools

import numpy as np
import pytest

from dem.neighbors import NeighborList, brute_force_pairs
from dem.params import Material, SimulationParams
from dem.simulation import Simulation
from dem.space import box_array, min_image_array
from dem.state import ParticleState


def sliding_image_pairs(x, r, skin, L, shift):
    """Reference: every image of the box at (a Lx + c shift, b Ly, c Lz), a, b, c in {-1, 0, 1}
    (plus a second x image so shifted images still cover the box), plain numpy, no minimum image."""
    out = set()
    for a, b, c in itertools.product((-2, -1, 0, 1, 2), (-1, 0, 1), (-1, 0, 1)):
        off = np.array([a * L[0] + c * shift, b * L[1], c * L[2]])
        d = np.linalg.norm(x[:, None, :] - (x[None, :, :] + off), axis=2)
        i, j = np.nonzero(d < r[:, None] + r[None, :] + skin)
        out |= {(int(p), int(q)) if p < q else (int(q), int(p)) for p, q in zip(i, j) if p != q}
    return out


@pytest.mark.parametrize("shift_cells", [0.0, 0.37, 1.0, 2.61, 4.999])
def test_sheared_neighbour_list_equals_brute_force_over_sliding_images(shift_cells):
    rng = np.random.default_rng(7)
    n = 500
    L = np.array([0.05, 0.03, 0.045])
    x = rng.random((n, 3)) * L
    r = rng.uniform(0.0008, 0.002, n)
    skin = 0.0008
    cell = 2 * r.max() + skin
    shift = (shift_cells * cell) % L[0]  # non-multiples of the cell size included
    nl = NeighborList(skin, np.zeros(3), L, (True, True, True), shift=shift)
    nl.build(x, r)
    got = {tuple(p) for p in nl.pairs().tolist()}
    ref = sliding_image_pairs(x, r, skin, L, shift)
    assert len(ref) > 200
    assert got == ref
    brute = {tuple(p) for p in brute_force_pairs(x, r, skin, box_array(L, shift), np.ones(3, np.bool_)).tolist()}
    assert brute == ref


def test_min_image_with_shift_is_a_sliding_image_inside_the_half_box():
    """The result is d minus one image offset (a Lx + c shift, b Ly, c Lz) with integers a, b, c,
    and lies in the half box along every axis."""
    rng = np.random.default_rng(3)
    L = np.array([1.0, 0.8, 1.2])
    shift = 0.3
    d = (rng.random((300, 3)) - 0.5) * 2 * L
    got = min_image_array(d, L, (True, True, True), shift)
    off = d - got
    c = off[:, 2] / L[2]
    b = off[:, 1] / L[1]
    a = (off[:, 0] - np.round(c) * shift) / L[0]
    for k in (a, b, c):
        assert np.allclose(k, np.round(k), atol=1e-12)
    assert np.abs(c).max() >= 1  # images across z occur
    assert np.all(np.abs(got) <= 0.5 * L + 1e-12)


def _glass():
    return Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5, friction=0.5)


def _lattice_cell(nx=6, ny=4, nz=6, d=3e-3, gap=0.98):
    """A simple cubic lattice of touching-or-not grains filling a periodic box."""
    a = d / gap
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5) * a
    L = np.array([nx, ny, nz]) * a
    return x, L


def test_affine_shear_across_the_sliding_boundary_has_no_relative_contact_motion():
    """Grains of an overlapping simple cubic lattice moving with the affine field
    v_x = γ̇ (z - L_z/2): every vertically stacked pair slides at γ̇ a (a the lattice spacing),
    including the pairs across the sliding z faces -- only thanks to the ± γ̇ L_z velocity of
    the images (without it they would slide at γ̇ (a - L_z)). So after one step all vertical
    pairs carry the same tangential spring (as do all pairs of one orientation), and the forces
    on each grain cancel: the velocities stay affine."""
    d = 3e-3
    x, L = _lattice_cell(gap=1.01)  # overlapping lattice: every neighbour pair touches
    mat = _glass()
    rate = 20.0
    dt = 0.2 * mat.rayleigh_time(0.5 * d)
    p = SimulationParams(dt=dt, box_lo=(0, 0, 0), box_hi=tuple(L), periodic=(True, True, True),
                         gravity=(0, 0, 0), shear_rate=rate)
    st = ParticleState.monodisperse(x, 0.5 * d, mat.density)
    st.v[:, 0] = rate * (x[:, 2] - 0.5 * L[2])
    sim = Simulation(st, [mat], p)
    sim.run(1)
    m = sim.nlist.n_pairs
    touching = sim.nlist.touch[:m] != 0
    assert touching.sum() == 3 * len(x)  # the simple cubic lattice: 3 contacts per grain
    pairs = sim.nlist.pairs()[touching]
    sep = min_image_array(sim.state.x[pairs[:, 0]] - sim.state.x[pairs[:, 1]], L, (True,) * 3,
                          sim.lees_edwards_shift)
    vertical = np.abs(sep[:, 2]) > 0.5 * d
    across = vertical & (np.abs(sim.state.x[pairs[:, 0], 2] - sim.state.x[pairs[:, 1], 2]) > 0.5 * L[2])
    assert vertical.sum() == len(x) and across.sum() == 4 * 6  # one layer of pairs across z
    spring = sim.nlist.hist[:m][touching, 0:3]
    mag = np.linalg.norm(spring, axis=1)
    assert mag[vertical].min() > 0
    # the lattice is translation invariant: every pair of one orientation carries the same spring
    # (the grains also spin up equally, which loads the x-pairs' springs along z)
    axis = np.argmax(np.abs(sep), axis=1)
    for a in range(3):
        assert np.ptp(mag[axis == a]) <= 1e-9 * mag[vertical].max()
    # the forces cancel on every grain: the x velocities keep the affine field
    x0 = x[sim.state.ids]  # the simulation may reorder the grains (ids are stable)
    assert np.allclose(sim.state.v[:, 0], rate * (x0[:, 2] - 0.5 * L[2]), atol=1e-12, rtol=0)


def _sheared_gas(rate=30.0, n_threads=1, seed=2):
    from dem.insertion import Box, random_packing

    d = 3e-3
    L = np.array([7 * d, 4 * d, 7 * d])
    n = 90
    x = random_packing(Box((0, 0, 0), tuple(L)), np.full(n, 0.5 * d), seed=seed, periodic=(True,) * 3,
                       period=tuple(L))
    mat = _glass()
    dt = 0.19 * mat.rayleigh_time(0.5 * d)
    p = SimulationParams(dt=dt, box_lo=(0, 0, 0), box_hi=tuple(L), periodic=(True, True, True),
                         gravity=(0, 0, 0), shear_rate=rate, n_threads=n_threads)
    st = ParticleState.monodisperse(x, 0.5 * d, mat.density)
    st.v[:, 0] = rate * (x[:, 2] - 0.5 * L[2])
    st.v += np.random.default_rng(seed).normal(scale=0.01, size=st.v.shape)
    return Simulation(st, [mat], p), L


def test_x_momentum_changes_only_by_the_boundary_velocity_jumps():
    """Lab-frame velocities: pair forces conserve momentum to round-off, and a grain that
    crosses the top (bottom) face loses (gains) m γ̇ L_z of x momentum. Count the crossings
    from the unwrapped z motion and compare."""
    sim, L = _sheared_gas()
    rate = sim.params.shear_rate

    def by_id():
        s = sim.state
        o = np.argsort(s.ids)
        return s.x[o, 2].copy(), s.mass[o].copy()

    p0 = float((sim.state.mass * sim.state.v[:, 0]).sum())
    scale = float((sim.state.mass * np.abs(sim.state.v[:, 0])).sum())
    z_prev, mass = by_id()
    jumps, n_cross = 0.0, 0
    for _ in range(60):
        sim.run(20)  # a grain moves far less than L_z / 2 in 20 steps
        z, _m = by_id()
        k = np.round((z - z_prev) / L[2])  # -1: crossed the top face (re-entered at the bottom)
        jumps += float((mass * k).sum() * rate * L[2])
        n_cross += int(np.abs(k).sum())
        z_prev = z
    p1 = float((sim.state.mass * sim.state.v[:, 0]).sum())
    assert n_cross > 0  # the test must see crossings
    assert p1 - p0 == pytest.approx(jumps, abs=1e-9 * scale)


def test_shear_shift_advances_and_survives_restart(tmp_path):
    sim, L = _sheared_gas()
    dt = sim.params.dt
    sim.run(200)
    expect = (sim.params.shear_rate * L[2] * 200 * dt) % L[0]
    assert sim.lees_edwards_shift == pytest.approx(expect, rel=1e-9)
    saved = sim.lees_edwards_shift
    sim.save_restart(tmp_path / "r.npz")
    sim.run(300)
    again = Simulation.from_restart(tmp_path / "r.npz")
    assert again.lees_edwards_shift == saved
    again.run(300)
    assert again.lees_edwards_shift == sim.lees_edwards_shift
    assert np.array_equal(again.state.x, sim.state.x)
    assert np.array_equal(again.state.v, sim.state.v)


def test_lees_edwards_needs_periodic_x_and_z_and_a_large_enough_cell():
    with pytest.raises(ValueError, match="shear_rate"):
        SimulationParams(dt=1e-5, periodic=(True, True, False), shear_rate=1.0)
    d = 3e-3
    L = np.array([2.5 * d, 4 * d, 6 * d])  # less than 3 cut-offs along x
    x = np.array([[0.5 * d, d, d], [1.6 * d, 2.5 * d, 4 * d]])
    mat = _glass()
    p = SimulationParams(dt=0.2 * mat.rayleigh_time(0.5 * d), box_lo=(0, 0, 0), box_hi=tuple(L),
                         periodic=(True, True, True), shear_rate=5.0)
    with pytest.raises(ValueError, match="Lees–Edwards stencil"):
        Simulation(ParticleState.monodisperse(x, 0.5 * d, mat.density), [mat], p)


def test_snapshot_branch_vectors_are_sliding_minimum_images():
    """Every touching contact's branch vector is shorter than the sum of the radii, also for the
    contacts across the sliding z faces of a sheared overlapping lattice (a plain periodic
    minimum image gives them an extra x component of about the shift)."""
    d = 3e-3
    x, L = _lattice_cell(gap=1.05)
    mat = _glass()
    rate = 100.0
    p = SimulationParams(dt=0.19 * mat.rayleigh_time(0.5 * d), box_lo=(0, 0, 0), box_hi=tuple(L),
                         periodic=(True, True, True), gravity=(0, 0, 0), shear_rate=rate)
    st = ParticleState.monodisperse(x, 0.5 * d, mat.density)
    st.v[:, 0] = rate * (x[:, 2] - 0.5 * L[2])
    sim = Simulation(st, [mat], p)
    sim.run(30)
    assert sim.lees_edwards_shift > 0.5 * d  # > sqrt(d^2 - a^2): a plain image would not touch
    snap = sim.snapshot()
    r = snap.radius
    length = np.linalg.norm(snap.branch, axis=1)
    raw_dz = snap.x[snap.pair_i, 2] - snap.x[snap.pair_j, 2]
    assert np.sum(np.abs(raw_dz) > 0.5 * L[2]) >= 20  # contacts across the z faces
    assert np.all(length < r[snap.pair_i] + r[snap.pair_j])

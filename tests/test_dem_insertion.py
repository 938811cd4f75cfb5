"""Insertion: random packings are overlap-free (brute-force pair check), entirely inside their
region (checked on points sampled over each sphere's surface), complete, reproducible, and
refuse impossible requests with errors that name the field."""

import numpy as np
import pytest

from dem.insertion import (
    Box, ConeRegion, CylinderRegion, RevolvedRegion, WedgeRegion, check_overlaps, layer_batches,
    points_inside, polydisperse_radii, random_packing, worst_overlap,
)
from dem.walls import Plane, WallSet


def brute_force_min_gap(x, r, period=None):
    """Smallest surface gap over all pairs (negative = overlap), O(n^2)."""
    d = x[:, None, :] - x[None, :, :]
    if period is not None:
        for a, L in enumerate(period):
            if L:
                d[..., a] -= L * np.round(d[..., a] / L)
    dist = np.linalg.norm(d, axis=-1)
    gap = dist - (r[:, None] + r[None, :])
    np.fill_diagonal(gap, np.inf)
    return gap.min()


def sphere_surface_points(x, r, n_dir=100, seed=0):
    v = np.random.default_rng(seed).normal(size=(n_dir, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    return (x[:, None, :] + r[:, None, None] * v[None]).reshape(-1, 3)


def inside_revolved(points, z_prof, r_prof, tol=1e-12):
    rho = np.hypot(points[:, 0], points[:, 1])
    z = points[:, 2]
    return (z >= z_prof[0] - tol) & (z <= z_prof[-1] + tol) & (rho <= np.interp(z, z_prof, r_prof) + tol)


def test_box_packing_is_overlap_free_inside_and_complete():
    r = np.full(400, 0.002)
    lo, hi = np.array([-0.02, -0.02, 0.0]), np.array([0.02, 0.02, 0.05])
    x = random_packing(Box(lo, hi), r, seed=7)
    assert x.shape == (400, 3)
    assert brute_force_min_gap(x, r) >= 0.0
    assert np.all(x - r[:, None] >= lo) and np.all(x + r[:, None] <= hi)


def test_polydisperse_conical_hopper_packing_stays_inside_the_cone_and_cylinder():
    z_prof, r_prof = np.array([0.0, 0.04, 0.1]), np.array([0.008, 0.035, 0.035])
    region = RevolvedRegion(z_prof, r_prof)
    r = polydisperse_radii(500, 0.0015, 0.003, seed=1)
    x = random_packing(region, r, seed=2)
    assert brute_force_min_gap(x, r) >= 0.0
    assert inside_revolved(sphere_surface_points(x, r), z_prof, r_prof).all()
    assert points_inside(region, x, r).all()


def test_cone_and_cylinder_region_helpers_are_revolved_profiles():
    cone = ConeRegion(0.0, 0.1, 0.01, 0.05)
    cyl = CylinderRegion(0.05, 0.0, 0.1)
    assert cone.volume() == pytest.approx(np.pi * 0.1 / 3 * (0.01**2 + 0.01 * 0.05 + 0.05**2))
    assert cyl.volume() == pytest.approx(np.pi * 0.05**2 * 0.1)


def test_periodic_wedge_packing_has_no_overlap_across_the_periodic_depth():
    depth = 0.016
    region = WedgeRegion([0.0, 0.05, 0.1], [0.006, 0.04, 0.04], 0.0, depth)
    r = np.full(600, 0.002)
    x = random_packing(region, r, seed=3, periodic=(False, True, False), period=(0.0, depth, 0.0))
    assert brute_force_min_gap(x, r, period=(0, depth, 0)) >= 0.0
    assert np.all((x[:, 1] >= 0) & (x[:, 1] < depth))
    half = np.interp(x[:, 2], [0.0, 0.05, 0.1], [0.006, 0.04, 0.04])
    assert np.all(np.abs(x[:, 0]) + r <= half + 1e-12)  # lower bound of the exact condition
    # the depth is periodic, not walled: centres closer than one radius to y = 0 and y = depth exist
    assert x[:, 1].min() < 0.002 and x[:, 1].max() > depth - 0.002


def test_same_seed_same_packing_different_seed_different():
    region = Box((0, 0, 0), (0.03, 0.03, 0.03))
    r = np.full(200, 0.0015)
    a = random_packing(region, r, seed=11)
    b = random_packing(region, r, seed=11)
    c = random_packing(region, r, seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_obstacles_and_walls_are_avoided():
    region = Box((0, 0, 0), (0.03, 0.03, 0.03))
    bed = random_packing(region, np.full(150, 0.0015), seed=1)
    r = np.full(150, 0.0015)
    walls = WallSet()
    walls.add(Plane((0, 0, 0.012), (1, 0, 1)), name="slope")  # particles above the slope only
    x = random_packing(region, r, seed=2, obstacles_x=bed, obstacles_radius=np.full(150, 0.0015), walls=walls)
    both = np.vstack([bed, x])
    assert brute_force_min_gap(both, np.full(300, 0.0015)) >= 0.0
    assert np.all(walls.clearance(x, r) >= 0.0)


def test_too_high_fraction_is_refused_naming_radii():
    region = Box((0, 0, 0), (0.02, 0.02, 0.02))
    r = np.full(400, 0.0015)  # solid fraction 0.71
    with pytest.raises(ValueError, match="radii.*fraction"):
        random_packing(region, r)


def test_sphere_wider_than_region_is_refused_naming_radii():
    with pytest.raises(ValueError, match="radii.*wider"):
        random_packing(CylinderRegion(0.001, 0.0, 0.1), np.full(3, 0.0015))


def test_exhausted_attempts_report_the_count_placed():
    region = Box((0, 0, 0), (0.02, 0.02, 0.02))
    r = np.full(180, 0.0015)  # fraction 0.32: allowed, but not with 3 attempts per sphere
    with pytest.raises(ValueError, match="radii: placed only"):
        random_packing(region, r, max_attempts=3)


def test_overlap_check_names_the_pair_and_respects_tolerance():
    x = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0019, 0.0, 0.0]])
    r = np.full(3, 0.001)
    worst, i, j = worst_overlap(x, r)
    assert {i, j} == {0, 2}
    assert worst == pytest.approx(0.1)
    with pytest.raises(ValueError, match="particles 0 and 2"):
        check_overlaps(x, r, tolerance=0.01)
    check_overlaps(x, r, tolerance=0.2)  # within tolerance: no error


def test_overlap_check_sees_periodic_images():
    x = np.array([[0.0, 0.0005, 0.0], [0.0, 0.0095, 0.0]])  # 1 mm apart through y = 0 / 0.01
    r = np.full(2, 0.001)
    assert worst_overlap(x, r)[0] == 0.0
    worst, _, _ = worst_overlap(x, r, periodic=(False, True, False), period=(1.0, 0.01, 1.0))
    assert worst == pytest.approx(1.0)


def test_layer_batches_cover_every_particle_within_the_batch_fraction():
    region = Box((0, 0, 0), (0.02, 0.02, 0.02))
    r = polydisperse_radii(1000, 0.001, 0.0015, seed=4)
    batches = layer_batches(region, r, fraction=0.2)
    np.testing.assert_array_equal(np.concatenate(batches), np.arange(1000))
    for b in batches:
        assert np.sum(4 / 3 * np.pi * r[b] ** 3) <= 0.2 * region.volume()
    assert len(batches) > 1


@pytest.mark.parametrize("make, field", [
    (lambda: Box((0, 0, 0), (1, -1, 1)), "hi"),
    (lambda: RevolvedRegion([0, 0], [1, 1]), "z"),
    (lambda: RevolvedRegion([0, 1], [-1, 1]), "radius"),
    (lambda: WedgeRegion([0, 1], [1, 1], 1.0, 0.0), "y_max"),
    (lambda: polydisperse_radii(10, 0.002, 0.001), "radius_min"),
    (lambda: random_packing(Box((0, 0, 0), (1, 1, 1)), [0.01, -0.01]), "radii"),
])
def test_bad_insertion_input_raises_naming_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_first_free_spot_is_the_first_candidate_a_kd_tree_finds_clear():
    """The recycling's compiled drop-spot search against scipy's periodic kd-tree: the first
    candidate with no sphere centre within r + r_j (minimum image along the periodic x axis)."""
    from scipy.spatial import cKDTree

    from dem.insertion import first_free_spot

    rng = np.random.default_rng(3)
    L = np.array([0.05, 0.05, 0.05])
    px = rng.uniform(0, 1, (900, 3)) * L
    r, pr = 0.002, np.full(900, 0.002)
    cands = rng.uniform(0, 1, (400, 3)) * L
    periodic = np.array([True, False, False])
    got = first_free_spot(cands, r, px, pr, periodic, L, 0)
    # the kd-tree wants every axis periodic: pad the open axes with a box twice as long
    box = np.where(periodic, L, 4 * L)
    tree = cKDTree(px + np.where(periodic, 0, L), boxsize=box)
    clear = [not tree.query_ball_point(c + np.where(periodic, 0, L), r + 0.002 - 1e-15) for c in cands]
    assert got == clear.index(True) and got > 0  # the first few are taken
    assert first_free_spot(cands[:got], r, px, pr, periodic, L, 0) == -1
    assert first_free_spot(cands, r, px, pr, periodic, L, got + 1) == clear.index(True, got + 1)

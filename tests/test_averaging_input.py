"""Bad input raises a ValueError naming the problem, before any compiled code runs."""

import numpy as np
import pytest

from _averaging_synthetic import random_cloud
from dem.averaging import Kernel, DepthAveraged, TimeVolumeAverage, VolumeAverage, WeightedTimeVolumeAverage, coarse_grain

D = 0.002


@pytest.fixture()
def snap():
    return random_cloud(60, [0, 0, 0], [0.01, 0.01, 0.01], radius=D / 2, seed=31,
                        walls=[(2, 0.0)])


@pytest.mark.parametrize("width", [0.0, -0.001])
def test_zero_or_negative_width_is_rejected(snap, width):
    with pytest.raises(ValueError, match=r"Kernel.width = .* must be finite and > 0"):
        coarse_grain(snap, [[0.005, 0.005, 0.005]], kernel=Kernel("gaussian", width))


def test_points_outside_the_particle_region_raise_naming_the_point(snap):
    pts = np.array([[0.005, 0.005, 0.005], [1.0, 1.0, 1.0]])
    with pytest.raises(ValueError, match=r"1 of 2 points are outside the particle region.*point 1"):
        coarse_grain(snap, pts, fields=("density",))
    res = coarse_grain(snap, pts, fields=("density", "velocity"), outside="nan")
    assert np.isfinite(res.fields["density"][0]) and np.isnan(res.fields["density"][1])
    assert np.all(np.isnan(res.fields["velocity"][1]))


def test_stress_without_contact_data_raises(snap):
    snap.pair_i = snap.pair_j = snap.force = snap.branch = None
    with pytest.raises(ValueError, match="has no contact data"):
        coarse_grain(snap, [[0.005, 0.005, 0.005]], fields=("stress",))
    # particle fields still work, and fields=None silently drops the stress fields
    res = coarse_grain(snap, [[0.005, 0.005, 0.005]])
    assert "density" in res.fields and "stress" not in res.fields


def test_mismatched_contact_arrays_raise(snap):
    snap.force = snap.force[:-1]
    with pytest.raises(ValueError, match=r"force has shape .* expected"):
        coarse_grain(snap, [[0.005, 0.005, 0.005]], fields=("stress",))


def test_contact_index_out_of_range_raises(snap):
    snap.pair_j = snap.pair_j.copy()
    snap.pair_j[0] = snap.n_particles
    with pytest.raises(ValueError, match=r"pair_j has indices outside"):
        coarse_grain(snap, [[0.005, 0.005, 0.005]], fields=("stress",))


def test_incomplete_wall_contacts_raise(snap):
    snap.wall_point = None
    with pytest.raises(ValueError, match="wall contacts need wall_i, wall_force and wall_point"):
        coarse_grain(snap, [[0.005, 0.005, 0.005]], fields=("stress",))


def test_nan_positions_raise(snap):
    snap.x[3, 1] = np.nan
    with pytest.raises(ValueError, match="x contains NaN"):
        coarse_grain(snap, [[0.005, 0.005, 0.005]], fields=("density",))


def test_wrong_point_shape_and_negative_radius_raise(snap):
    with pytest.raises(ValueError, match=r"points must have shape \(n, 3\)"):
        coarse_grain(snap, np.zeros((5, 2)))
    with pytest.raises(ValueError, match="axisymmetric points need r >= 0"):
        coarse_grain(snap, [[-0.001, 0.005]], "axisymmetric")


def test_unknown_names_raise(snap):
    with pytest.raises(ValueError, match="unknown field name"):
        coarse_grain(snap, [[0.005, 0.005, 0.005]], fields=("pressur",))
    with pytest.raises(ValueError, match="coordinates = 'polar' is not known"):
        coarse_grain(snap, [[0.005, 0.005, 0.005]], "polar")
    with pytest.raises(ValueError, match="not a known kernel"):
        coarse_grain(snap, [[0.005, 0.005, 0.005]], kernel="box")


def test_plane_needs_a_periodic_depth(snap):
    with pytest.raises(ValueError, match="not periodic in y"):
        coarse_grain(snap, [[0.005, 0.005]], "plane")
    res = coarse_grain(snap, [[0.005, 0.005]], DepthAveraged(depth=0.01), fields=("density",))
    assert res.fields["density"][0] > 0


def test_batches_and_empty_input_raise(snap):
    with pytest.raises(ValueError, match=r"n_batches = 3 must be in \[1, 2\]"):
        coarse_grain([snap, snap], [[0.005, 0.005, 0.005]], n_batches=3)
    with pytest.raises(ValueError, match="snapshots is empty"):
        coarse_grain([], [[0.005, 0.005, 0.005]])
    with pytest.raises(ValueError, match="not a dem.snapshot.Snapshot"):
        coarse_grain([snap, "frame"], [[0.005, 0.005, 0.005]])


def test_the_three_seed_classes_are_presets(snap):
    p = [[0.005, 0.005, 0.005]]
    va = VolumeAverage(width=D)(snap, p)
    tva = TimeVolumeAverage(width=D)([snap, snap], p)
    wtva = WeightedTimeVolumeAverage(kernel="lucy", width=D)([snap, snap], p)
    assert va.kernel.name == "heaviside" and tva.kernel.name == "heaviside"
    assert wtva.kernel.name == "lucy"
    assert va.fields["density"] == pytest.approx(tva.fields["density"])  # same snapshot twice
    assert np.all(tva.errors["density"] == 0.0)
    with pytest.raises(ValueError, match="WeightedTimeVolumeAverage.kernel"):
        WeightedTimeVolumeAverage(kernel="heaviside")

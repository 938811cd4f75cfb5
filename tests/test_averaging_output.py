"""VTU output (meshio round trip) and quick-look plots of coarse-grained fields."""

import json

import meshio
import numpy as np
import pytest

from _averaging_synthetic import random_cloud
from dem.averaging import Kernel, DepthAveraged, coarse_grain, to_continuum_stress
from dem.averaging.output import plot_field, plot_profile, regular_grid, write_vtu

D = 0.002


@pytest.fixture(scope="module")
def plane_result():
    snap = random_cloud(300, [0, 0, 0], [0.012, 0.006, 0.012], radius=D / 2, seed=51,
                        periodic=(False, True, False), walls=[(2, 0.0)])
    pts, shape = regular_grid([0.002, 0.001], [0.01, 0.011], (9, 11))
    return coarse_grain([snap, snap], pts, "plane", Kernel("gaussian", D)), shape


def test_vtu_on_a_regular_grid_round_trips_fields_and_writes_parameters(plane_result, tmp_path):
    res, shape = plane_result
    path = write_vtu(res, tmp_path / "cg.vtu", grid_shape=shape)
    mesh = meshio.read(path)
    assert mesh.cells[0].type == "quad" and len(mesh.cells[0].data) == 8 * 10
    assert np.allclose(mesh.point_data["density"], res.fields["density"])
    assert np.allclose(mesh.point_data["stress"].reshape(-1, 3, 3), res.fields["stress"])
    assert "stress_error" in mesh.point_data
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["kernel"] == "gaussian" and meta["width"] == pytest.approx(D)
    assert meta["stress_sign"] == "compression-positive"


def test_vtu_with_finite_element_cells(plane_result, tmp_path):
    res, shape = plane_result
    tri = np.array([[0, 1, 9], [1, 10, 9]])
    path = write_vtu(res, tmp_path / "fem.vtu", cells=[("triangle", tri)])
    assert meshio.read(path).cells[0].type == "triangle"
    with pytest.raises(ValueError, match="does not match"):
        write_vtu(res, tmp_path / "bad.vtu", grid_shape=(3, 3))


def test_continuum_stress_is_tension_positive(plane_result):
    res, _ = plane_result
    assert np.array_equal(res.continuum_stress(), -res.fields["stress"])
    assert np.array_equal(to_continuum_stress(res.fields["stress"]), -res.fields["stress"])


def test_quick_look_plots_write_png(plane_result, tmp_path):
    res, shape = plane_result
    plot_field(res, "density", path=tmp_path / "rho.png", grid_shape=shape)
    plot_field(res, "stress", component="zz", path=tmp_path / "szz.png")
    plot_profile(res, "pressure", axis=1, path=tmp_path / "p.png")
    for f in ("rho.png", "szz.png", "p.png"):
        assert (tmp_path / f).stat().st_size > 1000
    with pytest.raises(ValueError, match="give component="):
        plot_field(res, "velocity")

"""DepthAveraged and axisymmetric fields are the y- and θ-averages of the 3D (cartesian) fields."""

import numpy as np
import pytest

from _averaging_synthetic import random_cloud
from dem.averaging import Kernel, DepthAveraged, coarse_grain

D = 0.002
LINEAR = ("density", "momentum", "contact_stress", "wall_contact_stress", "wall_traction")


def _close(a, b, rel):
    scale = np.abs(b).max()
    return np.abs(a - b).max() <= rel * scale


@pytest.mark.parametrize("name,rel", [("lucy", 1e-5), ("gaussian", 1e-4)])
def test_plane_average_equals_depth_average_of_3d_fields(name, rel):
    Ly = 0.008
    snap = random_cloud(300, [0, 0, 0], [0.012, Ly, 0.012], radius=D / 2, seed=21,
                        periodic=(False, True, False), walls=[(2, 0.0)])
    k = Kernel(name, D)
    rng = np.random.default_rng(22)
    xz = np.column_stack([rng.uniform(0, 0.012, 12), rng.uniform(0, 0.012, 12)])
    xz[:3, 1] = rng.uniform(0, 0.5 * D, 3)  # next to the wall
    plane = coarse_grain(snap, xz, "plane", k, fields=LINEAR)
    assert plane.coordinates.depth == pytest.approx(Ly)
    ny = 48
    ys = (np.arange(ny) + 0.5) * Ly / ny
    pts3 = np.array([[x, y, z] for x, z in xz for y in ys])
    full = coarse_grain(snap, pts3, "cartesian", k, fields=LINEAR)
    for f in LINEAR:
        avg = full.fields[f].reshape((len(xz), ny) + full.fields[f].shape[1:]).mean(axis=1)
        assert _close(plane.fields[f], avg, rel), f


def _cyl(theta):
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros((len(theta), 3, 3))
    R[:, 0, 0], R[:, 0, 1] = c, s
    R[:, 1, 0], R[:, 1, 1] = -s, c
    R[:, 2, 2] = 1.0
    return R


@pytest.mark.parametrize("name,rel", [("lucy", 1e-5), ("gaussian", 2e-4)])
def test_axisymmetric_average_equals_ring_average_of_3d_fields(name, rel):
    """Cylindrical components of the 3D fields averaged over θ, including points near the axis."""
    R0 = 0.009
    snap = random_cloud(400, [-R0, -R0, 0], [R0, R0, 0.012], radius=D / 2, seed=23,
                        walls=[(2, 0.0)])
    k = Kernel(name, D)
    rz = np.array([[0.0, 0.006], [0.3 * D, 0.004], [1.5 * D, 0.008], [0.004, 0.0005],
                   [0.006, 0.006], [0.008, 0.003]])
    axi = coarse_grain(snap, rz, "axisymmetric", k, fields=LINEAR)
    nt = 128
    th = 2 * np.pi * (np.arange(nt) + 0.5) / nt
    pts3 = np.array([[r * np.cos(t), r * np.sin(t), z] for r, z in rz for t in th])
    full = coarse_grain(snap, pts3, "cartesian", k, fields=LINEAR)
    Rm = _cyl(np.tile(th, len(rz)))
    for f in LINEAR:
        a = full.fields[f]
        if a.ndim == 2:
            a = np.einsum("nab,nb->na", Rm, a)
        elif a.ndim == 3:
            a = np.einsum("nab,nbc,ndc->nad", Rm, a, Rm)
        avg = a.reshape((len(rz), nt) + a.shape[1:]).mean(axis=1)
        assert _close(axi.fields[f], avg, rel), f


def test_plane_points_have_two_columns():
    snap = random_cloud(50, [0, 0, 0], [0.01, 0.01, 0.01], radius=D / 2, contacts=False,
                        periodic=(False, True, False))
    with pytest.raises(ValueError, match=r"points must have shape \(n, 2\)"):
        coarse_grain(snap, np.zeros((4, 3)), "plane")

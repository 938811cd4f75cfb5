"""Each kernel integrates to one, numerically, in each coordinate system; scalar law checks."""

import math

import numpy as np
import pytest

from _averaging_synthetic import grid, single_particle
from dem.averaging import Axisymmetric, Kernel, DepthAveraged, coarse_grain
from dem.averaging.kernels import kernel_value

W = 0.002  # kernel width [m]
KERNELS = ["gaussian", "lucy", "heaviside"]
# midpoint-rule tolerance: the Heaviside kernel is a jump, the cut Gaussian has a 1 % jump
TOL = {"gaussian": 2e-3, "lucy": 2e-4, "heaviside": 1.5e-2}


@pytest.mark.parametrize("name", KERNELS)
def test_kernel_radial_integral_is_one(name):
    """4π ∫ φ(d) d² dd = 1 by a fine trapezoid rule on the profile alone."""
    k = Kernel(name, W)
    d = np.linspace(0.0, k.cutoff * (1 - 1e-12), 200001)
    val = np.trapezoid(4 * np.pi * d**2 * kernel_value(k, d), d)
    assert val == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("name", KERNELS)
def test_kernel_width_is_per_direction_standard_deviation(name):
    k = Kernel(name, W)
    d = np.linspace(0.0, k.cutoff * (1 - 1e-12), 200001)
    second = np.trapezoid(4 * np.pi * d**4 * kernel_value(k, d), d) / 3.0
    expected = 0.916 if name == "gaussian" else 1.0  # the shifted cut Gaussian is narrower
    assert math.sqrt(second) / W == pytest.approx(expected, abs=0.01)


@pytest.mark.parametrize("name", KERNELS)
def test_kernel_integrates_to_one_cartesian(name):
    x0 = np.array([0.31, -0.17, 0.07]) * W
    snap = single_particle(x0)
    k = Kernel(name, W)
    c = k.cutoff * 1.05
    pts, dv = grid(x0 - c, x0 + c, 64 if name != "heaviside" else 90)
    res = coarse_grain(snap, pts, "cartesian", k, fields=("density",), outside="nan")
    total = np.nansum(res.fields["density"]) * dv
    assert total / snap.mass.sum() == pytest.approx(1.0, abs=TOL[name])


@pytest.mark.parametrize("name", KERNELS)
def test_kernel_integrates_to_one_plane(name):
    depth = 0.01
    x0 = np.array([0.2 * W, 0.003, -0.4 * W])
    snap = single_particle(x0)
    k = Kernel(name, W)
    c = k.cutoff * 1.05
    pts, da = grid(x0[[0, 2]] - c, x0[[0, 2]] + c, 200)
    res = coarse_grain(snap, pts, DepthAveraged(depth=depth), k, fields=("density",), outside="nan")
    total = np.nansum(res.fields["density"]) * da * depth
    assert total / snap.mass.sum() == pytest.approx(1.0, abs=TOL[name] / 5)


@pytest.mark.parametrize("name", KERNELS)
@pytest.mark.parametrize("r0_over_w", [0.0, 1.3, 12.0])
def test_kernel_integrates_to_one_axisymmetric(name, r0_over_w):
    """Particles on the axis, with a ring overlapping the axis, and far from it."""
    theta = 0.7
    r0 = r0_over_w * W
    x0 = np.array([r0 * math.cos(theta), r0 * math.sin(theta), 0.001])
    snap = single_particle(x0)
    k = Kernel(name, W)
    c = k.cutoff * 1.05
    rlo = max(r0 - c, 0.0)
    pts, da = grid(np.array([rlo, x0[2] - c]), np.array([r0 + c, x0[2] + c]), 200)
    res = coarse_grain(snap, pts, Axisymmetric(), k, fields=("density",), outside="nan")
    total = np.nansum(res.fields["density"] * 2 * np.pi * pts[:, 0]) * da
    assert total / snap.mass.sum() == pytest.approx(1.0, abs=TOL[name] / 5)


def test_kernel_rejects_nonpositive_width():
    for bad in (0.0, -1e-3, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="Kernel.width"):
            Kernel("gaussian", bad)


def test_kernel_rejects_unknown_name():
    with pytest.raises(ValueError, match="not a known kernel"):
        Kernel("cubic", W)

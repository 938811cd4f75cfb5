"""The measured inertial number of the coarse-graining is the one law (hopperfem.material) where
p > 0 and NaN where p <= 0 (empty or unconfined points)."""

import numpy as np

from dem.averaging.fields import inertial_number
from hopperfem.material import inertial_number as law


def test_measured_inertial_number_value_and_mask():
    rho_s = 2500.0
    # gamma_dot = 10 1/s, d = 1 mm, p / rho_s = 1e-4 m^2/s^2: I = 10 * 1e-3 / 1e-2 = 1
    gamma = np.array([10.0, 10.0, 10.0, 0.0, np.nan])
    p = np.array([1e-4 * rho_s, 0.0, -5.0, 0.0, 3.0])
    I = inertial_number(gamma, p, 1e-3, rho_s)
    assert np.isclose(I[0], 1.0, rtol=1e-14)
    assert np.all(np.isnan(I[1:]))
    # where p > 0 it is the law itself
    q = np.linspace(1.0, 100.0, 7)
    g = np.linspace(0.0, 30.0, 7)
    np.testing.assert_array_equal(inertial_number(g, q, 2e-3, rho_s), law(g, q, 2e-3, rho_s))
    # the law's own convention at p <= 0 is not the measured one
    assert np.isinf(law(10.0, 0.0, 1e-3, rho_s))

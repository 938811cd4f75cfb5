"""hopperfem.kinematics against hand-computed tensors: simple shear, radial expansion, stress."""

import numpy as np
import pytest

from hopperfem import kinematics as k


def test_simple_shear_has_shear_rate_du_dz_and_no_volume_change():
    rate = 3.0  # u_x = rate z
    grad = np.array([[0.0, rate], [0.0, 0.0]])
    d = k.strain(grad, np.array([0.5, 0.0]), np.array([1.0, 2.0]), axisymmetric=False)
    np.testing.assert_allclose(d, [0.0, 0.0, 0.0, 1.5])  # (xx, zz, tt, xz)
    assert np.sqrt(k.shear_rate_squared(d)) == pytest.approx(rate)
    assert k.trace(d) == 0.0


def test_radial_expansion_has_the_hoop_term_only_when_axisymmetric():
    # u_r = a r: D_rr = a, D_tt = u_r / r = a, div u = 2 a
    a, r = 0.7, 0.25
    grad = np.array([[a, 0.0], [0.0, 0.0]])
    value, x = np.array([a * r, 0.0]), np.array([r, 0.1])
    axi = k.strain(grad, value, x, axisymmetric=True)
    plane = k.strain(grad, value, x, axisymmetric=False)
    np.testing.assert_allclose(axi, [a, 0.0, a, 0.0])
    np.testing.assert_allclose(plane, [a, 0.0, 0.0, 0.0])
    assert k.trace(axi) == pytest.approx(2 * a)
    np.testing.assert_allclose(k.deviator(axi), [a / 3, -2 * a / 3, a / 3, 0.0])


def test_stress_is_minus_p_identity_plus_two_eta_d_and_its_traction():
    d = np.array([0.1, -0.3, 0.2, 0.4])
    s = k.stress(d, 5.0, 2.0)
    np.testing.assert_allclose(s, [-4.6, -6.2, -4.2, 1.6])
    assert -k.trace(s) / 3 == pytest.approx(5.0 - 2.0 * 2.0 * k.trace(d) / 3)
    n = np.array([0.6, 0.8])
    np.testing.assert_allclose(k.traction(s, n), [-4.6 * 0.6 + 1.6 * 0.8, 1.6 * 0.6 - 6.2 * 0.8])
    # the double contraction counts the shear twice and equals the Mandel dot product
    e = np.array([1.0, 2.0, 3.0, 4.0])
    assert k.ddot(d, e) == pytest.approx(np.dot(d * k.TO_MANDEL, e * k.TO_MANDEL))

"""hopperfem.wall_contact: the regularized Coulomb law's limits and derivative, the return to
the Coulomb cone, the penalty pressure."""

import numpy as np
import pytest

from hopperfem import wall_contact as wc


def test_slip_direction_is_a_smoothed_sign_with_the_exact_derivative():
    s = np.array([-1.0, -1e-3, 0.0, 2e-4, 5.0])
    phi, dphi = wc.slip_direction(s, 1e-6)
    np.testing.assert_allclose(phi, [-1.0, -1.0, 0.0, 1.0, 1.0], atol=2e-5)
    assert 1.0 - phi[3] == pytest.approx(0.5 * (1e-6 / 2e-4) ** 2, rel=1e-3)  # 1 - eps^2 / (2 s^2)
    h = 1e-9
    x = np.linspace(-3e-6, 3e-6, 7)
    fd = (wc.slip_direction(x + h, 1e-6)[0] - wc.slip_direction(x - h, 1e-6)[0]) / (2 * h)
    np.testing.assert_allclose(wc.slip_direction(x, 1e-6)[1], fd, rtol=1e-5)
    # a sliding wall carries mu_w times the pressure, against the slip
    assert wc.friction_traction(0.3, 200.0, 1.0, 1e-6) == -0.3 * 200.0 * wc.slip_direction(1.0, 1e-6)[0]


def test_coulomb_return_sticks_inside_and_slides_on_the_cone():
    tau, sliding, _ = wc.coulomb_return(np.array([1.0, -5.0, 5.0]), np.array([10.0, 10.0, -10.0]), 0.3)
    np.testing.assert_allclose(tau, [1.0, -3.0, 3.0])
    assert list(sliding) == [False, True, True]


def test_penalty_pressure_pushes_but_pulls_only_when_bilateral():
    gap = np.array([-1e-6, 0.0, 2e-6])
    t_uni, on_uni = wc.penalty_pressure(gap, 1e9, unilateral=True)
    t_bi, on_bi = wc.penalty_pressure(gap, 1e9, unilateral=False)
    np.testing.assert_allclose(t_uni, [0.0, 0.0, 2e3])
    np.testing.assert_allclose(t_bi, [-1e3, 0.0, 2e3])
    assert list(on_uni) == [False, True, True] and on_bi.all()


def test_wall_tangent_points_up_the_wall_and_outward_on_a_flat_bottom():
    h = np.sqrt(0.5)
    normal = np.array([[h, -h, 0.0, 0.0, 1.0], [-h, -h, -1.0, -1.0, 0.0]])
    x = np.array([[0.3, -0.3, 0.2, -0.2, 0.5], [0.1, 0.1, 0.0, 0.0, 0.7]])
    t = wc.tangent_away_from_outlet(normal, x)
    np.testing.assert_allclose(t, [[h, -h, 1.0, -1.0, 0.0], [h, h, 0.0, 0.0, 1.0]])

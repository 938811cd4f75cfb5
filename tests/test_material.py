"""Material laws: limits and physics of mu(I), Drucker–Prager, Bingham; derivatives by finite
differences; bounds; bad inputs name the parameter."""

import math

import numpy as np
import pytest

from hopperfem.drucker_prager import drucker_prager_constants
from hopperfem.material import (GLASS_BEADS, GLASS_BEADS_3MM, Bingham, mu_of_I, DruckerPrager, MuI, Newtonian,
                                FLOOR_FACTOR, Regularization, inertial_number, material_from_dict,
                                viscosity_floor)

REG = Regularization(epsilon=1e-3)


def test_mu_of_i_stress_ratio_tends_to_mu_s_when_slow_and_mu_2_when_fast():
    m = GLASS_BEADS_3MM
    p = np.array([1000.0, 1000.0, 1000.0])
    rate = np.array([1e-6, 1.0, 1e7])  # quasi-static, I ~ 5e-3 .. free-fall like
    eta = m.viscosity(rate**2, p, Regularization(epsilon=1e-12)).eta
    ratio = eta * rate / p  # tau_bar / p
    assert ratio[0] == pytest.approx(0.38, rel=1e-3)
    assert ratio[-1] == pytest.approx(0.64, rel=1e-3)
    # at I = I_0 the friction is halfway (independent statement of the law's shape)
    rate_half = m.I_0 * math.sqrt(p[0] / m.particle_density) / m.grain_diameter
    eta_half = m.viscosity(np.array([rate_half**2]), p[:1], Regularization(epsilon=1e-12)).eta
    assert eta_half[0] * rate_half / p[0] == pytest.approx(0.5 * (0.38 + 0.64), rel=1e-9)


def test_inertial_number_definition():
    assert inertial_number(2.0, 2500.0 * 4.0, 1e-3, 2500.0) == pytest.approx(2.0 * 1e-3 / 2.0)


def test_inertial_number_is_infinite_without_confinement_and_mu_of_i_then_gives_mu_2():
    I = inertial_number(np.array([1.0, 1.0, 0.0, 0.0]), np.array([0.0, -5.0, 0.0, -5.0]),
                        1e-3, 2500.0)
    assert np.isinf(I[0]) and np.isinf(I[1])  # sheared, p <= 0: the limit p -> 0+
    assert I[2] == 0.0 and I[3] == 0.0  # at rest: I = 0
    np.testing.assert_allclose(GLASS_BEADS.mu(I), [0.64, 0.64, 0.38, 0.38])
    assert mu_of_I(np.inf, 0.38, 0.64, 0.279) == 0.64


def test_the_flow_law_has_the_friction_of_the_shared_mu_of_i_at_every_pressure():
    """eta |gamma_dot| / p of MuI equals mu_of_I(inertial_number) (the one law), p = 0 included."""
    m = GLASS_BEADS_3MM
    rate = np.array([0.5, 3.0, 40.0, 7.0])
    p = np.array([2000.0, 50.0, 1.0, 0.0])
    reg = Regularization(epsilon=1e-12)
    eta = m.viscosity(rate**2, p, reg).eta
    mu = mu_of_I(inertial_number(rate, p, m.grain_diameter, m.particle_density), 0.38, 0.64, 0.279)
    np.testing.assert_allclose(eta[:3] * rate[:3] / p[:3], mu[:3], rtol=1e-10)
    assert mu[3] == pytest.approx(0.64) and eta[3] == 0.0
    assert m.constants == GLASS_BEADS.__class__(0.38, 0.64, 0.279)


@pytest.mark.parametrize("material", [
    GLASS_BEADS_3MM, DruckerPrager(0.5, 10.0, 1500.0, viscous_part=0.1), Bingham(5.0, 0.2, 1000.0)])
def test_viscosity_derivatives_match_finite_differences(material):
    rng = np.random.default_rng(2)
    gsq = rng.uniform(1e-2, 400.0, 50)
    p = rng.uniform(1.0, 5000.0, 50)
    reg = Regularization(epsilon=0.3, eta_min=0.2, eta_max=300.0)
    v = material.viscosity(gsq, p, reg)
    h_g, h_p = 1e-6 * gsq, 1e-6 * p
    d_g = (material.viscosity(gsq + h_g, p, reg).eta - material.viscosity(gsq - h_g, p, reg).eta) / (2 * h_g)
    d_p = (material.viscosity(gsq, p + h_p, reg).eta - material.viscosity(gsq, p - h_p, reg).eta) / (2 * h_p)
    np.testing.assert_allclose(v.d_gamma_sq, d_g, rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(v.d_pressure, d_p, rtol=1e-5, atol=1e-12)


def test_viscosity_stays_within_the_smooth_floor_and_cap():
    reg = Regularization(epsilon=1e-9, eta_min=0.5, eta_max=100.0)
    p = np.array([0.0, 1e-9, 1.0, 1e6])
    eta = GLASS_BEADS_3MM.viscosity(np.full(4, 1e-12), p, reg).eta
    assert np.all(eta >= 0.5) and np.all(eta <= 100.5)
    assert eta[0] == pytest.approx(0.5)  # zero pressure: the floor
    assert eta[-1] == pytest.approx(100.5, rel=1e-6)  # rigid and loaded: the cap


def test_drucker_prager_from_friction_angle_uses_the_shared_matching():
    dp = DruckerPrager.from_friction_angle(30.0, 100.0, 1500.0, matching="outer")
    mu, k = drucker_prager_constants(math.radians(30.0), 100.0, "outer")
    assert (dp.friction, dp.cohesion) == (mu, k)
    # yield: tau_bar = eta |gamma_dot| -> mu p + k at large rates
    p, rate = 2000.0, 50.0
    eta = dp.viscosity(np.array([rate**2]), np.array([p]), Regularization(epsilon=1e-9)).eta[0]
    assert eta * rate == pytest.approx(mu * p + k, rel=1e-9)


def test_default_floor_is_a_fraction_of_rho_sqrt_g_d_three_halves():
    reg = GLASS_BEADS_3MM.default_regularization()
    scale = 1500.0 * math.sqrt(9.81) * 0.003**1.5
    assert viscosity_floor(1500.0, 0.003) == pytest.approx(scale)
    assert reg.eta_min == pytest.approx(FLOOR_FACTOR * scale)
    assert GLASS_BEADS_3MM.bulk_density == pytest.approx(1500.0)


@pytest.mark.parametrize("kwargs, name", [
    (dict(mu_2=0.3), "mu_2"), (dict(I_0=0.0), "I_0"), (dict(grain_diameter=-1.0), "grain_diameter"),
    (dict(particle_density=0.0), "particle_density"), (dict(solid_fraction=1.2), "solid_fraction"),
    (dict(mu_s=-0.1), "mu_s"),
])
def test_bad_mu_of_i_parameters_raise_naming_the_parameter(kwargs, name):
    base = dict(mu_s=0.38, mu_2=0.64, I_0=0.279, grain_diameter=3e-3, particle_density=2500.0)
    with pytest.raises(ValueError, match=name):
        MuI(**{**base, **kwargs})


@pytest.mark.parametrize("build, name", [
    (lambda: DruckerPrager(0.5, 0.0, -1.0), "density"),
    (lambda: DruckerPrager(0.0, 0.0, 1500.0), "friction"),
    (lambda: DruckerPrager(0.5, -1.0, 1500.0), "cohesion"),
    (lambda: Bingham(-1.0, 1.0, 1.0), "yield_stress"),
    (lambda: Newtonian(0.0, 1.0), "viscosity"),
    (lambda: Regularization(epsilon=0.0), "epsilon"),
    (lambda: material_from_dict({"law": "unknown"}), "law"),
    (lambda: material_from_dict({"law": "mu_of_I", "mu_s": 0.4}), "mu_of_I"),
])
def test_bad_material_inputs_raise_naming_the_parameter(build, name):
    with pytest.raises(ValueError, match=name):
        build()


def test_material_from_dict_builds_each_law():
    assert material_from_dict({"law": "glass_beads"}) == GLASS_BEADS_3MM
    dp = material_from_dict({"law": "drucker_prager", "friction_angle_deg": 30.0, "cohesion_mc": 0.0,
                             "bulk_density": 1500.0})
    assert dp.friction == pytest.approx(0.5)
    assert material_from_dict({"law": "newtonian", "viscosity": 1.0, "bulk_density": 2.0}).bulk_density == 2.0

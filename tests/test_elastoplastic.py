"""Drucker–Prager return mapping: yield surface, flow rule, consistent tangent, apex, bad input."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from hopperfem.elastoplastic import (
    APEX,
    CONE,
    ELASTIC,
    ElastoPlasticMaterial,
    PlasticState,
    elastic_tangent,
    pressure,
    return_map,
    tau_bar,
    yield_function,
)

SAND = dict(youngs_modulus=20e6, poisson_ratio=0.3, friction_angle_deg=30.0, bulk_density=1600.0)


def _compressed_state(n, seed=0, scale=1e4):
    """n points with admissible compressive stresses (4, n)."""
    rng = np.random.default_rng(seed)
    stress = np.zeros((4, n))
    stress[:3] = -scale * (1.0 + rng.random((3, n)) * 0.2)
    stress[3] = 0.05 * scale * rng.standard_normal(n)
    state = PlasticState.zeros((n,))
    state.stress = stress
    return state


def _shearing_increments(n, seed=1, size=2e-3):
    rng = np.random.default_rng(seed)
    de = size * rng.standard_normal((4, n))
    return de


@pytest.mark.parametrize("psi", [0.0, 10.0, 30.0])
@pytest.mark.parametrize("cohesion", [0.0, 2e3])
def test_plastic_return_lies_on_yield_surface(psi, cohesion):
    mat = ElastoPlasticMaterial(**SAND, dilatancy_angle_deg=psi, cohesion=cohesion)
    state = _compressed_state(400)
    stress, _, new = return_map(_shearing_increments(400), state, mat)
    cone = new.mode == CONE
    assert cone.sum() > 100  # the increments are large enough to yield most points
    f = yield_function(stress, mat)
    scale = np.abs(stress).max()
    assert np.all(np.abs(f[cone]) < 1e-10 * scale)
    assert np.all(f < 1e-10 * scale)  # every returned stress is admissible
    assert np.all(tau_bar(stress[:, cone]) > 0.0)


@pytest.mark.parametrize("psi", [0.0, 15.0, 30.0])
def test_plastic_strain_follows_the_dilatant_flow_rule(psi):
    """d eps_p = dgamma (s / (2 tau_bar) + beta I / 3): volume change beta * dgamma, shear along s."""
    mat = ElastoPlasticMaterial(**SAND, dilatancy_angle_deg=psi)
    state = _compressed_state(200, seed=3)
    stress, _, new = return_map(_shearing_increments(200, seed=4), state, mat)
    cone = new.mode == CONE
    dep = new.plastic_strain[:, cone]
    dgam = new.eq_plastic_strain[cone]
    volumetric = dep[0] + dep[1] + dep[2]
    np.testing.assert_allclose(volumetric, mat.beta_dp * dgam, rtol=1e-9, atol=1e-15)
    s = stress[:, cone].copy()
    s[:3] += pressure(stress[:, cone])
    expected_dev = dgam * s / (2.0 * tau_bar(stress[:, cone]))
    dev = dep.copy()
    dev[:3] -= volumetric / 3.0
    np.testing.assert_allclose(dev, expected_dev, rtol=1e-8, atol=1e-14)
    if psi == 0.0:
        assert mat.beta_dp == 0.0
    else:
        assert mat.beta_dp < mat.mu_dp or psi == mat.friction_angle_deg


def test_associated_return_is_the_closest_point_in_the_energy_norm():
    """For psi = phi the update minimises (sigma - trial) : C^-1 : (sigma - trial) on f <= 0."""
    mat = ElastoPlasticMaterial(**SAND, dilatancy_angle_deg=30.0, cohesion=1e3)
    state = _compressed_state(5, seed=7)
    stress, _, new = return_map(_shearing_increments(5, seed=8), state, mat)
    C = elastic_tangent(mat)
    trial = state.stress + C @ _shearing_increments(5, seed=8)
    # energy metric on the tensor-component vectors (shear counted twice)
    weight = np.diag([1.0, 1.0, 1.0, 2.0])
    metric = weight @ np.linalg.inv(C)
    for q in np.flatnonzero(new.mode != ELASTIC):
        t = trial[:, q] / 1e4

        def distance(x, t=t):
            d = x - t
            return d @ metric @ d * 1e8

        cons = {"type": "ineq", "fun": lambda x: -yield_function(1e4 * x[:, None], mat)[0] / 1e4}
        best = minimize(distance, stress[:, q] / 1e4 * 0.9 + 0.1 * t, constraints=[cons],
                        method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
        np.testing.assert_allclose(stress[:, q], 1e4 * best.x, atol=2e-3 * np.abs(t).max() * 1e4)


@pytest.mark.parametrize("psi", [0.0, 20.0, 30.0])
def test_consistent_tangent_matches_finite_difference_of_the_update(psi):
    mat = ElastoPlasticMaterial(**SAND, dilatancy_angle_deg=psi, cohesion=500.0)
    state = _compressed_state(60, seed=11)
    de = _shearing_increments(60, seed=12)
    _, tangent, new = return_map(de, state, mat)
    assert {ELASTIC, CONE} <= set(np.unique(new.mode))
    h = 1e-8
    for j in range(4):
        dp, dm = de.copy(), de.copy()
        dp[j] += h
        dm[j] -= h
        sp, _, newp = return_map(dp, state, mat)
        sm, _, newm = return_map(dm, state, mat)
        same = (newp.mode == new.mode) & (newm.mode == new.mode)
        fd = (sp - sm) / (2 * h)
        err = np.abs(fd[:, same] - tangent[:, j, same])
        assert err.max() < 1e-5 * mat.youngs_modulus, (j, err.max())
    if psi != 30.0:  # non-associated flow gives a non-symmetric tangent
        cone = np.flatnonzero(new.mode == CONE)[0]
        D = tangent[:, :, cone] * np.array([1.0, 1.0, 1.0, 2.0])[:, None]
        assert np.abs(D - D.T).max() > 1e-3 * mat.youngs_modulus


def test_elastic_steps_are_untouched():
    mat = ElastoPlasticMaterial(**SAND, dilatancy_angle_deg=5.0)
    state = _compressed_state(50, seed=21)
    state.plastic_strain[:] = 1e-4
    state.eq_plastic_strain[:] = 3e-4
    de = 1e-6 * np.random.default_rng(22).standard_normal((4, 50))
    stress, tangent, new = return_map(de, state, mat)
    C = elastic_tangent(mat)
    assert np.all(new.mode == ELASTIC)
    np.testing.assert_array_equal(stress, state.stress + np.einsum("ij,jn->in", C, de))
    np.testing.assert_array_equal(tangent, np.broadcast_to(C[:, :, None], tangent.shape))
    np.testing.assert_array_equal(new.plastic_strain, state.plastic_strain)
    np.testing.assert_array_equal(new.eq_plastic_strain, state.eq_plastic_strain)
    # the elastic tangent is the isotropic Hooke law: uniaxial strain gives sigma_xx/sigma_zz = nu/(1-nu)
    s = C @ np.array([0.0, -1e-3, 0.0, 0.0])
    assert s[0] / s[1] == pytest.approx(mat.poisson_ratio / (1 - mat.poisson_ratio), rel=1e-12)
    assert s[3] == 0.0 and C[3, 3] == pytest.approx(2 * mat.youngs_modulus / (2 * 1.3))


@pytest.mark.parametrize("cohesion", [0.0, 3e3])
def test_apex_return_for_tension_beyond_the_cone(cohesion):
    mat = ElastoPlasticMaterial(**SAND, dilatancy_angle_deg=10.0, cohesion=cohesion)
    state = PlasticState.zeros((3,))
    de = np.array([[1e-3, 1e-3, 2e-3], [1e-3, 1e-3, 1e-3], [1e-3, 1.2e-3, 1e-3],
                   [0.0, 1e-5, 2e-5]])
    stress, tangent, new = return_map(de, state, mat)
    assert np.all(new.mode == APEX)
    apex = mat.k_dp / mat.mu_dp
    np.testing.assert_allclose(stress, np.array([[apex] * 3] * 3 + [[0.0] * 3]), atol=1e-12)
    assert np.all(tangent == 0.0)
    assert np.all(np.isfinite(new.plastic_strain))
    # the plastic strain takes up all of the increment beyond the apex stress
    C = elastic_tangent(mat)
    np.testing.assert_allclose(C @ (de - new.plastic_strain), stress, atol=1e-6)
    # pure hydrostatic tension (tau_trial = 0) does not divide by zero
    s0, t0, n0 = return_map(np.array([[1e-3], [1e-3], [1e-3], [0.0]]), PlasticState.zeros((1,)), mat)
    assert n0.mode[0] == APEX and np.all(np.isfinite(s0)) and np.all(t0 == 0.0)


def test_cone_return_near_apex_stays_on_the_cone():
    """A trial just inside the cone-return region keeps tau_bar >= 0 and f = 0."""
    mat = ElastoPlasticMaterial(**SAND)
    state = PlasticState.zeros((1,))
    de = np.array([[-1e-4], [-1e-4], [-1e-4], [5e-4]])
    stress, _, new = return_map(de, state, mat)
    assert new.mode[0] == CONE
    assert abs(yield_function(stress, mat)[0]) < 1e-8 * np.abs(stress).max()


@pytest.mark.parametrize(
    "field, value",
    [
        ("poisson_ratio", 0.5),
        ("poisson_ratio", -1.0),
        ("youngs_modulus", 0.0),
        ("youngs_modulus", -1.0),
        ("friction_angle_deg", 0.0),
        ("friction_angle_deg", 90.0),
        ("dilatancy_angle_deg", 31.0),
        ("dilatancy_angle_deg", -1.0),
        ("cohesion", -1.0),
        ("bulk_density", 0.0),
        ("matching", "nonsense"),
    ],
)
def test_bad_material_input_names_the_field(field, value):
    kwargs = dict(SAND, **{field: value})
    with pytest.raises(ValueError, match=field):
        ElastoPlasticMaterial(**kwargs)


def test_dilatancy_uses_the_same_matching_as_friction():
    for matching in ("plane_strain_isochoric", "outer"):
        mat = ElastoPlasticMaterial(**SAND, dilatancy_angle_deg=30.0, matching=matching)
        assert mat.beta_dp == mat.mu_dp
    mat = ElastoPlasticMaterial(**SAND, dilatancy_angle_deg=12.0)
    assert mat.beta_dp == pytest.approx(math.sin(math.radians(12.0)))


def test_constant_volume_simple_shear_mobilises_sin_phi():
    """Plane-strain simple shear at constant volume of a non-dilatant material from an
    oedometric state: the stress becomes isotropic plus shear with tau/sigma_n = sin(phi)
    (Davis 1968 for psi = 0, which the plane-strain isochoric matching reproduces)."""
    mat = ElastoPlasticMaterial(**SAND, dilatancy_angle_deg=0.0)
    state = PlasticState.zeros((1,))
    k0 = mat.poisson_ratio / (1 - mat.poisson_ratio)
    state.stress[:, 0] = [-k0 * 1e4, -1e4, -k0 * 1e4, 0.0]
    step = np.array([[0.0], [0.0], [0.0], [2e-5]])
    for _ in range(2000):
        _, _, state = return_map(step, state, mat)
    s = state.stress[:, 0]
    assert state.mode[0] == CONE
    np.testing.assert_allclose(s[:3], s[1], rtol=1e-6)  # isotropic normal stresses
    assert s[3] / -s[1] == pytest.approx(math.sin(math.radians(30.0)), rel=1e-6)
    assert pressure(state.stress)[0] == pytest.approx((1 + 2 * k0) / 3 * 1e4, rel=1e-9)

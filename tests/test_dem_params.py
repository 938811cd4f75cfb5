"""dem.params: validation messages and derived constants."""

import math

import numpy as np
import pytest

from dem.params import (Discharge, Material, SimulationParams, effective_shear_modulus,
                        effective_youngs_modulus, hertz_collision, pair_table, PC_BETA, PC_MU,
                        restitution_beta)

GLASS = dict(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=2500.0)


@pytest.mark.parametrize("field, value", [
    ("youngs_modulus", 0.0), ("youngs_modulus", -1.0), ("poisson_ratio", 0.5), ("poisson_ratio", -0.1),
    ("restitution", 0.0), ("restitution", 1.2), ("friction", -0.1), ("particle_density", 0.0),
    ("rolling_friction", -1e-3), ("normal_damping", -0.1),
])
def test_material_rejects_out_of_range_naming_field_and_value(field, value):
    kw = dict(GLASS, **{field: value})
    with pytest.raises(ValueError, match=rf"Material\.{field} = {value!r}"):
        Material(**kw)


def test_simulation_params_reject_unknown_model_and_bad_dt():
    with pytest.raises(ValueError, match="contact_model"):
        SimulationParams(dt=1e-5, contact_model="hooke")
    with pytest.raises(ValueError, match="rolling_model"):
        SimulationParams(dt=1e-5, rolling_model="sticky")
    with pytest.raises(ValueError, match=r"SimulationParams\.dt = -1e-05"):
        SimulationParams(dt=-1e-5)
    with pytest.raises(ValueError, match="box_hi"):
        SimulationParams(dt=1e-5, box_lo=(0, 0, 0), box_hi=(1, 0, 1))


def test_time_step_above_rayleigh_fraction_is_an_error_unless_overridden():
    m = Material(**GLASS)
    r = np.array([0.002])
    t_r = m.rayleigh_time(0.002)
    # independent evaluation of the Rayleigh time for these numbers: G = E/(2(1+nu))
    g = 5e6 / 2.6
    assert t_r == pytest.approx(math.pi * 0.002 * math.sqrt(2500 / g) / (0.1631 * 0.3 + 0.8766), rel=1e-12)
    SimulationParams(dt=0.19 * t_r).check_time_step([m], r, np.array([0]))
    with pytest.raises(ValueError, match="Rayleigh"):
        SimulationParams(dt=0.21 * t_r).check_time_step([m], r, np.array([0]))
    SimulationParams(dt=0.5 * t_r, allow_large_dt=True).check_time_step([m], r, np.array([0]))


def test_effective_moduli_of_like_materials():
    m = Material(**GLASS)
    assert effective_youngs_modulus(m, m) == pytest.approx(5e6 / (2 * (1 - 0.09)), rel=1e-14)
    # G* of like materials = G / (2 (2 - nu)) with G = E / (2 (1 + nu))
    assert effective_shear_modulus(m, m) == pytest.approx((5e6 / 2.6) / (2 * 1.7), rel=1e-14)


def test_restitution_beta_limits_and_pair_table_mixing():
    assert restitution_beta(1.0) == 0.0
    assert restitution_beta(0.5) < restitution_beta(0.9) < 0.0
    a = Material(**GLASS, friction=0.2, restitution=0.4)
    b = Material(**GLASS, friction=0.6, restitution=0.8)
    t = pair_table([a, b])
    assert t[0, 1, PC_MU] == pytest.approx(0.4) and t[1, 0, PC_MU] == pytest.approx(0.4)
    assert t[0, 1, PC_BETA] == pytest.approx(restitution_beta(0.6))


def test_hertz_collision_time_constant():
    """t_c = 2.9432 delta_max / v (Johnson's integral)."""
    m = Material(**GLASS)
    h = hertz_collision(m, m, 0.001, 1e-4, 1.0)
    assert h["duration"] / (h["overlap"] / 1.0) == pytest.approx(2.9432, abs=1e-4)


def test_discharge_recycle_needs_a_region():
    with pytest.raises(ValueError, match="recycle_lo"):
        Discharge(mode="recycle")
    with pytest.raises(ValueError, match="mode"):
        Discharge(mode="vanish")


def test_material_density_is_an_alias_of_the_particle_density():
    from dataclasses import asdict, replace

    m = Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0)
    assert m == Material(**GLASS) and m.density == m.particle_density == 2500.0
    assert "density" not in asdict(m) and replace(m, particle_density=2000.0).density == 2000.0
    with pytest.raises(ValueError, match="not both"):
        Material(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=2500.0, density=2500.0)
    with pytest.raises(ValueError, match="particle_density is required"):
        Material(youngs_modulus=5e6, poisson_ratio=0.3)


def test_default_time_step_is_the_rayleigh_fraction_of_the_smallest_rayleigh_time():
    from dem.simulation import Simulation
    from dem.state import ParticleState

    glass = Material(**GLASS)
    x = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    state = ParticleState.spheres(x, np.array([1e-3, 2e-3]), glass.particle_density)
    sim = Simulation(state, [glass], SimulationParams(box_lo=(-0.1,) * 3, box_hi=(0.1,) * 3))
    # t_R of a 1 mm glass sphere (E 5 MPa, nu 0.3, 2500 kg/m^3): 1.2239e-4 s (Li, Xu & Thornton 2005 form)
    assert sim.params.dt == pytest.approx(0.2 * 1.2239e-4, rel=1e-4)
    assert SimulationParams().dt is None
    with pytest.raises(ValueError, match="needs at least one particle"):
        SimulationParams().rayleigh_time_step([glass], np.zeros(0), np.zeros(0, np.int64))


def test_with_box_is_the_constructor_with_the_new_box():
    from dataclasses import asdict

    p = SimulationParams(dt=1e-5, box_lo=(0, 0, 0), box_hi=(1, 2, 3), periodic=(1, 1, 1), shear_rate=2.0)
    lo, hi = (0, 0.0, np.float64(0.1)), (1, 2.0, np.float64(2.9))
    q = p.with_box(lo, hi)
    full = SimulationParams(**{**asdict(p), "box_lo": lo, "box_hi": hi})
    assert q == full and q.__dict__ == full.__dict__ and type(q.box_lo[2]) is float
    assert p.box_lo == (0.0, 0.0, 0.0)  # self unchanged
    with pytest.raises(ValueError, match="box_hi .* must exceed box_lo"):
        p.with_box((0, 0, 1), (1, 1, 1))
    with pytest.raises(ValueError, match="box_lo .* must have 3 components"):
        p.with_box((0, 0), (1, 1, 1))

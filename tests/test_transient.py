"""Transient viscous elastic-plastic solver: elastic waves, rest state, restart, bad input.

The steady-flow comparison and the switch-stress run are in ``test_transient_discharge.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from skfem import MeshTri

from hopperfem import transient as tr
from hopperfem.boundaries import OUTLET, TOP, WALL
from hopperfem.elastoplastic import ElastoPlasticMaterial
from hopperfem.material import DruckerPrager
from hopperfem.conditions import WallContact
from hopperfem.transient_checkpoint import load_checkpoint, save_checkpoint
from hopperfem.static import FillOptions, solve_static


def _column(width, height, n_z):
    mesh = MeshTri.init_tensor(np.linspace(0.0, width, 3), np.linspace(0.0, height, n_z + 1))
    return mesh.with_boundaries({
        WALL: lambda x: (x[0] < 1e-9 * width) | (x[0] > width * (1 - 1e-9)),
        OUTLET: lambda x: x[1] < 1e-9 * height,
        TOP: lambda x: x[1] > height * (1 - 1e-9),
    })


def _vertical_dofs_on_centreline(problem, width):
    ub = problem.ubasis
    dofs = np.concatenate([ub.nodal_dofs[1], ub.facet_dofs[1]])
    loc = ub.doflocs[:, dofs]
    on = np.abs(loc[0] - 0.5 * width) < 1e-9
    order = np.argsort(loc[1, on])
    return dofs[on][order], loc[1, on][order]


def _peak(z, values):
    k = int(np.argmax(values))
    k = min(max(k, 1), len(z) - 2)
    y0, y1, y2 = values[k - 1], values[k], values[k + 1]
    h = z[k + 1] - z[k]
    shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    return z[k] + shift * h


def p_wave_speed():
    """``(speed, sqrt(M / rho))`` [m/s]: the fitted speed of the upper front of a velocity pulse
    in a laterally confined elastic column (E = 1 MPa, nu = 0.3, 60 x 2 cells, dt = h / (2 c_p)),
    and the P-wave speed, M = K + 4 G / 3 (1D strain)."""
    width, height, n_z = 0.02, 1.0, 60
    material = ElastoPlasticMaterial(youngs_modulus=1e6, poisson_ratio=0.3, friction_angle_deg=30.0,
                                     cohesion=1e9, bulk_density=1500.0)  # cohesion: never yields
    mesh = _column(width, height, n_z)
    problem = tr.TransientProblem(mesh, material, None, WallContact(0.0, unilateral_contact=False),
                                  gravity=0.0)
    c_p = math.sqrt((material.bulk_modulus + 4 * material.shear_modulus / 3) / material.bulk_density)
    state = tr.at_rest(problem)
    dofs, z = _vertical_dofs_on_centreline(problem, width)
    ub = problem.ubasis
    uz_all = np.concatenate([ub.nodal_dofs[1], ub.facet_dofs[1]])
    z0, w = 0.3, 0.06
    state.velocity[uz_all] = 1e-3 * np.exp(-((ub.doflocs[1, uz_all] - z0) / w) ** 2)

    h = height / n_z
    dt = 0.5 * h / c_p
    options = tr.TransientOptions(end_time=0.4 / c_p, outlet_open_time=10.0, initial_time_step=dt,
                                  max_time_step=dt, min_time_step=dt / 4, stop_at_steady=False,
                                  inertia=False)
    times, peaks = [], []

    def callback(problem, state, history):
        upper = z > z0
        peaks.append(_peak(z[upper], state.velocity[dofs][upper]))
        times.append(state.time)

    tr.march(problem, state, options, callback=callback)
    times, peaks = np.array(times), np.array(peaks)
    use = times > 0.1 / c_p
    return float(np.polyfit(times[use], peaks[use], 1)[0]), c_p


def test_elastic_pulse_travels_at_p_wave_speed():
    """A velocity pulse in a laterally confined elastic column splits into two fronts that move
    at sqrt(M / rho), M = K + 4 G / 3 (1D strain)."""
    speed, c_p = p_wave_speed()
    print(f"pulse speed {speed:.4g} m/s, sqrt(M/rho) = {c_p:.4g} m/s, ratio {speed / c_p:.4f}")
    assert speed == pytest.approx(c_p, rel=0.01)


@pytest.fixture(scope="module")
def small_filled_wedge():
    from hopperfem.cases import load_case

    mesh = load_case("wedge30").with_mesh_options(element_size=0.01, outlet_element_size=0.004).mesh()
    material = ElastoPlasticMaterial(1e6, 0.3, 30.0, bulk_density=1500.0)
    static = solve_static(mesh, material, WallContact.from_angle(20.0))
    viscous = DruckerPrager(friction=material.mu_dp, cohesion=0.0, bulk_density=1500.0, viscous_part=5.0)
    return static, viscous


def test_closed_outlet_keeps_the_static_state_without_drift(small_filled_wedge):
    """Before the outlet opens, many steps leave the filled state (stress, wall tractions)
    unchanged and the material at rest."""
    static, viscous = small_filled_wedge
    problem, state = tr.from_static(static, viscous)
    wall_start = state.wall_normal.copy()
    options = tr.TransientOptions(end_time=0.05, outlet_open_time=1.0, initial_time_step=1e-3,
                                  max_time_step=1e-3, stop_at_steady=False)
    end, history, status = tr.march(problem, state, options)
    assert status == "end_time" and end.step >= 50
    scale = np.abs(static.stress).max()
    assert np.abs(end.plastic.stress - static.stress).max() <= 1e-9 * scale
    assert np.abs(end.wall_normal - wall_start).max() <= 1e-9 * scale
    assert np.abs(end.velocity).max() < 1e-9
    assert max(abs(r["discharge_rate"]) for r in history.rows) < 1e-9


def test_closed_outlet_axisymmetric_keeps_the_static_state():
    from hopperfem.cases import load_case

    mesh = load_case("cone30").with_mesh_options(element_size=0.006, outlet_element_size=0.003).mesh()
    material = ElastoPlasticMaterial(1e6, 0.3, 30.0, bulk_density=1500.0)
    static = solve_static(mesh, material, WallContact.from_angle(20.0),
                          FillOptions(axisymmetric=True))
    problem, state = tr.from_static(static, None)
    options = tr.TransientOptions(end_time=0.02, outlet_open_time=1.0, initial_time_step=1e-3,
                                  max_time_step=1e-3, stop_at_steady=False)
    end, _, _ = tr.march(problem, state, options)
    scale = np.abs(static.stress).max()
    assert np.abs(end.plastic.stress - static.stress).max() <= 1e-9 * scale
    assert np.abs(end.velocity).max() < 1e-9


def test_opening_the_outlet_starts_the_discharge(small_filled_wedge):
    """Once the plug is removed, material leaves through the outlet and accelerates."""
    static, viscous = small_filled_wedge
    problem, state = tr.from_static(static, viscous)
    options = tr.TransientOptions(end_time=0.03, initial_time_step=1e-4, stop_at_steady=False)
    _, history, _ = tr.march(problem, state, options, max_steps=10)
    rate = history.column("discharge_rate")
    assert rate[0] == 0.0 and rate[-1] > 0.0
    assert np.all(np.diff(rate[1:]) > -1e-6 * rate[-1])  # accelerating from rest


def test_restart_continues_the_same_history(small_filled_wedge, tmp_path):
    static, viscous = small_filled_wedge
    options = tr.TransientOptions(end_time=1.0, initial_time_step=1e-4, stop_at_steady=False)

    problem, state = tr.from_static(static, viscous)
    straight, h_straight, _ = tr.march(problem, state, options, max_steps=8)

    problem, state = tr.from_static(static, viscous)
    half, h_half, _ = tr.march(problem, state, options, max_steps=4)
    path = save_checkpoint(tmp_path / "check.npz", problem, half, h_half, options)
    problem2, state2, h2, options2 = load_checkpoint(path)
    assert options2 == options
    resumed, h_resumed, _ = tr.march(problem2, state2, options2, history=h2, max_steps=4)

    assert resumed.step == straight.step == 8
    assert resumed.time == pytest.approx(straight.time, rel=1e-12)
    np.testing.assert_allclose(resumed.velocity, straight.velocity, rtol=1e-9,
                               atol=1e-12 * np.abs(straight.velocity).max())
    np.testing.assert_allclose(h_resumed.column("discharge_rate"), h_straight.column("discharge_rate"),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(resumed.plastic.stress, straight.plastic.stress, rtol=1e-9,
                               atol=1e-9 * np.abs(straight.plastic.stress).max())


def test_bad_input_names_the_parameter(small_filled_wedge):
    static, _ = small_filled_wedge
    with pytest.raises(ValueError, match="cfl"):
        tr.TransientOptions(cfl=0.0)
    with pytest.raises(ValueError, match="max_time_step"):
        tr.TransientOptions(initial_time_step=1e-2, max_time_step=1e-3)
    with pytest.raises(ValueError, match="dilatancy_angle_deg"):
        tr.TransientProblem(static.mesh, ElastoPlasticMaterial(1e6, 0.3, 30.0, dilatancy_angle_deg=5.0))
    with pytest.raises(ValueError, match="density"):
        tr.TransientProblem(static.mesh, static.material,
                            DruckerPrager(friction=0.5, cohesion=0.0, bulk_density=2000.0))
    with pytest.raises(ValueError, match="element_order"):
        low = solve_static(static.mesh, static.material, options=FillOptions(element_order=1))
        tr.from_static(low)


def test_solve_transient_equals_from_static_and_march(small_filled_wedge):
    """The one-call shape gives the two-step run's state; its wall profile is the state's."""
    static, viscous = small_filled_wedge
    options = tr.TransientOptions(end_time=0.01, outlet_open_time=0.0, initial_time_step=1e-3,
                                  max_time_step=1e-3, stop_at_steady=False)
    problem, state = tr.from_static(static, viscous)
    end, history, status = tr.march(problem, state, options, max_steps=3)
    run = tr.solve_transient(static.mesh, static.material, None, options, viscous=viscous,
                             initial=static, max_steps=3)
    assert run.status == status == "max_steps" and run.mesh is static.mesh
    np.testing.assert_array_equal(run.state.velocity, end.velocity)
    profile = run.wall_profile()
    assert np.all(profile.x >= 0) and np.all(np.diff(profile.s) >= 0)
    right = problem.wall_x[0].ravel() >= 0
    assert sorted(profile.normal_stress) == sorted(end.wall_normal.ravel()[right])
    with pytest.raises(ValueError, match="options.axisymmetric"):
        tr.solve_transient(static.mesh, static.material, None,
                           tr.TransientOptions(axisymmetric=True), initial=static)


def test_a_dilatant_viscous_law_is_refused_with_a_named_error():
    """MuPhiI's density rho_s Phi(I) is not a transient unknown: a clear refusal, not a silent
    constant density (the same bulk density, so only the dilatancy is refused)."""
    from hopperfem.material import MuPhiI
    material = ElastoPlasticMaterial(youngs_modulus=1e6, poisson_ratio=0.3, friction_angle_deg=30.0,
                                     bulk_density=0.6 * 2500.0)
    law = MuPhiI(mu_s=0.38, mu_2=0.64, I_0=0.279, grain_diameter=3e-3, particle_density=2500.0,
                 phi_max=0.6, I_phi=2.0)
    mesh = _column(0.02, 0.1, 4)
    with pytest.raises(tr.DilatantLawNotSupported, match="mu_phi_of_I"):
        tr.TransientProblem(mesh, material, law, WallContact(0.0))
    tr.TransientProblem(mesh, material, law.mu_law, WallContact(0.0))  # its constant-density part runs


def test_a_nonlocal_fluidity_law_is_refused_with_a_named_error():
    """The frozen-correction law of the steady nonlocal scheme has no meaning in a transient
    run (no fluidity field there): refused by name; without a correction it is the local law."""
    from hopperfem.fluidity import NonlocalMuI
    from hopperfem.material import MuI
    material = ElastoPlasticMaterial(youngs_modulus=1e6, poisson_ratio=0.3, friction_angle_deg=30.0,
                                     bulk_density=0.6 * 2500.0)
    law = MuI(mu_s=0.38, mu_2=0.64, I_0=0.279, grain_diameter=3e-3, particle_density=2500.0, solid_fraction=0.6)
    mesh = _column(0.02, 0.1, 4)
    with pytest.raises(ValueError, match="nonlocal fluidity correction.*Nonlocal fluidity"):
        tr.TransientProblem(mesh, material, NonlocalMuI(law, np.zeros((3, 6))), WallContact(0.0))
    tr.TransientProblem(mesh, material, NonlocalMuI(law), WallContact(0.0))

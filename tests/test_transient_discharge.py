"""Transient discharge against the steady flow solver, and the switch stress at the transition.

Steady-state check: with a very stiff elastic part (E = 1e8 Pa) and the same viscous law
(``DruckerPrager`` with the elastoplastic mu_dp, k_dp and a viscous part), the transient run from
the filled state must settle on the steady solver's discharge rate (5 %) and velocity field
(10 % relative L2) on the same mesh. Frictionless walls (the steady solver's free slip). Default
runs: small flat-bottomed silos (no wall kink, where the two solvers' wall conditions differ:
penalty contact vs node-normal slip), plane and axisymmetric, with the cohesionless
phi = 30 deg material and a viscous part of 5 Pa s.

The switch stress at the bin/hopper transition (peak / filling wall normal stress 2.0 on wedge30 at
6 mm) is the registered validation ``switch_stress_peak_wedge30`` (hopperfem/validate.py; slow,
asserted at 2.0 ± 5 % by tests/test_validation_slow.py), its reduced twin runs in the default
set (tests/test_validate.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from hopperfem import transient as tr
from hopperfem.elastoplastic import ElastoPlasticMaterial
from hopperfem.geometry import ConicalHopper, MeshOptions, WedgeHopper
from hopperfem.material import DruckerPrager
from hopperfem.conditions import WallContact
from hopperfem.static import FillOptions, solve_static


def _steady_comparison(mesh, *, youngs_modulus=1e8, friction_angle_deg=1.0, cohesion=30.0,
                       viscous_part=10.0, end_time=1.0, axisymmetric=False):
    from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady

    material = ElastoPlasticMaterial(youngs_modulus, 0.3, friction_angle_deg, cohesion=cohesion,
                                     bulk_density=1500.0)
    law = DruckerPrager(friction=material.mu_dp, cohesion=material.k_dp, bulk_density=1500.0,
                        viscous_part=viscous_part)
    steady = solve_steady(mesh, law, hopper_conditions(free_slip=True, axisymmetric=axisymmetric),
                          SolverOptions(axisymmetric=axisymmetric, max_ptc_iterations=1000))
    static = solve_static(mesh, material, WallContact(0.0), FillOptions(axisymmetric=axisymmetric))
    problem, state = tr.from_static(static, law)
    options = tr.TransientOptions(end_time=end_time, initial_time_step=1e-4, max_time_step=2e-2,
                                  cfl=2.0, steady_tolerance=1e-3, steady_window=0.1)
    end, history, status = tr.march(problem, state, options)
    U, _ = problem.velocity_at_quadrature(end.velocity)
    Us, _ = problem.velocity_at_quadrature(steady.velocity)  # same P2 space on the same mesh
    w = problem.weights
    l2 = np.sqrt(np.sum(((U - Us) ** 2).sum(axis=0) * w) / np.sum((Us**2).sum(axis=0) * w))
    return status, history.rows[-1]["discharge_rate"], steady.discharge_rate, l2


def test_stiff_elastic_discharge_settles_on_the_steady_flow_solution_small_silo():
    geometry = WedgeHopper(half_angle_deg=90.0, outlet_width=0.02, bin_width=0.06,
                           bin_height=0.03, depth=0.01)  # flat-bottomed silo
    mesh = geometry.mesh(MeshOptions(element_size=0.01, outlet_element_size=0.005, symmetric=True))
    status, rate, steady_rate, l2 = _steady_comparison(mesh, friction_angle_deg=30.0, cohesion=0.0,
                                                       viscous_part=5.0)
    assert status == "steady"
    assert rate == pytest.approx(steady_rate, rel=0.05)
    assert l2 < 0.10


def test_stiff_elastic_discharge_settles_on_the_steady_flow_solution_small_axisymmetric_silo():
    geometry = ConicalHopper(half_angle_deg=90.0, outlet_diameter=0.02, bin_diameter=0.06,
                             bin_height=0.03)
    mesh = geometry.mesh(MeshOptions(element_size=0.006, outlet_element_size=0.003))
    status, rate, steady_rate, l2 = _steady_comparison(mesh, friction_angle_deg=30.0, cohesion=0.0,
                                                       viscous_part=5.0, axisymmetric=True)
    assert status == "steady"
    assert rate == pytest.approx(steady_rate, rel=0.05)
    assert l2 < 0.10


def test_stiff_elastic_discharge_settles_on_the_steady_flow_solution_silo2d_reduced():
    """Reduced twin of the slow silo2d test: the silo2d case on a 12 mm mesh (outlet 4 mm, 254
    elements), same tolerances (5 % in W, 10 % relative L2 in velocity). Measured: transient
    W = 3.1701 against steady 3.1555 kg/(s m) (+0.46 %), velocity relative L2 2.5 %, 19 s CPU /
    61 s wall at load 10."""
    from hopperfem.cases import load_case

    mesh = load_case("silo2d").with_mesh_options(element_size=0.012, outlet_element_size=0.004).mesh()
    status, rate, steady_rate, l2 = _steady_comparison(mesh, friction_angle_deg=30.0, cohesion=0.0,
                                                       viscous_part=5.0, end_time=1.5)
    assert status == "steady"
    assert rate == pytest.approx(steady_rate, rel=0.05)
    assert l2 < 0.10


@pytest.mark.slow
def test_stiff_elastic_discharge_settles_on_the_steady_flow_solution_silo2d():
    from hopperfem.cases import load_case

    mesh = load_case("silo2d").with_mesh_options(element_size=0.006, outlet_element_size=0.002).mesh()
    status, rate, steady_rate, l2 = _steady_comparison(mesh, friction_angle_deg=30.0, cohesion=0.0,
                                                       viscous_part=5.0, end_time=1.5)
    print(f"silo2d: transient W = {rate:.5g}, steady W = {steady_rate:.5g}, "
          f"rel. diff {rate / steady_rate - 1:+.3%}, velocity rel. L2 {l2:.3%}")
    assert status == "steady"
    assert rate == pytest.approx(steady_rate, rel=0.05)
    assert l2 < 0.10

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


def _steady_comparison(mesh, *, youngs_modulus=1e8, friction_angle_deg=30.0, cohesion=0.0,
                       viscous_part=5.0, end_time=1.0, axisymmetric=False):
    """Transient run from the static fill against the steady solver on ``mesh``: "status" of the
    march, the last "discharge_rate" and the steady solver's "steady_rate" [kg/(s m) or kg/s],
    their relative difference "rate_difference", the relative L2 velocity difference "l2" and the
    end "time" [s]."""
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
    rate = history.rows[-1]["discharge_rate"]
    return {"status": status, "discharge_rate": float(rate), "steady_rate": float(steady.discharge_rate),
            "rate_difference": float(rate / steady.discharge_rate - 1), "l2": float(l2), "time": float(end.time)}


def steady_comparison(name):
    """`_steady_comparison` on the mesh of :data:`STEADY_CASES` ``name`` (phi = 30 deg, c = 0,
    viscous part 5 Pa s, E = 1e8 Pa, frictionless walls)."""
    from hopperfem.cases import load_case

    if name == "small_plane_silo":
        geometry = WedgeHopper(half_angle_deg=90.0, outlet_width=0.02, bin_width=0.06,
                               bin_height=0.03, depth=0.01)  # flat-bottomed silo
        return _steady_comparison(geometry.mesh(MeshOptions(element_size=0.01, outlet_element_size=0.005,
                                                            symmetric=True)))
    if name == "small_axisymmetric_silo":
        geometry = ConicalHopper(half_angle_deg=90.0, outlet_diameter=0.02, bin_diameter=0.06,
                                 bin_height=0.03)
        return _steady_comparison(geometry.mesh(MeshOptions(element_size=0.006, outlet_element_size=0.003)),
                                  axisymmetric=True)
    sizes = {"silo2d_reduced": (0.012, 0.004), "silo2d": (0.006, 0.002)}[name]
    mesh = load_case("silo2d").with_mesh_options(element_size=sizes[0], outlet_element_size=sizes[1]).mesh()
    return _steady_comparison(mesh, end_time=1.5)


STEADY_CASES = ("small_plane_silo", "small_axisymmetric_silo", "silo2d_reduced", "silo2d")
"""The stiff comparisons: the first three in the default run, silo2d slow."""


def _assert_settles(c):
    assert c["status"] == "steady"
    assert c["discharge_rate"] == pytest.approx(c["steady_rate"], rel=0.05)
    assert c["l2"] < 0.10


def test_stiff_elastic_discharge_settles_on_the_steady_flow_solution_small_silo():
    _assert_settles(steady_comparison("small_plane_silo"))


def test_stiff_elastic_discharge_settles_on_the_steady_flow_solution_small_axisymmetric_silo():
    _assert_settles(steady_comparison("small_axisymmetric_silo"))


def test_stiff_elastic_discharge_settles_on_the_steady_flow_solution_silo2d_reduced():
    """Reduced twin of the slow silo2d test: the silo2d case on a 12 mm mesh (outlet 4 mm, 254
    elements), same tolerances (5 % in W, 10 % relative L2 in velocity). The measured values are
    recorded in benchmarks/results/verification_transient.json (docs/transient.md)."""
    _assert_settles(steady_comparison("silo2d_reduced"))


@pytest.mark.slow
def test_stiff_elastic_discharge_settles_on_the_steady_flow_solution_silo2d():
    c = steady_comparison("silo2d")
    print(f"silo2d: transient W = {c['discharge_rate']:.5g}, steady W = {c['steady_rate']:.5g}, "
          f"rel. diff {c['rate_difference']:+.3%}, velocity rel. L2 {c['l2']:.3%}")
    _assert_settles(c)

"""Hopper discharge validation (slow): Beverloo exponents, mesh convergence of the discharge
rate (Richardson), wall friction switching mass flow to funnel flow.

Run with ``pytest -m slow tests/test_flow_hopper_slow.py``; the numbers are written to
``benchmarks/results/flow_validation.json`` and quoted in docs/flow.md.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from hopperfem import post
from hopperfem.flow import SolverOptions, solve_hopper
from hopperfem.geometry import ConicalHopper, MeshOptions, WedgeHopper

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "flow_validation.json"
OUTLETS = [0.012, 0.018, 0.027, 0.04]


def _record(key, value):
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    data[key] = value
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(data, indent=2))


def _fit_exponent(outlets, rates):
    return float(np.polyfit(np.log(outlets), np.log(rates), 1)[0])


@pytest.mark.slow
@pytest.mark.parametrize("kind, expected, tol", [("plane", 1.5, 0.15), ("cone", 2.5, 0.2)])
def test_discharge_rate_follows_beverloo_scaling(kind, expected, tol):
    rates = []
    for outlet in OUTLETS:
        if kind == "plane":
            geometry = WedgeHopper(30.0, outlet, 0.2, 0.05, 0.012)
        else:
            geometry = ConicalHopper(30.0, outlet, 0.2, 0.05)
        mesh_options = MeshOptions(element_size=0.008, outlet_element_size=outlet / 12)
        rates.append(solve_hopper(geometry, mesh_options).discharge_rate)
    exponent = _fit_exponent(OUTLETS, rates)
    _record(f"beverloo_{kind}", {"outlets": OUTLETS, "discharge_rates": rates, "exponent": exponent,
                                 "wall": "no_slip", "half_angle_deg": 30.0, "bin_size": 0.2})
    assert exponent == pytest.approx(expected, abs=tol)


@pytest.mark.slow
def test_discharge_rate_converges_under_mesh_refinement():
    geometry = WedgeHopper(30.0, 0.02, 0.08, 0.06, 0.012)
    sizes = [0.004, 0.002, 0.001]
    rates = [solve_hopper(geometry, MeshOptions(element_size=s, outlet_element_size=s / 4)).discharge_rate
             for s in sizes]
    w1, w2, w3 = rates
    order = float(np.log(abs(w1 - w2) / abs(w2 - w3)) / np.log(2.0))
    extrapolated = float(w3 + (w3 - w2) / (2.0**order - 1.0))
    _record("richardson_wedge30", {"sizes": sizes, "discharge_rates": rates, "observed_order": order,
                                   "extrapolated": extrapolated,
                                   "relative_error_finest": abs(w3 - extrapolated) / extrapolated})
    assert abs(w2 - w3) < abs(w1 - w2)  # the differences shrink
    assert abs(w3 - extrapolated) < 0.05 * extrapolated


@pytest.mark.slow
def test_wall_friction_switches_mass_flow_to_funnel_flow():
    geometry = WedgeHopper(30.0, 0.02, 0.08, 0.06, 0.012)
    frictions = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    stagnant, rates = [], []
    for mu_w in frictions:
        result = solve_hopper(geometry, MeshOptions(element_size=0.003, outlet_element_size=0.001), wall_friction=mu_w)
        ws = post.wall_stresses(result)
        vf = post.vertex_fields(result)
        # stagnant wall: the sliding speed along the hopper wall below 1 % of the outlet speed
        wall_vertices = np.unique(result.mesh.facets[:, result.mesh.boundaries["wall"]])
        hopper_part = result.mesh.p[1, wall_vertices] < 0.5 * geometry.transition_height
        speed = vf["speed"][wall_vertices][hopper_part]
        stagnant.append(float(np.mean(speed < 0.01 * vf["speed"].max())))
        rates.append(result.discharge_rate)
        del ws
    _record("wall_friction_switch_wedge30", {"mu_w": frictions, "stagnant_hopper_wall_fraction": stagnant,
                                             "discharge_rates": rates})
    assert stagnant[0] == 0.0  # frictionless: mass flow, the whole wall slides
    assert stagnant[-1] > 0.3  # high friction: a stagnant zone along the hopper wall
    assert rates[-1] < rates[0]

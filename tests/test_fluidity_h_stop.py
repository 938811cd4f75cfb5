"""The nonlocal model's stopping height (`hopperfem.fluidity.h_stop_over_d`) against an
independent oracle: the thinnest layer that keeps flowing in a numerical solution of the dynamic
fluidity form on an inclined layer (finite differences in depth, semi-implicit time marching from
the local, flowing fluidity), and the h_stop fit of the calibration
(`coupling_studies.calibration.fit_nonlocal_amplitude`) on synthetic brackets made from that
oracle (a round trip that never evaluates the relation under test to make its data)."""

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve_banded

from coupling_studies.calibration import fit_nonlocal_amplitude
from hopperfem.fluidity import h_stop_over_d, local_fluidity, nonlocal_amplitude_of_h_stop
from hopperfem.material import MuI

LAW = MuI(mu_s=0.393, mu_2=0.974, I_0=0.80, grain_diameter=3e-3, particle_density=2500.0,
          solid_fraction=0.59)


def keeps_flowing(theta_deg, h_over_d, A, law=LAW, n=200, dt=2.0, t_end=8000.0):
    """Does a layer of ``h_over_d`` grains on a rough incline keep flowing in the dynamic form
    ``dg/dt = A^2 d^2 g'' + (mu - mu_s) g - (mu - mu_s) g^2 / g_loc`` (time in units of t_0),
    ``g = 0`` at the base, ``dg/dz = 0`` at the free surface, mu = tan(theta) at every depth,
    lithostatic p. Started from the local (flowing) fluidity; True when max g at ``t_end`` is
    above 1e-4 of the initial maximum (below threshold it decays exponentially to 0, above it
    settles on the positive branch). Returns (flows, max g / max g_loc)."""
    d = law.grain_diameter
    theta = math.radians(theta_deg)
    mu = math.tan(theta)
    dmu = mu - law.mu_s
    z = np.linspace(0.0, h_over_d, n + 1)[1:]  # nodes 1..n in d (node 0 is the base, g = 0)
    dz = z[1] - z[0]
    depth = np.maximum(h_over_d - z, 0.5 * dz) * d  # the surface node half a spacing deep
    p = law.bulk_density * 9.81 * math.cos(theta) * depth
    g_loc = local_fluidity(np.full(n, mu), p, law)
    # A^2 d^2 d^2/dz^2 with z in units of d: A^2 / dz^2 (g_{i-1} - 2 g_i + g_{i+1}); at the surface
    # the ghost node g_{n+1} = g_{n-1} (zero flux)
    k = A**2 / dz**2
    g = g_loc.copy()
    steps = int(round(t_end / dt))
    ab = np.zeros((3, n))
    for _ in range(steps):
        diag = 1.0 / dt + 2.0 * k - dmu + dmu * g / g_loc
        ab[1] = diag
        ab[0, 1:] = -k
        ab[2, :-1] = -k
        ab[0, n - 1] = -k
        ab[2, n - 2] = -2.0 * k  # row n-1: -2k g_{n-2}
        g = solve_banded((1, 1), ab, g / dt)
    ratio = float(g.max() / g_loc.max())
    return ratio > 1e-4, ratio


@pytest.mark.parametrize("theta_deg, A", [(23.0, 0.6), (26.0, 0.6), (30.0, 0.45), (26.0, 1.0)])
def test_the_thinnest_flowing_layer_of_the_dynamic_form_is_the_formula(theta_deg, A):
    h = float(h_stop_over_d(theta_deg, LAW.mu_s, A))
    below, r_below = keeps_flowing(theta_deg, 0.97 * h, A)
    above, r_above = keeps_flowing(theta_deg, 1.03 * h, A)
    assert not below, (h, r_below)
    assert above and r_above > 1e-3, (h, r_above)


def test_the_formula_has_no_finite_height_below_the_yield_angle_and_inverts():
    theta_s = math.degrees(math.atan(LAW.mu_s))
    assert np.isinf(h_stop_over_d(theta_s - 0.5, LAW.mu_s, 0.6))
    assert math.isnan(float(nonlocal_amplitude_of_h_stop(5.0, theta_s - 0.5, LAW.mu_s)))
    h = h_stop_over_d([23.0, 25.0, 29.0], LAW.mu_s, 0.7)
    assert np.allclose(nonlocal_amplitude_of_h_stop(h, [23.0, 25.0, 29.0], LAW.mu_s), 0.7)
    with pytest.raises(ValueError, match="A = -1"):
        h_stop_over_d(25.0, LAW.mu_s, -1.0)


@functools.cache
def _oracle_h_stop(theta_deg, A, lo, hi, tol=0.05):
    """The thinnest flowing layer of the oracle by bisection in [lo, hi] (in d), to ``tol`` d."""
    assert not keeps_flowing(theta_deg, lo, A, n=100, t_end=4000.0)[0]
    assert keeps_flowing(theta_deg, hi, A, n=100, t_end=4000.0)[0]
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if keeps_flowing(theta_deg, mid, A, n=100, t_end=4000.0)[0]:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def test_round_trip_brackets_from_the_oracle_give_back_A():
    A_true = 0.6
    rows = []
    for theta in (23.0, 25.0, 28.0):
        h = _oracle_h_stop(theta, A_true, 1.0, 12.0)
        # the calibration's brackets: integer layer heights (thickest stopped, thinnest flowing)
        rows.append({"theta_deg": theta, "below": math.floor(h), "above": math.ceil(h),
                     "h_over_d": 0.5 * (math.floor(h) + math.ceil(h))})
    rows.append({"theta_deg": 32.0, "below": None, "above": 2.0, "h_over_d": None})  # an open bracket
    fit = fit_nonlocal_amplitude(rows, LAW.mu_s, 0.0)
    assert abs(fit["A"] - A_true) <= 2 * fit["A_err"], fit
    assert fit["A_err"] < 0.1
    assert fit["consistent_interval"][0] <= A_true <= fit["consistent_interval"][1], fit
    assert fit["n_brackets"] == 3
    # mu_s's error widens the error
    wider = fit_nonlocal_amplitude(rows, LAW.mu_s, 0.01)
    assert wider["A_err"] > fit["A_err"]


def test_fit_names_bad_input_and_reports_no_bracket():
    with pytest.raises(ValueError, match="mu_s_err"):
        fit_nonlocal_amplitude([], 0.39, -1.0)
    none = fit_nonlocal_amplitude([{"theta_deg": 30.0, "below": None, "above": 3.0, "h_over_d": None}], 0.39, 0.01)
    assert none["A"] is None and "no closed bracket" in none["note"]


def test_docs_fluidity_quotes_the_oracle_and_the_formula():
    """docs/fluidity.md quotes the round trip's oracle heights (the bisection above, to 0.05 d on
    100 points) and the formula's at A = 0.6, 23° / 25° / 28°, at the digits it shows."""
    thetas = (23.0, 25.0, 28.0)
    oracle = " / ".join(f"{_oracle_h_stop(t, 0.6, 1.0, 12.0):.2f}" for t in thetas)
    formula = " / ".join(f"{float(h_stop_over_d(t, LAW.mu_s, 0.6)):.2f}" for t in thetas)
    text = " ".join((Path(__file__).resolve().parents[1] / "docs" / "fluidity.md").read_text().split())
    assert (f"(bisection to 0.05 d on 100 points: {oracle} d against the formula's {formula} d at A = 0.6, "
            f"23° / 25° / 28°)") in text

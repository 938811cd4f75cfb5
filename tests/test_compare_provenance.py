"""The comparison's inputs come from the calibration cells, each with its source (issue 17):
the lookup order of the rheometer calibration, the mapping's provenance table, the model choice
of the FEM side and its errors, the nonlocal model's wall stress from the vertex stress."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from coupling_studies import calibration as cal
from coupling_studies import hopper_comparison as hc
from coupling_studies.fem_side import FemOptions, FemSolution, dilatant_law, fem_wall_stress, solve_fem
from coupling_studies.mapping import GLASS_BEADS, DemMaterial, continuum_parameters

RECORDED = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "calibration.json"


def recorded():
    return json.loads(RECORDED.read_text())


def test_recorded_calibration_is_used_first(monkeypatch):
    """recorded_calibration (when the calibration module has it) wins over the run cache."""
    monkeypatch.setattr(cal, "recorded_calibration", lambda options: recorded(), raising=False)
    monkeypatch.setattr(cal, "cached_rheometer_calibration",
                        lambda *a, **k: pytest.fail("the run cache must not be asked"))
    c = hc.rheometer_calibration(hc.ComparisonOptions(progress=False), cache=None, progress=False)
    r = recorded()
    assert (c.mu_I.mu_s, c.mu_I.mu_2, c.mu_I.I_0) == (r["mu_s"], r["mu_2"], r["I_0"])
    assert c.wall_friction == r["wall_friction"]  # the wall-friction cell, never the hopper wall
    assert (c.phi_max, c.I_phi) == (r["phi_max_positive"], r["I_phi"])
    assert "recorded benchmarks/results/calibration.json" in c.sources["wall_friction"]


def test_run_cache_when_nothing_is_recorded(monkeypatch):
    monkeypatch.setattr(cal, "recorded_calibration", lambda options: None, raising=False)
    asked = []

    def cached(options, cache=None, progress=None):
        asked.append(options)
        return recorded(), True

    monkeypatch.setattr(cal, "cached_rheometer_calibration", cached)
    c = hc.rheometer_calibration(hc.ComparisonOptions(progress=False), cache=None, progress=False)
    assert len(asked) == 1 and asked[0].wall.wall_friction == hc.DemHopperOptions().wall_friction
    assert "run cache" in c.sources["mu_I"]


def test_calibration_file_and_its_errors(tmp_path):
    o = hc.ComparisonOptions(calibration_file=str(RECORDED), progress=False)
    c = hc.rheometer_calibration(o, cache=None, progress=False)
    assert c.mu_I.mu_s == recorded()["mu_s"] and "(given;" in c.sources["phi"]
    with pytest.raises(ValueError, match="calibration_file"):
        hc.rheometer_calibration(hc.ComparisonOptions(calibration_file=str(tmp_path / "none.json")), None, False)
    broken = dict(recorded(), wall_friction=None)
    (tmp_path / "c.json").write_text(json.dumps(broken))
    with pytest.raises(ValueError, match="wall-friction"):
        hc.rheometer_calibration(hc.ComparisonOptions(calibration_file=str(tmp_path / "c.json")), None, False)
    with pytest.raises(ValueError, match="calibration"):
        hc.ComparisonOptions(calibration="shear")
    with pytest.raises(ValueError, match="calibration_file"):
        hc.ComparisonOptions(calibration="design", calibration_file=str(RECORDED))


def test_default_is_the_rheometer_and_the_default_model():
    o = hc.ComparisonOptions.for_mode()
    assert o.calibration == "rheometer" and o.model == hc.DEFAULT_MODEL
    assert hc.ComparisonOptions.for_mode(quick=True, model="nonlocal").fem.model == "nonlocal"
    assert hc.ComparisonOptions.for_mode(calibration_file="x.json").calibration == "rheometer"


def test_provenance_table_names_every_input():
    grains = DemMaterial(diameter=3e-3, particle_density=2500.0, solid_fraction=0.6, particle_friction=0.5,
                         wall_particle_friction=0.3, measured_wall_friction=0.29, phi_max=0.6, I_phi=2.9,
                         solid_fraction_source="phi cell", wall_friction_source="wall cell",
                         dilatancy_source="rheometer")
    cp = continuum_parameters(grains, GLASS_BEADS)
    t = cp.provenance_table()
    assert t["bulk_density"]["value"] == pytest.approx(1500.0) and "phi cell" in t["bulk_density"]["source"]
    assert t["wall_friction"] == {"value": 0.29, "source": "wall cell"}
    assert t["phi_max"]["value"] == 0.6 and t["I_phi"]["source"] == "rheometer"
    assert all(v["source"] for v in t.values())
    with pytest.raises(ValueError, match="phi_max and I_phi"):
        DemMaterial(diameter=3e-3, particle_density=2500.0, solid_fraction=0.6, particle_friction=0.5,
                    wall_particle_friction=0.3, phi_max=0.6)


def test_fem_options_and_a_dilatant_law_without_phi():
    with pytest.raises(ValueError, match="model"):
        FemOptions(model="viscous")
    with pytest.raises(ValueError, match="nonlocal_A"):
        FemOptions(nonlocal_A=-1.0)
    plain = DemMaterial(diameter=3e-3, particle_density=2500.0, solid_fraction=0.6, particle_friction=0.5,
                        wall_particle_friction=0.3)
    with pytest.raises(ValueError, match="Phi"):
        dilatant_law(continuum_parameters(plain, GLASS_BEADS))


def test_nonlocal_wall_stress_from_vertex_stress_matches_the_facet_stress():
    """The vertex-stress wall stress (used for the nonlocal law) against post.wall_stresses on the
    same local solution: the mean hopper-wall normal and shear stress agree within 10 %."""
    from hopperfem.geometry import MeshOptions, WedgeHopper

    g = WedgeHopper(half_angle_deg=30.0, outlet_width=0.02, bin_width=0.05, bin_height=0.02, depth=0.012)
    mesh = g.mesh(MeshOptions(element_size=0.006, outlet_element_size=0.004, symmetric=True))
    grains = DemMaterial(diameter=3e-3, particle_density=2500.0, solid_fraction=0.6, particle_friction=0.5,
                         wall_particle_friction=0.3)
    cp = continuum_parameters(grains, GLASS_BEADS)
    sol = solve_fem(g, mesh, cp, FemOptions(epsilon_steps=2, rtol=1e-6))
    s = np.linspace(0.1, 0.9, 9) * g.hopper_wall_length
    n_facet, t_facet = fem_wall_stress(sol, g, s)
    n_vertex, t_vertex = fem_wall_stress(FemSolution(sol.flow, "nonlocal", {}), g, s)
    assert np.mean(n_vertex) == pytest.approx(np.mean(n_facet), rel=0.10)
    assert np.mean(t_vertex) == pytest.approx(np.mean(t_facet), rel=0.10)
    assert np.mean(t_facet) > 0  # upward on the material on both walls (not cancelled)


def _continuation_stubs(monkeypatch, fails_below: float, path_fails_below: float = 0.29):
    """fem_side's dilatant solve with stubs: the law's own dilatancy path (no ``initial``) fails
    below ``path_fails_below``, a continuation step (Newton from ``initial``) below ``fails_below``."""
    from coupling_studies import fem_side
    from hopperfem import flow
    from hopperfem.nonlinear import SolveDivergedError

    calls = []

    class Flow:
        def __init__(self, mu):
            self.velocity, self.pressure, self.mu = np.array([mu]), np.array([0.0]), mu

    def solve_steady(mesh, law, bcs, options, geometry=None, initial=None):
        mu = law.mu  # the stubbed law carries its wall friction
        calls.append((mu, initial is not None))
        if mu < (fails_below if initial is not None else path_fails_below):
            raise SolveDivergedError(f"stub: no solution at {mu:.4g}", [], (0, 0.0, 0.0))
        return Flow(mu)

    monkeypatch.setattr(flow, "solve_steady", solve_steady)
    monkeypatch.setattr(flow, "hopper_conditions", lambda mu, axisymmetric=False: mu)
    class Law:
        phi_floor = 0.1

        def __init__(self, cp):
            self.mu = cp.wall_friction

        def parameters(self):
            return {"wall_friction": self.mu}

    monkeypatch.setattr(fem_side, "dilatant_law", Law)
    return calls


class _Geometry:
    axisymmetric = False


def test_wall_continuation_reaches_the_wall_friction_from_the_particle_wall_friction(monkeypatch):
    from coupling_studies.fem_side import WALL_CONTINUATION_STEPS, _wall_continuation
    from coupling_studies.mapping import continuum_parameters

    calls = _continuation_stubs(monkeypatch, fails_below=0.0)
    cp = dataclasses.replace(continuum_parameters(DemMaterial(diameter=3e-3, particle_density=2500.0,
                                                              solid_fraction=0.6, particle_friction=0.5,
                                                              wall_particle_friction=0.3), GLASS_BEADS),
                             wall_friction=0.2)
    flow, steps = _wall_continuation(None, cp, 0.3, None, _Geometry(), RuntimeError("first"))
    assert flow.mu == pytest.approx(0.2) and steps[0] == {"wall_friction": 0.3, "converged": True}
    # no failure: steps of 1/4 of the span, then doubled (0.275, then 0.225, then the target)
    first = WALL_CONTINUATION_STEPS[0]
    assert [s["wall_friction"] for s in steps] == pytest.approx([0.3, 0.3 - first * 0.1, 0.3 - 3 * first * 0.1, 0.2])
    assert calls[0] == (0.3, False) and all(c[1] for c in calls[1:])  # Newton from the last state


def test_wall_continuation_halves_a_failed_step_and_names_where_it_stops(monkeypatch):
    from coupling_studies.fem_side import _wall_continuation
    from coupling_studies.mapping import continuum_parameters
    from hopperfem.nonlinear import SolveDivergedError

    cp = dataclasses.replace(continuum_parameters(DemMaterial(diameter=3e-3, particle_density=2500.0,
                                                              solid_fraction=0.6, particle_friction=0.5,
                                                              wall_particle_friction=0.3), GLASS_BEADS),
                             wall_friction=0.2)
    _continuation_stubs(monkeypatch, fails_below=0.24)
    with pytest.raises(SolveDivergedError, match=r"first; the wall-friction continuation from mu_pw = 0.3 converged "
                                                 r"down to mu_w = 0.24\d* and failed at 0.2\d+ with the smallest step"):
        _wall_continuation(None, cp, 0.3, None, _Geometry(), RuntimeError("first"))
    _continuation_stubs(monkeypatch, fails_below=0.0, path_fails_below=0.31)
    with pytest.raises(SolveDivergedError, match="could not start: the law at mu_pw = 0.3 fails too"):
        _wall_continuation(None, cp, 0.3, None, _Geometry(), RuntimeError("first"))


def test_solve_fem_continues_in_the_wall_friction_only_where_the_law_fails_and_mu_pw_is_given(monkeypatch):
    from coupling_studies.mapping import continuum_parameters
    from hopperfem.nonlinear import SolveDivergedError

    base = continuum_parameters(DemMaterial(diameter=3e-3, particle_density=2500.0, solid_fraction=0.6,
                                            particle_friction=0.5, wall_particle_friction=0.3), GLASS_BEADS)
    o = FemOptions(model="dilatant")
    calls = _continuation_stubs(monkeypatch, fails_below=0.0)
    sol = solve_fem(_Geometry(), None, dataclasses.replace(base, wall_friction=0.295), o, particle_wall_friction=0.3)
    assert "wall_continuation" not in sol.info and calls == [(0.295, False)]  # it converged: no continuation
    sol = solve_fem(_Geometry(), None, dataclasses.replace(base, wall_friction=0.2), o, particle_wall_friction=0.3)
    assert sol.flow.mu == pytest.approx(0.2) and sol.info["wall_continuation"][0]["wall_friction"] == 0.3
    for kwargs in ({}, {"particle_wall_friction": 0.15}):  # no mu_pw, or one below mu_w: the law's own error
        with pytest.raises(SolveDivergedError, match="stub: no solution at 0.2"):
            solve_fem(_Geometry(), None, dataclasses.replace(base, wall_friction=0.2), o, **kwargs)
    with pytest.raises(SolveDivergedError, match="stub: no solution at 0.2"):
        solve_fem(_Geometry(), None, dataclasses.replace(base, wall_friction=0.2),
                  dataclasses.replace(o, wall_continuation=False), particle_wall_friction=0.3)

"""The comparison's inputs come from the calibration cells, each with its source (issue 17):
the lookup order of the rheometer calibration, the mapping's provenance table, the model choice
of the FEM side and its errors, the nonlocal model's wall stress from the vertex stress."""

from __future__ import annotations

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

"""Sweep studies: analysis of known synthetic sweeps, the command's input checks, end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from coupling_studies.jenike import conical_mass_flow_limit
from coupling_studies.studies import BeverlooStudy, FlowPatternMapStudy, study_from_dict
from coupling_studies.studies.flow_pattern_map import delta_from_mu
from coupling_studies.sweep import CaseResult, SweepResult
from hopperfem.cli import main


def fake_sweep(study, value_of):
    results = []
    for i, params in enumerate(study.cases()):
        results.append(CaseResult(key=f"{i:064d}", case="fake:case", parameters=params,
                                  status="ok", value=value_of(params)))
    return SweepResult(tuple(results))


def test_flow_pattern_map_finds_a_planted_boundary_and_its_jenike_difference(tmp_path):
    """Ratios fall linearly through the threshold at 37° + 0 φ_w: the analysis must find 37°."""
    study = FlowPatternMapStudy(geometries=("cone",), half_angles_deg=(20.0, 30.0, 40.0, 50.0),
                                wall_friction_deg=(10.0,))

    def value(p):
        ratio = 0.1 + 0.02 * (37.0 - p["half_angle_deg"])
        return {"flow_pattern": "mass" if ratio >= 0.1 else "funnel", "wall_to_axis_ratio": ratio,
                "discharge_rate": 1.0, "discharge_rate_unit": "kg/s"}

    summary = study.analyse(fake_sweep(study, value), tmp_path)
    (b,) = summary["boundaries"]
    assert b["fem_limit_deg"] == pytest.approx(37.0)
    delta = math.degrees(math.asin(3 * 0.38 / (2 * math.sqrt(3) - 0.38)))
    assert b["jenike_limit_deg"] == pytest.approx(conical_mass_flow_limit(delta, 10.0))
    assert b["difference_deg"] == pytest.approx(37.0 - b["jenike_limit_deg"])
    assert (tmp_path / "figures" / "flow_pattern_map.png").stat().st_size > 0
    assert "fem_limit_deg" in (tmp_path / "flow_pattern_boundaries.csv").read_text()


def test_inverse_matching_gives_back_the_friction_coefficient():
    from hopperfem.drucker_prager import drucker_prager_constants

    for mu in (0.3, 0.5):
        for geometry, matching in (("wedge", "plane_strain_isochoric"), ("cone", "inner")):
            phi = math.radians(delta_from_mu(mu, geometry))
            assert drucker_prager_constants(phi, 0.0, matching)[0] == pytest.approx(mu)


def test_beverloo_study_recovers_planted_law(tmp_path):
    study = BeverlooStudy()
    C, k, d, rho = 0.6, 1.5, 3e-3, 1500.0

    def value(p):
        n = 2.5 if p["geometry"] == "cone" else 1.5
        W = C * rho * math.sqrt(9.81) * (p["outlet_size"] - k * d) ** n
        return {"discharge_rate": W, "discharge_rate_unit": "kg/s", "flow_pattern": "mass",
                "grain_diameter": d, "bulk_density": rho}

    summary = study.analyse(fake_sweep(study, value), tmp_path)
    assert [f["geometry"] for f in summary["fits"]] == ["wedge", "cone", "flat"]
    for fit in summary["fits"]:
        assert fit["fixed_exponent"]["C"] == pytest.approx(C, rel=1e-6)
        assert fit["fixed_exponent"]["k"] == pytest.approx(k, rel=1e-5)
        expected = 2.5 if fit["outlet"] == "circular" else 1.5
        assert fit["free_exponent"]["exponent"] == pytest.approx(expected, rel=1e-5)
    assert (tmp_path / "figures" / "beverloo.png").exists()


def test_study_tables_reject_unknown_keys_and_too_few_outlets():
    with pytest.raises(ValueError, match="unknown keys"):
        study_from_dict({"study": "beverloo", "outlet_size": 0.01})
    with pytest.raises(ValueError, match="at least 5"):
        study_from_dict({"study": "beverloo", "outlet_sizes": [0.01, 0.02]})
    with pytest.raises(ValueError, match="study"):
        study_from_dict({"study": "nope"})


def test_sweep_command_reports_bad_config_cleanly(tmp_path, capsys):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text('study = "beverloo"\n[parameters]\nwall_frictoin_deg = 3.0\n')
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "out")]) == 2
    assert "unknown keys ['wall_frictoin_deg']" in capsys.readouterr().err
    cfg.write_text('study = "beverloo"\n[cluster]\nworker = 3\n')
    assert main(["sweep", str(cfg)]) == 2


def sweep_two_cone_cases_end_to_end(tmp_path, workers: int, mesh_size: float):
    """`hopperfem sweep` of the flow-pattern map's two cone cases (20 and 60 deg, phi_w 15 deg) on
    a Dask LocalCluster of ``workers``: both solved with a positive rate, then all from the cache."""
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(f"""
study = "flow_pattern_map"
[cluster]
workers = {workers}
[parameters]
geometries = ["cone"]
half_angles_deg = [20.0, 60.0]
wall_friction_deg = [15.0]
bin_height = 0.01
mesh_size = {mesh_size}
""")
    out = tmp_path / "report"
    assert main(["sweep", str(cfg), "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_cases"] == 2 and summary["n_failed"] == 0
    rows = json.loads((out / "results.json").read_text())
    assert all(r["value"]["discharge_rate"] > 0 for r in rows)
    assert main(["sweep", str(cfg), "--out", str(out), "--no-progress"]) == 0  # rerun: from the cache
    assert json.loads((out / "summary.json").read_text())["n_cached"] == 2


def test_sweep_command_end_to_end_one_fem_case_reduced(tmp_path):
    """Reduced twin of the slow end-to-end sweep: the same command path (config file, a dask
    LocalCluster, real FEM cases, report, rerun from the cache) with one worker and the two cone
    cases (20 and 60 deg, phi_w 15 deg) on an 8 mm mesh instead of 6 mm; same checks."""
    sweep_two_cone_cases_end_to_end(tmp_path, workers=1, mesh_size=0.008)


@pytest.mark.slow
def test_sweep_command_end_to_end_two_fem_cases(tmp_path):
    sweep_two_cone_cases_end_to_end(tmp_path, workers=2, mesh_size=0.006)


def test_reanalyse_rebuilds_the_summary_from_results_json(tmp_path):
    import dataclasses

    from coupling_studies.studies.common import reanalyse

    study = FlowPatternMapStudy(geometries=("wedge",), half_angles_deg=(20.0, 40.0, 60.0),
                                wall_friction_deg=(10.0,))

    def value(p):
        ratio = 0.5 if p["half_angle_deg"] < 45 else 0.01
        return {"flow_pattern": "mass" if ratio >= 0.1 else "funnel", "wall_to_axis_ratio": ratio,
                "discharge_rate": 1.0, "discharge_rate_unit": "kg/(s m)"}

    sweep = fake_sweep(study, value)
    sweep.write(tmp_path, "results")
    (tmp_path / "parameters.json").write_text(json.dumps(
        {"study": {"study": study.name, **dataclasses.asdict(study)}}))
    (tmp_path / "summary.json").write_text(json.dumps({"n_cases": 3}))
    summary = reanalyse(tmp_path)
    (b,) = summary["boundaries"]
    assert b["fem_limit_deg"] == pytest.approx(40.0 + (0.5 - 0.1) / (0.5 - 0.01) * 20.0)
    assert summary["n_cases"] == 3

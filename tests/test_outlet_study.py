"""The outlet-size study (issue 17): its geometry rule, its analysis, and the quick mode end to end
(tiny DEM wedge, the three models), rerun from the sweep cache and from scratch."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import pytest

from coupling_studies.studies import OutletStudy, run_study, study_from_dict
from coupling_studies.studies.outlet_study import beverloo_fits, record, study_geometry, target_verdicts, targets
from coupling_studies.sweep import ClusterOptions

QUICK = dict(study="outlet_study", wedge_outlets=[0.02], cone_outlets=[], models=["local", "dilatant", "nonlocal", "nonlocal_dilatant"],
             bin_ratio=2.5, wedge_bin_clearance=0.0, wedge_bin_height_factor=0.4, quick=True, nonlocal_rtol=1e-2)
CONFIGS = Path(__file__).resolve().parents[1] / "coupling_studies" / "studies" / "configs"
NUMBERS = ("W_dem", "W_dem_err", "W_fem", "ratio", "velocity_l2", "wall_normal_l2", "wall_shear_l2", "phi_l2",
           "stagnant_iou")


def test_geometry_rule_bin_and_height():
    g = study_geometry("wedge", 0.02, 2.5, 30.0, 0.4, 0.003)
    assert (g.outlet_width, g.bin_width, g.bin_height) == (0.02, 0.11, 0.044)  # D + 30 d wins over 2.5 D
    g = study_geometry("wedge", 0.09, 2.5, 30.0, 0.4, 0.003)
    assert (g.bin_width, g.bin_height) == (0.225, 0.09)  # 2.5 D wins
    c = study_geometry("cone", 0.018, 2.5, 10.0, 0.8, 0.003)
    assert (c.outlet_diameter, c.bin_diameter, c.bin_height) == (0.018, 0.048, 0.0384)
    assert g.half_angle_deg == c.half_angle_deg == 30.0
    with pytest.raises(ValueError, match="geometry"):
        study_geometry("silo", 0.02, 2.5, 30.0, 0.4, 0.003)


def test_study_refuses_bad_fields():
    with pytest.raises(ValueError, match="models"):
        study_from_dict(dict(QUICK, models=["local", "viscous"]))
    with pytest.raises(ValueError, match="both empty"):
        study_from_dict(dict(QUICK, wedge_outlets=[]))
    with pytest.raises(ValueError, match="unknown keys"):
        study_from_dict(dict(QUICK, outlets=[0.02]))


def test_targets_follow_the_issue():
    small = targets({"D_over_d": 6.7, "ratio": 1.14, "velocity_l2": 0.15, "wall_normal_l2": 0.21})
    assert small["discharge_met"] and small["velocity_met"] and not small["wall_normal_met"]
    large = targets({"D_over_d": 10.0, "ratio": 0.89, "velocity_l2": None, "wall_normal_l2": 0.2})
    assert large["discharge_limit"] == 0.10 and not large["discharge_met"] and large["velocity_met"] is None


def test_beverloo_fit_recovers_the_law_and_flags_the_fem():
    """Rates made by the plane law W = C ρ √g (D − k d)^{3/2}: the fit gives C and k back, and a
    FEM series with k = 0 lies outside the DEM's k interval."""
    rho, d, g = 1500.0, 0.003, 9.80665
    rows = []
    for D in (0.02, 0.03, 0.045, 0.06):
        W_dem = 1.1 * rho * math.sqrt(g) * (D - 1.2 * d) ** 1.5 * (1 + 0.002 * (-1) ** int(D * 1e3))
        W_fem = 1.3 * rho * math.sqrt(g) * D ** 1.5
        rows.append({"geometry": "wedge", "outlet_size": D, "D_over_d": D / d, "model": "local", "W_dem": W_dem,
                     "W_fem": W_fem, "bulk_density": rho})
    fits = {e["source"]: e for e in beverloo_fits(rows)}
    assert fits["DEM"]["C"] == pytest.approx(1.1, rel=0.05) and fits["DEM"]["k"] == pytest.approx(1.2, abs=0.15)
    assert fits["FEM local"]["k"] == pytest.approx(0.0, abs=1e-6)
    assert fits["FEM local"]["k_in_dem_interval"] is False


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """The quick study from scratch: fresh sweep cache and fresh DEM RunCache."""
    root = tmp_path_factory.mktemp("outlet_quick")
    study = study_from_dict(dict(QUICK, dem_cache=str(root / "dem_cache")))
    summary = run_study(study, root / "out", cluster=ClusterOptions(serial=True), cache_dir=root / "cache",
                        progress=False)
    return study, root, summary


def test_quick_study_end_to_end(quick_run):
    study, root, summary = quick_run
    out = root / "out"
    rows = json.loads((out / "outlet_study.json").read_text())
    assert [r["model"] for r in rows] == ["local", "dilatant", "nonlocal", "nonlocal_dilatant"]
    for key in ("geometry", "D_over_d", "model", "W_dem", "W_dem_err", "W_fem", "ratio", "velocity_l2",
                "wall_normal_l2", "wall_shear_l2", "phi_l2", "stagnant_iou"):
        assert all(key in r for r in rows), key
    by = {r["model"]: r for r in rows}
    for m in ("local", "nonlocal"):
        r = by[m]
        assert r["error"] is None, r["error"]
        assert r["W_dem"] > 0 and r["W_fem"] > 0 and r["ratio"] == pytest.approx(r["W_fem"] / r["W_dem"])
        assert all(math.isfinite(r[k]) for k in ("velocity_l2", "wall_normal_l2", "wall_shear_l2", "phi_l2"))
        assert 0 <= r["stagnant_iou"] <= 1
        assert r["wall_shear_l2"] < 0.9  # the nonlocal wall shear is not cancelled between the two walls
    # the dilatant law either solves or its row carries the error (never a silent fallback)
    for m in ("dilatant", "nonlocal_dilatant"):
        d = by[m]
        assert (d["error"] is None and d["W_fem"] > 0) or (d["W_fem"] is None and d["error"]), m
    assert by["local"]["W_dem"] == by["nonlocal"]["W_dem"]  # one DEM run for every model
    md = (out / "outlet_study.md").read_text()
    assert "| wedge | 5.7 |" in md and "Beverloo" in md and "MISSED" in md
    assert (out / "figures" / "ratio_vs_D.png").stat().st_size > 0
    assert (out / "figures" / "fields_wedge.png").stat().st_size > 0
    prov = summary["inputs"]["wedge"]["local"]
    assert prov["wall_friction"]["source"] and prov["fill_height"]["value"] == pytest.approx(0.046, abs=1e-3)
    assert prov["nonlocal_A"]["value"] == 0.5 if "nonlocal_A" in prov else True
    nl = summary["inputs"]["wedge"]["nonlocal"]
    assert nl["nonlocal_A"]["value"] == 0.5 and nl["nonlocal_kink_width"]["value"] == 0.01


def test_quick_study_rerun_from_the_cache_gives_the_same_numbers(quick_run):
    study, root, _ = quick_run
    again = run_study(study, root / "out2", cluster=ClusterOptions(serial=True), cache_dir=root / "cache",
                      progress=False)
    assert again["n_cached"] == 4 and again["n_computed"] == 0
    a = json.loads((root / "out" / "outlet_study.json").read_text())
    b = json.loads((root / "out2" / "outlet_study.json").read_text())
    assert [[r[k] for k in NUMBERS] for r in a] == [[r[k] for k in NUMBERS] for r in b]


def test_quick_case_from_scratch_gives_the_same_numbers(quick_run, tmp_path):
    """A second run with empty caches (DEM included) reproduces the local row exactly (the quick
    DEM of 612 grains: about 10 s CPU, so in the default run)."""
    study, root, _ = quick_run
    fresh = dataclasses.replace(study, models=("local",), dem_cache=str(tmp_path / "dem_cache"))
    run_study(fresh, tmp_path / "out", cluster=ClusterOptions(serial=True), cache_dir=tmp_path / "cache",
              progress=False)
    a = [r for r in json.loads((root / "out" / "outlet_study.json").read_text()) if r["model"] == "local"]
    b = json.loads((tmp_path / "out" / "outlet_study.json").read_text())
    assert [[r[k] for k in NUMBERS] for r in a] == [[r[k] for k in NUMBERS] for r in b]


def _config_study(name):
    cfg = tomllib.loads((CONFIGS / name).read_text())
    return cfg, study_from_dict({"study": cfg["study"], **cfg["parameters"]})


def test_the_documented_configs_are_the_issues_study():
    """``hopperfem sweep .../outlet_study.toml`` (the issue's entry) is the wedge at D/d 6.7-30 and
    the cone at D/d 6-12 (d = 3 mm of the full comparison), the four models, the recorded
    calibration; the quick config is one tiny wedge with the four models."""
    from coupling_studies.hopper_comparison import ComparisonOptions

    d = ComparisonOptions.for_mode().dem.diameter
    cfg, study = _config_study("outlet_study.toml")
    assert [round(D / d, 1) for D in study.wedge_outlets] == [6.7, 10.0, 15.0, 20.0, 30.0]
    assert [round(D / d, 1) for D in study.cone_outlets] == [6.0, 8.0, 10.0, 12.0]
    assert study.models == ("local", "dilatant", "nonlocal", "nonlocal_dilatant") and not study.quick
    assert (CONFIGS.parents[2] / study.calibration_file).is_file()
    assert len(study.cases()) == 36 and cfg["cluster"]["workers"] == 1
    _, quick = _config_study("outlet_study_quick.toml")
    assert quick.quick and quick.wedge_outlets == (0.02,) and not quick.cone_outlets and len(quick.cases()) == 4


def test_target_verdicts_take_the_worst_row():
    rows = [{"model": "local", "D_over_d": 6.7, "ratio": 1.12, "velocity_l2": 0.1, "wall_normal_l2": 0.1, "error": None},
            {"model": "local", "D_over_d": 10.0, "ratio": 0.95, "velocity_l2": 0.2, "wall_normal_l2": 0.1, "error": None},
            {"model": "local", "D_over_d": 15.0, "ratio": 1.11, "velocity_l2": 0.1, "wall_normal_l2": 0.1, "error": None},
            {"model": "nonlocal", "D_over_d": 6.7, "ratio": None, "velocity_l2": None, "wall_normal_l2": None,
             "error": "NewtonStall: x"}]
    v = target_verdicts(rows, [{"geometry": "wedge", "source": "FEM local", "C_in_dem_interval": True,
                                "k_in_dem_interval": False}])
    loc = v["local"]
    assert loc["discharge_large"]["worst"] == pytest.approx(0.11) and loc["discharge_large"]["met"] is False
    assert loc["discharge_small"]["worst"] == pytest.approx(0.12) and loc["discharge_small"]["met"] is True
    assert loc["velocity"]["met"] is False and loc["wall_normal"]["met"] is True
    assert loc["beverloo_wedge"] == {"C_in": True, "k_in": False, "met": False}
    assert v["nonlocal"]["rows"] == 0 and v["nonlocal"]["velocity"]["met"] is None and "dilatant" not in v


def _write_config(path, params, out, cache):
    def val(x):
        return json.dumps(x) if not isinstance(x, bool) else str(x).lower()

    lines = ['study = "outlet_study"', f"out = {json.dumps(str(out))}", f"cache = {json.dumps(str(cache))}",
             "[cluster]", "workers = 1", "[parameters]"]
    lines += [f"{k} = {val(v)}" for k, v in params.items() if k != "study"]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_cli_sweep_and_record_from_the_cache(quick_run, tmp_path):
    """``hopperfem sweep CONFIG`` on the quick study whose cases are cached gives the fixture's
    numbers without computing; ``record`` writes them with provenance, and a case not in the
    cache (a second outlet) is listed as not run with why, its row absent."""
    from hopperfem.cli import main

    study, root, _ = quick_run
    params = dict(QUICK, dem_cache=str(root / "dem_cache"))
    cfg = _write_config(tmp_path / "quick.toml", params, tmp_path / "cli_out", root / "cache")
    assert main(["sweep", str(cfg), "--no-progress"]) == 0
    a = json.loads((root / "out" / "outlet_study.json").read_text())
    b = json.loads((tmp_path / "cli_out" / "outlet_study.json").read_text())
    assert [[r[k] for k in NUMBERS] for r in a] == [[r[k] for k in NUMBERS] for r in b]
    assert json.loads((tmp_path / "cli_out" / "summary.json").read_text())["n_computed"] == 0

    wider = _write_config(tmp_path / "wider.toml", dict(params, wedge_outlets=[0.02, 0.03]), tmp_path / "x",
                          root / "cache")
    d = record(str(wider), str(tmp_path / "report"), str(tmp_path / "rec" / "outlet_study"))
    assert d["commit"] and d["date"] and d["code_fingerprint"] and len(d["case_seconds"]) == 4
    assert [[r[k] for k in NUMBERS] for r in d["rows"]] == [[r[k] for k in NUMBERS] for r in a]
    assert sorted((q["outlet_size"], q["model"]) for q in d["not_run"]) == [
        (0.03, "dilatant"), (0.03, "local"), (0.03, "nonlocal"), (0.03, "nonlocal_dilatant")]
    assert all(q["reason"].startswith("DEM hopper not run") for q in d["not_run"])
    md = (tmp_path / "rec" / "outlet_study.md").read_text()
    assert "Not run: wedge D = 30 mm" in md and "../report/figures/ratio_vs_D.png" in md
    assert (tmp_path / "report" / "figures" / "ratio_vs_D.png").is_file()
    assert json.loads((tmp_path / "rec" / "outlet_study.json").read_text())["target_verdicts"]["local"]["rows"] == 1


def test_study_class_is_registered():
    assert isinstance(study_from_dict(QUICK), OutletStudy)

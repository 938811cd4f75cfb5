"""The main job's quick mode runs end to end and writes every report file with finite metrics."""

import json
import math

import pytest


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def _top(data):
    """Top of the bin of the FEM geometry: transition height + bin height."""
    import math as m

    g = data["parameters"]["fem_geometry"]
    return 0.5 * (g["bin_width"] - g["outlet_width"]) / m.tan(m.radians(g["half_angle_deg"])) + g["bin_height"]


def test_quick_compare_writes_every_report_file_with_finite_metrics(tmp_path):
    from coupling_studies.report import REPORT_FILES
    from hopperfem.cli import main

    out = tmp_path / "report"
    rc = main(["compare", "--quick", "--out", str(out), "--cache-dir", str(tmp_path / "cache"), "--no-progress"])
    assert rc == 0
    for name in REPORT_FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    data = json.loads((out / "results.json").read_text())
    d = data["discharge"]
    for key in ("dem", "fem", "beverloo"):
        assert d[key] is not None and math.isfinite(d[key]) and d[key] > 0, key
    metrics = data["metrics"]
    for key in ("velocity", "wall", "discharge"):
        values = list(_numbers(metrics[key]))
        assert values and all(math.isfinite(v) for v in values), (key, metrics[key])
    assert len(data["targets"]) == 3
    for t in data["targets"]:
        assert math.isfinite(t["value"]) and isinstance(t["met"], bool)
    assert data["parameters"]["continuum"]["bulk_density"] > 0
    # the model and where every continuum input came from (issue 17)
    assert data["model"] == "local"
    prov = data["provenance"]
    for key in ("bulk_density", "mu_s", "mu_2", "I_0", "wall_friction", "fill_height", "grain_diameter"):
        assert prov[key]["source"], key
    assert "hopper wall" not in prov["wall_friction"]["source"]  # never the DEM hopper it is compared with
    assert prov["fill_height"]["value"] == pytest.approx(_top(data), rel=1e-12)  # the geometry, not the DEM bed
    assert data["metrics"]["bed"]["dem_surface_height"] > 0
    from hopperfem.provenance import git_commit

    assert data["run"]["commit"] == git_commit() and data["run"]["date"]  # the code that made them

    # a rerun reuses the cached DEM run (same parameters -> same cache entry)
    rc = main(["compare", "--quick", "--out", str(out), "--cache-dir", str(tmp_path / "cache"), "--no-progress"])
    assert rc == 0
    again = json.loads((out / "results.json").read_text())
    assert again["parameters"]["dem_cache_hit"] is True
    assert again["discharge"]["dem"] == pytest.approx(d["dem"], rel=1e-12)


def test_unknown_case_and_flat_silo_are_clean_errors(tmp_path, capsys):
    from hopperfem.cli import main

    assert main(["compare", "--case", "no_such_case", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "no_such_case" in capsys.readouterr().err
    assert main(["compare", "--case", "silo2d", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "converging hopper" in capsys.readouterr().err

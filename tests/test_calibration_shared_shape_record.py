"""benchmarks/results/calibration_shared_shape.{json,md}: the Markdown is the JSON rendered by
benchmarks/calibration_shared_shape.py, the checks are what `shape_reproducibility` gives now on
the recorded points (no DEM run), and the recorded default verdicts are calibration.json's."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _module():
    spec = importlib.util.spec_from_file_location("calibration_shared_shape",
                                                  ROOT / "benchmarks" / "calibration_shared_shape.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _record():
    return json.loads((RESULTS / "calibration_shared_shape.json").read_text())


def test_markdown_record_is_the_json_rendered():
    assert (RESULTS / "calibration_shared_shape.md").read_text() == _module().markdown(_record())


def test_recorded_checks_are_what_the_analysis_gives_on_the_recorded_points():
    from coupling_studies.calibration import shape_reproducibility

    mod, rec = _module(), _record()
    runs = mod._recorded_runs()
    assert [k for k, *_ in mod.variants()] == list(rec["variants"])
    for key, _, shape, floor, scale, before in mod.variants():
        want = rec["variants"][key]
        assert want["computed_before_verdicts"] == before and want["error_floor"] == floor and want["scale"] == scale
        got = shape_reproducibility(runs, shape, floor, scale)
        assert got["summary"] == want["summary"], key
        assert [c["compared"] for c in got["checks"]] == [c["compared"] for c in want["checks"]]
        for g, w in zip(got["checks"], want["checks"]):
            assert g["verdict"] == w["verdict"], (key, g["compared"])
            if g["verdict"] != "shared":
                assert g["difference"] == pytest.approx(w["difference"], rel=1e-7, abs=1e-10), (key, g["compared"])


def test_recorded_default_verdicts_are_those_of_calibration_json():
    rec, A = _record(), json.loads((RESULTS / "calibration.json").read_text())
    assert rec["recorded_default"]["summary_runs"] == A["reproducibility"]["summary_runs"]
    assert rec["recorded_default"]["summary_seeds"] == A["reproducibility"]["summary_seeds"]
    assert rec["recorded_default"]["constants"]["mu_s"] == A["mu_s"]
    # the rule: a shared constant is never a per-seed MET
    for v in rec["variants"].values():
        shared = [c for c in v["checks"] if c["verdict"] == "shared"]
        assert all(c["level"] == "seeds" and c["compared"].split(":")[0] not in v["per_seed_constants"] for c in shared)
        assert (len(shared) > 0) == (v["shape"] != "per_seed")

"""benchmarks/results/calibration_shared_shape.{json,md}: the Markdown is the JSON rendered by
benchmarks/calibration_shared_shape.py, the checks are what `shape_reproducibility` gives now on
the recorded points (no DEM run), and the recorded default verdicts are calibration.json's."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
#: the fits are least-squares optimizations: on another machine or library build a recorded
#: difference comes back within ~4e-7 of its combined error (measured 2026-12-18); the tables print
#: 3-4 decimals and the verdicts compare with the full error, so this tolerance is far inside both
FIT_TOL = 1e-5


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
                assert g["difference"] == pytest.approx(w["difference"], rel=0, abs=FIT_TOL * w["combined_err"]), (key, g["compared"])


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


def test_independent_test_runs_are_what_the_analyses_give_on_the_four_runs():
    """The record's "independent_tests" hold exactly the recorded test runs of TEST_RUNS (D: seeds
    5 and 6; E: A's command re-run on another machine), and each one's checks are what
    `shape_reproducibility` gives now on A, B, C and that run with each analysis unchanged: only
    checks that involve it, its seeds compared by the same rule, every recorded run against it, and
    a seed it shares with a run of another thread count at the "same seed" level."""
    from coupling_studies.calibration import shape_reproducibility

    mod, rec = _module(), _record()
    tests = mod._test_runs()
    assert sorted(rec.get("independent_tests", {})) == sorted(label for label, *_ in tests)
    if not tests:
        pytest.skip("no independent test run recorded")
    recorded = mod._recorded_runs()
    for label, X, _file, _what in tests:
        t = rec["independent_tests"][label]
        assert t["run"]["commit"] == X["commit"] and t["run"]["seeds"] == X["options"]["seeds"]
        shared_seeds = {s for _, r in recorded if r["options"]["n_threads"] != X["options"]["n_threads"]
                        for s in r["options"]["seeds"]} & set(X["options"]["seeds"])
        assert list(t["variants"]) == [k for k, *_ in mod.variants()]
        for key, _, shape, floor, scale, _before in mod.variants():
            want = t["variants"][key]
            got = shape_reproducibility(recorded + [(label, X)], shape, floor, scale)
            mine = [c for c in got["checks"] if label in c["compared"].replace(",", " ").split()]
            assert [c["compared"] for c in mine] == [c["compared"] for c in want["checks"]], key
            assert {c["level"] for c in mine} == {"seeds", "runs"} | ({"same seed"} if shared_seeds else set())
            assert sum(c["level"] == "runs" for c in mine) == 3 * 4  # A, B, C vs X in four constants
            for g, w in zip(mine, want["checks"]):
                assert g["verdict"] == w["verdict"], (key, g["compared"])
                if g["verdict"] != "shared":
                    assert g["difference"] == pytest.approx(w["difference"], rel=0, abs=FIT_TOL * w["combined_err"]), \
                        (key, g["compared"])
            assert got["summary"]["all"] == want["summary_four_runs"]["all"], key
            assert want["summary"]["all"] == ("MET" if all(c["verdict"] in ("MET", "shared") for c in mine) else "MISSED")
            assert want["spread"]["mu_s"]["values"] == pytest.approx([x["mu_s"] for x in got["runs"]], rel=1e-6)

"""The validation runner: the fast set passes, results are recorded, the README table matches."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hopperfem import validate
from hopperfem.validate import REGISTRY, RESULTS_DIR, Measurement, table_rows

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_table() -> list[str]:
    text = README.read_text()
    end = text.index("<!-- validation-table -->")
    start = text.rindex("| validation | quantity |", 0, end)
    return [line for line in text[start:end].splitlines()[2:] if line.strip()]


def test_readme_table_is_the_recorded_results():
    assert readme_table() == table_rows(), "rerun `python -m hopperfem.validate --table` into README.md"


def test_every_validation_is_recorded_and_every_record_registered():
    recorded = {p.stem for p in RESULTS_DIR.glob("*.json")}
    assert recorded == set(REGISTRY)
    for name in recorded:
        r = json.loads((RESULTS_DIR / f"{name}.json").read_text())
        assert r["passed"] is (r["relative_error"] <= r["tolerance"]
                               and all(r.get("conditions", {}).values())), name
        assert r["provenance"]["commit"] and r["provenance"]["date"] and r["wall_time_s"] > 0


def test_measurement_fails_outside_its_tolerance_and_on_nan():
    assert Measurement("q", 1.009, 1.0, "s", 0.01).passed
    assert not Measurement("q", 1.011, 1.0, "s", 0.01).passed
    assert not Measurement("q", math.nan, 1.0, "s", 0.01).passed


def test_measurement_fails_when_a_condition_fails():
    assert Measurement("q", 1.0, 1.0, "s", 0.01, conditions={"steady": True}).passed
    assert not Measurement("q", 1.0, 1.0, "s", 0.01, conditions={"steady": True, "no escapes": False}).passed


def test_a_validation_needing_a_missing_program_is_refused_by_run_and_skipped_by_main(tmp_path, capsys):
    entry = validate.Validation("needs_nothing_real", lambda: Measurement("q", 1.0, 1.0, "s", 0.1), True, "",
                                requires=("no_such_program_h4",))
    with pytest.raises(RuntimeError, match="no_such_program_h4"):
        validate.run(entry, tmp_path)
    validate.REGISTRY[entry.name] = entry
    try:
        assert validate.main(["--only", entry.name, "--out", str(tmp_path)]) == 0
    finally:
        del validate.REGISTRY[entry.name]
    assert "SKIP needs_nothing_real" in capsys.readouterr().out
    assert not list(tmp_path.glob("*.json"))
    with pytest.raises(ValueError, match="slow validation only"):
        validate.validation("fast_needing_a_program", requires=("liggghts",))(lambda: None)


def test_unknown_name_is_a_clear_error():
    with pytest.raises(ValueError, match="no_such_validation"):
        validate.select(["no_such_validation"])


@pytest.mark.parametrize("name", [v.name for v in validate.select()])
def test_fast_validation_passes(name, tmp_path):
    """Each validation of the default set (the reduced twins of the slow ones included) runs,
    passes at its stated tolerance and writes its record."""
    record = validate.run(REGISTRY[name], tmp_path)
    assert record["passed"], record
    assert json.loads((tmp_path / f"{name}.json").read_text())["name"] == name


def test_every_slow_validation_has_a_reduced_twin_in_the_default_set():
    twins = {v.reduces for v in REGISTRY.values() if not v.slow}
    assert {v.name for v in REGISTRY.values() if v.slow} <= twins


def test_switch_friction_interpolates_the_first_crossing_and_fails_without_one():
    assert validate.switch_friction((0.0, 0.4, 0.6), (0.0, 0.0, 0.5)) == pytest.approx(0.5)
    assert math.isnan(validate.switch_friction((0.4, 0.6), (0.0, 0.1)))
    assert not Measurement("q", validate.switch_friction((0.4, 0.6), (0.0, 0.1)), 0.5, "s", 0.2).passed


def test_stale_records_lists_a_record_older_than_a_change_and_not_one_at_head(tmp_path):
    import subprocess

    from hopperfem.provenance import ROOT

    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    changed = subprocess.run(["git", "log", "-1", "--format=%H", "--", *validate.CHECKED_CODE],
                             cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    for name, commit in (("fresh", head), ("old", changed + "~1"), ("bogus", "0" * 40)):
        (tmp_path / f"{name}.json").write_text(json.dumps({"name": name, "provenance": {"commit": commit}}))
    stale = validate.stale_records(tmp_path)
    assert "fresh" not in stale
    assert stale["old"][0] == changed[:len(stale["old"][0])]
    assert stale["bogus"] == ["unknown commit"]


def test_a_record_with_a_code_fingerprint_is_stale_exactly_when_one_of_its_files_changes(tmp_path):
    root = tmp_path / "checkout"
    (root / "hopperfem").mkdir(parents=True)
    used, unused = root / "hopperfem" / "used.py", root / "hopperfem" / "unused.py"
    used.write_text("A = 1\n")
    unused.write_text("B = 1\n")
    records = tmp_path / "records"
    records.mkdir()
    code = {"hopperfem/used.py": validate.file_sha(used)}
    (records / "r.json").write_text(json.dumps({"name": "r", "provenance": {"commit": "0" * 40}, "code": code}))
    assert validate.stale_records(records, root) == {}  # no git needed, the commit not consulted
    unused.write_text("B = 2\n")
    assert validate.stale_records(records, root) == {}
    used.write_text("A = 2\n")
    assert validate.stale_records(records, root) == {"r": ["changed hopperfem/used.py"]}
    used.unlink()
    assert validate.stale_records(records, root) == {"r": ["changed hopperfem/used.py"]}


def test_the_code_fingerprint_holds_the_imported_modules_and_loaded_scripts_of_the_checkout():
    from hopperfem.provenance import ROOT

    validate.load_script("tests/data/make_averaging_settled_column.py")
    code = validate.code_fingerprint()
    assert code["hopperfem/validate.py"] == validate.file_sha(ROOT / "hopperfem" / "validate.py")
    assert "tests/data/make_averaging_settled_column.py" in code
    assert not any(path.startswith(("/", "..")) for path in code)

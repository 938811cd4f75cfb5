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
        assert r["passed"] is (r["relative_error"] <= r["tolerance"])
        assert r["provenance"]["commit"] and r["provenance"]["date"] and r["wall_time_s"] > 0


def test_measurement_fails_outside_its_tolerance_and_on_nan():
    assert Measurement("q", 1.009, 1.0, "s", 0.01).passed
    assert not Measurement("q", 1.011, 1.0, "s", 0.01).passed
    assert not Measurement("q", math.nan, 1.0, "s", 0.01).passed


def test_unknown_name_is_a_clear_error():
    with pytest.raises(ValueError, match="no_such_validation"):
        validate.select(["no_such_validation"])


def test_fast_validations_pass(tmp_path):
    """The default set (~10 s) runs and passes; each writes its record."""
    for entry in validate.select():
        record = validate.run(entry, tmp_path)
        assert record["passed"], record
        assert json.loads((tmp_path / f"{entry.name}.json").read_text())["name"] == entry.name

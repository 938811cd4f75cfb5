"""The full (slow) validations of the registry pass; ``pytest -m slow tests/test_validation_slow.py``.

The recorded results in ``benchmarks/results/validation/`` come from
``python -m hopperfem.validate --slow`` on a clean checkout; these tests write to a temporary
folder. Their reduced twins run in the default test run (``tests/test_validate.py``).
"""

from __future__ import annotations

import pytest

from hopperfem import validate
from hopperfem.validate import REGISTRY


@pytest.mark.slow
@pytest.mark.parametrize("name", [v.name for v in REGISTRY.values() if v.slow])
def test_slow_validation_passes(name, tmp_path):
    if REGISTRY[name].missing():
        pytest.skip(f"{name} needs {REGISTRY[name].missing()} on PATH")
    record = validate.run(REGISTRY[name], tmp_path)
    print(record)
    assert record["passed"], record

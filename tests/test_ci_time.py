"""The CI timing script reads pytest's summary line (benchmarks/ci_time.py)."""

import pytest

from benchmarks.ci_time import pytest_summary


def test_quiet_summary_line_gives_counts_and_session_time():
    out = "....\n1233 passed, 36 deselected, 2 xfailed in 759.12s (0:12:39)\n"
    assert pytest_summary(out) == {"counts": {"passed": 1233, "deselected": 36, "xfailed": 2}, "test_seconds": 759.12}


def test_decorated_summary_line_and_the_last_one_wins():
    out = "== 3 passed in 1.00s ==\n...\n===== 2 failed, 5 passed, 1 skipped in 12.50s =====\n"
    assert pytest_summary(out) == {"counts": {"failed": 2, "passed": 5, "skipped": 1}, "test_seconds": 12.5}


def test_no_summary_says_so():
    with pytest.raises(ValueError, match="no pytest summary line"):
        pytest_summary("ERROR: Could not install packages\n")

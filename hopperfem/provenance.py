"""Where a recorded result came from: the git commit of the code and the date of the run.

Every file under ``benchmarks/results/`` carries these fields (``tests/test_results_provenance.py``
checks it): a JSON file as a top-level ``"provenance"`` object, a Markdown file as a line
``Provenance: commit <hash>, date <ISO 8601>``.
"""

from __future__ import annotations

import datetime
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def git_commit(root: str | Path = ROOT) -> str | None:
    """``git rev-parse HEAD`` plus ``-dirty`` if tracked files differ, or None outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("-dirty" if dirty.strip() else "")


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def provenance(root: str | Path = ROOT) -> dict:
    """``{"commit": ..., "date": ...}`` of a run starting now."""
    return {"commit": git_commit(root), "date": utc_now()}


def markdown_line(record: dict) -> str:
    """The Markdown form of a provenance record."""
    return f"Provenance: commit {record['commit']}, date {record['date']}"

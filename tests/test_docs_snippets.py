"""The documentation's runnable snippets run, and the files the documentation links exist.

Convention: a fenced ```python block directly preceded by the line ``<!-- run -->`` in
README.md or docs/*.md is runnable: it must run as it stands, in a fresh namespace, from an
empty folder (any file it writes goes there), in a few seconds. Other blocks are illustrations
(long runs, fragments) and are not executed.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
RUN_BLOCK = re.compile(r"^<!-- run -->\n```python\n(.*?)^```", re.S | re.M)
LOCAL_LINK = re.compile(r"\]\((?!https?:|#|mailto:)([^)#\s]+)")


def runnable_blocks():
    for doc in DOCS:
        text = doc.read_text()
        for match in RUN_BLOCK.finditer(text):
            line = text.count("\n", 0, match.start()) + 1
            yield pytest.param(match.group(1), id=f"{doc.relative_to(ROOT)}:{line}")


def test_marker_convention_finds_blocks():
    """The regular expression sees the marked blocks (guards against a silently empty run)."""
    assert len(list(runnable_blocks())) >= 2
    sample = "x\n<!-- run -->\n```python\nprint(1)\n```\n"
    assert [m.group(1) for m in RUN_BLOCK.finditer(sample)] == ["print(1)\n"]


@pytest.mark.parametrize("code", list(runnable_blocks()))
def test_runnable_snippet(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "<doc snippet>", "exec"), {"__name__": "__doc_snippet__"})


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_local_links_point_at_files(doc):
    missing = [target for target in LOCAL_LINK.findall(doc.read_text())
               if not (doc.parent / target).exists()]
    assert not missing, f"{doc.name} links to missing files: {missing}"

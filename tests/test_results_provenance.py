"""Every recorded result in benchmarks/results/ says which commit produced it and when."""

from __future__ import annotations

import datetime
import json
import re
from pathlib import Path

import pytest

from hopperfem.provenance import markdown_line, provenance

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
FILES = sorted(p for p in RESULTS.rglob("*") if p.is_file() and p.suffix in (".json", ".md"))
COMMIT = re.compile(r"^[0-9a-f]{7,40}([-+]dirty)?$")
MD_LINE = re.compile(r"^Provenance: commit ([0-9a-f]{7,40}(?:-dirty)?), date (\S+?)(?: to (\S+?))?[\s(]", re.M)


def record_of(path: Path) -> dict:
    """The provenance of one results file: JSON ``provenance`` object (or top-level ``commit``
    and ``date``), Markdown ``Provenance:`` line."""
    if path.suffix == ".json":
        data = json.loads(path.read_text())
        assert isinstance(data, dict), f"{path.name}: top level must be an object"
        return data.get("provenance", data)
    match = MD_LINE.search(path.read_text() + "\n")
    return _of_match(match) if match else {}


def _of_match(match) -> dict:
    """``{"commit", "date"}`` of a ``Provenance:`` line; the date "<start> to <end>" of a long run
    as the JSON records write it."""
    date = match.group(2) + (f" to {match.group(3)}" if match.group(3) else "")
    return {"commit": match.group(1), "date": date}


def test_there_are_results_files():
    assert len(FILES) > 10


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(RESULTS)))
def test_results_file_carries_commit_and_date(path):
    record = record_of(path)
    assert COMMIT.match(str(record.get("commit"))), f"{path.name}: commit {record.get('commit')!r}"
    # an ISO 8601 date, or the interval "<start> to <end>" of a long run
    date = datetime.datetime.fromisoformat(str(record.get("date")).split(" to ")[0].rstrip("."))
    assert datetime.datetime(2026, 1, 1, tzinfo=date.tzinfo) < date


def test_provenance_of_a_run_is_the_checkout():
    record = provenance()
    assert COMMIT.match(record["commit"])
    assert record_of_line(markdown_line(record)) == record


def record_of_line(line: str) -> dict:
    match = MD_LINE.search(line + "\n")
    return _of_match(match)


def figure_of_a_record(path: Path) -> bool:
    """A PNG figure under ``<stem>/figures/`` beside a ``<stem>.md`` or ``<stem>.json`` record (whose
    provenance is checked above) is that record's."""
    rel = path.relative_to(RESULTS)
    return (path.suffix == ".png" and len(rel.parts) >= 3 and rel.parts[-2] == "figures"
            and any((RESULTS / Path(*rel.parts[:-2])).with_suffix(s).is_file() for s in (".md", ".json")))


def test_every_results_file_is_one_that_carries_its_provenance():
    """Only JSON and Markdown files live in benchmarks/results/ (the two formats whose provenance
    the test above reads), and the PNG figures of such a record in ``<stem>/figures/``; anything
    else would escape the check."""
    others = sorted(str(p.relative_to(RESULTS)) for p in RESULTS.rglob("*") if p.is_file()
                    and p.suffix not in (".json", ".md") and not figure_of_a_record(p))
    assert not others, f"results files without a provenance check: {others}"
    assert not figure_of_a_record(RESULTS / "orphan" / "figures" / "x.png")  # no orphan.md/json beside it


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(RESULTS)))
def test_results_file_commit_is_a_commit_of_this_repository(path):
    """The recorded commit (without a -dirty/+uncommitted mark) is one git knows, so `git show`
    finds the code that made the file."""
    import subprocess

    commit = re.split(r"[-+]", str(record_of(path).get("commit")))[0]
    found = subprocess.run(["git", "cat-file", "-e", f"{commit}^{{commit}}"], cwd=RESULTS,
                           capture_output=True)
    assert found.returncode == 0, f"{path.name}: commit {commit!r} is not in this repository"


def _interval(date: str) -> tuple[datetime.datetime, datetime.datetime]:
    """Start and end of a record's date (an ISO 8601 time, or "<start> to <end>"; no time zone
    means UTC); a single time is both."""
    def parse(x):
        t = datetime.datetime.fromisoformat(x.rstrip("."))
        return t if t.tzinfo else t.replace(tzinfo=datetime.timezone.utc)

    start, _, end = date.partition(" to ")
    return parse(start), parse(end or start)


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(RESULTS)))
def test_results_file_commit_is_in_the_history_of_head_and_the_run_ends_after_it(path):
    """The recorded commit is an ancestor of HEAD (not a commit of a dropped branch, whose code the
    history no longer holds), and the run cannot have ended before that commit existed (a record
    that names a later commit than the code it ran, or a date copied from an older record, fails).
    A run of uncommitted code names the commit its code went into and ends after it (a start date
    alone then is before the commit: the record says "<start> to <end>")."""
    import subprocess

    record = record_of(path)
    commit = re.split(r"[-+]", str(record.get("commit")))[0]
    ancestor = subprocess.run(["git", "merge-base", "--is-ancestor", commit, "HEAD"], cwd=RESULTS,
                              capture_output=True)
    assert ancestor.returncode == 0, f"{path.name}: commit {commit!r} is not an ancestor of HEAD"
    committed = _commit_time(commit)
    _, ended = _interval(str(record.get("date")))
    assert ended >= committed - datetime.timedelta(seconds=1), (
        f"{path.name}: run dated {record.get('date')} ends before its commit {commit} was committed ({committed})")


PAIRS = sorted({p.with_suffix("") for p in FILES if p.suffix == ".md"}
               & {p.with_suffix("") for p in FILES if p.suffix == ".json"})


@pytest.mark.parametrize("stem", PAIRS, ids=lambda p: str(p.relative_to(RESULTS)))
def test_markdown_and_json_of_one_record_name_the_same_run(stem):
    """``<stem>.md`` beside ``<stem>.json`` is the same run's summary: the same commit and the same
    start (a JSON re-recorded under an old Markdown, or the reverse, fails)."""
    md, js = record_of(stem.with_suffix(".md")), record_of(stem.with_suffix(".json"))
    assert md.get("commit") == js.get("commit"), f"{stem.name}: md {md.get('commit')} vs json {js.get('commit')}"
    assert _interval(str(md.get("date")))[0] == _interval(str(js.get("date")))[0], (
        f"{stem.name}: md {md.get('date')} vs json {js.get('date')}")


@pytest.mark.parametrize("path", [p for p in FILES if p.suffix == ".json"],
                         ids=lambda p: str(p.relative_to(RESULTS)))
def test_a_superseded_result_names_an_existing_successor(path):
    record = record_of(path)
    if record.get("status") == "superseded":
        successor = record.get("superseded_by")
        assert successor and (path.parent / successor).exists(), f"{path.name}: superseded_by {successor!r}"


# --- the studies' recorded reports (coupling_studies/studies/reports/*/parameters.json)

REPORTS = RESULTS.parents[1] / "coupling_studies" / "studies" / "reports"
REPORT_PARAMETERS = sorted(REPORTS.glob("*/parameters.json"))


def _commit_time(commit: str) -> datetime.datetime:
    import subprocess

    out = subprocess.run(["git", "show", "-s", "--format=%cI", commit], cwd=REPORTS, capture_output=True,
                         text=True)
    assert out.returncode == 0, f"commit {commit!r} is not in this repository"
    return datetime.datetime.fromisoformat(out.stdout.strip())


def test_there_are_study_reports():
    assert len(REPORT_PARAMETERS) >= 9


@pytest.mark.parametrize("path", REPORT_PARAMETERS, ids=lambda p: p.parent.name)
def test_study_report_carries_commit_and_date(path):
    """Each report's ``parameters.json`` names the commit (``git_head``, the HEAD when the run
    ended) and the date (the run's start, or the interval "<start> to <end>" that git dates an
    undated earlier run to); the run cannot have ended before its commit existed."""
    data = json.loads(path.read_text())
    head = str(data.get("git_head"))
    assert COMMIT.match(head), f"{path.parent.name}: git_head {head!r}"
    committed = _commit_time(re.split(r"[-+]", head)[0])
    start, _, end = str(data.get("date")).partition(" to ")
    start = datetime.datetime.fromisoformat(start)
    assert start.tzinfo is not None, f"{path.parent.name}: date {data.get('date')!r} without a time zone"
    wall = json.loads((path.parent / "summary.json").read_text())["wall_time_s"]
    ended = datetime.datetime.fromisoformat(end) if end else start + datetime.timedelta(seconds=wall)
    assert start <= ended and ended >= committed - datetime.timedelta(seconds=1), (
        f"{path.parent.name}: run dated {data['date']} ends before its git_head was committed ({committed})")

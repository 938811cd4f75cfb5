"""How long the default test run takes: the CI script (`.ci/run`) on a clean clone, timed.

Clones the repository's HEAD (``--repo``, default this checkout) into a temporary directory and
runs its `.ci/run` there: a fresh virtual environment, the install the README gives, and the
README's test command, with numba's cache empty (a clean clone has no ``__pycache__``). Records
the wall time of the whole script, the test session's own time as pytest reports it, the user
CPU time of everything it ran, pytest's outcome counts and the machine's load average before and
after.

Usage::

    python benchmarks/ci_time.py                 # clone this checkout's HEAD, run, record

Writes ``benchmarks/results/ci_time.json`` and ``ci_time.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"

SUMMARY = re.compile(r"^=*\s*(?P<counts>\d+ \w+.*?) in (?P<seconds>[0-9.]+)s(?: \((?P<hms>[0-9:]+)\))?\s*=*$", re.M)


def pytest_summary(output: str) -> dict:
    """Outcome counts and the session time of pytest's last summary line, e.g.
    ``1233 passed, 36 deselected, 2 xfailed in 759.12s (0:12:39)``."""
    matches = list(SUMMARY.finditer(output))
    if not matches:
        raise ValueError("no pytest summary line in the CI output (did the install fail?)")
    last = matches[-1]
    counts = {word: int(n) for n, word in re.findall(r"(\d+) (\w+)", last.group("counts"))}
    return {"counts": counts, "test_seconds": float(last.group("seconds"))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repo", type=Path, default=ROOT, help="repository to clone (its HEAD)")
    ap.add_argument("--out", type=Path, default=RESULTS / "ci_time")
    args = ap.parse_args(argv)

    from hopperfem.provenance import markdown_line, provenance

    with tempfile.TemporaryDirectory(prefix="ci_time_") as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(args.repo), str(clone)], check=True)
        prov = provenance(clone)
        load0 = os.getloadavg()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(["bash", ".ci/run"], cwd=clone, capture_output=True, text=True,
                              env=dict(os.environ, CI_VENV=str(Path(tmp) / "venv")))
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        load1 = os.getloadavg()
    print(proc.stdout[-2000:], proc.stderr[-2000:], sep="\n")
    summary = pytest_summary(proc.stdout)
    record = {"provenance": prov, "exit_code": proc.returncode, **summary, "total_seconds": wall,
              "user_cpu_seconds": after.ru_utime - before.ru_utime,
              "loadavg_before": load0, "loadavg_after": load1, "cpus": os.cpu_count(),
              "command": "bash .ci/run on a clean clone"}
    args.out.with_suffix(".json").write_text(json.dumps(record, indent=2))

    def mmss(s):
        return f"{int(s // 60)} min {int(round(s % 60)):02d} s"

    counts = ", ".join(f"{n} {w}" for w, n in summary["counts"].items())
    args.out.with_suffix(".md").write_text("\n".join([
        "# The default test run: the CI script on a clean clone", "", markdown_line(prov), "",
        f"`.ci/run` (fresh venv, `pip install -e \".[test]\"`, `python -m pytest -q`, numba cache empty) on a "
        f"clean clone, {os.cpu_count()} cores, load average {load0[0]:.1f} before and {load1[0]:.1f} after:", "",
        f"- exit code {proc.returncode}; {counts};",
        f"- tests {mmss(summary['test_seconds'])}, all {mmss(wall)} with the venv and the install;",
        f"- user CPU {record['user_cpu_seconds']:.0f} s.", ""]))
    print(f"tests {mmss(summary['test_seconds'])}, all {mmss(wall)}, exit {proc.returncode}")
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())

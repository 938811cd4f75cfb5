"""The DEM package stands alone: no module under dem/ imports coupling_studies (the studies and the
DEM-vs-FEM comparison sit on top of dem, never below it)."""

from __future__ import annotations

import ast
from pathlib import Path

import dem

def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module


def test_dem_imports_nothing_from_coupling_studies():
    root = Path(dem.__file__).parent
    files = sorted(root.rglob("*.py"))
    assert len(files) > 10
    bad = []
    for path in files:
        for name in _imports(path):
            if name.split(".")[0] == "coupling_studies":
                bad.append(f"{path.relative_to(root)}: {name}")
    assert not bad, bad

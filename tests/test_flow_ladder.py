"""The refinement-ladder benchmark (benchmarks/flow_ladder.py) on small meshes: the issue-21
silo on its half converges on all three levels (sizes halved per level, each level started
from the coarser solution), and its record lists every attempted solve."""

import importlib.util
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "flow_ladder", Path(__file__).resolve().parent.parent / "benchmarks" / "flow_ladder.py")
flow_ladder = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(flow_ladder)


def test_silo_ladder_halves_the_outlet_elements_per_level():
    _, meshes = flow_ladder.silo_ladder(1.10, outlet_elements=12, levels=3, element_size=0.2)
    counts = [m.t.shape[1] for m in meshes]
    assert counts[0] < counts[1] < counts[2]
    assert all("axis" in m.boundaries for m in meshes)  # the symmetric half


def test_coarse_silo_ladder_converges_on_every_level():
    # the wider outlet (2W = 1.10): the one whose finest level fails at 2W/48 (the record)
    record = flow_ladder.run_silo(1.10, outlet_elements=12, levels=3, element_size=0.2)
    assert record["converged"], record["error"]
    converged = [a for a in record["attempts"] if a["converged"]]
    assert [a["level"] for a in converged] == [0, 1, 2]
    rates = [a["discharge_rate"] for a in converged]
    # the discharge of the refined levels within a few per cent of each other (mesh convergence)
    assert rates[2] == pytest.approx(rates[1], rel=0.05) and rates[2] > 0

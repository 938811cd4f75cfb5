"""`hopperfem compare` reports the local law when the asked-for model's steady solve fails."""

import dataclasses

import pytest

from coupling_studies import hopper_comparison as hc
from hopperfem.nonlinear import SolveDivergedError


@dataclasses.dataclass
class FakePrepared:
    notes: list


def test_a_diverged_dilatant_solve_falls_back_to_the_local_law_and_says_so(monkeypatch, capsys):
    calls = []

    def model_results(pre, model, local=None, stages=None):
        calls.append((model, list(pre.notes)))
        if model == "dilatant":
            raise SolveDivergedError("the dilatancy path stopped at 0.5 of the law", [], (2, 1.0, 1.0))
        return {"model": model, "notes": list(pre.notes)}, None

    monkeypatch.setattr(hc, "model_results", model_results)
    results = hc._model_results_or_local(FakePrepared(notes=["DEM: ..."]), "dilatant", stages=None)
    assert [c[0] for c in calls] == ["dilatant", "local"]
    assert results["model"] == "local"
    assert results["fallback"] == {"from": "dilatant", "reason": "the dilatancy path stopped at 0.5 of the law"}
    assert results["notes"][0].startswith("FALLBACK: the dilatant model's steady solve did not converge")
    assert results["notes"][1:] == ["DEM: ..."]
    assert "did not converge" in capsys.readouterr().err


def test_a_diverged_local_solve_is_not_hidden(monkeypatch):
    def model_results(pre, model, local=None, stages=None):
        raise SolveDivergedError("pseudo-transient continuation diverged", [], (0, 1.0, 1.0))

    monkeypatch.setattr(hc, "model_results", model_results)
    with pytest.raises(SolveDivergedError):
        hc._model_results_or_local(FakePrepared(notes=[]), "local", stages=None)


def test_the_full_run_defaults_to_the_dilatant_law_and_the_quick_one_to_the_local_law():
    assert hc.ComparisonOptions.for_mode(quick=False).model == hc.DEFAULT_MODEL == "dilatant"
    assert hc.ComparisonOptions.for_mode(quick=True).model == hc.QUICK_MODEL == "local"

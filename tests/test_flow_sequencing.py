"""Mesh sequencing of the steady flow (hopperfem.sequencing): a finer mesh started from the
coarser solution converges to the cold start's answer in fewer linear solves; a failure names
the level and what to try."""

import dataclasses

import pytest

from hopperfem.cases import load_case
from hopperfem.conditions import hopper_conditions
from hopperfem.flow import SolverOptions, solve_steady
from hopperfem.geometry import MeshOptions
from hopperfem.material import GLASS_BEADS_3MM
from hopperfem.nonlinear import SolveDivergedError
from hopperfem.sequencing import mesh_ladder, solve_sequence
from hopperfem.symmetry import half_mesh

BCS = hopper_conditions(symmetric_half=True)


def _ladder(finest, levels):
    geometry = load_case("wedge30").geometry
    return [half_mesh(m) for m in mesh_ladder(geometry, finest, levels, 2.0)]


def test_mesh_ladder_halves_every_size_per_level():
    geometry = load_case("wedge30").geometry
    finest = MeshOptions(element_size=0.008, outlet_element_size=0.002, refinement_distance=0.03)
    meshes = mesh_ladder(geometry, finest, 3, 2.0)
    counts = [m.t.shape[1] for m in meshes]
    assert counts[0] < counts[1] < counts[2]
    assert 2.5 < counts[2] / counts[1] < 5.5  # sizes halved: about 4x the elements
    with pytest.raises(ValueError, match="levels"):
        mesh_ladder(geometry, finest, 0)
    with pytest.raises(ValueError, match="factor"):
        mesh_ladder(geometry, finest, 2, 1.0)


def test_sequenced_fine_solve_matches_cold_start_in_fewer_linear_solves():
    finest = MeshOptions(element_size=0.012, outlet_element_size=0.003, refinement_distance=0.03,
                         symmetric=True)
    coarse_mesh, fine_mesh = _ladder(finest, 2)
    cold = solve_steady(fine_mesh, GLASS_BEADS_3MM, BCS, SolverOptions())
    coarse, fine = solve_sequence([coarse_mesh, fine_mesh], GLASS_BEADS_3MM, BCS, SolverOptions())
    assert fine.n_unknowns == cold.n_unknowns > 2 * coarse.n_unknowns
    # the same discrete solution (both to rtol 1e-8) ...
    assert fine.discharge_rate == pytest.approx(cold.discharge_rate, rel=1e-7)
    # ... in fewer linear solves on the fine mesh (measured on wedge30 4 mm from 8 mm, full
    # domain: 17 against 47)
    assert len(fine.history) < 0.7 * len(cold.history)


def test_failed_sequence_names_the_level_and_what_to_try():
    finest = MeshOptions(element_size=0.016, outlet_element_size=0.004, refinement_distance=0.03,
                         symmetric=True)
    meshes = _ladder(finest, 2)
    options = SolverOptions(max_ptc_iterations=2)
    with pytest.raises(SolveDivergedError) as info:
        solve_sequence(meshes, GLASS_BEADS_3MM, BCS, options)
    message = str(info.value)
    assert "mesh level 0 of 2" in message and "cold start" in message
    assert "what to try" in message and "solve_sequence" in message and "symmetric_half" in message
    with pytest.raises(SolveDivergedError, match="what to try"):
        solve_steady(meshes[0], GLASS_BEADS_3MM, BCS, options)
    with pytest.raises(ValueError, match="meshes is empty"):
        solve_sequence([], GLASS_BEADS_3MM, BCS)
    with pytest.raises(ValueError, match="initial or coarse"):
        coarse = dataclasses.replace  # any object: refused before it is used
        solve_steady(meshes[0], GLASS_BEADS_3MM, BCS, SolverOptions(), initial=(0, 0),
                     coarse=coarse)


def test_level_whose_warm_start_fails_is_solved_cold(monkeypatch):
    import hopperfem.sequencing as sequencing

    finest = MeshOptions(element_size=0.016, outlet_element_size=0.004, refinement_distance=0.03,
                         symmetric=True)
    meshes = _ladder(finest, 2)
    calls = []

    def solve(mesh, *args, coarse=None, **kwargs):
        calls.append(("warm" if coarse is not None else "cold", args[2].max_ptc_iterations))
        if coarse is not None:
            raise SolveDivergedError("pseudo-transient continuation did not converge", [], (2, 0, 1))
        return solve_steady(mesh, *args, **kwargs)

    monkeypatch.setattr(sequencing, "solve_steady", solve)
    results = solve_sequence(meshes, GLASS_BEADS_3MM, BCS, SolverOptions())
    assert calls == [("cold", 300), ("warm", sequencing.WARM_PTC_ITERATIONS), ("cold", 300)]
    assert results[1].n_unknowns > results[0].n_unknowns and results[1].discharge_rate > 0


def test_sequence_log_has_one_entry_per_attempted_solve(monkeypatch):
    import hopperfem.sequencing as sequencing

    finest = MeshOptions(element_size=0.016, outlet_element_size=0.004, refinement_distance=0.03,
                         symmetric=True)
    meshes = _ladder(finest, 2)
    real = sequencing.solve_steady

    def solve(mesh, *args, coarse=None, **kwargs):
        if coarse is not None:  # the start from the coarser solution fails: solved cold
            raise SolveDivergedError("pseudo-transient continuation did not converge", [], (2, 0, 1))
        return real(mesh, *args, **kwargs)

    monkeypatch.setattr(sequencing, "solve_steady", solve)
    log = []
    results = solve_sequence(meshes, GLASS_BEADS_3MM, BCS, SolverOptions(), log=log)
    assert [(e["level"], e["start"], e["converged"]) for e in log] == [
        (0, "cold", True), (1, "coarse", False), (1, "cold", True)]
    assert log[1]["message"].startswith("pseudo-transient") and log[1]["discharge_rate"] is None
    assert log[2]["discharge_rate"] == results[1].discharge_rate
    assert log[2]["linear_solves"] == len(results[1].history) > 0
    assert [e["elements"] for e in log] == [meshes[0].t.shape[1]] + 2 * [meshes[1].t.shape[1]]
    assert all(e["cpu_time"] > 0 and e["wall_time"] > 0 for e in (log[0], log[2]))

"""`hopperfem calibrate` end to end at a reduced size: the default-run twin of the slow
tests/test_calibration.py::test_quick_calibration_command_writes_json_and_plot.

The command path is the real one (`hopperfem.cli.main` -> `hopperfem.commands.calibrate.run`:
case file, options, rheometer cells, wall cell, h_stop layer, benchmark block, calibration.json,
calibration.png); only `quick_options`, which the command calls for ``--quick``, is made smaller:
the minimum Lees-Edwards cell (4.5 x 3 d, 140 grains), windows of 5-10 inertial times, 4 inertial
numbers from the case file, one wall-cell level and one 3 d h_stop layer. The protocol's trend
tolerances are opened so that every point counts as steady and every fit runs (windows this short
are never steady by the real criteria); the defaults of coupling_studies.calibration, which enter
the calibration's parameter hash, are untouched. About 9 s of CPU.
"""

import dataclasses
import json
import math

import pytest


def tiny_quick_options(real):
    """A `quick_options` that builds the real quick options and shrinks cell, protocol, wall cell
    and h_stop."""
    from coupling_studies.calibration import WallFrictionOptions
    from dem.rheometer import ShearProtocol

    def quick(**kw):
        cell = kw.pop("cell")
        kw["cell"] = dataclasses.replace(cell, length_x=4.5, length_y=3.0, n_particles=140)
        protocol = ShearProtocol(settle_strain=0.05, settle_inertial_times=5.0, compress_inertial_times=20.0,
                                 window_strain=0.1, window_inertial_times=5.0, settle_max_inertial_times=10.0,
                                 window_max_inertial_times=10.0, max_window_factor=1.0, n_snapshots=6, n_batches=3,
                                 mu_tolerance=10.0, phi_tolerance=10.0, energy_tolerance=1e3, min_independent=0.0)
        return dataclasses.replace(
            real(**kw), protocol=protocol,
            wall=WallFrictionOptions(run_time=0.05, length_x=5.0, length_y=3.0, layer_height=4.0, angles_deg=(35.0,)),
            h_stop_heights=(3.0,), h_stop_run_time=0.05, h_stop_launch_time=0.02)

    return quick


def test_quick_calibration_command_writes_json_and_plot_reduced(tmp_path, monkeypatch):
    import coupling_studies.calibration as cal
    from hopperfem.cli import main

    monkeypatch.setattr(cal, "quick_options", tiny_quick_options(cal.quick_options))
    case = tmp_path / "tiny.toml"
    case.write_text("[dem]\nwall_friction = 0.3\n[calibration]\ninertial_numbers = [0.01, 0.04, 0.15, 0.6]\n"
                    "seeds = [1]\n")
    out = tmp_path / "out"
    assert main(["calibrate", "--quick", "--case", str(case), "--out", str(out)]) == 0
    res = json.loads((out / "calibration.json").read_text())
    # the slow test's assertions
    for k in ("mu_s", "mu_2", "I_0", "mu_s_err", "phi_max", "phi_a", "phi_max_err", "phi_a_err",
              "wall_friction", "wall_friction_err", "points", "h_stop", "material", "cell", "commit"):
        assert k in res, k
    assert {"I", "mu", "phi", "mu_err", "phi_err", "steady"} <= set(res["points"][0])
    assert (out / "calibration.png").stat().st_size > 1000
    # the run was the reduced one, from the case file
    assert res["cell"]["n_particles"] == 140 and res["options"]["inertial_numbers"] == [0.01, 0.04, 0.15, 0.6]
    assert res["benchmark"]["command"] == f"hopperfem calibrate --quick --case {case}"
    assert res["benchmark"]["cpu_seconds"] > 0 and res["commit"] == res["benchmark"]["commit"]
    # every fit ran (4 points, 3 of them at I <= 0.3) and has a finite error; nothing to note
    assert res["notes"] == []
    for k in ("mu_s", "phi_max", "phi_a", "wall_friction"):
        assert res[k] is not None and math.isfinite(res[k + "_err"]) and res[k + "_err"] > 0, k
    # the physics a cell this small still shows: a frictional, dense flow that dilates with I
    pts = sorted(res["points"], key=lambda p: p["I"])
    assert len(pts) == 4 and all(0.2 < p["mu"] < 1.0 for p in pts)
    assert all(0.45 < p["phi"] < 0.65 for p in pts)
    assert [p["phi"] for p in pts] == sorted((p["phi"] for p in pts), reverse=True)
    # Coulomb at each wall contact, |F_t| <= 0.3 F_n (the case's wall_friction): the sum cannot exceed it
    assert 0.0 < res["wall_friction"] <= 0.3 * (1 + 1e-9)
    assert len(res["h_stop"]) == 1 and res["h_stop"][0]["theta_deg"] == pytest.approx(23.0)


def test_quick_calibration_command_with_the_steady_wall_cell(tmp_path, monkeypatch):
    """``[calibration] wall_cell = "steady"``: the command runs the steady wall cell (reduced here
    to one short level) in place of the tilted one and writes its levels and their mean."""
    import coupling_studies.calibration as cal
    from coupling_studies.wall_cell import SteadyWallOptions
    from hopperfem.cli import main
    from hopperfem.commands import calibrate as command

    monkeypatch.setattr(cal, "quick_options", tiny_quick_options(cal.quick_options))
    real_options_for = command.options_for

    def options_for(case, quick=False, n_threads=1):
        o = real_options_for(case, quick, n_threads)
        assert isinstance(o.wall, SteadyWallOptions) and o.wall.pressure == o.pressure
        return dataclasses.replace(o, wall=dataclasses.replace(
            o.wall, slip_numbers=(1.0,), layer_height=4.0, length_x=4.0, length_y=3.0, settle_slip=5.0, settle_min=20.0,
            window_slip=8.0, window_min=40.0, max_window_factor=1.0, mu_tolerance=1.0, slip_tolerance=1.0,
            rolling_tolerance=1.0, min_independent=0.0))

    monkeypatch.setattr(command, "options_for", options_for)
    case = tmp_path / "steady.toml"
    case.write_text('[dem]\nwall_friction = 0.3\n[calibration]\ninertial_numbers = [0.01, 0.04, 0.15, 0.6]\n'
                    'seeds = [1]\nwall_cell = "steady"\n')
    out = tmp_path / "out"
    assert main(["calibrate", "--quick", "--case", str(case), "--out", str(out)]) == 0
    res = json.loads((out / "calibration.json").read_text())
    (lv,) = res["wall_cell"]["levels"]
    assert res["options"]["wall"]["slip_numbers"] == [1.0] and lv["seed"] == 1
    assert res["wall_friction"] == pytest.approx(lv["mu_w"]) and 0.0 < res["wall_friction"] <= 0.3 * (1 + 1e-9)
    assert abs(lv["mu_w"] - lv["mu_w_drive"]) <= 3 * lv["mu_w_err"] + 0.01
    assert (out / "calibration_wall.png").stat().st_size > 1000  # the steady cell's levels, plotted

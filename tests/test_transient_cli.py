"""``hopperfem discharge``: the result folder holds histories, parameters, snapshots, figures and a
checkpoint that ``--restart`` continues from."""

from __future__ import annotations

import json

from hopperfem.cli import main

CASE = """
[geometry]
kind = "wedge"
half_angle_deg = 30.0
outlet_width = 0.02
bin_width = 0.06
bin_height = 0.02
depth = 0.01

[mesh]
element_size = 0.01
outlet_element_size = 0.005
symmetric = true

[elastoplastic]
youngs_modulus = 1e6
friction_angle_deg = 30.0

[fill]
wall_friction_angle_deg = 20.0

[discharge]
end_time = 0.004
initial_time_step = 0.0005
max_time_step = 0.001
snapshot_interval = 0.002
checkpoint_every = 2
"""


def test_discharge_command_writes_results_and_restarts(tmp_path):
    case = tmp_path / "tiny.toml"
    case.write_text(CASE)
    out = tmp_path / "run"
    assert main(["discharge", str(case), "--out", str(out), "--quiet"]) == 0
    for name in ("history.csv", "history.json", "summary.json", "wall_stress_history.npz",
                 "discharge_rate.png", "wall_stress_history.png", "wall_stress_profiles.png",
                 "snapshots/discharge.pvd", "snapshots/fields_0000.vtu", "frames/frame_0000.png",
                 "checkpoints/latest.npz"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "end_time"
    assert summary["final_discharge_rate"] > 0.0
    assert summary["parameters"]["problem"]["material"]["youngs_modulus"] == 1e6
    assert summary["parameters"]["options"]["end_time"] == 0.004
    assert "<DataSet timestep=" in (out / "snapshots/discharge.pvd").read_text()

    again = tmp_path / "again"
    assert main(["discharge", str(case), "--out", str(again), "--quiet", "--end-time", "0.006",
                 "--restart", str(out / "checkpoints/latest.npz")]) == 0
    resumed = json.loads((again / "summary.json").read_text())
    assert resumed["time"] > summary["time"]
    rows = json.loads((again / "history.json").read_text())["rows"]
    assert rows[0]["time"] == 0.0 and rows[-1]["time"] == resumed["time"]


def test_discharge_command_rejects_unknown_options(tmp_path, capsys):
    case = tmp_path / "bad.toml"
    case.write_text(CASE.replace("checkpoint_every = 2", "checkpoint_every = 2\ntimestep = 1"))
    assert main(["discharge", str(case), "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "timestep" in capsys.readouterr().err

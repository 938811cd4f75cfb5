"""`dem run case.toml`: a tiny drop into a box runs end to end and writes its outputs."""

import json

import numpy as np

from dem.cli import main
from dem.snapshot import Snapshot

CASE = """
[simulation]
dt = 1e-5
box_lo = [-0.01, -0.01, 0.0]
box_hi = [0.01, 0.01, 0.04]

[[materials]]
youngs_modulus = 5e6
poisson_ratio = 0.3
particle_density = 2500.0
restitution = 0.5
friction = 0.5

[particles]
packing = { region = "box", lo = [-0.01, -0.01, 0.0], hi = [0.01, 0.01, 0.03], n = 40, radius = 0.0015, seed = 2 }

[walls]
box = { lo = [-0.01, -0.01, 0.0], hi = [0.01, 0.01, 0.04], open_faces = ["z+"] }

[run]
steps = 400
output_every = 200
out = "out"
"""


def test_dem_run_writes_vtu_snapshots_and_parameters(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text(CASE)
    assert main(["run", str(case), "--no-progress"]) == 0
    out = tmp_path / "out"
    assert sorted(p.name for p in out.glob("particles_*.vtu")) == [
        "particles_000000000.vtu", "particles_000000200.vtu", "particles_000000400.vtu"]
    snap = Snapshot.load(out / "snapshot_000000400.npz")
    assert snap.n_particles == 40 and snap.time > 0
    meta = json.loads((out / "case.json").read_text())
    assert meta["simulation"]["dt"] == 1e-5 and meta["n_particles"] == 40
    assert (out / "restart_000000400.npz").is_file()
    # particles fell under gravity
    assert np.mean(snap.v[:, 2]) < 0


def test_dem_run_reports_bad_input_cleanly(tmp_path, capsys):
    case = tmp_path / "case.toml"
    case.write_text(CASE.replace("poisson_ratio = 0.3", "poisson_ratio = 0.7"))
    assert main(["run", str(case), "--no-progress"]) == 2
    assert "Material.poisson_ratio = 0.7" in capsys.readouterr().err


def test_dem_run_light_record_stops_early_and_writes_only_the_series(tmp_path):
    case = tmp_path / "case.toml"
    text = CASE.replace('n = 40, radius = 0.0015, seed = 2 }',
                        'n = 40, radius = 0.0015, seed = 2 }\nvelocity = [0.0, 0.0, -0.5]')
    text = text.replace('out = "out"', 'out = "out"\nrecord = "light"\nrecord_every = 50\nstop_time = 0.0025')
    case.write_text(text)
    assert main(["run", str(case), "--no-progress"]) == 0
    out = tmp_path / "out"
    assert not list(out.glob("*.vtu")) and not list(out.glob("snapshot_*.npz"))
    series = np.loadtxt(out / "series.csv", delimiter=",", skiprows=1)
    header = (out / "series.csv").read_text().splitlines()[0]
    assert header == "time,n_particles,n_above_outlet,discharged_mass"
    # rows every 50 steps of 1e-5 s from t = 0 up to the stop time 2.5 ms (250 of the 400 steps)
    np.testing.assert_allclose(series[:, 0], np.arange(0, 251, 50) * 1e-5, rtol=1e-9, atol=1e-12)
    assert np.all(series[:, 1] == 40) and np.all(series[:, 2] == 40)  # nothing below z = 0
    assert sorted(p.name for p in out.glob("restart_*.npz")) == ["restart_000000250.npz"]
    # the grains started with the given velocity: after 2.5 ms of free fall v_z = -0.5 - g t
    from dem.simulation import Simulation

    sim = Simulation.from_restart(out / "restart_000000250.npz")
    free = sim.state.v[:, 2] < -0.5  # grains not yet stopped by a wall or a neighbour
    assert free.sum() > 20
    np.testing.assert_allclose(sim.state.v[free, 2], -0.5 - 9.81 * 2.5e-3, rtol=1e-6)


def test_dem_run_refuses_the_old_density_key_and_bad_run_keys(tmp_path, capsys):
    case = tmp_path / "case.toml"
    case.write_text(CASE.replace("particle_density = 2500.0", "density = 2500.0"))
    assert main(["run", str(case), "--no-progress"]) == 2
    assert "materials[0].density is not a key; write particle_density" in capsys.readouterr().err
    for bad, key in (('record = "vtk"', "run.record"), ("stop_time = -1.0", "run.stop_time"),
                     ("min_grains = 2.5", "run.min_grains"), ("stop_after = 3", "stop_after")):
        case.write_text(CASE.replace('out = "out"', f'out = "out"\n{bad}'))
        assert main(["run", str(case), "--no-progress"]) == 2
        assert key in capsys.readouterr().err
    case.write_text(CASE.replace("seed = 2 }", "seed = 2 }\nvelocity = [0.0, 1.0]"))
    assert main(["run", str(case), "--no-progress"]) == 2
    assert "particles.velocity" in capsys.readouterr().err

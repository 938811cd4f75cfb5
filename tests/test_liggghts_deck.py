"""LIGGGHTS decks of the hopper cases (dem.liggghts): deck text, time step, processors grid,
refusals, the reader round trip, and (where LIGGGHTS is installed) short runs of every standard
case, serially and under ``mpirun -np 2``."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from dem.averaging.liggghts import write_dump_atoms
from dem.hopper import OUTLET_DEPTH, DischargeRun, hopper_capacity
from dem.liggghts import (DeckOptions, dem_side_arrays, discharge_run, processor_grid, project_time_step, read_run,
                          settled_bulk_density, write_deck)
from dem.liggghts.deck import DISCHARGE_DECK, FILL_DECK, LOCAL_COLUMNS, bed_points
from dem.params import Material, PairProperties, SimulationParams
from dem.snapshot import Snapshot
from hopperfem.cases import STANDARD_NAMES, load_case

LIGGGHTS = shutil.which("liggghts")
MPIRUN = shutil.which("mpirun")
needs_liggghts = pytest.mark.skipif(LIGGGHTS is None, reason="LIGGGHTS is not installed (apt-get install liggghts)")

GLASS = Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5, friction=0.5)


def commands(path: Path) -> list[list[str]]:
    """The commands of a LIGGGHTS input file: comments dropped, '&' continuations joined."""
    out, cont = [], ""
    for raw in path.read_text().splitlines():
        inside, kept = False, []
        for ch in raw:  # drop a comment outside quotes
            if ch == '"':
                inside = not inside
            if ch == "#" and not inside:
                break
            kept.append(ch)
        line = cont + "".join(kept)
        if line.rstrip().endswith("&"):
            cont = line.rstrip()[:-1] + " "
            continue
        cont = ""
        if line.strip():
            out.append(line.split())
    return out


def find(cmds, *words):
    return [c for c in cmds if c[:len(words)] == list(words)]


def options(**kw):
    wall = Material(**{**GLASS.__dict__, "friction": 0.3})
    return DeckOptions(grain=GLASS, wall=wall, pairs=(PairProperties(0, 1, friction=0.3),), **kw)


@pytest.fixture(scope="module")
def decks(tmp_path_factory):
    root = tmp_path_factory.mktemp("decks")
    return {name: write_deck(load_case(name).geometry, root / name, options(), case_name=name)
            for name in STANDARD_NAMES}


# ------------------------------------------------------------------------------------ deck text
@pytest.mark.parametrize("name", STANDARD_NAMES)
def test_deck_of_each_standard_case_holds_the_required_commands(decks, name):
    deck = decks[name]
    geom = load_case(name).geometry
    fill, dis = commands(deck.directory / FILL_DECK), commands(deck.directory / DISCHARGE_DECK)
    for cmds in (fill, dis):
        assert find(cmds, "units", "si")
        assert find(cmds, "atom_style", "granular")
        assert find(cmds, "boundary") == [["boundary", "f", "f", "f"] if geom.axisymmetric else
                                          ["boundary", "f", "p", "f"]]
        assert find(cmds, "pair_style") == [["pair_style", "gran", "model", "hertz", "tangential", "history",
                                             "rolling_friction", "off"]]
        assert find(cmds, "fix", "gravi", "all", "gravity")
        assert find(cmds, "fix", "wallmesh", "all", "mesh/surface", "file")
        assert find(cmds, "processors") == [["processors", "${px}", "${py}", "${pz}"]]
    # the fill deck's walls reach the pour top; the discharge box is shrunk to the bed before the restart
    assert find(fill, "fix", "wallmesh")[0][5] == "walls_fill.stl" and find(dis, "fix", "wallmesh")[0][5] == "walls.stl"
    top = deck.parameters["discharge_box_top"]
    assert find(fill, "change_box", "all", "z", "final")[0][5] == f"{top:.10g}"
    assert top > geom.top_height and top <= deck.parameters["box_hi"][2]
    # fill: a closed outlet (the plug mesh in the wall fix), the insertion, a restart
    walls = find(fill, "fix", "walls")[0]
    assert walls[walls.index("meshes") + 1:] == ["wallmesh", "plugmesh"]
    ins = find(fill, "fix", "ins", "all", "insert/pack")[0]
    assert ins[ins.index("particles_in_region") + 1] == str(deck.n_particles)
    assert find(fill, "write_restart", "post/settled.restart")
    # discharge: from the restart, no plug, contact computes and dumps the reader takes
    assert find(dis, "read_restart", "post/settled.restart")
    assert not [c for c in dis if "plugmesh" in c]
    assert find(dis, "compute", "cpp", "all", "pair/gran/local", "pos", "vel", "id", "force")
    assert find(dis, "compute", "cpw", "all", "wall/gran/local", "pos", "vel", "id", "force")
    pairs = find(dis, "dump", "d_pairs", "all", "local")[0]
    assert pairs[6:] == [f"c_cpp[{k}]" for k in range(1, LOCAL_COLUMNS + 1)]
    assert find(dis, "dump", "d_atoms", "all", "custom")
    assert find(dis, "write_restart", "post/final.restart")
    assert (deck.directory / "run.sh").stat().st_mode & 0o111


def test_deck_material_and_geometry_are_in_si_units(decks):
    deck = decks["cone30"]
    geom = load_case("cone30").geometry
    fill = commands(deck.directory / FILL_DECK)
    assert find(fill, "fix", "m1")[0][-2:] == ["5000000", "5000000"]  # Pa
    assert find(fill, "fix", "m2")[0][-2:] == ["0.3", "0.3"]
    # friction per type pair: grain-grain 0.5, grain-wall 0.3 (the PairProperties override)
    assert find(fill, "fix", "m4")[0][-4:] == ["0.5", "0.3", "0.3", "0.3"]
    assert find(fill, "fix", "m3")[0][-4:] == ["0.5"] * 4  # restitution recovered from pair_table's beta
    tmpl = find(fill, "fix", "pts1")[0]
    assert float(tmpl[tmpl.index("radius") + 2]) == pytest.approx(1.5e-3)  # m
    assert float(tmpl[tmpl.index("density") + 2]) == 2500.0  # kg/m^3
    box = [float(v) for v in find(fill, "region", "domain", "block")[0][3:9]]
    assert box[4] == pytest.approx(-OUTLET_DEPTH * 3e-3)  # the floor is outlet_z of dem.hopper
    assert box[5] > geom.top_height and box[1] > 0.5 * geom.bin_size
    # the STL walls: inside the box, the outlet rim at r = D/2 on z = 0
    pts = np.array([[float(v) for v in ln.split()[1:]] for ln in (deck.directory / "walls.stl").read_text().splitlines()
                    if ln.strip().startswith("vertex")])
    assert pts[:, 2].min() == pytest.approx(0.0, abs=1e-12) and pts[:, 2].max() < box[5]
    rim = pts[np.abs(pts[:, 2]) < 1e-12]
    assert np.allclose(np.hypot(rim[:, 0], rim[:, 1]), 0.5 * geom.outlet_size)
    assert np.abs(pts[:, :2]).max() < box[1]


def test_deck_time_step_is_the_projects_rayleigh_rule(decks):
    deck = decks["wedge30"]
    head = commands(deck.directory / FILL_DECK)
    dt = float(find(head, "variable", "dt", "equal")[0][3])
    assert dt == pytest.approx(deck.dt, rel=1e-9)
    fraction = options().rayleigh_fraction
    radius = np.array([1.5e-3])
    SimulationParams(dt=dt, rayleigh_fraction=fraction).check_time_step([GLASS], radius, np.array([0]))
    with pytest.raises(ValueError, match="rayleigh_fraction"):
        SimulationParams(dt=1.002 * dt, rayleigh_fraction=fraction).check_time_step([GLASS], radius, np.array([0]))
    assert project_time_step(GLASS, 1.5e-3, 0.35) == pytest.approx(0.35 / fraction * dt, rel=1e-12)


def test_particle_count_fills_the_hopper_at_the_bed_fraction(decks):
    geom = load_case("cone30").geometry
    n = decks["cone30"].n_particles
    assert n == hopper_capacity(geom, 3e-3, 0.6)
    assert n * math.pi / 6 * 0.003**3 / geom.volume == pytest.approx(0.6, rel=1e-3)


# ---------------------------------------------------------------------------- processors grid
def test_processor_grid_minimises_the_subdomain_surface():
    o = (0, 0, 0)
    assert processor_grid(1, o, (1, 1, 1)) == (1, 1, 1)
    assert processor_grid(8, o, (1, 1, 1)) == (2, 2, 2)
    assert processor_grid(4, o, (1, 1, 4)) == (1, 1, 4)  # tall column: split along z only
    assert processor_grid(7, o, (1, 1, 1)) in {(7, 1, 1), (1, 7, 1), (1, 1, 7)}
    for n in (2, 6, 12, 30):
        assert int(np.prod(processor_grid(n, o, (0.3, 0.2, 0.5)))) == n


def test_processor_grid_never_splits_a_thin_slab():
    grid = processor_grid(4, (0, 0, 0), (0.09, 0.012, 0.08), min_size=0.012)
    assert grid[1] == 1 and grid == (2, 1, 2)
    with pytest.raises(ValueError, match="n_procs = 64"):
        processor_grid(64, (0, 0, 0), (0.09, 0.012, 0.08), min_size=0.012)
    with pytest.raises(ValueError, match="n_procs"):
        processor_grid(0, (0, 0, 0), (1, 1, 1))


def test_processor_grid_balances_the_grains_of_a_hopper():
    """A uniform z split of a cone hopper leaves the narrow cone to one process: with the bed as
    load the grid splits across the axis, where the symmetry shares the grains equally."""
    geom = load_case("cone30").geometry
    lo, hi = (-0.031, -0.031, -0.006), (0.031, 0.031, 0.12)
    pts = bed_points(geom, lo, hi)
    assert len(pts) == 20000 and np.all(geom.contains(np.column_stack([np.hypot(pts[:, 0], pts[:, 1]), pts[:, 2]])))
    assert processor_grid(2, lo, hi) == (1, 1, 2)  # by surface alone
    grid = processor_grid(2, lo, hi, load_points=pts)
    assert grid in {(2, 1, 1), (1, 2, 1)}
    assert processor_grid(4, lo, hi, load_points=pts) == (2, 2, 1)


def test_deck_names_the_grid_for_n_processes(tmp_path):
    deck = write_deck(load_case("cone30").geometry, tmp_path / "d", options(), n_procs=4)
    head = commands(deck.directory / "in.hopper")
    grid = tuple(int(find(head, "variable", k, "index")[0][3]) for k in ("px", "py", "pz"))
    assert grid == deck.processors and int(np.prod(grid)) == 4
    assert f'4) GRID="{grid[0]} {grid[1]} {grid[2]}"' in (deck.directory / "run.sh").read_text()
    deck = write_deck(load_case("cone30").geometry, tmp_path / "e", options(), processors=(1, 1, 3))
    assert deck.processors == (1, 1, 3)


# ------------------------------------------------------------------------------------ refusals
def test_zhu_yu_is_refused_by_name():
    with pytest.raises(ValueError, match="zhu_yu.*LIGGGHTS has no"):
        options(contact_model="zhu_yu")
    with pytest.raises(ValueError, match="rolling_model = 'zhu_yu'"):
        options(rolling_model="zhu_yu")
    with pytest.raises(ValueError, match="mode"):
        options(mode="vanish")


def test_cli_refuses_zhu_yu_from_a_case_file(tmp_path, capsys):
    from hopperfem.cli import main

    text = (Path(load_case("cone30").source).read_text() + '\n[liggghts]\ncontact_model = "zhu_yu"\n')
    case = tmp_path / "c.toml"
    case.write_text(text)
    assert main(["export-liggghts", str(case), "--out", str(tmp_path / "out")]) == 2
    assert "zhu_yu" in capsys.readouterr().err
    case.write_text(Path(load_case("cone30").source).read_text() + '\n[liggghts]\nbogus = 1\n')
    assert main(["export-liggghts", str(case), "--out", str(tmp_path / "out")]) == 2
    assert "bogus" in capsys.readouterr().err


def test_cli_export_uses_the_comparison_material(tmp_path):
    from hopperfem.cli import main
    from hopperfem.commands.liggghts import comparison_dem_options

    assert main(["export-liggghts", "wedge30", "--out", str(tmp_path / "w"), "--particles", "500",
                 "--processors", "2"]) == 0
    meta = json.loads((tmp_path / "w" / "deck.json").read_text())
    do = comparison_dem_options()
    assert meta["n_particles"] == 500 and meta["n_procs"] == 2
    assert meta["options"]["grain"]["youngs_modulus"] == do.youngs_modulus
    assert meta["options"]["wall"]["friction"] == do.wall_friction
    assert meta["dt"] == pytest.approx(project_time_step(GLASS, 0.5 * do.diameter, do.rayleigh_fraction))


def test_cli_export_reads_the_liggghts_section_of_a_case_file(tmp_path):
    from hopperfem.cli import main

    case = tmp_path / "big.toml"
    case.write_text(Path(load_case("wedge30").source).read_text()
                    + '\n[liggghts]\ndiameter = 0.004\nmode = "recycle"\nwall_friction = 0.2\nrolling_model = "cdt"\n'
                    + 'rolling_friction = 0.05\n')
    assert main(["export-liggghts", str(case), "--out", str(tmp_path / "w"), "--settle-time", "0.3"]) == 0
    meta = json.loads((tmp_path / "w" / "deck.json").read_text())
    assert meta["case"] == "big" and meta["options"]["diameter"] == 0.004 and meta["options"]["mode"] == "recycle"
    assert meta["options"]["settle_time"] == 0.3
    fill = commands(tmp_path / "w" / FILL_DECK)
    assert find(fill, "fix", "m4")[0][-4:] == ["0.5", "0.2", "0.2", "0.2"]
    assert find(fill, "fix", "m5")[0][-4:] == ["0.05"] * 4
    assert find(fill, "pair_style")[0][-2:] == ["rolling_friction", "cdt"]
    assert find(commands(tmp_path / "w" / DISCHARGE_DECK), "label", "chunk_pre")


# ---------------------------------------------------------------------------- reader round trip
def _local_dump(path, frames):
    """A LIGGGHTS local dump: frames of (step, rows (m, 18))."""
    with open(path, "w") as f:
        for step, rows in frames:
            f.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n{len(rows)}\n")
            f.write("ITEM: BOX BOUNDS ff ff ff\n-1 1\n-1 1\n-1 1\n")
            f.write("ITEM: ENTRIES " + " ".join(f"c_x[{k}]" for k in range(1, 19)) + "\n")
            for r in rows:
                f.write(" ".join(f"{v:.16e}" for v in r) + "\n")


def test_reader_round_trip_on_a_synthetic_run(tmp_path):
    geom = load_case("siloaxi").geometry
    deck = write_deck(geom, tmp_path / "run", options(n_particles=100))
    post = deck.directory / "post"
    dt, d = deck.dt, 3e-3
    # settled bed: a simple cubic lattice of spacing 1.25 d filling the bin to z = 0.05 m
    s = 1.25 * d
    g = np.arange(-0.025 + s / 2, 0.025, s)
    X, Y, Z = np.meshgrid(g, g, np.arange(s / 2, 0.05, s), indexing="ij")
    x = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    x = x[np.hypot(x[:, 0], x[:, 1]) < 0.025 - d / 2]
    mass = 2500 * math.pi / 6 * d**3
    t_open = 5000 * dt
    bed = Snapshot(time=t_open, x=x, v=np.zeros_like(x), radius=np.full(len(x), d / 2), mass=np.full(len(x), mass),
                   box_lo=np.array(deck.parameters["box_lo"]), box_hi=np.array(deck.parameters["box_hi"]))
    write_dump_atoms(post / "settled.dump", [bed], timestep_size=dt)
    # oracle: mass of the lattice sites in the measuring slice over the slice volume
    zt, b, top = geom.transition_height, 0.025, float(np.percentile(x[:, 2], 95))
    z0, z1, rad = zt + 2 * d, max(top - 2 * d, zt + 4 * d), b - 2 * d
    sel = (x[:, 2] > z0) & (x[:, 2] < z1) & (np.hypot(x[:, 0], x[:, 1]) < rad)
    rho_b = sel.sum() * mass / (math.pi * rad**2 * (z1 - z0))
    # discharge record: 0.12 kg/s from t_open, sampled every 2 ms, quantised to whole grains
    t = t_open + np.arange(1, 200) * 2e-3
    count = np.floor(0.12 * (t - t_open) / mass)
    np.savetxt(post / "discharge.txt", np.column_stack([t, count * mass, count, 500 - count, 480 - count]),
               header="time mass count n_particles n_above_outlet")
    # window: two atom frames with one pair contact and one wall contact each
    snaps, pair_frames, wall_frames = [], [], []
    for k, step in enumerate((6000, 6100)):
        xs = np.array([[0.0, 0.0, 0.01 + k * 1e-3], [0.0, 0.0, 0.01 + k * 1e-3 + 0.0029], [0.0235, 0.0, 0.02]])
        v = np.array([[0, 0, -0.1], [0, 0, -0.1], [0, 0, 0.0]])
        snaps.append(Snapshot(time=step * dt, x=xs, v=v, radius=np.full(3, d / 2), mass=np.full(3, mass),
                              box_lo=bed.box_lo, box_hi=bed.box_hi))
        f = np.array([0.0, 0.0, -0.2 - k])
        pair_frames.append((step, [np.r_[xs[0], xs[1], v[0], v[1], 1, 2, 0, f]]))
        wall_frames.append((step, [np.r_[[0.025, 0.0, 0.02], xs[2], [0, 0, 0], v[2], 0, 17, 3, [-0.5, 0, 0.1]]]))
    write_dump_atoms(post / "atoms.dump", snaps, timestep_size=dt)
    _local_dump(post / "pairs.dump", pair_frames)
    _local_dump(post / "walls.dump", wall_frames)

    run = read_run(deck.directory)
    assert run.t_open == pytest.approx(t_open)
    assert run.window == pytest.approx((6000 * dt, 6100 * dt))
    result = discharge_run(run, (t_open + 0.05, t[-1]))
    assert isinstance(result, DischargeRun) and result.snapshots is run.snapshots
    assert result.rate == pytest.approx(0.12, rel=0.01) and result.rate_se < 0.01 * 0.12
    assert np.array_equal(result.series["n_above_outlet"], 480 - count)
    assert np.array_equal(result.series["discharged_mass"], count * mass)
    assert settled_bulk_density(run.settled, geom, d) == pytest.approx(rho_b, rel=1e-12)
    s1 = run.snapshots[1]
    assert np.allclose(s1.force, [[0, 0, -1.2]]) and np.allclose(s1.branch, [[0, 0, -0.0029]])
    assert s1.pair_i.tolist() == [0] and s1.pair_j.tolist() == [1]
    assert np.allclose(s1.wall_force, [[-0.5, 0, 0.1]]) and s1.wall_i.tolist() == [2]
    # the comparison's DEM-stage layout: snapshots rebuilt field by field
    from coupling_studies.dem_side import snapshots_from_arrays

    arrays, meta = dem_side_arrays(run)
    back = snapshots_from_arrays(arrays)
    assert meta["n_snapshots"] == 2 and meta["window"] == list(run.window)
    assert np.array_equal(back[1].wall_force, s1.wall_force) and back[0].time == run.snapshots[0].time
    assert np.array_equal(arrays["discharge_record"], run.discharge_record)
    assert arrays["series"].shape == (len(t), 4)
    # the same run as the comparison's DEM side (hopperfem compare --dem-from): the deck's grains
    import dataclasses

    from coupling_studies.dem_side import DemHopperOptions, liggghts_dem_side

    arrays2, meta2, used = liggghts_dem_side(deck.directory, geom, DemHopperOptions(diameter=1e-3, friction=0.1))
    grain, wall = deck.parameters["options"]["grain"], deck.parameters["options"]["wall"]
    assert used.diameter == deck.parameters["options"]["diameter"] and used.friction == grain["friction"]
    assert used.wall_friction == wall["friction"] and used.particle_density == deck.parameters["grain_density"]
    assert meta2["window"] == meta["window"] and np.array_equal(arrays2["discharge_record"], run.discharge_record)
    with pytest.raises(ValueError, match="bin_height"):
        liggghts_dem_side(deck.directory, dataclasses.replace(geom, bin_height=geom.bin_height + 0.01),
                          DemHopperOptions())


def test_reader_names_a_folder_that_is_not_a_deck(tmp_path):
    with pytest.raises(ValueError, match="deck.json"):
        read_run(tmp_path)


# ------------------------------------------------------------------- LIGGGHTS runs (installed)
SHORT = ["-var", "nsettle", "150", "-var", "nbefore", "50", "-var", "ndump", "50", "-var", "nframes", "2",
         "-var", "nrecord", "10", "-var", "nrecycle", "50", "-var", "ncheck", "50"]


def _run(deck_dir: Path, n_procs: int = 1, timeout: float = 120):
    cmd = [str(deck_dir / "run.sh"), str(n_procs), *SHORT, "-screen", "/dev/null"]
    env = dict(os.environ)
    if hasattr(os, "geteuid") and os.geteuid() == 0:  # Open MPI refuses root unless told
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    log = (deck_dir / "log.liggghts").read_text(errors="replace")
    assert proc.returncode == 0 and "ERROR" not in log, (proc.stdout[-2000:], proc.stderr[-2000:], log[-3000:])
    return log


@needs_liggghts
@pytest.mark.parametrize("name", STANDARD_NAMES)
def test_exported_deck_runs_in_liggghts(tmp_path, name):
    geom = load_case(name).geometry
    deck = write_deck(geom, tmp_path / name, options(n_particles=600), case_name=name)
    log = _run(deck.directory)
    # LIGGGHTS' own check of the time step: dt / Rayleigh time = 0.999 x the project's fraction
    ratios = [float(m.split()[4]) for m in re.findall(r"^\s+\d+\s+600\s+.*$", log, re.M)]
    assert ratios and max(ratios) == pytest.approx(0.999 * options().rayleigh_fraction, rel=1e-3)
    run = read_run(deck.directory)
    assert run.settled.n_particles == 600 and len(run.snapshots) == 2  # steps 250, 300
    assert run.snapshots[0].time == pytest.approx(run.t_open + 99 * deck.dt)  # opened at step 151
    assert run.discharge_record.shape[1] == 3 and np.all(run.discharge_record[:, 1] >= 0)
    assert (deck.directory / "post" / "final.restart").exists()


@needs_liggghts
@pytest.mark.parametrize("fields", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_import_liggghts_command_on_a_short_run(tmp_path, fields):
    """Export, run 300 steps, import (with the coarse-grained fields: slow, the averaging
    kernels compile)."""
    from hopperfem.cli import main

    out = tmp_path / "c"
    assert main(["export-liggghts", "cone30", "--out", str(out), "--particles", "600"]) == 0
    _run(out)
    assert main(["import-liggghts", str(out)] + ([] if fields else ["--no-fields"])) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["engine"] == "LIGGGHTS" and res["n_particles"] == 600 and res["n_snapshots"] == 2
    assert res["settled_bulk_density"] > 0 and res["discharge_rate_units"] == "kg/s"
    if fields:
        with np.load(out / "fields.npz") as f:
            points, phi = f["points"], f["solid_fraction"]
        assert points.shape[1] == 2 and phi.shape == (len(points),)
        assert 0.15 < np.nanmax(phi) < 0.74  # the pour, still loose after 150 steps (inserted at 0.25)


@needs_liggghts
def test_exported_deck_recycles_in_liggghts(tmp_path):
    """Open from the start (1 settling step): grains leave within ~0.1 s and are re-inserted."""
    deck = write_deck(load_case("cone30").geometry, tmp_path / "r", options(n_particles=300, mode="recycle"))
    cmd = [str(deck.directory / "run.sh"), "1", "-var", "nsettle", "1", "-var", "nbefore", "3000", "-var", "ndump",
           "100", "-var", "nframes", "1", "-var", "nrecycle", "200", "-var", "nrecord", "100", "-screen", "/dev/null"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    log = (deck.directory / "log.liggghts").read_text(errors="replace")
    assert proc.returncode == 0 and "ERROR" not in log, log[-3000:]
    assert "Particle insertion rins: inserted" in log
    run = read_run(deck.directory, contacts=False)
    count, n_now = run.discharge_record[:, 2], run.series["n_particles"]
    assert count[-1] > 100 and np.all(np.diff(count) >= 0)
    assert count[-1] > 300 - n_now.min() + 20  # more grains left than are missing: the rest came back
    assert np.all(n_now <= 300)


@needs_liggghts
@pytest.mark.skipif(MPIRUN is None, reason="mpirun is not installed (apt-get install openmpi-bin)")
@pytest.mark.parametrize("name", [pytest.param(n, marks=() if n == "cone30" else pytest.mark.slow)
                                  for n in STANDARD_NAMES])
def test_exported_deck_runs_under_mpirun_np_2(tmp_path, name):
    """cone30 in the default run, the other standard cases in the slow set (~10 s each)."""
    deck = write_deck(load_case(name).geometry, tmp_path / "m", options(n_particles=600), n_procs=2)
    log = _run(deck.directory, n_procs=2, timeout=240)
    assert "on 2 procs" in log
    run = read_run(deck.directory)
    assert run.settled.n_particles == 600 and len(run.snapshots) == 2  # steps 250, 300


# --------------------------------------------------------------------- cross-check (slow, installed)
@needs_liggghts
@pytest.mark.slow
def test_cone_crosscheck_project_dem_against_liggghts(tmp_path):
    """cone30, 4459 grains, the comparison's material, removal: the two engines' discharge rates
    and settled bulk densities agree within 2 combined batch-means standard errors (the
    recorded run: benchmarks/results/liggghts_crosscheck.json). ~10-20 min on a busy 2-core box."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "liggghts_crosscheck", Path(__file__).resolve().parent.parent / "benchmarks" / "liggghts_crosscheck.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    from dem.liggghts.crosscheck import cross_check

    case, o = bench.crosscheck_options()
    res = cross_check(case.geometry, o, tmp_path)
    for key in ("rate_difference", "bulk_density_difference"):
        assert res[key]["in_sigmas"] < 2.0, res
    assert res["project"]["n_escaped"] == 0

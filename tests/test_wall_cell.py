"""The steady wall-friction cell (`coupling_studies.wall_cell.steady_wall_friction`) at a reduced
size: a 4 x 3 d layer 4 d high, short windows (a few seconds of CPU per level).

What is checked against what: the drive holds the imposed plug velocity and the wall carries the
imposed normal stress (the controller and the load against their targets); the friction the wall
contacts carry against the friction the drive needed (two measurements of one force, the second
from the layer's momentum balance); the Coulomb bound of every contact (a flat wall cannot carry
more than the particle-wall friction); a frictionless wall carries no tangential force; a level's
state label against its friction (a first layer that slides without rolling carries the full
particle-wall friction, a rolling one less).
"""

import math

import pytest

from coupling_studies.wall_cell import ROLLING_STATE, SteadyWallOptions, steady_wall_friction
from dem.rheometer import ShearCell

SMALL = dict(layer_height=4.0, length_x=4.0, length_y=3.0, settle_slip=5.0, settle_min=20.0, window_slip=8.0,
             window_min=40.0, max_window_factor=1.0)


@pytest.fixture(scope="module")
def two_levels():
    o = SteadyWallOptions(slip_numbers=(0.1, 1.0), **SMALL)
    return o, steady_wall_friction(o, ShearCell(), seeds=(1,))


def test_the_drive_holds_the_plug_velocity_and_the_wall_the_imposed_stress(two_levels):
    o, res = two_levels
    rho = ShearCell().material.density
    for lv in res["levels"]:
        target = lv["slip_number_target"] * math.sqrt(o.pressure / rho)
        assert lv["plug_velocity_target"] == pytest.approx(target)
        assert lv["plug_velocity"] == pytest.approx(target, rel=0.05)
        # the weight of the layer under g_n = P A / M: the wall's mean normal stress is P (sampled
        # every half inertial time, so within its sampling error)
        assert abs(lv["normal_stress"] - o.pressure) <= 3 * lv["normal_stress_err"] + 0.01 * o.pressure, lv


def test_the_wall_contacts_carry_the_friction_the_drive_needs(two_levels):
    _, res = two_levels
    for lv in res["levels"]:
        assert abs(lv["mu_w"] - lv["mu_w_drive"]) <= 3 * lv["mu_w_err"] + 0.01, lv


def test_coulomb_bound_and_state_labels(two_levels):
    o, res = two_levels
    for lv in res["levels"]:
        assert 0.0 < lv["mu_w"] <= o.wall_friction * (1 + 1e-9)
        assert lv["state"] == ("rolling" if lv["rolling_fraction"] > ROLLING_STATE else "sliding")
        # a first layer that does not roll slides at every wall contact: the full friction; one
        # that mostly rolls carries much less (benchmarks/results/wall_cell_steady.md: at most
        # 0.65 mu_pw above a rolling fraction of 0.5)
        if lv["rolling_fraction"] < 0.1:
            assert lv["mu_w"] > 0.95 * o.wall_friction, lv
        if lv["rolling_fraction"] > 0.5:
            assert lv["mu_w"] < 0.8 * o.wall_friction, lv
    assert res["mu_w"] == pytest.approx(sum(lv["mu_w"] for lv in res["levels"] if lv["steady"]) / res["n_steady"])


def test_a_frictionless_wall_carries_no_tangential_force():
    o = SteadyWallOptions(wall_friction=0.0, slip_numbers=(0.3,), **SMALL)
    lv = steady_wall_friction(o, ShearCell(), seeds=(2,))["levels"][0]
    assert abs(lv["mu_w"]) < 1e-12
    assert abs(lv["mu_w_drive"]) < 0.01  # the drive ends near zero: nothing brakes the layer
    assert lv["plug_velocity"] == pytest.approx(lv["plug_velocity_target"], rel=0.05)


@pytest.mark.parametrize("field,value,match", [
    ("pressure", 0.0, r"SteadyWallOptions\.pressure = 0\.0 is outside the allowed range \(0, inf\) Pa"),
    ("pressure", float("nan"), r"SteadyWallOptions\.pressure"),
    ("slip_numbers", (0.1, -1.0), r"SteadyWallOptions\.slip_numbers .* each in \(0, 10\]"),
    ("slip_numbers", (), r"SteadyWallOptions\.slip_numbers"),
    ("wall_friction", -0.1, r"SteadyWallOptions\.wall_friction = -0\.1 .* \[0, 5\)"),
    ("layer_height", 2.0, r"SteadyWallOptions\.layer_height = 2\.0 .* \[3, inf\) diameters"),
    ("control_interval", 3.0, r"SteadyWallOptions\.control_interval = 3\.0 .* \[0\.5, 2\.5\] t_i"),
])
def test_bad_options_name_the_parameter(field, value, match):
    with pytest.raises(ValueError, match=match):
        SteadyWallOptions(**{field: value})


def test_seeds_must_be_integers():
    with pytest.raises(ValueError, match="steady_wall_friction.seeds"):
        steady_wall_friction(SteadyWallOptions(), ShearCell(), seeds=())


def test_a_case_file_chooses_the_steady_cell(tmp_path):
    from hopperfem.commands.calibrate import QUICK_SLIP_NUMBERS, options_for

    case = tmp_path / "steady.toml"
    case.write_text('[dem]\nwall_friction = 0.25\n[calibration]\npressure = 800.0\nwall_cell = "steady"\n')
    o = options_for(str(case))
    assert isinstance(o.wall, SteadyWallOptions)
    assert o.wall.wall_friction == 0.25 and o.wall.pressure == 800.0
    assert o.wall.slip_numbers == SteadyWallOptions().slip_numbers
    assert options_for(str(case), quick=True).wall.slip_numbers == QUICK_SLIP_NUMBERS
    case.write_text('[calibration]\nwall_cell = "steady"\nwall_slip_numbers = [0.2, 0.5]\n')
    assert options_for(str(case)).wall.slip_numbers == (0.2, 0.5)
    case.write_text('[calibration]\nwall_cell = "rough"\n')
    with pytest.raises(ValueError, match=r"wall_cell = 'rough' must be one of \['tilted', 'steady'\]"):
        options_for(str(case))


def test_a_recorded_calibration_with_its_wall_cell_measured_again(tmp_path):
    """`with_wall_cell` keeps every rheometer and h_stop result of the recorded calibration,
    replaces the wall block by the steady cell's, and the comparison reads that μ_w from the file."""
    import json
    from pathlib import Path

    from coupling_studies import hopper_comparison as hc
    from coupling_studies.calibration import recorded_cell, with_wall_cell

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "calibration.json"
    base = json.loads(path.read_text())
    assert recorded_cell(base) == ShearCell()  # the recorded run used the default cell
    # trend tolerances opened: a window this short need not be steady, and this test is about the copy
    wall = SteadyWallOptions(slip_numbers=(1.0,), **dict(SMALL, mu_tolerance=1.0, slip_tolerance=1.0,
                                                          rolling_tolerance=1.0, min_independent=0.0))
    res = with_wall_cell(base, wall, seeds=(1,))
    lv = res["wall_cell"]["levels"]
    assert res["wall_friction"] == pytest.approx(sum(x["mu_w"] for x in lv if x["steady"]) / res["wall_cell"]["n_steady"])
    assert res["options"]["wall"]["slip_numbers"] == (1.0,) and res["options"]["cell"] == base["options"]["cell"]
    for k in ("mu_s", "mu_2", "I_0", "phi_max", "I_phi", "points", "h_stop", "commit"):
        assert res[k] == base[k], k
    rep = res["wall_cell_replaced"]
    assert rep["previous_wall_friction"] == base["wall_friction"] and rep["cell"] == "steady"
    assert "wall cell replaced" in res["notes"][-1]
    assert base["wall_friction"] == json.loads(path.read_text())["wall_friction"]  # the input is not modified
    (tmp_path / "calibration.json").write_text(json.dumps(res))
    c = hc.rheometer_calibration(hc.ComparisonOptions(calibration_file=str(tmp_path / "calibration.json"),
                                                      progress=False), cache=None, progress=False)
    assert c.wall_friction == res["wall_friction"] and c.mu_I.mu_s == base["mu_s"]
    # a wall cell that never reaches steady state: a named error, and the command writes nothing
    with pytest.raises(ValueError, match="with_wall_cell: no steady level"):
        with_wall_cell(base, SteadyWallOptions(slip_numbers=(1.0,), **dict(SMALL, min_independent=1e9)), seeds=(1,))


@pytest.mark.slow
def test_default_steady_cell_one_seed():
    """The default steady cell (6 d layer, S = 0.01-1, 500 Pa), one seed (about a minute): the
    levels reach steady state, the two measurements of the friction agree, and a first layer that
    does not roll carries the particle-wall friction while a rolling one carries much less."""
    o = SteadyWallOptions()
    res = steady_wall_friction(o, ShearCell(), seeds=(3,))
    assert res["n_steady"] >= 4
    for lv in res["levels"]:
        assert abs(lv["mu_w"] - lv["mu_w_drive"]) <= 3 * lv["mu_w_err"] + 0.01, lv
        assert lv["plug_velocity"] == pytest.approx(lv["plug_velocity_target"], rel=0.02)
        if lv["rolling_fraction"] < 0.1:
            assert lv["mu_w"] > 0.95 * o.wall_friction, lv
        if lv["rolling_fraction"] > 0.5:
            assert lv["mu_w"] < 0.8 * o.wall_friction, lv
    assert 0.1 < res["mu_w"] < o.wall_friction


def test_contact_slip_of_rolling_and_sliding_grains_on_any_wall():
    """benchmarks/wall_contacts.py's measure of the hopper walls' first layer: a grain rolling
    without slip has a contact point at rest (rolling fraction 1), a grain sliding without rotation
    a contact point moving with it (0), on a wall of any orientation and any direction of motion."""
    import numpy as np

    from benchmarks.wall_contacts import contact_slip

    rng = np.random.default_rng(3)
    n = rng.normal(size=(5, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]  # outward wall normals (from the grain to the wall)
    r = 1.5e-3
    x = rng.normal(size=(5, 3))
    point = x + r * n
    v = rng.normal(size=(5, 3))
    v -= np.sum(v * n, axis=1)[:, None] * n  # moving along the wall
    v += 0.3 * n  # and a normal part, which neither measure counts
    vt = v - np.sum(v * n, axis=1)[:, None] * n
    rolling = np.cross(vt, n) / r  # omega x (r n) = -vt: the contact point is at rest
    speed, along = contact_slip(x, v, rolling, point)
    assert np.allclose(speed, np.linalg.norm(vt, axis=1)) and np.allclose(along, 0.0, atol=1e-12)
    speed, along = contact_slip(x, v, np.zeros_like(v), point)
    assert np.allclose(along, speed)
    speed, along = contact_slip(x, v, 0.5 * rolling, point)  # half the rolling speed: half the slip
    assert np.allclose(along, 0.5 * speed)


def test_rolling_friction_line_recovers_a_line_and_needs_three_levels():
    from coupling_studies.wall_cell import rolling_friction_line

    levels = [{"steady": True, "rolling_fraction": f, "mu_w": 0.3 - 0.2 * f} for f in (0.0, 0.3, 0.6, 0.9)]
    levels.append({"steady": False, "rolling_fraction": 0.5, "mu_w": 5.0})  # left out
    line = rolling_friction_line(levels)
    assert line["a"] == pytest.approx(0.3) and line["b"] == pytest.approx(-0.2) and line["rms"] < 1e-12
    assert line["n"] == 4
    with pytest.raises(ValueError, match="rolling_friction_line: 2 steady levels"):
        rolling_friction_line(levels[:2])

"""benchmarks/wall_contacts.py: the split of the wall friction over hand-made wall contacts of a
wedge and a cone whose sums are known, and its record against the records it reads."""

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dem.snapshot import Snapshot
from hopperfem.cases import load_case

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _module():
    spec = importlib.util.spec_from_file_location("wall_contacts", ROOT / "benchmarks" / "wall_contacts.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _snapshot(points, forces):
    n = len(points)
    return Snapshot(time=0.0, x=np.zeros((1, 3)), v=np.zeros((1, 3)), radius=np.ones(1), mass=np.ones(1),
                    wall_i=np.zeros(n, np.int64), wall_id=np.zeros(n, np.int64),
                    wall_point=np.asarray(points, float), wall_force=np.asarray(forces, float))


def test_wedge_contacts_split_as_computed_by_hand():
    """Right wall: up (sin 30°, cos 30°), outward normal (cos 30°, −sin 30°); left wall mirrored.
    Contacts: A F_n 1, friction 0.3 up (sliding); B F_n 2, 0.1 sideways (y; not sliding); C (left
    wall) F_n 1, 0.18 up and 0.24 sideways (|F_t| 0.3: sliding); D on the vertical bin wall (left
    out). upward = 0.48/4, magnitude 0.7/4, load on sliding contacts 2/4, sliding count 2/3."""
    g = load_case("wedge30").geometry
    a, th = 0.5 * g.outlet_width, math.radians(g.half_angle_deg)
    up_r, n_r = np.array([math.sin(th), math.cos(th)]), np.array([math.cos(th), -math.sin(th)])
    up_l, n_l = np.array([-up_r[0], up_r[1]]), np.array([-n_r[0], n_r[1]])

    def p3(xz, y=0.004):
        return [xz[0], y, xz[1]]

    def f3(fn, n, t_up, f_up, f_y):
        v = -fn * n + f_up * t_up
        return [v[0], f_y, v[1]]

    s = 0.02
    right, left = np.array([a, 0.0]) + s * up_r, np.array([-a, 0.0]) + 1.5 * s * up_l
    bin_wall = np.array([0.5 * g.bin_width, g.transition_height + 0.01])
    points = [p3(right), p3(right + 0.001 * up_r), p3(left), p3(bin_wall)]
    forces = [f3(1.0, n_r, up_r, 0.3, 0.0), f3(2.0, n_r, up_r, 0.0, 0.1), f3(1.0, n_l, up_l, 0.18, 0.24),
              [-5.0, 0.0, 1.0]]
    split = _module().contact_split([_snapshot(points, forces)], g, 0.003, 0.3)
    assert split["contacts"] == 3
    assert split["upward"] == pytest.approx(0.48 / 4, rel=1e-12)
    assert split["magnitude"] == pytest.approx(0.7 / 4, rel=1e-12)
    assert split["sliding_load"] == pytest.approx(0.5, rel=1e-12)
    assert split["sliding_count"] == pytest.approx(2 / 3, rel=1e-12)
    assert split["downward_share"] == pytest.approx(0.0, abs=1e-12)


def test_cone_contact_friction_along_the_azimuth_is_tangential_not_upward():
    """A contact on the cone wall at azimuth 60°: F_n 1 along the inward normal, friction 0.2 up the
    meridian and 0.2 along the azimuth (|F_t| = 0.283 < 0.95 × 0.3: not sliding); a second one
    with 0.1 down the meridian (sliding at 0.3 with 0.283 azimuthal)."""
    g = load_case("cone30").geometry
    a, th = 0.5 * g.outlet_diameter, math.radians(g.half_angle_deg)
    up, n = np.array([math.sin(th), math.cos(th)]), np.array([math.cos(th), -math.sin(th)])
    phi = math.radians(60.0)
    er, eph = np.array([math.cos(phi), math.sin(phi), 0.0]), np.array([-math.sin(phi), math.cos(phi), 0.0])

    def lift(v2):  # (r, z) -> 3D at azimuth phi
        return v2[0] * er + np.array([0.0, 0.0, v2[1]])

    rz = np.array([a, 0.0]) + 0.01 * up
    f1 = -1.0 * lift(n) + 0.2 * lift(up) + 0.2 * eph
    f2 = -1.0 * lift(n) - 0.1 * lift(up) + math.sqrt(0.09 - 0.01) * eph
    split = _module().contact_split([_snapshot([lift(rz), lift(rz)], [f1, f2])], g, 0.003, 0.3)
    assert split["contacts"] == 2
    assert split["upward"] == pytest.approx(0.1 / 2, rel=1e-12)
    assert split["magnitude"] == pytest.approx((math.hypot(0.2, 0.2) + 0.3) / 2, rel=1e-12)
    assert split["sliding_load"] == pytest.approx(0.5, rel=1e-12) and split["sliding_count"] == 0.5
    assert split["downward_share"] == pytest.approx(0.1 / 0.3, rel=1e-12)


def test_record_matches_the_records_it_reads():
    """wall_contacts.json: made on the recorded main job and study; its upward ratio is the
    comparison's mobilised wall friction (bins of the wall stress against single contacts: within
    0.005) and the friction magnitude exceeds it; the markdown is the JSON rendered."""
    rec = json.loads((RESULTS / "wall_contacts.json").read_text())
    main = json.loads((RESULTS / "compare_wedge30.json").read_text())
    study = json.loads((RESULTS / "outlet_study.json").read_text())
    assert rec["main_job_commit"] == main["provenance"]["commit"] and rec["study_commit"] == study["commit"]
    wall = json.loads((RESULTS / "wall_friction_diagnostic.json").read_text())
    mobilised = {r["hopper"]: r["mu_w_hopper"] for r in wall["rows"]}
    assert len(rec["rows"]) == len(mobilised) == 10
    for r in rec["rows"]:
        assert r["upward"] == pytest.approx(mobilised[r["hopper"]], abs=0.005), r["hopper"]
        assert r["magnitude"] > r["upward"] + 0.04 and 0.4 < r["sliding_load"] < 0.8
    text = (RESULTS / "wall_contacts.md").read_text()
    for r in rec["rows"]:
        assert (f"| {r['hopper']} | {r['contacts']} | {r['upward']:.3f} | {r['magnitude']:.3f} | "
                f"{r['sliding_load']:.3f} | {r['sliding_count']:.3f} | {r['downward_share']:.3f} |") in text

"""Post-processing and the ``hopperfem solve`` command on coarse standard hoppers."""

import json

import numpy as np
import pytest

from hopperfem.boundaries import TOP, WALL
from hopperfem.flow import SolverOptions, solve_hopper
from hopperfem.geometry import ConicalHopper, MeshOptions, WedgeHopper
from hopperfem import post


@pytest.fixture(scope="module", params=["wedge", "cone"])
def result(request):
    if request.param == "wedge":
        geometry = WedgeHopper(30.0, 0.02, 0.06, 0.03, 0.012)
    else:
        geometry = ConicalHopper(30.0, 0.02, 0.05, 0.03)
    return solve_hopper(geometry, MeshOptions(element_size=0.006, outlet_element_size=0.003), wall_friction=0.3,
                        options=SolverOptions(rtol=1e-10))


def test_discharge_through_the_outlet_equals_the_inflow_through_the_top(result):
    # the constant is in the P1 pressure space, so the discrete flow conserves mass globally
    assert result.discharge_rate > 0
    assert post.discharge_rate(result, TOP) == pytest.approx(-result.discharge_rate, rel=1e-7)


def test_wall_stresses_obey_the_coulomb_condition_where_the_wall_slips(result):
    ws = post.wall_stresses(result, WALL)
    assert np.all(np.isfinite(ws["normal_stress"]))
    loaded = ws["normal_stress"] > 0.2 * ws["normal_stress"].max()
    # the friction is mobilized (the wall slips) but |tau| / sigma_n stays near mu_w = 0.3; the
    # stresses come from the gradients of the FE field (O(h) at the wall on this coarse mesh)
    ratio = np.abs(ws["shear_stress"][loaded]) / ws["normal_stress"][loaded]
    assert 0.5 * 0.3 < np.median(ratio) < 1.15 * 0.3


def test_wall_profile_runs_up_the_right_hand_wall_and_splits_hopper_from_bin(result):
    g = result.geometry
    prof = result.wall_profile()
    assert np.all(prof.x >= 0) and np.all(np.diff(prof.s) >= 0)
    np.testing.assert_allclose(prof.s, g.wall_coordinate(np.column_stack([prof.x, prof.z])))
    assert 0.0 <= prof.s[0] and prof.s[-1] <= g.wall_length
    # the inclined wall ends at the transition height
    assert np.all(prof.z[prof.in_hopper] <= g.transition_height + 1e-12)
    assert np.all(prof.z[~prof.in_hopper] >= g.transition_height - 1e-12)
    ws = post.wall_stresses(result, WALL)
    right = ws["x"] >= 0
    assert sorted(prof.normal_stress) == sorted(ws["normal_stress"][right])


def test_vertex_fields_and_exports(result, tmp_path):
    vf = post.vertex_fields(result)
    n = result.mesh.p.shape[1]
    assert vf["velocity"].shape == (n, 2) and vf["pressure"].shape == (n,)
    assert vf["speed"].max() > 0 and np.all(vf["shear_rate"] >= 0)
    assert "inertial_number" in vf
    import meshio
    path = post.export_fields(result, tmp_path / "f.vtu")
    back = meshio.read(path)
    np.testing.assert_allclose(back.point_data["pressure"], result.pressure)
    post.plot_fields(result, tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 1000


SMALL_WEDGE = """
[geometry]
kind = "wedge"
half_angle_deg = 30.0
outlet_width = 0.02
bin_width = 0.06
bin_height = 0.03
depth = 0.012
[mesh]
element_size = 0.008
outlet_element_size = 0.004
[material]
law = "glass_beads"
"""


def test_solve_command_writes_a_result_folder_with_every_parameter(tmp_path):
    from hopperfem.cli import main
    case = tmp_path / "small.toml"
    case.write_text(SMALL_WEDGE + """[boundary]
wall = 0.25
[solver]
epsilon_steps = 2
""")
    out = tmp_path / "res"
    assert main(["solve", str(case), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["discharge_rate"] > 0
    assert summary["parameters"]["boundary_conditions"]["wall"]["wall_friction"] == 0.25
    assert summary["parameters"]["solver"]["epsilon_steps"] == 2
    assert summary["parameters"]["material"]["mu_s"] == 0.38
    for name in ("fields.vtu", "fields.xdmf", "history.json", "figures/fields.png"):
        assert (out / name).exists()
    assert main(["solve", str(case), "--out", str(out), "--wall", "sticky"]) == 2


def test_solve_command_with_nonlocal_fluidity_exports_and_plots_the_fluidity(tmp_path):
    import meshio

    from hopperfem.cli import main
    case = tmp_path / "nonlocal.toml"
    case.write_text(SMALL_WEDGE + """nonlocal = {A = 0.2, rtol = 1e-2, order = 1}
[boundary]
wall = 0.25
[solver]
epsilon_steps = 2
""")
    out = tmp_path / "res"
    assert main(["solve", str(case), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["nonlocal"]["A"] == 0.2 and summary["nonlocal"]["outer_iterations"] >= 2
    data = meshio.read(out / "fields.vtu").point_data
    g = data["fluidity"]
    assert np.all(np.isfinite(g)) and g.max() > 0
    # the fluidity is largest where the grains flow fastest (the outlet), small in the bin corners
    assert np.argmax(g) in np.argsort(data["speed"])[-len(g) // 5:]
    assert (out / "figures" / "fluidity.png").stat().st_size > 1000


def test_solve_command_with_nonlocal_fluidity_on_the_dilatant_law_exports_fluidity_and_density(tmp_path):
    import meshio

    from hopperfem.cli import main
    case = tmp_path / "nonlocal_dilatant.toml"
    law = ('law = "mu_phi_of_I"\nmu_s = 0.38\nmu_2 = 0.64\nI_0 = 0.279\ngrain_diameter = 0.003\n'
           'particle_density = 2500.0\nphi_max = 0.6\nI_phi = 1.5\n')
    case.write_text(SMALL_WEDGE.replace('law = "glass_beads"\n', law) + """nonlocal = {A = 0.2, rtol = 1e-2, order = 1}
[boundary]
wall = 0.25
[solver]
epsilon_steps = 2
pressure_jump_stabilization = 2.5
""")
    out = tmp_path / "res"
    assert main(["solve", str(case), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["nonlocal"]["A"] == 0.2 and summary["nonlocal"]["outer_iterations"] >= 2
    assert summary["parameters"]["material"]["law"] == "mu_phi_of_I"
    data = meshio.read(out / "fields.vtu").point_data
    assert np.all(np.isfinite(data["fluidity"])) and data["fluidity"].max() > 0
    phi = data["solid_fraction"]
    assert phi.max() <= 0.6 + 1e-9 and phi.min() < 0.59  # the flowing grains dilate
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL_WEDGE.replace('law = "glass_beads"\n', 'law = "newtonian"\nviscosity = 1.0\n'
                                       'bulk_density = 1500.0\n') + "nonlocal = {A = 0.2}\n")
    assert main(["solve", str(bad), "--out", str(tmp_path / "bad"), "--quiet"]) == 2

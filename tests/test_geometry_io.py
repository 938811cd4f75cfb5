"""Mesh files, case files and the ``hopperfem mesh`` command."""

import json
import math
from pathlib import Path

import meshio
import numpy as np
import pytest
import skfem

from hopperfem.boundaries import AXIS, OUTLET, TOP, WALL
from hopperfem.cases import ALIASES, STANDARD_CASES, STANDARD_NAMES, Case, load_case
from hopperfem.cli import main
from hopperfem.geometry import ConicalHopper, MeshOptions, WedgeHopper
from hopperfem.meshio_io import read_mesh, write_mesh

REPO = Path(__file__).resolve().parents[1]
CONE = ConicalHopper(30.0, 0.02, 0.05, 0.04)
OPTIONS = MeshOptions(element_size=0.004, outlet_element_size=0.002)


@pytest.fixture(scope="module")
def cone_meshes():
    return {order: CONE.mesh(MeshOptions(0.004, 0.002, order=order)) for order in (1, 2)}


def _same_boundaries(a, b):
    assert set(a.boundaries) == set(b.boundaries)
    for name in a.boundaries:
        np.testing.assert_array_equal(np.sort(a.boundaries[name]), np.sort(b.boundaries[name]))


@pytest.mark.parametrize("order, suffix", [(1, ".msh"), (1, ".vtu"), (1, ".xdmf"), (2, ".msh"), (2, ".vtu")])
def test_written_mesh_reads_back_with_the_same_nodes_and_boundaries(cone_meshes, tmp_path, order, suffix):
    mesh = cone_meshes[order]
    back = read_mesh(write_mesh(mesh, tmp_path / f"m{suffix}"))
    assert type(back) is type(mesh)
    np.testing.assert_allclose(back.p, mesh.p, atol=1e-15)
    np.testing.assert_array_equal(back.t, mesh.t)
    _same_boundaries(back, mesh)


def test_msh_boundaries_are_gmsh_physical_groups_that_scikit_fem_reads_itself(cone_meshes, tmp_path):
    mesh = cone_meshes[1]
    path = write_mesh(mesh, tmp_path / "m.msh")
    _same_boundaries(skfem.Mesh.load(path), mesh)  # skfem's own reader, not ours
    names = meshio.read(path).field_data
    assert {k for k, v in names.items() if v[1] == 1} == {WALL, OUTLET, TOP, AXIS}


def test_fields_go_to_vtu_and_xdmf_not_msh(cone_meshes, tmp_path):
    mesh = cone_meshes[1]
    r = mesh.p[0]
    for suffix in (".vtu", ".xdmf"):
        path = write_mesh(mesh, tmp_path / f"f{suffix}", point_data={"r": r},
                          cell_data={"id": np.arange(mesh.t.shape[1], dtype=float)})
        m = meshio.read(path)
        np.testing.assert_allclose(m.point_data["r"], r)
        assert "boundary" in m.cell_data
    with pytest.raises(ValueError, match=".vtu or .xdmf"):
        write_mesh(mesh, tmp_path / "f.msh", point_data={"r": r})
    with pytest.raises(ValueError, match="suffix"):
        write_mesh(mesh, tmp_path / "f.obj")


def test_wall_surface_writes_to_stl_vtu_msh_with_its_area(tmp_path):
    surface = CONE.wall_surface(size=0.004)
    p, t = surface.points, surface.cells[0].data
    area = 0.5 * np.linalg.norm(np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]), axis=1).sum()
    for suffix in (".stl", ".vtu", ".msh"):
        m = meshio.read(write_mesh(surface, tmp_path / f"w{suffix}"))
        q, s = m.points, m.cells_dict["triangle"]
        back = 0.5 * np.linalg.norm(np.cross(q[s[:, 1]] - q[s[:, 0]], q[s[:, 2]] - q[s[:, 0]]), axis=1).sum()
        assert back == pytest.approx(area, rel=1e-6 if suffix == ".stl" else 1e-12)


def test_standard_cases_are_the_package_toml_files_and_default_is_wedge30():
    files = {p.stem for p in (REPO / "hopperfem" / "cases").glob("*.toml")}
    assert files == set(STANDARD_NAMES) == set(STANDARD_CASES)
    assert ALIASES["default"] == "wedge30" and load_case("default") == STANDARD_CASES["wedge30"]
    assert isinstance(STANDARD_CASES["wedge30"].geometry, WedgeHopper)
    assert STANDARD_CASES["wedge30"].geometry.half_angle_deg == 30.0
    assert isinstance(STANDARD_CASES["cone30"].geometry, ConicalHopper)
    assert STANDARD_CASES["silo2d"].geometry.is_flat and not STANDARD_CASES["silo2d"].geometry.axisymmetric
    with pytest.raises(KeyError):
        STANDARD_CASES["default"]


@pytest.mark.parametrize("name", STANDARD_NAMES)
def test_standard_cases_hold_a_few_thousand_3mm_particles_and_slab_is_3_to_5_d(name):
    g = STANDARD_CASES[name].geometry
    d = 0.003
    n = 0.6 * g.volume / (math.pi * d**3 / 6)
    assert 2000 < n < 8000
    assert g.outlet_size > 5 * d  # clear of the jamming range for the DEM
    if not g.axisymmetric:
        assert 3 * d <= g.depth <= 5 * d


def _write(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = """
[geometry]
kind = "conical"
half_angle_deg = 20.0
outlet_diameter = 0.02
bin_diameter = 0.06
bin_height = 0.05

[mesh]
element_size = 0.005

[material]
friction_angle_deg = 25.0
"""


def test_toml_case_keeps_other_sections_for_other_modules(tmp_path):
    case = load_case(_write(tmp_path, GOOD))
    assert case.name == "case"
    assert case.geometry == ConicalHopper(20.0, 0.02, 0.06, 0.05)
    assert case.mesh_options == MeshOptions(0.005)
    assert case.section("material") == {"friction_angle_deg": 25.0}
    assert case.section("solver") == {}


@pytest.mark.parametrize(
    "old, new, words",
    [
        ("bin_height = 0.05", "bin_height = 0.05\nbin_heigth = 1.0", ["bin_heigth", "[geometry]"]),
        ("size = 0.005", "size = 0.005\nsizes = 1", ["sizes", "[mesh]"]),
        ('kind = "conical"', 'kind = "pyramid"', ["kind", "pyramid"]),
        ("bin_height = 0.05\n", "", ["bin_height", "missing"]),
        ("half_angle_deg = 20.0", "half_angle_deg = 95.0", ["half_angle_deg", "95.0", "allowed"]),
        ("size = 0.005", "size = 0.05", ["size", "0.05", "(0, 0.02]"]),
        ("outlet_diameter = 0.02", "outlet_diameter = 0.06", ["outlet_diameter", "bin_diameter"]),
        ("[mesh]\nelement_size = 0.005\n", "", ["[mesh]", "missing"]),
    ],
)
def test_bad_toml_raises_naming_the_key(tmp_path, old, new, words):
    assert old in GOOD
    with pytest.raises(ValueError) as exc:
        load_case(_write(tmp_path, GOOD.replace(old, new)))
    for word in words:
        assert word in str(exc.value)


def test_unknown_case_name_and_invalid_toml_raise(tmp_path):
    with pytest.raises(ValueError, match="wedge30"):
        load_case("no_such_case")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_case(_write(tmp_path, "[geometry\n"))
    with pytest.raises(ValueError, match="does not exist"):
        load_case(tmp_path / "missing.toml")


def test_case_rejects_mesh_size_above_the_outlet():
    with pytest.raises(ValueError, match="size"):
        Case("x", CONE, MeshOptions(0.03))


def test_cli_mesh_default_case_writes_msh_vtu_and_parameters(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["mesh"]) == 0
    out = capsys.readouterr().out
    folder = tmp_path / "results" / "mesh"
    for suffix in (".msh", ".vtu", ".json"):
        assert (folder / f"wedge30{suffix}").is_file()
    mesh = read_mesh(folder / "wedge30.msh")
    g = STANDARD_CASES["wedge30"].geometry
    assert set(mesh.boundaries) == {WALL, OUTLET, TOP}
    assert f"{mesh.t.shape[1]} triangles" in out and "wall" in out and "outlet" in out
    record = json.loads((folder / "wedge30.json").read_text())
    assert record["case"]["geometry"]["half_angle_deg"] == 30.0
    assert record["summary"]["area"] == pytest.approx(g.area, rel=1e-10)


def test_cli_mesh_toml_order_2_explicit_output_and_walls(tmp_path, capsys):
    path = _write(tmp_path, GOOD)
    out_file = tmp_path / "out" / "c.vtu"
    assert main(["mesh", str(path), "--order", "2", "--size", "0.008", "--out", str(out_file), "--walls"]) == 0
    assert out_file.is_file() and (tmp_path / "out" / "c_walls.stl").is_file()
    mesh = read_mesh(out_file)
    assert isinstance(mesh, skfem.MeshTri2) and set(mesh.boundaries) == {WALL, OUTLET, TOP, AXIS}
    assert "order 2" in capsys.readouterr().out


def test_cli_mesh_bad_input_is_a_clean_error(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["mesh", "cone30", "--size", "0.05"]) == 2
    err = capsys.readouterr().err
    assert "size = 0.05" in err and "Traceback" not in err
    assert not (tmp_path / "results").exists()


def test_committed_meshes_match_their_standard_cases():
    for name in ("wedge30", "cone30", "silo2d"):
        path = REPO / "meshes" / f"{name}.msh"
        mesh = read_mesh(path)
        g = STANDARD_CASES[name].geometry
        assert set(mesh.boundaries) == set(g.boundary_names)
        p = mesh.p[:, mesh.t]
        area = 0.5 * np.abs((p[0, 1] - p[0, 0]) * (p[1, 2] - p[1, 0]) - (p[0, 2] - p[0, 0]) * (p[1, 1] - p[1, 0])).sum()
        assert area == pytest.approx(g.area, rel=1e-10)

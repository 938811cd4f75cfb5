"""gmsh meshes of the hopper domains: exact measures, boundary names, refinement, order 2."""

import math

import numpy as np
import pytest
import skfem

from hopperfem.boundaries import AXIS, OUTLET, TOP, WALL
from hopperfem.geometry import ConicalHopper, MeshOptions, WedgeHopper, flat_silo

GEOMETRIES = {
    "wedge30": WedgeHopper(30.0, 0.02, 0.08, 0.06, 0.012),
    "cone30": ConicalHopper(30.0, 0.02, 0.05, 0.04),
    "silo2d": flat_silo(0.02, 0.08, 0.1, depth=0.012),
    "siloaxi": flat_silo(0.02, 0.05, 0.05, axisymmetric=True),
    "wedge60": WedgeHopper(60.0, 0.01, 0.05, 0.02, 0.01),
}
OPTIONS = MeshOptions(element_size=0.004, outlet_element_size=0.001, refinement_distance=0.02)


@pytest.fixture(scope="module", params=sorted(GEOMETRIES))
def meshed(request):
    g = GEOMETRIES[request.param]
    return g, g.mesh(OPTIONS)


def _integrate(mesh, weight):
    """∫ weight(x, z) dA with scikit-fem's own quadrature (independent of triangle formulas)."""
    basis = skfem.Basis(mesh, skfem.ElementTriP1() if isinstance(mesh, skfem.MeshTri1)
                        else skfem.ElementTriP2(), intorder=4)
    form = skfem.Functional(lambda w: weight(w.x[0], w.x[1]))
    return form.assemble(basis)


def _lengths(mesh, facets):
    d = mesh.p[:, mesh.facets[1, facets]] - mesh.p[:, mesh.facets[0, facets]]
    return np.hypot(*d)


def test_mesh_area_and_revolved_volume_match_exact_values(meshed):
    g, mesh = meshed
    assert isinstance(mesh, skfem.MeshTri1)
    area = _integrate(mesh, lambda x, z: 1.0 + 0.0 * x)
    assert area == pytest.approx(g.area, rel=1e-10)
    if g.axisymmetric:
        volume = 2 * math.pi * _integrate(mesh, lambda r, z: r)
        assert volume == pytest.approx(g.volume, rel=1e-10)


def test_boundary_lengths_match_exact_values(meshed):
    g, mesh = meshed
    assert set(mesh.boundaries) == set(g.boundary_names)
    for name, exact in g.boundary_lengths().items():
        assert _lengths(mesh, mesh.boundaries[name]).sum() == pytest.approx(exact, rel=1e-12)


def test_every_boundary_facet_has_exactly_one_name(meshed):
    _, mesh = meshed
    named = np.concatenate([np.asarray(v) for v in mesh.boundaries.values()])
    assert len(named) == len(np.unique(named))  # no facet in two boundaries
    np.testing.assert_array_equal(np.sort(named), np.sort(mesh.boundary_facets()))


def test_boundary_names_sit_on_the_right_geometric_edges(meshed):
    """Classify each named facet by where its midpoint is, independently of gmsh's groups."""
    g, mesh = meshed
    tol = 1e-12
    a, b, zt, zh = g.outlet_size / 2, g.bin_size / 2, g.transition_height, g.top_height
    for name, facets in mesh.boundaries.items():
        s, z = mesh.p[:, mesh.facets[:, facets]].mean(axis=1)
        s_abs = np.abs(s)
        if name == OUTLET:
            assert np.all(np.abs(z) < tol) and np.all(s_abs < a)
        elif name == TOP:
            assert np.all(np.abs(z - zh) < tol)
        elif name == AXIS:
            assert np.all(np.abs(s) < tol)
        else:
            assert name == WALL
            on_bin = (np.abs(s_abs - b) < tol) & (z >= zt - tol)
            if g.is_flat:
                on_hopper = (np.abs(z) < tol) & (s_abs > a)
            else:  # on the line through (a, 0) at the half-angle from the vertical
                on_hopper = np.abs(s_abs - a - z * math.tan(g.half_angle)) < 1e-10
            assert np.all(on_bin | on_hopper)
            assert np.any(on_hopper) and np.any(on_bin)


def test_plane_mesh_spans_full_width_and_axisymmetric_starts_at_axis(meshed):
    g, mesh = meshed
    lo = -g.bin_size / 2 if not g.axisymmetric else 0.0
    assert mesh.p[0].min() == pytest.approx(lo, abs=1e-15)
    assert mesh.p[0].max() == pytest.approx(g.bin_size / 2, rel=1e-15)
    assert mesh.p[1].min() == 0.0 and mesh.p[1].max() == pytest.approx(g.top_height, rel=1e-15)


def _equivalent_edge(mesh, elements):
    """Edge length of the equilateral triangle of the same area."""
    p = mesh.p[:, mesh.t[:, elements]]
    u, v = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * np.abs(u[0] * v[1] - u[1] * v[0])
    return np.sqrt(4 * area / math.sqrt(3))


def test_elements_at_the_outlet_are_smaller_than_the_requested_outlet_size(meshed):
    g, mesh = meshed
    outlet = mesh.boundaries[OUTLET]
    assert _lengths(mesh, outlet).max() < OPTIONS.outlet_element_size
    at_outlet = np.unique(mesh.f2t[0, outlet])
    assert _equivalent_edge(mesh, at_outlet).mean() < OPTIONS.outlet_element_size
    far = np.nonzero(mesh.p[1, mesh.t].mean(axis=0) > g.top_height / 2 + 0.02)[0]
    if len(far):  # and the refinement is local: far elements approach the global size
        assert _equivalent_edge(mesh, far).mean() > 0.7 * OPTIONS.element_size


def test_without_refinement_outlet_elements_have_the_global_size():
    g = GEOMETRIES["wedge30"]
    mesh = g.mesh(MeshOptions(element_size=0.004))
    at_outlet = np.unique(mesh.f2t[0, mesh.boundaries[OUTLET]])
    assert _equivalent_edge(mesh, at_outlet).mean() > 0.7 * 0.004


@pytest.mark.parametrize("name", ["wedge30", "cone30", "silo2d"])
def test_halving_the_size_roughly_quadruples_the_element_count(name):
    g = GEOMETRIES[name]
    n = [g.mesh(MeshOptions(element_size=h)).t.shape[1] for h in (0.004, 0.002)]
    assert 3.3 < n[1] / n[0] < 4.7


def test_triangles_are_well_shaped():
    mesh = GEOMETRIES["wedge30"].mesh(OPTIONS)
    p = mesh.p[:, mesh.t]
    angles = []
    for k in range(3):
        u, v = p[:, (k + 1) % 3] - p[:, k], p[:, (k + 2) % 3] - p[:, k]
        cos = np.sum(u * v, axis=0) / np.linalg.norm(u, axis=0) / np.linalg.norm(v, axis=0)
        angles.append(np.degrees(np.arccos(cos)))
    assert np.min(angles) > 20.0


@pytest.mark.parametrize("name", ["wedge30", "cone30"])
def test_quadratic_mesh_has_midside_nodes_same_corners_and_exact_measures(name):
    g = GEOMETRIES[name]
    linear = g.mesh(OPTIONS)
    mesh = g.mesh(MeshOptions(OPTIONS.element_size, OPTIONS.outlet_element_size, OPTIONS.refinement_distance, order=2))
    assert isinstance(mesh, skfem.MeshTri2)
    n_vertices = mesh.t.max() + 1
    # the corner mesh is gmsh's linear mesh: same vertex set, same element count
    assert mesh.t.shape == linear.t.shape and n_vertices == linear.p.shape[1]
    np.testing.assert_allclose(
        np.sort(mesh.p[:, :n_vertices], axis=1), np.sort(linear.p, axis=1), atol=1e-15
    )
    # edge nodes: the midpoints of their (straight) edges
    edge_dofs = mesh.dofs.element_dofs[3:]
    for k, (i, j) in enumerate([(0, 1), (1, 2), (0, 2)]):
        mid = 0.5 * (mesh.p[:, mesh.t[i]] + mesh.p[:, mesh.t[j]])
        np.testing.assert_allclose(mesh.doflocs[:, edge_dofs[k]], mid, atol=1e-14)
    for name_, exact in g.boundary_lengths().items():
        assert _lengths(mesh, mesh.boundaries[name_]).sum() == pytest.approx(exact, rel=1e-12)
    named = np.concatenate([np.asarray(v) for v in mesh.boundaries.values()])
    np.testing.assert_array_equal(np.sort(named), np.sort(mesh.boundary_facets()))
    assert _integrate(mesh, lambda x, z: 1.0 + 0.0 * x) == pytest.approx(g.area, rel=1e-10)


def test_gmsh_is_quiet_by_default_verbose_on_request_and_always_finalized(capfd, monkeypatch):
    import gmsh

    if gmsh.isInitialized():  # another test left a session open: this test needs none
        gmsh.finalize()
    g = GEOMETRIES["cone30"]
    capfd.readouterr()
    g.mesh(OPTIONS)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert not gmsh.isInitialized()
    g.mesh(OPTIONS, verbose=True)
    out, err = capfd.readouterr()
    assert "Meshing" in out + err
    assert not gmsh.isInitialized()

    def fail(*args, **kwargs):
        raise RuntimeError("simulated gmsh failure")

    monkeypatch.setattr(gmsh.model.mesh, "generate", fail)
    with pytest.raises(RuntimeError, match="simulated"):
        g.mesh(OPTIONS)
    assert not gmsh.isInitialized()


def test_mesh_size_larger_than_the_outlet_raises_before_gmsh_runs(monkeypatch):
    import gmsh

    def must_not_run(*args, **kwargs):
        raise AssertionError("gmsh was started for invalid input")

    monkeypatch.setattr(gmsh, "initialize", must_not_run)
    for g in (GEOMETRIES["wedge30"], GEOMETRIES["cone30"]):
        with pytest.raises(ValueError) as exc:
            g.mesh(MeshOptions(element_size=0.03))
        assert "size" in str(exc.value) and "0.03" in str(exc.value)
        assert f"(0, {g.outlet_size!r}]" in str(exc.value)


def test_wall_refinement_bounds_wall_facets_and_leaves_the_top_coarse():
    g = GEOMETRIES["cone30"]
    plain = g.mesh(MeshOptions(element_size=0.004, outlet_element_size=0.002))
    mesh = g.mesh(MeshOptions(element_size=0.004, outlet_element_size=0.002, wall_element_size=0.001))
    assert _lengths(plain, plain.boundaries[WALL]).max() > 0.003
    assert _lengths(mesh, mesh.boundaries[WALL]).max() < 0.001
    assert _lengths(mesh, mesh.boundaries[AXIS]).max() > 0.003  # refinement stays at the wall
    assert mesh.t.shape[1] > 2 * plain.t.shape[1]


def test_a_gmsh_session_opened_by_the_caller_is_left_open_and_unchanged():
    import gmsh

    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.model.add("callers_model")
        models = gmsh.model.list()
        mesh = GEOMETRIES["cone30"].mesh(OPTIONS)
        assert gmsh.isInitialized() and gmsh.model.list() == models
        assert gmsh.model.getCurrent() == "callers_model"
        assert mesh.t.shape[1] > 0
    finally:
        gmsh.finalize()


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("name", ["wedge30", "silo2d"])
def test_symmetric_plane_mesh_is_its_own_mirror_image_with_exact_measures(name, order):
    g = GEOMETRIES[name]
    mesh = g.mesh(MeshOptions(0.004, 0.001, symmetric=True, order=order))
    nodes = np.round(mesh.p.T / 1e-12).astype(np.int64)
    assert len(np.unique(nodes, axis=0)) == len(nodes)  # nodes on x = 0 merged, not doubled
    mirrored = nodes * np.array([-1, 1])
    np.testing.assert_array_equal(np.unique(nodes, axis=0), np.unique(mirrored, axis=0))
    named = np.concatenate([np.asarray(v) for v in mesh.boundaries.values()])
    np.testing.assert_array_equal(np.sort(named), np.sort(mesh.boundary_facets()))
    for boundary, exact in g.boundary_lengths().items():
        assert _lengths(mesh, mesh.boundaries[boundary]).sum() == pytest.approx(exact, rel=1e-12)
    assert _integrate(mesh, lambda x, z: 1.0 + 0.0 * x) == pytest.approx(g.area, rel=1e-10)
    assert _integrate(mesh, lambda x, z: x) == pytest.approx(0.0, abs=1e-16)


def test_symmetric_option_is_for_plane_hoppers_only():
    with pytest.raises(ValueError, match="symmetric"):
        GEOMETRIES["cone30"].mesh(MeshOptions(0.004, symmetric=True))
    with pytest.raises(ValueError, match="symmetric"):
        MeshOptions(0.004, symmetric=1)

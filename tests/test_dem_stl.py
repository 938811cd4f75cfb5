"""STL walls: ASCII and binary files read without warnings into the same triangle mesh."""

from __future__ import annotations

import warnings
from pathlib import Path

import meshio
import numpy as np
import pytest

from dem.walls import TriangleMesh, WallSet, read_stl

FLOOR = Path(__file__).parent / "data" / "liggghts_column" / "floor.stl"


def _square_cylinder():
    """A closed-off open cylinder: 8 facets a ring, 2 rings (radius 0.05, height 0.1)."""
    theta = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
    ring = np.column_stack([0.05 * np.cos(theta), 0.05 * np.sin(theta)])
    v = np.vstack([np.column_stack([ring, np.full(8, z)]) for z in (0.0, 0.1)])
    t = []
    for k in range(8):
        a, b = k, (k + 1) % 8
        t += [[a, b, 8 + b], [a, 8 + b, 8 + a]]
    return v, np.array(t)


def test_reading_the_project_ascii_stl_emits_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning (meshio's uint32 overflow was one) fails
        with np.errstate(all="raise"):
            mesh = TriangleMesh.from_file(FLOOR)
    # floor.stl: the square [-0.002, 0.018]² at z = 0 as two facets
    assert mesh.vertices.shape == (4, 3) and mesh.triangles.shape == (2, 3)
    c = mesh.corners
    area = 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1).sum()
    assert area == pytest.approx(0.02 ** 2, rel=1e-12)
    np.testing.assert_array_equal(mesh.vertices[:, 2], 0.0)


@pytest.mark.parametrize("binary", [False, True])
def test_stl_file_gives_the_written_triangles(tmp_path, binary):
    v, t = _square_cylinder()
    path = tmp_path / "cyl.stl"
    meshio.write(path, meshio.Mesh(v, [("triangle", t)]), binary=binary)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        verts, tris = read_stl(path)
    np.testing.assert_allclose(verts[tris], v[t], rtol=0, atol=1e-8)  # float32 in binary files
    assert len(verts) == len(v)  # shared corners merged back
    walls = WallSet()
    walls.add_mesh_file(path, name="cyl")


def test_stl_that_is_neither_binary_nor_ascii_is_refused(tmp_path):
    path = tmp_path / "bad.stl"
    path.write_text("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0\nendloop\nendfacet\n"
                    "endsolid x\n" + " " * 80)
    with pytest.raises(ValueError, match="bad.stl"):
        read_stl(path)


# --------------------------------------- an STL cone against the analytic cone, in the engine
N_AROUND = 48  # facets a ring, as the hopper benchmark's STL
R0, T_CONE = 0.01, 0.05
R1 = R0 + T_CONE * np.tan(np.radians(30.0))


def _faceted_cone_stl(path):
    """The 30° cone frustum r(t) = R0 .. R1 over t in [0, T_CONE] as an STL: one ring of
    N_AROUND planar trapezoids (two triangles each), vertices on the cone."""
    theta = 2.0 * np.pi * np.arange(N_AROUND) / N_AROUND
    v = np.vstack([np.column_stack([r * np.cos(theta), r * np.sin(theta), np.full(N_AROUND, z)])
                   for r, z in ((R0, 0.0), (R1, T_CONE))])
    t = []
    for k in range(N_AROUND):
        a, b = k, (k + 1) % N_AROUND
        t += [[a, b, N_AROUND + b], [a, N_AROUND + b, N_AROUND + a]]
    meshio.write(path, meshio.Mesh(v, [("triangle", np.array(t))]), binary=False)


def _cone_bed(walls, x, v, omega):
    from dem.params import Material, SimulationParams
    from dem.simulation import Simulation
    from dem.state import ParticleState

    glass = Material(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=2500.0,
                     restitution=0.5, friction=0.5)
    state = ParticleState.monodisperse(x.copy(), radius=0.002, density=glass.particle_density)
    state.v[:] = v
    state.omega[:] = omega
    params = SimulationParams(dt=1e-5, box_lo=(-0.05, -0.05, -0.01), box_hi=(0.05, 0.05, 0.06),
                              n_threads=1)
    return Simulation(state, [glass], params, walls=walls)


def test_stl_cone_gives_the_forces_of_the_analytic_cone_its_facets_are_tangent_to(tmp_path):
    """Spheres pressed (overlap 50 µm) on the centre lines of STL facets, sliding and spinning:
    the facet plane is tangent, along that line, to the analytic cone of radius r(t) cos(π/n),
    so the engine's mesh path (listed triangles, deduplication, history) must give that cone's
    force and torque: to round-off at once (ASCII STL: the vertices in full precision), and
    close after 50 steps (the spheres drift by a few µm off the tangent line)."""
    path = tmp_path / "cone.stl"
    _faceted_cone_stl(path)
    stl = WallSet()
    stl.add_mesh_file(path, name="cone")
    c = np.cos(np.pi / N_AROUND)
    analytic = WallSet()
    analytic.add(__import__("dem.walls", fromlist=["Cone"]).Cone(
        (0, 0, 0), (0, 0, 1), 0.0, T_CONE, c * R0, c * R1), name="cone")
    radius, delta = 0.002, 5e-5
    length = np.hypot(c * (R1 - R0), T_CONE)
    m_rho, m_z = -T_CONE / length, c * (R1 - R0) / length  # unit normal into the cone's interior
    rng = np.random.default_rng(7)
    x = []
    for k, t_c in ((0, 0.015), (7, 0.025), (19, 0.035), (30, 0.02), (41, 0.03)):
        th = 2.0 * np.pi * (k + 0.5) / N_AROUND
        rho = c * (R0 + (R1 - R0) * t_c / T_CONE) + (radius - delta) * m_rho
        x.append([rho * np.cos(th), rho * np.sin(th), t_c + (radius - delta) * m_z])
    x = np.array(x)
    v = rng.normal(0.0, 0.01, x.shape)
    omega = rng.normal(0.0, 1.0, x.shape)
    sims = [_cone_bed(w, x, v, omega) for w in (analytic, stl)]
    f0 = [s.f.copy() for s in sims]
    t0 = [s.t.copy() for s in sims]
    wall_f = np.linalg.norm(f0[0] - sims[0].state.mass[:, None] * np.array([0, 0, -9.81]), axis=1)
    assert np.all(wall_f > 1e-3)  # every sphere is pressed on the wall (not just its weight)
    np.testing.assert_allclose(f0[1], f0[0], rtol=0, atol=1e-10 * np.abs(f0[0]).max())
    np.testing.assert_allclose(t0[1], t0[0], rtol=0, atol=1e-10 * np.abs(t0[0]).max() + 1e-18)
    for s in sims:
        s.run(50)
    np.testing.assert_allclose(sims[1].f, sims[0].f, rtol=0, atol=1e-4 * np.abs(sims[0].f).max())
    # the cone's normal turns by |v_t| t / r ~ 2e-4 rad as a sphere slides round it, a facet's
    # does not: the friction torques (arm x tangential force) differ by that order
    np.testing.assert_allclose(sims[1].t, sims[0].t, rtol=0, atol=1e-2 * np.abs(sims[0].t).max())
    np.testing.assert_allclose(sims[1].state.x, sims[0].state.x, rtol=0, atol=1e-8)  # moved ~5 µm
    assert sims[1].n_escaped == sims[0].n_escaped == 0


def _box_and_cone_walls(tmp_path):
    """A closed box (concave and convex corners and edges, coplanar diagonals) and the faceted
    cone (concave creases), as two mesh walls of one WallSet."""
    lo, hi = np.array([0.1, 0.1, 0.0]), np.array([0.13, 0.12, 0.02])
    corners = np.array([[hi[0] if i & 1 else lo[0], hi[1] if i & 2 else lo[1], hi[2] if i & 4 else lo[2]]
                        for i in range(8)])
    tris = []
    for a, b, c, d in [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]:
        tris += [[a, b, c], [a, c, d]]
    walls = WallSet()
    walls.add(TriangleMesh(corners, np.array(tris)), name="box")
    path = tmp_path / "cone.stl"
    _faceted_cone_stl(path)
    walls.add_mesh_file(path, name="cone")
    return walls


def test_listed_triangles_give_the_contacts_of_the_grid_query(tmp_path):
    """`listed_mesh_contacts` on the triangles `mesh_candidates` listed at a build position equals
    the grid query `mesh_contacts` (the oracle) at any position within half a skin of it: the
    same contact points, overlaps and normals, for spheres at faces, edges, vertices and creases,
    on both sides of the sheets."""
    from dem.walls import contact_buffers, listed_mesh_contacts, mesh_candidates, mesh_contacts

    walls = _box_and_cone_walls(tmp_path)
    wa = walls.arrays()
    rng = np.random.default_rng(11)
    radius, skin = 0.002, 0.001
    code = len(wa.kind)
    cand = np.full(64, -1, np.int64)
    grid_buf, listed_buf = contact_buffers(64)[1:], contact_buffers(64)[1:]
    n_checked = n_multi = 0
    for trial in range(3000):
        w = trial % 2
        first, count = int(wa.params[w, 0]), int(wa.params[w, 1])
        t = first + rng.integers(count)
        bary = rng.dirichlet([1.0, 1.0, 1.0]) if trial % 3 else np.eye(3)[rng.integers(3)]  # faces, vertices
        p = bary @ wa.tri[t]
        u = rng.normal(size=3)
        x_ref = p + u / np.linalg.norm(u) * rng.uniform(0.0, radius + 0.5 * skin)
        step = rng.normal(size=3)
        x = x_ref + step / np.linalg.norm(step) * rng.uniform(0.0, 0.5 * skin)  # moved since the build
        n_c = mesh_candidates(wa.params, wa.tri, wa.grid_start, wa.grid_items, w, *x_ref, radius, skin,
                              cand, 0, code)
        assert n_c >= 0 and np.all(np.diff(cand[:n_c]) > 0)  # ascending, no repeats
        for probe_skin in (0.0, 0.5 * skin):
            n_g = mesh_contacts(wa.params, wa.tri, wa.grid_start, wa.grid_items, w, x, radius, probe_skin,
                                *grid_buf)
            n_l = listed_mesh_contacts(wa.tri, cand, 0, n_c, code, *x, radius, probe_skin, *listed_buf)
            assert n_g == n_l >= 0, (trial, n_g, n_l)
            if probe_skin > 0:
                continue  # the listed triangles cover what can touch until the next build (skin 0)
            got = []
            for buf, n in ((grid_buf, n_g), (listed_buf, n_l)):
                _, _, delta, normal, point = (b[:n] for b in buf)
                order = np.lexsort(point.T)
                got.append(np.column_stack([point[order], normal[order], delta[order]]))
            np.testing.assert_allclose(got[1], got[0], rtol=0, atol=1e-12)
            n_checked += n_l > 0
            n_multi += n_l > 1
    assert n_checked > 1000 and n_multi > 50  # touching spheres, some with several contacts

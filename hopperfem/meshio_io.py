"""Write and read meshes: scikit-fem meshes with named boundaries, and meshio meshes.

Formats, chosen by suffix: ``.msh`` (gmsh 2.2 ASCII, geometry and boundary tags only: meshio
cannot round-trip data arrays in it, so fields go to ``.vtu``/``.xdmf``), ``.vtu``, ``.xdmf`` (with an ``.h5``
beside it), and ``.stl`` (binary; triangle surfaces only, e.g. the DEM walls).

A scikit-fem mesh is written as its triangles plus one 2-node ``line`` cell per named
boundary facet.  Boundary names are stored as
* ``.msh``: physical groups (``gmsh:physical`` tags, names in ``$PhysicalNames``), read back by
  :func:`read_mesh` and by ``skfem.MeshTri.load``;
* ``.vtu``/``.xdmf``: the integer cell data ``boundary`` (0 on the triangles, the tag on the
  lines) and, for ``.xdmf``, the field data ``{name: [tag, dim]}`` (meshio's VTU writer
  drops field data; the tags are fixed, so :func:`read_mesh` still knows the names).
The tags are fixed: see ``BOUNDARY_TAGS`` (domain triangles: ``DOMAIN_TAG``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hopperfem.boundaries import AXIS, OUTLET, TOP, WALL

if TYPE_CHECKING:
    import meshio
    import skfem

BOUNDARY_TAGS = {WALL: 1, OUTLET: 2, TOP: 3, AXIS: 4}
DOMAIN_TAG = 100
FORMATS = {".msh": "gmsh22", ".vtu": "vtu", ".xdmf": "xdmf", ".stl": "stl"}


def to_meshio(
    mesh: "skfem.Mesh", point_data: dict | None = None, cell_data: dict | None = None
) -> "meshio.Mesh":
    """A meshio mesh of a 2D scikit-fem triangle mesh (linear or quadratic) and its boundaries.

    Points are ``(n, 3)`` (x|r, z, 0) [m] (VTK wants three components; in ParaView the
    vertical is the second axis); ``point_data`` arrays are per node of ``mesh.p``;
    ``cell_data`` arrays are per triangle (the boundary lines get zeros).
    """
    import meshio
    import skfem

    if isinstance(mesh, skfem.MeshTri2):
        cell_type, triangles = "triangle6", mesh.dofs.element_dofs.T
    elif isinstance(mesh, skfem.MeshTri1):
        cell_type, triangles = "triangle", mesh.t.T
    else:
        raise ValueError(f"mesh = {type(mesh).__name__} is not a MeshTri or MeshTri2")
    boundaries = mesh.boundaries or {}
    unknown = set(boundaries) - set(BOUNDARY_TAGS)
    if unknown:
        raise ValueError(f"boundary names {sorted(unknown)} are not among {list(BOUNDARY_TAGS)}")
    names = [name for name in BOUNDARY_TAGS if name in boundaries]
    lines = [mesh.facets[:, np.asarray(boundaries[name])].T for name in names]
    line_tags = [np.full(len(v), BOUNDARY_TAGS[name], dtype=np.int32) for name, v in zip(names, lines)]
    n_tri = triangles.shape[0]
    cells = [(cell_type, np.ascontiguousarray(triangles))]
    tags = [np.full(n_tri, DOMAIN_TAG, dtype=np.int32)]
    if lines:
        cells.append(("line", np.vstack(lines)))
        tags.append(np.concatenate(line_tags))
    data = {"gmsh:physical": tags, "gmsh:geometrical": [t.copy() for t in tags]}
    data["boundary"] = [np.where(t == DOMAIN_TAG, 0, t).astype(np.int32) for t in tags]
    for key, value in (cell_data or {}).items():
        value = np.asarray(value)
        if value.shape[0] != n_tri:
            raise ValueError(f"cell_data[{key!r}] has {value.shape[0]} rows, expected {n_tri}")
        pad = [np.zeros((len(c[1]),) + value.shape[1:], dtype=value.dtype) for c in cells[1:]]
        data[key] = [value, *pad]
    field_data = {name: np.array([BOUNDARY_TAGS[name], 1]) for name in names}
    field_data["domain"] = np.array([DOMAIN_TAG, 2])
    return meshio.Mesh(
        np.column_stack([mesh.p.T, np.zeros(mesh.p.shape[1])]), cells, point_data=dict(point_data or {}), cell_data=data,
        field_data=field_data,
    )


def write_mesh(
    mesh: "skfem.Mesh | meshio.Mesh",
    path: str | Path,
    *,
    point_data: dict | None = None,
    cell_data: dict | None = None,
) -> Path:
    """Write a scikit-fem or meshio mesh to ``path`` (format from the suffix); return the path.

    Parent directories are created.  ``point_data``/``cell_data`` apply to scikit-fem meshes
    (see :func:`to_meshio`); a meshio mesh is written with the data it carries.
    """
    import meshio

    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ValueError(f"path = {str(path)!r} has an unsupported suffix; allowed: {sorted(FORMATS)}")
    if isinstance(mesh, meshio.Mesh):
        if point_data or cell_data:
            raise ValueError("point_data/cell_data are for scikit-fem meshes; add them to the meshio mesh")
        out = mesh
    else:
        out = to_meshio(mesh, point_data, cell_data)
    if fmt == "gmsh22":
        if point_data or cell_data or out.point_data:
            raise ValueError(
                f"path = {str(path)!r}: .msh files hold geometry and boundary tags only; "
                "write fields to .vtu or .xdmf"
            )
        out = _with_gmsh_tags(out)
        # the physical tags carry the names; meshio cannot round-trip other cell data in .msh
        out = meshio.Mesh(
            out.points, out.cells,
            cell_data={k: v for k, v in out.cell_data.items() if k.startswith("gmsh:")},
            field_data=out.field_data,
        )
    elif "gmsh:physical" in out.cell_data:  # keep the portable "boundary" array only
        out = meshio.Mesh(
            out.points, out.cells, point_data=out.point_data,
            cell_data={k: v for k, v in out.cell_data.items() if not k.startswith("gmsh:")},
            field_data=out.field_data,
        )
    if fmt == "stl":
        out = _triangles_3d(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "gmsh22":
        meshio.write(path, out, file_format=fmt, binary=False)
    elif fmt == "stl":
        meshio.write(path, out, file_format=fmt, binary=True)
    else:
        meshio.write(path, out, file_format=fmt)
    return path


def _with_gmsh_tags(out):
    """gmsh files need physical/geometrical tags on every cell; give untagged meshes some."""
    import meshio

    if "gmsh:physical" in out.cell_data:
        return out
    if "wall_part" in out.cell_data:
        tags = [np.asarray(v, dtype=np.int32) + 1 for v in out.cell_data["wall_part"]]
        field = {k: np.array([int(v[0]) + 1, int(v[1])]) for k, v in out.field_data.items()}
    else:
        tags = [np.ones(len(c.data), dtype=np.int32) for c in out.cells]
        field = dict(out.field_data)
    cell_data = dict(out.cell_data)
    cell_data["gmsh:physical"] = tags
    cell_data["gmsh:geometrical"] = [t.copy() for t in tags]
    return meshio.Mesh(out.points, out.cells, point_data=out.point_data, cell_data=cell_data,
                       field_data=field)


def _triangles_3d(out):
    import meshio

    blocks = [c for c in out.cells if c.type == "triangle"]
    if len(blocks) != len(out.cells):
        raise ValueError("an .stl file holds triangles only (e.g. a wall_surface mesh)")
    points = out.points
    if points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    return meshio.Mesh(points, [("triangle", np.vstack([c.data for c in blocks]))])


def read_mesh(path: str | Path) -> "skfem.Mesh":
    """Read a 2D mesh written by :func:`write_mesh` back into scikit-fem, boundaries named.

    Works for ``.msh``, ``.vtu`` and ``.xdmf``; returns ``MeshTri`` or ``MeshTri2``.
    """
    import meshio
    import skfem

    path = Path(path)
    if path.suffix.lower() not in (".msh", ".vtu", ".xdmf"):
        raise ValueError(f"path = {str(path)!r}: read_mesh reads .msh, .vtu or .xdmf")
    try:
        m = meshio.read(path)
    except KeyError as exc:  # meshio's XDMF reader knows no mixed quadratic cells
        raise ValueError(f"{path}: meshio cannot read this file back ({exc!r}); use .msh or .vtu")
    cells = m.cells_dict
    tri_type = "triangle6" if "triangle6" in cells else "triangle"
    if tri_type not in cells:
        raise ValueError(f"{path} holds no triangles")
    tri = cells[tri_type].T
    points = np.ascontiguousarray(m.points[:, :2].T)
    tags = m.cell_data_dict.get("gmsh:physical") or m.cell_data_dict.get("boundary") or {}
    names = {int(v[0]): k for k, v in m.field_data.items() if int(v[-1]) == 1}
    names = names or {tag: name for name, tag in BOUNDARY_TAGS.items()}  # .vtu drops field data
    if tri_type == "triangle":
        mesh = skfem.MeshTri(points, np.ascontiguousarray(tri))
        corner = np.arange(points.shape[1])
    else:
        mesh = skfem.MeshTri2(points, np.ascontiguousarray(tri))
        uniq = np.unique(tri[:3])
        corner = np.full(points.shape[1], -1, dtype=np.int64)
        corner[uniq] = np.arange(len(uniq))
    if "line" not in cells or "line" not in tags:
        return mesh
    lines, line_tags = corner[cells["line"]], np.asarray(tags["line"])
    from hopperfem.geometry.gmsh_mesh import facets_of_edges

    edges = {names[t]: lines[line_tags == t] for t in np.unique(line_tags) if t in names}
    return mesh.with_boundaries(facets_of_edges(mesh, edges))

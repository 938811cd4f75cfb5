"""DEM walls: signed-distance geometry for planes, cylinders, cone frustums and triangle meshes.

Three layers (see STYLE.md):

1. Frozen dataclasses describing one wall each (`Plane`, `Rectangle`, `Disk`, `Cylinder`,
   `Cone`, `TriangleMesh`), validated at construction.
2. `WallSet`, the Python container the simulation owns: it names the walls, keeps one shared
   ``active`` flag array (the removable outlet plug is a wall whose flag is switched off) and
   packs everything into plain arrays with `WallSet.arrays`.
3. ``@njit`` kernels on those plain arrays: `wall_contact` (one analytic wall, in
   `dem.wall_kernels`), `mesh_contacts` (all contacts of one particle with one triangle mesh,
   deduplicated) and `particle_wall_contacts` (all contacts of one particle with every active
   wall), both in `dem.wall_grid`.

The kernels live in `dem.wall_kernels` (one wall: conventions of overlap, normal and contact
point) and `dem.wall_grid` (triangle meshes, all walls of a particle); their public names are
imported here too, so ``dem.walls`` is the one import for walls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from dem.wall_grid import (  # noqa: F401  (the kernels' public names, importable from dem.walls)
    build_grid, contact_buffers, listed_mesh_contacts, mesh_candidates, mesh_contacts, min_clearance,
    particle_wall_contacts)
from dem.wall_kernels import (  # noqa: F401
    CONE, CYLINDER, EXTENT_DISK, EXTENT_NONE, EXTENT_RECTANGLE, FEATURE_FACE, KIND_NAMES, MAX_MESH_CONTACTS, MESH,
    N_PARAMS, PLANE, closest_point_on_triangle, perpendicular, wall_contact, wall_contact_xyz)


# ------------------------------------------------------------------------ wall descriptions (data)
def _vec3(value, name, owner):
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} must be 3 finite numbers, got {value!r}")
    return arr


def _unit3(value, name, owner):
    arr = _vec3(value, name, owner)
    norm = float(np.linalg.norm(arr))
    if norm <= 0.0:
        raise ValueError(f"{owner}.{name} must be a nonzero vector, got {value!r}")
    return arr / norm


def _positive(value, name, owner):
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{owner}.{name} must be finite and > 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Plane:
    """Infinite plane; particles live on the ``+normal`` side (solid half-space behind).

    point : (3,) [m]; normal : (3,) (normalised here)
    """

    point: np.ndarray
    normal: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "point", _vec3(self.point, "point", "Plane"))
        object.__setattr__(self, "normal", _unit3(self.normal, "normal", "Plane"))

    def params(self):
        p = np.zeros(N_PARAMS)
        p[0:3], p[3:6], p[6] = self.point, self.normal, EXTENT_NONE
        return PLANE, p


@dataclass(frozen=True)
class Rectangle:
    """Finite planar rectangle centred at ``center``, particle side ``+normal``.

    axis : (3,) in-plane direction of the first side (its normal component is removed);
    half_lengths : (2,) [m] half side lengths along ``axis`` and ``normal x axis``.
    """

    center: np.ndarray
    normal: np.ndarray
    axis: np.ndarray
    half_lengths: tuple

    def __post_init__(self):
        c = _vec3(self.center, "center", "Rectangle")
        n = _unit3(self.normal, "normal", "Rectangle")
        a = _vec3(self.axis, "axis", "Rectangle")
        a = a - np.dot(a, n) * n
        if np.linalg.norm(a) < 1e-12:
            raise ValueError(f"Rectangle.axis must not be parallel to the normal, got {self.axis!r}")
        hl = tuple(float(v) for v in np.asarray(self.half_lengths, dtype=float).reshape(-1))
        if len(hl) != 2:
            raise ValueError(f"Rectangle.half_lengths must be 2 numbers, got {self.half_lengths!r}")
        for v in hl:
            _positive(v, "half_lengths", "Rectangle")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "axis", a / np.linalg.norm(a))
        object.__setattr__(self, "half_lengths", hl)

    def params(self):
        p = np.zeros(N_PARAMS)
        p[0:3], p[3:6], p[6] = self.center, self.normal, EXTENT_RECTANGLE
        p[7:10], p[10], p[11] = self.axis, self.half_lengths[0], self.half_lengths[1]
        return PLANE, p


@dataclass(frozen=True)
class Disk:
    """Finite planar disk (e.g. the plug of a conical hopper), particle side ``+normal``;
    with ``inner_radius > 0`` an annulus (the flat bottom of a silo around its outlet)."""

    center: np.ndarray
    normal: np.ndarray
    radius: float
    inner_radius: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "center", _vec3(self.center, "center", "Disk"))
        n = _unit3(self.normal, "normal", "Disk")
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "radius", _positive(self.radius, "radius", "Disk"))
        if not (np.isfinite(self.inner_radius) and 0.0 <= self.inner_radius < self.radius):
            raise ValueError(f"Disk.inner_radius must be in [0, radius={self.radius}), got {self.inner_radius!r}")

    def params(self):
        p = np.zeros(N_PARAMS)
        p[0:3], p[3:6], p[6] = self.center, self.normal, EXTENT_DISK
        p[7:10] = perpendicular(*self.normal)
        p[10], p[11] = self.radius, self.inner_radius
        return PLANE, p


@dataclass(frozen=True)
class Cylinder:
    """Cylinder about the axis through ``axis_point`` along ``axis``; ``t`` = (x - a)·u.

    radius [m]; t_min, t_max [m] axial range (may be ±inf); inside: particles inside (True) or
    outside (False) the cylinder.
    """

    axis_point: np.ndarray
    axis: np.ndarray
    radius: float
    t_min: float = -np.inf
    t_max: float = np.inf
    inside: bool = True

    def __post_init__(self):
        object.__setattr__(self, "axis_point", _vec3(self.axis_point, "axis_point", "Cylinder"))
        object.__setattr__(self, "axis", _unit3(self.axis, "axis", "Cylinder"))
        object.__setattr__(self, "radius", _positive(self.radius, "radius", "Cylinder"))
        if not (self.t_min < self.t_max) or np.isnan(self.t_min) or np.isnan(self.t_max):
            raise ValueError(f"Cylinder.t_min must be < t_max, got t_min={self.t_min!r}, t_max={self.t_max!r}")

    def params(self):
        p = np.zeros(N_PARAMS)
        p[0:3], p[3:6], p[6] = self.axis_point, self.axis, self.radius
        p[7], p[8], p[9] = self.t_min, self.t_max, 1.0 if self.inside else -1.0
        return CYLINDER, p


@dataclass(frozen=True)
class Cone:
    """Cone frustum about the axis (a, u): radius varies linearly from ``radius_min_t`` at
    ``t_min`` to ``radius_max_t`` at ``t_max`` (finite, t_min < t_max, radii ≥ 0, not both 0).
    A conical hopper with the outlet at z = 0: a = 0, u = e_z, t in [0, H_cone],
    radii (D_outlet/2, D_bin/2), inside=True.
    """

    axis_point: np.ndarray
    axis: np.ndarray
    t_min: float
    t_max: float
    radius_min_t: float
    radius_max_t: float
    inside: bool = True

    def __post_init__(self):
        object.__setattr__(self, "axis_point", _vec3(self.axis_point, "axis_point", "Cone"))
        object.__setattr__(self, "axis", _unit3(self.axis, "axis", "Cone"))
        if not (np.isfinite(self.t_min) and np.isfinite(self.t_max) and self.t_min < self.t_max):
            raise ValueError(f"Cone.t_min must be finite and < t_max, got t_min={self.t_min!r}, t_max={self.t_max!r}")
        for name in ("radius_min_t", "radius_max_t"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"Cone.{name} must be finite and >= 0, got {v!r}")
        if self.radius_min_t == 0 and self.radius_max_t == 0:
            raise ValueError("Cone.radius_min_t and radius_max_t must not both be 0")

    def params(self):
        p = np.zeros(N_PARAMS)
        p[0:3], p[3:6] = self.axis_point, self.axis
        p[6], p[7], p[8], p[9] = self.t_min, self.t_max, self.radius_min_t, self.radius_max_t
        p[10] = 1.0 if self.inside else -1.0
        return CONE, p


#: binary STL: 80-byte header, uint32 triangle count, then per triangle 12 float32 (normal,
#: three vertices) and a uint16 attribute: 50 bytes
_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertex", "<f4", (3, 3)), ("attribute", "<u2")])


def read_stl(path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (nv, 3) float64 [file units] and triangles (nt, 3) int64 of an STL file.

    A file is binary when its size is exactly 84 + 50 n bytes for the triangle count n stored
    at byte 80 (binary files may also begin with "solid", so the header word cannot decide);
    otherwise it is read as ASCII (``vertex x y z`` lines, three per facet). Coincident
    vertices are merged (numbered in order of first appearance), so facets that share corners share indices.
    The size test is done in Python integers: meshio 5.3.5 does it in numpy uint32, which
    overflows (and warns "overflow encountered in scalar multiply") on ASCII files.
    """
    path = Path(path)
    data = path.read_bytes()
    n = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    if n >= 0 and len(data) == 84 + 50 * n:
        corners = np.frombuffer(data, dtype=_STL_RECORD, count=n, offset=84)["vertex"]
        corners = corners.astype(np.float64).reshape(-1, 3)
    else:
        rows = [line.split()[1:4] for line in data.decode("ascii", errors="replace").splitlines()
                if line.lstrip()[:6].lower() == "vertex"]
        try:
            corners = np.array(rows, dtype=np.float64).reshape(-1, 3)
        except ValueError as exc:
            raise ValueError(f"read_stl: {str(path)!r} is neither a binary STL (size "
                             f"{len(data)} bytes is not 84 + 50 n) nor ASCII STL with three "
                             f"numbers on every 'vertex' line ({exc})") from None
    if corners.shape[0] == 0 or corners.shape[0] % 3:
        raise ValueError(f"read_stl: {str(path)!r} holds {corners.shape[0]} vertices, expected a "
                         "positive multiple of 3 (three per facet)")
    _, first, inverse = np.unique(corners, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # vertices in order of first appearance in the file
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return corners[first[order]], rank[inverse.reshape(-1)].reshape(-1, 3).astype(np.int64)


@dataclass(frozen=True)
class TriangleMesh:
    """Triangle surface (two-sided sheet). vertices : (nv, 3) [m]; triangles : (nt, 3) int."""

    vertices: np.ndarray
    triangles: np.ndarray

    def __post_init__(self):
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        t = np.ascontiguousarray(self.triangles, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
            raise ValueError(f"TriangleMesh.vertices must be finite (nv, 3), got shape {v.shape}")
        if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] == 0:
            raise ValueError(f"TriangleMesh.triangles must be (nt, 3) with nt > 0, got shape {t.shape}")
        if t.min() < 0 or t.max() >= v.shape[0]:
            raise ValueError(f"TriangleMesh.triangles index out of range [0, {v.shape[0]}): "
                             f"min {t.min()}, max {t.max()}")
        corners = v[t]
        area2 = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
        scale = max(float(np.ptp(v, axis=0).max()), 1e-300)
        bad = np.flatnonzero(area2 <= 1e-14 * scale * scale)
        if bad.size:
            raise ValueError(f"TriangleMesh.triangles has {bad.size} degenerate (zero-area) "
                             f"triangles, first index {bad[0]}")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "triangles", t)

    @classmethod
    def from_meshio(cls, mesh) -> "TriangleMesh":
        """All ``triangle`` cell blocks of a meshio.Mesh (2D points get z = 0)."""
        points = np.asarray(mesh.points, dtype=np.float64)
        if points.shape[1] == 2:
            points = np.column_stack([points, np.zeros(len(points))])
        blocks = [np.asarray(c.data) for c in mesh.cells if c.type == "triangle"]
        if not blocks:
            raise ValueError(f"TriangleMesh.from_meshio: mesh has no triangle cells "
                             f"(cell types: {[c.type for c in mesh.cells]})")
        return cls(points, np.concatenate(blocks))

    @classmethod
    def from_file(cls, path) -> "TriangleMesh":
        """Read a surface file: STL (ASCII or binary) with :func:`read_stl`, any other
        meshio-readable format (OBJ, VTU, MSH, ...) with meshio."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"TriangleMesh.from_file: path {str(path)!r} does not exist")
        if path.suffix.lower() == ".stl":
            return cls(*read_stl(path))
        import meshio

        return cls.from_meshio(meshio.read(path))

    @property
    def corners(self) -> np.ndarray:
        """(nt, 3, 3) triangle vertex coordinates [m]."""
        return self.vertices[self.triangles]


WallShape = Plane | Rectangle | Disk | Cylinder | Cone | TriangleMesh


class WallArrays(NamedTuple):
    """Plain arrays for the kernels (pass them positionally: ``kernel(*wa[:6], ...)``).

    kind (nw,) int64 · params (nw, N_PARAMS) float64 · tri (nt, 3, 3) float64 ·
    active (nw,) bool (shared with the WallSet: switching a wall off is seen by every holder) ·
    grid_start (n_cells_total + 1,) int64 · grid_items (m,) int64 · material (nw,) int64
    """

    kind: np.ndarray
    params: np.ndarray
    tri: np.ndarray
    active: np.ndarray
    grid_start: np.ndarray
    grid_items: np.ndarray
    material: np.ndarray


@dataclass
class _Entry:
    shape: WallShape
    name: str
    material: int


@dataclass
class WallSet:
    """An ordered, named collection of walls with on/off flags.

    >>> walls = WallSet()
    >>> floor = walls.add(Plane((0, 0, 0), (0, 0, 1)), name="floor")
    >>> plug = walls.add(Disk((0, 0, 0), (0, 0, 1), 0.01), name="plug")
    >>> walls.set_active("plug", False)      # open the outlet
    """

    entries: list = field(default_factory=list)
    _active: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.bool_))
    _arrays: WallArrays | None = None

    # ---- building
    def add(self, shape: WallShape, name: str | None = None, active: bool = True, material: int = 0) -> int:
        """Append a wall; returns its index (the ``wall_id`` used in snapshots)."""
        if not isinstance(shape, (Plane, Rectangle, Disk, Cylinder, Cone, TriangleMesh)):
            raise ValueError(f"WallSet.add: shape must be a wall dataclass, got {type(shape).__name__}")
        name = name if name is not None else f"wall{len(self.entries)}"
        if name in self.names:
            raise ValueError(f"WallSet.add: name {name!r} already used")
        if int(material) < 0:
            raise ValueError(f"WallSet.add: material must be >= 0, got {material!r}")
        self.entries.append(_Entry(shape, name, int(material)))
        self._active = np.append(self._active, bool(active))
        self._arrays = None
        return len(self.entries) - 1

    def add_mesh_file(self, path, name: str | None = None, **kw) -> int:
        return self.add(TriangleMesh.from_file(path), name=name, **kw)

    def add_meshio(self, mesh, name: str | None = None, **kw) -> int:
        return self.add(TriangleMesh.from_meshio(mesh), name=name, **kw)

    @classmethod
    def box(cls, lo, hi, open_faces=(), material: int = 0) -> "WallSet":
        """Closed box of six infinite planes facing inward; faces named x-, x+, y-, y+, z-, z+.
        ``open_faces`` lists faces to omit (e.g. ("z+",) for an open top)."""
        lo, hi = _vec3(lo, "lo", "WallSet.box"), _vec3(hi, "hi", "WallSet.box")
        if not np.all(hi > lo):
            raise ValueError(f"WallSet.box: hi must exceed lo on every axis, got lo={lo}, hi={hi}")
        valid = {"x-", "x+", "y-", "y+", "z-", "z+"}
        for f in open_faces:
            if f not in valid:
                raise ValueError(f"WallSet.box: open_faces entry {f!r} not in {sorted(valid)}")
        walls = cls()
        for axis, letter in enumerate("xyz"):
            n = np.zeros(3)
            n[axis] = 1.0
            if f"{letter}-" not in open_faces:
                walls.add(Plane(lo, n), name=f"{letter}-", material=material)
            if f"{letter}+" not in open_faces:
                walls.add(Plane(hi, -n), name=f"{letter}+", material=material)
        return walls

    # ---- flags
    @property
    def names(self) -> list[str]:
        return [e.name for e in self.entries]

    def index(self, name_or_index) -> int:
        if isinstance(name_or_index, (int, np.integer)):
            if not 0 <= int(name_or_index) < len(self.entries):
                raise ValueError(f"WallSet: wall index {name_or_index} out of range [0, {len(self.entries)})")
            return int(name_or_index)
        names = self.names
        if name_or_index not in names:
            raise ValueError(f"WallSet: no wall named {name_or_index!r}; walls are {names}")
        return names.index(name_or_index)

    def set_active(self, name_or_index, flag: bool) -> None:
        """Switch a wall on/off in place (the plug: ``set_active("plug", False)``)."""
        self._active[self.index(name_or_index)] = bool(flag)

    def is_active(self, name_or_index) -> bool:
        return bool(self._active[self.index(name_or_index)])

    def __len__(self):
        return len(self.entries)

    # ---- packing
    def arrays(self) -> WallArrays:
        """Pack the walls into plain arrays (cached; ``active`` is shared, not copied)."""
        if self._arrays is not None and self._arrays.active is self._active:
            return self._arrays
        nw = len(self.entries)
        kind = np.zeros(nw, dtype=np.int64)
        params = np.zeros((nw, N_PARAMS), dtype=np.float64)
        material = np.array([e.material for e in self.entries], dtype=np.int64)
        tris, starts, items = [], [np.zeros(1, np.int64)], []
        n_tri, n_cells, n_items = 0, 0, 0
        for w, e in enumerate(self.entries):
            if isinstance(e.shape, TriangleMesh):
                corners = e.shape.corners
                origin, h, dims, cell_start, cell_items = build_grid(corners, n_tri)
                kind[w] = MESH
                params[w, 0], params[w, 1] = n_tri, len(corners)
                params[w, 2:5], params[w, 5], params[w, 6:9] = origin, h, dims
                params[w, 9] = n_cells
                tris.append(corners)
                starts.append(cell_start[1:] + n_items)
                items.append(cell_items)
                n_tri += len(corners)
                n_cells += int(np.prod(dims))
                n_items += len(cell_items)
            else:
                kind[w], params[w] = e.shape.params()
        tri = np.ascontiguousarray(np.concatenate(tris)) if tris else np.zeros((0, 3, 3))
        grid_start = np.concatenate(starts).astype(np.int64)
        grid_items = np.concatenate(items).astype(np.int64) if items else np.zeros(0, np.int64)
        self._arrays = WallArrays(kind, params, tri, self._active, grid_start, grid_items, material)
        return self._arrays

    # ---- convenience queries (Python level; for tests, insertion and diagnostics)
    def contacts(self, x, radius: float, skin: float = 0.0) -> list[dict]:
        """Contacts of one sphere with the active walls, as a list of dicts
        (wall, name, triangle, feature, delta, normal, point)."""
        wa = self.arrays()
        cap = 16
        while True:
            buf = contact_buffers(cap)
            n = particle_wall_contacts(wa.kind, wa.params, wa.tri, wa.active, wa.grid_start,
                                       wa.grid_items, np.asarray(x, dtype=np.float64),
                                       float(radius), float(skin), *buf)
            if n >= 0:
                break
            cap *= 4
        ow, ot, of, od, on, op = buf
        return [dict(wall=int(ow[a]), name=self.entries[ow[a]].name, triangle=int(ot[a]),
                     feature=int(of[a]), delta=float(od[a]), normal=on[a].copy(), point=op[a].copy())
                for a in range(n)]

    def clearance(self, x, radius) -> np.ndarray:
        """(n,) smallest distance-minus-radius of each sphere to the active walls [m]
        (negative = overlapping or behind a wall; capped at +radius for far-away meshes)."""
        x = np.ascontiguousarray(np.atleast_2d(x), dtype=np.float64)
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (x.shape[0],)).copy()
        out = np.empty(x.shape[0])
        wa = self.arrays()
        min_clearance(wa.kind, wa.params, wa.tri, wa.active, wa.grid_start, wa.grid_items, x, r, out)
        return out

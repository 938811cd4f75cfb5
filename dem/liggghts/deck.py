"""A hopper case as a LIGGGHTS 3.8 deck: the same geometry, material, contact law and time step
as the project's DEM (``dem.hopper``), written as commented input scripts plus STL walls and a
``run.sh`` that runs them serially or under MPI (docs/liggghts.md).

Files: ``in.hopper`` (step counts and the processors grid as ``index`` variables, then
``include in.fill``, ``clear``, ``include in.discharge``), ``in.fill``, ``in.discharge``,
``walls_fill.stl``, ``walls.stl``, ``plug.stl``, ``run.sh``, ``deck.json``, ``post/``.
What the decks do (SI units throughout, ``units si``):

1. box: ``dem.hopper.dem_hopper``'s domain (x, y from the bin with a 2 d margin, z from
   ``outlet_z`` to the top of the pour); the plane hopper's slab is periodic in y;
2. walls: the geometry's own triangulated wall surface (``geometry.wall_surface``, the surface
   ``dem.hopper``'s ``walls="mesh"`` uses) continued up to the top of the box, as an STL mesh
   wall (``fix mesh/surface`` + ``fix wall/gran``), so that every wall contact is reported by
   ``compute wall/gran/local``; the plug is a second, flat STL mesh closing the outlet at z = 0
   (a fan on the wall's own rim vertices, or the rectangle |x| < W/2 of the slab);
3. material and contact law: atom type 1 the grains, type 2 the walls; Young's modulus and
   Poisson ratio per type, restitution, friction (and rolling friction for ``cdt``) per type
   pair from ``dem.params.pair_table`` (the project's mixing rules and pair overrides);
   ``pair_style gran model hertz tangential history`` is the project's ``hertz_mindlin``;
4. time step: the project's rule (`project_time_step`), checked with
   ``SimulationParams.check_time_step``;
5. ``in.fill``: ``fix insert/pack`` of ``n_particles`` grains at random in the bin above the
   transition (``fill_fraction`` solid fraction), once; settling with the plug closed; the box
   shrunk to the bed (``change_box``); ``post/settled.dump`` and ``post/settled.restart``;
6. ``in.discharge``: the restart read back with the walls but without the plug (LIGGGHTS takes
   one mesh wall fix, and ``compute wall/gran/local`` must exist before the first run and then
   blocks ``unfix`` of its wall, so the outlet opens by leaving the plug out of this deck);
   grains whose centre falls below ``outlet_z`` leave the box through its fixed floor and are
   deleted (``thermo_modify lost ignore``) - mode ``remove`` - or, mode ``recycle``, the run goes
   in chunks and after each the lost grains are re-inserted at random in a slab above the bed
   (``fix insert/pack ... particles_in_region``);
7. output (``post/``): ``discharge.txt`` (time, cumulative discharged mass and count, grains in
   the box and above the outlet plane, every ``nrecord`` steps), ``atoms.dump``, ``pairs.dump``
   and ``walls.dump`` (``dump custom`` / ``dump local`` of ``compute pair/gran/local`` and
   ``wall/gran/local`` with ``pos vel id force``, every ``ndump`` steps of the averaging window)
   in the format ``dem.averaging.liggghts.read_liggghts`` reads, ``final.restart``.

Step counts are ``index`` variables, so ``-var nsettle 200 -var nbefore 100`` on the command
line shortens a run without editing the decks.

Length: about 640 lines in one module on purpose: the options, the three deck files and the run
script are written by one function whose blocks share the box, the step counts and the material
table; split apart, each part would need all of them passed in again.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dem.hopper import OUTLET_DEPTH, column_height, dem_hopper, hopper_capacity
from dem.params import (CONTACT_MODELS, PC_BETA, PC_MU, PC_MU_R, ROLLING_MODELS, Material, PairProperties,
                        SimulationParams, pair_table)
from hopperfem.constants import STANDARD_GRAVITY

#: The deck's input file, run script and parameter record inside the export folder.
DECK_NAME = "in.hopper"
FILL_DECK = "in.fill"
DISCHARGE_DECK = "in.discharge"
RUN_SCRIPT = "run.sh"
DECK_JSON = "deck.json"
WALL_STL = "walls.stl"
FILL_WALL_STL = "walls_fill.stl"
PLUG_STL = "plug.stl"
POST = "post"
#: Output files in ``post/`` (names the reader looks for).
DISCHARGE_FILE = "discharge.txt"
SETTLED_DUMP = "settled.dump"
ATOMS_DUMP = "atoms.dump"
PAIRS_DUMP = "pairs.dump"
WALLS_DUMP = "walls.dump"
#: Header of discharge.txt: the discharge record (3 columns) and the light series of dem.hopper.
RECORD_TITLE = "# time [s], cumulative discharged mass [kg], count, n_particles, n_above_outlet"
#: Keywords of both local computes (the reader's defaults; values written in LIGGGHTS' order).
LOCAL_KEYWORDS = ("pos", "vel", "id", "force")
LOCAL_COLUMNS = 18  # pos 6 + vel 6 + id 3 + force 3

#: Rolling models LIGGGHTS 3.8 runs as the project does (dem.params.ROLLING_MODELS key -> keyword).
LIGGGHTS_ROLLING = {"off": "off", "cdt": "cdt"}
#: Atom types: grains and walls.
GRAIN_TYPE, WALL_TYPE = 1, 2
#: Smallest subdomain width of a processors grid [diameters]: twice the ghost cutoff (d + skin).
MIN_SUBDOMAIN = 4.0
#: Discharge modes (as dem.params.Discharge).
MODES = ("remove", "recycle")

_DEFAULT_RAYLEIGH_FRACTION = {f.name: f.default for f in dataclasses.fields(SimulationParams)}["rayleigh_fraction"]


def project_time_step(material: Material, radius: float, rayleigh_fraction: float = _DEFAULT_RAYLEIGH_FRACTION) -> float:
    """The project's DEM time step for grains of ``radius`` [m]: just below ``rayleigh_fraction``
    x ``material.rayleigh_time(radius)`` [s] (the bound ``SimulationParams.check_time_step``
    enforces), as the hopper comparison sets it."""
    dt = 0.999 * rayleigh_fraction * material.rayleigh_time(radius)
    SimulationParams(dt=dt, rayleigh_fraction=rayleigh_fraction).check_time_step(
        [material], np.array([radius]), np.array([0]))
    return dt


def processor_grid(n_procs: int, box_lo, box_hi, min_size: float = 0.0, load_points=None) -> tuple[int, int, int]:
    """``processors`` grid (px, py, pz) for ``n_procs`` MPI processes on the box [box_lo, box_hi]
    [m], which LIGGGHTS 3.8 splits uniformly (it has no ``balance`` command).

    Candidates: the factorisations whose subdomains are at least ``min_size`` [m] wide along every
    split axis (a slab a few grains deep is not split). With ``load_points`` (m, 3) [m], samples
    of where the grains are, the grid with the smallest busiest subdomain (most points) wins;
    ties, and every choice without points, go to the smallest subdomain surface (the
    communication volume, the rule LAMMPS applies). ValueError if no grid fits."""
    n = int(n_procs) if not isinstance(n_procs, bool) and float(n_procs).is_integer() else 0
    if n < 1:
        raise ValueError(f"n_procs = {n_procs!r} must be an integer >= 1")
    lo, hi = np.asarray(box_lo, dtype=float), np.asarray(box_hi, dtype=float)
    L = hi - lo
    if L.shape != (3,) or not np.all(L > 0):
        raise ValueError(f"box_lo = {tuple(lo)}, box_hi = {tuple(hi)} must be 3D with hi > lo")
    pts = None if load_points is None else np.asarray(load_points, dtype=float).reshape(-1, 3)
    best, best_key = None, None
    for px in range(1, n + 1):
        if n % px:
            continue
        for py in range(1, n // px + 1):
            if (n // px) % py:
                continue
            grid = np.array([px, py, n // px // py])
            if np.any((grid > 1) & (L / grid < min_size)):
                continue
            s = L / grid
            area = s[0] * s[1] + s[1] * s[2] + s[0] * s[2]
            load = 0.0
            if pts is not None and len(pts):
                cell = np.clip(((pts - lo) / s).astype(int), 0, grid - 1)
                flat = (cell[:, 0] * grid[1] + cell[:, 1]) * grid[2] + cell[:, 2]
                load = float(np.bincount(flat, minlength=n).max()) / len(pts)
            key = (round(load, 3), area)
            if best is None or key < best_key:
                best, best_key = tuple(int(g) for g in grid), key
    if best is None:
        raise ValueError(f"n_procs = {n} cannot be split over the box {tuple(L.tolist())} m into subdomains "
                         f"at least {min_size:g} m wide; use fewer processes")
    return best


def bed_points(geometry, box_lo, box_hi, n: int = 20000, seed: int = 0) -> np.ndarray:
    """``n`` random points of the box inside the hopper up to the top of the bin: where the
    grains of a full hopper are (the load samples of `processor_grid`)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
    kept, total = [], 0
    for _ in range(1000):
        p = lo + rng.random((4 * n, 3)) * (hi - lo)
        h = np.hypot(p[:, 0], p[:, 1]) if geometry.axisymmetric else p[:, 0]
        p = p[geometry.contains(np.column_stack([h, p[:, 2]]))]
        kept.append(p)
        total += len(p)
        if total >= n:
            break
    return np.vstack(kept)[:n]


@dataclass(frozen=True)
class DeckOptions:
    """The DEM run a deck performs (SI units).

    diameter (float) - grain diameter d [m] (monodisperse)
    grain (Material) - the grain material; wall (Material) - the wall material
    pairs (tuple of PairProperties) - per-pair overrides, material 0 = grain, 1 = wall
        (e.g. the particle-wall friction)
    n_particles (int | None) - grains; None = the hopper filled to the top of the bin at solid
        fraction ``bed_fraction`` (`dem.hopper.hopper_capacity`)
    contact_model (str) - ``hertz_mindlin`` (LIGGGHTS ``hertz tangential history``); ``zhu_yu``
        is refused: LIGGGHTS has no such law
    rolling_model (str) - ``off`` or ``cdt`` (rolling_friction of the grain/wall materials)
    rayleigh_fraction (float) - dt / Rayleigh time, the project's rule (`project_time_step`)
    settle_time (float) - [s] with the plug closed, from insertion to opening
    discharge_time (float) - [s] after the plug opens
    window_start (float) - [s] after opening, start of the dumps (the averaging window)
    n_dumps (int) - atom/contact frames in the window
    record_interval (float) - [s] between rows of discharge.txt
    mode (str) - ``remove`` or ``recycle`` (re-insertion above the bed every ``recycle_interval``)
    recycle_interval (float) - [s] between re-insertions
    fill_fraction (float) - solid fraction of the random insertion (< 0.35)
    bed_fraction (float) - solid fraction of the settled bed used to size ``n_particles``
    outlet_depth (float) - [diameters] grains below z = -outlet_depth d have left (outlet_z);
        default `dem.hopper.OUTLET_DEPTH`
    seed (int) - random seed (LIGGGHTS: made a prime > 10000)
    n_around (int | None) - facets around a conical wall (None: pi B / (d/2), at least 48)
    """

    diameter: float = 3e-3
    grain: Material = Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5,
                               friction=0.5)
    wall: Material | None = None
    pairs: tuple = ()
    n_particles: int | None = None
    contact_model: str = "hertz_mindlin"
    rolling_model: str = "off"
    rayleigh_fraction: float = _DEFAULT_RAYLEIGH_FRACTION
    settle_time: float = 0.4
    discharge_time: float = 0.6
    window_start: float = 0.2
    n_dumps: int = 10
    record_interval: float = 2e-3
    mode: str = "remove"
    recycle_interval: float = 0.01
    fill_fraction: float = 0.25
    bed_fraction: float = 0.6
    outlet_depth: float = OUTLET_DEPTH
    seed: int = 1
    n_around: int | None = None

    def __post_init__(self):
        c = "DeckOptions"
        if self.contact_model == "zhu_yu":
            raise ValueError(f"{c}.contact_model = 'zhu_yu' cannot be exported: LIGGGHTS has no zhu_yu "
                             "law (the seed's Table 1); use 'hertz_mindlin', the law LIGGGHTS runs as "
                             "'model hertz tangential history'")
        if self.contact_model not in CONTACT_MODELS:
            raise ValueError(f"{c}.contact_model = {self.contact_model!r} is unknown; choose 'hertz_mindlin'")
        if self.rolling_model not in LIGGGHTS_ROLLING:
            why = "LIGGGHTS has no such rolling law" if self.rolling_model in ("zhu_yu",) else \
                "its LIGGGHTS form is not matched to the project's here" if self.rolling_model in ROLLING_MODELS \
                else "it is unknown"
            raise ValueError(f"{c}.rolling_model = {self.rolling_model!r} cannot be exported ({why}); "
                             f"choose one of {sorted(LIGGGHTS_ROLLING)}")
        if self.mode not in MODES:
            raise ValueError(f"{c}.mode = {self.mode!r} is unknown; choose one of {MODES}")
        for name in ("diameter", "settle_time", "discharge_time", "record_interval", "recycle_interval",
                     "outlet_depth"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{c}.{name} = {v!r} is outside the allowed range (0, inf)")
        if not (0 <= self.window_start < self.discharge_time):
            raise ValueError(f"{c}.window_start = {self.window_start!r} s is outside [0, discharge_time = "
                             f"{self.discharge_time}) s")
        if not (isinstance(self.n_dumps, int) and self.n_dumps >= 1):
            raise ValueError(f"{c}.n_dumps = {self.n_dumps!r} must be an integer >= 1")
        if not (0 < self.fill_fraction <= 0.35):
            raise ValueError(f"{c}.fill_fraction = {self.fill_fraction!r} is outside (0, 0.35]")
        if not (0 < self.bed_fraction < 0.74):
            raise ValueError(f"{c}.bed_fraction = {self.bed_fraction!r} is outside (0, 0.74)")
        if self.n_particles is not None and not (isinstance(self.n_particles, int) and self.n_particles >= 1):
            raise ValueError(f"{c}.n_particles = {self.n_particles!r} must be an integer >= 1 or None")
        if self.outlet_depth < 0.5:
            raise ValueError(f"{c}.outlet_depth = {self.outlet_depth!r} is below 0.5 (diameters)")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"{c}.seed = {self.seed!r} must be an integer >= 0")

    @property
    def materials(self) -> list[Material]:
        return [self.grain, self.wall if self.wall is not None else self.grain]

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["wall"] = dataclasses.asdict(self.materials[1])
        return d


@dataclass
class Deck:
    """An exported deck: the folder and what it was made with."""

    directory: Path
    n_particles: int
    dt: float
    processors: tuple
    steps: dict
    parameters: dict = field(repr=False, default_factory=dict)

    @property
    def input(self) -> Path:
        return self.directory / DECK_NAME


def _prime_at_least(n: int) -> int:
    def is_prime(k):
        if k < 2 or k % 2 == 0:
            return k == 2
        return all(k % p for p in range(3, int(k**0.5) + 1, 2))
    while not is_prime(n):
        n += 1
    return n


def _stl(path: Path, points: np.ndarray, triangles: np.ndarray, name: str) -> Path:
    """ASCII STL (LIGGGHTS 3.8 reads ASCII); normals from the vertex order."""
    p = points[triangles]
    nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    facet = ("  facet normal %.9e %.9e %.9e\n    outer loop\n" + "      vertex %.12e %.12e %.12e\n" * 3
             + "    endloop\n  endfacet\n")
    rows = np.column_stack([nrm, p.reshape(len(p), 9)])
    path.write_text(f"solid {name}\n" + "".join(facet % tuple(r) for r in rows.tolist()) + f"endsolid {name}\n")
    return path


def _plug_surface(geometry, n_around: int | None):
    """The outlet closure at z = 0: a triangle fan on the wall's rim vertices (conical) or the
    rectangle |x| < W/2, 0 < y < depth (plane)."""
    a = 0.5 * geometry.outlet_size
    if geometry.axisymmetric:
        theta = 2.0 * np.pi * np.arange(n_around) / n_around  # the vertices of wall_surface's rim
        rim = np.column_stack([a * np.cos(theta), a * np.sin(theta), np.zeros(n_around)])
        points = np.vstack([[0.0, 0.0, 0.0], rim])
        k = np.arange(n_around)
        tris = np.column_stack([np.zeros(n_around, int), 1 + k, 1 + (k + 1) % n_around])
        return points, tris
    D = float(geometry.depth)
    points = np.array([[-a, 0, 0], [a, 0, 0], [a, D, 0], [-a, D, 0]], dtype=float)
    return points, np.array([[0, 1, 2], [0, 2, 3]])


def _fmt(v: float) -> str:
    return f"{v:.10g}"


def write_deck(geometry, out_dir, options: DeckOptions = DeckOptions(), n_procs: int = 1,
               processors: tuple | None = None, case_name: str = "case", case_parameters: dict | None = None) -> Deck:
    """Write the LIGGGHTS deck of ``geometry`` (a `hopperfem.geometry` WedgeHopper or
    ConicalHopper) into ``out_dir``: ``in.hopper``, ``walls.stl``, ``plug.stl``, ``run.sh``,
    ``deck.json`` and an empty ``post/``. ``processors`` (px, py, pz) fixes the MPI grid the
    deck names; None = `processor_grid` of ``n_procs``. Returns a `Deck`."""
    o = options
    d, r = float(o.diameter), 0.5 * float(o.diameter)
    if not geometry.outlet_size > d:
        raise ValueError(f"diameter = {d} m does not pass the outlet (outlet size {geometry.outlet_size} m)")
    n = o.n_particles if o.n_particles is not None else hopper_capacity(geometry, d, o.bed_fraction)
    materials = o.materials
    table = pair_table(materials, o.pairs)
    dt = project_time_step(o.grain, r, o.rayleigh_fraction)
    zt, B = geometry.transition_height, geometry.bin_size
    section = math.pi * B**2 / 4 if geometry.axisymmetric else B * float(geometry.depth)
    v_p = math.pi / 6 * d**3
    # pour: n grains at fill_fraction in the bin above the transition (2 d clear of it)
    z_ins0 = zt + 2 * d
    z_ins1 = z_ins0 + n * v_p / (o.fill_fraction * (section if geometry.axisymmetric else
                                                     (B - d) * float(geometry.depth))) + 2 * d
    top = max(z_ins1, geometry.top_height) + 12 * d
    # discharge box top: the settled bed (sized at a loose 0.5 solid fraction) + 14 d of room for
    # the recycling slab; the fill deck shrinks the box to it before the restart, so that the
    # processes split the bed, not the empty pour height
    top_dis = min(top, column_height(geometry, n, d, 0.5) + 14 * d)
    outlet_z = -o.outlet_depth * d
    hop = dem_hopper(geometry, d, walls="analytic", headroom=top - geometry.top_height, outlet_z=outlet_z)
    lo, hi = np.array(hop.box_lo), np.array(hop.box_hi)
    lo[2] = outlet_z  # the box floor is the outlet criterion: a centre below it is lost (deleted)
    periodic = tuple(bool(p) for p in hop.periodic)
    # the processes split the discharge box (the fill deck shrinks the box to it) where the bed is
    dis_hi = hi.copy()
    dis_hi[2] = top_dis
    min_size = MIN_SUBDOMAIN * d
    load = bed_points(geometry, lo, dis_hi)
    if processors is None:
        processors = processor_grid(n_procs, lo, dis_hi, min_size, load)
    else:
        processors = tuple(int(p) for p in processors)
        if len(processors) != 3 or min(processors) < 1:
            raise ValueError(f"processors = {processors!r} must be three integers >= 1")
    out = Path(out_dir)
    (out / POST).mkdir(parents=True, exist_ok=True)

    # walls: the geometry's surface, its bin continued to the box top; n_around shared with the plug
    n_around = None
    if geometry.axisymmetric:
        n_around = o.n_around if o.n_around is not None else max(48, math.ceil(math.pi * B / r))
    for name, z_top in ((FILL_WALL_STL, hi[2]), (WALL_STL, top_dis)):
        tall = dataclasses.replace(geometry, bin_height=geometry.bin_height + (z_top - d - geometry.top_height))
        surf = tall.wall_surface(size=d, n_around=n_around) if geometry.axisymmetric else tall.wall_surface(size=d)
        _stl(out / name, np.asarray(surf.points, float), np.asarray(surf.cells[0].data), "walls")
    _stl(out / PLUG_STL, *_plug_surface(geometry, n_around), "plug")

    def steps(t):
        return max(1, int(round(t / dt)))

    n_settle = steps(o.settle_time)
    n_before = steps(o.window_start)
    n_window = steps(o.discharge_time) - n_before
    dump_every = max(1, n_window // o.n_dumps)
    n_window = dump_every * o.n_dumps
    record_every = steps(o.record_interval)
    recycle_every = steps(o.recycle_interval)
    seeds = [_prime_at_least(10007 + 7919 * o.seed + 1000 * k) for k in range(4)]
    rolling = LIGGGHTS_ROLLING[o.rolling_model]
    model = f"model hertz tangential history rolling_friction {rolling}"

    def mat_row(col):  # per type pair, row-major (type 1 = grain = material 0)
        return " ".join(_fmt(table[i, j, col]) for i in range(2) for j in range(2))

    def restitution(beta):  # invert beta = ln e / sqrt(ln^2 e + pi^2)
        return 1.0 if beta == 0 else math.exp(beta * math.pi / math.sqrt(1.0 - beta * beta))

    e_pairs = " ".join(_fmt(restitution(table[i, j, PC_BETA])) for i in range(2) for j in range(2))
    gm, wm = materials
    bflags = " ".join("p" if p else "f" for p in periodic)
    a, b = 0.5 * geometry.outlet_size, 0.5 * B
    if geometry.axisymmetric:
        ins_region = (f"region  insreg cylinder z 0 0 {_fmt(b - 0.5 * d)} {_fmt(z_ins0)} {_fmt(z_ins1)} units box")
        rec_region = (f"region  recreg cylinder z 0 0 {_fmt(b - 1.5 * d)} ${{zrec0}} ${{zrec1}} units box")
    else:
        D = float(geometry.depth)
        ins_region = (f"region  insreg block {_fmt(-b + 0.5 * d)} {_fmt(b - 0.5 * d)} 0 {_fmt(D)} "
                      f"{_fmt(z_ins0)} {_fmt(z_ins1)} units box")
        rec_region = (f"region  recreg block {_fmt(-b + 1.5 * d)} {_fmt(b - 1.5 * d)} 0 {_fmt(D)} "
                      f"${{zrec0}} ${{zrec1}} units box")
    px, py, pz = processors
    head, fill, dis = [], [], []

    h = head.append
    h(f"# LIGGGHTS 3.8 deck of hopper case '{case_name}', written by dem.liggghts.deck (hopperfem).")
    h("# Units SI (m, kg, s, N, Pa). z up, outlet plane at z = 0; atom type 1 = grains, 2 = walls.")
    h(f"# {n} grains of d = {_fmt(d)} m; dt = {_fmt(dt)} s = {_fmt(o.rayleigh_fraction * 0.999)} x Rayleigh time")
    h("# of the grains (the project's DEM time-step rule, dem.liggghts.deck.project_time_step).")
    h(f"# {DECK_NAME} runs {FILL_DECK} (insert, settle, write post/settled.restart), then {DISCHARGE_DECK}")
    h("# (read the restart, open the outlet, discharge, dumps). Run: ./run.sh [NP] [-var NAME VALUE ...]")
    h("")
    h("# ---- step counts and the processors grid (override with -var NAME VALUE) ----")
    h(f"variable nsettle    index {n_settle}      # settling steps, plug closed ({_fmt(o.settle_time)} s)")
    h(f"variable nbefore    index {n_before}      # discharge steps before the dumps ({_fmt(o.window_start)} s)")
    h(f"variable ndump      index {dump_every}      # steps between dumps in the window")
    h(f"variable nframes    index {o.n_dumps}      # frames in the window")
    h(f"variable nrecord    index {record_every}      # steps between rows of post/{DISCHARGE_FILE}")
    h(f"variable nrecycle   index {recycle_every}      # steps between re-insertions (recycle mode)")
    h("variable ncheck     index 1000      # steps between LIGGGHTS' time-step checks")
    h(f"variable px index {px}")
    h(f"variable py index {py}")
    h(f"variable pz index {pz}")
    h(f"include {FILL_DECK}")
    h("clear")
    h(f"include {DISCHARGE_DECK}")

    def settings(w, restart: bool):
        w("# ---- domain: the box of dem.hopper; its floor is the outlet criterion z = outlet_z ----")
        w("atom_style      granular")
        w("atom_modify     map array")
        w(f"boundary        {bflags}")
        w("newton          off")
        w("communicate     single vel yes")
        w("units           si")
        w("processors      ${px} ${py} ${pz}")
        if restart:
            w(f"read_restart    {POST}/settled.restart")
        else:
            w(f"region          domain block {' '.join(_fmt(v) for k in range(3) for v in (lo[k], hi[k]))} units box")
            w("create_box      2 domain")
        w(f"neighbor        {_fmt(r)} bin          # skin d/2 [m]")
        w("neigh_modify    delay 0")
        w(f"variable dt equal {_fmt(dt)}")
        w("")
        w("# ---- material: E [Pa], nu per type; e, mu (, mu_r) per type pair from dem.params.pair_table ----")
        w(f"fix  m1 all property/global youngsModulus peratomtype {_fmt(gm.youngs_modulus)} {_fmt(wm.youngs_modulus)}")
        w(f"fix  m2 all property/global poissonsRatio peratomtype {_fmt(gm.poisson_ratio)} {_fmt(wm.poisson_ratio)}")
        w(f"fix  m3 all property/global coefficientRestitution peratomtypepair 2 {e_pairs}")
        w(f"fix  m4 all property/global coefficientFriction peratomtypepair 2 {mat_row(PC_MU)}")
        if rolling != "off":
            w(f"fix  m5 all property/global coefficientRollingFriction peratomtypepair 2 {mat_row(PC_MU_R)}")
        w("")
        w("# ---- contact law: hertz + history tangential = the project's hertz_mindlin ----")
        w(f"pair_style      gran {model}")
        w("pair_coeff      * *")
        w("timestep        ${dt}")
        w(f"fix  gravi all gravity {_fmt(STANDARD_GRAVITY)} vector 0.0 0.0 -1.0  # SimulationParams default")
        w("")
        if restart:
            w("# ---- walls: the geometry's wall surface (STL); the outlet is open ----")
            w(f"fix  wallmesh all mesh/surface file {WALL_STL} type {WALL_TYPE} curvature 1e-5")
            w(f"fix  walls all wall/gran {model} mesh n_meshes 1 meshes wallmesh")
        else:
            w("# ---- walls: the geometry's wall surface (STL) and the plug closing the outlet (STL) ----")
            w(f"fix  wallmesh all mesh/surface file {FILL_WALL_STL} type {WALL_TYPE} curvature 1e-5")
            w(f"fix  plugmesh all mesh/surface file {PLUG_STL} type {WALL_TYPE} curvature 1e-5")
            w(f"fix  walls all wall/gran {model} mesh n_meshes 2 meshes wallmesh plugmesh")
        w("")
        w("# ---- the grains: one sphere template (used by the insertion) ----")
        w(f"fix  pts1 all particletemplate/sphere {seeds[0]} atom_type {GRAIN_TYPE} density constant "
          f"{_fmt(gm.density)} radius constant {_fmt(r)}")
        w(f"fix  pdd1 all particledistribution/discrete {seeds[1]} 1 pts1 1.0")
        w("fix  integr all nve/sphere")
        w(f"fix  ts all check/timestep/gran ${{ncheck}} {_fmt(o.rayleigh_fraction)} 0.2    "
          "# LIGGGHTS' check: dt / Rayleigh time, dt / Hertz time (thermo f_ts[1], f_ts[2])")
        w("compute  rke all erotate/sphere")
        w("variable t     equal step*${dt}")
        w("variable mtot  equal mass(all)")
        w("variable zmax  equal bound(all,zmax)")
        w("thermo_style custom step atoms ke c_rke f_ts[1] f_ts[2] v_zmax cpu")
        w("thermo       1000")
        w("thermo_modify lost ignore norm no flush yes   # grains leaving through the floor are deleted")
        w("")

    w = fill.append
    w(f"# {FILL_DECK}: fill and settle ({DECK_NAME} sets the variables). Units SI.")
    settings(w, restart=False)
    w("# ---- insertion: n grains at random in the bin above the transition, once ----")
    w(ins_region)
    w(f"fix  ins all insert/pack seed {seeds[2]} distributiontemplate pdd1 maxattempt 1000 insert_every once &")
    w(f"     overlapcheck yes all_in yes vel constant 0. 0. 0. region insreg particles_in_region {n}")
    w("")
    w("# ---- fill and settle with the plug closed ----")
    w("run 1")
    w("unfix ins")
    w("run ${nsettle}")
    w(f"write_dump all custom {POST}/{SETTLED_DUMP} id type x y z vx vy vz omegax omegay omegaz radius mass")
    w("")
    w(f"# ---- the discharge box: the pour height is no longer needed (grains above z = {_fmt(top_dis)} m")
    w("# would be lost here: the bed is sized at solid fraction 0.5)")
    w("unfix walls")
    w("unfix wallmesh")
    w("unfix plugmesh")
    w(f"change_box all z final {_fmt(lo[2])} {_fmt(top_dis)} units box")
    w(f"write_restart {POST}/settled.restart")

    w = dis.append
    w(f"# {DISCHARGE_DECK}: discharge from the settled bed ({DECK_NAME} sets the variables). Units SI.")
    settings(w, restart=True)
    w("# contact data for the contact stress (dem.averaging.liggghts.read_liggghts); LIGGGHTS wants")
    w("# these computes defined before the first run")
    w("compute  cpp all pair/gran/local pos vel id force")
    w("compute  cpw all wall/gran/local pos vel id force")
    w("")
    w("# ---- discharge record: time [s], cumulative discharged mass [kg] and count ----")
    w("variable n0 equal atoms")
    w("variable N0 equal ${n0}")
    w("variable M0 equal ${mtot}")
    w("variable nrec equal 0           # grains re-inserted so far (recycle mode)")
    w("variable ndis equal v_nrec+v_N0-atoms")
    w("variable mdis equal v_nrec*" + _fmt(gm.density * v_p) + "+v_M0-v_mtot")
    w("region above block INF INF INF INF 0 INF units box   # centres above the outlet plane")
    w("variable nabove equal count(all,above)")
    w(f'fix  rec all print ${{nrecord}} "${{t}} ${{mdis}} ${{ndis}} ${{n0}} ${{nabove}}" file {POST}/{DISCHARGE_FILE} &')
    w(f'     screen no title "{RECORD_TITLE}"')
    cols = " ".join(f"c_cpp[{k}]" for k in range(1, LOCAL_COLUMNS + 1))
    wcols = " ".join(f"c_cpw[{k}]" for k in range(1, LOCAL_COLUMNS + 1))
    mode_loop = o.mode == "recycle"
    if mode_loop:
        w("")
        w("# recycle: every nrecycle steps the grains lost through the floor are re-inserted at random")
        w("# in a slab over the bin section from 2 d above the settled bed top (fixed, as dem.params.Discharge")
        w("# fixes its drop height), 8 d thick")
        w("variable zrec0 equal ${zmax}+" + _fmt(2 * d))
        w(f"variable zrec1 equal ${{zrec0}}+{_fmt(8 * d)}   # inside the box: its top is 12 d above the pour")
    w("")
    w("# ---- discharge before the averaging window (the outlet is open: no plug in this deck) ----")
    if mode_loop:
        _recycle_loop(w, "pre", "${nbefore}", rec_region, seeds[3], d)
    else:
        w("run ${nbefore}")
    w("")
    w("# ---- the averaging window: atom, pair and wall dumps every ndump steps ----")
    w(f"dump d_atoms all custom ${{ndump}} {POST}/{ATOMS_DUMP} id type x y z vx vy vz omegax omegay omegaz radius mass")
    w(f"dump d_pairs all local ${{ndump}} {POST}/{PAIRS_DUMP} {cols}")
    w(f"dump d_walls all local ${{ndump}} {POST}/{WALLS_DUMP} {wcols}")
    w("variable nwindow equal ${ndump}*${nframes}")
    if mode_loop:
        _recycle_loop(w, "win", "${nwindow}", rec_region, seeds[3], d)
    else:
        w("run ${nwindow}")
    w("undump d_atoms")
    w("undump d_pairs")
    w("undump d_walls")
    w(f"write_restart {POST}/final.restart")
    for name, lines in ((DECK_NAME, head), (FILL_DECK, fill), (DISCHARGE_DECK, dis)):
        (out / name).write_text("\n".join(lines) + "\n")

    step_counts = {"settle": n_settle, "before_window": n_before, "dump_every": dump_every, "n_dumps": o.n_dumps,
                   "window": n_window, "record_every": record_every, "recycle_every": recycle_every}
    _write_run_script(out, processors, (lo, dis_hi, min_size, load))
    params = {"case": case_name, "case_parameters": case_parameters, "options": o.to_dict(), "n_particles": n,
              "dt": dt, "rayleigh_time": o.grain.rayleigh_time(r), "grain_density": gm.density, "steps": step_counts,
              "box_lo": lo.tolist(), "box_hi": hi.tolist(), "discharge_box_top": top_dis, "periodic": list(periodic), "outlet_z": outlet_z,
              "processors": list(processors), "n_procs": int(np.prod(processors)),
              "geometry": {"kind": "conical" if geometry.axisymmetric else "wedge", **dataclasses.asdict(geometry)},
              "insertion_region_z": [z_ins0, z_ins1], "n_around": n_around,
              "local_keywords": list(LOCAL_KEYWORDS), "files": {"discharge": DISCHARGE_FILE, "settled": SETTLED_DUMP,
                                                                 "atoms": ATOMS_DUMP, "pairs": PAIRS_DUMP,
                                                                 "walls": WALLS_DUMP}}
    (out / DECK_JSON).write_text(json.dumps(params, indent=1, default=float) + "\n")
    return Deck(out, n, dt, tuple(processors), step_counts, params)


def _recycle_loop(w, tag, total, rec_region, seed, d):
    """Run ``total`` steps in chunks of nrecycle, re-inserting the lost grains after each."""
    w(f"variable nchunks_{tag} equal ceil({total}/${{nrecycle}})")
    w(f"variable k_{tag} loop ${{nchunks_{tag}}}")
    w(f"label chunk_{tag}")
    w("run ${nrecycle} post no   # (a full set-up: the insertion changed the atoms)")
    w("variable nm equal ${N0}-${n0}   # grains lost through the floor since the last re-insertion")
    w(f'if "${{nm}} > 0" then &')
    w(f'   "{rec_region}" &')
    w(f'   "fix rins all insert/pack seed {seed} distributiontemplate pdd1 maxattempt 1000 insert_every once '
      f'overlapcheck yes all_in yes vel constant 0. 0. -0.5 region recreg particles_in_region ${{nm}}" &')
    w('   "run 1 post no" &')
    w('   "unfix rins" &')
    w('   "region recreg delete" &')
    w('   "variable nrec equal ${nrec}+${n0}-${N0}+${nm}"   # + the grains inserted (may be < nm if no room)')
    w(f"next k_{tag}")
    w(f"jump SELF chunk_{tag}")


def _write_run_script(out: Path, processors, grid_args):
    """run.sh [NP]: serial without argument, ``mpirun -np NP`` otherwise, with a processors grid
    for NP (precomputed for the counts that fit; LIGGGHTS chooses for others)."""
    n_export = int(np.prod(processors))
    cases = []
    for k in sorted({1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 128, 256, n_export}):
        try:
            g = tuple(processors) if k == n_export else processor_grid(k, *grid_args)
        except ValueError:
            continue
        cases.append(f"  {k}) GRID=\"{g[0]} {g[1]} {g[2]}\" ;;")
    text = f"""#!/bin/sh
# Run the deck: ./run.sh [NP] [extra liggghts arguments, e.g. -var nsettle 200]
#   NP = 1 (default): serial; NP > 1: mpirun -np NP with a processors grid px py pz for NP.
# Output in post/ (discharge.txt, settled.dump, atoms/pairs/walls.dump, restarts), log in log.liggghts.
set -ef   # -f: no globbing (the grid may be "* * *")
cd "$(dirname "$0")"
NP=${{1:-1}}
[ $# -gt 0 ] && shift
LIGGGHTS=${{LIGGGHTS:-liggghts}}
case "$NP" in
{chr(10).join(cases)}
  *) GRID="* * *" ;;   # LIGGGHTS chooses
esac
set -- -in {DECK_NAME} -log log.liggghts -var px $(echo $GRID | cut -d' ' -f1) \\
       -var py $(echo $GRID | cut -d' ' -f2) -var pz $(echo $GRID | cut -d' ' -f3) "$@"
mkdir -p {POST}
if [ "$NP" = 1 ]; then
  exec "$LIGGGHTS" "$@"
else
  exec ${{MPIRUN:-mpirun}} -np "$NP" "$LIGGGHTS" "$@"
fi
"""
    path = out / RUN_SCRIPT
    path.write_text(text)
    os.chmod(path, 0o755)
    return path

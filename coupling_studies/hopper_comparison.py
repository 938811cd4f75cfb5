"""DEM against FEM on the same hopper: the main job behind ``hopperfem compare``.

Pipeline (each stage a function, all driven by :func:`run_comparison`):

1. the case (``hopperfem.cases``): one geometry for both methods;
2. DEM hopper (:func:`run_dem_hopper`): fill, open, discharge with recycling to the top until
   steady, then a window of snapshots with per-contact data. Cached on disk by its parameters
   (:mod:`coupling_studies.cache`);
3. μ(I) constants: an inclined-layer DEM calibration (:mod:`coupling_studies.calibration`) or
   DESIGN.md's glass-bead values (``calibration="design"``);
4. mapping (:mod:`coupling_studies.mapping`): bulk density from the solid fraction of the
   flowing DEM bed, grain size, μ(I), wall friction measured at the DEM wall;
5. FEM (``hopperfem.flow.solve_steady``) on the same geometry, its top at the DEM free surface;
6. the DEM snapshots coarse-grained (``dem.averaging``) onto the FEM mesh vertices, both fields
   compared there (:mod:`coupling_studies.compare`): discharge rate (DEM, FEM, Beverloo),
   velocity (relative L2 over the flowing region), profiles across the outlet and at two
   heights, wall normal and shear stress along the wall (DEM, FEM, Walker/Motzkus + Janssen),
   stagnant zones, μ(I) measured in the DEM hopper against the law the FEM assumed;
7. the report folder (:mod:`coupling_studies.report`).

Plane wedge hopper: a DEM slab periodic in depth y against plane-strain FEM (rates per unit
depth). Conical hopper: 3D DEM against axisymmetric FEM.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from coupling_studies import compare
from coupling_studies.mapping import GLASS_BEADS, DemMaterial, MuIConstants, continuum_parameters

G = 9.81

#: Targets of the issue (relative): discharge rate, velocity over the flowing region, wall normal
#: stress over the hopper section.
TARGETS = {"discharge": 0.15, "velocity": 0.20, "wall_normal_stress": 0.25}


def _req(cls, name, value, ok, allowed):
    if not ok:
        raise ValueError(f"{cls}.{name} = {value!r} is outside the allowed range {allowed}")


# ============================================================================ options

@dataclass(frozen=True)
class DemHopperOptions:
    """The DEM side of a comparison (SI units).

    diameter [m], particle_density [kg/m^3], youngs_modulus [Pa], poisson_ratio, restitution,
    friction (particle–particle), wall_friction (particle–wall): the grains (``hertz_mindlin``)
    settle_time [s]: settling after the fill, before the plug opens
    transient_time [s]: discharge with recycling before the averaging window (reach steady state)
    window_time [s]: the averaging window; n_snapshots snapshots in it
    rayleigh_fraction: dt / Rayleigh time;  seed
    n_threads: DEM threads; None = `DEFAULT_DEM_THREADS` (1) on every machine and at any load. The
        thread count sets the order of the force sums, and a granular flow is chaotic: 1 and 2
        threads give different runs (statistically alike for the hopper; the inclined-layer
        calibration at its 20° flow threshold is not, see docs/coupling.md). So the default does
        not depend on the machine's load, and the thread count is part of the cache key.
    geometry_scale: dict of geometry fields to override (quick mode: a smaller hopper)
    kernel_width [diameters]: coarse-graining width (Gaussian, cut at 3 w)
    """

    diameter: float = 3e-3
    particle_density: float = 2500.0
    youngs_modulus: float = 5e6
    poisson_ratio: float = 0.3
    restitution: float = 0.5
    friction: float = 0.5
    wall_friction: float = 0.3
    settle_time: float = 0.25
    max_extra_settle_time: float = 1.0
    transient_time: float = 0.35
    window_time: float = 0.5
    n_snapshots: int = 20
    rayleigh_fraction: float = 0.35
    n_threads: int | None = None
    seed: int = 1
    kernel_width: float = 1.0

    def __post_init__(self):
        c = "DemHopperOptions"
        for name in ("diameter", "particle_density", "youngs_modulus", "window_time", "kernel_width"):
            v = getattr(self, name)
            _req(c, name, v, math.isfinite(v) and v > 0, "(0, inf)")
        for name in ("settle_time", "transient_time", "friction", "wall_friction"):
            v = getattr(self, name)
            _req(c, name, v, math.isfinite(v) and v >= 0, "[0, inf)")
        _req(c, "n_snapshots", self.n_snapshots, int(self.n_snapshots) >= 2, ">= 2")

    def to_dict(self):
        return asdict(self)


@dataclass(frozen=True)
class FemOptions:
    """The FEM side: mesh sizes [m] (None = the case's), solver continuation."""

    mesh_size: float | None = None
    outlet_size: float | None = None
    epsilon_steps: int = 3
    rtol: float = 1e-8

    def to_dict(self):
        return asdict(self)


@dataclass(frozen=True)
class ComparisonOptions:
    """Everything that shapes a comparison run."""

    quick: bool = False
    calibration: str = "shear"
    dem: DemHopperOptions = DemHopperOptions()
    fem: FemOptions = FemOptions()
    calibration_options: object = None  # InclinedLayerOptions (None: its defaults)
    geometry_overrides: dict = field(default_factory=dict)  # {"wedge"|"conical": {field: value}}
    stagnant_fraction: float = 0.1  # stagnant: speed below this fraction of the mass-flow bin speed
    beverloo_C: float | None = None  # None: 0.555 plane (free-fall arch), 0.58 circular
    beverloo_k: float = 1.5
    use_cache: bool = True
    cache_dir: str | None = None
    progress: bool = True

    def __post_init__(self):
        if self.calibration not in ("shear", "design"):
            raise ValueError(f"calibration = {self.calibration!r} is not one of ('shear', 'design')")
        _req("ComparisonOptions", "stagnant_fraction", self.stagnant_fraction, 0 < self.stagnant_fraction < 1, "(0, 1)")

    @classmethod
    def for_mode(cls, quick: bool = False, calibration: str | None = None, seed: int = 1, use_cache: bool = True,
                 cache_dir: str | None = None, progress: bool = True) -> "ComparisonOptions":
        """The standard full run, or the quick smoke test (tiny DEM, coarse mesh)."""
        if quick:
            dem = DemHopperOptions(diameter=3.5e-3, settle_time=0.15, transient_time=0.15, window_time=0.12,
                                   n_snapshots=4, seed=seed)
            return cls(quick=True, calibration=calibration or "design", dem=dem,
                       fem=FemOptions(mesh_size=0.006, outlet_size=0.004, epsilon_steps=2, rtol=1e-6),
                       geometry_overrides={"wedge": {"bin_width": 0.05, "bin_height": 0.02},
                                           "conical": {"bin_diameter": 0.04, "bin_height": 0.015}},
                       use_cache=use_cache, cache_dir=cache_dir, progress=progress)
        return cls(quick=False, calibration=calibration or "shear", dem=DemHopperOptions(seed=seed),
                   use_cache=use_cache, cache_dir=cache_dir, progress=progress)

    def to_dict(self):
        d = {k: getattr(self, k) for k in ("quick", "calibration", "geometry_overrides", "stagnant_fraction",
                                           "beverloo_C", "beverloo_k", "use_cache", "cache_dir")}
        d["dem"] = self.dem.to_dict()
        d["fem"] = self.fem.to_dict()
        co = self.calibration_options
        d["calibration_options"] = co.to_dict() if co is not None else None
        return d


# ============================================================================ geometry helpers

def wall_frames(geometry, points):
    """Arc length s, outward normal and upward tangent of the wall piece nearest each point.

    points (n, 2) (x|r, z). Returns s (n,), n_out (n, 2), t_up (n, 2), distance (n,) [m].
    The plane hopper's left wall is the mirror of the right one (sign of x).
    """
    return geometry.wall_frames(points)


def wall_stations(geometry, spacing: float):
    """Bin edges and centres in arc length along the wall, about ``spacing`` apart [m]."""
    L = geometry.wall_length
    n = max(4, int(round(L / spacing)))
    edges = np.linspace(0.0, L, n + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    pts = _wall_point_at(geometry, centres)
    return edges, centres, pts


def _wall_point_at(geometry, s):
    return geometry.wall_point(s)


# ============================================================================ DEM hopper

#: Version of the DEM hopper set-up in the cache key, raised whenever :func:`build_dem_hopper`
#: changes what a run computes. 1: the geometry's triangulated inclined wall and a bed-top
#: recycling work-around; 2: `dem.hopper`'s analytic walls and the DEM's own recycling;
#: 3: grains below the outlet taken out at the next list rebuild, logged at their crossing time.
DEM_SETUP_VERSION = 3


def dem_hopper_parameters(geometry, o: DemHopperOptions) -> dict:
    """Everything that determines a DEM hopper run (the cache key)."""
    return {"geometry": {"kind": "conical" if geometry.axisymmetric else "wedge", **asdict(geometry)},
            "dem": {**{k: v for k, v in o.to_dict().items() if k != "kernel_width"},
                    "n_threads": dem_threads(o.n_threads)},  # None resolved: the count that ran
            "setup_version": DEM_SETUP_VERSION}


@dataclass
class DemHopperRun:
    """A steady DEM discharge: the snapshots of the averaging window and the discharge record."""

    snapshots: list
    discharge_record: np.ndarray  # (k, 3): time [s], cumulative discharged mass [kg], count
    window: tuple  # (t_start, t_end) [s] of the averaging window
    dt: float
    info: dict


#: DEM threads of a comparison unless asked otherwise: fixed, so that the same command gives the
#: same numbers on an idle and on a busy machine (the partition of the force sums follows
#: n_threads, not the cores available). One: the multi-thread step loop cannot be cached by numba
#: and compiles in every process (~10 s), and the default case's few thousand grains gain less
#: than that from a second thread (wedge30 DEM, shortened run: 10.9 s on 1 thread, 23.7-29.6 s on 2).
DEFAULT_DEM_THREADS = 1


def dem_threads(requested: int | None) -> int:
    """The DEM thread count: ``requested``, or `DEFAULT_DEM_THREADS`."""
    return DEFAULT_DEM_THREADS if requested is None else int(requested)


def _dem_materials(o: DemHopperOptions):
    from dem.params import Material, PairProperties

    grain = Material(youngs_modulus=o.youngs_modulus, poisson_ratio=o.poisson_ratio, density=o.particle_density,
                     restitution=o.restitution, friction=o.friction)
    wall = dataclasses.replace(grain, friction=o.wall_friction)
    return [grain, wall], [PairProperties(0, 1, friction=o.wall_friction)]


def build_dem_hopper(geometry, o: DemHopperOptions):
    """The DEM hopper from the one geometry (`dem.hopper.dem_hopper`) with an overlap-free pour.

    Walls: `dem.hopper`'s analytic walls of the geometry, all of the wall material (the
    particle–wall friction): the inclined hopper wall from the outlet lip (a cone, or two plane
    strips), the bin wall (a cylinder, or the planes x = ±B/2 of a slab periodic in y), which also
    contains the pour above the bin, and the plug closing the outlet at z = 0. Particles falling
    below z = -3 d are recycled by the DEM (`dem.params.Discharge`, mode "recycle") onto the top of
    the bed: dropped at random free spots over the bin section (d clear of the bin wall) at
    the height of the bed top when the first particle left. The number of particles fills the
    hopper to the top of the bin at a solid fraction of 0.6; they are placed at random (solid
    fraction 0.28) in the hopper interior continued above the bin.
    """
    from dem.hopper import dem_hopper
    from dem.insertion import random_packing
    from dem.simulation import Simulation
    from dem.state import ParticleState

    d, r = o.diameter, 0.5 * o.diameter
    B, zt = geometry.bin_size, geometry.transition_height
    materials, pairs = _dem_materials(o)
    v_particle = math.pi / 6 * d**3
    if geometry.axisymmetric:
        volume = geometry.volume
        section = math.pi * B**2 / 4
    else:
        volume = geometry.area * float(geometry.depth)
        section = B * float(geometry.depth)
    n = int(round(0.6 * volume / v_particle))
    fill_fraction = 0.28
    hopper_volume = (volume - section * geometry.bin_height)
    z_pour = zt + max(geometry.bin_height, (n * v_particle / fill_fraction - hopper_volume) / section)
    hop = dem_hopper(geometry, d, walls="analytic", headroom=z_pour + 40 * d - geometry.top_height,
                     material=1, outlet_z=-3 * d)
    x = random_packing(hop.interior(z_pour), np.full(n, r), seed=o.seed, walls=hop.walls,
                       periodic=hop.periodic, period=hop.period)
    dt = 0.999 * o.rayleigh_fraction * materials[0].rayleigh_time(r)
    params = hop.simulation_params(dt, rayleigh_fraction=o.rayleigh_fraction, n_threads=dem_threads(o.n_threads))
    state = ParticleState.monodisperse(x, r, o.particle_density)
    discharge = hop.discharge("recycle", seed=o.seed, wall_clearance=d)
    sim = Simulation(state, materials, params, walls=hop.walls, discharge=discharge, pairs=pairs)
    return sim, {"n_particles": n, "dt": dt, "z_pour": z_pour, "fill_fraction": fill_fraction,
                 "n_threads": params.n_threads}


def _rms_speed(sim) -> float:
    return math.sqrt(2 * sim.kinetic_energy() / max(float(np.sum(sim.state.mass)), 1e-300))


def run_dem_hopper(geometry, o: DemHopperOptions, progress: bool = False):
    """Fill, settle, open, discharge with recycling; return ``(arrays, meta)`` with the snapshots.

    The snapshots of the steady window are flattened into arrays ``s<k>:<field>`` so that the
    run cache can store them (:func:`snapshots_from_arrays` rebuilds them).
    """
    from dem.hopper import PLUG, settle

    t0 = time.perf_counter()
    sim, info = build_dem_hopper(geometry, o)
    dt = info["dt"]
    # settle: at least settle_time, then in chunks until the bed is at rest (rms speed < 2 cm/s)
    sim.run(int(round(o.settle_time / dt)), progress=progress)
    if _rms_speed(sim) >= 0.02:
        settle(sim, o.max_extra_settle_time, rms_speed=0.02, chunk_time=0.05, progress=progress)
    info["settled_rms_speed"] = _rms_speed(sim)
    info["settle_time"] = sim.time
    sim.open_plug(PLUG)
    t_open = sim.time
    sim.run(int(round(o.transient_time / dt)), progress=progress)
    n_window = int(round(o.window_time / dt))
    every = max(1, n_window // o.n_snapshots)
    snaps = []
    t_w0 = sim.time
    sim.run(n_window, progress=progress, callback=lambda s: snaps.append(s.snapshot()), every=every)
    info.update({"t_open": t_open, "n_escaped": int(sim.n_escaped), "n_discharged": int(sim.n_discharged)})
    run = DemHopperRun(snapshots=snaps, discharge_record=sim.discharge_record(), window=(t_w0, sim.time), dt=dt,
                       info=info)
    arrays = {"discharge_record": np.asarray(run.discharge_record, float)}
    for k, snap in enumerate(run.snapshots):
        for name, value in snap.__dict__.items():
            if value is not None:
                arrays[f"s{k}:{name}"] = np.asarray(value)
    meta = {"n_particles": int(run.snapshots[0].n_particles), "n_snapshots": len(run.snapshots),
            "window": [float(run.window[0]), float(run.window[1])], "dt": float(run.dt),
            "seconds": time.perf_counter() - t0, "info": info}
    return arrays, meta


def snapshots_from_arrays(arrays: dict):
    """Rebuild the Snapshot list flattened by :func:`run_dem_hopper`."""
    from dem.snapshot import Snapshot

    by_index: dict[int, dict] = {}
    for key, value in arrays.items():
        if key.startswith("s") and ":" in key:
            k, name = key[1:].split(":", 1)
            by_index.setdefault(int(k), {})[name] = value
    snaps = []
    for k in sorted(by_index):
        d = by_index[k]
        d["time"] = float(d["time"])
        snaps.append(Snapshot(**d))
    return snaps


def free_surface_height(snapshots, geometry, diameter: float) -> float:
    """Mean height [m] of the bed surface in the central half of the bin: per column of width 2d
    the highest particle centre, averaged over columns and snapshots."""
    half = 0.25 * geometry.bin_size
    tops = []
    for s in snapshots:
        x = s.x
        h = np.hypot(x[:, 0], x[:, 1]) if geometry.axisymmetric else x[:, 0]
        sel = np.abs(h) <= half
        if not sel.any():
            continue
        cols = np.floor((h[sel] + half) / (2 * diameter)).astype(int)
        z = x[sel, 2]
        for c in np.unique(cols):
            tops.append(z[cols == c].max())
    if not tops:
        raise ValueError("free_surface_height: no particles in the central part of the bin")
    return float(np.mean(tops))


def dem_discharge_rate(record: np.ndarray, window, per_depth: float | None):
    """Mass rate [kg/s] (or per unit depth [kg/(s m)] when ``per_depth``) as the slope of the
    cumulative discharged mass over the window, with the batch-means error of 4 sub-windows."""
    rec = np.asarray(record, float).reshape(-1, 3)
    t, m = rec[:, 0], rec[:, 1]
    sel = (t >= window[0]) & (t <= window[1])
    scale = 1.0 / per_depth if per_depth else 1.0
    if sel.sum() < 3:
        return float("nan"), float("nan")
    slope = np.polyfit(t[sel], m[sel], 1)[0]
    edges = np.linspace(window[0], window[1], 5)
    parts = []
    for a, b in zip(edges[:-1], edges[1:]):
        s = (t >= a) & (t <= b)
        if s.sum() >= 3:
            parts.append(np.polyfit(t[s], m[s], 1)[0])
    err = float(np.std(parts, ddof=1) / math.sqrt(len(parts))) if len(parts) > 1 else float("nan")
    return float(slope * scale), err * scale


def dem_wall_stress(snapshots, geometry, edges, diameter: float, depth: float | None):
    """Wall normal (compressive) and shear (upward on the grains) stress [Pa] per arc-length bin.

    From the wall contacts: force on the grain by the wall, projected on the inward normal and the
    upward tangent of the nearest wall piece, summed per bin and divided by the bin's wall area
    (both plane walls × slab depth × ds, or 2 pi r ds). Contacts farther than d from the wall
    profile (the plug, other walls) are left out. Returns mean and standard error over snapshots.
    """
    nb = len(edges) - 1
    per_snap_n, per_snap_t = [], []
    mid = 0.5 * (edges[1:] + edges[:-1])
    pts_mid = _wall_point_at(geometry, mid)
    ds = np.diff(edges)
    if geometry.axisymmetric:
        area = 2 * math.pi * pts_mid[:, 0] * ds
    else:
        area = 2.0 * depth * ds
    for s in snapshots:
        if not s.has_wall_contacts or len(s.wall_i) == 0:
            per_snap_n.append(np.zeros(nb))
            per_snap_t.append(np.zeros(nb))
            continue
        c = s.wall_point
        f = s.wall_force
        if geometry.axisymmetric:
            r = np.hypot(c[:, 0], c[:, 1])
            er = np.column_stack([c[:, 0], c[:, 1]]) / np.maximum(r, 1e-300)[:, None]
            f2 = np.column_stack([f[:, 0] * er[:, 0] + f[:, 1] * er[:, 1], f[:, 2]])
            p2 = np.column_stack([r, c[:, 2]])
        else:
            f2 = f[:, [0, 2]]
            p2 = c[:, [0, 2]]
        sw, n_out, t_up, dist = wall_frames(geometry, p2)
        keep = (dist < diameter) & (p2[:, 1] > 1e-9) & (p2[:, 1] <= geometry.top_height)
        fn = -np.sum(f2 * n_out, axis=1)  # wall pushes grains inward: compressive normal stress > 0
        ft = np.sum(f2 * t_up, axis=1)
        b = np.clip(np.searchsorted(edges, sw, side="right") - 1, 0, nb - 1)
        per_snap_n.append(np.bincount(b[keep], weights=fn[keep], minlength=nb) / area)
        per_snap_t.append(np.bincount(b[keep], weights=ft[keep], minlength=nb) / area)
    N, T = np.array(per_snap_n), np.array(per_snap_t)
    k = max(1, len(N))
    return {"s": mid, "points": pts_mid, "normal": N.mean(0), "shear": T.mean(0),
            "normal_err": N.std(0, ddof=1) / math.sqrt(k) if k > 1 else np.full(nb, np.nan),
            "shear_err": T.std(0, ddof=1) / math.sqrt(k) if k > 1 else np.full(nb, np.nan)}


def average_dem_onto_points(snapshots, points, geometry, diameter: float, width_factor: float):
    """Coarse-grained DEM fields at ``points`` (n, 2); NaN where no particle is within reach."""
    from dem.averaging import Kernel, coarse_grain

    coords = "axisymmetric" if geometry.axisymmetric else "plane"
    cg = coarse_grain(snapshots, points, coordinates=coords, kernel=Kernel("gaussian", width_factor * diameter),
                      fields=("density", "solid_fraction", "velocity", "stress", "pressure", "shear_stress",
                              "friction", "shear_rate", "inertial_number"), outside="nan")
    f, e = cg.fields, cg.errors
    vel = np.asarray(f["velocity"])[:, [0, 2]]
    out = {"velocity": vel, "velocity_err": np.asarray(e["velocity"])[:, [0, 2]],
           "pressure": np.asarray(f["pressure"]), "pressure_err": np.asarray(e["pressure"]),
           "solid_fraction": np.asarray(f["solid_fraction"]), "friction": np.asarray(f["friction"]),
           "inertial_number": np.asarray(f["inertial_number"]), "shear_rate": np.asarray(f["shear_rate"]),
           "density": np.asarray(f["density"])}
    out["speed"] = np.hypot(vel[:, 0], vel[:, 1])
    return out, cg.metadata()


# ============================================================================ FEM

def solve_fem(geometry, mesh, cp, o: FemOptions, progress: bool = False):
    """Steady μ(I) flow with the mapped parameters; Coulomb wall friction μ_w."""
    from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady
    from hopperfem.material import MuI

    material = MuI(mu_s=cp.mu_I.mu_s, mu_2=cp.mu_I.mu_2, I_0=cp.mu_I.I_0, grain_diameter=cp.grain_diameter,
                   particle_density=cp.particle_density, solid_fraction=cp.bulk_density / cp.particle_density)
    bcs = hopper_conditions(cp.wall_friction, axisymmetric=geometry.axisymmetric)
    options = SolverOptions(axisymmetric=geometry.axisymmetric, epsilon_steps=o.epsilon_steps, rtol=o.rtol,
                            progress=progress)
    return solve_steady(mesh, material, bcs, options)


def fem_vertex_fields(result) -> dict:
    """FEM fields at the mesh vertices: velocity (vertex DOFs of P2), pressure (P1), and the stress,
    shear rate, μ = τ̄/p and I projected onto P1 (lumped L2 projection)."""
    from skfem import ElementTriP1, LinearForm, asm

    from hopperfem import kinematics

    ub = result.velocity_basis
    axi = result.axisymmetric
    p1 = ub.with_element(ElementTriP1())
    uq = ub.interpolate(result.velocity)
    pq = p1.interpolate(result.pressure)
    x = np.asarray(ub.global_coordinates())
    grad, val = np.asarray(uq.grad), np.asarray(uq)
    D = kinematics.strain(grad, val, x, axi)
    gsq = kinematics.shear_rate_squared(D)
    p = np.asarray(pq)
    eta = result.material.viscosity(gsq, p, result.regularization).eta
    sigma = kinematics.stress(D, p, eta)
    quad = {"sigma_xx": sigma[kinematics.XX], "sigma_zz": sigma[kinematics.ZZ],
            "sigma_xz": sigma[kinematics.XZ], "shear_rate": np.sqrt(gsq)}
    quad["shear_stress"] = eta * np.sqrt(gsq)

    @LinearForm
    def proj(v, w):
        return w["f"] * v * kinematics.weight(w.x, axi)

    @LinearForm
    def ones(v, w):
        return v * kinematics.weight(w.x, axi)

    mass = asm(ones, p1)
    out = {name: asm(proj, p1, f=q) / mass for name, q in quad.items()}
    nd = ub.nodal_dofs
    out["velocity"] = np.column_stack([result.velocity[nd[0]], result.velocity[nd[1]]])
    out["pressure"] = np.asarray(result.pressure)[p1.nodal_dofs[0]]
    out["speed"] = np.hypot(out["velocity"][:, 0], out["velocity"][:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        out["friction"] = np.where(out["pressure"] > 0, out["shear_stress"] / out["pressure"], np.nan)
    mat = result.material
    rho_s = getattr(mat, "particle_density", None)
    d = getattr(mat, "grain_diameter", None)
    if rho_s and d:
        with np.errstate(divide="ignore", invalid="ignore"):
            out["inertial_number"] = np.where(out["pressure"] > 0,
                                              out["shear_rate"] * d / np.sqrt(np.maximum(out["pressure"], 1e-300) / rho_s),
                                              np.nan)
    return out


def fem_wall_stress(fields: dict, mesh, geometry, s_stations):
    """FEM wall normal (compressive) and shear (upward, on the material) stress at arc lengths."""
    from hopperfem.boundaries import WALL

    facets = mesh.boundaries[WALL]
    verts = np.unique(mesh.facets[:, facets])
    pts = mesh.p[:, verts].T
    s, n_out, t_up, _ = wall_frames(geometry, pts)
    sxx, szz, sxz = (fields[k][verts] for k in ("sigma_xx", "sigma_zz", "sigma_xz"))
    tx = sxx * n_out[:, 0] + sxz * n_out[:, 1]
    tz = sxz * n_out[:, 0] + szz * n_out[:, 1]
    normal = -(tx * n_out[:, 0] + tz * n_out[:, 1])
    shear = tx * t_up[:, 0] + tz * t_up[:, 1]
    sides = [np.ones(len(pts), bool)] if geometry.axisymmetric else [pts[:, 0] > 0, pts[:, 0] < 0]
    res_n, res_t = [], []
    for sel in sides:
        order = np.argsort(s[sel])
        res_n.append(np.interp(s_stations, s[sel][order], normal[sel][order]))
        res_t.append(np.interp(s_stations, s[sel][order], shear[sel][order]))
    return np.mean(res_n, axis=0), np.mean(res_t, axis=0)


# ============================================================================ the run

@dataclass
class ComparisonSummary:
    """What a comparison returns: the results dict (as in the report) and where it was written."""

    results: dict
    out_dir: Path
    files: dict

    def text(self) -> str:
        r = self.results
        lines = [f"report: {self.out_dir / 'report.html'}"]
        d = r.get("discharge", {})
        lines.append(f"discharge rate [{d.get('units')}]: DEM {d.get('dem'):.4g}  FEM {d.get('fem'):.4g}  "
                     f"Beverloo {d.get('beverloo'):.4g}")
        for t in r.get("targets", []):
            lines.append(f"  {t['name']}: {t['value']:.3f} (target <= {t['limit']:.2f}) "
                         f"{'MET' if t['met'] else 'MISSED'}")
        lines.append(f"total time {r.get('timings', {}).get('total', float('nan')):.1f} s")
        return "\n".join(lines)


class _Stages:
    """A tqdm bar over the pipeline stages (or plain prints), plus timings."""

    def __init__(self, names, progress):
        self.names = list(names)
        self.timings = {}
        self._t = time.perf_counter()
        self._current = None
        self.bar = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=len(self.names), desc="compare", unit="stage", position=0, leave=True)

    def start(self, name):
        self._finish()
        self._current = name
        self._t = time.perf_counter()
        if self.bar is not None:
            self.bar.set_postfix_str(name)
            self.bar.refresh()

    def _finish(self):
        if self._current is not None:
            self.timings[self._current] = time.perf_counter() - self._t
            if self.bar is not None:
                self.bar.update(1)
            self._current = None

    def close(self):
        self._finish()
        if self.bar is not None:
            self.bar.close()


def _mu_I_constants(options: ComparisonOptions, dem_material_kw: dict, cache, progress):
    """(MuIConstants, calibration dict for the report, note)."""
    if options.calibration == "design":
        return GLASS_BEADS, None, ("μ(I) constants from DESIGN.md (glass beads, Jop et al. 2006), not calibrated "
                                   "against this DEM material")
    from coupling_studies.calibration import InclinedLayerOptions, calibrate

    o = options.calibration_options or InclinedLayerOptions(
        diameter=dem_material_kw["diameter"], particle_density=dem_material_kw["particle_density"],
        youngs_modulus=options.dem.youngs_modulus, poisson_ratio=options.dem.poisson_ratio,
        restitution=options.dem.restitution, friction=options.dem.friction,
        n_threads=dem_threads(options.dem.n_threads))
    cal = calibrate(o, cache, progress=progress)
    cd = cal.data
    if "level_I" in cd:
        lu = np.isin(cd["level_angle_deg"], cd["angle_deg"][np.asarray(cd["used"], bool)])
        pts = (cd["level_I"][lu], cd["level_mu"][lu], cd["level_mu_err"][lu])
    else:
        pts = (cd["I"], cd["mu"], cd["mu_err"])
    data = {"I": pts[0], "mu": pts[1], "mu_err": pts[2], "source": cal.note, "run_I": cd["I"], "run_mu": cd["mu"],
            "angle_deg": cal.data["angle_deg"], "steady": cal.data["steady"], "used": cal.data["used"],
            "energy_change": cal.data["energy_change"], "meta": cal.meta, "cached": cal.cached}
    if cal.fit is None:
        return GLASS_BEADS, data, (f"inclined-layer calibration gave no usable fit ({cal.note}); fell back to "
                                   "DESIGN.md's glass-bead μ(I) constants")
    data["fit"] = cal.fit.to_dict()
    c = cal.fit.constants
    note = (f"μ(I) calibrated on DEM inclined-layer flows: μs = {c.mu_s:.3f} ± {c.mu_s_err:.3f}, "
            f"μ2 = {c.mu_2:.3f} ± {c.mu_2_err:.3f}, I0 = {c.I_0:.3f} ± {c.I_0_err:.3f}; {cal.note}")
    i_max = float(np.nanmax(pts[0])) if np.size(pts[0]) else float("nan")
    if c.mu_2_err > 0.3 * (c.mu_2 - c.mu_s) or c.I_0_err > 0.3 * c.I_0:
        note += (f". The data reach only I = {i_max:.2f}, so μ2 and I0 are poorly determined (correlated); the "
                 "law beyond that I is an extrapolation")
    return c, data, note


def run_comparison(case, out_dir, options: ComparisonOptions = ComparisonOptions()) -> ComparisonSummary:
    """Run the whole comparison for a case name or TOML path; write the report into ``out_dir``."""
    from hopperfem.cases import load_case

    from coupling_studies.cache import RunCache
    from coupling_studies.report import write_report

    t_total = time.perf_counter()
    stages = _Stages(["case", "DEM hopper", "averaging", "calibration", "mapping", "FEM", "metrics", "report"],
                     options.progress)
    notes = []
    try:
        # ---------------------------------------------------------------- case
        stages.start("case")
        c = load_case(case)
        geometry = c.geometry
        overrides = options.geometry_overrides.get("conical" if geometry.axisymmetric else "wedge", {})
        if overrides:
            geometry = dataclasses.replace(geometry, **overrides)
        if geometry.is_flat:
            raise ValueError("the comparison needs a converging hopper (half-angle < 90 deg)")
        plane = not geometry.axisymmetric
        cache = RunCache(options.cache_dir, enabled=options.use_cache)
        do = options.dem

        # ---------------------------------------------------------------- DEM
        stages.start("DEM hopper")
        dem_params = dem_hopper_parameters(geometry, do)
        arrays, dem_meta, hit = cache.get_or_compute("dem_hopper", dem_params,
                                                     lambda: run_dem_hopper(geometry, do, options.progress))
        snapshots = snapshots_from_arrays(arrays)
        window = dem_meta["window"]
        depth = float(getattr(geometry, "depth", 0.0) or 0.0) if plane else None
        W_dem, W_dem_err = dem_discharge_rate(arrays["discharge_record"], window, depth if plane else None)
        z_surface = free_surface_height(snapshots, geometry, do.diameter)
        edges, s_mid, _ = wall_stations(geometry, 3 * do.diameter)
        wall_dem = dem_wall_stress(snapshots, geometry, edges, do.diameter, depth)
        notes.append(f"DEM: {dem_meta['n_particles']} particles, {dem_meta['n_snapshots']} snapshots over "
                     f"t = {window[0]:.3f}..{window[1]:.3f} s" + (" (reused from the cache)" if hit else ""))

        # ---------------------------------------------------------------- FEM geometry and mesh
        z_t = geometry.transition_height
        if not z_surface > z_t + 2 * do.diameter:
            raise ValueError(f"the DEM bed surface (z = {z_surface:.4f} m) is not above the hopper transition "
                             f"(z_t = {z_t:.4f} m): fill more particles")
        # the FEM domain ends at the DEM bed surface (the DEM bin walls continue above the case's top,
        # so a bed above it is material the FEM must carry too)
        fem_geometry = dataclasses.replace(geometry, bin_height=z_surface - z_t)
        mesh_opts = c.mesh_options
        changes = {}
        if options.fem.mesh_size is not None:
            changes["size"] = options.fem.mesh_size
        if options.fem.outlet_size is not None:
            changes["outlet_size"] = options.fem.outlet_size
        if changes:
            mesh_opts = dataclasses.replace(mesh_opts, **changes)
        mesh = fem_geometry.mesh(mesh_opts)
        points = mesh.p.T.copy()
        triangles = mesh.t.T.copy()
        weights = compare.nodal_weights(points, triangles, axisymmetric=not plane)

        # ---------------------------------------------------------------- averaging (also gives phi, mu_w)
        stages.start("averaging")
        dem_fields, cg_meta = average_dem_onto_points(snapshots, points, fem_geometry, do.diameter, do.kernel_width)
        wall_distance = wall_frames(fem_geometry, points)[3]
        interior = (wall_distance >= 2 * do.diameter) & (points[:, 1] > 0.5 * geometry.outlet_size) \
            & (points[:, 1] < z_surface - 3 * do.diameter) & np.isfinite(dem_fields["solid_fraction"])
        if interior.sum() < 3:
            raise ValueError("too few interior comparison points to measure the DEM solid fraction")
        phi_flow = float(np.sum(weights[interior] * dem_fields["solid_fraction"][interior]) / np.sum(weights[interior]))
        in_hopper_wall = s_mid < geometry.hopper_wall_length
        sn_sum = float(np.sum(wall_dem["normal"][in_hopper_wall]))
        mu_w_measured = float(np.sum(wall_dem["shear"][in_hopper_wall]) / sn_sum) if sn_sum > 0 else None
        if mu_w_measured is not None and not (0 <= mu_w_measured < 2):
            notes.append(f"measured DEM wall friction {mu_w_measured:.3f} discarded (out of range)")
            mu_w_measured = None

        # ---------------------------------------------------------------- calibration
        stages.start("calibration")
        mat_kw = dict(diameter=do.diameter, particle_density=do.particle_density)
        mu_I, calibration_data, cal_note = _mu_I_constants(options, mat_kw, cache, options.progress)
        notes.append(cal_note)

        # ---------------------------------------------------------------- mapping
        stages.start("mapping")
        dem_material = DemMaterial(diameter=do.diameter, particle_density=do.particle_density,
                                   solid_fraction=min(phi_flow, 0.74), particle_friction=do.friction,
                                   wall_particle_friction=do.wall_friction, measured_wall_friction=mu_w_measured,
                                   youngs_modulus=do.youngs_modulus, poisson_ratio=do.poisson_ratio,
                                   restitution=do.restitution)
        cp = continuum_parameters(dem_material, mu_I)

        # ---------------------------------------------------------------- FEM
        stages.start("FEM")
        result = solve_fem(fem_geometry, mesh, cp, options.fem, progress=False)
        fem_fields = fem_vertex_fields(result)
        W_fem = float(result.discharge_rate)
        sn_fem, st_fem = fem_wall_stress(fem_fields, mesh, fem_geometry, s_mid)

        # ---------------------------------------------------------------- metrics
        stages.start("metrics")
        results = _metrics_and_results(
            geometry=geometry, fem_geometry=fem_geometry, cp=cp, options=options, points=points,
            triangles=triangles, weights=weights, dem_fields=dem_fields, fem_fields=fem_fields,
            W_dem=W_dem, W_dem_err=W_dem_err, W_fem=W_fem, wall_dem=wall_dem, sn_fem=sn_fem, st_fem=st_fem,
            s_mid=s_mid, z_surface=z_surface, arrays=arrays, window=window, depth=depth, phi_flow=phi_flow,
            interior=interior, calibration_data=calibration_data, notes=notes)
        results["parameters"].update({
            "case": c.parameters(), "dem_run": dem_meta, "dem_cache_hit": hit, "averaging": cg_meta,
            "fem_solver": result.parameters, "fem_geometry": asdict(fem_geometry),
            "fem_mesh": asdict(mesh_opts) | {"n_vertices": int(points.shape[0]), "n_triangles": int(triangles.shape[0])},
        })
        results["title"] = f"DEM vs FEM: {c.name}" + (" (quick smoke test)" if options.quick else "")
        results["case"] = c.name
        results["mode"] = "quick" if options.quick else "full"
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        # ---------------------------------------------------------------- report
        stages.start("report")
        results["timings"] = dict(stages.timings)
        results["timings"]["total"] = time.perf_counter() - t_total
        files = write_report(results, out)
    finally:
        stages.close()
    results["timings"] = dict(stages.timings)
    results["timings"]["total"] = time.perf_counter() - t_total
    # the final timings (report stage included) go into the JSON as well
    from coupling_studies.report import to_jsonable

    data = json.loads((out / "results.json").read_text())
    data["timings"] = to_jsonable(results["timings"])
    (out / "results.json").write_text(json.dumps(data, indent=2))
    return ComparisonSummary(results=results, out_dir=out, files=files)


def _beverloo(geometry, cp, options):
    from coupling_studies.beverloo import beverloo_rate

    plane = not geometry.axisymmetric
    C = options.beverloo_C if options.beverloo_C is not None else (0.555 if plane else 0.58)
    W = float(beverloo_rate(geometry.outlet_size, C, options.beverloo_k, cp.grain_diameter, cp.bulk_density,
                            exponent=1.5 if plane else 2.5))
    return W, {"C": C, "k": options.beverloo_k, "exponent": 1.5 if plane else 2.5,
               "source": "plane: C = (pi/4)/sqrt(2) of a free-fall arch of span D; circular: Beverloo et al. 1961"}


def _metrics_and_results(*, geometry, fem_geometry, cp, options, points, triangles, weights, dem_fields,
                         fem_fields, W_dem, W_dem_err, W_fem, wall_dem, sn_fem, st_fem, s_mid, z_surface, arrays,
                         window, depth, phi_flow, interior, calibration_data, notes):
    from coupling_studies.wall_stress_theory import hopper_wall_stress

    plane = not geometry.axisymmetric
    units = "kg/(s m)" if plane else "kg/s"
    W_bev, bev_params = _beverloo(geometry, cp, options)
    metrics = {}
    # ---------------------------------------------------------------- discharge
    metrics["discharge"] = {"dem": W_dem, "dem_error": W_dem_err, "fem": W_fem, "beverloo": W_bev,
                            "fem_vs_dem": compare.relative_difference(W_dem, W_fem) if W_dem > 0 else float("nan"),
                            "beverloo_vs_dem": compare.relative_difference(W_dem, W_bev) if W_dem > 0 else float("nan")}
    # ---------------------------------------------------------------- velocity & stagnant zones
    bin_speed = (W_dem / (cp.bulk_density * geometry.bin_size)) if plane else \
        (W_dem / (cp.bulk_density * math.pi * geometry.bin_size**2 / 4))
    threshold = options.stagnant_fraction * bin_speed
    valid = np.all(np.isfinite(dem_fields["velocity"]), axis=1)
    vel = compare.compare_velocity_fields(points[valid], weights[valid], dem_fields["velocity"][valid],
                                          fem_fields["velocity"][valid], threshold)
    vel["threshold_speed"] = threshold
    vel["mass_flow_bin_speed"] = bin_speed
    metrics["velocity"] = vel
    pmask = valid & interior & np.isfinite(dem_fields["pressure"])
    metrics["pressure_relative_l2_interior"] = compare.relative_l2(dem_fields["pressure"], fem_fields["pressure"],
                                                                   weights, pmask) if pmask.any() else float("nan")
    # ---------------------------------------------------------------- profiles
    D, zt = geometry.outlet_size, geometry.transition_height
    heights = [("across the outlet", 0.25 * D), ("mid-hopper", 0.5 * zt),
               ("mid-bin", zt + 0.5 * (z_surface - zt))]
    profiles = []
    for label, z in heights:
        half = float(geometry.wall_half_width(z))
        if geometry.axisymmetric:
            line = compare.horizontal_line(z, 0.0, 0.98 * half, 31)
        else:
            line = compare.horizontal_line(z, -0.98 * half, 0.98 * half, 41)
        pc = compare.profile_comparison(points[valid], dem_fields["velocity"][valid, 1],
                                        fem_fields["velocity"][valid, 1], line)
        err = compare.interpolate(points[valid], dem_fields["velocity_err"][valid, 1], line)
        profiles.append({"label": f"u_z {label} (z = {z * 1e3:.1f} mm)", "quantity": "u_z [m/s]",
                         "coordinate": line[:, 0], "dem": pc["reference"], "fem": pc["other"], "dem_error": err,
                         "relative_l2": pc["relative_l2"], "z": z})
    metrics["profiles"] = {p["label"]: p["relative_l2"] for p in profiles}
    # diagnostics for the closing notes: the outlet region and the shape of the velocity field
    outlet_line = np.column_stack([profiles[0]["coordinate"], np.full(len(profiles[0]["coordinate"]), profiles[0]["z"])])
    phi_out = compare.interpolate(points[valid], dem_fields["solid_fraction"][valid], outlet_line)
    metrics["outlet"] = {
        "dem_solid_fraction_above_outlet": float(np.nanmean(phi_out)),
        "dem_mean_u_z_above_outlet": float(np.nanmean(profiles[0]["dem"])),
        "fem_mean_u_z_above_outlet": float(np.nanmean(profiles[0]["fem"])),
    }
    if W_fem > 0 and W_dem > 0:
        scaled = compare.relative_l2(dem_fields["velocity"][valid], fem_fields["velocity"][valid] * (W_dem / W_fem),
                                     weights[valid], compare.flowing_mask(dem_fields["speed"][valid], threshold))
        metrics["velocity"]["velocity_relative_l2_flowing_fem_scaled_to_dem_rate"] = scaled
    # ---------------------------------------------------------------- wall stress
    s_fill = fem_geometry.wall_coordinate(np.array([[0.5 * geometry.bin_size, z_surface]]))[0]
    pts_mid = _wall_point_at(geometry, s_mid)
    below = pts_mid[:, 1] < z_surface - 2 * cp.grain_diameter
    in_hopper = s_mid < geometry.hopper_wall_length
    theory = hopper_wall_stress(np.clip(pts_mid[:, 1], 0, z_surface), half_angle=geometry.half_angle,
                                outlet_width=D, bin_width=geometry.bin_size, fill_height=z_surface,
                                bulk_density=cp.bulk_density, wall_friction=cp.wall_friction,
                                friction_angle=cp.friction_angle, axisymmetric=geometry.axisymmetric)
    wall_mask = in_hopper & below
    wn = compare.wall_stress_comparison(pts_mid[:, 1], wall_dem["normal"], sn_fem, wall_mask)
    wt = compare.wall_stress_comparison(pts_mid[:, 1], wall_dem["shear"], st_fem, wall_mask)
    wth = compare.wall_stress_comparison(pts_mid[:, 1], wall_dem["normal"], theory.normal, wall_mask)
    metrics["wall"] = {"normal_relative_l2_hopper": wn["relative_l2"],
                       "normal_mean_difference_hopper": wn["mean_relative_difference"],
                       "shear_relative_l2_hopper": wt["relative_l2"],
                       "theory_normal_relative_l2_hopper": wth["relative_l2"],
                       "walker_stress_ratio": theory.stress_ratio_hopper, "janssen_stress_ratio": theory.stress_ratio_bin,
                       "slice_exponent": theory.exponent, "measured_wall_friction": cp.wall_friction,
                       "wall_coordinate_of_free_surface": s_fill}
    # ---------------------------------------------------------------- mu(I) in the DEM hopper
    flowing = valid & interior & (dem_fields["speed"] > threshold) & np.isfinite(dem_fields["inertial_number"]) \
        & np.isfinite(dem_fields["friction"]) & (dem_fields["pressure"] > 0)
    I_dem, mu_dem = dem_fields["inertial_number"][flowing], dem_fields["friction"][flowing]
    law = cp.mu_I.mu(I_dem)
    ratio = mu_dem / law
    metrics["mu_I_in_dem_hopper"] = {
        "n_points": int(flowing.sum()),
        "median_I": float(np.median(I_dem)) if I_dem.size else float("nan"),
        "median_mu_dem_over_law": float(np.median(ratio)) if ratio.size else float("nan"),
        "fraction_within_20_percent": float(np.mean(np.abs(ratio - 1) <= 0.2)) if ratio.size else float("nan"),
    }
    metrics["solid_fraction_flowing"] = phi_flow
    metrics["free_surface_height"] = z_surface
    # ---------------------------------------------------------------- targets
    targets = [
        {"name": "discharge |W_FEM - W_DEM| / W_DEM", "value": abs(metrics["discharge"]["fem_vs_dem"]),
         "limit": TARGETS["discharge"]},
        {"name": "velocity relative L2 over the flowing region", "value": vel["velocity_relative_l2_flowing"],
         "limit": TARGETS["velocity"]},
        {"name": "wall normal stress relative L2 over the hopper section", "value": wn["relative_l2"],
         "limit": TARGETS["wall_normal_stress"]},
    ]
    for t in targets:
        t["met"] = bool(np.isfinite(t["value"]) and t["value"] <= t["limit"])
        t["note"] = "" if t["met"] else "see closing notes"
    _explain_targets(targets, metrics, options, notes)
    # ---------------------------------------------------------------- results dict for the report
    rec = np.asarray(arrays["discharge_record"], float).reshape(-1, 3)
    hist = {"time": rec[:, 0], "mass": rec[:, 1] / (depth if plane else 1.0), "window": list(window),
            "units": "kg/m" if plane else "kg"}
    wall = {"z": pts_mid[:, 1], "s": s_mid, "in_hopper": in_hopper, "z_transition": geometry.transition_height,
            "normal": {"dem": wall_dem["normal"], "fem": sn_fem, "theory": theory.normal,
                       "dem_error": wall_dem["normal_err"]},
            "shear": {"dem": wall_dem["shear"], "fem": st_fem, "theory": theory.shear,
                      "dem_error": wall_dem["shear_err"]}}
    fields = {"dem": {k: dem_fields[k] for k in ("velocity", "pressure", "speed", "solid_fraction", "friction",
                                                 "inertial_number")},
              "fem": {k: fem_fields[k] for k in ("velocity", "pressure", "speed", "friction") if k in fem_fields}}
    if "inertial_number" in fem_fields:
        fields["fem"]["inertial_number"] = fem_fields["inertial_number"]
    law_d = {"mu_s": cp.mu_I.mu_s, "mu_2": cp.mu_I.mu_2, "I_0": cp.mu_I.I_0}
    return {
        "parameters": {"options": options.to_dict(), "continuum": cp.to_dict(), "beverloo": bev_params,
                       "targets": TARGETS},
        "metrics": metrics, "targets": targets, "notes": notes,
        "mesh": {"points": points, "triangles": triangles}, "fields": fields, "profiles": profiles,
        "wall": wall,
        "discharge": {"dem": W_dem, "dem_error": W_dem_err, "fem": W_fem, "beverloo": W_bev, "units": units,
                      "fem_vs_dem": metrics["discharge"]["fem_vs_dem"],
                      "beverloo_vs_dem": metrics["discharge"]["beverloo_vs_dem"], "dem_history": hist},
        "mu_I": {"I": I_dem, "mu": mu_dem, "law": law_d},
        "mu_I_summary": metrics["mu_I_in_dem_hopper"],
        "calibration": calibration_data,
    }


def _explain_targets(targets, metrics, options, notes):
    """Closing notes: why a target was missed, from the numbers themselves (never a fixed text)."""
    if options.quick:
        notes.append("quick mode: tiny DEM (few snapshots, short window), coarse mesh; the numbers show that "
                     "the pipeline runs, they are not a validation")
    mi = metrics["mu_I_in_dem_hopper"]
    if mi["n_points"]:
        notes.append(f"μ(I) in the DEM hopper: at {mi['n_points']} flowing interior points (median I = "
                     f"{mi['median_I']:.3f}) the measured τ̄/p is {mi['median_mu_dem_over_law']:.2f} x the law the FEM "
                     f"assumed (median), {100 * mi['fraction_within_20_percent']:.0f} % of the points within 20 %")
    d = metrics["discharge"]
    o = metrics["outlet"]
    if not targets[0]["met"]:
        notes.append(
            f"discharge: FEM/DEM = {1 + d['fem_vs_dem']:.2f}. Just above the outlet (z = D/4) the DEM solid "
            f"fraction is {o['dem_solid_fraction_above_outlet']:.3f} against {metrics['solid_fraction_flowing']:.3f} "
            "in the bulk, while the incompressible FEM carries the bulk density through the outlet; the mean u_z "
            f"there is {o['fem_mean_u_z_above_outlet']:.3f} m/s (FEM) vs {o['dem_mean_u_z_above_outlet']:.3f} m/s "
            "(DEM). The continuum's traction-free outlet (no free-fall arch) is the other likely contributor; the "
            "two are not separated here. The flat-bottomed Beverloo estimate is "
            f"{1 + d['beverloo_vs_dem']:.2f} x DEM (no hopper-angle correction).")
    v = metrics["velocity"]
    if not targets[1]["met"]:
        sc = v.get("velocity_relative_l2_flowing_fem_scaled_to_dem_rate", float("nan"))
        notes.append(
            f"velocity: relative L2 {v['velocity_relative_l2_flowing']:.2f} over the flowing region "
            f"({100 * v['flowing_fraction']:.0f} % of the domain); with the FEM field scaled to the DEM discharge "
            f"rate it is {sc:.2f}, so the rest is the shape of the field (the DEM statistical error and the "
            "kernel smoothing near walls and outlet included)")
    w = metrics["wall"]
    if not targets[2]["met"]:
        notes.append(f"wall normal stress: relative L2 {w['normal_relative_l2_hopper']:.2f} over the hopper section "
                     f"(mean FEM/DEM {1 + w['normal_mean_difference_hopper']:.2f}); the FEM wall pressure is the "
                     "projected continuum stress of a rigid-viscoplastic flow, the DEM one averages few contacts "
                     "per wall bin; Walker/Motzkus vs DEM relative L2 = "
                     f"{w['theory_normal_relative_l2_hopper']:.2f}")

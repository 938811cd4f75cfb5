"""The DEM side of the DEM-vs-FEM comparison: one `dem.hopper` discharge run and what is measured
on its snapshots (discharge rate, free surface, wall stresses, coarse-grained fields).

The run is `dem.hopper`'s protocol and nothing else (`dem_hopper`, `pour_column`,
`run_discharge`): the hopper filled to the top of the bin at a solid fraction of
`BED_FRACTION`, the grains placed at random at `POUR_FRACTION` in the hopper interior continued
above the bin, settled on the plug, then discharged with recycling onto the bed (dropped d clear
of the bin wall) until steady, and a window of snapshots with per-contact data. All walls are of
the wall material (the particle–wall friction). Runs are cached on disk by their parameters
(`dem_hopper_parameters`, :mod:`coupling_studies.cache`) as flat arrays
(`snapshot_arrays` / `snapshots_from_arrays`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from dem.params import check_range

#: Solid fraction of the bed the comparison pours (the hopper filled to the top of the bin).
BED_FRACTION = 0.6
#: Solid fraction of the loose random column the grains start from (below the RSA limit 0.33).
POUR_FRACTION = 0.28

#: Version of the DEM hopper set-up in the cache key, raised whenever `run_dem_hopper` changes
#: what a run computes. 1: the geometry's triangulated inclined wall and a bed-top recycling
#: work-around; 2: `dem.hopper`'s analytic walls and the DEM's own recycling; 3: grains below the
#: outlet taken out at the next list rebuild, logged at their crossing time; 4: `dem.hopper`'s one
#: discharge protocol (outlet at -2 d instead of -3 d, settled below 0.01 m/s instead of 0.02 m/s,
#: snapshots spread from the window start, the batch-means rate of `dem.hopper.discharge_rate`);
#: 5: the recycling holds the bed surface at the fill height (`dem.params.Discharge.recycle_hold`);
#: 6: the held recycling's grains dropped at 2.5 times the bed's speed (`dem.simulation._HOLD_SPEEDUP`).
DEM_SETUP_VERSION = 6

#: DEM threads of a comparison unless asked otherwise: fixed, so that the same command gives the
#: same numbers on an idle and on a busy machine (the partition of the force sums follows
#: n_threads, not the cores available). One: the multi-thread step loop cannot be cached by numba
#: and compiles in every process (~10 s), and the default case's few thousand grains gain less
#: than that from a second thread (wedge30 DEM, shortened run: 10.9 s on 1 thread, 23.7-29.6 s on 2).
DEFAULT_DEM_THREADS = 1



@dataclass(frozen=True)
class GrainOptions:
    """The comparison's DEM grains (``hertz_mindlin``), shared by the hopper run and the
    calibration cells: diameter [m], particle_density [kg/m^3], youngs_modulus [Pa],
    poisson_ratio, restitution, friction (particle–particle)."""

    diameter: float = 3e-3
    particle_density: float = 2500.0
    youngs_modulus: float = 5e6
    poisson_ratio: float = 0.3
    restitution: float = 0.5
    friction: float = 0.5


@dataclass(frozen=True)
class DemHopperOptions(GrainOptions):
    """The DEM side of a comparison (SI units).

    diameter [m], particle_density [kg/m^3], youngs_modulus [Pa], poisson_ratio, restitution,
    friction (particle–particle), wall_friction (particle–wall): the grains (``hertz_mindlin``)
    settle_time [s]: settling after the pour, before the rest check
    max_extra_settle_time [s]: then settling until the rms speed is below
        `dem.hopper.SETTLE_SPEED`, at most this long
    transient_time [s]: discharge with recycling before the averaging window (reach steady state)
    window_time [s]: the averaging window; n_snapshots snapshots in it
    rayleigh_fraction: dt / Rayleigh time;  seed
    n_threads: DEM threads; None = `DEFAULT_DEM_THREADS` (1) on every machine and at any load. The
        thread count sets the order of the force sums, and a granular flow is chaotic: 1 and 2
        threads give different runs (statistically alike for the hopper; the inclined-layer
        calibration at its 20° flow threshold is not, see docs/coupling.md). So the default does
        not depend on the machine's load, and the thread count is part of the cache key.
    kernel_width [diameters]: coarse-graining width (Gaussian, cut at 3 w)
    """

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
            check_range(c, name, v, math.isfinite(v) and v > 0, "(0, inf)")
        for name in ("settle_time", "max_extra_settle_time", "transient_time", "friction", "wall_friction"):
            v = getattr(self, name)
            check_range(c, name, v, math.isfinite(v) and v >= 0, "[0, inf)")
        check_range(c, "n_snapshots", self.n_snapshots, int(self.n_snapshots) >= 2, ">= 2")

    def to_dict(self):
        return asdict(self)


def dem_threads(requested: int | None) -> int:
    """The DEM thread count: ``requested``, or `DEFAULT_DEM_THREADS`."""
    return DEFAULT_DEM_THREADS if requested is None else int(requested)


def dem_hopper_parameters(geometry, o: DemHopperOptions) -> dict:
    """Everything that determines a DEM hopper run (the cache key)."""
    return {"geometry": {"kind": "conical" if geometry.axisymmetric else "wedge", **asdict(geometry)},
            "dem": {**{k: v for k, v in o.to_dict().items() if k != "kernel_width"},
                    "n_threads": dem_threads(o.n_threads)},  # None resolved: the count that ran
            "setup_version": DEM_SETUP_VERSION}


def dem_materials(o: DemHopperOptions):
    """([grain, wall] `dem.params.Material`, [`PairProperties`] with the particle–wall friction)."""
    from dem.params import Material, PairProperties

    grain = Material(youngs_modulus=o.youngs_modulus, poisson_ratio=o.poisson_ratio,
                     particle_density=o.particle_density, restitution=o.restitution, friction=o.friction)
    wall = dataclasses.replace(grain, friction=o.wall_friction)
    return [grain, wall], [PairProperties(0, 1, friction=o.wall_friction)]


def run_dem_hopper(geometry, o: DemHopperOptions, progress: bool = False):
    """The comparison's DEM run (module docstring); returns ``(arrays, meta)``: the snapshots of
    the steady window and the discharge record as flat arrays (`snapshot_arrays`, plus
    ``discharge_record`` and the light time series ``series``), and a JSON-able ``meta``."""
    from dem.hopper import (SERIES_COLUMNS, DischargeProtocol, column_height, dem_hopper, hopper_capacity,
                            pour_column, run_discharge)

    t0 = time.perf_counter()
    d, r = o.diameter, 0.5 * o.diameter
    materials, pairs = dem_materials(o)
    n = hopper_capacity(geometry, d, BED_FRACTION)
    z_pour = column_height(geometry, n, d, POUR_FRACTION)
    hop = dem_hopper(geometry, d, walls="analytic", headroom=z_pour + 40 * d - geometry.top_height, material=1)
    dt = 0.999 * o.rayleigh_fraction * materials[0].rayleigh_time(r)
    n_threads = dem_threads(o.n_threads)
    sim = pour_column(hop, materials, dt, np.full(n, r), z_pour, seed=o.seed, discharge="recycle",
                      wall_clearance=d, hold_height=geometry.top_height, pairs=pairs,
                      rayleigh_fraction=o.rayleigh_fraction, n_threads=n_threads)
    protocol = DischargeProtocol(settle_time=o.settle_time, max_settle_time=o.max_extra_settle_time,
                                 transient=o.transient_time, window=o.window_time, n_snapshots=o.n_snapshots)
    run = run_discharge(sim, protocol, progress=progress)
    info = {"n_particles": n, "dt": dt, "z_pour": z_pour, "pour_fraction": POUR_FRACTION, "n_threads": n_threads,
            "outlet_z": hop.outlet_z, "settled_rms_speed": run.settled_rms_speed, "t_open": run.t_open,
            "protocol": protocol.to_dict(), "n_escaped": int(sim.n_escaped),
            "n_discharged": int(sim.n_discharged), "series_columns": list(SERIES_COLUMNS),
            "hold_height": geometry.top_height, "waiting_window": waiting_in_window(run, n)}
    arrays = {"discharge_record": np.asarray(run.record, float), "series": run.series_table(),
              **snapshot_arrays(run.snapshots)}
    meta = {"n_particles": int(run.snapshots[0].n_particles), "n_snapshots": len(run.snapshots),
            "window": [float(run.window[0]), float(run.window[1])], "dt": float(dt),
            "seconds": time.perf_counter() - t0, "info": info}
    return arrays, meta


def waiting_in_window(run, n_total: int) -> dict:
    """Grains waiting outside the domain for a free drop spot at the fill height (the recycling's
    hold, `dem.params.Discharge.recycle_hold`) over the measurement window of ``run``: min, mean
    and max of ``n_total`` minus the grains in the domain, from the light series. A minimum of 0
    means the bed was below the fill height at times (the hold cannot add grains)."""
    t, n_in = np.asarray(run.series["time"], float), np.asarray(run.series["n_particles"], float)
    sel = (t >= run.window[0]) & (t <= run.window[1])
    w = n_total - (n_in[sel] if sel.any() else n_in[-1:])
    return {"min": int(w.min()), "mean": float(w.mean()), "max": int(w.max())}


def snapshot_arrays(snapshots) -> dict:
    """Snapshots as flat arrays ``s<k>:<field>`` (`dem.snapshot.Snapshot.to_arrays`)."""
    return {f"s{k}:{name}": value for k, snap in enumerate(snapshots) for name, value in snap.to_arrays().items()}


def snapshots_from_arrays(arrays: dict):
    """The Snapshot list of `snapshot_arrays` (other keys are ignored)."""
    from dem.snapshot import Snapshot

    by_index: dict[int, dict] = {}
    for key, value in arrays.items():
        if key.startswith("s") and ":" in key and key[1:].split(":", 1)[0].isdigit():
            k, name = key[1:].split(":", 1)
            by_index.setdefault(int(k), {})[name] = value
    return [Snapshot.from_arrays(by_index[k]) for k in sorted(by_index)]


def dem_discharge_rate(record: np.ndarray, window, per_depth: float | None):
    """Mass rate [kg/s] (or per unit depth [kg/(s m)] when ``per_depth``) over the window, with
    its batch-means error (`dem.hopper.discharge_rate`); NaN with fewer than 3 events."""
    from dem.hopper import discharge_rate

    scale = 1.0 / per_depth if per_depth else 1.0
    try:
        rate, err = discharge_rate(record, float(window[0]), float(window[1]))
    except ValueError:
        return float("nan"), float("nan")
    return rate * scale, err * scale


def _slab_volume(zc, r, z1, z2):
    """Volume of spheres (centres at heights zc, radii r) between the heights z1 < z2."""
    def below(h):  # volume of the part of each sphere below height h
        u = np.clip(h - zc, -r, r)
        return np.pi * (2.0 * r**3 / 3.0 + r * r * u - u**3 / 3.0)
    return below(z2) - below(z1)


def solid_fraction_profile(snapshots, geometry, diameter: float):
    """(heights, solid fraction) of the central half of the bin (|x| or r <= bin/4) in slices
    one grain diameter thick from the outlet plane to above the highest grain, averaged over
    the snapshots: each sphere counted with its exact volume in each slice, by its centre's
    horizontal position."""
    quarter = 0.25 * geometry.bin_size
    area = np.pi * quarter**2 if geometry.axisymmetric else 2 * quarter * float(geometry.depth)
    z_max = max(float(s.x[:, 2].max()) for s in snapshots if s.n_particles) + diameter
    edges = np.arange(0.0, z_max + diameter, diameter)
    phi = np.zeros(len(edges) - 1)
    for s in snapshots:
        h = np.hypot(s.x[:, 0], s.x[:, 1]) if geometry.axisymmetric else s.x[:, 0]
        sel = np.abs(h) <= quarter
        zc, r = s.x[sel, 2], s.radius[sel]
        for k in range(len(phi)):
            near = np.abs(zc - 0.5 * (edges[k] + edges[k + 1])) < r + 0.5 * diameter
            phi[k] += _slab_volume(zc[near], r[near], edges[k], edges[k + 1]).sum()
    return 0.5 * (edges[1:] + edges[:-1]), phi / (len(snapshots) * area * diameter)


def free_surface_height(snapshots, geometry, diameter: float) -> float:
    """Height [m] of the bed surface over the central half of the bin: where its solid fraction
    (`solid_fraction_profile`) falls below half the bed's, linearly interpolated between the
    slices. The bed's solid fraction is the median over the slices of the bin section below
    the highest slice holding at least 0.3 (rain of recycled grains above the surface, dilute,
    does not count)."""
    if not any(s.n_particles for s in snapshots):
        raise ValueError("free_surface_height: no particles in the snapshots")
    z, phi = solid_fraction_profile(snapshots, geometry, diameter)
    dense = np.nonzero(phi >= 0.3)[0]
    if not len(dense):
        raise ValueError("free_surface_height: no slice of the central bin reaches solid fraction 0.3")
    zt = float(geometry.transition_height)
    section = (z >= zt) & (z <= z[dense[-1]] - 2 * diameter)
    ref = float(np.median(phi[section])) if section.sum() >= 2 else float(phi[dense].max())
    half = 0.5 * ref
    k = int(np.nonzero(phi >= half)[0][-1])
    if k + 1 >= len(phi):
        return float(z[k])
    return float(z[k] + (z[k + 1] - z[k]) * (phi[k] - half) / (phi[k] - phi[k + 1]))


def wall_stations(geometry, spacing: float):
    """Bin edges and centres in arc length along the wall, about ``spacing`` apart [m], and the
    centres' wall points (n, 2)."""
    n = max(4, int(round(geometry.wall_length / spacing)))
    edges = np.linspace(0.0, geometry.wall_length, n + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    return edges, centres, geometry.wall_point(centres)


def wall_contact_components(snapshot, geometry):
    """The wall contacts of one snapshot in the frames of the nearest wall piece
    (``geometry.wall_frames``, in the (x|r, z) plane): ``(s, distance, z, normal, tangential)``,
    the arc length [m], the distance to the wall profile [m], the contact height [m], the force on
    the grain by the wall along the inward normal (compressive > 0) and along the upward tangent
    [N]; None when the snapshot has no wall contacts."""
    s = snapshot
    if not s.has_wall_contacts or len(s.wall_i) == 0:
        return None
    c, f = s.wall_point, s.wall_force
    if geometry.axisymmetric:
        r = np.hypot(c[:, 0], c[:, 1])
        er = np.column_stack([c[:, 0], c[:, 1]]) / np.maximum(r, 1e-300)[:, None]
        f2 = np.column_stack([f[:, 0] * er[:, 0] + f[:, 1] * er[:, 1], f[:, 2]])
        p2 = np.column_stack([r, c[:, 2]])
    else:
        f2 = f[:, [0, 2]]
        p2 = c[:, [0, 2]]
    sw, n_out, t_up, dist = geometry.wall_frames(p2)
    fn = -np.sum(f2 * n_out, axis=1)  # wall pushes grains inward: compressive normal stress > 0
    ft = np.sum(f2 * t_up, axis=1)
    return sw, dist, p2[:, 1], fn, ft


def dem_wall_stress(snapshots, geometry, edges, diameter: float, depth: float | None):
    """Wall normal (compressive) and shear (upward on the grains) stress [Pa] per arc-length bin.

    From the wall contacts (`wall_contact_components`): force on the grain by the wall, projected
    on the inward normal and the upward tangent of the nearest wall piece, summed per bin and
    divided by the bin's wall area (both plane walls × slab depth × ds, or 2 pi r ds). Contacts
    farther than d from the wall profile (the plug, other walls) are left out. Returns mean and
    standard error over snapshots.
    """
    nb = len(edges) - 1
    per_snap_n, per_snap_t = [], []
    mid = 0.5 * (edges[1:] + edges[:-1])
    pts_mid = geometry.wall_point(mid)
    ds = np.diff(edges)
    area = 2 * math.pi * pts_mid[:, 0] * ds if geometry.axisymmetric else 2.0 * depth * ds
    for s in snapshots:
        contacts = wall_contact_components(s, geometry)
        if contacts is None:
            per_snap_n.append(np.zeros(nb))
            per_snap_t.append(np.zeros(nb))
            continue
        sw, dist, z, fn, ft = contacts
        keep = (dist < diameter) & (z > 1e-9) & (z <= geometry.top_height)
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


def liggghts_dem_side(directory, geometry, options: DemHopperOptions):
    """The DEM side from a finished LIGGGHTS run of a deck written by ``hopperfem export-liggghts``
    (`dem.liggghts.results`): ``(arrays, meta, options)`` as `run_dem_hopper` gives them, with the
    grain diameter and material of ``options`` replaced by the deck's (they set the averaging width,
    the calibration and the mapping). Raises ValueError when the deck's hopper is not ``geometry``."""
    from dem.liggghts.results import dem_side_arrays, read_run

    run = read_run(directory)
    deck = run.parameters
    recorded = {k: v for k, v in deck["geometry"].items() if k != "kind"}
    expected = dataclasses.asdict(geometry)
    differ = sorted(k for k in set(recorded) | set(expected)
                    if not np.isclose(float(recorded.get(k, np.nan)), float(expected.get(k, np.nan)), rtol=1e-9))
    if differ:
        raise ValueError(f"dem_from = {str(directory)!r}: the LIGGGHTS run's hopper differs from the case's in "
                         + ", ".join(f"{k} ({recorded.get(k)!r} in deck.json, {expected.get(k)!r} in the case)"
                                     for k in differ))
    o = deck["options"]
    grain, wall = o["grain"], o["wall"]
    options = dataclasses.replace(options, diameter=float(o["diameter"]), particle_density=float(deck["grain_density"]),
                                  youngs_modulus=float(grain["youngs_modulus"]),
                                  poisson_ratio=float(grain["poisson_ratio"]),
                                  restitution=float(grain["restitution"]), friction=float(grain["friction"]),
                                  wall_friction=float(wall["friction"]))
    arrays, meta = dem_side_arrays(run)
    return arrays, meta, options

"""DEM hoppers built from the one geometry (`hopperfem.geometry.WedgeHopper` / `ConicalHopper`):
walls + plug + fill region + outlet removal/recycling, and the discharge-rate measurement.

Coordinates as the geometry: z up, outlet at z = 0, x (or r) horizontal; the plane hopper is a
slab periodic in y over ``[0, depth]``.

Walls (``walls="analytic"``, exact and fast, the default):

* conical: a `Cone` from the outlet lip (r = D/2 at z = 0) upward, continued above the
  transition, and an infinite `Cylinder` of the bin radius. The hopper interior is the
  intersection of the two convex solids' complements, so each particle sees exactly its contacts
  with the cone and with the cylinder; the cone's lower rim is the outlet lip. Flat silo
  (half-angle 90°): an annulus at z = 0 around the outlet plus the cylinder.
* plane: two inclined `Rectangle` walls starting at the outlet lips (x = ±W/2, z = 0) and
  continued upward, plus the bin planes x = ±B/2; flat silo: two bottom strips.
* the plug: a `Disk` (conical) or `Rectangle` (plane) closing the outlet at z = 0, named
  ``PLUG``; `Simulation.open_plug()` switches it off.

``walls="mesh"`` uses the geometry's triangulated `wall_surface()` instead (the same surface the
continuum mesh is cut from; two-sided sheet) and the same analytic plug.

Outlet: a particle whose centre falls below ``outlet_z`` (default -`OUTLET_DEPTH` d = -2 d, d the
largest diameter) is discharged, i.e. removed (mass recorded against time) or recycled onto the
top of the bed.

The discharge run (one protocol for the sweeps and the DEM-vs-FEM comparison):

1. `dem_hopper`: walls, plug, box, outlet of the geometry;
2. pour on the closed plug: `pour_in_layers` (layer by layer, each settled) or `pour_column`
   (one loose random column; `hopper_capacity`, `column_height` size it);
3. `run_discharge` with a `DischargeProtocol`: settle until the rms speed is below
   `SETTLE_SPEED`, open the plug, discharge with removal or recycling, record a light time
   series (grains above the outlet, mass discharged vs time) and optional snapshots, stop at
   the end time or below a number of grains left, and measure the rate once (`discharge_rate`).
   `measure_discharge` is the sweeps' one-call form.

Length: about 610 lines, one module on purpose: the walls, the pour, the protocol and the rate
measurement of one hopper discharge share its constants (outlet depth, plug, settle speed) and
are the one pipeline the sweeps, the comparison and the LIGGGHTS reader import.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from dem.insertion import RSA_MAX_FRACTION, RevolvedRegion, WedgeRegion, random_packing
from dem.params import check_range
from dem.walls import Cone, Cylinder, Disk, Plane, Rectangle, TriangleMesh, WallSet
from hopperfem.boundaries import WALL

PLUG = "plug"
WALL_KINDS = ("analytic", "mesh")

#: Outlet depth [particle diameters]: a particle whose centre falls below z = -OUTLET_DEPTH d has
#: left through the outlet. At 2 d its top is 1.5 d below the outlet plane, out of reach of every
#: grain above the plane (a contact needs centres closer than d), so the flow above does not see
#: it; a deeper outlet only keeps free-falling grains longer in the domain.
OUTLET_DEPTH = 2.0

#: Rest threshold of settling [m/s]: the bed counts as settled when its rms speed is below it
#: (about 5 % of sqrt(g d) for d = 3-4 mm, the free-fall speed over one grain diameter).
SETTLE_SPEED = 0.01


def _is_conical(geometry) -> bool:
    return bool(getattr(geometry, "axisymmetric"))


def hopper_walls(geometry, walls: str = "analytic", mesh_size: float | None = None,
                 n_around: int | None = None, plug: bool = True, material: int = 0) -> WallSet:
    """The DEM walls of ``geometry`` (see module docstring); the plug (if any) is named PLUG."""
    if walls not in WALL_KINDS:
        raise ValueError(f"walls = {walls!r} is unknown; choose one of {WALL_KINDS}")
    a, b = 0.5 * geometry.outlet_size, 0.5 * geometry.bin_size
    H = geometry.top_height
    alpha = geometry.half_angle
    ws = WallSet()
    if walls == "mesh":
        kw = {"size": mesh_size} if mesh_size is not None else {}
        if n_around is not None and _is_conical(geometry):  # facets around (conical only)
            kw["n_around"] = n_around
        ws.add(TriangleMesh.from_meshio(geometry.wall_surface(**kw)), name=WALL, material=material)
    elif _is_conical(geometry):
        if geometry.is_flat:
            ws.add(Disk((0, 0, 0), (0, 0, 1), radius=2.0 * b, inner_radius=a), name=f"{WALL}:hopper",
                   material=material)
        else:
            t_top = 2.0 * H  # continue the cone above the transition (the cylinder is tighter there)
            ws.add(Cone((0, 0, 0), (0, 0, 1), 0.0, t_top, a, a + t_top * math.tan(alpha)),
                   name=f"{WALL}:hopper", material=material)
        ws.add(Cylinder((0, 0, 0), (0, 0, 1), b), name=f"{WALL}:bin", material=material)
    else:
        depth = geometry.depth
        for side, label in ((1.0, "right"), (-1.0, "left")):
            if geometry.is_flat:
                ws.add(Rectangle((side * (a + b), 0.5 * depth, 0.0), (0, 0, 1), (1, 0, 0), (b, depth)),
                       name=f"{WALL}:hopper_{label}", material=material)
            else:
                length = 2.0 * H / math.cos(alpha)
                slope = np.array([side * math.sin(alpha), 0.0, math.cos(alpha)])
                normal = np.array([-side * math.cos(alpha), 0.0, math.sin(alpha)])  # into the material
                lip = np.array([side * a, 0.5 * depth, 0.0])
                ws.add(Rectangle(lip + 0.5 * length * slope, normal, slope, (0.5 * length, depth)),
                       name=f"{WALL}:hopper_{label}", material=material)
            ws.add(Plane((side * b, 0, 0), (-side, 0, 0)), name=f"{WALL}:bin_{label}", material=material)
    if plug:
        if _is_conical(geometry):
            ws.add(Disk((0, 0, 0), (0, 0, 1), a), name=PLUG, material=material)
        else:
            ws.add(Rectangle((0, 0.5 * geometry.depth, 0), (0, 0, 1), (1, 0, 0), (a, geometry.depth)),
                   name=PLUG, material=material)
    return ws


def hopper_interior(geometry, z_top: float | None = None):
    """The granular region of the hopper up to ``z_top`` (default: top of the bin) as an
    insertion region (RevolvedRegion / WedgeRegion)."""
    zt, H = geometry.transition_height, geometry.top_height if z_top is None else float(z_top)
    if not H > 0:
        raise ValueError(f"z_top = {z_top!r} must be > 0")
    # the wall x_w(z) of the geometry is linear between these heights
    z = [0.0, H] if geometry.is_flat or H <= zt else [0.0, zt, H]
    w = [float(v) for v in geometry.wall_half_width(z)]
    if _is_conical(geometry):
        return RevolvedRegion(z, w)
    return WedgeRegion(z, w, 0.0, geometry.depth)


@dataclass(frozen=True)
class DemHopper:
    """Everything a DEM hopper run needs besides particles and materials.

    geometry : WedgeHopper | ConicalHopper · walls : WallSet (with the plug PLUG)
    particle_diameter : largest particle diameter d [m] (sets the margins)
    box_lo, box_hi : simulation domain [m] · periodic : (3,) bool (plane: y periodic)
    outlet_z : [m] a particle whose centre falls below it has left through the outlet
    """

    geometry: object
    walls: WallSet
    particle_diameter: float
    box_lo: tuple
    box_hi: tuple
    periodic: tuple
    outlet_z: float

    @property
    def period(self):
        return tuple(h - l for l, h in zip(self.box_lo, self.box_hi))

    def interior(self, z_top: float | None = None):
        return hopper_interior(self.geometry, z_top)

    def discharge(self, mode: str = "remove", seed: int = 12345, wall_clearance: float | None = None,
                  hold_height: float | None = None):
        """`dem.params.Discharge` for this hopper: removal below outlet_z, or recycling onto the
        bed inside the bin, ``wall_clearance`` [m] clear of the bin wall (default 1.5 d; in
        [0.5 d, bin half-width)). ``hold_height`` [m]: recycling drops grains in a layer just
        above this height and holds the bed surface below it (``Discharge.recycle_hold``; in
        (0, box top - 2.5 d]); None = the drop height follows the bed (the grain count is
        constant)."""
        from dem.params import Discharge

        if mode == "remove":
            if hold_height is not None:
                raise ValueError(f"hold_height = {hold_height!r} m needs mode = 'recycle' (mode = 'remove')")
            return Discharge(mode="remove", outlet_z=self.outlet_z, seed=seed)
        b, d = 0.5 * self.geometry.bin_size, self.particle_diameter
        gap = 1.5 * d if wall_clearance is None else float(wall_clearance)
        if not (math.isfinite(gap) and 0.5 * d <= gap < b):
            raise ValueError(f"wall_clearance = {wall_clearance!r} m is outside [d/2, bin half-width) = "
                             f"[{0.5 * d:g}, {b:g}) m")
        hold = {}
        if hold_height is not None:
            z = float(hold_height)
            top = self.box_hi[2] - 2.5 * d
            if not (math.isfinite(z) and 0 < z <= top):
                raise ValueError(f"hold_height = {hold_height!r} m is outside (0, box top - 2.5 d] = (0, {top:g}] m")
            hold = {"recycle_z": z, "recycle_hold": True}
        if _is_conical(self.geometry):
            return Discharge(mode="recycle", outlet_z=self.outlet_z, recycle_lo=(-b, -b), recycle_hi=(b, b),
                             recycle_radius=b - gap, seed=seed, **hold)
        return Discharge(mode="recycle", outlet_z=self.outlet_z, recycle_lo=(-b + gap, 0.0),
                         recycle_hi=(b - gap, self.geometry.depth), seed=seed, **hold)

    def simulation_params(self, dt: float | None = None, **kw):
        """`dem.params.SimulationParams` with this hopper's box and periodicity (dt [s]; None = the
        Rayleigh default of `SimulationParams`)."""
        from dem.params import SimulationParams

        return SimulationParams(dt=dt, box_lo=self.box_lo, box_hi=self.box_hi, periodic=self.periodic, **kw)


def dem_hopper(geometry, particle_diameter: float, walls: str = "analytic", mesh_size: float | None = None,
               n_around: int | None = None, headroom: float | None = None, material: int = 0,
               outlet_z: float | None = None) -> DemHopper:
    """Build the DEM description of ``geometry`` for particles of (largest) diameter
    ``particle_diameter`` [m]. ``headroom`` [m] above the bin top stays inside the domain for
    pouring and recycling (default max(0.5 H, 20 d)). ``outlet_z`` [m] is the height below which
    a particle centre has left through the outlet (default -`OUTLET_DEPTH` d; at most -d/2, so the
    whole particle is below the outlet plane z = 0); the box floor is 4 d lower."""
    d = float(particle_diameter)
    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"particle_diameter = {particle_diameter!r} must be finite and > 0")
    if geometry.outlet_size <= d:
        raise ValueError(f"particle_diameter = {d} m does not pass the outlet (outlet size "
                         f"{geometry.outlet_size} m)")
    H = geometry.top_height
    head = max(0.5 * H, 20 * d) if headroom is None else float(headroom)
    if not head > 0:
        raise ValueError(f"headroom = {headroom!r} must be > 0")
    b = 0.5 * geometry.bin_size
    outlet_z = -OUTLET_DEPTH * d if outlet_z is None else float(outlet_z)
    if not (math.isfinite(outlet_z) and outlet_z <= -0.5 * d):
        raise ValueError(f"outlet_z = {outlet_z!r} m must be finite and <= -d/2 = {-0.5 * d:g} m "
                         "(the whole particle below the outlet plane z = 0)")
    if _is_conical(geometry):
        lo = (-b - 2 * d, -b - 2 * d, outlet_z - 4 * d)
        hi = (b + 2 * d, b + 2 * d, H + head)
        periodic = (False, False, False)
    else:
        lo = (-b - 2 * d, 0.0, outlet_z - 4 * d)
        hi = (b + 2 * d, float(geometry.depth), H + head)
        periodic = (False, True, False)
    ws = hopper_walls(geometry, walls, mesh_size=mesh_size, n_around=n_around, material=material)
    return DemHopper(geometry, ws, d, lo, hi, periodic, outlet_z)


# ------------------------------------------------------------------------------ pour and settle
def settle(sim, max_time: float, rms_speed: float = SETTLE_SPEED, chunk_time: float = 0.02,
           progress: bool = False) -> float:
    """Run in chunks of ``chunk_time`` [s] until the rms particle speed is below ``rms_speed``
    [m/s] or ``max_time`` [s] of simulated time have passed; returns the final rms speed.
    The speed is checked after each chunk (at least one chunk runs when ``max_time`` > 0)."""
    dt = sim.params.dt
    chunk = max(1, int(round(chunk_time / dt)))
    t_end = sim.time + max_time
    rms = rms_velocity(sim)
    while sim.time < t_end:
        sim.run(chunk, progress=progress)
        rms = rms_velocity(sim)
        if rms < rms_speed:
            break
    return rms


def rms_velocity(sim) -> float:
    """Root-mean-square particle speed sqrt(2 E_kin / M) [m/s] (0 without particles)."""
    mass = float(np.sum(sim.state.mass))
    return math.sqrt(2.0 * sim.kinetic_energy() / mass) if mass > 0 else 0.0


def _materials_list(materials):
    return list(materials) if isinstance(materials, (list, tuple)) else [materials]


def pour_in_layers(hopper: DemHopper, materials, dt: float, radii, *, seed: int = 0, fraction: float = 0.3,
                   discharge: str = "remove", settle_time: float = 0.5, rms_speed: float = SETTLE_SPEED,
                   pairs=(), progress: bool = False, info: dict | None = None, **sim_kw):
    """Pour particles of the given radii [m] into the closed hopper in layers, settling each.

    Each layer takes as many particles as fit at random (overlap-free, ``fraction`` of the free
    volume) in the hopper interior above the settled bed, then settles (`settle`: at most
    ``settle_time`` [s] or until the rms speed is below ``rms_speed`` [m/s]); ``info["batches"]``
    receives the layer sizes. Particles are of material 0 (``materials[0]``'s particle density).
    Returns the `dem.simulation.Simulation` (plug closed; `run_discharge` opens it). ``sim_kw``
    go to SimulationParams (contact_model, n_threads, rayleigh_fraction, ...).
    """
    from dem.simulation import Simulation
    from dem.state import ParticleState

    radii = _check_radii(hopper, radii)
    materials = _materials_list(materials)
    density = materials[0].particle_density
    params = hopper.simulation_params(dt, **sim_kw)
    per = np.asarray(hopper.periodic)
    fraction = min(float(fraction), RSA_MAX_FRACTION)
    if not fraction > 0:
        raise ValueError(f"fraction = {fraction!r} must be > 0")
    H = hopper.geometry.top_height + 0.8 * (hopper.box_hi[2] - hopper.geometry.top_height)
    volumes = 4.0 / 3.0 * np.pi * radii**3
    sim = None
    x_all = np.zeros((0, 3))
    v_all = np.zeros((0, 3))
    w_all = np.zeros((0, 3))
    batches = []
    while len(x_all) < radii.size:
        # the next layer: as many particles as fit at `fraction` in the space above the bed
        z_lo = 0.0 if sim is None else float((sim.state.x[:, 2] + sim.state.radius).max())
        if z_lo >= H - 2 * radii.max():
            raise ValueError(f"radii: the hopper is full (bed top {z_lo:.4g} m) with {len(x_all)} of "
                             f"{radii.size} particles poured; use fewer particles or a taller bin")
        region = _region_above(hopper, z_lo, H)
        start = len(x_all)
        stop = start + int(np.searchsorted(np.cumsum(volumes[start:]), fraction * region.volume(), side="right"))
        if stop == start:
            raise ValueError(f"radii: no room above the bed (top {z_lo:.4g} m) for particle {start}")
        idx = np.arange(start, stop)
        batches.append(len(idx))
        x_new = random_packing(region, radii[idx], seed=seed + len(batches), walls=hopper.walls,
                               obstacles_x=x_all if len(x_all) else None,
                               obstacles_radius=radii[: len(x_all)] if len(x_all) else None,
                               periodic=per, period=hopper.period)
        x_all = np.vstack([x_all, x_new])
        v_all = np.vstack([v_all, np.zeros_like(x_new)])
        w_all = np.vstack([w_all, np.zeros_like(x_new)])
        state = ParticleState.polydisperse(x_all, radii[: len(x_all)], density, v=v_all, omega=w_all)
        sim = Simulation(state, materials, params, walls=hopper.walls, discharge=hopper.discharge(discharge, seed),
                         pairs=pairs)
        settle(sim, settle_time, rms_speed=rms_speed, progress=progress)
        if sim.state.n_particles != len(x_all) or sim.n_escaped:
            raise RuntimeError(f"pour_in_layers: {sim.n_escaped} particles escaped while settling layer "
                               f"{len(batches)}")
        order = np.argsort(sim.state.ids)
        x_all = sim.state.x[order].copy()
        v_all = sim.state.v[order].copy()
        w_all = sim.state.omega[order].copy()
    if info is not None:
        info["batches"] = batches
    return sim


def pour_column(hopper: DemHopper, materials, dt: float, radii, z_top: float, *, seed: int = 0,
                discharge: str = "recycle", wall_clearance: float | None = None, pairs=(),
                velocity=(0.0, 0.0, 0.0), hold_height: float | None = None, **sim_kw):
    """Place all particles at once, at random and overlap-free, in the hopper interior continued
    up to ``z_top`` [m] (a loose column; `column_height` gives the height for a solid fraction),
    with the initial ``velocity`` [m/s]. Returns the `dem.simulation.Simulation`, unsettled,
    plug closed (`run_discharge` settles and opens it). Particles are of material 0.
    ``discharge``, ``wall_clearance``, ``hold_height``: as `DemHopper.discharge`."""
    from dem.simulation import Simulation
    from dem.state import ParticleState

    radii = _check_radii(hopper, radii)
    materials = _materials_list(materials)
    x = random_packing(hopper.interior(z_top), radii, seed=seed, walls=hopper.walls,
                       periodic=hopper.periodic, period=hopper.period)
    v = np.tile(np.asarray(velocity, dtype=np.float64).reshape(3), (len(x), 1))
    state = ParticleState.polydisperse(x, radii, materials[0].particle_density, v=v)
    params = hopper.simulation_params(dt, **sim_kw)
    return Simulation(state, materials, params, walls=hopper.walls,
                      discharge=hopper.discharge(discharge, seed=seed, wall_clearance=wall_clearance,
                                                 hold_height=hold_height),
                      pairs=pairs)


def _check_radii(hopper: DemHopper, radii) -> np.ndarray:
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    if radii.size and 2 * radii.max() > hopper.particle_diameter * (1 + 1e-12):
        raise ValueError(f"radii: largest diameter {2 * radii.max()} m exceeds the hopper's "
                         f"particle_diameter {hopper.particle_diameter} m")
    return radii


def hopper_capacity(geometry, particle_diameter: float, solid_fraction: float = 0.6) -> int:
    """Number of spheres of diameter ``particle_diameter`` [m] that fill the hopper up to the top
    of the bin at ``solid_fraction`` (a plane hopper: its slab of thickness ``depth``)."""
    if not 0 < solid_fraction < 1:
        raise ValueError(f"solid_fraction = {solid_fraction!r} must be in (0, 1)")
    v_particle = math.pi / 6 * particle_diameter**3
    return int(round(solid_fraction * _volume(geometry) / v_particle))


def column_height(geometry, n_particles: int, particle_diameter: float, solid_fraction: float) -> float:
    """Height [m] of the hopper interior (continued above the bin) that holds ``n_particles``
    spheres at ``solid_fraction``; at least the top of the bin."""
    v_particle = math.pi / 6 * particle_diameter**3
    B, zt = geometry.bin_size, geometry.transition_height
    section = math.pi * B**2 / 4 if _is_conical(geometry) else B * float(geometry.depth)
    hopper_volume = _volume(geometry) - section * geometry.bin_height
    return zt + max(geometry.bin_height, (n_particles * v_particle / solid_fraction - hopper_volume) / section)


def _volume(geometry) -> float:
    return geometry.volume if _is_conical(geometry) else geometry.area * float(geometry.depth)


def _region_above(hopper: DemHopper, z_lo: float, z_hi: float):
    """The hopper interior between z_lo and z_hi (the space above the settled bed)."""
    full = hopper.interior(z_hi)
    if z_lo <= 0.0:
        return full
    z = np.asarray(full.z)
    w = np.asarray(full.radius if isinstance(full, RevolvedRegion) else full.half_width)
    keep = z > z_lo
    z_new = np.concatenate([[z_lo], z[keep]])
    w_new = np.concatenate([[np.interp(z_lo, z, w)], w[keep]])
    if isinstance(full, RevolvedRegion):
        return RevolvedRegion(z_new, w_new)
    return WedgeRegion(z_new, w_new, full.y_min, full.y_max)


# ------------------------------------------------------------------------------- discharge rate
def discharge_rate(record, t_start: float, t_end: float, n_batches: int = 4) -> tuple[float, float]:
    """Discharge rate [kg/s] over [t_start, t_end] and its standard error.

    The rate is the least-squares slope of the cumulative discharged mass against time of the
    discharge events in the window; the error is the batch-means error: the standard deviation
    of the slopes of ``n_batches`` equal sub-windows over sqrt(n_batches) (the cumulative mass is
    correlated in time, so the residuals of one fit underestimate the error). NaN when fewer than
    two sub-windows hold 3 events. ``record`` is `Simulation.discharge_record()` ((k, 3): time,
    cumulative mass, count). ValueError with fewer than 3 events in the window."""
    rec = np.asarray(record, dtype=float).reshape(-1, 3)
    t, m = rec[:, 0], rec[:, 1]
    sel = (t >= t_start) & (t <= t_end)
    if sel.sum() < 3:
        raise ValueError(f"record has {int(sel.sum())} discharge events in [{t_start}, {t_end}] s; "
                         "need at least 3 (run longer or widen the window)")
    if int(n_batches) != n_batches or n_batches < 2:
        raise ValueError(f"n_batches = {n_batches!r} must be an integer >= 2")
    edges = np.linspace(t_start, t_end, int(n_batches) + 1)
    parts = []
    for a, b in zip(edges[:-1], edges[1:]):
        s = (t >= a) & (t <= b)
        if s.sum() >= 3:
            parts.append(_slope(t[s], m[s]))
    se = float(np.std(parts, ddof=1) / math.sqrt(len(parts))) if len(parts) > 1 else float("nan")
    return _slope(t[sel], m[sel]), se


def _slope(t, m) -> float:
    tc = t - t.mean()
    return float(tc @ (m - m.mean()) / (tc @ tc))


def bulk_density(sim, z_lo: float, z_hi: float, radius_or_half_width: float) -> float:
    """Bulk density [kg/m^3] of the particles with centres in the bin slice z_lo < z < z_hi
    (inside a cylinder of the given radius, or |x| < half width for a plane slab)."""
    s = sim.state
    sel = (s.x[:, 2] > z_lo) & (s.x[:, 2] < z_hi)
    if sim.params.periodic[1]:
        sel &= np.abs(s.x[:, 0]) < radius_or_half_width
        volume = 2 * radius_or_half_width * (sim.params.box_hi[1] - sim.params.box_lo[1]) * (z_hi - z_lo)
    else:
        sel &= np.hypot(s.x[:, 0], s.x[:, 1]) < radius_or_half_width
        volume = math.pi * radius_or_half_width**2 * (z_hi - z_lo)
    return float(s.mass[sel].sum()) / volume


# ------------------------------------------------------------------------------- the discharge run
@dataclass(frozen=True)
class DischargeProtocol:
    """How a poured hopper is discharged (SI units).

    settle_time [s] - settling run before the stop-at-rest check (>= 0)
    max_settle_time [s] - then `settle` until the rms speed is below ``settle_speed``, at most this
        long (>= 0; 0 = no check)
    settle_speed [m/s] - rest threshold (> 0), default `SETTLE_SPEED`
    transient [s] - after the plug opens, before the measurement window (>= 0)
    window [s] - measurement window (> 0); the run ends at open + transient + window at the latest
    n_snapshots - snapshots (with contacts) spread over the window (0 = none)
    record_interval [s] - time step of the light time series (> 0)
    min_grains - stop early once fewer grains remain in the domain (0 = never; removal mode)
    n_batches - sub-windows of the rate error (`discharge_rate`)
    """

    settle_time: float = 0.0
    max_settle_time: float = 0.0
    settle_speed: float = SETTLE_SPEED
    transient: float = 0.1
    window: float = 0.3
    n_snapshots: int = 0
    record_interval: float = 0.01
    min_grains: int = 0
    n_batches: int = 4

    def __post_init__(self):
        c = "DischargeProtocol"
        for name in ("settle_time", "max_settle_time", "transient"):
            v = getattr(self, name)
            check_range(c, name, v, math.isfinite(v) and v >= 0, "[0, inf) s")
        for name, unit in (("settle_speed", "m/s"), ("window", "s"), ("record_interval", "s")):
            v = getattr(self, name)
            check_range(c, name, v, math.isfinite(v) and v > 0, f"(0, inf) {unit}")
        for name, lo in (("n_snapshots", 0), ("min_grains", 0), ("n_batches", 2)):
            v = getattr(self, name)
            check_range(c, name, v, int(v) == v and v >= lo, f"integer >= {lo}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class DischargeRun:
    """One hopper discharge (`run_discharge`).

    rate, rate_se : [kg/s] over ``window`` (`discharge_rate`; NaN with fewer than 3 events)
    window : (t_start, t_end) [s] · t_open : plug opening time [s] · stopped : "time" | "grains"
    record : (k, 3) discharge events (time [s], cumulative mass [kg], count)
    series : light time series, arrays of equal length: "time" [s], "n_particles",
        "n_above_outlet" (centres above the outlet plane z = 0), "discharged_mass" [kg]
    snapshots : `dem.snapshot.Snapshot` list of the window · settled_rms_speed [m/s]
    """

    rate: float
    rate_se: float
    window: tuple
    t_open: float
    stopped: str
    record: np.ndarray
    series: dict
    snapshots: list
    settled_rms_speed: float

    def series_table(self) -> np.ndarray:
        """The time series as a (k, 4) array, columns as `SERIES_COLUMNS`."""
        return np.column_stack([np.asarray(self.series[c], dtype=float) for c in SERIES_COLUMNS])


SERIES_COLUMNS = ("time", "n_particles", "n_above_outlet", "discharged_mass")


def series_row(sim, outlet_plane_z: float = 0.0) -> tuple:
    """One row of the light time series of ``sim`` (`SERIES_COLUMNS`): time [s], grains in the
    domain, grains with centres above the outlet plane ``outlet_plane_z`` [m] (z = 0 in a
    `dem_hopper`), cumulative discharged mass [kg]."""
    return (float(sim.time), int(sim.state.n_particles),
            int(np.count_nonzero(sim.state.x[:, 2] > outlet_plane_z)), float(sim.discharged_mass))


def run_discharge(sim, protocol: DischargeProtocol = DischargeProtocol(), *, plug: str = PLUG,
                  progress: bool = False) -> DischargeRun:
    """Settle the poured hopper, open the plug, discharge, measure the rate.

    1. settle: ``protocol.settle_time``, then `settle` until the rms speed is below
       ``settle_speed`` (at most ``max_settle_time``);
    2. open the wall ``plug``; discharge (removal or recycling as ``sim.discharge`` says) for
       ``transient`` + ``window``, recording the light time series every ``record_interval``
       and ``n_snapshots`` snapshots over the window; stop early once fewer than ``min_grains``
       grains remain;
    3. the discharge rate over the window (or over what of it ran) by `discharge_rate`.
    """
    p = protocol
    dt = sim.params.dt
    if p.settle_time > 0:
        sim.run(int(round(p.settle_time / dt)), progress=progress)
    rms = rms_velocity(sim)
    if p.max_settle_time > 0 and rms >= p.settle_speed:
        rms = settle(sim, p.max_settle_time, rms_speed=p.settle_speed, chunk_time=0.05, progress=progress)
    sim.open_plug(plug)
    t_open, step_open = sim.time, sim.step_count
    n_transient = int(round(p.transient / dt))
    n_window = int(round(p.window / dt))
    n_end = n_transient + n_window
    every_series = max(1, int(round(p.record_interval / dt)))
    every_snap = max(1, n_window // p.n_snapshots) if p.n_snapshots else 0
    series = [series_row(sim)]
    snapshots = []
    stopped = "time"
    t_window = None
    done = 0
    while done < n_end:
        marks = [n_end, (done // every_series + 1) * every_series]
        if done < n_transient:
            marks.append(n_transient)
        elif every_snap:
            marks.append(n_transient + ((done - n_transient) // every_snap + 1) * every_snap)
        target = min(m for m in marks if m > done)
        sim.run(target - done, progress=progress)
        done = sim.step_count - step_open
        if done == n_transient:
            t_window = sim.time
        if done % every_series == 0 or done == n_end:
            series.append(series_row(sim))
        if every_snap and done > n_transient and (done - n_transient) % every_snap == 0 \
                and len(snapshots) < p.n_snapshots:
            snapshots.append(sim.snapshot())
        if p.min_grains and sim.state.n_particles < p.min_grains:
            stopped = "grains"
            if series[-1][0] != sim.time:
                series.append(series_row(sim))
            break
    if t_window is None:
        t_window = t_open + n_transient * dt if n_transient else t_open
    window = (float(t_window), float(sim.time))
    record = sim.discharge_record()
    try:
        rate, se = discharge_rate(record, *window, n_batches=p.n_batches)
    except ValueError:
        rate, se = float("nan"), float("nan")
    table = np.array(series, dtype=float).reshape(-1, len(SERIES_COLUMNS))
    return DischargeRun(rate=rate, rate_se=se, window=window, t_open=float(t_open), stopped=stopped,
                        record=record, series={c: table[:, k] for k, c in enumerate(SERIES_COLUMNS)},
                        snapshots=snapshots, settled_rms_speed=float(rms))


@dataclass
class DischargeResult:
    """One outlet: rate [kg/s] ± standard error, bulk density [kg/m^3], counts, settings."""

    outlet_size: float
    rate: float
    rate_se: float
    bulk_density: float
    n_particles: int
    n_discharged: int
    n_escaped: int
    window: tuple
    info: dict = field(default_factory=dict)


def measure_discharge(geometry, material, radius: float, n_particles: int, dt: float, *,
                      transient: float = 0.15, window: float = 0.3, walls: str = "analytic",
                      seed: int = 0, progress: bool = False, **sim_kw) -> DischargeResult:
    """Pour ``n_particles`` spheres of ``radius`` [m] in layers (`pour_in_layers`, each layer
    settled), then `run_discharge` with recycling (constant fill level): the rate over
    ``window`` [s] after a ``transient`` [s]; the bulk density [kg/m^3] of the settled bed."""
    hop = dem_hopper(geometry, 2 * radius, walls=walls)
    sim = pour_in_layers(hop, material, dt, np.full(n_particles, radius), seed=seed, discharge="recycle",
                         progress=progress, **sim_kw)
    b = 0.5 * geometry.bin_size
    zt = geometry.transition_height
    bed_top = float(np.percentile(sim.state.x[:, 2], 95))
    rho_b = bulk_density(sim, zt + 2 * radius * 2, max(bed_top - 4 * radius, zt + 8 * radius), b - 4 * radius)
    run = run_discharge(sim, DischargeProtocol(transient=transient, window=window), progress=progress)
    if not math.isfinite(run.rate):
        raise ValueError(f"measure_discharge: fewer than 3 discharge events in the window {run.window} s")
    return DischargeResult(geometry.outlet_size, run.rate, run.rate_se, rho_b, n_particles, int(sim.n_discharged),
                           int(sim.n_escaped), run.window, {"dt": dt, "bed_top": bed_top, "walls": walls})

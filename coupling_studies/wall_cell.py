"""The wall-friction cells: μ_w of the grains on a flat wall of the wall material (DESIGN §7).

A layer of ``layer_height`` grain diameters (monodisperse, as the hoppers' grains) on a flat
wall, periodic in x and y, its top free; the wall material is the grain material with the
particle–wall friction ``wall_friction`` (set for the pair explicitly). μ_w = Σ F_x / Σ F_z of
the wall contacts. Two ways to drive it:

* **Tilted driving levels** (`WallFrictionOptions`, `wall_friction_levels`; the calibration's
  default): the settled layer under g tilted beyond the sliding threshold, one run per tilt. The
  layer accelerates from rest for the whole run, so μ_w is that of a layer starting to slide
  (its grains do not have time to start rolling), at the slip velocity the run reaches.
* **Steady sliding at a controlled slip velocity** (`SteadyWallOptions`, `steady_wall_friction`):
  the normal body force g_n = P A / M presses the layer (A the wall area, M the layer's mass), so
  that at steady state the wall's normal stress is the imposed P exactly; the tangential body
  force g_x is a controller that holds the layer's centre-of-mass velocity at V = S √(P/ρ_s), the
  slip number S given. Every ``control_interval`` t_i (t_i = d / √(P/ρ_s)),
  g_x ← g_x + ½ (−ΔV_cm/Δt + (V − V_cm)/τ_c), τ_c = ``control_time`` t_i: the first term keeps the
  momentum balance (g_x follows the wall's friction force per unit mass), the second pulls V_cm to
  V within τ_c. The body force is changed by continuing the run from its `state_dict` with the new
  gravity (contact history kept). At steady state the mean drive equals the wall friction, so the
  cell measures μ_w twice: from the wall contacts (``mu_w``) and from the momentum balance of the
  drive, (⟨g_x⟩ − ΔV_cm/T)/g_n over the window T (``mu_w_drive``); they agree to the window's
  momentum change.

  Each level starts from the same settled layer at rest (g_x = ½ μ_pw g_n), runs until the layer
  has slipped ``settle_slip`` d (at least ``settle_min`` t_i), then records a window of
  ``window_slip`` d of slip (at least ``window_min`` t_i), one sample every ``sample_interval``
  t_i: the ratio of the wall forces, the slip velocity of the wall grains (centres within 0.6 d
  of the wall: the first layer) and their contact-point slip v_x − r ω_y. **Steady**: the criterion
  of `dem.rheometer.steadiness` on μ_w (tolerance ``mu_tolerance``), on the slip velocity
  (relative ``slip_tolerance``) and on the rolling fraction (``rolling_tolerance``), with at least
  ``min_independent`` independent samples of μ_w; a window that is not steady is extended by
  ``extend_fraction`` of itself (the earlier part becomes settling) up to ``max_window_factor``
  windows; a level still not steady is returned flagged. Errors are those of the means of the
  correlated series (`dem.rheometer.mean_and_error`).

  **Two states.** The first layer either slides on the wall without rolling (its grains locked
  into the layer above: ``rolling_fraction`` = 1 − contact slip / slip velocity ≈ 0, μ_w → the
  particle–wall friction) or rolls between the wall and the layer above (rolling fraction ~0.7,
  μ_w well below it). Which one a run reaches depends on the packing and the seed, not on S alone
  (docs/calibration.md): a level is labelled ``state`` "rolling" above a rolling fraction of
  ``ROLLING_STATE`` and "sliding" below, and the summary gives each state's mean beside the mean
  over all levels.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from dem.params import check_range
from hopperfem.constants import STANDARD_GRAVITY

#: rolling fraction (1 − contact-point slip / slip velocity of the first layer) above which a
#: steady level's first layer is labelled "rolling"; the two states measured sit near 0 and 0.7
ROLLING_STATE = 0.3


@dataclass(frozen=True)
class WallFrictionOptions:
    """The wall-friction cell: a layer of ``layer_height`` d on a flat wall (wall material: the
    grain material with ``wall_friction`` as its friction; the pair friction is set explicitly),
    body force of magnitude g tilted beyond the sliding threshold, so the layer slides; one run
    of ``run_time`` [s] per driving level (tilt) in ``angles_deg``, each from the same settled
    layer, the last ``average_fraction`` averaged. ``angle_deg`` is the tilt of the single-level
    `wall_friction`."""

    wall_friction: float = 0.3
    layer_height: float = 6.0
    length_x: float = 8.0
    length_y: float = 5.0
    angle_deg: float = 35.0
    run_time: float = 0.25
    average_fraction: float = 0.5
    angles_deg: tuple = (25.0, 35.0, 45.0)

    def __post_init__(self):
        check_range("WallFrictionOptions", "wall_friction", self.wall_friction, 0 <= self.wall_friction < 5, "[0, 5)")
        check_range("WallFrictionOptions", "angle_deg", self.angle_deg, 0 < self.angle_deg < 80, "(0, 80) deg")
        check_range("WallFrictionOptions", "angles_deg", self.angles_deg,
                    len(self.angles_deg) >= 1 and all(0 < a < 80 for a in self.angles_deg),
                    "non-empty, each in (0, 80) deg")
        object.__setattr__(self, "angles_deg", tuple(float(a) for a in self.angles_deg))



def _wall_layer(options: WallFrictionOptions, cell, n_threads: int, seed: int):
    """The settled layer on the flat wall: (simulation, materials, params, walls, pairs, box)."""
    from dem.insertion import Box, random_packing
    from dem.params import PairProperties, SimulationParams
    from dem.simulation import Simulation
    from dem.state import ParticleState
    from dem.walls import WallSet

    d, mat = cell.diameter, cell.material
    Lx, Ly = options.length_x * d, options.length_y * d
    n = int(round(0.58 * Lx * Ly * options.layer_height * d / (math.pi / 6 * d**3)))
    fill_h = n * (math.pi / 6 * d**3) / (0.25 * Lx * Ly)
    top = fill_h + 6 * d
    walls = WallSet.box((0.0, 0.0, 0.0), (Lx, Ly, top), open_faces=("x-", "x+", "y-", "y+", "z+"), material=1)
    x = random_packing(Box((0.0, 0.0, 0.55 * d), (Lx, Ly, fill_h)), np.full(n, 0.5 * d), seed=seed, walls=walls,
                       periodic=(True, True, False), period=(Lx, Ly, 1.0))
    wall_mat = dataclasses.replace(mat, friction=options.wall_friction)
    dt = cell.rayleigh_fraction * mat.rayleigh_time(0.5 * d) * 0.999
    params = SimulationParams(dt=dt, box_lo=(0.0, 0.0, -d), box_hi=(Lx, Ly, top), periodic=(True, True, False),
                              gravity=(0.0, 0.0, -STANDARD_GRAVITY), rayleigh_fraction=cell.rayleigh_fraction,
                              n_threads=n_threads, contact_model=cell.contact_model)
    pairs = [PairProperties(0, 1, friction=options.wall_friction)]
    sim = Simulation(ParticleState.monodisperse(x, 0.5 * d, mat.density), [mat, wall_mat], params, walls=walls,
                     pairs=pairs)
    sim.run(int(round(0.1 / dt)))  # settle under vertical gravity
    return sim, [mat, wall_mat], params, walls, pairs, (Lx, Ly)


def _wall_level(options: WallFrictionOptions, cell, layer, angle_deg: float) -> dict:
    """One driving level of the wall cell: the settled layer under g tilted by ``angle_deg``."""
    from dem.simulation import Simulation

    sim0, mats, params, walls, pairs, (Lx, Ly) = layer
    d, g = cell.diameter, STANDARD_GRAVITY
    t = math.radians(angle_deg)
    sim = Simulation(sim0.state.copy(), mats, dataclasses.replace(
        params, gravity=(g * math.sin(t), 0.0, -g * math.cos(t))), walls=walls, pairs=pairs)
    dt = params.dt
    n_total = int(round(options.run_time / dt))
    n_win = int(round(options.average_fraction * n_total))
    sim.run(n_total - n_win)
    rows = []

    def grab(s):
        snap = s.snapshot()
        f = snap.wall_force
        low = snap.x[:, 2] < 1.0 * d
        rows.append((float(f[:, 0].sum()), float(f[:, 2].sum()),
                     float(np.mean(snap.v[low, 0])) if low.any() else 0.0))

    sim.run(n_win, callback=grab, every=max(1, n_win // 24))
    r = np.array(rows)
    ratio = np.abs(r[:, 0]) / np.maximum(r[:, 1], 1e-300)
    batches = np.array_split(np.arange(len(r)), 6)
    rb = np.array([np.abs(r[b, 0]).sum() / r[b, 1].sum() for b in batches])
    slip = float(np.mean(r[:, 2]))
    sigma_n = float(np.mean(r[:, 1]) / (Lx * Ly))
    # sliding: the grains touching the wall move along it faster than 0.1 sqrt(g d) at the end
    sliding = bool(r[-1, 2] > 0.1 * math.sqrt(g * d))
    return {"mu_w": float(np.abs(r[:, 0]).sum() / r[:, 1].sum()), "mu_w_err": float(np.std(rb, ddof=1) / math.sqrt(len(rb))),
            "mu_w_spread": float(np.std(ratio)), "slip_velocity": slip,
            "slip_velocity_range": [float(r[0, 2]), float(r[-1, 2])],
            "slip_number": slip / math.sqrt(max(sigma_n, 1e-300) / cell.material.density),
            "sliding": sliding, "normal_stress": sigma_n, "angle_deg": float(angle_deg),
            "wall_particle_friction": options.wall_friction}


def wall_friction(options: WallFrictionOptions, cell, n_threads: int = 1, seed: int = 1) -> dict:
    """μ_w = Σ F_t / Σ F_n of the wall contacts while the layer slides at one tilt
    (``options.angle_deg``; see the module doc). Returns {"mu_w", "mu_w_err" (batch means),
    "slip_velocity" [m/s], "sliding", "normal_stress" [Pa], ...}."""
    return _wall_level(options, cell, _wall_layer(options, cell, n_threads, seed), options.angle_deg)


def wall_friction_levels(options: WallFrictionOptions, cell, n_threads: int = 1, seed: int = 1) -> dict:
    """μ_w at every driving level of ``options.angles_deg`` (one settled layer, a run per tilt;
    the layer slides faster the steeper the tilt) and the value the continuum uses: the mean over
    the sliding levels, its error the larger of the mean's error and the standard deviation of
    the levels (the continuum's wall law has one μ_w for all slip velocities, so the spread over
    the driving levels is part of its uncertainty). Returns the summary dict with ``levels``."""
    layer = _wall_layer(options, cell, n_threads, seed)
    levels = [_wall_level(options, cell, layer, a) for a in options.angles_deg]
    use = [lv for lv in levels if lv["sliding"]] or levels
    m = np.array([lv["mu_w"] for lv in use])
    e = np.array([lv["mu_w_err"] for lv in use])
    mean = float(np.mean(m))
    err = float(math.sqrt(np.sum(e**2)) / len(use))
    if len(use) > 1:
        err = max(err, float(np.std(m, ddof=1)))
    slips = [lv["slip_velocity"] for lv in use]
    return {"mu_w": mean, "mu_w_err": err, "levels": levels, "n_levels_used": len(use),
            "slip_velocity": float(np.mean(slips)), "slip_velocity_span": [float(min(slips)), float(max(slips))],
            "sliding": all(lv["sliding"] for lv in levels),
            "normal_stress": float(np.mean([lv["normal_stress"] for lv in use])),
            "wall_particle_friction": options.wall_friction,
            "value": "mean over the sliding levels; error max(error of the mean, standard deviation of the levels)"}




@dataclass(frozen=True)
class SteadyWallOptions:
    """Steady sliding of the wall cell at imposed normal stress and controlled slip velocity (the
    module doc). ``wall_friction`` the particle–wall friction; ``pressure`` [Pa] the wall's normal
    stress P; ``slip_numbers`` the levels S = V / √(P/ρ_s); layer and box in grain diameters;
    the times in inertial times t_i = d/√(P/ρ_s), the slips in grain diameters."""

    wall_friction: float = 0.3
    pressure: float = 500.0
    slip_numbers: tuple = (0.01, 0.03, 0.1, 0.3, 1.0)
    layer_height: float = 6.0
    length_x: float = 8.0
    length_y: float = 5.0
    sample_interval: float = 0.5
    control_interval: float = 2.0
    control_time: float = 5.0
    settle_slip: float = 10.0
    settle_min: float = 50.0
    window_slip: float = 20.0
    window_min: float = 100.0
    extend_fraction: float = 0.5
    max_window_factor: float = 3.0
    mu_tolerance: float = 0.02
    slip_tolerance: float = 0.05
    rolling_tolerance: float = 0.1
    min_independent: float = 10.0

    def __post_init__(self):
        c = "SteadyWallOptions"
        finite = lambda v: isinstance(v, (int, float)) and math.isfinite(v)  # noqa: E731
        check_range(c, "wall_friction", self.wall_friction, finite(self.wall_friction) and 0 <= self.wall_friction < 5,
                    "[0, 5)")
        check_range(c, "pressure", self.pressure, finite(self.pressure) and self.pressure > 0, "(0, inf) Pa")
        check_range(c, "slip_numbers", self.slip_numbers,
                    len(self.slip_numbers) >= 1 and all(finite(s) and 0 < s <= 10 for s in self.slip_numbers),
                    "non-empty, each in (0, 10]")
        object.__setattr__(self, "slip_numbers", tuple(float(s) for s in self.slip_numbers))
        check_range(c, "layer_height", self.layer_height, finite(self.layer_height) and self.layer_height >= 3,
                    "[3, inf) diameters")
        for name in ("length_x", "length_y"):
            check_range(c, name, getattr(self, name), finite(getattr(self, name)) and getattr(self, name) >= 3,
                        "[3, inf) diameters (the periodic box must hold 3 grains)")
        for name in ("sample_interval", "control_time", "settle_slip", "window_slip", "window_min", "extend_fraction"):
            check_range(c, name, getattr(self, name), finite(getattr(self, name)) and getattr(self, name) > 0, "(0, inf)")
        check_range(c, "settle_min", self.settle_min, finite(self.settle_min) and self.settle_min >= 0, "[0, inf)")
        check_range(c, "control_interval", self.control_interval,
                    finite(self.control_interval) and self.control_interval >= self.sample_interval
                    and self.control_interval <= 0.5 * self.control_time,
                    f"[sample_interval, control_time / 2] = [{self.sample_interval}, {0.5 * self.control_time}] t_i "
                    "(the controller is stable when it corrects more slowly than it samples)")
        check_range(c, "max_window_factor", self.max_window_factor, finite(self.max_window_factor)
                    and self.max_window_factor >= 1, "[1, inf)")
        for name in ("mu_tolerance", "slip_tolerance", "rolling_tolerance", "min_independent"):
            check_range(c, name, getattr(self, name), finite(getattr(self, name)) and getattr(self, name) >= 0,
                        "[0, inf)")


class _Drive:
    """The controlled layer of one level: the simulation, its drive g_x and the samples."""

    def __init__(self, o: SteadyWallOptions, cell, layer, slip_number: float):
        sim0, mats, params, walls, pairs, (Lx, Ly) = layer
        self.o, self.cell, self.walls = o, cell, walls
        rho, d = cell.material.density, cell.diameter
        self.mass = float(sim0.state.mass.sum())
        self.area = Lx * Ly
        self.g_n = o.pressure * self.area / self.mass
        self.t_i = d / math.sqrt(o.pressure / rho)
        self.V = slip_number * math.sqrt(o.pressure / rho)
        self.dt = params.dt
        self.n_sample = max(1, int(round(o.sample_interval * self.t_i / self.dt)))
        self.samples_per_control = max(1, int(round(o.control_interval / o.sample_interval)))
        self.g_x = 0.5 * o.wall_friction * self.g_n
        self.sim = self._with_drive(sim0)
        self.v_prev = self.v_cm()
        self.rows = []  # (t, V_cm, g_x, F_x, F_z, slip velocity, contact slip)

    def _with_drive(self, sim):
        from dem.simulation import Simulation

        state = sim.state_dict()
        state["meta"]["params"]["gravity"] = [self.g_x, 0.0, -self.g_n]
        return Simulation.from_state_dict(state, walls=self.walls)

    def v_cm(self) -> float:
        s = self.sim.state
        return float(np.dot(s.mass, s.v[:, 0]) / self.mass)

    def advance(self, n_samples: int):
        d = self.cell.diameter
        for _ in range(n_samples):
            self.sim.run(self.n_sample)
            snap = self.sim.snapshot()
            f = snap.wall_force
            first = snap.x[:, 2] < 0.6 * d
            vx = snap.v[first, 0]
            contact = vx - snap.radius[first] * snap.omega[first, 1]
            self.rows.append((self.sim.time, self.v_cm(), self.g_x, float(f[:, 0].sum()), float(f[:, 2].sum()),
                              float(vx.mean()) if vx.size else 0.0, float(contact.mean()) if vx.size else 0.0))
            if len(self.rows) % self.samples_per_control == 0:
                v = self.v_cm()
                span = self.samples_per_control * self.n_sample * self.dt
                self.g_x += 0.5 * (-(v - self.v_prev) / span + (self.V - v) / (self.o.control_time * self.t_i))
                self.v_prev = v
                self.sim = self._with_drive(self.sim)


def _steady_level(o: SteadyWallOptions, cell, layer, slip_number: float, seed: int) -> dict:
    from dem.rheometer import mean_and_error, steadiness

    t0 = time.perf_counter()
    drv = _Drive(o, cell, layer, slip_number)
    d, t_i, V = cell.diameter, drv.t_i, drv.V
    per_sample = o.sample_interval * t_i
    settle = max(o.settle_min * t_i, o.settle_slip * d / V)
    window = max(o.window_min * t_i, o.window_slip * d / V)
    n_settle = max(1, int(math.ceil(settle / per_sample)))
    n_win = max(8, int(math.ceil(window / per_sample)))
    n_cap = int(math.floor(o.max_window_factor * n_win))
    chunk = max(1, int(round(o.extend_fraction * n_win)))
    drv.advance(n_settle + n_win)
    recorded = n_win
    while True:
        r = np.array(drv.rows[-n_win:])
        mu = -r[:, 3] / np.maximum(r[:, 4], 1e-300)  # the wall pushes back: -F_x along the drive
        slip = r[:, 5]
        rolling = 1.0 - r[:, 6] / np.where(np.abs(slip) > 0, slip, 1.0)
        steady, trends = steadiness(r[:, 0], {"mu_w": mu, "slip_velocity": slip, "rolling_fraction": rolling},
                                    {"mu_w": o.mu_tolerance, "rolling_fraction": o.rolling_tolerance},
                                    {"slip_velocity": o.slip_tolerance}, {"mu_w": o.min_independent})
        if steady or recorded + chunk > n_cap:
            break
        drv.advance(chunk)
        recorded += chunk
    mu_w = float(-r[:, 3].sum() / r[:, 4].sum())
    _, mu_err, tau = mean_and_error(mu)
    span = float(r[-1, 0] - r[0, 0]) + per_sample
    v_start = float(drv.rows[-n_win - 1][1])
    mu_drive = float((r[:, 2].mean() - (r[-1, 1] - v_start) / span) / drv.g_n)
    slip_v, slip_err, _ = mean_and_error(slip)
    roll, roll_err, _ = mean_and_error(rolling)
    sigma_n, sigma_err, _ = mean_and_error(r[:, 4] / drv.area)
    return {"seed": int(seed), "slip_number_target": float(slip_number), "plug_velocity_target": V,
            "mu_w": mu_w, "mu_w_err": float(mu_err), "mu_w_drive": mu_drive,
            "plug_velocity": float(r[:, 1].mean()), "slip_velocity": slip_v, "slip_velocity_err": float(slip_err),
            "slip_number": slip_v / math.sqrt(o.pressure / cell.material.density),
            "rolling_fraction": roll, "rolling_fraction_err": float(roll_err),
            "state": "rolling" if roll > ROLLING_STATE else "sliding",
            "normal_stress": sigma_n, "normal_stress_err": float(sigma_err), "steady": bool(steady), "trends": trends,
            "window_inertial_times": span / t_i, "window_slip_d": float(r[:, 1].mean()) * span / d,
            "recorded_inertial_times": recorded * o.sample_interval, "mu_w_correlation_samples": float(tau),
            "seconds": time.perf_counter() - t0}


def level_summary(levels) -> dict:
    """Per state ("rolling", "sliding") and over "all" of ``levels`` (steady ones only): n, mean
    μ_w, its standard deviation (None for one level), min and max ({"n": 0} without a level); the
    counts "n_levels", "n_steady" and "rolling_share" (None without a steady level)."""
    use = [lv for lv in levels if lv["steady"]]
    out = {"n_levels": len(levels), "n_steady": len(use)}
    for name, sel in (("all", use), ("rolling", [lv for lv in use if lv["state"] == "rolling"]),
                      ("sliding", [lv for lv in use if lv["state"] == "sliding"])):
        m = np.array([lv["mu_w"] for lv in sel])
        out[name] = ({"n": int(m.size), "mean": float(m.mean()), "sd": float(m.std(ddof=1)) if m.size > 1 else None,
                      "min": float(m.min()), "max": float(m.max())} if m.size else {"n": 0})
    out["rolling_share"] = out["rolling"]["n"] / len(use) if use else None
    return out


def steady_wall_friction(options: SteadyWallOptions, cell, seeds=(1, 2), n_threads: int = 1,
                         progress=None) -> dict:
    """μ_w at steady sliding for every slip number of ``options`` and every seed (one settled
    layer per seed, each level from it at rest; module doc). Returns {"levels": [...] (one dict
    per seed and slip number, see `_steady_level`), "mu_w", "mu_w_err": the mean over the steady
    levels and the larger of its error and their standard deviation (the value a continuum with
    one μ_w for every slip velocity would take), "mu_w_rolling", "mu_w_sliding" (each state's mean
    and standard deviation, None without such a level), "rolling_share" (the share of steady
    levels in the rolling state), "n_steady", "normal_stress", "value"}. ``progress`` (callable
    taking a string) is told each level as it finishes."""
    check_range("steady_wall_friction", "seeds", seeds, len(seeds) >= 1 and all(int(s) == s for s in seeds),
                "a non-empty sequence of integers")
    layer_options = WallFrictionOptions(wall_friction=options.wall_friction, layer_height=options.layer_height,
                                        length_x=options.length_x, length_y=options.length_y)
    levels = []
    for seed in seeds:
        layer = _wall_layer(layer_options, cell, n_threads, int(seed))
        for s in options.slip_numbers:
            lv = _steady_level(options, cell, layer, s, int(seed))
            levels.append(lv)
            if progress is not None:
                progress(f"wall cell (steady), seed {seed}, S = {s:g}: mu_w = {lv['mu_w']:.3f} ± {lv['mu_w_err']:.3f} "
                         f"(drive {lv['mu_w_drive']:.3f}), {lv['state']} (rolling fraction {lv['rolling_fraction']:.2f})"
                         f"{'' if lv['steady'] else ', NOT STEADY'}, {lv['seconds']:.0f} s")
    use = [lv for lv in levels if lv["steady"]]
    out = {"levels": levels, "n_steady": len(use), "options": dataclasses.asdict(options), "seeds": [int(s) for s in seeds],
           "value": "mean over the steady levels (seeds x slip numbers); error max(error of the mean, standard "
                    "deviation of the levels)"}
    if not use:
        out.update(mu_w=None, mu_w_err=None, mu_w_rolling=None, mu_w_sliding=None, rolling_share=None,
                   normal_stress=None)
        return out
    m = np.array([lv["mu_w"] for lv in use])
    e = np.array([lv["mu_w_err"] for lv in use])
    err = float(math.sqrt(np.sum(e**2)) / len(use))
    if len(use) > 1:
        err = max(err, float(np.std(m, ddof=1)))

    states = level_summary(levels)

    def state_mean(name):
        q = states[name]
        return {"mu_w": q["mean"], "sd": q["sd"], "n": q["n"]} if q["n"] else None

    out.update(mu_w=float(np.mean(m)), mu_w_err=err, mu_w_rolling=state_mean("rolling"),
               mu_w_sliding=state_mean("sliding"), rolling_share=states["rolling_share"],
               normal_stress=float(np.mean([lv["normal_stress"] for lv in use])))
    return out


def rolling_friction_line(levels) -> dict:
    """The straight line μ_w = a + b f through the steady ``levels`` of `steady_wall_friction`
    (least squares, f the first layer's rolling fraction): {"a", "b", "rms", "n"}. With no
    rolling (f = 0) every wall contact slides, so a is the particle–wall friction if the line
    describes the levels; the hoppers' walls are compared with it at their own rolling fraction
    (docs/calibration.md)."""
    use = [lv for lv in levels if lv["steady"]]
    if len(use) < 3:
        raise ValueError(f"rolling_friction_line: {len(use)} steady levels, at least 3 are needed")
    f = np.array([lv["rolling_fraction"] for lv in use])
    m = np.array([lv["mu_w"] for lv in use])
    (a, b), *_ = np.linalg.lstsq(np.column_stack([np.ones_like(f), f]), m, rcond=None)
    return {"a": float(a), "b": float(b), "rms": float(np.sqrt(np.mean((a + b * f - m) ** 2))), "n": len(use)}


def plot_steady_wall(levels, path, hoppers=None, title: str = "steady wall cell") -> None:
    """Two panels of the steady cell's levels: μ_w against the slip number S (log axis), rolling
    and sliding levels marked apart, error bars; μ_w against the first layer's rolling fraction
    with `rolling_friction_line` (three steady levels or more) and, given ``hoppers`` (a list of
    {"label", "rolling_fraction", "mu_w"}), the hoppers' walls at their own rolling fraction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    for state, fmt in (("rolling", "o"), ("sliding", "s")):
        for steady, face in ((True, None), (False, "none")):
            sel = [lv for lv in levels if lv["state"] == state and lv["steady"] == steady]
            if not sel:
                continue
            lab = f"{state}{'' if steady else ', not steady'}"
            kw = {"mfc": face} if face else {}
            a1.errorbar([lv["slip_number"] for lv in sel], [lv["mu_w"] for lv in sel],
                        yerr=[lv["mu_w_err"] for lv in sel], fmt=fmt, ms=4, label=lab, **kw)
            a2.errorbar([lv["rolling_fraction"] for lv in sel], [lv["mu_w"] for lv in sel],
                        xerr=[lv["rolling_fraction_err"] for lv in sel], yerr=[lv["mu_w_err"] for lv in sel],
                        fmt=fmt, ms=4, label=lab, **kw)
    if sum(lv["steady"] for lv in levels) >= 3:
        line = rolling_friction_line(levels)
        f = np.linspace(0.0, 1.0, 11)
        a2.plot(f, line["a"] + line["b"] * f, "k-",
                label=f"μ_w = {line['a']:.3f} {line['b']:+.3f} f (rms {line['rms']:.3f})")
    if hoppers:
        a2.plot([h["rolling_fraction"] for h in hoppers], [h["mu_w"] for h in hoppers], "r^", ms=6,
                label="DEM hopper walls (mobilised)")
    a1.set_xscale("log")
    a1.set_xlabel("slip number S = v_slip / √(P/ρ_s)")
    a2.set_xlabel("rolling fraction of the first layer f")
    for a in (a1, a2):
        a.set_ylabel("μ_w = Σ F_t / Σ F_n")
        a.legend(fontsize=7)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)

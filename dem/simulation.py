"""The one DEM orchestrator: validates, allocates, steps, rebuilds, removes/recycles, reports.

Length: about 700 lines, one class on purpose: the step loop, the neighbour-list rebuilds, the
particles leaving through the outlet (removal, recycling, the crossing-time record) and the
restart state (`Simulation.state_dict`) all act on the same private per-particle buffers, which
no other module reads or writes.

>>> from dem.params import Material, SimulationParams
>>> from dem.state import ParticleState
>>> from dem.walls import WallSet
>>> glass = Material(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=2500, restitution=0.5, friction=0.5)
>>> state = ParticleState.monodisperse(x, radius=0.002, density=glass.particle_density)
>>> sim = Simulation(state, [glass], SimulationParams(dt=1e-5, box_lo=lo, box_hi=hi),
...                  walls=WallSet.box(lo, hi, open_faces=("z+",)))
>>> sim.run(10_000, progress=True)
>>> snap = sim.snapshot(); sim.save_restart("bed.npz"); sim2 = Simulation.from_restart("bed.npz")
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Callable, Sequence

import numba
import numpy as np

from dem._threading import WorkerPace
from dem.forces import N_WALL_HIST, candidates_chunk, pair_forces, pair_variant, wall_candidates
from dem.integrate import (drift_chunk, drift_chunk_le, finish_chunk, finish_chunks, parallel_advance,
                           serial_advance)
from dem.jit_cache import announce_compilation
from dem.insertion import check_initial_overlap, disc_spots, first_free_spot
from dem.neighbors import NeighborList, min_image
from dem.params import Discharge, Material, PairProperties, SimulationParams, pair_table
from dem.snapshot import Snapshot
from dem.space import BOX_SHEAR_VELOCITY, BOX_SHIFT, BOX_STRAIN_SINCE_BUILD, advance_shift, lees_edwards
from dem.state import ParticleState
from dem.walls import MESH, WallArrays, min_clearance

log = logging.getLogger(__name__)

# recycling: random drop spots tried per height, and how many times the height is raised by one
# diameter among the grains near the drop height (a drop centre within [drop_z, drop_z + 2
# _DROP_LIFTS r]); past that (a fast discharge whose dropped grains fill the band) the height keeps
# rising by one diameter, each spot checked against every grain, up to the top of the box.
_DROP_TRIES = 40
_DROP_LIFTS = 9
#: held recycling (Discharge.recycle_hold): the drop layer's thickness [largest diameters] above
#: the drop height; _DROP_TRIES random spots in it, then the grain waits
_HOLD_LAYER = 2.0
#: held recycling (`Simulation._hold_drop_velocity`): a dropped grain's downward speed over the
#: bed's, the bed taken at solid fraction _HOLD_BED_FRACTION, its flux the discharge over the
#: last _HOLD_RATE_WINDOW seconds; the smallest measured speed-up that holds every hopper of the
#: outlet study (docs/dem.md, held recycling)
_HOLD_SPEEDUP = 2.5
_HOLD_BED_FRACTION = 0.6
_HOLD_RATE_WINDOW = 0.05


class SimulationDiverged(RuntimeError):
    """A velocity became NaN or infinite; carries ``step`` and ``particle`` (index)."""

    def __init__(self, step: int, particle: int, particle_id: int):
        super().__init__(f"DEM diverged at step {step}: particle index {particle} (id {particle_id}) "
                         "has a non-finite velocity or angular velocity (time step too large? overlapping input?)")
        self.step = step
        self.particle = particle
        self.particle_id = particle_id


def _empty_walls() -> WallArrays:
    return WallArrays(np.zeros(0, np.int64), np.zeros((0, 16)), np.zeros((0, 3, 3)),
                      np.zeros(0, np.bool_), np.zeros(1, np.int64), np.zeros(0, np.int64),
                      np.zeros(0, np.int64))


class Simulation:
    """A DEM run: particles + materials + parameters + walls (+ discharge handling).

    Parameters
    ----------
    state (ParticleState) - owned and updated in place by the simulation.
    materials (sequence of Material) - indexed by ``state.material`` and by the walls' material.
    params (SimulationParams)
    walls (dem.walls.WallSet | WallArrays | None)
    discharge (Discharge | None) - outlet handling; None = no outlet (leaving the box is an escape).
    pairs (sequence of PairProperties) - per-material-pair overrides.
    allow_overlap (float) - largest initial pair overlap / smaller radius accepted, in [0, 1)
        (`dem.insertion.check_initial_overlap`: coincident particles never reach the kernels).
    """

    def __init__(self, state: ParticleState, materials: Sequence[Material], params: SimulationParams,
                 walls=None, discharge: Discharge | None = None, pairs: Sequence[PairProperties] = (),
                 wall_names: Sequence[str] | None = None, allow_overlap: float = 0.5):
        announce_compilation((finish_chunk, serial_advance if getattr(params, "n_threads", 1) == 1
                              else parallel_advance))
        if isinstance(state, ParticleState) and isinstance(params, SimulationParams):
            check_initial_overlap(state.x, state.radius, allow_overlap, periodic=params.periodic,
                                  period=np.subtract(params.box_hi, params.box_lo), source="Simulation")
        self._restore(state, materials, params, walls, discharge, pairs, wall_names)
        self._rebuild()
        self._compute_forces(0.0)  # initial forces; dt = 0 leaves the contact history unchanged

    def _restore(self, state, materials, params, walls, discharge, pairs, wall_names, skin=None):
        """Validate and allocate everything (no list build, no force evaluation)."""
        if isinstance(materials, Material):
            materials = [materials]
        self.materials = list(materials)
        for k, m in enumerate(self.materials):
            if not isinstance(m, Material):
                raise ValueError(f"materials[{k}] must be a dem.params.Material, got {type(m).__name__}")
        if not isinstance(params, SimulationParams):
            raise ValueError(f"params must be a SimulationParams, got {type(params).__name__}")
        if not isinstance(state, ParticleState):
            raise ValueError(f"state must be a ParticleState, got {type(state).__name__}")
        if params.dt is None:  # the default time step: rayleigh_fraction x the smallest Rayleigh time
            params = SimulationParams(**{**asdict(params), "dt": params.rayleigh_time_step(
                self.materials, state.radius, state.material)})
        self.params = params
        self.discharge = discharge
        self.pairs = tuple(pairs)
        self.state = state
        n_mat = len(self.materials)
        if state.n_particles and state.material.max() >= n_mat:
            raise ValueError(f"ParticleState.material refers to material {state.material.max()} but only "
                             f"{n_mat} materials were given")
        self._walls = walls if walls is not None and hasattr(walls, "set_active") else None
        if walls is None:
            self.wall_arrays = _empty_walls()
        elif isinstance(walls, WallArrays):
            self.wall_arrays = walls
        else:
            self.wall_arrays = walls.arrays()
        self.wall_names = list(wall_names) if wall_names is not None else (
            list(walls.names) if self._walls is not None else [f"wall{k}" for k in range(len(self.wall_arrays.kind))])
        if len(self.wall_arrays.material) and self.wall_arrays.material.max() >= n_mat:
            raise ValueError(f"a wall uses material {self.wall_arrays.material.max()} but only {n_mat} "
                             "materials were given")
        params.check_time_step(self.materials, state.radius, state.material)
        self.table = pair_table(self.materials, self.pairs)
        r_max = float(state.radius.max()) if state.n_particles else 1e-3
        self.skin = skin if skin is not None else (params.skin if params.skin is not None else 0.5 * r_max)
        self.n_threads = int(params.n_threads)
        # threads per block measured at run time (dem._threading.WorkerPace); None = always n_threads
        self.pace = WorkerPace(self.n_threads) if self.n_threads > 1 else None
        self._box_lo = np.asarray(params.box_lo, np.float64)
        self._box_len = np.asarray(params.box_hi, np.float64) - self._box_lo
        self._periodic = np.asarray(params.periodic, np.bool_)
        self._gravity = np.asarray(params.gravity, np.float64)
        self._check_box()
        self.nlist = NeighborList(self.skin, params.box_lo, params.box_hi, params.periodic)
        self._box = self.nlist.box  # the kernels' box array (dem.space); the shift lives here
        self._box[BOX_SHEAR_VELOCITY] = params.shear_rate * self._box_len[2]
        n = state.n_particles
        self.f = np.zeros((n, 3))
        self.t = np.zeros((n, 3))
        self.wcap = 4
        self.wkey = np.full((n, self.wcap), -1, np.int64)
        self.whist = np.zeros((n, self.wcap, N_WALL_HIST))
        self.ccap = 4  # distinct candidate walls per particle
        self._wcand = np.full((n, self.ccap), -1, np.int64)
        self.escaped_flag = np.zeros(n, np.bool_)
        self._cb_cap = 16
        self._alloc_contact_buffers()
        self.time = 0.0
        self.step_count = 0
        self.n_escaped = 0
        self.escape_log: list[tuple[int, int, str]] = []  # (step, particle id, "box" | "wall")
        self.discharged_mass = 0.0
        self.n_discharged = 0
        self.discharge_log: list[tuple[float, float, int]] = []  # (time, cumulative mass, count)
        self.n_touching = 0
        self.n_rebuilds = 0  # neighbour-list builds so far (diagnostics)
        self._rng = np.random.default_rng(discharge.seed if discharge is not None else 0)
        self._active_seen = self.wall_arrays.active.copy()
        self._outlet_z = discharge.outlet_z if discharge is not None else -math.inf
        self._drop_z = None
        self._waiting = None  # recycled particles waiting for a free drop spot (recycle_hold)
        self._leave_checked = 0.0  # time of the last look for particles below the outlet
        self._last_sort = None
        self._f_buf = None
        self._t_buf = None

    # ------------------------------------------------------------------ setup helpers
    def _check_box(self):
        x = self.state.x
        if not len(x):
            return
        hi = self._box_lo + self._box_len
        for k in range(3):
            if not self._periodic[k] and (x[:, k].min() < self._box_lo[k] or x[:, k].max() > hi[k]):
                raise ValueError(f"particles lie outside SimulationParams box along axis {k}: "
                                 f"[{x[:, k].min():g}, {x[:, k].max():g}] vs [{self._box_lo[k]:g}, {hi[k]:g}]")

    def _alloc_contact_buffers(self):
        c, cap = self.n_threads, self._cb_cap
        self._cb = (np.zeros((c, cap), np.int64), np.zeros((c, cap), np.int64), np.zeros((c, cap), np.int64),
                    np.zeros((c, cap)), np.zeros((c, cap, 3)), np.zeros((c, cap, 3)))
        self._mb = self._cb[1:]  # per-mesh buffers share the candidate buffers' storage
        self._used = np.zeros((c, self.wcap), np.bool_)
        self._hist_tmp = np.zeros((c, N_WALL_HIST))

    def _alloc_force_buffers(self):
        """Per-chunk force/torque buffers; in single-thread mode the one buffer IS f, t
        (pairs accumulate straight into them, then walls and gravity are added in place)."""
        n = self.state.n_particles
        if self.n_threads == 1:
            self._f_buf, self._t_buf = self.f[None], self.t[None]
        else:
            self._f_buf = np.zeros((self.n_threads, n, 3))
            self._t_buf = np.zeros((self.n_threads, n, 3))

    def _grow_wall_slots(self, wcap):
        n = self.state.n_particles
        key = np.full((n, wcap), -1, np.int64)
        hist = np.zeros((n, wcap, N_WALL_HIST))
        key[:, : self.wcap] = self.wkey
        hist[:, : self.wcap] = self.whist
        self.wkey, self.whist, self.wcap = key, hist, wcap
        self._used = np.zeros((self.n_threads, wcap), np.bool_)

    def _set_threads(self, k=None):
        """numba threads for the next parallel kernels: ``k``, else the faster measured count."""
        if k is None:
            k = self.pace.best() if self.pace is not None else self.n_threads
        numba.set_num_threads(max(1, min(k, numba.config.NUMBA_NUM_THREADS)))

    def _permute(self, perm):
        """Reorder every per-particle array in place (new index k holds old particle perm[k])."""
        s = self.state
        for name in ("x", "v", "omega", "radius", "mass", "inertia", "material", "ids"):
            a = getattr(s, name)
            a[...] = a[perm]
        for name in ("f", "t", "wkey", "whist", "_wcand", "escaped_flag"):
            a = getattr(self, name)
            a[...] = a[perm]

    def _rebuild(self, old_to_new=None, reset=None):
        self.n_rebuilds += 1
        s = self.state
        n = s.n_particles
        every = self.params.sort_every
        if every and n > 1 and (self._last_sort is None or self.step_count - self._last_sort >= every):
            perm = self.nlist.spatial_order(s.x, s.radius)
            self._last_sort = self.step_count
            if not np.array_equal(perm, np.arange(n)):
                self._permute(perm)
                inv = np.empty(n, np.int64)
                inv[perm] = np.arange(n)
                n_old = self.nlist.start.shape[0] - 1
                if old_to_new is None:
                    old_to_new = inv if n_old == n else None
                else:
                    old_to_new = np.asarray(old_to_new, np.int64).copy()
                    ok = old_to_new >= 0
                    old_to_new[ok] = inv[old_to_new[ok]]
                if reset is not None:
                    reset = np.asarray(reset)[perm]
        self.nlist.build(s.x, s.radius, old_to_new, reset)
        self._chunks = self.nlist.chunks(self.n_threads)
        n = s.n_particles
        if self._f_buf is None or self._f_buf.shape[1] != n:
            self._alloc_force_buffers()
        self._find_wall_candidates()

    def _find_wall_candidates(self):
        """Each particle's walls (and mesh triangles) within its radius + skin
        (`dem.forces.candidates_chunk`); enlarges the buffers as needed."""
        s, wa = self.state, self.wall_arrays
        n = s.n_particles
        if self._wcand.shape[0] != n:
            self._wcand = np.full((n, self.ccap), -1, np.int64)
        while True:
            if self.n_threads == 1:
                most = candidates_chunk(0, n, s.x, s.radius, self.skin, wa.kind, wa.params, wa.tri, wa.active,
                                        wa.grid_start, wa.grid_items, *(b[0] for b in self._cb), self._wcand)
            else:
                most = wall_candidates(s.x, s.radius, self.skin, wa.kind, wa.params, wa.tri, wa.active,
                                       wa.grid_start, wa.grid_items, *self._cb, self._wcand)
            if most >= 0:
                break
            self._cb_cap *= 2
            self.ccap *= 2
            self._wcand = np.full((n, self.ccap), -1, np.int64)
            self._alloc_contact_buffers()
        if most > self._cb_cap // 2:
            self._cb_cap = 2 * most
            self._alloc_contact_buffers()
        if most > self.wcap:
            self._grow_wall_slots(most + 4)
        self._active_seen = wa.active.copy()

    # ------------------------------------------------------------------ the step
    def _kick_drift(self):
        """First half-kick and drift of every particle before a block of steps (one thread:
        per-particle arithmetic, the same with any number of threads; the blocks' own drifts run
        inside the compiled step loops)."""
        s = self.state
        drift = drift_chunk
        if self.nlist.lees_edwards:
            advance_shift(self._box, self.params.dt)  # the drift moves to the next step's shift
            drift = drift_chunk_le
        return drift(0, s.n_particles, s.x, s.v, s.omega, self.f, self.t, s.mass, s.inertia,
                     self.params.dt, self._box_lo, self._box, self._periodic, self.nlist.x_ref)

    def _compute_forces(self, dt, advance=False):
        """Pair forces, then per particle: sum + gravity + walls, second half-kick and (advance)
        the next first half-kick + drift. Returns (bad index, max disp^2, n outside the box)."""
        s, p, wa = self.state, self.params, self.wall_arrays
        self.n_touching = pair_forces(s.x, s.v, s.omega, s.radius, s.mass, s.inertia, s.material,
                                      self.table, p.contact_code, p.rolling_code, dt, self._box,
                                      self._periodic, self.nlist.start, self.nlist.j_index,
                                      self.nlist.hist, self.nlist.touch, self._chunks, self._f_buf,
                                      self._t_buf)
        args = (self._f_buf, self._t_buf, self.f, self.t, s.x, s.v, s.omega, s.radius, s.mass, s.inertia,
                s.material, self._gravity, self.table, p.contact_code, p.rolling_code, dt, self._wcand,
                wa.kind, wa.params, wa.tri, wa.active, wa.grid_start, wa.grid_items, wa.material,
                self.wkey, self.whist)
        tail = (self.escaped_flag, advance, self._box_lo, self._box, self._periodic,
                self.nlist.x_ref)
        if self.n_threads == 1:
            lost, bad, disp2, n_out = finish_chunk(0, s.n_particles, *args, *self._work_buffers(), *tail)
        else:
            lost, bad, disp2, n_out = finish_chunks(*args, *self._work_buffers(), *tail)
        if lost:
            self._grow_after_lost(lost)
        return bad, disp2, n_out

    def _work_buffers(self):
        """(used, mb_tri, mb_feat, mb_delta, mb_normal, mb_point, hist_tmp) per-chunk scratch of
        the finish pass: all chunks for the parallel kernels, chunk 0's for the serial ones."""
        if self.n_threads == 1:
            return (self._used[0], *(b[0] for b in self._mb), self._hist_tmp[0])
        return (self._used, *self._mb, self._hist_tmp)

    def _grow_after_lost(self, lost):
        log.warning("step %d: %d wall contacts without a history slot; enlarging", self.step_count, lost)
        self._grow_wall_slots(2 * self.wcap)
        self._cb_cap *= 2
        self._alloc_contact_buffers()

    def _advance(self, n_max, disp2, n_out):
        """Up to n_max steps (positions already drifted for the first); see
        dem.integrate.serial_advance for when it stops early. Returns
        (steps, bad, n_escaped, disp2, n_out)."""
        s, p, wa, dt = self.state, self.params, self.wall_arrays, self.params.dt
        if self.n_threads == 1:  # no chunk bounds
            drive, chunks = serial_advance, ()
        else:
            drive, chunks = parallel_advance, (self._chunks,)
        variant = pair_variant(p.contact_code, p.rolling_code, lees_edwards(self._box))
        steps, touching, lost, bad, n_esc, disp2, n_out = drive(
            variant, n_max, (0.5 * self.skin) ** 2, disp2, n_out, s.x, s.v, s.omega, s.radius, s.mass,
            s.inertia, s.material, self.table, p.contact_code, p.rolling_code, dt, self._box_lo,
            self._box, self._periodic, self.nlist.start, self.nlist.j_index, self.nlist.hist,
            self.nlist.touch, *chunks, self._f_buf, self._t_buf, self.f, self.t, self._gravity,
            self._wcand, wa.kind, wa.params, wa.tri, wa.active, wa.grid_start, wa.grid_items,
            wa.material, self.wkey, self.whist, *self._work_buffers(), self.escaped_flag,
            self.nlist.x_ref)
        self.n_touching = touching
        if lost:
            self._grow_after_lost(lost)
        return steps, bad, n_esc, disp2, n_out

    def _prepare(self, disp2, n_out):
        """Between drift and forces: list rebuilds, with the particles that left.

        The list is rebuilt when a particle has moved half a skin since the last build, one is
        outside the box or a wall was switched. Particles below the outlet are taken out (removed
        or recycled) only then: they are far from the bed and fall freely, and a free-falling
        grain moves half a skin within a few tens of steps, so the delay is short, while a
        rebuild for every step in which a grain crosses the outlet made discharges several
        times slower. Their crossing times are logged from their positions (`_handle_leavers`)."""
        if (n_out or disp2 > (0.5 * self.skin) ** 2
                or not np.array_equal(self._active_seen, self.wall_arrays.active)):
            if not self._handle_leavers(self.time + self.params.dt, half_kicked=True):
                self._rebuild()

    def _flush_leavers(self):
        """Take out the particles below the outlet now (synchronized state, positions at
        self.time): run() returns, and callbacks see, no particle below the outlet."""
        if self.discharge is not None and bool(np.any(self.state.x[:, 2] < self._outlet_z)):
            self._handle_leavers(self.time)

    def step(self):
        """Advance one time step (velocity Verlet)."""
        return self.run(1)

    def run(self, n_steps: int, progress: bool = False, callback: Callable | None = None, every: int = 0):
        """Advance ``n_steps`` steps; ``callback(sim)`` every ``every`` steps; tqdm bar if progress.

        Raises SimulationDiverged (step number, particle index) on a non-finite velocity."""
        if int(n_steps) != n_steps or n_steps < 0:
            raise ValueError(f"n_steps = {n_steps!r} must be a non-negative integer")
        n_steps = int(n_steps)
        if n_steps == 0:
            return self
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=n_steps, unit="step", mininterval=1.0, desc="dem")
        self._set_threads()
        dt = self.params.dt
        try:
            remaining, need_drift, disp2, n_out = n_steps, True, 0.0, 0
            while remaining > 0:
                if need_drift:
                    disp2, n_out = self._kick_drift()
                self._prepare(disp2, n_out)
                block = remaining
                if callback is not None and every:
                    block = min(block, every - self.step_count % every)
                if bar is not None:
                    block = min(block, 500)
                if self.pace is None:
                    k, bad, n_esc, disp2, n_out = self._advance(block, disp2, n_out)
                else:  # the chunks run on 1 or n_threads threads, whichever is measured faster
                    workers, block = self.pace.choose(block)
                    self._set_threads(workers)
                    t0 = time.perf_counter()
                    k, bad, n_esc, disp2, n_out = self._advance(block, disp2, n_out)
                    self.pace.record(workers, k, time.perf_counter() - t0)
                    self._set_threads()
                for _ in range(k):
                    self.time += dt
                self.step_count += k
                remaining -= k
                if bad >= 0:
                    raise SimulationDiverged(self.step_count, int(bad), int(self.state.ids[bad]))
                if n_esc:
                    self._remove_escaped()
                need_drift = k == block  # a full block ends synchronized (last step not advanced)
                if need_drift and callback is not None and every and self.step_count % every == 0:
                    self._flush_leavers()
                    callback(self)
                if bar is not None:
                    bar.update(k)
                    bar.set_postfix(n=self.state.n_particles, contacts=self.n_touching, refresh=False)
            self._flush_leavers()  # the loop ends on a full block: synchronized
        finally:
            if bar is not None:
                bar.close()
        return self

    def _remove_escaped(self):
        s = self.state
        idx = np.nonzero(self.escaped_flag)[0]
        for i in idx:
            self.escape_log.append((self.step_count, int(s.ids[i]), "wall"))
        log.warning("step %d: %d particle(s) crossed a wall and were removed", self.step_count, len(idx))
        self.n_escaped += len(idx)
        self._remove(self.escaped_flag.copy())

    # ------------------------------------------------------------------ particles leaving
    def _handle_leavers(self, t_now: float, half_kicked: bool = False) -> bool:
        """Particles below the outlet or out of the box (positions at time t_now; velocities
        at t_now - dt/2 if half_kicked, i.e. between drift and forces): discharge
        (remove/recycle) or escape. Returns whether any particle was moved or removed (then the
        list has been rebuilt)."""
        s = self.state
        hi = self._box_lo + self._box_len
        below = s.x[:, 2] < self._outlet_z
        out = np.zeros(s.n_particles, bool)
        for k in range(3):
            if not self._periodic[k]:
                out |= (s.x[:, k] < self._box_lo[k]) | (s.x[:, k] > hi[k])
        esc = out & ~below
        if esc.any():
            for i in np.nonzero(esc)[0]:
                self.escape_log.append((self.step_count + 1, int(s.ids[i]), "box"))
            self.n_escaped += int(esc.sum())
            log.warning("step %d: %d particle(s) left the domain (not through the outlet)",
                        self.step_count + 1, int(esc.sum()))
        if below.any():
            self._log_discharge(np.nonzero(below)[0], t_now, half_kicked)
        self._leave_checked = t_now
        if self.discharge is not None and self.discharge.mode == "recycle" and (below.any() or self.n_waiting):
            if esc.any():
                self._remove(esc)  # keeps the order of the survivors
                below = self.state.x[:, 2] < self._outlet_z
            if self.discharge.recycle_hold:
                self._recycle_hold(np.nonzero(below)[0])
            else:
                self._recycle(np.nonzero(below)[0])
            return True
        gone = esc | below
        if gone.any():
            self._remove(gone)
            return True
        return False

    def _log_discharge(self, idx, t_now, half_kicked):
        """Add particles idx (below the outlet at t_now) to the discharge record, each at its
        crossing time: its free fall under gravity traced back to the outlet height (exact for a
        grain that fell freely since, as it does below the orifice), kept within the time since
        the previous check."""
        s = self.state
        depth = self._outlet_z - s.x[idx, 2]  # >= 0
        fall = -s.v[idx, 2]  # downward speed now
        accel = -float(self._gravity[2])  # downward acceleration
        if half_kicked:  # the velocity is half a step old: bring it to t_now
            fall = fall + 0.5 * self.params.dt * accel
        # back in time by b the depth is depth - fall b + accel b^2 / 2: its smaller root, in the
        # form that also holds for accel = 0 (b = depth / fall); without a real root (the grain
        # was pushed, not falling freely) b = 2 depth / fall, then clipped like the rest
        root = np.sqrt(np.maximum(fall * fall - 2.0 * accel * depth, 0.0))
        denom = fall + root
        back = np.where(denom > 0, 2.0 * depth / np.where(denom > 0, denom, 1.0), 0.0)
        t_cross = np.clip(t_now - back, min(self._leave_checked, t_now), t_now)
        for i in np.argsort(t_cross, kind="stable"):
            self.discharged_mass += float(s.mass[idx[i]])
            self.n_discharged += 1
            self.discharge_log.append((float(t_cross[i]), self.discharged_mass, self.n_discharged))

    def _remove(self, mask):
        """Delete particles (bool mask), keep the history of the survivors' contacts."""
        keep = ~mask
        old_to_new = np.full(len(mask), -1, np.int64)
        old_to_new[keep] = np.arange(int(keep.sum()))
        self.state = self.state.subset(keep)
        self.f, self.t = self.f[keep], self.t[keep]
        self.wkey, self.whist = self.wkey[keep], self.whist[keep]
        self._wcand = self._wcand[keep]
        self.escaped_flag = np.zeros(int(keep.sum()), np.bool_)
        self._f_buf = None
        self._rebuild(old_to_new=old_to_new)

    def _recycle(self, idx):
        """Move particles ``idx`` to random free spots just above the top of the bed."""
        d, s = self.discharge, self.state
        stay = np.ones(s.n_particles, bool)
        stay[idx] = False
        lo, hi = np.asarray(d.recycle_lo), np.asarray(d.recycle_hi)
        centre = 0.5 * (lo + hi)
        others_x = s.x[stay]
        others_r = s.radius[stay]
        r_max = float(s.radius.max())
        self._set_drop_z(others_x, others_r, lo, hi, r_max)
        if self._periodic[2]:
            px, pr = others_x.copy(), others_r.copy()
        else:  # only grains that reach the heights a drop candidate can take can overlap it
            z_lo, z_hi = self._drop_z - r_max, self._drop_z + (2 * _DROP_LIFTS + 1) * r_max
            near = (others_x[:, 2] + others_r > z_lo) & (others_x[:, 2] - others_r < z_hi)
            px, pr = others_x[near], others_r[near]
        for i in idx:
            r = s.radius[i]
            heights = [self._drop_z]  # raised by one diameter after each _DROP_TRIES failed spots
            for _ in range(_DROP_LIFTS + 1):
                heights.append(heights[-1] + 2 * r)
            n = (_DROP_LIFTS + 1) * _DROP_TRIES
            spots, _ = self._drop_spots(n, lo, hi, centre)
            cands = np.column_stack([spots, np.repeat(heights[:-1], _DROP_TRIES)])
            k = self._first_free(cands, r, px, pr)
            if k >= 0:
                cand, z = cands[k], heights[k // _DROP_TRIES]
            else:
                cand, z = self._drop_above_band(i, heights[-1], stay, idx, lo, hi, centre)
            if z + r > self._box_lo[2] + self._box_len[2]:
                raise RuntimeError(f"recycling: drop height {z:g} m leaves the box (raise box_hi z)")
            s.x[i] = cand
            s.v[i] = 0.0
            s.omega[i] = 0.0
            px = np.vstack([px, cand])
            pr = np.append(pr, r)
        reset = np.zeros(s.n_particles, np.bool_)
        reset[idx] = True
        self.wkey[idx] = -1
        self.whist[idx] = 0.0
        self.f[idx] = s.mass[idx, None] * self._gravity
        self.t[idx] = 0.0
        self._rebuild(reset=reset)

    def _set_drop_z(self, others_x, others_r, lo, hi, r_max):
        """Fix the drop height at the first recycling: ``recycle_z``, else the top of the grains
        (others_x, others_r) over the drop region + 1.05 r_max."""
        if self._drop_z is not None:
            return
        d = self.discharge
        if d.recycle_z is not None:
            self._drop_z = float(d.recycle_z)
            return
        in_col = np.all((others_x[:, :2] >= lo) & (others_x[:, :2] <= hi), axis=1)
        top = float((others_x[in_col, 2] + others_r[in_col]).max()) if in_col.any() else float(self._outlet_z)
        self._drop_z = top + 1.05 * r_max

    @property
    def n_waiting(self) -> int:
        """Recycled particles waiting outside the domain for a free drop spot (``recycle_hold``)."""
        return 0 if self._waiting is None else self._waiting.n_particles

    def _recycle_hold(self, idx):
        """`_recycle` with ``Discharge.recycle_hold``: the waiting particles first (oldest first),
        then ``idx`` (just below the outlet), each tried at ``_DROP_TRIES`` random spots in the
        drop layer, centres in [drop_z, drop_z + 2 _HOLD_LAYER r_max], and nowhere else. The
        first one that finds no free spot and every one after it wait, the particles of ``idx``
        among them taken out of the domain: the order of arrival is kept, and a bed that fills
        the layer costs one failed search per list rebuild. Dropped particles move along gravity
        (`_hold_drop_velocity`) without spin, with their weight as force and no contact
        history; the list is rebuilt."""
        d, s = self.discharge, self.state
        lo, hi = np.asarray(d.recycle_lo), np.asarray(d.recycle_hi)
        centre = 0.5 * (lo + hi)
        stay = np.ones(s.n_particles, bool)
        stay[idx] = False
        wait = self._waiting
        r_all = np.concatenate([s.radius, wait.radius]) if wait is not None else s.radius
        r_max = float(r_all.max()) if len(r_all) else 0.0
        self._set_drop_z(s.x[stay], s.radius[stay], lo, hi, r_max)
        z = self._drop_z
        if z + (2 * _HOLD_LAYER + 1) * r_max > self._box_lo[2] + self._box_len[2]:
            raise RuntimeError(f"recycling: drop height {z:g} m leaves the box (raise box_hi z)")
        others_x, others_r = s.x[stay], s.radius[stay]
        if self._periodic[2]:
            px, pr = others_x.copy(), others_r.copy()
        else:  # only grains that reach the drop layer can overlap a spot there
            near = ((others_x[:, 2] + others_r > z - r_max)
                    & (others_x[:, 2] - others_r < z + 2 * _HOLD_LAYER * r_max + r_max))
            px, pr = others_x[near], others_r[near]
        n_wait = self.n_waiting
        queue = [wait.radius[k] for k in range(n_wait)] + [s.radius[i] for i in idx]
        spots = []  # free spots of the queue's head, in queue order
        layer = 2 * _HOLD_LAYER * r_max
        for r in queue:
            xy, u = self._drop_spots(_DROP_TRIES, lo, hi, centre, extra=1)
            cands = np.column_stack([xy, z + layer * u[:, 0]])
            k = self._first_free(cands, r, px, pr)
            if k < 0:
                break
            cand = cands[k]
            spots.append(cand)
            px = np.vstack([px, cand])
            pr = np.append(pr, r)
        n_in_wait = min(len(spots), n_wait)  # waiting particles that are dropped now
        idx_placed, idx_left = idx[:len(spots) - n_in_wait], idx[len(spots) - n_in_wait:]
        v_drop = self._hold_drop_velocity(lo, hi)
        for i, cand in zip(idx_placed, spots[n_in_wait:]):
            s.x[i] = cand
            s.v[i] = v_drop
            s.omega[i] = 0.0
        self.wkey[idx_placed] = -1
        self.whist[idx_placed] = 0.0
        self.f[idx_placed] = s.mass[idx_placed, None] * self._gravity
        self.t[idx_placed] = 0.0
        keep = np.ones(s.n_particles, bool)
        keep[idx_left] = False
        moved = np.zeros(s.n_particles, bool)
        moved[idx_placed] = True
        fields = ParticleState.__dataclass_fields__
        dropped = wait.subset(np.arange(n_in_wait)) if n_in_wait else None
        if dropped is not None:
            dropped.x[:] = np.array(spots[:n_in_wait])
            dropped.v[:] = v_drop
            dropped.omega[:] = 0.0
        parts = [wait.subset(np.arange(n_in_wait, n_wait))] if wait is not None else []
        parts.append(s.subset(idx_left))
        self._waiting = ParticleState(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in fields})
        old_to_new = np.full(s.n_particles, -1, np.int64)
        old_to_new[keep] = np.arange(int(keep.sum()))
        n_add = 0 if dropped is None else dropped.n_particles
        new = s.subset(keep) if dropped is None else ParticleState(
            **{k: np.concatenate([getattr(s, k)[keep], getattr(dropped, k)]) for k in fields})
        self.state = new
        self.f = np.concatenate([self.f[keep], (dropped.mass[:, None] * self._gravity) if n_add else np.zeros((0, 3))])
        self.t = np.concatenate([self.t[keep], np.zeros((n_add, 3))])
        self.wkey = np.concatenate([self.wkey[keep], np.full((n_add, self.wcap), -1, np.int64)])
        self.whist = np.concatenate([self.whist[keep], np.zeros((n_add,) + self.whist.shape[1:])])
        self._wcand = np.concatenate([self._wcand[keep], np.full((n_add, self.ccap), -1, np.int64)])
        self.escaped_flag = np.zeros(new.n_particles, np.bool_)
        self._f_buf = None
        self._rebuild(old_to_new=old_to_new, reset=np.concatenate([moved[keep], np.ones(n_add, np.bool_)]))

    def _hold_drop_velocity(self, lo, hi):
        """(3,) initial velocity [m/s] of a grain dropped by the held recycling: along gravity at
        `_HOLD_SPEEDUP` times the speed at which a bed of solid fraction `_HOLD_BED_FRACTION`
        over the drop region carries the recent discharge (the discharged mass over the last
        `_HOLD_RATE_WINDOW` s, or since the first grain left if that is shorter; at rest before
        one did). Random spots fill the layer to well below the bed's solid fraction, so to feed
        the bed's flux the dropped grains must move faster than the bed: dropped at rest into a
        fast discharge they crowd the layer, wait, and the bed sinks below the drop height."""
        events = self.discharge_log
        g = float(np.linalg.norm(self._gravity))
        down = self._gravity / g if g > 0 else np.array([0.0, 0.0, -1.0])
        if len(events) < 2:
            return 0.0 * down
        t_now, m_now = events[-1][0], events[-1][1]
        k = len(events) - 1
        while k > 0 and events[k - 1][0] >= t_now - _HOLD_RATE_WINDOW:
            k -= 1
        t0, m0 = events[k - 1][:2] if k > 0 else events[0][:2]
        if not t_now > t0:
            return 0.0 * down
        s = self.state
        density = float(np.mean(s.mass / (4.0 / 3.0 * np.pi * s.radius**3))) if s.n_particles else 1.0
        d = self.discharge
        area = math.pi * d.recycle_radius**2 if d.recycle_radius is not None else float(np.prod(hi - lo))
        u_bed = (m_now - m0) / (t_now - t0) / (density * _HOLD_BED_FRACTION * area)
        return down * _HOLD_SPEEDUP * u_bed

    def _drop_spots(self, n, lo, hi, centre, extra=0):
        """n random horizontal drop positions (n, 2), uniform over the recycling disc
        (``recycle_radius``) or rectangle [lo, hi], each followed by ``extra`` uniform numbers in
        [0, 1) (returned as (n, extra)). `_first_free` then gives the numbers of the positions it
        did not need back to the generator, so a search draws the same numbers however it is
        batched."""
        self._rng_before = self._rng.bit_generator.state
        self._rng_per_spot = 2 + extra
        u = self._rng.random((n, 2 + extra))
        d = self.discharge
        if d.recycle_radius is not None:
            xy = disc_spots(u, np.ascontiguousarray(centre, dtype=np.float64), float(d.recycle_radius))
        else:
            xy = lo + (hi - lo) * u[:, :2]
        return xy, u[:, 2:]

    def _first_free(self, cands, r, px, pr) -> int:
        """Index of the first of the candidate centres (k, 3) free of the spheres (px, pr)
        (`dem.insertion.first_free_spot`) and of the walls (`min_clearance` >= 0, checked for the
        spots free of spheres only), -1 if none; the random numbers of the candidates after it are
        given back to the generator."""
        wa = self.wall_arrays
        cands, px = np.ascontiguousarray(cands), np.ascontiguousarray(px)
        pr = np.ascontiguousarray(pr, dtype=np.float64)
        clear = np.empty(1)
        k = -1
        while True:
            k = int(first_free_spot(cands, float(r), px, pr, self._periodic, self._box_len, k + 1))
            if k < 0 or not len(wa.kind):
                break
            min_clearance(wa.kind, wa.params, wa.tri, wa.active, wa.grid_start, wa.grid_items,
                          cands[k:k + 1], np.array([r]), clear)
            if clear[0] >= 0.0:
                break
        used = len(cands) if k < 0 else k + 1
        self._rng.bit_generator.state = self._rng_before
        self._rng.random((used, self._rng_per_spot))
        return k

    def _drop_above_band(self, i, z, stay, idx, lo, hi, centre):
        """A free drop spot for particle ``i`` from height ``z`` up, past the band `_recycle`
        searched (its grains all near the drop height): ``_DROP_TRIES`` random spots a height,
        each checked against every particle that stays and every one already dropped (walls as in
        `_recycle`), the height raised by one diameter until the top of the box. Returns
        (spot, height); raises RuntimeError when no height below the box top has a free spot."""
        s = self.state
        r = s.radius[i]
        placed = np.zeros(s.n_particles, bool)
        placed[idx[:int(np.nonzero(idx == i)[0][0])]] = True  # the particles of idx dropped before i
        mask = stay | placed
        px, pr = s.x[mask], s.radius[mask]
        top = self._box_lo[2] + self._box_len[2]
        while z + r <= top:
            xy, _ = self._drop_spots(_DROP_TRIES, lo, hi, centre)
            cands = np.column_stack([xy, np.full(_DROP_TRIES, z)])
            k = self._first_free(cands, r, px, pr)
            if k >= 0:
                return cands[k], z
            z += 2 * r
        raise RuntimeError(f"recycling: no free spot found for particle id {s.ids[i]} from z = {self._drop_z:g} m "
                           f"to the top of the box ({top:g} m): raise box_hi z or slow the discharge")

    # ------------------------------------------------------------------ Lees–Edwards and the box
    @property
    def lees_edwards_shift(self) -> float:
        """[m] x offset of the image above the box (``dem.space``), in [0, L_x)."""
        return float(self._box[BOX_SHIFT])

    @property
    def box_length(self) -> np.ndarray:
        """(3,) [m] current box lengths (a copy)."""
        return self._box_len.copy()

    def set_shear_rate(self, shear_rate: float):
        """Lees–Edwards shear rate γ̇ [1/s] of the x velocity along z from the next step on
        (images across the z faces move at ±γ̇ L_z); needs periodic x and z."""
        if not math.isfinite(shear_rate):
            raise ValueError(f"shear_rate = {shear_rate!r} must be finite [1/s]")
        self.params = replace(self.params, shear_rate=float(shear_rate))  # validated by __post_init__
        self._box[BOX_SHEAR_VELOCITY] = shear_rate * self._box_len[2]

    def scale_box(self, axis: int, factor: float):
        """Stretch the box along ``axis`` by ``factor`` about its centre, moving the particle
        positions (and the neighbour list's reference positions) affinely with it; velocities
        are unchanged. Used by barostats between runs. In a Lees–Edwards box the neighbour list
        stays valid (the relative change enters the rebuild criterion of
        `dem.integrate.drift_chunk_le`); otherwise it is rebuilt."""
        if axis not in (0, 1, 2) or not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"scale_box(axis={axis!r}, factor={factor!r}): axis in (0, 1, 2), factor > 0")
        lo, ln = self._box_lo[axis], self._box_len[axis]
        centre = lo + 0.5 * ln
        new_lo, new_len = centre - 0.5 * ln * factor, ln * factor
        for arr in (self.state.x, self.nlist.x_ref):
            if len(arr):
                arr[:, axis] = centre + (arr[:, axis] - centre) * factor
        box_lo, box_hi = list(self.params.box_lo), list(self.params.box_hi)
        box_lo[axis], box_hi[axis] = new_lo, new_lo + new_len
        self.params = self.params.with_box(box_lo, box_hi)
        self._box_lo[axis] = new_lo
        self._box_len[axis] = new_len
        e = self._box[BOX_STRAIN_SINCE_BUILD]
        self._box[BOX_STRAIN_SINCE_BUILD] = e + abs(factor - 1.0) * (1.0 + e) * max(1.0, factor)
        self.nlist.set_box(self.params.box_lo, self.params.box_hi)
        self._box[BOX_SHEAR_VELOCITY] = self.params.shear_rate * self._box_len[2]
        if not self.nlist.lees_edwards:  # the plain periodic drift has no affine budget
            self._rebuild()

    # ------------------------------------------------------------------ walls
    def set_wall_active(self, name_or_index, flag: bool):
        """Switch a wall on or off (e.g. open the outlet plug); the next step sees it."""
        if self._walls is not None:
            self._walls.set_active(name_or_index, flag)
        else:
            k = self.wall_names.index(name_or_index) if isinstance(name_or_index, str) else int(name_or_index)
            self.wall_arrays.active[k] = bool(flag)

    def open_plug(self, name: str = "plug"):
        self.set_wall_active(name, False)

    # ------------------------------------------------------------------ output
    def kinetic_energy(self) -> float:
        return self.state.kinetic_energy()

    def snapshot(self) -> Snapshot:
        """Particles and per-contact data of the last step (see dem.snapshot conventions)."""
        from dem.output import make_snapshot
        return make_snapshot(self)

    def write_vtu(self, path):
        from dem.output import write_particles_vtu
        return write_particles_vtu(path, self)

    def save_restart(self, path):
        from dem.output import save_restart
        return save_restart(self, path)

    @classmethod
    def from_restart(cls, path, walls=None) -> "Simulation":
        from dem.output import load_restart
        return load_restart(path, walls)

    def state_dict(self) -> dict:
        """Everything needed to continue this run bit-for-bit, as ``{"arrays": {name: ndarray},
        "meta": JSON-able dict}``: state, forces, neighbour list with contact history, wall
        slots and arrays, counters, random state, parameters, materials. The inverse is
        `from_state_dict`; `dem.output.save_restart` writes it to a file."""
        s, nl, wa = self.state, self.nlist, self.wall_arrays
        m = nl.n_pairs
        arrays = dict(
            x=s.x, v=s.v, omega=s.omega, radius=s.radius, mass=s.mass, inertia=s.inertia,
            material=s.material, ids=s.ids, f=self.f, t=self.t,
            nl_start=nl.start, nl_j=nl.j_index[:m], nl_hist=nl.hist[:m], nl_touch=nl.touch[:m], nl_xref=nl.x_ref,
            wkey=self.wkey, whist=self.whist, wcand=self._wcand,
            wall_kind=wa.kind, wall_params=wa.params, wall_tri=wa.tri, wall_active=wa.active,
            wall_grid_start=wa.grid_start, wall_grid_items=wa.grid_items, wall_material=wa.material,
            discharge_log=self.discharge_record())
        if self._waiting is not None:
            arrays.update({f"wait_{k}": getattr(self._waiting, k) for k in ParticleState.__dataclass_fields__})
        if hasattr(nl, "box"):  # the kernels' box array (periodic lengths and the Lees–Edwards shift)
            arrays["nl_box"] = nl.box
        meta = dict(
            time=self.time, step_count=self.step_count, n_escaped=self.n_escaped,
            escape_log=self.escape_log, discharged_mass=self.discharged_mass,
            n_discharged=self.n_discharged, nl_builds=nl.n_builds, skin=self.skin, wcap=self.wcap,
            cb_cap=self._cb_cap, ccap=self.ccap, wcand_triangles=True, wall_names=self.wall_names,
            params=asdict(self.params), materials=[asdict(mat) for mat in self.materials],
            pairs=[asdict(p) for p in self.pairs],
            discharge=asdict(self.discharge) if self.discharge is not None else None,
            rng=self._rng.bit_generator.state, drop_z=self._drop_z, last_sort=self._last_sort)
        return {"arrays": {k: np.array(v, copy=True) for k, v in arrays.items()}, "meta": meta}

    @classmethod
    def from_state_dict(cls, state: dict, walls=None) -> "Simulation":
        """Rebuild a simulation from `state_dict` output; it continues the identical trajectory.

        walls (WallSet | None) - pass the original WallSet to keep name-based switching; its arrays
        must equal the stored ones (ValueError naming the differing array). None = walls rebuilt
        from the stored arrays."""
        d, meta = state["arrays"], state["meta"]
        params = SimulationParams(**meta["params"])
        materials = [Material(**m) for m in meta["materials"]]
        pairs = [PairProperties(**p) for p in meta["pairs"]]
        discharge = Discharge(**meta["discharge"]) if meta["discharge"] is not None else None
        stored = WallArrays(d["wall_kind"], d["wall_params"], d["wall_tri"], d["wall_active"].astype(np.bool_),
                            d["wall_grid_start"], d["wall_grid_items"], d["wall_material"])
        if walls is not None:
            wa = walls.arrays()
            for name in ("kind", "params", "tri", "material"):
                if not np.array_equal(getattr(wa, name), getattr(stored, name)):
                    raise ValueError(f"from_state_dict: the given walls differ from the stored ones ({name})")
            wa.active[:] = stored.active
            wall_arg = walls
        else:
            wall_arg = stored
        pstate = ParticleState(x=d["x"], v=d["v"], omega=d["omega"], radius=d["radius"], mass=d["mass"],
                               inertia=d["inertia"], material=d["material"], ids=d["ids"])
        sim = cls.__new__(cls)
        # construct without the initial force evaluation, then overwrite the dynamic data
        sim._restore(pstate, materials, params, wall_arg, discharge, pairs, meta["wall_names"], skin=meta["skin"])
        sim.f[:] = d["f"]
        sim.t[:] = d["t"]
        nl = sim.nlist
        nl.start = d["nl_start"].astype(np.int64)
        m = int(nl.start[-1])
        nl.capacity = max(m, 1)
        nl.j_index = np.ascontiguousarray(d["nl_j"], dtype=np.int64) if m else np.zeros(1, np.int64)
        nl.hist = np.ascontiguousarray(d["nl_hist"]) if m else np.zeros((1, d["nl_hist"].shape[1]))
        nl.touch = np.ascontiguousarray(d["nl_touch"], dtype=np.uint8) if m else np.zeros(1, np.uint8)
        nl.x_ref = d["nl_xref"].copy()
        if "nl_box" in d and hasattr(nl, "box"):
            nl.box[:] = d["nl_box"]
        nl.n_builds = meta["nl_builds"]
        sim._chunks = nl.chunks(sim.n_threads)
        sim._alloc_force_buffers()
        sim.wcap = meta["wcap"]
        sim.wkey = d["wkey"].copy()
        sim.whist = d["whist"].copy()
        sim._wcand = d["wcand"].copy()
        sim.ccap = meta["ccap"]
        sim._cb_cap = meta["cb_cap"]
        sim._alloc_contact_buffers()
        if not meta.get("wcand_triangles", False) and np.any(sim.wall_arrays.kind == MESH):
            sim._find_wall_candidates()  # older restarts list mesh walls without their triangles
        sim.time = meta["time"]
        sim.step_count = meta["step_count"]
        sim.n_escaped = meta["n_escaped"]
        sim.escape_log = [tuple(e) for e in meta["escape_log"]]
        sim.discharged_mass = meta["discharged_mass"]
        sim.n_discharged = meta["n_discharged"]
        sim.discharge_log = [tuple(r) for r in np.asarray(d["discharge_log"]).tolist()]
        sim._rng.bit_generator.state = meta["rng"]
        sim._drop_z = meta["drop_z"]
        if "wait_ids" in d:
            sim._waiting = ParticleState(**{k: d[f"wait_{k}"] for k in ParticleState.__dataclass_fields__})
        sim._last_sort = meta["last_sort"]
        sim._active_seen = sim.wall_arrays.active.copy()
        return sim

    def discharge_record(self) -> np.ndarray:
        """(k, 3) array of (time [s], cumulative discharged mass [kg], cumulative count)."""
        return np.array(self.discharge_log, dtype=np.float64).reshape(-1, 3)

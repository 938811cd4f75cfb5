"""DEM rheometer: steady simple shear at imposed normal stress in a Lees–Edwards cell.

A fully periodic cell (flow x, gradient z, vorticity y) with Lees–Edwards boundaries
(``dem.space``) is sheared at the rate γ̇ = I √(P/ρ_s) / d while a barostat moves its height so
that the normal stress σ_zz follows the imposed P. At steady state the window-mean virial stress
of the whole cell gives μ = τ̄/p (the continuum's τ̄ = √(½ s:s), p = −tr σ/3, DESIGN §3) and the
cell volume the solid fraction φ; I is reported from the measured p: I = γ̇ d / √(p/ρ_s) (σ_zz
and p differ by the normal-stress differences). The project's coarse-graining
(``dem.averaging``) at the mid-plane is reported beside them as a check.

Barostat. Every ``barostat_every`` steps the cell height is scaled by
1 + clip((σ_zz − P)/P, −1, 1) × barostat_every dt / τ_p (affine in z, `Simulation.scale_box`),
σ_zz the instantaneous cell virial stress. τ_p = ``barostat_time`` × t_i with the inertial time
t_i = d / √(P/ρ_s) (default 25 t_i, ≫ t_i). A static packing's stress responds to a height
change with a modulus K ~ P / (δ/d) (several hundred P at κ = E*/P ~ 10⁴), so the loop gain
K/P × barostat_every dt / τ_p must stay below one: the default update every 3 steps gives
≈ 0.5 at the default grain (dt ≈ t_i / 116). Where the packing is soft (sheared, dilated, high I)
the height relaxes in ~τ_p P/K, a few τ_p at most.

Protocol. A point settles for max(settle_inertial_times, min(settle_strain/γ̇,
settle_max_inertial_times)) (in t_i; the first point of a cell adds ``compress_inertial_times``),
then records a window of W = max(window_inertial_times, min(window_strain/γ̇,
window_max_inertial_times)): a window in strain where that is affordable and in inertial times at
low I, where a fixed strain costs ~1/I steps. If the window is not steady it is extended in
chunks of ``extend_fraction`` W and the criterion re-evaluated on the last W (the earlier part
becomes settling), until it is steady or the recorded time reaches ``max_window_factor`` W; a
point that is still not steady is returned flagged. Changing I keeps the grains' motion relative
to the mean flow and sets the new mean shear profile (`RheometerCell.set_inertial_number`).

Steady state. Over the window the series of μ (cell virial), φ (cell volume) and the kinetic
energy of the motion relative to the mean shear flow, sampled every barostat update, must show
(a) no trend: a straight line fitted to the series changes across the window by less than
max(3 × its standard error, tolerance) (tolerances 0.02 in μ, 0.003 in φ, 25 % of the mean
energy); the standard error accounts for the correlation of the samples (ordinary least-squares
error × √(2 τ_int), τ_int the integrated autocorrelation time of the detrended series, Sokal's
window c = 5); and (b) enough independent data: the window holds at least ``min_independent``
independent samples n / (2 τ_int) of μ and of φ (so that neither the trend test nor the error
bar rests on one slow fluctuation). A point failing either for any series is ``steady = False``
with the failing series named; the fits leave it out and say so.

Errors. A point's ``mu_err``, ``phi_err`` are the errors of the means of the correlated series,
σ √(2 τ_int / n) over the n samples of the window.

Coarse-grained check. ``n_snapshots`` snapshots in the window are coarse-grained (Gaussian kernel
of width one mean diameter) at a 3 × 3 grid of points in the mid-plane z = L_z/2, far from the
sliding faces (the snapshot's branch vectors are Lees–Edwards minimum images, `dem.output`, and
its z axis non-periodic, so no contact is seen through a sliding image): ``mu_cg``, ``phi_cg``
with batch-means errors over ``n_batches`` batches of snapshots. They sample one plane of the
cell, so they fluctuate more than the cell values.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from dem.params import Material, SimulationParams, check_range
from dem.space import pair_separation

#: the project's default grain (the inclined-layer and hopper cases use it)
DEFAULT_MATERIAL = Material(youngs_modulus=5e6, poisson_ratio=0.3, density=2500.0, restitution=0.5,
                            friction=0.5)


class RheometerError(ValueError):
    """A rheometer input outside its allowed range (the message names the parameter)."""


def _req(cls, name, value, ok, allowed):
    check_range(cls, name, value, ok, allowed, error=RheometerError)


@dataclass(frozen=True)
class ShearCell:
    """A Lees–Edwards shear cell (SI units; lengths of the box in mean grain diameters).

    material (dem.params.Material) - grains; diameter [m] mean grain diameter;
    polydispersity [-] - diameters uniform in d (1 ± polydispersity/2) (avoids crystallization);
    length_x, length_y - box [d]; the height follows from ``n_particles`` and the loose
    ``initial_solid_fraction`` of the random start (the barostat then compresses it);
    n_particles - grains; contact_model - a key of dem.params.CONTACT_MODELS;
    rayleigh_fraction - dt / Rayleigh time of the smallest grain; seed - packing seed.
    """

    material: Material = DEFAULT_MATERIAL
    diameter: float = 3e-3
    polydispersity: float = 0.2
    length_x: float = 7.0
    length_y: float = 5.0
    n_particles: int = 400
    initial_solid_fraction: float = 0.2
    contact_model: str = "hertz_mindlin"
    rayleigh_fraction: float = 0.35
    seed: int = 1

    def __post_init__(self):
        c = "ShearCell"
        _req(c, "diameter", self.diameter, math.isfinite(self.diameter) and self.diameter > 0, "(0, inf) m")
        _req(c, "polydispersity", self.polydispersity, 0 <= self.polydispersity < 1, "[0, 1)")
        for name, need in (("length_x", 4.5), ("length_y", 3.0)):
            v = getattr(self, name)
            _req(c, name, v, math.isfinite(v) and v >= need,
                 f"[{need}, inf) diameters (the Lees–Edwards stencil: 3 cut-offs along x and z)")
        _req(c, "n_particles", self.n_particles, int(self.n_particles) == self.n_particles and self.n_particles >= 20,
             "integer >= 20")
        dense_height = self.n_particles * math.pi / 6 / (0.64 * self.length_x * self.length_y)
        _req(c, "n_particles", self.n_particles, dense_height >= 8.0,
             f"a dense cell at least 8 d high (the Lees–Edwards stencil and the mid-plane average need it): "
             f"{self.n_particles} grains in {self.length_x} x {self.length_y} d give {dense_height:.1f} d; "
             f"use at least {math.ceil(8.0 * 0.64 * self.length_x * self.length_y * 6 / math.pi)}")
        _req(c, "initial_solid_fraction", self.initial_solid_fraction, 0.05 <= self.initial_solid_fraction <= 0.35,
             "[0.05, 0.35] (random sequential addition)")
        _req(c, "rayleigh_fraction", self.rayleigh_fraction, 0 < self.rayleigh_fraction <= 1, "(0, 1]")

    def to_dict(self) -> dict:
        out = asdict(self)
        out["material"] = asdict(self.material)
        return out


@dataclass(frozen=True)
class ShearProtocol:
    """How long one rheometer point runs and how it is averaged (times in inertial times t_i,
    lengths of a run in shear strain; see the module docstring for how they combine).

    settle_strain, settle_inertial_times, settle_max_inertial_times - settling before the window:
        max(settle_inertial_times, min(settle_strain/γ̇, settle_max_inertial_times)) (the first
        point of a cell adds ``compress_inertial_times`` for the barostat to compress the loose
        packing); None as a cap = no cap;
    window_strain, window_inertial_times, window_max_inertial_times - the averaging window W,
        the same way;
    extend_fraction, max_window_factor - a window that is not steady is extended in chunks of
        extend_fraction W, the criterion re-evaluated on the last W, up to max_window_factor W
        recorded (1 = no extension);
    min_independent - the window must span min_independent × 2 τ_int of μ and φ;
    barostat_time - τ_p [t_i]; barostat_every - steps between barostat updates;
    n_snapshots - coarse-grained snapshots in W; n_batches - their batch means (errors);
    mu_tolerance, phi_tolerance, energy_tolerance - the trend tolerances (module docstring).
    """

    settle_strain: float = 0.3
    settle_inertial_times: float = 20.0
    compress_inertial_times: float = 30.0
    window_strain: float = 0.6
    window_inertial_times: float = 20.0
    barostat_time: float = 25.0
    barostat_every: int = 3
    n_snapshots: int = 12
    n_batches: int = 6
    mu_tolerance: float = 0.02
    phi_tolerance: float = 0.003
    energy_tolerance: float = 0.25
    settle_max_inertial_times: float | None = 60.0
    window_max_inertial_times: float | None = 120.0
    extend_fraction: float = 0.5
    max_window_factor: float = 3.0
    min_independent: float = 5.0

    def __post_init__(self):
        c = "ShearProtocol"
        for name in ("settle_strain", "settle_inertial_times", "compress_inertial_times", "window_strain",
                     "window_inertial_times", "mu_tolerance", "phi_tolerance", "energy_tolerance",
                     "min_independent"):
            v = getattr(self, name)
            _req(c, name, v, math.isfinite(v) and v >= 0, "[0, inf)")
        for name in ("settle_max_inertial_times", "window_max_inertial_times"):
            v = getattr(self, name)
            _req(c, name, v, v is None or (math.isfinite(v) and v > 0), "None or (0, inf) inertial times")
        _req(c, "window_inertial_times", self.window_inertial_times,
             self.window_inertial_times > 0 or self.window_strain > 0, "> 0 when window_strain = 0")
        _req(c, "extend_fraction", self.extend_fraction, 0 < self.extend_fraction <= 1, "(0, 1]")
        _req(c, "max_window_factor", self.max_window_factor, 1 <= self.max_window_factor <= 20, "[1, 20]")
        _req(c, "barostat_time", self.barostat_time, self.barostat_time >= 10, "[10, inf) inertial times "
             "(the barostat must be slow: τ_p ≫ d / √(P/ρ_s))")
        _req(c, "barostat_every", self.barostat_every, int(self.barostat_every) == self.barostat_every
             and self.barostat_every >= 1, "integer >= 1")
        _req(c, "n_snapshots", self.n_snapshots, self.n_snapshots >= 4, "[4, inf)")
        _req(c, "n_batches", self.n_batches, 3 <= self.n_batches <= self.n_snapshots, "[3, n_snapshots]")

    def settle_time(self, shear_rate: float, t_i: float) -> float:
        """Settling time [s] at γ̇ [1/s] (without the first point's compression)."""
        return _capped(self.settle_strain / shear_rate, self.settle_inertial_times * t_i,
                       self.settle_max_inertial_times, t_i)

    def window_time(self, shear_rate: float, t_i: float) -> float:
        """Averaging window W [s] at γ̇ [1/s]."""
        return _capped(self.window_strain / shear_rate, self.window_inertial_times * t_i,
                       self.window_max_inertial_times, t_i)


def _capped(strain_time, floor, cap, t_i):
    return max(floor, strain_time if cap is None else min(strain_time, cap * t_i))


def inertial_time(diameter: float, pressure: float, particle_density: float) -> float:
    """t_i = d / √(P/ρ_s) [s]."""
    return diameter / math.sqrt(pressure / particle_density)


def shear_rate_for(inertial_number: float, pressure: float, diameter: float, particle_density: float) -> float:
    """γ̇ = I √(P/ρ_s) / d [1/s]; RheometerError for I ≤ 0 or P ≤ 0."""
    check_state(inertial_number, pressure)
    return inertial_number / inertial_time(diameter, pressure, particle_density)


def check_state(inertial_number: float, pressure: float) -> None:
    if not (math.isfinite(inertial_number) and inertial_number > 0):
        raise RheometerError(f"inertial_number = {inertial_number!r} must be in (0, inf)")
    if not (math.isfinite(pressure) and pressure > 0):
        raise RheometerError(f"pressure = {pressure!r} must be in (0, inf) Pa")


# ----------------------------------------------------------------------------- cell virial stress

@njit(cache=True)
def cell_stress(x, v, mass, start, j_index, hist, touch, box, periodic, z_lo, shear_rate, out):
    """Cell-averaged stress (compression positive) [Pa] into out (3, 3): (1/V)[Σ_contacts
    f_ij ⊗ r_ij + Σ_i m_i u_i ⊗ u_i], r_ij = x_i − x_j (Lees–Edwards minimum image), f_ij the last
    force on i by j, u_i the velocity relative to the mean shear flow γ̇ (z_i − z_mid) e_x + U
    (U the mean of v − γ̇ (z − z_mid) e_x)."""
    for a in range(3):
        for b in range(3):
            out[a, b] = 0.0
    n = x.shape[0]
    for i in range(n):
        for k in range(start[i], start[i + 1]):
            if touch[k] == 0:
                continue
            j = j_index[k]
            dx, dy, dz, img = pair_separation(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1],
                                              x[i, 2] - x[j, 2], box, periodic)
            r = (dx, dy, dz)
            for a in range(3):
                for b in range(3):
                    out[a, b] += hist[k, 6 + a] * r[b]
    zc = z_lo + 0.5 * box[2]
    m_tot, p0, p1, p2 = 0.0, 0.0, 0.0, 0.0  # the mean velocity relative to the shear profile
    for i in range(n):
        m_tot += mass[i]
        p0 += mass[i] * (v[i, 0] - shear_rate * (x[i, 2] - zc))
        p1 += mass[i] * v[i, 1]
        p2 += mass[i] * v[i, 2]
    for i in range(n):
        u0 = v[i, 0] - shear_rate * (x[i, 2] - zc) - p0 / m_tot
        u = (u0, v[i, 1] - p1 / m_tot, v[i, 2] - p2 / m_tot)
        for a in range(3):
            for b in range(3):
                out[a, b] += mass[i] * u[a] * u[b]
    vol = box[0] * box[1] * box[2]
    for a in range(3):
        for b in range(3):
            out[a, b] /= vol
    # symmetrize (the contact part is symmetric only on average with tangential forces)
    for a in range(3):
        for b in range(a + 1, 3):
            s = 0.5 * (out[a, b] + out[b, a])
            out[a, b] = s
            out[b, a] = s


def stress_invariants(stress: np.ndarray) -> tuple[float, float]:
    """(p, τ̄) of a compression-positive stress (3, 3), through the averaging module's
    functions (p = tr σ / 3, τ̄ = √(½ s:s))."""
    from dem.averaging.fields import pressure, shear_stress

    return float(pressure(stress)), float(shear_stress(stress))


# ----------------------------------------------------------------------------- the cell

class RheometerCell:
    """A sheared Lees–Edwards cell with a barostat on its height (one seed, a sequence of points).

    >>> cell = RheometerCell(ShearCell(), pressure=500.0)
    >>> point = cell.measure(0.1)          # settle, average, check steadiness
    """

    def __init__(self, cell: ShearCell, pressure: float, protocol: ShearProtocol = ShearProtocol(),
                 n_threads: int = 1):
        from dem.insertion import Box, random_packing
        from dem.simulation import Simulation
        from dem.state import ParticleState

        check_state(1.0, pressure)
        self.cell, self.pressure, self.protocol = cell, float(pressure), protocol
        d = cell.diameter
        rng = np.random.default_rng(cell.seed)
        diam = d * (1.0 + cell.polydispersity * (rng.random(cell.n_particles) - 0.5))
        diam *= d / diam.mean()
        radii = 0.5 * diam
        lz = float((np.pi / 6 * diam**3).sum()) / (cell.initial_solid_fraction * cell.length_x * cell.length_y * d * d)
        L = np.array([cell.length_x * d, cell.length_y * d, lz])
        x = random_packing(Box((0.0, 0.0, 0.0), tuple(L)), radii, seed=cell.seed, periodic=(True, True, True),
                           period=tuple(L))
        mat = cell.material
        dt = cell.rayleigh_fraction * mat.rayleigh_time(float(radii.min())) * 0.999
        params = SimulationParams(dt=dt, box_lo=(0.0, 0.0, 0.0), box_hi=tuple(L), gravity=(0.0, 0.0, 0.0),
                                  periodic=(True, True, True), contact_model=cell.contact_model,
                                  rayleigh_fraction=cell.rayleigh_fraction, n_threads=n_threads,
                                  shear_rate=0.0, skin=0.4 * d)
        state = ParticleState(x=x, v=np.zeros_like(x), omega=np.zeros_like(x), radius=radii,
                              mass=mat.density * 4.0 / 3.0 * np.pi * radii**3,
                              inertia=0.4 * mat.density * 4.0 / 3.0 * np.pi * radii**5,
                              material=np.zeros(len(x), np.int64), ids=np.arange(len(x)))
        self.sim = Simulation(state, [mat], params)
        self.dt = dt
        self.t_i = inertial_time(d, self.pressure, mat.density)
        self.grain_volume = float((4.0 / 3.0 * np.pi * radii**3).sum())
        self.compressed = False
        self._sigma = np.zeros((3, 3))

    # -- measurements of the whole cell
    def stress(self) -> np.ndarray:
        """Cell virial stress (compression positive) [Pa] of the last step."""
        s, nl = self.sim.state, self.sim.nlist
        cell_stress(s.x, s.v, s.mass, nl.start, nl.j_index, nl.hist, nl.touch, nl.box,
                    nl.periodic, float(self.sim.params.box_lo[2]), self.sim.params.shear_rate,
                    self._sigma)
        return self._sigma.copy()

    def solid_fraction(self) -> float:
        return self.grain_volume / float(np.prod(self.sim.box_length))

    def fluctuation_energy(self) -> float:
        """Kinetic energy of the motion relative to the mean shear flow [J]."""
        s = self.sim.state
        zc = self.sim.params.box_lo[2] + 0.5 * self.sim.box_length[2]
        u = s.v.copy()
        u[:, 0] -= self.sim.params.shear_rate * (s.x[:, 2] - zc)
        return 0.5 * float((s.mass * (u**2).sum(axis=1)).sum())

    # -- driving
    def set_inertial_number(self, inertial_number: float) -> float:
        """Impose γ̇ = I √(P/ρ_s)/d. The grains keep their motion relative to the mean flow: their
        x velocities change by (γ̇ − γ̇_old)(z − z_mid) and their spins about y by (γ̇ − γ̇_old)/2
        (the mean shear profile and the mean spin of simple shear), so the new profile does not
        have to diffuse in from the sliding images. Returns γ̇ [1/s]."""
        rate = shear_rate_for(inertial_number, self.pressure, self.cell.diameter, self.cell.material.density)
        change = rate - self.sim.params.shear_rate
        s = self.sim.state
        zc = self.sim.params.box_lo[2] + 0.5 * self.sim.box_length[2]
        s.v[:, 0] += change * (s.x[:, 2] - zc)
        s.omega[:, 1] += 0.5 * change
        self.sim.set_shear_rate(rate)
        return rate

    def run(self, duration: float, record=None, snapshots=None, n_snapshots: int = 0):
        """Advance ``duration`` [s] with the barostat; optionally append (t, μ, φ, E_fluct, σ_zz,
        p, σ_xx, σ_yy, σ_xy, σ_xz, σ_yz) rows (cell virial stress, compression positive) to
        ``record`` every barostat update and ``n_snapshots`` evenly spaced snapshots."""
        pr = self.protocol
        every = int(pr.barostat_every)
        n_updates = max(1, int(round(duration / (every * self.dt))))
        gain = every * self.dt / (pr.barostat_time * self.t_i)
        snap_at = set()
        if snapshots is not None and n_snapshots:
            snap_at = {int(round((k + 0.5) * n_updates / n_snapshots)) for k in range(n_snapshots)}
        for u in range(n_updates):
            self.sim.run(every)
            sig = self.stress()
            err = max(-1.0, min(1.0, (sig[2, 2] - self.pressure) / self.pressure))
            if record is not None:
                p, tau = stress_invariants(sig)
                record.append((self.sim.time, tau / p if p > 0 else np.nan, self.solid_fraction(),
                               self.fluctuation_energy(), sig[2, 2], p, sig[0, 0], sig[1, 1], sig[0, 1],
                               sig[0, 2], sig[1, 2]))
            if u in snap_at:
                snapshots.append(self.snapshot())
            self.sim.scale_box(2, 1.0 + err * gain)

    def snapshot(self):
        """A snapshot for the coarse-graining (its branch vectors are Lees–Edwards minimum
        images) with z not periodic: the averaging then sees no contact through a sliding image."""
        snap = self.sim.snapshot()
        snap.periodic = np.array([True, True, False])
        return snap

    def measure(self, inertial_number: float, progress=None) -> "RheometerPoint":
        """Settle at I, record the window (extended while not steady, up to the cap), average,
        check steadiness: one `RheometerPoint`."""
        pr = self.protocol
        t0 = time.perf_counter()
        rate = self.set_inertial_number(inertial_number)
        settle = pr.settle_time(rate, self.t_i)
        if not self.compressed:
            settle += pr.compress_inertial_times * self.t_i
            self.compressed = True
        self.run(settle)
        window = pr.window_time(rate, self.t_i)
        spacing = window / pr.n_snapshots  # one snapshot per spacing, at its end
        chunk = max(1, int(round(pr.extend_fraction * pr.n_snapshots)))
        cap = int(math.floor(pr.max_window_factor * pr.n_snapshots + 1e-9))
        record, snaps, bounds = [], [], []  # bounds: index into record where each spacing starts

        def advance(n_spacings):
            for _ in range(n_spacings):
                bounds.append(len(record))
                self.run(spacing, record=record)
                snaps.append(self.snapshot())

        advance(pr.n_snapshots)
        while True:
            first = len(snaps) - pr.n_snapshots
            rec = np.array(record[bounds[first]:])
            steady, trends = self._steadiness(rec)
            if steady or len(snaps) + chunk > cap:
                break
            advance(chunk)
        return self._point(inertial_number, rate, rec, snaps[first:], time.perf_counter() - t0, steady, trends,
                           recorded=float(rate * len(snaps) * spacing))

    def _steadiness(self, rec):
        pr = self.protocol
        return steadiness(rec[:, 0], {"mu": rec[:, 1], "phi": rec[:, 2], "energy": rec[:, 3]},
                          {"mu": pr.mu_tolerance, "phi": pr.phi_tolerance}, {"energy": pr.energy_tolerance},
                          {"mu": pr.min_independent, "phi": pr.min_independent})

    def _point(self, target, rate, rec, snaps, seconds, steady, trends, recorded) -> "RheometerPoint":
        from dem.averaging import coarse_grain
        from hopperfem.material import inertial_number

        pr = self.protocol
        L = self.sim.box_length
        d = self.cell.diameter
        gx, gy = np.meshgrid((np.arange(3) + 0.5) / 3 * L[0], (np.arange(3) + 0.5) / 3 * L[1])
        z_mid = self.sim.params.box_lo[2] + 0.5 * L[2]
        pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z_mid)])
        # one averaged stress per batch of snapshots -> mu, p per batch -> batch-means errors;
        # the whole-window average is the mean of the batch sums (equal batches)
        mu_b, phi_b, p_b, sig_b = [], [], [], []
        for k in range(pr.n_batches):
            part = snaps[k * len(snaps) // pr.n_batches:(k + 1) * len(snaps) // pr.n_batches]
            cgk = coarse_grain(part, pts, coordinates="cartesian", kernel="gaussian",
                               fields=("stress", "solid_fraction"), n_batches=1)
            sig = cgk.fields["stress"].mean(axis=0)
            p, tau = stress_invariants(sig)
            mu_b.append(tau / p)
            p_b.append(p)
            phi_b.append(float(cgk.fields["solid_fraction"].mean()))
            sig_b.append(sig * len(part))
        sig_cg = np.sum(sig_b, axis=0) / len(snaps)
        p_cg, tau_cg = stress_invariants(sig_cg)
        nb = pr.n_batches
        err = lambda a: float(np.std(a, ddof=1) / math.sqrt(nb))  # noqa: E731
        w = np.array([len(snaps[k * len(snaps) // nb:(k + 1) * len(snaps) // nb]) for k in range(nb)], float)
        phi_cg = float(np.dot(w, phi_b) / w.sum())
        # the cell values: the window-mean virial stress of the whole cell, φ from its volume
        S = rec[:, [6, 8, 9, 8, 7, 10, 9, 10, 4]].mean(axis=0).reshape(3, 3)
        p, tau = stress_invariants(S)
        _, mu_err, tau_mu = mean_and_error(rec[:, 1])
        phi, phi_err, tau_phi = mean_and_error(rec[:, 2])
        _, p_err, _ = mean_and_error(rec[:, 5])
        dt_rec = float(np.mean(np.diff(rec[:, 0]))) if len(rec) > 1 else 0.0
        mat = self.cell.material
        return RheometerPoint(
            target_I=float(target), I=float(inertial_number(rate, p, d, mat.density)), shear_rate=rate,
            mu=tau / p, mu_err=mu_err, phi=phi, phi_err=phi_err,
            pressure=p, pressure_err=p_err, sigma_zz=float(S[2, 2]),
            mu_cell=tau / p, phi_cell=phi, steady=steady,
            trends=trends, strain=float(rate * (rec[-1, 0] - rec[0, 0])), seconds=seconds,
            n_particles=self.cell.n_particles, mu_cg=tau_cg / p_cg, mu_cg_err=err(mu_b), phi_cg=phi_cg,
            phi_cg_err=err(phi_b), pressure_cg=p_cg,
            mu_correlation_strain=float(tau_mu * dt_rec * rate), phi_correlation_strain=float(tau_phi * dt_rec * rate),
            recorded_strain=recorded)


@dataclass
class RheometerPoint:
    """One steady-shear measurement. μ = τ̄/p of the window-mean virial stress of the whole cell,
    φ its mean solid fraction (grain volume / cell volume), p, I = γ̇ d/√(p/ρ_s) from the measured
    p; mu_err, phi_err, pressure_err the errors of the means of the correlated series
    (σ √(2 τ_int / n)); mu_cell, phi_cell the same values (kept for older readers); ``*_cg`` the
    project's coarse-graining at the mid-plane (check; batch-means errors); trends: per series the
    change across the window, the allowed change, τ_int [samples] and the number of independent
    samples; ``*_correlation_strain`` = τ_int as a strain; strain = the window's,
    recorded_strain = all recorded (window plus extensions)."""

    target_I: float
    I: float
    shear_rate: float
    mu: float
    mu_err: float
    phi: float
    phi_err: float
    pressure: float
    pressure_err: float
    sigma_zz: float
    mu_cell: float
    phi_cell: float
    steady: bool
    trends: dict
    strain: float
    seconds: float
    n_particles: int
    mu_cg: float = math.nan
    mu_cg_err: float = math.nan
    phi_cg: float = math.nan
    phi_cg_err: float = math.nan
    pressure_cg: float = math.nan
    mu_correlation_strain: float = math.nan
    phi_correlation_strain: float = math.nan
    recorded_strain: float = math.nan

    def to_dict(self) -> dict:
        return asdict(self)


def autocorrelation_time(y) -> float:
    """Integrated autocorrelation time τ_int [samples] of a series with its straight-line trend
    removed: τ_int = 1/2 + Σ_{k=1..M} ρ(k), M the first lag with M ≥ 5 τ_int(M) (Sokal's
    automatic window); 1/2 for uncorrelated samples, at most n/2."""
    y = np.asarray(y, float)
    n = y.size
    if n < 4:
        return 0.5
    t = np.arange(n) - 0.5 * (n - 1)
    r = y - y.mean() - t * (np.dot(t, y) / np.dot(t, t))
    var = float(np.dot(r, r)) / n
    if not var > 0:
        return 0.5
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n] / (n * var)
    tau = 0.5 + np.cumsum(acf[1:])
    lags = np.arange(1, n)
    stop = np.nonzero(lags >= 5.0 * tau)[0]
    m = int(stop[0]) if stop.size else n - 2
    return float(min(max(tau[m], 0.5), 0.5 * n))


def mean_and_error(y) -> tuple[float, float, float]:
    """(mean, its standard error σ √(2 τ_int / n), τ_int [samples]) of a correlated series."""
    y = np.asarray(y, float)
    tau = autocorrelation_time(y)
    return float(np.mean(y)), float(np.std(y) * math.sqrt(2.0 * tau / max(y.size, 1))), tau


def steadiness(t, series: dict, abs_tol: dict, rel_tol: dict, min_independent: dict | None = None
               ) -> tuple[bool, dict]:
    """The steady-state criterion (module docstring): per series a straight line through the
    samples, its change across the window against max(3 × its standard error, tolerance), the
    standard error corrected for correlated samples (× √(2 τ_int)); and, for the series named in
    ``min_independent``, at least that many independent samples n / (2 τ_int).
    Returns (all steady, {name: {"change", "allowed", "tau", "independent", "steady"}})."""
    t = np.asarray(t, float)
    need = min_independent or {}
    out, ok_all = {}, True
    for name, y in series.items():
        y = np.asarray(y, float)
        n = y.size
        tc = t - t.mean()
        sxx = max(float(np.dot(tc, tc)), 1e-300)
        slope = float(np.dot(tc, y - y.mean()) / sxx)
        resid = y - y.mean() - slope * tc
        s2 = float(np.dot(resid, resid)) / max(1, n - 2)
        tau = autocorrelation_time(y)
        se_slope = math.sqrt(s2 * 2.0 * tau / sxx)
        span = float(t[-1] - t[0]) if n else 0.0
        change = slope * span
        tol = abs_tol.get(name, 0.0) + rel_tol.get(name, 0.0) * abs(float(np.mean(y)))
        allowed = max(3.0 * se_slope * span, tol)
        independent = n / (2.0 * tau)
        ok = bool(np.isfinite(change) and abs(change) <= allowed and independent >= need.get(name, 0.0))
        out[name] = {"change": change, "allowed": allowed, "tau": tau, "independent": independent, "steady": ok}
        ok_all &= ok
    return ok_all, out


def flow_curve(inertial_numbers, pressure: float, cell: ShearCell = ShearCell(),
               protocol: ShearProtocol = ShearProtocol(), n_threads: int = 1, progress=None) -> list[RheometerPoint]:
    """μ(I), φ(I) of one seed: the points in decreasing I, each starting from the previous one's
    steady state (continuation: the low-I points, the costly ones, start dense and sheared).
    ``progress(k, n, point)`` is called after each point."""
    I = [float(i) for i in inertial_numbers]
    for i in I:
        check_state(i, pressure)
    rc = RheometerCell(cell, pressure, protocol, n_threads)
    order = sorted(range(len(I)), key=lambda k: -I[k])
    points: list = [None] * len(I)
    for n_done, k in enumerate(order):
        points[k] = rc.measure(I[k])
        if progress is not None:
            progress(n_done + 1, len(I), points[k])
    return points

"""DEM rheometer: steady simple shear at imposed normal stress in a Lees–Edwards cell.

A fully periodic cell (flow x, gradient z, vorticity y) with Lees–Edwards boundaries
(``dem.space``) is sheared at the rate γ̇ = I √(P/ρ_s) / d while a slow barostat moves its height
so that the normal stress σ_zz follows the imposed P. At steady state the coarse-grained stress
(``dem.averaging``) gives μ = τ̄/p (the continuum's τ̄ = √(½ s:s), p = −tr σ/3, DESIGN §3) and the
solid fraction φ; I is reported from the measured p: I = γ̇ d / √(p/ρ_s) (σ_zz and p differ by the
normal-stress differences).

Barostat. Every ``barostat_every`` steps the cell height is scaled by
1 + clip((σ_zz − P)/P, −1, 1) × barostat_every dt / τ_p (affine in z, `Simulation.scale_box`),
σ_zz the instantaneous cell virial stress (cheap; the coarse-graining is kept for the reported
averages). τ_p = ``barostat_time`` × t_i with the inertial time t_i = d / √(P/ρ_s); the default
100 t_i is slow enough for the stiffness of the packing: a static packing's stress responds to
a height change with a modulus K ~ P / (δ/d) (several hundred P at κ = E*/P ~ 10⁴), and the loop
gain K/P × barostat_every dt / τ_p stays below one.

Steady state. The run has a settling part and an averaging window. Over the window the series
of μ (cell virial), φ (cell) and the kinetic energy of the motion relative to the mean shear
flow are cut into ``n_batches`` batch means; a straight line fitted through them must change
by less than max(3 × its standard error, tolerance) across the window (tolerances: 0.02 in μ,
0.003 in φ, 25 % of the mean kinetic energy). A point failing any of the three is returned with
``steady = False`` and the failing series named; the fits leave it out and say so.

Averaging. ``n_snapshots`` snapshots in the window are coarse-grained (Gaussian kernel of width
one mean diameter) at a 3 × 3 grid of points in the mid-plane z = L_z/2, far from the sliding
faces (the snapshot's branch vectors are Lees–Edwards minimum images, `dem.output`, and its z axis
non-periodic, so no contact is seen through a sliding image). The batch-means error over the
snapshots is the error bar; the cell virial values are reported beside them as a check.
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
    """How long one rheometer point runs and how it is averaged (times in inertial times t_i or
    shear strains; the longer of the two applies).

    settle_strain, settle_inertial_times - settling before the window (the first point of a
        sequence adds ``compress_inertial_times`` for the barostat to compress the loose packing);
    window_strain, window_inertial_times - the averaging window;
    barostat_time - τ_p [t_i]; barostat_every - steps between barostat updates;
    n_snapshots - coarse-grained snapshots in the window; n_batches - batch means (errors, trend);
    mu_tolerance, phi_tolerance, energy_tolerance - the steady-state tolerances (see module doc).
    """

    settle_strain: float = 0.3
    settle_inertial_times: float = 80.0
    compress_inertial_times: float = 200.0
    window_strain: float = 0.6
    window_inertial_times: float = 30.0
    barostat_time: float = 100.0
    barostat_every: int = 10
    n_snapshots: int = 12
    n_batches: int = 6
    mu_tolerance: float = 0.02
    phi_tolerance: float = 0.003
    energy_tolerance: float = 0.25

    def __post_init__(self):
        c = "ShearProtocol"
        for name in ("settle_strain", "settle_inertial_times", "compress_inertial_times", "window_strain",
                     "window_inertial_times", "mu_tolerance", "phi_tolerance", "energy_tolerance"):
            v = getattr(self, name)
            _req(c, name, v, math.isfinite(v) and v >= 0, "[0, inf)")
        _req(c, "barostat_time", self.barostat_time, self.barostat_time >= 10, "[10, inf) inertial times "
             "(the barostat must be slow: τ_p ≫ d / √(P/ρ_s))")
        _req(c, "barostat_every", self.barostat_every, int(self.barostat_every) == self.barostat_every
             and self.barostat_every >= 1, "integer >= 1")
        _req(c, "n_snapshots", self.n_snapshots, self.n_snapshots >= 4, "[4, inf)")
        _req(c, "n_batches", self.n_batches, 3 <= self.n_batches <= self.n_snapshots, "[3, n_snapshots]")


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
        """Impose γ̇ = I √(P/ρ_s)/d; the grains keep their velocities. Returns γ̇ [1/s]."""
        rate = shear_rate_for(inertial_number, self.pressure, self.cell.diameter, self.cell.material.density)
        self.sim.set_shear_rate(rate)
        return rate

    def run(self, duration: float, record=None, snapshots=None, n_snapshots: int = 0):
        """Advance ``duration`` [s] with the barostat; optionally append (t, μ, φ, E_fluct, σ_zz)
        rows to ``record`` every barostat update and ``n_snapshots`` evenly spaced snapshots."""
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
                               self.fluctuation_energy(), sig[2, 2], p))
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
        """Settle at I, average over the window, check steadiness: one `RheometerPoint`."""
        pr = self.protocol
        t0 = time.perf_counter()
        rate = self.set_inertial_number(inertial_number)
        settle = max(pr.settle_strain / rate, pr.settle_inertial_times * self.t_i)
        if not self.compressed:
            settle += pr.compress_inertial_times * self.t_i
            self.compressed = True
        self.run(settle)
        window = max(pr.window_strain / rate, pr.window_inertial_times * self.t_i)
        record, snaps = [], []
        self.run(window, record=record, snapshots=snaps, n_snapshots=pr.n_snapshots)
        return self._point(inertial_number, rate, np.array(record), snaps, time.perf_counter() - t0)

    def _point(self, target, rate, rec, snaps, seconds) -> "RheometerPoint":
        from dem.averaging import coarse_grain
        from hopperfem.material import inertial_number

        pr = self.protocol
        steady, trends = steadiness(rec[:, 0], {"mu": rec[:, 1], "phi": rec[:, 2], "energy": rec[:, 3]},
                                    pr.n_batches, {"mu": pr.mu_tolerance, "phi": pr.phi_tolerance},
                                    {"energy": pr.energy_tolerance})
        L = self.sim.box_length
        d = self.cell.diameter
        gx, gy = np.meshgrid((np.arange(3) + 0.5) / 3 * L[0], (np.arange(3) + 0.5) / 3 * L[1])
        z_mid = self.sim.params.box_lo[2] + 0.5 * L[2]
        pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z_mid)])
        cg = coarse_grain(snaps, pts, coordinates="cartesian", kernel="gaussian",
                          fields=("stress", "solid_fraction"), n_batches=pr.n_batches)
        # one averaged stress per batch of snapshots -> mu, p per batch -> batch-means errors
        mu_b, phi_b, p_b = [], [], []
        for k in range(pr.n_batches):
            part = snaps[k * len(snaps) // pr.n_batches:(k + 1) * len(snaps) // pr.n_batches]
            cgk = coarse_grain(part, pts, coordinates="cartesian", kernel="gaussian",
                               fields=("stress", "solid_fraction"), n_batches=1)
            sig = cgk.fields["stress"].mean(axis=0)
            p, tau = stress_invariants(sig)
            mu_b.append(tau / p)
            p_b.append(p)
            phi_b.append(float(cgk.fields["solid_fraction"].mean()))
        sig = cg.fields["stress"].mean(axis=0)
        p, tau = stress_invariants(sig)
        nb = pr.n_batches
        err = lambda a: float(np.std(a, ddof=1) / math.sqrt(nb))  # noqa: E731
        mat = self.cell.material
        return RheometerPoint(
            target_I=float(target), I=float(inertial_number(rate, p, d, mat.density)), shear_rate=rate,
            mu=tau / p, mu_err=err(mu_b), phi=float(cg.fields["solid_fraction"].mean()), phi_err=err(phi_b),
            pressure=p, pressure_err=err(p_b), sigma_zz=float(sig[2, 2]),
            mu_cell=float(np.mean(rec[:, 1])), phi_cell=float(np.mean(rec[:, 2])), steady=steady,
            trends=trends, strain=float(rate * (rec[-1, 0] - rec[0, 0])), seconds=seconds,
            n_particles=self.cell.n_particles)


@dataclass
class RheometerPoint:
    """One steady-shear measurement. μ, φ, p from the coarse-graining (batch-means errors);
    mu_cell, phi_cell the cell virial / volume averages over the window; I from the measured p;
    trends: per series the (change across the window, allowed change)."""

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

    def to_dict(self) -> dict:
        return asdict(self)


def steadiness(t, series: dict, n_batches: int, abs_tol: dict, rel_tol: dict) -> tuple[bool, dict]:
    """The steady-state criterion (module docstring): per series the change of a straight line
    through ``n_batches`` batch means across the window, against max(3 × its standard error,
    tolerance). Returns (all steady, {name: {"change", "allowed", "steady"}})."""
    t = np.asarray(t, float)
    out, ok_all = {}, True
    for name, y in series.items():
        y = np.asarray(y, float)
        idx = np.array_split(np.arange(len(y)), n_batches)
        tb = np.array([t[i].mean() for i in idx])
        yb = np.array([y[i].mean() for i in idx])
        A = np.column_stack([np.ones_like(tb), tb - tb.mean()])
        coef, res, *_ = np.linalg.lstsq(A, yb, rcond=None)
        dof = max(1, len(tb) - 2)
        s2 = float(np.sum((yb - A @ coef) ** 2) / dof)
        se_slope = math.sqrt(s2 / max(np.sum((tb - tb.mean()) ** 2), 1e-300))
        span = float(tb[-1] - tb[0])
        change = float(coef[1] * span)
        tol = abs_tol.get(name, 0.0) + rel_tol.get(name, 0.0) * abs(float(np.mean(yb)))
        allowed = max(3.0 * se_slope * span, tol)
        ok = bool(np.isfinite(change) and abs(change) <= allowed)
        out[name] = {"change": change, "allowed": allowed, "steady": ok}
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

"""Calibration of the continuum's constants from DEM cells (DESIGN §7).

* **μ(I) and Φ(I)** from the Lees–Edwards simple-shear rheometer at imposed pressure
  (`dem.rheometer`): I from 10⁻³ to 2, two seeds; fits of the Jop law (`hopperfem.material.mu_of_I`,
  over the widest range from the lowest I where it fits within the errors, `fit_mu_I_range`),
  the dense-range line φ_max − a I (`phi_of_I_linear`, I ≤ ``dense_I_max``) and the positive form
  φ_max/(1 + I/I_φ) (`phi_of_I`) over the whole range. The points' errors are widened to the
  scatter between seeds (`include_seed_spread`); each constant's error is the larger of its
  covariance error and the spread of the per-seed fits / √(seeds). Points that fail the
  rheometer's steady-state check are listed with ``steady: false`` and left out of the fits (the
  note says how many).
* **Wall friction μ_w** (`coupling_studies.wall_cell`): a layer on a flat wall of the wall
  material, μ_w = Σ F_t / Σ F_n of the wall contacts while it slides over the wall: by default
  driven by a tilted body force at several tilts beyond the sliding threshold (``wall`` a
  `WallFrictionOptions`, `wall_friction_levels`), or (``wall`` a `SteadyWallOptions`) at steady
  sliding under the imposed normal stress, its slip velocity held by a controlled drive
  (`steady_wall_friction`, over the run's seeds).
* **h_stop(θ)**: the thinnest inclined layer on the rough base that still flows at θ
  (`h_stop`), from the inclined-layer set-up below.

Inclined layer (kept for h_stop, and `calibrate` for the inclined-layer μ(I) of older studies):
periodic in x and y on a rough base (a triangle mesh of square pyramids, period one grain
diameter, height ``base_roughness`` × d) under tilted gravity. In steady uniform flow
σ_xz/σ_zz = tan θ through the depth. Each run records the relative change of its kinetic energy
across the averaging window and is flagged steady below ``steady_tolerance``.

Fit: μ(I) = μ_s + (μ_2 − μ_s) / (I_0/I + 1) by ``scipy.optimize.curve_fit`` weighted by the
errors, with one-sigma uncertainties from the covariance with the errors taken as absolute,
widened by max(1, χ²/dof) (`_chi2_widening`).

Length: about 1900 lines in one module: the rheometer flow curve and the inclined layers (h_stop)
share the material options, the fits and the calibration.json
writer, and `hopperfem calibrate` and the comparison read all of them through this one module.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from coupling_studies.dem_side import GrainOptions
from coupling_studies.mapping import MuIConstants
from coupling_studies.wall_cell import (  # noqa: F401  (the wall cells, re-exported for the calibration's callers)
    SteadyWallOptions, WallFrictionOptions, steady_wall_friction, wall_friction_levels)
from dem.params import check_range
from hopperfem.constants import STANDARD_GRAVITY
from hopperfem.material import mu_of_I, phi_of_I, phi_of_I_linear


def _req(name, value, ok, allowed):
    check_range("InclinedLayerOptions", name, value, ok, allowed)


@dataclass(frozen=True)
class InclinedLayerOptions(GrainOptions):
    """A DEM inclined-layer calibration (SI units, angles in degrees).

    diameter [m], particle_density [kg/m^3], youngs_modulus [Pa], poisson_ratio, restitution,
    friction: the DEM grain material (``hertz_mindlin`` contact law)
    length_x, length_y : periodic box lengths in grain diameters
    layer_height : layer thickness in grain diameters (at the flowing solid fraction ~0.58)
    angles_deg : inclinations [deg]
    settle_time, run_time [s] : settling under vertical gravity, then flow at each angle
    average_fraction : last fraction of ``run_time`` averaged
    n_snapshots : snapshots in the averaging window
    base_roughness : pyramid height / d of the rough base
    rayleigh_fraction : dt / Rayleigh time
    steady_tolerance : relative kinetic-energy change across the window below which a run is 'steady'
        (reported; accelerating runs still give local μ(I) data, see the module docstring)
    min_inertial_number : runs with a bulk I below this have stopped and are left out of the fit
    n_threads : DEM threads (1, as the comparison's default: the thread count changes the run,
        see `coupling_studies.hopper_comparison.DEFAULT_DEM_THREADS`); seed
    """

    length_x: float = 10.0
    length_y: float = 4.0
    layer_height: float = 10.0
    angles_deg: tuple = (20.0, 22.0, 24.0, 26.0)
    settle_time: float = 0.2
    run_time: float = 0.8
    average_fraction: float = 0.4
    n_snapshots: int = 16
    base_roughness: float = 0.5
    rayleigh_fraction: float = 0.35
    steady_tolerance: float = 0.15
    min_inertial_number: float = 1e-3
    n_threads: int = 1
    seed: int = 3
    polydispersity: float = 0.0  # diameters uniform in d (1 ± polydispersity/2); 0: monodisperse

    def __post_init__(self):
        _req("polydispersity", self.polydispersity, 0 <= self.polydispersity < 1, "[0, 1)")
        for name in ("diameter", "particle_density", "youngs_modulus", "settle_time", "run_time"):
            v = getattr(self, name)
            _req(name, v, math.isfinite(v) and v > 0, "(0, inf)")
        for name in ("length_x", "length_y", "layer_height"):
            v = getattr(self, name)
            _req(name, v, math.isfinite(v) and v >= 3, "[3, inf) diameters")
        _req("angles_deg", self.angles_deg, len(self.angles_deg) >= 1 and all(0 < a < 60 for a in self.angles_deg),
             "non-empty, each in (0, 60) deg")
        _req("average_fraction", self.average_fraction, 0 < self.average_fraction <= 1, "(0, 1]")
        _req("n_snapshots", self.n_snapshots, int(self.n_snapshots) >= 2, ">= 2")
        _req("base_roughness", self.base_roughness, 0 < self.base_roughness <= 2, "(0, 2]")
        object.__setattr__(self, "angles_deg", tuple(float(a) for a in self.angles_deg))

    def to_dict(self) -> dict:
        return asdict(self)


# ----------------------------------------------------------------------------- the law and its fit

@dataclass(frozen=True)
class MuIFit:
    """A fitted μ(I) law: constants (with one-sigma errors), covariance of (μ_s, μ_2, I_0), data used."""

    constants: MuIConstants
    covariance: tuple
    n_points: int
    rms_residual: float
    I_range: tuple = ()
    chi2_reduced: float = math.nan  # with the data's errors as absolute (nan without errors)

    def to_dict(self) -> dict:
        c = self.constants
        return {"mu_s": c.mu_s, "mu_2": c.mu_2, "I_0": c.I_0, "mu_s_err": c.mu_s_err, "mu_2_err": c.mu_2_err,
                "I_0_err": c.I_0_err, "covariance": [list(r) for r in self.covariance],
                "n_points": self.n_points, "rms_residual": self.rms_residual, "source": c.source,
                "I_range": list(self.I_range), "chi2_reduced": self.chi2_reduced}

    def initial_slope(self) -> tuple[float, float]:
        """(b, its one-sigma error) with b = dμ/dI at I → 0 = (μ_2 − μ_s)/I_0 of the fitted law."""
        c = self.constants
        b = (c.mu_2 - c.mu_s) / c.I_0
        g = np.array([-1.0 / c.I_0, 1.0 / c.I_0, -b / c.I_0])
        var = float(g @ np.asarray(self.covariance) @ g)
        return b, math.sqrt(max(var, 0.0)) if math.isfinite(var) else 1e9


def _chi2_widening(residuals, sigma, n_params: int) -> float:
    """The factor a weighted fit's covariance (errors taken as absolute) is multiplied by:
    max(1, χ²/dof). Points that scatter more than their errors widen the parameters' errors;
    points that scatter less do not narrow them (``curve_fit``'s ``absolute_sigma=False`` scales
    by χ²/dof either way, which made the errors of a fit that happened to land close to its
    points smaller than the points' errors say)."""
    r = np.asarray(residuals, float) / np.asarray(sigma, float)
    dof = r.size - n_params
    return max(1.0, float(np.dot(r, r)) / dof) if dof > 0 else 1.0


def fit_mu_I(I, mu, mu_err=None, source: str = "fit") -> MuIFit:
    """Least-squares fit of (μ_s, μ_2, I_0) to μ(I) data; ``ValueError`` if it cannot be done.

    Needs at least 3 finite points with I > 0. The parameters are fitted as (μ_s, Δ = μ_2 − μ_s,
    ln I_0) so that the bounds μ_2 > μ_s and I_0 > 0 hold; errors are propagated back.
    """
    from scipy.optimize import curve_fit

    I = np.asarray(I, dtype=float)
    mu = np.asarray(mu, dtype=float)
    sig = None if mu_err is None else np.asarray(mu_err, dtype=float)
    ok = np.isfinite(I) & np.isfinite(mu) & (I > 0)
    if sig is not None:
        ok &= np.isfinite(sig) & (sig > 0)
    if ok.sum() < 3:
        raise ValueError(f"fit_mu_I needs at least 3 finite points with I > 0, got {int(ok.sum())}")
    I, mu = I[ok], mu[ok]
    sig = None if sig is None else sig[ok]

    def model(i, mu_s, delta, log_i0):
        return mu_of_I(i, mu_s, mu_s + delta, np.exp(log_i0))

    p0 = (max(float(mu.min()) - 0.02, 1e-3), max(float(np.ptp(mu)) * 2, 0.1), math.log(0.3))
    try:
        popt, pcov = curve_fit(model, I, mu, p0=p0, sigma=sig, absolute_sigma=sig is not None,
                               bounds=([1e-6, 1e-6, math.log(1e-4)], [2.0, 3.0, math.log(100.0)]),
                               maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"fit_mu_I: the fit did not converge ({exc})") from None
    mu_s, delta, log_i0 = popt
    if sig is not None:  # errors as given, widened (never narrowed) when the points scatter more
        pcov = pcov * _chi2_widening(mu - model(I, *popt), sig, 3)
    J = np.array([[1, 0, 0], [1, 1, 0], [0, 0, math.exp(log_i0)]])  # d(mu_s, mu_2, I_0)/d(params)
    cov = J @ pcov @ J.T
    err = np.sqrt(np.clip(np.diag(cov), 0, np.inf)) if np.all(np.isfinite(cov)) else np.full(3, np.inf)
    err = np.where(np.isfinite(err), err, 1e9)  # undetermined parameter: a huge, finite error
    resid = mu - model(I, *popt)
    chi2 = float(np.sum((resid / sig) ** 2) / max(1, I.size - 3)) if sig is not None else math.nan
    consts = MuIConstants(mu_s=float(mu_s), mu_2=float(mu_s + delta), I_0=float(math.exp(log_i0)),
                          mu_s_err=float(err[0]), mu_2_err=float(err[1]), I_0_err=float(err[2]), source=source)
    return MuIFit(constants=consts, covariance=tuple(tuple(float(v) for v in r) for r in cov),
                  n_points=int(I.size), rms_residual=float(np.sqrt(np.mean(resid**2))),
                  I_range=(float(I.min()), float(I.max())), chi2_reduced=chi2)


#: a Jop fit "fits" its range when χ² with the points' errors has a p-value of at least this
MU_FIT_P_VALUE = 1e-3


def fit_mu_I_range(I, mu, mu_err, source: str = "fit", min_points: int = 5) -> tuple[MuIFit, str]:
    """The Jop fit over the widest range from the lowest I where it fits the data within their
    errors: all points first, then dropping the highest-I point while χ² (errors absolute) has a
    p-value below `MU_FIT_P_VALUE` and more than ``min_points`` remain. Returns (fit, note: "" if
    all points fit, else what was dropped or that no range fits)."""
    from scipy.stats import chi2

    I = np.asarray(I, float)
    order = np.argsort(I)
    I, mu, err = I[order], np.asarray(mu, float)[order], np.asarray(mu_err, float)[order]
    full = fit_mu_I(I, mu, err, source)
    n = I.size
    fit = full
    while True:
        dof = max(1, fit.n_points - 3)
        if chi2.sf(fit.chi2_reduced * dof, dof) >= MU_FIT_P_VALUE:
            break
        if n - 1 < min_points:
            return full, (f"the Jop form does not fit within the errors on any range of >= {min_points} points "
                          f"from the lowest I (chi2/dof = {full.chi2_reduced:.2f} on all points); fitted to all")
        n -= 1
        fit = fit_mu_I(I[:n], mu[:n], err[:n], source)
    if n < I.size:
        return fit, (f"the Jop form fits I <= {I[n - 1]:.3g} (chi2/dof = {fit.chi2_reduced:.2f}); the "
                     f"{I.size - n} points above are left out of the mu(I) fit (chi2/dof on all: "
                     f"{full.chi2_reduced:.2f})")
    return fit, ""


# ----------------------------------------------------------------------------- the DEM runs

def corrugated_base(length_x: float, length_y: float, period: float, height: float, z0: float = 0.0):
    """A periodic field of square pyramids (``dem.walls.TriangleMesh``) covering [0, Lx] × [0, Ly]."""
    from dem.walls import TriangleMesh

    nx = max(1, int(round(length_x / period)))
    ny = max(1, int(round(length_y / period)))
    hx, hy = length_x / nx, length_y / ny
    verts, tris = [], []
    for i in range(nx):
        for j in range(ny):
            x0, y0 = i * hx, j * hy
            c = [(x0, y0, z0), (x0 + hx, y0, z0), (x0 + hx, y0 + hy, z0), (x0, y0 + hy, z0)]
            apex = (x0 + 0.5 * hx, y0 + 0.5 * hy, z0 + height)
            base = len(verts)
            verts += c + [apex]
            for k in range(4):
                tris.append((base + k, base + (k + 1) % 4, base + 4))
    return TriangleMesh(np.array(verts, float), np.array(tris, np.int64))


def _layer_geometry(o: InclinedLayerOptions):
    d = o.diameter
    Lx, Ly = o.length_x * d, o.length_y * d
    phi_flow = 0.58
    n = int(round(phi_flow * Lx * Ly * o.layer_height * d / (math.pi / 6 * d**3)))
    return d, Lx, Ly, n


def _build_simulation(o: InclinedLayerOptions):
    from dem.insertion import Box, random_packing
    from dem.params import Material, SimulationParams
    from dem.simulation import Simulation
    from dem.state import ParticleState
    from dem.walls import WallSet

    d, Lx, Ly, n = _layer_geometry(o)
    rough = o.base_roughness * d
    fill_fraction = 0.25
    fill_height = n * (math.pi / 6 * d**3) / (fill_fraction * Lx * Ly)
    z_lo = rough + 0.55 * d
    region = Box((0.0, 0.0, z_lo), (Lx, Ly, z_lo + fill_height))
    walls = WallSet()
    walls.add(corrugated_base(Lx, Ly, d, rough), name="base")
    if o.polydispersity > 0:  # diameters uniform in d (1 ± polydispersity/2), as the rheometer's cell
        rng = np.random.default_rng(o.seed)
        radii = 0.5 * d * (1.0 + o.polydispersity * (rng.random(n) - 0.5))
    else:
        radii = np.full(n, 0.5 * d)
    x = random_packing(region, radii, seed=o.seed, walls=walls, periodic=(True, True, False), period=(Lx, Ly, 1.0))
    mat = Material(youngs_modulus=o.youngs_modulus, poisson_ratio=o.poisson_ratio, density=o.particle_density,
                   restitution=o.restitution, friction=o.friction)
    dt = o.rayleigh_fraction * mat.rayleigh_time(float(radii.min())) * 0.999
    top = z_lo + fill_height + 20 * d
    params = SimulationParams(dt=dt, box_lo=(0.0, 0.0, -2 * d), box_hi=(Lx, Ly, top), periodic=(True, True, False),
                              rayleigh_fraction=o.rayleigh_fraction, n_threads=o.n_threads)
    state = (ParticleState.polydisperse(x, radii, o.particle_density) if o.polydispersity > 0
             else ParticleState.monodisperse(x, 0.5 * d, o.particle_density))
    return Simulation(state, [mat], params, walls=walls), dt, (mat, params, walls)


def _tilted(params, angle_deg: float, g: float = STANDARD_GRAVITY):
    """The same simulation parameters with gravity tilted by ``angle_deg`` about y (flow along +x)."""
    import dataclasses

    t = math.radians(angle_deg)
    return dataclasses.replace(params, gravity=(g * math.sin(t), 0.0, -g * math.cos(t)))


def run_inclined_layer(o: InclinedLayerOptions, progress: bool = False) -> tuple[dict, dict]:
    """All inclinations of one calibration; returns ``(arrays, meta)`` for the run cache."""
    from dem.averaging import coarse_grain

    t_start = time.perf_counter()
    from dem.simulation import Simulation

    sim, dt, (mat, params, walls) = _build_simulation(o)
    d, Lx, Ly, n = _layer_geometry(o)
    sim.run(int(round(o.settle_time / dt)), progress=progress)
    settled = sim.state.copy()
    rows, levels = [], []
    for angle in o.angles_deg:
        # each inclination starts from the settled bed, at rest (independent runs)
        state = settled.copy()
        state.v[:] = 0.0
        state.omega[:] = 0.0
        sim = Simulation(state, [mat], _tilted(params, angle), walls=walls)
        n_total = int(round(o.run_time / dt))
        n_window = int(round(o.average_fraction * n_total))
        every = max(1, n_window // o.n_snapshots)
        sim.run(n_total - n_window, progress=progress)
        snaps, energies = [], []

        def grab(s):
            snaps.append(s.snapshot())
            energies.append(s.state.kinetic_energy())

        sim.run(n_window, progress=progress, callback=grab, every=every)
        z_top = float(np.percentile(sim.state.x[:, 2], 98))
        z_base = o.base_roughness * d
        z_pts = np.linspace(z_base + 3 * d, z_top - 3 * d, 7)
        x_pts = np.linspace(0.1 * Lx, 0.9 * Lx, 5)
        X, Z = np.meshgrid(x_pts, z_pts)
        points = np.column_stack([X.ravel(), Z.ravel()])
        cg = coarse_grain(snaps, points, coordinates="plane",
                          fields=("pressure", "friction", "inertial_number", "solid_fraction", "velocity"),
                          outside="nan")
        I = cg.fields["inertial_number"]
        mu = cg.fields["friction"]
        ok = np.isfinite(I) & np.isfinite(mu)
        half = max(1, len(energies) // 2)
        e1, e2 = float(np.mean(energies[:half])), float(np.mean(energies[half:]))
        change = (e2 - e1) / max(e1, 1e-300)
        rows.append(dict(
            angle_deg=angle, I=float(np.mean(I[ok])) if ok.any() else np.nan,
            I_err=float(np.std(I[ok]) / math.sqrt(max(1, ok.sum()))) if ok.any() else np.nan,
            mu=float(np.mean(mu[ok])) if ok.any() else np.nan,
            mu_err=float(max(np.std(mu[ok]) / math.sqrt(max(1, ok.sum())),
                             np.nanmean(cg.errors["friction"][ok]) if ok.any() else 0.0)) if ok.any() else np.nan,
            tan_angle=math.tan(math.radians(angle)),
            solid_fraction=float(np.nanmean(cg.fields["solid_fraction"])),
            mean_speed=float(np.nanmean(np.linalg.norm(cg.fields["velocity"], axis=1))),
            energy_change=change, steady=bool(abs(change) <= o.steady_tolerance and ok.any()),
            used=bool(ok.any() and float(np.nanmean(I[ok])) > o.min_inertial_number),
            layer_height=(z_top - z_base) / d,
        ))
        # one (I, mu) point per height in the bulk: mean over x, error from the spread over x and
        # the batch-means error of the averaging
        Iz, muz = I.reshape(len(z_pts), len(x_pts)), mu.reshape(len(z_pts), len(x_pts))
        ez = cg.errors["friction"].reshape(len(z_pts), len(x_pts))
        for k in range(len(z_pts)):
            good = np.isfinite(Iz[k]) & np.isfinite(muz[k])
            if good.sum() < 2:
                continue
            spread = float(np.std(muz[k, good], ddof=1) / math.sqrt(good.sum()))
            batch = float(np.nanmean(ez[k, good])) if np.any(np.isfinite(ez[k, good])) else 0.0
            levels.append(dict(level_angle_deg=angle, level_z=(z_pts[k] - z_base) / d,
                               level_I=float(np.mean(Iz[k, good])), level_mu=float(np.mean(muz[k, good])),
                               level_mu_err=max(spread, batch, 1e-4)))
    arrays = {k: np.array([r[k] for r in rows], dtype=float) for k in rows[0]}
    for k in levels[0] if levels else ():
        arrays[k] = np.array([lv[k] for lv in levels], dtype=float)
    meta = {"options": o.to_dict(), "n_particles": n, "dt": dt, "seconds": time.perf_counter() - t_start}
    return arrays, meta


@dataclass
class CalibrationResult:
    """The data of a calibration and the fitted law (``fit`` is None if it failed; see ``note``)."""

    data: dict  # arrays: angle_deg, I, I_err, mu, mu_err, tan_angle, steady, ...
    fit: MuIFit | None
    note: str
    meta: dict
    cached: bool

    def summary(self) -> dict:
        out = {"data": {k: np.asarray(v).tolist() for k, v in self.data.items()}, "note": self.note,
               "cached": self.cached, "meta": self.meta}
        if self.fit is not None:
            out["fit"] = self.fit.to_dict()
        return out


def calibrate(options: InclinedLayerOptions = InclinedLayerOptions(), cache=None, progress: bool = False):
    """Run (or load from ``cache``) the inclined-layer DEM runs and fit μ(I) to the steady ones."""
    from coupling_studies.cache import RunCache

    cache = cache if cache is not None else RunCache(enabled=False)
    # n_threads is in the key: it sets the order of the force sums, and the layers are chaotic
    key = options.to_dict()
    arrays, meta, hit = cache.get_or_compute("inclined_layer", key,
                                             lambda: run_inclined_layer(options, progress))
    used = np.asarray(arrays["used"], bool)
    steady = np.asarray(arrays["steady"], bool)
    try:
        if "level_I" not in arrays:
            raise ValueError("no bulk levels were measured")
        level_used = np.isin(arrays["level_angle_deg"], arrays["angle_deg"][used])
        fit = fit_mu_I(arrays["level_I"][level_used], arrays["level_mu"][level_used],
                       arrays["level_mu_err"][level_used],
                       source=f"DEM inclined-layer calibration ({int(used.sum())} runs, "
                              f"{int(level_used.sum())} bulk levels)")
        note = (f"fitted to {int(used.sum())} of {used.size} inclinations ({int((used & steady).sum())} steady, "
                f"{int((used & ~steady).sum())} slowly accelerating, kinetic energy change "
                f"{', '.join(f'{c:+.0%}' for c in arrays['energy_change'][used])})")
    except ValueError as exc:
        fit, note = None, f"no fit: {exc}"
    return CalibrationResult(data=arrays, fit=fit, note=note, meta=meta, cached=hit)


def plot_calibration(result: CalibrationResult, path) -> None:
    """μ against I with error bars, the fitted law and tan θ of each run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = result.data
    fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
    st = np.asarray(d["used"], bool)
    if "level_I" in d:
        lu = np.isin(d["level_angle_deg"], d["angle_deg"][st])
        ax.errorbar(d["level_I"][lu], d["level_mu"][lu], yerr=d["level_mu_err"][lu], fmt=".", color="C0",
                    alpha=0.6, label="DEM bulk levels (fit data)")
    ax.errorbar(d["I"][st], d["mu"][st], xerr=d["I_err"][st], yerr=d["mu_err"][st], fmt="o", color="C1",
                label="DEM run means")
    if (~st).any():
        ax.plot(d["I"][~st], d["mu"][~st], "x", color="grey", label="DEM, stopped (unused)")
    ax.plot(d["I"], d["tan_angle"], "+", color="C3", label="tan θ")
    if result.fit is not None:
        c = result.fit.constants
        i = np.linspace(0, max(float(np.nanmax(d["I"])) * 1.3, 0.05), 200)
        ax.plot(i, mu_of_I(i, c.mu_s, c.mu_2, c.I_0), "k-",
                label=f"fit μs={c.mu_s:.3f}±{c.mu_s_err:.2g}, μ2={c.mu_2:.3f}±{c.mu_2_err:.2g}, I0={c.I_0:.3f}±{c.I_0_err:.2g}")
    ax.set_xlabel("inertial number I")
    ax.set_ylabel("μ = τ̄ / p")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- rheometer calibration

@dataclass(frozen=True)
class PhiFit:
    """A fitted Φ(I) law: ``form`` "linear" (phi_max − a I) or "positive" (phi_max/(1 + I/I_phi)),
    its two constants with one-sigma errors, the I range and number of points used."""

    form: str
    phi_max: float
    second: float  # a (linear) or I_phi (positive)
    phi_max_err: float
    second_err: float
    I_range: tuple
    n_points: int
    rms_residual: float

    def predict(self, I):
        if self.form == "linear":
            return phi_of_I_linear(I, self.phi_max, self.second)
        return phi_of_I(I, self.phi_max, self.second)


def _curve_fit(model, x, y, sig, p0, bounds):
    from scipy.optimize import curve_fit

    try:
        popt, pcov = curve_fit(model, x, y, p0=p0, sigma=sig, absolute_sigma=sig is not None, bounds=bounds,
                               maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"the fit did not converge ({exc})") from None
    if sig is not None:
        pcov = pcov * _chi2_widening(y - model(x, *popt), sig, len(p0))
    err = np.sqrt(np.clip(np.diag(pcov), 0, np.inf)) if np.all(np.isfinite(pcov)) else np.full(len(p0), 1e9)
    return popt, np.where(np.isfinite(err), err, 1e9), float(np.sqrt(np.mean((y - model(x, *popt)) ** 2)))


def fit_phi(I, phi, phi_err=None, form: str = "positive", I_max: float = math.inf) -> PhiFit:
    """Fit Φ(I) (``form`` "linear" on I ≤ I_max, or "positive" on I ≤ I_max); ValueError with
    fewer than 3 usable points or an unknown form."""
    if form not in ("linear", "positive"):
        raise ValueError(f"fit_phi: form = {form!r}; choose 'linear' or 'positive'")
    I = np.asarray(I, float)
    phi = np.asarray(phi, float)
    sig = None if phi_err is None else np.asarray(phi_err, float)
    ok = np.isfinite(I) & np.isfinite(phi) & (I > 0) & (I <= I_max)
    if sig is not None:
        ok &= np.isfinite(sig) & (sig > 0)
    if ok.sum() < 3:
        raise ValueError(f"fit_phi({form}) needs at least 3 finite points with 0 < I <= {I_max:g}, got {int(ok.sum())}")
    I, phi = I[ok], phi[ok]
    sig = None if sig is None else sig[ok]
    if form == "linear":
        popt, err, rms = _curve_fit(lambda i, pm, a: phi_of_I_linear(i, pm, a), I, phi, sig,
                                    (float(phi.max()), 0.2), ([0.0, -10.0], [1.0, 10.0]))
    else:
        popt, err, rms = _curve_fit(lambda i, pm, ip: phi_of_I(i, pm, ip), I, phi, sig,
                                    (float(phi.max()), 2.0), ([0.0, 1e-3], [1.0, 1e3]))
    return PhiFit(form=form, phi_max=float(popt[0]), second=float(popt[1]), phi_max_err=float(err[0]),
                  second_err=float(err[1]), I_range=(float(I.min()), float(I.max())), n_points=int(I.size),
                  rms_residual=rms)


#: the default inertial numbers: 12 from 10⁻³ to 2, denser in 0.005–0.03, where a window of 50 t_i
#: holds 0.25–1.5 strain (μ_s is measured there: in the quasi-static cell the scatter of μ falls
#: with the strain of the window, so a point at I = 0.01 says more about μ_s than one at 10⁻³
#: for the same cost; docs/calibration.md)
DEFAULT_INERTIAL_NUMBERS = (0.001, 0.0025, 0.005, 0.008, 0.0125, 0.02, 0.032, 0.07, 0.16, 0.37, 0.86, 2.0)


def _default_inertial_numbers():
    return DEFAULT_INERTIAL_NUMBERS


def calibration_protocol():
    """The rheometer protocol of the default calibration (`dem.rheometer.ShearProtocol` with
    shorter caps than its defaults): settle max(20 t_i, min(0.3 strain, 25 t_i)), window
    W = max(20 t_i, min(3 strain, 50 t_i)): 50 t_i at I ≤ 0.06, 3 strain (43 t_i) at I = 0.07,
    20 t_i at I ≥ 0.15. The earlier caps (60 and 120 t_i) put 55 % of the cost into the three
    points at I ≤ 0.0054 (0.12–0.6 strain each), and 20 t_i windows at I = 0.03–0.16 left those
    points' μ scattering by 0.015–0.02 between runs; docs/calibration.md."""
    from dem.rheometer import ShearProtocol

    return ShearProtocol(settle_max_inertial_times=25.0, window_strain=3.0, window_max_inertial_times=50.0)


@dataclass(frozen=True)
class RheometerCalibrationOptions:
    """The calibration of one material: rheometer at ``pressure`` [Pa] and ``inertial_numbers``
    over ``seeds``; Φ(I) line over I ≤ ``dense_I_max``; the wall cell; h_stop: angles [deg]
    (empty = skipped), layer heights [d] (with ``h_stop_bisections`` > 0 the range (h_min,
    h_max) that is bisected), run time [s], launch tilt [deg] and time [s], base roughness
    [d], polydispersity (None: the cell's), see `h_stop`. Cell, protocol: see `dem.rheometer`."""

    cell: object = None  # dem.rheometer.ShearCell; None = its defaults
    protocol: object = None  # dem.rheometer.ShearProtocol; None = calibration_protocol()
    pressure: float = 500.0
    inertial_numbers: tuple = field(default_factory=_default_inertial_numbers)
    seeds: tuple = (1, 2)
    dense_I_max: float = 0.3
    n_threads: int = 1
    wall: WallFrictionOptions | SteadyWallOptions | None = WallFrictionOptions()
    h_stop_angles_deg: tuple = (22.0, 23.0, 24.0, 25.0)
    h_stop_heights: tuple = (3.0, 12.0)
    h_stop_run_time: float = 0.3
    h_stop_bisections: int = 2
    h_stop_launch_tilt_deg: float = 4.0
    h_stop_launch_time: float = 0.1
    h_stop_base_roughness: float = 1.0
    h_stop_polydispersity: float | None = None  # None: the rheometer cell's

    def __post_init__(self):
        from dem.rheometer import ShearCell, check_state

        if self.cell is None:
            object.__setattr__(self, "cell", ShearCell())
        if self.protocol is None:
            object.__setattr__(self, "protocol", calibration_protocol())
        for i in self.inertial_numbers:
            check_state(i, self.pressure)
        check_range("RheometerCalibrationOptions", "inertial_numbers", self.inertial_numbers,
                 len(self.inertial_numbers) >= 3, "at least 3 values")
        check_range("RheometerCalibrationOptions", "seeds", self.seeds, len(self.seeds) >= 1, "at least one seed")
        check_range("RheometerCalibrationOptions", "h_stop_bisections", self.h_stop_bisections,
                    isinstance(self.h_stop_bisections, int) and self.h_stop_bisections >= 0, "an integer >= 0")
        if self.h_stop_angles_deg and self.h_stop_bisections:
            check_range("RheometerCalibrationOptions", "h_stop_heights", self.h_stop_heights,
                        len(self.h_stop_heights) == 2 and 3 <= min(self.h_stop_heights) < max(self.h_stop_heights),
                        "(h_min, h_max) with 3 <= h_min < h_max [d] when h_stop_bisections > 0")
        check_range("RheometerCalibrationOptions", "h_stop_launch_tilt_deg", self.h_stop_launch_tilt_deg,
                    0 <= self.h_stop_launch_tilt_deg < 30, "[0, 30) deg")
        check_range("RheometerCalibrationOptions", "h_stop_base_roughness", self.h_stop_base_roughness,
                    0 < self.h_stop_base_roughness <= 2, "(0, 2] d")
        object.__setattr__(self, "inertial_numbers", tuple(float(i) for i in self.inertial_numbers))

    def to_dict(self) -> dict:
        return {"cell": self.cell.to_dict(), "protocol": asdict(self.protocol), "pressure": self.pressure,
                "inertial_numbers": list(self.inertial_numbers), "seeds": list(self.seeds),
                "dense_I_max": self.dense_I_max, "n_threads": self.n_threads,
                "wall": asdict(self.wall) if self.wall is not None else None,
                "h_stop_angles_deg": list(self.h_stop_angles_deg), "h_stop_heights": list(self.h_stop_heights),
                "h_stop_run_time": self.h_stop_run_time, "h_stop_bisections": self.h_stop_bisections,
                "h_stop_launch_tilt_deg": self.h_stop_launch_tilt_deg, "h_stop_launch_time": self.h_stop_launch_time,
                "h_stop_base_roughness": self.h_stop_base_roughness,
                "h_stop_polydispersity": self.h_stop_polydispersity_value}

    @property
    def h_stop_polydispersity_value(self) -> float:
        """The h_stop layers' polydispersity (``h_stop_polydispersity``, or the rheometer cell's)."""
        return float(self.cell.polydispersity if self.h_stop_polydispersity is None else self.h_stop_polydispersity)


def quick_options(**overrides) -> RheometerCalibrationOptions:
    """A reduced calibration (about a minute of CPU): one seed, 5 points from I = 0.01 to 2, short
    windows, one h_stop angle with two layers (no bisection). Its dense range (I <= 0.3) has too few points for
    the linear Φ fit, which it reports as a note."""
    from dem.rheometer import ShearProtocol

    kw = dict(inertial_numbers=(0.01, 0.04, 0.15, 0.6, 2.0),
              protocol=ShearProtocol(settle_strain=0.2, settle_inertial_times=15.0, compress_inertial_times=60.0,
                                     window_strain=0.4, window_inertial_times=15.0, settle_max_inertial_times=30.0,
                                     window_max_inertial_times=40.0, max_window_factor=2.0, n_snapshots=8,
                                     n_batches=4),
              seeds=(1,), wall=WallFrictionOptions(run_time=0.15), h_stop_angles_deg=(23.0,),
              h_stop_heights=(3.0, 8.0), h_stop_run_time=0.2, h_stop_bisections=0)
    kw.update(overrides)
    return RheometerCalibrationOptions(**kw)


def _h_stop_layer(angle: float, h: float, cell, run_time: float, n_threads: int, seed: int,
                  launch_tilt_deg: float, launch_time: float, polydispersity: float = 0.0,
                  base_roughness: float = 0.5) -> dict:
    """One layer of `h_stop`: settle ``h`` d on the rough base, then (``launch_tilt_deg`` > 0) run
    ``launch_time`` at θ + the launch tilt so that it flows, then ``run_time`` at θ. Speeds are
    the mean |v_x| at half and at the end of the run at θ."""
    from dem.simulation import Simulation

    d, mat = cell.diameter, cell.material
    o = InclinedLayerOptions(diameter=d, particle_density=mat.density, youngs_modulus=mat.youngs_modulus,
                             poisson_ratio=mat.poisson_ratio, restitution=mat.restitution,
                             friction=mat.friction, layer_height=h, angles_deg=(angle,), settle_time=0.1,
                             run_time=run_time, rayleigh_fraction=cell.rayleigh_fraction,
                             n_threads=n_threads, seed=seed, polydispersity=polydispersity,
                             base_roughness=base_roughness)
    sim, dt, (m, params, walls) = _build_simulation(o)
    sim.run(int(round(o.settle_time / dt)))
    state = sim.state.copy()
    state.v[:] = 0.0
    state.omega[:] = 0.0
    launch_speed = None
    if launch_tilt_deg > 0:
        sim = Simulation(state, [m], _tilted(params, angle + launch_tilt_deg), walls=walls)
        sim.run(int(round(launch_time / dt)))
        state = sim.state.copy()
        launch_speed = float(np.mean(np.abs(state.v[:, 0])))
    sim = Simulation(state, [m], _tilted(params, angle), walls=walls)
    n_total = int(round(run_time / dt))
    sim.run(n_total // 2)
    v1 = float(np.mean(np.abs(sim.state.v[:, 0])))
    sim.run(n_total - n_total // 2)
    v2 = float(np.mean(np.abs(sim.state.v[:, 0])))
    v_min = 0.1 * math.sqrt(STANDARD_GRAVITY * d)
    return {"h_over_d": float(h), "flows": bool(v2 > v_min and v2 >= 0.8 * v1), "mean_speed": v2,
            "mean_speed_half": v1, "launch_speed": launch_speed}


def h_stop(angles_deg, heights, cell, run_time: float = 0.3, n_threads: int = 1, seed: int = 3,
           bisections: int = 0, launch_tilt_deg: float = 0.0, launch_time: float = 0.1,
           base_roughness: float = 0.5, polydispersity: float = 0.0) -> list[dict]:
    """h_stop(θ) [d], the thinnest inclined layer that keeps flowing at θ, bracketed for each θ.

    A layer of height h (diameters uniform in d (1 ± ``polydispersity``/2), on the rough base of
    pyramids of height ``base_roughness`` d, settled under vertical gravity, at rest) is launched
    for ``launch_time`` at θ + ``launch_tilt_deg`` (0: no launch, the layer starts from rest at θ,
    which measures the start height h_start >= h_stop), then runs ``run_time`` at θ; it flows if
    its mean speed at the end exceeds 0.1 √(g d) and is at least 0.8 of the speed at half the
    run (not decaying). With ``bisections`` = 0 every height of ``heights`` is run; with
    ``bisections`` = n > 0, ``heights`` = (h_min, h_max): h_min is run, and if it stops h_max;
    when h_min stops and h_max flows, the bracket is halved n times (a layer at the midpoint each
    time; flowing is taken as monotone in h). The bracket is (``below``: the thickest stopped layer under the
    thinnest flowing one, ``above``: the thinnest flowing); ``h_over_d`` its midpoint, None when
    it is open (all flow or all stop; then ``below``/``above`` gives the known bound)."""
    check_range("h_stop", "bisections", bisections, isinstance(bisections, int) and bisections >= 0,
                "an integer >= 0")
    if bisections:
        check_range("h_stop", "heights", heights, len(heights) == 2 and 3 <= min(heights) < max(heights),
                    "(h_min, h_max) with 3 <= h_min < h_max [d] when bisecting")
    out = []
    for angle in angles_deg:
        def run(h):
            return _h_stop_layer(float(angle), float(h), cell, run_time, n_threads, seed, launch_tilt_deg,
                                 launch_time, polydispersity, base_roughness)

        if bisections:
            lo_h, hi_h = float(min(heights)), float(max(heights))
            layers = [run(lo_h)]
            if not layers[0]["flows"]:  # h_min flows: h_stop < h_min, nothing to bisect
                layers.append(run(hi_h))
            if not layers[0]["flows"] and layers[1]["flows"]:
                for _ in range(bisections):
                    mid = run(0.5 * (lo_h + hi_h))
                    layers.append(mid)
                    if mid["flows"]:
                        hi_h = mid["h_over_d"]
                    else:
                        lo_h = mid["h_over_d"]
        else:
            layers = [run(h) for h in sorted(heights)]
        layers.sort(key=lambda r: r["h_over_d"])
        stopped = [r["h_over_d"] for r in layers if not r["flows"]]
        lo = max(stopped) if stopped else None
        hi = min([r["h_over_d"] for r in layers if r["flows"] and (lo is None or r["h_over_d"] > lo)], default=None)
        mid = 0.5 * (lo + hi) if lo is not None and hi is not None else None
        # monotone: no layer thinner than the thickest stopped one flows (else the bracket is not
        # the only reading of the runs: flowing is then not monotone in h at this θ)
        out.append({"theta_deg": float(angle), "h_over_d": mid, "below": lo, "above": hi, "layers": layers,
                    "monotone": lo is None or not any(r["flows"] and r["h_over_d"] < lo for r in layers)})
    return out


#: the relation `fit_nonlocal_amplitude` inverts (recorded in calibration.json)
H_STOP_RELATION = ("h_stop/d = (pi/2) A / sqrt(tan(theta) - mu_s): the stopping height of the dynamic nonlocal "
                   "fluidity form (Kamrin & Henann 2015, Soft Matter 11:179; g = 0 at the rough base, zero flux at "
                   "the surface), hopperfem.fluidity.h_stop_over_d")


def fit_nonlocal_amplitude(rows, mu_s: float, mu_s_err: float) -> dict:
    """The nonlocal amplitude A from h_stop brackets (`h_stop` rows: ``theta_deg``, ``below`` the
    thickest stopped and ``above`` the thinnest flowing layer [d], None where open) with the
    relation of `hopperfem.fluidity.h_stop_over_d` (`H_STOP_RELATION`).

    Each closed bracket maps to an interval of A (A is proportional to h_stop); its midpoint is
    that angle's A_k with the standard deviation of a uniform distribution over the interval,
    half-width / sqrt(3). A is their weighted mean; its error combines (in quadrature) the
    statistical error of the mean (scaled up by sqrt(chi^2/dof) when the angles scatter more
    than their brackets allow) and the error from mu_s (shifting mu_s by ``mu_s_err`` moves
    every A_k together; the shift of the mean is taken), and is at least ``A_outside``, the
    largest distance from A to an angle's interval (open brackets included) that A lies outside
    of (angles that contradict each other widen the error). ``consistent_interval`` is the
    intersection of every bracket's A interval, open ones included (None if empty: the brackets
    contradict the relation). Angles with tan(theta) <= mu_s + 2 mu_s_err are left out (h_stop
    is infinite or undetermined there). Returns a dict (``A`` None with a ``note`` when no closed
    bracket is usable); ValueError for a negative ``mu_s_err`` or a bad ``mu_s``."""
    from hopperfem.fluidity import nonlocal_amplitude_of_h_stop

    check_range("fit_nonlocal_amplitude", "mu_s_err", mu_s_err,
                isinstance(mu_s_err, (int, float)) and math.isfinite(mu_s_err) and mu_s_err >= 0, "[0, inf)")
    check_range("fit_nonlocal_amplitude", "mu_s", mu_s,
                isinstance(mu_s, (int, float)) and math.isfinite(mu_s) and mu_s > 0, "(0, inf)")

    def amp(h, theta, m=mu_s):
        return float(nonlocal_amplitude_of_h_stop(h, theta, m))

    lo_all, hi_all, used, skipped = 0.0, math.inf, [], []
    for r in rows:
        theta, lo, hi = float(r["theta_deg"]), r.get("below"), r.get("above")
        if math.tan(math.radians(theta)) <= mu_s + 2 * mu_s_err:
            skipped.append(theta)
            continue
        if lo is not None:
            lo_all = max(lo_all, amp(lo, theta))
        if hi is not None:
            hi_all = min(hi_all, amp(hi, theta))
        if lo is not None and hi is not None:
            a_lo, a_hi = amp(lo, theta), amp(hi, theta)
            shift = 0.5 * (amp(lo, theta, mu_s + mu_s_err) + amp(hi, theta, mu_s + mu_s_err)) - 0.5 * (a_lo + a_hi)
            used.append({"theta_deg": theta, "A": 0.5 * (a_lo + a_hi), "A_interval": [a_lo, a_hi],
                         "A_err": max((a_hi - a_lo) / (2 * math.sqrt(3.0)), 1e-9), "mu_s_shift": shift})
    interval = [lo_all, hi_all] if lo_all <= hi_all else None
    out = {"relation": H_STOP_RELATION, "mu_s": mu_s, "mu_s_err": mu_s_err, "per_angle": used,
           "consistent_interval": interval, "n_brackets": len(used), "skipped_angles_deg": skipped,
           "A": None, "A_err": None, "chi2_reduced": None}
    if not used:
        out["note"] = "no closed bracket (thickest stopped < thinnest flowing) above the yield angle: A not fitted"
        return out
    a = np.array([u["A"] for u in used])
    w = 1.0 / np.array([u["A_err"] for u in used]) ** 2
    mean = float(np.sum(w * a) / np.sum(w))
    stat = float(1.0 / math.sqrt(np.sum(w)))
    chi2 = float(np.sum(w * (a - mean) ** 2) / (len(a) - 1)) if len(a) > 1 else None
    if chi2 is not None and chi2 > 1:
        stat *= math.sqrt(chi2)
    from_mu_s = abs(float(np.sum(w * np.array([u["mu_s_shift"] for u in used])) / np.sum(w)))
    # every angle's A interval (open ends included): the error covers the largest distance from A
    # to an interval A lies outside of (angles whose brackets contradict the others)
    outside = 0.0
    for r in rows:
        theta, lo, hi = float(r["theta_deg"]), r.get("below"), r.get("above")
        if theta in skipped:
            continue
        if lo is not None:
            outside = max(outside, amp(lo, theta) - mean)
        if hi is not None:
            outside = max(outside, mean - amp(hi, theta))
    err = max(math.hypot(stat, from_mu_s), outside)
    out.update(A=mean, A_err=err, A_stat_err=stat, A_mu_s_err=from_mu_s, A_outside=outside, chi2_reduced=chi2,
               note=(f"A = {mean:.3f} ± {err:.3f} from {len(used)} closed h_stop brackets"
                     + ("" if interval is not None else
                        f"; the angles' brackets contradict each other under the relation (no common A): the error "
                        f"is widened to {outside:.3f}, the distance to the farthest interval A lies outside of")))
    return out


def nonlocal_amplitude_block(result: dict) -> dict:
    """`fit_nonlocal_amplitude` of a calibration's ``h_stop`` rows with its μ_s and μ_s_err (the
    ``nonlocal_A`` block of calibration.json); a block with ``A`` None and a note when the
    calibration has no μ_s."""
    if result.get("mu_s") is None:
        return {"A": None, "A_err": None, "relation": H_STOP_RELATION, "note": "no mu_s fit: A not fitted"}
    return fit_nonlocal_amplitude(result.get("h_stop") or [], float(result["mu_s"]), float(result["mu_s_err"]))


def _git_commit() -> str:
    import subprocess
    from pathlib import Path

    try:
        root = Path(__file__).resolve().parents[1]
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return sha + ("+dirty" if dirty else "") if sha else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _fit_all(points, dense_I_max):
    """(μ fit, linear Φ fit, positive Φ fit, notes) on the steady points; failures become notes.
    The μ fit is `fit_mu_I_range` (the widest range from the lowest I where the Jop form fits)."""
    st = [p for p in points if p["steady"]]
    notes = []
    I = np.array([p["I"] for p in st])
    fits = {}

    def mu_fit():
        fit, note = fit_mu_I_range(I, [p["mu"] for p in st], [max(p["mu_err"], 1e-4) for p in st],
                                   source="DEM Lees–Edwards rheometer")
        if note:
            notes.append("mu(I): " + note)
        return fit

    for name, fn in (("mu", mu_fit),
                     ("phi_linear", lambda: fit_phi(I, [p["phi"] for p in st], [max(p["phi_err"], 1e-4) for p in st],
                                                    "linear", dense_I_max)),
                     ("phi_positive", lambda: fit_phi(I, [p["phi"] for p in st], [max(p["phi_err"], 1e-4) for p in st],
                                                      "positive"))):
        try:
            fits[name] = fn()
        except ValueError as exc:
            fits[name] = None
            notes.append(f"{name}: {exc}")
    return fits, notes


def _fit_constants(fits) -> dict:
    """The fitted constants of `_fit_all` as a flat dict (None where a fit failed)."""
    out = {}
    mu, lin, pos = fits["mu"], fits["phi_linear"], fits["phi_positive"]
    if mu is not None:
        c = mu.constants
        b, b_err = mu.initial_slope()
        out.update(mu_s=c.mu_s, mu_2=c.mu_2, I_0=c.I_0, mu_s_err=c.mu_s_err, mu_2_err=c.mu_2_err, I_0_err=c.I_0_err,
                   mu_b=b, mu_b_err=b_err, mu_I_range=list(mu.I_range), mu_chi2_reduced=mu.chi2_reduced,
                   mu_rms_residual=mu.rms_residual, mu_n_points=mu.n_points)
    if lin is not None:
        out.update(phi_max=lin.phi_max, phi_max_err=lin.phi_max_err, phi_a=lin.second, phi_a_err=lin.second_err,
                   phi_linear_I_range=list(lin.I_range))
    if pos is not None:
        out.update(phi_max_positive=pos.phi_max, phi_max_positive_err=pos.phi_max_err, I_phi=pos.second,
                   I_phi_err=pos.second_err, phi_positive_I_range=list(pos.I_range))
    return out


#: the fitted constants whose error is max(fit covariance error, seed spread / sqrt(n seeds))
FITTED = ("mu_s", "mu_2", "I_0", "mu_b", "phi_max", "phi_a", "phi_max_positive", "I_phi")


def _seed_flow_curve(args, say=None):
    """One seed's flow curve as point dicts (a top-level function: it runs in a worker process,
    where the point lines are printed if ``verbose``; in-process they go to ``say``)."""
    from dem.rheometer import flow_curve

    o, seed, verbose = args
    cell = replace(o.cell, seed=int(seed))

    def tick(k, n, pt):
        if say is not None:
            say(f"seed {seed}: point {k}/{n}: I = {pt.I:.3g} mu = {pt.mu:.3f} ± {pt.mu_err:.3f} "
                  f"phi = {pt.phi:.4f} ± {pt.phi_err:.4f} {'steady' if pt.steady else 'NOT STEADY'} "
                  f"(strain {pt.recorded_strain:.2g}, {pt.seconds:.1f} s)")
        elif verbose:
            print(f"  seed {seed}: point {k}/{n}: I = {pt.I:.3g} mu = {pt.mu:.3f} ± {pt.mu_err:.3f} "
                  f"phi = {pt.phi:.4f} ± {pt.phi_err:.4f} {'steady' if pt.steady else 'NOT STEADY'} "
                  f"(strain {pt.recorded_strain:.2g}, {pt.seconds:.1f} s)", flush=True)

    pts = flow_curve(o.inertial_numbers, o.pressure, cell, o.protocol, o.n_threads, tick)
    return [dict(p.to_dict(), seed=int(seed)) for p in pts]


#: `include_seed_spread` pools the between-seed variance over this many neighbouring target I
#: values on each side (in the order of I): the diagnostic ``*_seed_spread`` of each point, and the
#: error itself with ``error_model`` "pooled"
SEED_SPREAD_POOL = 1

#: how `include_seed_spread` sets the points' errors by default: "scaled" (own errors times the
#: between-seed scale factor of their I range) or "pooled" (the larger of the own error and the
#: pooled spread; the analysis of the runs recorded before 2026-12-17 14:50)
ERROR_MODEL = "scaled"

#: a scale factor of `seed_scale_factors` needs this many degrees of freedom in its I range, else
#: the factor over all I is used
MIN_SCALE_DOF = 3


def seed_scale_factors(points: list, dense_I_max: float = 0.3) -> dict:
    """Between-seed scale factors of the points' own errors (a Birge ratio): per target I the
    steady points of the seeds, their weighted mean m (weights 1/err²) and Σ (x − m)²/err², summed
    over the target I values of an I range and divided by the summed degrees of freedom
    (seeds − 1 per I); S = √ of that, for "mu" and "phi", over I ≤ ``dense_I_max`` ("dense"),
    above it ("fast") and over all ("all"). S ≈ 1 when the own errors describe the scatter between
    seeds, S > 1 when they miss fluctuations slower than the window. Returns
    {key: {range: {"S": S or None, "dof": dof}}} (None without two seeds at any I of the range)."""
    groups: dict = {}
    for p in points:
        if p["steady"]:
            groups.setdefault(float(p["target_I"]), []).append(p)
    out = {}
    for key in ("mu", "phi"):
        acc = {"dense": [0.0, 0], "fast": [0.0, 0], "all": [0.0, 0]}
        for t, g in groups.items():
            if len(g) < 2:
                continue
            v = np.array([q[key] for q in g], float)
            e = np.array([q[key + "_own_err"] if q.get(key + "_own_err") is not None else q[key + "_err"]
                          for q in g], float)
            w = 1.0 / np.maximum(e, 1e-12) ** 2
            chi2 = float(np.sum(w * (v - np.sum(w * v) / np.sum(w)) ** 2))
            for r in ("dense" if t <= dense_I_max else "fast", "all"):
                acc[r][0] += chi2
                acc[r][1] += len(g) - 1
        out[key] = {r: {"S": math.sqrt(c / n) if n else None, "dof": n} for r, (c, n) in acc.items()}
    return out


def include_seed_spread(points: list, pool: int = SEED_SPREAD_POOL, error_model: str | None = None,
                        dense_I_max: float = 0.3) -> dict:
    """Widen each point's errors to cover the scatter between seeds, in place; returns the scale
    factors (`seed_scale_factors`, with the factor ``used`` per range).

    The point's own error is kept as ``mu_own_err``, ``phi_own_err`` (the error of the window
    mean of its correlated series). With ``error_model`` "scaled" (the default, `ERROR_MODEL`)
    ``mu_err``, ``phi_err`` = own error × max(1, S) with S the between-seed scale factor of the
    point's I range (I ≤ ``dense_I_max`` or above; the factor over all I when the range has fewer
    than `MIN_SCALE_DOF` degrees of freedom; 1 with one seed). Why: the own errors miss
    fluctuations slower than the window (measured over four realizations, two seeds × 1 and 2
    threads at 0bd79d0/7785328: the points' μ scattered 2 times their own errors at I ≤ 0.16,
    1 time at I ≥ 0.37), and a common factor per range estimated from every I (9 degrees of
    freedom with two seeds) keeps the points' relative weights, where the spread at one I (one
    degree of freedom, three when pooled over neighbours) gave weights that were themselves
    random. With "pooled" the error is the larger of the own error and the spread pooled over
    ``pool`` neighbouring target I on each side (the earlier analysis). Both models record the
    pooled spread per point (``*_seed_spread``, ``*_seed_spread_dof``) as a diagnostic."""
    model = ERROR_MODEL if error_model is None else error_model
    if model not in ("scaled", "pooled"):
        raise ValueError(f"error_model = {model!r}; choose 'scaled' or 'pooled'")
    for p in points:
        for key in ("mu", "phi"):
            p.setdefault(key + "_own_err", p[key + "_err"])
    groups: dict = {}
    for p in points:
        groups.setdefault(float(p["target_I"]), []).append(p)
    keys = sorted(groups)
    stats = {}
    for key in ("mu", "phi"):
        per = []
        for t in keys:
            st = [p[key] for p in groups[t] if p["steady"]]
            per.append((float(np.var(st, ddof=1)), len(st) - 1) if len(st) > 1 else (0.0, 0))
        stats[key] = per
    factors = seed_scale_factors(points, dense_I_max)
    for key in ("mu", "phi"):
        f = factors[key]
        for r in ("dense", "fast"):
            s = f[r]["S"] if f[r]["dof"] >= MIN_SCALE_DOF else f["all"]["S"]
            f[r]["used"] = max(1.0, s) if s is not None else 1.0
    for k, t in enumerate(keys):
        for key in ("mu", "phi"):
            near = stats[key][max(0, k - pool):k + pool + 1]
            dof = sum(n for _, n in near)
            spread = math.sqrt(sum(v * n for v, n in near) / dof) if dof > 0 else None
            scale = factors[key]["dense" if t <= dense_I_max else "fast"]["used"]
            for p in groups[t]:
                p[key + "_seed_spread"] = spread
                p[key + "_seed_spread_dof"] = dof
                own = p[key + "_own_err"]
                if model == "scaled":
                    p[key + "_err"] = own * scale
                else:
                    p[key + "_err"] = max(own, spread) if spread is not None else own
    return factors


#: the keys of a point in calibration.json
POINT_KEYS = ("I", "mu", "phi", "mu_err", "phi_err", "mu_own_err", "phi_own_err", "mu_seed_spread", "phi_seed_spread",
              "mu_seed_spread_dof", "phi_seed_spread_dof", "steady", "seed", "target_I", "pressure", "pressure_err",
              "mu_cell", "phi_cell", "mu_cg", "mu_cg_err", "phi_cg", "phi_cg_err", "pressure_cg",
              "mu_correlation_strain", "phi_correlation_strain", "strain", "recorded_strain", "seconds", "trends")


def analyse_points(points: list, dense_I_max: float, error_model: str | None = None) -> dict:
    """The rheometer part of calibration.json from the points of all seeds (dicts with a ``seed``,
    their own errors in ``mu_err``, ``phi_err``): the errors widened by `include_seed_spread`
    (in place), the fits of every seed (``per_seed``) and of all points together, each
    constant's ``*_err`` the larger of its covariance error (``*_fit_err``) and the spread of the
    per-seed fits / √(seeds), ``points``, ``steady_points`` and ``notes``."""
    factors = include_seed_spread(points, error_model=error_model, dense_I_max=dense_I_max)
    seeds = sorted({int(p["seed"]) for p in points})
    per_seed = {}
    for seed in seeds:
        rows = [p for p in points if int(p["seed"]) == seed]
        f, seed_notes = _fit_all(rows, dense_I_max)
        per_seed[seed] = _fit_constants(f) | {"n_steady": sum(p["steady"] for p in rows), "n_points": len(rows),
                                              "notes": seed_notes}
    fits, notes = _fit_all(points, dense_I_max)
    n_unsteady = sum(not p["steady"] for p in points)
    if n_unsteady:
        notes.append(f"{n_unsteady} of {len(points)} points not steady, left out of the fits: "
                     + ", ".join(f"I = {p['target_I']:.3g} (seed {p['seed']}: "
                                 + ", ".join(k for k, v in p["trends"].items() if not v["steady"]) + ")"
                                 for p in points if not p["steady"]))
    out = {"points": [{k: p.get(k) for k in POINT_KEYS} for p in points], "notes": notes}
    for k in ("mu_s", "mu_2", "I_0", "phi_max", "phi_a", "phi_max_positive", "I_phi", "wall_friction"):
        out[k] = out[k + "_err"] = None  # a fit or cell that fails stays None (and says why in notes)
    out.update(_fit_constants(fits))
    for k in FITTED:
        vals = [f[k] for f in per_seed.values() if f.get(k) is not None]
        spread = float(np.std(vals, ddof=1)) if len(vals) > 1 else None
        out[k + "_seed_spread"] = spread
        if out.get(k) is not None:
            out[k + "_fit_err"] = out[k + "_err"]
            if spread is not None:
                out[k + "_err"] = max(out[k + "_err"], spread / math.sqrt(len(per_seed)))
    out["per_seed"] = {str(k): v for k, v in per_seed.items()}
    out["steady_points"] = {"steady": sum(p["steady"] for p in points), "total": len(points)}
    out["analysis"] = {"seed_spread_pool": SEED_SPREAD_POOL,
                       "error_model": ERROR_MODEL if error_model is None else error_model,
                       "scale_factors": factors}
    return out


def reanalyse(result: dict, error_model: str | None = None, shape: str | None = None,
              error_floor: dict | None = None) -> dict:
    """A recorded calibration re-analysed with this code's analysis (`analyse_points` on its
    points, with their own errors restored, and `nonlocal_amplitude_block`): the DEM data are
    not re-run; ``reanalysis`` records the analysis commit and date beside the run's ``commit``.
    A file widened by `widen_to_realizations` loses the widening and its reproducibility block
    (re-run ``--reproducibility`` with the other runs). With ``shape`` (`SHAPES`) or
    ``error_floor`` (e.g. `STRAIN_NOISE_FLOOR`) the analysis option `analyse_points_shape`
    instead (not the default analysis; ``analysis`` names it). Returns a new dict."""
    import copy

    res = copy.deepcopy(result)
    if res.pop("realization_errors", None) is not None:  # the widening is not the run's analysis
        for d in [res] + list(res.get("per_seed", {}).values()):
            for k in [k for k in d if k.endswith("_run_err")]:
                d.pop(k)
        res.pop("reproducibility", None)
    points = res["points"]
    for p in points:
        p["mu_err"] = p.pop("mu_own_err", p["mu_err"])
        p["phi_err"] = p.pop("phi_own_err", p["phi_err"])
    wall = {k: res.get(k) for k in ("wall_friction", "wall_friction_err")}
    run_notes = [n for n in res.get("notes", []) if n.startswith("wall cell")]
    dense = float(res.get("options", {}).get("dense_I_max", 0.3))
    if shape is None and error_floor is None:
        res.update(analyse_points(points, dense, error_model))
    else:  # an analysis option: the default analysis' derived keys would be stale
        for k in FITTED:
            res.pop(k + "_seed_spread", None)
            res.pop(k + "_fit_err", None)
        res.update(analyse_points_shape(points, dense, shape or "per_seed", error_floor))
    res.update({k: v for k, v in wall.items() if v is not None})
    res["notes"] += run_notes
    res["nonlocal_A"] = nonlocal_amplitude_block(res)
    res["reanalysis"] = {"commit": _git_commit(), "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                         "what": "points' errors, fits and the nonlocal A re-computed from the recorded points and "
                                 "h_stop rows (coupling_studies.calibration.reanalyse); DEM not re-run"}
    return res


# ----------------------------------------------------------------------------- analysis options (not the default)
# floored errors and one μ(I), Φ(I) shape per run (docs/calibration.md, "Floored errors and a shared
# shape"); `analyse_points` above is the default analysis and is not changed by these options.

#: the strain noise of a 400-grain cell's window means per √(window strain), the floor of the points'
#: errors with ``error_floor`` (measured at I = 0.02, six seeds × 6 strain: the standard deviation of μ
#: over windows of strain γ ≈ 0.009/√γ, of φ ≈ 0.0025 at γ = 1; calibration_scatter.json, long run e1a)
STRAIN_NOISE_FLOOR = {"mu": 0.009, "phi": 0.0025}

#: the analyses of `analyse_points_shape`: "per_seed" (each seed its own 3-parameter μ(I) and
#: 2-parameter Φ(I) fits, the default), "shared" (one shape per run: μ_2 − μ_s, I_0, a and I_φ
#: shared by its seeds, each seed's level μ_s, φ_max fitted), "dense_slope" (each seed's μ_s and
#: initial slope b on I ≤ dense_I_max with I_0 of the shared fit; the run's constants and Φ(I) those
#: of "shared")
SHAPES = ("per_seed", "shared", "dense_slope")

#: the constants a single seed determines on its own under each analysis: the per-seed checks of
#: `shape_reproducibility` compare only these (a shared constant is the same for both seeds)
PER_SEED_CONSTANTS = {"per_seed": ("mu_s", "mu_2", "I_0", "phi_max"), "shared": ("mu_s", "phi_max"),
                      "dense_slope": ("mu_s", "phi_max")}


def floor_errors(points: list, dense_I_max: float = 0.3, mu_floor: float = STRAIN_NOISE_FLOOR["mu"],
                 phi_floor: float = STRAIN_NOISE_FLOOR["phi"], mu_min_strain: float = 0.0,
                 phi_min_strain: float = 0.0) -> list:
    """In place: each point's own errors (``*_own_err`` if present, else ``mu_err``, ``phi_err``)
    kept as ``mu_window_err``, ``phi_window_err``; ``mu_err``, ``phi_err`` = max(own, c/√max(γ,
    γ_min)) for points with target I < ``dense_I_max`` (γ the window strain ``strain``; c, γ_min =
    ``mu_floor``, ``mu_min_strain`` and ``phi_floor``, ``phi_min_strain``), the own error above.
    Why: the own error σ√(2τ_int/n) of a window shorter than the cell's slow fluctuations misses
    them (the quasi-static points scatter 1.3–3.3 times their own errors between realizations),
    while the strain noise of long steady runs says what a window of γ strain can give (γ_min > 0:
    a noise that stops growing below γ_min strain, as φ's does in the long runs). Returns
    ``points``; ValueError for a negative floor or a point without a positive strain."""
    for name, v in (("mu_floor", mu_floor), ("phi_floor", phi_floor), ("mu_min_strain", mu_min_strain),
                    ("phi_min_strain", phi_min_strain)):
        check_range("floor_errors", name, v, isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, "[0, inf)")
    for p in points:
        for key, c, g_min in (("mu", mu_floor, mu_min_strain), ("phi", phi_floor, phi_min_strain)):
            own = p.pop(key + "_own_err", None)
            own = p[key + "_err"] if own is None else own
            p[key + "_window_err"] = own
            if float(p["target_I"]) < dense_I_max:
                g = p.get("strain")
                check_range("floor_errors", "strain", g, g is not None and math.isfinite(g) and g > 0,
                            f"(0, inf) (point seed {p.get('seed')}, target I {p['target_I']:g})")
                own = max(own, c / math.sqrt(max(g, g_min)))
            p[key + "_err"] = own
    return points


def _joint_fit(model, I, y, sig, group, n_levels, p0, lo, hi):
    """Weighted least squares of ``model(I, level, *shared)`` where each point's ``level`` is the
    parameter of its group (``group`` an index in range(n_levels)) and the shared parameters are
    common: (parameters, covariance widened by max(1, χ²/dof) as `_chi2_widening`, χ²/dof)."""
    from scipy.optimize import curve_fit

    def f(x, *p):
        k = np.asarray(x).astype(int)
        return model(I[k], np.asarray(p[:n_levels])[group[k]], *p[n_levels:])

    x = np.arange(I.size, dtype=float)
    try:
        popt, pcov = curve_fit(f, x, y, p0=p0, sigma=sig, absolute_sigma=True, bounds=(lo, hi), maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"the shared-shape fit did not converge ({exc})") from None
    r = y - f(x, *popt)
    pcov = pcov * _chi2_widening(r, sig, len(p0))
    chi2 = float(np.sum((r / sig) ** 2) / max(1, I.size - len(p0)))
    return popt, pcov, chi2, float(np.sqrt(np.mean(r**2)))


def _groups(seeds):
    keys = sorted({int(s) for s in seeds})
    return keys, np.array([keys.index(int(s)) for s in seeds])


def fit_mu_I_shared(I, mu, mu_err, seeds, target_I=None, min_targets: int = 5) -> dict:
    """The Jop law with one shape for all seeds: μ_k(I) = `mu_of_I`(I, μ_s,k, μ_s,k + Δ, I_0), a
    level μ_s,k per seed and Δ = μ_2 − μ_s, I_0 shared, fitted to all points together (errors as
    absolute, widened by max(1, χ²/dof)); over the widest range from the lowest I where χ² has a
    p-value ≥ `MU_FIT_P_VALUE` (the highest target I dropped for all seeds at a time, at least
    ``min_targets`` target I kept), as `fit_mu_I_range`. Returns {"seeds", "mu_s": {seed: value},
    "delta", "I_0", "covariance" (of μ_s,1 … μ_s,n, Δ, I_0), "chi2_reduced", "n_points",
    "I_range", "note"}; ValueError with fewer points than parameters + 1."""
    from scipy.stats import chi2 as chi2_dist

    I, mu, sig = (np.asarray(v, float) for v in (I, mu, mu_err))
    tI = I if target_I is None else np.asarray(target_I, float)
    keys, group = _groups(seeds)
    n = len(keys)
    first = fit_mu_I(I, mu, sig).constants  # the start: one law for all points
    targets = sorted(set(tI.tolist()))
    use = len(targets)
    note = ""
    while True:
        sel = tI <= targets[use - 1]
        if sel.sum() < n + 3:
            raise ValueError(f"fit_mu_I_shared needs more than {n + 2} points, got {int(sel.sum())}")
        p0 = [first.mu_s] * n + [max(first.mu_2 - first.mu_s, 1e-3), math.log(first.I_0)]
        lo = [1e-6] * n + [1e-6, math.log(1e-4)]
        hi = [2.0] * n + [3.0, math.log(100.0)]
        popt, pcov, chi2, rms = _joint_fit(lambda i, lv, d, li0: mu_of_I(i, lv, lv + d, np.exp(li0)), I[sel], mu[sel],
                                           sig[sel], group[sel], n, p0, lo, hi)
        dof = max(1, int(sel.sum()) - n - 2)
        if chi2_dist.sf(chi2 * dof, dof) >= MU_FIT_P_VALUE or use - 1 < min_targets:
            if chi2_dist.sf(chi2 * dof, dof) < MU_FIT_P_VALUE:
                note = f"the shared Jop shape does not fit within the errors on any range (chi2/dof = {chi2:.2f})"
            break
        use -= 1
        note = f"the shared Jop shape fits target I <= {targets[use - 1]:.3g}; the points above are left out"
    J = np.eye(n + 2)
    J[-1, -1] = math.exp(popt[-1])
    cov = J @ pcov @ J.T
    return {"seeds": keys, "mu_s": {k: float(v) for k, v in zip(keys, popt[:n])}, "delta": float(popt[n]),
            "I_0": float(math.exp(popt[-1])), "covariance": cov.tolist(), "chi2_reduced": chi2,
            "rms_residual": rms, "n_points": int(sel.sum()),
            "I_range": [float(I[sel].min()), float(I[sel].max())], "note": note}


def fit_phi_shared(I, phi, phi_err, seeds, form: str = "linear", I_max: float = math.inf) -> dict:
    """Φ(I) with one shape for all seeds: ``form`` "linear" (`phi_of_I_linear`(I, φ_max,k, a), on
    I ≤ ``I_max``) or "positive" (`phi_of_I`(I, φ_max,k, I_φ)): a level φ_max,k per seed, the second
    constant shared. Returns {"seeds", "phi_max": {seed: value}, "second", "covariance" (of
    φ_max,1 … φ_max,n, second), "chi2_reduced", "n_points", "I_range"}; ValueError as `fit_phi`."""
    if form not in ("linear", "positive"):
        raise ValueError(f"fit_phi_shared: form = {form!r}; choose 'linear' or 'positive'")
    I, phi, sig = (np.asarray(v, float) for v in (I, phi, phi_err))
    seeds = np.asarray(seeds)
    sel = I <= I_max
    keys, group = _groups(seeds[sel])
    n = len(keys)
    if sel.sum() < n + 2:
        raise ValueError(f"fit_phi_shared({form}) needs more than {n + 1} points with I <= {I_max:g}, got {int(sel.sum())}")
    first = fit_phi(I[sel], phi[sel], sig[sel], form, I_max)
    model = ((lambda i, lv, a: phi_of_I_linear(i, lv, a)) if form == "linear"
             else (lambda i, lv, ip: phi_of_I(i, lv, ip)))
    lo, hi = ([0.0] * n + ([-10.0] if form == "linear" else [1e-3]), [1.0] * n + ([10.0] if form == "linear" else [1e3]))
    popt, pcov, chi2, rms = _joint_fit(model, I[sel], phi[sel], sig[sel], group, n, [first.phi_max] * n + [first.second],
                                       lo, hi)
    return {"seeds": keys, "phi_max": {k: float(v) for k, v in zip(keys, popt[:n])}, "second": float(popt[n]),
            "covariance": pcov.tolist(), "chi2_reduced": chi2, "rms_residual": rms, "n_points": int(sel.sum()),
            "I_range": [float(I[sel].min()), float(I[sel].max())]}


def _mean_of_levels(levels: dict, cov) -> tuple:
    """(mean of the seeds' levels, its error: the larger of the covariance error and the seeds'
    standard deviation / √seeds, the covariance error alone)."""
    v = np.array(list(levels.values()), float)
    n = v.size
    g = np.zeros(len(cov))
    g[:n] = 1.0 / n
    e_cov = math.sqrt(max(float(g @ np.asarray(cov) @ g), 0.0))
    e = max(e_cov, float(np.std(v, ddof=1)) / math.sqrt(n)) if n > 1 else e_cov
    return float(v.mean()), e, e_cov


def _pair_errors(keys, cov) -> dict:
    """{"a-b": error of level_a − level_b} from the joint covariance (the shared parameters'
    uncertainty moves both levels and cancels in part)."""
    C = np.asarray(cov)
    out = {}
    for i, a in enumerate(keys):
        for j, b in enumerate(keys):
            if i < j:
                out[f"{a}-{b}"] = math.sqrt(max(C[i, i] + C[j, j] - 2 * C[i, j], 0.0))
    return out


def analyse_points_shape(points: list, dense_I_max: float = 0.3, shape: str = "shared",
                         error_floor: dict | None = STRAIN_NOISE_FLOOR, scale: bool = True) -> dict:
    """The rheometer constants of a run's points under an analysis option (not the default one):
    the points' own errors restored (``*_own_err``), with ``error_floor`` ({"mu": c_μ, "phi": c_φ},
    optionally "mu_min_strain", "phi_min_strain"; or None) floored by `floor_errors`, then
    ``shape`` (`SHAPES`):

    * "per_seed": `analyse_points` (per-seed fits, scale factors) on the (floored) errors;
    * "shared": μ(I) by `fit_mu_I_shared`, Φ(I) by `fit_phi_shared` (linear on I ≤ dense_I_max,
      positive on all) on the steady points, their (floored) errors times the between-seed scale
      factors of `include_seed_spread` as in the default analysis (without them the fast points'
      φ errors are the own errors, ~5 times too small, and the positive form's fit had χ²/dof 54
      on the recorded run A; the factor compares the seeds at each I, so a seed's level offset
      widens the points' errors as well as being fitted; ``scale`` False: without them, a
      sensitivity check). The run's μ_s, φ_max are the means of
      the seeds' levels (errors the larger of the covariance error and the seeds' standard
      deviation/√seeds), μ_2 = μ_s + Δ, I_0, b = Δ/I_0, a, I_φ the shared constants;
    * "dense_slope": as "shared", but each seed's μ_s and b from its own fit on I ≤ dense_I_max
      with I_0 held at the shared fit's (the run's constants are those of "shared").

    Returns the constants as `analyse_points` names them (``mu_s``, ``mu_s_err``, …), ``per_seed``
    (only the constants a seed determines: `PER_SEED_CONSTANTS`, plus b for "dense_slope"),
    ``seed_pair_errors`` {"a-b": {constant: error of the difference}} (None for "per_seed": the
    per-seed fits are independent), ``analysis`` {shape, error_floor, chi2 of the joint fits}."""
    import copy

    if shape not in SHAPES:
        raise ValueError(f"shape = {shape!r}; choose one of {', '.join(SHAPES)}")
    pts = copy.deepcopy(points)
    for p in pts:
        for key in ("mu", "phi"):
            own = p.pop(key + "_own_err", None)
            if own is not None:
                p[key + "_err"] = own
    if error_floor is not None:
        floor_errors(pts, dense_I_max, error_floor["mu"], error_floor["phi"], error_floor.get("mu_min_strain", 0.0),
                     error_floor.get("phi_min_strain", 0.0))
    if shape == "per_seed":
        check_range("analyse_points_shape", "scale", scale, scale, "True with shape 'per_seed' (the default analysis)")
        out = analyse_points(pts, dense_I_max)
        out["seed_pair_errors"] = None
        out["analysis"].update(shape=shape, error_floor=error_floor, per_seed_constants=list(PER_SEED_CONSTANTS[shape]))
        return out
    factors = include_seed_spread(pts, error_model="scaled", dense_I_max=dense_I_max) if scale else None
    st = [p for p in pts if p["steady"]]
    arr = {k: np.array([p[k] for p in st], float) for k in ("I", "mu", "phi", "target_I")}
    mu_e = np.array([max(p["mu_err"], 1e-4) for p in st])
    phi_e = np.array([max(p["phi_err"], 1e-4) for p in st])
    seeds = np.array([int(p["seed"]) for p in st])
    m = fit_mu_I_shared(arr["I"], arr["mu"], mu_e, seeds, arr["target_I"])
    lin = fit_phi_shared(arr["I"], arr["phi"], phi_e, seeds, "linear", dense_I_max)
    pos = fit_phi_shared(arr["I"], arr["phi"], phi_e, seeds, "positive")
    keys, n = m["seeds"], len(m["seeds"])
    C = np.asarray(m["covariance"])
    out = {"points": [{k: p.get(k) for k in POINT_KEYS + ("mu_window_err", "phi_window_err") if k in p} for p in pts],
           "notes": [f"mu(I): {m['note']}"] if m["note"] else []}
    mu_s, mu_s_err, mu_s_cov = _mean_of_levels(m["mu_s"], C)
    g2 = np.zeros(n + 2)
    g2[:n], g2[n] = 1.0 / n, 1.0
    gb = np.zeros(n + 2)
    gb[n], gb[n + 1] = 1.0 / m["I_0"], -m["delta"] / m["I_0"] ** 2
    out.update(mu_s=mu_s, mu_s_err=mu_s_err, mu_s_fit_err=mu_s_cov, mu_2=mu_s + m["delta"],
               mu_2_err=math.sqrt(max(float(g2 @ C @ g2), 0.0)), I_0=m["I_0"], I_0_err=math.sqrt(max(C[-1, -1], 0.0)),
               mu_b=m["delta"] / m["I_0"], mu_b_err=math.sqrt(max(float(gb @ C @ gb), 0.0)), mu_I_range=m["I_range"],
               mu_chi2_reduced=m["chi2_reduced"], mu_rms_residual=m["rms_residual"], mu_n_points=m["n_points"])
    phi_max, phi_max_err, phi_max_cov = _mean_of_levels(lin["phi_max"], lin["covariance"])
    pm_pos, pm_pos_err, _ = _mean_of_levels(pos["phi_max"], pos["covariance"])
    out.update(phi_max=phi_max, phi_max_err=phi_max_err, phi_max_fit_err=phi_max_cov, phi_a=lin["second"],
               phi_a_err=math.sqrt(max(lin["covariance"][-1][-1], 0.0)), phi_linear_I_range=lin["I_range"],
               phi_max_positive=pm_pos, phi_max_positive_err=pm_pos_err, I_phi=pos["second"],
               I_phi_err=math.sqrt(max(pos["covariance"][-1][-1], 0.0)), phi_positive_I_range=pos["I_range"])
    per_seed = {}
    Cl, Cp = np.asarray(lin["covariance"]), np.asarray(pos["covariance"])
    for i, k in enumerate(keys):
        rows = [p for p in pts if int(p["seed"]) == k]
        li, pi = lin["seeds"].index(k), pos["seeds"].index(k)
        per_seed[str(k)] = {"mu_s": m["mu_s"][k], "mu_s_err": math.sqrt(max(C[i, i], 0.0)),
                            "phi_max": lin["phi_max"][k], "phi_max_err": math.sqrt(max(Cl[li, li], 0.0)),
                            "phi_max_positive": pos["phi_max"][k], "phi_max_positive_err": math.sqrt(max(Cp[pi, pi], 0.0)),
                            "n_steady": sum(p["steady"] for p in rows), "n_points": len(rows)}
    pair = {ab: {"mu_s": e} for ab, e in _pair_errors(keys, C).items()}
    for ab, e in _pair_errors(lin["seeds"], Cl).items():
        pair.setdefault(ab, {})["phi_max"] = e
    for ab, e in _pair_errors(pos["seeds"], Cp).items():
        pair.setdefault(ab, {})["phi_max_positive"] = e
    if shape == "dense_slope":
        I0 = m["I_0"]
        for k in keys:
            d = [p for p in st if int(p["seed"]) == k and p["I"] <= dense_I_max]
            x = np.array([p["I"] for p in d])
            popt, err, _ = _curve_fit(lambda i, ms, b: mu_of_I(i, ms, ms + b * I0, I0), x, np.array([p["mu"] for p in d]),
                                      np.array([max(p["mu_err"], 1e-4) for p in d]),
                                      (m["mu_s"][k], m["delta"] / I0), ([1e-6, 0.0], [2.0, 100.0]))
            per_seed[str(k)].update(mu_s=float(popt[0]), mu_s_err=float(err[0]), mu_b=float(popt[1]),
                                    mu_b_err=float(err[1]), mu_s_shared_shape=m["mu_s"][k], n_dense=len(d))
        for ab in pair:  # independent per-seed fits (I_0 held): the errors of a difference add
            a, b = ab.split("-")
            pair[ab]["mu_s"] = math.hypot(per_seed[a]["mu_s_err"], per_seed[b]["mu_s_err"])
    out["per_seed"] = per_seed
    out["seed_pair_errors"] = pair
    out["steady_points"] = {"steady": len(st), "total": len(pts)}
    out["analysis"] = {"shape": shape, "error_floor": error_floor, "per_seed_constants": list(PER_SEED_CONSTANTS[shape]),
                       "error_model": "scaled" if scale else "(floored) own errors", "scale_factors": factors,
                       "mu_chi2_reduced": m["chi2_reduced"], "phi_linear_chi2_reduced": lin["chi2_reduced"],
                       "phi_positive_chi2_reduced": pos["chi2_reduced"],
                       "shared": ["mu_2 - mu_s", "I_0", "mu_b", "phi_a", "I_phi"] if shape == "shared"
                       else ["I_0", "phi_a", "I_phi"]}
    return out


def shape_check_summary(checks: list) -> dict:
    """The summary of `shape_reproducibility`'s ``checks``: per level ("seeds", "same seed",
    "runs") and constant, and "all": None without a row that is not "shared", MET when every such
    row is MET, else MISSED."""
    def verdict(rows):
        rows = [c for c in rows if c["verdict"] != "shared"]
        return None if not rows else ("MET" if all(c["verdict"] == "MET" for c in rows) else "MISSED")

    summary = {lv: {k: verdict([c for c in checks if c["level"] == lv and c["compared"].startswith(k + ":")])
                    for k in REPRODUCIBILITY_TARGETS} for lv in ("seeds", "same seed", "runs")}
    summary["all"] = verdict(checks)
    return summary


def shape_reproducibility(runs: list, shape: str = "shared", error_floor: dict | None = STRAIN_NOISE_FLOOR,
                          scale: bool = True) -> dict:
    """The issue's reproducibility check under an analysis option, by a rule that a shared shape
    cannot meet trivially. ``runs`` = [(label, calibration.json dict)], each re-analysed from its
    own points by `analyse_points_shape` (``scale``: its between-seed scale factors; runs share
    no point and no fitted constant).

    * "seeds": the two seeds of a run (every pair of its seeds), only in the constants a seed
      determines on its own (`PER_SEED_CONSTANTS`: μ_s and φ_max when the shape is shared; the
      shared μ_2, I_0 get a row with verdict "shared", never MET); the error of the difference
      from the joint fit's covariance (``seed_pair_errors``) when the fit is joint;
    * "same seed": one seed number in two runs with other thread counts, the same constants;
    * "runs": every pair of runs in μ_s, μ_2, I_0, φ_max (`REPRODUCIBILITY_TARGETS`).

    A check is MET when |difference| ≤ the issue's target and ≤ 2 one-sigma errors of the
    difference, with the errors as each run's analysis states them (not widened to the
    realizations: that would use the values compared). ``summary`` per level and "all" (MET when
    every check of every level is). ``realizations``: per constant compared per seed, the
    standard deviation of the per-seed values over all the runs' seeds against their rms stated
    error (ratio > 2: the stated errors are too small; < 0.5: so large that 'within the errors'
    says little), and the same over the runs' values."""
    check_range("shape_reproducibility", "runs", runs, len(runs) >= 1, "at least one (label, calibration) pair")
    analysed = [(label, analyse_points_shape(r["points"], float(r.get("options", {}).get("dense_I_max", 0.3)),
                                             shape, error_floor, scale), r) for label, r in runs]
    compared = PER_SEED_CONSTANTS[shape]
    checks = []
    for label, a, _ in analysed:
        keys = sorted(a["per_seed"], key=int)
        for i, s1 in enumerate(keys):
            for s2 in keys[i + 1:]:
                f1, f2 = a["per_seed"][s1], a["per_seed"][s2]
                pe = (a["seed_pair_errors"] or {}).get(f"{s1}-{s2}", {})
                for k, (kind, tol) in REPRODUCIBILITY_TARGETS.items():
                    name = f"{k}: {label} seed {s1} vs seed {s2}"
                    if k not in compared:
                        checks.append({"compared": name, "level": "seeds", "verdict": "shared",
                                       "note": "shared by the run's seeds: not a per-seed constant"})
                        continue
                    checks.append(dict(_compare(name, f1[k], f1[k + "_err"], f2[k], f2[k + "_err"], kind, tol,
                                                combined_err=pe.get(k)), level="seeds"))
    for i, (la, a, ra) in enumerate(analysed):
        for lb, b, rb in analysed[i + 1:]:
            ta, tb = ra.get("options", {}).get("n_threads"), rb.get("options", {}).get("n_threads")
            for s in sorted(set(a["per_seed"]) & set(b["per_seed"]), key=int):
                if ta == tb:
                    continue
                fa, fb = a["per_seed"][s], b["per_seed"][s]
                for k in compared:
                    kind, tol = REPRODUCIBILITY_TARGETS[k]
                    checks.append(dict(_compare(f"{k}: seed {s}, {la} (threads {ta}) vs {lb} (threads {tb})", fa[k],
                                                fa[k + "_err"], fb[k], fb[k + "_err"], kind, tol), level="same seed"))
            for k, (kind, tol) in REPRODUCIBILITY_TARGETS.items():
                checks.append(dict(_compare(f"{k}: {la} vs {lb}", a[k], a[k + "_err"], b[k], b[k + "_err"], kind, tol),
                                   level="runs"))

    summary = shape_check_summary(checks)
    real = {}
    for k in sorted(set(compared) | set(REPRODUCIBILITY_TARGETS)):
        row = {}
        if k in compared:
            v = np.array([a["per_seed"][s][k] for _, a, _ in analysed for s in sorted(a["per_seed"], key=int)])
            e = np.array([a["per_seed"][s][k + "_err"] for _, a, _ in analysed for s in sorted(a["per_seed"], key=int)])
            if v.size > 1:
                sd, rms = float(np.std(v, ddof=1)), float(np.sqrt(np.mean(e**2)))
                row["seeds"] = {"n": int(v.size), "mean": float(v.mean()), "sd": sd, "rms_stated_err": rms,
                                "ratio": sd / rms if rms > 0 else None}
        v = np.array([a[k] for _, a, _ in analysed])
        e = np.array([a[k + "_err"] for _, a, _ in analysed])
        if v.size > 1:
            sd, rms = float(np.std(v, ddof=1)), float(np.sqrt(np.mean(e**2)))
            row["runs"] = {"n": int(v.size), "mean": float(v.mean()), "sd": sd, "rms_stated_err": rms,
                           "ratio": sd / rms if rms > 0 else None}
        real[k] = row
    return {"shape": shape, "error_floor": error_floor, "scale": scale, "per_seed_constants": list(compared),
            "targets": {k: f"±{tol:g}{'' if kind == 'abs' else ' (relative)'}"
                        for k, (kind, tol) in REPRODUCIBILITY_TARGETS.items()},
            "rule": SHAPE_CHECK_RULE, "checks": checks, "summary": summary, "realizations": real,
            "runs": [{"label": label, **{k: a.get(k) for k in ("mu_s", "mu_s_err", "mu_2", "mu_2_err", "I_0", "I_0_err",
                                                                "mu_b", "mu_b_err", "phi_max", "phi_max_err", "phi_a",
                                                                "phi_a_err", "phi_max_positive", "phi_max_positive_err",
                                                                "I_phi", "I_phi_err", "mu_I_range", "mu_chi2_reduced",
                                                                "notes")},
                      "threads": r.get("options", {}).get("n_threads"), "seeds": r.get("options", {}).get("seeds"),
                      "per_seed": a["per_seed"], "seed_pair_errors": a["seed_pair_errors"], "analysis": a["analysis"]}
                     for label, a, r in analysed]}


#: the rule of `shape_reproducibility` (recorded with its checks)
SHAPE_CHECK_RULE = (
    "single seeds (two seeds of a run; one seed at 1 vs 2 threads) are compared only in the constants a seed "
    "determines on its own under the analysis (per-seed fits: mu_s, mu_2, I_0, phi_max; shared shape or dense slope: "
    "mu_s and phi_max; the shared mu_2, I_0 are marked 'shared', never MET); runs (each analysed from its own seeds, "
    "sharing nothing) in mu_s, mu_2, I_0, phi_max; MET = |difference| <= the issue's target and <= 2 one-sigma errors of "
    "the difference, the errors as each run's analysis states them (not widened to the realizations), the error of "
    "two seeds' difference under a joint fit from its covariance; the target is met when every check is MET")


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children [s]."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def rheometer_calibration(options: RheometerCalibrationOptions | None = None, progress=None,
                          processes: int = 1) -> dict:
    """Run the calibration; returns the ``calibration.json`` dict (schema in docs/calibration.md).
    ``progress(message)`` is called with a line per finished point/cell (in worker processes the
    point lines are printed by the worker). ``processes`` > 1 runs the seeds' flow curves in that
    many worker processes (the same numbers: each seed is its own cell)."""
    if int(processes) != processes or processes < 1:
        raise ValueError(f"processes = {processes!r} must be an integer >= 1")
    o = options if options is not None else RheometerCalibrationOptions()
    say = progress if progress is not None else (lambda msg: None)
    t0, c0 = time.perf_counter(), _cpu_seconds()
    jobs = [(o, int(seed), progress is not None) for seed in o.seeds]
    if processes > 1 and len(jobs) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=min(int(processes), len(jobs)),
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            per_seed_rows = list(pool.map(_seed_flow_curve, jobs))
    else:
        per_seed_rows = [_seed_flow_curve(j, say) for j in jobs]
    t_rheo, c_rheo = time.perf_counter() - t0, _cpu_seconds() - c0
    points = [p for rows in per_seed_rows for p in rows]
    out = {"pressure": o.pressure}
    out.update(analyse_points(points, o.dense_I_max))
    notes = out["notes"]
    t1, c1 = time.perf_counter(), _cpu_seconds()
    if isinstance(o.wall, SteadyWallOptions):
        w = steady_wall_friction(o.wall, o.cell, o.seeds, o.n_threads, progress=say)
        out.update(wall_friction=w["mu_w"], wall_friction_err=w["mu_w_err"], wall_cell=w)
        if w["mu_w"] is not None:
            say(f"wall (steady): mu_w = {w['mu_w']:.3f} ± {w['mu_w_err']:.3f} over {w['n_steady']} steady levels, "
                f"{100 * w['rolling_share']:.0f} % of them rolling")
        if w["n_steady"] < len(w["levels"]):
            notes.append(f"wall cell (steady): {len(w['levels']) - w['n_steady']} of {len(w['levels'])} levels not "
                         "steady, left out of wall_friction")
        if w["mu_w_rolling"] is not None and w["mu_w_sliding"] is not None:
            notes.append(f"wall cell (steady): two states, rolling mu_w = {w['mu_w_rolling']['mu_w']:.3f} "
                         f"({w['mu_w_rolling']['n']} levels) and sliding {w['mu_w_sliding']['mu_w']:.3f} "
                         f"({w['mu_w_sliding']['n']}); wall_friction is their mean, its error their spread")
    elif o.wall is not None:
        w = wall_friction_levels(o.wall, o.cell, o.n_threads)
        out.update(wall_friction=w["mu_w"], wall_friction_err=w["mu_w_err"], wall_cell=w)
        say("wall: " + "; ".join(f"{lv['angle_deg']:g} deg: mu_w = {lv['mu_w']:.3f} ± {lv['mu_w_err']:.3f} at "
                                 f"{lv['slip_velocity']:.2f} m/s{'' if lv['sliding'] else ' NOT SLIDING'}"
                                 for lv in w["levels"])
            + f" -> mu_w = {w['mu_w']:.3f} ± {w['mu_w_err']:.3f}")
        if not all(lv["sliding"] for lv in w["levels"]):
            notes.append("wall cell: a level did not slide; its mu_w is a lower bound of the sliding friction "
                         "and is left out of wall_friction")
    t2, c2 = time.perf_counter(), _cpu_seconds()
    if o.h_stop_angles_deg:
        out["h_stop"] = h_stop(o.h_stop_angles_deg, o.h_stop_heights, o.cell, o.h_stop_run_time, o.n_threads,
                               bisections=o.h_stop_bisections, launch_tilt_deg=o.h_stop_launch_tilt_deg,
                               launch_time=o.h_stop_launch_time, base_roughness=o.h_stop_base_roughness,
                               polydispersity=o.h_stop_polydispersity_value)
        say("h_stop: " + ", ".join(f"{r['theta_deg']:g} deg -> {r['h_over_d']}" for r in out["h_stop"]))
    else:
        out["h_stop"] = []
    out["nonlocal_A"] = nonlocal_amplitude_block(out)
    if out["nonlocal_A"].get("note"):
        say("nonlocal A: " + out["nonlocal_A"]["note"])
    t3, c3 = time.perf_counter(), _cpu_seconds()
    out.update(material=asdict(o.cell.material), cell=o.cell.to_dict(), options=o.to_dict(),
               commit=_git_commit(), date=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
               seconds=t3 - t0,
               timing={"wall_seconds": t3 - t0, "cpu_seconds": c3 - c0, "processes": int(processes),
                       "threads": int(o.n_threads),
                       "stages": {"rheometer": {"wall_seconds": t_rheo, "cpu_seconds": c_rheo},
                                  "wall_cell": {"wall_seconds": t2 - t1, "cpu_seconds": c2 - c1},
                                  "h_stop": {"wall_seconds": t3 - t2, "cpu_seconds": c3 - c2}}})
    return out


def cached_rheometer_calibration(options: RheometerCalibrationOptions | None = None, cache=None,
                                 progress=None) -> tuple[dict, bool]:
    """`rheometer_calibration` through the run cache (`coupling_studies.cache.RunCache`, kind
    "rheometer_calibration", keyed by the hash of ``options.to_dict()``: material, cell,
    protocol, pressure, I values, seeds, threads). Returns (result, cache hit)."""
    from coupling_studies.cache import RunCache

    o = options if options is not None else RheometerCalibrationOptions()
    cache = cache if cache is not None else RunCache(enabled=False)
    _, meta, hit = cache.get_or_compute("rheometer_calibration", o.to_dict(),
                                        lambda: ({}, rheometer_calibration(o, progress)))
    return meta, hit


#: the recorded default calibration (``hopperfem calibrate`` at a commit, plus a benchmark block)
RECORDED_CALIBRATION = "benchmarks/results/calibration.json"


def _options_key(d: dict) -> dict:
    """An options dict in its JSON form without the thread count (it changes the run's round-off,
    not what is measured)."""
    import json

    from coupling_studies.report import to_jsonable

    out = json.loads(json.dumps(to_jsonable(d)))
    out.pop("n_threads", None)
    return out


def recorded_calibration(options: RheometerCalibrationOptions | None = None, path=None) -> dict | None:
    """The recorded calibration (`RECORDED_CALIBRATION` in the repository, or ``path``) if its
    recorded options (material, cell, protocol, pressure, I values, seeds, wall and h_stop cells)
    equal ``options`` ignoring the thread count; else None (also when the file is absent or
    unreadable). A caller then uses it instead of re-running the calibration."""
    import json
    from pathlib import Path

    o = options if options is not None else RheometerCalibrationOptions()
    f = Path(path) if path is not None else Path(__file__).resolve().parents[1] / RECORDED_CALIBRATION
    try:
        rec = json.loads(f.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or not isinstance(rec.get("options"), dict):
        return None
    return rec if _options_key(rec["options"]) == _options_key(o.to_dict()) else None


#: the issue's reproducibility targets: absolute for mu_s, phi_max; relative for mu_2, I_0
REPRODUCIBILITY_TARGETS = {"mu_s": ("abs", 0.01), "mu_2": ("rel", 0.2), "I_0": ("rel", 0.2),
                           "phi_max": ("abs", 0.005)}


def _compare(label, a, a_err, b, b_err, kind, tol, combined_err=None) -> dict:
    """One check: b − a against the target (``kind`` "abs": ``tol``; "rel": ``tol`` × the mean
    magnitude) and against 2 one-sigma errors of the difference, ``combined_err`` (default
    hypot(a_err, b_err): independent values)."""
    diff = b - a
    allowed = tol if kind == "abs" else tol * 0.5 * (abs(a) + abs(b))
    comb = math.hypot(a_err, b_err) if combined_err is None else float(combined_err)
    within_tol = abs(diff) <= allowed
    within_err = abs(diff) <= 2.0 * comb
    return {"compared": label, "a": a, "a_err": a_err, "b": b, "b_err": b_err, "difference": diff,
            "target": allowed, "combined_err": comb, "within_target": bool(within_tol),
            "within_errors": bool(within_err), "verdict": "MET" if within_tol and within_err else "MISSED"}


def _run_keys(result: dict) -> tuple:
    o = result.get("options", {})
    seeds = tuple(int(x) for x in o.get("seeds", sorted(int(k) for k in result.get("per_seed", {}))))
    return o.get("n_threads"), seeds or None  # None: not known


def run_label(result: dict, reference: dict | None = None) -> str:
    """"threads N, seeds a,b" of a calibration.json (its options); against a ``reference`` run
    only what differs from it ("threads 2", "seeds 3,4"; both when both differ or neither)."""
    (t, s), ref = _run_keys(result), (_run_keys(reference) if reference is not None else None)
    parts = [f"threads {t}"] + ([] if s is None else ["seeds " + ",".join(str(x) for x in s)])
    if ref is not None:
        same_seeds = s is None or ref[1] is None or s == ref[1]
        if (t == ref[0]) != same_seeds:
            return parts[0] if t != ref[0] else parts[1]
    return ", ".join(parts)


def _seed_checks(result: dict, label: str) -> list:
    seeds = sorted(result.get("per_seed", {}), key=int)
    out = []
    if len(seeds) >= 2:
        s1, s2 = result["per_seed"][seeds[0]], result["per_seed"][seeds[1]]
        for k, (kind, tol) in REPRODUCIBILITY_TARGETS.items():
            if s1.get(k) is not None and s2.get(k) is not None:
                out.append(dict(_compare(f"{k}: seed {seeds[0]} vs seed {seeds[1]}{label}", s1[k], s1[k + "_err"],
                                         s2[k], s2[k + "_err"], kind, tol), level="seeds"))
    return out


def realization_spread(runs: list) -> dict:
    """The spread over realizations beside the stated errors: ``runs`` = [(label, calibration.json
    dict)]; per fitted constant (`FITTED`) the per-seed fits of every run (each a
    realization: seeds, and thread counts, which change the round-off and so the chaotic
    trajectory) with their stated errors, their mean, standard deviation (ddof 1), the rms of the
    stated errors and the ratio of the two (≈ 1 when the stated errors describe the scatter; with
    n realizations the ratio itself is uncertain by about 1/√(2(n − 1))); and the same for the
    runs' combined fits (``runs``)."""
    out = {}
    for k in FITTED:
        seeds, whole = [], []
        for label, r in runs:
            for sd, f in sorted(r.get("per_seed", {}).items(), key=lambda kv: int(kv[0])):
                if f.get(k) is not None:
                    seeds.append({"label": f"{label}: seed {sd}", "value": f[k], "err": f[k + "_err"]})
            if r.get(k) is not None:
                whole.append({"label": label, "value": r[k], "err": r[k + "_err"]})

        def stats(rows):
            v = np.array([x["value"] for x in rows], float)
            e = np.array([x["err"] for x in rows], float)
            if v.size < 2:
                return {"n": int(v.size), "values": rows}
            sd, rms = float(np.std(v, ddof=1)), float(np.sqrt(np.mean(e**2)))
            return {"n": int(v.size), "mean": float(v.mean()), "sd": sd, "rms_stated_err": rms,
                    "ratio": sd / rms if rms > 0 else None, "values": rows}

        out[k] = {"seeds": stats(seeds), "runs": stats(whole)}
    return out


def widen_to_realizations(result: dict, spread: dict, labels: list) -> dict:
    """A copy of a calibration whose errors cover the scatter over realizations of its protocol:
    for each fitted constant with a standard deviation sd over the per-seed fits of several runs
    (``spread`` = `realization_spread`), a per-seed fit's error becomes max(its error, sd) and the
    combined constant's max(its error, sd/√(seeds of the run)); the errors before are kept as
    ``*_run_err``; ``nonlocal_A`` is re-fitted with the widened μ_s error;
    ``realization_errors`` says from which runs. Why: within one run, the scale factor of the
    points' errors and the spread of two per-seed fits (one degree of freedom) cannot see a
    seed's offset that persists over its consecutive quasi-static points (measured: seeds 3 and 4
    of the default protocol differ by 0.033 in μ_s and 0.008 in φ_max, each beyond 4 of its own
    errors), while the per-seed fits of several runs can."""
    import copy

    res = copy.deepcopy(result)
    n_seeds = max(1, len(res.get("per_seed", {})))
    used = {}
    for k, v in spread.items():
        sd = v["seeds"].get("sd")
        if sd is None or res.get(k) is None:
            continue
        used[k] = {"sd": sd, "n": v["seeds"]["n"]}
        res[k + "_run_err"] = res[k + "_err"]
        res[k + "_err"] = max(res[k + "_err"], sd / math.sqrt(n_seeds))
        for f in res.get("per_seed", {}).values():
            if f.get(k) is not None:
                f[k + "_run_err"] = f[k + "_err"]
                f[k + "_err"] = max(f[k + "_err"], sd)
    res["realization_errors"] = {
        "runs": list(labels), "constants": used, "commit": _git_commit(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "rule": "per-seed error max(error, sd over the per-seed fits of these runs); combined max(error, sd/sqrt(seeds)); "
                "the errors before in *_run_err"}
    if res.get("h_stop") is not None and res.get("mu_s") is not None:
        res["nonlocal_A"] = nonlocal_amplitude_block(res)
    return res


def reproducibility(result: dict, other=None, other_label=None, widen: bool = False) -> dict:
    """The issue's reproducibility check of a calibration: its per-seed fits against each other,
    and for every run in ``other`` (one calibration.json dict or a list of them: the same protocol
    on another thread count or with other seeds; ``other_label`` a label or a list, default
    `run_label`) that run's per-seed fits against each other and its combined fit against
    ``result``'s. A constant MEETS the target when the difference is within the issue's tolerance
    (`REPRODUCIBILITY_TARGETS`) and within 2 combined one-sigma errors (the per-seed fits'
    errors; the combined fits' ``*_err``). ``realizations`` is `realization_spread` of all runs.
    With ``widen`` the checks use every run's errors widened by `widen_to_realizations` (the
    spread over all the runs' per-seed fits), and ``widened`` holds ``result`` so widened."""
    others = [] if other is None else (list(other) if isinstance(other, (list, tuple)) else [other])
    if other_label is None:
        labels = [run_label(o, result) for o in others]
    else:
        labels = list(other_label) if isinstance(other_label, (list, tuple)) else [other_label]
    if len(labels) != len(others):
        raise ValueError(f"other_label: {len(labels)} labels for {len(others)} runs")
    all_labels = [run_label(result)] + labels
    spread = realization_spread(list(zip(all_labels, [result] + others)))
    if widen:
        result = widen_to_realizations(result, spread, all_labels)
        others = [widen_to_realizations(o, spread, all_labels) for o in others]
    out = {"targets": {k: f"±{tol:g}{'' if kind == 'abs' else ' (relative)'}"
                       for k, (kind, tol) in REPRODUCIBILITY_TARGETS.items()},
           "errors": "widened to the spread over the runs' per-seed fits (widen_to_realizations)" if widen
           else "as stated by each run",
           "rule": "MET = |difference| <= target and <= 2 combined one-sigma errors", "checks": [],
           "label": run_label(result), "commit": _git_commit(),
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    out["checks"] += _seed_checks(result, "")
    out["others"] = []
    for o, label in zip(others, labels):
        out["others"].append({
            "label": label, "commit": o.get("commit"), "date": o.get("date"),
            "threads": o.get("options", {}).get("n_threads"), "seeds": o.get("options", {}).get("seeds"),
            "steady_points": o.get("steady_points"), "timing": o.get("timing"), "benchmark": o.get("benchmark"),
            "constants": {k: o.get(k) for k in ("mu_s", "mu_2", "I_0", "mu_b", "phi_max", "phi_a", "I_phi",
                                                "phi_max_positive", "wall_friction")},
            "errors": {k: o.get(k + "_err") for k in ("mu_s", "mu_2", "I_0", "mu_b", "phi_max", "phi_a", "I_phi",
                                                       "phi_max_positive", "wall_friction")},
            "per_seed": o.get("per_seed"), "nonlocal_A": o.get("nonlocal_A")})
        out["checks"] += _seed_checks(o, f" ({label})")
        for k, (kind, tol) in REPRODUCIBILITY_TARGETS.items():
            if result.get(k) is not None and o.get(k) is not None:
                out["checks"].append(dict(_compare(f"{k}: {run_label(result, o)} vs {label}", result[k],
                                                   result[k + "_err"], o[k], o[k + "_err"], kind, tol), level="runs"))
    if len(others) == 1:  # the single-run form of the earlier records
        out["other"] = out["others"][0]
    out["realizations"] = spread
    if widen:
        out["widened"] = result
    def verdict(checks, k):
        mine = [c for c in checks if c["compared"].startswith(k + ":")]
        return "MET" if mine and all(c["verdict"] == "MET" for c in mine) else ("MISSED" if mine else None)

    out["summary"] = {k: verdict(out["checks"], k) or "MISSED" for k in REPRODUCIBILITY_TARGETS}
    # the same by level: the runs' combined fits (two seeds each) against each other, and single seeds
    for level in ("runs", "seeds"):
        out["summary_" + level] = {k: verdict([c for c in out["checks"] if c["level"] == level], k)
                                   for k in REPRODUCIBILITY_TARGETS}
    return out


def plot_rheometer_calibration(result: dict, path) -> None:
    """μ(I) and φ(I) with error bars, non-steady points marked, and the fits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = result["points"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    for steady, fmt, lab in ((True, "o", "DEM (steady)"), (False, "x", "DEM, not steady (unused)")):
        sel = [p for p in pts if p["steady"] == steady]
        if not sel:
            continue
        a1.errorbar([p["I"] for p in sel], [p["mu"] for p in sel], yerr=[p["mu_err"] for p in sel], fmt=fmt,
                    label=lab, ms=4)
        a2.errorbar([p["I"] for p in sel], [p["phi"] for p in sel], yerr=[p["phi_err"] for p in sel], fmt=fmt,
                    label=lab, ms=4)
    i = np.geomspace(min(p["I"] for p in pts) * 0.7, max(p["I"] for p in pts) * 1.3, 200)
    if result.get("mu_s") is not None:
        a1.plot(i, mu_of_I(i, result["mu_s"], result["mu_2"], result["I_0"]), "k-",
                label=f"μs={result['mu_s']:.3f}±{result['mu_s_err']:.2g}, μ2={result['mu_2']:.3f}±"
                      f"{result['mu_2_err']:.2g}, I0={result['I_0']:.3f}±{result['I_0_err']:.2g}")
    if result.get("phi_max") is not None:
        il = i[i <= result["phi_linear_I_range"][1]]
        a2.plot(il, phi_of_I_linear(il, result["phi_max"], result["phi_a"]), "k-",
                label=f"φmax − a I: {result['phi_max']:.3f}, a = {result['phi_a']:.3f}")
    if result.get("I_phi") is not None:
        a2.plot(i, phi_of_I(i, result["phi_max_positive"], result["I_phi"]), "k--",
                label=f"φmax/(1+I/Iφ): {result['phi_max_positive']:.3f}, Iφ = {result['I_phi']:.3g}")
    for a, lab in ((a1, "μ = τ̄ / p"), (a2, "φ")):
        a.set_xscale("log")
        a.set_xlabel("inertial number I")
        a.set_ylabel(lab)
        a.legend(fontsize=7)
    fig.suptitle(f"DEM rheometer, P = {result['pressure']:g} Pa")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def recorded_cell(result: dict):
    """The `dem.rheometer.ShearCell` (with its material) a calibration.json was run with."""
    from dem.params import Material
    from dem.rheometer import ShearCell

    cell = dict(result["options"]["cell"])
    mat = {k: (math.inf if v is None and k == "rolling_viscous" else v) for k, v in cell.pop("material").items()}
    return ShearCell(material=Material(**mat), **cell)


def with_wall_cell(result: dict, wall: SteadyWallOptions | WallFrictionOptions, seeds=(1, 2), n_threads: int = 1,
                   progress=None) -> dict:
    """A copy of the calibration ``result`` (a calibration.json dict) with its wall cell measured
    again by ``wall`` (the steady cell over ``seeds``, or the tilted cell), on the grains and cell
    of the recorded run: ``wall_friction``, its error, ``wall_cell`` and ``options["wall"]``
    replaced; everything the rheometer and the inclined layers measured is kept. The copy says so:
    ``wall_cell_replaced`` = {"commit", "date", "from", "seeds", "previous_wall_friction", ...} and a
    note. `hopperfem compare` and the studies take it as their ``calibration_file``."""
    import copy

    from hopperfem.provenance import provenance

    cell = recorded_cell(result)
    t0, c0 = time.perf_counter(), _cpu_seconds()
    if isinstance(wall, SteadyWallOptions):
        w = steady_wall_friction(wall, cell, seeds, n_threads, progress=progress)
        cell_name = "steady"
    else:
        w = wall_friction_levels(wall, cell, n_threads)
        cell_name = "tilted"
    if w["mu_w"] is None:
        raise ValueError(f"with_wall_cell: no steady level of the {cell_name} wall cell ({len(w['levels'])} run); "
                         "wall_friction left unmeasured")
    out = copy.deepcopy(result)
    prov = provenance()
    out["wall_cell_replaced"] = {
        "commit": prov["commit"], "date": prov["date"],
        "cell": cell_name, "seeds": [int(x) for x in seeds] if cell_name == "steady" else None,
        "from_commit": result.get("commit"), "previous_wall_friction": result.get("wall_friction"),
        "previous_wall_friction_err": result.get("wall_friction_err"),
        "cpu_seconds": _cpu_seconds() - c0, "wall_seconds": time.perf_counter() - t0}
    out.update(wall_friction=w["mu_w"], wall_friction_err=w["mu_w_err"], wall_cell=w)
    out["options"]["wall"] = asdict(wall)
    out.setdefault("notes", []).append(
        f"wall cell replaced at {prov['commit'][:7]} by the {cell_name} cell: mu_w {w['mu_w']:.3f} ± {w['mu_w_err']:.3f} "
        f"(was {result.get('wall_friction')}); the rheometer and h_stop are those of commit {result.get('commit')}")
    return out


def write_calibration(result: dict, out_dir) -> tuple:
    """Write ``calibration.json`` and ``calibration.png`` into ``out_dir`` (and, with the steady
    wall cell, ``calibration_wall.png``: `coupling_studies.wall_cell.plot_steady_wall`); returns
    the paths of the first two."""
    import json
    from pathlib import Path

    from coupling_studies.report import to_jsonable

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pj, pp = out / "calibration.json", out / "calibration.png"
    pj.write_text(json.dumps(to_jsonable(result), indent=1))
    plot_rheometer_calibration(result, pp)
    wall = result.get("wall_cell") or {}
    if wall.get("levels") and "rolling_fraction" in wall["levels"][0]:  # the steady wall cell
        from coupling_studies.wall_cell import plot_steady_wall

        plot_steady_wall(wall["levels"], out / "calibration_wall.png",
                         title=f"steady wall cell, P = {result['pressure']:g} Pa: "
                               f"mu_w = {result['wall_friction']:.3f} ± {result['wall_friction_err']:.3f}")
    return pj, pp


def main(argv=None) -> int:
    """``python -m coupling_studies.calibration [--out DIR] [--quick]``: the rheometer calibration;
    ``--reproducibility A.json B.json [C.json ...]``: add the reproducibility check of A (its
    seeds, each other run's seeds, A vs each other run: the same protocol on another thread count
    or with other seeds) and the spread over all realizations to A.json. With ``--shape`` and/or
    ``--floor-errors`` (analysis options, not the default) ``--reproducibility`` prints
    `shape_reproducibility` of the runs and writes nothing; ``--reanalyse`` re-analyses in place
    with the option. ``--wall-cell-of JSON [--wall-seeds ...] --out DIR``: the recorded calibration
    with its wall cell measured again by the steady cell (`with_wall_cell`)."""
    import argparse
    import json
    from pathlib import Path

    from coupling_studies.report import to_jsonable

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/calibration")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--reproducibility", nargs="+", metavar="JSON",
                    help="A.json B.json [C.json ...]: add the reproducibility check of A against the others "
                         "(the same protocol on another thread count or with other seeds) to A.json")
    ap.add_argument("--reanalyse", nargs="+", metavar="JSON",
                    help="re-analyse recorded calibration.json files in place (reanalyse); DEM not re-run")
    ap.add_argument("--shape", choices=SHAPES, default=None,
                    help="with --reanalyse / --reproducibility: an analysis option (not the default): 'shared' "
                         "(one mu(I), Phi(I) shape per run, a level per seed), 'dense_slope', or 'per_seed'")
    ap.add_argument("--wall-cell-of", metavar="JSON", default=None,
                    help="measure the steady wall cell again for a recorded calibration.json (its grains, "
                         "pressure and particle-wall friction; --wall-seeds) and write the copy to OUT/calibration.json")
    ap.add_argument("--wall-seeds", type=int, nargs="+", default=[1, 2, 3, 4],
                    help="with --wall-cell-of: the steady wall cell's seeds (default 1 2 3 4)")
    ap.add_argument("--floor-errors", action="store_true",
                    help="with --reanalyse / --reproducibility: floor the points' errors at the strain noise "
                         "(STRAIN_NOISE_FLOOR / sqrt(window strain), I < dense_I_max)")
    a = ap.parse_args(argv)
    floor = STRAIN_NOISE_FLOOR if a.floor_errors else None
    if a.reproducibility and (a.shape is not None or floor is not None):
        runs = [(Path(f).stem, json.loads(Path(f).read_text())) for f in a.reproducibility]
        rep = shape_reproducibility(runs, a.shape or "per_seed", floor)
        print(f"analysis: shape {rep['shape']}, error floor {rep['error_floor']}; rule: {rep['rule']}")
        for r in rep["runs"]:
            print(f"{r['label']}: mu_s {r['mu_s']:.4f} ± {r['mu_s_err']:.4f}, mu_2 {r['mu_2']:.3f} ± {r['mu_2_err']:.3f}, "
                  f"I_0 {r['I_0']:.3f} ± {r['I_0_err']:.3f}, phi_max {r['phi_max']:.4f} ± {r['phi_max_err']:.4f}; "
                  "per seed " + ", ".join(f"{s}: mu_s {v['mu_s']:.4f}, phi_max {v['phi_max']:.4f}"
                                          for s, v in r["per_seed"].items()))
        for c in rep["checks"]:
            if c["verdict"] == "shared":
                print(f"{c['compared']}: shared (not compared)")
                continue
            print(f"{c['compared']}: {c['a']:.4g} ± {c['a_err']:.2g} vs {c['b']:.4g} ± {c['b_err']:.2g} "
                  f"(diff {c['difference']:+.3g}, target {c['target']:.3g}, 2 x error of the difference "
                  f"{2 * c['combined_err']:.3g}) {c['verdict']}")
        print("summary:", rep["summary"])
        return 0
    if a.wall_cell_of:
        base = json.loads(Path(a.wall_cell_of).read_text())
        wall = SteadyWallOptions(wall_friction=float(base["options"]["wall"]["wall_friction"]),
                                 pressure=float(base["pressure"]))
        res = with_wall_cell(base, wall, tuple(a.wall_seeds), progress=print)
        pj, _ = write_calibration(res, a.out)
        print(f"wrote {pj}: wall_friction {res['wall_friction']:.4f} ± {res['wall_friction_err']:.4f} "
              f"(was {base.get('wall_friction')})")
        return 0
    if a.reanalyse:
        for f in a.reanalyse:
            path = Path(f)
            res = reanalyse(json.loads(path.read_text()), shape=a.shape, error_floor=floor)
            path.write_text(json.dumps(to_jsonable(res), indent=1))
            A = res["nonlocal_A"]
            print(f"{f}: mu_s {res['mu_s']:.4f} ± {res['mu_s_err']:.4f}, phi_max {res['phi_max']:.4f} ± "
                  f"{res['phi_max_err']:.4f}, A = {A['A']} ± {A['A_err']}")
        return 0
    if a.reproducibility:
        pa, *pb = (Path(x) for x in a.reproducibility)
        ra = json.loads(pa.read_text())
        rep = reproducibility(ra, [json.loads(p.read_text()) for p in pb], widen=len(pb) > 0)
        if "widened" in rep:  # A's errors cover the spread over all the runs' realizations
            ra = rep.pop("widened")
            print("errors widened to the spread over the realizations: " + ", ".join(
                f"{k} {ra[k + '_run_err']:.2g} -> {ra[k + '_err']:.2g}" for k in ra["realization_errors"]["constants"]))
        ra["reproducibility"] = rep
        pa.write_text(json.dumps(to_jsonable(ra), indent=1))
        for c in rep["checks"]:
            print(f"{c['compared']}: {c['a']:.4g} ± {c['a_err']:.2g} vs {c['b']:.4g} ± {c['b_err']:.2g} "
                  f"(diff {c['difference']:+.3g}, target {c['target']:.3g}, 2 x combined error "
                  f"{2 * c['combined_err']:.3g}) {c['verdict']}")
        for k, v in rep["realizations"].items():
            s = v["seeds"]
            if s.get("sd") is not None:
                print(f"{k}: {s['n']} realizations, mean {s['mean']:.4g}, sd {s['sd']:.2g}, rms stated error "
                      f"{s['rms_stated_err']:.2g} (ratio {s['ratio']:.2f})")
        print("summary:", rep["summary"], "runs:", rep["summary_runs"], "single seeds:", rep["summary_seeds"])
        return 0
    res = rheometer_calibration(quick_options() if a.quick else None, progress=print)
    pj, _ = write_calibration(res, a.out)
    print(f"wrote {pj}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""μ(I) calibration from DEM: steady inclined-layer flows, periodic in x and y, averaged into μ(I) data.

Why an inclined layer (and not simple shear between walls): the DEM has no Lees–Edwards
boundaries and no moving walls, while a layer flowing down a rough incline needs only periodic
boundaries and a fixed rough base. In steady uniform flow the momentum balance fixes the
stress ratio σ_xz/σ_zz = tan θ through the depth; the inertial number is then (nearly) uniform
in the bulk (the Bagnold regime), so each inclination gives points near one I. Both I and
μ = τ̄/p are *measured* by the coarse-graining (``dem.averaging``, plane coordinates averaged over
the periodic depth y) in the bulk of the layer, away from the base and the free surface, and
time-averaged over the last part of the run; the batch-means error of the averaging and the
spread over the bulk give the error bars.

The rough base is a triangle mesh of square pyramids (period one grain diameter, height
``base_roughness`` × d), so no particle needs to be frozen.

Steadiness: each run records the relative change of its kinetic energy across the averaging window
and is flagged steady below ``steady_tolerance``. μ(I) is a *local* law, so the (I, τ̄/p) pairs
measured at each height of a slowly accelerating layer are still rheology data even though the
global balance τ/p = tan θ no longer holds there; the fit therefore uses one point per bulk height
of every run that flows (bulk I above ``min_inertial_number``; a stopped layer is left out), and
the report lists the energy change of each run beside it.

Fit: μ(I) = μ_s + (μ_2 − μ_s) / (I_0/I + 1) by ``scipy.optimize.curve_fit`` weighted by the
errors, with one-sigma uncertainties from the covariance (``absolute_sigma=False``).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from coupling_studies.mapping import MuIConstants
from hopperfem.material import mu_of_I


def _req(name, value, ok, allowed):
    if not ok:
        raise ValueError(f"InclinedLayerOptions.{name} = {value!r} is outside the allowed range {allowed}")


@dataclass(frozen=True)
class InclinedLayerOptions:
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

    diameter: float = 3e-3
    particle_density: float = 2500.0
    youngs_modulus: float = 5e6
    poisson_ratio: float = 0.3
    restitution: float = 0.5
    friction: float = 0.5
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

    def __post_init__(self):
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

    def to_dict(self) -> dict:
        c = self.constants
        return {"mu_s": c.mu_s, "mu_2": c.mu_2, "I_0": c.I_0, "mu_s_err": c.mu_s_err, "mu_2_err": c.mu_2_err,
                "I_0_err": c.I_0_err, "covariance": [list(r) for r in self.covariance],
                "n_points": self.n_points, "rms_residual": self.rms_residual, "source": c.source}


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
        popt, pcov = curve_fit(model, I, mu, p0=p0, sigma=sig, absolute_sigma=False,
                               bounds=([1e-6, 1e-6, math.log(1e-4)], [2.0, 3.0, math.log(100.0)]),
                               maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"fit_mu_I: the fit did not converge ({exc})") from None
    mu_s, delta, log_i0 = popt
    J = np.array([[1, 0, 0], [1, 1, 0], [0, 0, math.exp(log_i0)]])  # d(mu_s, mu_2, I_0)/d(params)
    cov = J @ pcov @ J.T
    err = np.sqrt(np.clip(np.diag(cov), 0, np.inf)) if np.all(np.isfinite(cov)) else np.full(3, np.inf)
    err = np.where(np.isfinite(err), err, 1e9)  # undetermined parameter: a huge, finite error
    resid = mu - model(I, *popt)
    consts = MuIConstants(mu_s=float(mu_s), mu_2=float(mu_s + delta), I_0=float(math.exp(log_i0)),
                          mu_s_err=float(err[0]), mu_2_err=float(err[1]), I_0_err=float(err[2]), source=source)
    return MuIFit(constants=consts, covariance=tuple(tuple(float(v) for v in r) for r in cov),
                  n_points=int(I.size), rms_residual=float(np.sqrt(np.mean(resid**2))))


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
    radii = np.full(n, 0.5 * d)
    x = random_packing(region, radii, seed=o.seed, walls=walls, periodic=(True, True, False), period=(Lx, Ly, 1.0))
    mat = Material(youngs_modulus=o.youngs_modulus, poisson_ratio=o.poisson_ratio, density=o.particle_density,
                   restitution=o.restitution, friction=o.friction)
    dt = o.rayleigh_fraction * mat.rayleigh_time(0.5 * d) * 0.999
    top = z_lo + fill_height + 20 * d
    params = SimulationParams(dt=dt, box_lo=(0.0, 0.0, -2 * d), box_hi=(Lx, Ly, top), periodic=(True, True, False),
                              rayleigh_fraction=o.rayleigh_fraction, n_threads=o.n_threads)
    state = ParticleState.monodisperse(x, 0.5 * d, o.particle_density)
    return Simulation(state, [mat], params, walls=walls), dt, (mat, params, walls)


def _tilted(params, angle_deg: float, g: float = 9.81):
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


def main(argv=None) -> int:
    """``python -m coupling_studies.calibration [--out DIR] [--quick]``: run, fit, plot, write JSON."""
    import argparse
    import json
    from pathlib import Path

    from coupling_studies.cache import RunCache
    from coupling_studies.report import to_jsonable

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/calibration")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-cache", action="store_true")
    a = ap.parse_args(argv)
    opts = InclinedLayerOptions(run_time=0.4, settle_time=0.15, angles_deg=(20.0, 24.0, 28.0)) if a.quick \
        else InclinedLayerOptions()
    res = calibrate(opts, RunCache(enabled=not a.no_cache), progress=True)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    plot_calibration(res, out / "mu_I_calibration.png")
    (out / "calibration.json").write_text(json.dumps(to_jsonable(res.summary()), indent=2))
    print(json.dumps(to_jsonable(res.summary().get("fit", res.note)), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""DEM against FEM on the same hopper: the main job behind ``hopperfem compare``.

A prediction, not a fit: the FEM takes from the DEM only what the calibration cells give and the
grain material, nothing from the DEM hopper it is compared with. Composed of, driven by
:func:`run_comparison` (one model, a report folder) or :func:`compare_models` (several models on
one DEM run, for the outlet study):

1. the case (``hopperfem.cases``): one geometry for both methods; the FEM domain is that geometry,
   its top the top of the bin (the DEM's recycling holds its bed there: the DEM bed height is
   measured and reported beside it);
2. the DEM side (:mod:`coupling_studies.dem_side`): one `dem.hopper` discharge run with
   recycling, cached on disk by its parameters, and what is measured on its snapshots
   (discharge rate, bed surface, wall stresses, fields coarse-grained onto the FEM vertices);
3. the calibration (``calibration="rheometer"``, the default): μ(I), Φ(I) and the wall friction
   μ_w of the DEM Lees–Edwards rheometer and wall-friction cells of the same grains
   (:mod:`coupling_studies.calibration`): the recorded ``benchmarks/results/calibration.json``
   when its options match, else the run cache, else computed; or DESIGN.md's glass-bead values
   (``calibration="design"``, the quick mode's default); or a given ``calibration.json``
   (``calibration_file``). The mapping (:mod:`coupling_studies.mapping`): bulk density
   ρ_s φ_max of the calibration's Φ(I), grain size, μ(I), μ_w of the wall cell;
4. the FEM side (:mod:`coupling_studies.fem_side`): the steady flow of the model
   (``FemOptions.model``: local μ(I), dilatant μ(I)–Φ(I), nonlocal fluidity) on the same
   geometry, read through `hopperfem.post`;
5. the metrics (:mod:`coupling_studies.metrics`) and the report folder
   (:mod:`coupling_studies.report`); ``results.json`` carries ``model`` and ``provenance``
   (every continuum input, its value and where it came from).

Plane wedge hopper: a DEM slab periodic in depth y against plane-strain FEM (rates per unit
depth). Conical hopper: 3D DEM against axisymmetric FEM.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coupling_studies import compare
from coupling_studies.dem_side import (  # noqa: F401  (public names of the comparison's DEM side)
    DEFAULT_DEM_THREADS, DEM_SETUP_VERSION, DemHopperOptions, average_dem_onto_points, dem_discharge_rate,
    dem_hopper_parameters, dem_threads, dem_wall_stress, free_surface_height,
    liggghts_dem_side, run_dem_hopper, snapshots_from_arrays, wall_stations)
from coupling_studies.fem_side import (  # noqa: F401
    MODELS, NONLOCAL_BASE, FemOptions, FemSolution, fem_discharge_rate, fem_vertex_fields, fem_wall_stress,
    has_dilatancy, is_nonlocal, solve_fem)
from coupling_studies.mapping import GLASS_BEADS, DemMaterial, continuum_parameters
from dem.params import check_range
from hopperfem.provenance import provenance as run_provenance
from coupling_studies.metrics import TARGETS, discharge_limit, metrics_and_results  # noqa: F401

#: The model of ``hopperfem compare`` when none is asked for (docs/coupling.md says why): the
#: dilatant μ(I)–Φ(I) law, with the pressure-jump stabilization of its continuity equation
#: (`coupling_studies.fem_side.DILATANT_STABILIZATION`): on the default wedge it is the model
#: that meets the discharge target; should its steady solve not converge, the run reports the
#: local law's results and says so (:func:`_model_results_or_local`).
DEFAULT_MODEL = "dilatant"

#: The model of ``hopperfem compare --quick``: the smoke test's coarse mesh and design constants
#: exercise the pipeline with the local μ(I) law.
QUICK_MODEL = "local"

#: Φ(I) of DESIGN.md §7's literature values for frictional spheres (GDR MiDi 2004, da Cruz et al.
#: 2005): φ_max = 0.60, slope a = 0.25 at small I, in the positive form φ_max/(1 + I/I_φ) with
#: the same slope (I_φ = φ_max / a = 2.4). Used with ``calibration="design"`` only.
DESIGN_PHI = {"phi_max": 0.60, "I_phi": 2.4}

CALIBRATIONS = ("rheometer", "design")


@dataclass(frozen=True)
class ComparisonOptions:
    """Everything that shapes a comparison run. The model is ``fem.model``."""

    quick: bool = False
    calibration: str = "rheometer"
    dem: DemHopperOptions = DemHopperOptions()
    fem: FemOptions = FemOptions(model=DEFAULT_MODEL)
    calibration_file: str | None = None  # a calibration.json to use as is (calibration="rheometer")
    geometry_overrides: dict = field(default_factory=dict)  # {"wedge"|"conical": {field: value}}
    stagnant_fraction: float = 0.1  # stagnant: speed below this fraction of the mass-flow bin speed
    beverloo_C: float | None = None  # None: 0.555 plane (free-fall arch), 0.58 circular
    beverloo_k: float = 1.5
    use_cache: bool = True
    cache_dir: str | None = None
    progress: bool = True
    dem_from: str | None = None  # a finished LIGGGHTS run (`hopperfem export-liggghts`) as the DEM side

    def __post_init__(self):
        if self.calibration not in CALIBRATIONS:
            raise ValueError(f"calibration = {self.calibration!r} is not one of {CALIBRATIONS}")
        if self.calibration_file is not None and self.calibration != "rheometer":
            raise ValueError("calibration_file needs calibration = 'rheometer'")
        check_range("ComparisonOptions", "stagnant_fraction", self.stagnant_fraction, 0 < self.stagnant_fraction < 1, "(0, 1)")

    @property
    def model(self) -> str:
        return self.fem.model

    @classmethod
    def for_mode(cls, quick: bool = False, calibration: str | None = None, seed: int = 1, use_cache: bool = True,
                 cache_dir: str | None = None, progress: bool = True,
                 dem_from: str | None = None, model: str | None = None,
                 calibration_file: str | None = None) -> "ComparisonOptions":
        """The standard full run, or the quick smoke test (tiny DEM, coarse mesh). ``dem_from``: the
        folder of a finished LIGGGHTS run whose results replace the project's DEM run; ``model``:
        one of `MODELS` (default `DEFAULT_MODEL`, `QUICK_MODEL` with ``quick``)."""
        model = model or (QUICK_MODEL if quick else DEFAULT_MODEL)
        if dem_from is not None:
            return dataclasses.replace(cls.for_mode(quick, calibration, seed, use_cache, cache_dir, progress,
                                                    model=model, calibration_file=calibration_file),
                                       dem_from=str(dem_from))
        if calibration_file is not None:
            calibration = calibration or "rheometer"
        if quick:
            dem = DemHopperOptions(diameter=3.5e-3, settle_time=0.15, transient_time=0.15, window_time=0.12,
                                   n_snapshots=4, seed=seed)
            return cls(quick=True, calibration=calibration or "design", dem=dem,
                       fem=FemOptions(mesh_size=0.006, outlet_size=0.004, epsilon_steps=2, rtol=1e-6, model=model),
                       geometry_overrides={"wedge": {"bin_width": 0.05, "bin_height": 0.02},
                                           "conical": {"bin_diameter": 0.04, "bin_height": 0.015}},
                       use_cache=use_cache, cache_dir=cache_dir, progress=progress,
                       calibration_file=calibration_file)
        return cls(quick=False, calibration=calibration or "rheometer", dem=DemHopperOptions(seed=seed),
                   fem=FemOptions(model=model), use_cache=use_cache, cache_dir=cache_dir, progress=progress,
                   calibration_file=calibration_file)

    def to_dict(self):
        d = {k: getattr(self, k) for k in ("quick", "calibration", "calibration_file", "geometry_overrides",
                                           "stagnant_fraction", "beverloo_C", "beverloo_k", "use_cache",
                                           "cache_dir", "dem_from")}
        d["model"] = self.model
        d["dem"] = self.dem.to_dict()
        d["fem"] = self.fem.to_dict()
        return d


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



@dataclass
class Calibration:
    """The continuum constants a comparison takes from the calibration, each with its source.

    mu_I : `hopperfem.material.MuIConstants` · wall_friction : μ_w of the wall-friction cell, or
    None (then `coupling_studies.mapping.continuum_wall_friction`'s rule) · phi_max, I_phi :
    Φ(I) = φ_max/(1 + I/I_φ) (φ_max also sets the bulk density ρ_s φ_max) · sources : one
    sentence per input · data : the report's calibration section · note : one line for the notes
    · nonlocal_A, nonlocal_A_err : the nonlocal amplitude fitted from h_stop(θ) (the calibration's
    ``nonlocal_A`` block), None when the calibration has none
    """

    mu_I: object
    wall_friction: float | None
    phi_max: float
    I_phi: float | None
    sources: dict
    data: dict | None
    note: str
    nonlocal_A: float | None = None
    nonlocal_A_err: float | None = None


def design_calibration() -> Calibration:
    """DESIGN.md's glass-bead μ(I) (Jop et al. 2006) and `DESIGN_PHI`; μ_w by the mapping's rule."""
    src = "DESIGN.md's glass-bead values (Jop et al. 2006), not calibrated against this DEM material"
    phi_src = ("DESIGN.md §7 literature Φ(I) of frictional spheres (φ_max 0.60, a = 0.25, I_φ = φ_max/a), "
               "not calibrated against this DEM material")
    return Calibration(GLASS_BEADS, None, DESIGN_PHI["phi_max"], DESIGN_PHI["I_phi"],
                       {"mu_I": src, "phi": phi_src}, None,
                       "μ(I) constants from DESIGN.md (glass beads, Jop et al. 2006) and Φ(I) from DESIGN.md §7's "
                       "literature values, not calibrated against this DEM material")


def rheometer_options(do: DemHopperOptions):
    """The `coupling_studies.calibration.RheometerCalibrationOptions` of the comparison's grains
    (the defaults of the cells, the wall cell with the hopper's particle–wall friction): the same
    options `hopperfem calibrate` uses for a standard case."""
    from coupling_studies.calibration import RheometerCalibrationOptions, WallFrictionOptions
    from dem.params import Material
    from dem.rheometer import ShearCell

    mat = Material(youngs_modulus=do.youngs_modulus, poisson_ratio=do.poisson_ratio, particle_density=do.particle_density,
                   restitution=do.restitution, friction=do.friction)
    base = RheometerCalibrationOptions(cell=ShearCell(material=mat, diameter=do.diameter),
                                       n_threads=dem_threads(do.n_threads))
    return dataclasses.replace(base, wall=WallFrictionOptions(wall_friction=do.wall_friction))


def rheometer_result(options: "ComparisonOptions", cache, progress) -> tuple[dict, str]:
    """(calibration.json dict, where it came from): ``options.calibration_file`` if given; else the
    recorded ``benchmarks/results/calibration.json`` when its options match these
    (`coupling_studies.calibration.recorded_calibration`, ignoring the thread count); else the run
    cache; else the calibration is computed now (~25 min of DEM)."""
    from coupling_studies import calibration as cal

    if options.calibration_file is not None:
        path = Path(options.calibration_file)
        try:
            res = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"calibration_file = {str(path)!r} is not a readable calibration.json ({exc})") from None
        return res, f"{path} (given; commit {res.get('commit', '?')}, {res.get('date', '?')})"
    o = rheometer_options(options.dem)
    recorded = getattr(cal, "recorded_calibration", None)
    if recorded is not None:
        res = recorded(o)
        if res is not None:
            return res, (f"recorded benchmarks/results/calibration.json (commit {res.get('commit', '?')}, "
                         f"{res.get('date', '?')})")
    res, hit = cal.cached_rheometer_calibration(o, cache, progress=(lambda m: print("  " + m)) if progress else None)
    return res, ("the run cache (rheometer_calibration)" if hit else "computed in this run")


def rheometer_calibration(options: "ComparisonOptions", cache, progress) -> Calibration:
    """μ(I), Φ(I) and μ_w from the DEM rheometer and wall-friction cells of this DEM material."""
    from hopperfem.material import MuIConstants

    res, where = rheometer_result(options, cache, progress)
    if res.get("mu_s") is None or res.get("wall_friction") is None:
        raise ValueError(f"rheometer calibration ({where}) without a μ(I) or wall-friction result: {res.get('notes')}")
    c = MuIConstants(mu_s=res["mu_s"], mu_2=res["mu_2"], I_0=res["I_0"], mu_s_err=res["mu_s_err"],
                     mu_2_err=res["mu_2_err"], I_0_err=res["I_0_err"], source=f"DEM Lees–Edwards rheometer, {where}")
    if res.get("I_phi") is not None:
        phi_max, I_phi = float(res["phi_max_positive"]), float(res["I_phi"])
        phi_src = (f"DEM rheometer Φ(I) = φ_max/(1 + I/I_φ) fitted over I = {res['phi_positive_I_range'][0]:.3g}.."
                   f"{res['phi_positive_I_range'][1]:.3g} (φ_max {phi_max:.4f} ± {res['phi_max_positive_err']:.4f}, "
                   f"I_φ {I_phi:.3f} ± {res['I_phi_err']:.3f}), {where}")
    elif res.get("phi_max") is not None:
        phi_max, I_phi = float(res["phi_max"]), None
        phi_src = f"DEM rheometer φ_max of the dense-range line φ_max − a I ({phi_max:.4f}), {where}; no positive Φ(I) fit"
    else:
        raise ValueError(f"rheometer calibration ({where}) without a Φ(I) fit: {res.get('notes')}")
    mu_w = float(res["wall_friction"])
    wall_src = (f"τ_w/σ_n of the DEM wall-friction cell ({mu_w:.3f} ± {res['wall_friction_err']:.3f}, particle–wall "
                f"friction {options.dem.wall_friction:g}), {where}")
    note = (f"calibration: {where}. μ(I) from the DEM rheometer: μs = {c.mu_s:.3f} ± {c.mu_s_err:.3f}, "
            f"μ2 = {c.mu_2:.3f} ± {c.mu_2_err:.3f}, I0 = {c.I_0:.3f} ± {c.I_0_err:.3f}; Φ(I): φ_max = {phi_max:.4f}"
            + (f", I_φ = {I_phi:.3f}" if I_phi is not None else "")
            + f"; μ_w = {mu_w:.3f} ± {res['wall_friction_err']:.3f} from the wall-friction cell")
    st = [q for q in res["points"] if q["steady"]]
    data = {"I": [q["I"] for q in st], "mu": [q["mu"] for q in st], "mu_err": [q["mu_err"] for q in st],
            "phi": [q["phi"] for q in st], "source": f"DEM Lees–Edwards rheometer (steady points), {where}",
            "wall_friction": mu_w, "wall_friction_err": res["wall_friction_err"],
            "fit": {k: res[k] for k in ("mu_s", "mu_2", "I_0", "mu_s_err", "mu_2_err", "I_0_err")} | {"n_points": len(st)},
            "phi_fit": {k: res.get(k) for k in ("phi_max", "phi_a", "phi_max_positive", "I_phi")},
            "h_stop": res.get("h_stop"), "commit": res.get("commit"), "date": res.get("date"), "where": where}
    sources = {"mu_I": c.source, "phi": phi_src, "wall_friction": wall_src}
    A_block = res.get("nonlocal_A") or {}
    A = A_block.get("A")
    if A is not None:
        analysis = res.get("reanalysis", {}).get("commit") or res.get("commit", "?")
        sources["nonlocal_A"] = (f"fitted from the DEM h_stop(θ) brackets of the calibration ({A_block['n_brackets']} "
                                 f"closed: " + ", ".join(f"{r['theta_deg']:g}°" for r in A_block["per_angle"])
                                 + f"; A = {A:.3f} ± {A_block['A_err']:.3f}, consistent interval "
                                 + (f"[{A_block['consistent_interval'][0]:.3f}, {A_block['consistent_interval'][1]:.3f}]"
                                    if A_block.get("consistent_interval") else "empty")
                                 + f") with {A_block['relation']}; μ_s = {A_block['mu_s']:.3f} ± "
                                 f"{A_block['mu_s_err']:.3f}; {where}, A fitted by the analysis at {analysis}")
    else:
        sources["nonlocal_A"] = ("no h_stop fit in the calibration (" + (A_block.get("note") or "no nonlocal_A block")
                                 + f"), {where}")
    return Calibration(c, mu_w, phi_max, I_phi, sources, data, note, nonlocal_A=A,
                       nonlocal_A_err=A_block.get("A_err"))


def _calibration(options: "ComparisonOptions", cache, progress) -> Calibration:
    if options.calibration == "design":
        return design_calibration()
    return rheometer_calibration(options, cache, progress)


def _comparison_geometry(case, options):
    from hopperfem.cases import load_case

    c = load_case(case)
    geometry = c.geometry
    overrides = options.geometry_overrides.get("conical" if geometry.axisymmetric else "wedge", {})
    if overrides:
        geometry = dataclasses.replace(geometry, **overrides)
    if geometry.is_flat:
        raise ValueError("the comparison needs a converging hopper (half-angle < 90 deg)")
    return c, geometry


def _fem_mesh(c, geometry, options):
    """The FEM mesh of the case's geometry (its top is the top of the bin: the fill height comes
    from the geometry, not from the DEM bed)."""
    changes = {}
    if options.fem.mesh_size is not None:
        changes["element_size"] = options.fem.mesh_size
    if options.fem.outlet_size is not None:
        changes["outlet_element_size"] = options.fem.outlet_size
    mesh_opts = dataclasses.replace(c.mesh_options, **changes) if changes else c.mesh_options
    return mesh_opts, geometry.mesh(mesh_opts)


@dataclass
class Prepared:
    """What every model of one comparison shares: the case, the DEM run and its fields on the
    FEM vertices, the calibration and the mapped continuum parameters."""

    case: object
    geometry: object
    mesh: object
    mesh_options: object
    points: np.ndarray
    triangles: np.ndarray
    weights: np.ndarray
    dem_fields: dict
    averaging: dict
    dem_meta: dict
    dem_hit: bool
    arrays: dict
    window: list
    W_dem: float
    W_dem_err: float
    wall_dem: dict
    s_mid: np.ndarray
    z_surface: float
    depth: float | None
    interior: np.ndarray
    phi_flow: float
    mu_w_hopper: float | None
    calibration: Calibration
    cp: object
    notes: list
    options: "ComparisonOptions"


def prepare(case, options: "ComparisonOptions", stages=None) -> Prepared:
    """Case, DEM hopper (cached), averaging onto the FEM vertices, calibration, mapping."""
    from coupling_studies.cache import RunCache

    stage = stages.start if stages is not None else (lambda name: None)
    notes = []
    do = options.dem
    stage("case")
    c, geometry = _comparison_geometry(case, options)
    plane = not geometry.axisymmetric
    depth = float(getattr(geometry, "depth", 0.0) or 0.0) if plane else None
    cache = RunCache(options.cache_dir, enabled=options.use_cache)

    stage("DEM hopper")
    if options.dem_from is not None:
        arrays, dem_meta, do = liggghts_dem_side(options.dem_from, geometry, do)
        hit = False
    else:
        arrays, dem_meta, hit = cache.get_or_compute("dem_hopper", dem_hopper_parameters(geometry, do),
                                                     lambda: run_dem_hopper(geometry, do, options.progress))
    snapshots = snapshots_from_arrays(arrays)
    window = dem_meta["window"]
    W_dem, W_dem_err = dem_discharge_rate(arrays["discharge_record"], window, depth)
    z_surface = free_surface_height(snapshots, geometry, do.diameter)
    edges, s_mid, _ = wall_stations(geometry, 3 * do.diameter)
    wall_dem = dem_wall_stress(snapshots, geometry, edges, do.diameter, depth)
    notes.append(f"DEM: {dem_meta['n_particles']} particles, {dem_meta['n_snapshots']} snapshots over "
                 f"t = {window[0]:.3f}..{window[1]:.3f} s" + (" (reused from the cache)" if hit else "")
                 + (f" (LIGGGHTS run read from {options.dem_from})" if options.dem_from else ""))
    top = geometry.top_height
    wait = dem_meta.get("info", {}).get("waiting_window")
    held = ("" if wait is None else
            f"; the recycling drops grains at the fill height and holds the surface there ({wait['min']}-{wait['max']} "
            f"grains waiting over the window" + (", at times none: the bed fell below it)" if wait["min"] == 0 else ")"))
    notes.append(f"fill height: the FEM domain's top is the top of the bin, z = {top * 1e3:.1f} mm (the geometry); "
                 f"the DEM's recycled bed surface is at z = {z_surface * 1e3:.1f} mm "
                 f"({(z_surface - top) / do.diameter:+.1f} d){held}")
    mesh_opts, mesh = _fem_mesh(c, geometry, options)
    points, triangles = mesh.p.T.copy(), mesh.t.T.copy()
    weights = compare.nodal_weights(points, triangles, axisymmetric=not plane)

    stage("averaging")  # also the diagnostics: flowing solid fraction, in-hopper wall friction
    dem_fields, cg_meta = average_dem_onto_points(snapshots, points, geometry, do.diameter, do.kernel_width)
    wall_distance = geometry.wall_frames(points)[3]
    z_top = min(z_surface, top)
    interior = (wall_distance >= 2 * do.diameter) & (points[:, 1] > 0.5 * geometry.outlet_size) \
        & (points[:, 1] < z_top - 3 * do.diameter) & np.isfinite(dem_fields["solid_fraction"])
    if interior.sum() < 3:
        raise ValueError("too few interior comparison points to measure the DEM solid fraction")
    phi_flow = float(np.sum(weights[interior] * dem_fields["solid_fraction"][interior]) / np.sum(weights[interior]))
    mu_w_hopper = measured_wall_friction(geometry, wall_dem, s_mid, notes)

    stage("calibration")
    calib = _calibration(options, cache, options.progress)
    notes.append(calib.note)

    stage("mapping")
    wall_src = calib.sources.get("wall_friction", "")
    dem_material = DemMaterial(diameter=do.diameter, particle_density=do.particle_density,
                               solid_fraction=calib.phi_max, particle_friction=do.friction,
                               wall_particle_friction=do.wall_friction, measured_wall_friction=calib.wall_friction,
                               youngs_modulus=do.youngs_modulus, poisson_ratio=do.poisson_ratio,
                               restitution=do.restitution, phi_max=calib.phi_max if calib.I_phi else None,
                               I_phi=calib.I_phi, solid_fraction_source="φ_max of " + calib.sources["phi"],
                               wall_friction_source=wall_src or "given", dilatancy_source=calib.sources["phi"])
    cp = continuum_parameters(dem_material, calib.mu_I)
    if mu_w_hopper is not None:
        notes.append(f"diagnostic (not an FEM input): τ_w/σ_n at the DEM hopper wall = {mu_w_hopper:.3f} against "
                     f"μ_w = {cp.wall_friction:.3f} given to the FEM; flowing DEM bed solid fraction {phi_flow:.3f} "
                     f"against φ = {calib.phi_max:.3f} of the bulk density")
    return Prepared(case=c, geometry=geometry, mesh=mesh, mesh_options=mesh_opts, points=points, triangles=triangles,
                    weights=weights, dem_fields=dem_fields, averaging=cg_meta, dem_meta=dem_meta, dem_hit=hit,
                    arrays=arrays, window=window, W_dem=W_dem, W_dem_err=W_dem_err, wall_dem=wall_dem, s_mid=s_mid,
                    z_surface=z_surface, depth=depth, interior=interior, phi_flow=phi_flow, mu_w_hopper=mu_w_hopper,
                    calibration=calib, cp=cp, notes=notes, options=dataclasses.replace(options, dem=do))


def nonlocal_amplitude(fem, calibration: Calibration) -> tuple[float, str]:
    """(A, its source) for the nonlocal model: ``fem.nonlocal_A`` when given; else the
    calibration's h_stop fit; else `coupling_studies.fem_side.DEFAULT_NONLOCAL_A`, said so."""
    from coupling_studies.fem_side import DEFAULT_NONLOCAL_A

    if fem.nonlocal_A is not None:
        return float(fem.nonlocal_A), "FemOptions.nonlocal_A (given, not the calibration's h_stop fit)"
    if calibration.nonlocal_A is not None:
        return float(calibration.nonlocal_A), calibration.sources["nonlocal_A"]
    return DEFAULT_NONLOCAL_A, (f"the documented default {DEFAULT_NONLOCAL_A:g} (DESIGN.md §7: 0.4–1 for glass beads), "
                                "not calibrated against this DEM material: "
                                + calibration.sources.get("nonlocal_A", "the calibration has no h_stop fit"))


def provenance(pre: Prepared, model: str, fem_solution=None) -> dict:
    """Every continuum input of the FEM: ``{name: {"value", "source"}}``, plus the model, the fill
    height and the geometry."""
    cp = pre.cp
    table = cp.provenance_table()
    g = pre.geometry
    table["fill_height"] = {"value": g.top_height, "source": "the case geometry (top of the bin); the DEM bed "
                            f"surface measured at {pre.z_surface:.4f} m"}
    table["geometry"] = {"value": dataclasses.asdict(g), "source": f"case {pre.case.name} (with the study's overrides)"}
    table["model"] = {"value": model, "source": "FemOptions.model"}
    if is_nonlocal(model):
        A, source = nonlocal_amplitude(pre.options.fem, pre.calibration)
        table["nonlocal_A"] = {"value": A, "source": source}
        table["nonlocal_kink_width"] = {"value": pre.options.fem.nonlocal_kink_width,
                                        "source": "FemOptions.nonlocal_kink_width (a numerical smoothing of the "
                                                  "yield kink of I_loc, not a material constant)"}
    if not has_dilatancy(model):
        table.pop("phi_max")
        table.pop("I_phi")
    else:
        table.pop("bulk_density")  # the dilatant law's density is ρ_s Φ(I)
    return table


def model_results(pre: Prepared, model: str, local: FemSolution | None = None, stages=None):
    """The FEM of ``model`` on the prepared comparison and its metrics: ``(results, solution)``;
    a failed solve raises."""
    stage = stages.start if stages is not None else (lambda name: None)
    options = dataclasses.replace(pre.options, fem=dataclasses.replace(pre.options.fem, model=model))
    notes = list(pre.notes)
    stage("FEM")
    t0 = time.perf_counter()
    A, A_source = nonlocal_amplitude(options.fem, pre.calibration)
    sol = solve_fem(pre.geometry, pre.mesh, pre.cp, dataclasses.replace(options.fem, nonlocal_A=A), progress=False,
                    local=local, nonlocal_A_source=A_source, particle_wall_friction=options.dem.wall_friction)
    fem_seconds = time.perf_counter() - t0
    fem_fields = fem_vertex_fields(sol)
    W_fem = fem_discharge_rate(sol)
    sn_fem, st_fem = fem_wall_stress(sol, pre.geometry, pre.s_mid)
    if is_nonlocal(model):
        notes.append(f"nonlocal fluidity on the {NONLOCAL_BASE[model]} law: A = {sol.info['A']:.3g} "
                     f"({sol.info['A_source']}), {sol.info['outer_iterations']} outer iterations, "
                     f"{sol.info['step_halvings']} step halvings; wall stresses from the projected vertex stress")

    stage("metrics")
    results = metrics_and_results(
        geometry=pre.geometry, fem_geometry=pre.geometry, cp=pre.cp, options=options, points=pre.points,
        triangles=pre.triangles, weights=pre.weights, dem_fields=pre.dem_fields, fem_fields=fem_fields,
        W_dem=pre.W_dem, W_dem_err=pre.W_dem_err, W_fem=W_fem, wall_dem=pre.wall_dem, sn_fem=sn_fem, st_fem=st_fem,
        s_mid=pre.s_mid, z_surface=pre.z_surface, arrays=pre.arrays, window=pre.window, depth=pre.depth,
        phi_flow=pre.phi_flow, interior=pre.interior, calibration_data=pre.calibration.data, notes=notes,
        z_fill=pre.geometry.top_height, model=model)
    results["metrics"]["wall"]["dem_hopper_wall_friction"] = pre.mu_w_hopper
    results["metrics"]["bed"] = {"dem_surface_height": pre.z_surface, "fem_fill_height": pre.geometry.top_height,
                                 "difference_over_d": (pre.z_surface - pre.geometry.top_height) / pre.cp.grain_diameter,
                                 "dem_waiting": pre.dem_meta.get("info", {}).get("waiting_window")}
    c = pre.case
    results["parameters"].update({
        "case": c.parameters(), "dem_run": pre.dem_meta, "dem_cache_hit": pre.dem_hit, "averaging": pre.averaging,
        "fem_solver": sol.parameters, "fem_geometry": dataclasses.asdict(pre.geometry),
        "fem_mesh": dataclasses.asdict(pre.mesh_options) | {"n_vertices": int(pre.points.shape[0]),
                                                            "n_triangles": int(pre.triangles.shape[0])},
    })
    results["model"] = model
    results["provenance"] = provenance(pre, model, sol)
    results["run"] = run_provenance()  # the code commit and date that made these results
    results["timings_fem"] = fem_seconds
    results["title"] = f"DEM vs FEM ({model}): {c.name}" + (" (quick smoke test)" if options.quick else "")
    results["case"] = c.name
    results["mode"] = "quick" if options.quick else "full"
    return results, sol


def run_comparison(case, out_dir, options: ComparisonOptions = ComparisonOptions()) -> ComparisonSummary:
    """Run the whole comparison for a case name or TOML path with the model ``options.fem.model``;
    write the report into ``out_dir``."""
    from coupling_studies.report import to_jsonable, write_report

    t_total = time.perf_counter()
    stages = _Stages(["case", "DEM hopper", "averaging", "calibration", "mapping", "FEM", "metrics", "report"],
                     options.progress)
    try:
        pre = prepare(case, options, stages)
        results = _model_results_or_local(pre, options.model, stages)
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        stages.start("report")
        results["timings"] = dict(stages.timings)
        results["timings"]["total"] = time.perf_counter() - t_total
        files = write_report(results, out)
    finally:
        stages.close()
    results["timings"] = dict(stages.timings)
    results["timings"]["total"] = time.perf_counter() - t_total
    # the final timings (report stage included) go into the JSON as well
    data = json.loads((out / "results.json").read_text())
    data["timings"] = to_jsonable(results["timings"])
    (out / "results.json").write_text(json.dumps(data, indent=2))
    return ComparisonSummary(results=results, out_dir=out, files=files)


def _model_results_or_local(pre: Prepared, model: str, stages) -> dict:
    """The results of ``model``; when its steady solve does not converge (``SolveDivergedError``)
    and it is not the local law, those of the local law, with the failure said first in the
    notes, on stderr and in ``results["fallback"]`` (``{"from", "reason"}``), so that the run
    still delivers a report."""
    from hopperfem.nonlinear import SolveDivergedError

    try:
        return model_results(pre, model, stages=stages)[0]
    except SolveDivergedError as exc:
        if model == "local":
            raise
        reason = str(exc).splitlines()[0]
        note = (f"the {model} model's steady solve did not converge ({reason}); the results below are "
                "the local μ(I) law's")
        print(f"hopperfem compare: {note}", file=sys.stderr)
        fallback = dataclasses.replace(pre, notes=[f"FALLBACK: {note}"] + list(pre.notes))
        results = model_results(fallback, "local", stages=stages)[0]
        results["fallback"] = {"from": model, "reason": reason}
        return results


def compare_models(case, options: ComparisonOptions, models=MODELS, out_dir=None) -> dict:
    """Every model of ``models`` on one prepared comparison (one DEM run, one averaging): ``{model:
    results dict}``, or ``{model: {"error": "Type: message"}}`` for a model whose solve failed (no
    fallback to another model). A nonlocal model starts from the solution of its base law
    (`NONLOCAL_BASE`) when that ran.
    With ``out_dir``, each model's report folder is written to ``out_dir/<model>``."""
    from coupling_studies.report import write_report
    from hopperfem.nonlinear import SolveDivergedError

    pre = prepare(case, options)
    out, solutions = {}, {}
    for model in models:
        if model not in MODELS:
            raise ValueError(f"model = {model!r} is not one of {MODELS}")
        try:
            results, sol = model_results(pre, model, local=solutions.get(NONLOCAL_BASE.get(model)))
        except Exception as exc:  # noqa: BLE001 - one model's failure is its row, the other models go on
            kind = "did not converge" if isinstance(exc, SolveDivergedError) else "failed"
            out[model] = {"error": f"{type(exc).__name__}: {exc}", "model": model, "status": kind}
            continue
        solutions[model] = sol
        if out_dir is not None:
            write_report(results, Path(out_dir) / model)
        out[model] = results
    return out


def measured_wall_friction(geometry, wall_dem, s_mid, notes):
    """τ_w/σ_n = Σ τ / Σ σ_n over the DEM hopper wall section, or None (no load, or out of range):
    a diagnostic of the DEM hopper, never an FEM input."""
    in_hopper_wall = geometry.in_hopper(s_mid)
    sn_sum = float(np.sum(wall_dem["normal"][in_hopper_wall]))
    mu_w = float(np.sum(wall_dem["shear"][in_hopper_wall]) / sn_sum) if sn_sum > 0 else None
    if mu_w is not None and not (0 <= mu_w < 2):
        notes.append(f"measured DEM wall friction {mu_w:.3f} discarded (out of range)")
        mu_w = None
    return mu_w

"""DEM against FEM on the same hopper: the main job behind ``hopperfem compare``.

A composition of three parts, driven by :func:`run_comparison`:

1. the case (``hopperfem.cases``): one geometry for both methods;
2. the DEM side (:mod:`coupling_studies.dem_side`): one `dem.hopper` discharge run with
   recycling, cached on disk by its parameters, and what is measured on its snapshots
   (discharge rate, free surface, wall stresses, fields coarse-grained onto the FEM vertices);
3. μ(I) constants: an inclined-layer DEM calibration (:mod:`coupling_studies.calibration`) or
   DESIGN.md's glass-bead values (``calibration="design"``); the mapping
   (:mod:`coupling_studies.mapping`): bulk density from the solid fraction of the flowing DEM
   bed, grain size, μ(I), wall friction measured at the DEM wall;
4. the FEM side (:mod:`coupling_studies.fem_side`): the steady μ(I) flow on the same geometry,
   its top at the DEM free surface, read through `hopperfem.post`;
5. the metrics (:mod:`coupling_studies.metrics`) and the report folder
   (:mod:`coupling_studies.report`).

Plane wedge hopper: a DEM slab periodic in depth y against plane-strain FEM (rates per unit
depth). Conical hopper: 3D DEM against axisymmetric FEM.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coupling_studies import compare
from coupling_studies.dem_side import (  # noqa: F401  (public names of the comparison's DEM side)
    DEFAULT_DEM_THREADS, DEM_SETUP_VERSION, DemHopperOptions, average_dem_onto_points, dem_discharge_rate,
    dem_hopper_parameters, dem_threads, dem_wall_stress, free_surface_height,
    liggghts_dem_side, run_dem_hopper, snapshots_from_arrays, wall_stations)
from coupling_studies.fem_side import FemOptions, fem_discharge_rate, fem_vertex_fields, fem_wall_stress, solve_fem
from coupling_studies.mapping import GLASS_BEADS, DemMaterial, continuum_parameters
from dem.params import check_range
from coupling_studies.metrics import TARGETS, metrics_and_results  # noqa: F401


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
    dem_from: str | None = None  # a finished LIGGGHTS run (`hopperfem export-liggghts`) as the DEM side

    def __post_init__(self):
        if self.calibration not in ("shear", "design", "rheometer"):
            raise ValueError(f"calibration = {self.calibration!r} is not one of ('shear', 'design', 'rheometer')")
        check_range("ComparisonOptions", "stagnant_fraction", self.stagnant_fraction, 0 < self.stagnant_fraction < 1, "(0, 1)")

    @classmethod
    def for_mode(cls, quick: bool = False, calibration: str | None = None, seed: int = 1, use_cache: bool = True,
                 cache_dir: str | None = None, progress: bool = True,
                 dem_from: str | None = None) -> "ComparisonOptions":
        """The standard full run, or the quick smoke test (tiny DEM, coarse mesh). ``dem_from``: the
        folder of a finished LIGGGHTS run whose results replace the project's DEM run."""
        if dem_from is not None:
            return dataclasses.replace(cls.for_mode(quick, calibration, seed, use_cache, cache_dir, progress),
                                       dem_from=str(dem_from))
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
                                           "beverloo_C", "beverloo_k", "use_cache", "cache_dir", "dem_from")}
        d["dem"] = self.dem.to_dict()
        d["fem"] = self.fem.to_dict()
        co = self.calibration_options
        d["calibration_options"] = co.to_dict() if co is not None else None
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



def _mu_I_constants(options: ComparisonOptions, dem_material_kw: dict, cache, progress):
    """(MuIConstants, calibration dict for the report, note)."""
    if options.calibration == "design":
        return GLASS_BEADS, None, ("μ(I) constants from DESIGN.md (glass beads, Jop et al. 2006), not calibrated "
                                   "against this DEM material")
    if options.calibration == "rheometer":
        return _rheometer_constants(options, cache, progress)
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


def _fem_mesh(c, geometry, z_surface, options):
    """The FEM geometry (its top at the DEM bed surface: the DEM bin walls continue above the
    case's top, so a bed above it is material the FEM must carry too) and its mesh."""
    do = options.dem
    z_t = geometry.transition_height
    if not z_surface > z_t + 2 * do.diameter:
        raise ValueError(f"the DEM bed surface (z = {z_surface:.4f} m) is not above the hopper transition "
                         f"(z_t = {z_t:.4f} m): fill more particles")
    fem_geometry = dataclasses.replace(geometry, bin_height=z_surface - z_t)
    changes = {}
    if options.fem.mesh_size is not None:
        changes["element_size"] = options.fem.mesh_size
    if options.fem.outlet_size is not None:
        changes["outlet_element_size"] = options.fem.outlet_size
    mesh_opts = dataclasses.replace(c.mesh_options, **changes) if changes else c.mesh_options
    return fem_geometry, mesh_opts, fem_geometry.mesh(mesh_opts)


def run_comparison(case, out_dir, options: ComparisonOptions = ComparisonOptions()) -> ComparisonSummary:
    """Run the whole comparison for a case name or TOML path; write the report into ``out_dir``."""
    from coupling_studies.cache import RunCache
    from coupling_studies.report import to_jsonable, write_report

    t_total = time.perf_counter()
    stages = _Stages(["case", "DEM hopper", "averaging", "calibration", "mapping", "FEM", "metrics", "report"],
                     options.progress)
    notes = []
    do = options.dem
    try:
        stages.start("case")
        c, geometry = _comparison_geometry(case, options)
        plane = not geometry.axisymmetric
        depth = float(getattr(geometry, "depth", 0.0) or 0.0) if plane else None
        cache = RunCache(options.cache_dir, enabled=options.use_cache)

        stages.start("DEM hopper")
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
        fem_geometry, mesh_opts, mesh = _fem_mesh(c, geometry, z_surface, options)
        points, triangles = mesh.p.T.copy(), mesh.t.T.copy()
        weights = compare.nodal_weights(points, triangles, axisymmetric=not plane)

        stages.start("averaging")  # also gives the solid fraction and the wall friction
        dem_fields, cg_meta = average_dem_onto_points(snapshots, points, fem_geometry, do.diameter, do.kernel_width)
        wall_distance = fem_geometry.wall_frames(points)[3]
        interior = (wall_distance >= 2 * do.diameter) & (points[:, 1] > 0.5 * geometry.outlet_size) \
            & (points[:, 1] < z_surface - 3 * do.diameter) & np.isfinite(dem_fields["solid_fraction"])
        if interior.sum() < 3:
            raise ValueError("too few interior comparison points to measure the DEM solid fraction")
        phi_flow = float(np.sum(weights[interior] * dem_fields["solid_fraction"][interior]) / np.sum(weights[interior]))
        mu_w_measured = _measured_wall_friction(geometry, wall_dem, s_mid, notes)

        stages.start("calibration")
        mat_kw = dict(diameter=do.diameter, particle_density=do.particle_density)
        mu_I, calibration_data, cal_note = _mu_I_constants(options, mat_kw, cache, options.progress)
        notes.append(cal_note)
        if options.calibration == "rheometer":  # the wall-friction cell, not this hopper's wall
            mu_w_measured = calibration_data["wall_friction"]

        stages.start("mapping")
        dem_material = DemMaterial(diameter=do.diameter, particle_density=do.particle_density,
                                   solid_fraction=min(phi_flow, 0.74), particle_friction=do.friction,
                                   wall_particle_friction=do.wall_friction, measured_wall_friction=mu_w_measured,
                                   youngs_modulus=do.youngs_modulus, poisson_ratio=do.poisson_ratio,
                                   restitution=do.restitution)
        cp = continuum_parameters(dem_material, mu_I)

        stages.start("FEM")
        result = solve_fem(fem_geometry, mesh, cp, options.fem, progress=False)
        fem_fields = fem_vertex_fields(result)
        W_fem = fem_discharge_rate(result)
        sn_fem, st_fem = fem_wall_stress(result, fem_geometry, s_mid)

        stages.start("metrics")
        results = metrics_and_results(
            geometry=geometry, fem_geometry=fem_geometry, cp=cp, options=options, points=points,
            triangles=triangles, weights=weights, dem_fields=dem_fields, fem_fields=fem_fields,
            W_dem=W_dem, W_dem_err=W_dem_err, W_fem=W_fem, wall_dem=wall_dem, sn_fem=sn_fem, st_fem=st_fem,
            s_mid=s_mid, z_surface=z_surface, arrays=arrays, window=window, depth=depth, phi_flow=phi_flow,
            interior=interior, calibration_data=calibration_data, notes=notes)
        results["parameters"].update({
            "case": c.parameters(), "dem_run": dem_meta, "dem_cache_hit": hit, "averaging": cg_meta,
            "fem_solver": result.parameters, "fem_geometry": dataclasses.asdict(fem_geometry),
            "fem_mesh": dataclasses.asdict(mesh_opts) | {"n_vertices": int(points.shape[0]),
                                                         "n_triangles": int(triangles.shape[0])},
        })
        results["title"] = f"DEM vs FEM: {c.name}" + (" (quick smoke test)" if options.quick else "")
        results["case"] = c.name
        results["mode"] = "quick" if options.quick else "full"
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


def _rheometer_constants(options: ComparisonOptions, cache, progress):
    """μ(I) and μ_w from the DEM rheometer and wall-friction cells of this DEM material
    (`coupling_studies.calibration.cached_rheometer_calibration`, cached by parameter hash)."""
    import dataclasses

    from coupling_studies.calibration import RheometerCalibrationOptions, WallFrictionOptions, cached_rheometer_calibration
    from dem.params import Material
    from dem.rheometer import ShearCell
    from hopperfem.material import MuIConstants

    do = options.dem
    mat = Material(youngs_modulus=do.youngs_modulus, poisson_ratio=do.poisson_ratio, particle_density=do.particle_density,
                   restitution=do.restitution, friction=do.friction)
    base = RheometerCalibrationOptions(cell=ShearCell(material=mat, diameter=do.diameter),
                                       n_threads=dem_threads(do.n_threads))
    o = dataclasses.replace(base, wall=WallFrictionOptions(wall_friction=do.wall_friction))
    res, hit = cached_rheometer_calibration(o, cache, progress=(lambda m: print("  " + m)) if progress else None)
    if res.get("mu_s") is None or res.get("wall_friction") is None:
        raise ValueError(f"rheometer calibration without a μ(I) or wall-friction result: {res.get('notes')}")
    c = MuIConstants(mu_s=res["mu_s"], mu_2=res["mu_2"], I_0=res["I_0"], mu_s_err=res["mu_s_err"],
                     mu_2_err=res["mu_2_err"], I_0_err=res["I_0_err"], source="DEM Lees–Edwards rheometer")
    note = (f"μ(I) from the DEM rheometer ({'cached' if hit else 'computed'}): μs = {c.mu_s:.3f} ± {c.mu_s_err:.3f}, "
            f"μ2 = {c.mu_2:.3f} ± {c.mu_2_err:.3f}, I0 = {c.I_0:.3f} ± {c.I_0_err:.3f}; μ_w = "
            f"{res['wall_friction']:.3f} ± {res['wall_friction_err']:.3f} from the wall-friction cell")
    st = [q for q in res["points"] if q["steady"]]
    data = {"I": [q["I"] for q in st], "mu": [q["mu"] for q in st], "mu_err": [q["mu_err"] for q in st],
            "source": "DEM Lees–Edwards rheometer (steady points)", "cached": hit,
            "wall_friction": res["wall_friction"], "wall_friction_err": res["wall_friction_err"],
            "fit": {k: res[k] for k in ("mu_s", "mu_2", "I_0", "mu_s_err", "mu_2_err", "I_0_err")} | {"n_points": len(st)},
            "rheometer": res}
    return c, data, note


def _measured_wall_friction(geometry, wall_dem, s_mid, notes):
    """μ_w = Σ τ / Σ σ_n over the DEM hopper wall section, or None (no load, or out of range)."""
    in_hopper_wall = geometry.in_hopper(s_mid)
    sn_sum = float(np.sum(wall_dem["normal"][in_hopper_wall]))
    mu_w = float(np.sum(wall_dem["shear"][in_hopper_wall]) / sn_sum) if sn_sum > 0 else None
    if mu_w is not None and not (0 <= mu_w < 2):
        notes.append(f"measured DEM wall friction {mu_w:.3f} discarded (out of range)")
        mu_w = None
    return mu_w

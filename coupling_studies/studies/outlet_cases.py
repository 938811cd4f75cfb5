"""The case function of the outlet-size study (`coupling_studies.studies.outlet_study`): one
hopper, one continuum model, the DEM run shared through the comparison's RunCache.

Kept apart from the study's analysis so that the case cache (keyed by the fingerprint of
`CODE_MODULES`) follows only the code that makes the numbers.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

#: The standard case each study geometry starts from (its half-angle, slab depth, mesh).
BASE_CASES = {"wedge": "wedge30", "cone": "cone30"}

from coupling_studies.fem_side import MODELS, NONLOCAL_KINK_WIDTH  # noqa: F401  (the study's models)

#: Source files whose fingerprint keys the study's case cache (the DEM runs themselves are keyed
#: by their parameters and `coupling_studies.dem_side.DEM_SETUP_VERSION` in the RunCache).
CODE_MODULES = (
    "coupling_studies.hopper_comparison", "coupling_studies.fem_side", "coupling_studies.dem_side",
    "coupling_studies.mapping", "coupling_studies.metrics", "coupling_studies.compare",
    "coupling_studies.studies.outlet_cases", "hopperfem.flow", "hopperfem.material", "hopperfem.fluidity",
    "hopperfem.nonlinear", "hopperfem.post", "hopperfem.geometry", "dem.averaging",
)


def study_geometry(geometry: str, outlet_size: float, bin_ratio: float, bin_clearance: float,
                   bin_height_factor: float, diameter: float):
    """The hopper of one study case: the base case's (``BASE_CASES``) with outlet ``outlet_size``
    [m], bin width/diameter ``max(bin_ratio D, D + bin_clearance d)`` and bin height
    ``bin_height_factor`` x bin size, both rounded to 0.1 mm (so that a case's cache key does not
    depend on float round-off)."""
    from hopperfem.cases import load_case

    if geometry not in BASE_CASES:
        raise ValueError(f"geometry = {geometry!r} must be one of {sorted(BASE_CASES)}")
    base = load_case(BASE_CASES[geometry]).geometry
    B = round(max(bin_ratio * outlet_size, outlet_size + bin_clearance * diameter), 4)
    H = round(bin_height_factor * B, 4)
    if geometry == "wedge":
        return dataclasses.replace(base, outlet_width=float(outlet_size), bin_width=B, bin_height=H)
    return dataclasses.replace(base, outlet_diameter=float(outlet_size), bin_diameter=B, bin_height=H)


def file_sha(path: str) -> str:
    """sha256 (16 hex digits) of a file's bytes, "" for no file; ValueError for a missing one."""
    if not path:
        return ""
    import hashlib

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"calibration_file = {path!r} is not a file")
    return hashlib.sha256(p.read_bytes()).hexdigest()[:16]


def _finite(x):
    return float(x) if x is not None and np.isfinite(x) else None


def _row(geometry, D, d, model, res, W_dem, W_dem_err, extra):
    row = {"geometry": geometry, "D_over_d": D / d, "outlet_size": D, "model": model, "W_dem": _finite(W_dem),
           "W_dem_err": _finite(W_dem_err), **extra}
    if "error" in res:
        row.update(W_fem=None, ratio=None, velocity_l2=None, wall_normal_l2=None, wall_shear_l2=None, phi_l2=None,
                   stagnant_iou=None, error=res["error"])
        return row
    m = res["metrics"]
    W_fem = res["discharge"]["fem"]
    row.update(W_fem=_finite(W_fem), ratio=_finite(W_fem / W_dem) if W_dem else None,
               velocity_l2=_finite(m["velocity"]["velocity_relative_l2_flowing"]),
               velocity_l2_scaled=_finite(m["velocity"].get("velocity_relative_l2_flowing_fem_scaled_to_dem_rate")),
               wall_normal_l2=_finite(m["wall"]["normal_relative_l2_hopper"]),
               wall_shear_l2=_finite(m["wall"]["shear_relative_l2_hopper"]),
               phi_l2=_finite(m["solid_fraction_relative_l2_flowing"]),
               stagnant_iou=_finite(m["velocity"]["stagnant_iou"]),
               dem_solid_fraction_above_outlet=_finite(m["outlet"]["dem_solid_fraction_above_outlet"]),
               fem_seconds=_finite(res.get("timings_fem")), error=None,
               nonlocal_iterations=res["parameters"]["fem_solver"].get("model_info", {}).get("outer_iterations"))
    return row


def outlet_case(geometry: str, outlet_size: float, model: str, bin_ratio: float, bin_clearance: float,
                bin_height_factor: float, quick: bool = False, calibration: str = "rheometer",
                calibration_file: str = "", nonlocal_A: float | None = None,
                nonlocal_kink_width: float = NONLOCAL_KINK_WIDTH, nonlocal_rtol: float = 1e-4,
                dem_cache: str = "", keep_fields: bool = False, seed: int = 1, calibration_sha: str = "") -> dict:
    """One study case: the DEM hopper (RunCache at ``dem_cache``, "" = the comparison's default: the
    first case of a hopper runs it, the others read it) against one ``model``. Returns {"rows":
    [the model's row], "inputs": provenance of the continuum inputs, "geometry": the hopper,
    optional "fields" (DEM and this model's speed and solid fraction at the FEM vertices)}. ``calibration_sha``: the sha256 of
    ``calibration_file`` (only in the cache key: a re-recorded file gives new keys)."""
    from coupling_studies.hopper_comparison import ComparisonOptions, compare_models

    if calibration_sha and file_sha(calibration_file) != calibration_sha:
        raise ValueError(f"calibration_file = {calibration_file!r} changed since the study was set up "
                         f"(sha {file_sha(calibration_file)} != {calibration_sha}): rerun the study")

    opts = ComparisonOptions.for_mode(quick=bool(quick), calibration=calibration or None, seed=int(seed),
                                      progress=False, cache_dir=dem_cache or None,
                                      calibration_file=calibration_file or None)
    d = opts.dem.diameter
    geom = study_geometry(geometry, outlet_size, bin_ratio, bin_clearance, bin_height_factor, d)
    kind = "wedge" if geometry == "wedge" else "conical"
    fields = {"outlet_width" if geometry == "wedge" else "outlet_diameter": geom.outlet_size,
              "bin_width" if geometry == "wedge" else "bin_diameter": geom.bin_size, "bin_height": geom.bin_height}
    fem = dataclasses.replace(opts.fem, nonlocal_A=None if nonlocal_A is None else float(nonlocal_A),
                              nonlocal_kink_width=float(nonlocal_kink_width), nonlocal_rtol=float(nonlocal_rtol))
    opts = dataclasses.replace(opts, geometry_overrides={kind: fields}, fem=fem)
    results = compare_models(BASE_CASES[geometry], opts, models=(model,))
    first = next((r for r in results.values() if "error" not in r), None)
    W_dem = W_err = None
    extra = {"bin_size": geom.bin_size, "bin_height": geom.bin_height,
             "bin_meets_rule": bool(geom.bin_size >= max(2.5 * geom.outlet_size, geom.outlet_size + 30 * d) - 1e-9)}
    out = {"geometry": dataclasses.asdict(geom), "rows": []}
    if first is not None:
        W_dem, W_err = first["discharge"]["dem"], first["discharge"]["dem_error"]
        b = first["metrics"]["bed"]
        extra.update(dem_bed_height=b["dem_surface_height"], fem_fill_height=b["fem_fill_height"],
                     dem_waiting=b.get("dem_waiting"),
                     n_particles=first["parameters"]["dem_run"]["n_particles"],
                     bulk_density=first["parameters"]["continuum"]["bulk_density"],
                     dem_seconds=first["parameters"]["dem_run"].get("seconds"))
        out["inputs"] = {m: r["provenance"] for m, r in results.items() if "error" not in r}
        out["notes"] = first["notes"]
    out["rows"] = [_row(geometry, geom.outlet_size, d, m, r, W_dem, W_err, extra) for m, r in results.items()]
    if keep_fields and first is not None:
        f = {"points": first["mesh"]["points"], "triangles": first["mesh"]["triangles"],
             "dem_speed": first["fields"]["dem"]["speed"], "dem_solid_fraction": first["fields"]["dem"]["solid_fraction"]}
        for m, r in results.items():
            if "error" not in r:
                f[f"{m}_speed"] = r["fields"]["fem"]["speed"]
                f[f"{m}_solid_fraction"] = r["fields"]["fem"]["solid_fraction"]
        out["fields"] = {k: np.where(np.isfinite(np.asarray(v, float)), v, -1.0) if k != "triangles" else v
                         for k, v in f.items()}
    return out



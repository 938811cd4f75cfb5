"""The load on the bed top of the outlet study's DEM wedges: the held recycling's surcharge.

The held recycling (`dem.params.Discharge.recycle_hold`) drops its grains onto the bed top at
`_HOLD_SPEEDUP` times the speed u_b at which a bed of solid fraction `_HOLD_BED_FRACTION` carries
the discharge; stopping them loads the top by about (speed-up - 1) rho_b u_b^2, which the FEM's
traction-free top does not have. This script measures that load in the recorded study's DEM runs
(read from the comparison's RunCache, nothing is run): the coarse-grained vertical stress sigma_zz
(`dem.averaging.coarse_grain`, plane coordinates, Gaussian kernel of one diameter, contact and
kinetic parts) on the bin's centre line two diameters below the bed surface
(`coupling_studies.dem_side.free_surface_height`), inside the dense bed, and the weight of the
grains above that point (the coarse-grained density integrated up to the fill height): their
difference is the load on the bed top, beside the estimate.

Usage::

    PYTHONPATH=. python benchmarks/bed_top_stress.py --cache results/cache

Writes ``benchmarks/results/outlet_bed_stress.json`` and ``.md`` (``--record STEM``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"


def bed_top_stress(study: dict, cache_root: str) -> list[dict]:
    """One row per wedge hopper of the study record ``study`` whose DEM run is in the cache."""
    from benchmarks.study_hoppers import study_hopper, study_parameters
    from coupling_studies.cache import RunCache
    from coupling_studies.dem_side import dem_hopper_parameters, free_surface_height, snapshots_from_arrays
    from dem.averaging.coarse_grain import coarse_grain
    from dem.simulation import _HOLD_BED_FRACTION, _HOLD_SPEEDUP

    par = study_parameters(study)  # the study's bins
    cache = RunCache(cache_root)
    rows = []
    for r in study["rows"]:
        if r["geometry"] != "wedge" or r["model"] != "local" or r["W_dem"] is None:
            continue
        geom, opts = study_hopper(r, par)
        d = opts.dem.diameter
        hit = cache.load("dem_hopper", dem_hopper_parameters(geom, opts.dem))
        if hit is None:
            continue
        arrays = hit[0]
        snaps = snapshots_from_arrays(arrays)
        surface = free_surface_height(snaps, geom, d)
        zs = np.arange(surface - 4 * d, geom.top_height + 1e-12, 0.25 * d)
        cg = coarse_grain(snaps, np.column_stack([np.zeros_like(zs), zs]), coordinates="plane", kernel="gaussian",
                          fields=["stress", "density"], outside="nan")
        szz = cg.fields["stress"][:, -1, -1]
        rho = np.nan_to_num(cg.fields["density"])
        k = int(np.argmin(np.abs(zs - (surface - 2 * d))))
        weight = float(np.trapezoid(rho[k:], zs[k:]) * 9.81)
        rho_b = _HOLD_BED_FRACTION * opts.dem.particle_density
        u_b = r["W_dem"] / (rho_b * geom.bin_size)
        rows.append({"D_over_d": r["D_over_d"], "outlet_size": r["outlet_size"], "bed_surface": surface,
                     "fill_height": geom.top_height, "height": float(zs[k]), "sigma_zz": float(szz[k]),
                     "weight_above": weight, "top_load": float(szz[k]) - weight, "bed_speed": u_b,
                     "estimate": (_HOLD_SPEEDUP - 1) * rho_b * u_b**2,
                     "wall_normal_l2_local": r["wall_normal_l2"]})
    return rows


def main(argv=None) -> int:
    from benchmarks.study_hoppers import write_record
    from hopperfem.provenance import provenance

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cache", default="results/cache", help="the comparison's RunCache with the study's DEM runs")
    ap.add_argument("--study", default=str(RESULTS / "outlet_study.json"))
    ap.add_argument("--record", default=str(RESULTS / "outlet_bed_stress"))
    a = ap.parse_args(argv)
    prov = provenance()
    study = json.loads(Path(a.study).read_text())
    rows = bed_top_stress(study, a.cache)
    out = {"provenance": prov, "study_commit": study["commit"], "rows": rows}
    write_record(a.record, out, "Load on the bed top of the outlet study's DEM wedges",
                 f"Study record of {study['commit'][:7]}; sigma_zz on the bin's centre line two diameters below the "
                 "bed surface (half the bed's solid fraction), Gaussian kernel of one diameter; top load = sigma_zz - "
                 "weight above.",
                 ["D/d", "u_b [m/s]", "sigma_zz [Pa]", "weight above [Pa]", "top load [Pa]",
                  "(speed-up - 1) rho_b u_b^2 [Pa]", "local law's wall normal L2"],
                 [f"| {r['D_over_d']:.1f} | {r['bed_speed']:.3f} | {r['sigma_zz']:.0f} | {r['weight_above']:.0f} | "
                  f"{r['top_load']:.0f} | {r['estimate']:.0f} | {r['wall_normal_l2_local']:.3f} |" for r in rows])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

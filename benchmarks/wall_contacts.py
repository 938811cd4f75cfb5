"""How the DEM hopper walls mobilise their friction: the wall contacts, one by one.

The comparison's FEM wall slides with Coulomb friction at the wall cell's mu_w (a layer sliding
as a plug down a tilted flat wall: every wall contact slides, along the slide). Its DEM hoppers'
walls mobilise less (`metrics.wall.dem_hopper_wall_friction`, the mean tau_w / sigma_n along the
wall's upward tangent). This script reads the recorded DEM hopper runs from a RunCache (nothing is
run) and splits that ratio over the wall contacts of the hopper section (contacts within one
diameter of the wall profile, as `coupling_studies.dem_side.dem_wall_stress` takes them):

* ``upward``: sum F_t,up / sum F_n, the friction along the upward tangent (the mobilised ratio);
* ``magnitude``: sum |F_t| / sum F_n, the whole tangential force (also sideways: the slab's depth
  direction in a wedge, the azimuth in a cone);
* ``sliding_load``: the share of sum F_n carried by contacts at the Coulomb limit
  (|F_t| >= 0.95 mu_pw F_n, mu_pw the particle-wall friction), and ``sliding_count`` their share
  of the contacts;
* ``rolling_fraction``: 1 - sum (contact-point velocity along the grain's motion) / sum |v_t|
  over the contacts (`contact_slip`; the steady wall cell's measure of how its first layer moves:
  0 sliding without rotation, 1 rolling without slip) and ``slip_velocity_median``, the median
  |v_t| [m/s] of the grains at the wall.

Usage::

    PYTHONPATH=. python benchmarks/wall_contacts.py --cache results/cache --study-cache results/cache

Writes ``benchmarks/results/wall_contacts.json`` and ``.md`` (``--record STEM``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"
SLIDING = 0.95  # |F_t| >= SLIDING mu_pw F_n counts as sliding


def contact_split(snapshots, geometry, diameter: float, mu_pw: float) -> dict:
    """The wall contacts of the hopper section over ``snapshots``: the sums above."""
    from coupling_studies.dem_side import wall_contact_components

    fn_all, ftu_all, fta_all, vt_all, vc_all = [], [], [], [], []
    for s in snapshots:
        contacts = wall_contact_components(s, geometry)
        if contacts is None:
            continue
        sw, dist, z, fn, ft = contacts
        keep = (dist < diameter) & (z > 1e-9) & geometry.in_hopper(sw) & (fn > 0)
        whole = np.sqrt(np.maximum(np.sum(s.wall_force**2, axis=1) - fn**2, 0.0))  # |F_t|, sideways too
        fn_all.append(fn[keep])
        ftu_all.append(ft[keep])
        fta_all.append(whole[keep])
        if s.omega is not None:
            i = s.wall_i[keep]
            vt, vc = contact_slip(s.x[i], s.v[i], s.omega[i], s.wall_point[keep])
            vt_all.append(vt)
            vc_all.append(vc)
    fn, ftu, fta = (np.concatenate(a) for a in (fn_all, ftu_all, fta_all))
    sliding = fta >= SLIDING * mu_pw * fn
    out = {"contacts": int(len(fn)), "upward": float(ftu.sum() / fn.sum()), "magnitude": float(fta.sum() / fn.sum()),
           "sliding_load": float(fn[sliding].sum() / fn.sum()), "sliding_count": float(sliding.mean()),
           "downward_share": float(-ftu[ftu < 0].sum() / np.abs(ftu).sum())}
    if vt_all:
        vt, vc = np.concatenate(vt_all), np.concatenate(vc_all)
        out.update(rolling_fraction=float(1.0 - vc.sum() / vt.sum()), slip_velocity_median=float(np.median(vt)))
    return out


def contact_slip(x, v, omega, point) -> tuple[np.ndarray, np.ndarray]:
    """Per wall contact: the speed of the grain along the wall, |v_t|, and the velocity of its
    contact point along that motion, (v + ω × (c − x))_t · v_t/|v_t| [m/s] (t: the part tangent
    to the wall, whose normal is c − x); 1 − Σ contact / Σ |v_t| is the rolling fraction of the
    steady wall cell (`coupling_studies.wall_cell`) for any wall and direction of motion: 0 for
    grains sliding without rotation, 1 for grains rolling without slip."""
    arm = point - x
    n = arm / np.linalg.norm(arm, axis=1)[:, None]
    vt = v - np.sum(v * n, axis=1)[:, None] * n
    vc = v + np.cross(omega, arm)
    vct = vc - np.sum(vc * n, axis=1)[:, None] * n
    speed = np.linalg.norm(vt, axis=1)
    along = np.sum(vct * vt, axis=1) / np.maximum(speed, 1e-300)
    return speed, along


def _row(name, geometry, opts, cache, extra):
    from coupling_studies.dem_side import dem_hopper_parameters, snapshots_from_arrays

    hit = cache.load("dem_hopper", dem_hopper_parameters(geometry, opts.dem))
    if hit is None:
        return None
    split = contact_split(snapshots_from_arrays(hit[0]), geometry, opts.dem.diameter, opts.dem.wall_friction)
    return {"hopper": name, "particle_wall_friction": opts.dem.wall_friction, **extra, **split}


def main(argv=None) -> int:
    from benchmarks.study_hoppers import record_parser, study_hopper, study_parameters, write_record
    from coupling_studies.cache import RunCache
    from coupling_studies.hopper_comparison import ComparisonOptions, _comparison_geometry
    from hopperfem.provenance import provenance

    ap = record_parser(__doc__, "wall_contacts")
    a = ap.parse_args(argv)
    prov = provenance()
    opts = ComparisonOptions.for_mode(quick=False, progress=False)
    main_rec = json.loads((RESULTS / "compare_wedge30.json").read_text())
    rows = [_row("main job wedge30", _comparison_geometry(main_rec["case"], opts)[1], opts, RunCache(a.cache),
                 {"mobilised_recorded": main_rec["metrics"]["wall"]["dem_hopper_wall_friction"]})]
    study = json.loads(Path(a.study).read_text())
    if a.study_cache:
        par = study_parameters(study)
        cache = RunCache(a.study_cache)
        for r in study["rows"]:
            if r["model"] != "local":
                continue
            geom, study_opts = study_hopper(r, par)
            rows.append(_row(f"study {r['geometry']} D/d {r['D_over_d']:.1f}", geom, study_opts, cache,
                             {"D_over_d": r["D_over_d"]}))
    missing = [i for i, r in enumerate(rows) if r is None]
    if missing:
        raise SystemExit(f"DEM runs not in the cache for rows {missing}")
    out = {"provenance": prov, "sliding_threshold": SLIDING, "main_job_commit": main_rec["provenance"]["commit"],
           "study_commit": study["commit"] if a.study_cache else None, "rows": rows}
    write_record(a.record, out, "How the DEM hopper walls mobilise their friction",
                 f"Wall contacts of the hopper section over the recorded snapshots; particle-wall friction mu_pw; "
                 f"sliding: |F_t| >= {SLIDING} mu_pw F_n.",
                 ["hopper", "contacts", "sum F_t,up / sum F_n", "sum abs(F_t) / sum F_n", "load on sliding contacts",
                  "sliding contacts", "downward friction share", "rolling fraction", "median slip velocity m/s"],
                 [f"| {r['hopper']} | {r['contacts']} | {r['upward']:.3f} | {r['magnitude']:.3f} | "
                  f"{r['sliding_load']:.3f} | {r['sliding_count']:.3f} | {r['downward_share']:.3f} | "
                  f"{r['rolling_fraction']:.2f} | {r['slip_velocity_median']:.3f} |" for r in rows])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``hopperfem export-liggghts`` and ``hopperfem import-liggghts``: a hopper case on LIGGGHTS.

``hopperfem export-liggghts CASE --out DIR [--particles N] [--processors N | PX PY PZ]`` writes
the LIGGGHTS 3.8 deck of a standard case or a TOML case file (`dem.liggghts.deck.write_deck`).
The DEM side defaults to the hopper comparison's (``DemHopperOptions``: grains of d = 3 mm,
E = 5 MPa, nu = 0.3, e = 0.5, mu = 0.5, particle-wall mu = 0.3, dt = 0.35 x Rayleigh time); a
``[liggghts]`` section of a TOML case overrides it::

    [liggghts]
    diameter = 0.003           # m
    youngs_modulus = 5e6       # Pa   (also poisson_ratio, particle_density, restitution, friction,
    wall_friction = 0.3        #       rolling_friction: the grain Material)
    rolling_model = "off"      # or "cdt"
    contact_model = "hertz_mindlin"   # "zhu_yu" is refused: LIGGGHTS has no such law
    settle_time = 0.4          # s; also discharge_time, window_start, n_dumps, mode, ...

``hopperfem import-liggghts DIR [--out FILE]`` reads the finished run (`dem.liggghts.results`):
discharge rate (`dem.hopper.discharge_rate`, batch-means error), settled bulk density, and the
coarse-grained fields at the comparison's points (the case mesh vertices up to the DEM free
surface), and writes ``DIR/results.json`` and ``DIR/fields.npz``.
"""

from __future__ import annotations

import argparse

from hopperfem.commands import add_case_argument

EXPORT_HELP = "Write a hopper case as a LIGGGHTS 3.8 deck (walls, material, fill, discharge, dumps, run.sh)."
IMPORT_HELP = "Read a finished LIGGGHTS hopper run back: discharge rate, bulk density, averaged fields."

_MATERIAL_KEYS = ("youngs_modulus", "poisson_ratio", "particle_density", "restitution", "friction",
                  "rolling_friction")


def add_export_arguments(parser: argparse.ArgumentParser) -> None:
    add_case_argument(parser, optional=False)
    parser.add_argument("--out", required=True, help="deck folder to write")
    parser.add_argument("--particles", type=int, help="number of grains (default: the bin filled at solid fraction 0.6)")
    parser.add_argument("--processors", type=int, nargs="+", metavar="N",
                        help="MPI processes N (grid chosen from N) or the grid PX PY PZ (default 1)")
    parser.add_argument("--diameter", type=float, help="grain diameter [m]")
    parser.add_argument("--mode", choices=("remove", "recycle"), help="discharged grains: removed or re-inserted")
    parser.add_argument("--settle-time", type=float, help="settling with the plug closed [s]")
    parser.add_argument("--discharge-time", type=float, help="discharge after opening [s]")
    parser.add_argument("--contact-model", help="hertz_mindlin (zhu_yu is refused)")
    parser.add_argument("--rolling-model", help="off or cdt")


def add_import_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", help="deck folder after run.sh")
    parser.add_argument("--out", help="results JSON (default DIR/results.json; fields in DIR/fields.npz)")
    parser.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"),
                        help="rate window [s] (default: the dump window start to the end of the record)")
    parser.add_argument("--kernel-width", type=float, default=1.0, help="coarse-graining width [diameters]")
    parser.add_argument("--no-fields", action="store_true", help="skip the averaged fields (no contact dumps read)")


def comparison_dem_options():
    """The hopper comparison's DEM options (its defaults are the exported material)."""
    from coupling_studies.dem_side import DemHopperOptions

    return DemHopperOptions()


def deck_options(case, args=None):
    """`DeckOptions` for a case: the comparison's DEM material, the case's ``[liggghts]``
    section, then the command-line options. ValueError names an unknown key."""
    import dataclasses

    from dem.liggghts.deck import DeckOptions
    from dem.params import Material, PairProperties

    do = comparison_dem_options()
    grain = dict(youngs_modulus=do.youngs_modulus, poisson_ratio=do.poisson_ratio, particle_density=do.particle_density,
                 restitution=do.restitution, friction=do.friction)
    wall_friction = do.wall_friction
    fields = {"diameter": do.diameter, "rayleigh_fraction": do.rayleigh_fraction, "seed": do.seed}
    allowed = {f.name for f in dataclasses.fields(DeckOptions)} - {"grain", "wall", "pairs"}
    section = case.section("liggghts")
    unknown = sorted(set(section) - allowed - set(_MATERIAL_KEYS) - {"wall_friction"})
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in [liggghts]; allowed: "
                         f"{sorted(allowed | set(_MATERIAL_KEYS) | {'wall_friction'})}")
    for k, v in section.items():
        if k in _MATERIAL_KEYS:
            grain[k] = v
        elif k == "wall_friction":
            wall_friction = v
        else:
            fields[k] = v
    if args is not None:
        for attr, key in (("diameter", "diameter"), ("mode", "mode"), ("settle_time", "settle_time"),
                          ("discharge_time", "discharge_time"), ("contact_model", "contact_model"),
                          ("rolling_model", "rolling_model"), ("particles", "n_particles")):
            if getattr(args, attr, None) is not None:
                fields[key] = getattr(args, attr)
    g = Material(**grain)
    wall = dataclasses.replace(g, friction=wall_friction)
    return DeckOptions(grain=g, wall=wall, pairs=(PairProperties(0, 1, friction=wall_friction),), **fields)


def run_export(args: argparse.Namespace) -> int:
    from hopperfem.cases import load_case

    from dem.liggghts.deck import write_deck

    case = load_case(args.case)
    options = deck_options(case, args)
    procs = args.processors or [1]
    if len(procs) == 1:
        n_procs, grid = procs[0], None
    elif len(procs) == 3:
        n_procs, grid = procs[0] * procs[1] * procs[2], tuple(procs)
    else:
        raise ValueError(f"--processors = {procs} must be N or PX PY PZ")
    deck = write_deck(case.geometry, args.out, options, n_procs=n_procs, processors=grid, case_name=case.name,
                      case_parameters=case.parameters())
    print(f"case {case.name}: {deck.n_particles} grains, dt = {deck.dt:.4g} s, processors "
          f"{' '.join(map(str, deck.processors))}; steps {deck.steps}")
    print(f"deck in {deck.directory}; run: {deck.directory}/run.sh {n_procs}")
    return 0


def geometry_from_deck(parameters: dict):
    """The hopper geometry recorded in deck.json."""
    from hopperfem.geometry import ConicalHopper, WedgeHopper

    g = dict(parameters["geometry"])
    kind = g.pop("kind")
    return (ConicalHopper if kind == "conical" else WedgeHopper)(**g)


def import_results(directory, window=None, kernel_width: float = 1.0, fields: bool = True) -> dict:
    """Read the run in ``directory``: discharge rate (per unit depth for a plane slab), settled
    bulk density and (``fields``) the coarse-grained fields at the comparison's points. Returns
    the results dict (with ``"fields"``: the arrays, or None)."""
    import dataclasses
    import math

    import numpy as np

    from dem.liggghts.results import discharge_run, read_run, settled_bulk_density
    from hopperfem.geometry import MeshOptions

    run = read_run(directory, contacts=fields)
    p = run.parameters
    geometry = geometry_from_deck(p)
    d = run.diameter
    result = discharge_run(run, window)
    rate, rate_err = result.rate, result.rate_se
    t0, t1 = result.window
    depth = None if geometry.axisymmetric else float(geometry.depth)
    scale = 1.0 / depth if depth else 1.0
    rho_b = settled_bulk_density(run.settled, geometry, d) if run.settled is not None else math.nan
    out = {"engine": "LIGGGHTS", "directory": str(directory), "case": p.get("case"),
           "n_particles": int(p["n_particles"]), "dt": run.dt, "t_open": run.t_open,
           "rate_window": [t0, t1], "discharge_rate": rate * scale, "discharge_rate_error": rate_err * scale,
           "discharge_rate_units": "kg/s" if depth is None else "kg/(s m)",
           "settled_bulk_density": rho_b, "n_snapshots": len(run.snapshots),
           "snapshot_window": list(run.window), "fields": None}
    if fields:
        from coupling_studies.dem_side import average_dem_onto_points, free_surface_height

        z_surface = free_surface_height(run.snapshots, geometry, d)
        fem_geometry = dataclasses.replace(geometry, bin_height=max(z_surface - geometry.transition_height, 2 * d))
        mesh_kw = (p.get("case_parameters") or {}).get("mesh")
        mesh = fem_geometry.mesh(MeshOptions(**mesh_kw) if mesh_kw else MeshOptions(element_size=2 * d))
        points = mesh.p.T.copy()
        values, cg_meta = average_dem_onto_points(run.snapshots, points, fem_geometry, d, kernel_width)
        out["free_surface_height"] = z_surface
        out["fields"] = {"points": points, **values}
        sf = np.asarray(values["solid_fraction"])
        out["mean_solid_fraction"] = float(np.nanmean(sf))
        out["coarse_graining"] = cg_meta
    return out


def run_import(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    import numpy as np

    res = import_results(args.directory, args.window, args.kernel_width, fields=not args.no_fields)
    directory = Path(args.directory)
    out = Path(args.out) if args.out else directory / "results.json"
    fields = res.pop("fields")
    if fields is not None:
        np.savez_compressed(out.with_name("fields.npz"), **{k: np.asarray(v) for k, v in fields.items()})
        res["fields_file"] = str(out.with_name("fields.npz"))
    out.write_text(json.dumps(res, indent=1, default=float) + "\n")
    print(f"{res['case']}: discharge rate {res['discharge_rate']:.5g} ± {res['discharge_rate_error']:.2g} "
          f"{res['discharge_rate_units']} over t = {res['rate_window'][0]:.3f}..{res['rate_window'][1]:.3f} s; "
          f"settled bulk density {res['settled_bulk_density']:.5g} kg/m^3; results in {out}")
    return 0

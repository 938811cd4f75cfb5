"""``hopperfem solve``: steady discharge of a standard case or a TOML case file.

TOML sections read here (all optional, besides the case's [geometry] and [mesh])::

    [material]      # hopperfem.material.material_from_dict: law = "glass_beads" (default),
    law = "mu_of_I" # "mu_of_I", "drucker_prager", "bingham", "newtonian" and their parameters
    mu_s = 0.38
    ...
    nonlocal = {A = 0.5, xi_max = 0.03}  # optional: nonlocal fluidity (hopperfem.fluidity; on
                                         # glass_beads, mu_of_I or mu_phi_of_I); also relaxation,
                                         # anderson_depth, rtol, change_rtol, max_iterations,
                                         # step_halvings, momentum_ptc_iterations, order (FluidityOptions)
    [boundary]
    wall = "no_slip"     # "no_slip", "free_slip" or a wall friction coefficient mu_w (number)
    surcharge = 0.0      # Pa, compressive load on the top
    slip_velocity = 1e-3 # m/s, regularization of the Coulomb slip direction
    [solver]        # any hopperfem.flow.SolverOptions field, plus
    linear_solver = "default"  # "default", "superlu", "pardiso", "gmres_ilu"

The result folder gets summary.json (every parameter, discharge rate, convergence),
history.json, fields.vtu and fields.xdmf (ParaView) and figures/*.png.
"""

from __future__ import annotations

import argparse

from hopperfem.commands import add_case_argument, result_folder

HELP = "Solve the steady granular discharge of a hopper (standard case or TOML) and write a result folder."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_case_argument(parser)
    parser.add_argument("--out", help="result folder (default results/solve/<case>)")
    parser.add_argument("--wall", help="no_slip, free_slip or a friction coefficient (overrides [boundary])")
    parser.add_argument("--surcharge", type=float, help="top surcharge [Pa] (overrides [boundary])")
    parser.add_argument("--size", type=float, help="mesh size away from the outlet [m] (keeps the outlet ratio)")
    parser.add_argument("--linear-solver", help="default, superlu, pardiso or gmres_ilu")
    parser.add_argument("--quiet", action="store_true", help="no per-iteration progress lines")


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    from pathlib import Path

    from hopperfem import post
    from hopperfem.cases import load_case
    from hopperfem.conditions import hopper_conditions, wall_keywords
    from hopperfem.flow import SolverOptions, solve_steady
    from hopperfem.linalg import linear_solver_by_name
    from hopperfem.material import MuI, MuPhiI, material_from_dict

    case = load_case(args.case)
    if args.size is not None:
        old = case.mesh_options
        case = case.with_mesh_options(element_size=args.size, outlet_element_size=old.outlet_element_size / old.element_size * args.size)
    material_section = case.section("material") or {"law": "glass_beads"}
    nonlocal_spec = material_section.pop("nonlocal", None)
    material = material_from_dict(material_section)
    if nonlocal_spec is not None:
        from hopperfem.fluidity import nonlocal_from_dict, solve_nonlocal

        model, fluidity_options = nonlocal_from_dict(nonlocal_spec)
        fluidity_options = dataclasses.replace(fluidity_options, progress=not args.quiet)
        if not isinstance(material, (MuI, MuPhiI)):
            raise ValueError(f"[material] nonlocal needs a mu(I) law (glass_beads, mu_of_I, mu_phi_of_I), "
                             f"not {material.parameters().get('law')!r}")
    boundary = case.section("boundary")
    unknown = set(boundary) - {"wall", "surcharge", "slip_velocity"}
    if unknown:
        raise ValueError(f"[boundary]: unknown keys {sorted(unknown)} (allowed: wall, surcharge, slip_velocity)")
    wall = wall_keywords(args.wall if args.wall is not None else boundary.get("wall", "no_slip"))
    surcharge = float(args.surcharge if args.surcharge is not None else boundary.get("surcharge", 0.0))
    solver_section = case.section("solver")
    linear_name = args.linear_solver or solver_section.pop("linear_solver", "default")
    fields = {f.name for f in dataclasses.fields(SolverOptions)}
    unknown = set(solver_section) - fields
    if unknown:
        raise ValueError(f"[solver]: unknown keys {sorted(unknown)} (allowed: {sorted(fields)} and linear_solver)")
    if "gravity_direction" in solver_section:
        solver_section["gravity_direction"] = tuple(solver_section["gravity_direction"])
    axisymmetric = bool(case.geometry.axisymmetric)
    options = SolverOptions(**{**solver_section, "axisymmetric": axisymmetric,
                               "progress": not args.quiet})
    linear_solver = linear_solver_by_name(linear_name)

    out = Path(args.out or Path("results") / "solve" / case.name)
    bcs = hopper_conditions(**wall, surcharge=surcharge, axisymmetric=axisymmetric,
                           slip_velocity=float(boundary.get("slip_velocity", 1e-3)))
    with result_folder(out):
        (out / "figures").mkdir(exist_ok=True)
        nonlocal_result = None
        if nonlocal_spec is None:
            result = solve_steady(case.mesh(), material, bcs, options, linear_solver)
        else:
            nonlocal_result = solve_nonlocal(case.mesh(), material, model, bcs, options,
                                             fluidity_options, linear_solver, geometry=case.geometry)
            result = nonlocal_result.flow

    summary = post.summary(result)
    summary["case"] = case.parameters()
    summary["linear_solver"] = linear_name
    if nonlocal_result is not None:
        summary["nonlocal"] = {**dataclasses.asdict(nonlocal_result.nonlocal_model),
                               "outer_iterations": len(nonlocal_result.history),
                               "flow_iterations": nonlocal_result.flow_iterations,
                               "step_halvings": nonlocal_result.step_halvings}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    (out / "history.json").write_text(json.dumps(post.history_table(result), indent=1, default=str))
    extra = None if nonlocal_result is None else nonlocal_result.vertex_fields()
    post.export_fields(result, out / "fields.vtu", extra=extra)
    post.export_fields(result, out / "fields.xdmf", extra=extra)
    if nonlocal_result is not None:
        nonlocal_result.plot(out / "figures" / "fluidity.png",
                             title=f"{case.name}: nonlocal A = {nonlocal_result.nonlocal_model.A}")
    post.plot_fields(result, out / "figures" / "fields.png", title=f"{case.name}: W = {result.discharge_rate:.4g}")
    if nonlocal_result is None:  # the nonlocal law is defined at the cell quadrature points only
        post.plot_wall_stresses(result, out / "figures" / "wall_stresses.png")
    unit = summary["discharge_rate_unit"]
    if nonlocal_result is not None:
        print(f"{case.name}: nonlocal fluidity A = {nonlocal_result.nonlocal_model.A}: "
              f"{len(nonlocal_result.history)} outer iterations, "
              f"{sum(nonlocal_result.flow_iterations)} momentum iterations in all")
    print(f"{case.name}: discharge rate {result.discharge_rate:.6g} {unit}; "
          f"{result.n_unknowns} unknowns, {len(result.history)} iterations, "
          f"{result.timings['total']:.1f} s; results in {out}")
    return 0

"""Steady flow on a refinement ladder (three levels, factor 2): does every level converge?

The plane silo of issue 21 (flat bottom, width 5, fill height 4.5, outlet 2W, mu(I) with
mu_s 0.32, mu_2 0.60, I_0 0.4, d = 1/30, rho_s = 1, g = 1, no-slip walls), solved on its
symmetric half with :func:`hopperfem.sequencing.solve_sequence` (each level started from the
coarser solution, solved cold when that fails). The finest level has element size 0.05 and
``outlet_elements`` elements across the outlet width; the coarser levels double every size.
``--cases wedge30 cone30`` adds the standard hoppers (glass beads, no-slip, full domain) on the
ladder whose finest mesh is flow_scaling's at ``--finest-size``. Writes
benchmarks/results/flow_ladder.json and .md: one row per attempted solve (level, start,
converged, linear solves, CPU and wall time, discharge (the silo's: of the half), the failure's
first line).

    python benchmarks/flow_ladder.py [--outlets 1.10 0.31] [--outlet-elements 48] [--levels 3]
        [--cases wedge30 cone30] [--finest-size 0.001]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SILO = dict(bin_width=5.0, bin_height=4.5, mu_s=0.32, mu_2=0.60, I_0=0.4, grain_diameter=1.0 / 30.0,
            particle_density=1.0, gravity=1.0, element_size=0.05)
"""The silo of issue 21 (dimensionless: lengths in units of the grain scale of the issue)."""


def silo_ladder(outlet_width, outlet_elements=48, levels=3, element_size=None):
    """Half-domain meshes of the issue-21 silo with outlet ``outlet_width`` (2W), coarsest first;
    ``element_size`` of the finest level (None: ``SILO["element_size"]``)."""
    element_size = SILO["element_size"] if element_size is None else element_size
    from hopperfem.geometry import MeshOptions
    from hopperfem.geometry.shapes import flat_silo
    from hopperfem.sequencing import mesh_ladder
    from hopperfem.symmetry import half_mesh

    geometry = flat_silo(outlet_width, SILO["bin_width"], SILO["bin_height"], depth=1.0)
    finest = MeshOptions(element_size=element_size, outlet_element_size=outlet_width / outlet_elements,
                         symmetric=True)
    return geometry, [half_mesh(m) for m in mesh_ladder(geometry, finest, levels, 2.0)]


def run_silo(outlet_width, outlet_elements=48, levels=3, element_size=None):
    from hopperfem.conditions import hopper_conditions
    from hopperfem.flow import SolverOptions
    from hopperfem.material import MuI
    from hopperfem.nonlinear import SolveDivergedError
    from hopperfem.sequencing import solve_sequence

    geometry, meshes = silo_ladder(outlet_width, outlet_elements, levels, element_size)
    material = MuI(SILO["mu_s"], SILO["mu_2"], SILO["I_0"], SILO["grain_diameter"], SILO["particle_density"])
    log, error = [], None
    c0, t0 = time.process_time(), time.perf_counter()
    try:
        solve_sequence(meshes, material, hopper_conditions(symmetric_half=True),
                       SolverOptions(gravity=SILO["gravity"]), geometry=geometry, log=log)
    except SolveDivergedError as exc:
        error = str(exc).splitlines()[0]
    return {"case": "silo_issue21", "outlet_width": outlet_width, "outlet_elements": outlet_elements,
            "levels": levels, "level_elements": [int(m.t.shape[1]) for m in meshes],
            "attempts": log, "converged": error is None, "error": error,
            "cpu_time": time.process_time() - c0, "wall_time": time.perf_counter() - t0}


def run_case(case_name, finest_size=0.001, levels=3):
    """A standard case (``wedge30``, ``cone30``) on the ladder whose finest mesh is
    flow_scaling's at ``finest_size`` (the case's outlet refinement ratio kept), full domain,
    glass beads, no-slip walls."""
    from hopperfem.cases import load_case
    from hopperfem.conditions import hopper_conditions
    from hopperfem.flow import SolverOptions
    from hopperfem.material import GLASS_BEADS_3MM
    from hopperfem.nonlinear import SolveDivergedError
    from hopperfem.sequencing import mesh_ladder, solve_sequence

    case = load_case(case_name)
    old = case.mesh_options
    case = case.with_mesh_options(element_size=finest_size, refinement_distance=None,
                                  outlet_element_size=old.outlet_element_size / old.element_size * finest_size)
    options = case.mesh_options
    options = type(options)(**{**options.__dict__,
                               "refinement_distance": options.resolved_refinement_distance(case.geometry)})
    meshes = mesh_ladder(case.geometry, options, levels, 2.0)
    axi = bool(case.geometry.axisymmetric)
    log, error = [], None
    c0, t0 = time.process_time(), time.perf_counter()
    try:
        solve_sequence(meshes, GLASS_BEADS_3MM, hopper_conditions(axisymmetric=axi),
                       SolverOptions(axisymmetric=axi), geometry=case.geometry, log=log)
    except SolveDivergedError as exc:
        error = str(exc).splitlines()[0]
    return {"case": case_name, "outlet_width": case.geometry.outlet_size, "finest_size": finest_size,
            "levels": levels, "level_elements": [int(m.t.shape[1]) for m in meshes],
            "attempts": log, "converged": error is None, "error": error,
            "cpu_time": time.process_time() - c0, "wall_time": time.perf_counter() - t0}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--outlets", type=float, nargs="+", default=[1.10, 0.31], help="2W")
    parser.add_argument("--outlet-elements", type=int, default=48, help="on the finest level")
    parser.add_argument("--levels", type=int, default=3)
    parser.add_argument("--cases", nargs="*", default=[], help="standard cases too (wedge30, cone30)")
    parser.add_argument("--finest-size", type=float, default=0.001, help="of the standard cases [m]")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "flow_ladder"))
    args = parser.parse_args(argv)
    from hopperfem.provenance import markdown_line, provenance

    record = provenance()
    load_before = os.getloadavg()
    cases = []
    for outlet in args.outlets:
        cases.append(run_silo(outlet, args.outlet_elements, args.levels))
        print(json.dumps(cases[-1]), flush=True)
    for name in args.cases:
        cases.append(run_case(name, args.finest_size, args.levels))
        print(json.dumps(cases[-1]), flush=True)
    report = {"provenance": record, "command": "python benchmarks/flow_ladder.py " + " ".join(argv or sys.argv[1:]),
              "silo": SILO, "load_average_before": load_before, "load_average_after": os.getloadavg(),
              "cases": cases}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(report, indent=2))
    lines = ["| case | outlet | level | elements | start | converged | linear solves | CPU [s] | wall [s] | W | failure |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for case in cases:
        for a in case["attempts"]:
            w = "" if a["discharge_rate"] is None else f"{a['discharge_rate']:.6g}"
            lines.append(f"| {case['case']} | {case['outlet_width']:g} | {a['level']} | {a['elements']} | {a['start']} | "
                         f"{'yes' if a['converged'] else 'no'} | {a['linear_solves']} | {a['cpu_time']:.1f} | "
                         f"{a['wall_time']:.1f} | {w} | {a['message'][:160]} |")
    lines += ["", f"Load average (1, 5, 15 min) before {tuple(round(x, 1) for x in load_before)}, after "
              f"{tuple(round(x, 1) for x in os.getloadavg())} (2 cores, shared).", "", markdown_line(record)]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

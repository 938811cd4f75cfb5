"""Cost of each continuum law against the local one, side by side in one run.

Laws: the local ``MuI`` (``solve_steady``), the dilatant ``MuPhiI`` (``solve_steady`` along its
dilatancy path), the nonlocal fluidity ``solve_nonlocal`` (``Nonlocal(A)`` on the local law) and
the same on the dilatant law (``nonlocal_dilatant``, with the dilatant law's stabilization),
with the DEM rheometer calibration (benchmarks/results/calibration.json: mu_s 0.398, mu_2 2.778,
I_0 6.153, phi_max 0.597, I_phi 2.92; d 3 mm, rho_s 2500) and the Coulomb wall mu_w = 0.288, on
the standard wedge30 and cone30 at the element sizes given (outlet refinement ratio of the case
kept). Each solve runs in a fresh subprocess (wall and CPU time, peak memory, unknowns,
iterations, discharge, or the error, the nonlocal solves' outer iterations and step halvings,
and a profile: linear solves and their CPU time, assembly
and linear-solve time, iterations by stage, failed line searches, the dilatancy path's
attempts); ``--repeats`` runs each several times and the tables give medians. Writes
benchmarks/results/law_cost.json and .md (``--out``) with the commit and date.

    python benchmarks/law_cost.py [--sizes wedge30=0.002,0.0011 cone30=0.001,0.00055]
        [--laws local dilatant nonlocal nonlocal_dilatant nonlocal_newton nonlocal_dilatant_newton] [--repeats 1] [--timeout 1800] [--A 0.5] [--kink-width 0] [--stabilization 0]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CALIBRATED = dict(mu_s=0.398, mu_2=2.778, I_0=6.153, grain_diameter=3e-3, particle_density=2500.0)
PHI_MAX, I_PHI, LOCAL_SOLID_FRACTION, WALL_FRICTION = 0.597, 2.92, 0.574, 0.288
DEFAULT_SIZES = {"wedge30": (0.002, 0.0011), "cone30": (0.001, 0.00055)}
LAWS = ("local", "dilatant", "nonlocal", "nonlocal_dilatant", "nonlocal_newton", "nonlocal_dilatant_newton")
"""``*_newton``: the nonlocal laws with the monolithic Newton (``FluidityOptions(scheme="newton")``)
instead of the staggered scheme."""


def _one(case_name, size, law, A, queue, stabilization=0.0, kink_width=0.0):
    try:
        queue.put(_measure(case_name, size, law, A, stabilization, kink_width))
    except Exception as exc:  # report the failure instead of hanging the parent
        queue.put({"error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}"})


def _measure(case_name, size, law, A, stabilization=0.0, kink_width=0.0):
    from hopperfem.cases import load_case
    from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady
    from hopperfem.fluidity import FluidityOptions, Nonlocal, solve_nonlocal
    from hopperfem.material import MuI, MuPhiI

    case = load_case(case_name)
    old = case.mesh_options
    case = case.with_mesh_options(element_size=size,
                                  outlet_element_size=old.outlet_element_size / old.element_size * size,
                                  refinement_distance=None)
    axi = bool(case.geometry.axisymmetric)
    mesh = case.geometry.mesh(case.mesh_options)
    bcs = hopper_conditions(WALL_FRICTION, axisymmetric=axi)
    options = SolverOptions(axisymmetric=axi)
    solver = _CountingSolver()
    t0, c0 = time.perf_counter(), time.process_time()
    row = {}
    try:
        if law == "local":
            result = solve_steady(mesh, MuI(**CALIBRATED, solid_fraction=LOCAL_SOLID_FRACTION), bcs, options,
                                  solver)
        elif law == "dilatant":
            options = dataclasses.replace(options, pressure_jump_stabilization=stabilization)
            result = solve_steady(mesh, MuPhiI(**CALIBRATED, phi_max=PHI_MAX, I_phi=I_PHI), bcs, options, solver)
        else:
            scheme = "newton" if law.endswith("_newton") else "staggered"
            if law.startswith("nonlocal_dilatant"):
                options = dataclasses.replace(options, pressure_jump_stabilization=stabilization)
                local = MuPhiI(**CALIBRATED, phi_max=PHI_MAX, I_phi=I_PHI)
            else:
                local = MuI(**CALIBRATED, solid_fraction=LOCAL_SOLID_FRACTION)
            try:
                nonlocal_result = solve_nonlocal(mesh, local, Nonlocal(A=A, kink_width=kink_width), bcs, options,
                                                 FluidityOptions(scheme=scheme), linear_solver=solver)
            except Exception as exc:
                row["outer_iterations"] = len(getattr(exc, "history", []))
                raise
            row.update(outer_iterations=len(nonlocal_result.history),
                       step_halvings=len(nonlocal_result.step_halvings))
            result = nonlocal_result.flow
        row.update(converged=True, discharge_rate=float(result.discharge_rate),
                   n_unknowns=int(result.n_unknowns), iterations=len(result.history))
        history, path, timings = result.history, getattr(result, "dilatancy_path", []), result.timings
    except Exception as exc:
        row.update(converged=False, error=f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}")
        from skfem import Basis, ElementTriP2, ElementVector
        row["n_unknowns"] = int(Basis(mesh, ElementVector(ElementTriP2())).N + mesh.p.shape[1])
        history, path, timings = getattr(exc, "history", []), getattr(exc, "dilatancy_path", []), None
    row.update(wall_seconds=time.perf_counter() - t0, cpu_seconds=time.process_time() - c0,
               peak_memory_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    row["profile"] = profile(history, path, timings, solver)
    return row


class _CountingSolver:
    """The default linear solver, counting its calls and their CPU time."""

    def __init__(self):
        from hopperfem.linalg import default_linear_solver

        self.solver, self.calls, self.cpu_seconds = default_linear_solver(), 0, 0.0
        self.substitutions = 0  # solves with the last factorization (the arclength corrector's second)
        if hasattr(self.solver, "solve_again"):
            self.solve_again = self._solve_again

    def _solve_again(self, rhs):
        c0 = time.process_time()
        try:
            return self.solver.solve_again(rhs)
        finally:
            self.substitutions += 1
            self.cpu_seconds += time.process_time() - c0

    def __call__(self, matrix, rhs):
        c0 = time.process_time()
        try:
            return self.solver(matrix, rhs)
        finally:
            self.calls += 1
            self.cpu_seconds += time.process_time() - c0


def profile(history, path, timings, solver) -> dict:
    """Where a solve's time went: linear solves (each a numerical factorization; the symbolic
    analysis is redone only when the pattern changes) and their CPU time, assembly (residuals and
    Jacobians) from the solver's timings (wall; from the records' linearizations when the solve
    failed), iterations by stage, failed Newton line searches, and the dilatancy path's attempts
    (``from``, ``to``, converged, Newton iterations, secant predictor used)."""
    stages = {}
    for r in history:
        stages[r.stage] = stages.get(r.stage, 0) + 1
    out = {"linear_solves": solver.calls, "linear_solve_cpu_seconds": solver.cpu_seconds,
           "substitutions": getattr(solver, "substitutions", 0),
           "analyses": getattr(solver.solver, "analyses", None),
           "factorizations": getattr(solver.solver, "factorizations", None),
           "stages": stages,
           "failed_line_searches": sum(r.stage == "newton" and r.step_length == 0 for r in history)}
    if timings is not None:
        out.update(assembly_seconds=timings.get("assembly"), linear_solve_seconds=timings.get("linear_solve"),
                   setup_seconds=timings.get("setup"))
    else:
        out.update(assembly_seconds=sum(r.assembly_time for r in history),
                   linear_solve_seconds=sum(r.solve_time for r in history), setup_seconds=None)
    if path:
        out["dilatancy_path"] = [{k: v for k, v in a.items() if k != "message"} for a in path]
        steps = [a for a in path if a["from"] != "incompressible"]
        out["path_attempts"] = len(steps)
        out["path_rejected"] = sum(not a["converged"] for a in steps)
        out["path_newton_iterations"] = sum(a.get("newton_iterations", 0) or 0 for a in steps)
        out["path_records"] = sum(a.get("records", 0) for a in steps)
    return out


def run(case_name, size, law, A, timeout, stabilization=0.0, kink_width=0.0):
    queue = mp.get_context("spawn").Queue()
    proc = mp.get_context("spawn").Process(target=_one, args=(case_name, size, law, A, queue, stabilization,
                                                              kink_width))
    proc.start()
    try:
        row = queue.get(timeout=timeout)
    except Exception:
        proc.terminate()
        row = {"converged": False, "error": f"timeout after {timeout} s"}
    proc.join(10)
    return {"case": case_name, "size": size, "law": law,
            "stabilization": stabilization if "dilatant" in law else None, **row}


def _median(rows, key):
    values = [r[key] for r in rows if r.get(key) is not None]
    return statistics.median(values) if values else None


def summarize(rows):
    """One line per (case, size, law): medians over the repeats and the ratio to the local law."""
    groups = {}
    for r in rows:
        groups.setdefault((r["case"], r["size"], r["law"]), []).append(r)
    lines = []
    for (case, size, law), rs in groups.items():
        local = groups.get((case, size, "local"), [])
        wall, local_wall = _median(rs, "wall_seconds"), _median(local, "wall_seconds")
        cpu, local_cpu = _median(rs, "cpu_seconds"), _median(local, "cpu_seconds")
        lines.append({
            "case": case, "size": size, "law": law, "repeats": len(rs),
            "n_unknowns": _median(rs, "n_unknowns"), "converged": all(r.get("converged") for r in rs),
            "wall_seconds": wall, "cpu_seconds": cpu,
            "cost_vs_local": wall / local_wall if wall and local_wall else None,
            "cpu_vs_local": cpu / local_cpu if cpu and local_cpu else None,
            "discharge_rate": _median(rs, "discharge_rate"),
            "outer_iterations": _median(rs, "outer_iterations"), "step_halvings": _median(rs, "step_halvings"),
            "error": next((r["error"] for r in rs if r.get("error")), None),
        })
    return lines


def markdown(summary, record, args, rows=None):
    from hopperfem.provenance import markdown_line

    out = ["# Cost of each law against the local mu(I)", "", markdown_line(record), "",
           f"Machine: {platform.node()} ({platform.processor() or platform.machine()}), shared; "
           f"repeats {args.repeats} (medians); nonlocal A = {args.A}, kink width {args.kink_width}; "
           "dilatant pressure-jump stabilization gamma = "
           f"{args.stabilization}; Coulomb wall mu_w = {WALL_FRICTION}; "
           "calibrated constants (module docstring).", "",
           "| case | element size [m] | unknowns | law | converged | wall [s] | CPU [s] | x local (wall) "
           "| x local (CPU) | W | outer iterations (step halvings) |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        def f(v, fmt):
            return "—" if v is None else format(v, fmt)
        out.append(f"| {s['case']} | {s['size']} | {f(s['n_unknowns'], '.0f')} | {s['law']} | "
                   f"{'yes' if s['converged'] else 'no: ' + (s['error'] or '')[:90]} | "
                   f"{f(s['wall_seconds'], '.1f')} | {f(s['cpu_seconds'], '.1f')} | "
                   f"{f(s['cost_vs_local'], '.2f')} | {f(s.get('cpu_vs_local'), '.2f')} | "
                   f"{f(s['discharge_rate'], '.4g')} | "
                   + ("—" if s.get("outer_iterations") is None else
                      f"{s['outer_iterations']:.0f} ({f(s.get('step_halvings'), '.0f')})") + " |")
    profiled = [r for r in rows if r.get("profile")] if rows else []
    if profiled:
        out += ["", "Profile (one row per solve): linear solves (= numerical factorizations), assembly and "
                "linear-solve time from the solver's timers (wall s), iterations by stage (start / "
                "pseudo-time / Newton), failed Newton line searches; dilatancy path: attempted steps, "
                "rejected (halved) ones, Newton iterations of the accepted ones.", "",
                "| case | size | law | linear solves | assembly [s] | linear solve [s] | start/ptc/newton "
                "| failed line searches | path steps (rejected) | path Newton | path |",
                "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in profiled:
            pr = r["profile"]
            st = pr.get("stages", {})

            def g(v, fmt=".1f"):
                return "—" if v is None else format(v, fmt)
            path = " ".join(f"{a['to']:.3g}{'' if a['converged'] else 'x'}" for a in pr.get("dilatancy_path", [])
                            if a["from"] != "incompressible")
            start = next((a for a in pr.get("dilatancy_path", []) if a["from"] == "incompressible"), None)
            if start is not None:
                path = ("incompressible start; " if start["converged"] else "incompressible start failed; ") + path
            out.append(f"| {r['case']} | {r['size']} | {r['law']} | {pr['linear_solves']} | "
                       f"{g(pr.get('assembly_seconds'))} | {g(pr.get('linear_solve_seconds'))} | "
                       f"{st.get('start', 0)}/{st.get('ptc', 0)}/{st.get('newton', 0)} | {pr['failed_line_searches']} | "
                       f"{pr.get('path_attempts', '—')} ({pr.get('path_rejected', '—')}) | "
                       f"{pr.get('path_newton_iterations', '—')} | {path or '—'} |")
    return "\n".join(out) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=None,
                        help="case=size,size,... [m] (default wedge30=0.002,0.0011 cone30=0.001,0.00055)")
    parser.add_argument("--laws", nargs="+", default=list(LAWS), choices=LAWS)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=1800.0, help="[s] per solve")
    parser.add_argument("--A", type=float, default=0.5, help="nonlocal amplitude")
    parser.add_argument("--kink-width", type=float, default=0.0,
                        help="the nonlocal laws' smoothed yield kink (hopperfem.fluidity.Nonlocal.kink_width)")
    parser.add_argument("--stabilization", type=float, default=0.0,
                        help="gamma of the dilatant law's pressure-jump stabilization (hopperfem.stabilization; "
                             "the comparison uses 2.5; default 0)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "law_cost"))
    parser.add_argument("--merge", nargs="*", default=[],
                        help="JSON files of earlier runs (this script's output, or its printed rows one "
                             "per line) whose rows are kept beside this run's, each with its provenance")
    args = parser.parse_args(argv)
    sizes = DEFAULT_SIZES if args.sizes is None else {
        item.split("=")[0]: tuple(float(v) for v in item.split("=")[1].split(",")) for item in args.sizes}
    from hopperfem.provenance import provenance

    record = provenance()
    earlier = [row for path in args.merge for row in _rows_of(Path(path))]
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for case_name, case_sizes in sizes.items():
        for size in case_sizes:
            for _ in range(args.repeats):
                for law in args.laws:  # side by side: every law at this size before the next
                    row = {**run(case_name, size, law, args.A, args.timeout, args.stabilization,
                                 args.kink_width),
                           "provenance": record}
                    print(json.dumps(row), flush=True)
                    rows.append(row)
                    _write(out, record, args, earlier + rows)  # after every solve: a partial record
    print(markdown(summarize(earlier + rows), record, args, earlier + rows))


def _rows_of(path):
    """Rows of an earlier run: this script's JSON output, or its printed rows (one JSON per line)."""
    text = path.read_text()
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        return [json.loads(line) for line in text.splitlines() if line.startswith("{")]
    if isinstance(data, list):
        return data
    return [{"provenance": data.get("provenance"), **row} for row in data["rows"]]


def _write(out, record, args, rows):
    summary = summarize(rows)
    out.with_suffix(".json").write_text(json.dumps(
        {"provenance": record, "arguments": vars(args), "rows": rows, "summary": summary}, indent=1))
    out.with_suffix(".md").write_text(markdown(summary, record, args, rows))


if __name__ == "__main__":
    main()

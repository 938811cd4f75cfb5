"""Record the measured values of the verification tests of one area (issue 18 item 1).

The tests assert tolerances against theory; the documents quote what the tests measured. This
script runs the same computations the tests run (it imports the tests' own functions, which the
tests call too) and writes ``benchmarks/results/verification_<area>.json`` and ``.md``: per
check the measured values, the test that asserts it and the asserted tolerance, with the commit
and date (``hopperfem.provenance``), the load average and the CPU and wall time.
tests/test_recorded_claims.py asserts that docs/static.md, docs/transient.md and
docs/fluidity.md quote these records at the digits they print.

    python benchmarks/verification_record.py --area static [--slow]
    python benchmarks/verification_record.py --area transient [--slow]
    python benchmarks/verification_record.py --area fluidity [--slow] [--also-A 0.5]

``--slow`` adds the slow tests' computations (static: the case-mesh halving, ~2 min; transient:
silo2d at 6 mm, ~1 min; fluidity: the coarse and the default wedge30 at A = 0.2, minutes).
``--also-A`` adds nonlocal solves of the default wedge30 at other A (the table of
docs/fluidity.md; no test asserts them). One process, one thread (set NUMBA_NUM_THREADS,
OMP_NUM_THREADS, MKL_NUM_THREADS = 1 before starting it).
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
sys.path.insert(0, str(ROOT / "tests"))  # the tests' modules, whose functions are the checks

RESULTS = ROOT / "benchmarks" / "results"
AREAS = ("static", "transient", "fluidity")


def _timed(name, test, asserted, compute):
    """One check: ``compute()`` gives the measured values (a dict)."""
    cpu, wall = time.process_time(), time.perf_counter()
    try:
        measured = compute()
    except Exception as exc:  # a failing check is recorded as such (its test fails too)
        measured = {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"}
    entry = {"name": name, "test": test, "asserted": asserted, "measured": measured,
             "cpu_seconds": round(time.process_time() - cpu, 2), "wall_seconds": round(time.perf_counter() - wall, 2)}
    print(f"[verification] {name}: {json.dumps(measured)[:300]} ({entry['cpu_seconds']} s CPU)", flush=True)
    return entry


def static_checks(slow: bool, also_A) -> list[dict]:
    import test_static as ts
    import test_static_hopper as th

    checks = [_timed("jacobian_difference", "tests/test_static.py::test_jacobian_matches_finite_difference_of_the_residual",
                     "relative error < 1e-6, more than 20 plastic points",
                     lambda: dict(zip(("relative_error", "plastic_points"), ts.jacobian_difference())))]
    for axi in (False, True):
        label = "axisymmetric" if axi else "plane"
        checks.append(_timed(f"column_p1_rates_{label}", "tests/test_static.py::test_linear_column_converges_with_p1_rates",
                             "rates sigma_zz, sigma_xx 1 +- 0.1, u 2 +- 0.15; finest sigma_zz error < 0.02",
                             lambda axi=axi: ts.column_p1_rates(axi)))

        def p2(axi=axi):
            e5, e7 = ts.column_p2_penalty_errors(axi)
            return {"errors_at_penalty_1e7": [float(x) for x in e7[:3]],
                    "ratio_1e5_over_1e7": [float(a / b) for a, b in zip(e5[:3], e7[:3])]}

        checks.append(_timed(f"column_p2_penalty_{label}", "tests/test_static.py::test_linear_column_is_exact_with_p2_up_to_the_penalty",
                             "errors < 1e-6 at penalty 1e7, ratio 100 +- 5 %", p2))
    for axi, phi, n_layers, tol_n, tol_v in ts.JANSSEN_CASES:
        name = f"janssen_{'axisymmetric' if axi else 'plane'}_phi{phi:g}_layers{n_layers}"

        def janssen(axi=axi, phi=phi, n_layers=n_layers):
            d = ts.janssen_deviations(axi, phi, n_layers)
            return {k: v for k, v in d.items() if k != "janssen"}

        checks.append(_timed(name, "tests/test_static.py::test_tall_bin_follows_janssen",
                             f"wall normal < {tol_n:g}, mean vertical < {tol_v:g} of saturation; |deep| < 0.02; "
                             "slip < 0.01", janssen))
    for case, n_layers, cohesion, rms_tol in th.SLICE_CASES:
        checks.append(_timed(f"slice_{case}_layers{n_layers}_c{cohesion:g}",
                             "tests/test_static_hopper.py::test_hopper_wall_stress_follows_the_slice_method",
                             f"rms < {rms_tol:g}, |mean| < 0.03, slip < 0.02, contact vs bulk < 0.02",
                             lambda c=case, n=n_layers, co=cohesion: th.slice_differences(c, n, co)))
    for case in ("wedge30", "cone30"):
        checks.append(_timed(f"wall_support_{case}", "tests/test_static_hopper.py::test_walls_and_plug_carry_the_weight",
                             "wall + plug = weight within 2 %, 0.05 < plug < 0.5",
                             lambda c=case: dict(zip(("wall", "plug"), th.wall_and_plug_support(c)))))
    for case, coarse, tol, test in (("cone30", 0.006, 0.04, "test_hopper_wall_stress_is_mesh_converged_reduced"),
                                    ("wedge30", 0.008, 0.045, "test_hopper_wall_stress_is_mesh_converged_reduced_wedge30")):
        checks.append(_timed(f"mesh_halving_{case}_{coarse * 1000:g}mm", f"tests/test_static_hopper.py::{test}",
                             f"change < {tol:g}", lambda c=case, h=coarse: {"change": th.wall_pressure_change_on_halving(c, h)}))
    if slow:
        for case in ("wedge30", "cone30"):
            checks.append(_timed(f"mesh_halving_{case}", "tests/test_static_hopper.py::test_hopper_wall_stress_is_mesh_converged (slow)",
                                 "change < 0.03", lambda c=case: {"change": th.wall_pressure_change_on_halving(c)}))
    return checks


def transient_checks(slow: bool, also_A) -> list[dict]:
    import test_transient as tt
    import test_transient_discharge as td

    def pulse():
        speed, c_p = tt.p_wave_speed()
        return {"speed": speed, "p_wave_speed": c_p, "relative": speed / c_p - 1}

    checks = [_timed("p_wave_pulse", "tests/test_transient.py::test_elastic_pulse_travels_at_p_wave_speed",
                     "speed within 1 % of sqrt(M/rho)", pulse)]
    for name in td.STEADY_CASES:
        if name == "silo2d" and not slow:
            continue
        test = "test_stiff_elastic_discharge_settles_on_the_steady_flow_solution_" + name.replace(
            "small_plane_silo", "small_silo")
        checks.append(_timed(f"steady_comparison_{name}", f"tests/test_transient_discharge.py::{test}"
                             + (" (slow)" if name == "silo2d" else ""),
                             "status steady, W within 5 % of the steady solver's, velocity relative L2 < 0.10",
                             lambda n=name: td.steady_comparison(n)))
    return checks


def fluidity_checks(slow: bool, also_A) -> list[dict]:
    import test_fluidity as tf

    tests = {"reduced": ("test_nonlocal_solve_converges_on_the_standard_wedge_reduced",
                         "converged, relative residual <= 1e-4, undershoot > -0.06, 1 < W/W_local < 1.05"),
             "coarse": ("test_nonlocal_solve_converges_on_a_coarse_standard_wedge (slow)",
                        "converged, relative residual <= 1e-4, undershoot > -0.02, 0.9 < W/W_local < 1.1"),
             "default": ("test_nonlocal_solve_converges_on_the_standard_wedge (slow)",
                         "converged, relative residual <= 1e-4, 1 < W/W_local < 1.05")}
    checks = []
    for mesh, (test, asserted) in tests.items():
        if mesh != "reduced" and not slow:
            continue
        checks.append(_timed(f"nonlocal_wedge30_{mesh}_A0.2", f"tests/test_fluidity.py::{test}", asserted,
                             lambda m=mesh: tf.nonlocal_wedge(0.2, **tf.NONLOCAL_WEDGES[m])))
    for A in also_A:
        checks.append(_timed(f"nonlocal_wedge30_default_A{A:g}", "none (docs/fluidity.md's table; tf.nonlocal_wedge)",
                             "none", lambda A=A: tf.nonlocal_wedge(A, **tf.NONLOCAL_WEDGES["default"])))
    return checks


def markdown(record: dict) -> str:
    from hopperfem.provenance import markdown_line

    lines = [f"# Verification record: {record['area']}", "", markdown_line(record["provenance"]), "",
             f"Command: `{record['command']}`", "", record["conditions"], "",
             "| check | measured | asserted | test | CPU [s] |", "|---|---|---|---|---|"]
    for c in record["checks"]:
        shown = {k: v for k, v in c["measured"].items() if not isinstance(v, list) or len(v) <= 3}
        measured = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items())
        lines.append(f"| {c['name']} | {measured} | {c['asserted']} | `{c['test']}` | {c['cpu_seconds']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--area", choices=AREAS, required=True)
    parser.add_argument("--slow", action="store_true", help="add the slow tests' computations")
    parser.add_argument("--also-A", type=float, nargs="*", default=[],
                        help="fluidity: nonlocal solves of the default wedge30 at these A too")
    parser.add_argument("--out", default=str(RESULTS), help="directory of the record [benchmarks/results]")
    args = parser.parse_args(argv)
    if args.also_A and args.area != "fluidity":
        parser.error(f"--also-A = {args.also_A} is for --area fluidity only")
    from hopperfem.provenance import provenance

    prov = provenance()
    load_start = os.getloadavg()
    cpu, wall = time.process_time(), time.perf_counter()
    checks = {"static": static_checks, "transient": transient_checks, "fluidity": fluidity_checks}[args.area](
        args.slow, args.also_A)
    load_end = os.getloadavg()
    threads = {k: os.environ.get(k) for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    record = {
        "provenance": prov, "area": args.area,
        "command": "python benchmarks/verification_record.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "conditions": (f"one process; threads {threads}; load average {load_start[0]:.1f} at the start, "
                       f"{load_end[0]:.1f} at the end (2 shared cores)"),
        "slow": args.slow, "cpu_seconds": round(time.process_time() - cpu, 1),
        "wall_seconds": round(time.perf_counter() - wall, 1), "checks": checks,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"verification_{args.area}"
    stem.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    stem.with_suffix(".md").write_text(markdown(record))
    print(f"[verification] wrote {stem}.json/.md: {record['cpu_seconds']} s CPU, {record['wall_seconds']} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

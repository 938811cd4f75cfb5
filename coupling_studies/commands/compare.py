"""``hopperfem compare``: the main job -- DEM and FEM on the same hopper, compared field by field.

Only the standard library is imported at module level (``hopperfem --help`` stays instant).
"""

from __future__ import annotations

import argparse

from coupling_studies.fem_side import MODELS

HELP = "DEM vs continuum on one hopper (default wedge30): calibrate, solve, compare, write a report."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--case", default="wedge30",
                        help="standard case name (wedge30, cone30, ...) or a case .toml file (default: wedge30)")
    parser.add_argument("--quick", action="store_true",
                        help="smoke-test mode: tiny DEM, coarse mesh, under 2 minutes; numbers not meaningful")
    parser.add_argument("--out", default=None,
                        help="report folder (default: results/compare/<case>, or <case>-quick with --quick)")
    parser.add_argument("--no-cache", action="store_true",
                        help="do not reuse (or store) cached DEM runs")
    parser.add_argument("--cache-dir", default=None,
                        help="cache folder for DEM runs (default: $HOPPERFEM_CACHE or results/cache)")
    parser.add_argument("--calibration", choices=("rheometer", "design"), default=None,
                        help="continuum constants from the DEM Lees-Edwards rheometer and wall-friction cells of "
                             "the same grains ('rheometer', default of the full run: the recorded "
                             "benchmarks/results/calibration.json when its options match, else the run cache, "
                             "else computed, ~25 min) or DESIGN.md's glass-bead values ('design', default with "
                             "--quick)")
    parser.add_argument("--calibration-file", default=None, metavar="FILE",
                        help="use this calibration.json (written by 'hopperfem calibrate') as the rheometer "
                             "calibration")
    parser.add_argument("--model", choices=MODELS, default=None,
                        help="continuum model: local mu(I), dilatant mu(I)-Phi(I), nonlocal fluidity on the "
                             "local or (nonlocal_dilatant) the dilatant law "
                             "(default: dilatant, local with --quick; a dilatant or nonlocal solve that "
                             "does not converge is reported with the local law's results, said so; "
                             "docs/coupling.md)")
    parser.add_argument("--seed", type=int, default=1, help="random seed of the DEM packing (default 1)")
    parser.add_argument("--dem-from", default=None, metavar="DIR",
                        help="use a finished LIGGGHTS run (a folder written by 'hopperfem export-liggghts' and "
                             "run with its run.sh) as the DEM side instead of running the project's DEM")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from coupling_studies.hopper_comparison import ComparisonOptions, run_comparison

    case = str(args.case)
    name = Path(case).stem if case.endswith(".toml") else case
    out = Path(args.out) if args.out else Path("results/compare") / (f"{name}-quick" if args.quick else name)
    options = ComparisonOptions.for_mode(
        quick=bool(args.quick),
        calibration=args.calibration,
        seed=int(args.seed),
        use_cache=not args.no_cache,
        cache_dir=args.cache_dir,
        progress=not args.no_progress,
        dem_from=args.dem_from,
        model=args.model,
        calibration_file=args.calibration_file,
    )
    from hopperfem.commands import result_folder

    import sys

    from hopperfem.nonlinear import SolveDivergedError

    try:
        with result_folder(out):  # writable before the DEM runs; no empty folder left on failure
            summary = run_comparison(case, out, options)
    except SolveDivergedError as exc:  # the model did not converge: said so, no fallback to another model
        first = str(exc).splitlines()[0]
        print(f"hopperfem compare: the {options.model} model did not converge on {name}: {first}", file=sys.stderr)
        return 1
    print(summary.text())
    return 0

"""The flat-bottomed silo of the validation ``dem_beverloo_flat_silo`` run with the design of the
cone validation ``dem_beverloo_cone30``: six outlets D = 20…40 mm (D/d = 5–10), the rate over
0.5 s after 0.15 s, instead of the validation's four outlets D = 20…32 mm and 0.3 s after 0.1 s.

Same bin (80 mm × 70 mm), grains (5000 glass spheres d = 4 mm, `hopperfem.validate.BEVERLOO_GLASS`),
seeds (the outlet's index) and machinery as the validation: `hopperfem.validate.dem_beverloo`
(pour, open, discharge with recycling; `coupling_studies.beverloo.fit_beverloo`) and
`hopperfem.validate.beverloo_measurement` (C against 0.58, tolerance 0.12, the same conditions).
The record adds the fit's C–k correlation (from its covariance), the same fit of the design's
four outlets D = 20…32 mm (0.5 s windows: the validation's outlet range with the longer window)
and the fit of the validation record's own rates (its correlation, which that record does not
keep).

``--wide-bin B ...`` runs instead the bin-width experiment: each outlet of ``--outlet D ...`` (seed
= its index in the six-outlet design) in flat silos of diameter B with the grains scaled by the
bin's area (fill height kept), the same window; each is compared with the same outlet of the
80 mm design record (same seed, read from ``flat_silo_design.json``) and written to
``flat_silo_bin_width.*``.

Usage::

    PYTHONPATH=. NUMBA_NUM_THREADS=1 nice -n 5 python benchmarks/flat_silo_design.py       # ~40 min, 1 core
    PYTHONPATH=. NUMBA_NUM_THREADS=1 nice -n 5 python benchmarks/flat_silo_design.py --wide-bin 0.12 0.16 --outlet 0.028 0.04

Writes ``benchmarks/results/flat_silo_design.{json,md}`` (or ``flat_silo_bin_width.{json,md}``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"
FOUR_OUTLETS = (0.020, 0.024, 0.028, 0.032)
"""The flat-silo validation's outlets before it took the six-outlet design (commit c0d7553's record)."""

BIN, HEIGHT, GRAINS, D_PARTICLE = 0.08, 0.07, 5000, 0.004
TRANSIENT, WINDOW = 0.15, 0.5  # the cone validation's window (dem_beverloo's defaults)


def correlation(fit: dict) -> float:
    """The C–k correlation of a fit dict (`BeverlooFit.to_dict`) from its covariance."""
    cov = fit["covariance"]
    return float(cov[0][1] / math.sqrt(cov[0][0] * cov[1][1]))


def fit_of(outlets, rates, rho_b) -> dict:
    from coupling_studies.beverloo import fit_beverloo

    fit = fit_beverloo(outlets, rates, D_PARTICLE, rho_b, outlet="circular").to_dict()
    return {**fit, "C_k_correlation": correlation(fit)}


def timing(t0: float, c0: float, load_before) -> dict:
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            "load_before": load_before, "load_after": [round(v, 2) for v in os.getloadavg()],
            "cpus": os.cpu_count(), "numba_threads": os.environ.get("NUMBA_NUM_THREADS")}


def design(out: Path) -> dict:
    import numpy as np

    from hopperfem.geometry import ConicalHopper
    from hopperfem.provenance import provenance
    from hopperfem.validate import BEVERLOO_DEM_OUTLETS, beverloo_measurement, dem_beverloo

    prov = provenance()
    load_before = [round(v, 2) for v in os.getloadavg()]
    t0, c0 = time.perf_counter(), time.process_time()
    outlets = BEVERLOO_DEM_OUTLETS
    result = dem_beverloo(lambda D: ConicalHopper.flat_silo(D, BIN, HEIGHT), outlets, GRAINS,
                          transient=TRANSIENT, window=WINDOW, n_threads=1)
    m = beverloo_measurement(result, 0.12)
    runs = result["runs"]
    rates = [r["rate"] for r in runs]
    rho_b = float(np.mean([r["bulk_density"] for r in runs]))
    fit = {**result["fit"], "C_k_correlation": correlation(result["fit"])}
    n4 = len(FOUR_OUTLETS)
    assert tuple(outlets[:n4]) == FOUR_OUTLETS
    rho4 = float(np.mean([r["bulk_density"] for r in runs[:n4]]))
    four = fit_of(outlets[:n4], rates[:n4], rho4)
    val = json.loads((RESULTS / "validation" / "dem_beverloo_flat_silo.json").read_text())
    vruns = val["details"]["runs"]
    vfit = fit_of([r["outlet"] for r in vruns], [r["rate"] for r in vruns],
                  val["details"]["bulk_density"])
    assert abs(vfit["C"] - val["measured"]) < 1e-9, (vfit["C"], val["measured"])
    record = {
        "provenance": prov, "timing": timing(t0, c0, load_before),
        "design": {"geometry": "ConicalHopper.flat_silo(D, 0.08, 0.07)", "outlets": list(outlets),
                   "n_particles": GRAINS, "particle_diameter": D_PARTICLE, "transient_s": TRANSIENT,
                   "window_s": WINDOW, "seeds": "the outlet's index", "n_threads": 1,
                   "machinery": "hopperfem.validate.dem_beverloo + beverloo_measurement(result, 0.12)"},
        "runs": runs, "fit": fit, "free": result["free"],
        "measurement": {"quantity": m.quantity, "measured": m.measured, "reference": m.reference,
                        "tolerance": m.tolerance, "relative_error": m.relative_error,
                        "conditions": m.conditions, "passed": m.passed},
        "fit_first_four_outlets": four,
        "validation_record_refit": {"file": "benchmarks/results/validation/dem_beverloo_flat_silo.json",
                                    "commit": val["provenance"]["commit"], **vfit},
    }
    write(out, record, design_markdown(record))
    return record


def wide_bin(out: Path, bins, outlets) -> dict:
    from hopperfem.geometry import ConicalHopper
    from hopperfem.provenance import provenance
    from hopperfem.validate import BEVERLOO_DEM_OUTLETS, dem_discharge

    for outlet in outlets:
        if outlet not in BEVERLOO_DEM_OUTLETS:
            raise SystemExit(f"--outlet = {outlet} must be one of the design's outlets {BEVERLOO_DEM_OUTLETS} m")
    base = json.loads((RESULTS / "flat_silo_design.json").read_text())
    prov = provenance()
    load_before = [round(v, 2) for v in os.getloadavg()]
    t0, c0 = time.perf_counter(), time.process_time()
    cases = []
    for outlet in outlets:
        seed = list(BEVERLOO_DEM_OUTLETS).index(outlet)
        (ref,) = [r for r in base["runs"] if abs(r["outlet"] - outlet) < 1e-12]
        cases.append({"bin": BIN, "n_particles": GRAINS, "seed": seed, "from": "flat_silo_design.json", **ref})
        for bin_size in bins:
            n = int(round(GRAINS * (bin_size / BIN) ** 2))
            t1, c1 = time.perf_counter(), time.process_time()
            run = dem_discharge(ConicalHopper.flat_silo(outlet, bin_size, HEIGHT), n, seed,
                                transient=TRANSIENT, window=WINDOW, n_threads=1)
            cases.append({"bin": bin_size, "n_particles": n, "seed": seed, **run,
                          "wall_s": time.perf_counter() - t1, "cpu_s": time.process_time() - c1,
                          "rate_ratio_to_80mm": run["rate"] / ref["rate"],
                          "rate_per_bulk_density_ratio_to_80mm":
                              (run["rate"] / run["bulk_density"]) / (ref["rate"] / ref["bulk_density"])})
            print(f"D {outlet} bin {bin_size}: {run['rate']:.4f} kg/s (80 mm: {ref['rate']:.4f})", flush=True)
    record = {"provenance": prov, "timing": timing(t0, c0, load_before),
              "design": {"outlets": list(outlets), "bins": [BIN, *bins], "transient_s": TRANSIENT,
                         "window_s": WINDOW, "bin_height": HEIGHT, "n_threads": 1,
                         "grains": "5000 x (bin / 80 mm)^2 (fill height kept)",
                         "seed": "the outlet's index in the six-outlet design"},
              "design_record_commit": base["provenance"]["commit"], "cases": cases}
    write(out, record, bin_markdown(record))
    return record


def write(out: Path, record: dict, md: str) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(record, indent=1))
    out.with_suffix(".md").write_text(md)
    print(md)


def _ci(x) -> str:
    return f"[{x[0]:.3f}, {x[1]:.3f}]"


def _machine(t: dict) -> str:
    return (f"{t['wall_s']:.0f} s wall, {t['cpu_s']:.0f} s CPU, 1 thread, nice 5; load average before/after "
            f"{t['load_before']} / {t['load_after']} on {t['cpus']} CPUs (another helper's DEM sweep on the other core)")


def design_markdown(r: dict) -> str:
    from hopperfem.provenance import markdown_line

    f, m, four, v = r["fit"], r["measurement"], r["fit_first_four_outlets"], r["validation_record_refit"]
    lines = ["# Flat-bottomed silo with the cone validation's design", "",
             "`dem_beverloo_flat_silo`'s silo (bin 80 mm × 70 mm, 5000 glass spheres d = 4 mm, seeds = outlet index) "
             "with `dem_beverloo_cone30`'s design: six outlets D = 20…40 mm, the rate over 0.5 s after 0.15 s; "
             "`hopperfem.validate.dem_beverloo` and `beverloo_measurement` (tolerance 0.12, the same conditions). "
             + _machine(r["timing"]) + ".", "",
             "| D [mm] | D/d | W [kg/s] | 1st half | 2nd half | ρ_b [kg/m³] | escaped |",
             "|---|---|---|---|---|---|---|"]
    for run in r["runs"]:
        h0, h1 = run["halves"]
        lines.append(f"| {1e3 * run['outlet']:.0f} | {run['outlet'] / D_PARTICLE:.0f} | {run['rate']:.4f} | "
                     f"{h0:.4f} | {h1:.4f} | {run['bulk_density']:.0f} | {run['escaped']} |")
    free = r["free"]
    free_s = (f"n = {free['exponent']:.2f} {_ci(free['exponent_ci'])}" if "exponent" in free else free.get("error"))
    lines += ["",
              f"Six outlets: C = **{f['C']:.3f}** {_ci(f['C_ci'])}, k = {f['k']:.2f} [{f['k_ci'][0]:.2f}, "
              f"{f['k_ci'][1]:.2f}], C–k correlation {f['C_k_correlation']:.3f} (95 % intervals, ρ_b = "
              f"{f['bulk_density']:.0f} kg/m³); exponent free: {free_s}. Against 0.58: "
              f"{100 * m['relative_error']:.1f} % (tolerance 12 %); conditions: "
              + "; ".join(f"{k}: {v}" for k, v in m["conditions"].items())
              + f". Verdict with the validation's pass conditions: **{'PASS' if m['passed'] else 'FAIL'}**.", "",
              f"The design's first four outlets (D = 20…32 mm, 0.5 s windows): C = {four['C']:.3f} {_ci(four['C_ci'])}, "
              f"k = {four['k']:.2f} [{four['k_ci'][0]:.2f}, {four['k_ci'][1]:.2f}], correlation "
              f"{four['C_k_correlation']:.3f}.", "",
              f"The validation record's four outlets (0.3 s windows, commit {v['commit'][:7]}), re-fitted: "
              f"C = {v['C']:.3f} {_ci(v['C_ci'])}, k = {v['k']:.2f} [{v['k_ci'][0]:.2f}, {v['k_ci'][1]:.2f}], "
              f"correlation {v['C_k_correlation']:.3f}.", "",
              markdown_line(r["provenance"]), ""]
    return "\n".join(lines)


def bin_markdown(r: dict) -> str:
    from hopperfem.provenance import markdown_line

    lines = ["# Flat-bottomed silo: the bin's width at fixed outlets", "",
             "The rate over 0.5 s after 0.15 s, bin height 70 mm, grains scaled with the bin's area (fill height "
             "kept), seed = the outlet's index in the six-outlet design; the 80 mm rows are `flat_silo_design.json`'s "
             f"runs (commit {r['design_record_commit'][:7]}). Wider bins: " + _machine(r["timing"]) + ".", "",
             "| D [mm] | bin [mm] | bin / D | grains | W [kg/s] | 1st half | 2nd half | ρ_b [kg/m³] | bed top [mm] | "
             "escaped | W / W(80 mm) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in r["cases"]:
        ratio = f"{x['rate_ratio_to_80mm']:.3f}" if "rate_ratio_to_80mm" in x else "1"
        lines.append(f"| {1e3 * x['outlet']:.0f} | {1e3 * x['bin']:.0f} | {x['bin'] / x['outlet']:.2f} | "
                     f"{x['n_particles']} | {x['rate']:.4f} | {x['halves'][0]:.4f} | {x['halves'][1]:.4f} | "
                     f"{x['bulk_density']:.0f} | {1e3 * x['bed_top']:.1f} | {x['escaped']} | {ratio} |")
    lines += ["", markdown_line(r["provenance"]), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--wide-bin", type=float, nargs="+", default=None,
                    help="bin diameters [m] of the bin-width experiment")
    ap.add_argument("--outlet", type=float, nargs="+", default=[0.028], help="outlets [m] of the bin-width experiment")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if args.wide_bin is None:
        design(Path(args.out or RESULTS / "flat_silo_design"))
    else:
        for b in args.wide_bin:
            if not b > BIN:
                raise SystemExit(f"--wide-bin = {b} must be > the validation's bin {BIN} m")
        wide_bin(Path(args.out or RESULTS / "flat_silo_bin_width"), args.wide_bin, args.outlet)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

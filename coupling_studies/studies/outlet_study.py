"""Outlet-size study (issue 17): DEM against the continuum over D/d, each case with three models.

Each case is one hopper (the 30° wedge slab or the 30° cone of ``BASE_CASES``, outlet D, bin
``max(bin_ratio D, D + bin_clearance d)``, bin height ``bin_height_factor`` x bin size) run once
in the DEM (cached in the comparison's `coupling_studies.cache.RunCache`, so the main job and the
study share DEM runs) and compared with every model of ``models``
(`coupling_studies.hopper_comparison.compare_models`: the local μ(I), the dilatant μ(I)–Φ(I) and
the nonlocal fluidity, all from the calibration cells, nothing from the DEM hopper). A model that
fails gives a row with its error, never a silent fallback.

`OutletStudy.analyse` writes ``outlet_study.json`` (a list of rows {geometry, D_over_d, model,
W_dem, W_dem_err, W_fem, ratio, velocity_l2, wall_normal_l2, wall_shear_l2, phi_l2, stagnant_iou,
...}), ``outlet_study.md`` (tables, the targets MET/MISSED, the Beverloo fits of FEM and DEM side
by side with the DEM's 95 % intervals) and the figures ``ratio_vs_D.png`` and
``fields_<geometry>.png`` (DEM | each model, for the smallest outlet of each geometry).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import ClassVar

import numpy as np

from coupling_studies.studies.common import as_subset, as_tuple, register

from coupling_studies.studies.outlet_cases import (  # noqa: F401  (the study's case function and names)
    BASE_CASES, CODE_MODULES, MODELS, NONLOCAL_KINK_WIDTH, file_sha, outlet_case, study_geometry)
from coupling_studies.fem_side import NONLOCAL_BASE, FemOptions


@register
@dataclasses.dataclass(frozen=True)
class OutletStudy:
    """DEM vs continuum over the outlet size (module docstring).

    wedge_outlets, cone_outlets : outlet widths / diameters [m] (either may be empty)
    models : subset of `coupling_studies.fem_side.MODELS`
    bin_ratio : bin >= bin_ratio D · wedge_bin_clearance, cone_bin_clearance : bin >= D + this many d
    wedge_bin_height_factor, cone_bin_height_factor : bin height / bin size
    quick : the comparison's quick mode (tiny DEM, coarse mesh, DESIGN.md constants)
    calibration : "rheometer" | "design" ("" = the mode's default); calibration_file : a calibration.json
    nonlocal_A : the nonlocal model's amplitude (None: the calibration's h_stop fit)
    nonlocal_kink_width : the nonlocal models' smoothed yield kink: one value for both, or a table
        {model: width} (models not in it: `coupling_studies.fem_side.NONLOCAL_KINK_WIDTH`)
    nonlocal_rtol : the nonlocal models' outer tolerance
    dem_cache : RunCache root of the DEM runs ("" = $HOPPERFEM_CACHE or results/cache)
    seed : DEM packing seed
    """

    name: ClassVar[str] = "outlet_study"

    wedge_outlets: tuple = (0.02, 0.03, 0.045, 0.06, 0.09)
    cone_outlets: tuple = (0.018, 0.024, 0.030, 0.036)
    models: tuple = MODELS
    bin_ratio: float = 2.5
    wedge_bin_clearance: float = 30.0
    cone_bin_clearance: float = 10.0
    wedge_bin_height_factor: float = 0.4
    cone_bin_height_factor: float = 0.8
    quick: bool = False
    calibration: str = ""
    calibration_file: str = ""
    nonlocal_A: float | None = None
    nonlocal_kink_width: float | dict = NONLOCAL_KINK_WIDTH
    nonlocal_rtol: float = 1e-4
    dem_cache: str = ""
    seed: int = 1

    def __post_init__(self):
        w = as_tuple("wedge_outlets", self.wedge_outlets, float, minimum=0)
        c = as_tuple("cone_outlets", self.cone_outlets, float, minimum=0)
        if not w and not c:
            raise ValueError("outlet_study: wedge_outlets and cone_outlets are both empty")
        if any(not (0 < D < 1) for D in w + c):
            raise ValueError(f"outlet sizes {w + c} must lie in (0, 1) m")
        object.__setattr__(self, "wedge_outlets", w)
        object.__setattr__(self, "cone_outlets", c)
        object.__setattr__(self, "models", as_subset("models", self.models, MODELS))
        for f in ("bin_ratio", "wedge_bin_height_factor", "cone_bin_height_factor", "nonlocal_rtol"):
            if not getattr(self, f) > 0:
                raise ValueError(f"{f} = {getattr(self, f)!r} must be > 0")
        for f in ("wedge_bin_clearance", "cone_bin_clearance"):
            if not getattr(self, f) >= 0:
                raise ValueError(f"{f} = {getattr(self, f)!r} must be >= 0")
        if self.nonlocal_A is not None and not self.nonlocal_A >= 0:
            raise ValueError(f"nonlocal_A = {self.nonlocal_A!r} must be >= 0 or absent (the calibration's fit)")
        widths = (self.nonlocal_kink_width if isinstance(self.nonlocal_kink_width, dict)
                  else {m: self.nonlocal_kink_width for m in NONLOCAL_BASE})
        unknown = sorted(set(widths) - set(NONLOCAL_BASE))
        if unknown:
            raise ValueError(f"nonlocal_kink_width: {unknown} are not nonlocal models ({sorted(NONLOCAL_BASE)})")
        for m, k in widths.items():
            try:
                FemOptions(nonlocal_kink_width=k)  # its range check
            except ValueError as exc:
                raise ValueError(f"nonlocal_kink_width = {k!r} ({m}): {exc}") from None
        object.__setattr__(self, "nonlocal_kink_width", dict(widths))
        if self.calibration not in ("", "rheometer", "design"):
            raise ValueError(f"calibration = {self.calibration!r} must be '', 'rheometer' or 'design'")

    def kink_width_of(self, model: str) -> float:
        """The kink width a case of ``model`` passes (the other models carry the default, unused)."""
        return float(self.nonlocal_kink_width.get(model, NONLOCAL_KINK_WIDTH))

    @property
    def case_function(self):
        return outlet_case

    @property
    def code_modules(self):
        return CODE_MODULES

    def cases(self) -> list[dict]:
        out = []
        for geometry, outlets, clearance, hf in (("wedge", self.wedge_outlets, self.wedge_bin_clearance,
                                                  self.wedge_bin_height_factor),
                                                 ("cone", self.cone_outlets, self.cone_bin_clearance,
                                                  self.cone_bin_height_factor)):
            for k, D in enumerate(outlets):
                for model in self.models:
                    out.append(dict(geometry=geometry, outlet_size=D, model=model, bin_ratio=self.bin_ratio,
                                    bin_clearance=clearance, bin_height_factor=hf, quick=self.quick,
                                    calibration=self.calibration, calibration_file=self.calibration_file,
                                    nonlocal_A=self.nonlocal_A,
                                    nonlocal_kink_width=self.kink_width_of(model),
                                    nonlocal_rtol=self.nonlocal_rtol,
                                    dem_cache=self.dem_cache, keep_fields=(k == 0), seed=self.seed,
                                    calibration_sha=file_sha(self.calibration_file)))
        # the cheap local solves first, the nonlocal ones (tens of outer iterations) last
        return sorted(out, key=lambda p: MODELS.index(p["model"]))

    def analyse(self, sweep, out: Path) -> dict:
        out = Path(out)
        rows, fields, failed, inputs = [], {}, [], {}
        for r in sweep.results:
            p = r.parameters
            if not r.ok:
                failed.append({"geometry": p["geometry"], "outlet_size": p["outlet_size"], "model": p["model"],
                               "error": r.error})
                continue
            rows += r.value["rows"]
            if "fields" in r.value:
                fields.setdefault(p["geometry"], (p["outlet_size"], {}))[1].update(r.value["fields"])
            for model, prov in r.value.get("inputs", {}).items():  # each model's inputs, from its first case
                inputs.setdefault(p["geometry"], {}).setdefault(model, prov)
        for row in rows:
            row.update(targets(row))
        rows.sort(key=lambda q: (q["geometry"], q["D_over_d"], MODELS.index(q["model"])))
        (out / "outlet_study.json").write_text(json.dumps(rows, indent=1, allow_nan=False))
        fits = beverloo_fits(rows)
        figs = []
        if rows:
            plot_ratio(rows, out / "figures" / "ratio_vs_D.png")
            figs.append("figures/ratio_vs_D.png")
        for g, (D, f) in sorted(fields.items()):
            name = f"figures/fields_{g}.png"
            plot_fields(g, D, f, self.models, out / name)
            figs.append(name)
        summary = {"rows": rows, "beverloo": fits, "failed_cases": failed, "figures": figs, "inputs": inputs,
                   "model_summary": model_summary(rows), "target_verdicts": target_verdicts(rows, fits)}
        (out / "outlet_study.md").write_text(markdown(self, summary))
        return {k: v for k, v in summary.items() if k != "rows"}


# ----------------------------------------------------------------------------- analysis

def targets(row: dict) -> dict:
    """MET/MISSED of one row against the issue's targets (`coupling_studies.metrics.TARGETS`)."""
    from coupling_studies.metrics import TARGETS, discharge_limit

    def met(v, lim):
        return None if v is None else bool(v <= lim)

    dis = abs(row["ratio"] - 1) if row.get("ratio") is not None else None
    return {"discharge_limit": discharge_limit(row["D_over_d"]),
            "discharge_met": met(dis, discharge_limit(row["D_over_d"])),
            "velocity_met": met(row.get("velocity_l2"), TARGETS["velocity"]),
            "wall_normal_met": met(row.get("wall_normal_l2"), TARGETS["wall_normal_stress"])}


def model_summary(rows) -> dict:
    """Per model: cases run, solved, targets met, mean |ratio − 1|."""
    out = {}
    for m in MODELS:
        mr = [r for r in rows if r["model"] == m]
        if not mr:
            continue
        ok = [r for r in mr if r.get("error") is None]
        out[m] = {"cases": len(mr), "solved": len(ok),
                  "discharge_met": sum(bool(r["discharge_met"]) for r in ok),
                  "velocity_met": sum(bool(r["velocity_met"]) for r in ok),
                  "wall_normal_met": sum(bool(r["wall_normal_met"]) for r in ok),
                  "mean_abs_discharge_error": (float(np.mean([abs(r["ratio"] - 1) for r in ok if r["ratio"]]))
                                               if any(r["ratio"] for r in ok) else None)}
    return out


def target_verdicts(rows, fits) -> dict:
    """Per model, the issue's targets over every solved row: the worst discharge error at
    D/d >= 10 and below (against 10 % / 15 %), the worst velocity and wall normal L2 (15 %, 20 %),
    and whether the FEM's Beverloo C and k fall inside the DEM's 95 % intervals (per geometry).
    Each verdict is True (MET), False (MISSED) or None (no row to judge)."""
    from coupling_studies.metrics import TARGETS

    def worst(vals, lim):
        vals = [v for v in vals if v is not None]
        return {"worst": max(vals), "limit": lim, "met": bool(max(vals) <= lim)} if vals else \
            {"worst": None, "limit": lim, "met": None}

    out = {}
    edge = TARGETS["discharge_small_below_D_over_d"]
    for m in MODELS:
        ok = [r for r in rows if r["model"] == m and r.get("error") is None and r.get("ratio") is not None]
        if not any(r["model"] == m for r in rows):
            continue
        v = {"rows": len(ok),
             "discharge_large": worst([abs(r["ratio"] - 1) for r in ok if r["D_over_d"] >= edge], TARGETS["discharge"]),
             "discharge_small": worst([abs(r["ratio"] - 1) for r in ok if r["D_over_d"] < edge],
                                      TARGETS["discharge_small"]),
             "velocity": worst([r.get("velocity_l2") for r in ok], TARGETS["velocity"]),
             "wall_normal": worst([r.get("wall_normal_l2") for r in ok], TARGETS["wall_normal_stress"])}
        for e in fits:
            if e["source"] == f"FEM {m}" and "C_in_dem_interval" in e:
                v[f"beverloo_{e['geometry']}"] = {"C_in": e["C_in_dem_interval"], "k_in": e["k_in_dem_interval"],
                                                  "met": bool(e["C_in_dem_interval"] and e["k_in_dem_interval"])}
        out[m] = v
    return out


def beverloo_fits(rows) -> list[dict]:
    """Fixed-exponent Beverloo fits (C, k with 95 % intervals) of the DEM and of each model's FEM
    rates per geometry, all with the same bulk density (the calibration's ρ_s φ_max) so that C
    compares; a geometry with fewer than 3 outlets says so."""
    from coupling_studies.beverloo import fit_beverloo

    out = []
    for g in ("wedge", "cone"):
        gr = [r for r in rows if r["geometry"] == g]
        if not gr:
            continue
        d = gr[0]["outlet_size"] / gr[0]["D_over_d"]
        rho = gr[0].get("bulk_density")
        outlet = "plane" if g == "wedge" else "circular"
        series = {"DEM": {}}
        for r in gr:
            if r.get("W_dem"):
                series["DEM"][r["outlet_size"]] = r["W_dem"]
            if r.get("W_fem"):
                series.setdefault(f"FEM {r['model']}", {})[r["outlet_size"]] = r["W_fem"]
        for name, pts in series.items():
            D = sorted(pts)
            entry = {"geometry": g, "source": name, "n_points": len(D), "outlet_sizes": D,
                     "rates": [pts[x] for x in D]}
            try:
                entry.update(fit_beverloo(D, [pts[x] for x in D], d, rho, outlet=outlet).to_dict())
            except (ValueError, RuntimeError, TypeError) as exc:
                entry["error"] = str(exc)
            out.append(entry)
        dem = next((e for e in out if e["geometry"] == g and e["source"] == "DEM" and "C" in e), None)
        for e in out:
            if e["geometry"] == g and e["source"] != "DEM" and "C" in e and dem is not None:
                e["C_in_dem_interval"] = bool(dem["C_ci"][0] <= e["C"] <= dem["C_ci"][1])
                e["k_in_dem_interval"] = bool(dem["k_ci"][0] <= e["k"] <= dem["k_ci"][1])
    return out


def plot_ratio(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    geoms = [g for g in ("wedge", "cone") if any(r["geometry"] == g for r in rows)]
    fig, axes = plt.subplots(1, len(geoms), figsize=(5.2 * len(geoms), 4), squeeze=False)
    for ax, g in zip(axes[0], geoms):
        for m, mk in zip(MODELS, "osdv"):
            pts = sorted((r["D_over_d"], r["ratio"], (r["W_dem_err"] or 0) / r["W_dem"] * r["ratio"])
                         for r in rows if r["geometry"] == g and r["model"] == m and r.get("ratio"))
            if pts:
                x, y, e = zip(*pts)
                ax.errorbar(x, y, yerr=e, marker=mk, label=m, capsize=3)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.axhspan(0.9, 1.1, color="g", alpha=0.12, label="±10 %")
        ax.set_xlabel("D / d")
        ax.set_ylabel("W_FEM / W_DEM")
        ax.set_title(f"30° {g}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fields(geometry, D, f, models, path: Path) -> None:
    """Speed (top row) and solid fraction (bottom row): DEM | each model, same colour scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation

    path.parent.mkdir(parents=True, exist_ok=True)
    pts, tri = np.asarray(f["points"], float), np.asarray(f["triangles"], int)
    t = Triangulation(pts[:, 0], pts[:, 1], tri)
    cols = ["dem"] + [m for m in models if f"{m}_speed" in f]
    fig, axes = plt.subplots(2, len(cols), figsize=(2.6 * len(cols) + 1, 7), squeeze=False)
    vmax = float(np.nanmax(np.asarray(f["dem_speed"], float)))
    for j, c in enumerate(cols):
        for i, (q, lo, hi, lab) in enumerate((("speed", 0, vmax, "speed [m/s]"), ("solid_fraction", 0.4, 0.62, "φ"))):
            v = np.asarray(f[f"{c}_{q}"], float)
            v = np.where(v < 0, np.nan, v)
            ax = axes[i, j]
            im = ax.tripcolor(t, np.nan_to_num(v, nan=lo), vmin=lo, vmax=hi, shading="gouraud", cmap="viridis")
            ax.set_aspect("equal")
            ax.set_title(f"{c.upper() if c == 'dem' else c}: {lab}", fontsize=9)
            ax.set_xticks([])
            if j == len(cols) - 1:
                fig.colorbar(im, ax=ax, shrink=0.7)
    fig.suptitle(f"30° {geometry}, D = {D * 1e3:.1f} mm: DEM (coarse-grained) | FEM models")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _f(x, nd=3):
    return "—" if x is None else (f"{x:.{nd}f}" if isinstance(x, float) else str(x))


def _mm(flag):
    return "—" if flag is None else ("MET" if flag else "MISSED")


def markdown(study: OutletStudy, summary: dict) -> str:
    from coupling_studies.metrics import TARGETS

    rows = summary["rows"]
    lines = ["# Outlet-size study: DEM vs continuum (issue 17)", "",
             f"Models: {', '.join(study.models)}. Targets (never adjusted): discharge within "
             f"{TARGETS['discharge']:.0%} for D/d >= {TARGETS['discharge_small_below_D_over_d']:g} and "
             f"{TARGETS['discharge_small']:.0%} below, velocity relative L2 <= {TARGETS['velocity']:.0%} over the "
             f"flowing region, wall normal stress relative L2 <= {TARGETS['wall_normal_stress']:.0%} over the hopper "
             "section.", "",
             "| geometry | D/d | bin [mm] | model | W_DEM ± err | W_FEM | ratio | discharge | velocity L2 | wall normal L2 "
             "| wall shear L2 | φ L2 | stagnant IoU | error |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['geometry']} | {r['D_over_d']:.1f} | {r['bin_size'] * 1e3:.0f}{'' if r['bin_meets_rule'] else ' *'} "
            f"| {r['model']} | {_f(r['W_dem'], 4)} ± {_f(r['W_dem_err'], 3)} | {_f(r['W_fem'], 4)} | {_f(r['ratio'])} "
            f"| {_mm(r['discharge_met'])} | {_f(r['velocity_l2'])} {_mm(r['velocity_met'])} "
            f"| {_f(r['wall_normal_l2'])} {_mm(r['wall_normal_met'])} | {_f(r['wall_shear_l2'])} | {_f(r['phi_l2'])} "
            f"| {_f(r['stagnant_iou'])} | {(r.get('error') or '').splitlines()[0][:200] if r.get('error') else ''} |")
    lines += ["", "Rates: kg/(s m) for the wedge slab (per unit depth), kg/s for the cone. * bin narrower than "
              "max(2.5 D, D + 30 d) (the cone: D + 10 d, to keep the 3D DEM affordable).", ""]
    bed = sorted({(r["geometry"], round(r["D_over_d"], 2), r.get("dem_bed_height"), r.get("fem_fill_height"))
                  for r in rows if r.get("dem_bed_height") is not None})
    if bed:
        lines += ["Fill height: FEM top = top of the bin (the geometry); DEM recycled bed surface measured:", "",
                  "| geometry | D/d | DEM bed [mm] | FEM fill [mm] |", "|---|---|---|---|"]
        lines += [f"| {g} | {D:.1f} | {b * 1e3:.1f} | {h * 1e3:.1f} |" for g, D, b, h in bed]
        lines.append("")
    lines += ["## Per model", "", "| model | cases | solved | discharge MET | velocity MET | wall normal MET | "
              "mean abs discharge error |", "|---|---|---|---|---|---|---|"]
    for m, s in summary["model_summary"].items():
        lines.append(f"| {m} | {s['cases']} | {s['solved']} | {s['discharge_met']} | {s['velocity_met']} | "
                     f"{s['wall_normal_met']} | {_f(s['mean_abs_discharge_error'])} |")
    lines += ["", "## Targets per model (issue 17, never adjusted; worst row of each)", "",
              "| model | rows | discharge D/d >= 10 (<= 10 %) | discharge D/d < 10 (<= 15 %) | velocity L2 (<= 15 %) | "
              "wall normal L2 (<= 20 %) | Beverloo C, k in DEM 95 % |", "|---|---|---|---|---|---|---|"]

    def _v(t):
        return "—" if t["worst"] is None else f"{t['worst']:.3f} {_mm(t['met'])}"

    for m, v in summary.get("target_verdicts", {}).items():
        bev = "; ".join(f"{k.split('_', 1)[1]}: C {_mm(b['C_in'])}, k {_mm(b['k_in'])}"
                        for k, b in v.items() if k.startswith("beverloo_")) or "— (no fit)"
        lines.append(f"| {m} | {v['rows']} | {_v(v['discharge_large'])} | {_v(v['discharge_small'])} | "
                     f"{_v(v['velocity'])} | {_v(v['wall_normal'])} | {bev} |")
    lines += ["", "## Beverloo fits (n fixed: 3/2 plane, 5/2 circular; 95 % intervals; same ρ_b for all)", "",
              "| geometry | source | points | C [95 %] | k [95 %] | C in DEM interval | k in DEM interval |",
              "|---|---|---|---|---|---|---|"]
    for e in summary["beverloo"]:
        if "C" in e:
            lines.append(f"| {e['geometry']} | {e['source']} | {e['n_points']} | {e['C']:.3f} [{e['C_ci'][0]:.3f}, "
                         f"{e['C_ci'][1]:.3f}] | {e['k']:.2f} [{e['k_ci'][0]:.2f}, {e['k_ci'][1]:.2f}] | "
                         f"{_mm(e.get('C_in_dem_interval'))} | {_mm(e.get('k_in_dem_interval'))} |")
        else:
            lines.append(f"| {e['geometry']} | {e['source']} | {e['n_points']} | — | — | — | {e.get('error', '')} |")
    if summary["failed_cases"]:
        lines += ["", "## Cases that failed", ""] + [f"- {c['geometry']} D = {c['outlet_size']} m, {c['model']}: {c['error']}"
                                                     for c in summary["failed_cases"]]
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in summary["figures"]] + [""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- recording

def dem_is_cached(params: dict) -> bool:
    """Whether the DEM hopper of one case (`OutletStudy.cases` parameters) is in its RunCache."""
    from coupling_studies.cache import RunCache
    from coupling_studies.dem_side import dem_hopper_parameters
    from coupling_studies.hopper_comparison import ComparisonOptions

    o = ComparisonOptions.for_mode(quick=bool(params["quick"]), seed=int(params["seed"]))
    geom = study_geometry(params["geometry"], params["outlet_size"], params["bin_ratio"], params["bin_clearance"],
                          params["bin_height_factor"], o.dem.diameter)
    cache = RunCache(params["dem_cache"] or None)
    return (cache.entry("dem_hopper", dem_hopper_parameters(geom, o.dem)) / "meta.json").is_file()


def record(config: str, out_dir: str, stem: str, cache_dir: str | None = None, fingerprint: str | None = None) -> dict:
    """Record what the study of ``config`` has finished: the cases found in its case cache (keys of
    the current code, as `hopperfem sweep` computes them), analysed into ``out_dir``; the others
    are listed as not run, with why (DEM hopper not run, or its FEM side not finished). Writes
    ``<stem>.json`` (commit, date, rows, Beverloo fits, cases not run) and ``<stem>.md``. Nothing
    is computed: ``hopperfem sweep <config>`` computes the missing cases. ``fingerprint``: the code
    fingerprint the runs used (default: that of the current sources, `CODE_MODULES`)."""
    import tomllib

    from coupling_studies.studies.common import study_from_dict
    from coupling_studies.sweep import ResultCache, SweepResult, case_key, code_fingerprint, function_name, to_jsonable
    from hopperfem.provenance import markdown_line, provenance

    cfg = tomllib.loads(Path(config).read_text())
    study = study_from_dict({"study": cfg["study"], **cfg.get("parameters", {})})
    version = fingerprint or code_fingerprint(CODE_MODULES)
    cache = ResultCache(cache_dir or cfg.get("cache") or Path(out_dir) / "cache")
    name = function_name(outlet_case)
    found, missing = [], []
    for p in study.cases():
        r = cache.load(case_key(name, to_jsonable(p), version))
        if r is not None:
            found.append(r)
        else:
            missing.append(p)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = study.analyse(SweepResult(tuple(found)), out)
    rows = json.loads((out / "outlet_study.json").read_text())
    prov = provenance()
    d = {"command": f"python -m coupling_studies.studies.outlet_study {config} --record {stem}",
         "reproduce": f"hopperfem sweep {config}", "config": config, "code_fingerprint": version,
         "commit": prov["commit"], "date": prov["date"], "provenance": prov,
         "case_seconds": {f"{r.parameters['geometry']} {r.parameters['outlet_size']} {r.parameters['model']}":
                          r.elapsed_s for r in found},
         "not_run": [{"geometry": p["geometry"], "outlet_size": p["outlet_size"], "model": p["model"],
                      "reason": ("FEM side not finished before the deadline" if dem_is_cached(p) else
                                 "DEM hopper not run (not affordable on the shared 2-core machine before the deadline)")}
                     for p in missing],
         "failed_cases": summary["failed_cases"], "rows": rows, "beverloo": summary["beverloo"],
         "model_summary": summary["model_summary"], "target_verdicts": summary["target_verdicts"]}
    Path(stem).parent.mkdir(parents=True, exist_ok=True)
    Path(stem + ".json").write_text(json.dumps(d, indent=1, allow_nan=False))
    md = (out / "outlet_study.md").read_text()
    head = (f"Recorded at commit {d['commit']}, {d['date']} from the case cache of `{config}` (code fingerprint "
            f"{version}); reproduce with `{d['reproduce']}`. Not run: "
            + ("; ".join(f"{q['geometry']} D = {q['outlet_size'] * 1e3:.0f} mm {q['model']} ({q['reason']})"
                         for q in d["not_run"]) or "none") + ".\n\n" + markdown_line(d["provenance"]) + "\n\n")
    rel = os.path.relpath(os.path.abspath(out / "figures"), os.path.dirname(os.path.abspath(stem)))
    md = md.replace("](figures/", f"]({Path(rel).as_posix()}/")  # the figures, seen from STEM.md
    Path(stem + ".md").write_text(md.replace("\n\n", "\n\n" + head, 1))
    return d


def main(argv=None) -> int:
    """``python -m coupling_studies.studies.outlet_study CONFIG --record STEM [--out DIR]``."""
    import argparse

    ap = argparse.ArgumentParser(description="record the outlet study's cases whose DEM runs are cached")
    ap.add_argument("config")
    ap.add_argument("--record", required=True, metavar="STEM", help="write STEM.json and STEM.md")
    ap.add_argument("--out", default="results/outlet_study", help="report folder")
    ap.add_argument("--cache", default=None, help="case cache (default: the config's)")
    ap.add_argument("--fingerprint", default=None, help="code fingerprint of the runs (default: the current sources')")
    a = ap.parse_args(argv)
    d = record(a.config, a.out, a.record, a.cache, a.fingerprint)
    print(f"{len(d['rows'])} rows, {len(d['not_run'])} cases not run -> {a.record}.json/.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The numbers README.md and the documents quote from recorded results (benchmarks/results/),
asserted against those records at the precision the text gives them.

The validation table itself is checked by tests/test_validate.py; these are the sentences around
it that quote a record (the outlet-size study, the main comparison, the DEM validations' fitted
constants), README's benchmark table (every row's numbers, and the commit and date of each record
it cites), docs/calibration.md's Numbers section (its tables regenerated from the three
calibration records), the DEM benchmark documents and docs/liggghts.md. A re-recorded result that
moves a quoted number fails here until the text is changed, and an edited number fails until the
record says it. Pure JSON and text (milliseconds), and records in git (`git show`); one test
re-analyses two earlier calibration records (seconds).
"""

import datetime
import json
from pathlib import Path

import pytest

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"


def _load(name):
    return json.loads((RESULTS / name).read_text())


def _outlet_readme_bullet(rec):
    """README's outlet-study bullet as the record gives it."""
    ok = [r for r in rec["rows"] if r["error"] is None]
    fits = {(e["geometry"], e["source"]): e for e in rec["beverloo"]}

    def pct(r):
        return _minus(f"{100 * (r['ratio'] - 1):+.1f} %")

    def where(rs):
        return ", ".join(f"{r['geometry']} D/d {_dd(r['D_over_d'])} {r['model']}" for r in rs) or "none"

    def ci(e, k):
        return f"{e[k]:.2f} [{e[k + '_ci'][0]:.2f}, {e[k + '_ci'][1]:.2f}]"

    dil = [r for r in ok if r["model"] == "dilatant"]
    local = [r for r in ok if r["model"] == "local"]
    nld = [r for r in ok if r["model"] == "nonlocal_dilatant"]
    unsolved = [r for r in rec["rows"] if r["error"] is not None]
    vel = [r for r in ok if r["velocity_met"]]
    n_wall = sum(not r["wall_normal_met"] for r in ok)
    dw, dc = fits["wedge", "DEM"], fits["cone", "DEM"]
    inside = [f"{e['source'].replace('FEM ', '')} {e['geometry']} " + " and ".join(
        k for k in ("C", "k") if e.get(f"{k}_in_dem_interval")) for e in rec["beverloo"]
        if e["source"] != "DEM" and (e.get("C_in_dem_interval") or e.get("k_in_dem_interval"))]
    bed = [(r["dem_bed_height"] - r["fem_fill_height"]) / (r["outlet_size"] / r["D_over_d"]) for r in local]
    return ("- outlet-size study (`hopperfem sweep coupling_studies/studies/configs/outlet_study.toml`, issue 17): "
            f"recorded on {rec['date'][:10]} for the 30° wedge at D/d 6.7, 10, 15, 20, 30 and the 30° cone at D/d 6, "
            "8, 10, 12, local, dilatant, nonlocal and nonlocal-on-dilatant laws (`benchmarks/results/outlet_study.md`), "
            "the DEM beds held at "
            f"the FEM fill height ({_range_of(bed, '+.1f')} d): the dilatant law's discharge in its {len(dil)} solved "
            "rows " + ", ".join(f"{pct(r)} ({r['geometry']} D/d {_dd(r['D_over_d'])})" for r in dil)
            + f"; no solution: {', '.join(r['model'] + ' ' + r['geometry'] + ' D/d ' + _dd(r['D_over_d']) for r in unsolved)}; "
            f"the local law {_range_of([100 * (r['ratio'] - 1) for r in local], '+.0f')} %, the nonlocal law (A = "
            f"{_study_nonlocal_inputs()[0]:.3f} from the calibration's h_stop fit) close to it, the nonlocal law on the dilatant law in its {len(nld)} solved rows "
            + ", ".join(f"{pct(r)} ({r['geometry']} D/d {_dd(r['D_over_d'])})" for r in nld)
            + f"; velocity met in {len(vel)} rows ({where(vel)}); wall normal stress missed in "
            f"{n_wall} of {len(ok)} solved rows. Beverloo fits (95 %): DEM wedge C = {ci(dw, 'C')}, k = {ci(dw, 'k')}, "
            f"DEM cone C = {ci(dc, 'C')}, k = {ci(dc, 'k')}; inside the DEM's intervals: "
            f"{'; '.join(inside) if inside else 'no model'} (cost per case and what the numbers say: "
            "[docs/coupling.md](docs/coupling.md#outlet-size-study)).")


def test_outlet_study_numbers_quoted_in_the_readme():
    rec = _load("outlet_study.json")
    assert _flat(_outlet_readme_bullet(rec)) in _flat((ROOT / "README.md").read_text())


# --- docs/coupling.md, "Outlet-size study": its tables regenerated from outlet_study.json at the
# digits the document shows (rates: 2 decimals for the wedge slab [kg/(s m)], 4 for the cone [kg/s];
# the ratio's error is the DEM rate's relative error), and the prose's numbers.


def _mm(flag):
    return "MET" if flag else "MISSED"


def _dd(x):
    return f"{round(x, 1):g}"


def _outlet_row(r, rows):
    """One row; a model without a solution carries no DEM rate: the hopper's other rows give it."""
    f = ".2f" if r["geometry"] == "wedge" else ".4f"
    dem = next((q for q in [r] + rows if q["W_dem"] is not None and q["geometry"] == r["geometry"]
                and q["outlet_size"] == r["outlet_size"]), None)
    head = (f"| {_dd(r['D_over_d'])} ({1e3 * r['bin_size']:.0f} mm) | {r['model']} | "
            + (f"{dem['W_dem']:{f}} ± {dem['W_dem_err']:{f}} |" if dem else "— |"))
    if r["error"] is not None:
        return head + f" no solution ({r['error'].splitlines()[0].split(': ', 1)[-1]}) | — | — | — | — | — |"
    return head + (f" {r['W_fem']:{f}} | {r['ratio']:.3f} ± {r['ratio'] * r['W_dem_err'] / r['W_dem']:.3f} "
                   f"{_mm(r['discharge_met'])} | {r['velocity_l2']:.3f} ({r['velocity_l2_scaled']:.3f}) "
                   f"{_mm(r['velocity_met'])} | {r['wall_normal_l2']:.3f} {_mm(r['wall_normal_met'])} | "
                   f"{r['wall_shear_l2']:.3f} | {r['phi_l2']:.3f} |")


def _outlet_bed_rows(rec):
    seen, rows = set(), []
    for r in rec["rows"]:
        key = (r["geometry"], round(r["D_over_d"], 1))
        if r.get("dem_bed_height") is None or key in seen:
            continue
        seen.add(key)
        d = r["outlet_size"] / r["D_over_d"]
        rows.append(f"| {r['geometry']} | {_dd(r['D_over_d'])} | {r['n_particles']} | {1e3 * r['dem_bed_height']:.1f} | "
                    f"{1e3 * r['fem_fill_height']:.1f} | {(r['dem_bed_height'] - r['fem_fill_height']) / d:+.1f} |")
    return rows


def _outlet_fit_rows(rec):
    rows = []
    for e in rec["beverloo"]:
        pts = f"{e['n_points']} ({', '.join(_dd(D / 0.003) for D in e['outlet_sizes'])})"  # d = 3 mm
        if "C" not in e:
            rows.append(f"| {e['geometry']} | {e['source']} | {pts} | — | — | — | — |")
            continue
        inside = "— | —" if e["source"] == "DEM" else f"{_mm(e['C_in_dem_interval'])} | {_mm(e['k_in_dem_interval'])}"
        rows.append(f"| {e['geometry']} | {e['source']} | {pts} | {e['C']:.3f} [{e['C_ci'][0]:.3f}, {e['C_ci'][1]:.3f}] | "
                    f"{e['k']:.2f} [{e['k_ci'][0]:.2f}, {e['k_ci'][1]:.2f}] | {inside} |")
    return rows


def test_outlet_study_tables_of_docs_coupling_are_the_record():
    rec = _load("outlet_study.json")
    text = _doc("coupling.md")
    for g in ("wedge", "cone"):
        assert _table(text, f"| {g} D/d (bin) | model |") == [_outlet_row(r, rec["rows"]) for r in rec["rows"]
                                                              if r["geometry"] == g]
    assert _table(text, "| geometry | D/d | grains | DEM bed surface [mm] |") == _outlet_bed_rows(rec)
    assert _table(text, "| geometry | source | points (D/d) |") == _outlet_fit_rows(rec)
    assert not rec["not_run"] and not rec["failed_cases"]


def _wall_friction_sentence(wall, rec):
    """The study section's account of the wall friction its DEM hoppers mobilise, from
    wall_friction_diagnostic.json (``wall``) and the study record ``rec`` it was made on."""
    assert wall["study_commit"] == rec["commit"] and wall["model"] == "dilatant"
    rows = [r for r in wall["rows"] if r["hopper"].startswith("study ")]
    by = {(r["geometry"], round(r["D_over_d"], 1)): r for r in rec["rows"] if r["model"] == "dilatant"}
    for r in rows:  # the prediction's solve is the record's row
        g, D = r["hopper"].split()[1], round(r["D_over_d"], 1)
        if "cell" in r:
            assert r["cell"]["W_fem"] == pytest.approx(by[g, D]["W_fem"], rel=1e-9)
            assert r["cell"]["wall_normal_l2"] == pytest.approx(by[g, D]["wall_normal_l2"], rel=1e-9)
    both = [r for r in rows if "cell" in r and "hopper_mobilised" in r]
    stopped = [r for r in rows if "cell" in r and "hopper_mobilised" not in r]
    assert all(r["hopper_mobilised"]["wall_normal_l2"] < r["cell"]["wall_normal_l2"] for r in both)  # "falls"
    assert all(r["hopper_mobilised"]["wall_shear_l2"] > r["cell"]["wall_shear_l2"] for r in both)  # "rises"

    def nm(r):
        return f"{r['hopper'].split()[1]} D/d {_dd(r['D_over_d'])}"

    mus = [r["mu_w_hopper"] for r in rows]
    return (f". The wall friction: the DEM hopper walls mobilise τ_w/σ_n = {_range_of(mus, '.3f')} where the FEM's "
            f"wall slides at the wall cell's μ_w = {rows[0]['mu_w_cell']:.3f}. Solved again with the mobilised value as "
            "μ_w (`benchmarks/results/wall_friction_diagnostic.md`, `benchmarks/wall_friction_diagnostic.py`; a "
            "diagnostic: the number comes from the hopper itself), the dilatant law's wall normal misfit falls in every "
            "hopper where both solves reach the law ("
            + ", ".join(f"{nm(r)} {r['cell']['wall_normal_l2']:.3f} → {r['hopper_mobilised']['wall_normal_l2']:.3f}"
                        for r in both)
            + ") and its wall shear misfit rises ("
            + ", ".join(f"{r['cell']['wall_shear_l2']:.3f} → {r['hopper_mobilised']['wall_shear_l2']:.3f}" for r in both)
            + "); with the lower μ_w the dilatancy path stops short of the law in "
            + ", ".join(nm(r) for r in stopped) + ". " + _wall_contacts_sentence(_load("wall_contacts.json"), rec))


def _wall_contacts_sentence(contacts, rec):
    """The study section's account of the DEM hoppers' wall contacts (wall_contacts.json)."""
    assert contacts["study_commit"] == rec["commit"]
    rows = [r for r in contacts["rows"] if r["hopper"].startswith("study ")]
    for g in ("wedge", "cone"):  # "rising with the rate": with D/d in each geometry
        mine = sorted((r for r in rows if r["hopper"].split()[1] == g), key=lambda r: r["D_over_d"])
        assert [r["sliding_load"] for r in mine] == sorted(r["sliding_load"] for r in mine), g
        assert [r["upward"] for r in mine] == sorted(r["upward"] for r in mine), g
    return (f"Split over the DEM's wall contacts (`benchmarks/results/wall_contacts.md`, "
            f"`benchmarks/wall_contacts.py`): {_range_of([100 * r['sliding_load'] for r in rows], '.0f')} % of the wall "
            "load sits on contacts at the Coulomb limit, rising with D/d in each geometry as the mobilised ratio does, "
            f"and the whole tangential force is Σ|F_t|/ΣF_n = {_range_of([r['magnitude'] for r in rows], '.3f')}, part of "
            "it sideways, where the wall cell's layer slides as a plug down its tilted wall (docs/calibration.md), its "
            f"μ_w close to the particle–wall friction {rows[0]['particle_wall_friction']:g}.")


def _study_nonlocal_inputs():
    """(A, A_err, {model: kink width}) of the outlet study's nonlocal models: its config gives no A,
    so the comparison takes the recorded calibration's h_stop fit, and the config's kink widths."""
    import tomllib

    cfg = tomllib.loads((ROOT / "coupling_studies" / "studies" / "configs" / "outlet_study.toml").read_text())["parameters"]
    assert "nonlocal_A" not in cfg and cfg["calibration_file"] == "benchmarks/results/calibration.json"
    fit = _load("calibration.json")["nonlocal_A"]
    return fit["A"], fit["A_err"], cfg["nonlocal_kink_width"]


def _outlet_study_section(rec, top, wall):
    """docs/coupling.md's "Recorded study" section as the record ``rec`` gives it, with the load
    on its wedges' bed tops (``top``, outlet_bed_stress.json) and the wall friction its DEM
    hoppers mobilise (``wall``, wall_friction_diagnostic.json): its lines (tables and paragraphs; the run's own
    facts that are in no field of the record are checked by
    test_outlet_study_section_of_docs_coupling_is_the_record)."""
    from coupling_studies.dem_side import DEM_SETUP_VERSION
    from dem.simulation import _HOLD_BED_FRACTION, _HOLD_SPEEDUP

    rows = rec["rows"]
    by = {(r["geometry"], round(r["D_over_d"], 1), r["model"]): r for r in rows}
    fits = {(e["geometry"], e["source"]): e for e in rec["beverloo"]}
    ok = [r for r in rows if r["error"] is None]
    order = ("local", "dilatant", "nonlocal", "nonlocal_dilatant")

    def key(r):
        return r["geometry"], round(r["D_over_d"], 1), r["model"]

    def pct(r):
        return _minus(f"{100 * (r['ratio'] - 1):+.1f} %")

    def name(r, model=True):
        return f"{r['geometry']} D/d {_dd(r['D_over_d'])}" + (f" {r['model']}" if model else "")

    def ci(e, k, f):
        return f"{e[k]:{f}} [{e[k + '_ci'][0]:{f}}, {e[k + '_ci'][1]:{f}}]"

    def side(e, dem):
        lo, hi = dem["k_ci"]
        return "inside" if lo <= e["k"] <= hi else ("above" if e["k"] > hi else "below")

    rho_b = _HOLD_BED_FRACTION * 2500.0  # the held recycling's bed density (particle density 2500 kg/m^3)

    def weight(r):
        return rho_b * 9.81 * r["bin_height"]

    hop, seen = [], set()
    for r in rows:
        k = (r["geometry"], round(r["D_over_d"], 1))
        if "n_particles" in r and k not in seen:
            seen.add(k)
            hop.append((k, r["n_particles"], r["dem_seconds"]))

    def hl(g):
        return ", ".join(f"D/d {_dd(k[1])} {n} grains {t:.0f} s" for k, n, t in hop if k[0] == g)

    local, dil, nl, nld = ([r for r in ok if r["model"] == m] for m in order)
    both = [(r, by[key(r)[:2] + ("dilatant",)]) for r in sorted(nld, key=key)
            if by[key(r)[:2] + ("dilatant",)]["error"] is None]  # nonlocal_dilatant and dilatant rows
    unsolved = sorted((r for r in rows if r["error"] is not None), key=key)
    small = {("wedge", 6.7), ("cone", 6.0), ("cone", 8.0)}  # the smallest outlets (within 15 %)
    dil_small = [r for r in dil if (r["geometry"], round(r["D_over_d"], 1)) in small]
    dil_large = [r for r in dil if (r["geometry"], round(r["D_over_d"], 1)) not in small]
    vel_met = sorted((r for r in ok if r["velocity_met"]), key=key)
    wn_miss = sorted((r for r in ok if not r["wall_normal_met"]), key=key)
    offs = [(r["dem_bed_height"] - r["fem_fill_height"]) / (r["outlet_size"] / r["D_over_d"]) for r in local]
    waited = [r for r in local if r.get("dem_waiting") and r["dem_waiting"]["max"] > 0]
    dw, dc = fits["wedge", "DEM"], fits["cone", "DEM"]
    dilw, dilc = fits["wedge", "FEM dilatant"], fits["cone", "FEM dilatant"]
    locw, locc = fits["wedge", "FEM local"], fits["cone", "FEM local"]
    wedge_big = max((r for r in local if r["geometry"] == "wedge"), key=lambda r: r["D_over_d"])
    gaps = [100 * (by[key(r)[:2] + ("local",)]["ratio"] - r["ratio"]) for r in nl]
    A, A_err, kink = _study_nonlocal_inputs()
    out = [
        "### Recorded study (`benchmarks/results/outlet_study.json`, `.md`, figures in `outlet_study/figures/`)", "",
        f"Run on {rec['date'][:10]} in a clean clone of {rec['commit'][:7]} on the 2026-12-18 machine (AMD EPYC, 2 "
        "cores), `hopperfem sweep` of the config with one worker (its nine nonlocal_dilatant cases with two), one "
        "numba thread a worker, case-cache "
        f"fingerprint {rec['code_fingerprint']} for every case; the calibration.json of c709228 (μs = 0.388, μ2 = "
        "0.986, I0 = 0.838, φ_max = 0.5895, μ_w = 0.278). Every DEM hopper ran with the held recycling (its bed held "
        f"at the FEM fill height, DEM set-up version {DEM_SETUP_VERSION}). DEM hoppers (grains in the domain, the record's DEM wall "
        f"time): wedge {hl('wedge')}; cone {hl('cone')}.", "",
        "| wedge D/d (bin) | model | W_DEM ± err [kg/(s m)] | W_FEM | ratio ± DEM error | velocity L2 (scaled to W_DEM) "
        "| wall normal L2 | wall shear L2 | φ L2 |", "|---|---|---|---|---|---|---|---|---|",
        *[_outlet_row(r, rows) for r in rows if r["geometry"] == "wedge"], "",
        "| cone D/d (bin) | model | W_DEM ± err [kg/s] | W_FEM | ratio ± DEM error | velocity L2 (scaled to W_DEM) "
        "| wall normal L2 | wall shear L2 | φ L2 |", "|---|---|---|---|---|---|---|---|---|",
        *[_outlet_row(r, rows) for r in rows if r["geometry"] == "cone"], "",
        "No solution: " + "; ".join(f"{name(r)} ({r['error'].splitlines()[0].split(': ', 1)[-1].split(' (')[0]})"
                                    for r in unsolved)
        + f". The nonlocal laws take A = {A:.3f} ± {A_err:.3f} from the calibration's h_stop fit; the nonlocal law "
        f"smooths the yield kink of I_loc over {kink['nonlocal']:g} (docs/fluidity.md), the nonlocal law on the "
        f"dilatant law keeps the exact kink ({kink['nonlocal_dilatant']:g}, the config's `nonlocal_kink_width`).", "",
        "**Bed height.** The FEM's fill is the top of the bin (the geometry); the DEM's bed surface (where the central "
        "bin's solid fraction falls to half the bed's), measured in every hopper:", "",
        "| geometry | D/d | grains | DEM bed surface [mm] | FEM fill [mm] | DEM − FEM [d] |", "|---|---|---|---|---|---|",
        *_outlet_bed_rows(rec), "",
        f"The DEM bed is within {_range_of(offs, '+.1f')} d of the FEM fill in every hopper; grains waited at the fill "
        "height in " + (", ".join(f"{name(r, False)} (at most {r['dem_waiting']['max']})" for r in waited) or "none")
        + ", the other hoppers' poured count being what their flowing bed holds up to the fill.", "",
        "**Beverloo fits** (n fixed: 3/2 plane, 5/2 circular; the same ρ_b = ρ_s φ_max = 1474 kg/m³ for all; 95 % "
        "intervals from the fit's residuals, Student's t with points − 2 degrees of freedom; the DEM rates' own errors "
        "do not enter):", "",
        "| geometry | source | points (D/d) | C [95 %] | k [95 %] | C in DEM's | k in DEM's |", "|---|---|---|---|---|---|---|",
        *_outlet_fit_rows(rec), "",
        "**Targets** (issue 17, never adjusted), with the best model, the dilatant law: discharge within 10 % at D/d ≥ "
        "10 — " + ", ".join(f"{name(r, False)} {pct(r)} {_mm(r['discharge_met'])}" for r in sorted(dil_large, key=key))
        + "; within 15 % at the smallest outlets — "
        + ", ".join(f"{name(r, False)} {pct(r)} {_mm(r['discharge_met'])}" for r in sorted(dil_small, key=key))
        + "; not met where it has no solution (" + ", ".join(name(r, False) for r in unsolved if r["model"] == "dilatant")
        + "). The local law: " + ", ".join(f"{name(r, False)} {pct(r)}" for r in sorted(local, key=key))
        + f"; the nonlocal law (A = {A:.3f}) within {_range_of(gaps, '.1f')} points below the local law's ratio; the "
        f"nonlocal law on the dilatant law (A = {A:.3f}) "
        + ", ".join(f"{name(r, False)} {pct(r)} {_mm(r['discharge_met'])}" for r in sorted(nld, key=key))
        + ". Velocity "
        f"relative L2 ≤ 15 % — MET in {len(vel_met)} rows (" + (", ".join(name(r) for r in vel_met) or "none")
        + f"). Wall normal stress ≤ 20 % — missed in {len(wn_miss)} of {len(ok)} solved rows ("
        + ", ".join(f"{name(r)} {r['wall_normal_l2']:.3f}" for r in wn_miss) + "). Beverloo C and k inside the "
        f"DEM's 95 % intervals — wedge: dilatant C {_mm(dilw['C_in_dem_interval'])}, k {_mm(dilw['k_in_dem_interval'])}, "
        f"local C {_mm(locw['C_in_dem_interval'])}, k {_mm(locw['k_in_dem_interval'])}, nonlocal_dilatant C "
        f"{_mm(fits['wedge', 'FEM nonlocal_dilatant']['C_in_dem_interval'])}, k "
        f"{_mm(fits['wedge', 'FEM nonlocal_dilatant']['k_in_dem_interval'])} "
        f"({fits['wedge', 'FEM nonlocal_dilatant']['n_points']} points); cone: dilatant C "
        f"{_mm(dilc['C_in_dem_interval'])}, k {_mm(dilc['k_in_dem_interval'])}, local C {_mm(locc['C_in_dem_interval'])}, "
        f"k {_mm(locc['k_in_dem_interval'])} (DEM wedge C {ci(dw, 'C', '.3f')}, k {ci(dw, 'k', '.2f')}; DEM cone C "
        f"{ci(dc, 'C', '.3f')}, k {ci(dc, 'k', '.2f')}).", "",
        "**Where the continuum holds, and what the numbers point to.** (1) The dilatant law, from the calibration cells "
        f"alone, predicts the rate within {100 * max(abs(r['ratio'] - 1) for r in dil):.1f} % in every row it solves. The "
        f"local law, incompressible at the bulk φ_max = 0.59, over-predicts by "
        f"{_range_of([100 * (r['ratio'] - 1) for r in local], '.0f')} %, the excess falling with D/d in each geometry; "
        "the DEM has dilated just above the outlet to φ "
        + ", ".join(f"{r['dem_solid_fraction_above_outlet']:.2f}" for r in sorted(local, key=key)) + " ("
        + ", ".join(name(r, False) for r in sorted(local, key=key)) + "). (2) The nonlocal law keeps the local law's "
        "constant density and its rates stay close to the local law's: what the local law misses at these outlets is "
        "the dilation. On the dilatant law the fluidity changes the ratio by "
        + _range_of([100 * (a["ratio"] - b["ratio"]) for a, b in both], "+.1f")
        + " points where both solve (ratio and velocity L2, nonlocal_dilatant against dilatant: "
        + ", ".join(f"{name(a, False)} {a['ratio']:.3f} against {b['ratio']:.3f}, {a['velocity_l2']:.3f} against "
                    f"{b['velocity_l2']:.3f}" for a, b in both)
        + "); its outer iteration fails at "
        + ", ".join(name(r, False) for r in unsolved if r["model"] == "nonlocal_dilatant"
                    and "nonlocal fluidity" in r["error"])
        + f". (3) The grain-scale offset k: the local law's k is {locw['k']:.2f} on the wedge and "
        f"{locc['k']:.2f} on the cone against the DEM's {dw['k']:.2f} and {dc['k']:.2f}: the continuum without "
        f"dilation has almost no outlet-edge loss; the dilatant law's k is {dilw['k']:.2f} on the wedge ({side(dilw, dw)} "
        f"the DEM's interval) and {dilc['k']:.2f} on the cone ({side(dilc, dc)} it): the dilation supplies an edge loss "
        "of the DEM's size. (4) The bed top: with the bed held at the fill height the dilatant law's velocity misfit is "
        f"{_range_of([r['velocity_l2'] for r in dil], '.3f')} over its solved rows, its wall normal misfit "
        f"{_range_of([r['wall_normal_l2'] for r in dil], '.3f')}"
        + ". The local law's wall normal misfit grows with the wedge's rate, and so does a load on the DEM bed's top "
        f"that the traction-free FEM top does not have: the held recycling drops its grains at {_HOLD_SPEEDUP:g} times "
        f"the speed u_b at which a bed of φ {_HOLD_BED_FRACTION:g} carries the rate, and stopping them loads the top by "
        f"about ({_HOLD_SPEEDUP:g} − 1) ρ_b u_b². Measured (`benchmarks/results/outlet_bed_stress.md`, "
        "`benchmarks/bed_top_stress.py`: the coarse-grained σ_zz two diameters below the bed surface on the centre "
        "line, minus the weight above it), against that estimate and the local law's wall normal misfit: "
        + ", ".join(f"D/d {_dd(t['D_over_d'])} {t['top_load']:.0f} Pa ({t['estimate']:.0f}; {t['wall_normal_l2_local']:.3f})"
                    for t in top["rows"])
        + f", where the bin section weighs ρ_b g H_bin = {weight(wedge_big):.0f} Pa at D/d "
        f"{_dd(wedge_big['D_over_d'])}. A feed that enters at the bed's own density and speed would not load it"
        + _wall_friction_sentence(wall, rec) + f" (5) The φ fields differ by {_range_of([r['phi_l2'] for r in ok], '.2f')} for every model: the DEM's φ is "
        "lower along the walls and near the free surface (`fields_cone.png`), which neither law produces. (6) Cost: a "
        "case's cost is mostly the DEM hopper and the coarse-graining of its snapshots onto the FEM vertices.", ""]
    return out


def test_outlet_study_section_of_docs_coupling_is_the_record():
    """docs/coupling.md, "Recorded study": every table and paragraph is what the record gives
    (`_outlet_study_section`), and the facts the prose states beyond
    the record's fields hold: the trends it names ("falling with D/d"), the DEM set-up, every case
    run."""
    rec = _load("outlet_study.json")
    flat = _flat(_doc("coupling.md"))
    top = _load("outlet_bed_stress.json")
    assert top["study_commit"] == rec["commit"]
    wedges = sorted(r["D_over_d"] for r in rec["rows"] if r["geometry"] == "wedge" and r["model"] == "local")
    assert [t["D_over_d"] for t in top["rows"]] == wedges
    loads = [t["top_load"] for t in top["rows"]]
    assert loads == sorted(loads)  # "grows with the wedge's rate, and so does a load on the DEM bed's top"
    from dem.simulation import _HOLD_BED_FRACTION, _HOLD_SPEEDUP
    for t, r in zip(top["rows"], sorted((r for r in rec["rows"] if r["geometry"] == "wedge" and r["model"] == "local"),
                                        key=lambda q: q["D_over_d"])):  # the estimate, from the record's rate
        u_b = r["W_dem"] / (_HOLD_BED_FRACTION * 2500.0 * r["bin_size"])
        assert t["estimate"] == pytest.approx((_HOLD_SPEEDUP - 1) * _HOLD_BED_FRACTION * 2500.0 * u_b**2, rel=1e-12)
    blocks = [b for b in "\n".join(_outlet_study_section(rec, top, _load("wall_friction_diagnostic.json"))).split("\n\n")
              if b.strip()]
    missing = [b[:100] for b in blocks if _flat(b) not in flat]
    assert not missing, missing
    assert rec["date"].startswith("2026-12-18") and not rec["not_run"] and not rec["failed_cases"]
    by = {(r["geometry"], round(r["D_over_d"], 1), r["model"]): r for r in rec["rows"]}
    for g, Ds in (("wedge", (6.7, 10.0, 15.0, 20.0, 30.0)), ("cone", (6.0, 8.0, 10.0, 12.0))):
        local = [by[g, D, "local"]["ratio"] for D in Ds]
        assert local == sorted(local, reverse=True), g  # "the excess falling with D/d"
    assert all(r.get("dem_waiting") is not None for r in rec["rows"] if r["W_dem"] is not None)  # the held recycling
    wall = [by["wedge", D, "local"]["wall_normal_l2"] for D in (6.7, 10.0, 15.0, 20.0, 30.0)]
    assert wall == sorted(wall)  # "the local law's wall normal misfit grows with the wedge's rate"
    assert all(e["source"] == "DEM" or "C_in_dem_interval" in e for e in rec["beverloo"] if "C" in e)


def test_main_comparison_numbers_quoted_in_the_docs():
    """README: on the default wedge (the dilatant law) the discharge target is met (13.34 against
    12.52 ± 0.13 kg/(s m), +7 %), the velocity target met (0.122), the wall normal stress target
    missed (0.260); the DEM bed at the fill height (+0.4 d)."""
    rec = _load("compare_wedge30.json")
    assert rec["model"] == "dilatant" and "fallback" not in rec
    d, b = rec["discharge"], rec["metrics"]["bed"]
    targets = {t["name"].split()[0]: t for t in rec["targets"]}
    verdict = {k: "met" if t["met"] else "missed" for k, t in targets.items()}
    _assert_says(_flat((ROOT / "README.md").read_text()), [
        f"discharge-rate target is {verdict['discharge']} ({d['fem']:.2f} against the DEM's {d['dem']:.2f} ± "
        f"{d['dem_error']:.2f} kg/(s m), {100 * d['fem_vs_dem']:+.0f} %), the velocity target is {verdict['velocity']} "
        f"({targets['velocity']['value']:.3f}) and the wall normal stress target is {verdict['wall']} "
        f"({targets['wall']['value']:.3f}), the DEM bed {b['difference_over_d']:+.1f} d from the fill height"],
        "README.md", "compare_wedge30.json does")



def test_results_section_of_docs_coupling_is_the_record():
    """docs/coupling.md, "Results" (the wedge30 table, the run and its inputs, what the numbers
    point to) and "Models" (the record and the local law's earlier record in git) quote
    compare_wedge30.json at the digits shown."""
    rec = _load("compare_wedge30.json")
    m, p, t = rec["metrics"], rec["parameters"], rec["timings"]
    d, w, o, b = m["discharge"], m["wall"], m["outlet"], m["bed"]
    targets = {x["name"].split()[0]: x for x in rec["targets"]}
    v = {k: "MET" if t["met"] else "MISSED" for k, t in targets.items()}
    text = _doc("coupling.md")
    rows = _table(text, "| quantity | value | target |")
    assert rows == [
        f"| discharge DEM / FEM [kg/(s m)] | {d['dem']:.2f} ± {d['dem_error']:.2f} / {d['fem']:.2f} | |",
        f"| \\|W_FEM − W_DEM\\| / W_DEM | {abs(d['fem_vs_dem']):.3f} {'MET' if targets['discharge']['met'] else 'MISSED'} "
        f"| ≤ {targets['discharge']['limit']:.2f} (D/d = 6.7 < 10) |",
        f"| velocity relative L2, flowing region | {m['velocity']['velocity_relative_l2_flowing']:.3f} {v['velocity']} "
        f"({m['velocity']['velocity_relative_l2_flowing_fem_scaled_to_dem_rate']:.3f} with the FEM field scaled to the "
        f"DEM rate) | ≤ {targets['velocity']['limit']:.2f} |",
        f"| wall normal stress relative L2, hopper section | {w['normal_relative_l2_hopper']:.3f} {v['wall']} (FEM mean "
        f"{-100 * w['normal_mean_difference_hopper']:.0f} % below the DEM's) | ≤ {targets['wall']['limit']:.2f} |",
        f"| wall shear / pressure relative L2 | {w['shear_relative_l2_hopper']:.2f} / "
        f"{m['pressure_relative_l2_interior']:.2f} | |",
        f"| solid fraction relative L2, flowing region | {m['solid_fraction_relative_l2_flowing']:.3f} | |",
        f"| solid fraction just above the outlet, DEM / FEM | {o['dem_solid_fraction_above_outlet']:.3f} / "
        f"{o['fem_solid_fraction_above_outlet']:.3f} | |",
        f"| mean u_z just above the outlet, DEM / FEM [m/s] | {o['dem_mean_u_z_above_outlet']:.3f} / "
        f"{o['fem_mean_u_z_above_outlet']:.3f} | |".replace("-", "−"),
        f"| DEM bed surface / FEM fill height [mm] | {1e3 * b['dem_surface_height']:.1f} / {1e3 * b['fem_fill_height']:.1f} "
        f"({b['difference_over_d']:+.1f} d) | |",
        f"| τ_w/σ_n at the DEM hopper wall (diagnostic, not an input) | {w['dem_hopper_wall_friction']:.3f} (wall cell: "
        f"{w['fem_wall_friction']:.3f}) | |"]
    assert targets["discharge"]["met"] and targets["velocity"]["met"] and not targets["wall"]["met"]
    assert b["dem_waiting"]["max"] == 0
    flat = _flat(text)
    dem, info, c = p["dem_run"], p["dem_run"]["info"], p["continuum"]
    geo, diam = p["case"]["geometry"], p["options"]["dem"]["diameter"]
    opt, cal = p["options"]["dem"], rec["calibration"]
    minutes, seconds = divmod(round(rec["provenance"]["wall_time_s"]), 60)
    claims = [
        f"fresh clone and fresh venv of {rec['provenance']['commit'][:7]}, {rec['provenance']['date'][:10]}: "
        f"{dem['n_particles']} grains d = {1e3 * diam:.0f} mm, slab depth {geo['depth'] / diam:.0f} d, outlet at "
        f"−{-info['outlet_z'] / diam:.0f} d, {opt['settle_time']:g} s settling, {opt['transient_time']:g} s transient, "
        f"{opt['window_time']:g} s window with {opt['n_snapshots']} snapshots",
        f"μ_s {c['mu_I']['mu_s']:.3f} ± {c['mu_I']['mu_s_err']:.3f}, μ_2 {c['mu_I']['mu_2']:.3f}, I_0 "
        f"{c['mu_I']['I_0']:.3f}, Φ(I) φ_max {c['phi_max']:.4f}, I_φ {c['I_phi']:.2f}, μ_w {cal['wall_friction']:.3f} ± "
        f"{cal['wall_friction_err']:.3f} of the wall cell",
        f"Wall time {minutes} min {seconds} s in all",
        f"the run itself {t['total']:.0f} s: DEM {t['DEM hopper']:.0f} s, averaging {t['averaging']:.0f} s, FEM "
        f"{t['FEM']:.0f} s)",
        f"(φ {o['fem_solid_fraction_above_outlet']:.3f} just above it against the DEM's "
        f"{o['dem_solid_fraction_above_outlet']:.3f}",
        f"its outlet velocity matches the DEM's to "
        f"{100 * (o['fem_mean_u_z_above_outlet'] / o['dem_mean_u_z_above_outlet'] - 1):.1f} %",
        f"(scaled to the DEM rate the difference is "
        f"{m['velocity']['velocity_relative_l2_flowing_fem_scaled_to_dem_rate']:.3f})",
        f"the FEM wall pressure is {-100 * w['normal_mean_difference_hopper']:.0f} % below the DEM's on average",
        f"at the wall cell's μ_w = {w['fem_wall_friction']:.3f} where the DEM hopper wall mobilises "
        f"{w['dem_hopper_wall_friction']:.3f}",
        f"The solid fraction differs by {m['solid_fraction_relative_l2_flowing']:.2f} over the flowing region",
        f"The DEM bed stands at the FEM's fill height ({b['difference_over_d']:+.1f} d; no grain waited",
        f"The record (`benchmarks/results/compare_wedge30.json`, {rec['provenance']['commit'][:7]}): W_FEM = "
        f"{d['fem']:.2f} against the DEM's {d['dem']:.2f} ± {d['dem_error']:.2f} kg/(s m) (+{100 * d['fem_vs_dem']:.1f} %, "
        f"{v['discharge']}), velocity relative L2 {m['velocity']['velocity_relative_l2_flowing']:.3f} ({v['velocity']}), "
        f"wall normal {w['normal_relative_l2_hopper']:.3f} ({v['wall']})",
    ]
    wall = _load("wall_friction_diagnostic.json")
    main = wall["rows"][0]
    assert main["hopper"] == "main job wedge30" and wall["main_job_commit"] == rec["provenance"]["commit"]
    assert main["cell"]["W_fem"] == d["fem"] and main["cell"]["wall_normal_l2"] == w["normal_relative_l2_hopper"]
    assert main["mu_w_hopper"] == w["dem_hopper_wall_friction"] and main["mu_w_cell"] == w["fem_wall_friction"]
    h = main["hopper_mobilised"]
    pct = _minus(f"{100 * (h['ratio'] - 1):+.1f}")
    from dem.simulation import _HOLD_BED_FRACTION, _HOLD_SPEEDUP
    rho_b = _HOLD_BED_FRACTION * opt["particle_density"]
    u_b = d["dem"] / (rho_b * geo["bin_width"])
    claims.append(f"The held recycling's load on this bed top, about ({_HOLD_SPEEDUP:g} − 1) ρ_b u_b² ≈ "
                  f"{(_HOLD_SPEEDUP - 1) * rho_b * u_b**2:.0f} Pa, is "
                  f"{100 * (_HOLD_SPEEDUP - 1) * u_b**2 / (9.81 * geo['bin_height']):.0f} % of the bin section's weight")
    cont = _load("wall_contacts.json")["rows"][0]
    assert cont["hopper"] == "main job wedge30"
    levels = [lv["mu_w"] for lv in _load("calibration.json")["wall_cell"]["levels"]]
    claims.append(f"plug, its μ_w ({min(levels):.3f}–{max(levels):.3f}) close to the particle–wall friction "
                  f"{cont['particle_wall_friction']:g}")
    claims.append(
        f"Its wall contacts (`benchmarks/results/wall_contacts.md`): {100 * cont['sliding_load']:.0f} % of the hopper "
        f"wall's normal load sits on contacts at the Coulomb limit ({100 * cont['sliding_count']:.0f} % of the "
        f"contacts), and the friction is not all up the wall: Σ|F_t|/ΣF_n = {cont['magnitude']:.3f} against "
        f"{cont['upward']:.3f} upward")
    claims.append(
        f"Solved again with the mobilised {main['mu_w_hopper']:.3f} as μ_w (`benchmarks/results/wall_friction_diagnostic.md`; "
        f"a diagnostic, not a prediction: the number comes from the DEM hopper itself), the wall normal misfit is "
        f"{h['wall_normal_l2']:.3f} (the FEM mean {-100 * h['wall_normal_mean_difference']:.0f} % below the DEM's), the "
        f"wall shear misfit {h['wall_shear_l2']:.3f} (from {main['cell']['wall_shear_l2']:.3f}) and the rate "
        f"{pct} %")
    local = _git_record("5f0f14c", "compare_wedge30.json")
    lm = local["metrics"]
    assert local["provenance"]["commit"].startswith("410c6ec") and local["model"] == "local"
    claims += [
        f"(the record of 410c6ec, `git show 5f0f14c:benchmarks/results/compare_wedge30.json`, calibration of 0bd79d0): "
        f"+{100 * lm['discharge']['fem_vs_dem']:.0f} %, velocity {lm['velocity']['velocity_relative_l2_flowing']:.3f}, "
        f"wall normal {lm['wall']['normal_relative_l2_hopper']:.3f}",
        f"(record at 410c6ec, another DEM set-up, calibration of 0bd79d0) gave {lm['discharge']['fem']:.2f} "
        f"(+{100 * lm['discharge']['fem_vs_dem']:.0f} %), velocity {lm['velocity']['velocity_relative_l2_flowing']:.3f}, "
        f"wall normal {lm['wall']['normal_relative_l2_hopper']:.3f}",
    ]
    idle = _load("calibration_time_idle.json")["timing"]
    claims.append(f"the default calibration took {idle['cpu_seconds']:.0f} s CPU, {idle['wall_seconds']:.0f} s wall on "
                  f"the idle machine, `benchmarks/results/calibration_time_idle.json`")
    law = {(x["case"], x["size"], x["law"]): x for x in _load("law_cost.json")["summary"]}
    for key, n in ((("wedge30", 0.004, "nonlocal"), "7.6k"), (("cone30", 0.003, "nonlocal"), "3.2k")):
        assert "100 outer iterations" in law[key]["error"] and f"{law[key]['n_unknowns'] / 1e3:.1f}k" == n
    claims.append("on the 7.6k-unknown wedge30 and the 3.2k-unknown cone30 of the law-cost benchmark "
                  "(`benchmarks/results/law_cost.json`, A = 0.5) the outer iteration does not reach rtol 1e-4 in 100 "
                  "iterations, with the smoothed one it converges (`law_cost_kink.json`")
    kink = {(x["case"], x["size"], x["law"]): x for x in _load("law_cost_kink.json")["summary"]}
    assert kink["wedge30", 0.004, "nonlocal"]["converged"] and kink["cone30", 0.003, "nonlocal"]["converged"]
    from coupling_studies.fem_side import NONLOCAL_KINK_WIDTH
    assert _load("law_cost_kink.json")["arguments"]["kink_width"] == NONLOCAL_KINK_WIDTH == 0.01
    w, c = law["wedge30", 0.004, "nonlocal_dilatant"], law["cone30", 0.003, "nonlocal_dilatant"]
    assert w["converged"] and c["converged"]
    claims.append(f"on the same two law-cost meshes its outer iteration converges ({w['outer_iterations']:.0f} outer "
                  f"iterations on the wedge, {c['outer_iterations']:.0f} on the cone)")
    _assert_says(flat, claims, "docs/coupling.md", "the records do")

def test_dem_beverloo_constants_quoted_in_the_readme():
    """README: "the 30° cone passes (C = 0.63, k = 1.14) and so does the flat silo (C = 0.57,
    k = 1.76), both with six outlets over D/d = 5–10"."""
    cone, silo = (_load(f"validation/{name}.json") for name in ("dem_beverloo_cone30", "dem_beverloo_flat_silo"))
    for rec in (cone, silo):
        assert rec["passed"] is True
        outlets = [r["outlet"] for r in rec["details"]["runs"]]
        assert len(outlets) == 6 and (round(outlets[0] / 0.004), round(outlets[-1] / 0.004)) == (5, 10)
    _assert_says(_flat((ROOT / "README.md").read_text()), [
        f"the 30° cone passes (C = {cone['measured']:.2f}, k = {cone['details']['k']:.2f}) and so does the flat silo "
        f"(C = {silo['measured']:.2f}, k = {silo['details']['k']:.2f}), both with six outlets over D/d = 5–10"],
        "README.md", "the two validation records do")


def test_dem_column_and_liggghts_records_quoted_in_the_readme():
    """README: the settled column "asserted within 1 %; recorded 0.04 %"; our DEM against LIGGGHTS
    "asserted within 5 % and 2 combined σ; recorded 0.8 %, 0.4 σ"."""
    col = _load("validation/dem_column_stress_balance.json")
    assert col["tolerance"] == 0.01 and round(100 * col["relative_error"], 2) == 0.04
    lig = _load("validation/liggghts_crosscheck_cone30.json")
    assert lig["tolerance"] == 0.05 and round(100 * lig["relative_error"], 1) == 0.8
    assert round(lig["details"]["rate_difference"]["in_sigmas"], 1) == 0.4


def test_mesh_convergence_table_of_docs_meshing_is_the_record():
    """docs/meshing.md's study table (element and outlet size, outlet elements per width,
    unknowns, W, error against the extrapolation) and its extrapolated W and observed order are
    benchmarks/results/mesh_convergence.json at the digits shown."""
    import re

    rec = _load("mesh_convergence.json")
    text = (RESULTS.parents[1] / "docs" / "meshing.md").read_text()
    rows = re.findall(r"^\| (\d+(?:\.\d+)?) \| (\d+(?:\.\d+)?) \| (\d+) \| ([\d,]+) \| ([\d.]+) \| ([−-][\d.]+) % \|$",
                      text, re.M)
    assert len(rows) == len(rec["rows"]) == 6
    for size, outlet, per_width, n, W, err in rows:
        (r,) = [r for r in rec["rows"] if round(1e3 * r["size"], 2) == float(size)
                and round(1e3 * r["outlet"], 2) == float(outlet)]
        assert round(r["outlet_elements_per_width"]) == int(per_width) and r["n"] == int(n.replace(",", ""))
        assert f"{r['W']:.4f}" == W
        assert round(100 * r["error_vs_extrapolation"], 2) == float(err.replace("−", "-"))
    assert f"Extrapolated W = {rec['extrapolated_W']:.3f} kg/(m s)" in text
    assert f"(observed order {rec['observed_order']:.2f})" in text


# --- docs/calibration.md, "Numbers": the recorded default calibration (A), its 2-thread (B) and
# seeds-3,4 (C) runs. The tables are regenerated from the records at the digits the document
# shows and compared row for row; the prose numbers are the records' values at the text's digits.

ROOT = RESULTS.parents[1]


def _table(text, header, whole=False):
    """The body rows of the one Markdown table whose header line starts with ``header`` (is
    ``header`` if ``whole``)."""
    lines = text.splitlines()
    (start,) = [k for k, line in enumerate(lines) if (line == header if whole else line.startswith(header))]
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    return rows


def _calibration():
    return (_load("calibration.json"), _load("calibration_threads2.json"), _load("calibration_seeds34.json"),
            (ROOT / "docs" / "calibration.md").read_text())


def _flat(text):
    """The text with every run of white space (line breaks included) one blank."""
    return " ".join(text.split())


def _pm(value, error, fmt):
    return f"{value:{fmt}} ± {error:{fmt}}"


def test_calibration_constants_table_is_the_record():
    A, _, _, text = _calibration()
    rows = [f"| {label} | {_pm(A[k], A[k + '_err'], f)} (fit {A[k + '_fit_err']:{f}}, seed spread "
            f"{A[k + '_seed_spread']:{f}}) |"
            for label, k, f in (("μ_s", "mu_s", ".3f"), ("μ_2", "mu_2", ".3f"), ("I_0", "I_0", ".3f"),
                                ("b = (μ_2 − μ_s)/I_0", "mu_b", ".3f"), ("φ_max (linear, I ≤ 0.3)", "phi_max", ".4f"),
                                ("a", "phi_a", ".3f"), ("φ_max (positive form)", "phi_max_positive", ".4f"),
                                ("I_φ", "I_phi", ".3f"))]
    lo, hi = A["mu_I_range"]
    rows.append(f"| μ(I) fit range | I = {lo:.3g} … {hi:.3g} (χ²/dof {A['mu_chi2_reduced']:.2f}, "
                f"{A['mu_n_points']} points) |")
    rows.append(f"| μ_w (particle–wall friction {A['wall_cell']['wall_particle_friction']:g}) | "
                f"{_pm(A['wall_friction'], A['wall_friction_err'], '.3f')} |")
    nl = A["nonlocal_A"]
    assert nl["consistent_interval"] is None
    rows.append(f"| nonlocal A (h_stop) | {_pm(nl['A'], nl['A_err'], '.3f')} (bracket mean {nl['A_stat_err']:.3f}, "
                f"from μ_s {nl['A_mu_s_err']:.3f}, outside {nl['A_outside']:.3f}; consistent interval none) |")
    assert _table(text, "| constant | value ± error") == rows


def test_calibration_header_and_cost_lines_are_the_record():
    A, _, _, text = _calibration()
    b = A["benchmark"]
    load = ", ".join(f"{x:.1f}" for x in b["load_average_at_end"])
    assert (f"commit {A['commit'][:12]}, {A['date']}: {b['cpu_seconds']:.0f} s CPU, {b['wall_seconds']:.0f} s wall "
            f"(hopperfem calibrate; load average at the end {load}); {A['steady_points']['steady']} of "
            f"{A['steady_points']['total']} points steady.") in _flat(text)
    stages = ", ".join(f"{k} {v['cpu_seconds']:.0f} / {v['wall_seconds']:.0f}" for k, v in b["stages"].items())
    assert f"Cost by stage (CPU / wall s): {stages} " in _flat(text)


def test_calibration_points_table_is_the_record():
    A, _, _, text = _calibration()
    rows = [f"| {p['seed']} | {p['target_I']:g} | {p['I']:.3g} | {_pm(p['mu'], p['mu_err'], '.3f')} "
            f"({p['mu_own_err']:.3f}) | {_pm(p['phi'], p['phi_err'], '.4f')} ({p['phi_own_err']:.4f}) | "
            f"{_pm(p['mu_cg'], p['mu_cg_err'], '.3f')} | {_pm(p['phi_cg'], p['phi_cg_err'], '.4f')} | "
            f"{p['strain']:.3g} ({p['recorded_strain']:.3g}) | {'yes' if p['steady'] else 'no'} |"
            for p in sorted(A["points"], key=lambda p: (p["seed"], p["target_I"]))]
    assert _table(text, "| seed | target I | I |") == rows
    S = A["analysis"]["scale_factors"]
    assert (f"S = {S['mu']['dense']['used']:.2f} for μ and {S['phi']['dense']['used']:.2f} for φ at I ≤ "
            f"{A['options']['dense_I_max']:g}, {S['mu']['fast']['used']:.2f} and {S['phi']['fast']['used']:.2f} "
            f"above") in _flat(text)


def test_calibration_wall_cell_and_h_stop_tables_are_the_record():
    A, _, _, text = _calibration()
    rows = [f"| {lv['angle_deg']:g}° | {_pm(lv['mu_w'], lv['mu_w_err'], '.3f')} | {lv['slip_velocity']:.2f} "
            f"({lv['slip_velocity_range'][0]:.2f}–{lv['slip_velocity_range'][1]:.2f}) | {lv['slip_number']:.2f} | "
            f"{lv['normal_stress']:.0f} | {'yes' if lv['sliding'] else 'no'} |" for lv in A["wall_cell"]["levels"]]
    assert _table(text, "| tilt | μ_w |") == rows
    intervals = {a["theta_deg"]: a["A_interval"] for a in A["nonlocal_A"]["per_angle"]}
    rows = []
    for h in A["h_stop"]:
        layers = "; ".join(f"{lay['h_over_d']:g} {'flows' if lay['flows'] else 'stops'} "
                           f"{lay['mean_speed_half']:.3f}/{lay['mean_speed']:.3f}" for lay in h["layers"])
        iv = intervals.get(h["theta_deg"])
        rows.append(f"| {h['theta_deg']:g}° | {h['below']} | {h['above']} | {layers} | "
                    f"{'—' if iv is None else f'[{iv[0]:.3f}, {iv[1]:.3f}]'} |")
    assert _table(text, "| θ | stopped ≤ |") == rows


def test_calibration_per_seed_and_run_tables_are_the_record():
    A, B, C, text = _calibration()
    keys = (("mu_s", ".3f"), ("mu_2", ".3f"), ("I_0", ".3f"), ("mu_b", ".3f"), ("phi_max", ".4f"),
            ("phi_a", ".3f"), ("I_phi", ".3f"))
    rows = ["| " + " | ".join([seed] + [_pm(s[k], s[k + "_err"], f) for k, f in keys]) +
            f" | {s['n_steady']}/{s['n_points']} |" for seed, s in A["per_seed"].items()]
    assert _table(text, "| seed | μ_s | μ_2 |") == rows

    def run_row(name, R, label, own=None):
        own = own or {}
        cells = []
        for k, f in (("mu_s", ".4f"), ("mu_2", ".3f"), ("I_0", ".3f"), ("phi_max", ".4f")):
            cells.append(_pm(R[k], R[k + "_err"], f) + (f" (own {R[k + '_run_err']:{f}})" if k in own else ""))
        t, sp = R["timing"], R["steady_points"]
        return (f"| {label} | {t['threads']} | {', '.join(map(str, R['options']['seeds']))} | {' | '.join(cells)} | "
                f"{t['cpu_seconds']:.0f} / {t['wall_seconds']:.0f} ({R['benchmark']['load_average_at_end'][0]:.1f}) | "
                f"{sp['steady']}/{sp['total']} |")

    seeds = [(f"{n} {s}", v) for n, R in (("A", A), ("B", B), ("C", C)) for s, v in R["per_seed"].items()]
    per_seed = "| per seed: " + ", ".join(n for n, _ in seeds) + " | | | " + " | ".join(
        ", ".join(f"{v[k]:{f}}" for _, v in seeds) for k, f in (("mu_s", ".3f"), ("mu_2", ".3f"), ("I_0", ".3f"),
                                                                 ("phi_max", ".4f"))) + " | | |"
    assert _table(text, "| run | threads | seeds |") == [
        run_row("A", A, "A `calibration.json`", own=("mu_s", "phi_max")),
        run_row("B", B, "B `calibration_threads2.json`"), run_row("C", C, "C `calibration_seeds34.json`"), per_seed]


def test_calibration_reproducibility_tables_are_the_record():
    A, _, _, text = _calibration()
    rep = A["reproducibility"]
    rows = [f"| {c['compared']} | {c['a']:.4g} ± {c['a_err']:.2g} | {c['b']:.4g} ± {c['b_err']:.2g} | "
            f"{c['difference']:+.3g} | {c['target']:.3g} | {2 * c['combined_err']:.3g} | {c['verdict']} |"
            for c in rep["checks"]]
    assert _table(text, "| check | a | b |") == rows
    rows = []
    for k, r in rep["realizations"].items():
        s, runs = r["seeds"], r["runs"]
        rows.append(f"| {k} | {s['n']} | {s['mean']:.4g} | {s['sd']:.2g} | {s['rms_stated_err']:.2g} | "
                    f"{s['ratio']:.2f} | {runs['sd']:.2g} | {runs['rms_stated_err']:.2g} |")
    assert _table(text, "| constant | realizations |") == rows

    def listed(summary, verdict):
        names = {"mu_s": "μ_s", "mu_2": "μ_2", "I_0": "I_0", "phi_max": "φ_max"}
        found = [names[k] for k, v in summary.items() if v == verdict]
        return ", ".join(found[:-1]) + " and " + found[-1] if len(found) > 1 else found[0]

    assert set(rep["summary_runs"].values()) == {"MET"}
    assert (f"Summary: between runs (two seeds each) {listed(rep['summary_runs'], 'MET')} MET; between single seeds "
            f"{listed(rep['summary_seeds'], 'MET')} MET, {listed(rep['summary_seeds'], 'MISSED')} MISSED") in _flat(text)


def test_calibration_what_these_numbers_say_is_the_record():
    """docs/calibration.md, the bullets under "What these numbers say": each number is the
    records' at the digits shown."""
    import math

    A, B, C, text = _calibration()
    flat = _flat(text)
    rep = A["reproducibility"]
    runs = (A, B, C)

    def spread(k, fmt, sep="–"):
        v = [R[k] for R in runs]
        return f"{min(v):{fmt}}{sep}{max(v):{fmt}}", 100 * (max(v) - min(v)) / (sum(v) / 3)

    checks = {c["compared"]: c for c in rep["checks"]}

    def rel(name):  # a relative check's difference against the mean of the pair it compares
        c = checks[name]
        return 100 * abs(c["difference"]) / (0.5 * (c["a"] + c["b"]))

    mu_s = [R["mu_s"] for R in runs]
    mu2, mu2_pct = spread("mu_2", ".2f")
    i0, i0_pct = spread("I_0", ".2f")
    claims = [
        # reproducibility of a run
        f"the three two-seed runs give μ_s {mu_s[0]:.3f}, {mu_s[1]:.3f}, {mu_s[2]:.3f} (range "
        f"{max(mu_s) - min(mu_s):.3f}, within ±0.01",
        f"μ_2 {mu2} ({mu2_pct:.0f} %), I_0 {i0} ({i0_pct:.0f} %, within 20 % pairwise: "
        f"{rel('I_0: seeds 1,2 vs seeds 3,4'):.0f} % and {rel('I_0: threads 1 vs threads 2'):.0f} % from A), "
        f"φ_max {spread('phi_max', '.4f')[0]}.",
    ]
    assert all(checks[f"mu_s: {x}"]["verdict"] == "MET" for x in ("threads 1 vs threads 2", "seeds 1,2 vs seeds 3,4"))
    # single seeds
    c34 = {k: checks[f"{k}: seed 3 vs seed 4 (seeds 3,4)"] for k in ("mu_s", "phi_max")}
    own = {k: [abs(c34[k]["difference"]) / C["per_seed"][s][k + "_err"] for s in ("3", "4")] for k in c34}
    real = rep["realizations"]
    claims += [
        f"seeds 3 and 4 differ by {abs(c34['mu_s']['difference']):.3f} in μ_s and "
        f"{abs(c34['phi_max']['difference']):.3f} in φ_max ({own['mu_s'][0]:.1f} and {own['mu_s'][1]:.1f} times "
        f"seed 3's and seed 4's own errors, φ_max {own['phi_max'][0]:.1f} and {own['phi_max'][1]:.1f} times)",
        f"the standard deviation of the six per-seed μ_s is {real['mu_s']['seeds']['sd']:.3f}, "
        f"{real['mu_s']['seeds']['ratio']:.1f} times their rms own error, of φ_max {real['phi_max']['seeds']['sd']:.3f} "
        f"({real['phi_max']['seeds']['ratio']:.1f} times)",
    ]
    quasi = [(n, p) for n, R in zip("ABC", runs) for p in R["points"] if p["target_I"] <= 0.005]
    four = [p for n, p in quasi if n == "C" and p["seed"] == 4]
    rest = [p for n, p in quasi if not (n == "C" and p["seed"] == 4)]

    def rng(pts, k, fmt):
        return f"{min(p[k] for p in pts):{fmt}}–{max(p[k] for p in pts):{fmt}}"

    low2 = [p for p in four if p["target_I"] <= 0.0025]
    assert all(p["phi_cg"] > p["phi"] for p in low2)
    claims += [
        f"sit at φ {rng(four, 'phi', '.3f')} and μ {rng(four, 'mu', '.2f')} against {rng(rest, 'phi', '.3f')} and "
        f"{rng(rest, 'mu', '.2f')} for the others",
        f"(φ_cg {low2[0]['phi_cg']:.3f}, {low2[1]['phi_cg']:.3f}) and its μ_cg lower ({rng(four, 'mu_cg', '.2f')})",
        f"(μ_s {A['mu_s_run_err']:.4f} → {A['mu_s_err']:.4f}, φ_max {A['phi_max_run_err']:.4f} → "
        f"{A['phi_max_err']:.4f}; the run errors of the three runs then cover their scatter: standard deviation "
        f"{real['mu_s']['runs']['sd']:.4f} against rms {real['mu_s']['runs']['rms_stated_err']:.4f})",
    ]
    # the fitted laws
    two = [p["mu"] for p in A["points"] if p["target_I"] == 2]
    claims += [
        f"μ(I) = {A['mu_s']:.3f} + ({A['mu_2']:.3f} − {A['mu_s']:.3f})/({A['I_0']:.2f}/I + 1)** fits all "
        f"{A['mu_n_points']} points from I = 10⁻³ to {A['mu_I_range'][1]:.3g} within their errors (χ²/dof = "
        f"{A['mu_chi2_reduced']:.2f}); μ is still rising at I = 2 ({sum(two) / len(two):.2f} against μ_2 = "
        f"{A['mu_2']:.2f})",
        f"Initial slope b = {A['mu_b']:.2f} ± {A['mu_b_err']:.2f}.",
        f"μ_s = {A['mu_s']:.3f} ± {A['mu_s_err']:.3f}** for interparticle friction {A['material']['friction']:g} "
        f"({real['mu_s']['seeds']['mean']:.3f} over the six realizations)",
        f"φ_max = {A['phi_max']:.4f} ± {A['phi_max_err']:.4f}, a = {A['phi_a']:.2f} ± {A['phi_a_err']:.2f} on I ≤ 0.3",
        f"the positive form {A['phi_max_positive']:.4f}/(1 + I/{A['I_phi']:.2f}) fits all points to I = 2.",
    ]
    # errors and the coarse-grained check
    S = A["analysis"]["scale_factors"]
    by_ratio = sorted((abs(p["mu_cg"] - p["mu"]) / math.hypot(p["mu_err"], p["mu_cg_err"]), p)
                      for p in A["points"] if p["target_I"] <= 0.86)
    (worst, wp), (second, _) = by_ratio[-1], by_ratio[-2]
    at2 = sorted((p["mu_cg"] - p["mu"], p) for p in A["points"] if p["target_I"] == 2)
    (lo2, _), (hi2, p2) = at2
    dphi = {I: max(abs(p["phi_cg"] - p["phi"]) for p in A["points"] if p["target_I"] == I) for I in (0.001, 2)}
    claims += [
        f"the points' μ scatter between the two seeds {S['mu']['dense']['used']:.1f} times their own errors at "
        f"I ≤ 0.3 ({S['mu']['fast']['used']:.1f} above), φ {S['phi']['dense']['used']:.1f} times "
        f"({S['phi']['fast']['used']:.1f}): the scale factors.",
        f"agrees with the cell μ within {second:.1f} combined errors at every point up to I = 0.86 but seed "
        f"{wp['seed']}'s I = {wp['target_I']:g} ({worst:.1f}) and is {lo2:.2f}–{hi2:.2f} above it at I = 2 "
        f"({hi2 / math.hypot(p2['mu_err'], p2['mu_cg_err']):.1f} errors for seed {p2['seed']})",
        f"its φ differs from the cell's by up to {dphi[0.001]:.3f} at I = 10⁻³ and {dphi[2]:.3f} at I = 2.",
    ]
    # wall friction
    lv = A["wall_cell"]["levels"]
    mu_w = ", ".join(f"{x['mu_w']:.3f}" for x in lv)
    slip = ", ".join(f"{x['slip_velocity']:.2f}" for x in lv)
    tilts = ", ".join(f"{x['angle_deg']:g}°" for x in lv)
    claims.append(f"{mu_w} at slip velocities {slip} m/s (tilts {tilts}) for particle–wall friction "
                  f"{A['wall_cell']['wall_particle_friction']:g}. `wall_friction` = {A['wall_friction']:.3f} ± "
                  f"{A['wall_friction_err']:.3f}")
    # h_stop and A
    from hopperfem.fluidity import h_stop_over_d

    nl, rows = A["nonlocal_A"], {h["theta_deg"]: h for h in A["h_stop"]}
    (bracket,) = nl["per_angle"]
    assert [t for t, h in rows.items() if h["above"] == 3.0 and h["below"] is None] == [22.0, 24.0, 25.0]
    assert (rows[23.0]["below"], rows[23.0]["above"]) == (3.0, 5.25)
    a22 = 3.0 / h_stop_over_d(22.0, nl["mu_s"], 1.0)
    rows_b = {h["theta_deg"]: h for h in B["h_stop"]}
    assert rows_b[23.0]["above"] == 3.0 and rows_b[23.0]["below"] is None and rows_b[24.0]["below"] == 3.0
    assert C["nonlocal_A"]["A"] is None
    claims += [
        f"the only closed bracket, [3, 5.25] d at 23°, is A ∈ [{bracket['A_interval'][0]:.2f}, "
        f"{bracket['A_interval'][1]:.2f}] with μ_s = {nl['mu_s']:.3f}; the 3 d layer flowing at 22° says A < {a22:.2f}",
        f"A = {nl['A']:.3f} ± {nl['A_err']:.3f} (the error widened to reach the 22° bound; the μ_s part grew from "
        f"0.023 to {nl['A_mu_s_err']:.3f}",
        f"(B: A = {B['nonlocal_A']['A']:.2f} ± {B['nonlocal_A']['A_err']:.2f})",
        f"C's μ_s error ({C['mu_s_err']:.3f}) puts 23° within 2 errors of the yield angle",
    ]
    # cost
    b, st = A["benchmark"], A["benchmark"]["stages"]
    prot, seeds = A["options"]["protocol"], A["options"]["seeds"]
    simulated, recorded, extension, extended = 0.0, {}, {}, {}
    for s in seeds:  # inertial times t_i of each point: settling (the first also compresses) + recorded window
        pts = sorted((p for p in A["points"] if p["seed"] == s), key=lambda p: -p["target_I"])
        recorded[s] = extension[s] = extended[s] = 0
        for k, p in enumerate(pts):
            I = p["target_I"]
            settle = max(prot["settle_inertial_times"], min(prot["settle_strain"] / I, prot["settle_max_inertial_times"]))
            window = max(prot["window_inertial_times"], min(prot["window_strain"] / I, prot["window_max_inertial_times"]))
            simulated += settle + (prot["compress_inertial_times"] if k == 0 else 0) + p["recorded_strain"] / I
            recorded[s] += p["recorded_strain"] / I
            extension[s] += p["recorded_strain"] / I - window
            extended[s] += p["recorded_strain"] / I > window * (1 + 1e-9)
    s1 = seeds[0]
    lc = C["benchmark"]["load_average_at_end"]
    claims += [
        f"**Cost**: {b['cpu_seconds']:.0f} s of CPU for the default at a load of {b['load_average_at_end'][0]:.0f} on "
        f"the 2 cores",
        f"{st['rheometer']['cpu_seconds']:.0f} s of it the rheometer, {st['h_stop']['cpu_seconds']:.0f} s h_stop, "
        f"{st['wall_cell']['cpu_seconds']:.0f} s the wall cell. The rheometer simulated {simulated:.0f} t_i",
        f"The seeds-3,4 run took {C['benchmark']['cpu_seconds']:.0f} s at a load of {min(lc):.0f}–{max(lc):.0f}.",
        f"{100 * extension[s1] / recorded[s1]:.0f} % of seed {s1}'s recorded time ({extension[s1]:.0f} of "
        f"{recorded[s1]:.0f} t_i) is extension of windows that were not steady after W ({extended[s1]} of "
        f"{len([p for p in A['points'] if p['seed'] == s1])} points)",
    ]
    _assert_says(flat, claims, "docs/calibration.md", "the records do")



def _git_record(commit, name):
    """A results file as commit ``commit`` of this repository holds it."""
    import subprocess

    out = subprocess.run(["git", "show", f"{commit}:benchmarks/results/{name}"], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout)


def test_calibration_times_of_docs_calibration_are_the_records():
    """docs/calibration.md: the `--quick` line's time is calibration_quick_time.json; the Cost
    bullet's idle time is calibration_time_idle.json and its two earlier rheometer times are the
    earlier calibration.json records in git."""
    text, flat = (ROOT / "docs" / "calibration.md").read_text(), _flat((ROOT / "docs" / "calibration.md").read_text())
    q = _load("calibration_quick_time.json")
    load = float(q["conditions"].split("load average ")[1].split()[0])
    assert (f"({q['timing']['cpu_seconds']:.0f} s CPU, {q['timing']['wall_seconds']:.0f} s wall at "
            f"{q['provenance']['commit']}, warm kernels, load {load:.1f}: calibration_quick_time.json)") in text
    idle = _load("calibration_time_idle.json")
    t = idle["timing"]
    assert (f"(load 1.0, warm kernels, {idle['provenance']['commit']}, `calibration_time_idle.json`) the default took "
            f"{t['cpu_seconds']:.0f} s CPU, {t['stages']['rheometer']['cpu_seconds']:.0f} s of it the rheometer") in flat
    for commit, code, label in (("14ecadb", "0bd79d0", "179 s at 0bd79d0"), ("46c6f2b", "7fea06c", "118 s at 7fea06c")):
        rec = _git_record(commit, "calibration.json")
        stages = (rec.get("benchmark") or rec["timing"])["stages"]
        assert rec["commit"].startswith(code) and label in flat
        assert label.startswith(f"{stages['rheometer']['cpu_seconds']:.0f} s"), (commit, stages)
    assert f"git show {'14ecadb'}:benchmarks/results/calibration.json` and `46c6f2b:…`" in flat


def test_h_stop_creep_sentence_of_docs_calibration_is_the_records():
    """docs/calibration.md, Method, h_stop: the 3 d layers' speeds of runs A, B, C (range, in
    units of sqrt(g d)) and the four layers named."""
    import math

    from hopperfem.constants import STANDARD_GRAVITY

    A, B, C, text = _calibration()
    three = [lay for R in (A, B, C) for h in R["h_stop"] for lay in h["layers"] if lay["h_over_d"] == 3.0]
    speeds = [v for lay in three for v in (lay["mean_speed_half"], lay["mean_speed"])]
    unit = math.sqrt(STANDARD_GRAVITY * A["cell"]["diameter"])

    def layer(R, theta):
        (lay,) = [x for h in R["h_stop"] if h["theta_deg"] == theta for x in h["layers"] if x["h_over_d"] == 3.0]
        return (f"{'flows' if lay['flows'] else 'stops'} at {lay['mean_speed_half']:.3f} → "
                f"{lay['mean_speed']:.3f} m/s")

    claim = (f"move at {min(speeds):.3f}–{max(speeds):.3f} m/s ({min(speeds) / unit:.2f}–{max(speeds) / unit:.2f} "
             f"√(g d)) at half time and at the end; in A the one at 22° {layer(A, 22.0)} and the one at 23° "
             f"{layer(A, 23.0)}, in B (2 threads) the one at 23° {layer(B, 23.0)} and the one at 24° {layer(B, 24.0)}.")
    assert claim in _flat(text), claim


def test_switch_stress_row_of_docs_transient_is_the_validation_record():
    """docs/transient.md, Results: the switch-stress ratio and its reduced twin's are the
    validation records' at the digits shown, with their tolerances."""
    full, twin = (_load(f"validation/switch_stress_peak_wedge30{s}.json") for s in ("", "_reduced"))
    flat = _flat(_doc("transient.md"))
    assert (f"**peak/filling = {full['measured']:.2f}** (validation `switch_stress_peak_wedge30`, slow, asserted "
            f"{full['reference']:.1f} ± {100 * full['tolerance']:.0f} %; its reduced twin at 20 mm, 2 layers, to 0.025 s: "
            f"{twin['measured']:.2f}, asserted {twin['reference']:.1f} ± {100 * twin['tolerance']:.0f} %)") in flat
    assert full["passed"] and twin["passed"]
    prov = full["provenance"]
    assert f"`benchmarks/results/validation/switch_stress_peak_wedge30*.json` ({prov['commit'][:7]}, {prov['date'][:10]})" in flat


def test_earlier_protocol_table_of_docs_calibration_is_the_git_records():
    """docs/calibration.md, "Why the protocol and the errors changed": the window strain, the sd
    of μ over the four realizations (seeds 1, 2 × threads 1, 2 of the earlier protocol, the
    records of 0bd79d0 and 7785328 in git at c709228^), the rms own error and their ratio; and
    the Method's summary of those ratios (μ at I ≤ 0.16 and ≥ 0.37, φ at I ≤ 0.03 and above)."""
    import math
    import statistics

    runs = [_git_record("c709228^", n) for n in ("calibration.json", "calibration_threads2.json")]
    assert [r["commit"][:7] for r in runs] == ["0bd79d0", "7785328"]
    by = {}
    for r in runs:
        for pt in r["points"]:
            by.setdefault(pt["target_I"], []).append(pt)
    assert all(len(v) == 4 for v in by.values())
    target = sorted(by)

    def ratio(k, I):
        sd = statistics.stdev(pt[k] for pt in by[I])
        return sd, math.sqrt(sum(pt[k + "_own_err"] ** 2 for pt in by[I]) / 4)

    rows = _table(_doc("calibration.md"), "| target I | 0.001 | 0.00233 |")
    head = "| target I | " + " | ".join(f"{I:g}" for I in target) + " |"
    assert head in _doc("calibration.md")
    mu = {I: ratio("mu", I) for I in target}
    def window_strain(I):  # the window of seed 1's point in the 1-thread record
        (pt,) = [pt for pt in runs[0]["points"] if pt["target_I"] == I and pt["seed"] == 1]
        return pt["strain"]

    _check_rows(rows[:4], [[[window_strain(I)] for I in target],
                           [[mu[I][0]] for I in target], [[mu[I][1]] for I in target],
                           [[mu[I][0] / mu[I][1]] for I in target]])
    r_mu = {I: a / b for I, (a, b) in mu.items()}
    r_phi = {I: a / b for I, (a, b) in ((I, ratio("phi", I)) for I in target)}

    def rms(xs):
        return math.sqrt(sum(x * x for x in xs) / len(xs))

    lo, hi = [r for I, r in r_mu.items() if I <= 0.16], [r for I, r in r_mu.items() if I >= 0.37]
    plo, phi = [r for I, r in r_phi.items() if I <= 0.03], [r for I, r in r_phi.items() if I > 0.03]
    flat = _flat(_doc("calibration.md"))
    assert (f"μ scattered {rms(lo):.1f} times their own errors at I ≤ 0.16 (ratio {min(lo):.1f}–{max(lo):.1f} per I, 3 "
            f"degrees of freedom each) and {rms(hi):.1f} times at I ≥ 0.37, φ {min(plo):.1f}–{max(plo):.1f} times at "
            f"I ≤ 0.03 and {min(phi):.1f}–{max(phi):.1f} times above.") in flat
    assert (f"φ scatters {min(plo):.1f}–{max(plo):.1f} times its own errors at I ≤ 0.03 and {min(phi):.1f}–"
            f"{max(phi):.1f} times above.") in flat


def test_janssen_saturated_wall_pressure_of_docs_static_is_the_validation_record():
    """docs/static.md's Janssen row: the deep wall pressure's deviation is the validation
    record's at the digits shown, with its tolerance."""
    v = _load("validation/janssen_saturated_wall_pressure.json")
    dev = 100 * (v["measured"] / v["reference"] - 1)
    assert (f"independent of K: {dev:.2f} % (validation `janssen_saturated_wall_pressure`, tolerance "
            f"{100 * v['tolerance']:.0f} %)").replace(": -", ": −") in _flat(_doc("static.md"))
    assert v["passed"]


def test_earlier_records_reanalysed_in_docs_calibration():
    """docs/calibration.md, "The weighting": the earlier records (git c709228^) re-analysed with
    the pooled and the scaled error models give the μ_s quoted (1 and 2 threads), their
    differences and the scaled values with errors. (The "own errors" column is not an error
    model of the code and is not checked.)"""
    from coupling_studies.calibration import reanalyse

    one, two = (_git_record("c709228^", n) for n in ("calibration.json", "calibration_threads2.json"))
    pooled = [reanalyse(r, error_model="pooled") for r in (one, two)]
    scaled = [reanalyse(r, error_model="scaled") for r in (one, two)]
    assert [round(x["mu_s"], 3) for x in pooled] == [round(r["mu_s"], 3) for r in (one, two)]  # the recorded model
    flat = _flat(_doc("calibration.md"))
    assert (f"the same points give μ_s {pooled[0]['mu_s']:.3f} (pooled), 0.400 (own errors) and {scaled[0]['mu_s']:.3f} "
            f"(scaled errors) with 1 thread, {pooled[1]['mu_s']:.3f}, 0.388 and {scaled[1]['mu_s']:.3f} with 2; the 1 vs 2 "
            f"threads difference is {pooled[0]['mu_s'] - pooled[1]['mu_s']:.3f}, 0.012 and "
            f"{scaled[0]['mu_s'] - scaled[1]['mu_s']:.3f}.") in flat
    assert (f"With the scaled errors the two records give {scaled[0]['mu_s']:.4f} ± {scaled[0]['mu_s_err']:.4f} and "
            f"{scaled[1]['mu_s']:.4f} ± {scaled[1]['mu_s_err']:.4f}.") in flat


def _simulated_inertial_times(R):
    """The rheometer's simulated time of a calibration record, in inertial times: per seed, in
    decreasing I, each point's settling (the first also compresses) and its recorded window."""
    prot, total = R["options"]["protocol"], 0.0
    for s in R["options"]["seeds"]:
        pts = sorted((p for p in R["points"] if p["seed"] == s), key=lambda p: -p["target_I"])
        for k, p in enumerate(pts):
            I = p["target_I"]
            settle = max(prot["settle_inertial_times"], min(prot["settle_strain"] / I, prot["settle_max_inertial_times"]))
            total += settle + (prot["compress_inertial_times"] if k == 0 else 0) + p["recorded_strain"] / I
    return total


def test_simulated_time_against_the_earlier_protocol_in_docs_calibration():
    """docs/calibration.md, Cost: "simulated 1928 t_i …, 11 % less than the earlier protocol's
    2172 t_i", the earlier one the 0bd79d0 record in git."""
    A, old = _load("calibration.json"), _git_record("c709228^", "calibration.json")
    assert old["commit"].startswith("0bd79d0")
    new_t, old_t = _simulated_inertial_times(A), _simulated_inertial_times(old)
    assert (f"simulated {new_t:.0f} t_i (two seeds, with the window extensions), {100 * (1 - new_t / old_t):.0f} % less "
            f"than the earlier protocol's {old_t:.0f} t_i") in _flat(_doc("calibration.md"))


def _nominal_schedule(R):
    """Inertial times per target I of one seed's nominal schedule (settling, the first point's
    compression, the window before any extension) under a record's protocol."""
    prot = R["options"]["protocol"]
    target = sorted({p["target_I"] for p in R["points"]}, reverse=True)
    out = {}
    for k, I in enumerate(target):
        settle = max(prot["settle_inertial_times"], min(prot["settle_strain"] / I, prot["settle_max_inertial_times"]))
        window = max(prot["window_inertial_times"], min(prot["window_strain"] / I, prot["window_max_inertial_times"]))
        out[I] = settle + window + (prot["compress_inertial_times"] if k == 0 else 0)
    return out


def test_protocol_paragraph_of_docs_calibration_is_the_records():
    """docs/calibration.md, Method, Protocol: the nominal cost per seed of the current and the
    earlier schedule (calibration.json and the 0bd79d0 record in git), the earlier one's share in
    its three lowest-I points, and the scatter of its 20 t_i points over the four realizations."""
    import math
    import statistics

    A, old = _load("calibration.json"), _git_record("c709228^", "calibration.json")
    two = _git_record("c709228^", "calibration_threads2.json")
    new_s, old_s = _nominal_schedule(A), _nominal_schedule(old)
    low = sorted(old_s)[:3]
    assert round(max(low), 4) <= 0.0054
    by = {}
    for pt in old["points"] + two["points"]:
        by.setdefault(pt["target_I"], []).append(pt)
    mid = [I for I in by if 0.03 <= round(I, 2) <= 0.16]
    assert len(mid) == 3
    sd = [statistics.stdev(pt["mu"] for pt in by[I]) for I in mid]
    ratio = [s / math.sqrt(sum(pt["mu_own_err"] ** 2 for pt in by[I]) / 4) for s, I in zip(sd, mid)]
    flat = _flat(_doc("calibration.md"))
    n, o = sum(new_s.values()), sum(old_s.values())
    for claim in (f"put {100 * sum(old_s[I] for I in low) / o:.0f} % of a seed's nominal schedule (before extensions) "
                  f"into the three points at I ≤ 0.0054",
                  f"scattering by {min(sd):.3f}–{max(sd):.3f} between realizations, {min(ratio):.1f}–{max(ratio):.1f} "
                  f"times their own errors",
                  f"at {100 * (1 - n / o):.0f} % less nominal cost ({n:.0f} against {o:.0f} t_i per seed before "
                  f"extensions;"):
        assert claim in flat, claim


def test_scatter_times_root_strain_and_trial_odds_of_docs_calibration():
    """docs/calibration.md: "standard deviation × √strain ≈ 0.006–0.009 at I ≤ 0.013" (the four
    realizations of the earlier protocol, git c709228^, seed 1's window strain) and "with σ(μ_s)
    = 0.0039 per run, two runs differ by more than 0.01 in ~7 % of trials (11 % at 0.0044)" (two
    independent normal runs: P(|Δ| > 0.01) = erfc(0.01 / (2 σ)))."""
    import math
    import statistics

    runs = [_git_record("c709228^", n) for n in ("calibration.json", "calibration_threads2.json")]
    by = {}
    for r in runs:
        for pt in r["points"]:
            by.setdefault(pt["target_I"], []).append(pt)
    x = []
    for I in sorted(by):
        if I <= 0.013:
            (pt,) = [pt for pt in runs[0]["points"] if pt["target_I"] == I and pt["seed"] == 1]
            x.append(statistics.stdev(q["mu"] for q in by[I]) * math.sqrt(pt["strain"]))
    flat = _flat(_doc("calibration.md"))
    assert f"(standard deviation × √strain ≈ {min(x):.3f}–{max(x):.3f} at I ≤ 0.013)" in flat
    assert f"at I ≤ 0.013 the scatter × √strain is {min(x):.3f}–{max(x):.3f}" in flat

    def odds(sigma):
        return 100 * math.erfc(0.01 / (2 * sigma))

    assert (f"With σ(μ_s) = 0.0039 per run, two runs differ by more than 0.01 in ~{odds(0.0039):.0f} % of trials "
            f"({odds(0.0044):.0f} % at 0.0044)") in flat

def test_shared_shape_section_of_docs_calibration_is_the_record():
    """docs/calibration.md, "Floored errors and a shared shape": the checks, constants, spreads and
    the φ points of seeds 3 and 4 it quotes are benchmarks/results/calibration_shared_shape.json's
    (and calibration_seeds34.json's, and the six realizations' points) at the digits shown."""
    import statistics

    r = _load("calibration_shared_shape.json")
    V = r["variants"]

    def chk(key, name):
        return next(c for c in V[key]["checks"] if c["compared"] == name)

    def d(key, name, fmt=".4f"):
        return f"{abs(chk(key, name)['difference']):{fmt}}"

    def sd(key, name, fmt=".4f"):
        return f"{chk(key, name)['difference']:{fmt}}".replace("-", "−")

    pairs = ("A seed 1 vs seed 2", "B seed 1 vs seed 2", "C seed 3 vs seed 4")
    runs = {k: {x["label"]: x for x in V[k]["runs"]} for k in V}
    sh, cur = "shared", "current"
    missed = [c["compared"] for c in V[sh]["checks"] if c["verdict"] == "MISSED"]
    assert V[sh]["summary"]["seeds"] == {"mu_s": "MET", "mu_2": None, "I_0": None, "phi_max": "MET"}
    assert V[sh]["summary"]["same seed"]["mu_s"] == "MET" and V[sh]["summary"]["all"] == "MISSED"
    assert missed == ["mu_s: A vs C", "I_0: A vs C", "mu_s: B vs C", "I_0: B vs C", "phi_max: B vs C"]
    assert all(v["summary"]["all"] == "MISSED" for v in V.values())
    unf = [c["compared"] for c in V["shared_unfloored"]["checks"] if c["verdict"] == "MISSED"]
    assert all(c.startswith("phi_max:") for c in unf) and "phi_max: C seed 3 vs seed 4" in unf and len(unf) == 5
    assert [c["compared"] for c in V["shared_phi_floor"]["checks"] if c["verdict"] == "MISSED"] == ["phi_max: B vs C"]
    assert not chk(sh, "phi_max: B vs C")["within_errors"] and chk(sh, "phi_max: B vs C")["within_target"]
    dsl = [c["compared"] for c in V["dense_slope"]["checks"] if c["verdict"] == "MISSED" and c["level"] == "seeds"]
    assert dsl == ["mu_s: C seed 3 vs seed 4"]
    L = {t: {c["compared"]: c for c in r["scatter_study"][t]["shared_phi_floor"]["checks"]} for t in ("L", "L2")}
    assert L["L"]["mu_s: L 1,2 seed 1 vs seed 2"]["verdict"] == "MISSED"
    assert L["L2"]["mu_s: L2 1,2 vs L2 3,4"]["verdict"] == "MISSED" and L["L2"]["I_0: L2 1,2 vs L2 3,4"]["verdict"] == "MISSED"
    # φ of seeds 3 and 4 (C's points) and of the six realizations at I <= 0.008
    C = _load("calibration_seeds34.json")
    phi = {s: {p["target_I"]: p["phi"] for p in C["points"] if p["seed"] == s} for s in (3, 4)}
    low = [t for t in phi[3] if t <= 0.008]
    high = [t for t in phi[3] if 0.0125 <= t <= 0.3]
    diffs = [phi[4][t] - phi[3][t] for t in high]
    assert min(diffs) < 0 < max(diffs)
    six = [p for f in ("calibration.json", "calibration_threads2.json", "calibration_seeds34.json") for p in _load(f)["points"]]
    sds = [statistics.stdev([p["phi"] for p in six if p["target_I"] == t]) for t in low]
    owns = [p["phi_own_err"] for p in six if p["target_I"] <= 0.008]
    real = V[sh]["realizations"]
    nb = r["default_would_become"][sh]["constants"]
    pf = r["default_would_become"]["shared_phi_floor"]["constants"]
    A = r["default_would_become"][sh]["nonlocal_A"]
    run_phi_err = [runs[sh][k]["phi_max_err"] for k in "ABC"]
    ns = "shared_no_scale"
    assert V[ns]["computed_before_verdicts"] and not V[sh]["computed_before_verdicts"] and not V[ns]["scale"]
    assert [c["compared"] for c in V[ns]["checks"] if c["verdict"] == "MISSED"] == ["phi_max: B vs C"]
    ns_pos = next(x for x in V[ns]["runs"] if x["label"] == "A")["analysis"]["phi_positive_chi2_reduced"]
    nsL = next(x for x in r["scatter_study"]["L"][ns]["runs"] if x["label"] == "L 3,4")
    nsL2 = next(c for c in r["scatter_study"]["L2"][ns]["checks"] if c["compared"] == "mu_s: L2 1,2 vs L2 3,4")
    assert nsL["mu_2_err"] > 1 and nsL2["verdict"] == "MISSED"
    # "by the tolerances alone": every A/B/C check within its target for these two, not for the candidate;
    # on L or L2 every shared analysis misses a target
    for k in (ns, "shared_phi_floor"):
        assert all(c["within_target"] for c in V[k]["checks"] if c["verdict"] != "shared"), k
    assert not all(c["within_target"] for c in V[sh]["checks"] if c["verdict"] != "shared")
    for k in V:
        if V[k]["shape"] == "shared":
            assert any(not c["within_target"] for t in ("L", "L2") for c in r["scatter_study"][t][k]["checks"]
                       if c["verdict"] != "shared"), k
    claims = [
        "no DEM run: the stored points of A, B, C and of the scatter study's schedules L and L2 re-analysed, seconds of CPU",
        "μ_s of A 1 v 2, B 1 v 2, C 3 v 4 differ by " + ", ".join(d(sh, "mu_s: " + p) for p in pairs)
        + " (" + ", ".join(d(cur, "mu_s: " + p) for p in pairs) + " with the default analysis), φ_max by "
        + ", ".join(d(sh, "phi_max: " + p) for p in pairs) + " (" + ", ".join(d(cur, "phi_max: " + p) for p in pairs) + ")",
        f"one seed at 1 vs 2 threads by {d(sh, 'mu_s: seed 1, A (threads 1) vs B (threads 2)')} and "
        f"{d(sh, 'mu_s: seed 2, A (threads 1) vs B (threads 2)')} in μ_s",
        "μ_s A {:.4f}, B {:.4f}, C {:.4f}".format(*(runs[sh][k]["mu_s"] for k in "ABC"))
        + f" (A v C {sd(sh, 'mu_s: A vs C')}, B v C {sd(sh, 'mu_s: B vs C')}, beyond ±0.01), I_0 "
        + ", ".join(f"{runs[sh][k]['I_0']:.3f}" for k in "ABC")
        + f" (A v C {sd(sh, 'I_0: A vs C', '.3f')} against a target of {chk(sh, 'I_0: A vs C')['target']:.3f}, B v C "
        f"{sd(sh, 'I_0: B vs C', '.3f')} against {chk(sh, 'I_0: B vs C')['target']:.3f}), and φ_max B v C "
        f"{sd(sh, 'phi_max: B vs C')} against 2 errors of {2 * chk(sh, 'phi_max: B vs C')['combined_err']:.4f}",
        f"misses C 3 v 4 in μ_s ({sd('dense_slope', 'mu_s: C seed 3 vs seed 4')})",
        f"(`shared_no_scale`: the option's first version, whose verdicts were the first seen; the factors were added "
        f"because the positive Φ(I) form then fitted run A with χ²/dof {ns_pos:.0f},",
        f"but φ_max B v C ({sd(ns, 'phi_max: B vs C')} against {2 * chk(ns, 'phi_max: B vs C')['combined_err']:.4f}): μ_s "
        + ", ".join(f"{runs[ns][k]['mu_s']:.4f}" for k in "ABC")
        + f" (A v C {sd(ns, 'mu_s: A vs C')}, B v C {sd(ns, 'mu_s: B vs C')}), I_0 "
        + ", ".join(f"{runs[ns][k]['I_0']:.3f}" for k in "ABC")
        + f" (A v C {sd(ns, 'I_0: A vs C', '.3f')}, B v C {sd(ns, 'I_0: B vs C', '.3f')})",
        f"analysis keeps only I ≤ {nsL['mu_I_range'][1]:.2f} for the pair 3,4 (μ_2, I_0 undetermined) and L2's two pairs "
        f"differ by {nsL2['difference']:.4f} in μ_s".replace("-", "−"),
        "μ_s, μ_2, I_0 MET at every level of A, B, C (μ_s "
        + ", ".join(f"{runs['shared_unfloored'][k]['mu_s']:.4f}" for k in "ABC") + ")",
        f"only φ_max B v C misses ({sd('shared_phi_floor', 'phi_max: B vs C')} against "
        f"{2 * chk('shared_phi_floor', 'phi_max: B vs C')['combined_err']:.4f}), without any floor φ_max misses C 3 v 4 "
        f"({sd('shared_unfloored', 'phi_max: C seed 3 vs seed 4')}) and four more",
        f"L's seeds 1 v 2 in μ_s ({L['L']['mu_s: L 1,2 seed 1 vs seed 2']['difference']:.4f}) and L2's two pairs in μ_s "
        f"({L['L2']['mu_s: L2 1,2 vs L2 3,4']['difference']:.4f})".replace("-", "−"),
        f"(φ {min(phi[4][t] for t in low):.4f}–{max(phi[4][t] for t in low):.4f} at I ≤ 0.008 against "
        f"{min(phi[3][t] for t in low):.4f}–{max(phi[3][t] for t in low):.4f} for seed 3)",
        f"(differences of either sign, up to {max(abs(x) for x in diffs):.4f})",
        f"φ at I ≤ 0.008 scatters by {min(sds):.4f}–{max(sds):.4f}, while those points' own errors are "
        f"{min(owns):.4f}–{max(owns):.4f}",
        f"φ_max agree within {d(sh, 'phi_max: C seed 3 vs seed 4')} (shared shape), {d('floored', 'phi_max: C seed 3 vs seed 4')}"
        f" (per-seed fits) and {d('shared_phi_flat', 'phi_max: C seed 3 vs seed 4')} with the φ floor flat",
        f"per-seed μ_s scatter {real['mu_s']['seeds']['ratio']:.2f} times their stated error under the shared shape with "
        f"floors and φ_max {real['phi_max']['seeds']['ratio']:.2f} times; the runs' φ_max errors "
        f"({min(run_phi_err):.4f}–{max(run_phi_err):.4f}) are below the runs' spread ({real['phi_max']['runs']['sd']:.4f})",
        f"μ_s = {_pm(nb['mu_s'], nb['mu_s_err'], '.4f')}, μ_2 = {_pm(nb['mu_2'], nb['mu_2_err'], '.3f')}, "
        f"I_0 = {_pm(nb['I_0'], nb['I_0_err'], '.3f')}, b = {_pm(nb['mu_b'], nb['mu_b_err'], '.3f')}, "
        f"φ_max = {_pm(nb['phi_max'], nb['phi_max_err'], '.4f')}, a = {_pm(nb['phi_a'], nb['phi_a_err'], '.3f')}, the "
        f"positive form {nb['phi_max_positive']:.4f}/(1 + I/{nb['I_phi']:.3f}) (χ²/dof "
        f"{r['default_would_become'][sh]['phi_positive_chi2_reduced']:.2f}), A = {_pm(A['A'], A['A_err'], '.3f')}",
        f"only φ floored μ_s = {_pm(pf['mu_s'], pf['mu_s_err'], '.4f')}, μ_2 = {_pm(pf['mu_2'], pf['mu_2_err'], '.3f')}, "
        f"I_0 = {_pm(pf['I_0'], pf['I_0_err'], '.3f')} with the candidate's Φ(I)",
    ]
    assert pf["phi_max"] == nb["phi_max"] and pf["I_phi"] == nb["I_phi"]
    assert r["runs"]["A"]["file"] == "calibration.json" and V[sh]["error_floor"] == {"mu": 0.009, "phi": 0.0025}
    _assert_says(_flat(_doc("calibration.md")), claims, "docs/calibration.md", "calibration_shared_shape.json does")


def test_independent_tests_section_of_docs_calibration_is_the_record():
    """docs/calibration.md, "Independent tests": the runs D and E (their commands, environment,
    costs, steady points) and every check, verdict and constant it quotes are those of
    calibration_seeds56.json, calibration_rerun_machine2.json and calibration_shared_shape.json's
    "independent_tests", at the digits shown; E's points all differ from A's."""
    r = _load("calibration_shared_shape.json")
    T = r["independent_tests"]
    D, E = _load("calibration_seeds56.json"), _load("calibration_rerun_machine2.json")
    A = _load("calibration.json")
    flat = _flat(_doc("calibration.md"))

    def chk(run, key, name):
        return next(c for c in T[run]["variants"][key]["checks"] if c["compared"] == name)

    def sd(run, key, name, fmt=".4f"):
        return f"{chk(run, key, name)['difference']:+{fmt}}".replace("-", "−")

    def const(run, key, k):
        return T[run]["variants"][key]["run"][k]

    def missed(run, key):
        return [c["compared"] for c in T[run]["variants"][key]["checks"] if c["verdict"] == "MISSED"]

    for X, f in ((D, "calibration_seeds56.json"), (E, "calibration_rerun_machine2.json")):
        env = X["benchmark"]["environment"]
        assert X["commit"].startswith("e04e4a7") and X["date"].startswith("2026-12-18") and X["options"]["n_threads"] == 1
        assert env["cpu"] == "AMD EPYC" and env["cpus"] == 2
        assert env["packages"]["numpy"] == "2.4.6" and env["packages"]["numba"] == "0.68.1"
    assert D["options"]["seeds"] == [5, 6] and D["benchmark"]["command"] == "hopperfem calibrate --case seeds56.toml"
    assert E["options"]["seeds"] == A["options"]["seeds"] and E["benchmark"]["command"] == "hopperfem calibrate"
    key = lambda p: (p["seed"], p["target_I"])  # noqa: E731
    a = {key(p): p["mu"] for p in A["points"]}
    assert all(a[key(p)] != p["mu"] for p in E["points"]) and len(E["points"]) == len(A["points"])
    assert E["wall_friction"] == A["wall_friction"]
    cur, sh = "current", "shared"
    assert missed("D", cur) == ["mu_s: D seed 5 vs seed 6"] and missed("D", sh) == []
    assert len(missed("E", cur)) == 12 and missed("E", sh) == ["mu_s: seed 2, B (threads 2) vs E (threads 1)"]
    floor_mu = ("floored", "shared_no_scale", "shared", "dense_slope", "shared_phi_flat")
    no_floor = ("current", "shared_unfloored", "shared_phi_floor")
    assert set(floor_mu) | set(no_floor) == set(T["E"]["variants"])
    for k in floor_mu:
        assert T["E"]["variants"][k]["summary"]["runs"] == dict.fromkeys(("mu_s", "mu_2", "I_0", "phi_max"), "MET"), k
    for k in no_floor:
        assert {"I_0: A vs E", "I_0: B vs E", "I_0: C vs E", "mu_2: C vs E"} <= set(missed("E", k)), k
    for k, v in T["D"]["variants"].items():
        assert (missed("D", k) == []) == (k not in ("current", "shared_phi_flat")), k
    assert missed("D", "shared_phi_flat") == ["phi_max: B vs D"]
    for run in ("D", "E"):
        assert all(v["summary_four_runs"]["all"] == "MISSED" for v in T[run]["variants"].values())
    ce, cd = T["E"]["variants"][cur]["run"], T["D"]["variants"][cur]["run"]
    mu_runs = lambda k: [x for x in T["D"]["variants"][k]["spread"]["mu_s"]["values"]] + [const("E", k, "mu_s")]  # noqa: E731
    assert T["E"]["variants"][sh]["spread"]["mu_s"]["runs"] == ["A", "B", "C", "E"]
    I0_cur = T["D"]["variants"][cur]["spread"]["I_0"]["values"] + [ce["I_0"]]
    claims = [
        f"(2 cores; numpy {D['benchmark']['environment']['packages']['numpy']}, numba "
        f"{D['benchmark']['environment']['packages']['numba']}, the record's `benchmark.environment`)",
        f"{D['benchmark']['cpu_seconds']:.0f} s CPU, {D['benchmark']['wall_seconds']:.0f} s wall with the kernels' compilation), "
        f"{D['steady_points']['steady']} of {D['steady_points']['total']} points steady",
        f"{E['steady_points']['steady']} of {E['steady_points']['total']} steady, {E['benchmark']['cpu_seconds']:.0f} s CPU, "
        f"{E['benchmark']['wall_seconds']:.0f} s wall",
        f"(μ_s {cd['mu_s']:.4f}, A v D {sd('D', cur, 'mu_s: A vs D')}) and misses D's seeds 5 v 6 in μ_s "
        f"({sd('D', cur, 'mu_s: D seed 5 vs seed 6')})",
        f"On E it misses 12 checks: its Jop fit gives μ_s {ce['mu_s']:.4f} (A v E {sd('E', cur, 'mu_s: A vs E')}, within ±0.01) "
        f"but μ_2 = {_pm(ce['mu_2'], ce['mu_2_err'], '.3f')} and I_0 = {_pm(ce['I_0'], ce['I_0_err'], '.3f')}, "
        f"{100 * (ce['I_0'] / A['I_0'] - 1):.0f} % above A's {A['I_0']:.3f} (A v E {sd('E', cur, 'I_0: A vs E', '.3f')} "
        f"against a target of {chk('E', cur, 'I_0: A vs E')['target']:.3f})",
        f"(seeds 5 v 6 {sd('D', sh, 'mu_s: D seed 5 vs seed 6')} in μ_s; μ_s A, B, C v D "
        + ", ".join(sd("D", sh, f"mu_s: {x} vs D") for x in "ABC") + ")",
        f"(μ_s {const('E', sh, 'mu_s'):.4f}, A v E {sd('E', sh, 'mu_s: A vs E')}; I_0 {const('E', sh, 'I_0'):.3f}, "
        f"A v E {sd('E', sh, 'I_0: A vs E', '.3f')})",
        f"2 of B (2 threads) against E's seed 2 in μ_s ({sd('E', sh, 'mu_s: seed 2, B (threads 2) vs E (threads 1)')})",
        ", ".join(f"{x:.4f}" for x in mu_runs(sh)) + f" (A–E) under the candidate, range {max(mu_runs(sh)) - min(mu_runs(sh)):.4f}",
        ", ".join(f"{x:.4f}" for x in mu_runs(cur)) + f" under the default, range {max(mu_runs(cur)) - min(mu_runs(cur)):.4f}, "
        "with I_0 " + ", ".join(f"{x:.3f}" for x in I0_cur),
    ]
    _assert_says(flat, claims, "docs/calibration.md", "the independent test records do")


# --- README.md, "Benchmarks": each row quotes the records it names at the digits shown, with the
# commit and the date they carry.

def _benchmark_rows():
    """README's benchmark table: {command: its result and target cells}."""
    rows = _table((ROOT / "README.md").read_text(), "| benchmark | command | result | target |")
    cells = [[c.strip() for c in row.strip("|").split(" | ")] for row in rows]
    assert all(len(c) == 4 for c in cells)
    return {c[1].strip("`"): f"{c[2]} | {c[3]}" for c in cells}


def _commit_and_date(name):
    rec = _load(name) if name.endswith(".json") else None
    if rec is None:
        import re

        m = re.search(r"^Provenance: commit ([0-9a-f]{7,40}), date (\d{4}-\d\d-\d\d)", (RESULTS / name).read_text(), re.M)
        return m.group(1)[:7], m.group(2)
    prov = rec.get("provenance", rec)
    return prov["commit"][:7], prov["date"][:10]


def _range(values, fmt=".0f"):
    return f"{min(values):{fmt}}–{max(values):{fmt}}"


def _dem_bed():
    r, busy = _load("dem_bed.json"), _load("dem_bed_busy.json")
    m = r["machine"]
    assert busy["provenance"]["commit"].endswith("-dirty") and busy["machine"]["busy_processes"] == 0
    per = {n: r["results"][n]["ratios_per_repeat"] for n in ("5000", "20000")}
    ratio = {n: r["results"][n]["ratios"] for n in ("5000", "20000")}
    assert r["results"]["5000"]["liggghts_credited"] == "liggghts_serial_skin0.25d"
    assert r["results"]["20000"]["liggghts_credited"] == "liggghts_serial_skin0.5d"
    assert (m["busy_processes"], m["threading_layer"], r["params"]["steps"]) == (0, "omp", 2000)
    loads = [m["load_before"][0]] + [x[0] for x in m["load_after_each_size"]]

    def listed(xs):
        return ", ".join(f"{x:.2f}" for x in xs)

    m2 = _load("dem_bed_machine2.json")
    R2, mm2 = m2["results"], m2["machine"]
    assert all(R2[n]["liggghts_credited"] == "liggghts_serial_skin0.25d" for n in ("5000", "20000"))
    assert m2["params"]["steps"] == 2000 and mm2["busy_processes"] == 0 and m2["params"]["threads"] == [1, 2]
    assert mm2["threading_layer"] == "omp" and mm2["fixed_threads_also"]
    assert all(R2[n]["ratios"]["ours_1_over_liggghts_cpu"] < 2.0 for n in ("5000", "20000"))  # "MISSED"
    assert all(R2[n]["ratios"]["speedup_2_threads_wall"] >= 1.8 for n in ("5000", "20000"))  # "MET"
    loads2 = [mm2["load_before"][0]] + [x[0] for x in mm2["load_after_each_size"]]
    return ["dem_bed.json", "dem_bed_busy.json", "dem_bed_machine2.json"], [
        f"nothing else running, load {min(loads2):.2f}–{max(loads2):.2f}, `benchmarks/results/dem_bed_machine2.*`",
        f"1 thread **{R2['5000']['ratios']['ours_1_over_liggghts_cpu']:.2f}×** LIGGGHTS at N = 5,000 (per repeat "
        f"{listed(R2['5000']['ratios_per_repeat']['ours_1_over_liggghts_cpu'])}), "
        f"**{R2['20000']['ratios']['ours_1_over_liggghts_cpu']:.2f}×** at N = 20,000 "
        f"({listed(R2['20000']['ratios_per_repeat']['ours_1_over_liggghts_cpu'])}), LIGGGHTS credited with its faster skin "
        "(0.25 d at both): MISSED",
        f"2 threads with the measured thread choice **{R2['5000']['ratios']['speedup_2_threads_wall']:.2f}×** our 1 thread "
        f"at N = 5,000 ({listed(R2['5000']['ratios_per_repeat']['speedup_2_threads_wall'])}) and "
        f"**{R2['20000']['ratios']['speedup_2_threads_wall']:.2f}×** at N = 20,000 "
        f"({listed(R2['20000']['ratios_per_repeat']['speedup_2_threads_wall'])}): ≥ 1.8 idle MET",
        f"nothing else running (load {min(loads):.2f}–{max(loads):.2f})",
        f"N = 5,000: 1 thread **{ratio['5000']['ours_1_over_liggghts_cpu']:.2f}×** LIGGGHTS in CPU time (per repeat "
        f"{listed(per['5000']['ours_1_over_liggghts_cpu'])}; LIGGGHTS faster at 0.25 d), 2 threads with the measured "
        f"thread choice {ratio['5000']['speedup_2_threads_wall']:.2f}× our 1 thread (per repeat "
        f"{listed(per['5000']['speedup_2_threads_wall'])}), 2 fixed threads {ratio['5000']['speedup_2_threads_fixed_wall']:.2f}×",
        f"N = 20,000: 1 thread **{ratio['20000']['ours_1_over_liggghts_cpu']:.2f}×** (per repeat "
        f"{listed(per['20000']['ours_1_over_liggghts_cpu'])}; LIGGGHTS faster at 0.5 d), measured thread choice "
        f"{ratio['20000']['speedup_2_threads_wall']:.2f}× (per repeat {listed(per['20000']['speedup_2_threads_wall'])}), "
        f"2 fixed threads {ratio['20000']['speedup_2_threads_fixed_wall']:.2f}×",
        f"({r['provenance']['commit'][:7]}, {r['provenance']['date'][:10]}, `benchmarks/results/dem_bed.*`)",
        f"busy machine (load {_range(busy['machine']['load_before'] + busy['machine']['load_after'])}, N = 5,000, "
        f"{busy['provenance']['commit'][:7]}-dirty, {busy['provenance']['date'][:10]}, `dem_bed_busy.*`): 2 fixed threads "
        f"{busy['results']['5000']['ratios']['speedup_2_threads_fixed_wall']:.2f}× one thread, the measured choice "
        f"{busy['results']['5000']['ratios']['speedup_2_threads_wall']:.2f}×"]


def _dem_walls():
    new = _load("dem_walls.json")
    assert (new["n_particles"], new["params"]["n_around"], new["params"]["threads"]) == (15000, 48, 1)
    assert not new["provenance"]["commit"].endswith("dirty")
    listed = lambda xs: ", ".join(f"{x:.2f}" for x in xs)  # noqa: E731
    m2 = _load("dem_walls_machine2.json")
    assert (m2["n_particles"], m2["params"]["n_around"], m2["params"]["threads"]) == (15000, 48, 1)
    assert m2["ratio_mesh_to_analytic_cpu"] > 1.3  # "MISSED"
    return ["dem_walls.json", "dem_walls_machine2.json"], [
        f"`benchmarks/results/dem_walls_machine2.*`): **{m2['ratio_mesh_to_analytic_cpu']:.2f}** in CPU time (per repeat "
        f"{listed(m2['ratio_per_repeat_cpu'])}): MISSED",
        f"**{new['ratio_mesh_to_analytic_cpu']:.2f}** in CPU time (per repeat {listed(new['ratio_per_repeat_cpu'])}), "
        f"wall-clock {new['ratio_mesh_to_analytic']:.2f} (per repeat {listed(new['ratio_per_repeat'])}), the two "
        f"measured side by side in one run",
        f"load {new['load_before'][0]:.1f} → {new['load_after'][0]:.1f} on {new['cpus']} cores"]


def _compile_workloads():
    r = _load("compile_time.json")
    w = {x["workload"]: x for x in r["results"]}
    for x in w.values():
        assert x["compile_cpu_s"] == x["cold"]["cpu_s"] - x["warm"]["cpu_s"]
    return w["simulation"], w["compare_quick"]


def _compile_time():
    sim, cq = _compile_workloads()
    r = _load("compile_time.json")
    base = {x["workload"]: x for x in r["baseline"]["results"]}
    bs, bq = base["simulation"], base["compare_quick"]
    for x in (sim, cq, bs, bq):
        assert x["compile_cpu_s"] == sorted(x["repeats_compile_cpu_s"])[1] and len(x["repeats_compile_cpu_s"]) == 3
    load = r["meta"]["loadavg_start"][0], r["meta"]["loadavg_end"][0]
    old = _flat((RESULTS / "compile_time_73bae7a.md").read_text())
    for token in ("| 213 | 94–100 |", "**all 289: 309 s user CPU**"):
        assert token in old, token
    return ["compile_time.json"], [
        f"one 1-thread Simulation **{sim['compile_cpu_s']:.1f} s** of compilation ({sim['cold']['cpu_s']:.1f} s cold "
        f"against {sim['warm']['cpu_s']:.1f} s warm)",
        f"on a tiny case, **{cq['compile_cpu_s']:.1f} s** ({cq['cold']['cpu_s']:.1f} against {cq['warm']['cpu_s']:.1f}): "
        f"**{'MET' if cq['compile_cpu_s'] <= 60 else 'MISSED'}**",
        f"({r['provenance']['commit'][:7]}, {r['provenance']['date'][:10]}, AMD EPYC, load {load[0]:.1f}–{load[1]:.1f}",
        f"(`--baseline`), {r['baseline']['commit'][:7]}, whose step loops compile all three pair kernels: "
        f"{bs['compile_cpu_s']:.1f} s and {bq['compile_cpu_s']:.1f} s",
        "from 213 s to 94–100 s and the DEM-heavy test set cold to 309 s user CPU"]


def _dem_discharge():
    new, mid, old = _load("dem_discharge.json"), _load("dem_discharge_682e71c.json"), _load("dem_discharge_4c18362.json")
    m2 = _load("dem_discharge_machine2.json")
    r2 = {1e3 * x["outlet_m"]: x["ratio_discharge_to_rest"] for x in m2["results"]}
    assert (m2["meta"]["grains"], m2["meta"]["threads"]) == (5000, 1)
    verdict = " and ".join(f"D = {D} mm {'MET' if r2[D] <= 1.2 else 'MISSED'}" for D in (20, 40))
    r = {1e3 * x["outlet_m"]: x["ratio_discharge_to_rest"] for x in new["results"]}
    m = [x["ratio_discharge_to_rest"] for x in mid["results"]]
    o = [x["ratio_discharge_to_rest"] for x in old["results"]]
    assert (new["meta"]["grains"], new["meta"]["threads"]) == (5000, 1)
    assert all(x["n_escaped"] == 0 for x in new["results"])
    rest = [x["median"]["rest"]["ms_per_step"] for x in new["results"]]
    rest_mid = [x["median"]["rest"]["ms_per_step"] for x in mid["results"]]
    lig_now = _load("dem_bed.json")["results"]["5000"]["runs"]["liggghts_serial_skin0.25d"]["psps_cpu"]
    lig_then = _load("dem_bed_run7_1916.json")["results"]["5000"]["runs"]["liggghts_serial"]["psps_cpu"]
    return ["dem_discharge.json", "dem_discharge_682e71c.json", "dem_discharge_4c18362.json", "dem_discharge_machine2.json"], [
        f"{m2['provenance']['commit'][:7]}, {m2['provenance']['date'][:10]}, a clean clone, the dem_walls benchmark on the other core, "
        f"`benchmarks/results/dem_discharge_machine2.*`): **{r2[20]:.2f} (D = 20 mm), {r2[40]:.2f} (D = 40 mm)**: {verdict}",
        f"**{r[20]:.2f} (D = 20 mm), {r[40]:.2f} (D = 40 mm)**",
        f"{m[0]:.2f} / {m[1]:.2f} at {mid['provenance']['code_commit']} and {o[0]:.2f} / {o[1]:.2f} with a list rebuild "
        f"per outlet crossing at {old['provenance']['code_commit']}",
        f"step cost at rest is {rest[0] / rest_mid[0]:.1f}× that of 2026-12-12 (LIGGGHTS on the settled bed "
        f"{lig_then / lig_now:.1f}× slower too"]


def _averaging():
    r = _load("averaging_bench.json")
    ba = r["before_after_same_process"]
    col, fcc = ba["settled_column"], ba["dense_fcc"]
    new = r["profile"]["dense_fcc_2_snapshots"]["new"]
    return ["averaging_bench.json"], [
        f"(load {_range([r['case']['load_average_before'], r['case']['load_average_after']])})",
        f"**{col['before_cpu_seconds']:.1f} → {col['after_cpu_seconds']:.1f}** "
        f"(×{col['before_cpu_seconds'] / col['after_cpu_seconds']:.2f})",
        f"**{fcc['before_cpu_seconds']:.1f} → {fcc['after_cpu_seconds']:.1f}** "
        f"(×{fcc['before_cpu_seconds'] / fcc['after_cpu_seconds']:.2f})",
        f"≈ {col['after_cpu_seconds'] / 2:.1f} s / {fcc['after_cpu_seconds'] / 2:.1f} s wall on 2 idle cores (CPU / 2) "
        f"— targets not met",
        f"{100 * new['kernels_cpu']['segment_pass'] / new['total_cpu']:.0f} % of the time is the contact",
        f"peak {r['case']['peak_rss_mb']:.0f} MB"]


def _git_text(commit, name):
    """A results file's text as commit ``commit`` of this repository holds it."""
    import subprocess

    return subprocess.run(["git", "show", f"{commit}:benchmarks/results/{name}"], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout


def _flow_scaling_numbers():
    """The steady-solve record (one tree, no ``--compare-tree``) and the ladder record: rows by
    size, the fitted exponents, PARDISO's profile entry at 101k, the assembly share of the wall
    time, the load and the ladder's cases."""
    import numpy as np

    r, ladder = _load("flow_scaling.json"), _load("flow_ladder.json")
    assert r["compared_tree"] is None and all(x["code"] == "current" for x in r["rows"])
    by = {x["size"]: x for x in r["rows"]}
    cur = [by[s] for s in (0.001, 0.002, 0.004)]
    n = np.log([x["n_unknowns"] for x in cur])
    order = {k: np.polyfit(n, np.log([x[k] for x in cur]), 1)[0] for k in ("solve_cpu_time", "solve_wall_time")}
    (pardiso,) = [p for p in cur[0]["profile_top"]
                  if p["function"].startswith("linalg.py:") and p["function"].endswith("(_call)")]
    share = [100 * x["assembly_time"] / x["solve_wall_time"] for x in cur]
    load = _range([r["machine"]["load_average_before"][0], r["machine"]["load_average_after"][0]], ".1f")
    cases = {(c["case"], c["outlet_width"]): c for c in ladder["cases"]}
    return r, by, cur, order, pardiso, share, load, cases


def _flow_scaling():
    r, by, cur, order, pardiso, share, load, cases = _flow_scaling_numbers()
    md = _flat((RESULTS / "flow_scaling.md").read_text())
    big, wedge = by[0.001], cases["wedge30", 0.02]
    assert f"| PARDISO (`linalg.py` `_call`: 1 analysis + {big['factorizations']} factorizations/solves, " in md
    assert all(c["converged"] for k, c in cases.items() if k[0] in ("wedge30", "cone30"))
    assert all(len(c["level_elements"]) == 3 for c in cases.values())
    assert cases["silo_issue21", 0.31]["converged"] and not cases["silo_issue21", 1.1]["converged"]
    assert not any(a["converged"] for a in cases["silo_issue21", 1.1]["attempts"] if a["level"] == 2)
    finest = wedge["attempts"][-1]
    assert abs(finest["discharge_rate"] / big["discharge_rate"] - 1) < 1e-12
    # "the discharge bitwise the previous record's", "every attempt's solves and W bitwise"
    before = {x["size"]: x for x in _git_record("b37c47b", "flow_scaling.json")["rows"] if x["code"] == "current"}
    assert all((before[s]["linear_solves"], before[s]["discharge_rate"]) == (x["linear_solves"], x["discharge_rate"])
               for s, x in by.items())
    old = _git_record("3eeacbe", "flow_ladder.json")["cases"]
    assert [[(a["linear_solves"], a["discharge_rate"]) for a in c["attempts"]] for c in old] == \
        [[(a["linear_solves"], a["discharge_rate"]) for a in c["attempts"]] for c in _load("flow_ladder.json")["cases"]]

    def row(x, k):
        return (f"{x['n_unknowns'] / 1e3:{k}}k {x['solve_cpu_time']:.1f} s CPU ({x['solve_wall_time']:.0f} s wall)")

    m2 = _load("flow_scaling_machine2.json")
    b2 = {x["size"]: x for x in m2["rows"]}[0.001]
    e2 = m2["time_exponent_vs_unknowns"]["current: wedge30 pardiso"]["solve_total_time"]
    assert b2["solve_wall_time"] == sorted(b2["repeat_wall_times"])[1] and m2["compared_tree"] is None
    assert b2["discharge_rate"] == pytest.approx(big["discharge_rate"], rel=1e-12) and b2["linear_solves"] == big["linear_solves"]
    verdict = ("< 30 s MISSED" if b2["solve_wall_time"] >= 30 else "< 30 s MET") + (
        ", assembly ≤ 25 % and the exponent MET" if b2["assembly_time"] <= 0.25 * b2["solve_wall_time"] and e2 <= 1.1 else "")
    return ["flow_scaling.json", "flow_ladder.json", "flow_scaling_machine2.json"], [
        f"{b2['n_unknowns'] / 1e3:.0f}k unknowns **{b2['solve_wall_time']:.1f} s wall** (repeats "
        + ", ".join(f"{x:.1f}" for x in b2["repeat_wall_times"]) + f"), assembly {b2['assembly_time']:.1f} s "
        f"({100 * b2['assembly_time'] / b2['solve_wall_time']:.0f} %), linear solve {b2['linear_solve_time']:.1f} s; "
        f"wall ∝ unknowns^{e2:.2f}: {verdict}",
        f"load {load}, 1 thread, one process per solve): {big['n_unknowns'] / 1e3:.0f}k unknowns "
        f"**{big['solve_cpu_time']:.1f} s CPU** ({big['solve_wall_time']:.0f} s wall), {row(by[0.002], '.0f')}, "
        f"{row(by[0.004], '.1f')}; {' / '.join(str(x['linear_solves']) for x in cur)} linear solves",
        f"CPU ∝ unknowns^{order['solve_cpu_time']:.2f} (wall ^{order['solve_wall_time']:.2f})",
        f"at {big['n_unknowns'] / 1e3:.0f}k PARDISO {pardiso['tottime']:.1f} s of the CPU ({big['factorizations']} "
        f"factorizations), {big['solve_cpu_time'] / big['linear_solves']:.2f} s CPU per linear solve",
        f"the 101k wedge sequenced in {finest['linear_solves']} solves, {wedge['cpu_time']:.1f} s CPU with its coarse "
        f"levels (cold {big['solve_cpu_time']:.1f}), same W",
        f"100k unknowns < 30 s wall (not met: {big['solve_wall_time']:.0f} s wall, {big['solve_cpu_time']:.0f} s CPU)",
        f"assembly ≤ 25 % (met: {_range(share)} % of wall at every size)"]


def _law_cost_tables():
    """law_cost.json (gamma 2.5, the three smaller meshes, three laws), law_cost_arclength.json
    (gamma 2.5, the refined meshes, local and dilatant) and law_cost_unstabilized.json (gamma 0,
    the smaller meshes, local and dilatant): {(case, size, law): summary row} each, with what the
    docs say of them checked on the records."""
    def table(name):
        return {(x["case"], x["size"], x["law"]): x for x in _load(name)["summary"]}

    t, at, ut = table("law_cost.json"), table("law_cost_arclength.json"), table("law_cost_unstabilized.json")
    assert _load("law_cost.json")["arguments"]["stabilization"] == 2.5
    assert _load("law_cost_arclength.json")["arguments"]["stabilization"] == 2.5
    assert _load("law_cost_unstabilized.json")["arguments"]["stabilization"] == 0.0
    assert all(r["stabilization"] == 2.5 for r in _load("law_cost.json")["rows"] if r["law"] == "dilatant")
    assert all(r["stabilization"] == 0.0 for r in _load("law_cost_unstabilized.json")["rows"] if r["law"] == "dilatant")
    small = {("cone30", 0.003), ("wedge30", 0.004), ("wedge30", 0.002)}
    assert {k[:2] for k in t} == {k[:2] for k in ut} == small and {k[:2] for k in at} == {("cone30", 0.001),
                                                                                          ("wedge30", 0.0011)}
    assert {k[2] for k in at} == {k[2] for k in ut} == {"local", "dilatant"}
    assert all(t[k]["converged"] for k in t if k[2] in ("local", "dilatant"))
    assert not any(t[k]["converged"] for k in t if k[2] == "nonlocal")
    assert [k[:2] for k in t if k[2] == "nonlocal_dilatant" and t[k]["converged"]] == [("cone30", 0.003),
                                                                                      ("wedge30", 0.004)]
    assert "100 outer iterations" in t["cone30", 0.003, "nonlocal"]["error"] + t["wedge30", 0.004, "nonlocal"]["error"]
    assert "outer iteration 15 failed" in t["wedge30", 0.002, "nonlocal"]["error"]
    assert "100 outer iterations" in t["wedge30", 0.002, "nonlocal_dilatant"]["error"]
    assert not at["cone30", 0.001, "dilatant"]["converged"] and not at["wedge30", 0.0011, "dilatant"]["converged"]
    assert ut["cone30", 0.003, "dilatant"]["converged"] and not ut["wedge30", 0.004, "dilatant"]["converged"]
    assert not ut["wedge30", 0.002, "dilatant"]["converged"]
    return t, at, ut


def _stop(row, fmt=None):
    import re

    text = re.search(r"stopped at ([0-9.]+) of the law", row["error"]).group(1)
    return text if fmt is None else f"{float(text):{fmt}}"


def _law_cost():
    t, at, ut = _law_cost_tables()

    def cpu(row, fmt=".1f"):
        return f"{row['cpu_seconds']:{fmt}}"

    def x(row, fmt=".1f"):
        return f"{row['cpu_vs_local']:{fmt}}×"

    laws = ("local", "dilatant", "nonlocal", "nonlocal_dilatant")
    c3 = {law: t["cone30", 0.003, law] for law in laws}
    w7 = {law: t["wedge30", 0.004, law] for law in laws}
    w27 = {law: t["wedge30", 0.002, law] for law in laws}

    def nld(row):
        assert row["converged"] or "100 outer iterations" in row["error"]
        return (f"nonlocal on the dilatant law {'converged ' if row['converged'] else ''}{cpu(row, '.0f')} s "
                f"({x(row, '.0f')})" + ("" if row["converged"] else " fails (100 outer iterations)"))

    nonlocal_x = [r["cpu_vs_local"] for r in (c3, w7, w27) for r in (r["nonlocal"], r["nonlocal_dilatant"])]
    ac, al = at["cone30", 0.001, "dilatant"], at["cone30", 0.001, "local"]
    aw, awl = at["wedge30", 0.0011, "dilatant"], at["wedge30", 0.0011, "local"]
    assert "pseudo-arclength" in ac["error"] and "pseudo-arclength" in aw["error"]
    uc, uw7, uw27 = ut["cone30", 0.003, "dilatant"], ut["wedge30", 0.004, "dilatant"], ut["wedge30", 0.002, "dilatant"]
    load = _law_cost_loads()
    return ["law_cost.json", "law_cost_arclength.json", "law_cost_unstabilized.json"], [
        f"{_load('law_cost.json')['provenance']['date'][:10]}, a clean clone, 1 thread, load {load['law_cost']}, "
        "the dilatant law with the comparison's "
        f"pressure-jump stabilization (gamma {_load('law_cost.json')['arguments']['stabilization']:g})",
        f"cone30 {c3['local']['n_unknowns'] / 1e3:.1f}k local {cpu(c3['local'])} s, dilatant **converged "
        f"{cpu(c3['dilatant'])} s ({x(c3['dilatant'])})**, W {c3['dilatant']['discharge_rate']:.4f} vs "
        f"{c3['local']['discharge_rate']:.4f} kg/s, nonlocal {cpu(c3['nonlocal'], '.0f')} s "
        f"({x(c3['nonlocal'], '.0f')}) fails (100 outer iterations), {nld(c3['nonlocal_dilatant'])}",
        f"wedge30 {w7['local']['n_unknowns'] / 1e3:.1f}k local {cpu(w7['local'])} s, dilatant **converged "
        f"{cpu(w7['dilatant'])} s ({x(w7['dilatant'])})**, nonlocal {cpu(w7['nonlocal'], '.0f')} s "
        f"({x(w7['nonlocal'], '.0f')}) fails (100 outer iterations), {nld(w7['nonlocal_dilatant'])}",
        f"{w27['local']['n_unknowns'] / 1e3:.0f}k local {cpu(w27['local'])} s, dilatant **converged "
        f"{cpu(w27['dilatant'])} s ({x(w27['dilatant'])})**, W {w27['dilatant']['discharge_rate']:.2f} vs "
        f"{w27['local']['discharge_rate']:.2f}, nonlocal {cpu(w27['nonlocal'], '.0f')} s ({x(w27['nonlocal'], '.0f')}) "
        f"fails (outer iteration {w27['nonlocal']['outer_iterations']:.0f}), {nld(w27['nonlocal_dilatant'])} "
        "(`benchmarks/results/law_cost.*`",
        f"stop at folds of the solution branch (docs/flow.md): cone30 {ac['n_unknowns'] / 1e3:.0f}k at "
        f"{_stop(ac)}, {cpu(ac)} s CPU ({x(ac)} local {cpu(al)} s), wedge30 {aw['n_unknowns'] / 1e3:.0f}k at "
        f"{_stop(aw)}, {cpu(aw, '.0f')} s CPU ({x(aw)} local {cpu(awl, '.0f')} s); nonlocal and the ~100k cone not run",
        f"without the stabilization ({_load('law_cost_unstabilized.json')['provenance']['commit'][:7]}, load "
        f"{load['law_cost_unstabilized']}, `law_cost_unstabilized.*`) the dilatant law converges on the 3.2k cone only "
        f"({cpu(uc)} s, {x(uc)}, W {uc['discharge_rate']:.4f} kg/s), its path stops at {_stop(uw7, '.2f')} on the 7.6k "
        f"wedge and at {_stop(uw27)} on the 27k",
        f"MISSED (dilatant {x(w27['dilatant'])} at 27k against ≤ 1.5×; the nonlocal laws "
        f"{min(nonlocal_x):.0f}–{max(nonlocal_x):.0f}×; no converged ~100k solve of any new law)"]


def _law_cost_loads():
    """The load ranges the law_cost records' conditions give ("load average 3.3-4.2"), as the
    docs write them ("3.3–4.2")."""
    import re

    out = {}
    for name in ("law_cost", "law_cost_unstabilized"):
        cond = _load(f"{name}.json")["conditions"]
        assert cond in (RESULTS / f"{name}.md").read_text()
        lo, hi = re.search(r"load average ([\d.]+)-([\d.]+) \(1-minute", cond).groups()
        out[name] = f"{lo}–{hi}"
    return out


def _sweep_speedup():
    r = _load("sweep_speedup.json")
    assert r["n_cases"] == 16 and r["failed"] == {"1": 0, "2": 0}
    return ["sweep_speedup.json"], [
        f"{r['wall_time_1_worker_s']:.1f} s → {r['wall_time_2_workers_s']:.1f} s, speed-up {r['speedup']:.2f} (load "
        f"{_range(r['load_average_before'] + r['load_average_after'])}"]


def _liggghts():
    r = _load("liggghts_crosscheck.json")
    p, lg, d = r["project"], r["liggghts"], r["rate_difference"]
    assert r["n_particles"] == 4459 and r["options"]["mode"] == "remove"
    return ["liggghts_crosscheck.json"], [
        f"W {p['rate']:.4f} ± {p['rate_error']:.4f} vs {lg['rate']:.4f} ± {lg['rate_error']:.4f} kg/s "
        f"({100 * d['relative']:.1f} %, {d['in_sigmas']:.1f} σ)".replace("(-", "(−"),
        f"settled ρ_b {p['bulk_density']:.0f} ± {p['bulk_density_error']:.0f} vs {lg['bulk_density']:.0f} ± "
        f"{lg['bulk_density_error']:.0f} kg/m³",
        f"CPU per particle-step {1e6 * p['cpu_per_particle_step']:.2f} vs {1e6 * lg['cpu_per_particle_step']:.2f} µs"]


def _calibration_row():
    A = _load("calibration.json")
    b = A["benchmark"]
    others = {o["label"]: o["constants"]["mu_s"] for o in A["reproducibility"]["others"]}
    idle = _load("calibration_time_idle.json")
    t = idle["timing"]
    assert all(a == b for a, b in idle["same_as_record"].values())
    quick = _load("calibration_quick_time.json")
    cost = _load("calibration_cost.json")
    assert cost["default_new"]["cpu_seconds"] < 180 and cost["bitwise"]
    return ["calibration.json", "calibration_time_idle.json", "calibration_quick_time.json", "calibration_cost.json"], [
        f"`--quick` {quick['timing']['cpu_seconds']:.0f} s CPU ({quick['timing']['wall_seconds']:.0f} s wall at load "
        f"{float(quick['conditions'].split('load average ')[1].split()[0]):.1f}",
        f"{b['cpu_seconds']:.0f} s CPU ({b['wall_seconds']:.0f} s wall, load {b['load_average_at_end'][0]:.0f}) at "
        f"{b['commit'][:7]}, {b['date'][:10]}",
        f"{idle['provenance']['commit']}: {t['cpu_seconds']:.0f} s CPU, {t['wall_seconds']:.0f} s wall",
        f"rheometer {t['stages']['rheometer']['cpu_seconds']:.0f} s, wall cell {t['stages']['wall_cell']['cpu_seconds']:.0f} s, "
        f"h_stop {t['stages']['h_stop']['cpu_seconds']:.0f} s",
        f"MET, {cost['default_new']['cpu_seconds']:.0f} s CPU measured at load "
        f"{cost['default_new']['load_average_at_end'][0]:.0f}",
        f"{cost['quick_median_cpu_seconds']['base']:.1f} → {cost['quick_median_cpu_seconds']['new']:.1f} s CPU, "
        f"{cost['quick_ratio_of_medians_new_over_base']:.2f}×",
        f"μ_s {A['mu_s']:.3f}/{others['threads 2']:.3f}/{others['seeds 3,4']:.3f}"]


def _wall_cell_steady():
    r = _load("wall_cell_steady.json")
    p500 = r["runs"][0]
    s = p500["summary"]
    assert p500["label"] == "P 500 Pa, 6 d" and len(p500["seeds"]) == 4
    return ["wall_cell_steady.json"], [
        f"{r['processes']} processes: {r['wall_seconds']:.0f} s wall, "
        f"{sum(run['cpu_seconds'] for run in r['runs']):.0f} s CPU in all, {p500['cpu_seconds']:.0f} s CPU for the 500 Pa run",
        f"at 500 Pa μ_w = {s['all']['mean']:.3f} (sd {s['all']['sd']:.3f}), {s['rolling']['n']} of {s['n_steady']} "
        "levels rolling"]


BENCHMARK_ROWS = {
    "python benchmarks/dem_bed.py --threading-layer omp --fixed-threads": _dem_bed,
    "python benchmarks/dem_walls.py": _dem_walls,
    "python benchmarks/compile_time.py": _compile_time,
    "python benchmarks/dem_discharge.py": _dem_discharge,
    "python benchmarks/averaging_bench.py --baseline DIR": _averaging,
    "python benchmarks/flow_scaling.py --sizes 0.001 0.002 0.004 --cases wedge30 --solvers pardiso --profile":
        _flow_scaling,
    "python benchmarks/law_cost.py --sizes cone30=0.003 wedge30=0.004,0.002 --stabilization 2.5": _law_cost,
    "python benchmarks/sweep_speedup.py": _sweep_speedup,
    "python benchmarks/liggghts_crosscheck.py": _liggghts,
    "hopperfem calibrate --out DIR": _calibration_row,
    "PYTHONPATH=. python benchmarks/wall_cell_steady.py": _wall_cell_steady,
}


def test_every_benchmark_row_is_checked():
    assert sorted(_benchmark_rows()) == sorted(BENCHMARK_ROWS)


@pytest.mark.parametrize("command", sorted(BENCHMARK_ROWS))
def test_readme_benchmark_row_quotes_its_records(command):
    """The row's numbers are its records' at the digits shown, and the row names each record's
    commit and date."""
    import fnmatch
    import re

    cell = _benchmark_rows()[command]
    records, claims = BENCHMARK_ROWS[command]()
    for name in records:
        commit, date = _commit_and_date(name)
        assert commit in cell and date in cell, f"{name}: commit {commit}, date {date} not in the row"
        assert any(fnmatch.fnmatch(name, Path(c).name) for c in re.findall(r"`([^`]+)`", cell)), f"{name} not cited"
    _assert_says(cell, claims, "the README row", "the records do")


# --- docs/dem.md and docs/dem_walls_benchmark.md: the settled-bed and wall benchmarks' records.

def _doc(name):
    return (ROOT / "docs" / name).read_text()


def test_dem_bed_runs_table_of_docs_dem_walls_benchmark_is_the_records():
    """The runs table: each run still on file (1, 3, 4, 4b, 5, 7) has its load, CPU and wall ratios
    and 2-thread speed-ups at the digits shown; runs 2 and 6 are named by the commit whose
    ``dem_bed.*`` held them."""
    rows = {r.split(" | ")[0].strip("| "): r for r in _table(_doc("dem_walls_benchmark.md"), "| run (file) | engine |")}
    assert len(rows) == 8
    for run, name in (("1", "dem_bed_run1_tbb"), ("3", "dem_bed_run3_omp"), ("4", "dem_bed_run4_omp"),
                      ("4b", "dem_bed_run5_lead_1740"),
                      ("5", "dem_bed_run5_1809"), ("7", "dem_bed_run7_1916")):
        (row,) = [r for k, r in rows.items() if k.startswith(f"{run} (`{name}`")]
        rec = _load(f"{name}.json")
        m, res = rec["machine"], rec["results"]
        assert f"{m['load_before'][0]:.2f} / {m['load_after'][0]:.2f}" in row, (name, row)
        r5, r20 = res["5000"]["ratios"], res["20000"]["ratios"]
        for r in (r5, r20):
            assert f"{r['ours_1_over_liggghts_cpu']:.2f} ({r['ours_1_over_liggghts_wall']:.2f})" in row, (name, row)
        assert f"{r5['speedup_2_threads_wall']:.2f} / {r20['speedup_2_threads_wall']:.2f}" in row, (name, row)
        code = rec["provenance"].get("code_commit", "")
        assert code[:7] in row.split(" | ")[1] or not code.isalnum()
    assert "`dem_bed` at ad19158, in git" in rows["2 (`dem_bed` at ad19158, in git)"]
    assert "6 (`dem_bed` at c9cb8a7, in git)" in rows


def test_dem_bed_run3_detail_table_is_its_record():
    res = _load("dem_bed_run3_omp.json")["results"]
    names = {"ours, 1 thread": "ours_1", "ours, 2 threads": "ours_2", "LIGGGHTS 3.8 serial": "liggghts_serial"}
    rows = []
    for N in ("5000", "20000"):
        for label, key in names.items():
            run = res[N]["runs"][key]
            rows.append(f"| {N} | {label} | {run['psps_wall']:.2e} | {run['psps_cpu']:.2e} | "
                        f"{run.get('contacts', '')} |".replace("e+0", "e").replace(" |  |", " | |"))
    assert _table(_doc("dem_walls_benchmark.md"), "| N | run | wall | CPU | contacts |") == rows


def test_dem_walls_table_of_docs_dem_walls_benchmark_is_the_records():
    (row,) = _table(_doc("dem_walls_benchmark.md"), "| code | analytic [CPU ms/step] |")
    r = _load("dem_walls.json")
    c = r["median_cpu_ms_per_step"]
    assert row.startswith(f"| {r['provenance']['commit'][:7]} ")
    assert (f"| {c['analytic']:.2f} | {c['mesh']:.2f} | **{r['ratio_mesh_to_analytic_cpu']:.2f}** "
            f"({', '.join(f'{x:.2f}' for x in r['ratio_per_repeat_cpu'])}) | {r['ratio_mesh_to_analytic']:.2f} "
            f"({', '.join(f'{x:.2f}' for x in r['ratio_per_repeat'])}) | `benchmarks/results/dem_walls.*` |") in row
    flat = _flat(_doc("dem_walls_benchmark.md"))
    p, builds, timed = r["params"], r["list_builds_timed"], r["params"]["steps"] * r["params"]["repeats"]
    per = r["ratio_per_repeat_cpu"]
    assert f"{r['triangles']} triangles" in flat and f"{r['n_particles']:,} spheres" in flat
    assert (f"{p['extra_settle']:g} s more settling after the pour (`--extra-settle`). {p['warmup']} untimed steps" in flat
            and f"then {p['repeats']} segments of {p['steps']} steps alternating" in flat)
    assert (f"in a clean clone of {r['provenance']['commit'][:7]}, nice 5, load average {r['load_before'][0]:.1f} "
            f"before and {r['load_after'][0]:.1f} after") in flat and r["provenance"]["date"][:10] in flat
    assert f"its repeats spread over {min(per):.2f}–{max(per):.2f} at that load" in flat
    assert f"Target ≤ 1.3: **not met** ({r['ratio_mesh_to_analytic_cpu']:.2f})" in flat
    assert r["ratio_mesh_to_analytic_cpu"] > 1.3
    assert (builds["analytic"], builds["mesh"]) == (0, 12)
    assert f"rebuilt its pair and wall lists {builds['mesh']} times in the {timed} timed steps, the analytic one not at all" in flat
    w = r["wall_contacts"]
    assert f"({w['mesh']} mesh and {w['analytic']} analytic wall contacts at the end)" in flat
    old = _load("dem_walls_68bee07.json")
    assert old["provenance"]["code_commit"] == "68bee07" and "`benchmarks/results/dem_walls_68bee07.*`" in flat


def test_settled_bed_paragraphs_of_docs_dem_are_the_records():
    """docs/dem.md: the thread paragraph and "Busy-machine record" quote dem_bed_busy.json, "Latest
    record" dem_bed.json; the quiet-machine table's second figures are dem_bed_run7_1916.json (the
    first, run 6, is in git only)."""
    flat = _flat(_doc("dem.md"))
    rec = _load("dem_bed_busy.json")
    res = rec["results"]["5000"]
    per, ratio, runs = res["ratios_per_repeat"], res["ratios"], res["runs"]

    def rng(xs):
        return f"{min(xs):.2f}–{max(xs):.2f}"

    def listed(xs):
        return ", ".join(f"{x:.2f}" for x in xs)

    lig, lig5 = runs["liggghts_serial_skin0.25d"], runs["liggghts_serial_skin0.5d"]
    claims = [
        f"two fixed threads ran at **{rng(per['speedup_2_threads_fixed_wall'])}×** one thread (wall time, per repeat), "
        f"the measured choice at {rng(per['speedup_2_threads_wall'])}×",
        f"({lig['listed_pairs']:,} listed pairs, as ours; 0.5 d lists {lig5['listed_pairs']:,})",
        f"its CPU time for the 2000 steps {min(lig['cpu_s']):.2f}–{max(lig['cpu_s']):.2f} s against "
        f"{min(lig5['cpu_s']):.2f}–{max(lig5['cpu_s']):.2f} s at 0.5 d",
        f"**{ratio['ours_1_over_liggghts_cpu']:.2f}× in CPU time** (per repeat {listed(per['ours_1_over_liggghts_cpu'])}), "
        f"{ratio['ours_1_over_liggghts_wall']:.2f}× in wall time ({listed(per['ours_1_over_liggghts_wall'])}:",
        f"the measured thread choice: {ratio['speedup_2_threads_wall']:.2f}× one thread "
        f"({listed(per['speedup_2_threads_wall'])}); two fixed threads {ratio['speedup_2_threads_fixed_wall']:.2f}× "
        f"({listed(per['speedup_2_threads_fixed_wall'])})",
    ]
    _assert_says(flat, claims, "docs/dem.md", "dem_bed_busy.json does")
    idle = _load("dem_bed.json")["results"]
    lig = idle["5000"]["runs"]["liggghts_serial_skin0.25d"]
    i_claims = [
        f"**{idle['5000']['ratios']['ours_1_over_liggghts_cpu']:.2f}×** at N = 5,000 (per repeat "
        f"{listed(idle['5000']['ratios_per_repeat']['ours_1_over_liggghts_cpu'])}) and "
        f"**{idle['20000']['ratios']['ours_1_over_liggghts_cpu']:.2f}×** at N = 20,000 "
        f"({listed(idle['20000']['ratios_per_repeat']['ours_1_over_liggghts_cpu'])})",
        f"{idle['5000']['ratios']['speedup_2_threads_wall']:.2f}× one thread at N = 5,000 "
        f"({listed(idle['5000']['ratios_per_repeat']['speedup_2_threads_wall'])}) and "
        f"{idle['20000']['ratios']['speedup_2_threads_wall']:.2f}× at N = 20,000 "
        f"({listed(idle['20000']['ratios_per_repeat']['speedup_2_threads_wall'])}); two fixed threads "
        f"{idle['5000']['ratios']['speedup_2_threads_fixed_wall']:.2f}× and "
        f"{idle['20000']['ratios']['speedup_2_threads_fixed_wall']:.2f}×",
        f"({lig['listed_pairs']:,} listed pairs against {idle['5000']['runs']['liggghts_serial_skin0.5d']['listed_pairs']:,} at",
        f"(135,720 against {idle['20000']['runs']['liggghts_serial_skin0.25d']['listed_pairs']:,} listed pairs)",
        f"ranged over {min(lig['cpu_s']):.2f}–{max(lig['cpu_s']):.2f} s at 0.25 d",
    ]
    assert idle["20000"]["runs"]["liggghts_serial_skin0.5d"]["listed_pairs"] == 135720
    _assert_says(flat, i_claims, "docs/dem.md", "dem_bed.json does")
    wb = _flat(_doc("dem_walls_benchmark.md"))
    assert (f"one thread {idle['5000']['ratios']['ours_1_over_liggghts_cpu']:.2f}× and "
            f"{idle['20000']['ratios']['ours_1_over_liggghts_cpu']:.2f}× in CPU time at N = 5,000 / 20,000; at load "
            f"8–15, `dem_bed_busy.*`, {ratio['ours_1_over_liggghts_cpu']:.2f}×") in wb

    assert abs(rec["params"]["steps"] - 2000) == 0 and abs(lig["listed_pairs"] - runs["ours_1"]["listed_pairs"]) < 10
    r7 = _load("dem_bed_run7_1916.json")["results"]
    rows = _table(_doc("dem.md"), "| N | ours 1 thread | ours 2 threads |")
    for row, N in zip(rows, ("5000", "20000")):
        r = r7[N]
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[0] == N
        second = [c.split(" / ")[1].split(" ")[0].strip("*") for c in cells[1:]]
        assert second == [f"{r['runs'][k]['psps_wall']:.2e}".replace("e+0", "e") for k in ("ours_1", "ours_2",
                                                                                           "liggghts_serial")] + [
            f"{r['ratios']['ours_1_over_liggghts_wall']:.2f}", f"{r['ratios']['speedup_2_threads_wall']:.2f}"]


def test_liggghts_crosscheck_of_docs_liggghts_is_the_records():
    r = _load("liggghts_crosscheck.json")
    load = "4-6"  # the notes' load, the table's and the paragraph's
    p, lg = r["project"], r["liggghts"]
    rho_s = r["options"]["grain"]["particle_density"]
    d, db = r["rate_difference"], r["bulk_density_difference"]

    def pct(x):
        return f"{100 * x:.1f} %".replace("-", "−")

    rows = [f"| discharge rate W [kg/s] | {p['rate']:.4f} ± {p['rate_error']:.4f} | {lg['rate']:.4f} ± "
            f"{lg['rate_error']:.4f} | {pct(d['relative'])} = {d['in_sigmas']:.1f} combined σ |",
            f"| settled bulk density ρ_b [kg/m³] | {p['bulk_density']:.0f} ± {p['bulk_density_error']:.0f} (φ = "
            f"{p['bulk_density'] / rho_s:.3f}) | {lg['bulk_density']:.0f} ± {lg['bulk_density_error']:.0f} (φ = "
            f"{lg['bulk_density'] / rho_s:.3f}) | {pct(db['relative'])} = {db['in_sigmas']:.1f} combined σ |",
            f"| CPU per particle-step [µs] | {1e6 * p['cpu_per_particle_step']:.2f} | "
            f"{1e6 * lg['cpu_per_particle_step']:.2f} | LIGGGHTS / project = "
            f"{lg['cpu_per_particle_step'] / p['cpu_per_particle_step']:.1f} |",
            f"| wall time per particle-step [µs] | {1e6 * p['wall_per_particle_step']:.2f} | "
            f"{1e6 * lg['wall_per_particle_step']:.2f} | (machine at load {load.replace('-', '–')}) |"]
    text = _doc("liggghts.md")
    assert _table(text, "| | project DEM | LIGGGHTS 3.8 | difference |") == rows
    assert f"load average {load} " in " ".join(r["notes"])
    assert f"load average was {load.replace('-', '–')} during the run" in _flat(text)
    flat = _flat(text)
    settle, discharge = (r["options"][k] / r["dt"] for k in ("settle_time", "discharge_time"))
    assert f"code of commit {r['commit']}, {r['date'][:10]}, dt = {r['dt'] * 1e5:.2f}·10⁻⁵ s" in flat
    assert f"about {round(settle, -1):.0f} settling and {round(discharge, -1):.0f} discharge steps" in flat
    assert (f"{p['particle_steps'] / 1e6:.1f} (project) and {lg['particle_steps'] / 1e6:.1f} (LIGGGHTS) million "
            f"particle-steps") in flat
    assert f"{p['seconds']['compile']:.0f} s of wall time on that machine" in flat
    v = _load("validation/liggghts_crosscheck_cone30.json")
    vp, vl, vd = v["details"]["project"], v["details"]["liggghts"], v["details"]
    assert (f"(commit {v['provenance']['commit'][:7]}, {v['provenance']['date'][:10]}): project {vp['rate']:.4f} ± "
            f"{vp['rate_error']:.4f} kg/s against LIGGGHTS' {vl['rate']:.4f} ± {vl['rate_error']:.4f} kg/s "
            f"({100 * v['relative_error']:.1f} %, {vd['rate_difference']['in_sigmas']:.1f} combined σ), ρ_b "
            f"{vp['bulk_density']:.0f} ± {vp['bulk_density_error']:.0f} against {vl['bulk_density']:.0f} ± "
            f"{vl['bulk_density_error']:.0f} kg/m³ ({vd['bulk_density_difference']['in_sigmas']:.1f} σ)") in flat
    # "the same values as this record, to the last bit or within 1 ulp" (the records of two machines: the engines'
    # trajectories are the same, the rate's numpy post-processing can differ in the last bit)
    assert (vl["rate"], vl["bulk_density"]) == pytest.approx((lg["rate"], lg["bulk_density"]), rel=1e-15, abs=0)
    assert (vp["rate"], vp["bulk_density"]) == pytest.approx((p["rate"], p["bulk_density"]), rel=1e-15, abs=0)
    first = _git_record("d5937c7", "liggghts_crosscheck.json")
    assert (first["liggghts"]["rate"], first["liggghts"]["bulk_density"]) == (lg["rate"], lg["bulk_density"])
    assert f"had the project at {first['project']['rate']:.4f} ± {first['project']['rate_error']:.4f} kg/s" in flat


def test_law_cost_table_of_docs_flow_is_the_records():
    """docs/flow.md, "Cost of each law": each table row is its record's (law_cost.json for the
    three smaller meshes, law_cost_arclength.json for the refined ones) at the digits shown (CPU
    seconds with one decimal below 100 s, whole seconds above); the profile sentence and the
    unstabilized paragraph are law_cost.json's and law_cost_unstabilized.json's."""
    t, at, ut = _law_cost_tables()
    records = {"law_cost": t, "law_cost_arclength": at}

    def s(x):
        return f"{x:.1f}" if x < 100 else f"{x:.0f}"

    rows = _table(_doc("flow.md"), "| case | unknowns | record | local CPU [s] (W) |")
    assert len(rows) == 5
    seen = set()
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        case, n, rec = cells[0], int(cells[1]), records[cells[2]]
        (size,) = {k[1] for k, v in rec.items() if k[0] == case and v["n_unknowns"] == n}
        seen.add((case, size))
        loc, dil, nl, nld = (rec.get((case, size, law)) for law in ("local", "dilatant", "nonlocal", "nonlocal_dilatant"))
        W = f"{loc['discharge_rate']:.4f}" if case == "cone30" else f"{loc['discharge_rate']:.2f}"
        assert cells[3].startswith(f"{s(loc['cpu_seconds'])} ({W}"), row
        assert cells[4].startswith(f"{s(dil['cpu_seconds'])} ({dil['cpu_vs_local']:.1f}x), "), row
        if dil["converged"]:
            Wd = f"{dil['discharge_rate']:.4f}" if case == "cone30" else f"{dil['discharge_rate']:.2f}"
            assert f"converged: W {Wd}" in cells[4], row
        else:
            assert cells[4].endswith(f"fails at {_stop(dil, '.2f')}"), row
        for cell, r in ((cells[5], nl), (cells[6], nld)):
            if r is None:
                assert cell == "not run", row
            elif r["converged"]:
                Wn = f"{r['discharge_rate']:.4f}" if case == "cone30" else f"{r['discharge_rate']:.2f}"
                assert cell.startswith(f"{s(r['cpu_seconds'])} ({r['cpu_vs_local']:.0f}x), converged: W {Wn}"), row
                assert cell.endswith(f", {r['outer_iterations']:.0f} outer iterations"), row
            else:
                assert cell.startswith(f"{s(r['cpu_seconds'])} ({r['cpu_vs_local']:.0f}x), fails"), row
                reason = ("100 outer iterations" if "100 outer iterations" in r["error"]
                          else f"outer iteration {r['outer_iterations']:.0f}")
                assert reason in r["error"] and reason in cell, row
    assert seen == {k[:2] for k in t} | {k[:2] for k in at}
    prof = {(x["case"], x["size"], x["law"]): x["profile"] for x in _load("law_cost.json")["rows"]}
    uprof = {(x["case"], x["size"], x["law"]): x["profile"] for x in _load("law_cost_unstabilized.json")["rows"]}

    def ls(key):
        return prof[key]["linear_solves"]

    w7, w27, c3 = ("wedge30", 0.004), ("wedge30", 0.002), ("cone30", 0.003)
    pw7, pw27, pc3 = (prof[k + ("dilatant",)] for k in (w7, w27, c3))
    assert pw7["path_rejected"] == pc3["path_rejected"] == 0 and pw27["path_rejected"] == 1
    assert prof[w7 + ("nonlocal",)]["stages"]["fluidity"] == prof[c3 + ("nonlocal",)]["stages"]["fluidity"] == 100
    uc, u7, u27 = ut[c3 + ("dilatant",)], ut[w7 + ("dilatant",)], ut[w27 + ("dilatant",)]
    assert "pseudo-arclength" in u7["error"] and "Newton failed from there to 0.01562" in u27["error"]
    assert [a["to"] for a in uprof[w27 + ("dilatant",)]["dilatancy_path"]] == [0.25, 0.125, 0.0625, 0.03125, 0.015625]
    up7 = uprof[w7 + ("dilatant",)]
    spread = [x["wall_seconds"] / x["cpu_seconds"] for x in ut.values()]
    _assert_says(_flat(_doc("flow.md")), [
        f"the dilatant solve takes {ls(w7 + ('dilatant',))} / {ls(w27 + ('dilatant',))} linear solves on the 7.6k / "
        f"27k wedge against the local law's {ls(w7 + ('local',))} / {ls(w27 + ('local',))} ({pw7['path_attempts']} path "
        f"steps; {pw27['path_attempts']}, {pw27['path_rejected']} of them rejected), {ls(c3 + ('dilatant',))} against "
        f"{ls(c3 + ('local',))} on the cone ({pc3['path_attempts']} path steps); the nonlocal solve "
        f"{ls(c3 + ('nonlocal',))} and {ls(w7 + ('nonlocal',))} in its 100 outer iterations on the cone and the 7.6k "
        f"wedge, {ls(w27 + ('nonlocal',))} in the {prof[w27 + ('nonlocal',)]['stages']['fluidity']} it reaches on the "
        f"27k wedge; on the dilatant law {ls(c3 + ('nonlocal_dilatant',))} and {ls(w7 + ('nonlocal_dilatant',))} in "
        f"{t[c3 + ('nonlocal_dilatant',)]['outer_iterations']:.0f} and {t[w7 + ('nonlocal_dilatant',)]['outer_iterations']:.0f} "
        f"outer iterations ({t[c3 + ('nonlocal_dilatant',)]['step_halvings']:.0f} and "
        f"{t[w7 + ('nonlocal_dilatant',)]['step_halvings']:.0f} step halvings) on the cone and the 7.6k wedge, "
        f"{ls(w27 + ('nonlocal_dilatant',))} in its {t[w27 + ('nonlocal_dilatant',)]['outer_iterations']:.0f} on the "
        "27k wedge.",
        f"local and dilatant, load {_law_cost_loads()['law_cost_unstabilized']}, wall times "
        f"{min(spread):.1f}–{max(spread):.1f} times the CPU times) only the 3160-unknown cone converges: local "
        f"{ut[c3 + ('local',)]['cpu_seconds']:.1f} s CPU, dilatant {uc['cpu_seconds']:.1f} s ({uc['cpu_vs_local']:.1f}x), "
        f"W {uc['discharge_rate']:.4f} kg/s; the 7.6k wedge's path stops at {_stop(u7)} of the law "
        f"({u7['cpu_seconds']:.1f} s, {u7['cpu_vs_local']:.1f}x; {up7['path_rejected']} of {up7['path_attempts']} path "
        f"steps rejected, the pseudo-arclength corrector fails), the 27k wedge's at {_stop(u27)}: Newton fails the first "
        f"path step down to 1/64 of the law ({u27['cpu_seconds']:.1f} s, {u27['cpu_vs_local']:.1f}x).",
        f"the path stops at {_stop(u7)} of the law on the 7.6k-unknown wedge (4 / 1 mm) and at {_stop(u27)} on the 27k "
        f"one (Newton fails the first path step down to 1/64 of the law)",
        "its 3160-unknown cone converges)",
    ], "docs/flow.md", "law_cost.json and law_cost_unstabilized.json do")
    for doc in ("flow.md", "coupling.md", "fluidity.md"):  # the removed record is not cited
        assert "law_cost_stabilized_cone30_3k" not in _doc(doc)


def test_docs_fluidity_says_the_nonlocal_law_cost_rows_fail():
    """docs/fluidity.md: "With the calibrated constants of the law-cost benchmark the nonlocal solve
    does not converge on wedge30 (`benchmarks/results/law_cost.json`...)": no wedge30 nonlocal row
    of the record converged."""
    t, _, _ = _law_cost_tables()
    rows = [v for k, v in t.items() if k[0] == "wedge30" and k[2] == "nonlocal"]
    assert len(rows) == 2 and not any(r["converged"] for r in rows)
    assert ("With the calibrated constants of the law-cost benchmark the nonlocal solve does not converge on wedge30 "
            "(`benchmarks/results/law_cost.json`, docs/flow.md).") in _flat(_doc("fluidity.md"))

def test_ladder_table_of_docs_meshing_is_the_records():
    """docs/meshing.md, "Refinement ladders": each row's level sizes, starts, linear solves, finest
    W and total CPU are flow_ladder.json's; the wedge paragraph compares it with flow_scaling.json."""
    import math

    ladder = _load("flow_ladder.json")
    rows = _table(_doc("meshing.md"), "| case | level 0 | level 1 | level 2 (finest) |")
    assert len(rows) == len(ladder["cases"]) == 4
    by = {}
    for c in ladder["cases"]:
        label = f"silo 2W = {c['outlet_width']:.2f}" if c["case"] == "silo_issue21" else c["case"]
        by[label] = c
    for row in rows:
        cells = [x.strip() for x in row.strip("|").split(" | ")]
        c = by[cells[0]]
        total = c["cpu_time"]
        assert cells[4] == (f"{total:.1f} s" if total < 100 else f"{total:.0f} s"), row
        for level, cell in enumerate(cells[1:4]):
            tries = [a for a in c["attempts"] if a["level"] == level]
            assert cell.startswith(f"{c['level_elements'][level]:,}"), row
            for a in tries:
                if a["converged"]:
                    assert f"{a['linear_solves']}" in cell, (row, a)
                else:
                    assert "fails" in cell, (row, a)
        last = [a for a in c["attempts"] if a["level"] == 2 and a["converged"]]
        if last:
            W = last[0]["discharge_rate"]
            assert any(f in cells[3] for f in (f"W {W:.5f}", f"W {W!r}")), row
    scaling = {(x["code"], x["size"]): x for x in _load("flow_scaling.json")["rows"]}
    cold = scaling["current", 0.001]
    finest = by["wedge30"]["attempts"][-1]
    assert cold["n_elements"] == by["wedge30"]["level_elements"][-1]
    assert f"{by['wedge30']['level_elements'][-1]:,} ({cold['n_unknowns']:,} unknowns)" in rows[2]
    flat = _flat(_doc("meshing.md"))
    rel = abs(finest["discharge_rate"] / cold["discharge_rate"] - 1)
    assert (f"the cold solve's discharge to {rel:.0e} (relative; {cold['discharge_rate']!r} cold) with "
            f"{finest['linear_solves']} instead of {cold['linear_solves']} linear solves, {finest['cpu_time']:.1f} s CPU, "
            f"{by['wedge30']['cpu_time']:.1f} s with the two coarse levels against {cold['solve_cpu_time']:.1f} s cold"
            ) in flat
    assert (f"the {cold['n_unknowns']:,}-unknown wedge30 in {finest['linear_solves']} linear solves from the coarser "
            f"solution against {cold['linear_solves']} cold") in flat
    W = [a["discharge_rate"] for a in by["cone30"]["attempts"]]
    q = (W[1] - W[0]) / (W[2] - W[1])
    assert (f"W = {W[0]:.5f}, {W[1]:.5f}, {W[2]:.5f} kg/s, extrapolated {W[2] + (W[2] - W[1]) / (q - 1):.4f}, order "
            f"{math.log2(q):.2f}.") in flat


def test_sweep_speedup_section_of_docs_sweeps_is_the_record():
    r = _load("sweep_speedup.json")
    text = _doc("sweeps.md")
    assert _table(text, "| workers | wall time, median of 3 [s] |") == [
        f"| 1 | {r['wall_time_1_worker_s']:.1f} | {r['median_case_time_1_worker_s']:.1f} |",
        f"| 2 | {r['wall_time_2_workers_s']:.1f} | {r['median_case_time_2_workers_s']:.1f} |"]
    flat = _flat(text)
    assert f"Speed-up **{r['speedup']:.2f}**. All {r['n_cases']} cases converged in every run" in flat
    assert r["failed"] == {"1": 0, "2": 0}
    assert (f"agree to {r['max_relative_difference_discharge_1_vs_2']:.1e} (relative)" in flat and
            f"(load average {_range(r['load_average_before'] + r['load_average_after'])} before and after" in flat)
    assert f"(commit {r['provenance']['commit'][:7]}, {r['provenance']['date'][:10]}" in flat


def test_main_job_time_quoted_in_the_readme_quick_start():
    """README, quick start: "17 min 34 s on a fresh clone of 1c42865 with the dilatant law at load
    5.5–6.5 (...), the run itself 606 s of that" is compare_wedge30.json's provenance, and the
    paragraph quotes no other run time (the earlier ones, 07e0332, 7343e08, 410c6ec, had no record:
    CHANGELOG.md)."""
    import re

    rec = _load("compare_wedge30.json")
    prov = rec["provenance"]
    minutes, seconds = divmod(round(prov["wall_time_s"]), 60)
    includes = prov["wall_time_includes"]
    run = re.search(r"\((\d+) s of it the run itself\)", includes).group(1)
    load = re.search(r"at load ([\d.]+)-([\d.]+):", includes).groups()
    beside = includes.split(": ", 1)[1]
    assert "venv creation, pip install, numba's first compilation" in includes
    flat = _flat((ROOT / "README.md").read_text())
    assert (f"(`benchmarks/results/compare_wedge30.json`): {minutes} min {seconds:02d} s on a fresh clone of "
            f"{prov['commit'][:7]} with the {rec['model']} law at load {load[0]}–{load[1]} ({beside}), the run "
            f"itself {run} s of that; earlier timings") in flat
    quick = flat.split("## Quick start", 1)[1].split("```", 1)[0]
    assert re.findall(r"\d+ min \d+ s", quick) == [f"{minutes} min {seconds:02d} s"], "an unrecorded run time"


def test_compile_time_sentence_of_the_readme_is_the_record():
    """README: "about N s of CPU for a first single-thread `Simulation`, M s for the kernels of the
    main job (`compile_time.md`) and ~25 s more for a first multi-thread run (`compile_time_73bae7a.md`)"."""
    sim, cq = _compile_workloads()
    md = _flat((RESULTS / "compile_time_73bae7a.md").read_text())
    assert "| ~25 (18 + 7), cached |" in md
    flat = _flat((ROOT / "README.md").read_text())
    assert (f"about {sim['compile_cpu_s']:.0f} s of CPU for a first single-thread `Simulation`, {cq['compile_cpu_s']:.0f} s "
            "for the kernels of the main job (`benchmarks/results/compile_time.md`) and ~25 s more for a first "
            "multi-thread run (`benchmarks/results/compile_time_73bae7a.md`)") in flat


def test_flow_scaling_paragraph_of_docs_flow_is_the_record():
    """docs/flow.md, "The current record": the same numbers as README's row, from flow_scaling.json
    (and its Markdown's profile table), and the ladder's sequenced 101k wedge from flow_ladder.json."""
    r, by, cur, order, pardiso, share, load, cases = _flow_scaling_numbers()
    big, wedge = by[0.001], cases["wedge30", 0.02]
    finest = wedge["attempts"][-1]
    md = _flat((RESULTS / "flow_scaling.md").read_text())
    assert (f"| PARDISO (`linalg.py` `_call`: 1 analysis + {big['factorizations']} factorizations/solves, "
            f"{pardiso['calls']} calls) | {pardiso['tottime']:.1f} |") in md
    assert f"| solve in all | {big['solve_cpu_time']:.1f} |" in md
    flat = _flat(_doc("flow.md"))
    assert (f"(`benchmarks/results/flow_scaling.md`, {r['provenance']['commit'][:7]}, {r['provenance']['date'][:10]}, "
            f"one tree with `--profile`, load {load}): {big['n_unknowns'] / 1e3:.0f}k unknowns {big['solve_cpu_time']:.1f} s "
            f"CPU ({big['solve_wall_time']:.0f} s wall), {by[0.002]['n_unknowns'] / 1e3:.0f}k "
            f"{by[0.002]['solve_cpu_time']:.1f} s, {by[0.004]['n_unknowns'] / 1e3:.1f}k {by[0.004]['solve_cpu_time']:.1f} s, "
            f"with {' / '.join(str(x['linear_solves']) for x in cur)} linear solves; CPU ∝ "
            f"unknowns^{order['solve_cpu_time']:.2f} over 7.6k–101k. At 101k PARDISO's {big['factorizations']} "
            f"factorizations are {pardiso['tottime']:.1f} s of the CPU: a linear solve costs "
            f"{big['solve_cpu_time'] / big['linear_solves']:.2f} s CPU, {pardiso['tottime'] / big['factorizations']:.2f} s "
            f"of it PARDISO") in flat
    rel = abs(finest["discharge_rate"] / big["discharge_rate"] - 1)
    assert (f"solves the 101k wedge in {finest['linear_solves']} linear solves from the 2 mm level's solution, "
            f"{wedge['cpu_time']:.1f} s CPU with both coarse levels against {big['solve_cpu_time']:.1f} s cold, the same "
            f"W to {rel:.0e} (relative)") in flat
    # the previous record it points to holds the compiled-scatter comparison the paragraph quotes
    assert "| of which the scatter into the reduced pattern [s] | 4.6 (" in _flat(_git_text("b37c47b", "flow_scaling.md"))


# --- docs/averaging.md: the kernel-width sweep and the benchmark.

def test_width_sweep_of_docs_averaging_is_the_record():
    r = _load("averaging_width_sweep.json")
    rows = r["rows"]
    dem = [x for x in rows if x["case"].startswith("dem")]
    expected = [f"| {x['kernel']} | {x['width_over_d']:g} | {x['rho_b']:.1f} | {x['sigma_zz_5d']:.1f} | "
                f"{100 * x['balance_error']:.2f} % | {100 * x['hydrostatic_dev']:.1f} % |" for x in dem]
    text = _doc("averaging.md")
    assert _table(text, "| kernel | w/d | ρ_b (our DEM) |") == expected
    flat = _flat(text)
    at = {(x["case"][:3], x["kernel"], x["width_over_d"]): x for x in rows}
    s5 = [x["sigma_zz_5d"] for x in rows]
    g1 = at["dem", "gaussian", 1.0], at["lig", "gaussian", 1.0]
    assert f"(recorded at commit {r['provenance']['commit'][:7]}, {r['provenance']['date'][:10]}, on the stored columns" in flat
    assert f"({min(s5):.1f}–{max(s5):.1f} Pa in both columns, spread {100 * (max(s5) / min(s5) - 1):.1f} %)" in flat
    assert (f"(ρ_b {g1[0]['rho_b']:.0f} vs {g1[1]['rho_b']:.0f} kg/m³, σ_zz(5d) {g1[0]['sigma_zz_5d']:.1f} vs "
            f"{g1[1]['sigma_zz_5d']:.1f} Pa at w = d)") in flat
    assert all(round(x["height_over_d"]) == 11 for x in rows)  # "Both settled columns are 11 d tall"
    for k in ("gaussian", "lucy", "heaviside"):  # "flat between d/2 and d (<= 0.1 %)"
        for c in ("dem", "lig"):
            assert round(100 * abs(at[c, k, 1.0]["rho_b"] / at[c, k, 0.5]["rho_b"] - 1), 1) <= 0.1
    roll = {k: 100 * (at["dem", k, 2.0]["rho_b"] / at["dem", k, 1.0]["rho_b"] - 1) for k in ("gaussian", "lucy")}
    assert (f"roll-off ({roll['gaussian']:.1f} % Gaussian, {roll['lucy']:.1f} % Lucy, against w = d)"
            .replace("(-", "(−").replace(", -", ", −")) in flat
    dev2 = [100 * x["hydrostatic_dev"] for x in dem if x["width_over_d"] == 2.0]
    assert f"deviates by {min(dev2):.0f}–{max(dev2):.0f} %" in flat
    assert f"(≤ {100 * max(x['balance_error'] for x in rows):.1f} %)" in flat


def test_benchmark_section_of_docs_averaging_is_the_record():
    r = _load("averaging_bench.json")
    text = _doc("averaging.md")
    col, fcc = r["settled_column_case"], r["case"]
    rows = _table(text, "| configuration | contacts | wall [s] (loaded) |")
    assert rows == [
        f"| real settled packing (DEM column of tests/data tiled 5×5) | {col['n_contacts_per_snapshot']:,} + "
        f"{col['n_wall_contacts_per_snapshot']:,} floor | {col['seconds']:.1f} | {col['cpu_seconds']:.1f} | "
        f"{col['cpu_seconds'] / 2:.1f} | — |".replace(",", " "),
        f"| dense FCC stress case (coordination ≈ 9) | {fcc['n_contacts_per_snapshot']:,} + "
        f"{fcc['n_wall_contacts_per_snapshot']} floor | {fcc['seconds']:.1f} | {fcc['cpu_seconds']:.1f} | "
        f"{fcc['cpu_seconds'] / 2:.1f} | {fcc['peak_rss_mb']:.0f} MB (incl. the 50 snapshots) |".replace(",", " ")]
    flat = _flat(text)
    ba, prof = r["before_after_same_process"], r["profile"]["dense_fcc_2_snapshots"]
    assert (f"(`benchmarks/results/averaging_bench.{{md,json}}`, commit {r['provenance']['commit'][:7]}, "
            f"{r['provenance']['date'][:10]}, load average {fcc['load_average_before']:.1f} → "
            f"{fcc['load_average_after']:.1f};") in flat
    assert (f"settled packing {ba['settled_column']['before_cpu_seconds']:.1f} → "
            f"{ba['settled_column']['after_cpu_seconds']:.1f} CPU s, FCC {ba['dense_fcc']['before_cpu_seconds']:.1f} → "
            f"{ba['dense_fcc']['after_cpu_seconds']:.1f} CPU s") in flat
    new = prof["new"]
    assert (f"contact segments {new['kernels_cpu']['segment_pass']:.2f} of {new['total_cpu']:.2f}" in flat and
            f"the particle pass with gradients {new['kernels_cpu']['point_source_pass (with gradients)']:.2f}, Python "
            f"driver {new['driver_cpu']:.2f}" in flat)
    sc = r["scaling"]

    def chain(xs, key, fmt):
        return " → ".join(f"{x[key]:{fmt}}" for x in xs)

    def ratios(xs, key, fmt=".2f"):
        return " → ".join("1" if k == 0 else f"{x[key] / xs[0][key]:{fmt}}" for k, x in enumerate(xs))

    rows = _table(text, "| varied | particles | points | CPU [s] | CPU ratio | size ratio |")
    size = {"points": "n_points", "particles": "n_particles", "both": "n_points"}
    for row, (name, xs) in zip(rows, sc.items()):
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert cells[0] == name
        assert cells[3] == chain(xs, "cpu_seconds", ".2f") and cells[4] == ratios(xs, "cpu_seconds"), row
        assert cells[5] == ratios(xs, size[name]), row
    assert len(rows) == 3
    pts, par, both = (sc[k] for k in ("points", "particles", "both"))

    def r(xs, key, k=-1):
        return xs[k][key] / xs[0][key]

    assert (f"({r(pts, 'cpu_seconds'):.2f}× for {r(pts, 'n_points'):.2f}× the points)" in flat and
            f"({min(r(par, 'cpu_seconds', 1), r(par, 'cpu_seconds')):.2f}–{max(r(par, 'cpu_seconds', 1), r(par, 'cpu_seconds')):.2f}×:"
            in flat and
            f"({r(both, 'cpu_seconds'):.2f}× for {r(both, 'n_points'):.2f}×" in flat and
            f"(which would be {r(both, 'n_points') * r(both, 'n_particles'):.0f}×)" in flat)


def test_discharge_throughput_table_of_docs_dem_is_the_records():
    recs = [_load(f"dem_discharge{x}.json") for x in ("_4c18362", "_682e71c", "")]
    rows = _table(_doc("dem.md"), "| outlet D | 4c18362: rest / discharge [ms/step] |")
    assert len(rows) == 2 and all(len(r["results"]) == 2 for r in recs)
    d = recs[-1]["meta"]["diameter_m"]
    for k, row in enumerate(rows):
        res = [r["results"][k] for r in recs]
        assert len({x["outlet_m"] for x in res}) == 1
        cells = [c.strip().strip("*") for c in row.strip("|").split(" | ")]
        expected = [f"{1e3 * res[0]['outlet_m']:.0f} mm (D/d = {res[0]['outlet_m'] / d:.0f})"]
        for x in res:
            expected += [f"{x['median']['rest']['ms_per_step']:.3f} / {x['median']['discharge']['ms_per_step']:.3f}",
                         f"{x['ratio_discharge_to_rest']:.2f}"]
        expected.append(f"{res[-1]['median']['discharge']['rebuilds_per_1000']:.0f}")
        assert cells == expected, row
    flat = _flat(_doc("dem.md"))
    old, mid, new = recs
    assert "(before deferred leaving; 2026-12-12 21:49 UTC" in (RESULTS / "dem_discharge_4c18362.md").read_text()
    assert (f"at commit {old['provenance']['code_commit']} (21:49 UTC" in flat and
            f"at {mid['provenance']['code_commit']} ({mid['meta']['date_utc'][11:16]} UTC" in flat and
            f"the current code at {new['provenance']['code_commit']} ({new['meta']['date_utc'][:10]} "
            f"{new['meta']['date_utc'][11:16]} UTC" in flat)
    lig_now = _load("dem_bed.json")["results"]["5000"]["runs"]["liggghts_serial_skin0.25d"]["psps_cpu"]
    lig_then = _load("dem_bed_run7_1916.json")["results"]["5000"]["runs"]["liggghts_serial"]["psps_cpu"]
    rest = [x["results"][0]["median"]["rest"]["ms_per_step"] for x in (mid, new)]
    assert (f"one build per ~{1000 / new['results'][1]['median']['discharge']['rebuilds_per_1000']:.0f} steps at "
            "D = 40 mm in the latest record") in flat
    assert (f"rest is {rest[1] / rest[0]:.1f}× that of 2026-12-12 for the same 5000 grains" in flat and
            f"LIGGGHTS itself {lig_then / lig_now:.1f}× slower than then ({lig_now / 1e6:.2f} million against "
            f"{lig_then / 1e6:.2f} million particle-steps per CPU second" in flat)


# --- docs/sweeps.md: the studies' recorded reports (coupling_studies/studies/reports/).

REPORTS = ROOT / "coupling_studies" / "studies" / "reports"
def _report(name, file="summary.json"):
    return json.loads((REPORTS / name / file).read_text())


def _cases(name):
    import csv

    with open(REPORTS / name / "dem_beverloo_cases.csv") as f:
        return [{k: float(v) if k != "discharge_rate_unit" else v for k, v in row.items()} for row in csv.DictReader(f)]


def _agree(text, values):
    """The numbers written in ``text`` (Unicode minus allowed) are ``values`` rounded to the
    decimals each is written with."""
    import re

    found = re.findall(r"[−+-]?\d+(?:\.\d+)?", text.replace("±2", ""))
    assert len(found) == len(values), (text, values)
    for s, v in zip(found, values):
        s = s.replace("−", "-")
        decimals = len(s.split(".")[1]) if "." in s else 0
        assert round(v, decimals) == float(s), (text, s, v)


def _fit_cells(fit, free=True):
    fx, fr = fit["fixed_exponent"], fit["free_exponent"]
    cells = [[fx["C"], *fx["C_ci"]], [fx["k"], *fx["k_ci"]], [fr["exponent"], *fr["exponent_ci"]]]
    return cells + ([[fr["C"], *fr["C_ci"]], [fr["k"], *fr["k_ci"]]] if free else [])


def _assert_says(text, claims, where, source):
    """Every claim (a record's number formatted as the text writes it) is in ``text``."""
    missing = [c for c in claims if c not in text]
    assert not missing, f"{where} does not say ({source}):\n" + "\n".join(missing)


def _check_rows(rows, expected):
    assert len(rows) == len(expected)
    for row, values in zip(rows, expected):
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        cells = cells[1:]  # the first is the row's label
        assert len(cells) == len(values), row
        for cell, v in zip(cells, values):
            if isinstance(v, str):
                assert cell == v, row
            else:
                _agree(cell, v)


def test_flow_pattern_maps_of_docs_sweeps_are_the_reports():
    text = _doc("sweeps.md")
    flat = _flat(text)
    for name, header in (("flow_pattern_map", "| geometry | φ_w [°] | FEM limit [°] (bracket) |"),
                         ("flow_pattern_map_fine", "| geometry | φ_w [°] | FEM limit [°] (bracket) |")):
        s = _report(name)
        tables = [k for k, line in enumerate(text.splitlines()) if line.startswith(header)]
        assert len(tables) == 2
        lines = text.splitlines()
        start = tables[0] if name == "flow_pattern_map" else tables[1]
        rows = []
        for line in lines[start + 2:]:
            if not line.startswith("|"):
                break
            rows.append(line)
        expected = [[[b["wall_friction_deg"]], [b["fem_limit_deg"], b["last_mass_deg"], b["first_funnel_deg"]],
                     [b["jenike_limit_deg"]], [b["difference_deg"]], [b["jenike_limit_dynamic_deg"]]]
                    for b in s["boundaries"]]
        assert [r.split(" | ")[0].strip("| ") for r in rows] == [b["geometry"] for b in s["boundaries"]]
        _check_rows(rows, expected)
        diffs = [abs(b["difference_deg"]) for b in s["boundaries"]]
        assert abs(s["max_abs_difference_deg"] - max(diffs)) < 1e-12
        mean = f"{s['mean_difference_deg']:.1f}".replace("-", "−")
        assert (f"Mean difference to Jenike(μ_s): {mean}°, largest {s['max_abs_difference_deg']:.1f}°" in flat if
                name == "flow_pattern_map" else
                f"Mean difference to Jenike(μ_s) {mean}°, largest {s['max_abs_difference_deg']:.1f}° (cone, φ_w = 5°)"
                in flat)
    coarse, fine, default = (_report(n) for n in ("flow_pattern_map", "flow_pattern_map_fine",
                                                  "flow_pattern_map_default_floor"))
    e = coarse["effective_friction_deg"]
    assert (f"Jenike at δ from μ_s ({e['wedge']['from_mu_static']:.1f}° wedge, {e['cone']['from_mu_static']:.1f}° cone), "
            f"and at δ from μ_2 ({e['wedge']['from_mu_dynamic']:.1f}° / {e['cone']['from_mu_dynamic']:.1f}°)") in flat
    assert coarse["failed"] == [] and coarse["n_failed"] == 0
    assert f"). All {coarse['n_cases']} converged. FEM limit" in flat
    import csv

    def cases(name):
        with open(REPORTS / name / "flow_pattern_cases.csv") as f:
            return {(r["geometry"], float(r["half_angle_deg"]), float(r["wall_friction_deg"])): r
                    for r in csv.DictReader(f)}

    full, low = cases("flow_pattern_map"), cases("flow_pattern_map_default_floor")
    assert default["n_failed"] == 0 and default["n_cases"] == len(full) == len(low) == 30 and set(full) == set(low)
    assert all(full[k]["flow_pattern"] == low[k]["flow_pattern"] for k in full)
    shift = max(abs(a["fem_limit_deg"] - b["fem_limit_deg"]) for a, b in zip(coarse["boundaries"], default["boundaries"]))
    ratio = {k: (float(full[k]["wall_to_axis_ratio"]), float(low[k]["wall_to_axis_ratio"])) for k in full}
    within = sum(abs(b - a) <= 0.02 * a for a, b in ratio.values())
    worst = max(ratio, key=lambda k: max(ratio[k]) / min(ratio[k]))
    a, b = ratio[worst]
    assert worst == ("wedge", 70.0, 5.0)
    assert (f"converges in all {default['n_cases']} cases too, with the same flow pattern in every case and boundaries "
            f"up to {shift:.1f}° from the table below; its wall/axis ratios are within 2 % of these in {within} cases and "
            f"up to {max(a, b) / min(a, b):.1f}× apart where they are small (wedge 70°, φ_w 5°: {b:.3f} against {a:.3f})"
            ) in flat
    assert (f"10, 15, …, 70° ({fine['n_cases']} cases, all converged, {fine['wall_time_s']:.0f} s on 1 worker, none "
            f"from a cache)" in flat and fine["n_failed"] == 0 and fine["n_cached"] == 0)


def test_beverloo_sweep_tables_of_docs_sweeps_are_the_reports():
    rows = _table(_doc("sweeps.md"), "| geometry | φ_w | points | C (n fixed) |")
    expected = []
    for name, phi in (("beverloo", 5), ("beverloo_phiw15", 15)):
        for fit in _report(name)["fits"]:
            expected.append([[phi], [fit["n_points"]], *_fit_cells(fit)])
    _check_rows(rows, expected)
    assert all(_report(n)["n_failed"] == 0 and _report(n)["n_cases"] == 15 for n in ("beverloo", "beverloo_phiw15"))


# The reports re-run at the current code (docs/sweeps.md, "Results"); the others are of 2026-12-12.
RERUN_REPORTS = ("beverloo_phiw15", "beverloo", "flow_pattern_map_fine", "flow_pattern_map",
                 "flow_pattern_map_default_floor")


def test_rerun_sentence_of_docs_sweeps_is_the_reports():
    flat = _flat(_doc("sweeps.md"))
    heads = {_report(n, "parameters.json")["git_head"] for n in RERUN_REPORTS}
    prints = {_report(n, "parameters.json")["code_fingerprint"] for n in RERUN_REPORTS}
    dates = {_report(n, "parameters.json")["date"][:10] for n in RERUN_REPORTS}
    assert len(heads) == len(prints) == len(dates) == 1
    (head,), (fingerprint,), (date,) = heads, prints, dates
    assert f"Re-run at {head[:7]} on {date} (fingerprint `{fingerprint}`;" in flat
    runs = ", ".join(f"`{n}` ({_report(n)['n_cases']} cases, {_report(n)['wall_time_s']:.0f} s)" for n in RERUN_REPORTS)
    assert f"is the report folders being rewritten): {runs}." in flat
    for n in RERUN_REPORTS:
        assert _report(n)["n_failed"] == 0 and _report(n, "parameters.json")["cluster"]["n_workers"] == 1
    others = [d.name for d in REPORTS.iterdir() if (d / "parameters.json").is_file()
              and d.name not in RERUN_REPORTS + DEM_RERUN_REPORTS]
    assert not others, f"reports neither listed as re-run nor described: {others}"
    assert "(not re-run)" not in flat and "## Results (every report re-run 2026-12-17)" in _doc("sweeps.md")
    assert all(_report(n, "parameters.json")["date"].startswith("2026-12-17") and
               "date_source" not in _report(n, "parameters.json") for n in RERUN_REPORTS + DEM_RERUN_REPORTS)


# The DEM reports re-run at the current DEM code (docs/sweeps.md, "Results").
DEM_RERUN_REPORTS = ("dem_beverloo_n3000", "dem_beverloo", "dem_beverloo_cone30", "dem_beverloo_wedge30")


def test_dem_rerun_sentence_of_docs_sweeps_is_the_reports():
    """The DEM reports named as re-run share one clean commit (``-dirty``: the report folders being
    rewritten in the clone), fingerprint and day; each ran on 1 worker with 1 numba thread, fresh."""
    flat = _flat(_doc("sweeps.md"))
    params = [_report(n, "parameters.json") for n in DEM_RERUN_REPORTS]
    heads, prints = {p["git_head"] for p in params}, {p["code_fingerprint"] for p in params}
    dates = {p["date"][:10] for p in params}
    assert len(heads) == len(prints) == len(dates) == 1
    (head,), (fingerprint,), (date,) = heads, prints, dates
    assert f"The DEM reports re-run at {head[:7]} on {date} (fingerprint `{fingerprint}`, of `dem.*` and" in flat
    runs = ", ".join(f"`{n}` ({_report(n)['n_cases']} cases, {_report(n)['wall_time_s']:.0f} s)" for n in DEM_RERUN_REPORTS)
    assert f"the clone's first case compiled the numba kernels): {runs}." in flat
    for n, p in zip(DEM_RERUN_REPORTS, params):
        s = _report(n)
        assert s["n_failed"] == 0 and s["n_cached"] == 0 and s["n_computed"] == s["n_cases"]
        assert p["cluster"]["n_workers"] == 1 and p["cluster"]["threads_per_worker"] == 1
        assert p["study"]["n_threads"] == 1


def test_dem_beverloo_n3000_paragraph_of_docs_sweeps_is_the_report():
    """The 3000-grain silo: its config is the report's sweep.toml, and the paragraph's rates,
    errors, densities, fits and times are the report's."""
    import tomllib

    name = "dem_beverloo_n3000"
    flat = _flat(_doc("sweeps.md"))
    config = tomllib.loads((ROOT / "coupling_studies" / "studies" / "configs" / f"{name}.toml").read_text())
    recorded = tomllib.loads((REPORTS / name / "sweep.toml").read_text())
    assert config == recorded and config["out"] == f"coupling_studies/studies/reports/{name}"
    params = _report(name, "parameters.json")["study"]
    assert all(params[k] == v for k, v in config["parameters"].items())
    cases, s = _cases(name), _report(name)
    (fit,) = [f for f in s["fits"] if f["geometry"] == "dem_flat"]
    fx, fr = fit["fixed_exponent"], fit["free_exponent"]
    secs, se = [c["seconds"] for c in cases], [c["discharge_rate_se"] for c in cases]
    rho = [c["bulk_density"] for c in cases]
    assert secs[0] == max(secs)  # the first case compiled the kernels
    assert [1e3 * c["outlet_size"] for c in cases] == pytest.approx([20, 23, 26, 29, 32])
    assert fr["exponent_ci"][1] < 2.5  # "excludes 5/2"
    assert fx["rms_residual"] < min(se)  # "below the per-case standard errors"
    rates = ", ".join(f"{c['discharge_rate']:.4f}" for c in cases)
    claim = (f"`reports/{name}/`, {s['wall_time_s']:.0f} s wall, {min(secs):.0f}–{max(secs):.0f} s a case, the first "
             f"including the numba compilation): W = {rates} kg/s at D = 20…32 mm, standard errors "
             f"{min(se):.4f}–{max(se):.4f} kg/s, ρ_b {min(rho):.0f}–{max(rho):.0f} kg/m³. With n = 5/2 it gives "
             f"C = {fx['C']:.2f} [{fx['C_ci'][0]:.2f}, {fx['C_ci'][1]:.2f}], k = {fx['k']:.2f} [{fx['k_ci'][0]:.2f}, "
             f"{fx['k_ci'][1]:.2f}]; its free exponent, {fr['exponent']:.2f} [{fr['exponent_ci'][0]:.2f}, "
             f"{fr['exponent_ci'][1]:.2f}], has an interval that excludes 5/2 (C = {_minus(format(fr['C'], '.2f'))} "
             f"[{_minus(format(fr['C_ci'][0], '.2f'))}, {_minus(format(fr['C_ci'][1], '.2f'))}], k = {_minus(format(fr['k'], '.1f'))} "
             f"[{_minus(format(fr['k_ci'][0], '.1f'))}, {_minus(format(fr['k_ci'][1], '.1f'))}] with it). The fixed-exponent fit's rms "
             f"residual, {fx['rms_residual']:.4f} kg/s, is below the per-case standard errors")
    assert claim in flat, claim
    (big,) = [f["fixed_exponent"] for f in _report("dem_beverloo")["fits"] if f["geometry"] == "dem_flat"]
    for x, y in ((fx, big), (big, fx)):
        assert x["C_ci"][0] <= y["C"] <= x["C_ci"][1] and x["k_ci"][0] <= y["k"] <= x["k_ci"][1]
    (big_free,) = [f["free_exponent"] for f in _report("dem_beverloo")["fits"] if f["geometry"] == "dem_flat"]
    assert big_free["exponent_ci"][0] < 2.5 < big_free["exponent_ci"][1]
    assert ("Its C and k (n = 5/2) lie inside the intervals of the 5000-grain silo's and the reverse; its "
            "free-exponent interval excludes 5/2 where the 5000-grain one does not.") in flat


def test_dem_beverloo_sweeps_of_docs_sweeps_are_the_reports():
    text = _doc("sweeps.md")
    flat = _flat(text)
    silo = _cases("dem_beverloo")
    rows = _table(text, "| D [mm] | D/d | W [kg/s] |")
    _check_rows(rows, [[[c["D_over_d"]], [c["discharge_rate"]], [c["discharge_rate_se"]], [c["bulk_density"]],
                        [c["n_discharged"]]] for c in silo])
    assert [float(r.split(" | ")[0].strip("| ")) for r in rows] == [1e3 * c["outlet_size"] for c in silo]
    fem_flat = [f for f in _report("beverloo")["fits"] if f["geometry"] == "flat"][0]
    (dem_flat,) = [f for f in _report("dem_beverloo")["fits"] if f["geometry"] == "dem_flat"]
    _check_rows(_table(text, "| | C (n = 5/2) | k (n = 5/2) | n (free) | C (n free) |"),
                [_fit_cells(dem_flat), _fit_cells(fem_flat)])
    s = _report("dem_beverloo")
    secs = [c["seconds"] for c in silo]
    assert f"{s['wall_time_s']:.0f} s wall time ({min(secs):.0f}–{max(secs):.0f} s a case)" in flat
    assert f"the rms residual of the n = 5/2 fit, {dem_flat['fixed_exponent']['rms_residual']:.4f} kg/s" in flat
    ratio = dem_flat["fixed_exponent"]["rms_residual"] / (sum(c["discharge_rate_se"] for c in silo) / len(silo))
    # measure_discharge runs DischargeProtocol(transient=, window=): its default sub-windows; the sample
    # standard deviation of n values is uncertain by ~1/sqrt(2 (n - 1))
    from dem.hopper import DischargeProtocol
    n_batches = DischargeProtocol().n_batches
    assert (f"an estimate with {n_batches - 1} degrees of freedom, so itself uncertain by "
            f"~{100 / (2 * (n_batches - 1)) ** 0.5:.0f} %" in flat)
    assert f"is ~{ratio:.1f}× the per-case standard error" in flat and ratio < 1  # "no more than the counting noise"
    fx, fr = dem_flat["fixed_exponent"], dem_flat["free_exponent"]
    lo, hi = fr["exponent_ci"]
    assert lo < 1.5 and 2.5 < hi  # "5/2 and 3/2 both inside"
    assert f"data cannot pin a free exponent (interval {lo:.1f}…{hi:.1f}, 5/2 and 3/2 both inside)" in flat
    assert f"empty-annulus k ≈ {fx['k']:.1f} (literature 1–3) and C ≈ {fx['C']:.2f} (literature 0.5–0.7, at its low end)" in flat
    assert 0.5 <= round(fx["C"], 2) < 0.55
    start = datetime.datetime.fromisoformat(_report("dem_beverloo", "parameters.json")["date"])
    end = start + datetime.timedelta(seconds=s["wall_time_s"])
    assert (f"### DEM Beverloo sweep (`reports/dem_beverloo/`, run {start:%Y-%m-%d %H:%M}–{end:%H:%M} UTC)"
            in text.splitlines())

    cone, sc = _cases("dem_beverloo_cone30"), _report("dem_beverloo_cone30")
    rates = ", ".join(f"{c['discharge_rate']:.4f}" for c in cone)
    start = datetime.datetime.fromisoformat(_report("dem_beverloo_cone30", "parameters.json")["date"])
    end = start + datetime.timedelta(seconds=sc["wall_time_s"])
    secs, se = [c["seconds"] for c in cone], [c["discharge_rate_se"] for c in cone]
    assert (f"`reports/dem_beverloo_cone30/`, run {start:%Y-%m-%d %H:%M}–{end:%H:%M} UTC, {sc['wall_time_s']:.0f} s, "
            f"{min(secs):.0f}–{max(secs):.0f} s a case): W = {rates} kg/s at D = 20…32 mm (≈ "
            f"{sum(a['discharge_rate'] / b['discharge_rate'] for a, b in zip(cone, silo)) / len(cone):.1f}× the flat "
            f"silo), standard errors {min(se):.4f}–{max(se):.4f} kg/s, "
            f"ρ_b {min(c['bulk_density'] for c in cone):.0f}–{max(c['bulk_density'] for c in cone):.0f} kg/m³"
            ) in flat
    fits = {f["geometry"]: f for f in sc["fits"]}
    lo, hi = fits["dem_cone"]["free_exponent"]["exponent_ci"]
    rms = fits["dem_cone"]["fixed_exponent"]["rms_residual"]
    assert lo < 1.5 and 2.5 < hi and rms < min(se)
    assert (f"The five rates do not pin a free exponent (its interval {_minus(format(lo, '.1f'))}…{hi:.1f} holds 3/2 "
            f"and 5/2); the fit with n = 5/2 has an rms residual of {rms:.4f} kg/s, below the per-case standard "
            f"errors.") in flat
    _check_rows(_table(text, "| | C (n = 5/2) | k (n = 5/2) | n (free) |", whole=True),
                [_fit_cells(fits["dem_cone"], free=False), _fit_cells(fits["fem_cone"], free=False)])

    wedge = _cases("dem_beverloo_wedge30")
    _check_rows(_table(text, "| D [mm] | D/d | W/L [kg/(s m)] |"),
                [[[c["D_over_d"]], [c["discharge_rate"]], [c["discharge_rate_se"]], [c["bulk_density"]],
                  [c["n_discharged"]]] for c in wedge])
    fits = {f["geometry"]: f for f in _report("dem_beverloo_wedge30")["fits"]}
    _check_rows(_table(text, "| | C (n = 3/2) | k (n = 3/2) |"), [_fit_cells(fits["dem_wedge"]),
                                                                  _fit_cells(fits["fem_wedge"])])
    sw = _report("dem_beverloo_wedge30")
    kc = _report("dem_beverloo_cone30")["fits"]
    (kc,) = [f["fixed_exponent"]["k"] for f in kc if f["geometry"] == "dem_cone"]
    assert f"between the DEM cone's {kc:.2f} and the silo's {dem_flat['fixed_exponent']['k']:.2f} (n = 5/2)" in flat
    secs = [c["seconds"] for c in wedge]
    assert (f"{sw['wall_time_s'] / 60:.1f} min wall, {min(secs):.0f}–{max(secs):.0f} s a case" in flat and
            f"ρ_b = {fits['dem_wedge']['fixed_exponent']['bulk_density']:.0f} kg/m³ (mean)" in flat)
    start = datetime.datetime.fromisoformat(_report("dem_beverloo_wedge30", "parameters.json")["date"])
    end = start + datetime.timedelta(seconds=sw["wall_time_s"])
    assert f"`reports/dem_beverloo_wedge30/`, run {start:%Y-%m-%d %H:%M}–{end:%H:%M} UTC, " in flat
    fx, fr = fits["dem_wedge"]["fixed_exponent"], fits["dem_wedge"]["free_exponent"]
    lo, hi = fr["exponent_ci"]
    assert lo < 1.5 < hi < 2.5  # "includes 3/2 and excludes 5/2"
    assert (f"The DEM slot follows the plane 3/2 law (free exponent {fr['exponent']:.2f}, interval {lo:.2f}–{hi:.2f} "
            f"includes 3/2 and excludes 5/2) with an empty-annulus k ≈ {fx['k']:.1f}, between the DEM cone's") in flat
    assert kc < fx["k"] < dem_flat["fixed_exponent"]["k"]  # "between"
    assert f"C ≈ {fx['C']:.1f} is close" in flat
    se = [c["discharge_rate_se"] for c in wedge]
    mean = sum(c["discharge_rate"] for c in wedge) / len(wedge)
    assert fx["rms_residual"] < min(se)
    assert (f"The fit's rms residual ({fx['rms_residual']:.3f} kg/(s m), {100 * fx['rms_residual'] / mean:.1f} % of the "
            f"mean rate) is below the per-case standard errors ({min(se):.3f}–{max(se):.3f} kg/(s m))") in flat
    laps = max(c["n_discharged"] for c in wedge) / _report("dem_beverloo_wedge30", "parameters.json")["study"]["n_particles"]
    assert f"(each grain left up to ~{laps:.0f} times)" in flat


def test_calibration_cost_sentence_of_docs_calibration_is_the_record():
    """docs/calibration.md's Cost bullet quotes the after-89c868c default run and the quick pairs."""
    cost = _load("calibration_cost.json")
    new = cost["default_new"]
    text = " ".join(_doc("calibration.md").split())
    for claim in (f"{new['cpu_seconds']:.0f} s CPU at a load of {new['load_average_at_end'][0]:.0f} "
                  f"({new['stages_cpu_seconds']['rheometer']:.0f} s the rheometer)",
                  f"took {cost['quick_ratio_of_medians_new_over_base']:.2f}× its CPU time"):
        assert claim in text, claim


def test_standard_hoppers_paragraph_of_docs_flow_is_the_records():
    """docs/flow.md, the dilatant law "On the standard hoppers": the main comparison's discharge
    and outlet solid fraction (compare_wedge30.json), the local law's W on every law-cost mesh and
    how far apart they are, and the two converged dilatant solves of the law-cost records."""
    rec = _load("compare_wedge30.json")
    fem = rec["parameters"]["fem_solver"]
    assert rec["model"] == "dilatant" and fem["solver"]["pressure_jump_stabilization"] == 2.5
    d, o = rec["discharge"], rec["metrics"]["outlet"]
    cost = {(x["case"], x["n_unknowns"], x["law"]): x for name in ("law_cost.json", "law_cost_arclength.json")
            for x in _load(name)["summary"]}
    unst = {(x["case"], x["n_unknowns"], x["law"]): x for x in _load("law_cost_unstabilized.json")["summary"]}
    wedge = [cost["wedge30", n, "local"]["discharge_rate"] for n in (7629, 26908, 84113)]
    cone = [cost["cone30", n, "local"]["discharge_rate"] for n in (3160, 23602)]
    assert all(cost[k]["converged"] for k in cost if k[2] == "local") and len(cost) == 16

    def apart(w):
        return 100 * (max(w) - min(w)) / min(w)

    c3, w7, w27 = cost["cone30", 3160, "dilatant"], cost["wedge30", 7629, "dilatant"], cost["wedge30", 26908, "dilatant"]
    assert c3["converged"] and w7["converged"] and w27["converged"]
    small = unst["cone30", 3160, "dilatant"]
    assert small["converged"] and not any(v["converged"] for k, v in unst.items() if k[2] == "dilatant" and k[0] == "wedge30")
    _assert_says(_flat(_doc("flow.md")), [
        f"`mu_w` {fem['boundary_conditions']['wall']['wall_friction']:.3f}) gives on the default wedge30 mesh "
        f"({fem['n_unknowns']} unknowns) W = {d['fem']:.2f} kg/(s m) against the DEM's {d['dem']:.2f} ± "
        f"{d['dem_error']:.2f} ({100 * d['fem_vs_dem']:+.0f} %), and a solid fraction above the outlet of "
        f"{o['fem_solid_fraction_above_outlet']:.3f} against the DEM's {o['dem_solid_fraction_above_outlet']:.3f}.",
        f"wedge30 {wedge[0]:.2f}, {wedge[1]:.2f}, {wedge[2]:.2f} kg/(s m) at 7629, 26908, 84113 unknowns "
        f"({apart(wedge):.2f} % apart), cone30 {cone[0]:.4f} and {cone[1]:.4f} kg/s at 3160 and 23602 "
        f"({apart(cone):.2f} %)",
        f"the dilatant law converges there with the stabilization on the 3160-unknown cone (W "
        f"{c3['discharge_rate']:.4f} kg/s) and the 7629- and 26908-unknown wedges (W {w7['discharge_rate']:.3f} and "
        f"{w27['discharge_rate']:.3f} kg/(s m)), without it on the cone only (W {small['discharge_rate']:.4f} kg/s, "
        f"`law_cost_unstabilized`)",
        f"converges on the three smaller meshes above and on the wedge's own default mesh, {fem['n_unknowns']} "
        f"unknowns with the case's refinement distance, in the main comparison (`compare_wedge30.json`)",
    ], "docs/flow.md", "compare_wedge30.json and the law-cost records do")


# --- the verification records (benchmarks/verification_record.py): the tests' own measurements


def _minus(text):
    """A number as the documents print it: Unicode minus."""
    return text.replace("-", "−")


def _verification(area):
    """``(record, {check name: measured values}, "`file` (commit, date)")`` of
    verification_<area>.json; every check ran without error."""
    rec = _load(f"verification_{area}.json")
    checks = {c["name"]: c["measured"] for c in rec["checks"]}
    failed = {k: v["error"] for k, v in checks.items() if "error" in v}
    assert not failed, failed
    prov = rec["provenance"]
    return rec, checks, f"`benchmarks/results/verification_{area}.json` ({prov['commit'][:7]}, {prov['date'][:10]})"


def _sci(x, fmt):
    """Scientific notation as the documents print it: 2e-8, not 2e-08."""
    return f"{x:{fmt}}".replace("e-0", "e-").replace("e+0", "e+")


def _range_of(values, fmt, unit=""):
    lo, hi = f"{min(values):{fmt}}", f"{max(values):{fmt}}"
    return _minus(lo if lo == hi else f"{lo}–{hi}") + unit


def test_verification_section_of_docs_static_is_the_record():
    """docs/static.md, Verification, the slice-method section and the slow tests: every measured
    value is verification_static.json's at the digits shown (the tolerances are the tests')."""
    rec, m, cite = _verification("static")
    assert rec["slow"]
    jac = m["jacobian_difference"]
    p1 = [m[f"column_p1_rates_{k}"]["rates"] for k in ("plane", "axisymmetric")]
    p2 = [m[f"column_p2_penalty_{k}"] for k in ("plane", "axisymmetric")]
    e7 = [e for c in p2 for e in c["errors_at_penalty_1e7"]]
    ratios = [r for c in p2 for r in c["ratio_1e5_over_1e7"]]
    jp, ja, jl = (m[k] for k in ("janssen_plane_phi30_layers0", "janssen_axisymmetric_phi60_layers0",
                                 "janssen_plane_phi30_layers8"))
    ws, cs = m["wall_support_wedge30"], m["wall_support_cone30"]

    def pct(x, fmt=".1f"):
        return _minus(f"{100 * x:{fmt}}")

    claims = [
        cite,
        f"| global Jacobian (bulk + contact + friction) vs finite difference of the residual | {_sci(jac['relative_error'], '.0e')} "
        f"relative (asserted 1e-6) |",
        "| frictionless elastic column, P1: fitted L2 rates σ_zz, σ_xx, u (plane, axisymmetric) | "
        + " / ".join(", ".join(f"{r:.2f}" for r in rates) for rates in p1) + " (asserted 1 ± 0.1, 1 ± 0.1, 2 ± 0.15) |",
        f"error ∝ 1/penalty | largest {_sci(max(e7), '.1e')} at penalty 1e7 (asserted 1e-6), ratio {_range_of(ratios, '.1f')} "
        f"per 100× (asserted 100 ± 5 %) |",
        f"(plastic, {pct(jp['plastic'], '.0f')} % of the bin at yield), ℓ = W/(2 μ_w K) with Jaky's K = 1 − sin φ = "
        f"{jp['K']:.1f} (FE ratio σ_n/σ̄_v: {jp['fe_ratio']:.3f}) | max deviation of the wall normal stress "
        f"{pct(jp['normal'])} % of ρgW/(2μ_w) (asserted 3.5 %), of the mean vertical stress {pct(jp['vertical'])} % of "
        f"its saturation (asserted 7 %); 8 layers: {pct(jl['normal'])} / {pct(jl['vertical'])} % (asserted 4 / 7 %); "
        f"deep wall pressure {pct(jp['deep'])} % (8 layers {pct(jl['deep'])} %, asserted 2 %); τ_w = μ_w σ_n to "
        f"{_range_of([100 * jp['slip'], 100 * jl['slip']], '.2f')} % (asserted 1 %) |",
        f"K = ν/(1−ν) = {ja['K']:.3f} (FE {ja['fe_ratio']:.3f}) | max deviation wall normal {pct(ja['normal'])} % "
        f"(asserted 3 %), mean vertical {pct(ja['vertical'], '.2f')} % (asserted 1.5 %); deep wall pressure ρgD/(4μ_w), "
        f"independent of K:",
        f"| filled wedge30 / cone30: wall support (∫ of reported σ_n, τ_w) + plug force = weight | {ws['wall']:.3f} + "
        f"{ws['plug']:.3f} / {cs['wall']:.3f} + {cs['plug']:.3f} (asserted: the sum within 2 %) |",
    ]
    labels = {("wedge30", 0, 0.0): "gravity, 2 steps", ("cone30", 0, 0.0): "gravity, 2 steps",
              ("wedge30", 5, 0.0): "5 layers (filling c 16 Pa, removed)",
              ("cone30", 6, 0.0): "6 layers (filling c 16 Pa, removed)", ("cone30", 6, 16.0): "6 layers"}
    rows = []
    for (case, n, c), label in labels.items():
        s = m[f"slice_{case}_layers{n}_c{c:g}"]
        tol = {0: 9, 5: 5, 6: 6 if c else 5}[n]
        rows.append(f"| {case} | {label} | {c:g} | {s['elements']} | {pct(s['rms'])} % | {tol} % | "
                    f"{pct(s['mean'], '+.1f')} % | {s['max_normal']:.0f} |")
    assert _table(_doc("static.md"), "| case | loading | c [Pa] | elements | rms diff |") == rows
    slices = [m[k] for k in m if k.startswith("slice_")]
    gw, gc = m["slice_wedge30_layers0_c0"], m["slice_cone30_layers0_c0"]
    claims += [
        f"near the outlet ({pct(gw['relative'][0], '+.0f')} % on wedge30, {pct(gc['relative'][0], '+.0f')} % on cone30 "
        f"at 0.1 z_t, gravity-loaded;",
        f"just below the transition ({pct(gw['relative'][-1], '+.0f')} % and {pct(gc['relative'][-1], '+.0f')} % at "
        f"0.8 z_t,",
        f"agree to 2 % (asserted in the hopper test; measured {_range_of([100 * s['bulk'] for s in slices], '.1f')} % "
        f"below 0.6 z_t over the five fills)",
        f"halving the case's mesh size changes the hopper wall pressure by < 3 % over 0.1–0.6 z_t (measured: wedge30 "
        f"{pct(m['mesh_halving_wedge30']['change'])} %, cone30 {pct(m['mesh_halving_cone30']['change'])} %;",
        f"cone30 6 → 3 mm (< 4 %, measured {pct(m['mesh_halving_cone30_6mm']['change'])} %) and wedge30 8 → 4 mm "
        f"(< 4.5 %, measured {pct(m['mesh_halving_wedge30_8mm']['change'])} %)",
    ]
    _assert_says(_flat(_doc("static.md")), claims, "docs/static.md", "verification_static.json does")


def _stiff(c, unit):
    """A stiff comparison as docs/transient.md prints it."""
    diff = _minus(f"{100 * c['rate_difference']:+.2f}")
    return (f"W {c['discharge_rate']:.5g} vs {c['steady_rate']:.5g} {unit} ({diff} %), L2 {100 * c['l2']:.1f} %, "
            f"steady at {c['time']:.2f} s")


def test_tests_and_results_of_docs_transient_are_the_record():
    """docs/transient.md, Tests and Results: the pulse speed and the four stiff comparisons are
    verification_transient.json's at the digits shown; the silos' W agree within the range the
    Known limitations give."""
    rec, m, cite = _verification("transient")
    assert rec["slow"]
    cpu = {c["name"]: c["cpu_seconds"] for c in rec["checks"]}
    pulse = m["p_wave_pulse"]
    c = {k: m[f"steady_comparison_{k}"] for k in ("small_plane_silo", "small_axisymmetric_silo", "silo2d_reduced",
                                                   "silo2d")}
    assert all(x["status"] == "steady" for x in c.values())
    rel = _minus(f"{100 * pulse['relative']:.1f}")
    rows = _table(_doc("transient.md"), "| check | result |")
    assert rows[0] == (f"| P-wave pulse, confined elastic column (E = 1 MPa, ν = 0.3, 60 × 2 cells) | {pulse['speed']:.2f} "
                       f"m/s vs √(M/ρ) = {pulse['p_wave_speed']:.2f} m/s ({rel} %; asserted 1 %) |")
    claims = [
        cite, f"vs √(M/ρ) (asserted 1 %; measured {rel} %)",
        f"| small plane flat silo (outlet 0.02, bin 0.06 × 0.03 m, mesh 0.01 m), φ = 30°, c = 0, η_v = 5 Pa s | "
        f"{_stiff(c['small_plane_silo'], 'kg/(m s)')} |",
        f"| small axisymmetric flat silo (mesh 0.006 m), same material | {_stiff(c['small_axisymmetric_silo'], 'kg/s')} |",
        f"| silo2d geometry, reduced twin (mesh 0.012 / 0.004 m, 254 elements), same material | "
        f"{_stiff(c['silo2d_reduced'], 'kg/(m s)')} |",
        f"| silo2d geometry (mesh 0.006 / 0.002 m), same material, slow test | {_stiff(c['silo2d'], 'kg/(m s)')} |",
        f"the flat-bottomed silos of the tests agree to {_range_of([abs(100 * x['rate_difference']) for x in c.values()], '.1f')} % "
        f"in W",
        f"(`pytest -m slow tests/test_transient_discharge.py -s`, {cpu['steady_comparison_silo2d']:.0f} s CPU in the "
        f"record's run)",
    ]
    _assert_says(_flat(_doc("transient.md")), claims, "docs/transient.md", "verification_transient.json does")


def test_standard_wedge_and_tests_of_docs_fluidity_are_the_record():
    """docs/fluidity.md, "Measured on the standard wedge" and the Tests' reduced twin: the
    nonlocal solves of verification_fluidity.json at the digits shown."""
    rec, m, cite = _verification("fluidity")
    assert rec["slow"]
    d2, d5 = m["nonlocal_wedge30_default_A0.2"], m["nonlocal_wedge30_default_A0.5"]
    coarse, reduced = m["nonlocal_wedge30_coarse_A0.2"], m["nonlocal_wedge30_reduced_A0.2"]
    assert d2["W_local"] == d5["W_local"]

    def row(mesh, r):
        return (f"| {mesh} | {r['A']:g} | {r['outer_iterations']} | {_sci(r['relative_residual'], '.1e')} | "
                f"{_sci(r['fluidity_change'], '.1e')} | {r['W']:.3f} | {r['ratio']:.4f} | {r['cpu_seconds']:.0f} |")

    rows = _table(_doc("fluidity.md"), "| mesh | A | outer iterations |")
    assert rows == [f"| default | 0 (local μ(I)) | – | – | – | {d2['W_local']:.3f} | 1 | – |", row("default", d2),
                    row("default", d5), row("coarse (8 / 2 mm)", coarse), row("reduced (16 / 4 mm)", reduced)]
    assert d2["ratio"] < d5["ratio"] and all(r["ratio"] > 1 for r in (d2, d5, coarse, reduced))  # "rises with A"
    pct = {k: _minus(f"{100 * r['undershoot']:.1f}") for k, r in (("coarse", coarse), ("default", d2),
                                                                  ("reduced", reduced))}
    _assert_says(_flat(_doc("fluidity.md")), [
        cite, f"A = 0.5 took {d5['outer_iterations']} outer iterations",
        f"{pct['coarse']} % of the maximum on the coarse wedge30 (8 / 2 mm); on the default mesh the fluidity's "
        f"minimum is {pct['default']} % of its maximum" + (" (no undershoot)" if d2["undershoot"] > 0 else ""),
        f"(measured {reduced['ratio']:.4f}: {reduced['W']:.3f} against {reduced['W_local']:.3f} kg/(m s), "
        f"{reduced['outer_iterations']} outer iterations)",
        f"fluidity undershoot > −6 % of its maximum (measured {pct['reduced']} %)",
    ], "docs/fluidity.md", "verification_fluidity.json does")


def test_run_times_of_docs_static_are_the_record():
    """docs/static.md, "Run times and slow tests": the CPU and wall times of verification_static.json's
    run (the whole run, the slow mesh halving, the slice test's fills) at the digits shown."""
    rec = _load("verification_static.json")
    t = {c["name"]: (c["cpu_seconds"], c["wall_seconds"]) for c in rec["checks"]}
    assert "'NUMBA_NUM_THREADS': '1'" in rec["conditions"] and "load average 5.6 at the start, 6.0 at the end" in \
        rec["conditions"]

    def cw(name):
        cpu, wall = t[name]
        return f"{cpu:.1f} s ({wall:.1f} s)"

    _assert_says(_flat(_doc("static.md")), [
        "load 5.6–6.0 on 2 shared cores",
        f"the whole run, its slow checks included, {rec['cpu_seconds']:.1f} s ({rec['wall_seconds']:.1f} s)",
        f"the slow mesh halving {cw('mesh_halving_wedge30')} on wedge30 and {cw('mesh_halving_cone30')} on cone30",
        f"the slice test's gravity fills of the case meshes {cw('slice_wedge30_layers0_c0')} on wedge30 and "
        f"{cw('slice_cone30_layers0_c0')} on cone30, its layered fills {cw('slice_wedge30_layers5_c0')} on wedge30 "
        f"(5 layers) and {cw('slice_cone30_layers6_c0')} on cone30 (6 layers)",
    ], "docs/static.md", "verification_static.json does")


def test_kernel_figures_of_docs_dem_are_the_73bae7a_record():
    """docs/dem.md, the pair-loop variants and "How the step is built for speed": the 73bae7a
    record's pair loop with run-time branches against specialized, the step against the previous
    code, and the specialized finish pass's share of the first Simulation's compilation."""
    rec = _flat((RESULTS / "compile_time_73bae7a.md").read_text())
    for token in ("Pair loop alone: 2.29 ms with run-time branches against 1.38 ms specialized",
                  "previous code 3.07, this code **3.44 (1.12×)**", "**213 s** of compilation",
                  "`finish_chunk` 66 s", "its run-time-branch version is 1.7× slower", "5 × 1000 steps after 200, CPU ms/step"):
        assert token in rec, token
    assert round(2.29 / 1.38, 1) == 1.7 and round(3.44 / 3.07, 2) == 1.12
    _assert_says(_flat(_doc("dem.md")), [
        "with run-time branches the pair loop alone took 2.29 ms against 1.38 ms specialized per step of the settled "
        "5,000-grain bed, 1 thread, CPU time (`compile_time_73bae7a.md`)",
        "the step of the settled 5,000-grain bed cost 3.44 CPU ms against 3.07 for the previous, model-specialized code "
        "(1.12×), side by side; of the 213 s a first Simulation compiled before, the specialized `finish_chunk` took 66 s",
    ], "docs/dem.md", "compile_time_73bae7a.md does")


def test_dilatant_law_regularization_numbers_of_docs_flow_are_the_code():
    """docs/flow.md, the dilatant law's list: the cap's and the confinement's effect on the
    inertial number and the one-grain-layer floor p0, computed here by the code's own functions
    (material.capped_inertial_number, MuPhiI.confinement, inertial_number,
    MuPhiI.density_pressure_floor) at the digits the text shows."""
    import numpy as np

    from hopperfem.material import MuPhiI, capped_inertial_number, inertial_number

    law = MuPhiI(mu_s=0.38, mu_2=0.64, I_0=0.279, grain_diameter=3e-3, particle_density=2500.0,
                 phi_max=0.597, I_phi=5.0)
    p0 = law.density_pressure_floor

    def lower(k):  # relative drop of I at p = k p0 when p_eff replaces p
        p = k * p0
        p_eff = float(law.confinement(np.array([p]))[0][0])
        return 1 - inertial_number(10.0, p_eff, 3e-3, 2500.0) / inertial_number(10.0, p, 3e-3, 2500.0)

    cap = 1 - float(capped_inertial_number(1.0, 2.0)[0])
    _assert_says(_flat(_doc("flow.md")), [
        f"The cap lowers `I` by {100 * cap:.1f} % at `I_max / 2`.",
        f"(the inertial number {100 * lower(4):.1f} % lower at `p = 4 p0`, {lower(100):.0e} at 100 p0)".replace("e-0", "e-"),
        f"the weight of one grain layer, {p0:.1f} Pa for 3 mm grains at `phi_max` 0.597, `rho_s` 2500 kg/m³.",
    ], "docs/flow.md", "the law's functions give")


def test_arclength_law_cost_sentence_of_docs_flow_is_the_record():
    """docs/flow.md, Benchmark: the law-cost run with the pseudo-arclength fallback is
    law_cost_arclength.json (stop fractions, natural-path end, converged arclength attempts,
    the tangent's ds/dsigma, CPU seconds and ratios, linear solves and substitutions)."""
    import re

    rec = _load("law_cost_arclength.json")
    s = {(x["case"], x["law"]): x for x in rec["summary"]}
    pr = {(x["case"], x["law"]): x["profile"] for x in rec["rows"]}

    def parts(case):
        row, p = s[case, "dilatant"], pr[case, "dilatant"]
        assert not row["converged"]
        stop = float(re.search(r"stopped at ([0-9.]+)", row["error"]).group(1))
        natural = float(re.search(r"pseudo-arclength from ([0-9.]+)", row["error"]).group(1))
        arc = [e for e in p["dilatancy_path"] if e.get("arclength")]
        done = [e for e in arc if e["converged"]]
        return row, p, stop, natural, arc, done

    row, p, stop, natural, arc, done = parts("cone30")
    cone = (f"cone30 24k, local {s['cone30', 'local']['cpu_seconds']:.1f} s CPU (W "
            f"{s['cone30', 'local']['discharge_rate']:.4f} kg/s), dilatant stops at {stop:.4f} (natural path "
            f"{natural:.4f}, {len(done)} of {len(arc)} arclength attempts converged, `ds/dsigma` "
            f"{arc[0]['tangent_s']:.4f} → {done[-1]['tangent_s_after']:.4f}), {row['cpu_seconds']:.1f} s CPU "
            f"({row['cpu_vs_local']:.1f}x; {p['linear_solves']} linear solves and {p['substitutions']} substitutions)")
    row, p, stop, natural, arc, done = parts("wedge30")
    tangents = {f"{e['tangent_s']:.4f}" for e in arc} | {f"{e['tangent_s_after']:.4f}" for e in done}
    assert len(tangents) == 1
    wedge = (f"wedge30 84k, local {s['wedge30', 'local']['cpu_seconds']:.1f} s (W "
             f"{s['wedge30', 'local']['discharge_rate']:.4f} kg/(s m)), dilatant stops at {stop:.4f} (natural "
             f"{natural:.4f}, {len(done)} of {len(arc)} converged, `ds/dsigma` {tangents.pop()}), "
             f"{row['cpu_seconds']:.1f} s CPU ({row['cpu_vs_local']:.1f}x; {p['linear_solves']} linear solves, "
             f"{p['substitutions']} substitutions)")
    _assert_says(_flat(_doc("flow.md")), [cone, wedge], "docs/flow.md", "law_cost_arclength.json does")


def test_older_flow_scaling_table_of_docs_flow_is_the_09654bb_record():
    """docs/flow.md, Benchmark: the older flow_scaling table (commit 09654bb) is that commit's
    record, row by row, with its machine line, fitted exponents, the target sentence and the
    SuperLU comparison at 27k."""
    md = _git_text("09654bb", "flow_scaling.md")
    rec = json.loads(_git_text("09654bb", "flow_scaling.json"))
    text = _doc("flow.md")
    start = text.index("older record (commit 09654bb")
    lines = text[start:].splitlines()
    first = next(k for k, line in enumerate(lines) if line.startswith("| case | solver |"))
    rows = []
    for line in lines[first:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    for line in rows:
        assert line in md.splitlines(), line
    assert len(rows) == 12
    ex = rec["time_exponent_vs_unknowns"]
    by = {(r["case"], r["solver"], r["n_unknowns"]): r for r in rec["rows"]}
    big = by["wedge30", "pardiso", 100813]
    sl, pd = by["wedge30", "superlu", 26908], by["wedge30", "pardiso", 26908]
    wp, cp, ws = ex["wedge30 pardiso"], ex["cone30 pardiso"], ex["wedge30 superlu"]
    _assert_says(_flat(text), [
        next(line for line in md.splitlines() if line.startswith("Machine: 2 CPUs")),
        f"Fitted time ∝ unknowns^{wp['solve_total_time']:.2f} (wedge, PARDISO; assembly ^{wp['assembly_time']:.2f}, "
        f"linear solve ^{wp['linear_solve_time']:.2f}) and ^{cp['solve_total_time']:.2f} (cone); with SuperLU "
        f"^{ws['solve_total_time']:.2f} (wedge, linear solve ^{ws['linear_solve_time']:.2f}).",
        f"**Target met with PARDISO: {big['n_unknowns']:,} unknowns in {big['solve_wall_time']:.1f} s wall "
        f"({big['solve_cpu_time']:.1f} s CPU), {big['linear_solves']} linear solves; assembly "
        f"({big['assembly_time']:.1f} s) below the linear solve ({big['linear_solve_time']:.1f} s) at every size.**",
        f"the 101k mesh's W in this record {big['discharge_rate']:.4f}",
        f"run only up to 27k unknowns: {sl['solve_cpu_time']:.1f} s CPU there, "
        f"{sl['solve_cpu_time'] / pd['solve_cpu_time']:.1f}x PARDISO, and its ^{ws['linear_solve_time']:.2f} scaling",
        f"are {big['ptc_iterations']} pseudo-time steps of the first continuation step and "
        f"{big['newton_iterations']} Newton steps (at 101k).",
    ], "docs/flow.md", "the 09654bb flow_scaling record does")
    assert all(r["assembly_time"] < r["linear_solve_time"] for r in rec["rows"] if r["solver"] == "pardiso")


def test_previous_flow_scaling_records_quoted_by_docs_flow_are_in_git():
    """docs/flow.md, "The current record": what it quotes of the earlier flow_scaling records
    (b37c47b: the compiled scatter and the factorization-reuse trial; e07c5d7: the compiled
    element kernels; b120d1b: the analysis reuse) is in those commits' flow_scaling.md."""
    b37, e07, b12 = (_flat(_git_text(c, "flow_scaling.md")) for c in ("b37c47b", "e07c5d7", "b120d1b"))
    for claim in ("| total solve CPU [s] | 75.2 | 72.5 |", "| of which the scatter into the reduced pattern [s] | 4.6 (",
                  "| 1.7 (`element_kernels.scatter_add`) |", "110 s CPU instead of 75",
                  "about 1/8–1/10 of a factorization"):
        assert claim in b37, claim
    assert "| total solve CPU [s] | 95.5 | 72.6 |" in e07
    assert "cpu_fresh_over_reuse 1.89," in b12 and "cpu_fresh_over_reuse 1.77," in b12
    _assert_says(_flat(_doc("flow.md")), [
        "(`element_kernels.scatter_add`; 4.6 → 1.7 s of the 101k solve, 75.2 → 72.5 s CPU)",
        "110 s instead of 75, a substitution costs 1/8–1/10 of a factorization on these systems",
        "(PARDISO's analysis reused, 1.77–1.89× less CPU than redone per matrix, b120d1b; the compiled "
        "element kernels, 95.5 → 72.6 s at 101k, e07c5d7)",
    ], "docs/flow.md", "the earlier flow_scaling records do")


def test_law_cost_conditions_of_docs_flow_are_the_records():
    """docs/flow.md, "Cost of each law": the law_cost record's commit, date, conditions (clean
    clone, warm kernels, load) and its wall/CPU spread, as the record holds them."""
    rec = _load("law_cost.json")
    cond = rec["conditions"]
    assert cond.startswith(f"clean clone of {rec['provenance']['commit'][:7]}") and "warm numba cache" in cond
    assert "NUMBA_NUM_THREADS=OMP_NUM_THREADS=MKL_NUM_THREADS=1" in cond and "nice -n 5" in cond
    assert rec["arguments"]["sizes"] == ["cone30=0.003", "wedge30=0.004,0.002"]
    ratio = [x["wall_seconds"] / x["cpu_seconds"] for x in rec["summary"]]
    _assert_says(_flat(_doc("flow.md")), [
        f"(`--sizes cone30=0.003 wedge30=0.004,0.002 --stabilization {rec['arguments']['stabilization']:g}`, "
        f"`benchmarks/results/law_cost.*`, recorded at {rec['provenance']['commit'][:7]}, "
        f"{rec['provenance']['date'][:10]}, a clean clone, 1 thread, `nice -n 5`, warm kernels, load "
        f"{_law_cost_loads()['law_cost']}, wall times {min(ratio):.1f}–{max(ratio):.1f} times the CPU times)",
    ], "docs/flow.md", "law_cost.json does")


def test_test_run_paragraph_of_the_readme_is_the_ci_time_record():
    """README, "Install and run the test suite": the counts, times, load and commit of the latest
    `benchmarks/ci_time.py` record."""
    r = _load("ci_time.json")
    assert r["exit_code"] == 0 and "failed" not in r["counts"] and r["cpus"] == 2

    def mmss(s):
        return f"{int(s // 60)} min {int(round(s % 60)):02d} s"

    flat = _flat((ROOT / "README.md").read_text())
    claims = [
        f"on a clean clone of {r['provenance']['commit'][:7]}, {r['provenance']['date'][:10]}, load average "
        f"{r['loadavg_before'][0]:.1f} before and {r['loadavg_after'][0]:.1f} after",
        f"exit code 0, {r['counts']['passed']} passed, {r['counts']['xfailed']} xfailed, "
        f"**{mmss(r['test_seconds'])} of tests, {mmss(r['total_seconds'])} in all**",
        f"{r['user_cpu_seconds']:.0f} s user CPU (`benchmarks/results/ci_time.*`",
    ]
    _assert_says(flat, claims, "README", "ci_time.json does")


def _git_message(commit):
    import subprocess

    return subprocess.run(["git", "show", "-s", "--format=%B", commit], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout


def test_arclength_law_cost_conditions_are_the_record():
    """docs/flow.md and README's law-cost row: law_cost_arclength's load was not recorded (the file
    is the one 6681b64 committed); its wall/CPU spread at the digits shown. law_cost_stabilized.json
    (4c0091c, before the arclength fallback) is marked superseded and quoted nowhere."""
    assert _git_text("6681b64", "law_cost_arclength.json") == (RESULTS / "law_cost_arclength.json").read_text()
    ratio = [x["wall_seconds"] / x["cpu_seconds"] for x in _load("law_cost_arclength.json")["summary"]]
    _assert_says(_flat(_doc("flow.md")), [
        f"`nice -n 5`, load not recorded, wall times {min(ratio):.1f}–{max(ratio):.1f} times the CPU times) neither "
        f"refined mesh reaches the law",
    ], "docs/flow.md", "law_cost_arclength.json does")
    row = _benchmark_rows()["python benchmarks/law_cost.py --sizes cone30=0.003 wedge30=0.004,0.002 --stabilization 2.5"]
    _assert_says(row, ["(`--sizes cone30=0.001 wedge30=0.0011 --laws local dilatant --stabilization 2.5`, 26f5c74-dirty, "
                       "2026-12-17, load not recorded, `law_cost_arclength.*`)"],
                 "README's law-cost row", "law_cost_arclength.json does")
    assert _load("law_cost_arclength.json")["arguments"]["sizes"] == ["cone30=0.001", "wedge30=0.0011"]
    prov = _load("law_cost_stabilized.json")["provenance"]
    assert prov["status"] == "superseded" and prov["superseded_by"] == "law_cost.json"
    for text in [_doc(n) for n in ("flow.md", "coupling.md", "fluidity.md")] + [(ROOT / "README.md").read_text()]:
        assert "law_cost_stabilized" not in text


def test_refined_cone_unknowns_of_docs_flow_are_the_mesh():
    """docs/flow.md: "the once-refined cone30 (both element sizes of the case mesh halved, 10578
    unknowns)": the Taylor-Hood unknowns of that mesh as the mesh generator makes it (about 1 s)."""
    from skfem import Basis, ElementTriP2, ElementVector

    from hopperfem.cases import load_case

    case = load_case("cone30")
    o = case.mesh_options
    mesh = case.geometry.mesh(case.with_mesh_options(element_size=o.element_size / 2,
                                                     outlet_element_size=o.outlet_element_size / 2).mesh_options)
    n = Basis(mesh, ElementVector(ElementTriP2())).N + mesh.p.shape[1]
    assert (f"On the once-refined cone30 (both element sizes of the case mesh halved, {n} unknowns) the path stops "
            f"before the law") in _flat(_doc("flow.md"))


def _bad_input_checks(path):
    """The bad inputs a test module checks, counted from its source: ``{"refused": n, "status_2": n,
    "raises": n}``: calls of its ``refused`` helper (`dem run` refuses: status 2, one line, no
    traceback, no result folder), ``main(...) == 2`` assertions and ``pytest.raises`` checks, each
    counted once per parameter set of the test's ``parametrize`` marks it depends on (through the
    parameter's name or a local name assigned from it), once if it depends on none."""
    import ast

    tree = ast.parse(path.read_text())
    lists = {t.id: len(node.value.elts) for node in tree.body if isinstance(node, ast.Assign)
             and isinstance(node.value, (ast.List, ast.Tuple)) for t in node.targets if isinstance(t, ast.Name)}

    def size(arg):
        if isinstance(arg, (ast.List, ast.Tuple)):
            return len(arg.elts)
        if isinstance(arg, ast.Name):
            return lists[arg.id]
        assert isinstance(arg, ast.Call) and arg.func.id == "range" and len(arg.args) == 1, ast.dump(arg)
        return arg.args[0].value

    def names(node):
        return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}

    counts = {"refused": 0, "status_2": 0, "raises": 0}
    for fn in tree.body:
        if not (isinstance(fn, ast.FunctionDef) and fn.name.startswith("test_")):
            continue
        params = []  # (the names a parametrize mark binds, how many parameter sets)
        for d in fn.decorator_list:
            if isinstance(d, ast.Call) and ast.unparse(d.func) == "pytest.mark.parametrize":
                params.append(({s.strip() for s in d.args[0].value.split(",")}, size(d.args[1])))
        depends = {p: {p} for ps, _ in params for p in ps}
        changed = True
        while changed:  # local names assigned from a parameter (or from such a name) depend on it
            changed = False
            for node in ast.walk(fn):
                if isinstance(node, ast.Assign):
                    src = set().union(*(depends[n] for n in names(node.value) if n in depends))
                    for t in node.targets:
                        for n in names(t):
                            if src - depends.get(n, set()):
                                depends[n] = depends.get(n, set()) | src
                                changed = True

        def times(node):
            used = set().union(*(depends[n] for n in names(node) if n in depends))
            k = 1
            for ps, n in params:
                k *= n if ps & used else 1
            return k

        for node in ast.walk(fn):
            if isinstance(node, ast.Call) and ast.unparse(node.func) == "refused":
                counts["refused"] += times(node)
            elif isinstance(node, ast.Call) and ast.unparse(node.func) == "pytest.raises":
                counts["raises"] += times(node)
            elif (isinstance(node, ast.Compare) and isinstance(node.left, ast.Call)
                  and ast.unparse(node.left.func) == "main" and ast.unparse(node.comparators[0]) == "2"):
                counts["status_2"] += times(node)
    return counts


def test_bad_input_counts_of_docs_dem_are_the_reliability_tests():
    """docs/dem.md, Reliability: the numbers of bad inputs are those the reliability tests check
    (counted from their source by `_bad_input_checks`)."""
    dem, walls = (_bad_input_checks(ROOT / "tests" / f"test_reliability_{n}.py") for n in ("dem", "walls"))
    assert walls["refused"] == walls["status_2"] == 0
    assert dem["refused"] > 20 and dem["status_2"] > 0 and dem["raises"] + walls["raises"] > 10  # the counter counts
    _assert_says(_flat(_doc("dem.md")), [
        f"{dem['refused']} bad case, particle and restart files and option values through `dem run` exit with status 2 "
        f"and one line naming the key, value or file, no traceback and no result folder left ({dem['status_2']} more, "
        f"a missing case file, an unwritable or non-folder `--out` and `--resume` without a restart, exit with "
        f"status 2 by name); {dem['raises'] + walls['raises']} bad arguments to the constructors and readers raise "
        f"an error naming the field or file;",
    ], "docs/dem.md", "tests/test_reliability_dem.py and test_reliability_walls.py do")


def test_layered_fill_verdicts_of_docs_static_are_the_record_and_the_2026_12_12_runs():
    """docs/static.md, "Filling cohesion for layered fills": the layered fills the tests make
    converge as verification_static.json records them; the table's verdicts are the single runs of
    2026-12-12 as docs/static.md of 9217d6c (the c = 0 columns) and of 25c82b1 (the default
    filling cohesion, without its times) gives them."""
    import re
    import subprocess

    rec, m, cite = _verification("static")
    assert "janssen_plane_phi30_layers8" in m  # ran without error: the fill converged (a failure raises)
    assert m["slice_wedge30_layers5_c0"]["converged"] and m["slice_cone30_layers6_c0"]["converged"]
    assert m["slice_wedge30_layers0_c0"]["converged"] and m["slice_cone30_layers0_c0"]["converged"]

    def cells(rows):
        return {r.strip("| ").split(" | ")[0]: [c.strip() for c in r.strip().strip("|").split(" | ")[1:]] for r in rows}

    def table(text):  # the table is indented in its bullet
        return cells(_table("\n".join(line.strip() for line in text.splitlines()), "| case | c = 0, 5 layers |"))

    old = {c: table(subprocess.run(["git", "show", f"{c}:docs/static.md"], cwd=ROOT, capture_output=True, text=True,
                                   check=True).stdout) for c in ("9217d6c", "25c82b1")}
    now = table(_doc("static.md"))
    assert sorted(now) == ["cone30", "silo2d", "siloaxi", "wedge30"]
    for case, (c5, c10, default) in now.items():
        assert [c5, c10] == old["9217d6c"][case][:2], case
        assert default == re.sub(r" \(.*\)$", "", old["25c82b1"][case][2]), case
    _assert_says(_flat(_doc("static.md")), [
        "The layered fills the tests make with the default filling cohesion converge (asserted, and recorded in "
        "`benchmarks/results/verification_static.json`): the tall plane bin in 8 layers "
        "(`test_tall_bin_follows_janssen`), wedge30 in 5 and cone30 in 6 layers",
        "Gravity load steps (`n_layers = 0`, the default) converge for c = 0 on wedge30 and cone30 (asserted, the same "
        "record)",
    ], "docs/static.md", "verification_static.json does")


# --- docs/dem.md "DEM discharge against Beverloo": the two validations' records and the flat silo
# run with the cone's design (benchmarks/results/flat_silo_design.json).

def _beverloo_rows(text, start, end):
    """The rate-table rows of docs/dem.md between the markers ``start`` and ``end``."""
    part = text[text.index(start):text.index(end)]
    return [line for line in part.splitlines() if line.startswith("| ") and line[2].isdigit()]


def _beverloo_row(run, d=0.004):
    h0, h1 = run["halves"]
    return (f"| {1e3 * run['outlet']:.0f} | {run['outlet'] / d:.0f} | {run['rate']:.4f} | {h0:.4f} | {h1:.4f} | "
            f"{run['bulk_density']:.0f} |")


def test_dem_beverloo_sections_of_docs_dem_are_the_validation_records():
    """docs/dem.md's cone and flat-silo tables, headers, fits, free exponents, bulk densities and
    the comparison of the two are the validation records."""
    text = _doc("dem.md")
    flat = _flat(text)
    ends = {"dem_beverloo_cone30": ("**30° cone**", "**Flat-bottomed silo**"),
            "dem_beverloo_flat_silo": ("**Flat-bottomed silo**", "**Why six outlets**")}
    recs = {}
    for name, (start, end) in ends.items():
        rec = recs[name] = _load(f"validation/{name}.json")
        rows = _beverloo_rows(text, start, end)
        runs = rec["details"]["runs"]
        assert rows == [_beverloo_row(r) for r in runs] and len(runs) == 6
        assert (f"(`{name}`, commit {rec['provenance']['commit'][:7]}, {rec['provenance']['date'][:10]}, "
                f"{rec['wall_time_s']:.0f} s wall") in flat
        det = rec["details"]
        side = "above" if rec["measured"] > rec["reference"] else "below"
        _assert_says(flat, [
            f"C = {rec['measured']:.3f} [{det['C_ci'][0]:.3f}, {det['C_ci'][1]:.3f}] "
            f"({100 * rec['relative_error']:.1f} % {side} 0.58), k = {det['k']:.2f} [{det['k_ci'][0]:.2f}, "
            f"{det['k_ci'][1]:.2f}] (meets [1, 2]), with the exponent free n = {det['free_exponent']:.2f} "
            f"[{det['free_exponent_ci'][0]:.2f}, {det['free_exponent_ci'][1]:.2f}] (95 % intervals; "
            f"ρ_b = {det['bulk_density']:.0f} kg/m³)"], "docs/dem.md", f"{name}.json does")
        assert rec["passed"] is True and all(rec["conditions"].values())
    cone, silo = recs["dem_beverloo_cone30"]["details"], recs["dem_beverloo_flat_silo"]["details"]
    assert f"the cone fit's 95 % interval is ±{0.5 * (cone['C_ci'][1] - cone['C_ci'][0]):.3f})" in flat
    assert cone["C_ci"][0] < silo["C_ci"][1]  # "the same C within the intervals"
    assert silo["k"] > cone["k"]
    _assert_says(flat, [
        f"({silo['runs'][0]['rate']:.3f} against {cone['runs'][0]['rate']:.3f} kg/s at D = 20 mm) with a larger k "
        f"({silo['k']:.2f} against {cone['k']:.2f})"], "docs/dem.md", "the two records do")


def test_reduced_twins_band_of_docs_dem_is_beverloos_law():
    """docs/dem.md (and the reduced twins' reference text): the published ranges C 0.55-0.65, k 1-2
    span -29 % ... +46 % about Beverloo's rate with C = 0.58, k = 1.5 at D/d = 6."""
    from coupling_studies.beverloo import beverloo_rate

    d = 0.004
    centre = beverloo_rate(6 * d, 0.58, 1.5, d, 1.0)
    low, high = beverloo_rate(6 * d, 0.55, 2.0, d, 1.0) / centre - 1, beverloo_rate(6 * d, 0.65, 1.0, d, 1.0) / centre - 1
    band = f"span −{-100 * low:.0f} % … +{100 * high:.0f} % about it at D/d = 6"
    assert band in _flat(_doc("dem.md"))
    assert band.replace("−", "-").replace("…", "...") in _load("validation/dem_beverloo_flat_silo_reduced.json")["source"]


def test_flat_silo_design_paragraph_of_docs_dem_is_the_record():
    """docs/dem.md "Why six outlets": benchmarks/results/flat_silo_design.json ran the validation's
    own machinery and seeds with its design (its rates are the validation record's, bitwise), and
    re-fitted its first four outlets and the four-outlet, 0.3 s record of c0d7553."""
    flat = _flat(_doc("dem.md"))
    r = _load("flat_silo_design.json")
    val = _load("validation/dem_beverloo_flat_silo.json")
    old = _git_record("9bdff62", "validation/dem_beverloo_flat_silo.json")  # the four-outlet, 0.3 s record
    assert old["provenance"]["commit"].startswith("c0d7553") and len(old["details"]["runs"]) == 4
    # "to the last bit or within 1 ulp": the validation record is of another machine, whose numpy post-processing
    # of the same trajectories can differ in the last bit
    assert [x["rate"] for x in r["runs"]] == pytest.approx([x["rate"] for x in val["details"]["runs"]], rel=1e-15, abs=0)
    for a, b in zip(r["runs"], val["details"]["runs"]):
        assert a["halves"] == pytest.approx(b["halves"], rel=1e-15, abs=0)
    assert (r["design"]["transient_s"], r["design"]["window_s"]) == (0.15, 0.5)
    assert not r["provenance"]["commit"].endswith("dirty")
    f, four, v, t = r["fit"], r["fit_first_four_outlets"], r["validation_record_refit"], r["timing"]
    assert abs(v["C"] - old["measured"]) < 1e-12 and v["commit"] == old["provenance"]["commit"]
    assert abs(f["C"] - val["measured"]) < 1e-8  # the fit (BLAS) of two machines

    def ci(x):
        return f"[{x[0]:.3f}, {x[1]:.3f}]"

    half = lambda x: 0.5 * (x["C_ci"][1] - x["C_ci"][0])  # noqa: E731
    _assert_says(flat, [
        f"(`benchmarks/flat_silo_design.py`, commit {r['provenance']['commit'][:7]}, {r['provenance']['date'][:10]}, "
        f"{t['wall_s']:.0f} s wall, {t['cpu_s']:.0f} s CPU, one thread, load average {t['load_before'][0]:.2f} before "
        f"and {t['load_after'][0]:.2f} after",
        f"give C = {four['C']:.3f} {ci(four['C_ci'])} (correlation of C and k {four['C_k_correlation']:.3f})",
        f"(the record of {v['commit'][:7]}, re-fitted in the same file) C = {v['C']:.3f} {ci(v['C_ci'])}",
        f"to better than ±{half(four):.2f}–{half(v):.2f}",
        f"interval to ±{half(f):.2f} by the wider span of D",
        f"(the six-outlet correlation is {f['C_k_correlation']:.3f})",
    ], "docs/dem.md", "flat_silo_design.json does")
    assert half(four) > 0.12 and half(v) > 0.12 > half(f)  # "too loose to test it at 12 %"


def test_bin_width_paragraph_of_docs_dem_is_the_record():
    """docs/dem.md "The bin's width": benchmarks/results/flat_silo_bin_width.json (the 80 mm rows
    are flat_silo_design.json's runs, the same seeds)."""
    flat = _flat(_doc("dem.md"))
    r = _load("flat_silo_bin_width.json")
    design = {x["outlet"]: x for x in _load("flat_silo_design.json")["runs"]}
    t, cases = r["timing"], r["cases"]
    assert not r["provenance"]["commit"].endswith("dirty")
    assert r["design_record_commit"] == _load("flat_silo_design.json")["provenance"]["commit"]
    narrow = [c for c in cases if c["bin"] == 0.08]
    wide = [c for c in cases if c["bin"] > 0.08]
    assert [c["outlet"] for c in narrow] == [0.028, 0.04] and len(wide) == 4
    for c in narrow:
        assert c["rate"] == design[c["outlet"]]["rate"] and c["halves"] == design[c["outlet"]]["halves"]
    for c in wide:
        assert c["n_particles"] == round(5000 * (c["bin"] / 0.08) ** 2)
        assert c["seed"] == [0.020, 0.024, 0.028, 0.032, 0.036, 0.040].index(c["outlet"])
        assert abs(c["rate_ratio_to_80mm"] - c["rate"] / design[c["outlet"]]["rate"]) < 1e-12
    ratio = {(c["outlet"], c["bin"]): c["rate_ratio_to_80mm"] for c in wide}
    split = max(abs(c["halves"][1] - c["halves"][0]) / c["rate"] for c in cases)
    escaped = [(c["outlet"], c["bin"]) for c in cases if c["escaped"]]
    claims = [
        f"commit {r['provenance']['commit'][:7]}, {r['provenance']['date'][:10]}, {t['wall_s']:.0f} s wall, "
        f"{t['cpu_s']:.0f} s CPU, one thread, load average {t['load_before'][0]:.2f} before and "
        f"{t['load_after'][0]:.2f} after",
        f"(where the 80 mm bin is {0.08 / 0.028:.1f} D and {0.08 / 0.04:.1f} D)",
        f"({wide[0]['n_particles']}, {wide[1]['n_particles']}; bed top {1e3 * min(c['bed_top'] for c in wide):.1f}–"
        f"{1e3 * max(c['bed_top'] for c in wide):.1f} mm against {1e3 * min(c['bed_top'] for c in narrow):.1f}–"
        f"{1e3 * max(c['bed_top'] for c in narrow):.1f} mm)",
        f"W / W(80 mm) = {ratio[0.028, 0.12]:.3f} and {ratio[0.028, 0.16]:.3f} at D = 28 mm, {ratio[0.04, 0.12]:.3f} "
        f"and {ratio[0.04, 0.16]:.3f} at D = 40 mm",
        f"differ by up to {100 * split:.1f} % of the rate",
    ]
    _assert_says(flat, claims, "docs/dem.md", "flat_silo_bin_width.json does")
    assert max(ratio.values()) < 1 + split  # "the wider bins do not raise the rate" beyond a window's split
    assert escaped == [(0.04, 0.16)] and "In the 160 mm bin at D = 40 mm one grain crossed a wall" in flat


def test_steady_wall_cell_section_of_docs_calibration_is_the_record():
    """docs/calibration.md's "The wall friction at steady sliding": its table and the numbers of
    its bullets, from wall_cell_steady.json (which carries the tilted cell's levels and the
    hoppers' mobilised friction it was compared with)."""
    rec = _load("wall_cell_steady.json")
    text = (ROOT / "docs" / "calibration.md").read_text()
    fmt = lambda x: "—" if x is None else f"{x:.3f}"  # noqa: E731

    def state(q):
        return "—" if not q["n"] else f"{q['n']}: {q['mean']:.3f} ({fmt(q['sd'])})"

    rows = [f"| {run['label']} | {s['n_steady']}/{s['n_levels']} | {s['rolling']['n']} | {s['all']['mean']:.3f} "
            f"({fmt(s['all']['sd'])}) | {state(s['rolling'])} | {state(s['sliding'])} |"
            for run in rec["runs"] for s in [run["summary"]]]
    assert _table(text, "| run | steady levels | rolling |") == rows
    runs = {run["label"]: run for run in rec["runs"]}
    p500, p2000, h12 = runs["P 500 Pa, 6 d"], runs["P 2000 Pa, 6 d"], runs["P 500 Pa, 12 d"]
    steady = [lv for run in rec["runs"] for lv in run["levels"] if lv["steady"]]
    every = [lv for run in rec["runs"] for lv in run["levels"]]

    def span(levels, key="mu_w"):
        v = [lv[key] for lv in levels]
        return min(v), max(v)

    slide = [lv for lv in steady if lv["rolling_fraction"] < 0.1]
    roll = [lv for lv in steady if lv["rolling_fraction"] >= 0.5]
    mid = [lv for lv in steady if 0.1 <= lv["rolling_fraction"] < 0.5]
    assert len(slide) + len(roll) + len(mid) == len(steady)
    f_roll, f_mid = span(roll, "rolling_fraction"), span(mid, "rolling_fraction")
    m_mid = span(mid)
    tilted = rec["tilted_cell"]["levels"]
    t_mu, t_s = span(tilted), span(tilted, "slip_number")
    hop = [r["upward"] for r in rec["hopper_mobilised"]["rows"]]
    mean500 = p500["summary"]["all"]["mean"]
    first = {(lv["seed"]): lv["state"] for lv in p500["levels"] if lv["slip_number_target"] == 0.01}
    assert first == {1: "rolling", 2: "sliding", 3: "rolling", 4: "sliding"}
    sliding_S = [(run["label"], lv["seed"], lv["slip_number_target"]) for run in rec["runs"] for lv in run["levels"]
                 if lv["state"] == "sliding" and lv["slip_number_target"] > 0.1]
    assert sliding_S == [("P 500 Pa, 12 d", 1, 0.3)]
    assert p2000["summary"]["sliding"]["n"] == 0 and p2000["summary"]["rolling_share"] == 1.0
    assert max(abs(lv["mu_w"] - lv["mu_w_drive"]) for lv in every) <= 0.006
    assert max(hop) < rec["tilted_cell"]["wall_friction"]
    claims = [
        f"μ_w {span(slide)[0]:.3f}–{span(slide)[1]:.3f}, the particle–wall friction 0.3",
        f"rolling fraction {f_roll[0]:.2f}–{f_roll[1]:.2f}: μ_w {span(roll)[0]:.3f}–{span(roll)[1]:.3f}",
        f"rolling fraction {f_mid[0]:.2f}–{f_mid[1]:.2f}) carry {m_mid[1]:.3f}–{m_mid[0]:.3f}",
        f"its μ_w ({t_mu[0]:.3f}–{t_mu[1]:.3f} at slip numbers {t_s[0]:.2f}–{t_s[1]:.2f})",
        f"at 500 Pa, {mean500:.3f}, is {mean500 / rec['tilted_cell']['wall_friction']:.2f} of the tilted cell's "
        f"{rec['tilted_cell']['wall_friction']:.3f}",
        f"mobilise {min(hop):.3f}–{max(hop):.3f} along their upward tangent",
        f"(μ_w {p2000['summary']['all']['mean']:.3f}, sd {p2000['summary']['all']['sd']:.3f})",
        f"layer gives {h12['summary']['all']['mean']:.3f} (sd {h12['summary']['all']['sd']:.3f}), the 6 d layer "
        f"{mean500:.3f} (sd {p500['summary']['all']['sd']:.3f})",
        f"({p500['summary']['rolling']['n']} of {p500['summary']['n_steady']} at 500 Pa, "
        f"{p2000['summary']['rolling']['n']} of {p2000['summary']['n_steady']} at 2000 Pa)",
        f"{p500['cpu_seconds']:.0f} s of CPU for the four seeds at 500 Pa",
        f"levels at S = 0.01 ({p500['levels'][0]['window_inertial_times']:.0f} t_i windows)",
        f"at most the particle–wall friction, {rec['options']['wall_friction']:g}) is below the bulk's yield ratio "
        f"μ_s ({_load('calibration.json')['mu_s']:.3f})",
    ]
    _assert_says(_flat(text), [_flat(c) for c in claims], "docs/calibration.md", "wall_cell_steady.json")


def test_calibration_with_the_steady_wall_cell_is_the_recorded_calibration_and_the_steady_record():
    """calibration_steady_wall.json (the outlet_study_steady_wall study's calibration) is the
    recorded calibration.json but for its wall cell, and that wall cell is the steady record's
    500 Pa run, level by level."""
    base, steady = _load("calibration.json"), _load("calibration_steady_wall.json")
    cell = _load("wall_cell_steady.json")["runs"][0]
    assert cell["label"] == "P 500 Pa, 6 d"
    changed = {k for k in set(base) | set(steady) if base.get(k) != steady.get(k)}
    assert changed == {"notes", "wall_friction", "wall_friction_err", "wall_cell", "options", "wall_cell_replaced"}
    assert {k for k in base["options"] if base["options"][k] != steady["options"][k]} == {"wall"}
    assert [lv["mu_w"] for lv in steady["wall_cell"]["levels"]] == [lv["mu_w"] for lv in cell["levels"]]
    assert steady["wall_friction"] == pytest.approx(cell["summary"]["all"]["mean"], rel=1e-12)
    assert steady["wall_cell_replaced"]["previous_wall_friction"] == base["wall_friction"]
    assert steady["wall_cell_replaced"]["from_commit"] == base["commit"]


def test_steady_wall_cell_sentence_of_docs_coupling_is_the_record():
    rec = _load("wall_cell_steady.json")
    p500 = rec["runs"][0]
    s = p500["summary"]
    assert p500["label"] == "P 500 Pa, 6 d" and s["rolling"]["n"] + s["sliding"]["n"] == s["n_steady"]
    claim = (f"{s['rolling']['n']} of its {s['n_steady']} levels at 500 Pa roll and carry {s['rolling']['min']:.3f}–"
             f"{s['rolling']['max']:.3f}, the others slide at {s['sliding']['min']:.3f}–{s['sliding']['max']:.3f}, "
             f"their mean {s['all']['mean']:.3f}")
    _assert_says(_flat((ROOT / "docs" / "coupling.md").read_text()), [_flat(claim)], "docs/coupling.md",
                 "wall_cell_steady.json")


def _steady_wall_study_rows(new, old):
    """docs/coupling.md's table of the study with the steady wall cell's μ_w against the recorded
    study (the tilted cell's): per hopper and model, each metric as "tilted → steady"."""
    key = lambda r: (r["geometry"], r["D_over_d"], r["model"])  # noqa: E731
    before = {key(r): r for r in old["rows"]}

    def pair(a, b, k, fmt):
        x = "—" if a["error"] is not None else format(a[k], fmt)
        y = "—" if b["error"] is not None else format(b[k], fmt)
        return f"{x} → {y}"

    rows = []
    for r in new["rows"]:
        a = before[key(r)]
        rows.append(f"| {r['geometry']} | {_dd(r['D_over_d'])} | {r['model']} | {pair(a, r, 'ratio', '.3f')} | "
                    f"{pair(a, r, 'wall_normal_l2', '.3f')} | {pair(a, r, 'wall_shear_l2', '.3f')} | "
                    f"{pair(a, r, 'velocity_l2', '.3f')} |")
    return rows


def test_steady_wall_study_section_of_docs_coupling_is_the_records():
    new, old = _load("outlet_study_steady_wall.json"), _load("outlet_study.json")
    cal = _load("calibration_steady_wall.json")
    text = (ROOT / "docs" / "coupling.md").read_text()
    assert _table(text, "| geometry | D/d | model | W_FEM/W_DEM |") == _steady_wall_study_rows(new, old)
    key = lambda r: (r["geometry"], r["D_over_d"], r["model"])  # noqa: E731
    before = {key(r): r for r in old["rows"]}
    # the same DEM runs (a row without a FEM solution carries no DEM rate)
    same = [(before[key(r)]["W_dem"], r["W_dem"]) for r in new["rows"]
            if r["W_dem"] is not None and before[key(r)]["W_dem"] is not None]
    assert len(same) >= 12 and all(a == b for a, b in same)
    ms, mo = new["model_summary"], old["model_summary"]
    both = [r for r in new["rows"] if r["error"] is None and before[key(r)]["error"] is None]
    up = [r["ratio"] / before[key(r)]["ratio"] - 1 for r in both]
    lost = [r for r in new["rows"] if r["error"] is not None and before[key(r)]["error"] is None]
    wn = [(r, before[key(r)]) for r in both if r["model"] == "dilatant"]
    claims = [
        f"μ_w = {cal['wall_friction']:.3f} ± {cal['wall_friction_err']:.3f}",
        f"the tilted cell's {cal['wall_cell_replaced']['previous_wall_friction']:.3f}",
        f"{new['commit'][:7]}", f"{sum(new['case_seconds'].values()) / 60:.0f} min",
        f"the local law meets it at {ms['local']['wall_normal_met']} of 9 hoppers (tilted: {mo['local']['wall_normal_met']})",
        f"the dilatant law at {ms['dilatant']['wall_normal_met']} of its {ms['dilatant']['solved']} solutions "
        f"(tilted: {mo['dilatant']['wall_normal_met']} of {mo['dilatant']['solved']})",
        f"falls in all {len(wn)} hoppers where the dilatant law is solved with both",
        f"rises by {100 * min(up):.1f}–{100 * max(up):.1f} %",
        "the dilatant law reaches the law at " + f"{ms['dilatant']['solved']} of 9 hoppers (tilted: {mo['dilatant']['solved']})",
        "lost: " + ", ".join(f"{r['geometry']} D/d {_dd(r['D_over_d'])}" for r in lost),
    ]
    assert all(b["wall_normal_l2"] > a["wall_normal_l2"] for a, b in wn)
    wedge = [(before[key(r)], r) for r in both if r["geometry"] == "wedge"]
    old_ws = [a["wall_shear_l2"] for a in (before[key(r)] for r in new["rows"] if r["geometry"] == "wedge")
              if a["error"] is None]
    assert all(b["wall_shear_l2"] > a["wall_shear_l2"] for a, b in wedge)
    cones = {(r["D_over_d"] > 7): [] for r in both}
    for r in both:
        if r["geometry"] == "cone":
            cones[r["D_over_d"] > 7].append(r["wall_shear_l2"] - before[key(r)]["wall_shear_l2"])
    assert all(x > 0 for x in cones[False]) and all(x < 0 for x in cones[True])
    claims.append(f"rises at every wedge ({min(old_ws):.2f}–{max(old_ws):.2f} to "
                  f"{min(b['wall_shear_l2'] for _, b in wedge):.2f}–{max(b['wall_shear_l2'] for _, b in wedge):.2f})")
    # "Two of them ... are lost with the hoppers' own mobilised friction too"; "the continuation ... stops above it"
    diag = [r["hopper"] for r in _load("wall_friction_diagnostic.json")["rows"]
            if (r["error"] or "").startswith("with the mobilised mu_w")]
    names = [f"study {r['geometry']} D/d {r['D_over_d']:.1f}" for r in lost]
    assert set(diag) < set(names)
    assert len(diag) == 2
    claims.append("Two of them, " + " and ".join(f"{h.split()[1]} D/d {_dd(float(h.split()[-1]))}" for h in diag)
                  + ", are lost")
    import re

    stops = [re.search(r"the wall-friction continuation from mu_pw = 0.3 converged down to mu_w = ([0-9.]+)", r["error"])
             for r in lost]
    wedge_stops = [m.group(1) for m, r in zip(stops, lost) if r["geometry"] == "wedge"]
    assert all(m is not None for m, r in zip(stops, lost) if r["geometry"] == "wedge") and len(wedge_stops) == 2
    assert all("the wall-friction continuation could not start: the law at mu_pw = 0.3 fails too" in r["error"]
               for r in lost if r["geometry"] == "cone")
    claims.append(f"stops at {wedge_stops[0]} and {wedge_stops[1]} at the wedges, and at the cone the law fails at 0.3")
    _assert_says(_flat(text), [_flat(c) for c in claims], "docs/coupling.md", "outlet_study_steady_wall.json")


def test_steady_wall_bullet_of_the_readme_is_the_records():
    cal, new, old = _load("calibration_steady_wall.json"), _load("outlet_study_steady_wall.json"), _load("outlet_study.json")
    ms, mo = new["model_summary"], old["model_summary"]
    claims = [f"μ_w = {cal['wall_friction']:.3f} ± {cal['wall_friction_err']:.3f} against the default tilted cell's "
              f"{cal['wall_cell_replaced']['previous_wall_friction']:.3f}",
              f"met at {ms['local']['wall_normal_met']} of 9 hoppers with the local law ({mo['local']['wall_normal_met']} "
              f"with the default) and the dilatant law solves {ms['dilatant']['solved']} of 9 ({mo['dilatant']['solved']})"]
    _assert_says(_flat((ROOT / "README.md").read_text()), [_flat(c) for c in claims], "README.md",
                 "calibration_steady_wall.json, outlet_study_steady_wall.json")


def test_rolling_friction_line_of_docs_calibration_and_coupling_is_the_records():
    """The steady cell's μ_w against its first layer's rolling fraction, and the hoppers' walls
    at their own rolling fraction (wall_contacts.json), as docs/calibration.md and docs/coupling.md
    quote them."""
    from coupling_studies.wall_cell import rolling_friction_line

    rec = _load("wall_cell_steady.json")
    line = rolling_friction_line([lv for run in rec["runs"] for lv in run["levels"]])
    rows = _load("wall_contacts.json")["rows"]
    at = {r["hopper"]: line["a"] + line["b"] * r["rolling_fraction"] for r in rows}
    wedges = [r for r in rows if "wedge" in r["hopper"]]
    cones = {r["hopper"]: at[r["hopper"]] - r["upward"] for r in rows if "cone" in r["hopper"]}
    f = [r["rolling_fraction"] for r in rows]
    mob = [r["upward"] for r in rows]
    for geometry in ("cone", "wedge"):  # "falling with D/d as the mobilised friction rises"
        by_dd = sorted((r for r in rows if r["hopper"].startswith(f"study {geometry}")), key=lambda r: r["D_over_d"])
        assert len(by_dd) >= 4 and all(a["rolling_fraction"] >= b["rolling_fraction"] and a["upward"] <= b["upward"]
                                       for a, b in zip(by_dd, by_dd[1:]))
    mean = rec["runs"][0]["summary"]["all"]["mean"]
    main = rows[0]
    assert main["hopper"] == "main job wedge30"
    calib = [f"Over the {line['n']} steady levels", f"μ_w = {line['a']:.3f} − {-line['b']:.3f} f with an rms "
             f"deviation of {line['rms']:.3f}",
             f"f = {min(f):.2f}–{max(f):.2f}", f"mobilise {min(mob):.3f}–{max(mob):.3f}",
             f"gives {min(at.values()):.3f}–{max(at.values()):.3f}: within "
             f"{max(abs(at[r['hopper']] - r['upward']) for r in wedges):.3f} of the mobilised friction",
             f"{cones['study cone D/d 6.0']:.3f} above it at the cone D/d 6 and {cones['study cone D/d 12.0']:.3f} at D/d 12",
             f"mean ({mean:.3f}, f ≈ {(mean - line['a']) / line['b']:.2f} on the line)"]
    _assert_says(_flat((ROOT / "docs" / "calibration.md").read_text()), [_flat(c) for c in calib],
                 "docs/calibration.md", "wall_cell_steady.json, wall_contacts.json")
    coupling = [f"fraction {main['rolling_fraction']:.2f} here", f"at that rolling fraction, {at[main['hopper']]:.3f}"]
    assert abs(at[main["hopper"]] - main["upward"]) < 0.005
    _assert_says(_flat((ROOT / "docs" / "coupling.md").read_text()), [_flat(c) for c in coupling],
                 "docs/coupling.md", "wall_cell_steady.json, wall_contacts.json")


# --- the monolithic Newton and the smoothed yield kink: law_cost_newton and law_cost_kink.

def test_law_cost_newton_and_kink_numbers_in_readme_and_docs_fluidity_are_the_records():
    newton, kink = _load("law_cost_newton.json"), _load("law_cost_kink.json")

    def row(record, case, law):
        (r,) = [r for r in record["rows"] if r["case"] == case and r["law"] == law]
        return r

    def ratio(record, case, law):
        (r,) = [r for r in record["summary"] if r["case"] == case and r["law"] == law]
        return r["cpu_vs_local"]

    failed = [row(newton, case, law) for case in ("cone30", "wedge30")
              for law in ("nonlocal_newton", "nonlocal_dilatant_newton")]
    assert not any(r["converged"] for r in failed)
    cpu = sorted(r["cpu_seconds"] for r in failed)
    # law_cost_newton predates the option: the exact kink
    assert kink["arguments"]["kink_width"] == 0.01 and newton["arguments"].get("kink_width", 0.0) == 0.0
    cone, wedge = row(kink, "cone30", "nonlocal"), row(kink, "wedge30", "nonlocal")
    dil, dil_exact = row(kink, "wedge30", "nonlocal_dilatant"), row(newton, "wedge30", "nonlocal_dilatant")
    n_local, n_dil = row(kink, "wedge30", "nonlocal_newton"), row(kink, "wedge30", "nonlocal_dilatant_newton")
    assert all(r["converged"] for r in (cone, wedge, dil, n_local, n_dil))
    assert not row(kink, "cone30", "nonlocal_newton")["converged"]
    dil_cone = row(kink, "cone30", "nonlocal_dilatant")
    assert not dil_cone["converged"] and "stopped at 0.9999" in dil_cone["error"]
    readme = _flat((ROOT / "README.md").read_text())
    assert (f"`--laws nonlocal_newton nonlocal_dilatant_newton`, {newton['provenance']['commit'][:7]}, "
            f"{newton['provenance']['date'][:10]}, a clean clone, "
            f"`law_cost_newton.*`, docs/fluidity.md) fails on the 3.2k cone and the 7.6k wedge, local and "
            f"dilatant ({cpu[0]:.0f}–{cpu[-1]:.0f} s CPU); with the smoothed yield kink (`--kink-width "
            f"{kink['arguments']['kink_width']:g}`, {kink['provenance']['commit'][:7]}, `law_cost_kink.*`) the "
            f"staggered nonlocal law converges on both ({cone['cpu_seconds']:.1f} s, "
            f"{ratio(kink, 'cone30', 'nonlocal'):.1f}×; {wedge['cpu_seconds']:.1f} s, "
            f"{ratio(kink, 'wedge30', 'nonlocal'):.1f}×) and Newton on the wedge "
            f"({n_local['cpu_seconds']:.1f} s)") in readme
    doc = _flat(_doc("fluidity.md"))
    for claim in [
        f"`law_cost_newton.*`, {newton['provenance']['commit'][:7]}) it fails on every case",
        f"the dilatant law ({cpu[0]:.0f}–{cpu[-1]:.0f} s CPU)",
        f"(`law_cost_kink.*`, {kink['provenance']['commit'][:7]}, clean clone, κ = {kink['arguments']['kink_width']:g}",
        f"cone30 3.2k in {cone['outer_iterations']} outer iterations, {cone['cpu_seconds']:.1f} s CPU "
        f"({ratio(kink, 'cone30', 'nonlocal'):.1f}× local), W {cone['discharge_rate']:.4f} kg/s",
        f"wedge30 7.6k in {wedge['outer_iterations']}, {wedge['cpu_seconds']:.1f} s "
        f"({ratio(kink, 'wedge30', 'nonlocal'):.1f}×), W {wedge['discharge_rate']:.2f} kg/(s m)",
        f"the wedge in {dil['outer_iterations']} ({dil['cpu_seconds']:.1f} s against "
        f"{dil_exact['cpu_seconds']:.1f} s with the exact kink), W {dil['discharge_rate']:.2f}",
        f"(local {n_local['outer_iterations']} iterations, {n_local['cpu_seconds']:.1f} s; dilatant "
        f"{n_dil['outer_iterations']}, {n_dil['cpu_seconds']:.1f} s;",
    ]:
        assert claim in doc, claim


def test_the_discharge_record_of_the_2026_12_18_machine_in_docs_dem_is_the_record():
    m2 = _load("dem_discharge_machine2.json")
    by_d = {round(1e3 * x["outlet_m"]): x for x in m2["results"]}
    med = {D: x["median"] for D, x in by_d.items()}
    assert f"{med[20]['rest']['ms_per_step']:.3f}" == f"{med[40]['rest']['ms_per_step']:.3f}"  # "for both"
    assert (f"(`dem_discharge_machine2.*`, {m2['provenance']['commit'][:7]}, the dem_walls benchmark on the other "
            f"core) the ratio is **{by_d[20]['ratio_discharge_to_rest']:.2f} at D = 20 mm and "
            f"{by_d[40]['ratio_discharge_to_rest']:.2f} at D = 40 mm** (rest {med[20]['rest']['ms_per_step']:.3f} "
            f"ms/step for both, discharge {med[20]['discharge']['ms_per_step']:.3f} and "
            f"{med[40]['discharge']['ms_per_step']:.3f}; {med[20]['discharge']['rebuilds_per_1000']:.0f} and "
            f"{med[40]['discharge']['rebuilds_per_1000']:.0f} list builds per 1000 steps)") in _flat(_doc("dem.md"))


def test_outer_iterations_of_the_study_nonlocal_wedges_in_docs_fluidity_are_the_record():
    """docs/fluidity.md, step control: the study's smoothed-kink nonlocal law on the wedges at D/d 20
    and 30 converges within the default 30 pseudo-time steps, in the record's outer iterations."""
    rec = _load("outlet_study.json")
    by = {(r["geometry"], round(r["D_over_d"]), r["model"]): r for r in rec["rows"]}
    w20, w30 = by["wedge", 20, "nonlocal"], by["wedge", 30, "nonlocal"]
    assert w20["error"] is None and w30["error"] is None
    assert _study_nonlocal_inputs()[2]["nonlocal"] == 0.01
    _assert_says(_flat(_doc("fluidity.md")), [
        f"With the smoothed kink (κ = 0.01, the study's nonlocal law) the default limit suffices on both: "
        f"{w20['nonlocal_iterations']} and {w30['nonlocal_iterations']} outer iterations "
        "(`benchmarks/results/outlet_study.json`)"], "docs/fluidity.md", "outlet_study.json")

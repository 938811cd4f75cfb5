"""The numbers README.md ("Validation at a glance") and docs/coupling.md quote from recorded
results, asserted against those records at the precision the text gives them.

The validation table itself is checked by tests/test_validate.py; these are the sentences around
it that quote a record (the outlet-size study, the main comparison, the DEM validations' fitted
constants). A re-recorded result that moves a quoted number fails here until the text is changed.
"""

import json
from pathlib import Path

import pytest

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"


def _load(name):
    return json.loads((RESULTS / name).read_text())


def test_outlet_study_numbers_quoted_in_the_readme():
    """README: "the dilatant law (pressure-jump stabilized) converges in every row and meets the
    discharge targets in all four: wedge +7.3 % (D/d 6.7), +3.1 % (D/d 10), cone −6.5 % (D/d 6),
    +1.8 % (D/d 8); the local and nonlocal laws +35–53 %; velocity met only by the dilatant law at
    wedge D/d 6.7 and cone D/d 8; wall normal stress met but by the cone's local D/d 6 row and both
    dilatant cone rows"."""
    rows = _load("outlet_study.json")["rows"]
    by = {(r["geometry"], round(r["D_over_d"], 1), r["model"]): r for r in rows}
    assert all(r["error"] is None for r in rows) and len(rows) == 12
    dil = [round(100 * (by[k]["ratio"] - 1), 1) for k in
           (("wedge", 6.7, "dilatant"), ("wedge", 10.0, "dilatant"), ("cone", 6.0, "dilatant"), ("cone", 8.0, "dilatant"))]
    assert dil == [7.3, 3.1, -6.5, 1.8]
    assert all(by[k]["discharge_met"] for k in by if k[2] == "dilatant")
    others = [r["ratio"] for r in rows if r["model"] in ("local", "nonlocal")]
    assert round(100 * (min(others) - 1)) == 35 and round(100 * (max(others) - 1)) == 53
    met = sorted((r["geometry"], round(r["D_over_d"], 1), r["model"]) for r in rows if r["velocity_l2"] <= 0.15)
    assert met == [("cone", 8.0, "dilatant"), ("wedge", 6.7, "dilatant")]  # the limit: 15 %
    missed = sorted((r["geometry"], round(r["D_over_d"], 1), r["model"]) for r in rows if r["wall_normal_l2"] > 0.2)
    assert missed == [("cone", 6.0, "dilatant"), ("cone", 6.0, "local"), ("cone", 8.0, "dilatant")]


def test_main_comparison_numbers_quoted_in_the_docs():
    """README: on the default wedge (the dilatant law) the discharge target is met (13.34 against
    12.61 ± 0.08 kg/(s m), +6 %), the wall normal stress target met (0.175), the velocity target
    missed (0.177); docs/coupling.md's table: the same, velocity 0.179 scaled to the DEM rate,
    solid fraction above the outlet 0.469 / 0.531."""
    rec = _load("compare_wedge30.json")
    assert rec["model"] == "dilatant" and "fallback" not in rec
    d = rec["discharge"]
    assert (round(d["dem"], 2), round(d["dem_error"], 2), round(d["fem"], 2)) == (12.61, 0.08, 13.34)
    assert round(100 * d["fem_vs_dem"]) == 6
    targets = {t["name"].split()[0]: t for t in rec["targets"]}
    assert targets["discharge"]["met"] and not targets["velocity"]["met"] and targets["wall"]["met"]
    assert round(targets["velocity"]["value"], 3) == 0.177 and round(targets["wall"]["value"], 3) == 0.175
    m = rec["metrics"]
    assert round(m["velocity"]["velocity_relative_l2_flowing_fem_scaled_to_dem_rate"], 3) == 0.179
    assert (round(m["outlet"]["dem_solid_fraction_above_outlet"], 3),
            round(m["outlet"]["fem_solid_fraction_above_outlet"], 3)) == (0.469, 0.531)


@pytest.mark.parametrize("name, C, k, passed", [("dem_beverloo_cone30", 0.63, 1.14, True),
                                                ("dem_beverloo_flat_silo", 0.49, None, False)])
def test_dem_beverloo_constants_quoted_in_the_readme(name, C, k, passed):
    """README: "the 30° cone passes (C = 0.63, k = 1.14), the flat silo fails (C = 0.49, 15 % low)"."""
    rec = _load(f"validation/{name}.json")
    assert round(rec["measured"], 2) == C and rec["passed"] is passed
    if k is not None:
        assert round(rec["details"]["k"], 2) == k
    else:
        assert round(100 * (1 - rec["measured"] / rec["reference"])) == 15


def test_dem_column_and_liggghts_records_quoted_in_the_readme():
    """README: the settled column "asserted within 1 %; recorded 0.04 %"; our DEM against LIGGGHTS
    "asserted within 5 % and 2 combined σ; recorded 0.8 %, 0.4 σ"."""
    col = _load("validation/dem_column_stress_balance.json")
    assert col["tolerance"] == 0.01 and round(100 * col["relative_error"], 2) == 0.04
    lig = _load("validation/liggghts_crosscheck_cone30.json")
    assert lig["tolerance"] == 0.05 and round(100 * lig["relative_error"], 1) == 0.8
    assert round(lig["details"]["rate_difference"]["in_sigmas"], 1) == 0.4


def test_outlet_study_targets_paragraph_of_docs_coupling():
    """docs/coupling.md, "Targets": wedge D/d 6.7 local +47 %, nonlocal +46 %; cone D/d 6 local
    +53 %, nonlocal +47 %; cone D/d 8 local +40 %, nonlocal +36 %; wedge D/d 10 local +36 %,
    nonlocal +35 %; velocity 0.140 (wedge D/d 6.7) and 0.124 (cone D/d 8) for the dilatant law,
    0.182 in its other two rows; wall normal stress 0.09–0.14 on the wedge, the dilatant cone rows
    0.259, the cone's local D/d 6 row 0.216, the other cone rows 0.16–0.18."""
    rows = _load("outlet_study.json")["rows"]
    by = {(r["geometry"], round(r["D_over_d"], 1), r["model"]): r for r in rows}

    def pct(key, digits=0):
        return round(100 * (by[key]["ratio"] - 1), digits)

    assert (pct(("wedge", 6.7, "local")), pct(("wedge", 6.7, "nonlocal"))) == (47, 46)
    assert (pct(("wedge", 10.0, "local")), pct(("wedge", 10.0, "nonlocal"))) == (36, 35)
    assert (pct(("cone", 6.0, "local")), pct(("cone", 6.0, "nonlocal"))) == (53, 47)
    assert (pct(("cone", 8.0, "local")), pct(("cone", 8.0, "nonlocal"))) == (40, 36)
    vel = [round(by[g, D, "dilatant"]["velocity_l2"], 3) for g, D in (("wedge", 6.7), ("cone", 8.0), ("wedge", 10.0),
                                                                      ("cone", 6.0))]
    assert vel == [0.140, 0.124, 0.182, 0.182]
    wedge = [r["wall_normal_l2"] for r in rows if r["geometry"] == "wedge"]
    assert (round(min(wedge), 2), round(max(wedge), 2)) == (0.09, 0.14)
    assert [round(by["cone", D, "dilatant"]["wall_normal_l2"], 3) for D in (6.0, 8.0)] == [0.259, 0.259]
    assert round(by["cone", 6.0, "local"]["wall_normal_l2"], 3) == 0.216
    cone = [r["wall_normal_l2"] for r in rows if r["geometry"] == "cone" and r["model"] != "dilatant"
            and (round(r["D_over_d"], 1), r["model"]) != (6.0, "local")]
    assert (round(min(cone), 2), round(max(cone), 2)) == (0.16, 0.18)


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

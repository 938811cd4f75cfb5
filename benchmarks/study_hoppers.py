"""What the scripts that re-read the recorded outlet study share: each study hopper's geometry and
comparison options from the study's config, and the writing of a record (JSON, markdown).

Used by `bed_top_stress.py`, `wall_friction_diagnostic.py` and `wall_contacts.py`; the study
itself builds its cases in `coupling_studies.studies.outlet_cases.outlet_case`, and each script
checks what it re-computes against the study's record.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def study_parameters(study: dict) -> dict:
    """The ``[parameters]`` table of the config the study record names."""
    import tomllib

    return tomllib.loads((ROOT / study["config"]).read_text())["parameters"]


def study_hopper(row: dict, par: dict, cache_dir: str | None = None):
    """``(geometry, options)`` of the study row's hopper: its `study_geometry` and the comparison
    options `outlet_case` gives it (the full run, the recorded calibration file, the geometry as
    an override), with ``cache_dir`` as the RunCache."""
    from coupling_studies.hopper_comparison import ComparisonOptions
    from coupling_studies.studies.outlet_cases import study_geometry

    g = row["geometry"]
    opts = ComparisonOptions.for_mode(quick=False, calibration="rheometer", seed=1, progress=False,
                                      cache_dir=cache_dir, calibration_file=par["calibration_file"])
    geom = study_geometry(g, row["outlet_size"], par["bin_ratio"], par[f"{g}_bin_clearance"],
                          par[f"{g}_bin_height_factor"], opts.dem.diameter)
    if abs(geom.bin_size - row["bin_size"]) > 1e-12:
        raise RuntimeError(f"{g} D/d {row['D_over_d']:.1f}: bin {geom.bin_size} is not the record's {row['bin_size']}")
    kind = "wedge" if g == "wedge" else "conical"
    fields = {"outlet_width" if g == "wedge" else "outlet_diameter": geom.outlet_size,
              "bin_width" if g == "wedge" else "bin_diameter": geom.bin_size, "bin_height": geom.bin_height}
    return geom, dataclasses.replace(opts, geometry_overrides={kind: fields})


def record_parser(doc: str, record: str):
    """The command line of a script that re-reads the main job and the study: ``--cache`` (the
    main job's DEM run), ``--study-cache`` (the study's; none: no study rows), ``--study`` (its
    record), ``--record`` (the output stem, default ``record`` in benchmarks/results)."""
    import argparse

    results = ROOT / "benchmarks" / "results"
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--cache", default="results/cache", help="RunCache with the main job's DEM run")
    ap.add_argument("--study-cache", default=None, help="RunCache with the outlet study's DEM runs (none: no study rows)")
    ap.add_argument("--study", default=str(results / "outlet_study.json"))
    ap.add_argument("--record", default=str(results / record))
    return ap


def write_record(stem: str, record: dict, title: str, description: str, header: list[str],
                 rows: list[str]) -> None:
    """``stem.json`` (``record``, with its ``provenance``) and ``stem.md``: the title, the
    provenance line, the description and the table (``header`` names, ``rows`` its markdown
    lines); the markdown also on stdout."""
    from hopperfem.provenance import markdown_line

    lines = [f"# {title}", "", markdown_line(record["provenance"]), "", description, "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header), *rows]
    Path(stem + ".json").write_text(json.dumps(record, indent=1))
    Path(stem + ".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))

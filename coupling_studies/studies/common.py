"""Shared machinery of the sweep studies: TOML tables to dataclasses, run, report folder."""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from pathlib import Path
from typing import Any

from coupling_studies.sweep import (
    CaseResult,
    ClusterOptions,
    SweepResult,
    code_fingerprint,
    run_sweep,
    to_jsonable,
)
from hopperfem.provenance import git_commit, utc_now

SOLVER_MODULES = (
    "hopperfem.flow", "hopperfem.forms", "hopperfem.material", "hopperfem.post",
    "hopperfem.geometry", "hopperfem.boundaries", "hopperfem.drucker_prager",
    "coupling_studies.flow_pattern", "coupling_studies.studies.cases",
)
"""Source files whose fingerprint keys the study cache: editing any of them recomputes."""

STUDIES: dict[str, type] = {}


def register(cls):
    """Class decorator: make a study dataclass available by its ``name``."""
    STUDIES[cls.name] = cls
    return cls


def study_from_dict(table: dict[str, Any]):
    """Build a study from a TOML/JSON table ``{"study": name, ...fields}``; unknown keys raise."""
    table = dict(table)
    name = table.pop("study", None)
    if name not in STUDIES:
        raise ValueError(f"study = {name!r} must be one of {sorted(STUDIES)}")
    cls = STUDIES[name]
    allowed = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ValueError(f"study {name!r}: unknown keys {unknown}; allowed: {sorted(allowed)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    return cls(**kwargs)


@dataclasses.dataclass(frozen=True)
class HopperStudyFields:
    """Fields every FEM hopper study shares; :meth:`case` turns them into one case's keywords.

    bin_size, bin_height, depth : bin width/diameter, bin height, slab depth (plane) [m]
    mesh_size, outlet_mesh_size : element sizes in the bulk and at the outlet [m]
    material : material table (:func:`hopperfem.material.material_from_dict`)
    solver : SolverOptions keywords
    """

    bin_size: float = 0.08
    bin_height: float = 0.02
    depth: float = 0.012
    mesh_size: float = 0.005
    outlet_mesh_size: float = 0.002
    material: dict = dataclasses.field(default_factory=lambda: {"law": "glass_beads"})
    solver: dict = dataclasses.field(default_factory=dict)

    def case(self, **varied) -> dict:
        """Keywords of one :func:`~coupling_studies.studies.cases.hopper_flow_case` call."""
        return dict(bin_size=self.bin_size, bin_height=self.bin_height, depth=self.depth,
                    material=dict(self.material), mesh_size=self.mesh_size,
                    outlet_mesh_size=self.outlet_mesh_size, solver=dict(self.solver), **varied)


def beverloo_fit_row(entry: dict) -> dict:
    """One CSV row of a Beverloo fit entry (fixed and free exponent, values and 95 % bounds)."""
    row = {"geometry": entry["geometry"], "outlet": entry["outlet"], "n_points": entry["n_points"]}
    for key in ("fixed_exponent", "free_exponent"):
        fit = entry.get(key, {})
        for name in ("C", "k", "exponent"):
            row[f"{key}.{name}"] = fit.get(name)
            ci = fit.get(f"{name}_ci")
            row[f"{key}.{name}_ci_low"] = ci[0] if ci else None
            row[f"{key}.{name}_ci_high"] = ci[1] if ci else None
        row[f"{key}.error"] = fit.get("error", "")
    return row


def as_tuple(name: str, values, kind=float, minimum: int = 1) -> tuple:
    """Validate a list field of a study: at least ``minimum`` values of type ``kind``."""
    try:
        out = tuple(kind(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {values!r} must be a list of {kind.__name__}") from None
    if len(out) < minimum:
        raise ValueError(f"{name} = {values!r} needs at least {minimum} values")
    return out


def as_subset(name: str, values, allowed: tuple[str, ...]) -> tuple[str, ...]:
    """Validate a list field of names: at least one, each one of ``allowed``."""
    out = as_tuple(name, values, str)
    if not set(out) <= set(allowed):
        raise ValueError(f"{name} = {out!r} must be a subset of {allowed}")
    return out


def run_study(study, out_dir: str | Path, cluster: ClusterOptions | None = None,
              cache_dir: str | Path | None = None, retry_failed: bool = False,
              progress: bool = True) -> dict:
    """Run every case of ``study`` on the cluster (cached), analyse, write the report folder.

    The folder gets ``parameters.json`` (study, cluster, platform; ``git_head``, the commit when the
    run ended, and ``date``, the UTC time it began), ``results.json``/``.csv``
    (one record per case, failed ones with their error), ``summary.json`` and the study's own
    tables and figures.  Returns the summary dict.
    """
    from coupling_studies.studies.cases import hopper_flow_case

    case = getattr(study, "case_function", None) or hopper_flow_case
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(cache_dir) if cache_dir else out / "cache"
    cluster = cluster or ClusterOptions()
    version = code_fingerprint(getattr(study, "code_modules", None) or SOLVER_MODULES)
    start, date = time.perf_counter(), utc_now()
    sweep = run_sweep(case, study.cases(), cache, cluster=cluster,
                      retry_failed=retry_failed, progress=progress, description=study.name,
                      version=version)
    wall_time = time.perf_counter() - start
    (out / "parameters.json").write_text(json.dumps(to_jsonable({
        "study": {"study": study.name, **dataclasses.asdict(study)},
        "cluster": dataclasses.asdict(cluster), "cache": str(cache),
        "code_fingerprint": version, "git_head": git_commit(), "date": date,
        "python": platform.python_version(), "machine": platform.node(),
    }), indent=1))
    sweep.write(out, "results")
    summary = study.analyse(sweep, out)
    summary.update({
        "study": study.name, "n_cases": len(sweep.results), "n_failed": len(sweep.failed),
        "n_computed": sweep.n_computed, "n_cached": sweep.n_cached, "wall_time_s": wall_time,
        "failed": [{"parameters": r.parameters, "error": r.error} for r in sweep.failed],
    })
    (out / "summary.json").write_text(json.dumps(to_jsonable(summary), indent=1,
                                                 allow_nan=False))
    return summary


def ok_values(sweep: SweepResult):
    """(parameters, value) of the successful cases."""
    return [(r.parameters, r.value) for r in sweep.results if r.ok]


def write_csv(path: Path, rows: list[dict]) -> None:
    import csv

    fields: list[str] = []
    for row in rows:
        fields += [k for k in row if k not in fields]
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def reanalyse(out_dir: str | Path) -> dict:
    """Redo the analysis of a report folder from its ``results.json`` (no case is run).

    Useful after changing an analysis, or when the solver sources changed since the run (the
    cache keys would no longer match).  Rewrites the tables, figures and ``summary.json``.
    """
    out = Path(out_dir)
    params = json.loads((out / "parameters.json").read_text())
    study = study_from_dict(params["study"])
    records = json.loads((out / "results.json").read_text())
    sweep = SweepResult(tuple(CaseResult.from_record(r) for r in records))
    summary = json.loads((out / "summary.json").read_text())
    summary.update(study.analyse(sweep, out))
    (out / "summary.json").write_text(json.dumps(to_jsonable(summary), indent=1,
                                                 allow_nan=False))
    return summary

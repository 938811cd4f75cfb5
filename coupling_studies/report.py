"""The comparison report: one folder with Markdown + HTML, PNG figures, a JSON of everything, VTU/XDMF.

``write_report(results, out_dir)`` takes a plain results dictionary (built by
``coupling_studies.hopper_comparison``; any producer may fill it) with these keys:

``title``, ``case``, ``mode`` : str; optional ``model`` (the FEM's continuum model)
``provenance`` : optional {input: {"value", "source"}}: every continuum input and where it came from
``parameters`` : nested dict of every parameter that made the results (JSON-serialisable)
``metrics`` : nested dict of floats
``targets`` : list of {"name", "value", "limit", "met", "note"}
``notes`` : list of str (the closing notes: what was chosen, why targets were missed)
``timings`` : dict of seconds
``mesh`` : {"points": (n, 2), "triangles": (t, 3)}  comparison points (FEM mesh vertices)
``fields`` : {"dem": {...}, "fem": {...}}  each with "velocity" (n, 2), "pressure" (n,) and
             optionally "speed", "solid_fraction", "inertial_number", "mu" (n,)
``profiles`` : list of {"label", "quantity", "coordinate" (k,), "dem" (k,), "fem" (k,),
               optional "dem_error" (k,)}
``wall`` : {"z" (k,), "normal": {"dem", "fem", "theory"}, "shear": {...}, optional "in_hopper"}
``discharge`` : {"dem", "fem", "beverloo" (float or None), optional "dem_error",
                 optional "dem_history": {"time", "mass"}, "units"}
``mu_I`` : optional {"I" (k,), "mu" (k,), "law": {"mu_s", "mu_2", "I_0"}}
``calibration`` : optional {"I", "mu", "mu_err", "fit": {...}, "source"}

Every file named in ``REPORT_FILES`` is always written (a figure without data says so).
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np

REPORT_FILES = (
    "report.md",
    "report.html",
    "results.json",
    "fields.vtu",
    "fields.xdmf",
    "figures/speed_maps.png",
    "figures/pressure_maps.png",
    "figures/profiles.png",
    "figures/wall_stress.png",
    "figures/discharge.png",
    "figures/mu_I.png",
)


# ----------------------------------------------------------------------------- JSON

def to_jsonable(obj):
    """Plain JSON types; numpy scalars and arrays become numbers and lists, non-finite -> None."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "__dataclass_fields__"):
        from dataclasses import asdict

        return to_jsonable(asdict(obj))
    return obj


def _fmt(x, digits=4):
    if x is None:
        return "—"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    try:
        f = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(f):
        return "nan"
    if f != 0 and (abs(f) < 1e-3 or abs(f) >= 1e5):
        return f"{f:.{digits - 1}e}"
    return f"{f:.{digits}g}"


def _flatten(d, prefix=""):
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flatten(v, key + ".")
        elif isinstance(v, (list, tuple, np.ndarray)) and np.size(v) > 6:
            continue
        else:
            out.append((key, v))
    return out


# ----------------------------------------------------------------------------- figures

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(ax, xlabel, ylabel):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)


def _save(plt, fig, path):
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _no_data(ax, text):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, wrap=True)
    ax.set_axis_off()


def _field_maps(results, name, label, path):
    plt = _plt()
    import matplotlib.tri as mtri

    mesh = results.get("mesh") or {}
    fields = results.get("fields") or {}
    fig, axes = plt.subplots(1, 3, figsize=(13, 5), constrained_layout=True)
    try:
        p = np.asarray(mesh["points"], float)
        tri = mtri.Triangulation(p[:, 0], p[:, 1], np.asarray(mesh["triangles"]))
        vals = {}
        for side in ("dem", "fem"):
            f = fields.get(side, {})
            if name == "speed" and "speed" not in f and "velocity" in f:
                v = np.asarray(f["velocity"], float)
                vals[side] = np.sqrt(np.sum(v**2, axis=1))
            else:
                vals[side] = np.asarray(f[name], float)
        finite = np.concatenate([v[np.isfinite(v)] for v in vals.values()])
        lo, hi = (float(np.min(finite)), float(np.max(finite))) if finite.size else (0.0, 1.0)
        if hi <= lo:
            hi = lo + 1.0
        levels = np.linspace(lo, hi, 21)
        for ax, side in zip(axes[:2], ("dem", "fem")):
            cs = ax.tricontourf(tri, np.nan_to_num(vals[side], nan=lo), levels=levels, cmap="viridis",
                                extend="both")
            ax.set_title(f"{side.upper()} {label}")
            ax.set_aspect("equal")
            ax.set_xlabel("x [m]")
        axes[0].set_ylabel("z [m]")
        fig.colorbar(cs, ax=axes[:2], shrink=0.8, label=label)
        diff = np.nan_to_num(vals["fem"] - vals["dem"], nan=0.0)
        m = float(np.max(np.abs(diff))) or 1.0
        cs2 = axes[2].tricontourf(tri, diff, levels=np.linspace(-m, m, 21), cmap="RdBu_r")
        axes[2].set_title(f"FEM − DEM {label}")
        axes[2].set_aspect("equal")
        fig.colorbar(cs2, ax=axes[2], shrink=0.8)
    except (KeyError, TypeError, ValueError) as exc:
        for ax in axes:
            _no_data(ax, f"no {name} field data ({exc})")
    _save(plt, fig, path)


def _profiles_figure(results, path):
    plt = _plt()
    profiles = results.get("profiles") or []
    n = max(1, len(profiles))
    fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 4), constrained_layout=True, squeeze=False)
    if not profiles:
        _no_data(axes[0, 0], "no profiles")
    for ax, pr in zip(axes[0], profiles):
        x = np.asarray(pr["coordinate"], float)
        dem = np.asarray(pr["dem"], float)
        err = pr.get("dem_error")
        if err is not None:
            ax.fill_between(x, dem - np.asarray(err, float), dem + np.asarray(err, float), alpha=0.25,
                            color="C0", label="DEM ± error")
        ax.plot(x, dem, "o-", ms=3, color="C0", label="DEM")
        ax.plot(x, np.asarray(pr["fem"], float), "-", color="C1", label="FEM")
        ax.set_title(pr.get("label", ""))
        _label(ax, "x [m]", pr.get("quantity", ""))
    _save(plt, fig, path)


def _wall_figure(results, path):
    plt = _plt()
    wall = results.get("wall") or {}
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5), constrained_layout=True)
    if "z" not in wall:
        for ax in axes:
            _no_data(ax, "no wall stress data")
    else:
        z = np.asarray(wall["z"], float)
        for ax, comp in zip(axes, ("normal", "shear")):
            d = wall.get(comp, {})
            styles = {"dem": ("o", "C0", "DEM"), "fem": ("-", "C1", "FEM"), "theory": ("--", "k", "Walker/Motzkus + Janssen")}
            for key, (st, col, lab) in styles.items():
                if d.get(key) is not None:
                    ax.plot(np.asarray(d[key], float), z, st, color=col, ms=3, label=lab)
            if "z_transition" in wall:
                ax.axhline(wall["z_transition"], color="grey", lw=0.8, ls=":")
            _label(ax, f"wall {comp} stress [Pa]", "z [m]")
    _save(plt, fig, path)


def _discharge_figure(results, path):
    plt = _plt()
    d = results.get("discharge") or {}
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    names, vals = [], []
    for key, lab in (("dem", "DEM"), ("fem", "FEM"), ("beverloo", "Beverloo")):
        v = d.get(key)
        if v is not None and np.isfinite(v):
            names.append(lab)
            vals.append(float(v))
    if vals:
        axes[0].bar(names, vals, color=["C0", "C1", "grey"][: len(vals)])
        if d.get("dem_error"):
            axes[0].errorbar([0], [vals[0]], yerr=[d["dem_error"]], color="k", capsize=4)
        axes[0].set_ylabel(f"discharge rate [{d.get('units', 'kg/s')}]")
    else:
        _no_data(axes[0], "no discharge rates")
    h = d.get("dem_history")
    if h and len(h.get("time", [])) > 1:
        axes[1].plot(h["time"], h["mass"], color="C0", label="DEM discharged mass")
        if "window" in h:
            for t in h["window"]:
                axes[1].axvline(t, color="grey", ls=":")
        axes[1].set_xlabel("t [s]")
        axes[1].set_ylabel(f"discharged mass [{h.get('units', 'kg')}]")
        axes[1].legend(fontsize=8)
    else:
        _no_data(axes[1], "no DEM discharge history")
    _save(plt, fig, path)


def _mu_I_figure(results, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
    cal = results.get("calibration") or {}
    mi = results.get("mu_I") or {}
    law = mi.get("law") or (cal.get("fit") if cal else None)
    plotted = False
    if mi.get("I") is not None and np.size(mi["I"]):
        ax.plot(mi["I"], mi["mu"], ".", ms=3, alpha=0.4, color="C0", label="DEM hopper (averaged, flowing)")
        plotted = True
    if cal.get("I") is not None and np.size(cal["I"]):
        ax.errorbar(cal["I"], cal["mu"], yerr=cal.get("mu_err"), fmt="s", color="C2", capsize=3,
                    label="DEM calibration cell (steady points)")
        plotted = True
    if law:
        all_i = [np.asarray(x, float) for x in (mi.get("I"), cal.get("I")) if x is not None and np.size(x)]
        imax = max([float(np.nanmax(a)) for a in all_i] + [1.0])
        i = np.linspace(0.0, imax, 200)
        mu = law["mu_s"] + (law["mu_2"] - law["mu_s"]) * i / (law["I_0"] + i)
        ax.plot(i, mu, "k-", label=f"μ(I) assumed by FEM (μs={law['mu_s']:.3f}, μ2={law['mu_2']:.3f}, I0={law['I_0']:.3f})")
        plotted = True
    if plotted:
        ax.set_xlabel("inertial number I")
        ax.set_ylabel("μ = τ̄ / p")
        ax.legend(fontsize=7)
    else:
        _no_data(ax, "no μ(I) data")
    _save(plt, fig, path)


# ----------------------------------------------------------------------------- ParaView

def _write_fields(results, out: Path):
    import meshio

    mesh = results.get("mesh") or {}
    p = np.asarray(mesh.get("points", np.zeros((3, 2))), float)
    t = np.asarray(mesh.get("triangles", np.array([[0, 1, 2]])), dtype=np.int64)
    pts = np.column_stack([p[:, 0], p[:, 1], np.zeros(len(p))])
    point_data = {}
    for side, f in (results.get("fields") or {}).items():
        for name, arr in f.items():
            a = np.asarray(arr, float)
            if a.ndim == 2 and a.shape[1] == 2:
                a = np.column_stack([a, np.zeros(len(a))])
            if a.shape[0] == len(p):
                point_data[f"{side}_{name}"] = a
    if "dem_velocity" in point_data and "fem_velocity" in point_data:
        point_data["fem_minus_dem_velocity"] = point_data["fem_velocity"] - point_data["dem_velocity"]
    m = meshio.Mesh(pts, [("triangle", t)], point_data=point_data)
    meshio.write(out / "fields.vtu", m)
    meshio.write(out / "fields.xdmf", m)


# ----------------------------------------------------------------------------- text

def _summary_tables(results):
    """(heading, rows) pairs shared by the Markdown and HTML writers."""
    tables = []
    targets = results.get("targets") or []
    if targets:
        rows = [("target", "value", "limit", "met", "note")]
        for t in targets:
            rows.append((t["name"], _fmt(t.get("value")), _fmt(t.get("limit")),
                         "MET" if t.get("met") else "MISSED", t.get("note", "")))
        tables.append(("Targets", rows))
    d = results.get("discharge") or {}
    if d:
        rows = [("quantity", "value")]
        for k in ("dem", "dem_error", "fem", "beverloo", "fem_vs_dem", "beverloo_vs_dem"):
            if k in d:
                rows.append((k, _fmt(d[k])))
        rows.append(("units", d.get("units", "kg/s")))
        tables.append(("Discharge rate", rows))
    law = (results.get("mu_I") or {}).get("law")
    cal = results.get("calibration") or {}
    if law or cal:
        rows = [("quantity", "value")]
        if law:
            rows += [(f"FEM law {k}", _fmt(law[k])) for k in ("mu_s", "mu_2", "I_0")]
        fit = cal.get("fit") if cal else None
        if fit:
            rows += [(f"fit {k}", f"{_fmt(fit[k])} ± {_fmt(fit[k + '_err'], 2)}") for k in ("mu_s", "mu_2", "I_0")]
            rows.append(("fit points", _fmt(fit.get("n_points"))))
        if cal and cal.get("source"):
            rows.append(("calibration", cal["source"]))
        if not cal:
            rows.append(("calibration", "none (constants given, see notes)"))
        tables.append(("μ(I) law", rows))
    prov = results.get("provenance") or {}
    if prov:
        rows = [("continuum input", "value", "where it came from")]
        for k, v in prov.items():
            val = v.get("value")
            rows.append((k, _fmt(val) if not isinstance(val, dict) else ", ".join(f"{a}={_fmt(b)}" for a, b in val.items()),
                         v.get("source", "")))
        tables.append((f"Continuum inputs (model: {results.get('model', '?')})", rows))
    metrics = results.get("metrics") or {}
    if metrics:
        tables.append(("Metrics", [("metric", "value")] + [(k, _fmt(v)) for k, v in _flatten(metrics)]))
    params = results.get("parameters") or {}
    if params:
        tables.append(("Parameters", [("parameter", "value")] + [(k, _fmt(v)) for k, v in _flatten(params)]))
    timings = results.get("timings") or {}
    if timings:
        tables.append(("Timings [s]", [("stage", "seconds")] + [(k, _fmt(v)) for k, v in timings.items()]))
    return tables


FIGURE_CAPTIONS = (
    ("figures/speed_maps.png", "Speed: DEM (averaged onto the FEM vertices) | FEM | difference"),
    ("figures/pressure_maps.png", "Pressure p = −tr σ / 3: DEM | FEM | difference"),
    ("figures/profiles.png", "Vertical velocity profiles across the outlet and at two heights"),
    ("figures/wall_stress.png", "Wall normal and shear stress along the wall"),
    ("figures/discharge.png", "Discharge rate: DEM, FEM, Beverloo; DEM discharged mass vs time"),
    ("figures/mu_I.png", "μ(I): measured in the DEM hopper against the law the FEM assumed"),
)


def _markdown(results):
    lines = [f"# {results.get('title', 'DEM vs FEM hopper comparison')}", ""]
    lines.append(f"Case `{results.get('case', '?')}`, mode `{results.get('mode', '?')}`.")
    lines.append("")
    for heading, rows in _summary_tables(results):
        lines += [f"## {heading}", ""]
        lines.append("| " + " | ".join(rows[0]) + " |")
        lines.append("|" + "---|" * len(rows[0]))
        for r in rows[1:]:
            lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |")
        lines.append("")
    lines += ["## Figures", ""]
    for f, cap in FIGURE_CAPTIONS:
        lines += [f"**{cap}**", "", f"![{cap}]({f})", ""]
    lines += ["## Files for ParaView", "", "`fields.vtu`, `fields.xdmf` (+ `.h5`): DEM and FEM fields on the FEM vertices.", ""]
    notes = results.get("notes") or []
    if notes:
        lines += ["## Closing notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(lines)


def _html(results):
    e = html.escape
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'>",
             f"<title>{e(results.get('title', 'comparison'))}</title>",
             "<style>body{font-family:sans-serif;max-width:1300px;margin:auto}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:2px 8px}"
             ".MET{background:#cfc}.MISSED{background:#fcc}img{max-width:100%}</style></head><body>",
             f"<h1>{e(results.get('title', 'DEM vs FEM hopper comparison'))}</h1>",
             f"<p>Case <code>{e(str(results.get('case', '?')))}</code>, mode <code>{e(str(results.get('mode', '?')))}</code>.</p>"]
    for heading, rows in _summary_tables(results):
        parts.append(f"<h2>{e(heading)}</h2><table><tr>" + "".join(f"<th>{e(c)}</th>" for c in rows[0]) + "</tr>")
        for r in rows[1:]:
            cls = ""
            if heading == "Targets":
                cls = f" class='{r[3]}'"
            parts.append(f"<tr{cls}>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>")
        parts.append("</table>")
    parts.append("<h2>Figures</h2>")
    for f, cap in FIGURE_CAPTIONS:
        parts.append(f"<figure><img src='{e(f)}' alt='{e(cap)}'><figcaption>{e(cap)}</figcaption></figure>")
    notes = results.get("notes") or []
    if notes:
        parts.append("<h2>Closing notes</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in notes) + "</ul>")
    parts.append("</body></html>")
    return "\n".join(parts)


# ----------------------------------------------------------------------------- entry point

def write_report(results: dict, out_dir) -> dict:
    """Write every file of ``REPORT_FILES`` into ``out_dir``; return {name: path}."""
    if not isinstance(results, dict):
        raise ValueError(f"results must be a dict, got {type(results).__name__}")
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    _field_maps(results, "speed", "speed [m/s]", out / "figures/speed_maps.png")
    _field_maps(results, "pressure", "pressure [Pa]", out / "figures/pressure_maps.png")
    _profiles_figure(results, out / "figures/profiles.png")
    _wall_figure(results, out / "figures/wall_stress.png")
    _discharge_figure(results, out / "figures/discharge.png")
    _mu_I_figure(results, out / "figures/mu_I.png")
    _write_fields(results, out)
    keep = ("title", "case", "mode", "model", "run", "provenance", "parameters", "metrics", "targets", "notes", "timings",
            "discharge", "profiles", "wall", "calibration", "mu_I_summary")
    json_data = {k: results[k] for k in keep if k in results}
    (out / "results.json").write_text(json.dumps(to_jsonable(json_data), indent=2))
    (out / "report.md").write_text(_markdown(results))
    (out / "report.html").write_text(_html(results))
    return {name: out / name for name in REPORT_FILES}

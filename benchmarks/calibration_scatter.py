"""What sets the per-seed scatter of the rheometer calibration's μ_s (and φ_max, I_0): the runs
and the record of benchmarks/results/calibration_scatter.json / .md (docs/calibration.md).

Three steps, each writing raw data into ``--dir`` (default /tmp/scatter):

    python benchmarks/calibration_scatter.py long --I 0.02 --strain 6 --seeds 1 2 3 4 5 6 --tag e1a
        one cell per seed: 30 t_i compression and 3 strain at I = 0.1, max(20 t_i, 0.3 strain)
        settling at I, then ``--strain`` recorded (the barostat samples: μ, φ and the stress);
        ``--n --lx --ly`` a bigger cell
    python benchmarks/calibration_scatter.py curve --tag L --seeds 1 2 3 4 --plan 2:20 0.86:20 ...
        one seed's flow curve in decreasing I (continuation, as `dem.rheometer.flow_curve`)
        with per-point windows I:W[:S] in t_i (settling S default: the calibration protocol's);
        every other protocol value is `calibration_protocol()`'s
    python benchmarks/calibration_scatter.py record --commit C --date D [--out benchmarks/results]
        block statistics of the long runs (the standard deviation of μ over windows of strain B
        against B), the per-seed fits of the flow curves with the calibration's analysis
        (`analyse_points`, seeds in pairs as the 2-seed protocol analyses them and all together)
        with and without an error floor c/√(window strain), re-fits of the six recorded
        realizations (calibration.json, _threads2, _seeds34); writes the JSON and the Markdown

One DEM process at a time, ``NUMBA_NUM_THREADS=1 nice -n 5``.
"""

from __future__ import annotations

import argparse
import copy
import glob
import json
import math
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RECORDED = (("A", "calibration.json"), ("B", "calibration_threads2.json"), ("C", "calibration_seeds34.json"))
#: the error floors tried: μ noise of the quasi-static cell per √strain (measured: 0.009 at I = 0.02)
MU_FLOORS = (None, 0.009, 0.012)
PHI_FLOOR = 0.0025


# ----------------------------------------------------------------------------- runs

def run_long(a):
    from coupling_studies.calibration import calibration_protocol
    from dem.rheometer import RheometerCell, ShearCell

    for seed in a.seeds:
        c0, w0 = time.process_time(), time.perf_counter()
        cell = ShearCell(seed=seed, n_particles=a.n, length_x=a.lx, length_y=a.ly)
        rc = RheometerCell(cell, 500.0, calibration_protocol(), 1)
        ti = rc.t_i
        rate = rc.set_inertial_number(a.pre_I)
        rc.run(30 * ti + a.pre_strain / rate)
        c1 = time.process_time()
        rate = rc.set_inertial_number(a.I)
        rc.run(max(20 * ti, 0.3 / rate))
        rec = []
        rc.run(a.strain / rate, record=rec)
        rec = np.array(rec)
        c2 = time.process_time()
        np.savez(Path(a.dir) / f"{a.tag}_s{seed}.npz", rec=rec, rate=rate, ti=ti, dt=rc.dt, n=a.n,
                 cpu_pre=c1 - c0, cpu_run=c2 - c1, wall=time.perf_counter() - w0)
        print(f"seed {seed}: I {a.I} strain {a.strain}: cpu pre {c1 - c0:.1f} run {c2 - c1:.1f} s", flush=True)


def run_curve(a):
    from coupling_studies.calibration import calibration_protocol
    from dem.rheometer import RheometerCell, ShearCell

    base = calibration_protocol()
    plan = []
    for s in a.plan:
        f = [float(x) for x in s.split(":")]
        plan.append((f[0], f[1], f[2] if len(f) > 2 else None))
    plan.sort(key=lambda r: -r[0])
    for seed in a.seeds:
        rc = RheometerCell(ShearCell(seed=seed), 500.0, base, 1)
        c0, w0 = time.process_time(), time.perf_counter()
        pts = []
        for I, win, settle in plan:
            kw = dict(window_strain=0.0, window_inertial_times=win, window_max_inertial_times=None)
            if settle is not None:
                kw.update(settle_strain=0.0, settle_inertial_times=settle, settle_max_inertial_times=None)
            rc.protocol = replace(base, **kw)
            t = time.process_time()
            pt = rc.measure(I)
            pts.append(dict(pt.to_dict(), seed=seed, cpu=time.process_time() - t, window_t_i=win))
            print(f"  seed {seed} I {I:.4g} mu {pt.mu:.4f} phi {pt.phi:.4f} steady {pt.steady} "
                  f"strain {pt.strain:.3g} cpu {pts[-1]['cpu']:.1f}", flush=True)
        out = {"tag": a.tag, "seed": seed, "plan": plan, "protocol": asdict(base), "cpu": time.process_time() - c0,
               "wall": time.perf_counter() - w0, "points": pts}
        json.dump(out, open(Path(a.dir) / f"curve_{a.tag}_s{seed}.json", "w"), default=float)


# ----------------------------------------------------------------------------- analysis

def _mu_of(rec):
    """μ = τ̄/p of the mean stress of the rows (the rheometer's cell value)."""
    from dem.rheometer import stress_invariants

    S = rec[:, [6, 8, 9, 8, 7, 10, 9, 10, 4]].mean(axis=0).reshape(3, 3)
    p, tau = stress_invariants(S)
    return tau / p


def long_runs(d, tag):
    data = []
    for f in sorted(glob.glob(str(Path(d) / f"{tag}_s*.npz")), key=lambda s: int(s.split("_s")[-1][:-4])):
        z = np.load(f)
        rec, rate = z["rec"], float(z["rate"])
        data.append(dict(seed=int(f.split("_s")[-1][:-4]), rec=rec, st=(rec[:, 0] - rec[0, 0]) * rate,
                         cpu_run=float(z["cpu_run"]), cpu_pre=float(z["cpu_pre"])))
    total = min(x["st"][-1] for x in data)
    out = {"seeds": [x["seed"] for x in data], "strain": round(float(total), 3),
           "per_seed": [{"seed": x["seed"], "mu": _mu_of(x["rec"]), "phi": float(x["rec"][:, 2].mean()),
                         "cpu_seconds_run": x["cpu_run"], "cpu_seconds_preparation": x["cpu_pre"]} for x in data],
           "blocks": []}
    for B in (0.125, 0.25, 0.5, 1.0, 2.0, 3.0, 6.0):
        if B > total + 1e-9:
            break
        nb = int(total // B + 1e-9)
        sel = [[(x["st"] >= k * B) & (x["st"] < (k + 1) * B) for k in range(nb)] for x in data]
        M = np.array([[_mu_of(x["rec"][s]) for s in ss] for x, ss in zip(data, sel)])
        P = np.array([[x["rec"][s, 2].mean() for s in ss] for x, ss in zip(data, sel)])
        r = float(np.corrcoef(M[:, :-1].ravel(), M[:, 1:].ravel())[0, 1]) if nb > 2 else None
        out["blocks"].append({"block_strain": B, "blocks_per_seed": nb, "n_blocks": int(M.size),
                              "sd_mu": float(M.std(ddof=1)), "sd_mu_sqrt_strain": float(M.std(ddof=1) * math.sqrt(B)),
                              "lag1_corr_mu": r, "sd_phi": float(P.std(ddof=1)),
                              "sd_phi_sqrt_strain": float(P.std(ddof=1) * math.sqrt(B))})
    mus = np.array([p["mu"] for p in out["per_seed"]])
    phis = np.array([p["phi"] for p in out["per_seed"]])
    out["sd_of_seed_means"] = {"mu": float(mus.std(ddof=1)), "phi": float(phis.std(ddof=1)),
                               "mean_mu": float(mus.mean()), "mean_phi": float(phis.mean())}
    return out


def floored(pts, floor_mu, floor_phi=PHI_FLOOR):
    """The points with their own errors (``*_err``) floored at c/√(window strain) for I < 0.3
    (`coupling_studies.calibration.floor_errors`; the own errors in ``*_err`` as given)."""
    from coupling_studies.calibration import floor_errors

    pts = copy.deepcopy(pts)
    for p in pts:
        p.pop("mu_own_err", None)
        p.pop("phi_own_err", None)
    if floor_mu is not None:
        floor_errors(pts, 0.3, floor_mu, floor_phi)
    return pts


def curves(runs: dict) -> dict:
    from coupling_studies.calibration import analyse_points

    seeds = sorted(runs)
    pairs = [tuple(seeds[i:i + 2]) for i in range(0, len(seeds), 2)]
    out = {"seeds": seeds, "cost": [], "analyses": []}
    for s in seeds:
        r = runs[s]
        out["cost"].append({"seed": s, "cpu_seconds": r.get("cpu"), "wall_seconds": r.get("wall"),
                            "recorded_inertial_times": sum(p["recorded_strain"] / p["target_I"] for p in r["points"])})
    out["points"] = [{k: p.get(k) for k in ("seed", "target_I", "I", "mu", "mu_err", "phi", "phi_err", "steady",
                                            "strain", "recorded_strain", "cpu", "window_t_i")}
                     for s in seeds for p in runs[s]["points"]]
    if "plan" in runs[seeds[0]]:
        out["plan_window_settle_t_i"] = runs[seeds[0]]["plan"]
    out["common_shape"] = common_shape(runs)
    for floor in MU_FLOORS:
        for grouping in (pairs, [tuple(seeds)]):
            per, combined = {}, []
            for g in grouping:
                res = analyse_points(floored([p for s in g for p in runs[s]["points"]], floor), 0.3)
                combined.append({"seeds": list(g), **{k: res.get(k) for k in ("mu_s", "mu_s_err", "mu_2", "I_0",
                                                                              "phi_max", "phi_max_err")}})
                for s, f in res["per_seed"].items():
                    per[int(s)] = {k: f.get(k) for k in ("mu_s", "mu_s_err", "mu_2", "I_0", "phi_max", "n_steady",
                                                         "n_points")}
            sd = {k: float(np.std([per[s][k] for s in per], ddof=1)) for k in ("mu_s", "mu_2", "I_0", "phi_max")}
            sd["I_0_relative"] = sd["I_0"] / float(np.mean([per[s]["I_0"] for s in per]))
            sd["mu_2_relative"] = sd["mu_2"] / float(np.mean([per[s]["mu_2"] for s in per]))
            out["analyses"].append({"mu_floor": floor, "phi_floor": None if floor is None else PHI_FLOOR,
                                    "grouping": [list(g) for g in grouping], "per_seed": per, "sd": sd,
                                    "combined": combined})
    return out


def common_shape(runs: dict, floor_mu: float = MU_FLOORS[1]) -> dict:
    """μ(I) of all seeds' steady points together (`fit_mu_I`, errors floored as `floored`), then
    each seed's offset with that shape held (μ_2 − μ_s and I_0 shared; the weighted mean of the
    seed's residuals): how much of the per-seed μ_s scatter is the level of μ and how much the
    3-parameter per-seed fit's freedom in the shape."""
    from coupling_studies.calibration import fit_mu_I
    from hopperfem.material import mu_of_I

    pts = {s: [p for p in floored(r["points"], floor_mu) if p["steady"]] for s, r in runs.items()}
    allp = [p for s in sorted(pts) for p in pts[s]]
    fit = fit_mu_I([p["I"] for p in allp], [p["mu"] for p in allp], [p["mu_err"] for p in allp]).constants
    per = {}
    for s in sorted(pts):
        I = np.array([p["I"] for p in pts[s]])
        resid = np.array([p["mu"] for p in pts[s]]) - mu_of_I(I, fit.mu_s, fit.mu_2, fit.I_0)
        w = 1.0 / np.array([p["mu_err"] for p in pts[s]]) ** 2
        per[s] = fit.mu_s + float(np.dot(w, resid) / w.sum())
    v = np.array(list(per.values()))
    return {"mu_floor": floor_mu, "mu_s": fit.mu_s, "mu_2": fit.mu_2, "I_0": fit.I_0, "per_seed_mu_s": per,
            "sd": float(v.std(ddof=1))}


def recorded_runs() -> dict:
    """Seeds 1-4 of the 1-thread records (calibration.json: 1, 2; calibration_seeds34.json: 3, 4)
    with their points' own errors, as flow curves."""
    runs = {}
    for _, f in (RECORDED[0], RECORDED[2]):
        r = json.loads((ROOT / "benchmarks/results" / f).read_text())
        for s in r["options"]["seeds"]:
            pts = [dict(p, mu_err=p["mu_own_err"], phi_err=p["phi_own_err"]) for p in r["points"] if p["seed"] == s]
            runs[s] = {"seed": s, "cpu": None, "wall": sum(p["seconds"] for p in pts), "points": pts}
    return runs


def refits() -> list:
    """Per-seed fits of the six recorded realizations under other weightings (no DEM run)."""
    from coupling_studies.calibration import fit_mu_I_range, fit_phi

    R = {}
    for tag, f in RECORDED:
        for p in json.loads((ROOT / "benchmarks/results" / f).read_text())["points"]:
            R.setdefault((tag, p["seed"]), []).append(p)

    def variant(name, sel=lambda p: True, err=lambda p: p["mu_err"], perr=lambda p: p["phi_err"]):
        mus, phis, i0s = [], [], []
        for pts in R.values():
            pts = [p for p in pts if p["steady"] and sel(p)]
            I = np.array([p["I"] for p in pts])
            c = fit_mu_I_range(I, [p["mu"] for p in pts], [err(p) for p in pts])[0].constants
            mus.append(c.mu_s)
            i0s.append(c.I_0)
            phis.append(fit_phi(I, [p["phi"] for p in pts], [perr(p) for p in pts], "linear", 0.3).phi_max)
        return {"variant": name, "mu_s": mus, "mu_s_sd": float(np.std(mus, ddof=1)), "phi_max": phis,
                "phi_max_sd": float(np.std(phis, ddof=1)), "I_0": i0s,
                "I_0_relative_sd": float(np.std(i0s, ddof=1) / np.mean(i0s))}

    fl = lambda p: max(p["mu_err"], MU_FLOORS[1] / math.sqrt(p["strain"])) if p["target_I"] < 0.3 else p["mu_err"]  # noqa: E731

    return [variant("as recorded (own errors × the run's scale factor)"),
            variant(f"errors floored at {MU_FLOORS[1]}/√γ (μ), {PHI_FLOOR}/√γ (φ), γ the window strain, I < 0.3",
                    err=lambda p: max(p["mu_err"], MU_FLOORS[1] / math.sqrt(p["strain"])),
                    perr=lambda p: (max(p["phi_err"], PHI_FLOOR / math.sqrt(p["strain"])) if p["target_I"] < 0.3
                                    else p["phi_err"])),
            variant("points at target I ≥ 0.007 only (recorded errors)", sel=lambda p: p["target_I"] >= 0.007),
            variant("points at target I ≥ 0.025 only (recorded errors)", sel=lambda p: p["target_I"] >= 0.025),
            variant(f"μ errors floored at {MU_FLOORS[1]}/√γ, without the I = 0.37 point", err=fl,
                    sel=lambda p: p["target_I"] != 0.37)]


def point_scatter() -> list:
    """Per target I of the six recorded realizations: window strain (of calibration.json's seed
    1), the standard deviation of μ, the rms of the points' own errors and their ratio."""
    R = {}
    for _, f in RECORDED:
        for p in json.loads((ROOT / "benchmarks/results" / f).read_text())["points"]:
            R.setdefault(p["target_I"], []).append(p)
    out = []
    for t in sorted(R):
        mu = np.array([p["mu"] for p in R[t]])
        own = float(np.sqrt(np.mean([p["mu_own_err"] ** 2 for p in R[t]])))
        out.append({"target_I": t, "window_strain": R[t][0]["strain"], "n": int(mu.size),
                    "sd_mu": float(mu.std(ddof=1)), "rms_own_err": own, "ratio": float(mu.std(ddof=1)) / own})
    return out


def record(a):
    from coupling_studies.report import to_jsonable

    text = json.loads(Path(a.text).read_text())  # what, commands, names, conclusions (written by hand)
    rec = {"provenance": {"commit": a.commit, "date": a.date}, "what": text["what"], "commands": text["commands"],
           "long_runs": {}, "flow_curves": {}, "flow_curve_names": text["names"]}
    for tag, label in text["long_runs"].items():
        rec["long_runs"][tag] = dict(label=label, **long_runs(a.dir, tag))
    for tag in text["names"]:
        if tag == "default (recorded)":
            rec["flow_curves"][tag] = curves(recorded_runs())
            continue
        runs = {}
        for f in glob.glob(str(Path(a.dir) / f"curve_{tag}_s*.json")):
            r = json.loads(Path(f).read_text())
            runs[r["seed"]] = r
        rec["flow_curves"][tag] = curves(runs)
    rec["refits"] = refits()
    rec["point_scatter"] = point_scatter()
    rec["conclusions"] = text["conclusions"]
    out = Path(a.out)
    (out / "calibration_scatter.json").write_text(json.dumps(to_jsonable(rec), indent=1))
    (out / "calibration_scatter.md").write_text(markdown(rec))
    print(f"wrote {out / 'calibration_scatter.json'} and .md")


def markdown(r: dict) -> str:
    L = []
    w = L.append
    P = r["provenance"]
    w("# Calibration: what sets the per-seed scatter of μ_s (and φ_max, I_0)")
    w("")
    w(f"Provenance: commit {P['commit']}, date {P['date']}")
    w("")
    w(r["what"])
    w("")
    w("Commands (repository root, `NUMBA_NUM_THREADS=1 nice -n 5`, one DEM process at a time):")
    w("")
    for c in r["commands"]:
        w(f"- `{c}`")
    w("")
    w("## Long steady runs at one I: the scatter of window means against the window's strain")
    w("")
    for tag, v in r["long_runs"].items():
        w(f"**{tag}: {v['label']}**, seeds {', '.join(map(str, v['seeds']))}, {v['strain']:g} strain recorded each. "
          "Means over the whole window: μ " + ", ".join(f"{p['mu']:.4f}" for p in v["per_seed"])
          + f" (sd {v['sd_of_seed_means']['mu']:.4f}), φ " + ", ".join(f"{p['phi']:.4f}" for p in v["per_seed"])
          + f" (sd {v['sd_of_seed_means']['phi']:.4f}); CPU per seed "
          + ", ".join(f"{p['cpu_seconds_run']:.1f}" for p in v["per_seed"]) + " s (the recorded run).")
        w("")
        w("| block strain B | blocks | sd of μ block means | × √B | lag-1 correlation | sd of φ block means | × √B |")
        w("|---|---|---|---|---|---|---|")
        for b in v["blocks"]:
            lag = "—" if b["lag1_corr_mu"] is None else f"{b['lag1_corr_mu']:+.2f}"
            w(f"| {b['block_strain']:g} | {b['n_blocks']} | {b['sd_mu']:.4f} | {b['sd_mu_sqrt_strain']:.4f} | {lag} | "
              f"{b['sd_phi']:.4f} | {b['sd_phi_sqrt_strain']:.4f} |")
        w("")
    w("## The recorded points: scatter over the six realizations against their own errors")
    w("")
    w("| target I | window strain | sd of μ | rms own error | ratio |")
    w("|---|---|---|---|---|")
    for v in r["point_scatter"]:
        w(f"| {v['target_I']:g} | {v['window_strain']:.3g} | {v['sd_mu']:.4f} | {v['rms_own_err']:.4f} | {v['ratio']:.1f} |")
    w("")
    w("## Re-fits of the six recorded realizations (no DEM run)")
    w("")
    w("| weighting of the recorded points (A 1, A 2, B 1, B 2, C 3, C 4) | per-seed μ_s | sd | per-seed φ_max | sd | "
      "per-seed I_0 | sd/mean |")
    w("|---|---|---|---|---|---|---|")
    for v in r["refits"]:
        w(f"| {v['variant']} | {', '.join(f'{x:.3f}' for x in v['mu_s'])} | {v['mu_s_sd']:.4f} | "
          f"{', '.join(f'{x:.4f}' for x in v['phi_max'])} | {v['phi_max_sd']:.4f} | "
          f"{', '.join(f'{x:.3f}' for x in v['I_0'])} | {v['I_0_relative_sd']:.2f} |")
    w("")
    w("## Flow curves (12 I values, 1 thread, seeds 1–4)")
    w("")
    for tag, v in r["flow_curves"].items():
        w(f"**{tag}**: {r['flow_curve_names'][tag]}")
        w("")
        cost = v["cost"]
        w("Cost per seed: " + ", ".join(f"{c['recorded_inertial_times']:.0f}" for c in cost)
          + " t_i recorded (windows with their extensions, settling not included)"
          + ("" if cost[0]["cpu_seconds"] is None else "; CPU " + ", ".join(f"{c['cpu_seconds']:.1f}" for c in cost)
             + " s") + ".")
        w("")
        cs = v["common_shape"]
        w(f"With one shape for all seeds (μ(I) of all their points, errors floored at {cs['mu_floor']:g}/√γ: μ_s "
          f"{cs['mu_s']:.4f}, μ_2 {cs['mu_2']:.3f}, I_0 {cs['I_0']:.3f}) and a per-seed offset: per-seed μ_s "
          + ", ".join(f"{cs['per_seed_mu_s'][k]:.4f}" for k in sorted(cs["per_seed_mu_s"], key=int))
          + f" (sd {cs['sd']:.4f}).")
        w("")
        w("| analysis of the points | seeds analysed together | per-seed μ_s | sd | per-seed φ_max | sd | I_0 sd/mean | "
          "μ_s of each group |")
        w("|---|---|---|---|---|---|---|---|")
        for a in v["analyses"]:
            seeds = sorted(a["per_seed"], key=int)
            lab = ("current (own errors × scale factor)" if a["mu_floor"] is None
                   else f"floor {a['mu_floor']:g}/√γ (μ), {a['phi_floor']:g}/√γ (φ)")
            w(f"| {lab} | {' '.join(','.join(map(str, g)) for g in a['grouping'])} | "
              f"{', '.join(format(a['per_seed'][s]['mu_s'], '.4f') for s in seeds)} | {a['sd']['mu_s']:.4f} | "
              f"{', '.join(format(a['per_seed'][s]['phi_max'], '.4f') for s in seeds)} | {a['sd']['phi_max']:.4f} | "
              f"{a['sd']['I_0_relative']:.2f} | {', '.join(format(c['mu_s'], '.4f') for c in a['combined'])} |")
        w("")
    w("## What the numbers say")
    w("")
    for s in r["conclusions"]:
        w(f"- {s}")
    w("")
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    lo = sub.add_parser("long")
    lo.add_argument("--I", type=float, required=True)
    lo.add_argument("--strain", type=float, required=True)
    lo.add_argument("--seeds", type=int, nargs="+", required=True)
    lo.add_argument("--n", type=int, default=400)
    lo.add_argument("--lx", type=float, default=7.0)
    lo.add_argument("--ly", type=float, default=5.0)
    lo.add_argument("--pre_I", type=float, default=0.1)
    lo.add_argument("--pre_strain", type=float, default=3.0)
    lo.add_argument("--tag", required=True)
    cu = sub.add_parser("curve")
    cu.add_argument("--tag", required=True)
    cu.add_argument("--seeds", type=int, nargs="+", required=True)
    cu.add_argument("--plan", nargs="+", required=True, help="I:window_t_i[:settle_t_i] per point")
    re_ = sub.add_parser("record")
    re_.add_argument("--commit", required=True)
    re_.add_argument("--date", required=True)
    re_.add_argument("--text", required=True, help="JSON: what, commands, long_runs {tag: label}, names {tag: what}, "
                                                   "conclusions")
    re_.add_argument("--out", default=str(ROOT / "benchmarks/results"))
    for p in (lo, cu, re_):
        p.add_argument("--dir", default="/tmp/scatter")
    a = ap.parse_args(argv)
    {"long": run_long, "curve": run_curve, "record": record}[a.cmd](a)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Kernel-width sweep w = d/2, d, 2d on the settled columns (our DEM and LIGGGHTS), all kernels.

For each case and width: bulk density ρ_b (mean over 3d < z < top − 4d), σ_zz at z = 5d,
max |σ_zz − ∫_z (ρg − t_w)| / σ_zz(0) (momentum balance in integral form), and the largest
deviation from ρ_b g (H − z) in the bulk. Writes benchmarks/results/averaging_width_sweep.{md,json}.

    PYTHONPATH=. python benchmarks/averaging_width_sweep.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dem.averaging import Kernel, coarse_grain  # noqa: E402
from dem.averaging.liggghts import read_liggghts  # noqa: E402
from dem.snapshot import Snapshot  # noqa: E402
from hopperfem.constants import STANDARD_GRAVITY  # noqa: E402
from hopperfem.provenance import markdown_line, provenance  # noqa: E402

D, G = 0.002, STANDARD_GRAVITY
DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def profiles(snap, kernel, nx=16):
    L = snap.box_hi[0] - snap.box_lo[0]
    dz = D / 4
    zs = np.arange(-D, snap.x[:, 2].max() + 8 * D, dz)
    xs = snap.box_lo[0] + (np.arange(nx) + 0.5) * L / nx
    pts = np.array([[x, z] for z in zs for x in xs])
    r = coarse_grain(snap, pts, "plane", kernel, fields=("density", "stress", "wall_traction"),
                     outside="nan")
    lat = lambda a: np.nan_to_num(a).reshape(len(zs), nx).mean(axis=1)
    rho, szz, tw = lat(r.fields["density"]), lat(r.fields["stress"][:, 2, 2]), lat(r.fields["wall_traction"][:, 2])
    above = np.array([np.trapezoid((rho * G - tw)[i:], dx=dz) for i in range(len(zs))])
    top = snap.x[:, 2].max()
    bulk = (zs > 3 * D) & (zs < top - 4 * D)
    rho_b = rho[bulk].mean()
    H = snap.mass.sum() / (rho_b * L * L)
    pred = rho_b * G * (H - zs)
    mid = np.argmin(np.abs(zs - 5 * D))
    return dict(rho_b=float(rho_b), sigma_zz_5d=float(szz[mid]),
                balance_error=float(np.abs(szz - above).max() / szz.max()),
                hydrostatic_dev=float((np.abs(szz - pred)[bulk] / pred[bulk]).max()),
                height_over_d=float(H / D))


def main():
    cases = {"dem (800, tests/data/averaging_settled_column.npz)":
             Snapshot.load(DATA / "averaging_settled_column.npz")}
    col = DATA / "liggghts_column"
    cases["liggghts (800, tests/data/liggghts_column)"] = read_liggghts(
        col / "atoms.dump.gz", col / "pairs.dump.gz", col / "walls.dump.gz",
        pair_keywords=("pos", "vel", "id", "force", "contactPoint"))[0]
    rows = []
    for case, snap in cases.items():
        for name in ("gaussian", "lucy", "heaviside"):
            for f in (0.5, 1.0, 2.0):
                r = profiles(snap, Kernel(name, f * D))
                rows.append(dict(case=case, kernel=name, width_over_d=f, **r))
    out = Path(__file__).parent / "results"
    out.mkdir(parents=True, exist_ok=True)
    prov = provenance()
    (out / "averaging_width_sweep.json").write_text(json.dumps({"provenance": prov, "rows": rows}, indent=2))
    lines = ["# Kernel-width sweep on settled columns", "",
             "| case | kernel | w/d | ρ_b [kg/m³] | σ_zz(5d) [Pa] | balance error | max dev. from ρ_b g (H−z) | H/d |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['kernel']} | {r['width_over_d']:g} | {r['rho_b']:.1f} | "
                     f"{r['sigma_zz_5d']:.1f} | {100 * r['balance_error']:.2f} % | "
                     f"{100 * r['hydrostatic_dev']:.1f} % | {r['height_over_d']:.2f} |")
    (out / "averaging_width_sweep.md").write_text("\n".join(lines + ["", markdown_line(prov)]) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""Beverloo sweeps: FEM discharge rate over outlet sizes for wedge, cone and flat silo.

For each geometry the steady discharge rate is computed for every outlet size and fitted with
:func:`coupling_studies.beverloo.fit_beverloo`: the classical exponent (5/2 circular outlet for
the cone and the axisymmetric flat silo, 3/2 per unit depth for the wedge and a plane flat
silo) with C and k free, and with the exponent free as well.  ``flat_silo_kind`` chooses the
flat silo's coordinates: "cone" (axisymmetric, circular outlet, default) or "wedge" (plane).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import ClassVar

import numpy as np

from coupling_studies.beverloo import fit_beverloo
from coupling_studies.studies.cases import GEOMETRIES
from coupling_studies.studies.common import (
    HopperStudyFields,
    as_subset,
    as_tuple,
    beverloo_fit_row,
    ok_values,
    register,
    write_csv,
)

LABELS = ("wedge", "cone", "flat")


@register
@dataclasses.dataclass(frozen=True)
class BeverlooStudy(HopperStudyFields):
    """Discharge rate against outlet size.

    geometries : subset of ("wedge", "cone", "flat") · outlet_sizes : ≥ 5 widths/diameters [m]
    half_angle_deg : hopper half-angle of wedge and cone [deg] · flat_silo_kind : "cone"|"wedge"
    bin_size, bin_height, depth : [m] · wall_friction_deg : Coulomb wall friction [deg]
    mesh_size, outlet_mesh_size : [m] · material : material table · solver : SolverOptions keywords
    """

    name: ClassVar[str] = "beverloo"

    geometries: tuple = LABELS
    outlet_sizes: tuple = (0.012, 0.016, 0.020, 0.024, 0.028)
    half_angle_deg: float = 30.0
    flat_silo_kind: str = "cone"
    bin_height: float = 0.03
    wall_friction_deg: float = 15.0

    def __post_init__(self):
        object.__setattr__(self, "geometries", as_subset("geometries", self.geometries, LABELS))
        sizes = as_tuple("outlet_sizes", self.outlet_sizes, float, minimum=5)
        if not all(0 < s < self.bin_size for s in sizes):
            raise ValueError(f"outlet_sizes = {sizes!r} must lie in (0, bin_size = {self.bin_size})")
        object.__setattr__(self, "outlet_sizes", tuple(sorted(sizes)))
        if not 0 < self.half_angle_deg < 90:
            raise ValueError(f"half_angle_deg = {self.half_angle_deg!r} must be in (0, 90)")
        if self.flat_silo_kind not in GEOMETRIES:
            raise ValueError(f"flat_silo_kind = {self.flat_silo_kind!r} must be one of {GEOMETRIES}")
        if not 0 <= self.wall_friction_deg < 90:
            raise ValueError(f"wall_friction_deg = {self.wall_friction_deg!r} must be in [0, 90)")

    def _shape(self, label: str) -> tuple[str, float]:
        if label == "flat":
            return self.flat_silo_kind, 90.0
        return label, self.half_angle_deg

    def cases(self) -> list[dict]:
        out = []
        for label in self.geometries:
            kind, angle = self._shape(label)
            for size in self.outlet_sizes:
                out.append(self.case(geometry=kind, half_angle_deg=angle, outlet_size=size,
                                     wall_friction_deg=self.wall_friction_deg))
        return out

    def analyse(self, sweep, out: Path) -> dict:
        rows, fits = [], []
        for label in self.geometries:
            kind, angle = self._shape(label)
            data = sorted((p["outlet_size"], v) for p, v in ok_values(sweep)
                          if p["geometry"] == kind and p["half_angle_deg"] == angle)
            for size, v in data:
                rows.append(dict(geometry=label, outlet_size=size, discharge_rate=v["discharge_rate"],
                                 unit=v["discharge_rate_unit"], flow_pattern=v["flow_pattern"]))
            entry = {"geometry": label, "n_points": len(data),
                     "outlet": "circular" if kind == "cone" else "plane"}
            if len(data) >= 3:  # fixed exponent: 2 parameters; free exponent needs 4 points
                D = np.array([s for s, _ in data])
                W = np.array([v["discharge_rate"] for _, v in data])
                d, rho = data[0][1]["grain_diameter"], data[0][1]["bulk_density"]
                for free in (False, True):
                    try:
                        fit = fit_beverloo(D, W, d, rho, outlet=entry["outlet"], free_exponent=free)
                        entry["free_exponent" if free else "fixed_exponent"] = fit.to_dict()
                    except (ValueError, RuntimeError) as exc:
                        entry["free_exponent" if free else "fixed_exponent"] = {"error": str(exc)}
                entry["outlet_sizes"], entry["discharge_rates"] = D.tolist(), W.tolist()
            else:
                entry["error"] = f"only {len(data)} successful cases; a fit needs at least 3"
            fits.append(entry)
        write_csv(out / "beverloo_cases.csv", rows)
        write_csv(out / "beverloo_fits.csv", [beverloo_fit_row(f) for f in fits])
        self.plot(fits, out / "figures" / "beverloo.png")
        return {"fits": fits, "figures": ["figures/beverloo.png"]}

    def plot(self, fits, path: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        path.parent.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(1, len(fits), figsize=(4.8 * len(fits), 4.2), squeeze=False)
        for ax, f in zip(axes[0], fits):
            ax.set_title(f"{f['geometry']} ({f['outlet']} outlet)")
            ax.set_xlabel("outlet size D [mm]")
            ax.set_ylabel("W [kg/s]" if f["outlet"] == "circular" else "W per depth [kg/(s m)]")
            if "outlet_sizes" not in f:
                ax.text(0.5, 0.5, f.get("error", "no data"), ha="center", transform=ax.transAxes)
                continue
            D, W = np.array(f["outlet_sizes"]), np.array(f["discharge_rates"])
            ax.plot(D * 1e3, W, "ko", label="FEM")
            grid = np.linspace(D.min() * 0.8, D.max() * 1.1, 100)
            for key, style in (("fixed_exponent", "b-"), ("free_exponent", "r--")):
                fit = f.get(key, {})
                if "C" in fit:
                    gap = np.maximum(grid - fit["k"] * fit["particle_diameter"], 0.0)
                    pred = fit["C"] * fit["bulk_density"] * np.sqrt(fit["gravity"]) * gap ** fit["exponent"]
                    ax.plot(grid * 1e3, pred, style, label=(
                        f"C={fit['C']:.3f}±{0.5 * (fit['C_ci'][1] - fit['C_ci'][0]):.3f}, "
                        f"k={fit['k']:.2f}±{0.5 * (fit['k_ci'][1] - fit['k_ci'][0]):.2f}, "
                        f"n={fit['exponent']:.2f}"))
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)


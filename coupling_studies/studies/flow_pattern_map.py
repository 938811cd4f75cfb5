"""Flow-pattern map: steady FEM over half-angle × wall friction, against Jenike's limit.

Every case is classified mass/funnel by :mod:`coupling_studies.flow_pattern`; for each wall
friction the FEM mass-flow limit is the half-angle where the near-wall/axis speed ratio
crosses the stagnant threshold (linear interpolation between neighbouring swept angles; a
crossing that spans a failed case is reported as unresolved, None).  It is compared
with Jenike's limit (:mod:`coupling_studies.jenike`) at the same effective angle of internal
friction δ, obtained from the material's friction coefficient through the inverse of the
Drucker–Prager matching that suits the flow (documented choice):

* wedge (plane strain, isochoric): μ = sin δ;
* cone (converging axisymmetric flow, hoop stress = major principal stress, i.e. the
  extension meridian, "inner" cone): μ = 2√3 sin δ / (3 + sin δ).

For μ(I) materials μ = μ_s gives δ (the quasi-static value); δ from μ_2 is reported as the
other end of the possible range, since the flowing material mobilises μ between the two.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import ClassVar

import numpy as np

from coupling_studies.flow_pattern import MASS_FLOW, boundary_half_angle
from coupling_studies.jenike import conical_mass_flow_limit, wedge_mass_flow_limit
from coupling_studies.studies.cases import GEOMETRIES
from coupling_studies.studies.common import (
    HopperStudyFields,
    as_subset,
    as_tuple,
    ok_values,
    register,
    write_csv,
)


def delta_from_mu(mu: float, geometry: str) -> float:
    """Effective angle of internal friction δ [deg] from a Drucker–Prager μ (see module doc)."""
    if geometry == "wedge":
        s = mu
    elif geometry == "cone":
        s = 3.0 * mu / (2.0 * math.sqrt(3.0) - mu)
    else:
        raise ValueError(f"geometry = {geometry!r} must be one of {GEOMETRIES}")
    if not 0 < s < 1:
        raise ValueError(f"friction coefficient {mu!r} has no Mohr-Coulomb angle for {geometry}")
    return math.degrees(math.asin(s))


def material_friction_range(material: dict) -> tuple[float, float]:
    """(μ quasi-static, μ at large rates) of a material table: (μ_s, μ_2) or (μ, μ)."""
    from hopperfem.material import material_from_dict

    law = material_from_dict(material)
    if hasattr(law, "mu_s"):
        return float(law.mu_s), float(law.mu_2)
    if hasattr(law, "friction"):
        return float(law.friction), float(law.friction)
    raise ValueError(f"material {material!r} has no friction coefficient for a Jenike comparison")


def jenike_limit(geometry: str, delta_deg: float, wall_friction_deg: float):
    """(estimate, low, high) of Jenike's limit [deg], or None where no mass flow is possible."""
    try:
        if geometry == "cone":
            theta = conical_mass_flow_limit(delta_deg, wall_friction_deg)
            return theta, theta, theta
        return wedge_mass_flow_limit(delta_deg, wall_friction_deg)
    except ValueError:
        return None


@register
@dataclasses.dataclass(frozen=True)
class FlowPatternMapStudy(HopperStudyFields):
    """Half-angle × wall-friction map of the flow pattern for wedge and cone.

    geometries : subset of ("wedge", "cone") · half_angles_deg, wall_friction_deg : swept [deg]
    outlet_size, bin_size, bin_height, depth : hopper dimensions [m]
    mesh_size, outlet_mesh_size : element sizes [m] · material : material table
    solver : SolverOptions keywords · stagnant_ratio : classification threshold [-]
    """

    name: ClassVar[str] = "flow_pattern_map"

    geometries: tuple = ("wedge", "cone")
    half_angles_deg: tuple = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0)
    wall_friction_deg: tuple = (5.0, 10.0, 15.0, 20.0)
    outlet_size: float = 0.02
    stagnant_ratio: float = 0.1

    def __post_init__(self):
        object.__setattr__(self, "geometries", as_subset("geometries", self.geometries, GEOMETRIES))
        angles = as_tuple("half_angles_deg", self.half_angles_deg, float, minimum=2)
        if not all(0 < a < 90 for a in angles):
            raise ValueError(f"half_angles_deg = {angles!r} must lie in (0, 90)")
        object.__setattr__(self, "half_angles_deg", tuple(sorted(angles)))
        frictions = as_tuple("wall_friction_deg", self.wall_friction_deg, float)
        if not all(0 <= w < 90 for w in frictions):
            raise ValueError(f"wall_friction_deg = {frictions!r} must lie in [0, 90)")
        object.__setattr__(self, "wall_friction_deg", frictions)
        for name in ("outlet_size", "bin_size", "bin_height", "depth", "mesh_size",
                     "outlet_mesh_size"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} must be > 0 [m]")
        if not self.outlet_size < self.bin_size:
            raise ValueError(f"outlet_size = {self.outlet_size!r} must be < bin_size")
        if not 0 < self.stagnant_ratio < 1:
            raise ValueError(f"stagnant_ratio = {self.stagnant_ratio!r} must be in (0, 1)")
        material_friction_range(self.material)  # fails early on a bad material table

    def cases(self) -> list[dict]:
        return [
            self.case(geometry=g, half_angle_deg=a, outlet_size=self.outlet_size,
                      wall_friction_deg=w, criterion={"stagnant_ratio": self.stagnant_ratio})
            for g in self.geometries for w in self.wall_friction_deg for a in self.half_angles_deg
        ]

    def analyse(self, sweep, out: Path) -> dict:
        mu_low, mu_high = material_friction_range(self.material)
        rows = [dict(geometry=p["geometry"], half_angle_deg=p["half_angle_deg"],
                     wall_friction_deg=p["wall_friction_deg"], flow_pattern=v["flow_pattern"],
                     wall_to_axis_ratio=v["wall_to_axis_ratio"],
                     discharge_rate=v["discharge_rate"], unit=v["discharge_rate_unit"])
                for p, v in ok_values(sweep)]
        boundaries, deltas = [], {}
        for g in self.geometries:
            d_low, d_high = delta_from_mu(mu_low, g), delta_from_mu(mu_high, g)
            deltas[g] = {"from_mu_static": d_low, "from_mu_dynamic": d_high}
            for w in self.wall_friction_deg:
                pts = sorted((r["half_angle_deg"], r["wall_to_axis_ratio"]) for r in rows
                             if r["geometry"] == g and r["wall_friction_deg"] == w
                             and r["wall_to_axis_ratio"] is not None)
                fem = boundary_half_angle([a for a, _ in pts], [q for _, q in pts],
                                          self.stagnant_ratio) if len(pts) >= 2 else None
                jen = jenike_limit(g, d_low, w)
                jen_high = jenike_limit(g, d_high, w)
                mass_angles = [a for a, q in pts if q >= self.stagnant_ratio]
                funnel_angles = [a for a, q in pts if q < self.stagnant_ratio]
                if fem is not None and not _adjacent(self.half_angles_deg, pts, fem):
                    fem = None  # the crossing spans failed cases: not resolved on this grid
                boundaries.append(dict(
                    geometry=g, wall_friction_deg=w, fem_limit_deg=fem,
                    last_mass_deg=max(mass_angles) if mass_angles else None,
                    first_funnel_deg=min(funnel_angles) if funnel_angles else None,
                    n_cases_ok=len(pts),
                    jenike_limit_deg=jen[0] if jen else None,
                    jenike_band_deg=[jen[1], jen[2]] if jen else None,
                    jenike_limit_dynamic_deg=jen_high[0] if jen_high else None,
                    difference_deg=(fem - jen[0]) if (fem is not None and jen) else None,
                    all_mass=bool(pts) and all(q >= self.stagnant_ratio for _, q in pts),
                    all_funnel=bool(pts) and all(q < self.stagnant_ratio for _, q in pts),
                ))
        write_csv(out / "flow_pattern_cases.csv", rows)
        write_csv(out / "flow_pattern_boundaries.csv",
                  [{k: v for k, v in b.items() if k != "jenike_band_deg"} for b in boundaries])
        failed = [(r.parameters["geometry"], r.parameters["wall_friction_deg"],
                   r.parameters["half_angle_deg"]) for r in sweep.failed]
        self.plot(rows, boundaries, deltas, out / "figures" / "flow_pattern_map.png", failed)
        diffs = [b["difference_deg"] for b in boundaries if b["difference_deg"] is not None]
        return {"boundaries": boundaries, "effective_friction_deg": deltas,
                "mean_difference_deg": float(np.mean(diffs)) if diffs else None,
                "max_abs_difference_deg": float(np.max(np.abs(diffs))) if diffs else None,
                "criterion": {"stagnant_ratio": self.stagnant_ratio},
                "figures": ["figures/flow_pattern_map.png"]}

    def plot(self, rows, boundaries, deltas, path: Path, failed=()) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        path.parent.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(1, len(self.geometries), figsize=(5.5 * len(self.geometries), 4.5),
                                 squeeze=False)
        for ax, g in zip(axes[0], self.geometries):
            for pattern, marker, label in ((MASS_FLOW, "o", "FEM mass flow"),
                                           ("funnel", "x", "FEM funnel flow")):
                pts = [(r["wall_friction_deg"], r["half_angle_deg"]) for r in rows
                       if r["geometry"] == g and r["flow_pattern"] == pattern]
                if pts:
                    ax.plot(*zip(*pts), marker, ls="none", label=label)
            bad = [(w, a) for geom, w, a in failed if geom == g]
            if bad:
                ax.plot(*zip(*bad), "s", color="0.6", mfc="none", ls="none",
                        label="solve failed")
            fem = [(b["wall_friction_deg"], b["fem_limit_deg"]) for b in boundaries
                   if b["geometry"] == g and b["fem_limit_deg"] is not None]
            if fem:
                ax.plot(*zip(*fem), "k-", lw=2, label="FEM boundary")
            w_grid = np.linspace(0.0, max(self.wall_friction_deg) * 1.1, 60)
            for key, style, text in (("from_mu_static", "r--", "μ_s"),
                                     ("from_mu_dynamic", "r:", "μ_2")):
                delta = deltas[g][key]
                lim = [(w, jenike_limit(g, delta, w)) for w in w_grid]
                lim = [(w, v) for w, v in lim if v is not None]
                if lim:
                    ax.plot([w for w, _ in lim], [v[0] for _, v in lim], style,
                            label=f"Jenike, δ = {delta:.1f}° ({text})")
                    if g == "wedge" and key == "from_mu_static":
                        ax.fill_between([w for w, _ in lim], [v[1] for _, v in lim],
                                        [v[2] for _, v in lim], color="r", alpha=0.12)
            ax.set_xlabel("wall friction angle φ_w [deg]")
            ax.set_ylabel("half-angle from vertical [deg]")
            ax.set_title(f"{g}: flow pattern")
            ax.set_ylim(0, 90)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)


def _adjacent(grid, pts, crossing) -> bool:
    """True if the two converged angles around ``crossing`` are neighbours in the swept grid."""
    angles = [a for a, _ in pts]
    below = max(a for a in angles if a <= crossing)
    above = min(a for a in angles if a >= crossing)
    return abs(grid.index(above) - grid.index(below)) <= 1

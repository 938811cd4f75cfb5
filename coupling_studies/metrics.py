"""Metrics of the DEM-vs-FEM comparison: discharge rate (DEM, FEM, Beverloo), velocity over the
flowing region, profiles at three heights, wall normal and shear stress along the hopper wall
(DEM, FEM, Walker/Motzkus + Janssen), μ(I) measured in the DEM hopper against the law the FEM
assumed, the targets and the closing notes that explain a missed target from the numbers.
"""

from __future__ import annotations

import math

import numpy as np

from coupling_studies import compare
from coupling_studies.fem_side import has_dilatancy

#: Targets of issue 17 (relative, never adjusted): discharge rate within 10 % for outlets of
#: D/d >= 10 and within 15 % below (``discharge_small``), velocity over the flowing region within
#: 15 %, wall normal stress over the hopper section within 20 %.
TARGETS = {"discharge": 0.10, "discharge_small": 0.15, "discharge_small_below_D_over_d": 10.0,
           "velocity": 0.15, "wall_normal_stress": 0.20}


def discharge_limit(D_over_d: float) -> float:
    """The discharge target at an outlet of ``D_over_d`` grain diameters (`TARGETS`)."""
    return TARGETS["discharge"] if D_over_d >= TARGETS["discharge_small_below_D_over_d"] else TARGETS["discharge_small"]


def beverloo_estimate(geometry, cp, options):
    from coupling_studies.beverloo import beverloo_rate

    plane = not geometry.axisymmetric
    C = options.beverloo_C if options.beverloo_C is not None else (0.555 if plane else 0.58)
    W = float(beverloo_rate(geometry.outlet_size, C, options.beverloo_k, cp.grain_diameter, cp.bulk_density,
                            exponent=1.5 if plane else 2.5))
    return W, {"C": C, "k": options.beverloo_k, "exponent": 1.5 if plane else 2.5,
               "source": "plane: C = (pi/4)/sqrt(2) of a free-fall arch of span D; circular: Beverloo et al. 1961"}


def metrics_and_results(*, geometry, fem_geometry, cp, options, points, triangles, weights, dem_fields,
                         fem_fields, W_dem, W_dem_err, W_fem, wall_dem, sn_fem, st_fem, s_mid, z_surface, arrays,
                         window, depth, phi_flow, interior, calibration_data, notes, z_fill=None, model="local"):
    """All metrics and the report's results dict. ``z_surface``: the DEM bed surface (the DEM wall
    stresses exist below it); ``z_fill``: the FEM's fill height (default ``z_surface``)."""
    from coupling_studies.wall_stress_theory import hopper_wall_stress

    plane = not geometry.axisymmetric
    z_fill = z_surface if z_fill is None else z_fill
    units = "kg/(s m)" if plane else "kg/s"
    W_bev, bev_params = beverloo_estimate(geometry, cp, options)
    metrics = {}
    # ---------------------------------------------------------------- discharge
    metrics["discharge"] = {"dem": W_dem, "dem_error": W_dem_err, "fem": W_fem, "beverloo": W_bev,
                            "fem_vs_dem": compare.relative_difference(W_dem, W_fem) if W_dem > 0 else float("nan"),
                            "beverloo_vs_dem": compare.relative_difference(W_dem, W_bev) if W_dem > 0 else float("nan")}
    # ---------------------------------------------------------------- velocity & stagnant zones
    bin_speed = (W_dem / (cp.bulk_density * geometry.bin_size)) if plane else \
        (W_dem / (cp.bulk_density * math.pi * geometry.bin_size**2 / 4))
    threshold = options.stagnant_fraction * bin_speed
    valid = np.all(np.isfinite(dem_fields["velocity"]), axis=1)
    vel = compare.compare_velocity_fields(points[valid], weights[valid], dem_fields["velocity"][valid],
                                          fem_fields["velocity"][valid], threshold)
    vel["threshold_speed"] = threshold
    vel["mass_flow_bin_speed"] = bin_speed
    metrics["velocity"] = vel
    # ---------------------------------------------------------------- solid fraction
    flowing_all = compare.flowing_mask(dem_fields["speed"], threshold) & valid
    phi_ok = flowing_all & np.isfinite(dem_fields["solid_fraction"]) & np.isfinite(fem_fields["solid_fraction"])
    metrics["solid_fraction_relative_l2_flowing"] = (
        compare.relative_l2(dem_fields["solid_fraction"], fem_fields["solid_fraction"], weights, phi_ok)
        if phi_ok.any() else float("nan"))
    pmask = valid & interior & np.isfinite(dem_fields["pressure"])
    metrics["pressure_relative_l2_interior"] = compare.relative_l2(dem_fields["pressure"], fem_fields["pressure"],
                                                                   weights, pmask) if pmask.any() else float("nan")
    # ---------------------------------------------------------------- profiles
    D, zt = geometry.outlet_size, geometry.transition_height
    heights = [("across the outlet", 0.25 * D), ("mid-hopper", 0.5 * zt),
               ("mid-bin", zt + 0.5 * (min(z_surface, z_fill) - zt))]
    profiles = []
    for label, z in heights:
        half = float(geometry.wall_half_width(z))
        if geometry.axisymmetric:
            line = compare.horizontal_line(z, 0.0, 0.98 * half, 31)
        else:
            line = compare.horizontal_line(z, -0.98 * half, 0.98 * half, 41)
        pc = compare.profile_comparison(points[valid], dem_fields["velocity"][valid, 1],
                                        fem_fields["velocity"][valid, 1], line)
        err = compare.interpolate(points[valid], dem_fields["velocity_err"][valid, 1], line)
        profiles.append({"label": f"u_z {label} (z = {z * 1e3:.1f} mm)", "quantity": "u_z [m/s]",
                         "coordinate": line[:, 0], "dem": pc["reference"], "fem": pc["other"], "dem_error": err,
                         "relative_l2": pc["relative_l2"], "z": z})
    metrics["profiles"] = {p["label"]: p["relative_l2"] for p in profiles}
    # diagnostics for the closing notes: the outlet region and the shape of the velocity field
    outlet_line = np.column_stack([profiles[0]["coordinate"], np.full(len(profiles[0]["coordinate"]), profiles[0]["z"])])
    phi_out = compare.interpolate(points[valid], dem_fields["solid_fraction"][valid], outlet_line)
    phi_out_fem = compare.interpolate(points[valid], fem_fields["solid_fraction"][valid], outlet_line)
    metrics["outlet"] = {
        "dem_solid_fraction_above_outlet": float(np.nanmean(phi_out)),
        "fem_solid_fraction_above_outlet": float(np.nanmean(phi_out_fem)),
        "dem_mean_u_z_above_outlet": float(np.nanmean(profiles[0]["dem"])),
        "fem_mean_u_z_above_outlet": float(np.nanmean(profiles[0]["fem"])),
    }
    if W_fem > 0 and W_dem > 0:
        scaled = compare.relative_l2(dem_fields["velocity"][valid], fem_fields["velocity"][valid] * (W_dem / W_fem),
                                     weights[valid], compare.flowing_mask(dem_fields["speed"][valid], threshold))
        metrics["velocity"]["velocity_relative_l2_flowing_fem_scaled_to_dem_rate"] = scaled
    # ---------------------------------------------------------------- wall stress
    s_fill = fem_geometry.wall_coordinate(np.array([[0.5 * geometry.bin_size, min(z_surface, z_fill)]]))[0]
    pts_mid = geometry.wall_point(s_mid)
    below = pts_mid[:, 1] < z_surface - 2 * cp.grain_diameter
    in_hopper = s_mid < geometry.hopper_wall_length
    theory = hopper_wall_stress(np.clip(pts_mid[:, 1], 0, z_fill), half_angle=geometry.half_angle,
                                outlet_width=D, bin_width=geometry.bin_size, fill_height=z_fill,
                                bulk_density=cp.bulk_density, wall_friction=cp.wall_friction,
                                friction_angle=cp.friction_angle, axisymmetric=geometry.axisymmetric)
    wall_mask = in_hopper & below
    wn = compare.wall_stress_comparison(pts_mid[:, 1], wall_dem["normal"], sn_fem, wall_mask)
    wt = compare.wall_stress_comparison(pts_mid[:, 1], wall_dem["shear"], st_fem, wall_mask)
    wth = compare.wall_stress_comparison(pts_mid[:, 1], wall_dem["normal"], theory.normal, wall_mask)
    metrics["wall"] = {"normal_relative_l2_hopper": wn["relative_l2"],
                       "normal_mean_difference_hopper": wn["mean_relative_difference"],
                       "shear_relative_l2_hopper": wt["relative_l2"],
                       "theory_normal_relative_l2_hopper": wth["relative_l2"],
                       "walker_stress_ratio": theory.stress_ratio_hopper, "janssen_stress_ratio": theory.stress_ratio_bin,
                       "slice_exponent": theory.exponent, "fem_wall_friction": cp.wall_friction,
                       "wall_coordinate_of_free_surface": s_fill}
    # ---------------------------------------------------------------- mu(I) in the DEM hopper
    flowing = valid & interior & (dem_fields["speed"] > threshold) & np.isfinite(dem_fields["inertial_number"]) \
        & np.isfinite(dem_fields["friction"]) & (dem_fields["pressure"] > 0)
    I_dem, mu_dem = dem_fields["inertial_number"][flowing], dem_fields["friction"][flowing]
    law = cp.mu_I.mu(I_dem)
    ratio = mu_dem / law
    metrics["mu_I_in_dem_hopper"] = {
        "n_points": int(flowing.sum()),
        "median_I": float(np.median(I_dem)) if I_dem.size else float("nan"),
        "median_mu_dem_over_law": float(np.median(ratio)) if ratio.size else float("nan"),
        "fraction_within_20_percent": float(np.mean(np.abs(ratio - 1) <= 0.2)) if ratio.size else float("nan"),
    }
    metrics["solid_fraction_flowing"] = phi_flow
    metrics["free_surface_height"] = z_surface
    # ---------------------------------------------------------------- targets
    D_over_d = D / cp.grain_diameter
    targets = [
        {"name": f"discharge |W_FEM - W_DEM| / W_DEM (D/d = {D_over_d:.1f})",
         "value": abs(metrics["discharge"]["fem_vs_dem"]), "limit": discharge_limit(D_over_d)},
        {"name": "velocity relative L2 over the flowing region", "value": vel["velocity_relative_l2_flowing"],
         "limit": TARGETS["velocity"]},
        {"name": "wall normal stress relative L2 over the hopper section", "value": wn["relative_l2"],
         "limit": TARGETS["wall_normal_stress"]},
    ]
    for t in targets:
        t["met"] = bool(np.isfinite(t["value"]) and t["value"] <= t["limit"])
        t["note"] = "" if t["met"] else "see closing notes"
    explain_targets(targets, metrics, options, notes, model)
    # ---------------------------------------------------------------- results dict for the report
    rec = np.asarray(arrays["discharge_record"], float).reshape(-1, 3)
    hist = {"time": rec[:, 0], "mass": rec[:, 1] / (depth if plane else 1.0), "window": list(window),
            "units": "kg/m" if plane else "kg"}
    wall = {"z": pts_mid[:, 1], "s": s_mid, "in_hopper": in_hopper, "z_transition": geometry.transition_height,
            "normal": {"dem": wall_dem["normal"], "fem": sn_fem, "theory": theory.normal,
                       "dem_error": wall_dem["normal_err"]},
            "shear": {"dem": wall_dem["shear"], "fem": st_fem, "theory": theory.shear,
                      "dem_error": wall_dem["shear_err"]}}
    fields = {"dem": {k: dem_fields[k] for k in ("velocity", "pressure", "speed", "solid_fraction", "friction",
                                                 "inertial_number")},
              "fem": {k: fem_fields[k] for k in ("velocity", "pressure", "speed", "friction", "solid_fraction")
                      if k in fem_fields}}
    if "inertial_number" in fem_fields:
        fields["fem"]["inertial_number"] = fem_fields["inertial_number"]
    law_d = {"mu_s": cp.mu_I.mu_s, "mu_2": cp.mu_I.mu_2, "I_0": cp.mu_I.I_0}
    return {
        "parameters": {"options": options.to_dict(), "continuum": cp.to_dict(), "beverloo": bev_params,
                       "targets": TARGETS},
        "model": model,
        "metrics": metrics, "targets": targets, "notes": notes,
        "mesh": {"points": points, "triangles": triangles}, "fields": fields, "profiles": profiles,
        "wall": wall,
        "discharge": {"dem": W_dem, "dem_error": W_dem_err, "fem": W_fem, "beverloo": W_bev, "units": units,
                      "fem_vs_dem": metrics["discharge"]["fem_vs_dem"],
                      "beverloo_vs_dem": metrics["discharge"]["beverloo_vs_dem"], "dem_history": hist},
        "mu_I": {"I": I_dem, "mu": mu_dem, "law": law_d},
        "mu_I_summary": metrics["mu_I_in_dem_hopper"],
        "calibration": calibration_data,
    }


def explain_targets(targets, metrics, options, notes, model="local"):
    """Closing notes: why a target was missed, from the numbers themselves (never a fixed text)."""
    if options.quick:
        notes.append("quick mode: tiny DEM (few snapshots, short window), coarse mesh; the numbers show that "
                     "the pipeline runs, they are not a validation")
    mi = metrics["mu_I_in_dem_hopper"]
    if mi["n_points"]:
        notes.append(f"μ(I) in the DEM hopper: at {mi['n_points']} flowing interior points (median I = "
                     f"{mi['median_I']:.3f}) the measured τ̄/p is {mi['median_mu_dem_over_law']:.2f} x the law the FEM "
                     f"assumed (median), {100 * mi['fraction_within_20_percent']:.0f} % of the points within 20 %")
    d = metrics["discharge"]
    o = metrics["outlet"]
    if not targets[0]["met"]:
        notes.append(
            f"discharge: FEM/DEM = {1 + d['fem_vs_dem']:.2f}. Just above the outlet (z = D/4) the DEM solid "
            f"fraction is {o['dem_solid_fraction_above_outlet']:.3f} against {metrics['solid_fraction_flowing']:.3f} "
            f"in the bulk, and the {model} FEM's is {o['fem_solid_fraction_above_outlet']:.3f}"
            + (" (Φ(I) of the dilatant law)" if has_dilatancy(model) else " (incompressible: the bulk density)")
            + "; the mean u_z "
            f"there is {o['fem_mean_u_z_above_outlet']:.3f} m/s (FEM) vs {o['dem_mean_u_z_above_outlet']:.3f} m/s "
            "(DEM). The continuum's traction-free outlet (no free-fall arch) is the other likely contributor; the "
            "two are not separated here. The flat-bottomed Beverloo estimate is "
            f"{1 + d['beverloo_vs_dem']:.2f} x DEM (no hopper-angle correction).")
    v = metrics["velocity"]
    if not targets[1]["met"]:
        sc = v.get("velocity_relative_l2_flowing_fem_scaled_to_dem_rate", float("nan"))
        notes.append(
            f"velocity: relative L2 {v['velocity_relative_l2_flowing']:.2f} over the flowing region "
            f"({100 * v['flowing_fraction']:.0f} % of the domain); with the FEM field scaled to the DEM discharge "
            f"rate it is {sc:.2f}, so the rest is the shape of the field (the DEM statistical error and the "
            "kernel smoothing near walls and outlet included)")
    w = metrics["wall"]
    if not targets[2]["met"]:
        notes.append(f"wall normal stress: relative L2 {w['normal_relative_l2_hopper']:.2f} over the hopper section "
                     f"(mean FEM/DEM {1 + w['normal_mean_difference_hopper']:.2f}); the FEM wall pressure is the "
                     "projected continuum stress of a rigid-viscoplastic flow, the DEM one averages few contacts "
                     "per wall bin; Walker/Motzkus vs DEM relative L2 = "
                     f"{w['theory_normal_relative_l2_hopper']:.2f}")

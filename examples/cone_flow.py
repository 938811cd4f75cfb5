"""Steady μ(I) discharge of a small conical hopper: discharge rate, wall stresses, outlet profile.

A 30° cone (outlet diameter 20 mm, bin diameter 80 mm, bin height 40 mm) of 3 mm glass beads
(μ(I) of Jop, Forterre & Pouliquen 2006) with Coulomb wall friction μ_w = 0.3, solved in
axisymmetric (r, z) coordinates on a coarse mesh (~10 s).

    python examples/cone_flow.py
"""

from __future__ import annotations

import numpy as np

from hopperfem import post
from hopperfem.flow import solve_hopper
from hopperfem.geometry import ConicalHopper, MeshOptions
from hopperfem.material import glass_beads

GEOMETRY = ConicalHopper(half_angle_deg=30.0, outlet_diameter=0.02, bin_diameter=0.08,
                         bin_height=0.04)
MESH = MeshOptions(element_size=0.006, outlet_element_size=0.002)
MATERIAL = glass_beads(3e-3)
WALL_FRICTION = 0.3  # [-]


def solve(mesh: MeshOptions = MESH):
    """The steady flow (a ``hopperfem.flow.SteadyResult``)."""
    return solve_hopper(GEOMETRY, mesh, MATERIAL, wall_friction=WALL_FRICTION)


def wall_stress(result) -> dict:
    """Wall normal and shear stress [Pa] against height z [m], hopper and bin parts apart."""
    ws = post.wall_stresses(result)
    in_hopper = ws["z"] < GEOMETRY.transition_height
    return {"z": ws["z"], "normal": ws["normal_stress"], "shear": ws["shear_stress"],
            "in_hopper": in_hopper}


def outlet_profile(result, n_points: int = 21) -> dict:
    """Vertical velocity u_z [m/s] on the outlet plane z = 0 from the axis to the outlet edge."""
    radius = 0.5 * GEOMETRY.outlet_diameter
    profile = post.velocity_profile(result, (0.0, 0.0), (radius * (1 - 1e-9), 0.0), n_points)
    return {"r": profile["points"][:, 0], "u_z": profile["velocity"][:, 1]}


def main() -> dict:
    result = solve()
    wall = result.wall_profile()  # normal and shear stress [Pa] along the wall, arc length s [m]
    outlet = outlet_profile(result)
    numbers = {
        "discharge_rate": result.discharge_rate,                              # [kg/s]
        "max_wall_normal_stress": float(wall.normal_stress.max()),            # [Pa]
        "mean_hopper_wall_normal_stress": float(wall.normal_stress[wall.in_hopper].mean()),
        "outlet_axis_velocity": float(outlet["u_z"][0]),                      # [m/s]
    }
    for key, value in numbers.items():
        print(f"{key:32s} {value:.6g}")
    return numbers


if __name__ == "__main__":
    main()

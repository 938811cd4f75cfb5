"""Hopper geometry: one definition gives the 2D finite-element mesh and the 3D DEM walls.

``from hopperfem.geometry import WedgeHopper, ConicalHopper, MeshOptions``::

    geom = WedgeHopper(half_angle_deg=30, outlet_width=0.02, bin_width=0.08,
                       bin_height=0.06, depth=0.012)
    mesh = geom.mesh(MeshOptions(element_size=0.004, outlet_element_size=0.0015))   # skfem.MeshTri
    walls = geom.wall_surface(size=0.004)                            # meshio.Mesh (3D)
"""

from hopperfem.geometry.options import MeshOptions, check_mesh_options
from hopperfem.geometry.shapes import (
    FLAT_SILO_ANGLE_DEG,
    ConicalHopper,
    Hopper,
    WedgeHopper,
    flat_silo,
)

__all__ = [
    "FLAT_SILO_ANGLE_DEG",
    "ConicalHopper",
    "Hopper",
    "MeshOptions",
    "WedgeHopper",
    "check_mesh_options",
    "flat_silo",
]

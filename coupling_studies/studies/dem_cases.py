"""The DEM case functions of the Beverloo sweep: one discharge from plain parameters.

The case functions are top level and take only JSON-able keywords (dask ships them to workers
by reference, the sweep cache hashes their parameters).  Both wrap
:func:`dem.hopper.measure_discharge` (fill by pouring, recycling to keep the fill level
constant):

* ``dem_silo_discharge_case`` -- circular outlet: flat-bottomed cylindrical silo, or a cone
  when ``half_angle_deg < 90``; rate in kg/s.
* ``dem_wedge_discharge_case`` -- slot outlet: plane (wedge) hopper, or a plane flat-bottomed
  silo at 90 deg, as a slab periodic in depth; rate per unit depth in kg/(s m).
"""

from __future__ import annotations

import dataclasses
import time

DEM_MODULES = (
    "dem.hopper", "dem.simulation", "dem.contact", "dem.forces", "dem.integrate",
    "dem.neighbors", "dem.walls", "dem.wall_kernels", "dem.wall_grid", "dem.insertion", "dem.params",
    "dem.state", "hopperfem.geometry", "coupling_studies.studies.dem_cases",
)
"""Source files whose fingerprint keys the DEM study cache: editing any recomputes."""


@dataclasses.dataclass(frozen=True)
class DischargeSettings:
    """The keywords both case functions share (SI units): grains (``particle_diameter`` [m],
    ``n_particles``), time step and measurement (``dt``, ``transient``, ``window`` [s]), the
    Hertz–Mindlin material (``youngs_modulus`` [Pa], ``poisson_ratio``, ``particle_density``
    [kg/m^3], ``restitution``, ``friction``), ``seed``, ``n_threads``."""

    particle_diameter: float = 0.004
    n_particles: int = 3000
    dt: float = 3e-5
    transient: float = 0.1
    window: float = 0.2
    youngs_modulus: float = 5e6
    poisson_ratio: float = 0.3
    particle_density: float = 2500.0
    restitution: float = 0.5
    friction: float = 0.5
    seed: int = 0
    n_threads: int = 1

    @classmethod
    def from_keywords(cls, defaults: dict, keywords: dict) -> "DischargeSettings":
        """The settings of one case: ``keywords`` over the case function's ``defaults``;
        ValueError naming unknown keywords."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(keywords) - names
        if unknown:
            raise ValueError(f"unknown keyword(s) {sorted(unknown)}; allowed: {sorted(names)}")
        return cls(**{**defaults, **keywords})

    def measure(self, geom):
        """`dem.hopper.measure_discharge` of these grains on ``geom``."""
        from dem.hopper import measure_discharge
        from dem.params import Material

        glass = Material(youngs_modulus=self.youngs_modulus, poisson_ratio=self.poisson_ratio,
                         particle_density=self.particle_density, restitution=self.restitution,
                         friction=self.friction)
        return measure_discharge(geom, glass, 0.5 * self.particle_diameter, int(self.n_particles), self.dt,
                                 transient=self.transient, window=self.window, seed=int(self.seed),
                                 progress=False, n_threads=int(self.n_threads))


def _check_outlet(half_angle_deg: float, outlet_size: float, bin_size: float, particle_diameter: float):
    if not 0.0 < half_angle_deg <= 90.0:
        raise ValueError(f"half_angle_deg = {half_angle_deg!r} must be in (0, 90]")
    if not 2 * particle_diameter < outlet_size < bin_size:
        raise ValueError(f"outlet_size = {outlet_size!r} must lie in (2 d, bin_size = {bin_size})")


def _result(res, settings: DischargeSettings, start: float, per_depth: float | None = None) -> dict:
    """The case's JSON-able result; the rate per unit depth when ``per_depth`` [m] is given."""
    scale = 1.0 / per_depth if per_depth else 1.0
    out = {"discharge_rate": res.rate * scale, "discharge_rate_se": res.rate_se * scale,
           "discharge_rate_unit": "kg/(s m)" if per_depth else "kg/s"}
    if per_depth:
        out.update(discharge_rate_total=res.rate, depth=per_depth)
    out.update(bulk_density=res.bulk_density, grain_diameter=settings.particle_diameter,
               n_discharged=res.n_discharged, n_escaped=res.n_escaped, window=list(res.window),
               seconds=time.perf_counter() - start, flow_pattern="n/a")
    return out


def dem_silo_discharge_case(outlet_size: float, half_angle_deg: float = 90.0, bin_size: float = 0.08,
                            bin_height: float = 0.07, **settings) -> dict:
    """Steady DEM discharge rate [kg/s] of a silo/cone with a circular outlet ``outlet_size`` [m].

    ``settings``: the keywords of `DischargeSettings` (defaults: 3000 grains of 4 mm, the DEM
    benchmark glass, dt 3e-5 s, transient 0.1 s, window 0.2 s). Returns the rate, its standard
    error, the bulk density measured in the settled bed, the grain counts and timing.
    """
    from hopperfem.geometry import ConicalHopper

    o = DischargeSettings.from_keywords({}, settings)
    _check_outlet(half_angle_deg, outlet_size, bin_size, o.particle_diameter)
    start = time.perf_counter()
    if half_angle_deg == 90.0:
        geom = ConicalHopper.flat_silo(outlet_size, bin_size, bin_height)
    else:
        geom = ConicalHopper(half_angle_deg=half_angle_deg, outlet_diameter=outlet_size,
                             bin_diameter=bin_size, bin_height=bin_height)
    return _result(o.measure(geom), o, start)


def dem_wedge_discharge_case(outlet_size: float, half_angle_deg: float = 30.0, bin_size: float = 0.08,
                             bin_height: float = 0.03, depth: float = 0.024, **settings) -> dict:
    """Steady DEM discharge rate per unit depth [kg/(s m)] of a plane hopper with a slot outlet.

    The hopper is a slab of thickness ``depth`` [m], periodic in y (`hopperfem.geometry.
    WedgeHopper`, a plane flat-bottomed silo at ``half_angle_deg = 90``); ``outlet_size`` is the
    slot width [m].  The rate is the slab's mass rate divided by ``depth`` (the plane Beverloo law
    W/L = C rho_b sqrt(g) (D - k d)^(3/2) is per unit depth).  ``settings`` as
    `dem_silo_discharge_case` (defaults there, but 2000 grains and a 0.3 s window).  Returns the
    rate per depth and its standard error, the slab's total rate [kg/s], the bulk density of the
    settled bed, grain counts and timing.
    """
    from hopperfem.geometry import WedgeHopper

    o = DischargeSettings.from_keywords({"n_particles": 2000, "window": 0.3}, settings)
    _check_outlet(half_angle_deg, outlet_size, bin_size, o.particle_diameter)
    if not depth >= 2 * o.particle_diameter:
        raise ValueError(f"depth = {depth!r} must be >= 2 particle_diameter = {2 * o.particle_diameter} "
                         "(a thinner periodic slab lets a grain touch its own image)")
    start = time.perf_counter()
    if half_angle_deg == 90.0:
        geom = WedgeHopper.flat_silo(outlet_size, bin_size, bin_height, depth)
    else:
        geom = WedgeHopper(half_angle_deg=half_angle_deg, outlet_width=outlet_size, bin_width=bin_size,
                           bin_height=bin_height, depth=depth)
    return _result(o.measure(geom), o, start, per_depth=depth)

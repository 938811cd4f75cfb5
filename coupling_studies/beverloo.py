"""Beverloo fits of discharge rate against outlet size, with confidence intervals.

Circular outlet (Beverloo, Leniger & van de Velde 1961)::

    W = C rho_b sqrt(g) (D - k d)^(5/2)            [kg/s]

Slot outlet of a plane (wedge) hopper, per unit depth::

    W / L = C rho_b sqrt(g) (D - k d)^(3/2)        [kg/(s m)]

``D`` outlet diameter or width [m], ``d`` particle diameter [m], ``rho_b`` bulk density
[kg/m^3].  Fits are nonlinear least squares (``scipy.optimize.curve_fit``); confidence
intervals are Student-t intervals from the covariance (residual variance scaled,
``absolute_sigma=False``), i.e. linearised intervals, accurate when the noise is small
compared with the spread of W.  With ``free_exponent=True`` the exponent is fitted too.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hopperfem.constants import STANDARD_GRAVITY

EXPONENTS = {"circular": 2.5, "plane": 1.5}


def beverloo_rate(
    outlet_size, C: float, k: float, particle_diameter: float, bulk_density: float,
    exponent: float = 2.5, gravity: float = STANDARD_GRAVITY,
):
    """Beverloo discharge rate ``C rho_b sqrt(g) (D - k d)^n``; 0 where ``D <= k d``.

    outlet_size : float or (n,) [m] · C, k, exponent : [-] · particle_diameter : [m]
    bulk_density : [kg/m^3] · gravity : [m/s^2]
    Returns [kg/s] for exponent 5/2 (circular), [kg/(s m)] for 3/2 (plane, per unit depth).
    """
    gap = np.maximum(np.asarray(outlet_size, dtype=float) - k * particle_diameter, 0.0)
    return C * bulk_density * math.sqrt(gravity) * gap**exponent


@dataclasses.dataclass(frozen=True)
class BeverlooFit:
    """A fitted Beverloo law.

    outlet : "circular" or "plane" · C, k, exponent : estimates
    C_ci, k_ci, exponent_ci : (low, high) confidence intervals (exponent_ci = (n, n) if fixed)
    free_exponent : whether the exponent was fitted · confidence : e.g. 0.95
    covariance : parameter covariance, order (C, k[, exponent]) · n_points · rms_residual [W units]
    particle_diameter [m], bulk_density [kg/m^3], gravity [m/s^2] : the constants used
    """

    outlet: str
    C: float
    k: float
    exponent: float
    C_ci: tuple[float, float]
    k_ci: tuple[float, float]
    exponent_ci: tuple[float, float]
    free_exponent: bool
    confidence: float
    covariance: tuple[tuple[float, ...], ...]
    n_points: int
    rms_residual: float
    particle_diameter: float
    bulk_density: float
    gravity: float

    def predict(self, outlet_size):
        return beverloo_rate(outlet_size, self.C, self.k, self.particle_diameter,
                             self.bulk_density, self.exponent, self.gravity)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def fit_beverloo(
    outlet_size, rate, particle_diameter: float, bulk_density: float, outlet: str = "circular",
    free_exponent: bool = False, confidence: float = 0.95, gravity: float = STANDARD_GRAVITY,
) -> BeverlooFit:
    """Fit C and k (and the exponent if ``free_exponent``) to measured discharge rates.

    outlet_size : (n,) [m] outlet diameters (circular) or slot widths (plane)
    rate : (n,) discharge rate [kg/s] (circular) or per unit depth [kg/(s m)] (plane)
    outlet : "circular" (exponent 5/2) or "plane" (3/2); the fixed exponent, and the start
        value when the exponent is free
    """
    from scipy import optimize, stats

    if outlet not in EXPONENTS:
        raise ValueError(f"outlet = {outlet!r} must be one of {sorted(EXPONENTS)}")
    D = np.asarray(outlet_size, dtype=float).ravel()
    W = np.asarray(rate, dtype=float).ravel()
    n_params = 3 if free_exponent else 2
    if D.shape != W.shape:
        raise ValueError(f"outlet_size has {D.size} values but rate has {W.size}")
    if D.size <= n_params:
        raise ValueError(f"{D.size} points cannot fit {n_params} parameters with a confidence "
                         f"interval: need at least {n_params + 1}")
    for name, values in (("outlet_size", D), ("rate", W)):
        if not np.all(np.isfinite(values)) or np.any(values <= 0):
            raise ValueError(f"{name} must be finite and > 0, got {values.tolist()}")
    for name, value in (("particle_diameter", particle_diameter), ("bulk_density", bulk_density),
                        ("gravity", gravity)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} = {value!r} must be finite and > 0")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence = {confidence!r} must be in (0, 1)")
    if np.unique(D).size < n_params:
        raise ValueError(f"need at least {n_params} distinct outlet sizes, got {np.unique(D)}")

    scale = bulk_density * math.sqrt(gravity)
    n0 = EXPONENTS[outlet]
    C0, k0 = _linearised_start(D, W, scale, n0, particle_diameter)
    k_max = 0.999 * D.min() / particle_diameter  # keep D - k d > 0 at every point

    if free_exponent:
        def model(x, C, k, n):
            return C * scale * np.maximum(x - k * particle_diameter, 1e-300) ** n
        p0, lower, upper = [C0, k0, n0], [0.0, -np.inf, 0.2], [np.inf, k_max, 6.0]
    else:
        def model(x, C, k):
            return C * scale * np.maximum(x - k * particle_diameter, 1e-300) ** n0
        p0, lower, upper = [C0, k0], [0.0, -np.inf], [np.inf, k_max]
    p0[1] = min(p0[1], 0.9 * k_max)
    popt, pcov = optimize.curve_fit(model, D, W, p0=p0, bounds=(lower, upper),
                                    absolute_sigma=False, max_nfev=20000)
    if not np.all(np.isfinite(pcov)):
        raise ValueError("Beverloo fit is degenerate (infinite covariance): the outlet sizes do "
                         "not constrain C and k; widen the range of outlet sizes")
    dof = D.size - n_params
    t = stats.t.ppf(0.5 + 0.5 * confidence, dof)
    half = t * np.sqrt(np.diag(pcov))
    ci = [(float(p - h), float(p + h)) for p, h in zip(popt, half)]
    residual = W - model(D, *popt)
    exponent = float(popt[2]) if free_exponent else n0
    return BeverlooFit(
        outlet=outlet, C=float(popt[0]), k=float(popt[1]), exponent=exponent,
        C_ci=ci[0], k_ci=ci[1], exponent_ci=ci[2] if free_exponent else (n0, n0),
        free_exponent=free_exponent, confidence=confidence,
        covariance=tuple(tuple(float(v) for v in row) for row in pcov), n_points=int(D.size),
        rms_residual=float(np.sqrt(np.mean(residual**2))), particle_diameter=particle_diameter,
        bulk_density=bulk_density, gravity=gravity,
    )


def _linearised_start(D, W, scale, exponent, particle_diameter):
    """Start values from the straight line W^(1/n) = (C scale)^(1/n) (D - k d)."""
    slope, intercept = np.polyfit(D, W ** (1.0 / exponent), 1)
    if slope <= 0:
        raise ValueError("discharge rate does not increase with outlet size; "
                         "a Beverloo law cannot describe these data")
    return slope**exponent / scale, -intercept / (slope * particle_diameter)

"""Nonlocal granular fluidity (Kamrin & Koval 2012; Henann & Kamrin 2013) in the steady solver.

The model (DESIGN.md section 7). A scalar fluidity ``g = |gamma_dot| / mu`` [1/s], with
``mu = tau_bar / p`` the stress ratio, obeys

    nabla^2 g = (g - g_loc(mu, p)) / xi(mu)^2

(the Henann–Kamrin form: the Laplacian of g, not ``div(xi^2 grad g)``), with

* the local fluidity from the local mu(I) law inverted,
  ``g_loc = sqrt(p / rho_s) I_loc(mu) / (d mu)`` for ``mu > mu_s`` and 0 for ``mu <= mu_s``,
  ``I_loc(mu) = I_0 (mu - mu_s) / (mu_2 - mu)`` (:func:`inertial_number_of_mu`, the inverse of
  :func:`hopperfem.material.mu_of_I`), bounded smoothly by ``INERTIAL_NUMBER_CAP`` so that
  ``g_loc`` stays finite where ``mu >= mu_2`` (``p -> 0`` at the outlet);
* the cooperativity length ``xi = A d / sqrt(|mu - mu_s|)``, capped at ``xi_max``
  (default ``XI_MAX_FACTOR d``): at ``mu = mu_s`` the raw length is infinite;
* ``dg/dn = 0`` on every boundary (walls, outlet, top, axis): the natural condition of the weak
  form. (DESIGN.md names ``g = g_loc`` at free boundaries as an alternative; not used.)

The stress closes with ``eta = p / g``, bounded by the solver's :class:`Regularization` (floor
and cap, rate regularization ``epsilon``).

Weak form of the fluidity problem (scalar P2 by default, same mesh and quadrature as the
velocity; weight ``w`` = 1 plane, ``r`` axisymmetric)::

    ∫ (grad g · grad v + g v / xi^2) w dx = ∫ g_loc v / xi^2 w dx      for all v

Coupled solve: a staggered scheme (:func:`solve_nonlocal`). The fluidity enters the momentum as
a correction ``delta = g - P g_loc`` at the quadrature points, frozen during one momentum solve
(``P g_loc`` the projection of ``g_loc`` onto the fluidity space weighted by ``1 / xi^2``, so that
``delta -> 0`` as ``xi -> 0`` and ``delta`` carries no element-scale projection error of
``g_loc``; the law's fluidity is ``g_loc + delta = g + (g_loc - P g_loc)``):
the law :class:`NonlocalMuI` then gives, at each point, the friction ``mu`` solving

    gamma_r = mu (g_loc(mu, p) + delta) = sqrt(p / rho_s) I_loc(mu) / d + delta mu

(``gamma_r = sqrt(|gamma_dot|^2 + epsilon^2)``), in closed form (a quadratic), and
``eta = mu p / gamma_r``. With ``delta = 0`` this is exactly the local :class:`MuI` law, so the
momentum solve keeps the local law's rate dependence (and its Newton Jacobian) and only the
nonlocal part is lagged. On the dilatant :class:`hopperfem.material.MuPhiI`,
:class:`NonlocalMuPhiI` takes the same friction at the law's confinement ``p_eff`` and keeps the
law's density, bulk viscosity and yield stress; ``p`` below is then ``p_eff`` and ``gamma_dot``
the deviatoric rate. One outer iteration:

1. momentum with ``delta`` frozen (:func:`hopperfem.flow.solve_steady`, Newton from the previous
   state, at most ``momentum_ptc_iterations`` pseudo-time steps after a failed Newton; the first
   iteration is the local law's solve with its continuation);
2. ``mu = tau_bar / p`` and ``p`` at the quadrature points, ``tau_bar = (eta - eta_min)
   |gamma_dot|`` the granular part of the stress (:func:`stress_ratio`); ``g_loc(mu, p)`` and
   ``xi(mu)``;
3. the linear fluidity problem above for ``g``;
4. ``delta <- delta + relaxation (g - P g_loc - delta)``, accelerated by Anderson mixing over the
   last ``anderson_depth`` iterates (:class:`AndersonMixing`); a momentum solve that fails with
   this update is retried with the update halved (from the last accepted ``delta``, the mixing
   history cleared), up to ``step_halvings`` times in one iteration.

Stopping criterion: the coupled residual, the momentum residual (reduced to the free unknowns)
of the current state ``(u, p)`` with the law of the unrelaxed new correction ``g - P g_loc``, is
``<= rtol R_ref`` (``R_ref`` the residual of the rest state: the loads) -- the state then solves
the momentum with the fluidity it produces -- and the relative change of ``g`` (weighted L2)
since the last iteration is ``<= change_rtol`` (the residual alone is small already for the local
start where the nonlocal model changes only slow creep, e.g. 9e-5 in the creep test). More
than ``max_iterations`` iterations, or a non-finite field, raise
:class:`hopperfem.nonlinear.SolveDivergedError` with the outer history (stage ``"fluidity"``).
Where ``mu`` is statically determined (a shear layer under imposed stress) the scheme with
``relaxation = 1`` and no mixing stops after two outer iterations.

``A = 0`` is the local law exactly (no fluidity problem is solved).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla
from skfem import Basis, BilinearForm, ElementTriP1, ElementTriP2, LinearForm, asm

from hopperfem import kinematics
from hopperfem.constants import STANDARD_GRAVITY
from hopperfem.material import MuI, MuPhiI, Regularization, Viscosity, bound_viscosity
from hopperfem.nonlinear import IterationRecord, SolveDivergedError

XI_MAX_FACTOR = 10.0
"""Default cap of the cooperativity length, ``xi_max = XI_MAX_FACTOR d``."""

INERTIAL_NUMBER_CAP = 10.0
"""The local inertial number entering ``g_loc`` is bounded smoothly,
``I_c = I / (1 + (I / INERTIAL_NUMBER_CAP)^4)^(1/4)`` (``I_c -> INERTIAL_NUMBER_CAP`` as
``mu -> mu_2``; 3e-5 below ``I`` at ``I = 1``). The local wedge30 solution has I ~ 1-2 on the
outlet plane. Without a bound, ``I_loc -> inf`` as ``mu -> mu_2`` and the fluidity at the singular
corners of the outlet (no-slip wall against the traction-free outlet) kept growing from one outer
iteration to the next; a hard cap (a kink in ``g_loc(mu)``) left the outer iteration erratic."""


def _require(condition: bool, name: str, value, allowed: str) -> None:
    if not condition:
        raise ValueError(f"{name} = {value!r} is outside the allowed range: {allowed}")


def _finite_number(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(float(value)))


# ---------------------------------------------------------------------- the model


@dataclass(frozen=True)
class Nonlocal:
    """Parameters of the nonlocal fluidity model.

    A : float [-] >= 0              nonlocal amplitude (0: the local law; ~0.4-1 for glass beads)
    xi_max : float | None [m] > 0   cap of the cooperativity length (None: XI_MAX_FACTOR d)
    kink_width : float [-] >= 0     width in mu of the smoothed yield kink of ``I_loc``
                                    (:func:`inertial_number_of_mu`; 0: the exact kink)
    """

    A: float
    xi_max: float | None = None
    kink_width: float = 0.0

    def __post_init__(self):
        _require(_finite_number(self.A) and self.A >= 0, "A", self.A, "[0, inf) [-]")
        _require(self.xi_max is None or (_finite_number(self.xi_max) and self.xi_max > 0),
                 "xi_max", self.xi_max, "(0, inf) [m] or None")
        _require(_finite_number(self.kink_width) and 0 <= self.kink_width < 0.1, "kink_width",
                 self.kink_width, "[0, 0.1) [-]")

    def length_cap(self, grain_diameter: float) -> float:
        """[m] ``xi_max`` (or its default ``XI_MAX_FACTOR d``)."""
        return self.xi_max if self.xi_max is not None else XI_MAX_FACTOR * grain_diameter


def inertial_number_of_mu(mu, mu_s: float, mu_2: float, I_0: float, kink_width: float = 0.0) -> np.ndarray:
    """The inverse of :func:`hopperfem.material.mu_of_I`: ``I_0 (mu - mu_s) / (mu_2 - mu)`` for
    ``mu_s < mu < mu_2``, 0 for ``mu <= mu_s``, ``inf`` for ``mu >= mu_2`` [-]. With
    ``kink_width`` k > 0 the yield kink is smoothed: ``(mu - mu_s)`` becomes
    ``(x + sqrt(x^2 + k^2)) / 2``, ``x = mu - mu_s`` (positive below mu_s, ``x + O(k^2 / x)`` above)."""
    return _inertial_with_derivative(mu, mu_s, mu_2, I_0, kink_width)[0]


def _inertial_with_derivative(mu, mu_s, mu_2, I_0, kink_width):
    """``(I_loc(mu), d I_loc / d mu)`` of :func:`inertial_number_of_mu` (``inf``, 0 for mu >= mu_2)."""
    mu = np.asarray(mu, dtype=float)
    x = mu - mu_s
    if kink_width > 0:
        with np.errstate(invalid="ignore", over="ignore"):
            root = np.sqrt(x * x + kink_width * kink_width)
            excess = 0.5 * (x + root)
            d_excess = np.where(np.isfinite(x), 0.5 * (1.0 + x / root), 1.0)
    else:
        excess, d_excess = np.maximum(x, 0.0), (x > 0).astype(float)
    below = mu < mu_2
    with np.errstate(divide="ignore", invalid="ignore"):
        gap = np.where(below, mu_2 - mu, 1.0)
        value = np.where(np.isnan(mu), np.nan, np.where(below, I_0 * excess / gap, np.inf))
        slope = np.where(below, I_0 * (d_excess / gap + excess / gap**2), 0.0)
    return value, slope


def capped_friction(mu, law: MuI) -> np.ndarray:
    """``min(mu, mu_2)`` (``nan``/``inf``, i.e. ``p <= 0``, -> ``mu_2``): the ratio entering ``xi``
    and the ``1 / mu`` of ``g_loc``."""
    mu = np.asarray(mu, dtype=float)
    return np.where(np.isfinite(mu), np.minimum(mu, law.mu_2), law.mu_2)


def local_fluidity(mu, pressure, law: MuI, kink_width: float = 0.0) -> np.ndarray:
    """``g_loc = sqrt(p+ / rho_s) I_c(mu) / (d min(mu, mu_2))`` [1/s], ``I_c`` the local inertial
    number :func:`inertial_number_of_mu` bounded smoothly by ``INERTIAL_NUMBER_CAP``; 0 where
    ``mu <= mu_s`` or ``p <= 0`` (``mu = inf``, as :func:`stress_ratio` gives there, -> the cap);
    with ``kink_width`` > 0 the smoothed ``I_loc`` (positive below mu_s too)."""
    return local_fluidity_with_derivatives(mu, pressure, law, kink_width)[0]


def local_fluidity_with_derivatives(mu, pressure, law: MuI, kink_width: float = 0.0):
    """``(g_loc, d g_loc / d mu, d g_loc / d p)`` of :func:`local_fluidity` (the derivatives 0
    where ``mu <= mu_s`` (exact kink), ``mu >= mu_2`` or ``p <= 0``)."""
    mu = np.asarray(mu, dtype=float)
    mu = np.where(np.isnan(mu), np.inf, mu)
    pressure = np.asarray(pressure, dtype=float)
    rate_scale = np.sqrt(np.maximum(pressure, 0.0) / law.particle_density)
    inertial, d_raw = _inertial_with_derivative(mu, law.mu_s, law.mu_2, law.I_0, kink_width)
    above = (mu > law.mu_s) if kink_width == 0 else np.full(mu.shape, True)  # smoothed: creeps below mu_s
    flowing = above & (mu < law.mu_2)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        ratio4 = (inertial / INERTIAL_NUMBER_CAP) ** 4
        bounded = np.where(np.isinf(inertial), INERTIAL_NUMBER_CAP, inertial / (1.0 + ratio4) ** 0.25)
        # d I_c / d I = (1 + (I / cap)^4)^(-5/4)
        d_inertial = np.where(flowing, (1.0 + ratio4) ** -1.25 * d_raw, 0.0)
        capped = capped_friction(mu, law)
        scale = rate_scale / (law.grain_diameter * capped)
        value = scale * bounded
        d_mu = np.where(flowing, scale * (d_inertial - bounded / capped), 0.0)
        d_p = np.where(pressure > 0, 0.5 * value / np.where(pressure > 0, pressure, 1.0), 0.0)
    return np.where(above, value, 0.0), d_mu, np.where(above, d_p, 0.0)


def cooperativity_length(mu, mu_s: float, grain_diameter: float, A: float, xi_max: float) -> np.ndarray:
    """``xi = min(A d / sqrt(|mu - mu_s|), xi_max)`` [m] (``xi_max`` at ``mu = mu_s``)."""
    gap = np.abs(np.asarray(mu, dtype=float) - mu_s)
    with np.errstate(divide="ignore"):
        raw = A * grain_diameter / np.sqrt(gap)
    return np.minimum(np.where(gap > 0, raw, np.inf), xi_max)


def inverse_xi_squared(mu, law: MuI, A: float, xi_max: float):
    """``(1 / xi^2, d (1 / xi^2) / d mu)`` [1/m^2, 1/m^2] of :func:`cooperativity_length` at the
    capped friction (:func:`capped_friction`), the coefficient of the fluidity problem:
    ``max(|mu - mu_s| / (A d)^2, 1 / xi_max^2)``."""
    mu = np.asarray(mu, dtype=float)
    capped = capped_friction(mu, law)
    value = 1.0 / cooperativity_length(capped, law.mu_s, law.grain_diameter, A, xi_max) ** 2
    slope = np.sign(capped - law.mu_s) / (A * law.grain_diameter) ** 2
    raw_wins = np.abs(capped - law.mu_s) / (A * law.grain_diameter) ** 2 > 1.0 / xi_max**2
    below_cap = np.isfinite(mu) & (mu < law.mu_2)
    return value, np.where(raw_wins & below_cap, slope, 0.0)


def h_stop_over_d(theta_deg, mu_s: float, A: float) -> np.ndarray:
    """The stopping height of the nonlocal model on a rough incline, ``h_stop / d =
    (pi / 2) A / sqrt(tan(theta) - mu_s)`` [-] (``inf`` where ``tan(theta) <= mu_s``).

    It is the threshold of the *dynamic* fluidity form of Kamrin & Henann (2015, Soft Matter
    11:179), ``t_0 dg/dt = A^2 d^2 g'' - (mu_s - mu) g - (mu - mu_s) g^2 / g_loc`` (their
    ``b sqrt(rho_s d^2 / p) mu g^2`` written with the local fluidity ``g_loc`` of the local law:
    the same for the linear law mu = mu_s + b I), with ``g = 0`` at the rough base and
    ``dg/dz = 0`` at the free surface: in a uniform layer ``mu = tan(theta)`` at every depth,
    and ``g = 0`` is linearly stable (the layer stops) while the first mode ``sin(pi z / 2h)``
    decays, ``h < (pi / 2) A d / sqrt(tan(theta) - mu_s)``. In the flowing regime the steady
    state of that form, linearized about ``g_loc``, is the steady equation this module solves,
    ``xi^2 nabla^2 g = g - g_loc`` with the same ``A``; the steady equation alone has no stopping
    (``g = g_loc > 0`` solves it in a uniform layer of any height with ``dg/dn = 0``), so this
    relation is what ties ``A`` to h_stop. ``tests/test_fluidity_h_stop.py`` checks it against the
    thinnest layer that keeps flowing in a numerical solution of the dynamic form."""
    _require(_finite_number(mu_s) and mu_s >= 0, "mu_s", mu_s, "[0, inf) [-]")
    _require(_finite_number(A) and A >= 0, "A", A, "[0, inf) [-]")
    excess = np.tan(np.radians(np.asarray(theta_deg, dtype=float))) - mu_s
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(excess > 0, 0.5 * math.pi * A / np.sqrt(np.where(excess > 0, excess, 1.0)), np.inf)


def nonlocal_amplitude_of_h_stop(h_over_d, theta_deg, mu_s: float) -> np.ndarray:
    """The inverse of :func:`h_stop_over_d` in ``A`` (h_stop is proportional to ``A``):
    ``A = h_stop / h_stop_over_d(theta, mu_s, 1)`` [-]; ``nan`` where ``tan(theta) <= mu_s``."""
    unit = h_stop_over_d(theta_deg, mu_s, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(unit), np.asarray(h_over_d, dtype=float) / unit, np.nan)


def friction_of_rate(rate, rate_scale, correction, mu_s: float, mu_2: float, I_0: float,
                     kink_width: float = 0.0):
    """The friction of the frozen-correction law and its derivatives.

    Solves ``rate = rate_scale I_loc(mu) + correction mu`` for ``mu`` (unique, see the module
    docstring): ``mu = rate / correction`` when ``correction > 0`` and that is ``<= mu_s``
    (creep below the yield ratio), else ``mu = mu_s + x`` with ``x`` the root in ``(0, mu_2 -
    mu_s]`` of ``correction x^2 - B x + q (mu_2 - mu_s) = 0``, ``q = rate - correction mu_s``,
    ``B = rate_scale I_0 + q + correction (mu_2 - mu_s)``. ``rate`` [1/s] > 0 (regularized),
    ``rate_scale = sqrt(p+ / rho_s) / d`` [1/s], ``correction`` [1/s].

    With ``kink_width`` > 0, ``I_loc`` is the smoothed one of :func:`inertial_number_of_mu` and
    the root in ``[0, mu_2]`` is found by bisection and polished by two Newton steps
    (:func:`_smoothed_friction`).

    Returns ``(mu, d mu / d rate, d mu / d rate_scale)``.
    """
    if kink_width > 0:
        return _smoothed_friction(rate, rate_scale, correction, mu_s, mu_2, I_0, kink_width)
    rate = np.asarray(rate, dtype=float)
    s = np.broadcast_to(np.asarray(rate_scale, dtype=float), rate.shape)
    delta = np.broadcast_to(np.asarray(correction, dtype=float), rate.shape)
    span = mu_2 - mu_s
    creep = (delta > 0) & (rate <= delta * mu_s)
    q = rate - delta * mu_s
    b = s * I_0 + q + delta * span
    disc = np.maximum(b * b - 4.0 * delta * q * span, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.clip(2.0 * q * span / (b + np.sqrt(disc)), 0.0, span)
        mu_flow = mu_s + x
        # F(mu) = s I_loc(mu) + delta mu - rate;  F' = s I_0 span / (span - x)^2 + delta
        slope = s * I_0 * span / (span - x) ** 2 + delta
        inertial = np.where(s > 0, (rate - delta * mu_flow) / s, 0.0)
        d_rate_flow = np.where(np.isfinite(slope) & (slope > 0), 1.0 / slope, 0.0)
        d_scale_flow = np.where(np.isfinite(slope) & (slope > 0), -inertial / slope, 0.0)
        mu_creep = rate / np.where(creep, delta, 1.0)
        d_rate_creep = 1.0 / np.where(creep, delta, 1.0)
    mu = np.where(creep, mu_creep, mu_flow)
    d_rate = np.where(creep, d_rate_creep, d_rate_flow)
    d_scale = np.where(creep, 0.0, d_scale_flow)
    return mu, d_rate, d_scale


_BISECTIONS = 60
"""Bisection steps of :func:`_smoothed_friction` (2^-60 of mu_2, then Newton)."""


def _smoothed_friction(rate, rate_scale, correction, mu_s, mu_2, I_0, kink_width):
    """:func:`friction_of_rate` with the smoothed ``I_loc``: the root of ``G(mu) = s I_loc(mu) +
    delta mu - rate`` in ``[0, mu_2]`` (``mu_2`` when G < 0 throughout, as the closed form's clip)
    and the derivatives ``1 / G'`` and ``-I_loc / G'`` (0 where ``G' <= 0``)."""
    rate = np.asarray(rate, dtype=float)
    s = np.broadcast_to(np.asarray(rate_scale, dtype=float), rate.shape)
    delta = np.broadcast_to(np.asarray(correction, dtype=float), rate.shape)

    def excess(mu):
        with np.errstate(invalid="ignore"):
            inertial, slope = _inertial_with_derivative(mu, mu_s, mu_2, I_0, kink_width)
            return np.where(s > 0, s * inertial, 0.0) + delta * mu - rate, inertial, slope

    lo, hi = np.zeros(rate.shape), np.full(rate.shape, float(mu_2))
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        up = excess(mid)[0] > 0
        hi, lo = np.where(up, mid, hi), np.where(up, lo, mid)
    mu = 0.5 * (lo + hi)
    for _ in range(2):
        g, inertial, slope = excess(mu)
        dg = s * slope + delta
        ok = np.isfinite(g) & np.isfinite(dg) & (dg > 0)
        mu = np.clip(mu - np.where(ok, g / np.where(ok, dg, 1.0), 0.0), lo, hi)
    _, inertial, slope = excess(mu)
    dg = s * slope + delta
    ok = np.isfinite(dg) & (dg > 0) & (mu < mu_2)
    d_rate = np.where(ok, 1.0 / np.where(ok, dg, 1.0), 0.0)
    d_scale = np.where(ok & np.isfinite(inertial), -np.where(ok, inertial, 0.0) * d_rate, 0.0)
    return mu, d_rate, d_scale


class _FrozenCorrection:
    """What a law with a frozen fluidity correction takes from the local law it wraps
    (``self.law``): the grains, the bulk density, the regularization and the yield stress."""

    @property
    def bulk_density(self) -> float:
        return self.law.bulk_density

    @property
    def grain_diameter(self) -> float:
        return self.law.grain_diameter

    @property
    def particle_density(self) -> float:
        return self.law.particle_density

    @property
    def I_0(self) -> float:
        return self.law.I_0

    def default_regularization(self, gravity=STANDARD_GRAVITY):
        return self.law.default_regularization(gravity)

    def yield_stress(self, pressure):
        return self.law.yield_stress(pressure)

    def parameters(self):
        return {**self.law.parameters(), "nonlocal_correction": "frozen fluidity correction field"}


@dataclass(frozen=True, eq=False)
class NonlocalMuI(_FrozenCorrection):
    """The mu(I) law with a frozen nonlocal fluidity correction (a :class:`Material`).

    law : :class:`MuI`                the local law (constants, grains, bulk density)
    correction : (ne, nq) array | None [1/s]  ``delta`` (``g - P g_loc``) at the cell quadrature points
        of the flow basis (None: 0, the local law)
    kink_width : float >= 0           the smoothed yield kink of :class:`Nonlocal` (0: exact; with
        it and no correction the law is the smoothed local law, not ``MuI``)

    ``viscosity`` gives ``eta = mu p+ / gamma_r`` with ``mu`` from :func:`friction_of_rate`,
    bounded by the regularization, with its derivatives (Newton). It is defined only at the
    points the correction was given at: other shapes (e.g. facet quadrature points) raise.
    """

    law: MuI
    correction: np.ndarray | None = None
    kink_width: float = 0.0

    def __post_init__(self):
        if not isinstance(self.law, MuI):
            raise ValueError(f"law = {self.law!r} must be a hopperfem.material.MuI (the nonlocal "
                             "model inverts the mu(I) law)")
        if self.correction is not None:
            c = np.asarray(self.correction, dtype=float)
            if not np.all(np.isfinite(c)):
                raise ValueError("correction must be finite")
            object.__setattr__(self, "correction", c)

    def _correction(self, shape):
        if self.correction is None:
            return np.zeros(shape)
        if self.correction.shape != tuple(shape):
            raise ValueError(f"NonlocalMuI: the correction is given at points of shape "
                             f"{self.correction.shape}, the viscosity was asked at shape {tuple(shape)}: "
                             "the nonlocal law is defined at the cell quadrature points of the "
                             "flow basis only")
        return self.correction

    def viscosity(self, gamma_sq, pressure, reg: Regularization) -> Viscosity:
        law = self.law
        rate = np.sqrt(np.asarray(gamma_sq, dtype=float) + reg.epsilon**2)
        pressure = np.asarray(pressure, dtype=float)
        p_plus = np.maximum(pressure, 0.0)
        scale = np.sqrt(p_plus / law.particle_density) / law.grain_diameter
        mu, d_rate, d_scale = friction_of_rate(rate, scale, self._correction(rate.shape),
                                               law.mu_s, law.mu_2, law.I_0, self.kink_width)
        eta = mu * p_plus / rate
        d_g = p_plus * (d_rate / rate - mu / rate**2) / (2.0 * rate)
        d_p = np.where(pressure > 0, (mu + 0.5 * d_scale * scale) / rate, 0.0)
        return bound_viscosity(Viscosity(eta, d_g, d_p), reg)

    def correction_derivative(self, gamma_sq, pressure, reg: Regularization) -> np.ndarray:
        """``d eta / d delta`` [Pa s^2] of :meth:`viscosity` (bounds included): the friction's
        ``d mu / d delta = -mu d mu / d rate`` (both from ``rate = s I_loc(mu) + delta mu``)."""
        law = self.law
        rate = np.sqrt(np.asarray(gamma_sq, dtype=float) + reg.epsilon**2)
        p_plus = np.maximum(np.asarray(pressure, dtype=float), 0.0)
        scale = np.sqrt(p_plus / law.particle_density) / law.grain_diameter
        mu, d_rate, _ = friction_of_rate(rate, scale, self._correction(rate.shape),
                                         law.mu_s, law.mu_2, law.I_0, self.kink_width)
        d_eta = -p_plus * mu * d_rate / rate
        return bound_viscosity(Viscosity(mu * p_plus / rate, d_eta, 0.0 * d_eta), reg).d_gamma_sq


@dataclass(frozen=True, eq=False)
class NonlocalMuPhiI(_FrozenCorrection):
    """The dilatant mu(I)-Phi(I) law with a frozen nonlocal fluidity correction (a dilatant
    :class:`Material`).

    law : :class:`hopperfem.material.MuPhiI`   the local dilatant law
    correction : (ne, nq) array | None [1/s]   ``delta`` at the cell quadrature points (None: 0)

    The friction is that of :class:`NonlocalMuI` on the law's :attr:`~MuPhiI.mu_law` at the
    law's confinement ``p_eff`` (:meth:`MuPhiI.confinement`), the pressure every part of
    :class:`MuPhiI` sees; the density ``rho_s Phi(I)``, the bulk viscosity and the yield stress
    are the law's own: ``I`` is the kinematic inertial number of the rate and ``p_eff``, so the
    fluidity changes the density only through the flow it makes. With ``correction = None`` this
    is :class:`MuPhiI` exactly.
    """

    law: MuPhiI
    correction: np.ndarray | None = None
    kink_width: float = 0.0

    def __post_init__(self):
        if not isinstance(self.law, MuPhiI):
            raise ValueError(f"law = {self.law!r} must be a hopperfem.material.MuPhiI")
        object.__setattr__(self, "_friction", NonlocalMuI(self.law.mu_law, self.correction, self.kink_width))

    @property
    def phi_max(self) -> float:
        return self.law.phi_max

    @property
    def phi_floor(self) -> float:
        return self.law.phi_floor

    def confinement(self, pressure):
        return self.law.confinement(pressure)

    def viscosity(self, gamma_sq, pressure, reg: Regularization) -> Viscosity:
        p_eff, dp_eff = self.law.confinement(pressure)
        visc = self._friction.viscosity(gamma_sq, p_eff, reg)
        return Viscosity(visc.eta, visc.d_gamma_sq, visc.d_pressure * dp_eff)

    def correction_derivative(self, gamma_sq, pressure, reg: Regularization) -> np.ndarray:
        """``d eta / d delta`` of :meth:`viscosity` (:meth:`NonlocalMuI.correction_derivative`
        at the confinement)."""
        return self._friction.correction_derivative(gamma_sq, self.law.confinement(pressure)[0], reg)

    def bulk_viscosity(self, gamma_sq, pressure, reg: Regularization) -> Viscosity:
        return self.law.bulk_viscosity(gamma_sq, pressure, reg)

    def density(self, gamma_sq, pressure, reg: Regularization):
        return self.law.density(gamma_sq, pressure, reg)

    def dilatancy_path(self, fraction: float) -> "NonlocalMuPhiI":
        """The law's :meth:`MuPhiI.dilatancy_path` with the same correction."""
        return NonlocalMuPhiI(self.law.dilatancy_path(fraction), self.correction, self.kink_width)


def frozen_correction_law(law, correction=None, kink_width: float = 0.0):
    """The law with a frozen fluidity correction: :class:`NonlocalMuI` for a :class:`MuI`,
    :class:`NonlocalMuPhiI` for a :class:`hopperfem.material.MuPhiI`; ValueError otherwise."""
    if isinstance(law, MuPhiI):
        return NonlocalMuPhiI(law, correction, kink_width)
    if isinstance(law, MuI):
        return NonlocalMuI(law, correction, kink_width)
    raise ValueError(f"law = {law!r} must be a hopperfem.material.MuI or MuPhiI (the nonlocal model "
                     "inverts the mu(I) law)")


# ---------------------------------------------------------------------- the fluidity problem


class FluidityProblem:
    """The linear fluidity problem on a mesh: scalar P2 (``order=2``) or P1, Neumann everywhere.

    ``solve(g_loc, inverse_xi_sq)`` takes quadrature-point arrays (ne, nq) of the basis (the same
    points as a vector-P2 flow basis with the same ``intorder``) and returns the DOFs of ``g``.
    """

    def __init__(self, mesh, axisymmetric: bool, intorder: int = 4, order: int = 2):
        _require(order in (1, 2), "order", order, "1 or 2")
        self.axisymmetric = bool(axisymmetric)
        element = ElementTriP2() if order == 2 else ElementTriP1()
        self.basis = Basis(mesh, element, intorder=intorder)
        axi = self.axisymmetric

        @BilinearForm
        def stiffness(u, v, w):
            return (u.grad[0] * v.grad[0] + u.grad[1] * v.grad[1]) * kinematics.weight(w.x, axi)

        @BilinearForm
        def reaction(u, v, w):
            return w["c"] * u * v * kinematics.weight(w.x, axi)

        @LinearForm
        def source(v, w):
            return w["f"] * v * kinematics.weight(w.x, axi)

        self._reaction, self._source = reaction, source
        self.stiffness = asm(stiffness, self.basis)
        self.mass = asm(reaction, self.basis, c=np.ones(self.basis.dx.shape))

    @property
    def quadrature_shape(self) -> tuple[int, int]:
        return tuple(self.basis.dx.shape)

    def solve(self, g_loc, inverse_xi_sq) -> np.ndarray:
        """DOFs of ``g`` [1/s] for ``g_loc`` [1/s] and ``1 / xi^2`` [1/m^2] (> 0) at quadrature points."""
        c = np.asarray(inverse_xi_sq, dtype=float)
        f = np.asarray(g_loc, dtype=float)
        if c.shape != self.quadrature_shape or f.shape != self.quadrature_shape:
            raise ValueError(f"g_loc {f.shape} and inverse_xi_sq {c.shape} must have the quadrature "
                             f"shape {self.quadrature_shape}")
        if not (np.all(np.isfinite(c)) and np.all(c > 0) and np.all(np.isfinite(f))):
            raise ValueError("inverse_xi_sq must be finite and > 0, g_loc finite")
        matrix = self.stiffness + asm(self._reaction, self.basis, c=c)
        rhs = asm(self._source, self.basis, f=c * f)
        return spla.spsolve(matrix.tocsc(), rhs)

    def solve_with_projection(self, g_loc, inverse_xi_sq) -> tuple[np.ndarray, np.ndarray]:
        """``(g, q)``: the DOFs of :meth:`solve` and of ``q``, the projection of ``g_loc`` weighted
        by ``1 / xi^2`` (``∫ q v / xi^2 w = ∫ g_loc v / xi^2 w``): ``g -> q`` as ``xi -> 0``."""
        c = np.asarray(inverse_xi_sq, dtype=float)
        g = self.solve(g_loc, c)
        reaction = asm(self._reaction, self.basis, c=c)
        rhs = asm(self._source, self.basis, f=c * np.asarray(g_loc, dtype=float))
        return g, spla.spsolve(reaction.tocsc(), rhs)

    def interpolate(self, dofs) -> np.ndarray:
        """Values (ne, nq) of a field at the quadrature points."""
        return np.asarray(self.basis.interpolate(dofs))

    def norm(self, dofs) -> float:
        """Weighted L2 norm ``sqrt(∫ g^2 w dx)``."""
        return float(np.sqrt(max(dofs @ (self.mass @ dofs), 0.0)))


# ---------------------------------------------------------------------- the coupled solve


@dataclass(frozen=True)
class FluidityOptions:
    """Options of the staggered scheme of :func:`solve_nonlocal`.

    relaxation : float in (0, 1]   under-relaxation of the correction ``delta``
    anderson_depth : int >= 0      previous iterates kept by the Anderson mixing of ``delta``
                                   (0: plain under-relaxation)
    rtol : float in (0, 1)         stop when the coupled residual is ``<= rtol R_ref``
                                   (:func:`solve_nonlocal`) and
    change_rtol : float in (0, 1)  the relative change of ``g`` is ``<= change_rtol``
    max_iterations : int >= 1      outer iterations before :class:`SolveDivergedError`
    step_halvings : int >= 0       step control: a momentum solve that fails is retried with the
                                   correction update halved (from the last accepted correction,
                                   the mixing history cleared), up to this many times in one
                                   outer iteration; the next iteration starts from its whole
                                   update again
    momentum_ptc_iterations : int >= 0  pseudo-time steps a momentum solve of an outer iteration
                                   may take (after its Newton from the previous state fails)
                                   before it counts as failed (the first, local solve keeps the
                                   solver options' own limit)
    order : 1 | 2                  polynomial order of the fluidity field
    scheme : "staggered" | "newton"  the outer iteration above, or Newton on momentum and
                                   fluidity together (:mod:`hopperfem.fluidity_newton`; the same
                                   discrete equations, ``rtol`` for the fluidity residuals, the
                                   flow's own ``rtol`` for the momentum, ``change_rtol`` for the
                                   Newton update of ``g``, at most ``max_iterations`` steps)
    progress : bool                one line per outer iteration
    """

    relaxation: float = 0.5
    anderson_depth: int = 5
    rtol: float = 1e-4
    change_rtol: float = 1e-4
    max_iterations: int = 100
    step_halvings: int = 4
    momentum_ptc_iterations: int = 30
    order: int = 2
    scheme: str = "staggered"
    progress: bool = False

    def __post_init__(self):
        _require(_finite_number(self.relaxation) and 0 < self.relaxation <= 1, "relaxation",
                 self.relaxation, "(0, 1]")
        _require(_finite_number(self.rtol) and 0 < self.rtol < 1, "rtol", self.rtol, "(0, 1)")
        _require(_finite_number(self.change_rtol) and 0 < self.change_rtol < 1, "change_rtol",
                 self.change_rtol, "(0, 1)")
        _require(isinstance(self.anderson_depth, int) and self.anderson_depth >= 0,
                 "anderson_depth", self.anderson_depth, "an integer >= 0")
        _require(isinstance(self.max_iterations, int) and self.max_iterations >= 1,
                 "max_iterations", self.max_iterations, "an integer >= 1")
        _require(isinstance(self.step_halvings, int) and self.step_halvings >= 0,
                 "step_halvings", self.step_halvings, "an integer >= 0")
        _require(isinstance(self.momentum_ptc_iterations, int) and self.momentum_ptc_iterations >= 0,
                 "momentum_ptc_iterations", self.momentum_ptc_iterations, "an integer >= 0")
        _require(self.order in (1, 2), "order", self.order, "1 or 2")
        _require(self.scheme in SCHEMES, "scheme", self.scheme, " or ".join(repr(k) for k in SCHEMES))


SCHEMES = ("staggered", "newton")
"""The coupled solves of :func:`solve_nonlocal` (:class:`FluidityOptions` ``scheme``)."""


class AndersonMixing:
    """Anderson mixing (type II) of a fixed-point iteration ``y <- G(y)`` on arrays.

    ``update(y, f)`` with the residual ``f = G(y) - y`` returns the next iterate
    ``y + relaxation f - (dY + relaxation dF) c``, ``c`` the least-squares coefficients minimizing
    ``|weight (f - dF c)|`` over the last ``depth`` differences ``dY``, ``dF`` of iterates and
    residuals (plain relaxation ``y + relaxation f`` while no history is kept, or ``depth = 0``).
    A residual larger (weighted norm) than the previous one clears the history (restart).
    """

    def __init__(self, depth: int, relaxation: float, weight):
        self.depth, self.relaxation, self.weight = depth, relaxation, np.asarray(weight, dtype=float)
        self.restart()

    def restart(self) -> None:
        """Forget the history: the next update is plain relaxation."""
        self._dy, self._df, self._y, self._f, self._norm = [], [], None, None, None

    def update(self, y, f):
        y, f = np.asarray(y, dtype=float), np.asarray(f, dtype=float)
        norm = float(np.linalg.norm(f * self.weight))
        if self._norm is not None and norm > self._norm:  # no progress: restart from y
            self._dy, self._df, self._y = [], [], None
        self._norm = norm
        if self.depth > 0 and self._y is not None:
            self._dy.append((y - self._y).ravel())
            self._df.append(((f - self._f) * self.weight).ravel())
            del self._dy[:-self.depth], self._df[:-self.depth]
        self._y, self._f = y, f
        step = y + self.relaxation * f
        if not self._dy:
            return step
        dF = np.column_stack(self._df)
        coefficients = np.linalg.lstsq(dF, (f * self.weight).ravel(), rcond=1e-10)[0]
        dY = np.column_stack(self._dy)
        correction = (dY @ coefficients + self.relaxation * (dF @ coefficients)
                      / np.where(self.weight.ravel() > 0, self.weight.ravel(), 1.0))
        return step - correction.reshape(y.shape)


@dataclass
class NonlocalResult:
    """The steady flow with the nonlocal fluidity.

    flow : :class:`hopperfem.flow.SteadyResult` of the last momentum solve (its material is the
        :class:`NonlocalMuI` with the final correction)
    fluidity_basis : scalar basis of ``fluidity``; fluidity : DOFs of ``g`` [1/s]
    friction, pressure, local_fluidity, cooperativity_length : (ne, nq) arrays at the quadrature
        points of the last iteration (``mu = tau_bar / p``, ``p`` [Pa], ``g_loc`` [1/s], ``xi`` [m])
    history : outer iterations (:class:`IterationRecord`, stage ``"fluidity"``, ``residual`` the
        coupled residual, see :func:`solve_nonlocal`); flow_iterations : momentum iterations of
        each outer iteration; fluidity_changes : ``|g_k - g_{k-1}| / |g_k|`` (weighted L2) per
        outer iteration (``inf`` for the first); step_halvings : the outer iteration of each
        halving of the step control (:class:`FluidityOptions`)
    """

    flow: object
    nonlocal_model: Nonlocal
    fluidity_basis: Basis | None
    fluidity: np.ndarray | None
    friction: np.ndarray
    pressure: np.ndarray
    local_fluidity: np.ndarray
    cooperativity_length: np.ndarray | None
    history: list = field(default_factory=list)
    flow_iterations: list = field(default_factory=list)
    converged: bool = True
    fluidity_changes: list = field(default_factory=list)
    step_halvings: list = field(default_factory=list)

    @property
    def discharge_rate(self):
        return self.flow.discharge_rate

    def fluidity_at_quadrature(self) -> np.ndarray:
        """``g`` (ne, nq) [1/s] (``g_loc`` when ``A = 0``)."""
        if self.fluidity is None:
            return self.local_fluidity
        return np.asarray(self.fluidity_basis.interpolate(self.fluidity))

    def vertex_fields(self) -> dict:
        """``fluidity`` (g), ``local_fluidity`` (g_loc) [1/s] and, when ``A > 0``,
        ``cooperativity_length`` (xi) [m] at the mesh vertices, for
        ``post.export_fields(result.flow, path, extra=...)``. ``g`` is its own nodal value there;
        the quadrature fields are P1 L2 projections, clipped at 0 (the projection undershoots)."""
        project = self.flow.pressure_basis.project
        out = {"local_fluidity": np.maximum(project(np.where(
            np.isfinite(self.local_fluidity), self.local_fluidity, 0.0)), 0.0)}
        if self.fluidity is None:
            out["fluidity"] = out["local_fluidity"].copy()
        else:
            out["fluidity"] = np.asarray(self.fluidity)[self.fluidity_basis.nodal_dofs[0]]
        if self.cooperativity_length is not None:
            out["cooperativity_length"] = np.maximum(project(self.cooperativity_length), 0.0)
        return out

    def plot(self, path, title: str | None = None) -> Path:
        """The fluidity g (log scale) and the cooperativity length xi at the vertices."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.colors import LogNorm
        from matplotlib.tri import Triangulation

        from hopperfem import post

        fields = self.vertex_fields()
        mesh = self.flow.mesh
        tri = Triangulation(mesh.p[0], mesh.p[1], mesh.t.T)
        g = fields["fluidity"]
        g_max = max(float(np.max(g)), 1e-300)
        panels = [("fluidity g [1/s]", np.maximum(g, g_max * 1e-8),
                   LogNorm(vmin=g_max * 1e-8, vmax=g_max))]
        if "cooperativity_length" in fields:
            panels.append(("cooperativity length xi [m]", fields["cooperativity_length"], None))
        fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 5),
                                 constrained_layout=True, squeeze=False)
        for ax, (label, values, norm) in zip(axes[0], panels):
            image = ax.tripcolor(tri, values, shading="gouraud", cmap="plasma", norm=norm)
            fig.colorbar(image, ax=ax, label=label)
            post.label_mesh_axes(ax, self.flow.axisymmetric)
        return post.save_figure(fig, path, title)

    def parameters(self) -> dict:
        return {**self.flow.parameters, "nonlocal": dataclasses.asdict(self.nonlocal_model),
                "nonlocal_iterations": len(self.history)}


def stress_ratio(problem, material, x, reg) -> tuple[np.ndarray, np.ndarray]:
    """``(mu, p)`` at the quadrature points of ``problem`` (a :class:`hopperfem.flow.FlowProblem`)
    for the DOFs ``x``: ``mu = (eta - eta_min) |gamma_dot| / p``, the stress ratio of the granular
    part of the stress, without the Newtonian stress ``eta_min |gamma_dot|`` of the viscosity
    floor (``inf`` where ``p <= 0``). With the floor's stress, ``mu`` exceeds ``mu_2`` where
    ``p -> 0`` (6 % of the quadrature points of the local wedge30 solution) and ``g_loc`` of the
    capped ratio is up to 25 times the fluidity ``|gamma_dot| / mu`` of the flow there.

    ``|gamma_dot|`` is the rate the law sees (:meth:`FlowProblem.shear_rate_squared`: the
    deviatoric rate for a dilatant law), ``p`` the law's confinement where it has one
    (:meth:`hopperfem.material.MuPhiI.confinement`, ``p_eff > 0``), else the pressure."""
    f = problem.fields(x)
    gamma_sq = problem.shear_rate_squared(f)
    eta = material.viscosity(gamma_sq, f[3], reg).eta
    pressure = confinement_of(material, f[3])[0]
    return ratio_of_stress(eta, gamma_sq, pressure, reg), pressure


def confinement_of(material, pressure) -> tuple[np.ndarray, np.ndarray]:
    """``(p, d p / d p_raw)``: the law's confinement (:meth:`hopperfem.material.MuPhiI.confinement`)
    where it has one, else the pressure itself (derivative 1)."""
    if hasattr(material, "confinement"):
        return material.confinement(pressure)
    pressure = np.asarray(pressure, dtype=float)
    return pressure, np.ones_like(pressure)


def ratio_of_stress(eta, gamma_sq, pressure, reg) -> np.ndarray:
    """``mu = (eta - eta_min)+ |gamma_dot| / p`` at points (``inf`` where ``p <= 0``): the stress
    ratio of :func:`stress_ratio` from the viscosity, the rate squared and the confinement."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(pressure > 0, np.maximum(eta - reg.eta_min, 0.0) * np.sqrt(gamma_sq) / pressure,
                        np.inf)


def _fluidity_of(fluid, mu, pressure, law, model, xi_max, kink_width):
    """``(g_loc, xi, g, P g_loc)`` of the state's ``mu`` and ``p``: the local fluidity, the
    cooperativity length and the fluidity problem's solution with the projection
    (:meth:`FluidityProblem.solve_with_projection`)."""
    g_loc = local_fluidity(mu, pressure, law, kink_width)
    xi = cooperativity_length(capped_friction(mu, law), law.mu_s, law.grain_diameter, model.A, xi_max)
    g, projected = fluid.solve_with_projection(g_loc, 1.0 / xi**2)
    return g_loc, xi, g, projected


def solve_nonlocal(mesh, law, model: Nonlocal, boundary_conditions, options=None,
                   fluidity_options: FluidityOptions = FluidityOptions(), linear_solver=None,
                   *, geometry=None, local_result=None) -> NonlocalResult:
    """Steady flow with the nonlocal fluidity model (the staggered scheme of the module docstring).

    mesh, boundary_conditions, options (:class:`hopperfem.flow.SolverOptions`), linear_solver,
    geometry : as :func:`hopperfem.flow.solve_steady`; law : the local law, :class:`MuI` or the
    dilatant :class:`hopperfem.material.MuPhiI` (:func:`frozen_correction_law`);
    model : :class:`Nonlocal`; fluidity_options : :class:`FluidityOptions`;
    local_result : optional :class:`hopperfem.flow.SteadyResult` of the local law on the same
    mesh, conditions and options (e.g. shared by a sweep over A): used as the first iterate
    instead of solving it again.

    Raises ValueError for bad input, :class:`SolveDivergedError` when the momentum solve or the
    outer iteration fails (with the outer history; a momentum failure keeps its own history in
    ``__cause__``).
    """
    from hopperfem.flow import FlowProblem, SolverOptions, solve_steady
    from hopperfem.nonlinear import regularization_of

    options = options if options is not None else SolverOptions()
    if not isinstance(model, Nonlocal):
        raise ValueError(f"model = {model!r} must be a hopperfem.fluidity.Nonlocal")
    if not isinstance(fluidity_options, FluidityOptions):
        raise ValueError(f"fluidity_options = {fluidity_options!r} must be a FluidityOptions")
    fo = fluidity_options
    kink = model.kink_width if model.A > 0 else 0.0  # A = 0: the local law exactly
    local = frozen_correction_law(law, None, kink)
    if local_result is None:
        flow = solve_steady(mesh, local, boundary_conditions, options, linear_solver, geometry=geometry)
    else:
        flow = local_result
        if flow.mesh is not mesh or flow.velocity.size != 2 * Basis(mesh, ElementTriP2()).N:
            raise ValueError("local_result must be a SteadyResult on the same mesh object")
        if kink > 0:  # the smoothed local law, from the local law's state
            flow = solve_steady(mesh, local, boundary_conditions, options, linear_solver,
                                initial=(flow.velocity, flow.pressure), geometry=geometry)
    reg = regularization_of(local, options)
    evaluation = FlowProblem(mesh, law, boundary_conditions, options)
    x = np.concatenate([flow.velocity, flow.pressure])
    mu, pressure = stress_ratio(evaluation, local, x, reg)
    flow_iterations = [len(flow.history)]
    if model.A == 0:
        return NonlocalResult(flow, model, None, None, mu, pressure, local_fluidity(mu, pressure, law),
                              None, [], flow_iterations, True)

    fluid = FluidityProblem(mesh, options.axisymmetric, options.intorder, fo.order)
    if fluid.quadrature_shape != evaluation.assembler.dx.shape:
        raise RuntimeError("internal error: fluidity and flow quadrature points differ")
    xi_max = model.length_cap(law.grain_diameter)
    inertia = 1.0 if options.inertia else 0.0
    reduce = evaluation.constraints.transform.T.tocsr()
    evaluation.material = local
    r_ref = float(np.linalg.norm(reduce @ evaluation.residual(evaluation.constraints.lift, reg, inertia))) or 1.0
    if fo.scheme == "newton":
        return _solve_newton(mesh, law, model, boundary_conditions, options, fo, linear_solver, geometry,
                             evaluation, fluid, reg, inertia, r_ref, x, mu, pressure, flow_iterations, xi_max)
    correction = np.zeros(fluid.quadrature_shape)
    weight = np.sqrt(fluid.basis.dx * kinematics.weight(evaluation.x_quad, options.axisymmetric))
    mixer = AndersonMixing(fo.anderson_depth, fo.relaxation, weight)
    g_previous = None
    changes, halvings = [], []
    inner = dataclasses.replace(options, max_ptc_iterations=min(options.max_ptc_iterations,
                                                                fo.momentum_ptc_iterations))
    history: list[IterationRecord] = []
    for iteration in range(1, fo.max_iterations + 1):
        g_loc, xi, g, projected = _fluidity_of(fluid, mu, pressure, law, model, xi_max, kink)
        target = fluid.interpolate(g - projected)  # the nonlocal correction g - P g_loc
        if not np.all(np.isfinite(g)):
            raise SolveDivergedError(f"nonlocal fluidity: non-finite fluidity at outer iteration "
                                     f"{iteration}", history, (iteration, reg.epsilon, 1.0))
        norm = fluid.norm(g) or 1.0
        change = math.inf if g_previous is None else fluid.norm(g - g_previous) / norm
        changes.append(change)
        evaluation.material = frozen_correction_law(law, target, kink)
        residual = float(np.linalg.norm(reduce @ evaluation.residual(x, reg, inertia)))
        history.append(IterationRecord(iteration, reg.epsilon, inertia, "fluidity", iteration, residual,
                                       residual / r_ref, math.inf, fo.relaxation, 0.0, 0.0))
        if fo.progress:
            print(f"[fluidity] it {iteration:3d} |R|/R_ref = {residual / r_ref:.3e} |dg|/|g| = {change:.3e} "
                  f"flow iterations {flow_iterations[-1]}", flush=True)
        if residual <= fo.rtol * r_ref and change <= fo.change_rtol:
            return NonlocalResult(flow, model, fluid.basis, g, mu, pressure, g_loc, xi, history,
                                  flow_iterations, True, changes, halvings)
        g_previous = g
        accepted = correction
        correction = mixer.update(correction, target - correction)
        failures = 0  # the step control: the update tried is 0.5**failures of the mixed one
        while True:
            material = frozen_correction_law(law, correction, kink)
            try:
                flow = solve_steady(mesh, material, boundary_conditions, inner, linear_solver,
                                    initial=(flow.velocity, flow.pressure), geometry=geometry)
                break
            except SolveDivergedError as exc:
                failures += 1
                if failures > fo.step_halvings:
                    raise SolveDivergedError(
                        f"nonlocal fluidity: the momentum solve of outer iteration {iteration} failed "
                        f"at a step of {0.5**(failures - 1):g} of the correction update ({str(exc).splitlines()[0]}); "
                        "what to try: a larger momentum_ptc_iterations, a smaller relaxation, "
                        "anderson_depth = 0, a larger xi_max or a smaller A", history,
                        (iteration, reg.epsilon, 1.0), exc.state) from exc
                # step control: half the update, from the last accepted correction, no mixing
                correction = accepted + 0.5 * (correction - accepted)
                mixer.restart()
                halvings.append(iteration)
                if fo.progress:
                    print(f"[fluidity] it {iteration:3d} momentum solve failed: the correction update "
                          f"halved to a step of {0.5**failures:g}", flush=True)
        flow_iterations.append(len(flow.history))
        x = np.concatenate([flow.velocity, flow.pressure])
        mu, pressure = stress_ratio(evaluation, material, x, reg)
    raise SolveDivergedError(f"nonlocal fluidity: the coupled residual did not reach rtol {fo.rtol:g} "
                             f"in {fo.max_iterations} outer iterations", history,
                             (fo.max_iterations, reg.epsilon, 1.0), x)


def _solve_newton(mesh, law, model, boundary_conditions, options, fo, linear_solver, geometry,
                  evaluation, fluid, reg, inertia, r_ref, x, mu, pressure, flow_iterations, xi_max):
    """:func:`solve_nonlocal` with ``scheme = "newton"`` from the local state ``x``."""
    from hopperfem.flow import solve_steady
    from hopperfem.fluidity_newton import CoupledFluidity, solve_monolithic
    from hopperfem.linalg import default_linear_solver
    from hopperfem.nonlinear import ContinuationDriver

    solver = linear_solver or default_linear_solver()
    driver = ContinuationDriver(evaluation, solver, options)
    coupled = CoupledFluidity(driver, fluid, law, model.A, xi_max, reg, inertia, model.kink_width)
    _, _, g, projected = _fluidity_of(fluid, mu, pressure, law, model, xi_max, model.kink_width)
    z0 = np.concatenate([driver.TT @ (x - evaluation.constraints.lift), g, g - projected])
    history: list[IterationRecord] = []
    z, loc, history = solve_monolithic(coupled, z0, solver, fo.rtol, fo.change_rtol, fo.max_iterations,
                                       r_ref, fo.progress, history, momentum_rtol=options.rtol)
    y, g, h = coupled.split(z)
    u, p = evaluation.split(driver.full(y))
    material = loc["material"]
    flow = solve_steady(mesh, material, boundary_conditions, options, solver, initial=(u, p),
                        geometry=geometry)
    flow_iterations.append(len(flow.history))
    xi = cooperativity_length(capped_friction(loc["mu"], law), law.mu_s, law.grain_diameter, model.A, xi_max)
    return NonlocalResult(flow, model, fluid.basis, g, loc["mu"], loc["pressure"], loc["g_loc"], xi, history,
                          flow_iterations, True, [], [])


# ---------------------------------------------------------------------- case files


_MODEL_KEYS = ("A", "xi_max", "kink_width")
_OPTION_KEYS = tuple(f.name for f in dataclasses.fields(FluidityOptions) if f.name != "progress")


def nonlocal_from_dict(spec) -> tuple[Nonlocal, FluidityOptions]:
    """``(Nonlocal, FluidityOptions)`` from a case file's ``nonlocal = {A = ..., xi_max = ...}``
    table (inside ``[material]``); the optional keys ``relaxation``, ``rtol``, ``max_iterations``,
    ``order`` set the staggered scheme. ``A`` is required; unknown keys raise ``ValueError``."""
    if not isinstance(spec, dict):
        raise ValueError(f"[material] nonlocal = {spec!r} must be a table, e.g. {{A = 0.5}}")
    unknown = sorted(set(spec) - set(_MODEL_KEYS) - set(_OPTION_KEYS))
    if unknown:
        raise ValueError(f"[material] nonlocal: unknown key(s) {unknown}; allowed: "
                         f"{list(_MODEL_KEYS) + list(_OPTION_KEYS)}")
    if "A" not in spec:
        raise ValueError("[material] nonlocal: missing key 'A' (the nonlocal amplitude, >= 0)")
    try:
        model = Nonlocal(**{k: spec[k] for k in _MODEL_KEYS if k in spec})
        options = FluidityOptions(**{k: spec[k] for k in _OPTION_KEYS if k in spec})
    except ValueError as exc:
        raise ValueError(f"[material] nonlocal: {exc}") from None
    return model, options

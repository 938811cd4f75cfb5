"""The wall contact law of the continuum solvers: Coulomb friction and penalty contact.

Coulomb friction bounds the wall shear by ``mu_w`` times the compressive normal stress. The
steady flow and the static fill use its regularized form (DESIGN.md section 3)

    t_t = -mu_w sigma_n phi(s),   phi(s) = s / sqrt(s^2 + eps^2)

with ``s`` the tangential slip (a velocity [m/s] in the steady flow, a displacement [m] in the
static fill), ``eps`` its regularization and ``sigma_n >= 0`` the wall pressure (the pressure
``p+`` in the steady flow, the penalty pressure in the static fill). The transient discharge
uses the rate-independent incremental form: an elastic (penalty) trial shear, returned to the
cone ``|tau| <= mu_w |t_n|`` (:func:`coulomb_return`), which is the ``eps -> 0`` limit of the
same law for a sliding wall.

Wall pressure by penalty (static and transient): ``t_n = kappa g`` with ``g`` the gap (the
normal displacement into the wall), bilateral, or ``kappa <g>_+`` when ``unilateral`` (the wall
pushes but does not pull).
"""

from __future__ import annotations

import numpy as np


def tangent_away_from_outlet(normal, x):
    """The unit wall tangent (2, ...) that points away from the outlet: up the wall, or outward
    (away from the axis) on a flat bottom; ``normal`` (2, ...) the outward unit normal, ``x``
    (2, ...) the wall points [m]. The wall shear and slip of the static and transient solvers
    are measured along it."""
    tangent = np.array([-normal[1], normal[0]])
    flat = np.abs(tangent[1]) < 1e-9
    away = np.where(flat, np.sign(tangent[0] * x[0]), np.sign(tangent[1]))
    return tangent * np.where(away < 0.0, -1.0, 1.0)


def slip_direction(slip, regularization):
    """``(phi, dphi/ds)`` of the regularized slip direction ``phi = s / sqrt(s^2 + eps^2)``.

    slip : array, the tangential slip ``s`` (velocity [m/s] or displacement [m]);
    regularization : ``eps`` > 0, same unit. ``phi`` lies in (-1, 1)."""
    root = np.sqrt(slip**2 + regularization**2)
    return slip / root, regularization**2 / root**3


def friction_traction(mu_w, normal_pressure, slip, regularization):
    """Wall shear on the material along the slip direction, ``-mu_w sigma_n phi(s)`` [Pa]."""
    phi, _ = slip_direction(slip, regularization)
    return -mu_w * normal_pressure * phi


def penalty_pressure(gap, stiffness, unilateral: bool, active=True):
    """``(t_n, in_contact)``: the wall pressure ``kappa g`` [Pa] (``kappa <g>_+`` when
    ``unilateral``) where ``active``, else 0; gap [m], stiffness ``kappa`` [Pa/m]."""
    active = np.broadcast_to(active, np.shape(gap))
    in_contact = ((gap >= 0.0) & active) if unilateral else active
    return np.where(in_contact, stiffness * gap, 0.0), in_contact


def coulomb_return(trial_shear, normal_pressure, mu_w):
    """``(tau, sliding, sign)``: the trial wall shear [Pa] returned to ``|tau| <= mu_w |t_n|``.

    ``sliding`` marks where the trial shear exceeded the bound (there ``tau = sign * mu_w |t_n|``);
    elsewhere the wall sticks and ``tau`` is the trial value."""
    cap = mu_w * np.abs(normal_pressure)
    sliding = np.abs(trial_shear) > cap
    sign = np.sign(trial_shear)
    return np.where(sliding, sign * cap, trial_shear), sliding, sign

"""The fields (one axis of the coarse-graining): registry, derived quantities, sign conversion.

Sign convention inside this module: stresses are **compression-positive** (σ = Σ f ⊗ b ... with
f the force on i by j and b = x_i − x_j, so a compressed packing has positive normal stresses;
kinetic stress Σ m v'v' φ is positive too), pressure p = tr σ / 3 > 0 in compression.
:func:`to_continuum_stress` is the ONE place that converts to the continuum's tension-positive σ.

Raw sums (time-averaged kernel sums, per point) become fields in :func:`derive`:

=================== ====== ========= ===========================================================
field               kind   unit      definition
=================== ====== ========= ===========================================================
density             scalar kg/m³     ρ = Σ m_i ψ_i
solid_fraction      scalar 1         Σ V_i ψ_i  (V_i particle volume)
momentum            vector kg/m²/s   j = Σ m_i v_i ψ_i
velocity            vector m/s       V = j / ρ
kinetic_stress      tensor Pa        Σ m_i v_i v_i ψ_i − ρ V V  (= Σ m_i (v_i − V)(v_i − V) ψ_i)
contact_stress      tensor Pa        Σ_contacts f ⊗ b ∫₀¹ ψ(x_i − s b) ds  (particle–particle)
wall_contact_stress tensor Pa        Σ_wall f_k ⊗ (x_i − c_k) ∫₀¹ ψ(x_i − s (x_i − c_k)) ds
stress              tensor Pa        kinetic + contact + wall_contact (compression-positive)
wall_traction       vector N/m³      t_w = Σ_wall f_k ψ(c_k): force density of the walls on grains
granular_temperature scalar m²/s²    tr(kinetic_stress) / (3 ρ)
velocity_gradient   tensor 1/s       L_ab = ∂V_a/∂x_b (central differences of the CG field, below)
strain_rate         tensor 1/s       D = (L + Lᵀ)/2
shear_rate          scalar 1/s       |γ̇| = √(2 D:D)   (DESIGN §3)
pressure            scalar Pa        p = tr σ / 3
shear_stress        scalar Pa        τ̄ = √(½ s:s), s = σ − p I
friction            scalar 1         μ = τ̄ / p   (NaN where p ≤ 0)
inertial_number     scalar 1         I = |γ̇| d / √(p / ρ_s), d mean diameter, ρ_s material density
                                     (`hopperfem.material.inertial_number`; NaN where p ≤ 0)
=================== ====== ========= ===========================================================

With the momentum balance (steady, compression-positive): −∇·σ + ρ g + t_w = 0 (+ ρ V·∇V).

Velocity gradient: the exact gradient of the coarse-grained field V = j/ρ,
∇V = (∇j − V ⊗ ∇ρ)/ρ, with ∇ρ = Σ m ∇ψ and ∇j = Σ m v ⊗ ∇ψ from analytic kernel gradients
(cartesian: ∇φ; plane: tabulated dψ/dρ²; axisymmetric: Gauss–Legendre θ-integrals of ∇φ), one
extra pass at the points themselves, for any set of points. The Heaviside kernel's gradient is
a surface delta, so for it V is evaluated at displaced points X ± w e_b and differenced
centrally (displaced points across the axis use V_r(−r) = −V_r(r)). For the axisymmetric system
the cylindrical terms are included: L_rθ = −V_θ/r, L_θθ = V_r/r (their r → 0 limits on the axis).
"""

from __future__ import annotations

import numpy as np

from hopperfem.material import inertial_number as law_inertial_number

SCALAR, VECTOR, TENSOR = "scalar", "vector", "tensor"

FIELDS: dict[str, str] = {
    "density": SCALAR,
    "solid_fraction": SCALAR,
    "momentum": VECTOR,
    "velocity": VECTOR,
    "kinetic_stress": TENSOR,
    "contact_stress": TENSOR,
    "wall_contact_stress": TENSOR,
    "stress": TENSOR,
    "wall_traction": VECTOR,
    "granular_temperature": SCALAR,
    "velocity_gradient": TENSOR,
    "strain_rate": TENSOR,
    "shear_rate": SCALAR,
    "pressure": SCALAR,
    "shear_stress": SCALAR,
    "friction": SCALAR,
    "inertial_number": SCALAR,
}

#: fields that need the per-contact data of the snapshots
NEEDS_CONTACTS = {"contact_stress", "wall_contact_stress", "stress", "pressure", "shear_stress",
                  "friction", "inertial_number", "wall_traction"}
#: fields that need the velocity gradient (displaced-point evaluation)
NEEDS_GRADIENT = {"velocity_gradient", "strain_rate", "shear_rate", "inertial_number"}

UNITS = {
    "density": "kg/m^3", "solid_fraction": "1", "momentum": "kg/(m^2 s)", "velocity": "m/s",
    "kinetic_stress": "Pa", "contact_stress": "Pa", "wall_contact_stress": "Pa", "stress": "Pa",
    "wall_traction": "N/m^3", "granular_temperature": "m^2/s^2", "velocity_gradient": "1/s",
    "strain_rate": "1/s", "shear_rate": "1/s", "pressure": "Pa", "shear_stress": "Pa",
    "friction": "1", "inertial_number": "1",
}


def fields_from(fields) -> tuple[str, ...]:
    """Canonicalise the requested field names (None = all); unknown names raise."""
    if fields is None:
        return tuple(FIELDS)
    if isinstance(fields, str):
        fields = (fields,)
    fields = tuple(fields)
    unknown = [f for f in fields if f not in FIELDS]
    if unknown:
        raise ValueError(f"unknown field name(s) {unknown}; allowed: {list(FIELDS)}")
    return fields


def to_continuum_stress(stress: np.ndarray) -> np.ndarray:
    """Compression-positive stress of this module → tension-positive continuum stress (σ ↦ −σ).

    The one place the sign convention changes (DESIGN §3 uses tension-positive σ, p = −tr σ/3).
    """
    return -np.asarray(stress)


def pressure(stress: np.ndarray) -> np.ndarray:
    """p = tr σ / 3 [Pa] of compression-positive stress (n, 3, 3)."""
    return np.trace(stress, axis1=-2, axis2=-1) / 3.0


def shear_stress(stress: np.ndarray) -> np.ndarray:
    """τ̄ = √(½ s:s) [Pa], s the deviator; invariant, so the sign convention does not matter."""
    p = pressure(stress)
    s = stress - p[..., None, None] * np.eye(3)
    return np.sqrt(0.5 * np.einsum("...ij,...ij->...", s, s))


def shear_rate(strain_rate: np.ndarray) -> np.ndarray:
    """|γ̇| = √(2 D:D) [1/s]."""
    return np.sqrt(2.0 * np.einsum("...ij,...ij->...", strain_rate, strain_rate))


def inertial_number(shear_rate_: np.ndarray, pressure_: np.ndarray, diameter: float,
                    material_density: float) -> np.ndarray:
    """The measured inertial number: `hopperfem.material.inertial_number` (the one definition)
    where p > 0, NaN where p ≤ 0.

    A coarse-grained point with p ≤ 0 has no grains in reach or no compressive stress, so the
    measured I is undefined there; the law's p ≤ 0 convention (I = inf where sheared) is the
    continuum closure of the μ(I) law, not a measurement, and is masked out here.
    """
    p = np.asarray(pressure_, dtype=float)
    with np.errstate(invalid="ignore"):
        value = law_inertial_number(shear_rate_, p, diameter, material_density)
    return np.where(p > 0, value, np.nan)


def _safe_divide(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b > 0, a / np.where(b > 0, b, 1.0), np.nan)


def velocity_from(mass, momentum):
    return _safe_divide(momentum, mass[:, None])


def derive(raw: dict, wanted: tuple[str, ...], gradient_info: dict | None, diameter: float,
           material_density: float) -> dict[str, np.ndarray]:
    """Fields from one set of (time-averaged) raw kernel sums.

    raw keys: mass (n,), volume (n,), momentum (n, 3), mvv (n, 3, 3), and optionally contact,
    wall_contact (n, 3, 3), wall_traction (n, 3), disp_mass (k, n), disp_momentum (k, n, 3).
    gradient_info: dict(coord=code, steps=(k,) h, dirs=..., r=(n,) radii or None) from the driver.
    """
    out: dict[str, np.ndarray] = {}
    rho = raw["mass"]
    V = velocity_from(rho, raw["momentum"])
    out["density"] = rho
    out["solid_fraction"] = raw["volume"]
    out["momentum"] = raw["momentum"]
    out["velocity"] = V
    # no particle in reach (ρ = 0): no kinetic stress (mvv = 0 there too), velocity undefined
    kin = raw["mvv"] - rho[:, None, None] * np.einsum("ni,nj->nij", np.nan_to_num(V), np.nan_to_num(V))
    out["kinetic_stress"] = kin
    out["granular_temperature"] = _safe_divide(np.trace(kin, axis1=1, axis2=2) / 3.0, rho)
    if "contact" in raw:
        out["contact_stress"] = raw["contact"]
        out["wall_contact_stress"] = raw["wall_contact"]
        out["stress"] = kin + raw["contact"] + raw["wall_contact"]
        out["pressure"] = pressure(out["stress"])
        out["shear_stress"] = shear_stress(out["stress"])
        out["friction"] = _safe_divide(out["shear_stress"], out["pressure"])
    if "wall_traction" in raw:
        out["wall_traction"] = raw["wall_traction"]
    if gradient_info is not None:
        L = velocity_gradient(raw, V, gradient_info)
        D = 0.5 * (L + np.swapaxes(L, 1, 2))
        out["velocity_gradient"] = L
        out["strain_rate"] = D
        out["shear_rate"] = shear_rate(D)
        if "pressure" in out:
            out["inertial_number"] = inertial_number(out["shear_rate"], out["pressure"], diameter,
                                                     material_density)
    return {k: out[k] for k in wanted if k in out}


def velocity_gradient(raw: dict, V: np.ndarray, info: dict) -> np.ndarray:
    """L_ab = ∂V_a/∂x_b from the displaced-point sums (see module docstring)."""
    n = V.shape[0]
    L = np.zeros((n, 3, 3))
    if info.get("analytic"):
        rho = raw["mass"]
        with np.errstate(divide="ignore", invalid="ignore"):
            L = (raw["grad_momentum"] - np.einsum("na,nb->nab", V, raw["grad_mass"])) / rho[:, None, None]
        return _cylindrical_terms(L, V, info)
    Vd = [velocity_from(raw["disp_mass"][k], raw["disp_momentum"][k])
          for k in range(raw["disp_mass"].shape[0])]
    h = info["step"]
    # pairs (plus, minus) of displaced sets, one per differentiated direction
    for (kp, km), direction in zip(info["pairs"], info["directions"]):
        Vp = Vd[kp].copy()
        Vm = Vd[km].copy()
        if info.get("mirror") is not None and direction == 0:
            flip = info["mirror"]  # minus-points that crossed the axis: V_r, V_θ change sign
            Vm[flip, 0] *= -1.0
            Vm[flip, 1] *= -1.0
        L[:, :, direction] = (Vp - Vm) / (2.0 * h)
    return _cylindrical_terms(L, V, info)


def _cylindrical_terms(L, V, info):
    h = info["step"]
    if info["coord"] == 2:  # cylindrical terms
        r = info["r"]
        on_axis = r <= 1e-9 * h
        rr = np.where(on_axis, 1.0, r)
        L[:, 0, 1] = np.where(on_axis, -L[:, 1, 0], -V[:, 1] / rr)
        L[:, 1, 1] = np.where(on_axis, L[:, 0, 0], V[:, 0] / rr)
    return L

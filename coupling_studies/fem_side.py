"""The FEM side of the DEM-vs-FEM comparison: the steady flow of one continuum model on the
comparison's mesh with the mapped parameters, read through `hopperfem.post` (vertex fields, wall
stresses, discharge).

Models (``FemOptions.model``, :data:`MODELS`):

* ``"local"``: the incompressible local μ(I) law `hopperfem.material.MuI` at the bulk density
  ``cp.bulk_density``;
* ``"dilatant"``: the μ(I)–Φ(I) law `hopperfem.material.MuPhiI` with ``cp.phi_max`` and
  ``cp.I_phi`` (Φ = φ_max/(1 + I/I_φ)); no Φ(I) in ``cp`` is an error;
* ``"nonlocal"``: the nonlocal granular fluidity of `hopperfem.fluidity` on the local law, with
  amplitude ``FemOptions.nonlocal_A`` (None: the comparison takes A from the calibration's h_stop
  fit, `coupling_studies.hopper_comparison.nonlocal_amplitude`), started from the local solution
  when one is given, with the yield kink of its ``I_loc`` smoothed over ``FemOptions.nonlocal_kink_width``
  (`hopperfem.fluidity.Nonlocal.kink_width`; the staggered scheme stalls on the calibrated hoppers
  with the exact kink, docs/fluidity.md);
* ``"nonlocal_dilatant"``: the same fluidity on the dilatant law (``"dilatant"``'s Φ(I) and
  stabilization), started from the dilatant solution when one is given.

A model whose solve fails raises (the caller records the error); nothing falls back to another
model.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import numpy as np

from hopperfem.nonlinear import SolveDivergedError


#: The continuum models of the comparison.
MODELS = ("local", "dilatant", "nonlocal", "nonlocal_dilatant")

#: The local law each nonlocal model adds the fluidity to.
NONLOCAL_BASE = {"nonlocal": "local", "nonlocal_dilatant": "dilatant"}


def is_nonlocal(model: str) -> bool:
    """Whether ``model`` solves the nonlocal fluidity (:data:`NONLOCAL_BASE`)."""
    return model in NONLOCAL_BASE


def has_dilatancy(model: str) -> bool:
    """Whether ``model``'s density is the Φ(I) of the dilatant law (itself or as its base law)."""
    return NONLOCAL_BASE.get(model, model) == "dilatant"

#: Nonlocal amplitude A when none is given and the calibration has no h_stop fit: the middle of
#: the range DESIGN.md §7 quotes for glass beads (0.4–1, Kamrin & Henann 2015).
DEFAULT_NONLOCAL_A = 0.5

#: gamma of the dilatant model's pressure-jump stabilization: without it the dilatancy path
#: stalls on the standard wedge and cone meshes (docs/flow.md).
DILATANT_STABILIZATION = 2.5

#: kink width of the nonlocal models' I_loc (`hopperfem.fluidity.Nonlocal.kink_width`): with the
#: exact kink the staggered scheme stalls on the calibrated cone30 and wedge30, with 0.01 it
#: converges (benchmarks/results/law_cost_kink).
NONLOCAL_KINK_WIDTH = 0.01


@dataclass(frozen=True)
class FemOptions:
    """The FEM side: mesh sizes [m] (None = the case's), solver continuation, the model
    (:data:`MODELS`), the nonlocal amplitude A, kink width and the tolerances of its outer iteration, and
    the pressure-jump stabilization gamma of the dilatant model's continuity equation
    (`hopperfem.stabilization`; the other models have none). ``wall_continuation``: when the
    dilatant law fails at the wall friction μ_w, solve it at the particle–wall friction μ_pw (the
    most a flat wall of the material carries) and continue in μ_w down to μ_w (`_wall_continuation`;
    needs μ_pw from the caller, `solve_fem`'s ``particle_wall_friction``)."""

    mesh_size: float | None = None
    outlet_size: float | None = None
    epsilon_steps: int = 3
    rtol: float = 1e-8
    model: str = "local"
    nonlocal_A: float | None = None
    nonlocal_rtol: float = 1e-4
    nonlocal_max_iterations: int = 100
    nonlocal_kink_width: float = NONLOCAL_KINK_WIDTH
    pressure_jump_stabilization: float = DILATANT_STABILIZATION
    wall_continuation: bool = True

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f"model = {self.model!r} is not one of {MODELS}")
        if self.nonlocal_A is not None and not (isinstance(self.nonlocal_A, (int, float))
                                                and not isinstance(self.nonlocal_A, bool) and self.nonlocal_A >= 0):
            raise ValueError(f"nonlocal_A = {self.nonlocal_A!r} is outside the allowed range [0, inf) or None "
                             "(from the calibration)")
        k = self.nonlocal_kink_width
        if not (isinstance(k, (int, float)) and not isinstance(k, bool) and 0 <= k < 0.1):
            raise ValueError(f"nonlocal_kink_width = {k!r} is outside the allowed range [0, 0.1)")

    def to_dict(self):
        return asdict(self)


@dataclass
class FemSolution:
    """One model's solve: ``flow`` (`hopperfem.flow.SteadyResult`, the last momentum solve for the
    nonlocal model), ``model``, ``material`` (the law's parameters), ``nonlocal_result``
    (`hopperfem.fluidity.NonlocalResult` or None) and ``info`` (iterations, A, ...)."""

    flow: object
    model: str
    material: dict
    nonlocal_result: object = None
    info: dict = None

    @property
    def parameters(self) -> dict:
        return dict(self.flow.parameters, model=self.model, model_info=self.info or {})


def local_law(cp):
    """`hopperfem.material.MuI` of the mapped parameters (bulk density ``cp.bulk_density``)."""
    from hopperfem.material import MuI

    return MuI(mu_s=cp.mu_I.mu_s, mu_2=cp.mu_I.mu_2, I_0=cp.mu_I.I_0, grain_diameter=cp.grain_diameter,
               particle_density=cp.particle_density, solid_fraction=cp.bulk_density / cp.particle_density)


def dilatant_law(cp):
    """`hopperfem.material.MuPhiI` of the mapped parameters (Φ = φ_max/(1 + I/I_φ)); ValueError
    when ``cp`` carries no Φ(I)."""
    from hopperfem.material import MuPhiI

    if cp.phi_max is None or cp.I_phi is None:
        raise ValueError("model = 'dilatant' needs Phi(I) (phi_max, I_phi) in the continuum parameters; "
                         "this calibration gives none")
    return MuPhiI(mu_s=cp.mu_I.mu_s, mu_2=cp.mu_I.mu_2, I_0=cp.mu_I.I_0, grain_diameter=cp.grain_diameter,
                  particle_density=cp.particle_density, phi_max=cp.phi_max, I_phi=cp.I_phi)


#: the wall-friction continuation: first step (of the span from μ_pw to μ_w), the smallest step
WALL_CONTINUATION_STEPS = (0.25, 1.0 / 64.0)


def _wall_continuation(mesh, cp, mu_pw: float, options, geometry, first_error):
    """The dilatant law at ``cp.wall_friction`` by natural continuation in the wall friction from
    ``mu_pw``: solve at μ_pw (the law's own dilatancy path), then step μ_w down towards the target,
    each step Newton from the last converged state (`solve_steady` with ``initial``); a failed
    step is halved, a converged one doubles the next, down to the smallest step
    (`WALL_CONTINUATION_STEPS`, fractions of μ_pw − μ_w). Returns ``(flow, steps)``, ``steps`` a
    list of {"wall_friction", "converged"}; raises `SolveDivergedError` naming the first error,
    the last converged μ_w and the step that failed."""
    from hopperfem.flow import hopper_conditions, solve_steady

    target, span = float(cp.wall_friction), float(mu_pw) - float(cp.wall_friction)
    first, smallest = WALL_CONTINUATION_STEPS
    steps = []
    why = str(first_error).splitlines()[0]

    def solve(mu, initial):
        law = dilatant_law(dataclasses.replace(cp, wall_friction=mu))
        bcs = hopper_conditions(mu, axisymmetric=geometry.axisymmetric)
        return solve_steady(mesh, law, bcs, options, geometry=geometry, initial=initial)

    try:
        flow = solve(float(mu_pw), None)
    except SolveDivergedError as exc:
        raise SolveDivergedError(f"{why}; the wall-friction continuation could not start: the law at "
                                 f"mu_pw = {mu_pw:g} fails too ({str(exc).splitlines()[0]})",
                                 exc.history, exc.last_step, exc.state) from None
    steps.append({"wall_friction": float(mu_pw), "converged": True})
    mu, step = float(mu_pw), first * span
    while mu > target:
        trial = max(mu - step, target)
        try:
            flow_trial = solve(trial, (flow.velocity, flow.pressure))
        except SolveDivergedError as exc:
            steps.append({"wall_friction": trial, "converged": False})
            step *= 0.5
            if step < smallest * span * (1 - 1e-12):
                raise SolveDivergedError(
                    f"{why}; the wall-friction continuation from mu_pw = {mu_pw:g} converged down to "
                    f"mu_w = {mu:.4g} and failed at {trial:.4g} with the smallest step ({smallest:g} of "
                    f"{span:.4g}): no steady solution of this branch at mu_w = {target:.4g}",
                    exc.history, exc.last_step, exc.state) from None
            continue
        steps.append({"wall_friction": trial, "converged": True})
        flow, mu, step = flow_trial, trial, 2.0 * step
    return flow, steps


def solve_fem(geometry, mesh, cp, o: FemOptions, progress: bool = False, local: FemSolution | None = None,
              nonlocal_A_source: str | None = None, particle_wall_friction: float | None = None):
    """Steady flow of the model ``o.model`` with the mapped continuum parameters ``cp``
    (`coupling_studies.mapping.ContinuumParameters`); Coulomb wall friction μ_w, traction-free
    outlet and top. ``local``: a finished solve on the same mesh (a nonlocal model starts from
    it when it is the model's base law, :data:`NONLOCAL_BASE`). The nonlocal model needs ``o.nonlocal_A`` (None here means
    :data:`DEFAULT_NONLOCAL_A`); ``nonlocal_A_source`` says where it came from.
    ``particle_wall_friction`` (μ_pw of the grains on the wall material): with
    ``o.wall_continuation``, where the dilatant law fails at μ_w < μ_pw it is reached by
    continuation in μ_w from μ_pw (`_wall_continuation`; ``info["wall_continuation"]`` lists the
    steps). Returns a :class:`FemSolution`; a failed solve raises."""
    from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady

    bcs = hopper_conditions(cp.wall_friction, axisymmetric=geometry.axisymmetric)
    options = SolverOptions(axisymmetric=geometry.axisymmetric, epsilon_steps=o.epsilon_steps, rtol=o.rtol,
                            progress=progress)
    if o.model == "local":
        law = local_law(cp)
        return FemSolution(solve_steady(mesh, law, bcs, options, geometry=geometry), "local", law.parameters())
    if has_dilatancy(o.model):
        options = dataclasses.replace(options, pressure_jump_stabilization=o.pressure_jump_stabilization)
    if o.model == "dilatant":
        law = dilatant_law(cp)
        info = {"phi_floor": law.phi_floor}
        try:
            flow = solve_steady(mesh, law, bcs, options, geometry=geometry)
        except SolveDivergedError as exc:
            mu_pw = particle_wall_friction
            if not (o.wall_continuation and mu_pw is not None and mu_pw > cp.wall_friction):
                raise
            flow, info["wall_continuation"] = _wall_continuation(mesh, cp, mu_pw, options, geometry, exc)
        return FemSolution(flow, "dilatant", law.parameters(), info=info)
    from hopperfem.fluidity import FluidityOptions, Nonlocal, solve_nonlocal

    law = dilatant_law(cp) if has_dilatancy(o.model) else local_law(cp)
    if o.nonlocal_A is None:
        A, nonlocal_A_source = DEFAULT_NONLOCAL_A, f"the documented default {DEFAULT_NONLOCAL_A:g} (not calibrated)"
    else:
        A = float(o.nonlocal_A)
    model = Nonlocal(A=A, kink_width=o.nonlocal_kink_width)
    fo = FluidityOptions(rtol=o.nonlocal_rtol, change_rtol=o.nonlocal_rtol, max_iterations=o.nonlocal_max_iterations,
                         progress=progress)
    start = local.flow if local is not None and local.model == NONLOCAL_BASE[o.model] else None
    res = solve_nonlocal(mesh, law, model, bcs, options, fo, geometry=geometry, local_result=start)
    info = {"A": model.A, "kink_width": model.kink_width, "xi_max": model.length_cap(cp.grain_diameter), "outer_iterations": len(res.history),
            "fluidity_changes_last": float(res.fluidity_changes[-1]) if res.fluidity_changes else None,
            "step_halvings": len(res.step_halvings),
            "A_source": nonlocal_A_source or "FemOptions.nonlocal_A (given)"}
    if has_dilatancy(o.model):
        info["phi_floor"] = law.phi_floor
    return FemSolution(res.flow, o.model, dict(law.parameters(), nonlocal_A=model.A), nonlocal_result=res,
                       info=info)


def _flow(result):
    return result.flow if isinstance(result, FemSolution) else result


def fem_discharge_rate(result) -> float:
    """The FEM discharge rate through the outlet [kg/s, or kg/(s m) plane] (`hopperfem.post`;
    ρ u·n with the law's density, Φ(I) for the dilatant one)."""
    from hopperfem import post

    return float(post.discharge_rate(_flow(result)))


def fem_vertex_fields(result) -> dict:
    """FEM fields at the mesh vertices (`hopperfem.post.vertex_fields`) under the comparison's
    names: velocity (n, 2) [m/s], speed, pressure [Pa], shear_rate [1/s], shear_stress τ̄ [Pa],
    friction τ̄/p (NaN where p <= 0), for μ(I) inertial_number, the stress components
    stress_xx, stress_yy, stress_xy [Pa] and solid_fraction (the law's Φ(I) for the dilatant
    model, else the constant bulk density / particle density)."""
    from hopperfem import post

    flow = _flow(result)
    v = post.vertex_fields(flow)
    out = {"velocity": v["velocity"], "speed": v["speed"], "pressure": v["pressure"],
           "shear_rate": v["shear_rate"], "shear_stress": v["tau_bar"]}
    with np.errstate(divide="ignore", invalid="ignore"):
        out["friction"] = np.where(out["pressure"] > 0, out["shear_stress"] / out["pressure"], np.nan)
    if "inertial_number" in v:
        out["inertial_number"] = np.where(out["pressure"] > 0, v["inertial_number"], np.nan)
    for k in ("stress_xx", "stress_yy", "stress_xy"):
        if k in v:
            out[k] = v[k]
    if "solid_fraction" in v:
        out["solid_fraction"] = v["solid_fraction"]
    else:
        m = flow.material
        phi = m.bulk_density / m.particle_density if hasattr(m, "particle_density") else np.nan
        out["solid_fraction"] = np.full(len(out["speed"]), phi)
    return out


def fem_wall_stress(result, geometry, s_stations):
    """FEM wall normal (compressive) and shear (upward, on the material) stress [Pa] at the arc
    lengths ``s_stations`` [m]: `hopperfem.post.wall_stresses` at the wall's facet quadrature
    points, placed by arc length (``geometry.wall_coordinate``), interpolated per side and
    averaged over the two walls of a plane hopper. post's shear uses the tangent (-n_z, n_x),
    which points up the right-hand wall and down the left one, so the left one's sign flips.

    The nonlocal law is defined at the cell quadrature points only (`hopperfem.fluidity`), so
    for it the wall stresses are those of the projected vertex stress at the wall vertices,
    with the outward normal of the nearest wall piece."""
    from hopperfem import post

    if isinstance(result, FemSolution) and is_nonlocal(result.model):
        x, z, normal, shear = _vertex_wall_stress(result.flow, geometry)
        shear = np.where(x < 0, -1.0, 1.0) * shear
    else:
        ws = post.wall_stresses(_flow(result))
        x, z = np.asarray(ws["x"]), np.asarray(ws["z"])
        normal = np.asarray(ws["normal_stress"])
        shear = np.where(x < 0, -1.0, 1.0) * np.asarray(ws["shear_stress"])
    s = geometry.wall_coordinate(np.column_stack([x, z]))
    sides = [np.ones(len(x), bool)] if geometry.axisymmetric else [x > 0, x < 0]
    res_n, res_t = [], []
    for sel in sides:
        order = np.argsort(s[sel])
        res_n.append(np.interp(s_stations, s[sel][order], normal[sel][order]))
        res_t.append(np.interp(s_stations, s[sel][order], shear[sel][order]))
    return np.mean(res_n, axis=0), np.mean(res_t, axis=0)


def _vertex_wall_stress(flow, geometry):
    """(x, z, normal, shear) at the wall vertices from the projected vertex stress: normal
    ``-n·σ·n`` (compressive positive) and ``t·σ·n`` with ``t = (-n_z, n_x)`` as `post.wall_stresses`,
    n the outward normal of the wall piece (``geometry.wall_frames``)."""
    from hopperfem import post
    from hopperfem.boundaries import WALL

    v = post.vertex_fields(flow)
    mesh = flow.mesh
    nodes = np.unique(mesh.facets[:, mesh.boundaries[WALL]])
    pts = mesh.p[:, nodes].T
    sxx, szz, sxz = v["stress_xx"][nodes], v["stress_yy"][nodes], v["stress_xy"][nodes]
    x = pts[:, 0]
    _, n, _, _ = geometry.wall_frames(pts)  # the left wall's frame is mirrored there
    tx, tz = sxx * n[:, 0] + sxz * n[:, 1], sxz * n[:, 0] + szz * n[:, 1]
    normal = -(tx * n[:, 0] + tz * n[:, 1])
    shear = tx * -n[:, 1] + tz * n[:, 0]
    return x, pts[:, 1], normal, shear

"""The dilatancy path of the steady solver (hopperfem.flow): its step control (halving a failed
step, doubling after an easy one, the smallest step) on a scripted Newton."""

import types

import numpy as np
import pytest
import scipy.sparse as sp

from hopperfem import flow
from hopperfem.flow import SolveDivergedError, SolverOptions
from hopperfem.nonlinear import IterationRecord, NewtonStall, _LinearFailure


def record():
    return IterationRecord(0, 1.0, 1.0, "newton", 1, 1.0, 1e-3, float("inf"), 1.0, 0.0, 0.0)


class ScriptedDriver:
    """Newton on ``y = s`` whose outcome depends only on the step from the last converged ``s``:
    it stalls above ``limit``, takes 2 iterations up to ``easy`` and 6 above."""

    def __init__(self, problem, limit, easy):
        self.problem, self.limit, self.easy = problem, limit, easy
        self.history, self.reached = [], 0.0

    def _residual(self, y, reg, inertia):
        return np.array([y[0] - self.problem.material])

    def full(self, y):
        return y

    def converge(self, y, step, reg, inertia, rtol, newton_first=False, stall=False, max_newton=None):
        s = self.problem.material  # the fake law's dilatancy_path(s) is s itself
        jump = s - self.reached
        if jump > self.limit + 1e-12:
            self.history.append(record())
            raise NewtonStall()
        self.history += [record()] * (2 if jump <= self.easy + 1e-12 else 6)
        self.reached = s
        return np.array([s])


def follow(limit, easy, steps=4):
    law = types.SimpleNamespace(dilatancy_path=lambda s: s)
    problem = types.SimpleNamespace(options=SolverOptions(dilatancy_steps=steps), material=0.0)
    driver = ScriptedDriver(problem, limit, easy)
    log = []
    y = flow._follow_dilatancy(driver, problem, law, np.array([0.0]), 0, types.SimpleNamespace(epsilon=1.0),
                               1.0, log)
    return y, [(a["to"], a["converged"]) for a in log], problem


def test_a_failed_path_step_is_halved_and_an_easy_one_lets_the_next_grow_back():
    # steps of 1/4 stall, 1/8 converge in 2 iterations: 1/4 fails, 1/8, then 1/4 again fails, ...
    y, attempts, problem = follow(limit=0.2, easy=0.15)
    assert y[0] == 1.0 and not isinstance(problem.material, float)  # the full law again
    expected = [(0.25, False), (0.125, True)]
    for k in range(1, 8):
        if k < 7:
            expected += [(0.125 * k + 0.25, False), (0.125 * (k + 1), True)]
        else:
            expected += [(1.0, True)]
    assert attempts == expected


def test_hard_path_steps_are_not_grown_and_equal_steps_pass_straight():
    _, attempts, _ = follow(limit=0.2, easy=0.1)  # 1/8 converges, but in 6 iterations: no growth
    assert attempts == [(0.25, False)] + [(0.125 * k, True) for k in range(1, 9)]
    _, attempts, _ = follow(limit=1.0, easy=0.1)
    assert attempts == [(0.25, True), (0.5, True), (0.75, True), (1.0, True)]


def test_a_path_step_that_fails_down_to_the_smallest_step_stops_with_the_attempts():
    with pytest.raises(SolveDivergedError, match="stopped at 0 of the law") as info:
        follow(limit=0.01, easy=0.01, steps=2)  # no step of 1/64 or more converges
    assert [(a["to"], a["converged"]) for a in info.value.dilatancy_path] == [
        (0.5, False), (0.25, False), (0.125, False), (0.0625, False), (0.03125, False), (0.015625, False)]


# ---- the pseudo-arclength fallback, on scalar paths R(y, s) = 0 with a real Newton


class ScalarPath:
    """``R(y, s)`` of one unknown (``dR/dy``: ``jac``), its ``dilatancy_path(s)`` the number s."""

    def __init__(self, residual, jac):
        self.residual, self.jac = residual, jac

    def dilatancy_path(self, s):
        return float(s)


class NewtonDriver:
    """The driver interface the path uses, on a scalar ``R(y, s)``: Newton with a backtracking
    line search; ``basin``: the natural steps' Newton stalls unless it starts within that distance
    of the root (the stall the fallback is for: a convergence region smaller than the path's
    smallest step), ``None``: no such limit."""

    def __init__(self, problem, path, basin=None):
        self.problem, self.path, self.basin = problem, path, basin
        self.history, self.r_ref = [], 1.0
        self.T = sp.identity(1, format="csr")

    def _residual(self, y, reg, inertia):
        return np.array([self.path.residual(y[0], self.problem.material)])

    def _linearize(self, y, reg, inertia, newton=True):
        return self._residual(y, reg, inertia), np.array([[self.path.jac(y[0], self.problem.material)]]), 0.0

    def _solve(self, j, rhs):
        if j[0, 0] == 0:
            raise _LinearFailure("singular")
        return rhs / j[0, 0], 0.0

    def _solve_pair(self, j, rhs, rhs2):
        return self._solve(j, rhs)[0], self._solve(j, rhs2)[0], 0.0

    def _record(self, step, reg, inertia, stage, it, res, dtau, alpha, ta, ts):
        self.history.append(IterationRecord(step, 1.0, inertia, stage, it, res, res, dtau, alpha, ta, ts))

    def full(self, y):
        return y

    def converge(self, y, step, reg, inertia, rtol, newton_first=False, stall=False, max_newton=None):
        y = np.array(y, dtype=float)
        r = self._residual(y, reg, inertia)
        if self.basin is not None:
            root = self.root(self.problem.material)
            if root is None or abs(y[0] - root) > self.basin:
                self._record(step, reg, inertia, "newton", 1, abs(r[0]), np.inf, 0.0, 0.0, 0.0)
                raise NewtonStall()
        for it in range(max_newton or 30):
            if abs(r[0]) <= rtol:
                return y
            j = self.path.jac(y[0], self.problem.material)
            if j == 0:
                raise NewtonStall()
            dy, alpha = -r[0] / j, 1.0
            while alpha >= 1.0 / 16:
                r_try = self._residual(y + alpha * dy, reg, inertia)
                if abs(r_try[0]) <= (1 - 1e-4 * alpha) * abs(r[0]):
                    break
                alpha *= 0.5
            else:
                self._record(step, reg, inertia, "newton", it + 1, abs(r[0]), np.inf, 0.0, 0.0, 0.0)
                raise NewtonStall()
            y, r = y + alpha * dy, r_try
            self._record(step, reg, inertia, "newton", it + 1, abs(r[0]), np.inf, alpha, 0.0, 0.0)
        if abs(r[0]) <= rtol:
            return y
        raise NewtonStall()

    root = None


def follow_scalar(path, y0, basin=None, root=None):
    problem = types.SimpleNamespace(options=SolverOptions(dilatancy_steps=4), material=0.0, n_u=1)
    driver = NewtonDriver(problem, path, basin)
    driver.root = root
    log = []
    y = flow._follow_dilatancy(driver, problem, path, np.array([y0]), 0, types.SimpleNamespace(epsilon=1.0),
                               1.0, log)
    return y, log, driver


def test_a_path_with_a_fold_stops_at_the_turning_point_and_says_so():
    # y^2 = 0.6 - s: the branch y > 0 turns back at s = 0.6, where no natural step passes
    path = ScalarPath(lambda y, s: y * y + s - 0.6, lambda y, s: 2.0 * y)
    with pytest.raises(SolveDivergedError, match=r"turns back at s = 0\.(59|60)\d* of the law \(a fold") as info:
        follow_scalar(path, np.sqrt(0.6))
    message = str(info.value)
    s_fold = float(message.split("turns back at s = ")[1].split()[0])
    assert 0.59 <= s_fold <= 0.6
    log = info.value.dilatancy_path
    natural = [a for a in log if not a.get("arclength")]
    arc = [a for a in log if a.get("arclength")]
    assert natural[-1]["to"] - natural[-1]["from"] == pytest.approx(1 / 64) and not natural[-1]["converged"]
    assert arc and arc[-1]["converged"] and arc[-1]["tangent_s_after"] < 0 < arc[-1]["tangent_s"]


def test_without_the_fallback_the_fold_is_the_old_stop(monkeypatch):
    monkeypatch.setattr(flow, "ARCLENGTH_FALLBACK", False)
    path = ScalarPath(lambda y, s: y * y + s - 0.6, lambda y, s: 2.0 * y)
    with pytest.raises(SolveDivergedError, match="stopped at 0.59"):
        follow_scalar(path, np.sqrt(0.6))


def steep_path():
    # y = tanh((s - 0.7) / 0.005): no fold, but the root moves by ~2 within ds = 0.01 at s = 0.7
    f = lambda s: np.tanh((s - 0.7) / 0.005)  # noqa: E731
    return ScalarPath(lambda y, s: y - f(s), lambda y, s: 1.0), f


def test_a_steep_path_that_stalls_the_natural_steps_is_followed_by_arclength_to_the_law():
    path, f = steep_path()
    # the natural steps' Newton converges only from within 0.05 of the root
    y, log, driver = follow_scalar(path, f(0.0), basin=0.05, root=f)
    assert y[0] == pytest.approx(f(1.0), abs=1e-8)
    arc = [a for a in log if a.get("arclength")]
    assert arc and arc[-1] == {**arc[-1], "to": 1.0, "converged": True}
    assert all(0 < a["tangent_s"] <= 1 for a in arc)
    assert min(a["tangent_s"] for a in arc) < 0.1  # the arclength steps turn with the steep part
    assert any(r.stage == "arclength" for r in driver.history)


def test_the_steep_path_stops_where_it_did_without_the_fallback(monkeypatch):
    monkeypatch.setattr(flow, "ARCLENGTH_FALLBACK", False)
    path, f = steep_path()
    with pytest.raises(SolveDivergedError, match="stopped at 0.6"):
        follow_scalar(path, f(0.0), basin=0.05, root=f)


# ---- a hopper that needs the fallback: the outlet study's cone at D/d = 10

#: the rheometer calibration recorded in benchmarks/results/calibration.json (c709228): mu(I),
#: Phi(I) = phi_max / (1 + I / I_phi), the wall cell's mu_w
RECORDED = dict(mu_s=0.3884026516103153, mu_2=0.9857218708097119, I_0=0.8379018915465843, grain_diameter=3e-3,
                particle_density=2500.0, phi_max=0.589520532105601, I_phi=3.113181036821966)
RECORDED_WALL = 0.27813799492106156


def cone_d10():
    import dataclasses

    from hopperfem.cases import load_case
    from hopperfem.flow import hopper_conditions
    from hopperfem.material import MuPhiI

    case = load_case("cone30")  # the outlet study's cone D/d 10: outlet 30 mm, bin 75 x 60 mm, case mesh
    geometry = dataclasses.replace(case.geometry, outlet_diameter=0.03, bin_diameter=0.075, bin_height=0.06)
    options = SolverOptions(axisymmetric=True, pressure_jump_stabilization=2.5)
    return (geometry.mesh(case.mesh_options), MuPhiI(**RECORDED), hopper_conditions(RECORDED_WALL, axisymmetric=True),
            options, geometry)


@pytest.mark.slow
def test_the_outlet_study_cone_at_d_10_reaches_the_law_by_pseudo_arclength_and_conserves_mass():
    from hopperfem import post
    from hopperfem.boundaries import TOP
    from hopperfem.flow import solve_steady

    mesh, law, bcs, options, geometry = cone_d10()
    result = solve_steady(mesh, law, bcs, options, geometry=geometry)  # ~40 s CPU
    assert result.converged and result.history[-1].relative_residual <= 1e-8
    natural = [a for a in result.dilatancy_path if not a.get("arclength")]
    arc = [a for a in result.dilatancy_path if a.get("arclength")]
    # the natural steps failed down to the smallest before the fallback took over, and it ended at the law
    assert not natural[-1]["converged"] and natural[-1]["to"] - natural[-1]["from"] == pytest.approx(1 / 64)
    assert arc[0]["from"] == natural[-1]["from"] < 1.0
    assert arc[-1]["to"] == 1.0 and arc[-1]["converged"]
    assert all(a["tangent_s"] > 0 for a in arc)  # no fold on the way
    assert any(r.stage == "arclength" for r in result.history)
    inflow = -post.discharge_rate(result, TOP)
    assert result.discharge_rate == pytest.approx(inflow, rel=1e-4)


@pytest.mark.slow
def test_the_outlet_study_cone_at_d_10_stops_without_the_fallback(monkeypatch):
    from hopperfem.flow import solve_steady

    monkeypatch.setattr(flow, "ARCLENGTH_FALLBACK", False)
    mesh, law, bcs, options, geometry = cone_d10()
    with pytest.raises(SolveDivergedError, match="the dilatancy path stopped at 0.8"):
        solve_steady(mesh, law, bcs, options, geometry=geometry)

"""The dilatancy path of the steady solver (hopperfem.flow): its step control (halving a failed
step, doubling after an easy one, the smallest step) on a scripted Newton."""

import types

import numpy as np
import pytest

from hopperfem import flow
from hopperfem.flow import SolveDivergedError, SolverOptions
from hopperfem.nonlinear import IterationRecord, NewtonStall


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

"""hopperfem.nonlinear.newton, the Newton iteration of the static and transient solvers."""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from hopperfem.nonlinear import newton


def _problem():
    # R(x) = (x0^2 - 2, x1 - 3, x2 fixed): root x0 = sqrt 2, x1 = 3
    def evaluate(x):
        return np.array([x[0] ** 2 - 2.0, x[1] - 3.0, 99.0]), x.copy()

    def jacobian(x):
        return sp.csr_matrix(np.diag([2.0 * x[0], 1.0, 1.0]))

    return evaluate, jacobian


def test_newton_reaches_the_root_quadratically():
    evaluate, jacobian = _problem()
    free = np.array([0, 1])
    out = newton(evaluate, jacobian, spla.spsolve, np.array([1.0, 0.0, 0.0]), free, 1.0, 1e-12, 20)
    assert out.converged and out.reason == ""
    assert abs(out.x[0] - np.sqrt(2.0)) < 1e-12 and abs(out.x[1] - 3.0) < 1e-12
    assert out.x[2] == 0.0  # not a free DOF
    assert len(out.residuals) == out.iterations + 1
    r = np.array(out.residuals[1:])  # quadratic: e_{k+1} ~ e_k^2 once close
    assert r[-2] < 1e-3 and r[-1] < 10 * r[-2] ** 2 + 1e-15


def test_newton_reports_the_iteration_limit_and_nonfinite_residual():
    evaluate, jacobian = _problem()
    free = np.array([0, 1])
    out = newton(evaluate, jacobian, spla.spsolve, np.array([1.0, 0.0, 0.0]), free, 1.0, 1e-12, 1)
    assert not out.converged and "did not reach rtol" in out.reason and out.iterations == 1

    def bad(x):
        return np.array([np.nan, 0.0, 0.0]), x

    out = newton(bad, jacobian, spla.spsolve, np.zeros(3), free, 1.0, 1e-12, 5)
    assert not out.converged and "not finite" in out.reason

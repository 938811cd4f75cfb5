"""hopperfem.linalg.PardisoSolver: the symbolic analysis is reused while the pattern stays, the
answers equal SuperLU's, a singular matrix gives NaN."""

import numpy as np
import pytest
import scipy.sparse as sp

from hopperfem.linalg import PardisoSolver, pardiso_available, superlu_solver

pytestmark = pytest.mark.skipif(not pardiso_available(), reason="pypardiso not installed")


def _matrix(seed, n=400):
    a = sp.random(n, n, density=0.01, random_state=seed, format="csr") + 4.0 * sp.eye(n)
    return sp.csr_matrix(a)


def test_analysis_reused_for_the_same_pattern_and_redone_for_another():
    rng = np.random.default_rng(1)
    a = _matrix(1)
    b = rng.standard_normal(a.shape[0])
    solver = PardisoSolver()
    same_pattern = a.copy()
    same_pattern.data = same_pattern.data * rng.uniform(0.2, 5.0, a.nnz)  # other values
    other = _matrix(2)
    for matrix, analyses in ((a, 1), (same_pattern, 1), (other, 2), (a, 3)):
        x = solver(matrix, b)
        assert solver.analyses == analyses
        np.testing.assert_allclose(x, superlu_solver(matrix, b), rtol=1e-10, atol=1e-12)
    assert solver.factorizations == 4
    fresh = PardisoSolver(reuse_analysis=False)
    fresh(a, b), fresh(same_pattern, b)
    assert fresh.analyses == 2


def test_singular_matrix_gives_nan_and_bad_arguments_are_refused():
    solver = PardisoSolver()
    assert np.all(np.isnan(solver(sp.csr_matrix(np.diag([1.0, 0.0, 2.0])), np.ones(3))))
    with pytest.raises(ValueError, match="threads"):
        PardisoSolver(threads=0)
    with pytest.raises(ValueError, match="refinement_steps"):
        PardisoSolver(refinement_steps=-1)
    with pytest.raises(ValueError, match="rhs"):
        solver(sp.eye(3, format="csr"), np.ones(4))


def test_solve_again_reuses_the_last_factorization_for_another_right_hand_side():
    rng = np.random.default_rng(3)
    a, other = _matrix(3), _matrix(4)
    b, c = rng.standard_normal(a.shape[0]), rng.standard_normal(a.shape[0])
    solver = PardisoSolver()
    with pytest.raises(RuntimeError, match="factorization first"):
        solver.solve_again(c)
    solver(other, b)
    solver(a, b)
    x = solver.solve_again(c)  # the matrix of the last call, a, not other
    assert solver.factorizations == 2
    np.testing.assert_allclose(x, superlu_solver(a, c), rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="rhs"):
        solver.solve_again(np.ones(3))

"""Sparse linear solvers of the continuum solvers, chosen in this one place.

A linear solver is a callable ``solver(matrix, rhs) -> x`` (``matrix`` a scipy sparse square
matrix, ``rhs`` (n,) float64). The choice:

* :func:`superlu_solver` -- SuperLU (scipy), always available. One ordering for every solver:
  minimum degree on ``A^T + A`` in symmetric mode with a pivot threshold of 0.01 (every matrix of
  the continuum solvers is structurally symmetric; for the static stiffness this halves the
  fill of the column ordering). A singular matrix gives NaN, which the nonlinear drivers treat
  as a failed step.
* :class:`PardisoSolver` -- MKL PARDISO through ``pypardiso``'s public ``PyPardisoSolver.solve``
  (optional dependency), several times faster than SuperLU on the Taylor–Hood systems.
* :func:`iterative_solver` -- GMRES with an incomplete-LU preconditioner.

:func:`default_linear_solver` gives PARDISO when installed, else SuperLU;
:func:`linear_solver_by_name` resolves ``"default"``, ``"superlu"``, ``"pardiso"``,
``"gmres_ilu"`` and raises on other names.
"""

from __future__ import annotations

import ctypes
from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def pardiso_available() -> bool:
    """Whether the optional package ``pypardiso`` can be imported."""
    try:
        import pypardiso  # noqa: F401
    except ImportError:
        return False
    return True


def superlu_solver(matrix, rhs):
    """SuperLU with the one ordering of this module; NaN when the matrix is singular."""
    try:
        lu = spla.splu(sp.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.01,
                       options={"SymmetricMode": True})
    except RuntimeError:  # "Factor is exactly singular"
        return np.full(np.shape(rhs), np.nan)
    return lu.solve(np.asarray(rhs, dtype=float))


class PardisoSolver:
    """MKL PARDISO (optional dependency ``pypardiso``), one solver object reused over a run.

    threads : int >= 1 -- MKL threads (MKL's threads made PARDISO 5-8x slower on the 2-core test
    machine, hence one by default).
    """

    def __init__(self, threads: int = 1):
        if not pardiso_available():
            raise ValueError("linear solver 'pardiso' needs the optional package pypardiso")
        import pypardiso

        self._solver = pypardiso.PyPardisoSolver()
        try:
            self._solver.libmkl.MKL_Set_Num_Threads(ctypes.c_int(int(threads)))
        except AttributeError:  # an MKL without the setter: leave its default
            pass

    def __call__(self, matrix, rhs):
        a = sp.csr_matrix(matrix, dtype=float)
        a.sort_indices()
        return self._solver.solve(a, np.asarray(rhs, dtype=float))


def default_linear_solver() -> Callable:
    """A new :class:`PardisoSolver` when ``pypardiso`` is installed, else :func:`superlu_solver`."""
    return PardisoSolver() if pardiso_available() else superlu_solver


def iterative_solver(rtol: float = 1e-10, drop_tol: float = 1e-5, fill_factor: float = 30.0,
                     restart: int = 200, maxiter: int = 20) -> Callable:
    """GMRES preconditioned by an incomplete LU (``spilu``) of the whole matrix. Returns a
    ``solver(matrix, rhs)``; raises ``RuntimeError`` if GMRES does not converge."""

    def solve(matrix, rhs):
        matrix = sp.csc_matrix(matrix)
        ilu = spla.spilu(matrix, drop_tol=drop_tol, fill_factor=fill_factor)
        precond = spla.LinearOperator(matrix.shape, ilu.solve)
        x, info = spla.gmres(matrix, rhs, M=precond, rtol=rtol, restart=restart, maxiter=maxiter)
        if info != 0:
            raise RuntimeError(f"GMRES did not converge (info = {info})")
        return x

    return solve


LINEAR_SOLVERS = {"default": default_linear_solver, "superlu": lambda: superlu_solver,
                  "pardiso": PardisoSolver, "gmres_ilu": iterative_solver}
"""Names of :func:`linear_solver_by_name` -> factories of new solvers."""


def linear_solver_by_name(name: str) -> Callable:
    """A new linear solver: ``"default"``, ``"superlu"``, ``"pardiso"`` or ``"gmres_ilu"``."""
    if name not in LINEAR_SOLVERS:
        raise ValueError(f"linear solver = {name!r} is not one of {sorted(LINEAR_SOLVERS)}")
    return LINEAR_SOLVERS[name]()

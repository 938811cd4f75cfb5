"""Sparse linear solvers of the continuum solvers, chosen in this one place.

A linear solver is a callable ``solver(matrix, rhs) -> x`` (``matrix`` a scipy sparse square
matrix, ``rhs`` (n,) float64). The choice:

* :func:`superlu_solver` -- SuperLU (scipy), always available. One ordering for every solver:
  minimum degree on ``A^T + A`` in symmetric mode with a pivot threshold of 0.01 (every matrix of
  the continuum solvers is structurally symmetric; for the static stiffness this halves the
  fill of the column ordering). A singular matrix gives NaN, which the nonlinear drivers treat
  as a failed step.
* :class:`PardisoSolver` -- MKL PARDISO, called through ctypes on the MKL library that the
  optional dependency ``pypardiso`` locates; several times faster than SuperLU on the
  Taylor–Hood systems, and the symbolic analysis is reused while the sparsity pattern stays.
* :func:`iterative_solver` -- GMRES with an incomplete-LU preconditioner.

:func:`default_linear_solver` gives PARDISO when installed, else SuperLU;
:func:`linear_solver_by_name` resolves ``"default"``, ``"superlu"``, ``"pardiso"``,
``"gmres_ilu"`` and raises on other names.
"""

from __future__ import annotations

import ctypes
import functools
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


@functools.cache
def _mkl_library():
    """MKL's runtime library as pypardiso loads it, looked up once per process: each
    ``pypardiso.PyPardisoSolver()`` searches for it again (``ctypes.util.find_library`` and a
    recursive glob of the environment's ``lib`` trees, 0.86 s wall each on the 2-core test
    machine), one per solver otherwise."""
    import pypardiso

    return pypardiso.PyPardisoSolver().libmkl


class PardisoSolver:
    """MKL PARDISO (optional dependency ``pypardiso``, used for its MKL library handle), one
    solver object reused over a run.

    The symbolic analysis (METIS ordering, phase 11) is redone only when the sparsity pattern
    (``indptr``, ``indices``) differs from the last matrix's; otherwise a new matrix costs a
    numerical factorization and solve (phase 23). The nonlinear drivers keep one pattern for
    every Jacobian of a solve, so the ordering is computed once per solve. Pivoting: MKL's
    defaults for real nonsymmetric matrices (scaling and weighted matching, pivot perturbation
    1e-13); iterative refinement as MKL does it by default (``refinement_steps = 0``: two steps
    only when pivots were perturbed). Two steps (``refinement_steps = 2``, the earlier
    default, were done on every solve there) cost 0.3 s of 1.1 s per factorization and solve on
    the 100k-unknown wedge Jacobian for relative residuals of ~1e-12 either way (9e-13 with them, 1.6e-12 without, measured on
    two Jacobians of one solve).

    threads : int >= 1 -- MKL threads (MKL's threads made PARDISO 5-8x slower on the 2-core test
        machine, hence one by default).
    reuse_analysis : bool -- keep the analysis while the pattern is unchanged (default True).
    refinement_steps : int >= 0 -- iterative refinement steps (``iparm[7]``; 0: MKL's automatic
        choice).

    ``analyses`` and ``factorizations`` count the phases run.
    """

    _MTYPE = 11  # real nonsymmetric

    def __init__(self, threads: int = 1, reuse_analysis: bool = True, refinement_steps: int = 0):
        if not pardiso_available():
            raise ValueError("linear solver 'pardiso' needs the optional package pypardiso")
        if isinstance(threads, bool) or int(threads) != threads or threads < 1:
            raise ValueError(f"threads = {threads!r} is outside the allowed range: an integer >= 1")
        if isinstance(refinement_steps, bool) or int(refinement_steps) != refinement_steps \
                or refinement_steps < 0:
            raise ValueError(f"refinement_steps = {refinement_steps!r} is outside the allowed range: "
                             "an integer >= 0")
        self._libmkl = _mkl_library()
        try:
            self._libmkl.MKL_Set_Num_Threads(ctypes.c_int(int(threads)))
        except AttributeError:  # an MKL without the setter: leave its default
            pass
        self._pardiso = self._libmkl.pardiso
        self._pardiso.restype = None
        self.reuse_analysis = bool(reuse_analysis)
        self._pt = np.zeros(64, dtype=np.int64)
        self._iparm = np.zeros(64, dtype=np.int32)
        self._iparm[0] = 1  # iparm given here, not MKL's defaults
        self._iparm[1] = 2  # nested dissection (METIS) ordering
        self._iparm[7] = int(refinement_steps)
        self._iparm[9] = 13  # pivot perturbation 1e-13
        self._iparm[10] = 1  # scaling
        self._iparm[12] = 1  # weighted matching
        self._iparm[34] = 1  # zero-based indices
        self._pattern = None  # (n, indptr, indices) of the analysed matrix
        self.analyses = 0
        self.factorizations = 0
        self._factored = None  # the last factorized matrix (solve_again)

    def _call(self, phase, a, rhs, out):
        error = ctypes.c_int32(0)
        i32 = ctypes.POINTER(ctypes.c_int32)
        f64 = ctypes.POINTER(ctypes.c_double)
        perm = np.zeros(1, dtype=np.int32)
        self._pardiso(
            self._pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
            ctypes.byref(ctypes.c_int32(1)), ctypes.byref(ctypes.c_int32(1)),
            ctypes.byref(ctypes.c_int32(self._MTYPE)), ctypes.byref(ctypes.c_int32(phase)),
            ctypes.byref(ctypes.c_int32(a.shape[0])), a.data.ctypes.data_as(f64),
            a.indptr.ctypes.data_as(i32), a.indices.ctypes.data_as(i32), perm.ctypes.data_as(i32),
            ctypes.byref(ctypes.c_int32(1)), self._iparm.ctypes.data_as(i32),
            ctypes.byref(ctypes.c_int32(0)), rhs.ctypes.data_as(f64), out.ctypes.data_as(f64),
            ctypes.byref(error))
        return error.value

    def _same_pattern(self, a):
        if self._pattern is None:
            return False
        n, indptr, indices = self._pattern
        return (n == a.shape[0] and np.array_equal(indptr, a.indptr)
                and np.array_equal(indices, a.indices))

    def __call__(self, matrix, rhs):
        a = sp.csr_matrix(matrix, dtype=np.float64)
        if a.shape[0] != a.shape[1]:
            raise ValueError(f"matrix of shape {a.shape} is not square")
        a.sum_duplicates()
        a.sort_indices()
        a.indptr = a.indptr.astype(np.int32, copy=False)
        a.indices = a.indices.astype(np.int32, copy=False)
        a.data = np.ascontiguousarray(a.data)
        b = np.ascontiguousarray(rhs, dtype=np.float64)
        if b.shape != (a.shape[0],):
            raise ValueError(f"rhs of shape {b.shape} does not match the matrix {a.shape}")
        if np.any(np.diff(a.indptr) == 0):  # an empty row: singular (and PARDISO would crash)
            return np.full(b.shape, np.nan)
        x = np.zeros_like(b)
        if not (self.reuse_analysis and self._same_pattern(a)):
            self._release()
            error = self._call(11, a, b, x)
            if error != 0:
                raise RuntimeError(f"PARDISO analysis failed (error {error})")
            self._pattern = (a.shape[0], a.indptr.copy(), a.indices.copy())
            self.analyses += 1
        self._factored = None
        error = self._call(23, a, b, x)
        self.factorizations += 1
        if error != 0:
            raise RuntimeError(f"PARDISO factorization/solve failed (error {error})")
        self._factored = a  # kept alive for solve_again
        return x

    def solve_again(self, rhs):
        """Solve with the matrix of the last call, reusing its factorization (PARDISO phase 33:
        forward and back substitution only; the pseudo-arclength corrector of the dilatancy path
        solves two right-hand sides per Jacobian)."""
        a = getattr(self, "_factored", None)
        if a is None:
            raise RuntimeError("solve_again needs a successful factorization first")
        b = np.ascontiguousarray(rhs, dtype=np.float64)
        if b.shape != (a.shape[0],):
            raise ValueError(f"rhs of shape {b.shape} does not match the matrix {a.shape}")
        x = np.zeros_like(b)
        error = self._call(33, a, b, x)
        if error != 0:
            raise RuntimeError(f"PARDISO solve failed (error {error})")
        return x

    def _release(self):
        if self._pattern is not None:
            empty = np.zeros(1)
            a = sp.csr_matrix((1, 1))
            a.indptr = np.zeros(2, dtype=np.int32)
            a.indices = np.zeros(0, dtype=np.int32)
            self._call(-1, a, empty, empty.copy())
            self._pattern = None
            self._factored = None

    def __del__(self):
        try:
            self._release()
        except Exception:  # interpreter shutdown: MKL may be gone
            pass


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

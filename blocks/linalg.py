"""Small dense linear algebra by hand, for the compiled laws and kernels.

The matrices of the closed loop are tiny (at most 7 x 7): a call into BLAS or
LAPACK from numba (``A @ x``, ``np.linalg.solve``) costs 10-40 times the
arithmetic, so the laws use these loops instead.  Each is ``njit(cache=True,
_nrt=False)`` and callable from Python as well; none assumes a memory layout.

:func:`solve` and :func:`solve_matrix` are Gaussian elimination with partial
pivoting (a 1 x 1 system is a division); an exactly singular matrix raises
``numpy.linalg.LinAlgError`` as ``np.linalg.solve`` does, so the fallbacks of
the laws (:func:`posforce.blocks.force.z_m1`) still see it.

Every function writes its result into ``out`` (the solvers use a ``work`` matrix,
n x n, for the elimination) and returns nothing: nothing here allocates, so the
engine's kernels, which call these and run without numba's reference counting
(``_nrt=False``: on arrays this small the counting costs more than the
arithmetic), can, and these are compiled without it too (a function compiled with
it would count every array it is handed, whoever calls it).  ``out`` must not be
an input.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, _nrt=False)
def matvec(A: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """A x."""
    n, m = A.shape
    for i in range(n):
        acc = 0.0
        for j in range(m):
            acc += A[i, j] * x[j]
        out[i] = acc


@njit(cache=True, _nrt=False)
def matvec_t(A: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """A^T x."""
    n, m = A.shape
    for j in range(m):
        out[j] = 0.0
    for i in range(n):
        xi = x[i]
        for j in range(m):
            out[j] += A[i, j] * xi


@njit(cache=True, _nrt=False)
def matmat(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """A B."""
    n, m = A.shape
    p = B.shape[1]
    for i in range(n):
        for j in range(p):
            out[i, j] = 0.0
        for k in range(m):
            a = A[i, k]
            for j in range(p):
                out[i, j] += a * B[k, j]


@njit(cache=True, _nrt=False)
def _eliminate(A: np.ndarray, B: np.ndarray, U: np.ndarray) -> None:
    """Solve A X = B in place of B (n x m) by elimination with partial pivoting; U (n x n)
    is the work matrix A is copied into."""
    n = A.shape[0]
    m = B.shape[1]
    for i in range(n):
        for j in range(n):
            U[i, j] = A[i, j]
    for c in range(n):
        piv = c
        big = abs(U[c, c])
        for r in range(c + 1, n):
            if abs(U[r, c]) > big:
                big = abs(U[r, c])
                piv = r
        if big == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        if piv != c:
            for j in range(n):
                U[c, j], U[piv, j] = U[piv, j], U[c, j]
            for j in range(m):
                B[c, j], B[piv, j] = B[piv, j], B[c, j]
        inv = 1.0 / U[c, c]
        for r in range(c + 1, n):
            f = U[r, c] * inv
            if f != 0.0:
                for j in range(c + 1, n):
                    U[r, j] -= f * U[c, j]
                for j in range(m):
                    B[r, j] -= f * B[c, j]
    for c in range(n - 1, -1, -1):
        inv = 1.0 / U[c, c]
        for j in range(m):
            acc = B[c, j]
            for k in range(c + 1, n):
                acc -= U[c, k] * B[k, j]
            B[c, j] = acc * inv



@njit(cache=True, _nrt=False)
def solve_matrix(A: np.ndarray, B: np.ndarray, out: np.ndarray,
                 work: np.ndarray) -> None:
    """X with A X = B (n x n, n x m)."""
    n, m = B.shape
    if A.shape[0] != n or A.shape[1] != n:
        raise ValueError("solve_matrix: A must be square and match B")
    if n == 1:
        if A[0, 0] == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        for j in range(m):
            out[0, j] = B[0, j] / A[0, 0]
        return
    for i in range(n):
        for j in range(m):
            out[i, j] = B[i, j]
    _eliminate(A, out, work)


@njit(cache=True, _nrt=False)
def solve(A: np.ndarray, b: np.ndarray, out: np.ndarray,
          work: np.ndarray) -> None:
    """x with A x = b (n x n, n)."""
    n = b.shape[0]
    if A.shape[0] != n or A.shape[1] != n:
        raise ValueError("solve: A must be square and match b")
    if n == 1:
        if A[0, 0] == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        out[0] = b[0] / A[0, 0]
        return
    for i in range(n):
        out[i] = b[i]
    _eliminate(A, out.reshape((n, 1)), work)


__all__ = ["matmat", "matvec", "matvec_t", "solve", "solve_matrix"]

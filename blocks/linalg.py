"""Small dense linear algebra by hand, for the compiled laws and kernels.

The matrices of the closed loop are tiny (at most 7 x 7): a call into BLAS or
LAPACK from numba (``A @ x``, ``np.linalg.solve``) costs 10-40 times the
arithmetic, so the laws use these loops instead.  Each is ``njit(cache=True)``
and callable from Python as well; none assumes a memory layout.

:func:`solve` and :func:`solve_matrix` are Gaussian elimination with partial
pivoting (a 1 x 1 system is a division); an exactly singular matrix raises
``numpy.linalg.LinAlgError`` as ``np.linalg.solve`` does, so the fallbacks of
the laws (:func:`posforce.blocks.force.z_m1`) still see it.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x."""
    n, m = A.shape
    y = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(m):
            acc += A[i, j] * x[j]
        y[i] = acc
    return y


@njit(cache=True)
def matvec_t(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A^T x."""
    n, m = A.shape
    y = np.zeros(m)
    for i in range(n):
        xi = x[i]
        for j in range(m):
            y[j] += A[i, j] * xi
    return y


@njit(cache=True)
def matmat(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B."""
    n, m = A.shape
    p = B.shape[1]
    C = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            for j in range(p):
                C[i, j] += a * B[k, j]
    return C


@njit(cache=True)
def _eliminate(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve A X = B (B is n x m, a copy) in place by elimination with partial pivoting."""
    n = A.shape[0]
    m = B.shape[1]
    U = np.empty((n, n))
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
    return B


@njit(cache=True)
def solve_matrix(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """X with A X = B (n x n, n x m)."""
    n, m = B.shape
    if A.shape[0] != n or A.shape[1] != n:
        raise ValueError("solve_matrix: A must be square and match B")
    X = np.empty((n, m))
    if n == 1:
        if A[0, 0] == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        for j in range(m):
            X[0, j] = B[0, j] / A[0, 0]
        return X
    for i in range(n):
        for j in range(m):
            X[i, j] = B[i, j]
    return _eliminate(A, X)


@njit(cache=True)
def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b (n x n, n)."""
    n = b.shape[0]
    if A.shape[0] != n or A.shape[1] != n:
        raise ValueError("solve: A must be square and match b")
    if n == 1:
        if A[0, 0] == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        out = np.empty(1)
        out[0] = b[0] / A[0, 0]
        return out
    X = np.empty((n, 1))
    for i in range(n):
        X[i, 0] = b[i]
    return _eliminate(A, X)[:, 0].copy()


__all__ = ["matmat", "matvec", "matvec_t", "solve", "solve_matrix"]

"""Model in linearizing coordinates (13)-(14) and constrained dynamics (15)-(21), (23).

With w = (xi_1, q_r) and q_dot = T(q) w_dot, T = blockdiag(G R, I):
    M1 = T^T Q T,  C1 = T^T (C T + Q T_dot),  D1 = T^T D,  B1 = T^T [B 0; 0 I]
(the block forms of (14) follow by multiplying out).  With zeta the free part of
w and w_dot = L zeta_dot on the constraint surface (J_w L = 0):
    M_L = L^T M1 L,  C_L = L^T (M1 L_dot + C1 L),  D_L = L^T D1.
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp

from .lagrange import time_derivative


def velocity_map(G: sp.Matrix, R: sp.Matrix, p: int) -> sp.Matrix:
    """T(q) with q_dot = T w_dot (n+p x m+p)."""
    n, m = G.shape[0], R.shape[1]
    T = sp.zeros(n + p, m + p)
    T[:n, :m] = sp.simplify(G * R)
    T[n:, m:] = sp.eye(p)
    return T


def _maybe_expand(m: sp.Matrix, expand: bool) -> sp.Matrix:
    return m.applyfunc(sp.expand) if expand else m


def linearized(Q, C, D, B, T, q, dq, dw, expand: bool = True):
    """M1, C1, D1, B1 of (14) with all G_dot, R_dot terms (through T_dot).

    ``expand=False`` keeps the product forms (T^T Q T, ...), which generate
    several times faster numeric code; the expanded forms suit symbolic checks.
    """
    qdot = T * dw
    subs = dict(zip(dq, qdot, strict=True))
    Cw = C.xreplace(subs)
    Tdot = time_derivative(T, q, qdot)
    n, mu = B.shape
    p = T.shape[0] - n
    Bfull = sp.zeros(n + p, mu + p)
    Bfull[:n, :mu] = B
    Bfull[n:, mu:] = sp.eye(p)
    M1 = _maybe_expand(T.T * Q * T, expand)
    C1 = _maybe_expand(T.T * (Cw * T + Q * Tdot), expand)
    D1 = _maybe_expand(T.T * D, expand)
    B1 = _maybe_expand(T.T * Bfull, expand)
    return M1, C1, D1, B1, Tdot


def tangent_basis(Jw: sp.Matrix, free: Sequence[int], constrained: Sequence[int]) -> sp.Matrix:
    """L with w_dot = L zeta_dot and J_w L = 0 (17)-(18).

    zeta_dot = w_dot[free]; the constrained velocities solve J_w w_dot = 0.
    """
    nw = Jw.shape[1]
    J1 = Jw.extract(list(range(Jw.shape[0])), list(free))
    J2 = Jw.extract(list(range(Jw.shape[0])), list(constrained))
    if J2.det() == 0:
        raise ValueError("the constraint does not determine the constrained coordinates")
    S = -J2.LUsolve(J1)
    L = sp.zeros(nw, len(free))
    for col, i in enumerate(free):
        L[i, col] = 1
    for row, i in enumerate(constrained):
        L[i, :] = S[row, :].applyfunc(sp.simplify)
    return L


def reduced(M1, C1, D1, L, Ldot, expand: bool = True):
    """M_L, C_L, D_L of (21)."""
    ML = _maybe_expand(L.T * M1 * L, expand)
    CL = _maybe_expand(L.T * (M1 * Ldot + C1 * L), expand)
    DL = _maybe_expand(L.T * D1, expand)
    return ML, CL, DL

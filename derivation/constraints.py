"""Nonholonomic constraints (3), auxiliary velocities (9), linearizing output (11)-(12)
and the holonomic constraint (6)-(8).  Generic in the robot spec."""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp


def pfaffian_matrix(constraints: Sequence[sp.Expr], dq_m: sp.Matrix) -> sp.Matrix:
    """A(q_m) of (3): the constraints are A dq_m = 0."""
    return sp.Matrix([[sp.diff(c, v) for v in dq_m] for c in constraints])


def auxiliary_basis(
    A: sp.Matrix, auxiliary: Sequence[sp.Expr], dq_m: sp.Matrix
) -> sp.Matrix:
    """G(q_m) of (9): dq_m = G eta where eta are the given auxiliary velocities.

    Solves ``A dq_m = 0`` together with ``eta_i = auxiliary_i(dq_m)`` for dq_m.
    """
    eta = sp.Matrix(sp.symbols(f"eta1:{len(auxiliary) + 1}"))
    E = sp.Matrix([[sp.diff(c, v) for v in dq_m] for c in auxiliary])
    lhs = A.col_join(E)
    if lhs.shape[0] != lhs.shape[1]:
        raise ValueError(
            f"{A.shape[0]} constraints and {len(auxiliary)} auxiliary velocities "
            f"do not determine {len(dq_m)} platform velocities"
        )
    rhs = sp.zeros(A.shape[0], 1).col_join(eta)
    sol = lhs.LUsolve(rhs)
    G = sp.Matrix([[sp.simplify(sp.diff(s, ei)) for ei in eta] for s in sol])
    return G


def decoupling_matrix(h: sp.Matrix, q_m: sp.Matrix, G: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix]:
    """R of (12): xi1_dot = (dh/dq_m) G eta = R^-1 eta.  Returns (R, R^-1)."""
    Rinv = sp.simplify(h.jacobian(q_m) * G)
    # adjugate / determinant: each entry stays a polynomial in sin, cos over det,
    # with no removable 0/0 that a simplified general inverse can leave behind
    det = sp.trigsimp(sp.simplify(Rinv.det()))
    if det == 0:
        raise ValueError("the linearizing output is singular: det(dh/dq_m G) = 0")
    R = (Rinv.adjugate() / det).applyfunc(sp.simplify)
    return R, Rinv


def holonomic(phi: sp.Matrix, q: sp.Matrix) -> sp.Matrix:
    """J = d phi / d q of (8)."""
    return phi.jacobian(q)

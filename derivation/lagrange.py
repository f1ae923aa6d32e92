"""Lagrangian mechanics from body data: Q(q), C(q, dq) by Christoffel symbols, D(q).

Generic: knows nothing of the robot beyond the :class:`~derivation.robot.Body`
list it is given.  Equation (1) of the paper, without constraints:
``Q(q) ddq + C(q, dq) dq + D(q) = generalized forces``.
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp

from .robot import Body


def time_derivative(expr: sp.MatrixBase | sp.Expr, q: sp.Matrix, qdot: sp.Matrix):
    """d/dt of an expression of q along q_dot: sum_i d(expr)/dq_i * qdot_i."""
    if isinstance(expr, sp.MatrixBase):
        out = sp.zeros(*expr.shape)
        for qi, vi in zip(q, qdot, strict=True):
            if vi != 0:
                out += expr.diff(qi) * vi
        return out
    return sum((sp.diff(expr, qi) * vi for qi, vi in zip(q, qdot, strict=True)), sp.S.Zero)


def kinetic_energy(bodies: Sequence[Body], q: sp.Matrix, dq: sp.Matrix) -> sp.Expr:
    """T = sum 1/2 m |r_dot|^2 + r_dot . (R_dot h) + 1/2 tr(R_dot J R_dot^T)."""
    total = sp.S.Zero
    for body in bodies:
        rd = time_derivative(body.origin, q, dq)
        Rd = time_derivative(body.rotation, q, dq)
        total += body.mass * (rd.T * rd)[0] / 2
        total += (rd.T * Rd * body.first_moment)[0]
        total += (Rd * body.second_moment * Rd.T).trace() / 2
    return sp.expand(total)


def potential_energy(bodies: Sequence[Body], gravity: sp.Matrix) -> sp.Expr:
    """V = - g_vec . (m r + R h), summed over the bodies."""
    total = sp.S.Zero
    for body in bodies:
        com_moment = body.mass * body.origin + body.rotation * body.first_moment
        total -= (gravity.T * com_moment)[0]
    return sp.expand(total)


def inertia_matrix(T: sp.Expr, dq: sp.Matrix) -> sp.Matrix:
    """Q = d^2 T / d dq^2 (T is a quadratic form in dq)."""
    n = len(dq)
    return sp.Matrix(n, n, lambda i, j: sp.expand(sp.diff(T, dq[i], dq[j])))


def coriolis_matrix(Q: sp.Matrix, q: sp.Matrix, dq: sp.Matrix) -> sp.Matrix:
    """C from the Christoffel symbols of the first kind, so that Q_dot - 2C is skew.

    C_kj = sum_i 1/2 (dQ_kj/dq_i + dQ_ki/dq_j - dQ_ij/dq_k) dq_i
    """
    n = len(q)
    dQ = [Q.diff(qi) for qi in q]
    C = sp.zeros(n, n)
    for k in range(n):
        for j in range(n):
            C[k, j] = sp.expand(
                sum(
                    (dQ[i][k, j] + dQ[j][k, i] - dQ[k][i, j]) * dq[i] / 2
                    for i in range(n)
                )
            )
    return C


def gravity_vector(V: sp.Expr, q: sp.Matrix) -> sp.Matrix:
    """D = dV/dq."""
    return sp.Matrix([sp.expand(sp.diff(V, qi)) for qi in q])

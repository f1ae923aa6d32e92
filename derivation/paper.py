"""The paper's printed equations of section 5, transcribed VERBATIM as SymPy data.

Nothing here is derived or corrected: every entry is what the print shows,
typos and all, so that :mod:`verification.paper_check` can compare it with the
first-principles derivation of :mod:`derivation.model`.  Where the print is
ambiguous the reading taken is stated in a comment (and in :data:`NOTES`).

Notation exactly as defined below (40) of the paper::

    c0 = cos(theta), s0 = sin(theta), c1 = cos(q1), s1 = sin(q1),
    c2 = cos(q2), s2 = sin(q2), c01 = cos(theta + q1), s01 = sin(theta + q1),
    a = m2 l2 / 2, b = m2 l2^2 / 3   (kept as the symbols robot.a, robot.b)

The printed G of (45) uses capital ``L`` and ``R`` where the platform
half-width ``l`` and wheel radius ``r`` are meant; they are transcribed as the
separate symbols :data:`L_print` and :data:`R_print` (named "L" and "R").

Entry names are the matrix letter with 1-based row and column, ``"Q13"``;
vectors use one index, ``"D7"``.  :data:`PRINTED` is keyed by equation:

========  ===================================================================
``"40"``  Q, all 49 entries (the printed zero pattern included)
``"41"``  C, all 49 entries (the printed zero pattern included)
``"D"``   D, the gravity vector printed (unnumbered) below (41), as 7 entries
``"42"``  A, the Pfaffian matrix of (42), 3x5
``"45"``  G, 5x2 (with L_print, R_print)
``"46"``  R, 2x2, and ``"det R"``: the printed claim det R = 1/e
``"48"``  J_zeta, 1x4
========  ===================================================================

:data:`STATEMENTS` holds the printed statements that are not matrix entries (the
block formulas of (10) and (14), the relations (18)-(34)) as text in a small matrix
notation, :data:`SOURCES` the statement each one says it comes from, and
:data:`NOTES` the readings taken of ambiguous places; the paper check reads all
of them from here.
"""

from __future__ import annotations

import sympy as sp

from .robot import a, b, d, dq, e, g, l, l1, l2, m1, m2, q, r, theta

x, y, _th, phi_l, phi_r, q1, q2 = q
dx, dy, dth, dphi_l, dphi_r, dq1, dq2 = dq

# ------------------------------------------------------------ printed notation
c0, s0 = sp.cos(theta), sp.sin(theta)
c1, s1 = sp.cos(q1), sp.sin(q1)
c2, s2 = sp.cos(q2), sp.sin(q2)
c01, s01 = sp.cos(theta + q1), sp.sin(theta + q1)

#: the capital symbols printed in (45) (meant: l and r)
L_print = sp.Symbol("L", positive=True)
R_print = sp.Symbol("R", positive=True)

#: readings of ambiguous places in the print: {equation: {entry: note}}
NOTES: dict[str, dict[str, str]] = {
    "40": {
        "Q13": "printed once as 'Q13 = Q31 = ...'; transcribed for both positions",
    },
    "41": {
        "C23": (
            "printed '-(m1+m2)ds0 - as01c2)dtheta - as01c2 dq1 - c01s2 dq2': the opening "
            "parenthesis is missing; read, by analogy with C13, as "
            "(-(m1+m2) d s0 - a s01 c2) dtheta. The last term is printed without the factor a "
            "and is transcribed so."
        ),
        "C33": "the factor (c01 c0 - s01 s0) is transcribed as printed (it is cos(2 theta + q1))",
    },
    "D": {
        "D7": (
            "printed as the 2-block vector (0, D_a) with a scalar D_a = -m2 (l2/2) g c2 where "
            "the q_r block has two entries; gravity cannot act on the yaw joint q1, so D_a is "
            "read as D7 (the q2 entry) and D6 = 0"
        ),
    },
    "45": {
        "G31": "printed with a capital L (meant: l, the wheel half-track)",
        "G42": "printed with a capital R (meant: r, the wheel radius)",
    },
    "46": {
        "det R": "printed claim below (46): det R(q_m) = 1/e != 0",
    },
    "48": {
        "J14": "printed 'l2 cos q2' (J_zeta, d phi / d(xi1, q_r))",
    },
}


def _full(prefix: str, rows: int, cols: int, nonzero: dict[str, sp.Expr]) -> dict[str, sp.Expr]:
    """All entries of a rows x cols matrix, zeros where nothing is printed."""
    out = {}
    for i in range(1, rows + 1):
        for j in range(1, cols + 1):
            name = f"{prefix}{i}{j}"
            out[name] = sp.sympify(nonzero.get(name, 0))
    unknown = set(nonzero) - set(out)
    if unknown:
        raise ValueError(f"entries outside the matrix: {sorted(unknown)}")
    return out


# ------------------------------------------------------------ (40) inertia Q
_Q13 = -a * s0 * c2 - (m1 + m2) * d * s0
_Q16 = -a * s0 * c2
_Q17 = -a * c0 * s2
_Q23 = a * c0 + (m1 + m2) * d * c0
_Q26 = a * c0 * c2
_Q27 = -a * s0 * s2
_Q36 = b * c2**2 + a * d * c1 * c2
_Q37 = -a * d * s1 * s2
Q_PRINTED = _full("Q", 7, 7, {
    "Q11": m1 + m2,
    "Q13": _Q13, "Q31": _Q13,  # Q13 = Q31
    "Q16": _Q16, "Q61": _Q16,  # Q16 = Q61
    "Q17": _Q17, "Q71": _Q17,  # Q17 = Q71
    "Q22": m1 + m2,
    "Q23": _Q23, "Q32": _Q23,  # Q23 = Q32
    "Q26": _Q26, "Q62": _Q26,  # Q26 = Q62
    "Q27": _Q27, "Q72": _Q27,  # Q27 = Q72
    # printed with m2 l2 (not a) in the third term
    "Q33": sp.Rational(1, 2) * m1 * l1 * d * s0 * c0 + b * c2**2 + m2 * l2 * d * c1 * c2
    + m2 * d**2,
    "Q36": _Q36, "Q63": _Q36,  # Q36 = Q63
    "Q37": _Q37, "Q73": _Q37,  # Q37 = Q73
    "Q66": b * c2**2,
    "Q77": b,
})

# ------------------------------------------------------------ (41) Coriolis C
_k1 = sp.Rational(1, 4) * m1 * l1  # the printed m1 l1 / 4
C_PRINTED = _full("C", 7, 7, {
    "C13": -((m1 + m2) * d * c0 + a * c01 * c2) * dth - a * c01 * c2 * dq1
    + a * s01 * s2 * dq2,
    "C16": -a * c01 * c2 * dth - a * c01 * c2 * dq1 + a * s01 * s2 * dq2,
    "C17": a * s01 * s2 * dth + a * s01 * s2 * dq1 - a * c01 * c2 * dq2,
    # unbalanced parenthesis in the print, read as (-(m1+m2) d s0 - a s01 c2) dtheta;
    # the last term "- c01 s2 dq2" is printed WITHOUT the factor a (kept so)
    "C23": (-(m1 + m2) * d * s0 - a * s01 * c2) * dth - a * s01 * c2 * dq1 - c01 * s2 * dq2,
    "C26": -a * s01 * c2 * dth - a * s01 * c2 * dq1 - a * c01 * s2 * dq2,
    "C27": -a * c01 * s2 * dth - a * c01 * s2 * dq1 - a * s01 * c2 * dq2,
    "C33": _k1 * d * (c01 * c0 - s01 * s0) * dth
    - (a * d * c2 * s1 + _k1 * d * s0 * s01) * dq1
    - (a * d * c1 * s2 + b * c2 * s2) * dq2,
    "C36": -(a * d * s1 * c2 + _k1 * d * s01 * s0) * dth - a * d * c2 * s1 * dq1
    - (a * d * c1 + b * c2) * s2 * dq2,
    "C37": -(a * d * c1 + b * c2) * s2 * dth - (a * d * c1 + b * c2) * s2 * dq1
    - a * d * c2 * s1 * dq2,
    # printed "(adc2s1 + m1l1/4 s0s01)": no factor d on the m1 l1 term (kept so)
    "C63": (a * d * c2 * s1 + _k1 * s0 * s01) * dth - b * s2 * c2 * dq2,
    "C66": -b * s2 * c2 * dq2,
    "C67": -b * s2 * c2 * dth - b * s2 * c2 * dq1,
    "C73": (a * d * s2 * c1 + b * c2 * s2) * dth + b * c2 * s2 * dq1,
    "C76": b * s2 * c2 * dth + b * s2 * c2 * dq1,
})

# ------------------------------------------------------------ D (below (41))
#: the printed D_a (a scalar)
D_A_PRINTED = -m2 * l2 / 2 * g * c2
# (0, D_a): five platform zeros, then the q_r block read as (0, D_a) -- see NOTES["D"]
D_PRINTED = {f"D{i}": sp.S.Zero for i in range(1, 8)}
D_PRINTED["D7"] = D_A_PRINTED

# ------------------------------------------------------------ (42) Pfaffian A
A_PRINTED = _full("A", 3, 5, {
    "A11": sp.sin(theta), "A12": -sp.cos(theta),
    "A21": sp.cos(theta), "A22": sp.sin(theta), "A23": -l, "A24": -r,
    "A31": sp.cos(theta), "A32": sp.sin(theta), "A33": l, "A35": -r,
})

# ------------------------------------------------------------ (45) G
G_PRINTED = _full("G", 5, 2, {
    "G11": sp.cos(theta), "G12": sp.cos(theta),
    "G21": sp.sin(theta), "G22": sp.sin(theta),
    "G31": 1 / L_print, "G32": -1 / L_print,  # capital L as printed
    "G42": 2 / R_print,  # capital R as printed
    "G51": 2 / R_print,
})

# ------------------------------------------------------------ (46) R and det R
R_PRINTED = _full("R", 2, 2, {
    "R11": sp.cos(theta), "R12": sp.sin(theta),
    "R21": -sp.sin(theta) / e, "R22": sp.cos(theta) / e,
})
#: the printed claim det R(q_m) = 1/e
DET_R_PRINTED = 1 / e

# ------------------------------------------------------------ (48) J_zeta
J_PRINTED = _full("J", 1, 4, {"J14": l2 * sp.cos(q2)})

#: all printed entries, keyed by equation then entry name
PRINTED: dict[str, dict[str, sp.Expr]] = {
    "40": Q_PRINTED,
    "41": C_PRINTED,
    "D": D_PRINTED,
    "42": A_PRINTED,
    "45": G_PRINTED,
    "46": {**R_PRINTED, "det R": DET_R_PRINTED},
    "48": J_PRINTED,
}

_SHAPES = {"40": ("Q", 7, 7), "41": ("C", 7, 7), "D": ("D", 7, 1), "42": ("A", 3, 5),
           "45": ("G", 5, 2), "46": ("R", 2, 2), "48": ("J", 1, 4)}


def matrix_shape(equation: str) -> tuple[str, int, int]:
    """(letter, rows, cols) of the printed matrix of an equation."""
    return _SHAPES[equation]


def entry_name(equation: str, i: int, j: int = 0) -> str:
    """Entry name for 0-based (i, j): ``"Q13"`` for ("40", 0, 2), ``"D7"`` for ("D", 6)."""
    letter, _, cols = _SHAPES[equation]
    return f"{letter}{i + 1}" if cols == 1 else f"{letter}{i + 1}{j + 1}"


# ------------------------------------------------------------ printed statements
#: The printed statements of sections 2-4 that are not entries of a matrix: block
#: formulas of (10) and (14) and the relations (18)-(34), VERBATIM, as
#: ``{(equation, entry): (left side, right side)}`` in a small matrix notation that
#: :mod:`verification.paper_check` evaluates numerically: names, ``@`` (matrix
#: product), ``*`` (by a scalar), ``+``, ``-``, ``.T`` (transpose), ``inv(...)``.
#:
#: Vocabulary (the paper's symbols; the checker gives each a value):
#:   Qv, Qva, Qav, Qa / Cv, Cva, Cav, Ca  blocks of Q (40) and C (41), platform first
#:   G, Gdot, R, Rdot, B                    (45), (46), their time derivatives, B of (2)
#:   Da                                     the q_r block of D
#:   M_11 .. C_22, B_11                     blocks of the model (10) in (eta, q_r_dot)
#:   M1_11 .. C1_22, D1_1, D1_2, B1_11      blocks of M1, C1, D1, B1 of (14)
#:   M1, C1, D1, B1, Jw (= J_xi), L, Z      the matrices of (13)-(23) at the point
#:   dzeta, ddzeta, dw, ddw                 zeta_dot, zeta_ddot, w_dot, w_ddot
#:   u, u_p, u_f, lambda_h, lambda_d        input, its position part (24), force part,
#:                                          contact force, desired force
#:   e_lambda, e_w, de_w, dde_w, ddw_des    lambda_h - lambda_d, w - w_d and its
#:                                          derivatives, w_d_ddot
#:   Kf, K0, K1                             the (scalar) gains of (26); I the identity
#:   C_L, Jdot_dw                           C_L of (21) and J_xi_dot w_dot as derived; 0
#:
#: Readings: (19)'s "C1 zeta_dot" and (21)'s "C_L = L^T C1" are transcribed as
#: printed (their dimensions do not match); (23)'s "(J M1^-1 J)^-1" likewise.
STATEMENTS: dict[tuple[str, str], tuple[str, str]] = {
    ("10", "M block 11"): ("M_11", "G.T @ Qv @ G"),
    ("10", "M block 12"): ("M_12", "G.T @ Qva"),
    ("10", "M block 21"): ("M_21", "Qav @ G"),
    ("10", "M block 22"): ("M_22", "Qa"),
    ("10", "C block 11"): ("C_11", "G.T @ (Cv @ G + Qv @ Gdot)"),
    ("10", "C block 12"): ("C_12", "G.T @ Cva"),
    ("10", "C block 21"): ("C_21", "Cav @ Gdot + Qav @ G"),
    ("10", "C block 22"): ("C_22", "Ca"),
    ("10", "B block 11"): ("B_11", "G.T @ B"),
    ("14", "M1 block 11"): ("M1_11", "R.T @ G.T @ Qv @ G @ R"),
    ("14", "M1 block 12"): ("M1_12", "R.T @ G.T @ Qva"),
    ("14", "M1 block 21"): ("M1_21", "Qav @ G @ R"),
    ("14", "M1 block 22"): ("M1_22", "Qa"),
    ("14", "C1 block 11"): ("C1_11", "R.T @ G.T @ (Cv @ G @ R + Qv @ (Gdot @ R + G @ Rdot))"),
    ("14", "C1 block 12"): ("C1_12", "R.T @ G.T @ Cva"),
    ("14", "C1 block 21"): ("C1_21", "Cav @ G @ R + Qav @ (G @ Rdot + Gdot @ R)"),
    ("14", "C1 block 22"): ("C1_22", "Ca"),
    ("14", "D1 block 1"): ("D1_1", "0"),
    ("14", "D1 block 2"): ("D1_2", "Da"),
    ("14", "B1 block 11"): ("B1_11", "R.T @ G.T @ B"),
    ("18", "L^T J_xi^T"): ("L.T @ Jw.T", "0"),
    ("19", "reduced dynamics"): ("M1 @ L @ ddzeta + C1 @ dzeta + D1", "B1 @ u + Jw.T @ lambda_h"),
    ("21", "C_L"): ("C_L", "L.T @ C1"),
    ("22", "Jdot_xi w_dot on the constraint"): ("Jdot_dw", "0"),
    ("23", "Z"): ("Z", "inv(Jw @ inv(M1) @ Jw) @ Jw @ inv(M1)"),
    ("23", "lambda_h"): ("lambda_h", "Z @ (C1 @ dw + D1 - B1 @ u)"),
    ("33", "lambda_h rewritten"): ("lambda_h", "-(Z @ M1 @ ddw) + u_f"),
    ("33", "lambda_h"): ("lambda_h", "-(Z @ M1 @ ddw) + Z @ M1 @ (ddw_des - K1 * de_w - K0 * e_w)"
                         " + lambda_d - Kf * e_lambda"),
    ("34", "force error"): ("(1 + Kf) * e_lambda", "-(Z @ M1 @ (dde_w + K1 * de_w + K0 * e_w))"),
}

#: the statement each one says it is obtained from ("(23) can be rewritten as ...");
#: the correction search may borrow that statement's right side, with the position
#: part u_p of the input (24) in place of u
SOURCES: dict[tuple[str, str], tuple[str, str]] = {
    ("33", "lambda_h rewritten"): ("23", "lambda_h"),
    ("33", "lambda_h"): ("23", "lambda_h"),
    ("34", "force error"): ("23", "lambda_h"),
}

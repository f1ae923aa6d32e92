"""Which matrices are generated, grouped into bundles that share subexpressions.

Imports SymPy; used only when the on-disk cache misses.
"""

from __future__ import annotations

import sympy as sp

from . import robot
from .model import SymbolicModel, zr_d, zr_dd


def bundles(model: SymbolicModel) -> dict:
    """The generated functions of the numeric model (see ``numeric.NumericModel``)."""
    M = model
    qa = ("q", list(M.q))
    dqa = ("dq", list(M.dq))
    ddqa = ("ddq", list(M.ddq))
    dwa = ("dw", list(M.dw))
    pa = ("p", M.parameter_symbols)
    zda = ("zr_d", list(zr_d))
    zdda = ("zr_dd", list(zr_dd))
    phi = M.phi
    names = [s.name for s in M.q]
    q2r = sp.Matrix([M.q[names.index(c)] for c in M.inputs.constrained])
    dphi_dq2r = phi.jacobian(q2r)
    # the allocation (24): u = u_p - B1^-1 J_w^T u_f (B1 is kinematic and small)
    B1inv_JwT = M.B1.LUsolve(M.Jw.T).applyfunc(sp.simplify)
    power = M.dq.T * (M.Q * M.ddq + M.C * M.dq + M.D)
    energy_rate = sum(M.kinetic.diff(v) * acc for v, acc in zip(M.dq, M.ddq, strict=True)) + sum(
        (M.kinetic + M.potential).diff(c) * v for c, v in zip(M.q, M.dq, strict=True)
    )
    return {
        "generalized": ([qa, dqa, pa], [("Q", M.Q), ("C", M.C), ("D", M.D)]),
        "energy": ([qa, dqa, ddqa, pa], [
            ("kinetic", sp.Matrix([M.kinetic])), ("potential", sp.Matrix([M.potential])),
            ("dE", sp.Matrix([energy_rate])), ("power", power),
        ]),
        "platform": ([qa, pa], [("A", M.A), ("G", M.G), ("R", M.R), ("dh", M.dh)]),
        "kinematics": ([qa, pa], [("w", M.w), ("T", M.T), ("W", M.W),
                                  ("tip", robot.tip_position())]),
        "drawing": ([qa, pa], list(robot.drawing_points().items())),
        "plant": ([qa, dwa, pa], [
            ("T", M.T), ("M1", M.M1), ("n1", M.C1 * M.dw + M.D1), ("B1", M.B1),
            ("phi", phi), ("Jw", M.Jw), ("Jwdot_dw", M.Jw_dot_dw),
        ]),
        "linearized": ([qa, dwa, pa], [("M1", M.M1), ("C1", M.C1), ("D1", M.D1),
                                       ("B1", M.B1), ("Jw", M.Jw), ("J", M.J)]),
        "reduced": ([qa, dwa, pa], [("ML", M.ML), ("CL", M.CL), ("DL", M.DL), ("L", M.L)]),
        "position": ([qa, dwa, zda, zdda, pa], [
            ("known", M.known), ("Y", M.Y, "matrix"), ("LtB1", M.L.T * M.B1)]),
        "force": ([qa, pa], [("M1", M.M1), ("Jw", M.Jw), ("B1inv_JwT", B1inv_JwT, "matrix"),
                             ("w", M.w)]),
        "allocation": ([qa, pa], [("B1inv_JwT", B1inv_JwT, "matrix")]),
        "zeta": ([qa, pa], [("w", M.w)]),
        "tangent": ([qa, dwa, pa], [("phi", phi), ("dphi", dphi_dq2r, "matrix"), ("L", M.L),
                                    ("Ldot", M.Ldot)]),
    }

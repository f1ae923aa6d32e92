"""The position controller (block ``position``): Sadegh-Horowitz law (25), adaptive (35).

    e = zeta - zeta_d,  zeta_r_d = zeta_d_d - Lambda e,  s = e_d + Lambda e
    L^T B1 u_p = M_L zeta_r_dd + C_L zeta_r_d + D_L - K_d s - K_p e        (25)
               = known + Y a_hat - K_d s - K_p e                            (35)

with the model part written as known + Y a (:mod:`derivation.regressor`); in the
nonadaptive case a holds the true values.  u_p is zero on the input channels of
the constrained coordinates (section 3) and solves (25) on the others.

States  : none
Inputs  : q[7], dw[4], zeta_d[3], dzeta_d[3], ddzeta_d[3] (and a_hat[n_a] if adaptive)
Outputs : u_p[4], e[3], s[3] (and Ys[n_a] = Y^T s, the adaptation's drive, if adaptive)
Params  : pos_Kp, pos_Kd, pos_Lambda (3x3), pos_model_p (the controllers' model parameters)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..derivation import NumericModel
from ..derivation.symbolic import casadi_model
from .ports import Law, ParamLayout, Ports, block

#: the prefix of the block's parameter names (python-control passes every block the
#: union of all blocks' parameters)
PREFIX = "pos_"


def sliding_variables(e, de, dzeta_d, ddzeta_d, Lambda):
    """The reference velocity, its derivative and the sliding variable of (25):
    zeta_r_d = zeta_d_d - Lambda e,  zeta_r_dd = zeta_d_dd - Lambda e_d,  s = e_d + Lambda e."""
    Le = ca.mtimes(Lambda, e)
    return dzeta_d - Le, ddzeta_d - ca.mtimes(Lambda, de), de + Le


def position_law(known, Y, a, e, s, Kp, Kd):
    """The Sadegh-Horowitz law (25), (35): L^T B1 u_p = known + Y a - K_d s - K_p e.

    ``known + Y a`` is M_L zeta_r_dd + C_L zeta_r_d + D_L written linearly in the
    parameters a (the true values in (25), the estimate a_hat in (35)).
    """
    return known + ca.mtimes(Y, a) - ca.mtimes(Kd, s) - ca.mtimes(Kp, e)


def lyapunov(ML, s, e, Kp, a_tilde=None, Gamma_inv=None):
    """V = 1/2 s^T M_L s + 1/2 e^T K_p e of (27); with a_tilde = a_hat - a, V_a of (37)
    (plus 1/2 a_tilde^T Gamma^-1 a_tilde).  CasADi expressions or numbers alike."""
    V = 0.5 * ca.mtimes([s.T, ML, s]) + 0.5 * ca.mtimes([e.T, Kp, e])
    if a_tilde is not None and Gamma_inv is not None and a_tilde.numel():
        V = V + 0.5 * ca.mtimes([a_tilde.T, Gamma_inv, a_tilde])
    return V


def lyapunov_value(ML, s, e, Kp, a_tilde=None, Gamma_inv=None) -> float:
    """:func:`lyapunov` of numeric arrays, as a float."""
    def dm(v):
        return ca.DM(np.asarray(v, dtype=float))

    at = None if a_tilde is None else dm(np.atleast_1d(a_tilde))
    gi = None if Gamma_inv is None else dm(np.atleast_2d(Gamma_inv))
    return float(lyapunov(dm(ML), dm(s), dm(e), dm(Kp), at, gi))


def position_ports(na: int, adaptive: bool) -> tuple[Ports, Ports]:
    """The controller's input and output ports (see the module docstring)."""
    inp = Ports(("q", 7), ("dw", 4), ("zeta_d", 3), ("dzeta_d", 3), ("ddzeta_d", 3),
                ("a_hat", na if adaptive else 0))
    out = Ports(("u_p", 4), ("e", 3), ("s", 3), ("Ys", na if adaptive else 0))
    return inp, out


def position_law_function(model: NumericModel, adaptive: bool) -> Law:
    """The position controller's output Function for the model's structure."""
    cm = casadi_model(model)
    free = model.free_w
    a_true = model.theta_vector()
    na = len(a_true)
    # input channels acting on unconstrained coordinates: u = (u_m, u_r) lines up with
    # w = (xi_1, q_r), so channel i drives w_i
    channels = [c for c in range(4) if c not in model.constrained_w]
    inp, _ = position_ports(na, adaptive)
    layout = ParamLayout(("pos_Kp", (3, 3)), ("pos_Kd", (3, 3)), ("pos_Lambda", (3, 3)),
                         (PREFIX + "model_p", (model.p.size,)))

    def out(t, x, u, P):
        U = inp.split(u)
        p = P[PREFIX + "model_p"]
        q, dw = U["q"], U["dw"]
        (w,) = cm.call("zeta", q, p)
        e = ca.vertcat(*[w[i] for i in free]) - U["zeta_d"]
        de = ca.vertcat(*[dw[i] for i in free]) - U["dzeta_d"]
        dzr, ddzr, s = sliding_variables(e, de, U["dzeta_d"], U["ddzeta_d"], P["pos_Lambda"])
        known, Y, LtB1 = cm.call("position", q, dw, dzr, ddzr, p)
        a = U["a_hat"] if adaptive else ca.DM(a_true)
        tau = position_law(known, Y, a, e, s, P["pos_Kp"], P["pos_Kd"])
        up_c = ca.solve(LtB1[:, channels], tau)
        up = [ca.SX(0.0)] * 4
        for n, c in enumerate(channels):
            up[c] = up_c[n]
        parts = [ca.vertcat(*up), e, s]
        if adaptive:
            parts.append(ca.mtimes(Y.T, s))
        return ca.vertcat(*parts)

    return Law.build("position", 0, inp.size, layout, out)


def position_controller(model: NumericModel, Kp, Kd, Lambda, *, adaptive: bool = False,
                        name: str = "position"):
    """The position controller (see the module docstring).

    Parameters
    ----------
    model : the controller's model; its unknown parameters are replaced by
        a_hat in the adaptive case.
    """
    na = len(model.theta_vector())
    inp, out = position_ports(na, adaptive)
    sys = block(position_law_function(model, adaptive), name=name, inputs=inp.labels,
                outputs=out.labels,
                params={"pos_Kp": np.asarray(Kp, float), "pos_Kd": np.asarray(Kd, float),
                        "pos_Lambda": np.asarray(Lambda, float),
                        PREFIX + "model_p": np.asarray(model.p, dtype=float)},
                feedthrough=True)
    return sys

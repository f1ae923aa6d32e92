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
Params  : pos_Kp, pos_Kd, pos_Lambda (3x3)
"""

from __future__ import annotations

import numpy as np

from ..derivation import NumericModel
from .ports import block, index, vec


def position_controller(model: NumericModel, Kp, Kd, Lambda, *, adaptive: bool = False,
                        name: str = "position"):
    """The position controller (see the module docstring).

    Parameters
    ----------
    model : the controller's model; its unknown parameters are replaced by
        a_hat in the adaptive case.
    """
    fn_w, fn_pos = model.fn.zeta, model.fn.position
    p = model.p
    free = index(model.free_w)
    a_true = model.theta_vector()
    na = len(a_true)
    # input channels acting on unconstrained coordinates: u = (u_m, u_r) lines up with
    # w = (xi_1, q_r), so channel i drives w_i
    channels = index([c for c in range(4) if c not in model.constrained_w])

    def outfcn(t, x, u, params):
        q, dw = u[:7], u[7:11]
        zd, dzd, ddzd = u[11:14], u[14:17], u[17:20]
        Lam = params["pos_Lambda"]
        w = fn_w(q, p)[0]
        e = w[free] - zd
        de = dw[free] - dzd
        dzr = dzd - Lam @ e
        ddzr = ddzd - Lam @ de
        s = de + Lam @ e
        known, Y, LtB1 = fn_pos(q, dw, dzr, ddzr, p)
        a = u[20:20 + na] if adaptive else a_true
        tau = known + Y @ a - params["pos_Kd"] @ s - params["pos_Kp"] @ e
        up = np.zeros(4)
        up[channels] = np.linalg.solve(LtB1[:, channels], tau)
        if adaptive:
            return np.concatenate((up, e, s, Y.T @ s))
        return np.concatenate((up, e, s))

    inputs = vec("q", 7) + vec("dw", 4) + vec("zeta_d", 3) + vec("dzeta_d", 3) + vec("ddzeta_d", 3)
    outputs = vec("u_p", 4) + vec("e", 3) + vec("s", 3)
    if adaptive:
        inputs += vec("a_hat", na)
        outputs += vec("Ys", na)
    return block(None, outfcn, name=name, inputs=inputs, outputs=outputs,
                 params={"pos_Kp": np.asarray(Kp, float), "pos_Kd": np.asarray(Kd, float),
                         "pos_Lambda": np.asarray(Lambda, float)},
                 feedthrough=True)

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
from numba import njit

from ..derivation import NumericModel
from .kernels import fn, kernels, model_kernel
from .linalg import matvec, matvec_t, solve
from .ports import Ports, block, f64

EMPTY = np.zeros(0)


@njit(cache=True)
def sliding_variables(e: np.ndarray, de: np.ndarray, dzeta_d: np.ndarray,
                      ddzeta_d: np.ndarray, Lambda: np.ndarray):
    """The reference velocity, its derivative and the sliding variable of (25).

    zeta_r_d = zeta_d_d - Lambda e,  zeta_r_dd = zeta_d_dd - Lambda e_d,  s = e_d + Lambda e.

    Returns
    -------
    (dzeta_r, ddzeta_r, s)
    """
    Le = matvec(Lambda, e)
    return dzeta_d - Le, ddzeta_d - matvec(Lambda, de), de + Le


@njit(cache=True)
def position_law(known: np.ndarray, Y: np.ndarray, a: np.ndarray, e: np.ndarray,
                 s: np.ndarray, Kp: np.ndarray, Kd: np.ndarray) -> np.ndarray:
    """The Sadegh-Horowitz law (25), (35): L^T B1 u_p = known + Y a - K_d s - K_p e.

    ``known + Y a`` is M_L zeta_r_dd + C_L zeta_r_d + D_L written linearly in the
    parameters a (the true values in (25), the estimate a_hat in (35)).
    """
    return known + matvec(Y, a) - matvec(Kd, s) - matvec(Kp, e)


@njit(cache=True)
def lyapunov(ML: np.ndarray, s: np.ndarray, e: np.ndarray, Kp: np.ndarray,
             a_tilde: np.ndarray | None = None, Gamma_inv: np.ndarray | None = None) -> float:
    """V = 1/2 s^T M_L s + 1/2 e^T K_p e of (27); with a_tilde = a_hat - a, V_a of (37)
    (plus 1/2 a_tilde^T Gamma^-1 a_tilde)."""
    V = 0.5 * s @ ML @ s + 0.5 * e @ Kp @ e
    if a_tilde is not None and Gamma_inv is not None:
        if a_tilde.size:
            V += 0.5 * a_tilde @ Gamma_inv @ a_tilde
    return float(V)


@model_kernel
def lyapunov_at(q, s, e, Kp, a_tilde, Gamma_inv, p):
    """:func:`lyapunov` at configuration q, with M_L of the model ``p``."""
    ML = fn.reduced(q, np.zeros(4), p)[0]
    return lyapunov(ML, s, e, Kp, a_tilde, Gamma_inv)


def position_ports(na: int, adaptive: bool) -> tuple[Ports, Ports]:
    """The controller's input and output ports (see the module docstring)."""
    inp = Ports(("q", 7), ("dw", 4), ("zeta_d", 3), ("dzeta_d", 3), ("ddzeta_d", 3),
                ("a_hat", na if adaptive else 0))
    out = Ports(("u_p", 4), ("e", 3), ("s", 3), ("Ys", na if adaptive else 0))
    return inp, out


@model_kernel
def position_out(t, x, u, P):
    """The position controller's kernel: e, s of (25), then (25)/(35) solved for u_p on
    the channels of the unconstrained coordinates."""
    inp, outp, p, Kp, Kd, Lambda, a_true, free, channels, adaptive = P
    i_q, i_dw, i_zd, i_dzd, i_ddzd, i_a = inp
    o_up, o_e, o_s, o_ys = outp
    q = np.ascontiguousarray(u[i_q[0]:i_q[1]])
    dw = np.ascontiguousarray(u[i_dw[0]:i_dw[1]])
    dzd = np.ascontiguousarray(u[i_dzd[0]:i_dzd[1]])
    e = fn.zeta(q, p)[0][free] - u[i_zd[0]:i_zd[1]]
    de = dw[free] - dzd
    dzr, ddzr, s = sliding_variables(e, de, dzd, np.ascontiguousarray(u[i_ddzd[0]:i_ddzd[1]]),
                                     Lambda)
    known, Y, LtB1 = fn.position(q, dw, dzr, ddzr, p)
    if adaptive:
        a = np.ascontiguousarray(u[i_a[0]:i_a[1]])
    else:
        a = a_true
    tau = position_law(known, Y, a, e, s, Kp, Kd)
    y = np.zeros(o_ys[1])
    up = np.zeros(o_up[1] - o_up[0])
    up[channels] = solve(LtB1[:, channels], tau)
    y[o_up[0]:o_up[1]] = up
    y[o_e[0]:o_e[1]] = e
    y[o_s[0]:o_s[1]] = s
    if adaptive:
        y[o_ys[0]:o_ys[1]] = matvec_t(Y, s)
    return y


def position_controller(model: NumericModel, Kp, Kd, Lambda, *, adaptive: bool = False,
                        name: str = "position"):
    """The position controller (see the module docstring).

    Parameters
    ----------
    model : the controller's model; its unknown parameters are replaced by
        a_hat in the adaptive case.
    """
    kern = kernels(model)
    p = f64(model.p)
    free = np.asarray(model.free_w, dtype=np.int64)
    a_true = f64(model.theta_vector())
    na = len(a_true)
    # input channels acting on unconstrained coordinates: u = (u_m, u_r) lines up with
    # w = (xi_1, q_r), so channel i drives w_i
    channels = np.asarray([c for c in range(4) if c not in model.constrained_w], dtype=np.int64)
    inp, out = position_ports(na, adaptive)
    bounds = (inp.bounds(), out.bounds())

    def pack(params):
        return bounds + (p, f64(params["pos_Kp"]), f64(params["pos_Kd"]),
                         f64(params["pos_Lambda"]), a_true, free, channels, bool(adaptive))

    def outfcn(t, x, u, params):
        return kern.position_out(float(t), EMPTY, f64(u), pack(params))

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=out.labels,
                 params={"pos_Kp": np.asarray(Kp, float), "pos_Kd": np.asarray(Kd, float),
                         "pos_Lambda": np.asarray(Lambda, float)},
                 feedthrough=True, kernel=(kern.position_out, None, pack))

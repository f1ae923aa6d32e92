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
from .linalg import matvec_t, solve
from .ports import Ports, block, f64

EMPTY = np.zeros(0)


@njit(cache=True, _nrt=False)
def sliding_variables(e: np.ndarray, de: np.ndarray, dzeta_d: np.ndarray,
                      ddzeta_d: np.ndarray, Lambda: np.ndarray, out: np.ndarray):
    """The reference velocity, its derivative and the sliding variable of (25).

    zeta_r_d = zeta_d_d - Lambda e,  zeta_r_dd = zeta_d_dd - Lambda e_d,  s = e_d + Lambda e.

    Written into the rows of ``out`` (3 x n): (dzeta_r, ddzeta_r, s).
    """
    n = e.shape[0]
    for i in range(n):
        Le = 0.0
        Lde = 0.0
        for j in range(n):
            Le += Lambda[i, j] * e[j]
            Lde += Lambda[i, j] * de[j]
        out[0, i] = dzeta_d[i] - Le
        out[1, i] = ddzeta_d[i] - Lde
        out[2, i] = de[i] + Le


@njit(cache=True, _nrt=False)
def position_law(known: np.ndarray, Y: np.ndarray, a: np.ndarray, e: np.ndarray,
                 s: np.ndarray, Kp: np.ndarray, Kd: np.ndarray,
                 out: np.ndarray) -> None:
    """The Sadegh-Horowitz law (25), (35): L^T B1 u_p = known + Y a - K_d s - K_p e.

    ``known + Y a`` is M_L zeta_r_dd + C_L zeta_r_d + D_L written linearly in the
    parameters a (the true values in (25), the estimate a_hat in (35)).
    """
    n = known.shape[0]
    for i in range(n):
        acc = known[i]
        for j in range(a.shape[0]):
            acc += Y[i, j] * a[j]
        for j in range(n):
            acc -= Kd[i, j] * s[j] + Kp[i, j] * e[j]
        out[i] = acc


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


@model_kernel(allocates=True)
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


def position_work(nz: int, na: int, nc: int) -> tuple:
    """The work arrays of :func:`position_out` (nz = dim zeta, na = dim a, nc = number of
    driven channels): w, e, e_dot, the sliding variables (3 x nz), known, Y, L^T B1,
    tau, L^T B1 on the channels, its elimination matrix and the channels' torques."""
    return (np.zeros(4), np.zeros(nz), np.zeros(nz), np.zeros((3, nz)), np.zeros(nz),
            np.zeros((nz, na)), np.zeros((nz, 4)), np.zeros(nz), np.zeros((nc, nc)),
            np.zeros((nc, nc)), np.zeros(nc))


@model_kernel
def position_out(t, x, u, P, y):
    """The position controller's kernel: e, s of (25), then (25)/(35) solved for u_p on
    the channels of the unconstrained coordinates."""
    inp, outp, p, Kp, Kd, Lambda, a_true, free, channels, adaptive, work = P
    w, e, de, sv, known, Y, LtB1, tau, A, U, up = work
    i_q, i_dw, i_zd, i_dzd, i_ddzd, i_a = inp
    o_up, o_e, o_s, o_ys = outp
    q = u[i_q[0]:i_q[1]]
    dw = u[i_dw[0]:i_dw[1]]
    dzd = u[i_dzd[0]:i_dzd[1]]
    fn.zeta_into(q, p, w)
    for i in range(free.shape[0]):
        e[i] = w[free[i]] - u[i_zd[0] + i]
        de[i] = dw[free[i]] - dzd[i]
    sliding_variables(e, de, dzd, u[i_ddzd[0]:i_ddzd[1]], Lambda, sv)
    dzr, ddzr, s = sv[0], sv[1], sv[2]
    fn.position_into(q, dw, dzr, ddzr, p, known, Y, LtB1)
    if adaptive:
        a = u[i_a[0]:i_a[1]]
    else:
        a = a_true
    position_law(known, Y, a, e, s, Kp, Kd, tau)
    nc = channels.shape[0]
    for i in range(nc):
        for j in range(nc):
            A[i, j] = LtB1[i, channels[j]]
    solve(A, tau, up, U)
    for i in range(o_up[0], o_up[1]):
        y[i] = 0.0
    for j in range(nc):
        y[o_up[0] + channels[j]] = up[j]
    for i in range(e.shape[0]):
        y[o_e[0] + i] = e[i]
        y[o_s[0] + i] = s[i]
    if adaptive:
        matvec_t(Y, s, y[o_ys[0]:o_ys[1]])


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
    work = position_work(len(free), na, len(channels))

    def pack(params):
        return bounds + (p, f64(params["pos_Kp"]), f64(params["pos_Kd"]),
                         f64(params["pos_Lambda"]), a_true, free, channels, bool(adaptive),
                         work)

    def outfcn(t, x, u, params):
        y = np.empty(out.size)
        kern.position_out(float(t), EMPTY, f64(u), pack(params), y)
        return y

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=out.labels,
                 params={"pos_Kp": np.asarray(Kp, float), "pos_Kd": np.asarray(Kd, float),
                         "pos_Lambda": np.asarray(Lambda, float)},
                 feedthrough=True, kernel=(kern.position_out, None, pack))

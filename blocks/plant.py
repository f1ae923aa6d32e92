"""The plant: the mobile manipulator with both kinds of constraints (block ``plant``).

Model (13) in linearizing coordinates w = (xi_1, q_r): the nonholonomic
constraints are eliminated through G (9) and R (12), q_dot = T(q) w_dot with
T = blockdiag(G R, I).  The holonomic constraint phi(q_r) = 0 is enforced by the
multiplier lambda_h, chosen so that the stabilized constraint acceleration of
(22) vanishes (Baumgarte, the paper's W(phi)):

    phi_dd + 2 alpha phi_d + beta^2 phi = 0.

Since lambda_h is affine in the torque, lambda_h = lam_free + lam_gain u, the
plant outputs the two coefficients (functions of the state only) and the
static block :func:`contact_force` forms lambda_h; the plant itself has no
direct feedthrough.  The model terms are computed once per state by the compiled
model kernel :func:`plant_terms` and memoized on the state's values (see
:func:`cached_terms`), so the output and the update function of one
right-hand-side evaluation share them, on every engine.

States  : q (7) = (x, y, theta, phi_l, phi_r, q1, q2), dw (4) = w_dot
Inputs  : u[0..3] = (tau_l, tau_r, tau_1, tau_2)
Outputs : q[0..6], dw[0..3], phi[0..k-1], lam_free[0..k-1], lam_gain[0..4k-1]
          (row-major k x 4)
Params  : plant_alpha, plant_beta (constraint stabilization)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..derivation import NumericModel
from .kernels import fn, kernels, model_kernel
from .linalg import matmat, matvec, solve, solve_matrix
from .ports import Ports, block, f64, vec

EMPTY = np.zeros(0)


@njit(cache=True)
def contact(lam_free: np.ndarray, lam_gain: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The contact force of (23) with stabilization: lambda_h = lam_free + lam_gain u."""
    return lam_free + matvec(lam_gain, u)


@njit(cache=True)
def plant_derivative(dw, u, T, MJ, MB, Mn, lam_free, lam_gain):
    """(13) with the multiplier of (22)-(23): q_dot = T w_dot, w_dd = M1^-1 (B1 u + J_w^T
    lambda_h - n1), lambda_h = :func:`contact` (the ``M1^-1`` products from the terms)."""
    lam = contact(lam_free, lam_gain, u)
    out = np.empty(T.shape[0] + dw.shape[0])
    out[:T.shape[0]] = matvec(T, dw)
    out[T.shape[0]:] = matvec(MB, u) + matvec(MJ, lam) - Mn
    return out


@model_kernel
def plant_terms(x, p, alpha, beta):
    """The plant's terms at the state x = (q, w_dot): T, M1^-1 J_w^T, M1^-1 B1, M1^-1 n1,
    phi and the two coefficients of lambda_h = lam_free + lam_gain u (stabilized (22))."""
    q = np.ascontiguousarray(x[0:7])
    dw = np.ascontiguousarray(x[7:11])
    T, M1, n1, B1, phi, Jw, Jd = fn.plant(q, dw, p)
    k = Jw.shape[0]
    rhs = np.empty((4, k + 5))
    rhs[:, :k] = Jw.T
    rhs[:, k:k + 4] = B1
    rhs[:, k + 4] = n1
    X = solve_matrix(M1, rhs)  # M1^-1 [Jw^T B1 n1]
    MJ = np.ascontiguousarray(X[:, :k])
    MB = np.ascontiguousarray(X[:, k:k + 4])
    Mn = np.ascontiguousarray(X[:, k + 4])
    S = matmat(Jw, MJ)
    stab = Jd + 2.0 * alpha * matvec(Jw, dw) + beta * beta * phi
    lam_free = solve(S, matvec(Jw, Mn) - stab)
    lam_gain = -solve_matrix(S, matmat(Jw, MB))
    return T, MJ, MB, Mn, phi, lam_free, lam_gain


@model_kernel
def cached_terms(x, P):
    """:func:`plant_terms`, memoized in the block's work arrays on the values of (x, alpha,
    beta): the output and the update function of one evaluation compute them once."""
    p, alpha, beta, memo, T, MJ, MB, Mn, phi, lf, lg = P
    n = x.shape[0]
    same = memo[n] == alpha and memo[n + 1] == beta
    if same:
        for i in range(n):
            if memo[i] != x[i]:
                same = False
                break
    if not same:
        T_, MJ_, MB_, Mn_, phi_, lf_, lg_ = plant_terms(x, p, alpha, beta)
        T[:, :] = T_
        MJ[:, :] = MJ_
        MB[:, :] = MB_
        Mn[:] = Mn_
        phi[:] = phi_
        lf[:] = lf_
        lg[:, :] = lg_
        memo[:n] = x
        memo[n] = alpha
        memo[n + 1] = beta
    return T, MJ, MB, Mn, phi, lf, lg


@model_kernel
def plant_out(t, x, u, P):
    """The plant's outputs (q, w_dot, phi, lam_free, lam_gain row-major) from its state."""
    T, MJ, MB, Mn, phi, lf, lg = cached_terms(x, P)
    k = phi.shape[0]
    n = x.shape[0]
    y = np.empty(n + 2 * k + 4 * k)
    y[:n] = x
    y[n:n + k] = phi
    y[n + k:n + 2 * k] = lf
    y[n + 2 * k:] = lg.ravel()
    return y


@model_kernel
def plant_upd(t, x, u, P):
    """The plant's state derivative (:func:`plant_derivative`) under the torque u."""
    T, MJ, MB, Mn, phi, lf, lg = cached_terms(x, P)
    return plant_derivative(np.ascontiguousarray(x[7:11]), u, T, MJ, MB, Mn, lf, lg)


class PlantCore:
    """The plant's numerics for one model: the compiled kernels and their work arrays.

    ``pack(alpha, beta)`` is the kernels' parameter tuple; the work arrays in it
    memoize the terms on the state's values (:func:`cached_terms`).
    """

    #: the state: generalized coordinates q and the velocity w_dot
    STATES = Ports(("q", 7), ("dw", 4))

    def __init__(self, model: NumericModel):
        self.kern = kernels(model)
        self.p = f64(model.p)
        self.k = k = len(model.inputs.constraint)
        self.work = (np.full(self.STATES.size + 2, np.nan), np.zeros((7, 4)), np.zeros((4, k)),
                     np.zeros((4, 4)), np.zeros(4), np.zeros(k), np.zeros(k), np.zeros((k, 4)))

    def pack(self, alpha: float, beta: float) -> tuple:
        """The kernels' parameters: (p, alpha, beta, memo, work arrays of the terms)."""
        return (self.p, float(alpha), float(beta)) + self.work

    def terms(self, x, alpha, beta):
        """(T, M1^-1 J_w^T, M1^-1 B1, M1^-1 n1, phi, lam_free, lam_gain) at x (copies)."""
        out = self.kern.cached_terms(f64(x), self.pack(alpha, beta))
        return tuple(a.copy() for a in out)

    def derivative(self, x, u, alpha, beta):
        return self.kern.plant_upd(0.0, f64(x), f64(u), self.pack(alpha, beta))

    def outputs(self, x, alpha, beta):
        return self.kern.plant_out(0.0, f64(x), EMPTY, self.pack(alpha, beta))


def plant_outputs(k: int) -> Ports:
    """The plant's output ports: its state, phi and the two coefficients of lambda_h."""
    return Ports(("q", 7), ("dw", 4), ("phi", k), ("lam_free", k), ("lam_gain", 4 * k))


def plant(model: NumericModel, *, alpha: float = 10.0, beta: float = 10.0,
          name: str = "plant"):
    """The constrained plant as a ``control.nlsys`` (see the module docstring)."""
    core = PlantCore(model)
    k = core.k

    def pack(params):
        return core.pack(params["plant_alpha"], params["plant_beta"])

    def updfcn(t, x, u, params):
        return core.kern.plant_upd(float(t), f64(x), f64(u), pack(params))

    def outfcn(t, x, u, params):
        return core.kern.plant_out(float(t), f64(x), EMPTY, pack(params))

    sys = block(
        updfcn, outfcn, name=name, inputs=vec("u", 4),
        outputs=plant_outputs(k).labels,
        states=["x", "y", "theta", "phi_l", "phi_r", "q1", "q2",
                "dxi1", "dxi2", "dq1", "dq2"],
        params={"plant_alpha": float(alpha), "plant_beta": float(beta)},
        feedthrough=False,
        kernel=(core.kern.plant_out, core.kern.plant_upd, pack),
    )
    sys.core = core
    return sys


@njit(cache=True)
def contact_out(t, x, u, P):
    """The contact block's kernel: lambda_h from (lam_free, lam_gain, u)."""
    (i_free, i_gain, i_u), = P
    lf = np.ascontiguousarray(u[i_free[0]:i_free[1]])
    k = lf.shape[0]
    lg = np.ascontiguousarray(u[i_gain[0]:i_gain[1]]).reshape(k, 4)
    return contact(lf, lg, np.ascontiguousarray(u[i_u[0]:i_u[1]]))


def contact_force(k: int = 1, name: str = "contact"):
    """lambda_h = lam_free + lam_gain u: the contact force of (23) with stabilization.

    Inputs  : lam_free[k], lam_gain[4k], u[4]
    Outputs : lambda_h[k]
    """

    inp = Ports(("lam_free", k), ("lam_gain", 4 * k), ("u", 4))
    P = (inp.bounds(),)

    def outfcn(t, x, u, params):
        return contact_out(float(t), EMPTY, f64(u), P)

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=vec("lambda_h", k),
                 feedthrough=True, kernel=(contact_out, None, lambda params: P))

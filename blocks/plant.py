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


@njit(cache=True, _nrt=False)
def contact(lam_free: np.ndarray, lam_gain: np.ndarray, u: np.ndarray,
            out: np.ndarray) -> None:
    """The contact force of (23) with stabilization: lambda_h = lam_free + lam_gain u."""
    k = lam_free.shape[0]
    for i in range(k):
        acc = lam_free[i]
        for j in range(u.shape[0]):
            acc += lam_gain[i, j] * u[j]
        out[i] = acc


@njit(cache=True, _nrt=False)
def plant_derivative(dw, u, T, MJ, MB, Mn, lam_free, lam_gain, out, lam):
    """(13) with the multiplier of (22)-(23): q_dot = T w_dot, w_dd = M1^-1 (B1 u + J_w^T
    lambda_h - n1), lambda_h = :func:`contact` (the ``M1^-1`` products from the terms).
    ``lam`` (k) is the work array of lambda_h."""
    nq, nw = T.shape
    k = lam_free.shape[0]
    contact(lam_free, lam_gain, u, lam)
    matvec(T, dw, out[:nq])
    for i in range(nw):
        acc = -Mn[i]
        for j in range(u.shape[0]):
            acc += MB[i, j] * u[j]
        for j in range(k):
            acc += MJ[i, j] * lam[j]
        out[nq + i] = acc


def plant_work(k: int) -> tuple:
    """The work arrays of :func:`plant_terms` for k constraints: M1, n1, B1, Jw, J_w_dot
    w_dot, [J_w^T B1 n1], M1^-1 [J_w^T B1 n1], J_w M1^-1 J_w^T, J_w M1^-1 n1, J_w M1^-1 B1,
    lambda_h and the elimination work matrices (4 x 4, k x k)."""
    return (np.zeros((4, 4)), np.zeros(4), np.zeros((4, 4)), np.zeros((k, 4)), np.zeros(k),
            np.zeros((4, k + 5)), np.zeros((4, k + 5)), np.zeros((k, k)), np.zeros(k),
            np.zeros((k, 4)), np.zeros(k), np.zeros((4, 4)), np.zeros((k, k)))


@model_kernel
def plant_terms(x, p, alpha, beta, terms, work):
    """The plant's terms at the state x = (q, w_dot), written into ``terms`` = (T, M1^-1
    J_w^T, M1^-1 B1, M1^-1 n1, phi, lam_free, lam_gain): the two coefficients of
    lambda_h = lam_free + lam_gain u come from the stabilized (22).  ``work`` is
    :func:`plant_work`."""
    T, MJ, MB, Mn, phi, lam_free, lam_gain = terms
    M1, n1, B1, Jw, Jd, R, X, S, JMn, JMB, _, U4, Uk = work
    q = x[0:7]
    dw = x[7:11]
    fn.plant_into(q, dw, p, T, M1, n1, B1, phi, Jw, Jd)
    k = Jw.shape[0]
    for i in range(4):
        for j in range(k):
            R[i, j] = Jw[j, i]
        for j in range(4):
            R[i, k + j] = B1[i, j]
        R[i, k + 4] = n1[i]
    solve_matrix(M1, R, X, U4)  # M1^-1 [Jw^T B1 n1]
    for i in range(4):
        for j in range(k):
            MJ[i, j] = X[i, j]
        for j in range(4):
            MB[i, j] = X[i, k + j]
        Mn[i] = X[i, k + 4]
    matmat(Jw, MJ, S)
    matvec(Jw, Mn, JMn)
    matmat(Jw, MB, JMB)
    for i in range(k):
        Jdw = 0.0
        for j in range(4):
            Jdw += Jw[i, j] * dw[j]
        JMn[i] -= Jd[i] + 2.0 * alpha * Jdw + beta * beta * phi[i]
    solve(S, JMn, lam_free, Uk)
    solve_matrix(S, JMB, lam_gain, Uk)
    for i in range(k):
        for j in range(4):
            lam_gain[i, j] = -lam_gain[i, j]


@model_kernel
def cached_terms(x, P):
    """:func:`plant_terms`, memoized in the block's work arrays on the values of (x, alpha,
    beta): the output and the update function of one evaluation compute them once."""
    p, alpha, beta, memo, terms, work = P
    n = x.shape[0]
    same = memo[n] == alpha and memo[n + 1] == beta
    if same:
        for i in range(n):
            if memo[i] != x[i]:
                same = False
                break
    if not same:
        memo[n] = np.nan  # a failure inside leaves no valid memo behind
        plant_terms(x, p, alpha, beta, terms, work)
        for i in range(n):
            memo[i] = x[i]
        memo[n] = alpha
        memo[n + 1] = beta
    return terms


@model_kernel
def plant_out(t, x, u, P, y):
    """The plant's outputs (q, w_dot, phi, lam_free, lam_gain row-major) from its state."""
    T, MJ, MB, Mn, phi, lf, lg = cached_terms(x, P)
    k = phi.shape[0]
    n = x.shape[0]
    for i in range(n):
        y[i] = x[i]
    for i in range(k):
        y[n + i] = phi[i]
        y[n + k + i] = lf[i]
        for j in range(4):
            y[n + 2 * k + 4 * i + j] = lg[i, j]


@model_kernel
def plant_upd(t, x, u, P, dx):
    """The plant's state derivative (:func:`plant_derivative`) under the torque u."""
    T, MJ, MB, Mn, phi, lf, lg = cached_terms(x, P)
    lam = P[5][10]  # plant_work's lambda_h
    plant_derivative(x[7:11], u, T, MJ, MB, Mn, lf, lg, dx, lam)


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
        self.memo = np.full(self.STATES.size + 2, np.nan)
        self.terms_out = (np.zeros((7, 4)), np.zeros((4, k)), np.zeros((4, 4)), np.zeros(4),
                          np.zeros(k), np.zeros(k), np.zeros((k, 4)))
        self.work = plant_work(k)
        self.n_outputs = plant_outputs(k).size

    def pack(self, alpha: float, beta: float) -> tuple:
        """The kernels' parameters: (p, alpha, beta, memo, the terms, their work arrays)."""
        return (self.p, float(alpha), float(beta), self.memo, self.terms_out, self.work)

    def terms(self, x, alpha, beta):
        """(T, M1^-1 J_w^T, M1^-1 B1, M1^-1 n1, phi, lam_free, lam_gain) at x (copies)."""
        out = self.kern.cached_terms(f64(x), self.pack(alpha, beta))
        return tuple(a.copy() for a in out)

    def derivative(self, x, u, alpha, beta, t: float = 0.0):
        dx = np.empty(self.STATES.size)
        self.kern.plant_upd(float(t), f64(x), f64(u), self.pack(alpha, beta), dx)
        return dx

    def outputs(self, x, alpha, beta, t: float = 0.0):
        y = np.empty(self.n_outputs)
        self.kern.plant_out(float(t), f64(x), EMPTY, self.pack(alpha, beta), y)
        return y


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
        return core.derivative(x, u, params["plant_alpha"], params["plant_beta"], t)

    def outfcn(t, x, u, params):
        return core.outputs(x, params["plant_alpha"], params["plant_beta"], t)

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


@njit(cache=True, _nrt=False)
def contact_out(t, x, u, P, y):
    """The contact block's kernel: lambda_h from (lam_free, lam_gain, u)."""
    (i_free, i_gain, i_u), lg = P
    k = lg.shape[0]
    for i in range(k):
        for j in range(4):
            lg[i, j] = u[i_gain[0] + 4 * i + j]
    contact(u[i_free[0]:i_free[1]], lg, u[i_u[0]:i_u[1]], y)


def contact_force(k: int = 1, name: str = "contact"):
    """lambda_h = lam_free + lam_gain u: the contact force of (23) with stabilization.

    Inputs  : lam_free[k], lam_gain[4k], u[4]
    Outputs : lambda_h[k]
    """

    inp = Ports(("lam_free", k), ("lam_gain", 4 * k), ("u", 4))
    P = (inp.bounds(), np.zeros((k, 4)))  # the work matrix of lam_gain

    def outfcn(t, x, u, params):
        y = np.empty(k)
        contact_out(float(t), EMPTY, f64(u), P, y)
        return y

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=vec("lambda_h", k),
                 feedthrough=True, kernel=(contact_out, None, lambda params: P))

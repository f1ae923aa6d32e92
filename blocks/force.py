"""The force controller (block ``force``): the law (26).

    u_f = Z M1 (w_d_dd - K1 e_w_d - K0 e_w) + lambda_d - K_f e_lambda,   e_w = w - w_d

with Z M1 = (J_w M1^-1 J_w^T)^-1 J_w (from (23)).  e_lambda = lambda_h - lambda_d
depends instantly on the torque u_f produces, so the loop force -> torque ->
force is algebraic.  Two ways to close it:

* ``loop="exact"`` (default): the plant reports lambda_h = lam_free + lam_gain u
  and the allocation (24) gives u = u_p - B1^-1 J_w^T u_f, so
  lambda_h(u_f) = lam_free + lam_gain u_p + S u_f with S = -lam_gain B1^-1 J_w^T;
  the block solves (I + K_f S) u_f = v + lambda_d - K_f (lam_free + lam_gain u_p - lambda_d)
  for the u_f that satisfies (26) with the force it actually produces.
* ``loop="sensor"``: lambda_h is measured through a first-order sensor
  (:func:`blocks.sensor.force_sensor`) and fed back as lambda_meas.

States  : none
Inputs  : q[7], dw[4], w_d[4], dw_d[4], ddw_d[4], lambda_d[k], and
          exact: lam_free[k], lam_gain[4k], u_p[4];  sensor: lambda_meas[k];
          adaptive: a_hat[n_a] (the controller's model uses the estimate)
Outputs : u_f[k]
Params  : force_Kf (k x k), force_K0, force_K1 (4 x 4)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..derivation import NumericModel
from .kernels import fn, kernels, model_kernel
from .linalg import matmat, solve, solve_matrix
from .ports import Ports, block, f64, vec

EMPTY = np.zeros(0)


def z_m1_work(k: int, n: int = 4) -> tuple:
    """The work arrays of :func:`z_m1` for k constraints: J_w^T, M1^-1 J_w^T,
    J_w M1^-1 J_w^T and the elimination matrices (n x n, k x k)."""
    return (np.zeros((n, k)), np.zeros((n, k)), np.zeros((k, k)), np.zeros((n, n)),
            np.zeros((k, k)))


def force_exact_work(k: int) -> tuple:
    """The work arrays of :func:`force_law_exact`: lambda_p, the right-hand side, I + K_f S
    and its elimination matrix."""
    return (np.zeros(k), np.zeros(k), np.zeros((k, k)), np.zeros((k, k)))


@njit(cache=True, _nrt=True)
def _z_m1_pinv(M1: np.ndarray, Jw: np.ndarray, JwT: np.ndarray, out: np.ndarray) -> None:
    """The fallback of :func:`z_m1` for a singular model: (J_w M1^+ J_w^T)^+ J_w.  It
    allocates, so it is compiled with numba's reference counting even when called from
    the engine's kernels (which run without)."""
    out[:, :] = np.linalg.pinv(Jw @ np.linalg.pinv(M1) @ JwT) @ Jw


@njit(cache=True, _nrt=False)
def _singular(A: np.ndarray, U: np.ndarray) -> bool:
    """Whether Gaussian elimination with partial pivoting of the square A meets an exactly
    zero pivot: the one case in which :func:`~posforce.blocks.linalg.solve_matrix`
    (the same elimination, the same pivots) raises ``LinAlgError``.  ``U`` (n x n) is
    the work matrix A is copied into."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            U[i, j] = A[i, j]
    for c in range(n):
        piv = c
        big = abs(U[c, c])
        for r in range(c + 1, n):
            if abs(U[r, c]) > big:
                big = abs(U[r, c])
                piv = r
        if big == 0.0:
            return True
        if piv != c:
            for j in range(n):
                U[c, j], U[piv, j] = U[piv, j], U[c, j]
        inv = 1.0 / U[c, c]
        for r in range(c + 1, n):
            f = U[r, c] * inv
            if f != 0.0:
                for j in range(c + 1, n):
                    U[r, j] -= f * U[c, j]
    return False


@njit(cache=True, _nrt=False)
def z_m1(M1: np.ndarray, Jw: np.ndarray, out: np.ndarray,
         work: tuple) -> None:
    """Z M1 = (J_w M1^-1 J_w^T)^-1 J_w, with Z of (23) the inertia-weighted inverse of J_w^T.

    A singular controller model (an estimate a_hat = 0, say) falls back to
    pseudo-inverses: only where the elimination of M1 or of J_w M1^-1 J_w^T meets a
    zero pivot (:func:`_singular`, checked before each solve), so that any other error
    (a shape that does not match, a wrong work array) surfaces.  ``work`` is
    :func:`z_m1_work`.
    """
    k, n = Jw.shape
    JwT, X, S, Un, Uk = work
    if (M1.shape[0] != n or M1.shape[1] != n or out.shape[0] != k or out.shape[1] != n
            or JwT.shape[0] != n or JwT.shape[1] != k or X.shape[0] != n or X.shape[1] != k
            or S.shape[0] != k or S.shape[1] != k or Un.shape[0] != n or Un.shape[1] != n
            or Uk.shape[0] != k or Uk.shape[1] != k):
        raise ValueError("z_m1: M1 (n x n), J_w (k x n), out (k x n) and the work arrays "
                         "of z_m1_work(k, n) must match")
    for i in range(k):
        for j in range(n):
            JwT[j, i] = Jw[i, j]
    if _singular(M1, Un):
        _z_m1_pinv(M1, Jw, JwT, out)
        return
    solve_matrix(M1, JwT, X, Un)
    matmat(Jw, X, S)
    if _singular(S, Uk):
        _z_m1_pinv(M1, Jw, JwT, out)
        return
    solve_matrix(S, Jw, out, Uk)


def z_m1_of(M1: np.ndarray, Jw: np.ndarray) -> np.ndarray:
    """:func:`z_m1` into a new array (for callers in Python, e.g. the verification; the
    module's ``z_m1`` is looked up at each call)."""
    k, n = np.shape(Jw)
    out = np.empty((k, n))
    z_m1(f64(M1), f64(Jw), out, z_m1_work(k, n))
    return out


@njit(cache=True, _nrt=False)
def force_feedback(ZM1: np.ndarray, w: np.ndarray, dw: np.ndarray, w_d: np.ndarray,
                   dw_d: np.ndarray, ddw_d: np.ndarray, K0: np.ndarray,
                   K1: np.ndarray, out: np.ndarray) -> None:
    """The feedback part of (26): v = Z M1 (w_d_dd - K1 e_w_d - K0 e_w), e_w = w - w_d."""
    k, n = ZM1.shape
    for i in range(k):
        out[i] = 0.0
    for r in range(n):
        acc = ddw_d[r]
        for j in range(n):
            acc -= K1[r, j] * (dw[j] - dw_d[j]) + K0[r, j] * (w[j] - w_d[j])
        for i in range(k):
            out[i] += ZM1[i, r] * acc


@njit(cache=True, _nrt=False)
def force_law(v: np.ndarray, lambda_d: np.ndarray, Kf: np.ndarray,
              lambda_h: np.ndarray, out: np.ndarray) -> None:
    """The force controller (26): u_f = v + lambda_d - K_f e_lambda, e_lambda = lambda_h - lambda_d.
    """
    k = v.shape[0]
    for i in range(k):
        acc = v[i] + lambda_d[i]
        for j in range(k):
            acc -= Kf[i, j] * (lambda_h[j] - lambda_d[j])
        out[i] = acc


@njit(cache=True, _nrt=False)
def force_law_exact(v: np.ndarray, lambda_d: np.ndarray, Kf: np.ndarray,
                    lam_free: np.ndarray, lam_gain: np.ndarray, u_p: np.ndarray,
                    B1inv_JwT: np.ndarray, out: np.ndarray,
                    work: tuple) -> None:
    """(26) with the force u_f itself produces: the u_f with
    u_f = force_law(v, lambda_d, K_f, lambda_h(u_f)), where
    lambda_h(u_f) = lam_free + lam_gain u_p + S u_f and S = -lam_gain B1^-1 J_w^T
    (allocation (24)); i.e. (I + K_f S) u_f = v + lambda_d - K_f (lambda_p - lambda_d).
    ``work`` is :func:`force_exact_work`.
    """
    k = v.shape[0]
    lam_p, b, A, U = work
    n = u_p.shape[0]
    for i in range(k):
        acc = lam_free[i]
        for j in range(n):
            acc += lam_gain[i, j] * u_p[j]
        lam_p[i] = acc
    for i in range(k):
        for j in range(k):
            KS = 0.0
            for m in range(k):
                S_mj = 0.0
                for r in range(n):
                    S_mj -= lam_gain[m, r] * B1inv_JwT[r, j]
                KS += Kf[i, m] * S_mj
            A[i, j] = KS + (1.0 if i == j else 0.0)
    force_law(v, lambda_d, Kf, lam_p, b)
    solve(A, b, out, U)


def force_ports(k: int, na: int, loop: str, adaptive: bool) -> Ports:
    """The controller's input ports (see the module docstring)."""
    exact = loop == "exact"
    return Ports(("q", 7), ("dw", 4), ("w_d", 4), ("dw_d", 4), ("ddw_d", 4), ("lambda_d", k),
                 ("lam_free", k if exact else 0), ("lam_gain", 4 * k if exact else 0),
                 ("u_p", 4 if exact else 0), ("lambda_meas", 0 if exact else k),
                 ("a_hat", na if adaptive else 0))


def force_work(k: int, n_p: int) -> tuple:
    """The work arrays of :func:`force_out`: the model's parameters (the estimate in place
    of the unknowns), M1, J_w, B1^-1 J_w^T, w, Z M1, v, lam_gain (k x 4), and those of
    :func:`z_m1` and :func:`force_law_exact`."""
    return (np.zeros(n_p), np.zeros((4, 4)), np.zeros((k, 4)), np.zeros((4, k)), np.zeros(4),
            np.zeros((k, 4)), np.zeros(k), np.zeros((k, 4)), z_m1_work(k), force_exact_work(k))


@model_kernel
def force_out(t, x, u, P, y):
    """The force controller's kernel: v of (26) with the controller's model (a_hat in
    place of the unknowns if adaptive), then (26) on the exact or the sensor loop."""
    ports, p_model, unknown, adaptive, exact, Kf, K0, K1, work = P
    p_work, M1, Jw, B1inv_JwT, w, ZM1, v, lg, zwork, ework = work
    i_q, i_dw, i_wd, i_dwd, i_ddwd, i_lamd, i_free, i_gain, i_up, i_meas, i_a = ports
    q = u[i_q[0]:i_q[1]]
    lamd = u[i_lamd[0]:i_lamd[1]]
    if adaptive:
        for i in range(p_model.shape[0]):
            p_work[i] = p_model[i]
        for i in range(unknown.shape[0]):
            p_work[unknown[i]] = u[i_a[0] + i]
        p = p_work
    else:
        p = p_model
    fn.force_into(q, p, M1, Jw, B1inv_JwT, w)
    z_m1(M1, Jw, ZM1, zwork)
    force_feedback(ZM1, w, u[i_dw[0]:i_dw[1]], u[i_wd[0]:i_wd[1]],
                   u[i_dwd[0]:i_dwd[1]], u[i_ddwd[0]:i_ddwd[1]], K0, K1, v)
    if exact:
        k = lamd.shape[0]
        for i in range(k):
            for j in range(4):
                lg[i, j] = u[i_gain[0] + 4 * i + j]
        force_law_exact(v, lamd, Kf, u[i_free[0]:i_free[1]], lg, u[i_up[0]:i_up[1]],
                        B1inv_JwT, y, ework)
    else:
        force_law(v, lamd, Kf, u[i_meas[0]:i_meas[1]], y)


def force_controller(model: NumericModel, Kf, K0, K1, *, loop: str = "exact",
                     adaptive: bool = False, name: str = "force"):
    """The force controller (see the module docstring)."""
    if loop not in ("exact", "sensor"):
        raise ValueError(f"loop must be 'exact' or 'sensor', not {loop!r}")
    kern = kernels(model)
    p_model = f64(model.p)
    k = len(model.inputs.constraint)
    unknown = np.array(model.unknown_index, dtype=np.int64)
    na = len(unknown)
    exact = loop == "exact"
    inp = force_ports(k, na, loop, adaptive)
    head = (inp.bounds(), p_model, unknown, bool(adaptive), bool(exact))
    work = force_work(k, p_model.size)

    def pack(params):
        return head + (f64(params["force_Kf"]), f64(params["force_K0"]),
                       f64(params["force_K1"]), work)

    def outfcn(t, x, u, params):
        y = np.empty(k)
        kern.force_out(float(t), EMPTY, f64(u), pack(params), y)
        return y

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=vec("u_f", k),
                 params={"force_Kf": np.asarray(Kf, float), "force_K0": np.asarray(K0, float),
                         "force_K1": np.asarray(K1, float)},
                 feedthrough=True, kernel=(kern.force_out, None, pack))

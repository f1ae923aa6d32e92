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
from .linalg import matmat, matvec, solve, solve_matrix
from .ports import Ports, block, f64, vec

EMPTY = np.zeros(0)


@njit(cache=True)
def z_m1(M1: np.ndarray, Jw: np.ndarray) -> np.ndarray:
    """Z M1 = (J_w M1^-1 J_w^T)^-1 J_w, with Z of (23) the inertia-weighted inverse of J_w^T.

    A singular controller model (an estimate a_hat = 0, say) falls back to
    pseudo-inverses.
    """
    try:
        return solve_matrix(matmat(Jw, solve_matrix(M1, Jw.T)), Jw)
    except Exception:  # numba catches only Exception: here np.linalg.LinAlgError
        return np.linalg.pinv(Jw @ np.linalg.pinv(M1) @ np.ascontiguousarray(Jw.T)) @ Jw


@njit(cache=True)
def force_feedback(ZM1: np.ndarray, w: np.ndarray, dw: np.ndarray, w_d: np.ndarray,
                   dw_d: np.ndarray, ddw_d: np.ndarray, K0: np.ndarray,
                   K1: np.ndarray) -> np.ndarray:
    """The feedback part of (26): v = Z M1 (w_d_dd - K1 e_w_d - K0 e_w), e_w = w - w_d."""
    return matvec(ZM1, ddw_d - matvec(K1, dw - dw_d) - matvec(K0, w - w_d))


@njit(cache=True)
def force_law(v: np.ndarray, lambda_d: np.ndarray, Kf: np.ndarray,
              lambda_h: np.ndarray) -> np.ndarray:
    """The force controller (26): u_f = v + lambda_d - K_f e_lambda, e_lambda = lambda_h - lambda_d.
    """
    return v + lambda_d - matvec(Kf, lambda_h - lambda_d)


@njit(cache=True)
def force_law_exact(v: np.ndarray, lambda_d: np.ndarray, Kf: np.ndarray,
                    lam_free: np.ndarray, lam_gain: np.ndarray, u_p: np.ndarray,
                    B1inv_JwT: np.ndarray) -> np.ndarray:
    """(26) with the force u_f itself produces: the u_f with
    u_f = force_law(v, lambda_d, K_f, lambda_h(u_f)), where
    lambda_h(u_f) = lam_free + lam_gain u_p + S u_f and S = -lam_gain B1^-1 J_w^T
    (allocation (24)); i.e. (I + K_f S) u_f = v + lambda_d - K_f (lambda_p - lambda_d).
    """
    S = -matmat(lam_gain, B1inv_JwT)
    lam_p = lam_free + matvec(lam_gain, u_p)
    return solve(np.eye(len(v)) + matmat(Kf, S), force_law(v, lambda_d, Kf, lam_p))


def force_ports(k: int, na: int, loop: str, adaptive: bool) -> Ports:
    """The controller's input ports (see the module docstring)."""
    exact = loop == "exact"
    return Ports(("q", 7), ("dw", 4), ("w_d", 4), ("dw_d", 4), ("ddw_d", 4), ("lambda_d", k),
                 ("lam_free", k if exact else 0), ("lam_gain", 4 * k if exact else 0),
                 ("u_p", 4 if exact else 0), ("lambda_meas", 0 if exact else k),
                 ("a_hat", na if adaptive else 0))


@model_kernel
def force_out(t, x, u, P):
    """The force controller's kernel: v of (26) with the controller's model (a_hat in
    place of the unknowns if adaptive), then (26) on the exact or the sensor loop."""
    ports, p_model, unknown, adaptive, exact, Kf, K0, K1 = P
    i_q, i_dw, i_wd, i_dwd, i_ddwd, i_lamd, i_free, i_gain, i_up, i_meas, i_a = ports
    q = np.ascontiguousarray(u[i_q[0]:i_q[1]])
    lamd = np.ascontiguousarray(u[i_lamd[0]:i_lamd[1]])
    if adaptive:
        p = p_model.copy()
        p[unknown] = u[i_a[0]:i_a[1]]
    else:
        p = p_model
    M1, Jw, B1inv_JwT, w = fn.force(q, p)
    v = force_feedback(z_m1(M1, Jw), w, np.ascontiguousarray(u[i_dw[0]:i_dw[1]]),
                       np.ascontiguousarray(u[i_wd[0]:i_wd[1]]),
                       np.ascontiguousarray(u[i_dwd[0]:i_dwd[1]]),
                       np.ascontiguousarray(u[i_ddwd[0]:i_ddwd[1]]), K0, K1)
    if exact:
        k = lamd.shape[0]
        return force_law_exact(v, lamd, Kf, np.ascontiguousarray(u[i_free[0]:i_free[1]]),
                               np.ascontiguousarray(u[i_gain[0]:i_gain[1]]).reshape(k, 4),
                               np.ascontiguousarray(u[i_up[0]:i_up[1]]), B1inv_JwT)
    return force_law(v, lamd, Kf, np.ascontiguousarray(u[i_meas[0]:i_meas[1]]))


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

    def pack(params):
        return head + (f64(params["force_Kf"]), f64(params["force_K0"]),
                       f64(params["force_K1"]))

    def outfcn(t, x, u, params):
        return kern.force_out(float(t), EMPTY, f64(u), pack(params))

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=vec("u_f", k),
                 params={"force_Kf": np.asarray(Kf, float), "force_K0": np.asarray(K0, float),
                         "force_K1": np.asarray(K1, float)},
                 feedthrough=True, kernel=(kern.force_out, None, pack))

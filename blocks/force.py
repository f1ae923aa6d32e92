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

from ..derivation import NumericModel
from .ports import block, solve, vec


def force_controller(model: NumericModel, Kf, K0, K1, *, loop: str = "exact",
                     adaptive: bool = False, name: str = "force"):
    """The force controller (see the module docstring)."""
    if loop not in ("exact", "sensor"):
        raise ValueError(f"loop must be 'exact' or 'sensor', not {loop!r}")
    fn = model.fn.force
    p_model = model.p
    k = len(model.inputs.constraint)
    unknown = np.array(model.unknown_index, dtype=int)
    na = len(unknown)
    base = 7 + 4 + 12 + k  # q, dw, w_d, dw_d, ddw_d, lambda_d
    exact = loop == "exact"
    eye = np.eye(k)
    n_loop = 5 * k + 4 if exact else k

    def outfcn(t, x, u, params):
        q, dw = u[:7], u[7:11]
        wd, dwd, ddwd, lamd = u[11:15], u[15:19], u[19:23], u[23:23 + k]
        if adaptive:
            p = p_model.copy()
            p[unknown] = u[base + n_loop: base + n_loop + na]
        else:
            p = p_model
        M1, Jw, B1inv_JwT, w = fn(q, p)
        try:
            ZM1 = solve(Jw @ np.linalg.solve(M1, Jw.T), Jw)
        except np.linalg.LinAlgError:
            # a singular controller model (e.g. an estimate a_hat = 0, or the zero
            # first guess python-control's fixed-point iteration starts from)
            ZM1 = np.linalg.pinv(Jw @ np.linalg.pinv(M1) @ Jw.T) @ Jw
        v = ZM1 @ (ddwd - params["force_K1"] @ (dw - dwd) - params["force_K0"] @ (w - wd))
        Kf = params["force_Kf"]
        if exact:
            lam_free = u[base:base + k]
            lam_gain = u[base + k:base + 5 * k].reshape(k, 4)
            up = u[base + 5 * k:base + 5 * k + 4]
            S = -lam_gain @ B1inv_JwT
            lam_p = lam_free + lam_gain @ up
            return solve(eye + Kf @ S, v + lamd - Kf @ (lam_p - lamd))
        lam = u[base:base + k]
        return v + lamd - Kf @ (lam - lamd)

    inputs = (vec("q", 7) + vec("dw", 4) + vec("w_d", 4) + vec("dw_d", 4) + vec("ddw_d", 4)
              + vec("lambda_d", k))
    inputs += (vec("lam_free", k) + vec("lam_gain", 4 * k) + vec("u_p", 4)) if exact \
        else vec("lambda_meas", k)
    if adaptive:
        inputs += vec("a_hat", na)
    return block(None, outfcn, name=name, inputs=inputs, outputs=vec("u_f", k),
                 params={"force_Kf": np.asarray(Kf, float), "force_K0": np.asarray(K0, float),
                         "force_K1": np.asarray(K1, float)},
                 feedthrough=True)

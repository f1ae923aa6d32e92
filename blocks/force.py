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
Params  : force_Kf (k x k), force_K0, force_K1 (4 x 4), force_model_p (the controllers' model)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..derivation import NumericModel
from ..derivation.symbolic import casadi_model
from .ports import Law, ParamLayout, Ports, block, vec

#: the prefix of the block's parameter names (python-control passes every block the
#: union of all blocks' parameters)
PREFIX = "force_"


def z_m1(M1, Jw):
    """Z M1 = (J_w M1^-1 J_w^T)^-1 J_w, with Z of (23) the inertia-weighted inverse of J_w^T.

    Computed from the saddle-point system [[M1, J_w^T], [J_w, 0]] [X; Y] = [0; I]
    (Y = -(J_w M1^-1 J_w^T)^-1, so Z M1 = -Y J_w), which stays regular where M1 is
    singular but positive definite on the null space of J_w (a controller model with
    an estimate a_hat = 0, say): there it is the limit of the regular values.
    """
    k, n = Jw.shape
    kkt = ca.vertcat(ca.horzcat(M1, Jw.T), ca.horzcat(Jw, ca.DM.zeros(k, k)))
    rhs = ca.vertcat(ca.DM.zeros(n, k), ca.DM.eye(k))
    Y = ca.solve(kkt, rhs)[n:, :]
    return -ca.mtimes(Y, Jw)


def z_m1_of(M1, Jw) -> np.ndarray:
    """:func:`z_m1` of numeric arrays."""
    return np.array(ca.evalf(z_m1(ca.DM(np.asarray(M1, float)), ca.DM(np.asarray(Jw, float)))))


def force_feedback(ZM1, w, dw, w_d, dw_d, ddw_d, K0, K1):
    """The feedback part of (26): v = Z M1 (w_d_dd - K1 e_w_d - K0 e_w), e_w = w - w_d."""
    return ca.mtimes(ZM1, ddw_d - ca.mtimes(K1, dw - dw_d) - ca.mtimes(K0, w - w_d))


def force_law(v, lambda_d, Kf, lambda_h):
    """The force controller (26): u_f = v + lambda_d - K_f e_lambda, e_lambda = lambda_h - lambda_d.
    """
    return v + lambda_d - ca.mtimes(Kf, lambda_h - lambda_d)


def force_law_exact(v, lambda_d, Kf, lam_free, lam_gain, u_p, B1inv_JwT):
    """(26) with the force u_f itself produces: the u_f with
    u_f = force_law(v, lambda_d, K_f, lambda_h(u_f)), where
    lambda_h(u_f) = lam_free + lam_gain u_p + S u_f and S = -lam_gain B1^-1 J_w^T
    (allocation (24)); i.e. (I + K_f S) u_f = v + lambda_d - K_f (lambda_p - lambda_d).
    """
    k = v.shape[0]
    lam_p = lam_free + ca.mtimes(lam_gain, u_p)
    S = -ca.mtimes(lam_gain, B1inv_JwT)
    return ca.solve(ca.DM.eye(k) + ca.mtimes(Kf, S), force_law(v, lambda_d, Kf, lam_p))


def force_ports(k: int, na: int, loop: str, adaptive: bool) -> Ports:
    """The controller's input ports (see the module docstring)."""
    exact = loop == "exact"
    return Ports(("q", 7), ("dw", 4), ("w_d", 4), ("dw_d", 4), ("ddw_d", 4), ("lambda_d", k),
                 ("lam_free", k if exact else 0), ("lam_gain", 4 * k if exact else 0),
                 ("u_p", 4 if exact else 0), ("lambda_meas", 0 if exact else k),
                 ("a_hat", na if adaptive else 0))


def estimated_parameters(p, unknown: list[int], a_hat):
    """The model's parameter vector with the unknowns replaced by the estimate."""
    entries = ca.vertsplit(p)
    for n, i in enumerate(unknown):
        entries[i] = a_hat[n]
    return ca.vertcat(*entries)


def force_law_function(model: NumericModel, loop: str, adaptive: bool) -> Law:
    """The force controller's output Function for the model's structure."""
    cm = casadi_model(model)
    k = len(model.inputs.constraint)
    unknown = list(model.unknown_index)
    inp = force_ports(k, len(unknown), loop, adaptive)
    layout = ParamLayout(("force_Kf", (k, k)), ("force_K0", (4, 4)), ("force_K1", (4, 4)),
                         (PREFIX + "model_p", (model.p.size,)))

    def out(t, x, u, P):
        U = inp.split(u)
        p = P[PREFIX + "model_p"]
        if adaptive:
            p = estimated_parameters(p, unknown, U["a_hat"])
        M1, Jw, B1inv_JwT, w = cm.call("force", U["q"], p)
        v = force_feedback(z_m1(M1, Jw), w, U["dw"], U["w_d"], U["dw_d"], U["ddw_d"],
                           P["force_K0"], P["force_K1"])
        if loop == "exact":
            lg = ca.reshape(U["lam_gain"], 4, k).T
            return force_law_exact(v, U["lambda_d"], P["force_Kf"], U["lam_free"], lg,
                                   U["u_p"], B1inv_JwT)
        return force_law(v, U["lambda_d"], P["force_Kf"], U["lambda_meas"])

    return Law.build("force", 0, inp.size, layout, out)


def force_controller(model: NumericModel, Kf, K0, K1, *, loop: str = "exact",
                     adaptive: bool = False, name: str = "force"):
    """The force controller (see the module docstring)."""
    if loop not in ("exact", "sensor"):
        raise ValueError(f"loop must be 'exact' or 'sensor', not {loop!r}")
    k = len(model.inputs.constraint)
    inp = force_ports(k, len(model.unknown_index), loop, adaptive)
    sys = block(force_law_function(model, loop, adaptive), name=name, inputs=inp.labels,
                outputs=vec("u_f", k),
                params={"force_Kf": np.asarray(Kf, float), "force_K0": np.asarray(K0, float),
                        "force_K1": np.asarray(K1, float),
                        PREFIX + "model_p": np.asarray(model.p, dtype=float)},
                feedthrough=True)
    return sys

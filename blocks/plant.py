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
direct feedthrough.  The laws are CasADi expressions (:func:`plant_terms`,
:func:`contact`, :func:`plant_derivative`) over the model's matrices
(:func:`posforce.derivation.symbolic.casadi_model`).

States  : q (7) = (x, y, theta, phi_l, phi_r, q1, q2), dw (4) = w_dot
Inputs  : u[0..3] = (tau_l, tau_r, tau_1, tau_2)
Outputs : q[0..6], dw[0..3], phi[0..k-1], lam_free[0..k-1], lam_gain[0..4k-1]
          (row-major k x 4)
Params  : plant_alpha, plant_beta (constraint stabilization), plant_p (the plant's
          model parameters, :data:`posforce.derivation.parameters.VECTOR_NAMES`)

A floor that only pushes (``plant(..., unilateral=True)``, ``[constraint] unilateral``):
the plant gets a twelfth state, ``contact`` (1 in contact, 0 in the air), with zero
dynamics, changed only by the events of :mod:`posforce.simulation.unilateral`.  In
contact the dynamics are the constrained ones above; in the air the unconstrained ones
of :func:`free_derivative`, M1 w_dd + n1 = B1 u (no contact force, no constraint
stabilization, phi free), and lam_free, lam_gain (so lambda_h) are reported as 0.  A
landing is the perfectly inelastic impact of :func:`impact` (the velocity projected onto
the constraint's tangent space, inertia-weighted).  An extra output ``contact[0]``
reports the mode.  Without ``unilateral`` the block is the one above, unchanged.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..derivation import NumericModel
from ..derivation.symbolic import casadi_model
from .ports import Law, ParamLayout, Ports, block, spd_solve, vec


def contact(lam_free, lam_gain, u):
    """The contact force of (23) with stabilization: lambda_h = lam_free + lam_gain u."""
    return lam_free + ca.mtimes(lam_gain, u)


def plant_terms(M1, n1, B1, phi, Jw, Jwdot_dw, dw, alpha, beta):
    """(M1^-1 J_w^T, M1^-1 B1, M1^-1 n1, lam_free, lam_gain): the multiplier of the
    stabilized (22), lambda_h = lam_free + lam_gain u, from
    J_w w_dd + J_w_dot w_d + 2 alpha J_w w_d + beta^2 phi = 0."""
    k = Jw.shape[0]
    X = spd_solve(M1, ca.horzcat(Jw.T, B1, n1))
    MJ, MB, Mn = X[:, :k], X[:, k:k + 4], X[:, k + 4]
    S = ca.mtimes(Jw, MJ)
    free = ca.mtimes(Jw, Mn) - (Jwdot_dw + 2.0 * alpha * ca.mtimes(Jw, dw) + beta * beta * phi)
    return MJ, MB, Mn, spd_solve(S, free), -spd_solve(S, ca.mtimes(Jw, MB))


def plant_derivative(T, dw, u, MJ, MB, Mn, lambda_h):
    """(13) with the multiplier of (22)-(23): q_dot = T w_dot,
    w_dd = M1^-1 (B1 u + J_w^T lambda_h - n1)."""
    return ca.vertcat(ca.mtimes(T, dw), ca.mtimes(MB, u) + ca.mtimes(MJ, lambda_h) - Mn)


def free_derivative(T, dw, u, MB, Mn):
    """The unconstrained dynamics (13) without the contact force (the tip in the air):
    q_dot = T w_dot, w_dd = M1^-1 (B1 u - n1)."""
    return ca.vertcat(ca.mtimes(T, dw), ca.mtimes(MB, u) - Mn)


def impact(M1, Jw, dw):
    """The perfectly inelastic landing: w_dot projected onto the constraint's tangent
    space J_w w_dot = 0, inertia-weighted,
    w_dot+ = (I - M1^-1 J_w^T (J_w M1^-1 J_w^T)^-1 J_w) w_dot-
    (the post-impact velocity nearest to w_dot- in the kinetic-energy metric M1)."""
    MJ = spd_solve(M1, Jw.T)
    return dw - ca.mtimes(MJ, spd_solve(ca.mtimes(Jw, MJ), ca.mtimes(Jw, dw)))


#: the plant's state: generalized coordinates q and the velocity w_dot
STATES = Ports(("q", 7), ("dw", 4))
#: the unilateral plant's state: q, w_dot and the mode (1 in contact, 0 in the air)
UNILATERAL_STATES = Ports(("q", 7), ("dw", 4), ("contact", 1))


def plant_outputs(k: int, unilateral: bool = False) -> Ports:
    """The plant's output ports: its state, phi and the two coefficients of lambda_h
    (and the mode ``contact`` on a unilateral floor)."""
    ports = [("q", 7), ("dw", 4), ("phi", k), ("lam_free", k), ("lam_gain", 4 * k)]
    return Ports(*ports, *([("contact", 1)] if unilateral else []))


def plant_law(model: NumericModel, unilateral: bool = False) -> Law:
    """The plant's output and update Functions for the model's structure (with the mode
    state of a unilateral floor, see the module docstring)."""
    cm = casadi_model(model)
    layout = ParamLayout(("plant_alpha", ()), ("plant_beta", ()),
                         ("plant_p", (model.p.size,)))
    if unilateral:
        return _unilateral_law(cm, layout)

    def terms(x, P):
        return _terms(cm, STATES, x, P)

    def out(t, x, u, P):
        _, phi, _, _, _, lf, lg = terms(x, P)
        return ca.vertcat(x, phi, lf, ca.vec(lg.T))

    def upd(t, x, u, P):
        T, _, MJ, MB, Mn, lf, lg = terms(x, P)
        return plant_derivative(T, x[STATES["dw"]], u, MJ, MB, Mn, contact(lf, lg, u))

    return Law.build("plant", STATES.size, 4, layout, out, upd)


def _terms(cm, states, x, P) -> tuple:
    """The model's matrices at the state's q, dw (``states``: the layout holding them)
    and the constrained law's terms (:func:`plant_terms`): (T, phi, MJ, MB, Mn, lf, lg)."""
    q, dw = x[states["q"]], x[states["dw"]]
    T, M1, n1, B1, phi, Jw, Jd = cm.call("plant", q, dw, P["plant_p"])
    return (T, phi) + plant_terms(M1, n1, B1, phi, Jw, Jd, dw, P["plant_alpha"],
                                  P["plant_beta"])


def _unilateral_law(cm, layout: ParamLayout) -> Law:
    """The plant on a floor that only pushes: the constrained law where ``contact`` = 1,
    :func:`free_derivative` and lambda_h = 0 where it is 0."""
    S = UNILATERAL_STATES

    def terms(x, P):
        return _terms(cm, S, x, P)

    def out(t, x, u, P):
        _, phi, _, _, _, lf, lg = terms(x, P)
        c = x[S["contact"]]
        return ca.vertcat(x[:STATES.size], phi, c * lf, c * ca.vec(lg.T), c)

    def upd(t, x, u, P):
        T, _, MJ, MB, Mn, lf, lg = terms(x, P)
        dw = x[S["dw"]]
        air = free_derivative(T, dw, u, MB, Mn)
        held = plant_derivative(T, dw, u, MJ, MB, Mn, contact(lf, lg, u))
        return ca.vertcat(ca.if_else(x[S["contact"]] > 0.5, held, air), 0.0)

    return Law.build("plant", S.size, 4, layout, out, upd)


def impact_function(model: NumericModel) -> ca.Function:
    """``impact(q, dw, p) -> (dw+, J_w dw-)``: the landing's velocity (:func:`impact`)
    and the normal velocity before it, on the model's matrices (``p`` = plant_p)."""
    cm = casadi_model(model)
    q, dw = ca.SX.sym("q", 7), ca.SX.sym("dw", 4)
    p = ca.SX.sym("p", model.p.size)
    _, M1, _, _, _, Jw, _ = cm.call("plant", q, dw, p)
    return ca.Function("impact", [q, dw, p], [impact(M1, Jw, dw), ca.mtimes(Jw, dw)],
                       ["q", "dw", "p"], ["dw_plus", "normal_velocity"])


def plant(model: NumericModel, *, alpha: float = 10.0, beta: float = 10.0,
          name: str = "plant", unilateral: bool = False):
    """The constrained plant as a ``control.nlsys`` (see the module docstring; with
    ``unilateral`` the floor only pushes: a mode state and the free dynamics)."""
    k = len(model.inputs.constraint)
    if unilateral and k != 1:
        raise ValueError(f"a unilateral floor needs one constraint, not {k}")
    sys = block(
        plant_law(model, unilateral), name=name, inputs=vec("u", 4),
        outputs=plant_outputs(k, unilateral).labels,
        states=["x", "y", "theta", "phi_l", "phi_r", "q1", "q2",
                "dxi1", "dxi2", "dq1", "dq2"] + (["contact"] if unilateral else []),
        params={"plant_alpha": float(alpha), "plant_beta": float(beta),
                "plant_p": np.asarray(model.p, dtype=float)},
        feedthrough=False,
    )
    return sys


def contact_force(k: int = 1, name: str = "contact"):
    """lambda_h = lam_free + lam_gain u: the contact force of (23) with stabilization.

    Inputs  : lam_free[k], lam_gain[4k], u[4]
    Outputs : lambda_h[k]
    """
    inp = Ports(("lam_free", k), ("lam_gain", 4 * k), ("u", 4))

    def out(t, x, u, P):
        lg = ca.reshape(u[inp["lam_gain"]], 4, k).T
        return contact(u[inp["lam_free"]], lg, u[inp["u"]])

    law = Law.build("contact", 0, inp.size, ParamLayout(), out)
    return block(law, name=name, inputs=inp.labels, outputs=vec("lambda_h", k),
                 feedthrough=True)


class PlantCore:
    """The plant's terms evaluated numerically (for the verification and the studies): the
    same laws as the block (:func:`plant_terms`), as one Function of (x, alpha, beta)."""

    def __init__(self, model: NumericModel):
        cm = casadi_model(model)
        self.p = np.asarray(model.p, dtype=float)
        x = ca.SX.sym("x", STATES.size)
        alpha, beta = ca.SX.sym("alpha"), ca.SX.sym("beta")
        q, dw = x[STATES["q"]], x[STATES["dw"]]
        T, M1, n1, B1, phi, Jw, Jd = cm.call("plant", q, dw, ca.DM(self.p))
        MJ, MB, Mn, lf, lg = plant_terms(M1, n1, B1, phi, Jw, Jd, dw, alpha, beta)
        self._terms = ca.Function("plant_terms", [x, alpha, beta], [T, MJ, MB, Mn, phi, lf, lg])

    def terms(self, x, alpha, beta) -> tuple[np.ndarray, ...]:
        """(T, M1^-1 J_w^T, M1^-1 B1, M1^-1 n1, phi, lam_free, lam_gain) at x."""
        out = self._terms(np.asarray(x, dtype=float), float(alpha), float(beta))
        vector = (False, False, False, True, True, True, False)
        return tuple(np.asarray(a, dtype=float).ravel() if v else np.asarray(a, dtype=float)
                     for a, v in zip(out, vector, strict=True))

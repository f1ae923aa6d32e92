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
direct feedthrough.

States  : q (7) = (x, y, theta, phi_l, phi_r, q1, q2), dw (4) = w_dot
Inputs  : u[0..3] = (tau_l, tau_r, tau_1, tau_2)
Outputs : q[0..6], dw[0..3], phi[0..k-1], lam_free[0..k-1], lam_gain[0..4k-1]
          (row-major k x 4)
Params  : plant_alpha, plant_beta (constraint stabilization)
"""

from __future__ import annotations

import numpy as np

from ..derivation import NumericModel
from .ports import Ports, block, solve, vec


class PlantCore:
    """The plant's numerics, shared by its update and output functions.

    The terms are memoized on the identity of the state array (and alpha, beta):
    the compiled diagram (:mod:`posforce.simulation.evaluate`) hands the output and the update
    function the same array object within one right-hand-side call, so the model
    is evaluated once per call; any other caller simply recomputes.
    """

    #: the state: generalized coordinates q and the velocity w_dot
    STATES = Ports(("q", 7), ("dw", 4))

    def __init__(self, model: NumericModel):
        self.fn = model.fn.plant
        self.p = model.p
        self.k = len(model.inputs.constraint)
        self._x: np.ndarray | None = None
        self._ab: tuple[float, float] = (np.nan, np.nan)
        self._terms: tuple = ()

    def terms(self, x: np.ndarray, alpha: float, beta: float):
        if x is self._x and self._ab == (alpha, beta):
            return self._terms
        k = self.k
        q, dw = x[self.STATES["q"]], x[self.STATES["dw"]]
        T, M1, n1, B1, phi, Jw, Jd = self.fn(q, dw, self.p)
        X = np.linalg.solve(M1, np.column_stack((Jw.T, B1, n1)))  # M1^-1 [Jw^T B1 n1]
        MJ, MB, Mn = X[:, :k], X[:, k:k + 4], X[:, k + 4]
        S = Jw @ MJ
        stab = Jd + 2.0 * alpha * (Jw @ dw) + beta * beta * phi
        lam_free = solve(S, Jw @ Mn - stab)
        lam_gain = -solve(S, Jw @ MB)
        self._terms = (T, MJ, MB, Mn, phi, lam_free, lam_gain)
        self._x, self._ab = x, (alpha, beta)
        return self._terms

    def derivative(self, x, u, alpha, beta):
        T, MJ, MB, Mn, _, lam_free, lam_gain = self.terms(x, alpha, beta)
        lam = contact(lam_free, lam_gain, u)
        ddw = MB @ u + MJ @ lam - Mn
        return np.concatenate((T @ x[self.STATES["dw"]], ddw))

    def outputs(self, x, alpha, beta):
        _, _, _, _, phi, lam_free, lam_gain = self.terms(x, alpha, beta)
        return np.concatenate((x, phi, lam_free, lam_gain.ravel()))


def plant_outputs(k: int) -> Ports:
    """The plant's output ports: its state, phi and the two coefficients of lambda_h."""
    return Ports(("q", 7), ("dw", 4), ("phi", k), ("lam_free", k), ("lam_gain", 4 * k))


def contact(lam_free: np.ndarray, lam_gain: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The contact force of (23) with stabilization: lambda_h = lam_free + lam_gain u."""
    return lam_free + lam_gain @ u


def plant(model: NumericModel, *, alpha: float = 10.0, beta: float = 10.0,
          name: str = "plant"):
    """The constrained plant as a ``control.nlsys`` (see the module docstring)."""
    core = PlantCore(model)
    k = core.k

    def updfcn(t, x, u, params):
        return core.derivative(x, u, params["plant_alpha"], params["plant_beta"])

    def outfcn(t, x, u, params):
        return core.outputs(x, params["plant_alpha"], params["plant_beta"])

    sys = block(
        updfcn, outfcn, name=name, inputs=vec("u", 4),
        outputs=plant_outputs(k).labels,
        states=["x", "y", "theta", "phi_l", "phi_r", "q1", "q2",
                "dxi1", "dxi2", "dq1", "dq2"],
        params={"plant_alpha": float(alpha), "plant_beta": float(beta)},
        feedthrough=False,
    )
    sys.core = core
    return sys


def contact_force(k: int = 1, name: str = "contact"):
    """lambda_h = lam_free + lam_gain u: the contact force of (23) with stabilization.

    Inputs  : lam_free[k], lam_gain[4k], u[4]
    Outputs : lambda_h[k]
    """

    inp = Ports(("lam_free", k), ("lam_gain", 4 * k), ("u", 4))
    i_free, i_gain, i_u = inp["lam_free"], inp["lam_gain"], inp["u"]

    def outfcn(t, x, u, params):
        return contact(u[i_free], u[i_gain].reshape(k, 4), u[i_u])

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=vec("lambda_h", k),
                 feedthrough=True)

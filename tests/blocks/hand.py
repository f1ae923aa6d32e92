"""An independent hand computation of the robot, for the blocks' unit tests.

Written from the robot's geometry alone (the positions of the bodies, the wheels'
no-slip conditions, the tip height: the project's description of Figure 1), not from
:mod:`posforce.derivation`: the kinetic energy of each body is written out here, the
inertia matrix is its Hessian, the Coriolis matrix its Christoffel form, and the map
q_dot = T(q) w_dot is solved by hand from the no-slip conditions.  The blocks are
compared with this, never with the generated functions they call.

Coordinates as in the project: q = (x, y, theta, phi_l, phi_r, q1, q2),
w = (xi_1, q1, q2) with xi_1 = (x + e cos theta, y + e sin theta), zeta = (xi_1, q1);
the holonomic constraint phi = l1 + l2 sin q2 (tip on the floor), q2 constrained.
Link 2 is written with its lumped parameters a (first moment about the hinge) and b
(second moment about the hinge, across the rod), which a controller's model may
replace by an estimate; the true values of a uniform rod are m2 l2 / 2, m2 l2^2 / 3.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import sympy as sp

#: names of the parameter vector of the hand model, in order
NAMES = ("m1", "m2", "mc", "Ic", "l1", "l2", "l", "r", "d", "e", "g", "a", "b")

#: the tests' physical parameters: none is the paper's value, so that a parameter read
#: from the wrong slot shows
PHYSICAL = {"m1": 17.0, "m2": 23.0, "mc": 41.0, "Ic": 2.7, "l1": 0.8, "l2": 1.1,
            "l": 0.35, "r": 0.4, "d": 0.12, "e": 0.25, "g": 9.81}


def with_rod(physical: dict) -> dict:
    """The physical parameters with link 2's lumped a, b of a thin uniform rod."""
    out = dict(physical)
    out["a"] = physical["m2"] * physical["l2"] / 2  # int_0^l2 s (m2/l2) ds
    out["b"] = physical["m2"] * physical["l2"] ** 2 / 3  # int_0^l2 s^2 (m2/l2) ds
    return out


#: the true parameters of the tests' robot
TRUE = with_rod(PHYSICAL)


def agree(actual, expected, rtol: float = 1e-9) -> bool:
    """Whether two arrays agree to ``rtol`` relative to the larger of 1 and max |expected|."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    if actual.shape != expected.shape:
        return False
    scale = max(1.0, float(np.max(np.abs(expected), initial=0.0)))
    return bool(np.max(np.abs(actual - expected), initial=0.0) <= rtol * scale)


class HandModel:
    """The robot's equations of motion, derived in this file (numbers in, numbers out).

    Every method takes the parameters as a dict with the keys :data:`NAMES`.
    """

    def __init__(self) -> None:
        q = sp.Matrix(sp.symbols("x y theta phi_l phi_r q1 q2", real=True))
        dq = sp.Matrix(sp.symbols("dx dy dtheta dphi_l dphi_r dq1 dq2", real=True))
        dw = sp.Matrix(sp.symbols("dxi_x dxi_y dw_q1 dw_q2", real=True))
        par = sp.symbols(" ".join(NAMES), positive=True)
        m1, m2, mc, Ic, l1, l2, l, r, d, e, g, a, b = par
        x, y, th, _, _, q1, q2 = q
        c, s = sp.cos(th), sp.sin(th)

        def rate(expr):  # time derivative along q_dot = dq
            return sp.Matrix(expr).jacobian(q) * dq

        # bodies: platform (mass at the axle midpoint, yaw inertia), link 1 (vertical rod
        # at p0: only translation contributes), link 2 (rod from the hinge along u)
        p0 = sp.Matrix([x + d * c, y + d * s, 0])
        hinge = p0 + sp.Matrix([0, 0, l1])
        psi = th + q1
        u = sp.Matrix([sp.cos(q2) * sp.cos(psi), sp.cos(q2) * sp.sin(psi), sp.sin(q2)])
        v_c, v0, v_h, v_u = rate([x, y]), rate(p0), rate(hinge), rate(u)
        kinetic = (mc * v_c.dot(v_c) / 2 + Ic * dq[2] ** 2 / 2
                   + m1 * v0.dot(v0) / 2
                   # int_0^l2 1/2 rho |v_h + s u_dot|^2 ds with first moment a, second b
                   + m2 * v_h.dot(v_h) / 2 + a * v_h.dot(v_u) + b * v_u.dot(v_u) / 2)
        potential = g * (m1 * l1 / 2 + m2 * l1 + a * sp.sin(q2))
        Q = sp.hessian(kinetic, dq)
        C = sp.zeros(7, 7)
        for i in range(7):
            for j in range(7):
                C[i, j] = sum(
                    (sp.diff(Q[i, j], q[k]) + sp.diff(Q[i, k], q[j]) - sp.diff(Q[j, k], q[i]))
                    * dq[k] / 2 for k in range(7))
        D = sp.Matrix([potential]).jacobian(q).T

        # no-slip: no lateral motion of the axle midpoint; each wheel rolls, r dphi = v -+ l w
        A = sp.Matrix([[s, -c, 0, 0, 0, 0, 0],
                       [c, s, -l, -r, 0, 0, 0],
                       [c, s, l, 0, -r, 0, 0]])
        # q_dot from w_dot: invert xi1_dot = (v c - e w s, v s + e w c) for (v, w)
        v = c * dw[0] + s * dw[1]
        om = (-s * dw[0] + c * dw[1]) / e
        qdot = sp.Matrix([v * c, v * s, om, (v - l * om) / r, (v + l * om) / r, dw[2], dw[3]])
        T = qdot.jacobian(dw)
        Tdot = sp.Matrix(7, 4, lambda i, j: sp.Matrix([T[i, j]]).jacobian(q).dot(qdot))
        xi1 = sp.Matrix([x + e * c, y + e * s])
        H = xi1.jacobian(q)
        phi = sp.Matrix([l1 + l2 * sp.sin(q2)])
        J = phi.jacobian(q)
        Jw = J * T
        # w_dot = L zeta_dot on the surface: the constrained velocity solves Jw w_dot = 0
        L = sp.zeros(4, 3)
        L[:3, :3] = sp.eye(3)
        L[3, :] = -Jw[:, :3] / Jw[0, 3]
        Ldot = sp.Matrix(4, 3, lambda i, j: sp.Matrix([L[i, j]]).jacobian(q).dot(qdot))

        def fn(expr, *groups):
            f = sp.lambdify([*groups, par], expr, "numpy")
            return lambda *vals: np.array(f(*vals), dtype=float)

        self._Q = fn(Q, q)
        self._C = fn(C, q, dq)
        self._D = fn(D, q)
        self._A = fn(A, q)
        self._Adot_dq = fn(rate(A * dq), q, dq)
        self._T = fn(T, q)
        self._Tdot = fn(Tdot, q, dw)
        self._xi1 = fn(xi1, q)
        self._H = fn(H, q)
        self._Hdot_dq = fn(rate(H * dq), q, dq)
        self._phi = fn(phi, q)
        self._J = fn(J, q)
        self._Jdot_dq = fn(rate(J * dq), q, dq)
        self._L = fn(L, q)
        self._Ldot = fn(Ldot, q, dw)
        #: generalized forces of the torques (tau_l, tau_r, tau_1, tau_2): they act on
        #: phi_l, phi_r, q1, q2
        self.Bfull = np.zeros((7, 4))
        self.Bfull[3:, :] = np.eye(4)

    @staticmethod
    def _p(p: dict) -> list[float]:
        return [p[n] for n in NAMES]

    # ------------------------------------------------------------ generalized coordinates
    def Q(self, q, p):
        return self._Q(q, self._p(p))

    def C(self, q, dq, p):
        return self._C(q, dq, self._p(p))

    def D(self, q, p):
        return self._D(q, self._p(p)).ravel()

    def A(self, q, p):
        return self._A(q, self._p(p))

    def Adot_dq(self, q, dq, p):
        return self._Adot_dq(q, dq, self._p(p)).ravel()

    def T(self, q, p):
        return self._T(q, self._p(p))

    def Tdot(self, q, dw, p):
        return self._Tdot(q, dw, self._p(p))

    def xi1(self, q, p):
        return self._xi1(q, self._p(p)).ravel()

    def H(self, q, p):
        """d xi_1 / d q."""
        return self._H(q, self._p(p))

    def Hdot_dq(self, q, dq, p):
        return self._Hdot_dq(q, dq, self._p(p)).ravel()

    def phi(self, q, p):
        return self._phi(q, self._p(p)).ravel()

    def J(self, q, p):
        return self._J(q, self._p(p))

    def Jdot_dq(self, q, dq, p):
        return self._Jdot_dq(q, dq, self._p(p)).ravel()

    def L(self, q, p):
        return self._L(q, self._p(p))

    def Ldot(self, q, dw, p):
        return self._Ldot(q, dw, self._p(p))

    def w(self, q, p):
        """w = (xi_1, q1, q2)."""
        return np.concatenate((self.xi1(q, p), q[5:7]))

    def zeta(self, q, p):
        """zeta = (xi_1, q1)."""
        return np.concatenate((self.xi1(q, p), q[5:6]))

    # ------------------------------------------------------------ linearizing coordinates
    def linearized(self, q, dw, p):
        """M1, C1, D1, B1 of (14): T^T Q T, T^T (C T + Q T_dot), T^T D, T^T [B 0; 0 I]."""
        T, Q = self.T(q, p), self.Q(q, p)
        C = self.C(q, T @ dw, p)
        return (T.T @ Q @ T, T.T @ (C @ T + Q @ self.Tdot(q, dw, p)), T.T @ self.D(q, p),
                T.T @ self.Bfull)

    def Jw(self, q, p):
        """d phi / d w = J T."""
        return self.J(q, p) @ self.T(q, p)

    def reduced(self, q, dw, p):
        """M_L = L^T M1 L, C_L = L^T (M1 L_dot + C1 L), D_L = L^T D1 of (21)."""
        M1, C1, D1, _ = self.linearized(q, dw, p)
        L = self.L(q, p)
        return L.T @ M1 @ L, L.T @ (M1 @ self.Ldot(q, dw, p) + C1 @ L), L.T @ D1

    # ------------------------------------------------------------ constrained motion
    def constrained_motion(self, q, dw, u, p, alpha, beta):
        """q_ddot and lambda_h of the robot with both kinds of constraints, in q.

        Solves Q q_dd + C q_d + D = B u + A^T mu + J^T lambda_h together with the
        differentiated no-slip conditions A q_dd + A_dot q_d = 0 and the stabilized
        holonomic constraint phi_dd + 2 alpha phi_d + beta^2 phi = 0.

        Returns
        -------
        (q_dot, q_ddot, lambda_h, w_ddot)
        """
        dq = self.T(q, p) @ dw
        Q, A, J = self.Q(q, p), self.A(q, p), self.J(q, p)
        K = np.zeros((11, 11))
        K[:7, :7], K[:7, 7:10], K[:7, 10:] = Q, -A.T, -J.T
        K[7:10, :7], K[10:, :7] = A, J
        rhs = np.concatenate((
            self.Bfull @ u - self.C(q, dq, p) @ dq - self.D(q, p),
            -self.Adot_dq(q, dq, p),
            -self.Jdot_dq(q, dq, p) - 2 * alpha * J @ dq - beta ** 2 * self.phi(q, p),
        ))
        sol = np.linalg.solve(K, rhs)
        ddq, lam = sol[:7], sol[10:]
        ddw = np.concatenate((self.H(q, p) @ ddq + self.Hdot_dq(q, dq, p), ddq[5:7]))
        return dq, ddq, lam, ddw


@cache
def hand_model() -> HandModel:
    """The hand model, built once per test session (about a second of SymPy)."""
    return HandModel()


def pack(labels, **signals) -> np.ndarray:
    """A vector ordered as ``labels`` (``'q[0]'``, ...) from vector signals given by name.

    Every label must be given: the tests place their inputs by signal name, never by
    offset, so a block that reorders its ports is still fed what its names say.
    """
    values = {}
    for name, vec in signals.items():
        for i, value in enumerate(np.atleast_1d(np.asarray(vec, float)).ravel()):
            values[f"{name}[{i}]"] = value
    missing = [lab for lab in labels if lab not in values]
    extra = set(values) - set(labels)
    if missing or extra:
        raise KeyError(f"pack: missing {missing}, not ports: {sorted(extra)}")
    return np.array([values[lab] for lab in labels])


def unpack(labels, y, name: str) -> np.ndarray:
    """The vector signal ``name`` out of ``y`` ordered as ``labels``."""
    idx = [i for i, lab in enumerate(labels) if lab.startswith(f"{name}[")]
    if not idx:
        raise KeyError(f"unpack: no signal {name!r} in {labels}")
    order = sorted(idx, key=lambda i: int(labels[i][len(name) + 1:-1]))
    return np.asarray(y, float)[order]

"""The symbolic model of the paper, derived once from :mod:`derivation.robot`.

Physics in as data (the robot spec, the holonomic constraint, the unknown
parameters), matrices out as read-only, cached properties -- in the style of
``sympy.physics.mechanics.LagrangesMethod``.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property

import sympy as sp

from . import constraints, lagrange, reduction, regressor, robot
from .expressions import ExpressionTooLarge, check_constraint_text
from .parameters import ModelInputs

#: symbols for the velocity in linearizing coordinates w_dot = (xi1_dot, q_r_dot)
dw = sp.Matrix(sp.symbols("dxi1 dxi2 dq1 dq2", real=True))
#: reference velocity and acceleration of zeta (25)
zr_d = sp.Matrix(sp.symbols("dzr1 dzr2 dzr3", real=True))
zr_dd = sp.Matrix(sp.symbols("ddzr1 ddzr2 ddzr3", real=True))


class SymbolicModel:
    """The paper's model, derived from first principles.

    All matrices are in the paper's notation; see the module docstrings of
    :mod:`derivation.lagrange`, :mod:`derivation.constraints` and
    :mod:`derivation.reduction` for the equations.
    """

    def __init__(self, inputs: ModelInputs | None = None, spec: robot.RobotSpec | None = None,
                 compact: bool = False):
        #: keep product forms (for code generation) instead of expanded sums
        self.compact = compact
        self.inputs = inputs or ModelInputs()
        self.spec = spec or robot.paper_robot(self.inputs.auxiliary)
        self.q, self.dq, self.ddq = robot.q, robot.dq, robot.ddq
        self.dw = dw
        n = self.spec.n_platform
        self.n = n
        self.p = len(self.q) - n
        self.q_m, self.q_r = self.q[:n, :], self.q[n:, :]
        self.dq_m = self.dq[:n, :]
        table = robot.symbol_table()
        for text in self.inputs.constraint:  # bounded before SymPy evaluates its constants
            if isinstance(text, str):
                try:
                    check_constraint_text(text)
                except ExpressionTooLarge as exc:
                    raise ValueError(f"constraint: {text!r}: {exc}") from None
        try:
            self.phi = sp.Matrix([sp.sympify(c, locals=table) for c in self.inputs.constraint])
        except (sp.SympifyError, SyntaxError, TypeError) as exc:
            raise ValueError(f"constraint: cannot parse {self.inputs.constraint!r}") from exc
        allowed = set(self.q_r) | set(robot.PARAMS.values())
        extra = self.phi.free_symbols - allowed
        if extra:
            names = ", ".join(sorted(s.name for s in extra))
            raise ValueError(
                f"constraint: phi(q_r) may use q1, q2 and parameters only, not {names}")
        rnames = [s.name for s in self.q_r]
        bad = [c for c in self.inputs.constrained if c not in rnames]
        if bad or len(self.inputs.constrained) != len(self.phi):
            raise ValueError(
                f"constrained: need {len(self.phi)} of {rnames} (one per constraint), "
                f"got {list(self.inputs.constrained)}"
            )
        self.unknowns = [table[u] for u in self.inputs.unknowns if u in table]
        missing = [u for u in self.inputs.unknowns if u not in table]
        if missing:
            raise ValueError(f"unknowns: not a parameter: {missing[0]}")
        # w = (xi1, q_r); indices in w of zeta (free) and of q_2r (constrained)
        m = self.spec.linearizing_output.shape[0]
        self.m = m
        self.constrained_idx = [m + rnames.index(c) for c in self.inputs.constrained]
        self.free_idx = [i for i in range(m + self.p) if i not in self.constrained_idx]

    # -------------------------------------------------- generalized coordinates
    @cached_property
    def kinetic(self) -> sp.Expr:
        """Kinetic energy T(q, dq)."""
        return lagrange.kinetic_energy(self.spec.bodies, self.q, self.dq)

    @cached_property
    def potential(self) -> sp.Expr:
        """Potential energy V(q)."""
        return lagrange.potential_energy(self.spec.bodies, self.spec.gravity)

    @cached_property
    def Q(self) -> sp.Matrix:
        """Inertia matrix Q(q) of (1)/(40)."""
        return lagrange.inertia_matrix(self.kinetic, self.dq)

    @cached_property
    def C(self) -> sp.Matrix:
        """Coriolis/centripetal matrix C(q, dq) of (41), Christoffel form."""
        return lagrange.coriolis_matrix(self.Q, self.q, self.dq)

    @cached_property
    def D(self) -> sp.Matrix:
        """Gravity vector D(q) (the paper's D, printed below (41))."""
        return lagrange.gravity_vector(self.potential, self.q)

    @cached_property
    def B(self) -> sp.Matrix:
        """Platform input matrix B of (2)."""
        return self.spec.input_matrix

    @cached_property
    def Bfull(self) -> sp.Matrix:
        """[[B, 0], [0, I]] of (2)."""
        n, mu = self.B.shape
        out = sp.zeros(n + self.p, mu + self.p)
        out[:n, :mu] = self.B
        out[n:, mu:] = sp.eye(self.p)
        return out

    # -------------------------------------------------- nonholonomic constraints
    @cached_property
    def A(self) -> sp.Matrix:
        """Pfaffian matrix A(q_m) of (3)/(42)."""
        return constraints.pfaffian_matrix(self.spec.nonholonomic, self.dq_m)

    @cached_property
    def G(self) -> sp.Matrix:
        """Null-space basis G(q_m) of (9)/(45)."""
        return constraints.auxiliary_basis(self.A, self.spec.auxiliary, self.dq_m)

    @cached_property
    def h(self) -> sp.Matrix:
        """Linearizing output xi_1 = h(q_m) of (11)/(44)."""
        return self.spec.linearizing_output

    @cached_property
    def dh(self) -> sp.Matrix:
        """dh/dq_m."""
        return self.h.jacobian(self.q_m)

    @cached_property
    def R(self) -> sp.Matrix:
        """R(q_m) of (12)/(46): eta = R xi1_dot."""
        return constraints.decoupling_matrix(self.h, self.q_m, self.G)[0]

    @cached_property
    def Rinv(self) -> sp.Matrix:
        """R^-1 = (dh/dq_m) G."""
        return constraints.decoupling_matrix(self.h, self.q_m, self.G)[1]

    # -------------------------------------------------- linearizing coordinates
    @cached_property
    def w(self) -> sp.Matrix:
        """w = (xi_1, q_r) of (14)/(47)."""
        return self.h.col_join(self.q_r)

    @cached_property
    def T(self) -> sp.Matrix:
        """q_dot = T(q) w_dot, T = blockdiag(G R, I)."""
        return reduction.velocity_map(self.G, self.R, self.p)

    @cached_property
    def W(self) -> sp.Matrix:
        """w_dot = W(q) q_dot, W = dw/dq."""
        return self.w.jacobian(self.q)

    @cached_property
    def _linearized(self):
        return reduction.linearized(self.Q, self.C, self.D, self.B, self.T, self.q, self.dq, dw,
                                    expand=not self.compact)

    @property
    def M1(self) -> sp.Matrix:
        """Inertia in linearizing coordinates, (14)."""
        return self._linearized[0]

    @property
    def C1(self) -> sp.Matrix:
        """Coriolis matrix in linearizing coordinates, (14), function of (q, w_dot)."""
        return self._linearized[1]

    @property
    def D1(self) -> sp.Matrix:
        """Gravity in linearizing coordinates, (14)."""
        return self._linearized[2]

    @property
    def B1(self) -> sp.Matrix:
        """Input matrix in linearizing coordinates, (14)."""
        return self._linearized[3]

    @property
    def Tdot(self) -> sp.Matrix:
        """d/dt T along q_dot = T w_dot."""
        return self._linearized[4]

    # -------------------------------------------------- holonomic constraint
    @cached_property
    def J(self) -> sp.Matrix:
        """J = d phi / d q of (8) (k x 7)."""
        return constraints.holonomic(self.phi, self.q)

    @cached_property
    def Jw(self) -> sp.Matrix:
        """J_xi of (15)/(48): d phi / d w = J T (k x 4)."""
        return (self.J * self.T).applyfunc(sp.simplify)

    @cached_property
    def Jw_dot_dw(self) -> sp.Matrix:
        """J_xi_dot w_dot, the velocity term of (22)."""
        Jdot = lagrange.time_derivative(self.Jw, self.q, self.T * dw)
        out = Jdot * dw
        return out if self.compact else out.applyfunc(sp.expand)

    @cached_property
    def L(self) -> sp.Matrix:
        """L(zeta) of (17): w_dot = L zeta_dot, J_xi L = 0."""
        return reduction.tangent_basis(self.Jw, self.free_idx, self.constrained_idx)

    @cached_property
    def Ldot(self) -> sp.Matrix:
        """d/dt L along q_dot = T w_dot."""
        out = lagrange.time_derivative(self.L, self.q, self.T * dw)
        return out if self.compact else out.applyfunc(sp.expand)

    @cached_property
    def _reduced(self):
        return reduction.reduced(self.M1, self.C1, self.D1, self.L, self.Ldot,
                                 expand=not self.compact)

    @property
    def ML(self) -> sp.Matrix:
        """Reduced inertia M_L = L^T M1 L of (21)."""
        return self._reduced[0]

    @property
    def CL(self) -> sp.Matrix:
        """Reduced Coriolis matrix C_L = L^T (M1 L_dot + C1 L) of (21)."""
        return self._reduced[1]

    @property
    def DL(self) -> sp.Matrix:
        """Reduced gravity D_L = L^T D1 of (21)."""
        return self._reduced[2]

    # -------------------------------------------------- regressor (35)
    @cached_property
    def tau_reduced(self) -> sp.Matrix:
        """M_L zeta_r_dd + C_L zeta_r_d + D_L, the model part of (25)."""
        tau = self.ML * zr_dd + self.CL * zr_d + self.DL
        return tau if self.compact else tau.applyfunc(sp.expand)

    @cached_property
    def _regressor(self):
        return regressor.linear_parametrization(self.tau_reduced, self.unknowns,
                                                expand=not self.compact)

    @property
    def known(self) -> sp.Matrix:
        """Known part M_OL zr_dd + C_OL zr_d + D_OL of (35)."""
        return self._regressor[0]

    @property
    def Y(self) -> sp.Matrix:
        """Regressor Y(q, dq, zr_d, zr_dd) of (35)."""
        return self._regressor[1]

    # -------------------------------------------------- helpers
    @property
    def parameter_symbols(self) -> list[sp.Symbol]:
        """Order of the numeric parameter vector: PARAM_NAMES then a, b."""
        return [robot.PARAMS[n] for n in robot.PARAM_NAMES] + [robot.a, robot.b]


def symbolic_model(
    constraint: Sequence[str] | str | None = None,
    constrained: Sequence[str] | None = None,
    unknowns: Sequence[str] | None = None,
    auxiliary: str = "paper",
) -> SymbolicModel:
    """Build the symbolic model (derivation is lazy: matrices are computed on access)."""
    if isinstance(constraint, str):
        constraint = (constraint,)
    inputs = ModelInputs(
        constraint=tuple(constraint) if constraint else (robot.DEFAULT_CONSTRAINT,),
        constrained=tuple(constrained) if constrained else robot.DEFAULT_CONSTRAINED,
        unknowns=tuple(unknowns) if unknowns is not None else robot.DEFAULT_UNKNOWNS,
        auxiliary=auxiliary,
    )
    return SymbolicModel(inputs)

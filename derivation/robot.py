"""The robot of the paper's Figure 1, as data.

This is the only module that knows the geometry (``docs/conventions.md``):
a unicycle platform with two massless wheels carrying an RR arm.  Everything
else in :mod:`derivation` is generic and works from the :class:`RobotSpec`
returned by :func:`paper_robot`.

Each rigid body is described by the position of a body-fixed origin ``r(q)``,
its rotation ``R(q)`` and its barycentric inertial parameters: mass ``m``,
first moment ``h = m c`` (body frame) and second moment
``J = int rho rho^T dm`` about the origin (body frame).  The kinetic energy is
then linear in these parameters::

    T = 1/2 m |r_dot|^2 + r_dot . (R_dot h) + 1/2 tr(R_dot J R_dot^T),

which is why link 2 is naturally written with the paper's lumped parameters
``a = m2 l2 / 2`` (first moment about the hinge) and ``b = m2 l2^2 / 3``
(inertia about the hinge, across the rod).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from .parameters import (  # noqa: F401  (re-exported)
    DEFAULT_CONSTRAINED,
    DEFAULT_CONSTRAINT,
    DEFAULT_PARAMS,
    DEFAULT_UNKNOWNS,
    PARAM_NAMES,
    lumped,
)

# ---------------------------------------------------------------- symbols
t = sp.Symbol("t", real=True)

#: generalized coordinates q = (x, y, theta, phi_l, phi_r, q1, q2)
COORD_NAMES = ("x", "y", "theta", "phi_l", "phi_r", "q1", "q2")
q = sp.Matrix(sp.symbols("x y theta phi_l phi_r q1 q2", real=True))
dq = sp.Matrix(sp.symbols("dx dy dtheta dphi_l dphi_r dq1 dq2", real=True))
ddq = sp.Matrix(sp.symbols("ddx ddy ddtheta ddphi_l ddphi_r ddq1 ddq2", real=True))
x, y, theta, phi_l, phi_r, q1, q2 = q

#: physical parameters, in the paper's names (the numeric parameter vector order)
m1, m2, mc, Ic, l1, l2, l, r, d, e, g = sp.symbols(" ".join(PARAM_NAMES), positive=True)
PARAMS = {s.name: s for s in (m1, m2, mc, Ic, l1, l2, l, r, d, e, g)}

#: lumped (barycentric) parameters of link 2, as printed below (40)
a, b = sp.symbols("a b", positive=True)
PARAMS_LUMPED = {"a": a, "b": b}
LUMPED = {PARAMS_LUMPED[name]: value for name, value in lumped(PARAMS).items()}


def _rot_z(angle: sp.Expr) -> sp.Matrix:
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _rot_y(angle: sp.Expr) -> sp.Matrix:
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.Matrix([[c, 0, s], [0, 1, 0], [-s, 0, c]])


@dataclass(frozen=True)
class Body:
    """A rigid body: origin, rotation and barycentric inertial parameters."""

    name: str
    origin: sp.Matrix  # 3x1, world frame, function of q
    rotation: sp.Matrix  # 3x3, body -> world, function of q
    mass: sp.Expr
    first_moment: sp.Matrix  # 3x1 body frame, m * c
    second_moment: sp.Matrix  # 3x3 body frame, int rho rho^T dm


@dataclass(frozen=True)
class RobotSpec:
    """Everything the generic derivation needs to know about the robot.

    Attributes
    ----------
    bodies : rigid bodies (kinetic and potential energy).
    gravity : gravity vector in the world frame.
    n_platform : number of platform coordinates n (q_m = q[:n]).
    input_matrix : B of (2), (n x m_u), platform torques u_m -> generalized forces.
    nonholonomic : velocity expressions (linear in dq) that vanish, as (42).
    auxiliary : the auxiliary velocities eta as expressions of dq (defines G).
    linearizing_output : h(q_m) of (11)/(44).
    """

    bodies: tuple[Body, ...]
    gravity: sp.Matrix
    n_platform: int
    input_matrix: sp.Matrix
    nonholonomic: tuple[sp.Expr, ...]
    auxiliary: tuple[sp.Expr, ...]
    linearizing_output: sp.Matrix
    extra: dict = field(default_factory=dict)


def tip_position() -> sp.Matrix:
    """Position of the end-effector (tip of link 2) in the world frame."""
    p0 = sp.Matrix([x + d * sp.cos(theta), y + d * sp.sin(theta), 0])
    u = _rot_z(theta + q1) * _rot_y(-q2) * sp.Matrix([1, 0, 0])
    return p0 + sp.Matrix([0, 0, l1]) + l2 * u


def drawing_points() -> dict[str, sp.Matrix]:
    """Named points of the robot for pictures (world frame): platform centre,
    arm base p0, hinge, tip, wheel centres (wheels of radius r at lateral +-l)."""
    p0 = sp.Matrix([x + d * sp.cos(theta), y + d * sp.sin(theta), 0])
    lateral = sp.Matrix([-sp.sin(theta), sp.cos(theta), 0])
    return {
        "centre": sp.Matrix([x, y, 0]),
        "base": p0,
        "hinge": p0 + sp.Matrix([0, 0, l1]),
        "tip": tip_position(),
        "wheel_left": sp.Matrix([x, y, r]) + l * lateral,
        "wheel_right": sp.Matrix([x, y, r]) - l * lateral,
    }


def paper_robot(auxiliary: str = "paper") -> RobotSpec:
    """The mobile manipulator of Fig. 1 as described in ``docs/conventions.md``.

    Parameters
    ----------
    auxiliary : ``"paper"`` (default) for eta = (r dphi_r / 2, r dphi_l / 2),
        the basis in which the printed G of (45) is written, or ``"unicycle"``
        for eta = (v, omega) = (forward speed, yaw rate).
    """
    heading = _rot_z(theta)
    platform = Body(
        "platform",
        origin=sp.Matrix([x, y, 0]),
        rotation=heading,
        mass=mc,
        first_moment=sp.zeros(3, 1),
        # planar body: polar inertia Ic = Jxx + Jyy about the vertical axis
        second_moment=sp.diag(Ic / 2, Ic / 2, 0),
    )
    p0 = sp.Matrix([x + d * sp.cos(theta), y + d * sp.sin(theta), 0])
    yaw = _rot_z(theta + q1)
    link1 = Body(
        "link1",
        origin=p0,
        rotation=yaw,
        mass=m1,
        first_moment=sp.Matrix([0, 0, m1 * l1 / 2]),
        # thin rod along body z: no inertia about its own axis
        second_moment=sp.diag(0, 0, m1 * l1**2 / 3),
    )
    link2 = Body(
        "link2",
        origin=p0 + sp.Matrix([0, 0, l1]),
        # body x axis along the rod, elevated by q2 above the horizontal
        rotation=yaw * _rot_y(-q2),
        mass=m2,
        first_moment=sp.Matrix([a, 0, 0]),
        second_moment=sp.diag(b, 0, 0),
    )
    dx, dy, dth, dpl, dpr = dq[:5]
    nonholonomic = (
        dx * sp.sin(theta) - dy * sp.cos(theta),
        dx * sp.cos(theta) + dy * sp.sin(theta) - l * dth - r * dpl,
        dx * sp.cos(theta) + dy * sp.sin(theta) + l * dth - r * dpr,
    )
    if auxiliary == "paper":
        aux = (r * dpr / 2, r * dpl / 2)
    elif auxiliary == "unicycle":
        aux = (dx * sp.cos(theta) + dy * sp.sin(theta), dth)
    else:
        raise ValueError(f"auxiliary must be 'paper' or 'unicycle', not {auxiliary!r}")
    B = sp.Matrix([[0, 0], [0, 0], [0, 0], [1, 0], [0, 1]])
    return RobotSpec(
        bodies=(platform, link1, link2),
        gravity=sp.Matrix([0, 0, -g]),
        n_platform=5,
        input_matrix=B,
        nonholonomic=nonholonomic,
        auxiliary=aux,
        linearizing_output=sp.Matrix([x + e * sp.cos(theta), y + e * sp.sin(theta)]),
    )


def symbol_table() -> dict[str, sp.Symbol]:
    """Names usable in a constraint expression: coordinates and parameters."""
    table = {s.name: s for s in q}
    table.update(PARAMS)
    table.update({"a": a, "b": b})
    return table

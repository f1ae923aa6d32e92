"""Actuator torque limits (block ``actuators``): the torque the motors apply.

    u = clip(u_cmd, -tau_max, tau_max)            (per actuator)
    t_sat_dot = 1 where |u_cmd| > tau_max, else 0

The allocation's torque (24) is the commanded torque ``u_cmd``; the plant and the
contact force get the applied torque ``u``.  Each actuator's saturated time (the
time in which |u_cmd| > tau_max) is integrated as a state ``t_sat`` whose rate is
the indicator above: the integrator's error control sees the indicator's jump at
every saturation's start and end and shortens its steps there, so ``t_sat`` is the
saturated time to the run's tolerances (not to an output grid).  The block is in the
diagram only with a scenario's ``[actuators] torque_limit`` (off by default).

States  : t_sat[4] (seconds each actuator saturated, from 0)
Inputs  : u_cmd[4] (tau_l, tau_r, tau_1, tau_2 as allocated)
Outputs : u[4] (applied), t_sat[4]
Params  : act_torque_limit[4] (tau_max, N m, positive)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .ports import Law, ParamLayout, Ports, block, vec

#: the prefix of the block's parameter names
PREFIX = "act_"
#: the actuators (the torque vector u: tau_l, tau_r, tau_1, tau_2, as
#: :data:`posforce.simulation.metrics.ACTUATORS` names them)
N_U = 4


def applied_torque(u_cmd, tau_max):
    """The applied torque: the commanded one clipped to [-tau_max, tau_max]."""
    return ca.fmin(ca.fmax(u_cmd, -tau_max), tau_max)


def saturation_rate(u_cmd, tau_max):
    """d t_sat / dt: 1 while |u_cmd| > tau_max (the actuator saturates), else 0."""
    return ca.if_else(ca.fabs(u_cmd) > tau_max, 1.0, 0.0)


def actuators(torque_limit, name: str = "actuators"):
    """The actuator block (see the module docstring); ``torque_limit`` (4,) in N m."""
    limit = np.asarray(torque_limit, dtype=float).reshape(N_U)
    inp = Ports(("u_cmd", N_U))
    layout = ParamLayout((PREFIX + "torque_limit", (N_U,)))

    def out(t, x, u, P):
        return ca.vertcat(applied_torque(u[inp["u_cmd"]], P[PREFIX + "torque_limit"]), x)

    def upd(t, x, u, P):
        return saturation_rate(u[inp["u_cmd"]], P[PREFIX + "torque_limit"])

    law = Law.build("actuators", N_U, inp.size, layout, out, upd)
    return block(law, name=name, inputs=inp.labels, outputs=vec("u", N_U) + vec("t_sat", N_U),
                 states=vec("t_sat_state", N_U),
                 params={PREFIX + "torque_limit": limit}, feedthrough=True)


__all__ = ["N_U", "actuators", "applied_torque", "saturation_rate"]

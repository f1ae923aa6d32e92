"""Actuator torque limits (block ``actuators``): the torque the motors apply.

Without a rate limit the applied torque is the commanded one clipped::

    u = clip(u_cmd, -tau_max, tau_max)            (per actuator)

With a rate limit R [N m/s] the applied torque is a state that follows the clipped
command as a first-order lag of time constant T_a whose slew rate is bounded by R::

    u_dot = clip((clip(u_cmd, -tau_max, tau_max) - u) / T_a, -R, R)

(a motor whose torque loop has the bandwidth 1/T_a and whose torque cannot change
faster than R; as T_a -> 0 and R -> infinity it becomes the clipped command; it
starts at the clipped command of t = 0).  In both models

    t_sat_dot = 1 where |u_cmd| > tau_max, else 0

The allocation's torque (24) is the commanded torque ``u_cmd``; the plant and the
contact force get the applied torque ``u``.  Each actuator's saturated time (the
time in which |u_cmd| > tau_max) is integrated as a state ``t_sat`` whose rate is
the indicator above: the integrator's error control sees the indicator's jump at
every saturation's start and end and shortens its steps there, so ``t_sat`` is the
saturated time to the run's tolerances (not to an output grid).  The block is in the
diagram only with a scenario's ``[actuators] torque_limit`` (off by default).

States  : t_sat[4] (seconds each actuator saturated, from 0); with a rate limit first
          u_state[4] (the applied torque)
Inputs  : u_cmd[4] (tau_l, tau_r, tau_1, tau_2 as allocated)
Outputs : u[4] (applied), t_sat[4]
Params  : act_torque_limit[4] (tau_max, N m, positive); with a rate limit
          act_rate_limit[4] (R, N m/s) and act_time_constant (T_a, s)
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


def slew_rate(u_cmd, u, tau_max, rate_max, T_a):
    """d u / dt of a rate-limited actuator: the lag toward the clipped command, its rate
    clipped to [-rate_max, rate_max]."""
    return ca.fmin(ca.fmax((applied_torque(u_cmd, tau_max) - u) / T_a, -rate_max), rate_max)


def saturation_rate(u_cmd, tau_max):
    """d t_sat / dt: 1 while |u_cmd| > tau_max (the actuator saturates), else 0."""
    return ca.if_else(ca.fabs(u_cmd) > tau_max, 1.0, 0.0)


def actuators(torque_limit, rate_limit=None, time_constant: float | None = None,
              name: str = "actuators"):
    """The actuator block (see the module docstring); ``torque_limit`` (4,) in N m and,
    given, ``rate_limit`` (4,) in N m/s with ``time_constant`` T_a in s."""
    limit = np.broadcast_to(np.asarray(torque_limit, dtype=float), (N_U,)).copy()
    inp = Ports(("u_cmd", N_U))
    L = PREFIX + "torque_limit"
    if rate_limit is None:
        layout = ParamLayout((L, (N_U,)))

        def out(t, x, u, P):
            return ca.vertcat(applied_torque(u[inp["u_cmd"]], P[L]), x)

        def upd(t, x, u, P):
            return saturation_rate(u[inp["u_cmd"]], P[L])

        law = Law.build("actuators", N_U, inp.size, layout, out, upd)
        return block(law, name=name, inputs=inp.labels,
                     outputs=vec("u", N_U) + vec("t_sat", N_U), states=vec("t_sat_state", N_U),
                     params={L: limit}, feedthrough=True)
    if time_constant is None:
        raise ValueError("actuators: a rate limit needs the time constant T_a")
    R, T = PREFIX + "rate_limit", PREFIX + "time_constant"
    layout = ParamLayout((L, (N_U,)), (R, (N_U,)), (T, ()))
    xs = Ports(("u", N_U), ("t_sat", N_U))

    def out_rate(t, x, u, P):
        return x  # (u, t_sat): the applied torque is a state (no feedthrough)

    def upd_rate(t, x, u, P):
        cmd = u[inp["u_cmd"]]
        return ca.vertcat(slew_rate(cmd, x[xs["u"]], P[L], P[R], P[T]),
                          saturation_rate(cmd, P[L]))

    law = Law.build("actuators", xs.size, inp.size, layout, out_rate, upd_rate)
    rates = np.broadcast_to(np.asarray(rate_limit, dtype=float), (N_U,)).copy()
    return block(law, name=name, inputs=inp.labels,
                 outputs=vec("u", N_U) + vec("t_sat", N_U),
                 states=vec("u_state", N_U) + vec("t_sat_state", N_U),
                 params={L: limit, R: rates, T: float(time_constant)}, feedthrough=False)


__all__ = ["N_U", "actuators", "applied_torque", "saturation_rate", "slew_rate"]

"""The zero-order hold of a sampled-data loop (block ``hold``): the torque the motors get.

At every sample instant t_k = k T_s the controller's torque, computed from the state
sampled at t_k (the state before the instant's resets), is latched; between samples the
latched value is held:

    delay = 0:  u(t) = u_cmd(t_k)              for t in [t_k, t_{k+1})
    delay = 1:  u(t) = u_cmd(t_{k-1})          (one sample of computation delay;
                                                 u = 0 on [0, T_s), before the first
                                                 computed torque arrives)

The held values are states with zero dynamics (``upd`` = 0) that only the jump map
(:attr:`posforce.blocks.ports.Law.jump`, applied by :mod:`posforce.simulation.sampled` at
every t_k) changes:

    delay = 0:  held := u_cmd
    delay = 1:  applied := pending,  pending := u_cmd

The output is the applied value alone, so the block has no feedthrough.

States  : held[n] (delay 0); applied[n], pending[n] (delay 1)
Inputs  : u_cmd[n] (the controller's torque; the name is the caller's)
Outputs : u[n] (the held torque; the name is the caller's)
Params  : none
"""

from __future__ import annotations

import casadi as ca

from .ports import Law, ParamLayout, block, vec

#: the computation delays a hold supports, in samples
DELAYS: tuple[int, ...] = (0, 1)


def held_jump(registers, u_cmd, n: int, delay: int):
    """The hold's reset at a sample instant: the registers after it (see the module
    docstring); ``registers`` = held (delay 0) or (applied, pending) (delay 1)."""
    if delay == 0:
        return u_cmd
    return ca.vertcat(registers[n:2 * n], u_cmd)


def hold(n: int = 4, delay: int = 0, *, inputs: str = "u_cmd", outputs: str = "u",
         name: str = "hold"):
    """The zero-order hold block (see the module docstring).

    Parameters
    ----------
    n : the number of held channels.
    delay : 0 or 1 sample of computation delay.
    inputs, outputs : the names of the input and output signals (``name[i]``).
    """
    if delay not in DELAYS:
        raise ValueError(f"hold: delay must be one of {DELAYS}, not {delay!r}")
    nx = n * (delay + 1)
    law = Law.build("hold", nx, n, ParamLayout(),
                    lambda t, x, u, P: x[:n],
                    lambda t, x, u, P: ca.SX.zeros(nx),
                    lambda t, x, u, P: held_jump(x, u, n, delay))
    states = vec("held", n) if delay == 0 else vec("applied", n) + vec("pending", n)
    sys = block(law, name=name, inputs=vec(inputs, n), outputs=vec(outputs, n),
                states=states, feedthrough=False)
    sys.delay = delay
    return sys


__all__ = ["DELAYS", "held_jump", "hold"]

"""A force sensor (block ``sensor``): first-order lag of time constant tau.

    tau lambda_meas_dot = lambda_h - lambda_meas

Used by the ``loop="sensor"`` option of the force controller to break the
algebraic loop physically; as tau -> 0 it approaches the exact loop.

States  : lambda_meas[k]
Inputs  : lambda_h[k]
Outputs : lambda_meas[k]
Params  : sensor_tau
"""

from __future__ import annotations

from .ports import Law, ParamLayout, block, vec


def sensor_rate(lambda_h, lambda_meas, tau):
    """The sensor's lag: lambda_meas_dot = (lambda_h - lambda_meas) / tau."""
    return (lambda_h - lambda_meas) / tau


def force_sensor(k: int = 1, tau: float = 1e-3, name: str = "sensor"):
    """The force-sensor block (see the module docstring)."""
    law = Law.build("sensor", k, k, ParamLayout(("sensor_tau", ())),
                    lambda t, x, u, P: x,
                    lambda t, x, u, P: sensor_rate(u, x, P["sensor_tau"]))
    return block(law, name=name, inputs=vec("lambda_h", k), outputs=vec("lambda_meas", k),
                 states=vec("lambda_meas_state", k), params={"sensor_tau": float(tau)},
                 feedthrough=False)

"""A force sensor (block ``sensor``): first-order lag of time constant tau, and a bias.

    tau lambda_lag_dot = lambda_h - lambda_lag
    lambda_meas = lambda_lag + bias

Used by the ``loop="sensor"`` option of the force controller to break the
algebraic loop physically; as tau -> 0 (and with bias = 0) it approaches the exact
loop.  The bias is a constant offset of the sensor's reading (``[sensor] bias``,
0 by default: the output then equals the lag's state).

States  : lambda_meas_state[k] (the lag's output lambda_lag)
Inputs  : lambda_h[k]
Outputs : lambda_meas[k]
Params  : sensor_tau, sensor_bias[k]
"""

from __future__ import annotations

import numpy as np

from .ports import Law, ParamLayout, block, vec


def sensor_rate(lambda_h, lambda_meas, tau):
    """The sensor's lag: lambda_meas_dot = (lambda_h - lambda_meas) / tau."""
    return (lambda_h - lambda_meas) / tau


def sensor_reading(lambda_lag, bias):
    """The sensor's reading: the lag's output plus the bias."""
    return lambda_lag + bias


def force_sensor(k: int = 1, tau: float = 1e-3, name: str = "sensor", bias=0.0):
    """The force-sensor block (see the module docstring); ``bias`` a number or (k,)."""
    bias = np.broadcast_to(np.asarray(bias, dtype=float), (k,)).copy()
    law = Law.build("sensor", k, k, ParamLayout(("sensor_tau", ()), ("sensor_bias", (k,))),
                    lambda t, x, u, P: sensor_reading(x, P["sensor_bias"]),
                    lambda t, x, u, P: sensor_rate(u, x, P["sensor_tau"]))
    return block(law, name=name, inputs=vec("lambda_h", k), outputs=vec("lambda_meas", k),
                 states=vec("lambda_meas_state", k),
                 params={"sensor_tau": float(tau), "sensor_bias": bias}, feedthrough=False)

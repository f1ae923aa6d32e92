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

import numpy as np
from numba import njit

from .ports import block, f64, state_out, vec


@njit(cache=True, _nrt=False)
def sensor_rate(lambda_h: np.ndarray, lambda_meas: np.ndarray, tau: float,
                out: np.ndarray) -> None:
    """The sensor's lag: lambda_meas_dot = (lambda_h - lambda_meas) / tau."""
    for i in range(lambda_h.shape[0]):
        out[i] = (lambda_h[i] - lambda_meas[i]) / tau


@njit(cache=True, _nrt=False)
def sensor_upd(t, x, u, P, dx):
    """The sensor block's update kernel: :func:`sensor_rate`."""
    sensor_rate(u, x, P[0], dx)


def force_sensor(k: int = 1, tau: float = 1e-3, name: str = "sensor"):
    """The force-sensor block (see the module docstring)."""

    def pack(params):
        return (float(params["sensor_tau"]),)

    def updfcn(t, x, u, params):
        dx = np.empty(k)
        sensor_upd(float(t), f64(x), f64(u), pack(params), dx)
        return dx

    def outfcn(t, x, u, params):
        y = np.empty(k)
        state_out(float(t), f64(x), f64(u), pack(params), y)
        return y

    return block(updfcn, outfcn, name=name, inputs=vec("lambda_h", k),
                 outputs=vec("lambda_meas", k), states=vec("lambda_meas_state", k),
                 params={"sensor_tau": float(tau)}, feedthrough=False,
                 kernel=(state_out, sensor_upd, pack))

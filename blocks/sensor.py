"""A force sensor (block ``sensor``): first-order lag of time constant tau, a bias and,
on a sampled-data loop, measurement noise.

    tau lambda_lag_dot = lambda_h - lambda_lag
    lambda_meas = lambda_lag + bias                    (noise off)
    lambda_meas = lambda_lag + bias + lambda_noise     (noise on)

Used by the ``loop="sensor"`` option of the force controller to break the
algebraic loop physically; as tau -> 0 (and with bias = 0) it approaches the exact
loop.  The bias is a constant offset of the sensor's reading (``[sensor] bias``,
0 by default: the output then equals the lag's state).

With ``noise=True`` (``[sensor] noise_std > 0``, sampled-data loops only) the block has a
noise register ``lambda_noise[k]``: a state with zero dynamics that only the sampled-data
stepper (:mod:`posforce.simulation.sampled`) resets, at every sample instant t_k, to the
draw n_{k+1} (:mod:`posforce.blocks.noise`), so that on (t_k, t_{k+1}] it holds n_{k+1}:
the reading at t_{k+1}, taken before that instant's resets, carries n_{k+1}.  Its
initial value (n_0, the reading at t = 0) is part of the initial state.  The register
is piecewise constant: the noise makes no discontinuity inside an integration interval.
Without noise the block has no register (the same states as before).

States  : lambda_meas_state[k] (the lag's output lambda_lag); lambda_noise[k] with noise
Inputs  : lambda_h[k]
Outputs : lambda_meas[k]
Params  : sensor_tau, sensor_bias[k]

The encoders (block ``encoder``, :func:`encoder`; ``[sensor] encoder_resolution``,
sampled-data loops only): the controllers' coordinates q_meas, the wheels' angles
(phi_l, phi_r) and the joints' (q1, q2) rounded to the nearest multiple of their
resolution (:func:`quantize`), the platform's pose (x, y, theta) passed through exact
(no encoder measures it).  A feedthrough block without states: only the controllers
read q_meas, and they are read at the sample instants only.

Inputs  : q[7]
Outputs : q_meas[7]
Params  : encoder_resolution[2] (wheel, joint) [rad]
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .noise import NOISE_STATE
from .ports import Law, ParamLayout, block, vec


def sensor_rate(lambda_h, lambda_meas, tau):
    """The sensor's lag: lambda_meas_dot = (lambda_h - lambda_meas) / tau."""
    return (lambda_h - lambda_meas) / tau


def sensor_reading(lambda_lag, bias, noise=None):
    """The sensor's reading: the lag's output plus the bias (plus the held noise)."""
    reading = lambda_lag + bias
    return reading if noise is None else reading + noise


#: the coordinates each of the encoder's resolutions ([wheel, joint]) quantizes
ENCODER_COORDINATES: dict[str, tuple[str, ...]] = {"wheel": ("phi_l", "phi_r"),
                                                   "joint": ("q1", "q2")}


def quantize(value, resolution):
    """An encoder's reading: ``value`` rounded to the nearest multiple of ``resolution``
    (a half up)."""
    return resolution * ca.floor(value / resolution + 0.5)


def encoder(coordinates: tuple[str, ...], resolution, name: str = "encoder"):
    """The encoders' block (see the module docstring): ``coordinates`` the names of q's
    entries in order, ``resolution`` = (wheel, joint) [rad] (or one number for both)."""
    resolution = np.broadcast_to(np.asarray(resolution, dtype=float), (2,)).copy()
    n = len(coordinates)
    which = {c: i for i, kind in enumerate(ENCODER_COORDINATES)
             for c in ENCODER_COORDINATES[kind]}

    def out(t, x, u, P):
        res = P["encoder_resolution"]
        return ca.vertcat(*[quantize(u[j], res[which[c]]) if c in which else u[j]
                            for j, c in enumerate(coordinates)])

    law = Law.build("encoder", 0, n, ParamLayout(("encoder_resolution", (2,))), out)
    return block(law, name=name, inputs=vec("q", n), outputs=vec("q_meas", n),
                 params={"encoder_resolution": resolution}, feedthrough=True)


def force_sensor(k: int = 1, tau: float = 1e-3, name: str = "sensor", bias=0.0,
                 noise: bool = False):
    """The force-sensor block (see the module docstring); ``bias`` a number or (k,);
    ``noise``: with the noise register ``lambda_noise[k]``."""
    bias = np.broadcast_to(np.asarray(bias, dtype=float), (k,)).copy()
    layout = ParamLayout(("sensor_tau", ()), ("sensor_bias", (k,)))
    if noise:
        law = Law.build("sensor_noisy", 2 * k, k, layout,
                        lambda t, x, u, P: sensor_reading(x[:k], P["sensor_bias"], x[k:]),
                        lambda t, x, u, P: ca.vertcat(sensor_rate(u, x[:k], P["sensor_tau"]),
                                                      ca.SX.zeros(k)))
        states = vec("lambda_meas_state", k) + vec(NOISE_STATE, k)
    else:
        law = Law.build("sensor", k, k, layout,
                        lambda t, x, u, P: sensor_reading(x, P["sensor_bias"]),
                        lambda t, x, u, P: sensor_rate(u, x, P["sensor_tau"]))
        states = vec("lambda_meas_state", k)
    return block(law, name=name, inputs=vec("lambda_h", k), outputs=vec("lambda_meas", k),
                 states=states, params={"sensor_tau": float(tau), "sensor_bias": bias},
                 feedthrough=False)

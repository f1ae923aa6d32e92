"""The force sensor: tau lambda_meas_dot = lambda_h - lambda_meas, output lambda_meas."""

from __future__ import annotations

import numpy as np

from posforce.blocks.sensor import force_sensor

from .hand import agree, pack, unpack


def test_the_sensor_lags_the_force_with_its_time_constant():
    rng = np.random.default_rng(5)
    tau, lam_h, lam_meas = 0.0173, rng.normal(10, 5, 2), rng.normal(10, 5, 2)
    sys = force_sensor(2, tau)
    got = sys.dynamics(0.0, lam_meas, pack(sys.input_labels, lambda_h=lam_h))
    assert agree(got, [(lam_h[i] - lam_meas[i]) / tau for i in range(2)])
    assert not agree(got, (lam_h - lam_meas) / (tau * (1 + 1e-6)))
    assert not agree(got, (lam_meas - lam_h) / tau)
    y = sys.output(0.0, lam_meas, lam_h)
    assert np.array_equal(unpack(sys.output_labels, y, "lambda_meas"), lam_meas)


def test_the_sensor_reads_its_time_constant_from_its_params():
    sys = force_sensor(1, 1.0)
    got = sys.dynamics(0.0, [2.0], [5.0], params={"sensor_tau": 0.5})
    assert agree(got, [6.0])

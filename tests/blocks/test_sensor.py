"""The force sensor: tau lambda_lag_dot = lambda_h - lambda_lag, output lambda_lag + bias."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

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


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e4, 1e4), min_size=2, max_size=2),
       st.lists(st.floats(-1e4, 1e4), min_size=2, max_size=2),
       st.lists(st.floats(-100, 100), min_size=2, max_size=2), st.floats(1e-5, 1.0))
def test_the_bias_offsets_the_reading_not_the_lag(lam_h, lam_lag, bias, tau):
    lam_h, lam_lag, bias = (np.asarray(v, float) for v in (lam_h, lam_lag, bias))
    sys = force_sensor(2, tau, bias=bias)
    y = unpack(sys.output_labels, sys.output(0.0, lam_lag, lam_h), "lambda_meas")
    assert np.array_equal(y, lam_lag + bias)
    # the lag's state follows the true force, whatever the bias
    got = sys.dynamics(0.0, lam_lag, pack(sys.input_labels, lambda_h=lam_h))
    assert agree(got, (lam_h - lam_lag) / tau)


def test_a_zero_bias_reads_the_lag_bit_for_bit_and_the_bias_is_a_param():
    sys = force_sensor(1, 0.01)
    for x in (0.1 + 0.2, -3.7e-300, 1e300, -0.0):
        assert np.array_equal(sys.output(0.0, [x], [5.0]), [x])
    y = sys.output(0.0, [2.0], [5.0], params={"sensor_tau": 0.01, "sensor_bias": [0.25]})
    assert np.array_equal(y, [2.25])
    assert np.array_equal(force_sensor(1, 0.01, bias=-1.5).output(0.0, [2.0], [5.0]), [0.5])


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e4, 1e4), min_size=2, max_size=2),
       st.lists(st.floats(-1e4, 1e4), min_size=2, max_size=2),
       st.lists(st.floats(-100, 100), min_size=2, max_size=2),
       st.lists(st.floats(-100, 100), min_size=2, max_size=2), st.floats(1e-5, 1.0))
def test_the_noise_register_adds_to_the_reading_and_holds_still(lam_h, lam_lag, bias, n, tau):
    lam_h, lam_lag, bias, n = (np.asarray(v, float) for v in (lam_h, lam_lag, bias, n))
    sys = force_sensor(2, tau, bias=bias, noise=True)
    assert sys.state_labels == ["lambda_meas_state[0]", "lambda_meas_state[1]",
                                "lambda_noise[0]", "lambda_noise[1]"]
    x = np.concatenate([lam_lag, n])
    y = unpack(sys.output_labels, sys.output(0.0, x, lam_h), "lambda_meas")
    assert np.array_equal(y, (lam_lag + bias) + n)
    got = sys.dynamics(0.0, x, pack(sys.input_labels, lambda_h=lam_h))
    # the lag follows the true force, the register does not move (only the sampled-data
    # stepper resets it at the instants)
    assert agree(got[:2], (lam_h - lam_lag) / tau)
    assert np.array_equal(got[2:], [0.0, 0.0])
    assert sys.law.jump is None


def test_without_noise_the_sensor_has_no_register():
    assert force_sensor(1, 0.01).state_labels == ["lambda_meas_state[0]"]
    assert force_sensor(1, 0.01, noise=True).nstates == 2


COORDS = ("x", "y", "theta", "phi_l", "phi_r", "q1", "q2")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=7, max_size=7),
       st.floats(1e-5, 0.1), st.floats(1e-5, 0.1))
def test_the_encoders_round_wheels_and_joints_to_their_resolutions(q, wheel, joint):
    from posforce.blocks.sensor import encoder

    q = np.asarray(q, float)
    sys = encoder(COORDS, [wheel, joint])
    y = unpack(sys.output_labels, sys.output(0.0, [], q), "q_meas")
    assert np.array_equal(y[:3], q[:3])  # the platform's pose: no encoder
    for i, res in ((3, wheel), (4, wheel), (5, joint), (6, joint)):
        assert abs(y[i] - q[i]) <= res / 2 * (1 + 1e-9) + 1e-12
        assert abs(y[i] / res - round(y[i] / res)) < 1e-6  # a multiple of it
    # the resolution is a parameter, each applies to its own coordinates
    y2 = sys.output(0.0, [], q, params={"encoder_resolution": [wheel, 1.0]})
    assert np.array_equal(y2[3:5], y[3:5]) and np.array_equal(y2[5:], np.floor(q[5:] + 0.5))

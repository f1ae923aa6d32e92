"""The actuator block: u = clip(u_cmd, -tau_max, tau_max), t_sat_dot = [|u_cmd| > tau_max];
and in the closed loop, an actuator at its limit applies exactly the limit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posforce.blocks.actuator import actuators
from posforce.simulation.diagram import build_diagram
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario

from .hand import pack, unpack

torque = st.floats(-1e6, 1e6, allow_nan=False)
limit = st.floats(1e-3, 1e5, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(torque, min_size=4, max_size=4), st.lists(limit, min_size=4, max_size=4),
       st.lists(st.floats(0, 100), min_size=4, max_size=4))
def test_the_applied_torque_is_the_commanded_one_clipped(u_cmd, tau_max, t_sat):
    u_cmd, tau_max, t_sat = (np.asarray(v, float) for v in (u_cmd, tau_max, t_sat))
    sys = actuators(tau_max)
    y = sys.output(0.0, t_sat, pack(sys.input_labels, u_cmd=u_cmd))
    u = unpack(sys.output_labels, y, "u")
    # by hand: within the limit the command itself, beyond it the limit with its sign
    inside = np.abs(u_cmd) <= tau_max
    want = np.where(inside, u_cmd, np.sign(u_cmd) * tau_max)
    assert np.array_equal(u, want)
    assert np.array_equal(unpack(sys.output_labels, y, "t_sat"), t_sat)
    rate = sys.dynamics(0.0, t_sat, pack(sys.input_labels, u_cmd=u_cmd))
    assert np.array_equal(rate, (~inside).astype(float))


def test_the_limit_is_read_from_the_params_by_actuator():
    # a sweep changes the limit as a parameter value, without a new block
    sys = actuators([1.0, 2.0, 3.0, 4.0])
    cmd = np.array([10.0, -10.0, 2.5, -3.5])
    y = sys.output(0.0, np.zeros(4), pack(sys.input_labels, u_cmd=cmd))
    assert np.array_equal(unpack(sys.output_labels, y, "u"), [1.0, -2.0, 2.5, -3.5])
    y = sys.output(0.0, np.zeros(4), pack(sys.input_labels, u_cmd=cmd),
                   params={"act_torque_limit": np.array([20.0, 5.0, 1.0, 1.0])})
    assert np.array_equal(unpack(sys.output_labels, y, "u"), [10.0, -5.0, 1.0, -1.0])
    rate = sys.dynamics(0.0, np.zeros(4), pack(sys.input_labels, u_cmd=cmd),
                        params={"act_torque_limit": np.array([20.0, 5.0, 1.0, 1.0])})
    assert np.array_equal(rate, [0.0, 1.0, 1.0, 1.0])


#: limits that the paper's nonadaptive loop exceeds on every actuator within 1 s (the
#: joint 1 one almost all the time, joint 2 and the wheels in several intervals)
LIMITS = np.array([500.0, 500.0, 5.0, 100.0])


@pytest.fixture(scope="module")
def limited_run():
    s = dataclasses.replace(paper_scenario(), torque_limit=LIMITS, horizon=1.0)
    return simulate(s, "nonadaptive", progress=False)


def test_the_plant_gets_the_actuators_torque(limited_run):
    d = build_diagram(dataclasses.replace(paper_scenario(), torque_limit=LIMITS))
    system = d.system
    names = [s.name for s in system.syslist]
    cmap = np.asarray(system.connect_map)
    src = cmap.argmax(axis=1)
    producer = {}
    for i, sub in enumerate(system.syslist):
        for j, label in enumerate(sub.output_labels):
            producer[system.output_offset[i] + j] = (sub.name, label)
    for block in ("plant", "contact"):
        i = names.index(block)
        sub = system.syslist[i]
        for j, label in enumerate(sub.input_labels):
            if label.startswith("u["):
                assert producer[src[system.input_offset[i] + j]] == ("actuators", label)
    i = names.index("actuators")
    for j in range(4):
        assert producer[src[system.input_offset[i] + j]] == ("allocation", f"u_cmd[{j}]")


def test_an_actuator_at_its_limit_applies_exactly_the_limit(limited_run):
    r = limited_run
    assert r.status == "completed", r.message
    for u, cmd in ((r.signals["u"], r.signals["u_cmd"]), (r.dense["u"], r.dense["u_cmd"])):
        over = np.abs(cmd) > LIMITS
        assert over.any(axis=0).all()  # every actuator saturates somewhere
        assert (~over).any(axis=0)[[0, 1, 3]].all()  # and within it somewhere
        assert np.array_equal(u[over], (np.sign(cmd) * LIMITS)[over])
        assert np.array_equal(u[~over], cmd[~over])
    # the limit changes the run (the plant is driven by the applied torque)
    free = simulate(dataclasses.replace(paper_scenario(), horizon=1.0), "nonadaptive",
                    progress=False)
    assert np.max(np.abs(free.signals["u"]), axis=0)[2] > 10 * LIMITS[2]
    assert not np.allclose(free.signals["e"], r.signals["e"], rtol=1e-3, atol=1e-6)


# ------------------------------------------------------------------ rate limits

@settings(max_examples=60, deadline=None)
@given(st.lists(torque, min_size=4, max_size=4), st.lists(torque, min_size=4, max_size=4),
       st.lists(limit, min_size=4, max_size=4), st.lists(limit, min_size=4, max_size=4),
       st.floats(1e-6, 1.0))
def test_a_rate_limited_actuator_lags_the_clipped_command_at_a_bounded_rate(
        u_cmd, u, tau_max, rate, T_a):
    u_cmd, u, tau_max, rate = (np.asarray(v, float) for v in (u_cmd, u, tau_max, rate))
    sys = actuators(tau_max, rate, T_a)
    assert not sys.feedthrough
    t_sat = np.arange(4.0)
    x = pack(sys.state_labels, u_state=u, t_sat_state=t_sat)
    y = sys.output(0.0, x, np.zeros(4))
    assert np.array_equal(unpack(sys.output_labels, y, "u"), u)  # the state, as it is
    assert np.array_equal(unpack(sys.output_labels, y, "t_sat"), t_sat)
    dx = sys.dynamics(0.0, x, pack(sys.input_labels, u_cmd=u_cmd))
    # by hand: toward the clipped command at (target - u) / T_a, at most R either way
    target = np.where(np.abs(u_cmd) <= tau_max, u_cmd, np.sign(u_cmd) * tau_max)
    lag = (target - u) / T_a
    want = np.where(np.abs(lag) <= rate, lag, np.sign(lag) * rate)
    np.testing.assert_allclose(unpack(sys.state_labels, dx, "u_state"), want, rtol=1e-12)
    assert np.all(np.abs(unpack(sys.state_labels, dx, "u_state")) <= rate)
    assert np.array_equal(unpack(sys.state_labels, dx, "t_sat_state"),
                          (np.abs(u_cmd) > tau_max).astype(float))


def test_a_rate_limit_needs_a_time_constant():
    with pytest.raises(ValueError, match="time constant"):
        actuators(LIMITS, 1000.0)


def test_the_closed_loop_respects_the_rate_limit_and_starts_at_the_clipped_command():
    rate = 2000.0
    s = dataclasses.replace(paper_scenario(), torque_limit=LIMITS, horizon=1.0,
                            rate_limit=np.full(4, rate), actuator_time_constant=1e-3)
    d = build_diagram(s)
    r = simulate(s, "nonadaptive", progress=False, diagram=d)
    assert r.status == "completed", r.message
    u, cmd = r.signals["u"], r.signals["u_cmd"]
    np.testing.assert_array_equal(u[0], np.clip(cmd[0], -LIMITS, LIMITS))
    # a chord's slope is a value of du/dt (mean value theorem): at most R, to the solver's
    # tolerance; the torque at most the limit
    slope = np.abs(np.diff(u, axis=0) / np.diff(r.t)[:, None])
    assert slope.max() <= rate * (1 + 1e-6) and slope.max() > 0.99 * rate
    assert np.all(np.abs(u) <= LIMITS * (1 + 1e-6))
    assert np.all(np.abs(r.dense["u"]) <= LIMITS * (1 + 1e-6))


def test_a_fast_unbounded_lag_converges_to_the_clipped_command_at_first_order():
    base = dataclasses.replace(paper_scenario(), torque_limit=LIMITS, horizon=1.0)
    clipped = simulate(base, "nonadaptive", progress=False)
    errors = []
    for T_a in (1e-4, 1e-5):
        s = dataclasses.replace(base, rate_limit=np.full(4, 1e9), actuator_time_constant=T_a)
        r = simulate(s, "nonadaptive", progress=False)
        assert r.status == "completed", r.message
        errors.append(np.max(np.abs(r.signals["e"] - clipped.signals["e"])))
    # measured 1.1e-3 and 1.1e-4: the error falls with T_a, at first order
    assert errors[1] < 5e-4 and 5 < errors[0] / errors[1] < 20, errors

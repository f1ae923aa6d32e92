"""Sampled-data control (posforce.simulation.sampled, posforce.blocks.hold).

As the sample period T_s shrinks the sampled loop converges to the continuous one at
order 1 (the order fitted over four periods, for the states and for the estimate
stepped by forward Euler); the held torque is constant between sample instants and is
the controllers' torque of the state at the last instant (one instant earlier with a
delay of one sample); the summary's torque peak is the largest held value even on a
coarse output grid; bad [control] input is one line, exit 2, nothing written; the
paper's scenario has no hold, no jump and runs on the continuous stepper; with encoders
the controllers read the coordinates rounded to their resolution while the recorded
errors are the true state's, a fine encoder is the exact loop, a coarse one another run.
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posforce.blocks.adaptation import adaptation_law, euler_step
from posforce.blocks.hold import held_jump, hold
from posforce.errors import ScenarioError
from posforce.simulation import runner
from posforce.simulation.diagram import build_diagram
from posforce.simulation.engine import Engine
from posforce.simulation.runner import simulate
from posforce.simulation.sampled import CONTROL_SIGNAL, SampledStepper, sample_instants
from posforce.simulation.scenario import (
    TABLES,
    check_limits,
    paper_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from tests.simulation.common import assert_file_refused, assert_table_round_trip, run_stepper

PERIODS = np.array([2e-3, 1e-3, 5e-4, 2.5e-4])


def _short(**changes):
    return replace(paper_scenario(), horizon=0.4, output_dt=0.02, rtol=1e-8, atol=1e-10,
                   **changes)


def _slope(periods, errors) -> float:
    return float(np.polyfit(np.log(periods), np.log(errors), 1)[0])


# ------------------------------------------------------------------ convergence
@pytest.mark.parametrize("case", ["nonadaptive", "adaptive"])
def test_the_sampled_loop_converges_to_the_continuous_one_at_order_one(case):
    # the adaptive case with a small Gamma, so that a_hat moves freely over the window
    # (the paper's Gamma = 1000 drives b_hat through zero within 10 ms, where any
    # sampled loop diverges: tests/simulation/test_sampled.py::test_paper_adaptive...)
    s = _short()
    if case == "adaptive":
        s = replace(s, gains=replace(s.gains, Gamma=np.array([[0.1]])), a_hat0_ratio=0.9)
    ref = simulate(s, case, progress=False)
    assert ref.status == "completed"
    err, err_a = [], []
    for T in PERIODS:
        r = simulate(replace(s, sample_period=float(T)), case, progress=False)
        assert r.status == "completed", r.message
        assert np.array_equal(r.t, ref.t)
        err.append(max(np.abs(r.signals[k] - ref.signals[k]).max()
                       / np.abs(ref.signals[k]).max() for k in ("q", "dw")))
        if case == "adaptive":
            err_a.append(np.abs(r.signals["a_hat"] - ref.signals["a_hat"]).max())
    assert np.all(np.diff(err) < 0), err  # smaller at every halving
    assert 0.85 <= _slope(PERIODS, err) <= 1.15, err
    if case == "adaptive":
        assert np.all(np.diff(err_a) < 0), err_a
        assert 0.85 <= _slope(PERIODS, err_a) <= 1.15, err_a


def test_paper_adaptive_case_diverges_when_sampled_at_1_ms():
    # b_hat crosses zero in the continuous transient (torques of 1e5 N m at 6 ms); the
    # sampled loop does not follow it: one line, failed, what was integrated kept
    s = replace(paper_scenario(), horizon=0.05, output_dt=0.001, sample_period=1e-3)
    r = simulate(s, "adaptive", progress=False)
    assert r.status == "failed"
    assert "diverged" in r.message and "\n" not in r.message
    assert r.t.size > 1 and r.t[-1] < 0.05


# ------------------------------------------------------------------ the hold
def _stepped(scenario, case="nonadaptive"):
    """(engine, grid times, grid states) of a sampled run through the stepper itself."""
    d = build_diagram(scenario, case)
    e = Engine(d)
    grid = np.arange(0.0, scenario.horizon + 0.5 * scenario.output_dt, scenario.output_dt)
    grid[-1] = min(grid[-1], scenario.horizon)
    _, t, x = run_stepper(e, scenario, d.x0, grid)
    return e, t, x


def _registers(e):
    b = next(b for b in e.compiled.blocks if b["name"] == "hold")
    return b["x"]


@pytest.mark.parametrize("delay", [0, 1])
def test_the_held_torque_is_constant_between_samples_and_the_controllers_at_the_last(delay):
    T = 4e-3
    s = replace(paper_scenario(), horizon=0.1, output_dt=1e-3, sample_period=T, delay=delay)
    e, t, x = _stepped(s)
    assert np.allclose(t, np.arange(t.size) * 1e-3, rtol=0, atol=1e-12)
    u = x[:, _registers(e)][:, :4]  # the applied torque
    k = np.ceil(t / T - 1e-9).astype(int) - 1  # t in (t_k, t_{k+1}]
    k[0] = -1
    ctrl = e.idx[CONTROL_SIGNAL]
    at_instant = np.isclose(t / T, np.round(t / T), rtol=0, atol=1e-9)
    # the controllers' torque from the state just before each instant (the grid is
    # left-continuous: at an instant the state before its resets)
    u_ctrl = {int(round(ti / T)): e.outputs(ti, xi)[ctrl]
              for ti, xi in zip(t[at_instant], x[at_instant], strict=True)}
    for kk in range(0, int(round(s.horizon / T))):
        inside = k == kk
        assert inside.sum() == 4
        held = u[inside]
        assert np.all(held == held[0])  # constant, bit for bit
        source = max(kk - delay, 0)
        assert np.allclose(held[0], u_ctrl[source], rtol=1e-12, atol=1e-9), (kk, delay)
    # not a constant: the held value changes from one interval to the next
    assert np.abs(np.diff(u[at_instant], axis=0)).max() > 1e-3


def test_delay_one_shifts_the_applied_torque_by_one_sample():
    T = 2e-3
    base = replace(paper_scenario(), horizon=0.06, output_dt=T, sample_period=T)
    e0, t0, x0 = _stepped(base)
    e1, t1, x1 = _stepped(replace(base, delay=1))
    ctrl0 = np.array([e0.outputs(t, x)[e0.idx[CONTROL_SIGNAL]] for t, x in zip(t0, x0,
                                                                               strict=True)])
    u1 = x1[:, _registers(e1)][:, :4]
    ctrl1 = np.array([e1.outputs(t, x)[e1.idx[CONTROL_SIGNAL]] for t, x in zip(t1, x1,
                                                                               strict=True)])
    # on (t_k, t_{k+1}] the delayed loop applies the torque computed at t_{k-1}
    assert np.allclose(u1[2:], ctrl1[:-2], rtol=1e-12, atol=1e-9)
    assert np.allclose(u1[1], ctrl1[0]) and np.allclose(u1[0], ctrl1[0])
    # and the delay changes the run (the first torque is applied twice as long)
    assert np.abs(ctrl1[3:] - ctrl0[3:]).max() > 1e-3


def test_the_torque_peak_is_the_largest_held_value_on_a_coarse_grid():
    T = 1e-3
    fine = replace(paper_scenario(), horizon=0.2, output_dt=T, sample_period=T)
    e, t, x = _stepped(fine)
    held = np.abs(x[:, _registers(e)][:, :4]).max()
    coarse = simulate(replace(fine, output_dt=0.05), "nonadaptive", progress=False)
    assert coarse.status == "completed"
    # the grid alone misses it; the summary's peak (grid and dense samples) is it
    assert np.abs(coarse.signals["u"]).max() < held * (1 - 1e-3)
    assert coarse.summary["peak_abs_torque"] == pytest.approx(held, rel=1e-9)


# ------------------------------------------------------------------ laws
@settings(max_examples=60, deadline=None)
@given(regs=st.lists(st.floats(-1e4, 1e4), min_size=8, max_size=8),
       u=st.lists(st.floats(-1e4, 1e4), min_size=4, max_size=4),
       delay=st.sampled_from([0, 1]))
def test_the_holds_jump(regs, u, delay):
    b = hold(4, delay)
    x = np.asarray(regs[:4 * (delay + 1)])
    out = np.asarray(b.law.jump(0.0, x, np.asarray(u), np.zeros(0))).ravel()
    want = np.asarray(u) if delay == 0 else np.concatenate((regs[4:8], u))
    assert np.array_equal(out, want)
    assert np.array_equal(np.asarray(b.law.out(0.0, x, np.asarray(u), np.zeros(0))).ravel(),
                          x[:4])
    assert not np.any(np.asarray(b.law.upd(0.0, x, np.asarray(u), np.zeros(0))))
    assert np.array_equal(np.asarray(held_jump(x, np.asarray(u), 4, delay)).ravel(), want)


@settings(max_examples=60, deadline=None)
@given(a=st.floats(0.1, 10.0), ys=st.floats(-1e3, 1e3), gamma=st.floats(1e-3, 1e3),
       T=st.floats(1e-5, 1e-2), projected=st.booleans())
def test_the_sampled_adaptation_is_a_forward_euler_step_clipped_into_the_bounds(
        a, ys, gamma, T, projected):
    lo, hi = np.array([0.1]), np.array([10.0])
    b = adaptation_law(1, np.array([[gamma]]), (lo, hi) if projected else None,
                       sample_period=T)
    p = np.array([gamma, T])
    got = float(b.law.jump(0.0, [a], [ys], p))
    step = a - T * gamma * ys
    assert got == pytest.approx(float(np.clip(step, lo, hi)[0]) if projected else step,
                                rel=1e-12, abs=1e-12)
    assert float(euler_step(a, -gamma * ys, T)) == pytest.approx(step, rel=1e-12, abs=1e-12)
    assert float(b.law.upd(0.0, [a], [ys], p)) == 0.0


def test_sample_instants_hit_the_horizon():
    t = sample_instants(0.3, 1.0)
    assert np.allclose(t, [0.0, 0.3, 0.6, 0.9, 1.0])
    t = sample_instants(1e-3, 20.0)
    assert t.size == 20001 and t[-1] == 20.0 and np.all(np.diff(t) > 0)


# ------------------------------------------------------------------ scenario
def test_the_paper_scenario_is_continuous_and_unchanged():
    s = paper_scenario()
    assert s.sample_period is None and s.delay == 0
    for case in ("nonadaptive", "adaptive"):
        d = build_diagram(s, case)
        names = [b.name for b in d.system.syslist]
        assert "hold" not in names
        assert all(getattr(b.law, "jump", None) is None for b in d.system.syslist)
        e = Engine(d)
        x = d.x0 + 0.01
        assert np.array_equal(np.asarray(e.fn["jump"](0.3, x, e.theta)).ravel(), x)
    # the continuous stepper runs it, not the sampled one
    made = []
    orig = runner._CvodesStepper.__init__

    def spy(self, *args, **kwargs):
        made.append(type(self))
        orig(self, *args, **kwargs)

    runner._CvodesStepper.__init__ = spy
    try:
        r = simulate(replace(s, horizon=0.05), "nonadaptive", progress=False)
    finally:
        runner._CvodesStepper.__init__ = orig
    assert made == [runner._CvodesStepper] and r.status == "completed"


def test_control_keys_are_read_recorded_and_a_sweep_axis():
    assert TABLES["control"] == ("sample_period", "delay")
    s = scenario_from_dict({"control": {"sample_period": 0.002, "delay": 1}})
    assert (s.sample_period, s.delay) == (0.002, 1)
    assert_table_round_trip(s, "control", {"sample_period": 0.002, "delay": 1}, "adaptive",
                            ("control.sample_period", "control.delay"))
    assert scenario_to_dict(paper_scenario())["control"] == {"sample_period": None, "delay": 0}


@pytest.mark.parametrize(("changes", "words"), [
    ({"sample_period": 0.0}, ["[control] sample_period = 0.0", "positive"]),
    ({"sample_period": -1e-3}, ["[control] sample_period = -0.001", "positive"]),
    ({"sample_period": 30.0}, ["[control] sample_period = 30.0", "horizon"]),
    ({"sample_period": 1e-3, "delay": 2}, ["[control] delay = 2", "0 or 1"]),
    ({"sample_period": 1e-3, "delay": 0.5}, ["[control] delay = 0.5", "0 or 1"]),
    ({"delay": 1}, ["[control] delay = 1", "sample_period"]),
    ({"sample_period": 1e-3, "method": "RK45"}, ["[control] sample_period = 0.001", "cvodes"]),
])
def test_bad_control_in_python_names_the_key(changes, words):
    with pytest.raises(ScenarioError) as info:
        check_limits(replace(paper_scenario(), **changes))
    for w in words:
        assert w in str(info.value)


@pytest.mark.parametrize(("text", "words"), [
    ("[control]\nsample_period = 0\n", ["[control] sample_period = 0", "positive"]),
    ("[control]\nsample_period = -0.001\n", ["[control] sample_period = -0.001", "positive"]),
    ("[control]\nsample_period = 21.0\n", ["[control] sample_period = 21.0", "horizon"]),
    ("[control]\nsample_period = 0.001\ndelay = 0.5\n", ["[control] delay = 0.5", "0 or 1"]),
    ("[control]\nsample_period = 0.001\ndelay = true\n", ["[control] delay = true", "0 or 1"]),
    ("[control]\nsample_period = \"1 ms\"\n", ["[control] sample_period = '1 ms'"]),
    ("[control]\nperiod = 0.001\n", ["unknown key [control] period"]),
])
def test_bad_control_in_a_file_is_one_line_exit_2_and_nothing_written(tmp_path, text, words):
    assert_file_refused(tmp_path, text, words)


# ------------------------------------------------------------------ the steppers' CVODES
def test_the_steppers_take_cvodes_on_the_compiled_engine_only_and_scale_auto_tolerances():
    from posforce.errors import IntegrationError
    from posforce.simulation.unilateral import UnilateralStepper

    s = _short(sample_period=1e-3)
    d = build_diagram(s, "nonadaptive")
    grid = np.array([0.0, s.horizon])
    with pytest.raises(IntegrationError, match=r"^\[control\] sample_period = 0\.001 needs the "
                       r"compiled engine and CVODES .*, not cvodes-bdf on the python engine$"):
        SampledStepper(None, s, d.x0, grid, "cvodes-bdf", auto=False)
    with pytest.raises(IntegrationError, match=r"^\[constraint\] unilateral = true needs the "
                       r"compiled engine and CVODES .*, not LSODA on the python engine$"):
        UnilateralStepper(None, s, d.x0, grid, "LSODA", auto=False)
    e = Engine(d)
    with pytest.raises(IntegrationError, match=r", not RK45 on the compiled engine$"):
        SampledStepper(e, s, d.x0, grid, "RK45", auto=False)
    own = SampledStepper(e, s, d.x0, grid, "cvodes-bdf", auto=False)
    assert (own.name, own.rtol, own.atol) == ("cvodes-bdf", s.rtol, s.atol)
    auto = SampledStepper(e, s, d.x0, grid, "cvodes-bdf", auto=True)
    f = runner.AUTO_TOLERANCE_FACTOR
    assert (auto.name, auto.rtol, auto.atol) == ("cvodes-adams", s.rtol * f, s.atol * f)


# ------------------------------------------------------------------ Ctrl-C
def test_ctrl_c_inside_a_chunk_is_an_interrupt_not_a_divergence():
    # CVODES reports a Ctrl-C inside its right-hand side as CV_RHSFUNC_FAIL, with a message
    # that does not say so; the stepper raises KeyboardInterrupt (the runner's
    # "interrupted", exit 130), and stderr is not left redirected
    import signal
    import threading

    from tests.processes import python_sigint

    s = replace(paper_scenario(), projection=(0.2, 5.0), sample_period=1e-5)
    d = build_diagram(s, "adaptive")
    e = Engine(d)
    grid = np.arange(0.0, s.horizon + 0.005, 0.01)
    stepper = SampledStepper(e, s, d.x0, grid, "cvodes-adams", auto=True)
    stepper._run(0, 1024)  # built, and how long a chunk takes
    before = os.fstat(2)
    with python_sigint():
        timer = threading.Timer(0.02, lambda: os.kill(os.getpid(), signal.SIGINT))
        timer.start()
        try:
            with pytest.raises(KeyboardInterrupt):
                for _ in range(50):
                    stepper._run(0, 1024)
        finally:
            timer.cancel()
    after = os.fstat(2)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)


def test_the_sensor_loop_is_stable_only_sampled_well_below_its_lag():
    # the force sensor's loop has its pole near -(1 + K_f) / tau = -1e5 rad/s (K_f = 100,
    # tau = 1 ms): sampled at 50 us it diverges at once, at 10 us it holds (on BDF, the
    # lag being stiff)
    s = replace(paper_scenario(), horizon=0.01, output_dt=0.001, force_loop="sensor")
    bad = simulate(replace(s, sample_period=5e-5), "nonadaptive", progress=False)
    assert bad.status == "failed" and "diverged" in bad.message
    good = simulate(replace(s, sample_period=1e-5), "nonadaptive", progress=False)
    assert good.status == "completed", good.message
    assert good.method == "cvodes-bdf"
    ref = simulate(s, "nonadaptive", progress=False)
    assert np.abs(good.signals["q"] - ref.signals["q"]).max() < 1e-3


# ------------------------------------------------------------------ encoders
def _quantized(q, wheel, joint):
    """q with phi_l, phi_r rounded to ``wheel``, q1, q2 to ``joint`` (by hand)."""
    out = np.array(q, dtype=float)
    for i, res in ((3, wheel), (4, wheel), (5, joint), (6, joint)):
        out[i] = res * np.floor(out[i] / res + 0.5)
    return out


def test_the_controllers_read_the_quantized_coordinates_and_e_is_the_true_error():
    # the diagram with encoders at a perturbed state: its controllers' torque is the
    # encoder-less diagram's at the state with q rounded by hand; its recorded e, s (and
    # u_p, the controllers') are the encoder-less diagram's at the true state (e, s) and
    # at the rounded one (u_p)
    wheel, joint = 0.013, 0.0071
    base = replace(paper_scenario(), horizon=0.1, sample_period=1e-3, force_loop="sensor")
    enc = replace(base, encoder_resolution=np.array([wheel, joint]))
    check_limits(enc)
    d_enc, d_plain = build_diagram(enc, "adaptive"), build_diagram(base, "adaptive")
    assert list(d_enc.system.state_labels) == list(d_plain.system.state_labels)
    e_enc, e_plain = Engine(d_enc), Engine(d_plain)
    rng = np.random.default_rng(3)
    plant_x = next(b for b in e_enc.compiled.blocks if b["name"] == "plant")["x"]
    q_rows = np.arange(plant_x.start, plant_x.start + 7)
    for _ in range(5):
        x = d_enc.x0 + 0.05 * rng.standard_normal(e_enc.nx)
        xq = x.copy()
        xq[q_rows] = _quantized(x[q_rows], wheel, joint)
        assert np.any(xq[q_rows] != x[q_rows])
        y, y_true, y_q = e_enc.outputs(0.03, x), e_plain.outputs(0.03, x), e_plain.outputs(
            0.03, xq)
        for name, want in ((CONTROL_SIGNAL, y_q), ("u_p", y_q), ("u_f", y_q),
                           ("e", y_true), ("s", y_true)):
            got = y[e_enc.idx[name]]
            np.testing.assert_allclose(got, want[e_plain.idx[name]], rtol=1e-12, atol=1e-9,
                                       err_msg=name)
        # and the quantization matters here: the true state's torque is another
        assert np.abs(y[e_enc.idx[CONTROL_SIGNAL]]
                      - y_true[e_plain.idx[CONTROL_SIGNAL]]).max() > 1e-3


def test_a_fine_encoder_is_the_exact_loop_and_a_coarse_one_changes_the_run():
    s = replace(paper_scenario(), horizon=0.3, output_dt=1e-3, sample_period=1e-3)
    ref = simulate(s, "nonadaptive", progress=False)
    fine = simulate(replace(s, encoder_resolution=np.array([1e-10, 1e-10])), "nonadaptive",
                    progress=False)
    coarse = simulate(replace(s, encoder_resolution=np.array([0.02, 0.02])), "nonadaptive",
                      progress=False)
    assert ref.status == fine.status == coarse.status == "completed"
    for key in ("q", "dw", "e", "u"):
        scale = np.abs(ref.signals[key]).max()
        assert np.abs(fine.signals[key] - ref.signals[key]).max() < 1e-6 * scale, key
    assert np.abs(coarse.signals["u"] - ref.signals["u"]).max() > 1.0


def test_encoder_keys_are_read_recorded_and_bad_ones_name_the_key():
    s = scenario_from_dict({"sensor": {"encoder_resolution": 0.001},
                            "control": {"sample_period": 0.001}})
    np.testing.assert_array_equal(s.encoder_resolution, [0.001, 0.001])
    data = scenario_to_dict(s)
    assert data["sensor"]["encoder_resolution"] == [0.001, 0.001]
    assert scenario_from_dict(data) == s
    for value, words in (([0.001, 0.0], "positive"), (-1.0, "positive"),
                         ([1e-3, 1e-3, 1e-3], "2 numbers")):
        with pytest.raises(ScenarioError, match=r"\[sensor\] encoder_resolution = .*"
                           + words.replace("[", r"\[").replace("]", r"\]")):
            scenario_from_dict({"sensor": {"encoder_resolution": value},
                                "control": {"sample_period": 0.001}})
    with pytest.raises(ScenarioError, match=r"\[sensor\] encoder_resolution = .*sample_period"):
        check_limits(replace(paper_scenario(), encoder_resolution=np.array([1e-3, 1e-3])))

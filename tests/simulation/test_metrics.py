"""The run's summary (posforce.simulation.metrics): peaks over the whole transient.

The peak torque and the force controller's output are taken like the other peaks, over
the output grid and the extrema located between output points (runner): on the paper's
adaptive scenario the summary's peak torque agrees to 1 % with the same run sampled at
a 50 us output step, where the 10 ms grid alone sees less than half of it.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from posforce.recording.reader import inspect_main, read_recording
from posforce.report.summary import format_summary
from posforce.simulation.metrics import (
    ACTUATORS,
    NEGATIVE_INTERVALS_LISTED,
    negative_intervals,
    peak_abs,
    summarize,
)
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario

#: the paper's adaptive transient: its torque peaks at t = 0.0064 s, inside this horizon
HORIZON = 0.3


@pytest.fixture(scope="module")
def paper_runs():
    """The adaptive paper scenario at the default tolerances, on its 10 ms grid,
    recorded at a 50 us output step and sampled at 2 us (CVODES integrates each run on
    its own output grid, at the same tolerances)."""
    s = replace(paper_scenario(), horizon=HORIZON)
    coarse = simulate(s, "adaptive", progress=False)
    fine = simulate(replace(s, output_dt=5e-5), "adaptive", progress=False)
    finest = simulate(replace(s, output_dt=2e-6), "adaptive", progress=False)
    assert coarse.status == fine.status == finest.status == "completed"
    assert coarse.extra["solver"].startswith("cvodes")
    return s, coarse, fine, finest


def test_the_peak_torque_agrees_to_1_percent_with_a_50_us_recording(paper_runs):
    s, coarse, fine, _ = paper_runs
    assert (s.rtol, s.atol, s.output_dt) == (1e-6, 1e-8, 0.01)  # the defaults
    summary = coarse.summary
    u_fine = np.abs(fine.signals["u"])
    assert summary["peak_abs_torque"] == pytest.approx(u_fine.max(), rel=0.01)
    assert summary["peak_abs_torque_each"] == pytest.approx(list(u_fine.max(axis=0)), rel=0.01)
    # the peak's time and actuator: the left wheel, early in the transient
    k = int(np.argmax(u_fine.max(axis=0)))
    assert ACTUATORS[k] == "tau_l" and int(np.argmax(summary["peak_abs_torque_each"])) == k
    t_fine = float(fine.t[np.argmax(u_fine[:, k])])
    assert summary["peak_abs_torque_t"] == pytest.approx(t_fine, abs=1e-4)
    assert summary["peak_abs_torque_t"] < 0.01
    uf_fine = np.abs(fine.signals["u_f"])
    assert summary["peak_abs_u_f"] == pytest.approx(uf_fine.max(), rel=0.01)
    # what the 10 ms grid alone would have reported: less than half of the peak
    assert np.abs(coarse.signals["u"]).max() < 0.5 * summary["peak_abs_torque"]
    assert summary["peak_dense_samples"] == coarse.dense_t.size > 0


def test_each_actuators_peak_and_its_time_agree_with_a_2_us_sampling(paper_runs):
    """At 2 us the solver's interpolant is sampled far finer than its steps (10-40 us
    here): each actuator's peak is within 1 % of it, and at the time reported the 2 us
    samples are at that peak too (the torque swings through 2.5e6 N m in 0.3 ms; the 50
    us recording itself misses the second maximum of tau_r by 1.4 %)."""
    _, coarse, _, finest = paper_runs
    summary = coarse.summary
    u = np.abs(finest.signals["u"])
    assert summary["peak_abs_torque_each"] == pytest.approx(list(u.max(axis=0)), rel=0.01)
    for j, t_j in enumerate(summary["peak_abs_torque_each_t"]):
        near = np.abs(finest.t - t_j) <= 1e-5
        assert u[near, j].max() == pytest.approx(u[:, j].max(), rel=0.01), ACTUATORS[j]
    uf = np.abs(finest.signals["u_f"][:, 0])
    near = np.abs(finest.t - summary["peak_abs_u_f_t"]) <= 1e-5
    assert uf[near].max() == pytest.approx(uf.max(), rel=0.01)


def test_the_peaks_are_samples_the_run_computed(paper_runs):
    """No peak exceeds what the run gives with more samples (the peak is the largest
    sample, not an extrapolation) beyond the difference of two integrations on other
    output grids (CVODES' chunks end on the grid; at the default tolerances the peaks
    of the three runs agree to 1e-5), and more samples add to it less than 1 %."""
    _, coarse, fine, finest = paper_runs
    for key in ("peak_abs_torque", "peak_abs_u_f"):
        for other in (fine, finest):
            assert coarse.summary[key] <= other.summary[key] * (1 + 1e-4), key
            assert other.summary[key] <= coarse.summary[key] * 1.01, key
    each = np.asarray(coarse.summary["peak_abs_torque_each"])
    u = np.concatenate((coarse.signals["u"], coarse.dense["u"]))
    assert np.array_equal(each, np.abs(u).max(axis=0))


def test_the_table_labels_the_actuators(paper_runs):
    table = format_summary({"adaptive": paper_runs[1].summary})
    assert "peak_abs_torque_each (tau_l, tau_r, tau_1, tau_2)" in table
    assert "peak_abs_u_f_t [s]" in table


def _signals(t: np.ndarray, u: np.ndarray, uf: np.ndarray) -> dict:
    n = t.size
    return {"e": np.zeros((n, 3)), "e_lambda": np.zeros((n, 1)), "phi": np.zeros((n, 1)),
            "u": u, "u_f": uf}


def test_a_torque_peak_between_the_grid_points_is_reported_with_its_time():
    t = np.linspace(0.0, 1.0, 11)
    dense_t = np.array([0.05, 0.37, 0.99])
    u, du = np.ones((11, 4)), np.ones((3, 4))
    du[1, 2] = -50.0  # tau_1, between two grid points, negative
    uf, duf = np.zeros((11, 1)), np.array([[0.0], [0.0], [7.0]])
    grid_only = summarize(t, _signals(t, u, uf))
    assert grid_only["peak_abs_torque"] == 1.0 and grid_only["peak_dense_samples"] == 0
    s = summarize(t, _signals(t, u, uf), dense=_signals(dense_t, du, duf), dense_t=dense_t)
    assert s["peak_abs_torque"] == 50.0 and s["peak_abs_torque_t"] == 0.37
    assert s["peak_abs_torque_each"] == [1.0, 1.0, 50.0, 1.0]
    assert s["peak_abs_torque_each_t"] == [0.0, 0.0, 0.37, 0.0]  # the first time reached
    assert (s["peak_abs_u_f"], s["peak_abs_u_f_t"]) == (7.0, 0.99)
    assert s["peak_dense_samples"] == 3
    with pytest.raises(ValueError, match="dense_t"):
        summarize(t, _signals(t, u, uf), dense=_signals(dense_t, du, duf))


@settings(max_examples=60, deadline=None)
@given(data=st.data(), n=st.integers(1, 30), m=st.integers(0, 30), k=st.integers(1, 4))
def test_peak_abs_is_the_largest_sample_of_grid_and_dense(data, n, m, k):
    floats = st.floats(-1e6, 1e6, allow_nan=False)
    t = np.sort(data.draw(hnp.arrays(float, n, elements=st.floats(0, 20))))
    v = data.draw(hnp.arrays(float, (n, k), elements=floats))
    dt = data.draw(hnp.arrays(float, m, elements=st.floats(0, 20)))
    dv = data.draw(hnp.arrays(float, (m, k), elements=floats))
    peaks, times = peak_abs(t, v, dt, dv)
    all_t, all_v = np.concatenate((t, dt)), np.abs(np.concatenate((v, dv)))
    assert np.array_equal(peaks, all_v.max(axis=0))
    for j in range(k):
        at = all_t[all_v[:, j] == peaks[j]]
        assert times[j] == at.min()  # reached there, and the first time
    assert np.all(peaks >= np.abs(v).max(axis=0))


# ---------------------------------------------------------------------------------------
# where the contact force was negative (issue 18): the floor had to pull the tip


def _boundaries(data, h: float) -> list[tuple[float, float]]:
    """A random set of disjoint intervals around [0, 10]: lengths and gaps of at least
    5 h, the first may start before 0 and the last end after 10."""
    p = data.draw(st.floats(-1.0, 1.0), label="first start")
    cuts = [p]
    for step in data.draw(st.lists(st.floats(5 * h, 2.0), max_size=16), label="lengths"):
        p += step
        cuts.append(p)
    pairs = list(zip(cuts[0::2], cuts[1::2], strict=False))
    return [(a, b) for a, b in pairs if b > 0.0 and a < 10.0]


@settings(max_examples=80, deadline=None)
@given(data=st.data(), amplitude=st.floats(1e-3, 1e4), seed=st.integers(0, 2**32 - 1))
def test_negative_intervals_of_a_known_signal_are_recovered_to_the_sampling(
        data, amplitude, seed):
    """A smooth signal negative exactly on a random set of intervals, sampled on a 0.5 s
    grid plus 2000 jittered dense samples handed over in random order: each crossing is
    found between the two samples that bracket it (the count exactly, every end within
    the largest spacing), the ends clipped to the samples, the minimum the smallest
    sample."""
    h = 0.01
    rng = np.random.default_rng(seed)
    truth = _boundaries(data, h)

    def signal(t: np.ndarray) -> np.ndarray:  # < 0 inside the intervals, > 0 outside
        if not truth:
            return amplitude * (1.0 + 0.1 * np.sin(t))
        d = np.min([np.maximum(a - t, t - b) for a, b in truth], axis=0)
        return amplitude * np.tanh(3.0 * d) * (1.0 + 0.5 * np.sin(7.0 * t) ** 2)

    t = np.linspace(0.0, 10.0, 21)
    fine = np.linspace(0.0, 10.0, 2001)[1:-1]
    dense_t = rng.permutation(fine + rng.uniform(-0.4, 0.4, fine.size) * (fine[1] - fine[0]))
    got = negative_intervals(t, signal(t)[:, None], dense_t, signal(dense_t)[:, None],
                             listed=100)
    all_t = np.sort(np.concatenate((t, dense_t)))
    spacing = np.diff(all_t).max()
    assert spacing < h
    expected = [(max(a, 0.0), min(b, 10.0)) for a, b in truth]
    assert got["count"] == len(expected) == len(got["intervals"])
    for (a, b), (ga, gb) in zip(expected, got["intervals"], strict=True):
        assert abs(ga - a) <= spacing and abs(gb - b) <= spacing
        assert ga < gb
    assert got["total"] == pytest.approx(sum(b - a for a, b in expected),
                                         abs=2 * spacing * len(expected) + 1e-12)
    values = np.concatenate((signal(t), signal(dense_t)))
    times = np.concatenate((t, dense_t))
    assert got["min"] == values.min()
    assert got["min_t"] == times[values == values.min()].min()
    assert (got["min"] < 0) == bool(expected)
    assert got["span"] == ([got["intervals"][0][0], got["intervals"][-1][1]] if expected
                           else None)


def test_negative_intervals_bounds_the_list_and_reads_the_ends_and_zero():
    t = np.arange(10.0)
    v = np.array([-1.0, 1.0, -1.0, 0.0, -3.0, 1.0, 0.0, 2.0, -2.0, -2.0])
    got = negative_intervals(t, v, listed=2)
    # negative at the first sample: from t[0]; zero is not negative; negative to the end
    assert got["count"] == 4
    assert got["intervals"] == [[0.0, 0.5], [1.5, 3.0]]
    assert got["total"] == pytest.approx(0.5 + 1.5 + 1.75 + 1.5)  # all four, not the listed
    assert (got["min"], got["min_t"]) == (-3.0, 4.0)
    full = negative_intervals(t, v)["intervals"]
    np.testing.assert_allclose(full, [[0.0, 0.5], [1.5, 3.0], [3.0, 4.75], [7.5, 9.0]])
    assert got["span"] == [0.0, 9.0]  # over all four, not the listed
    none = negative_intervals(t, np.abs(v))
    assert (none["count"], none["total"], none["intervals"], none["span"]) == (0, 0.0, [], None)
    assert none["min"] == 0.0 and none["min_t"] == 3.0
    with pytest.raises(ValueError, match="dense_t"):
        negative_intervals(t, v, dense_values=v)


def test_the_adaptive_paper_run_reports_where_the_floor_had_to_pull(paper_runs):
    """The adaptive start-up swings the contact force to about -1.5e3 N: the summary's
    most negative value agrees to 1 % with a 50 us recording of the same run (the 10 ms
    grid alone sees half of it), and its intervals agree in number and to 10 us at every
    end with those of a 2 us sampling of it."""
    _, coarse, fine, finest = paper_runs
    summary = coarse.summary
    lam = fine.signals["lambda_h"][:, 0]
    assert summary["min_lambda_h"] == pytest.approx(lam.min(), rel=0.01)
    assert -1600 < summary["min_lambda_h"] < -1400
    assert summary["min_lambda_h_t"] == pytest.approx(float(fine.t[np.argmin(lam)]), abs=1e-4)
    assert coarse.signals["lambda_h"].min() > 0.6 * summary["min_lambda_h"]
    intervals = summary["negative_lambda_h_intervals"]
    assert 0 < len(intervals) <= NEGATIVE_INTERVALS_LISTED <= summary["negative_lambda_h_count"]
    reference = negative_intervals(finest.t, finest.signals["lambda_h"], listed=1000)
    ours = negative_intervals(coarse.t, coarse.signals["lambda_h"], coarse.dense_t,
                              coarse.dense["lambda_h"], listed=1000)
    assert ours["intervals"][:NEGATIVE_INTERVALS_LISTED] == intervals
    assert ours["count"] == reference["count"] == summary["negative_lambda_h_count"]
    assert np.abs(np.subtract(ours["intervals"], reference["intervals"])).max() < 1e-5
    assert summary["negative_lambda_h_time"] == pytest.approx(reference["total"], rel=1e-3)
    assert summary["negative_lambda_h_span"] == ours["span"]
    assert summary["negative_lambda_h_span"] == pytest.approx(reference["span"], abs=1e-5)
    assert intervals[0][0] == pytest.approx(0.0057, abs=1e-4)  # the first pull, at 5.7 ms
    table = format_summary({"adaptive": summary})
    assert "negative_lambda_h interval 1 [s]" in table
    assert f"{summary['negative_lambda_h_count'] - 5}" in table.split(
        "negative_lambda_h intervals not shown")[1].splitlines()[0]


def test_the_nonadaptive_paper_run_never_needs_the_floor_to_pull():
    """The nonadaptive case presses on the floor throughout: no negative interval, the
    smallest contact force (9.56 N, early in the start-up) agrees to 1 % with a 50 us
    recording of its first second."""
    s = paper_scenario()
    run = simulate(s, "nonadaptive", progress=False)
    fine = simulate(replace(s, horizon=1.0, output_dt=5e-5), "nonadaptive", progress=False)
    assert run.status == fine.status == "completed"
    summary = run.summary
    assert summary["negative_lambda_h_count"] == 0
    assert summary["negative_lambda_h_time"] == 0.0
    assert summary["negative_lambda_h_intervals"] == []
    assert summary["negative_lambda_h_span"] is None
    assert summary["min_lambda_h_t"] < 1.0
    assert summary["min_lambda_h"] == pytest.approx(fine.signals["lambda_h"].min(), rel=0.01)
    assert summary["min_lambda_h"] > 9.0
    assert "negative_lambda_h interval" not in format_summary({"nonadaptive": summary})


def test_inspect_prints_the_recorded_negative_intervals(tmp_path):
    """``posforce inspect`` of a recording gives the run's intervals (taken over the
    solver's steps), not the ones its 10 ms grid alone would give."""
    (tmp_path / "s.toml").write_text("[simulation]\nhorizon = 0.3\n")
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, "-m", "posforce", "simulate", "--case", "adaptive", "--scenario",
         "s.toml", "--out", "out", "--no-figures", "--json"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    run = json.loads(proc.stdout)["adaptive"]
    assert run["negative_lambda_h_count"] > 0
    [path] = (tmp_path / "out").glob("*.rrd")
    t, signals, _ = read_recording(path)
    grid = negative_intervals(t, signals["lambda_h"])  # what the recorded grid alone gives
    assert grid["count"] != run["negative_lambda_h_count"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert inspect_main(path, as_json=True) == 0
    shown = json.loads(buf.getvalue())["summary"]
    for key in ("negative_lambda_h_count", "negative_lambda_h_time",
                "negative_lambda_h_intervals", "negative_lambda_h_span", "min_lambda_h",
                "min_lambda_h_t"):
        np.testing.assert_allclose(shown[key], run[key], rtol=1e-12, err_msg=key)


# ------------------------------------------------------------------ actuator limits

#: limits the paper's nonadaptive loop exceeds on every actuator within 1 s
LIMITS = np.array([500.0, 500.0, 5.0, 100.0])
#: the output step of the reference sampling [s]
FINE_DT = 2e-5


def _time_above(t: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The time each column of ``g`` is positive, ``g`` linearly interpolated between the
    samples ``t`` (the crossings located on the chords)."""
    a, b, h = g[:-1], g[1:], np.diff(t)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(a != b, a / (a - b), 0.0)
    part = np.where((a > 0) & (b > 0), h, np.where(a > 0, f * h, np.where(b > 0, (1 - f) * h,
                                                                          0.0)))
    return part.sum(axis=0)


def test_the_saturation_time_matches_a_fine_grid_estimate():
    """The summary's saturation time (the actuator block's t_sat at the end, integrated
    by CVODES) against the time the commanded torque spends beyond its limit on a 20 us
    sampling of the same scenario, its crossings located on the chords: within 1e-6 s
    (3.9e-7 s measured; at rtol 1e-8 the difference falls to 4e-9 s on two actuators,
    the sampling's own error, 2e-7 s, remains on the others)."""
    s = replace(paper_scenario(), torque_limit=LIMITS, horizon=1.0)
    run = simulate(s, "nonadaptive", progress=False)
    fine = simulate(replace(s, output_dt=FINE_DT), "nonadaptive", progress=False)
    assert run.status == fine.status == "completed"
    over = np.abs(fine.signals["u_cmd"]) > LIMITS
    estimate = _time_above(fine.t, np.abs(fine.signals["u_cmd"]) - LIMITS)
    crossings = np.count_nonzero(np.diff(over.astype(np.int8), axis=0), axis=0)
    got = np.asarray(run.summary["saturation_time_each"])
    assert crossings.sum() >= 8 and np.all(crossings >= 1) and np.all(estimate > 0)
    assert np.all(np.abs(got - estimate) <= 1e-6), (got, estimate)
    assert run.summary["saturation_time"] == got.max()
    # on the run's own 10 ms grid the same estimate is off by far more than that
    coarse = _time_above(run.t, np.abs(run.signals["u_cmd"]) - LIMITS)
    assert np.max(np.abs(coarse - estimate)) > 1e-5
    # t_sat never decreases, never exceeds the time elapsed (to the solver's tolerance: it
    # is a state; CVODES' atol is 1e-10 here, and steps of -2e-11 are seen)
    t_sat = run.signals["t_sat"]
    assert np.all(np.diff(t_sat, axis=0) >= -1e-9) and np.all(t_sat <= run.t[:, None] + 1e-9)
    # commanded and applied peaks: the applied at most the limit, the commanded beyond it
    assert np.all(np.asarray(run.summary["peak_abs_torque_each"]) <= LIMITS)
    assert np.all(np.asarray(run.summary["peak_abs_torque_cmd_each"]) > LIMITS)
    table = format_summary({"nonadaptive": run.summary})
    assert f"saturation_time_each ({', '.join(ACTUATORS)}) [s]" in table
    assert f"peak_abs_torque_cmd_each ({', '.join(ACTUATORS)})" in table


def test_without_actuator_limits_the_summary_has_no_saturation_rows():
    s = replace(paper_scenario(), horizon=0.1)
    run = simulate(s, "nonadaptive", progress=False)
    assert "u_cmd" not in run.signals and "t_sat" not in run.signals
    assert not any(k.startswith(("saturation", "peak_abs_torque_cmd")) for k in run.summary)


def test_the_recording_keeps_commanded_and_applied_torque_and_the_saturation(tmp_path):
    """A run with actuator limits records u_cmd and t_sat beside the applied torque, its
    limits in the static metadata, and ``inspect`` shows the run's saturation times; a run
    without limits records neither."""
    from posforce.recording.reader import check_recording

    (tmp_path / "s.toml").write_text("[simulation]\nhorizon = 0.3\n[actuators]\n"
                                     "torque_limit = [500, 500, 5, 100]\n")
    (tmp_path / "free.toml").write_text("[simulation]\nhorizon = 0.1\n")
    env = dict(os.environ, MPLBACKEND="Agg")
    runs = {}
    for name in ("s", "free"):
        proc = subprocess.run(
            [sys.executable, "-m", "posforce", "simulate", "--case", "nonadaptive",
             "--scenario", f"{name}.toml", "--out", name, "--no-figures", "--json"],
            cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        runs[name] = json.loads(proc.stdout)["nonadaptive"]
    run = runs["s"]
    [path] = (tmp_path / "s").glob("*.rrd")
    t, signals, meta = read_recording(path)
    assert check_recording(t, signals, meta) == []
    assert meta["scenario"]["actuators"]["torque_limit"] == [500.0, 500.0, 5.0, 100.0]
    assert {"/signals/u_cmd", "/signals/t_sat"} <= set(meta["entities"])
    over = np.abs(signals["u_cmd"]) > LIMITS
    assert over.any() and np.array_equal(signals["u"][over],
                                         (np.sign(signals["u_cmd"]) * LIMITS)[over])
    np.testing.assert_allclose(signals["t_sat"][-1], run["saturation_time_each"], rtol=1e-12)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert inspect_main(path, as_json=True) == 0
    shown = json.loads(buf.getvalue())["summary"]
    for key in ("saturation_time_each", "saturation_time", "peak_abs_torque_each"):
        np.testing.assert_allclose(shown[key], run[key], rtol=1e-12, err_msg=key)
    assert "saturation_time" not in runs["free"]
    [path] = (tmp_path / "free").glob("*.rrd")
    t, signals, meta = read_recording(path)
    assert check_recording(t, signals, meta) == []
    assert "u_cmd" not in signals and "/signals/u_cmd" not in meta["entities"]

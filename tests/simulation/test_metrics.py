"""The run's summary (posforce.simulation.metrics): peaks over the whole transient.

The peak torque and the force controller's output are taken like the other peaks, over
the output grid and the extrema located between output points (runner): on the paper's
adaptive scenario the summary's peak torque agrees to 1 % with the same run sampled at
a 50 us output step, where the 10 ms grid alone sees less than half of it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from posforce.report.summary import format_summary
from posforce.simulation.metrics import ACTUATORS, peak_abs, summarize
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario

#: the paper's adaptive transient: its torque peaks at t = 0.0064 s, inside this horizon
HORIZON = 0.3


@pytest.fixture(scope="module")
def paper_runs():
    """The adaptive paper scenario at the default tolerances, on its 10 ms grid,
    recorded at a 50 us output step and sampled at 2 us."""
    s = replace(paper_scenario(), horizon=HORIZON)
    coarse = simulate(s, "adaptive", progress=False)
    fine = simulate(replace(s, output_dt=5e-5), "adaptive", progress=False)
    finest = simulate(replace(s, output_dt=2e-6), "adaptive", progress=False)
    assert coarse.status == fine.status == finest.status == "completed"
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
    """No peak exceeds what the run gives with more output samples beyond the runs' own
    difference (another output grid is another chunking of CVODES: 1e-6 at the default
    tolerances; the peak is a sample the run computed, not an extrapolation), and more
    samples add to it less than 1 %."""
    _, coarse, fine, finest = paper_runs
    for key in ("peak_abs_torque", "peak_abs_u_f"):
        for other in (fine, finest):
            assert coarse.summary[key] <= other.summary[key] * (1 + 1e-6), key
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

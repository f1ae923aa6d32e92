"""The metrics of a point, and ``posforce sweep-report`` redrawing from the Parquet dataset."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from posforce.cli import main
from posforce.simulation.metrics import summarize
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import parse_scenario
from posforce.studies.execution import create_output, options_for, prepare, run_serially
from posforce.studies.measures import (
    DENSE_PEAKS,
    DensePeakMissing,
    measure,
    settle_time,
    steady_mask,
)
from posforce.studies.sweepfile import parse_sweep


def test_settle_time_is_when_the_estimate_stays_within_one_percent():
    t = np.linspace(0.0, 10.0, 101)
    estimate = 1.0 + np.where(t < 4.0, 0.5, 0.005)
    estimate[60] = 1.02  # leaves the band once more at t = 6
    assert settle_time(t, estimate, 1.0) == pytest.approx(6.1)
    assert math.isnan(settle_time(t, np.full_like(t, 2.0), 1.0))
    assert settle_time(t, np.full_like(t, 1.001), 1.0) == 0.0


def test_the_steady_window_is_the_last_window_or_the_second_half():
    t = np.linspace(0.0, 20.0, 2001)
    assert t[steady_mask(t, 2 * math.pi)][0] == pytest.approx(20 - 2 * math.pi, abs=0.01)
    assert t[steady_mask(t, 100.0)][0] == pytest.approx(10.0)


def test_the_steady_force_error_equals_the_prediction_lambda0_over_1_plus_Kf():
    scenario = parse_scenario("[gains]\nKf = 30.0\n", "kf30.toml")
    run = simulate(scenario, "nonadaptive", progress=False)
    m = measure(run, scenario, ("predicted_e_lambda",), 2 * math.pi)
    assert m["predicted_e_lambda"] == pytest.approx(m["steady_mean_e_lambda"], rel=1e-3)
    # the prediction is not a restatement of the measured error: K_f enters it
    assert abs(m["steady_mean_e_lambda"]) > 0.1
    assert m["peak_abs_torque"] == run.summary["peak_abs_torque"]
    assert m["peak_abs_torque"] >= float(np.max(np.abs(run.signals["u"])))


@pytest.fixture(scope="module")
def adaptive_run():
    """The paper's adaptive start-up, 0.3 s: its peaks lie between the 10 ms grid's points."""
    scenario = parse_scenario("[simulation]\nhorizon = 0.3\nsegments = 3\n", "short.toml")
    return scenario, simulate(scenario, "adaptive", progress=False)


def test_the_peaks_of_a_point_are_the_runs_whole_transient(adaptive_run):
    scenario, run = adaptive_run
    m = measure(run, scenario, ("peak_abs_torque",), 2 * math.pi)
    for key in DENSE_PEAKS:
        assert m[key] == run.summary[key], key
    grid = float(np.max(np.abs(run.signals["u"])))
    assert m["peak_abs_torque"] > 2 * grid  # the grid would be less than half of it
    assert m["peak_abs_u_f"] > float(np.max(np.abs(run.signals["u_f"])))


@pytest.mark.parametrize("how", ["grid-only summary", "no peak_abs_u_f", "no summary"])
def test_a_point_without_its_dense_peaks_raises_rather_than_take_the_grids(adaptive_run,
                                                                           how):
    scenario, run = adaptive_run
    if how == "grid-only summary":  # a summary of the grid alone, as inspect makes one
        summary = summarize(run.t, run.signals, run.extra)
    elif how == "no peak_abs_u_f":
        summary = {k: v for k, v in run.summary.items() if k != "peak_abs_u_f"}
    else:
        summary = {}
    broken = dataclasses.replace(run, summary=summary)
    with pytest.raises(DensePeakMissing, match="peak_abs_"):
        measure(broken, scenario, ("peak_abs_torque",), 2 * math.pi)


SMALL = """
name = "small"
cases = ["nonadaptive", "adaptive"]
metrics = ["peak_abs_e3", "final_a_hat", "a_hat_settle_time", "rhs_evaluations"]
[set]
"simulation.horizon" = 0.5
"simulation.segments" = 1
[axes]
"gains.Kf" = [10.0, 100.0]
"""


def test_sweep_report_redraws_the_figures_from_the_parquet_file(tmp_path, capsys):
    sweep = parse_sweep(SMALL, "small.toml")
    points, store, unknowns = prepare(sweep, tmp_path, resume=False)
    create_output(tmp_path, sweep, store)
    for row in run_serially(points, options_for(points, unknowns)):
        assert store.add(row)
        assert not store.add(row)  # never a point twice
    store.flush()
    table = pq.read_table(tmp_path / "results").to_pandas()
    assert len(table) == 4 and set(table["status"]) == {"completed"}
    adaptive = table[table["case"] == "adaptive"]
    assert np.all(np.isfinite(adaptive["final_b_hat"]))
    assert np.all(np.isnan(table[table["case"] == "nonadaptive"]["final_b_hat"]))
    assert main(["sweep-report", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "4 points" in out and "4 completed" in out
    for name in ("peak_abs_e3", "final_b_hat", "settle_b_hat", "rhs_evaluations"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5000

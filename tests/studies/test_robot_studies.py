"""Issue 18's studies (sample_period, torque_limits, unilateral, sensor_noise): the shipped
sweep files, the metrics they need and their figures (seeds as draws, the status figure)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from posforce.cli import main
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario
from posforce.studies import execution
from posforce.studies.measures import OPTIONAL_METRICS, STANDARD_METRICS, measure, steady_mask
from posforce.studies.plots import sweep_figures
from posforce.studies.sweepfile import (
    PACKAGE_SWEEPS,
    STRUCTURE_KEYS,
    load_sweep,
    parse_sweep,
    sweep_points,
)

#: name -> (points, structures, the keys of its grid axes)
STUDIES = {
    "sample_period": (32, 32, {"control.sample_period", "adaptation.projection"}),
    "torque_limits": (32, 2, {"actuators.torque_limit", "gains.Gamma",
                              "adaptation.projection"}),
    "unilateral": (16, 2, {"gains.Gamma", "adaptation.a_hat0_ratio",
                           "adaptation.projection"}),
    "sensor_noise": (160, 2, {"gains.Kf", "sensor.noise_std", "sensor.seed"}),
}
NEW_METRICS = ("steady_std_e_lambda", "saturation_time", "peak_abs_torque_cmd", "lift_offs",
               "time_in_air", "highest_lift", "negative_contact_time")


@pytest.mark.parametrize("name", sorted(STUDIES))
def test_each_robot_study_is_shipped_and_has_its_points(name):
    count, structures, keys = STUDIES[name]
    assert name in PACKAGE_SWEEPS
    sweep = load_sweep(name)
    points = sweep_points(sweep)
    assert sweep.name == name
    assert len(points) == count
    assert {a.key for a in sweep.axes} == keys
    assert len(points.structures()) == structures
    assert set(sweep.metrics) <= set(STANDARD_METRICS) | set(OPTIONAL_METRICS)


@pytest.mark.parametrize("name", sorted(STUDIES))
def test_the_dry_run_prints_each_studys_point_count(name, capsys, monkeypatch):
    """The CLI's dry run on the packaged name (its timed points replaced: the count is
    the real sweep's; the timing itself is the next test's)."""
    monkeypatch.setattr(execution, "warm_up", lambda *a, **k: None)
    monkeypatch.setattr(execution, "run_serially",
                        lambda points, options, chosen=None: [{"status": "completed"}])
    assert main(["sweep", "--dry-run", name]) == 0
    out = capsys.readouterr().out
    count, structures, _ = STUDIES[name]
    assert out.startswith(f"sweep {name}: {count} points ")
    assert f"structures ({structures}):" in out


def test_the_dry_run_of_torque_limits_runs_its_points(capsys):
    assert main(["sweep", "--dry-run", "torque_limits", "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("sweep torque_limits: 32 points ")
    assert "s a point (from 3 points run here:" in out and "nothing was run" in out


def test_the_keys_that_change_the_diagram_are_structure_keys():
    for key in ("control.sample_period", "control.delay", "sensor.noise_std",
                "sensor.encoder_resolution", "actuators.rate_limit", "constraint.unilateral"):
        assert key in STRUCTURE_KEYS
    sweep = parse_sweep('[set]\n"simulation.horizon" = 0.1\n[axes]\n'
                        '"control.sample_period" = [1e-3, 2e-3]\n"gains.Kf" = [10, 30]\n',
                        "s.toml")
    assert len(sweep_points(sweep).structures()) == 2 * len(sweep.cases)


def test_the_new_metrics_are_the_runs_own(tmp_path):
    """A torque-limited run: its saturated time and commanded peak are the summary's
    (positive here); a bilateral run has no lift-offs (NaN), a unilateral one 0."""
    s = dataclasses.replace(paper_scenario(), horizon=0.3, output_dt=1e-3,
                            torque_limit=np.full(4, 100.0))
    run = simulate(s, "nonadaptive", progress=False)
    assert run.status == "completed"
    m = measure(run, s, ("steady_mean_e_lambda", *NEW_METRICS), window=0.1)
    assert m["saturation_time"] == run.summary["saturation_time"] > 0.1
    assert m["peak_abs_torque_cmd"] == run.summary["peak_abs_torque_cmd"] > 100.0
    el = np.asarray(run.signals["e_lambda"])[:, 0][steady_mask(np.asarray(run.t), 0.1)]
    assert m["steady_std_e_lambda"] == pytest.approx(float(np.std(el)), rel=0, abs=0)
    assert m["steady_std_e_lambda"] > 0
    assert math.isnan(m["lift_offs"]) and math.isnan(m["time_in_air"])
    assert m["negative_contact_time"] == run.summary["negative_lambda_h_time"]
    assert "saturation_time" not in measure(run, s, ("steady_mean_e_lambda",), window=0.1)
    u = dataclasses.replace(paper_scenario(), horizon=0.3, unilateral=True)
    run = simulate(u, "nonadaptive", progress=False)
    m = measure(run, u, NEW_METRICS, window=0.1)
    assert m["lift_offs"] == run.summary["lift_offs"] == 0
    assert m["time_in_air"] == 0.0
    assert math.isnan(m["saturation_time"])


def _rows(kfs, sigmas, seeds):
    rng = np.random.default_rng(0)
    rows = []
    for kf in kfs:
        for sigma in sigmas:
            for seed in seeds:
                ok = kf < 300
                rows.append({"case": "nonadaptive", "gains.Kf": kf, "sensor.noise_std": sigma,
                             "sensor.seed": seed, "status": "completed" if ok else "diverged",
                             "steady_mean_e_lambda": 1.0 + sigma * rng.standard_normal()
                             if ok else math.nan})
    return pd.DataFrame(rows)


def test_a_seed_axis_is_drawn_as_draws_with_its_spread(tmp_path):
    sweep = parse_sweep('cases = ["nonadaptive"]\nmetrics = ["steady_mean_e_lambda"]\n'
                        '[axes]\n"gains.Kf" = [10.0, 30.0, 300.0]\n'
                        '"sensor.noise_std" = [0.1, 1.0]\n"sensor.seed" = [0, 1, 2, 3]\n',
                        "n.toml")
    df = _rows([10.0, 30.0, 300.0], [0.1, 1.0], range(4))
    paths = sweep_figures(df, sweep, tmp_path)
    names = {p.name for p in paths}
    assert names == {"steady_mean_e_lambda.png", "spread_steady_mean_e_lambda.png",
                     "status.png"}
    for p in paths:
        assert p.stat().st_size > 5000
    assert not any(tmp_path.glob("heatmap_*.png"))  # the seeds are not a dimension


def test_the_status_figure_is_drawn_only_where_a_point_did_not_complete(tmp_path):
    sweep = parse_sweep('cases = ["nonadaptive"]\nmetrics = ["final_abs_e1"]\n[axes]\n'
                        '"control.sample_period" = [1e-3, 1e-2]\n', "t.toml")
    df = pd.DataFrame({"case": "nonadaptive", "control.sample_period": [1e-3, 1e-2],
                       "status": ["completed", "completed"], "final_abs_e1": [1e-6, 2e-6]})
    assert [p.name for p in sweep_figures(df, sweep, tmp_path)] == ["final_abs_e1.png"]
    df.loc[1, ["status", "final_abs_e1"]] = ["diverged", math.nan]
    names = [p.name for p in sweep_figures(df, sweep, tmp_path)]
    assert names == ["final_abs_e1.png", "status.png"]

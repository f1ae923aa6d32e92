"""A run that fails midway stops with one line, a non-zero exit, and a readable recording."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from posforce.recording.reader import check_recording, read_recording
from posforce.recording.schema import static_metadata
from posforce.recording.writer import open_recording
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario


def test_a_diverging_loop_fails_and_keeps_what_it_flushed(tmp_path):
    # K_d of the wrong sign: V grows, the state runs away within a fraction of a second
    scenario = paper_scenario()
    scenario.gains.Kd = -100.0 * np.eye(3)
    scenario.horizon = 5.0
    recorder = open_recording(tmp_path / "nonadaptive.rrd", "nonadaptive",
                              static_metadata(scenario, "nonadaptive"), notify=lambda m: None)
    run = simulate(scenario, "nonadaptive", recorder=recorder, progress=False)
    assert run.status == "failed"
    assert "diverged" in run.message and "\n" not in run.message
    t, signals, static = read_recording(recorder.path)
    assert 0.0 < t[-1] < scenario.horizon
    assert np.all(np.isfinite(signals["e"]))
    # what was recorded is what the run flushed (at segment ends and every
    # runner.FLUSH_WALL_S of wall time): the run's own output grid, point for point
    np.testing.assert_allclose(t, run.t, rtol=0, atol=1e-12)  # (a duration's round trip)
    np.testing.assert_allclose(signals["e"], run.signals["e"], rtol=1e-6, atol=1e-12)
    problems = check_recording(t, signals, static)
    assert "run status: failed" in problems
    # and, knowing the scenario's horizon, that it stops short of it; nothing else
    assert [p for p in problems if p != "run status: failed"] == [
        f"time ends at {t[-1]:.2f} s, not at the horizon {scenario.horizon:g} s"]


def test_the_cli_reports_a_failed_run_in_one_line_with_exit_1(tmp_path):
    bad = tmp_path / "violent.toml"
    # a valid but absurd adaptation gain: the estimate runs away at once
    bad.write_text("[gains]\nGamma = 1e9\n[simulation]\nhorizon = 1.0\n")
    proc = subprocess.run([sys.executable, "-m", "posforce", "simulate", "--scenario",
                           str(bad), "--case", "adaptive", "--out", str(tmp_path / "out"),
                           "--no-figures"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "diverged" in lines[0] and "Traceback" not in proc.stderr
    # it diverges within microseconds: either its initial point was recorded, or nothing
    # was and no file is left (an empty recording would push the next run onto
    # adaptive-1.rrd); never a recording without samples
    path = tmp_path / "out" / "adaptive.rrd"
    if "nothing recorded" in lines[0]:
        assert not path.exists()
    else:
        assert "recorded up to t = 0.00 s" in lines[0]
        assert read_recording(path)[0].size >= 1


#: finite inputs whose arithmetic leaves floating point inside the run (issue 21): a
#: ZeroDivisionError from the compiled integrator's first step had been a traceback,
#: with a 1-sample recording whose status said "completed"
OVERFLOWING = {
    "Kp-1e300": ("nonadaptive", lambda s: setattr(s.gains, "Kp", 1e300 * np.eye(3))),
    "amplitude-1e300": ("nonadaptive", lambda s: setattr(
        s.reference, "amplitude", np.array([1e300, 1.5, -0.785]))),
    "x-1e300": ("nonadaptive", lambda s: setattr(
        s, "q0", np.array([1e300, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5]))),
    "lambda_d-1e300": ("nonadaptive", lambda s: setattr(s.gains, "lambda_d", np.array([1e300]))),
    "m2-1e-300": ("nonadaptive", lambda s: s.params.update(m2=1e-300)),
    "Gamma-1e300": ("adaptive", lambda s: setattr(s.gains, "Gamma", 1e300 * np.eye(1))),
}


@pytest.mark.parametrize("name", list(OVERFLOWING))
def test_arithmetic_overflow_inside_a_run_is_a_diverged_run(tmp_path, name):
    case, change = OVERFLOWING[name]
    scenario = paper_scenario()
    scenario.horizon = 0.5
    change(scenario)
    recorder = open_recording(tmp_path / f"{case}.rrd", case, static_metadata(scenario, case),
                              notify=lambda m: None)
    run = simulate(scenario, case, recorder=recorder, progress=False)  # no traceback
    assert run.status == "failed"
    assert "diverged at t = " in run.message and "\n" not in run.message, run.message
    # nothing integrated is claimed as a good run: no file, or one that says it failed
    if recorder.kept:
        t, _, static = read_recording(recorder.path)
        assert static["extra"]["status"] == "failed"
    else:
        assert not recorder.path.exists()

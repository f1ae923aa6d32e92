"""Helpers shared by the robot-loop tests (test_sampled.py, test_noise.py): the
sampled-data stepper run over a grid, a scenario table's keys written, read back and
recorded, and a bad scenario file refused by the command in one line, exit 2, with
nothing written."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from posforce.recording.schema import static_metadata
from posforce.simulation.sampled import SampledStepper
from posforce.simulation.scenario import scenario_from_dict, scenario_to_dict
from posforce.studies.sweepfile import _Fail, _scenario_key
from tests.test_cli import posforce


def run_stepper(engine, scenario, x0: np.ndarray, grid: np.ndarray
                ) -> tuple[SampledStepper, np.ndarray, np.ndarray]:
    """The sampled-data stepper itself (``method = "auto"``) advanced to the horizon.

    Parameters
    ----------
    engine
        The compiled engine (:class:`posforce.simulation.engine.Engine`) of the
        scenario's sampled-data diagram.
    scenario
        The scenario (its ``sample_period`` set).
    x0
        The diagram's initial state.
    grid
        The output grid, from 0 to the horizon.

    Returns
    -------
    tuple
        (the stepper after its run, the grid times, the grid states (n, nx)), the
        initial state first.
    """
    stepper = SampledStepper(engine, scenario, x0, grid, "cvodes-bdf", auto=True)
    ts, xs = [np.zeros(1)], [x0[None, :]]
    while not stepper.done:
        (t, x), _ = stepper.advance(scenario.horizon)
        ts.append(t)
        xs.append(x)
    return stepper, np.concatenate(ts), np.concatenate(xs)


def assert_table_round_trip(s, table: str, want: dict, case: str, axes: tuple[str, ...]
                            ) -> None:
    """The scenario ``s`` writes its ``[table]`` as ``want``, is read back from what it
    wrote, records ``want`` in a recording's metadata of ``case``, and each key of
    ``axes`` (``"table.key"``) is a sweep axis.

    Parameters
    ----------
    s
        A :class:`posforce.simulation.scenario.Scenario`.
    table
        The table's name (``"control"``, ``"sensor"``).
    want
        The table as written.
    case
        The case of the recording's metadata.
    axes
        The keys a sweep takes as axes.
    """
    data = scenario_to_dict(s)
    assert data[table] == want
    assert scenario_from_dict(data) == s
    assert static_metadata(s, case)["scenario"][table] == want
    for key in axes:
        assert _scenario_key(key, _Fail("x"), "axis") == key


def assert_file_refused(tmp_path: Path, text: str, words: list[str]) -> None:
    """``posforce simulate --scenario scenario.toml --out out`` on a scenario file of
    ``text`` exits 2 with one line on stderr holding every one of ``words``, no
    traceback, nothing on stdout, and writes nothing.

    Parameters
    ----------
    tmp_path
        An empty directory (the command's working directory).
    text
        The scenario file's text.
    words
        What the error's line must hold.
    """
    (tmp_path / "scenario.toml").write_text(text, encoding="utf-8")
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = posforce("simulate", "--scenario", "scenario.toml", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == before

"""A sweep on a real LocalCluster of 2 worker processes: a killed worker, a crashed driver,
--resume and Ctrl-C.

The sweep: 6 points (3 K_f x 2 plant masses m2, nonadaptive, 2 s horizon; sampled at
0.5 ms so that each point lasts long enough to be caught mid-sweep).  The CLI runs in
its own session, so that the signals below reach it (and its workers) only.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

SIX = """\
name = "six"
scenario = "paper"
cases = ["nonadaptive"]
metrics = ["final_abs_e1", "peak_abs_e3", "steady_mean_e_lambda", "peak_abs_e_lambda",
           "peak_abs_torque", "rhs_evaluations", "wall_s"]

[set]
"simulation.horizon" = 2.0
"simulation.segments" = 4
"simulation.output_dt" = 0.0005

[axes]
"gains.Kf" = [10.0, 100.0, 1000.0]
"plant.m2" = [20.0, 24.0]
"""
#: the columns that depend on where and when a point ran, not on the point
CIRCUMSTANCES = {"wall_s", "worker", "sweep_run", "model_preloaded"}
#: restore SIGINT's default disposition, then exec (a process started in the background
#: by a non-interactive shell inherits SIGINT ignored; see tests/test_cli.py)
_DEFAULT_SIGINT = (
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
    "os.execv(sys.argv[1], sys.argv[1:])"
)
GUARD = 300  # s: a guard against a hang, not a speed target


def _sweep(tmp: Path, *args: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "posforce", "sweep", str(tmp / "six.toml"), "--out",
            str(tmp / "out"), "--workers", "2", "--no-figures", *args]
    return subprocess.Popen([sys.executable, "-c", _DEFAULT_SIGINT, *argv], cwd=tmp,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _rows(tmp: Path) -> int:
    path = tmp / "out" / "results.parquet"
    try:
        return pq.read_metadata(path).num_rows
    except (OSError, ValueError):
        return -1


def _wait_rows(proc: subprocess.Popen, tmp: Path, n: int) -> int:
    deadline = time.monotonic() + GUARD
    while (rows := _rows(tmp)) < n:
        assert proc.poll() is None, f"the sweep ended early: {proc.communicate()}"
        assert time.monotonic() < deadline, "no row in time"
        time.sleep(0.01)
    return rows


def _worker_pids(driver: int) -> list[int]:
    """The Dask worker processes the driver spawned (not multiprocessing's tracker)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = (entry / "cmdline").read_bytes().decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue
        if ppid == driver and "spawn_main" in cmd and "resource_tracker" not in cmd:
            out.append(int(entry.name))
    return sorted(out)


def _serial_rows(tmp: Path) -> dict[str, dict]:
    from posforce.studies.execution import options_for, run_serially
    from posforce.studies.sweepfile import load_sweep, sweep_points

    sweep = load_sweep(tmp / "six.toml")
    points = sweep_points(sweep)
    rows = run_serially(points, options_for(sweep, ["b"]))
    return {p.point_id: r for p, r in zip(points, rows, strict=True)}


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_killed_worker_and_a_crashed_driver_lose_no_point_and_resume_runs_only_the_rest(
        tmp_path):
    (tmp_path / "six.toml").write_text(SIX)
    proc = _sweep(tmp_path)
    try:
        rows_at_kill = _wait_rows(proc, tmp_path, 1)
        workers = _worker_pids(proc.pid)
        assert len(workers) == 2, workers
        os.kill(workers[0], signal.SIGKILL)  # a worker dies mid-sweep
        # the sweep carries on without it; then the driver crashes (with its workers)
        rows_at_crash = _wait_rows(proc, tmp_path, rows_at_kill + 1)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    print(f"worker killed at {rows_at_kill} rows, driver at {rows_at_crash}")
    assert rows_at_crash < 6, "the sweep finished before the crash: nothing to resume"
    before = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert len(before) >= rows_at_crash  # every row on disk before the crash is readable

    resumed = _sweep(tmp_path, "--resume")
    out, err = resumed.communicate(timeout=GUARD)
    assert resumed.returncode == 0, err
    missing = 6 - len(before)
    assert f"6 points ({missing} run now on 2 workers, {len(before)} already done)" in out

    rows = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    ids = [r["point_id"] for r in rows]
    assert len(rows) == 6 and len(set(ids)) == 6  # every point, exactly once
    assert sorted(r["point"] for r in rows) == list(range(6))
    assert all(r["status"] == "completed" for r in rows), [r["reason"] for r in rows]
    assert all(r["model_preloaded"] for r in rows)  # the model was loaded per worker
    kept = {r["point_id"]: r for r in before}
    for row in rows:  # the rows from before the crash are kept as they were
        if row["point_id"] in kept:
            assert row == kept[row["point_id"]]
    assert len({r["sweep_run"] for r in rows if r["point_id"] not in kept}) == 1

    serial = _serial_rows(tmp_path)
    compared = {"status", "final_abs_e1", "peak_abs_e3", "steady_mean_e_lambda",
                "peak_abs_e_lambda", "peak_abs_torque", "rhs_evaluations", "engine"}
    for row in rows:
        reference = serial[row["point_id"]]
        assert compared <= set(reference) & set(row)
        for key, value in reference.items():
            if key in CIRCUMSTANCES or key not in row:
                continue
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(row[key]), key
            else:
                assert row[key] == value, (key, row["point"])


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_sigint_stops_a_sweep_with_exit_130_one_line_and_the_finished_rows_readable(
        tmp_path):
    (tmp_path / "six.toml").write_text(SIX)
    proc = _sweep(tmp_path)
    try:
        seen = _wait_rows(proc, tmp_path, 1)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=GUARD)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("posforce sweep: interrupted: "), err
    assert "Traceback" not in err
    table = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert len(table) >= seen
    assert len({r["point_id"] for r in table}) == len(table)
    assert all(r["status"] == "completed" for r in table)
    assert f"{len(table)} of 6 points" in lines[0]

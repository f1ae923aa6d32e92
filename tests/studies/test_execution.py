"""A sweep on a real LocalCluster of 2 worker processes: a killed worker, a crashed driver,
--resume, Ctrl-C (with --record), the worker cap, the scheduler's address and the
output directory.

The sweep: 60 points (3 K_f x 20 plant masses m2, nonadaptive, 4 s horizon; sampled at
0.5 ms so that the sweep lasts long enough to be caught mid-sweep: its rows reach the
dataset about every second), two points a task.
The CLI runs in its own session, so that the signals below reach it (and its workers)
only.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from posforce.cli import main

SIX = """\
name = "six"
scenario = "paper"
cases = ["nonadaptive"]
metrics = ["final_abs_e1", "peak_abs_e3", "steady_mean_e_lambda", "peak_abs_e_lambda",
           "peak_abs_torque", "rhs_evaluations", "wall_s"]

batch_size = 2

[set]
"simulation.horizon" = 4.0
"simulation.segments" = 4
"simulation.output_dt" = 0.0005

[axes]
"gains.Kf" = [10.0, 100.0, 1000.0]
"plant.m2" = [20.0, 20.5, 21.0, 21.5, 22.0, 22.5, 23.0, 23.5, 24.0, 24.5, 25.0, 25.5, 26.0, 26.5,
              27.0, 27.5, 28.0, 28.5, 29.0, 29.5]
"""
N = 60
#: the columns that depend on where and when a point ran, not on the point
CIRCUMSTANCES = {"wall_s", "cpu_s", "worker", "sweep_run", "model_preloaded"}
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
    path = tmp / "out" / "results"
    try:
        return pq.read_table(path, columns=["point"]).num_rows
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

    points = sweep_points(load_sweep(tmp / "six.toml"))
    rows = run_serially(points, options_for(points, ["b"]))
    return {r["point_id"]: r for r in rows}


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
    assert rows_at_crash < N, "the sweep finished before the crash: nothing to resume"
    before = pq.read_table(tmp_path / "out" / "results").to_pylist()
    assert len(before) >= rows_at_crash  # every row on disk before the crash is readable

    resumed = _sweep(tmp_path, "--resume")
    out, err = resumed.communicate(timeout=GUARD)
    assert resumed.returncode == 0, err
    missing = N - len(before)
    assert f"{N} points ({missing} run now on 2 workers, {len(before)} already done)" in out

    rows = pq.read_table(tmp_path / "out" / "results").to_pylist()
    ids = [r["point_id"] for r in rows]
    assert len(rows) == N and len(set(ids)) == N  # every point, exactly once
    assert sorted(r["point"] for r in rows) == list(range(N))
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
def test_sigint_stops_a_sweep_with_exit_130_one_line_the_rows_readable_and_recordings_agreeing(
        tmp_path):
    """Ctrl-C mid-sweep with --record: exit 130, one line; the dataset, read by pyarrow,
    pandas and Dask while the sweep runs and after, holds every point once; a recording
    exists exactly for each stored row (before: the workers finished recordings of points
    the driver had left without storing); no worker is left; and the sweep's own cluster
    starts no dashboard on port 8787 (before: "Port 8787 is already in use" when another
    Dask ran on the machine; the port is taken here)."""
    import dask.dataframe as dd
    import pandas as pd

    (tmp_path / "six.toml").write_text(SIX)
    taken = socket.socket()
    try:
        taken.bind(("0.0.0.0", 8787))
        taken.listen()
    except OSError:
        pass  # in use already: the case itself
    try:
        proc = _sweep(tmp_path, "--record")
        try:
            seen = _wait_rows(proc, tmp_path, 1)
            workers = _worker_pids(proc.pid)
            dataset = tmp_path / "out" / "results"
            while_running = [pq.read_table(dataset).num_rows, len(pd.read_parquet(dataset)),
                             len(dd.read_parquet(str(dataset)).compute())]
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=GUARD)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    finally:
        taken.close()
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("posforce sweep: interrupted: "), err
    assert "Traceback" not in err and "8787" not in err
    assert all(n >= seen for n in while_running)
    table = pq.read_table(tmp_path / "out" / "results").to_pylist()
    assert len(table) >= seen
    assert len({r["point_id"] for r in table}) == len(table)
    assert all(r["status"] == "completed" for r in table)
    assert f"{len(table)} of {N} points" in lines[0]
    assert workers and not [w for w in workers if _alive(w)]
    time.sleep(1.0)  # a worker that outlived the driver would write now
    runs = tmp_path / "out" / "runs"
    assert sorted(p.name for p in runs.iterdir()) == sorted(
        Path(r["recording"]).name for r in table)
    assert all(Path(r["recording"]).stat().st_size > 1000 for r in table)


def _runs_python(pid: int) -> bool:
    try:
        return "python" in os.readlink(f"/proc/{pid}/exe")
    except OSError:
        return False


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_ctrl_c_while_the_workers_start_leaves_no_worker_and_prints_one_line(tmp_path):
    """Before: --workers 1000 spawned workers without a cap, and a Ctrl-C then left
    children alive and printed 32 tracebacks.  Now --workers is capped (4 a core) and a
    Ctrl-C while the workers start, sent to the whole process group as a terminal does,
    is held until the cluster exists and then closes it."""
    (tmp_path / "six.toml").write_text(SIX)
    assert main_exit(["sweep", str(tmp_path / "six.toml"), "--workers", "1000"]) == 2
    proc = _sweep(tmp_path)  # --workers 2
    deadline = time.monotonic() + GUARD
    try:
        # a worker process that has started Python (it is spawned through a shell line
        # that ignores SIGINT first) and is importing its modules
        while not (workers := [w for w in _worker_pids(proc.pid) if _runs_python(w)]):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.005)
        os.killpg(proc.pid, signal.SIGINT)  # the terminal's Ctrl-C: driver and workers
        out, err = proc.communicate(timeout=GUARD)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("posforce sweep: interrupted"), err
    assert not [w for w in workers if _alive(w)]


def main_exit(argv: list[str]) -> int:
    """The CLI in a process of its own, its exit status (stderr must be one line)."""
    done = subprocess.run([sys.executable, "-m", "posforce", *argv], capture_output=True,
                          text=True, timeout=GUARD)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    return done.returncode


@pytest.mark.parametrize(("address", "code", "pattern"), [
    ("not a url", 2, "error: --scheduler 'not a url': not a scheduler address"),
    ("tcp://127.0.0.1:9", 1, "--scheduler tcp://127.0.0.1:9: cannot connect"),
])
def test_a_bad_or_unreachable_scheduler_is_one_line_and_leaves_nothing(tmp_path, capsys,
                                                                       address, code, pattern):
    """Before: a ValueError traceback for a malformed address; an unreachable one exited 2
    (bad input, although the input is fine) and left an empty results file and
    sweep.toml behind.  Now: bad input (exit 2) or a service failure (exit 1), nothing
    made."""
    (tmp_path / "six.toml").write_text(SIX)
    out = tmp_path / "out"
    assert main(["sweep", str(tmp_path / "six.toml"), "--out", str(out),
                 "--scheduler", address]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and pattern in err[0], err
    assert not out.exists()


def test_a_read_only_out_is_one_line_exit_2_and_nothing_runs(tmp_path, capsys):
    """Before: an OSError traceback.  (As root a mode does not stop a write: /proc, where
    nothing can be made, stands in for the read-only directory.)"""
    (tmp_path / "six.toml").write_text(SIX)
    if os.geteuid() == 0:
        out = Path("/proc/posforce-sweep")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        out = ro / "out"
    assert main(["sweep", str(tmp_path / "six.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"posforce sweep: error: --out {out}: "), err
    assert not out.exists()


def test_batches_of_different_sizes_give_the_same_rows_as_the_serial_loop(tmp_path):
    """The rows do not depend on how the points were batched (one point a task, four, all
    sixty) or on the driver: they equal the serial loop's, column for column."""
    import distributed

    from posforce.studies.execution import run_sweep
    from posforce.studies.sweepfile import load_sweep

    (tmp_path / "six.toml").write_text(SIX.replace('"simulation.output_dt" = 0.0005',
                                                   '"simulation.output_dt" = 0.01'))
    sweep = load_sweep(tmp_path / "six.toml")
    serial = _serial_rows(tmp_path)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address="127.0.0.1:0",
                                  scheduler_kwargs={"dashboard": False}) as cluster:
        for size in (1, 7, 60):
            outcome = run_sweep(sweep, tmp_path / f"b{size}", scheduler=cluster.scheduler_address,
                                batch_size=size, progress=False)
            assert outcome.tasks == -(-N // size)
            rows = pq.read_table(tmp_path / f"b{size}" / "results").to_pylist()
            assert sorted(r["point"] for r in rows) == list(range(N))
            for row in rows:
                reference = serial[row["point_id"]]
                assert set(row) <= set(reference) | {"plant_mismatch"} | CIRCUMSTANCES
                for key, value in reference.items():
                    if key in CIRCUMSTANCES or key not in row:
                        continue
                    if isinstance(value, float) and math.isnan(value):
                        assert math.isnan(row[key]), key
                    else:
                        assert row[key] == value, (size, key, row["point"])


def test_the_progress_line_shows_points_done_rate_time_left_and_failures():
    import io

    from posforce.studies.execution import Progress

    stream = io.StringIO()
    bar = Progress("p", 100, stream=stream, enabled=True)
    bar.update(10, 0, 2, force=True)
    time.sleep(0.05)
    bar.update(30, 1, 2, force=True)
    bar.close()
    last = stream.getvalue().split("\r")[-1]
    assert "30/100 done" in last and "1 failed" in last and "2 running" in last
    rate = float(last.split("done, ")[1].split("/s")[0])
    assert 20 / 10 < rate < 20 / 0.05 + 1  # 20 points since the first line
    assert " left" in last and "?" not in last
    assert Progress("p", 5, stream=io.StringIO()).enabled is False  # not a terminal


KILLED = """\
name = "killed"
scenario = "paper"
cases = ["nonadaptive"]
seed = 0
draws = 16
metrics = ["final_abs_e1", "peak_abs_torque", "rhs_evaluations", "wall_s"]
batch_size = 8

[set]
"simulation.horizon" = 2.0

[axes]
"plant.m2" = {uniform = [16.0, 24.0]}
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_worker_killed_mid_batch_costs_only_the_batch_s_unfinished_points(tmp_path):
    """Two tasks of 8 points on a LocalCluster of 2 worker processes; a worker is SIGKILLed
    once it has finished 2 points of its task.  Before: Dask ran the whole task again
    elsewhere (the finished points were computed twice, their rows lost with the dead
    worker).  Now every row the dead worker finished is stored as it ran there (its pid,
    its wall time), only the task's other points run again elsewhere, and every point is
    in the dataset exactly once."""
    import pickle
    import threading

    import distributed

    from posforce.studies.execution import run_sweep
    from posforce.studies.sweepfile import parse_sweep

    sweep = parse_sweep(KILLED, "killed.toml")
    seen: dict = {}

    def kill_mid_batch(client: distributed.Client, stop: threading.Event) -> None:
        while not stop.is_set():
            for topic, events in client.get_events().items():
                if topic.startswith("posforce-batch-") and len(events) >= 2:
                    rows = [pickle.loads(blob) for _, blob in events]
                    pid = int(rows[0]["worker"].rsplit(":", 1)[1])
                    os.kill(pid, signal.SIGKILL)
                    seen.update(pid=pid, topic=topic,
                                rows={r["point_id"]: r["wall_s"] for r in rows})
                    return
            time.sleep(0.01)

    stop = threading.Event()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address="127.0.0.1:0",
                                  scheduler_kwargs={"dashboard": False},
                                  silence_logs=50) as cluster, \
            distributed.Client(cluster) as watcher:
        killer = threading.Thread(target=kill_mid_batch, args=(watcher, stop), daemon=True)
        killer.start()
        try:
            outcome = run_sweep(sweep, tmp_path / "out", scheduler=cluster.scheduler_address,
                                progress=False)
        finally:
            stop.set()
            killer.join(timeout=10)
        left = {topic for topic in watcher.get_events() if topic.startswith("posforce-")}
    assert seen, "no row of a task was logged while it ran"
    rows = pq.read_table(tmp_path / "out" / "results").to_pylist()
    assert sorted(r["point"] for r in rows) == list(range(16))  # every point, exactly once
    assert all(r["status"] == "completed" for r in rows), [r["reason"] for r in rows]
    by_id = {r["point_id"]: r for r in rows}
    dead = f":{seen['pid']}"
    for point_id, wall in seen["rows"].items():  # kept as the dead worker ran them
        assert by_id[point_id]["worker"].endswith(dead), by_id[point_id]["worker"]
        assert by_id[point_id]["wall_s"] == wall
    killed_batch = {r["point"] for r in rows if r["point_id"] in seen["rows"]}
    rest = [r for r in rows if r["point"] // 8 == min(killed_batch) // 8
            and r["point_id"] not in seen["rows"]]
    assert rest and any(not r["worker"].endswith(dead) for r in rest), \
        "the task had finished before its worker was killed: nothing was tested"
    assert outcome.ran == 16
    assert not left, left  # the finished tasks' events are dropped from the scheduler


STRUCTURES = """\
name = "structures"
scenario = "paper"
cases = ["nonadaptive"]
metrics = ["final_abs_e1", "rhs_evaluations"]

[set]
"simulation.horizon" = 0.2

[axes]
"loop.force_loop" = ["exact", "sensor"]
"plant.m2" = [20.0, 21.0, 22.0]
"""


def test_a_batch_over_a_structure_axis_builds_each_structure_s_engine_once(monkeypatch):
    """A task of 6 points over 2 structures (the force loop) and 3 plant masses: the engine
    of each structure is built at most once, the other points of that structure reuse it
    with their own parameter values (and their rows are those of a fresh engine)."""
    from posforce.simulation import diagram, engine, runner
    from posforce.studies.execution import options_for, run_batch
    from posforce.studies.sweepfile import parse_sweep, sweep_points

    points = sweep_points(parse_sweep(STRUCTURES, "structures.toml"))
    assert len(points) == 6 and len(points.structures()) == 2
    builds = []
    real = engine.Engine.__init__

    def counting(self, diagram, *args, **kwargs):
        builds.append(diagram.scenario.force_loop)
        real(self, diagram, *args, **kwargs)

    monkeypatch.setattr(engine.Engine, "__init__", counting)

    def clear() -> None:  # no engine, diagram or template kept from before
        engine._ENGINES.clear()
        diagram._TEMPLATES.clear()
        runner._SWEEP_ENGINES.clear()

    clear()
    rows = run_batch([points[i] for i in range(len(points))], options_for(points, ["b"]))
    assert [r["status"] for r in rows] == ["completed"] * 6, [r["reason"] for r in rows]
    assert len({r["final_abs_e1"] for r in rows}) == 6  # each point its own parameters
    assert sorted(builds) == ["exact", "sensor"], builds
    # the same points, each on an engine built for it alone: the same rows
    fresh = []
    for i in range(len(points)):
        clear()
        fresh += run_batch([points[i]], options_for(points, ["b"]))
    assert len(builds) == 2 + 6
    for a, b in zip(rows, fresh, strict=True):
        assert {k: v for k, v in a.items() if k not in CIRCUMSTANCES} == {
            k: v for k, v in b.items() if k not in CIRCUMSTANCES}


try:
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - distributed is a dependency
    _WorkerPlugin = object


class DieAtPoint(_WorkerPlugin):
    """Worker plugin (installed again on every restart): the worker process exits when it
    starts the point ``index``, :attr:`GRACE_S` after the point starts.

    Not at once: seen once in three runs of the suite beside two busy processes, the
    sweep waited for ever in ``as_completed`` with no worker process left.  Read off
    distributed 2026.11's ``nanny.py``: a restarted worker can register, take the retried
    point and die before its nanny has read the worker's start message (polled every
    50 ms), and the nanny's restart after that death can race with the start still in
    progress, leaving no process.  A point that kills its worker a moment after it
    starts, as a real one does, is what the test is about."""

    name = "test-die-at-point"
    GRACE_S = 2.0

    def __init__(self, index: int):
        self.index = index

    def setup(self, worker) -> None:
        from posforce.studies import execution

        real, index = execution.run_point, self.index

        def run_point(point, options):
            if point.index == index:
                time.sleep(DieAtPoint.GRACE_S)
                os._exit(1)
            return real(point, options)

        execution.run_point = run_point


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_point_that_kills_its_worker_fails_alone_and_its_batch_s_finished_rows_are_kept(
        tmp_path):
    """One task of 4 points on one worker process; point 2 kills its worker whenever it
    starts (one retry: allowed-failures 1, so that a point is given up after two deaths
    and a worker lost to the load alone is no failure).  Before: the task's 4 points ran
    again one by one (points 0 and 1 twice).  Now points 0 and 1 are stored as the first
    worker ran them (the task's rerun took them too), point 2 is a failed row "worker
    died", point 3 runs on a restarted worker."""
    import dask
    import distributed

    from posforce.studies.execution import run_sweep
    from posforce.studies.sweepfile import parse_sweep

    sweep = parse_sweep(STRUCTURES.replace('"loop.force_loop" = ["exact", "sensor"]\n', "")
                        .replace("[20.0, 21.0, 22.0]", "[20.0, 21.0, 22.0, 23.0]")
                        , "die.toml")
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                     dashboard_address="127.0.0.1:0",
                                     scheduler_kwargs={"dashboard": False},
                                     silence_logs=50) as cluster, \
            distributed.Client(cluster) as client:
        client.register_plugin(DieAtPoint(2))
        first = next(iter(client.run(os.getpid).values()))
        outcome = run_sweep(sweep, tmp_path / "out", scheduler=cluster.scheduler_address,
                            batch_size=4, progress=False)
    rows = sorted(pq.read_table(tmp_path / "out" / "results").to_pylist(),
                  key=lambda r: r["point"])
    assert [r["point"] for r in rows] == [0, 1, 2, 3] and outcome.ran == 4
    assert [r["status"] for r in rows] == ["completed", "completed", "failed", "completed"], \
        [r["reason"] for r in rows]
    assert rows[2]["reason"].startswith("worker died running this point"), rows[2]["reason"]
    assert [r["worker"].rsplit(":", 1)[1] for r in rows[:2]] == [str(first)] * 2
    assert rows[3]["worker"] and not rows[3]["worker"].endswith(f":{first}")
    assert outcome.tasks == 3  # the batch, then its two unfinished points one by one

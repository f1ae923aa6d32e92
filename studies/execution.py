"""Running a sweep's points on Dask (``dask.distributed``), in batches.

By default a :class:`distributed.LocalCluster` of worker processes, one per core
(one thread each; ``workers`` may ask for up to :func:`max_workers`), is started for
the sweep and closed after it; with ``scheduler`` an existing cluster is used (its
workers need posforce installed and, with ``--record``, the output directory on a
shared file system).  A worker plugin (:class:`ModelWarmup`) warms each worker up
once when it starts: it simulates a few steps of every case, which loads the
generated model (and builds whatever the engine keeps per process), so that no task
pays for it.  Each point runs through the public :func:`posforce.simulate`, whatever
engine is the default.

**Batches.** Points go to the workers in tasks of ``batch_size`` points (the sweep
file's, else chosen from the first points' wall time so that a task lasts about
:data:`BATCH_S`, and from their CPU time so that a task's cost to the driver stays
about :data:`TASK_DRIVER_SHARE` of its CPU time: :class:`_Batches`), at most
:data:`IN_FLIGHT_PER_WORKER` tasks a worker in flight: the driver never holds more
futures than that, whatever the point count.  A task carries its points (index, axis
values, seed) and the options; the worker builds each point's scenario from the base,
runs it and returns complete rows.  A worker builds a structure's diagram and engine
once: its later points take them with their own parameter values
(:func:`posforce.simulation.diagram.sweep_diagram`).

Failures: a point whose run fails or diverges, or whose scenario is invalid, is a
row with that status and its one-line reason.  Each finished row is also logged, as it
finishes, to the scheduler under the task's key (a Dask event, :func:`run_batch`).  A
worker that dies while running a task makes Dask run the task again on another worker
(up to ``distributed.scheduler.allowed-failures`` times); the new run takes the rows
the dead worker had logged and runs only the points still missing, so a worker's
death costs only its batch's unfinished points.  A task that still kills its worker
is split, its unfinished points into tasks of one point each, and a point that kills
its worker alone is a failed row "worker died ...".  The driver drops a task's events
from the scheduler once its rows are in.  The rows are appended to the results
dataset about every second (:mod:`posforce.studies.results`); Ctrl-C stops the sweep
and keeps every finished row.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import pickle
import signal
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import PosforceError, SweepInterrupted, UsageError
from .measures import metric_columns
from .results import ResultStore, axis_cell, axis_kinds, result_schema
from .sweepfile import Point, Sweep, SweepPoints, mismatch, point_scenario_text, sweep_points

#: the length of the warm-up runs [s]
WARMUP_HORIZON = 0.05
#: the GIL switch interval of the workers [s] (Python's default: 0.005)
SWITCH_INTERVAL = 0.0005
#: the wall time a task aims at when the sweep file gives no batch_size [s]
BATCH_S = 1.0
#: the most points a task holds when the batch size is chosen from the points' times
MAX_AUTO_BATCH = 2000
#: the driver's CPU time a task costs besides its rows (submitting it, receiving its
#: result, the LocalCluster's scheduler: ``benchmarks/sweep_scale.py`` measured about
#: 10 ms for a task of one point) [s] ...
TASK_DRIVER_CPU_S = 0.010
#: ... and the share of a task's CPU time it may be: a task holds at least
#: TASK_DRIVER_CPU_S / (TASK_DRIVER_SHARE x a point's CPU time) points, so that on a
#: loaded machine, where a point's wall time grows and its CPU time does not, tasks
#: do not shrink to one point
TASK_DRIVER_SHARE = 0.01
#: tasks in flight per worker (one running, one waiting on the worker)
IN_FLIGHT_PER_WORKER = 2
#: ``--workers`` may ask for at most this many workers a core
WORKERS_PER_CORE = 4
#: the key of a row's CPU time [s] (sent with the row, not stored)
CPU_KEY = "cpu_s"
#: what this process has done (a worker's bookkeeping)
_PROCESS: dict = {"warmups": 0}


class SchedulerUnavailable(PosforceError):
    """The Dask scheduler cannot be reached (a service failure: exit 1)."""


# ====================================================================== one point

@dataclass(frozen=True)
class PointOptions:
    """What every task needs besides its points."""

    metrics: tuple[str, ...]
    steady_window: float
    unknowns: tuple[str, ...]
    record_dir: str | None = None
    #: the sweep's base scenario (with [set]) as a mapping
    base: dict = field(default_factory=dict)
    #: the axes' column kinds (:func:`posforce.studies.results.axis_kinds`)
    axis_kinds: dict = field(default_factory=dict)
    #: the id of the ``posforce sweep`` invocation
    run_id: str = ""


def _model_loaded(scenario) -> bool:
    """Whether this process has the scenario's generated model loaded already."""
    from ..derivation import ModelInputs, codegen, numeric

    inputs = ModelInputs(constraint=tuple(scenario.constraint),
                         constrained=tuple(scenario.constrained),
                         unknowns=tuple(scenario.unknowns))
    return codegen.cache_key(inputs.as_dict()) in numeric._MODULES


def _classify(message: str) -> str:
    text = message.lower()
    return ("diverged" if any(w in text for w in ("diverge", "stalled", "collapsed"))
            else "failed")


def warm_up(scenario_text: str, label: str, cases: Iterable[str]) -> None:
    """Simulate a few steps of every case: loads the model once in this process."""
    import dataclasses

    from ..simulation.runner import simulate
    from ..simulation.scenario import parse_scenario

    scenario = parse_scenario(scenario_text, label, check_constraint=False)
    horizon = max(WARMUP_HORIZON, scenario.output_dt)
    short = dataclasses.replace(scenario, horizon=horizon, segments=1)
    for case in cases:
        simulate(short, case, progress=False)
    _PROCESS["warmups"] += 1


def recording_name(point: Point) -> str:
    """The file name of a point's recording in ``DIR/runs``."""
    return f"point-{point.index:04d}-{point.case}.rrd"


def pending_recording_name(point: Point, run_id: str) -> str:
    """The name a point's recording is written under until its row is stored."""
    return f".pending-{run_id}-{recording_name(point)}"


def base_row(point: Point, options: PointOptions) -> dict:
    """The columns of a row that the point itself gives (index, values, seed, ...)."""
    row = {"point": point.index, "point_id": point.point_id, "case": point.case,
           "draw": point.draw, "seed": point.seed, "sweep_run": options.run_id,
           "plant_mismatch": math.nan}
    for key, value in point.values.items():
        row[key] = axis_cell(value, options.axis_kinds.get(key, "float"))
    return row


def run_point(point: Point, options: PointOptions) -> dict:
    """Simulate one point and measure it: the row's status, reason and metric columns.

    Raises
    ------
    KeyboardInterrupt
        when the run was interrupted (an interrupted point is not a result).
    ScenarioError
        when the point's scenario is invalid.
    """
    from ..simulation.diagram import sweep_diagram
    from ..simulation.runner import simulate
    from ..simulation.scenario import check_limits, parse_scenario
    from .measures import measure

    t0 = time.perf_counter()
    scenario = parse_scenario(point_scenario_text(options.base, point), point.label,
                              check_constraint=False)
    preloaded = _model_loaded(scenario)
    recorder = None
    recording = ""
    if options.record_dir:
        from ..recording.schema import static_metadata
        from ..recording.writer import open_recording

        path = Path(options.record_dir) / pending_recording_name(point, options.run_id)
        recorder = open_recording(path, point.case, static_metadata(scenario, point.case),
                                  force=True, notify=lambda message: None)
        recording = str(Path(options.record_dir) / recording_name(point))
    try:
        # a point of a structure run here before: its diagram from that one's, its
        # parameter values and initial state its own (simulation.diagram.sweep_diagram)
        check_limits(scenario, scenario.name or "<scenario>")
        diagram = sweep_diagram(scenario, point.case)
        run = simulate(scenario, point.case, recorder=recorder, progress=False,
                       diagram=diagram)
    finally:
        if recorder is not None:
            with contextlib.suppress(Exception):
                recorder.close()
    if run.status == "interrupted":
        raise KeyboardInterrupt
    row: dict = {"status": run.status, "reason": run.message.splitlines()[0]
                 if run.message else ""}
    if run.status == "completed":
        row.update(measure(run, scenario, options.metrics, options.steady_window))
    else:
        row["status"] = _classify(run.message)
    row["plant_mismatch"] = mismatch(scenario.params, scenario.plant)
    row["rhs_evaluations"] = int(run.extra.get("rhs_evaluations", 0))
    row["engine"] = str(run.summary.get("engine", run.extra.get("engine", "python")))
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["model_preloaded"] = bool(preloaded)
    row["recording"] = recording
    row["wall_s"] = time.perf_counter() - t0
    return row


def _worker():
    """The Dask worker this task runs on, or None outside a worker."""
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None


def logged_rows(client, topic: str) -> dict[int, dict]:
    """The rows logged under ``topic`` (a task's key) so far, by point index: what the
    runs of that task on workers that died since had finished."""
    rows = {}
    for _, blob in client.get_events(topic):
        with contextlib.suppress(Exception):  # not one of ours: ignored
            row = pickle.loads(blob)
            rows[int(row["point"])] = row
    return rows


def run_batch(points: list[Point], options: PointOptions, topic: str | None = None
              ) -> list[dict]:
    """One task: every point of the batch, each a complete row (a point's own error is its
    row: status failed and the reason).

    ``topic`` (on a Dask worker, a task of several points): each row but the last is
    logged to the scheduler under it as soon as it is finished (a Dask event, each
    acknowledged before the next point starts: a worker that dies just after a point
    would lose a row sent with its batched messages), and the rows logged there
    already, by an earlier run of the same task on a worker that died, are taken as they
    are instead of run again.  A task's last row, and a one-point task's, goes with its
    result (an event would save nothing); each event costs the scheduler a message
    (``benchmarks/sweep_scale.py``).
    """
    client = None
    earlier: dict[int, dict] = {}
    if topic and len(points) > 1 and _worker() is not None:
        from distributed import get_client

        with contextlib.suppress(Exception):  # the events unreadable: run every point
            client = get_client()
            earlier = logged_rows(client, topic)
    rows = []
    last = points[-1].index if points else None
    for point in points:
        if point.index in earlier:
            rows.append(earlier[point.index])
            continue
        row = base_row(point, options)
        cpu0 = time.thread_time()
        try:
            row.update(run_point(point, options))
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # noqa: BLE001 - a point's own error is its row
            row.update(_failed(_one_line(exc)))
        # the CPU time of the point (this thread's: what the load does not inflate), for
        # the batch size (_Batches.timed); not a column of the results
        row[CPU_KEY] = time.thread_time() - cpu0
        rows.append(row)
        if client is not None and point.index != last:
            with contextlib.suppress(Exception):  # a row not logged only runs again
                client.log_event(topic, pickle.dumps(row, protocol=pickle.HIGHEST_PROTOCOL))
    return rows


def _forget_topics(names: list[str], dask_scheduler=None) -> None:
    """On the scheduler: drop the events of finished tasks (their rows are stored)."""
    topics = getattr(getattr(dask_scheduler, "_broker", None), "_topics", None)
    if topics is None:
        return
    for name in names:
        topics.pop(name, None)


# ====================================================================== Dask

try:
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - distributed is a dependency
    _WorkerPlugin = object


class ModelWarmup(_WorkerPlugin):
    """Worker plugin: :func:`warm_up` once when a worker starts (and when it restarts),
    for each of the given (scenario text, label) structures.

    ``ignore_sigint`` (the sweep's own LocalCluster): the worker process ignores
    SIGINT, so that a Ctrl-C in the terminal, which reaches the whole process group,
    stops the sweep through its driver alone (one line, finished rows kept) instead
    of every worker dying with a traceback.
    """

    name = "posforce-model-warmup"

    def __init__(self, scenarios: list[tuple[str, str]], cases: tuple[str, ...],
                 ignore_sigint: bool = False):
        self.scenarios = list(scenarios)
        self.cases = tuple(cases)
        self.ignore_sigint = ignore_sigint

    def setup(self, worker) -> None:
        if self.ignore_sigint and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        # a point's Python code holds the GIL: switch more often, so that the worker's
        # event loop hands a finished result to the driver without waiting for the next
        sys.setswitchinterval(SWITCH_INTERVAL)
        for text, label in self.scenarios:
            with contextlib.suppress(Exception):  # a bad structure fails in its points
                warm_up(text, label, self.cases)


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def max_workers() -> int:
    """The most LocalCluster workers ``--workers`` may ask for: :data:`WORKERS_PER_CORE` a
    core."""
    return WORKERS_PER_CORE * default_workers()


def resolve_workers(workers: int | None, todo: int) -> int:
    """The LocalCluster's worker count: ``workers`` (at most :func:`max_workers`) or one a
    core, and never more than the points to run.

    Raises
    ------
    UsageError
        ``workers`` below 1 or above the cap.
    """
    cap = max_workers()
    if workers is not None and not 1 <= workers <= cap:
        raise UsageError(f"--workers {workers}: expected 1 to {cap} ({WORKERS_PER_CORE} a "
                         f"core, {default_workers()} cores)")
    return max(1, min(workers or default_workers(), max(todo, 1)))


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """One line on stderr: points done, rate, time left, failures, running (a terminal
    only, at most every :attr:`interval` s)."""

    interval = 0.2

    def __init__(self, name: str, total: int, stream=None, enabled: bool | None = None):
        self.name = name
        self.total = total
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.drawn = False
        self._t0 = time.monotonic()
        self._start_done: int | None = None
        self._last = 0.0

    def update(self, done: int, failed: int, running: int, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if self._start_done is None:
            self._start_done, self._t0 = done, now
        if not force and now - self._last < self.interval:
            return
        self._last = now
        ran = done - self._start_done
        rate = ran / (now - self._t0) if now > self._t0 and ran else 0.0
        left = (self.total - done) / rate if rate else math.inf
        width = 24
        filled = int(width * done / self.total) if self.total else width
        self.stream.write(f"\rsweep {self.name} [{'#' * filled}{'.' * (width - filled)}] "
                          f"{done}/{self.total} done, {rate:.1f}/s, {_duration(left)} left, "
                          f"{failed} failed, {running} running ")
        self.stream.flush()
        self.drawn = True

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False


@dataclass
class SweepOutcome:
    """What a sweep did: rows by status, how many points ran now, where the results are."""

    path: Path
    total: int
    ran: int
    skipped: int
    counts: dict = field(default_factory=dict)
    workers: int = 0
    #: from the start of the sweep (cluster included) to its end [s]
    wall_s: float = 0.0
    #: from the first task submitted to the last row written [s]
    compute_s: float = 0.0
    #: validating the sweep and making its points [s]
    prepare_s: float = 0.0
    #: the driver's CPU time from the first task submitted to the last row written [s]
    driver_cpu_s: float = 0.0
    #: the points per task (the last batch size used)
    batch_size: int = 0
    #: tasks submitted
    tasks: int = 0


def _failed(reason: str) -> dict:
    return {"status": "failed", "reason": reason.replace("\n", " ")[:300],
            "rhs_evaluations": 0, "wall_s": math.nan, "engine": "", "worker": "",
            "model_preloaded": False, "recording": ""}


def _one_line(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _quiet_logs() -> None:
    for name in ("distributed", "tornado", "asyncio", "bokeh"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def options_for(points: SweepPoints, unknowns, record_dir: str | None = None,
                run_id: str = "") -> PointOptions:
    """The task options of a sweep's points."""
    sweep = points.sweep
    return PointOptions(metrics=sweep.metrics, steady_window=sweep.steady_window,
                        unknowns=tuple(unknowns), record_dir=record_dir, base=points.base,
                        axis_kinds=axis_kinds(sweep), run_id=run_id)


def sweep_unknowns(points: SweepPoints) -> list[str]:
    """The unknowns of the sweep's first point (the columns of the a_hat metrics)."""
    from ..simulation.scenario import parse_scenario

    first = points[0]
    return list(parse_scenario(points.scenario_text(first), first.label,
                               check_constraint=False).unknowns)


def _check_writable(out: Path) -> None:
    """``out`` can be made and written, checked without leaving anything behind.

    Raises
    ------
    UsageError
        one line naming --out.
    """
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(f"--out {out}: {probe} is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: {probe} is not writable")
    try:  # access() trusts the mode bits; a read-only mount says no only when written
        fd, name = __import__("tempfile").mkstemp(prefix=".posforce-probe-", dir=probe)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write in {probe} "
                         f"({exc.strerror or type(exc).__name__})") from None


def prepare(sweep: Sweep, out: Path, resume: bool) -> tuple[SweepPoints, ResultStore, list]:
    """Validate the sweep (O(structures)) and open its results, creating nothing yet
    (:meth:`ResultStore.create` makes the dataset)."""
    points = sweep_points(sweep)
    unknowns = sweep_unknowns(points)
    schema = result_schema(sweep, unknowns)
    out = Path(out)
    _check_writable(out)
    store = ResultStore(out, schema, resume=resume, total=len(points),
                        point_id=lambda i: points[i].point_id)
    return points, store, unknowns


def create_output(out: Path, sweep: Sweep, store: ResultStore) -> None:
    """The output directory, its ``sweep.toml`` and the (empty or resumed) dataset."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "sweep.toml").write_text(sweep.text, encoding="utf-8")
        store.create()
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write ({exc.strerror or type(exc).__name__})"
                         ) from None


def _reconcile_recordings(runs: Path, store: ResultStore) -> None:
    """Keep in ``runs`` only the recordings of stored points (a pending one whose row is
    stored is renamed into place; any other is removed)."""
    if not runs.is_dir():
        return
    for path in runs.iterdir():
        name = path.name
        if name.startswith(".pending-"):
            final = name.split("-", 2)[2] if name.count("-") >= 2 else ""
            index = _recording_index(final)
            if index is not None and index in store and not (runs / final).exists():
                os.replace(path, runs / final)
            else:
                with contextlib.suppress(OSError):
                    path.unlink()
        else:
            index = _recording_index(name)
            if index is not None and index not in store:
                with contextlib.suppress(OSError):
                    path.unlink()


def _recording_index(name: str) -> int | None:
    if not (name.startswith("point-") and name.endswith(".rrd")):
        return None
    try:
        return int(name.split("-")[1])
    except (IndexError, ValueError):
        return None


@contextlib.contextmanager
def _workers_without_sigint() -> Iterator[None]:
    """While a LocalCluster starts and runs: its worker processes ignore SIGINT from their
    first instant (a Ctrl-C in the terminal reaches the whole process group), and a
    Ctrl-C meant for the driver while the cluster starts is held back and raised at the
    end of the block, once the cluster exists and can be closed: no child is left
    behind, none prints a traceback.

    The workers are spawned through a two-line shell script (``trap '' INT``, then
    ``exec`` Python): an ignored signal stays ignored across ``exec``, and the script
    ignores it before Python starts.  multiprocessing's executable is set to it for the
    block and restored after.
    """
    import multiprocessing.spawn as mp_spawn
    import tempfile

    held = None
    if threading.current_thread() is threading.main_thread() and (
            signal.getsignal(signal.SIGINT) is signal.default_int_handler):
        held = []
        signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    folder = tempfile.mkdtemp(prefix="posforce-sweep-")
    script = Path(folder) / "python"
    previous = mp_spawn.get_executable()
    try:
        python = _sh_quote(os.fsdecode(previous))
        script.write_text(f"#!/bin/sh\ntrap '' INT\nexec {python} \"$@\"\n")
        script.chmod(0o700)
        if os.access(script, os.X_OK) and Path("/bin/sh").exists():
            mp_spawn.set_executable(str(script))
        yield held
    finally:
        mp_spawn.set_executable(previous)
        with contextlib.suppress(OSError):
            script.unlink()
            os.rmdir(folder)
        if held is not None:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def _release(held: list | None) -> None:
    """The Ctrl-C held back while the cluster started, raised now."""
    if held is not None and held:
        held.clear()
        signal.signal(signal.SIGINT, signal.default_int_handler)
        raise KeyboardInterrupt
    if held is not None:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _sh_quote(text: str) -> str:
    return "'" + text.replace("'", "'\\''") + "'"


def _connect(scheduler: str | None, n_workers: int):
    """(client, cluster or None) for a scheduler address or a new LocalCluster."""
    import dask
    import distributed

    if scheduler:
        try:
            from distributed.comm import parse_address

            parse_address(scheduler, strict=True)
        except (ValueError, TypeError) as exc:
            raise UsageError(f"--scheduler {scheduler!r}: not a scheduler address such as "
                             f"tcp://HOST:8786 ({_one_line(exc)})") from None
        try:
            return distributed.Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as exc:
            raise SchedulerUnavailable(f"--scheduler {scheduler}: cannot connect "
                                       f"({_one_line(exc)})") from None
        except ValueError as exc:
            raise UsageError(f"--scheduler {scheduler!r}: {_one_line(exc)}") from None
    # quiet workers: the statistical profiler samples the running task's stack every
    # 10 ms (holding the GIL; ~20 % of a point here, and this cluster has no dashboard
    # to show it), and the system and memory monitors wake the worker's event loop every
    # 0.5 s and 0.1 s by default.  No dashboard: its HTTP server (which the scheduler
    # starts whatever `dashboard` says) listens on a free loopback port, not on 8787.
    cluster = None
    with dask.config.set({
            "distributed.worker.profile.enabled": False,
            "distributed.admin.system-monitor.interval": "5s",
            "distributed.worker.memory.monitor-interval": "1s"}):
        try:
            cluster = distributed.LocalCluster(
                n_workers=n_workers, threads_per_worker=1, processes=True,
                dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False},
                silence_logs=logging.CRITICAL)
            client = distributed.Client(cluster)
        except BaseException:
            if cluster is not None:
                with contextlib.suppress(Exception):
                    cluster.close(timeout=5)
            raise
    return client, cluster


class _Events:
    """The events of finished tasks (their rows logged by :func:`run_batch`), dropped from
    the scheduler in one call at each part file written, so that its memory holds the
    rows of the tasks in flight only.  If the scheduler refuses the call (it cannot
    unpickle posforce's function), the events are left there."""

    timeout = "5s"

    def __init__(self, client):
        self.client = client
        self.names: list[str] = []
        self.enabled = True

    def forget(self, *names: str) -> None:
        self.names.extend(names)

    def drop(self) -> None:
        if not self.names or not self.enabled:
            return
        names, self.names = self.names, []
        try:
            self.client.run_on_scheduler(_forget_topics, names,
                                         callback_timeout=self.timeout)
        except KeyboardInterrupt:
            raise
        except Exception:  # noqa: BLE001 - left on the scheduler: only its memory
            self.enabled = False


class _Batches:
    """The points still to run, handed out in batches (single points first, to time them,
    and single points again for the unfinished points of a batch that killed its
    workers: those one at a time, so that a point that kills its worker takes no other
    suspect with it).

    Without a given batch size, a task holds about :data:`BATCH_S` of the first points'
    median wall time, and at least enough points that :data:`TASK_DRIVER_CPU_S` is
    :data:`TASK_DRIVER_SHARE` of their median CPU time (at most
    :data:`MAX_AUTO_BATCH`)."""

    #: the first points timed (their median sets the size)
    timed_points = 64

    def __init__(self, todo: np.ndarray, batch_size: int, workers: int):
        self.todo = todo
        self.next = 0
        self.fixed = batch_size > 0
        self.size = batch_size if batch_size > 0 else 1
        self.probe = 0 if self.fixed else max(2, workers)  # single-point tasks to time
        self.retry: deque[int] = deque()
        #: a retried point is running (the next one waits for it)
        self.suspect: int | None = None
        self.walls: list[float] = []
        self.cpus: list[float] = []

    def __bool__(self) -> bool:
        return bool(self.retry and self.suspect is None) or self.next < len(self.todo)

    def take(self) -> list[int]:
        if self.retry and self.suspect is None:
            self.suspect = self.retry.popleft()
            return [self.suspect]
        n = 1 if self.probe > 0 else self.size
        self.probe -= 1
        out = self.todo[self.next:self.next + n].tolist()
        self.next += len(out)
        return out

    def finished(self, indices: list[int]) -> None:
        """A task of these points is over (a retried point's: the next may start)."""
        if indices == [self.suspect]:
            self.suspect = None

    def timed(self, rows: list[dict]) -> None:
        """Set the batch size from the first points' wall and CPU times (the class
        docstring)."""
        if self.fixed or len(self.walls) >= self.timed_points:
            return
        for r in rows:
            wall, cpu = r.get("wall_s", math.nan), r.get(CPU_KEY, math.nan)
            if np.isfinite(wall) and np.isfinite(cpu):
                self.walls.append(wall)
                self.cpus.append(cpu)
        if self.walls:
            self.size = batch_size_for(float(np.median(self.walls)),
                                       float(np.median(self.cpus)))


def batch_size_for(wall: float, cpu: float) -> int:
    """The points of a task whose points take ``wall`` and ``cpu`` seconds each
    (:class:`_Batches`)."""
    by_wall = BATCH_S / max(wall, 1e-6)
    by_cpu = TASK_DRIVER_CPU_S / (TASK_DRIVER_SHARE * max(cpu, 1e-6))
    return int(min(MAX_AUTO_BATCH, max(1, by_wall, math.ceil(by_cpu))))


def run_sweep(sweep: Sweep, out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, resume: bool = False, record: bool = False,
              progress: bool | None = None, batch_size: int | None = None,
              on_row: Callable[[dict], None] | None = None) -> SweepOutcome:
    """Run every point of the sweep not yet in ``out/results/`` on Dask.

    Parameters
    ----------
    scheduler : address of a running Dask scheduler; None: a LocalCluster of
        ``workers`` processes (default one per core, at most :func:`max_workers`).
    resume : keep the rows already there and run only the missing points.
    record : also write ``out/runs/point-NNNN-CASE.rrd`` for each stored point.
    batch_size : points a task (default: the sweep file's, else about a second of work).

    Raises
    ------
    ScenarioError, UsageError
        bad input (before anything runs or is created).
    SchedulerUnavailable
        the scheduler cannot be reached (nothing is created).
    SweepInterrupted
        on Ctrl-C, after the finished rows are written.
    """
    t_start = time.perf_counter()
    out = Path(out)
    points, store, unknowns = prepare(sweep, out, resume)
    mask = store.done
    todo = np.flatnonzero(~mask) if isinstance(mask, np.ndarray) else np.arange(len(points))
    n_workers = resolve_workers(workers, len(todo)) if not scheduler else 0
    prepare_s = time.perf_counter() - t_start
    outcome = SweepOutcome(path=store.path, total=len(points), ran=0,
                           skipped=len(points) - len(todo), prepare_s=prepare_s)
    if not len(todo):
        outcome.counts = store.counts()
        return outcome
    size = batch_size if batch_size is not None else sweep.batch_size
    bar = Progress(sweep.name, len(points), enabled=progress)

    cluster = client = None
    events = None
    inflight: dict = {}
    runs = out / "runs"
    created = False
    spawning = contextlib.ExitStack()
    try:
        _quiet_logs()
        import distributed

        # a Ctrl-C held back while a LocalCluster starts is raised once client and cluster
        # are assigned (and so closed below)
        held = None if scheduler else spawning.enter_context(_workers_without_sigint())
        try:
            client, cluster = _connect(scheduler, n_workers)
        except Exception:
            if held:  # a worker hit by the Ctrl-C in its first instant: the Ctrl-C it is
                raise KeyboardInterrupt from None
            raise
        _release(held)
        _quiet_logs()
        create_output(out, sweep, store)  # only once the cluster is there
        created = True
        record_dir = None
        if record:
            runs.mkdir(exist_ok=True)
            _reconcile_recordings(runs, store)
            record_dir = str(runs.resolve())
        options = options_for(points, unknowns, record_dir, store.run_id)
        structures = {}
        for i in todo[:: max(1, len(todo) // 64)].tolist():  # one warm-up per structure
            p = points[int(i)]
            structures.setdefault(points.structure_of(p)[1:], (points.scenario_text(p),
                                                               p.label))
        client.register_plugin(ModelWarmup(list(structures.values())[:8],
                                           tuple(sweep.cases), ignore_sigint=cluster is not None))
        outcome.workers = len(client.scheduler_info().get("workers", {}))
        limit = IN_FLIGHT_PER_WORKER * max(outcome.workers, n_workers, 1)
        batches = _Batches(todo, size, max(outcome.workers, 1))
        ac = distributed.as_completed()
        events = _Events(client)
        failed = store.counts().get("failed", 0)
        running_points = 0

        def submit() -> None:
            nonlocal running_points
            while batches and len(inflight) < limit:
                indices = batches.take()
                batch = [points[i] for i in indices]
                key = f"posforce-batch-{store.run_id}-{outcome.tasks}"
                fut = client.submit(run_batch, batch, options, key, pure=False, key=key)
                outcome.tasks += 1
                inflight[fut] = indices
                running_points += len(indices)
                ac.add(fut)

        def finalize(rows: list[dict]) -> None:  # the recordings of the rows about to be
            if record_dir is None:              # stored, renamed into place first
                return
            for row in rows:
                if row["recording"]:
                    final = Path(row["recording"])
                    pending = final.with_name(f".pending-{store.run_id}-{final.name}")
                    try:
                        os.replace(pending, final)
                    except OSError:
                        row["recording"] = ""

        def salvaged(key: str, indices: list[int]) -> tuple[list[dict], list[int]]:
            """A failed task's rows its workers logged before they died, and the rest."""
            try:
                logged = logged_rows(client, key)
            except Exception:  # noqa: BLE001 - the events unreadable: none salvaged
                logged = {}
            rows = [logged[i] for i in indices if i in logged]
            return rows, [i for i in indices if i not in logged]

        t_submit = time.perf_counter()
        cpu0 = time.process_time()
        submit()
        bar.update(len(store), failed, running_points, force=True)
        for fut in ac:
            indices = inflight.pop(fut)
            running_points -= len(indices)
            batches.finished(indices)
            try:
                rows = fut.result()
            except KeyboardInterrupt:
                raise
            except distributed.KilledWorker as exc:
                rows, rest = salvaged(fut.key, indices)
                if len(indices) > 1:  # its unfinished points one by one: only the culprit
                    batches.retry.extend(rest)  # fails
                else:
                    rows += [{**base_row(points[i], options),
                              **_failed(f"worker died running this point ({_one_line(exc)})")}
                             for i in rest]
            except Exception as exc:  # noqa: BLE001 - the task's own failure: its points fail
                rows, rest = salvaged(fut.key, indices)
                rows += [{**base_row(points[i], options),
                          **_failed(f"task failed: {_one_line(exc)}")} for i in rest]
            events.forget(fut.key)
            batches.timed(rows)
            submit()
            for row in rows:
                if store.add(row):
                    outcome.ran += 1
                    failed += row["status"] == "failed"
                    if on_row is not None:
                        on_row(row)
            if store.due():
                store.flush(finalize)
                events.drop()
            bar.update(len(store), failed, running_points)
        store.flush(finalize)
        events.drop()
        outcome.compute_s = time.perf_counter() - t_submit
        outcome.driver_cpu_s = time.process_time() - cpu0
        outcome.batch_size = batches.size
    except KeyboardInterrupt:
        bar.close()
        stored = len(store)
        if created:
            with contextlib.suppress(KeyboardInterrupt):
                store.flush(finalize if record else None)
                stored = len(store)
        outcome.counts = store.counts()
        where = store.path if created else out
        raise SweepInterrupted(
            f"interrupted: {stored} of {len(points)} points in {where} "
            "(--resume runs the rest)") from None
    finally:
        bar.close()
        for fut in inflight:
            fut.cancel()
        if events is not None and cluster is None:  # an external scheduler keeps them
            events.forget(*(fut.key for fut in inflight))
            events.drop()
        if client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=5)
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close(timeout=5)
        spawning.close()
        if record and created:  # the workers are gone: only stored points keep a recording
            with contextlib.suppress(Exception):
                _reconcile_recordings(runs, store)
    outcome.counts = store.counts()
    outcome.wall_s = time.perf_counter() - t_start
    return outcome


def run_serially(points: SweepPoints, options: PointOptions,
                 indices: Iterable[int] | None = None) -> list[dict]:
    """Every point (or those of ``indices``) in this process, one after the other (the
    serial reference): complete rows."""
    chosen = range(len(points)) if indices is None else indices
    return run_batch([points[int(i)] for i in chosen], options)


def dry_run(sweep: Sweep, workers: int | None = None, timed: int = 3) -> dict:
    """What a sweep would do, without running it or creating anything: its point count,
    its distinct structures, and the compute time estimated from ``timed`` points run
    here (after one warm-up run of each case)."""
    t0 = time.perf_counter()
    points = sweep_points(sweep)
    prepare_s = time.perf_counter() - t0
    unknowns = sweep_unknowns(points)
    options = options_for(points, unknowns)
    first = points[0]
    warm_up(points.scenario_text(first), first.label, sweep.cases)
    n = min(timed, len(points))
    step = max(1, len(points) // max(n, 1))
    chosen = list(range(0, len(points), step))[:n]
    t0 = time.perf_counter()
    rows = run_serially(points, options, chosen)
    per_point = (time.perf_counter() - t0) / max(len(rows), 1)
    n_workers = resolve_workers(workers, len(points))
    return {"points": len(points), "combinations": points.combinations, "draws": sweep.draws,
            "cases": list(sweep.cases), "structures": points.structures(),
            "prepare_s": prepare_s, "timed": len(rows), "per_point_s": per_point,
            "workers": n_workers, "compute_s": per_point * len(points),
            "estimate_s": per_point * len(points) / n_workers,
            "statuses": [r["status"] for r in rows]}


def metric_names(sweep: Sweep, unknowns) -> list[str]:
    """The metric columns of a sweep's results."""
    return [c for m in sweep.metrics for c in metric_columns(m, unknowns)]


__all__ = ["BATCH_S", "CPU_KEY", "IN_FLIGHT_PER_WORKER", "MAX_AUTO_BATCH", "ModelWarmup",
           "PointOptions", "Progress", "SchedulerUnavailable", "SweepInterrupted",
           "SweepOutcome", "TASK_DRIVER_CPU_S", "TASK_DRIVER_SHARE", "WORKERS_PER_CORE",
           "base_row", "batch_size_for", "create_output", "default_workers", "dry_run",
           "max_workers", "metric_names", "options_for", "prepare", "recording_name",
           "resolve_workers", "run_batch", "run_point", "run_serially", "run_sweep",
           "sweep_unknowns", "warm_up"]

"""Running a sweep's points as tasks on Dask (``dask.distributed``).

By default a :class:`distributed.LocalCluster` of worker processes, one per core
(one thread each), is started for the sweep and closed after it; with
``scheduler`` an existing cluster is used (its workers need posforce installed
and, with ``--record``, the output directory on a shared file system).  A worker
plugin (:class:`ModelWarmup`) warms each worker up once when it starts: it
simulates a few steps of every case, which loads the generated model (and builds
whatever the engine keeps per process), so that no task pays for it.  Each point
runs through the public :func:`posforce.simulate`, whatever engine is the default.

Failures: a point whose run fails or diverges is a row with that status and its
one-line reason.  A worker that dies while running a point makes Dask run the
point again on another worker (up to ``distributed.scheduler.allowed-failures``
times, then the point is a failed row "worker died ...").  Every row is written
as soon as the point finishes (:mod:`posforce.studies.results`); Ctrl-C stops the
sweep and keeps every finished row.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import socket
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import SweepInterrupted, UsageError
from .measures import metric_columns
from .results import ResultStore, axis_cell, result_schema
from .sweepfile import Point, Sweep, sweep_points

#: the length of the warm-up runs [s]
WARMUP_HORIZON = 0.05
#: the GIL switch interval of the workers [s] (Python's default: 0.005)
SWITCH_INTERVAL = 0.0005
#: what this process has done (a worker's bookkeeping)
_PROCESS: dict = {"warmups": 0}


# ====================================================================== one point

@dataclass(frozen=True)
class PointOptions:
    """What every task needs besides its point."""

    metrics: tuple[str, ...]
    steady_window: float
    unknowns: tuple[str, ...]
    record_dir: str | None = None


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


def run_point(point: Point, options: PointOptions) -> dict:
    """Simulate one point and measure it: the row's status, reason and metric columns.

    Raises
    ------
    KeyboardInterrupt
        when the run was interrupted (an interrupted point is not a result).
    """
    from ..simulation.runner import simulate
    from ..simulation.scenario import parse_scenario
    from .measures import measure

    t0 = time.perf_counter()
    scenario = parse_scenario(point.scenario_text, point.label, check_constraint=False)
    preloaded = _model_loaded(scenario)
    recorder = None
    recording = ""
    if options.record_dir:
        from ..recording.schema import static_metadata
        from ..recording.writer import open_recording

        path = Path(options.record_dir) / f"point-{point.index:04d}-{point.case}.rrd"
        recorder = open_recording(path, point.case, static_metadata(scenario, point.case),
                                  force=True, notify=lambda message: None)
        recording = str(recorder.path)
    run = simulate(scenario, point.case, recorder=recorder, progress=False)
    if run.status == "interrupted":
        raise KeyboardInterrupt
    row: dict = {"status": run.status, "reason": run.message.splitlines()[0]
                 if run.message else ""}
    if run.status == "completed":
        row.update(measure(run, scenario, options.metrics, options.steady_window))
    else:
        row["status"] = _classify(run.message)
    row["rhs_evaluations"] = int(run.extra.get("rhs_evaluations", 0))
    row["engine"] = str(run.summary.get("engine", run.extra.get("engine", "python")))
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["model_preloaded"] = bool(preloaded)
    row["recording"] = recording
    row["wall_s"] = time.perf_counter() - t0
    return row


# ====================================================================== Dask

try:
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - distributed is a dependency
    _WorkerPlugin = object


class ModelWarmup(_WorkerPlugin):
    """Worker plugin: :func:`warm_up` once when a worker starts (and when it restarts).

    ``ignore_sigint`` (the sweep's own LocalCluster): the worker process ignores
    SIGINT, so that a Ctrl-C in the terminal, which reaches the whole process group,
    stops the sweep through its driver alone (one line, finished rows kept) instead
    of every worker dying with a traceback.
    """

    name = "posforce-model-warmup"

    def __init__(self, scenario_text: str, label: str, cases: tuple[str, ...],
                 ignore_sigint: bool = False):
        self.scenario_text = scenario_text
        self.label = label
        self.cases = tuple(cases)
        self.ignore_sigint = ignore_sigint

    def setup(self, worker) -> None:
        if self.ignore_sigint and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        # a point's Python code holds the GIL: switch more often, so that the worker's
        # event loop hands a finished result to the driver without waiting for the next
        sys.setswitchinterval(SWITCH_INTERVAL)
        warm_up(self.scenario_text, self.label, self.cases)


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class Progress:
    """One line on stderr: points done, failed and running."""

    def __init__(self, name: str, total: int, stream=None, enabled: bool | None = None):
        self.name = name
        self.total = total
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.drawn = False

    def update(self, done: int, failed: int, running: int) -> None:
        if not self.enabled:
            return
        width = 30
        filled = int(width * done / self.total) if self.total else width
        self.stream.write(f"\rsweep {self.name} [{'#' * filled}{'.' * (width - filled)}] "
                          f"{done}/{self.total} done, {failed} failed, {running} running ")
        self.stream.flush()
        self.drawn = True

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()


@dataclass
class SweepOutcome:
    """What a sweep did: rows by status, how many points ran now, where the file is."""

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


def _base_row(point: Point, sweep: Sweep, schema, run_id: str) -> dict:
    row = {"point": point.index, "point_id": point.point_id, "case": point.case,
           "draw": point.draw, "seed": point.seed, "sweep_run": run_id,
           "plant_mismatch": point.plant_mismatch}
    for axis in sweep.axes:
        row[axis.key] = axis_cell(point.values[axis.key], schema.field(axis.key).type)
    return row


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


def _running(client) -> int:
    try:
        return sum(len(v) for v in client.processing().values())
    except Exception:  # noqa: BLE001 - a progress detail, never worth failing for
        return 0


def prepare(sweep: Sweep, out: Path, resume: bool) -> tuple[list[Point], ResultStore, list]:
    """Validate every point, then open the results (nothing is created on bad input)."""
    points = sweep_points(sweep)
    from ..simulation.scenario import parse_scenario

    unknowns = parse_scenario(points[0].scenario_text, points[0].label,
                              check_constraint=False).unknowns
    schema = result_schema(sweep, points, unknowns)
    results = Path(out) / "results.parquet"
    if results.exists() and not resume:
        raise UsageError(f"{results} exists: --resume runs the points it lacks, "
                         "or choose another --out")
    try:
        Path(out).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create the directory "
                         f"({exc.strerror or type(exc).__name__})") from None
    store = ResultStore(Path(out), schema, resume=resume,
                        point_ids={p.point_id for p in points})
    (Path(out) / "sweep.toml").write_text(sweep.text, encoding="utf-8")
    store.write()  # the file exists (and is readable) from the start, empty or resumed
    return points, store, list(unknowns)


def run_sweep(sweep: Sweep, out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, resume: bool = False, record: bool = False,
              progress: bool | None = None,
              on_row: Callable[[dict], None] | None = None) -> SweepOutcome:
    """Run every point of the sweep not yet in ``out/results.parquet`` on Dask.

    Parameters
    ----------
    scheduler : address of a running Dask scheduler; None: a LocalCluster of
        ``workers`` processes (default one per core).
    resume : keep the rows already in the file and run only the missing points.
    record : also write ``out/runs/point-NNNN-CASE.rrd`` for each point.

    Raises
    ------
    ScenarioError
        a bad sweep file (before anything runs or is created).
    SweepInterrupted
        on Ctrl-C, after the finished rows are written.
    """
    out = Path(out)
    points, store, unknowns = prepare(sweep, out, resume)
    todo = [p for p in points if p.point_id not in store]
    run_id = uuid.uuid4().hex[:12]
    record_dir = None
    if record:
        record_dir = str((out / "runs").resolve())
        Path(record_dir).mkdir(exist_ok=True)
    options = PointOptions(metrics=sweep.metrics, steady_window=sweep.steady_window,
                           unknowns=tuple(unknowns), record_dir=record_dir)
    outcome = SweepOutcome(path=store.path, total=len(points), ran=0,
                           skipped=len(points) - len(todo))
    bar = Progress(sweep.name, len(points), enabled=progress)
    t_start = time.perf_counter()
    if not todo:
        outcome.counts = store.counts()
        return outcome

    import dask
    import distributed

    _quiet_logs()
    cluster = client = None
    futures: dict = {}
    failed = sum(1 for r in store.rows if r["status"] == "failed")
    try:
        if scheduler:
            try:
                client = distributed.Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"--scheduler {scheduler}: cannot connect "
                                 f"({_one_line(exc)})") from None
        else:
            n = workers or default_workers()
            # quiet workers: the statistical profiler samples the running task's stack
            # every 10 ms (holding the GIL; ~20 % of a point here, and this cluster has
            # no dashboard to show it), and the system and memory monitors wake the
            # worker's event loop every 0.5 s and 0.1 s by default
            with dask.config.set({"distributed.worker.profile.enabled": False,
                                  "distributed.admin.system-monitor.interval": "5s",
                                  "distributed.worker.memory.monitor-interval": "1s"}):
                cluster = distributed.LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                    silence_logs=logging.CRITICAL)
            client = distributed.Client(cluster)
        client.register_plugin(ModelWarmup(todo[0].scenario_text, todo[0].label,
                                           tuple(sorted({p.case for p in todo})),
                                           ignore_sigint=cluster is not None))
        outcome.workers = len(client.scheduler_info().get("workers", {}))
        t_submit = time.perf_counter()
        for p in todo:
            fut = client.submit(run_point, p, options, key=f"posforce-point-{p.point_id}",
                                pure=False)
            futures[fut] = p
        bar.update(len(store), failed, _running(client))
        for fut in distributed.as_completed(list(futures)):
            p = futures.pop(fut)
            row = _base_row(p, sweep, store.schema, run_id)
            try:
                row.update(fut.result())
            except KeyboardInterrupt:
                raise
            except distributed.KilledWorker as exc:
                row.update(_failed(f"worker died running this point ({_one_line(exc)})"))
            except Exception as exc:  # noqa: BLE001 - a point's own error is its row
                row.update(_failed(_one_line(exc)))
            if store.add(row):
                outcome.ran += 1
                failed += row["status"] == "failed"
                if on_row is not None:
                    on_row(row)
            bar.update(len(store), failed, _running(client))
        outcome.compute_s = time.perf_counter() - t_submit
    except KeyboardInterrupt:
        bar.close()
        outcome.counts = store.counts()
        raise SweepInterrupted(
            f"interrupted: {len(store)} of {len(points)} points in {store.path} "
            "(--resume runs the rest)") from None
    finally:
        bar.close()
        for fut in futures:
            fut.cancel()
        if client is not None:
            try:
                client.close(timeout=5)
            except Exception:  # noqa: BLE001 - closing after an interruption is best effort
                pass
        if cluster is not None:
            try:
                cluster.close(timeout=5)
            except Exception:  # noqa: BLE001
                pass
    outcome.counts = store.counts()
    outcome.wall_s = time.perf_counter() - t_start
    return outcome


def run_serially(points: list[Point], options: PointOptions) -> list[dict]:
    """Every point in this process, one after the other (the serial reference)."""
    return [run_point(p, options) for p in points]


def options_for(sweep: Sweep, unknowns) -> PointOptions:
    """The task options of a sweep (no recording)."""
    return PointOptions(metrics=sweep.metrics, steady_window=sweep.steady_window,
                        unknowns=tuple(unknowns))


def metric_names(sweep: Sweep, unknowns) -> list[str]:
    """The metric columns of a sweep's results."""
    return [c for m in sweep.metrics for c in metric_columns(m, unknowns)]


__all__ = ["ModelWarmup", "PointOptions", "Progress", "SweepInterrupted", "SweepOutcome",
           "default_workers", "metric_names", "options_for", "prepare", "run_point",
           "run_serially", "run_sweep", "warm_up"]

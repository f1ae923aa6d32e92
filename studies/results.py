"""The results of a sweep: one row per point in the Parquet dataset ``DIR/results/``.

The dataset is a directory of part files, each written whole under a temporary name
(``.part-*.tmp``, which readers skip) and renamed when complete: a part is appended,
never rewritten.  A part holds the rows that finished since the last one (written
about every second, :data:`FLUSH_S`, and at the end or a Ctrl-C), so at any instant
``pandas.read_parquet(DIR / "results")``, ``pyarrow.parquet.read_table`` or
``dask.dataframe.read_parquet`` read one complete table of every point stored so far.
A point is stored once: a second row with the same ``point`` is refused, and
``--resume`` reads the dataset's ``point`` and ``point_id`` columns and runs only the
points not in it.  A driver killed outright loses the rows of its last second that
were not yet in a part: those points are simply not stored, and ``--resume`` runs them.

Columns: ``point`` (index in the sweep), ``point_id``, ``case``, ``draw``,
``seed``, one column per axis (its key, e.g. ``gains.Kf``; float for numeric
axes, else the value as JSON), ``plant_mismatch`` (sqrt(sum((plant_k / params_k -
1)^2)) over the ``[plant]`` keys, 0 without mismatch), ``status`` (completed, failed, diverged),
``reason`` (one line; empty when completed), the metric columns
(:mod:`posforce.studies.measures`), ``engine``, ``worker``, ``model_preloaded``
(the worker had the model loaded before the point started), ``recording`` and
``sweep_run`` (the id of the ``posforce sweep`` invocation that ran it).
"""

from __future__ import annotations

import json
import math
import os
import time
import uuid
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import UsageError
from ..interrupts import sigint_deferred
from .measures import metric_columns
from .sweepfile import Sweep

#: the dataset's directory in a sweep's output directory
RESULTS = "results"
#: the single results file of posforce before the dataset (read by sweep-report)
LEGACY_RESULTS = "results.parquet"
STATUSES = ("completed", "failed", "diverged")
#: a part file is written when its oldest row has waited this long [s] ...
FLUSH_S = 1.0
#: ... or when it has this many rows
PART_ROWS = 20_000


def numeric_axis(values) -> bool:
    """True when every value of an axis is a number (stored as float)."""
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def axis_kinds(sweep: Sweep) -> dict[str, str]:
    """Each axis's column kind: "float" (random and numeric grid axes) or "json"."""
    return {a.key: "float" if a.random or numeric_axis(a.values) else "json"
            for a in sweep.axes}


def result_schema(sweep: Sweep, unknowns) -> pa.Schema:
    """The columns of a sweep's results (see the module docstring)."""
    fields = [pa.field("point", pa.int64()), pa.field("point_id", pa.string()),
              pa.field("case", pa.string()), pa.field("draw", pa.int64()),
              pa.field("seed", pa.int64())]
    for key, kind in axis_kinds(sweep).items():
        fields.append(pa.field(key, pa.float64() if kind == "float" else pa.string()))
    fields += [pa.field("plant_mismatch", pa.float64()),
               pa.field("status", pa.string()), pa.field("reason", pa.string())]
    metrics = [m for m in sweep.metrics if m not in ("rhs_evaluations", "wall_s")]
    for metric in metrics:
        for column in metric_columns(metric, unknowns):
            fields.append(pa.field(column, pa.float64()))
    fields += [pa.field("rhs_evaluations", pa.int64()), pa.field("wall_s", pa.float64()),
               pa.field("engine", pa.string()), pa.field("worker", pa.string()),
               pa.field("model_preloaded", pa.bool_()), pa.field("recording", pa.string()),
               pa.field("sweep_run", pa.string())]
    return pa.schema(fields)


def axis_cell(value, kind: str):
    """An axis value as stored in its column (kind from :func:`axis_kinds`)."""
    return float(value) if kind == "float" else json.dumps(value)


def _parts(path: Path) -> list[Path]:
    return sorted(p for p in path.glob("part-*.parquet") if p.is_file())


class ResultStore:
    """The rows of a sweep's results dataset; finished rows are appended as part files.

    Parameters
    ----------
    directory : the sweep's output directory (the dataset is ``directory/results``).
    schema : :func:`result_schema`.
    resume : read the rows already there (else the dataset must not exist).
    point_id : point index -> its ``point_id`` (checks that a resumed dataset holds
        this sweep's points), or None.
    total : the number of points of the sweep (the done mask's size), or None.

    Nothing is created until :meth:`create`.
    """

    def __init__(self, directory: Path, schema: pa.Schema, *, resume: bool = False,
                 point_id=None, total: int | None = None):
        self.path = Path(directory) / RESULTS
        self.schema = schema
        self.run_id = uuid.uuid4().hex[:12]
        self._seq = 0
        self._buffer: list[dict] = []
        self._oldest = 0.0
        self._done: set[int] | np.ndarray = set() if total is None else np.zeros(total, bool)
        self._count = 0
        self._counts = dict.fromkeys(STATUSES, 0)
        legacy = Path(directory) / LEGACY_RESULTS
        if legacy.exists() and not self.path.exists():
            raise UsageError(f"{legacy}: results of an older posforce (one file, not the "
                             f"dataset {self.path}/): choose another --out")
        if self.path.exists():
            if not resume:
                raise UsageError(f"{self.path} exists: --resume runs the points it lacks, "
                                 "or choose another --out")
            self._read(point_id)

    def _read(self, point_id) -> None:
        parts = _parts(self.path)
        for part in parts:
            try:
                names = pq.read_schema(part).names
            except (OSError, pa.ArrowInvalid) as exc:
                raise UsageError(f"{part}: cannot read ({_first(exc)})") from None
            if names != self.schema.names:
                raise UsageError(f"{self.path}: its columns differ from this sweep's "
                                 "(another sweep's results?)")
        if not parts:
            return
        table = read_results(self.path.parent, columns=["point", "point_id", "status"])
        for point, pid, status in zip(*(table.column(c).to_pylist()
                                        for c in ("point", "point_id", "status")),
                                      strict=True):
            if point_id is not None:
                if not 0 <= point < len(self._done) or point_id(point) != pid:
                    raise UsageError(f"{self.path}: holds point {pid} that is not in this "
                                     "sweep (another sweep's results?)")
            if not self._mark(point):
                raise UsageError(f"{self.path}: holds point {point} twice")
            self._counts[status] = self._counts.get(status, 0) + 1

    def _mark(self, point: int) -> bool:
        if isinstance(self._done, set):
            if point in self._done:
                return False
            self._done.add(point)
        else:
            if self._done[point]:
                return False
            self._done[point] = True
        self._count += 1
        return True

    def create(self) -> None:
        """The dataset's directory, with an empty part if it has none (so that it reads as
        a table with this sweep's columns from the start)."""
        self.path.mkdir(parents=True, exist_ok=True)
        if not _parts(self.path):
            self._write([])

    def __contains__(self, point: int) -> bool:
        if isinstance(self._done, set):
            return point in self._done
        return bool(self._done[point])

    def __len__(self) -> int:
        return self._count

    @property
    def done(self) -> np.ndarray | set:
        """The stored points (a mask over the points when ``total`` was given)."""
        return self._done

    def add(self, row: dict) -> bool:
        """Add one finished point (written with the next part); False if it is stored
        already."""
        row = {name: row.get(name) for name in self.schema.names}
        for name in self.schema.names:
            if row[name] is None and pa.types.is_floating(self.schema.field(name).type):
                row[name] = math.nan
        if not self._mark(int(row["point"])):
            return False
        if not self._buffer:
            self._oldest = time.monotonic()
        self._buffer.append(row)
        self._counts[row["status"]] = self._counts.get(row["status"], 0) + 1
        return True

    @property
    def pending(self) -> list[dict]:
        """The rows added but not yet in a part file."""
        return self._buffer

    def due(self) -> bool:
        """Whether the rows waiting should be written now (:data:`FLUSH_S`, :data:`PART_ROWS`)."""
        return bool(self._buffer) and (len(self._buffer) >= PART_ROWS
                                       or time.monotonic() - self._oldest >= FLUSH_S)

    def flush(self, before=None) -> int:
        """Write the waiting rows as one part file (atomically, Ctrl-C held back until it is
        renamed into place); ``before(rows)`` runs first, in the same deferral.  The number
        of rows written."""
        if not self._buffer:
            return 0
        with sigint_deferred():
            rows = self._buffer
            if before is not None:
                before(rows)
            self._write(rows)
            self._buffer = []
        return len(rows)

    def _write(self, rows: list[dict]) -> None:
        table = pa.Table.from_pylist(sorted(rows, key=lambda r: r["point"]), schema=self.schema)
        name = f"part-{self.run_id}-{self._seq:06d}.parquet"
        self._seq += 1
        tmp = self.path / f".{name}.{os.getpid()}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.path / name)

    def counts(self) -> dict[str, int]:
        """Rows by status (stored or waiting for their part)."""
        return dict(self._counts)


def _first(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def results_path(directory: str | Path) -> Path:
    """Where a sweep directory's results are: the dataset, or an older single file."""
    directory = Path(directory)
    if (directory / RESULTS).is_dir() or not (directory / LEGACY_RESULTS).exists():
        return directory / RESULTS
    return directory / LEGACY_RESULTS


def read_results(path: str | Path, columns: list[str] | None = None) -> pa.Table:
    """The results table of a sweep directory (its dataset, or an older single file), or
    of a dataset directory or a file.

    Raises
    ------
    UsageError
        when there are no readable results.
    """
    path = Path(path)
    if path.is_dir() and path.name != RESULTS and not list(path.glob("part-*.parquet")):
        path = results_path(path)
    try:
        if path.is_dir():
            return pq.ParquetDataset(path).read(columns=columns)
        return pq.read_table(path, columns=columns)
    except (OSError, pa.ArrowInvalid) as exc:
        raise UsageError(f"{path}: cannot read the sweep's results ({_first(exc)})") from None


__all__ = ["FLUSH_S", "LEGACY_RESULTS", "PART_ROWS", "RESULTS", "STATUSES", "ResultStore",
           "axis_cell", "axis_kinds", "numeric_axis", "read_results", "result_schema",
           "results_path"]

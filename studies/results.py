"""The results of a sweep: one row per point in ``DIR/results.parquet``, written as points finish.

Parquet files cannot be appended to, so the file is rewritten whole (to a
temporary file, then renamed over the old one) after every finished point: at any
instant ``results.parquet`` is a complete, readable file of every point finished
so far, whatever stops the driver (Ctrl-C, a crash, a kill).  A point is added
once: a second row with the same ``point_id`` is refused, and ``--resume`` runs
only the points whose ``point_id`` is not in the file.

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
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import UsageError
from ..interrupts import sigint_deferred
from .measures import metric_columns
from .sweepfile import Point, Sweep

RESULTS = "results.parquet"
STATUSES = ("completed", "failed", "diverged")


def numeric_axis(values) -> bool:
    """True when every value of an axis is a number (stored as float)."""
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def result_schema(sweep: Sweep, points: list[Point], unknowns) -> pa.Schema:
    """The columns of a sweep's results (see the module docstring)."""
    fields = [pa.field("point", pa.int64()), pa.field("point_id", pa.string()),
              pa.field("case", pa.string()), pa.field("draw", pa.int64()),
              pa.field("seed", pa.int64())]
    for axis in sweep.axes:
        values = [p.values[axis.key] for p in points]
        kind = pa.float64() if axis.random or numeric_axis(values) else pa.string()
        fields.append(pa.field(axis.key, kind))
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


def axis_cell(value, kind: pa.DataType):
    """An axis value as stored in its column."""
    if pa.types.is_floating(kind):
        return float(value)
    return json.dumps(value)


class ResultStore:
    """The rows of a sweep's results file, rewritten atomically as rows are added.

    Parameters
    ----------
    directory : the sweep's output directory.
    schema : :func:`result_schema`.
    resume : read the rows already in the file (else the file must not exist).
    point_ids : the sweep's points; a file holding other points is refused.
    """

    def __init__(self, directory: Path, schema: pa.Schema, *, resume: bool = False,
                 point_ids: set[str] | None = None):
        self.path = Path(directory) / RESULTS
        self.schema = schema
        self.rows: list[dict] = []
        self._ids: set[str] = set()
        if self.path.exists():
            if not resume:
                raise UsageError(f"{self.path} exists: --resume runs the points it lacks, "
                                 "or choose another --out")
            rows = read_results(self.path).to_pylist()
            columns = set(schema.names)
            for row in rows:
                if point_ids is not None and row.get("point_id") not in point_ids:
                    raise UsageError(f"{self.path}: holds point {row.get('point_id')} that is "
                                     "not in this sweep (another sweep's results?)")
                if set(row) != columns:
                    raise UsageError(f"{self.path}: its columns differ from this sweep's "
                                     "(another sweep's results?)")
                self._add(row)

    def __contains__(self, point_id: str) -> bool:
        return point_id in self._ids

    def __len__(self) -> int:
        return len(self.rows)

    def _add(self, row: dict) -> bool:
        if row["point_id"] in self._ids:
            return False
        self._ids.add(row["point_id"])
        self.rows.append(row)
        return True

    def add(self, row: dict) -> bool:
        """Add one finished point and rewrite the file; False (nothing written) if it is
        already there."""
        row = {name: row.get(name) for name in self.schema.names}
        for name in self.schema.names:
            kind = self.schema.field(name).type
            if row[name] is None and pa.types.is_floating(kind):
                row[name] = math.nan
        # the row in memory and the row on disk are one step: a Ctrl-C during the
        # write is raised after it, so the count reported never exceeds the file's
        with sigint_deferred():
            if not self._add(row):
                return False
            self.write()
        return True

    def write(self) -> None:
        """The whole file, atomically (a temporary file renamed over the old one)."""
        table = pa.Table.from_pylist(sorted(self.rows, key=lambda r: r["point"]),
                                     schema=self.schema)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.path)

    def counts(self) -> dict[str, int]:
        """Rows by status."""
        out = dict.fromkeys(STATUSES, 0)
        for row in self.rows:
            out[row["status"]] = out.get(row["status"], 0) + 1
        return out


def read_results(path: str | Path) -> pa.Table:
    """The results table of a sweep directory or file.

    Raises
    ------
    UsageError
        when there is no readable results file.
    """
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise UsageError(f"{path}: cannot read the sweep's results "
                         f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                         ) from None


__all__ = ["RESULTS", "STATUSES", "ResultStore", "axis_cell", "numeric_axis", "read_results",
           "result_schema"]

"""The results file of a sweep: what the driver counts is what the file holds."""

from __future__ import annotations

import os
import signal

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from posforce.studies import results

SCHEMA = pa.schema([("point", pa.int64()), ("point_id", pa.string()),
                    ("status", pa.string()), ("final_abs_e1", pa.float64())])


def _row(i: int) -> dict:
    return {"point": i, "point_id": f"p{i}", "status": "completed", "final_abs_e1": 0.1 * i}


def test_a_ctrl_c_during_the_write_of_a_row_leaves_the_row_in_the_file(tmp_path, monkeypatch):
    store = results.ResultStore(tmp_path, SCHEMA)
    store.add(_row(0))
    real = results.pq.write_table

    def interrupted_write(table, where, **kw):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C arrives while the file is written
        real(table, where, **kw)

    monkeypatch.setattr(results.pq, "write_table", interrupted_write)
    with pytest.raises(KeyboardInterrupt):
        store.add(_row(1))
    monkeypatch.undo()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    on_disk = pq.read_table(store.path).to_pylist()
    assert len(on_disk) == len(store) == 2
    assert [r["point_id"] for r in on_disk] == ["p0", "p1"]


def test_a_point_is_added_once_and_missing_floats_are_nan(tmp_path):
    store = results.ResultStore(tmp_path, SCHEMA)
    assert store.add({"point": 0, "point_id": "p0", "status": "failed"})
    assert not store.add(_row(0))
    (row,) = pq.read_table(store.path).to_pylist()
    assert row["status"] == "failed" and row["final_abs_e1"] != row["final_abs_e1"]


def test_an_existing_file_is_refused_without_resume_and_read_with_it(tmp_path):
    results.ResultStore(tmp_path, SCHEMA).add(_row(3))
    with pytest.raises(results.UsageError, match="exists"):
        results.ResultStore(tmp_path, SCHEMA)
    again = results.ResultStore(tmp_path, SCHEMA, resume=True, point_ids={"p3"})
    assert "p3" in again and len(again) == 1

"""The results dataset of a sweep: part files appended atomically, every point once."""

from __future__ import annotations

import os
import signal

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from posforce.studies import results
from tests.processes import python_sigint

SCHEMA = pa.schema([("point", pa.int64()), ("point_id", pa.string()),
                    ("status", pa.string()), ("final_abs_e1", pa.float64())])


def _row(i: int) -> dict:
    return {"point": i, "point_id": f"p{i}", "status": "completed", "final_abs_e1": 0.1 * i}


def _store(tmp_path, **kw) -> results.ResultStore:
    store = results.ResultStore(tmp_path, SCHEMA, **kw)
    store.create()
    return store


def _write_interrupted_by_ctrl_c(monkeypatch) -> None:
    """``pq.write_table`` as the store calls it, with a Ctrl-C sent to this process first
    (it arrives while the part is being written)."""
    real = results.pq.write_table

    def interrupted_write(table, where, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        real(table, where, **kw)

    monkeypatch.setattr(results.pq, "write_table", interrupted_write)


def test_a_ctrl_c_during_the_write_of_a_part_leaves_the_part_whole(tmp_path, monkeypatch):
    store = _store(tmp_path)
    store.add(_row(0))
    store.flush()
    store.add(_row(1))
    # Python's own SIGINT handler: pytest started in the background by a shell without job
    # control (`cmd &` in a script) inherits SIGINT ignored, and then this test's Ctrl-C
    # never arrived (the suite's "no KeyboardInterrupt" in 3 of 4 full runs)
    with python_sigint():
        _write_interrupted_by_ctrl_c(monkeypatch)
        with pytest.raises(KeyboardInterrupt):
            store.flush()
        monkeypatch.undo()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    on_disk = pq.read_table(store.path).to_pylist()
    assert len(on_disk) == len(store) == 2 and not store.pending
    assert [r["point_id"] for r in on_disk] == ["p0", "p1"]
    assert not [p for p in store.path.iterdir() if p.name.startswith(".")]  # no temporary


def test_a_process_that_ignores_sigint_writes_its_part_and_keeps_ignoring_it(tmp_path,
                                                                            monkeypatch):
    # a sweep started in the background with SIGINT ignored: the store holds nothing back
    # (someone else's disposition is left alone), the Ctrl-C is ignored, the part written
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        store = _store(tmp_path)
        store.add(_row(0))
        _write_interrupted_by_ctrl_c(monkeypatch)
        assert store.flush() == 1
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)
    assert [r["point_id"] for r in pq.read_table(store.path).to_pylist()] == ["p0"]


def test_parts_are_appended_never_rewritten_and_read_as_one_table(tmp_path):
    import dask.dataframe as dd
    import pandas as pd

    store = _store(tmp_path)
    assert pq.read_table(store.path).num_rows == 0  # readable, with its columns, at once
    assert pq.read_table(store.path).schema.names == SCHEMA.names
    for i in range(3):
        store.add(_row(i))
    store.flush()
    first = sorted(store.path.glob("part-*.parquet"))
    stamp = [p.stat().st_mtime_ns for p in first]
    for i in range(3, 5):
        store.add(_row(i))
    store.flush()
    assert [p.stat().st_mtime_ns for p in first] == stamp  # the old parts are untouched
    assert len(list(store.path.glob("part-*.parquet"))) == len(first) + 1
    for table in (pq.read_table(store.path).to_pandas(), pd.read_parquet(store.path),
                  dd.read_parquet(str(store.path)).compute()):
        assert sorted(table["point"]) == [0, 1, 2, 3, 4]


def test_a_point_is_added_once_and_missing_floats_are_nan(tmp_path):
    store = _store(tmp_path)
    assert store.add({"point": 0, "point_id": "p0", "status": "failed"})
    assert not store.add(_row(0))
    store.flush()
    (row,) = pq.read_table(store.path).to_pylist()
    assert row["status"] == "failed" and row["final_abs_e1"] != row["final_abs_e1"]


def test_an_existing_dataset_is_refused_without_resume_and_read_with_it(tmp_path):
    store = _store(tmp_path)
    store.add(_row(3))
    store.flush()
    with pytest.raises(results.UsageError, match="exists"):
        results.ResultStore(tmp_path, SCHEMA)
    again = results.ResultStore(tmp_path, SCHEMA, resume=True, total=5,
                                point_id=lambda i: f"p{i}")
    assert 3 in again and len(again) == 1 and list(again.done) == [0, 0, 0, 1, 0]
    with pytest.raises(results.UsageError, match="not in this sweep"):
        results.ResultStore(tmp_path, SCHEMA, resume=True, total=5, point_id=lambda i: "x")


def test_a_results_file_of_an_older_posforce_is_read_but_not_resumed(tmp_path):
    pq.write_table(pa.Table.from_pylist([_row(0)], schema=SCHEMA),
                   tmp_path / results.LEGACY_RESULTS)
    assert results.read_results(tmp_path).num_rows == 1
    with pytest.raises(results.UsageError, match="older posforce"):
        results.ResultStore(tmp_path, SCHEMA, resume=True)

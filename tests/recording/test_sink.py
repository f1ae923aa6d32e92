"""The recording process of ``posforce simulate`` (posforce.recording.sink)."""

from __future__ import annotations

import io
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from posforce.recording.reader import read_recording
from posforce.recording.sink import _HEADER, RecordingProcess, serve
from posforce.recording.writer import open_recording
from tests.doubles import synthetic_run
from tests.processes import recording_command, wait_until_ended

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"


def _frames(*messages) -> bytes:
    out = b""
    for m in messages:
        data = pickle.dumps(m)
        out += _HEADER.pack(len(data)) + data
    return out


def test_the_recording_process_writes_the_file_the_in_process_recorder_writes(tmp_path):
    segs, static = synthetic_run(600, 3, t_end=6.0, adaptive=True)
    here = open_recording(tmp_path / "here.rrd", "adaptive", static, notify=lambda m: None)
    sink = RecordingProcess(notify=lambda m: None)
    there = sink.open(tmp_path / "there.rrd", "adaptive", static)
    for t, sig in segs:
        here.log_segment(t, sig)
        there.log_segment(t, sig)
    extra = {"status": "completed", "rhs_evaluations": 77}
    here.finish(extra)
    there.finish(extra)
    assert there.kept and there.segments == 3 and there.samples == 600
    assert sink.end() is None
    t1, s1, m1 = read_recording(tmp_path / "here.rrd")
    t2, s2, m2 = read_recording(tmp_path / "there.rrd")
    np.testing.assert_array_equal(t1, t2)
    assert s1.keys() == s2.keys()
    for name in s1:
        np.testing.assert_array_equal(s1[name], s2[name], err_msg=name)
    assert m2["extra"] == m1["extra"] and m2["extra"]["rhs_evaluations"] == 77


def test_a_recording_process_that_holds_no_sample_is_ended_and_leaves_no_file(tmp_path):
    _, static = synthetic_run(10, 1, t_end=1.0)
    sink = RecordingProcess()
    sink.open(tmp_path / "run.rrd", "nonadaptive", static).close()
    t0 = time.monotonic()
    assert sink.end() is None
    assert sink.proc.returncode is not None and time.monotonic() - t0 < 30
    assert not (tmp_path / "run.rrd").exists()


def test_a_killed_recording_process_is_reported_once_and_by_end(tmp_path):
    segs, static = synthetic_run(300, 3, t_end=3.0)
    said: list[str] = []
    sink = RecordingProcess(notify=said.append)
    rec = sink.open(tmp_path / "run.rrd", "nonadaptive", static)
    rec.log_segment(*segs[0])
    sink.proc.kill()
    sink.proc.wait()
    for t, sig in segs[1:]:
        rec.log_segment(t, sig)  # the run goes on: only the recording is lost
    rec.finish({})
    assert len(said) == 1 and "the recording process ended early" in said[0], said
    assert not rec.kept
    error = sink.end()
    assert error is not None and error.startswith("the recording process ended early")


def test_a_frame_cut_short_by_a_dying_parent_is_dropped_and_the_rest_kept(tmp_path):
    segs, static = synthetic_run(300, 3, t_end=3.0)
    path = str(tmp_path / "run.rrd")
    whole = _frames(("open", 0, path, "nonadaptive", static, {"force": True}),
                    ("segment", 0, *segs[0]), ("segment", 0, *segs[1]))
    cut = _frames(("segment", 0, *segs[2]))[:-100]
    out = io.StringIO()
    assert serve(io.BytesIO(whole + cut), out) == 0
    assert json.loads(out.getvalue()) == {"error": None, "kept": {path: True}}
    t, signals, meta = read_recording(path)
    # times are stored as integer nanoseconds
    np.testing.assert_allclose(t, np.concatenate([segs[0][0], segs[1][0]]), rtol=0, atol=1e-9)
    assert "extra" not in meta or not meta["extra"]  # closed, not finished


def test_the_first_error_of_the_recording_process_is_its_status(tmp_path):
    segs, static = synthetic_run(300, 3, t_end=3.0)
    path = str(tmp_path / "run.rrd")
    bad = dict(segs[1][1], e=segs[1][1]["e"][:-1])  # one row short
    out = io.StringIO()
    frames = _frames(("open", 0, path, "nonadaptive", static, {"force": True}),
                     ("segment", 0, *segs[0]), ("segment", 0, segs[1][0], bad))
    assert serve(io.BytesIO(frames), out) == 1
    status = json.loads(out.getvalue())
    assert status["error"].startswith("recording segment: signal 'e' has shape"), status


def test_the_command_imports_neither_rerun_nor_pandas_when_it_records(tmp_path):
    shutil.copy(DATA / "short.toml", tmp_path / "short.toml")
    code = ("import sys; from posforce import cli; "
            "rc = cli.main(['simulate', '--scenario', 'short.toml', '--out', 'out', "
            "'--no-figures', '--case', 'nonadaptive']); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'rerun', 'pandas'})); "
            "sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
    t, _, meta = read_recording(tmp_path / "out" / "nonadaptive.rrd")
    assert t.size == 201 and meta["extra"]["status"] == "completed"


def test_a_command_killed_outright_leaves_its_recording_closed_by_the_recording_process(
        tmp_path):
    with recording_command(tmp_path) as run:
        os.kill(run.proc.pid, signal.SIGKILL)
        run.proc.wait()
        wait_until_ended(run.children, "the recording process")
    path = run.path
    t, signals, meta = read_recording(path)
    assert t.size > 1 and t[0] == 0.0 and np.all(np.diff(t) > 0)
    for name in ("e", "e_lambda", "phi", "a_hat", "V"):
        assert signals[name].shape[0] == t.size and np.all(np.isfinite(signals[name])), name


BREAK_THE_SINK = """
import sys
import posforce.recording.sink as sink
from posforce import cli

opened = sink.RecordingProcess.open


def open_then_kill(self, *args, **kwargs):
    recorder = opened(self, *args, **kwargs)
    self.proc.kill()  # the recording process dies as the run begins
    self.proc.wait()
    return recorder


sink.RecordingProcess.open = open_then_kill
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_recording_process_that_dies_fails_the_command_in_one_line(tmp_path):
    shutil.copy(DATA / "short.toml", tmp_path / "short.toml")
    (tmp_path / "broken.py").write_text(BREAK_THE_SINK)
    proc = subprocess.run(
        [sys.executable, "broken.py", "simulate", "--scenario", "short.toml", "--out", "out",
         "--no-figures", "--case", "nonadaptive"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("posforce simulate: the recording process ended early"), lines
    assert "samples" in proc.stdout  # the run itself was computed and summarized


def test_a_recording_process_that_cannot_start_is_one_line_and_exit_1(tmp_path):
    shutil.copy(DATA / "short.toml", tmp_path / "short.toml")
    script = ("import sys; from posforce import cli; sys.executable = '/nonexistent/python'; "
              "sys.exit(cli.main(sys.argv[1:]))")
    proc = subprocess.run(
        [sys.executable, "-c", script, "simulate", "--scenario", "short.toml", "--out", "out"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot start the recording process" in lines[0], lines
    assert not (tmp_path / "out").exists()  # nothing half-made

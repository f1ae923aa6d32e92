"""Recording a run to .rrd and reading it back (posforce.recording.writer and .reader)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

import posforce.recording.schema as schema
import posforce.recording.writer as recording
from posforce.recording.reader import check_recording, inspect_main, read_recording
from posforce.recording.schema import entity_paths
from posforce.recording.writer import open_recording
from tests.doubles import synthetic_run

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def strict():
    rr.set_strict_mode(True)
    yield


def _record(path, adaptive=False, n=600, segments=3, extra=None, **kw):
    segs, static = synthetic_run(n, segments, t_end=6.0, adaptive=adaptive)
    rec = open_recording(path, static["case"], static, notify=lambda m: None, **kw)
    for t, sig in segs:
        rec.log_segment(t, sig)
    rec.finish(extra if extra is not None else {"integration_wall_s": 0.25, "rhs_evaluations": 77})
    return rec, segs, static


def _cat(segs, name):
    return np.concatenate([s[name] for _, s in segs])


@pytest.mark.parametrize("adaptive", [False, True])
def test_round_trip(tmp_path, adaptive):
    rec, segs, static = _record(tmp_path / "run.rrd", adaptive=adaptive)
    t, signals, meta = read_recording(rec.path)
    t_ref = np.concatenate([s[0] for s in segs])
    # times are stored as integer nanoseconds on the duration timeline
    np.testing.assert_allclose(t, t_ref, rtol=0, atol=1e-9)
    assert t[0] == 0.0 and abs(t[-1] - 6.0) < 1e-9
    # scalars are stored as float64: values come back exactly
    names = ["e", "lambda_h", "lambda_d", "e_lambda", "phi", "u", "u_f", "V"]
    names += ["q", "dw", "zeta", "zeta_d", "u_p"]
    for name in names:
        np.testing.assert_allclose(
            signals[name], _cat(segs, name), rtol=1e-12, atol=0, err_msg=name
        )
    if adaptive:
        np.testing.assert_allclose(signals["a_hat"], _cat(segs, "a_hat"), rtol=1e-12)
    else:
        assert signals["a_hat"].shape == (t.size, 0)
    # entities: exactly the documented list
    assert meta["entities"] == entity_paths(static["unknowns"])
    for path in entity_paths(static["unknowns"]):
        documented = "/adaptation/<name>_hat" if path.startswith("/adaptation/") else path
        assert f"``{documented}``" in schema.__doc__, path
    # static metadata
    assert meta["case"] == static["case"]
    assert meta["params"] == static["params"]
    assert meta["gains"] == static["gains"]
    assert meta["unknowns"] == static["unknowns"]
    assert meta["scenario_text"] == static["scenario_text"]
    assert meta["extra"] == {"integration_wall_s": 0.25, "rhs_evaluations": 77}
    np.testing.assert_allclose(meta["desired_path"], static["desired_path"], rtol=1e-6, atol=1e-6)
    assert check_recording(t, signals, meta) == []


def test_summary_matches_simulate(tmp_path, capsys):
    from posforce.report.summary import format_summary
    from posforce.simulation.metrics import summarize

    extra = {"integration_wall_s": 0.5, "rhs_evaluations": 1234}
    rec, segs, static = _record(tmp_path / "adaptive.rrd", adaptive=True, extra=extra)
    t = np.concatenate([s[0] for s in segs])
    sig = {k: _cat(segs, k) for k in segs[0][1]}
    table = format_summary({"adaptive": summarize(t, sig, extra)})
    assert inspect_main(rec.path, as_json=False) == 0
    out = capsys.readouterr().out
    assert table in out
    assert "checks: passed" in out
    assert inspect_main(rec.path, as_json=True) == 0
    import json

    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] and doc["problems"] == []
    assert doc["summary"]["rhs_evaluations"] == 1234


def test_two_recordings_in_one_process(tmp_path):
    a_segs, a_static = synthetic_run(300, 3, t_end=3.0, adaptive=False)
    b_segs, b_static = synthetic_run(200, 2, t_end=2.0, adaptive=True, seed=1)
    a = open_recording(tmp_path / "a.rrd", "nonadaptive", a_static, notify=lambda m: None)
    b = open_recording(tmp_path / "b.rrd", "adaptive", b_static, notify=lambda m: None)
    for (ta, sa), (tb, sb) in zip(a_segs, b_segs, strict=False):
        a.log_segment(ta, sa)
        b.log_segment(tb, sb)
    a.log_segment(*a_segs[2])
    a.finish({})
    b.finish({})
    ta, sa, ma = read_recording(a.path)
    tb, sb, mb = read_recording(b.path)
    assert ta.size == 300 and tb.size == 200
    assert ma["case"] == "nonadaptive" and mb["case"] == "adaptive"
    np.testing.assert_array_equal(sa["phi"], _cat(a_segs, "phi"))
    np.testing.assert_array_equal(sb["phi"], _cat(b_segs, "phi"))


def test_overwrite_protection(tmp_path):
    path = tmp_path / "nonadaptive.rrd"
    messages = []
    first, _, _ = _record(path)
    assert first.path == path
    second, _, static = _record(path)
    assert second.path == tmp_path / "nonadaptive-1.rrd"
    third = open_recording(path, "nonadaptive", static, notify=messages.append)
    third.finish({})
    assert third.path == tmp_path / "nonadaptive-2.rrd"
    assert len(messages) == 1 and "nonadaptive-2.rrd" in messages[0]
    forced, _, _ = _record(path, force=True)
    assert forced.path == path
    assert read_recording(path)[0].size == 600


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_connect_without_viewer_does_not_block(tmp_path):
    port = _free_port()
    messages = []
    segs, static = synthetic_run(600, 3, t_end=6.0)
    rec = open_recording(
        tmp_path / "run.rrd", "nonadaptive", static, connect=port, notify=messages.append
    )
    for t, sig in segs:
        rec.log_segment(t, sig)
    rec.finish({})
    assert rec.streaming_url is None
    assert messages == [
        f"no Rerun viewer at rerun+http://127.0.0.1:{port}/proxy: recording to {rec.path} only"
    ]
    assert read_recording(rec.path)[0].size == 600


def test_connect_streams_to_a_listening_server_that_goes_away(tmp_path):
    from posforce.recording.snapshot import _viewer_executable

    exe = _viewer_executable()
    if exe is None:
        pytest.skip("no rerun executable")
    port = _free_port()
    server = subprocess.Popen(
        [exe, "--serve-grpc", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "RERUN_APP_ONLY": "true"},
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120  # a guard against a hang, not a speed target
        while not recording.viewer_listening("127.0.0.1", port):
            assert server.poll() is None and time.monotonic() < deadline, "server did not start"
            time.sleep(0.05)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        segs, static = synthetic_run(600, 6, t_end=6.0)
        messages = []
        rec = open_recording(
            tmp_path / "run.rrd", "nonadaptive", static, connect=url, notify=messages.append
        )
        assert rec.streaming_url == url
        for k, (t, sig) in enumerate(segs):
            rec.log_segment(t, sig)
            if k == 1:  # the viewer goes away midway: the run and the file carry on
                server.kill()
                server.wait(timeout=10)
                time.sleep(0.2)
        rec.finish({})
        assert rec.streaming_url is None
        assert len(messages) == 1 and messages[0].startswith(f"lost the Rerun viewer at {url}")
        assert read_recording(rec.path)[0].size == 600
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(timeout=10)


_WRITER = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {root!r})
    from posforce.recording.writer import open_recording
    from tests.doubles import synthetic_run
    segs, static = synthetic_run(2000, 50, t_end=50.0)
    rec = open_recording({path!r}, "nonadaptive", static, send_every={send_every})
    for k, (t, sig) in enumerate(segs):
        rec.log_segment(t, sig)
        print("segment", k, flush=True)
        time.sleep(0.05)
    rec.finish({{}})
    print("finished", flush=True)
    """
)


@pytest.mark.parametrize(("sig", "send_every"),
                         [(signal.SIGINT, 0.25), (signal.SIGKILL, 0.0), (signal.SIGKILL, 0.25)],
                         ids=["SIGINT", "SIGKILL-unbatched", "SIGKILL-batched"])
def test_interrupted_run_leaves_readable_file(tmp_path, sig, send_every):
    """A Ctrl-C keeps every segment handed over (the recorder is closed at exit); a
    SIGKILL keeps what was sent: every segment when each is sent at once, at least the
    first (sent at once) when sends are batched."""
    path = tmp_path / "interrupted.rrd"
    script = _WRITER.format(root=str(ROOT), path=str(path), send_every=send_every)
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: the SIGINT below reaches it only
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    done = []
    try:
        while len(done) < 3:
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
            done.append(line)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "finished" not in out
    if sig == signal.SIGINT:
        assert "KeyboardInterrupt" in err
    completed = 3 + out.count("segment")
    t, signals, meta = read_recording(path)
    kept = 1 if (sig == signal.SIGKILL and send_every) else completed
    assert kept * 40 <= t.size < 2000  # 40 samples per segment
    assert t.size % 40 == 0
    assert meta["extra"] is None
    problems = check_recording(t, signals, meta)
    assert problems == ["no end-of-run data (/meta/extra): the run did not finish"]
    assert inspect_main(path) == 1


def test_inspect_exit_codes(tmp_path, capsys):
    assert inspect_main(tmp_path / "missing.rrd") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"this is not a recording" * 100)
    assert inspect_main(junk) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    # non-finite values are recorded, and flagged
    segs, static = synthetic_run(300, 3, t_end=3.0)
    segs[1][1]["e"][5, 0] = np.nan
    rec = open_recording(tmp_path / "nan.rrd", "nonadaptive", static, notify=lambda m: None)
    for t, sig in segs:
        rec.log_segment(t, sig)
    rec.finish({})
    assert inspect_main(rec.path) == 1
    assert "e: 1 non-finite values" in capsys.readouterr().out


def test_bad_segment_rejected(tmp_path):
    segs, static = synthetic_run(100, 2, t_end=1.0)
    with open_recording(tmp_path / "bad.rrd", "nonadaptive", static, notify=lambda m: None) as rec:
        rec.log_segment(*segs[1])
        with pytest.raises(ValueError, match="backwards"):
            rec.log_segment(*segs[0])
        sig = dict(segs[1][1], e=np.zeros((3, 3)))
        with pytest.raises(ValueError, match="shape"):
            rec.log_segment(segs[1][0] + 1.0, sig)


def test_a_2000_sample_run_stays_under_5_mb(tmp_path):
    # its cost in time is measured by benchmarks/logging_cost.py, not asserted here
    segs, static = synthetic_run(2000, 4, t_end=20.0, adaptive=True)
    rec = open_recording(tmp_path / "adaptive.rrd", "adaptive", static, notify=lambda m: None)
    for t, sig in segs:
        rec.log_segment(t, sig)
    rec.finish({})
    size = rec.path.stat().st_size
    print(f"2000 samples, 4 segments: {size / 1e6:.2f} MB")
    assert size < 5e6


@pytest.fixture
def python_sigint_handler():
    """Python's SIGINT handler for the test (a runner started in the background by a shell
    without job control inherits SIGINT ignored, and Python then installs none)."""
    from tests.processes import python_sigint

    with python_sigint():
        yield


def test_sigint_during_a_segment_waits_for_it(tmp_path, monkeypatch, python_sigint_handler):
    import signal as sg
    segs, static = synthetic_run(300, 3, t_end=3.0)
    rec = open_recording(tmp_path / "int.rrd", "nonadaptive", static, notify=lambda m: None,
                         send_every=0.0)  # each segment sent as it comes
    rec.log_segment(*segs[0])
    send = recording.Recorder._send

    def interrupted_send(self, t, sig):
        os.kill(os.getpid(), sg.SIGINT)
        time.sleep(0.01)
        send(self, t, sig)

    monkeypatch.setattr(recording.Recorder, "_send", interrupted_send)
    with pytest.raises(KeyboardInterrupt):
        rec.log_segment(*segs[1])
    assert sg.getsignal(sg.SIGINT) is sg.default_int_handler
    monkeypatch.undo()
    rec.finish({"status": "interrupted"})
    t, signals, meta = read_recording(rec.path)
    assert t.size == 200
    assert check_recording(t, signals, meta) == ["run status: interrupted"]


def test_partial_last_segment_is_dropped(tmp_path):
    segs, static = synthetic_run(300, 3, t_end=3.0)
    rec = open_recording(tmp_path / "part.rrd", "nonadaptive", static, notify=lambda m: None,
                         send_every=0.0)
    rec.log_segment(*segs[0])
    rec.log_segment(*segs[1])
    t3, s3 = segs[2]
    idx = [rr.TimeColumn("sim_time", duration=t3)]
    for path in ("/errors/e1", "/errors/e2"):  # as if killed while writing segment 3
        rec.rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=s3["e"][:, 0]))
    rec.close()
    t, signals, meta = read_recording(rec.path)
    assert t.size == 200
    np.testing.assert_array_equal(signals["e"], np.concatenate([segs[0][1]["e"], segs[1][1]["e"]]))
    assert meta["notes"] == ["last segment incomplete: kept 200 of 300 samples"]


def test_spawn_without_display_records_to_file(tmp_path, monkeypatch):
    if not sys.platform.startswith("linux"):
        pytest.skip("display check is for Linux")
    if recording.viewer_listening("127.0.0.1", 9876):
        pytest.skip("a viewer listens on 9876")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    messages = []
    segs, static = synthetic_run(100, 2, t_end=1.0)
    rec = open_recording(
        tmp_path / "s.rrd", "nonadaptive", static, spawn=True, notify=messages.append
    )
    for t, sig in segs:
        rec.log_segment(t, sig)
    rec.finish({})
    assert messages == [f"no display for a Rerun viewer: recording to {rec.path} only"]
    assert read_recording(rec.path)[0].size == 100


def test_a_sigint_while_the_stream_is_set_up_leaves_no_file_and_no_broken_stream(
        tmp_path, monkeypatch, python_sigint_handler):
    import gc
    import signal as sg
    real = rr.RecordingStream
    built = []

    class InterruptedStream(real):
        def __init__(self, *args, **kwargs):
            os.kill(os.getpid(), sg.SIGINT)
            time.sleep(0.01)  # without the deferral, KeyboardInterrupt is raised here
            super().__init__(*args, **kwargs)
            built.append(self)

    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    monkeypatch.setattr(recording.rr, "RecordingStream", InterruptedStream)
    _, static = synthetic_run(10, 1, t_end=0.1)
    path = tmp_path / "setup.rrd"
    with pytest.raises(KeyboardInterrupt):
        open_recording(path, "nonadaptive", static, notify=lambda m: None)
    assert sg.getsignal(sg.SIGINT) is sg.default_int_handler
    assert len(built) == 1 and hasattr(built[0], "inner")  # constructed whole
    built.clear()
    gc.collect()
    assert unraisable == []  # no "'RecordingStream' object has no attribute 'inner'"
    assert not path.exists()


def test_a_recording_closed_before_its_first_sample_leaves_no_file(tmp_path):
    _, static = synthetic_run(10, 1, t_end=0.1)
    closed = open_recording(tmp_path / "closed.rrd", "nonadaptive", static,
                            notify=lambda m: None)
    assert not closed.path.exists()  # the file comes with the first sample
    closed.close()
    assert not closed.path.exists() and not closed.kept
    finished = open_recording(tmp_path / "finished.rrd", "nonadaptive", static,
                              notify=lambda m: None)
    finished.finish({"status": "failed"})
    assert not finished.path.exists()
    # so the next run keeps the name
    again, _, _ = _record(tmp_path / "closed.rrd")
    assert again.path == tmp_path / "closed.rrd" and again.kept


def test_one_free_suffix_for_all_of_a_runs_files(tmp_path):
    from posforce.recording.writer import free_suffix

    files = [tmp_path / "adaptive.rrd", tmp_path / "fig2_platform_path.png"]
    assert free_suffix(files) == ""
    files[1].write_bytes(b"")  # only a figure of an earlier run is there
    assert free_suffix(files) == "-1"
    (tmp_path / "adaptive-1.rrd").write_bytes(b"")
    assert free_suffix(files) == "-2"
    assert free_suffix(files, force=True) == ""


def test_a_batched_recording_reads_back_as_one_sent_segment_by_segment(tmp_path, monkeypatch):
    sends = []
    send = recording.Recorder._send
    monkeypatch.setattr(recording.Recorder, "_send",
                        lambda self, t, sig: (sends.append(t.size), send(self, t, sig)))
    _record(tmp_path / "each.rrd", adaptive=True, segments=6, send_every=0.0)
    assert sends == [100] * 6
    sends.clear()
    _record(tmp_path / "batched.rrd", adaptive=True, segments=6, send_every=1e9)
    assert sends == [100, 500]  # the first at once, the rest when finished
    t1, s1, m1 = read_recording(tmp_path / "each.rrd")
    t2, s2, m2 = read_recording(tmp_path / "batched.rrd")
    np.testing.assert_array_equal(t1, t2)
    assert s1.keys() == s2.keys()
    for k in s1:
        np.testing.assert_array_equal(s1[k], s2[k])


def test_closing_a_recorder_sends_what_it_holds(tmp_path):
    segs, static = synthetic_run(600, 3, t_end=6.0)
    rec = open_recording(tmp_path / "held.rrd", "nonadaptive", static, notify=lambda m: None,
                         send_every=1e9)
    for t, sig in segs:
        rec.log_segment(t, sig)
    rec.close()  # no finish: an interrupted run
    t, _, meta = read_recording(rec.path)
    assert t.size == 600 and meta["extra"] is None

"""Hostile input, concurrency and faults at the command line (issue 21): every case ends
in one line on stderr, no traceback, and nothing half-made; bad input exits 2, a failure
of the run or of a service exits 1.

Each case is one of the issue's commands; the comment says what it did before.  The
runs are short (tests/data/short.toml's style: horizons of 0.5-2 s).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from posforce.recording.paths import partial_path
from posforce.recording.reader import read_recording
from tests.processes import recording_command
from tests.test_cli import _env, _one_line, posforce

DATA = Path(__file__).resolve().parent / "data"
SHORT = "[simulation]\nhorizon = 0.5\n"

#: (id, scenario text, words of the line): refused before anything is made, exit 2
REFUSED = [
    # a RecursionError traceback
    ("nested-100000", "[gains]\nKp = " + "[" * 100_000 + "]" * 100_000 + "\n",
     ["line 2", "nested more than 16 deep"]),
    # hung in SymPy (an integer of ten billion digits)
    ("phi-10**10**10", '[constraint]\nphi = "l1 + l2*sin(q2) + 0*10**10**10"\n' + SHORT,
     ["[constraint] phi = ", "exceeds 1e+06"]),
    # a count of 300 digits
    ("output_dt-1e-300", "[simulation]\nhorizon = 0.5\noutput_dt = 1e-300\n",
     ["output_dt = 1e-300", "5e+299 samples"]),
]


@pytest.mark.parametrize(("text", "words"), [r[1:] for r in REFUSED],
                         ids=[r[0] for r in REFUSED])
def test_a_hostile_scenario_is_refused_in_one_line(tmp_path, text, words):
    (tmp_path / "s.toml").write_text(text, encoding="utf-8")
    proc = posforce("simulate", "--scenario", "s.toml", "--out", "out", cwd=tmp_path,
                    timeout=120)
    line = _one_line(proc.stderr)
    assert proc.returncode == 2, proc.stderr
    for word in words:
        assert word in line, (word, line)
    assert not (tmp_path / "out").exists()


def test_dev_zero_as_a_scenario_is_refused_in_one_line(tmp_path):
    # a MemoryError traceback, after the process had grown to the machine's memory
    proc = posforce("simulate", "--scenario", "/dev/zero", "--out", "out", cwd=tmp_path,
                    timeout=120)
    assert proc.returncode == 2
    assert "larger than the limit of 1 MiB" in _one_line(proc.stderr)
    assert not (tmp_path / "out").exists()


def test_a_utf8_bom_is_read(tmp_path):
    # "TOML syntax error at line 1, column 1" without naming the BOM
    (tmp_path / "s.toml").write_bytes(b"\xef\xbb\xbf" + SHORT.encode())
    proc = posforce("simulate", "--scenario", "s.toml", "--case", "nonadaptive", "--out",
                    "out", "--no-figures", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["nonadaptive"]["t_end"] == 0.5


def test_an_overflowing_run_fails_in_one_line_and_leaves_nothing(tmp_path):
    # [gains] Kp = 1e300: a ZeroDivisionError traceback and a 1-sample recording
    (tmp_path / "s.toml").write_text("[gains]\nKp = 1e300\n" + SHORT)
    proc = posforce("simulate", "--scenario", "s.toml", "--case", "nonadaptive", "--out",
                    "out", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    line = _one_line(proc.stderr)
    assert "diverged at t = 0 s" in line and "nothing recorded" in line, line
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ the output directory

def test_out_naming_a_file_says_so(tmp_path):
    # "cannot create the directory (File exists)"
    (tmp_path / "s.toml").write_text(SHORT)
    (tmp_path / "afile").write_text("mine")
    proc = posforce("simulate", "--scenario", "s.toml", "--out", "afile", cwd=tmp_path)
    assert proc.returncode == 2
    assert _one_line(proc.stderr) == ("posforce simulate: error: --out afile: is a file, "
                                      "not a directory")
    assert (tmp_path / "afile").read_text() == "mine"


def _read_only_dir(path: Path):
    """``path`` made a directory this process cannot write, or None (root without mount)."""
    path.mkdir()
    path.chmod(0o555)
    try:
        (path / "probe").write_text("")
    except OSError:
        return "chmod"
    (path / "probe").unlink()
    if shutil.which("mount") and os.geteuid() == 0:
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs",
                               str(path)], capture_output=True)
        if proc.returncode == 0:
            return "mount"
    return None


def test_a_read_only_out_is_refused_before_the_run(tmp_path):
    # the recording dropped ("Dropping data in MemorySink"), a traceback from the
    # figures, and with --no-figures a summary that named the lost recording
    (tmp_path / "s.toml").write_text(SHORT)
    out = tmp_path / "ro"
    how = _read_only_dir(out)
    if how is None:
        pytest.skip("cannot make a read-only directory here (root, no mount)")
    try:
        for extra in ([], ["--no-figures"]):
            proc = posforce("simulate", "--scenario", "s.toml", "--out", "ro", *extra,
                            cwd=tmp_path, timeout=120)
            assert proc.returncode == 2, proc.stderr
            line = _one_line(proc.stderr)
            assert line.startswith("posforce simulate: error: --out ro: cannot write there ("), line
            assert proc.stdout == ""  # before the run: no summary
    finally:
        if how == "mount":
            subprocess.run(["umount", str(out)], check=False)
        out.chmod(0o755)


def test_force_over_a_directory_in_a_figures_place_is_refused(tmp_path):
    # an IsADirectoryError traceback after the run
    (tmp_path / "s.toml").write_text(SHORT)
    (tmp_path / "out" / "fig2_platform_path.png").mkdir(parents=True)
    proc = posforce("simulate", "--scenario", "s.toml", "--case", "nonadaptive", "--out",
                    "out", "--force", cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    line = _one_line(proc.stderr)
    assert "--force: out/fig2_platform_path.png is not a file" in line, line
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["fig2_platform_path.png"]


def test_concurrent_runs_into_one_out_never_share_a_file(tmp_path):
    # both exited 0 naming the same file; once it was unreadable, once overwritten
    (tmp_path / "s.toml").write_text("[simulation]\nhorizon = 1.0\n")
    (tmp_path / "o").mkdir()
    argv = [sys.executable, "-m", "posforce", "simulate", "--case", "nonadaptive",
            "--scenario", "s.toml", "--out", "o", "--no-figures", "--json"]
    procs = [subprocess.Popen(argv, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(3)]
    results = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], results
    named = sorted(json.loads(out)["nonadaptive"]["recording"] for out, _ in results)
    assert named == ["o/nonadaptive-1.rrd", "o/nonadaptive-2.rrd", "o/nonadaptive.rrd"]
    for name in named:
        t, _, meta = read_recording(tmp_path / name)
        assert t.size == 101 and meta["extra"]["status"] == "completed", name
    # no temporary name or claim is left
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [
        "nonadaptive-1.rrd", "nonadaptive-2.rrd", "nonadaptive.rrd"]


# ------------------------------------------------------------------ snapshot

def test_a_snapshot_into_a_directory_is_refused_before_rendering(tmp_path):
    # an IsADirectoryError traceback, after the viewer had rendered
    from posforce.recording.writer import open_recording
    from tests.doubles import synthetic_run

    segs, static = synthetic_run(50, 1, t_end=2.0)
    rec = open_recording(tmp_path / "good.rrd", "nonadaptive", static, notify=lambda m: None)
    rec.log_segment(*segs[0])
    rec.finish({})
    (tmp_path / "SOMEDIR").mkdir()
    start = time.monotonic()
    proc = posforce("snapshot", "good.rrd", "--time", "1", "-o", "SOMEDIR", cwd=tmp_path,
                    timeout=120)
    assert proc.returncode == 2
    assert _one_line(proc.stderr) == ("posforce snapshot: error: -o SOMEDIR: is a directory "
                                      "(give the PNG's file name)")
    assert time.monotonic() - start < 60  # a guard: no viewer was started and waited for
    assert list((tmp_path / "SOMEDIR").iterdir()) == []


# ------------------------------------------------------------------ killed, full disk

@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_killed_command_leaves_a_quiet_recording_process_and_a_readable_file(tmp_path, how):
    # the recording process printed a BrokenPipeError traceback
    with recording_command(tmp_path, env=_env()) as run:
        os.kill(run.proc.pid, how)
        _, stderr = run.proc.communicate(timeout=120)  # the child shares the pipe: its end too
    path = run.path
    assert "Traceback" not in stderr and "Error" not in stderr, stderr
    t, _, _ = read_recording(path)  # closed and renamed by the recording process
    assert t.size > 1
    assert sorted(p.name for p in path.parent.iterdir()) == ["adaptive.rrd"]


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_a_full_disk_fails_the_command_in_one_line_and_leaves_nothing(tmp_path):
    # the recording's temporary name on a full device: every write fails (ENOSPC)
    (tmp_path / "s.toml").write_text(SHORT)
    out = tmp_path / "out"
    out.mkdir()
    partial_path(out / "nonadaptive.rrd").symlink_to("/dev/full")
    proc = posforce("simulate", "--scenario", "s.toml", "--case", "nonadaptive", "--out",
                    "out", "--no-figures", "--json", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    line = _one_line(proc.stderr)
    assert line.startswith("posforce simulate: cannot write out/nonadaptive.rrd ("), line
    assert "recording" not in json.loads(proc.stdout)["nonadaptive"]  # none is named
    assert sorted(p.name for p in out.iterdir()) == []


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_a_figure_on_a_full_disk_is_one_line_and_no_file(tmp_path):
    (tmp_path / "s.toml").write_text(SHORT)
    out = tmp_path / "out"
    out.mkdir()
    (out / ".fig3_platform_errors.png.tmp").symlink_to("/dev/full")
    proc = posforce("simulate", "--scenario", "s.toml", "--case", "nonadaptive", "--out",
                    "out", "--no-record", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    line = _one_line(proc.stderr)
    assert line == ("posforce simulate: cannot write the figure out/fig3_platform_errors.png "
                    "(No space left on device)"), line
    assert not (out / "fig3_platform_errors.png").exists()
    assert not os.path.lexists(out / ".fig3_platform_errors.png.tmp")


KILL_THE_SINK_MIDWAY = """
import sys, time
import posforce.recording.sink as sink
from posforce import cli
from posforce.recording.paths import partial_path

logged = sink.RemoteRecorder.log_segment


def log_then_kill(self, t, signals):
    logged(self, t, signals)
    if self.segments == 1:  # the file is being written: the recording process dies
        deadline = time.monotonic() + 60
        while not partial_path(self.path).exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        self.sink.proc.kill()
        self.sink.proc.wait()


sink.RemoteRecorder.log_segment = log_then_kill
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_recording_process_that_dies_midway_leaves_nothing_half_made(tmp_path):
    (tmp_path / "s.toml").write_text("[simulation]\nhorizon = 1.0\nsegments = 4\n")
    (tmp_path / "broken.py").write_text(KILL_THE_SINK_MIDWAY)
    proc = subprocess.run(
        [sys.executable, "broken.py", "simulate", "--scenario", "s.toml", "--out", "out",
         "--no-figures", "--case", "nonadaptive", "--json"],
        cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1, proc.stderr
    line = _one_line(proc.stderr)
    assert line.startswith("posforce simulate: the recording process ended early ("), line
    assert "no recording of this run is kept" in line
    summary = json.loads(proc.stdout)["nonadaptive"]
    assert summary["status"] == "completed" and "recording" not in summary
    out = tmp_path / "out"
    assert not out.exists() or sorted(p.name for p in out.iterdir()) == [], \
        sorted(p.name for p in out.iterdir())

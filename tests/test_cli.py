"""The ``posforce`` command end to end, in subprocesses (``python -m posforce.cli``).

Bad input (the scenario's keys and values, the unknowns' regressor, the limits of a
run, ``snapshot --time``): one line on stderr, exit status 2, no traceback, nothing
written.  ``simulate`` on a short scenario: JSON summary, recordings, figures,
overwrite protection of both.  ``inspect`` reads back what ``simulate`` summarized;
the recording round-trips the simulated signals.  SIGINT at moments of start-up
(imports, the model's derivation, the recording's set-up), during the integration
and while the figures are drawn exits 130 in one line and keeps what was recorded.
(``verify --json`` is tested on the installed package, tests/test_install.py: one run of
the command, tens of seconds, for both.)
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from posforce.errors import RecordingError
from posforce.recording.paths import partial_path
from posforce.recording.reader import check_recording, read_recording

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
SHORT = DATA / "short.toml"
INTERRUPT = DATA / "interrupt.toml"
INTERRUPT_LONG = DATA / "interrupt_long.toml"
CASES = ("nonadaptive", "adaptive")
FIGURES = (
    "fig2_platform_path.png",
    "fig3_platform_errors.png",
    "fig4_joint_and_force_errors.png",
    "fig5_parameter_estimate.png",
)
#: summary rows that simulate and inspect must agree on
SUMMARY_KEYS = (
    ["t_end", "samples"]
    + [f"{w}_abs_e{i}" for i in (1, 2, 3) for w in ("final", "peak")]
    + ["final_e_lambda", "peak_abs_e_lambda", "final_abs_phi", "peak_abs_phi", "final_a_hat"]
    + ["status", "integration_wall_s", "rhs_evaluations", "solver", "force_loop"]
)


def _env() -> dict[str, str]:
    """The test's environment (POSFORCE_CACHE_DIR included), this tree first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env["MPLBACKEND"] = "Agg"
    env.pop("POSFORCE_DEBUG", None)
    return env


def posforce(*args, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "posforce", *map(str, args)],
        cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout,
    )


def _one_line(stderr: str) -> str:
    """The single line of stderr (fails on none, several, or a traceback)."""
    assert "Traceback" not in stderr, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and stderr.endswith("\n"), repr(stderr)
    assert lines[0].strip(), repr(stderr)
    return lines[0]


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _assert_summary_equal(got: dict, want: dict, keys=SUMMARY_KEYS) -> None:
    for key in keys:
        assert key in got and key in want, key
        a, b = got[key], want[key]
        if isinstance(b, float | int) and not isinstance(b, bool):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=0, err_msg=key)
        elif isinstance(b, list):
            np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-9,
                                       atol=0, err_msg=key)
        else:
            assert a == b, key


# ------------------------------------------------------------------ bad input

#: (id, scenario text or None for no file, extra arguments, words the message must hold)
BAD_INPUT = [
    ("toml-syntax", 'name = "paper\n[params]\n', [], ["TOML syntax error", "line 1"]),
    ("unknown-key", "[params]\nmass = 3.0\n", [], ["unknown key", "mass"]),
    ("unknown-table", "[solver]\nmethod = 'RK45'\n", [], ["unknown table", "solver"]),
    ("wrong-type", '[params]\nm1 = "heavy"\n', [], ["m1", "'heavy'", "number"]),
    ("wrong-type-int", "[simulation]\nsegments = 2.5\n", [], ["segments", "integer"]),
    ("non-positive-mass", "[params]\nm1 = -3.0\n", [], ["m1 = -3.0", "positive"]),
    ("zero-mass", "[params]\nmc = 0.0\n", [], ["mc = 0.0", "positive"]),
    ("gain-not-pd", "[gains]\nKp = -1000\n", [], ["Kp = -1000", "positive definite"]),
    ("gain-not-pd-matrix", "[gains]\nKd = [[100.0, 0, 0], [0, -1.0, 0], [0, 0, 100.0]]\n", [],
     ["Kd", "positive definite"]),
    ("unreachable", "[params]\nl1 = 1.2\nl2 = 1.0\n", [], ["phi", "cannot reach", "l1=1.2"]),
    ("singular-e", "[params]\ne = 0\n", [], ["e = 0", "singular"]),
    ("missing-file", None, [], ["missing.toml", "cannot read"]),
    ("unknown-option", "", ["--bogus"], ["unrecognized arguments", "--bogus"]),
    ("bad-choice", "", ["--case", "both-ways"], ["--case", "invalid choice"]),
    ("out-is-a-file", "", ["--out", "scenario.toml"], ["--out", "scenario.toml"]),
    # what can fail before a recording opens fails before it: no empty .rrd is left
    ("unknown-not-linear", "[adaptation]\nunknowns = ['d']\n", [],
     ["scenario.toml", "[adaptation] unknowns = ['d']", "not linear"]),
    ("horizon-limit", "[simulation]\nhorizon = 1e9\n", [],
     ["scenario.toml", "[simulation] horizon = 1000000000.0", "limit"]),
    ("samples-limit", "[simulation]\noutput_dt = 1e-6\n", [],
     ["[simulation] output_dt = 1e-06", "samples", "limit"]),
    ("negative-estimate", "[adaptation]\na_hat0_ratio = -1\n", [],
     ["[adaptation] a_hat0_ratio = -1.0", ">= 0"]),
]


@pytest.mark.parametrize(("text", "extra", "words"), [b[1:] for b in BAD_INPUT],
                         ids=[b[0] for b in BAD_INPUT])
def test_bad_input_is_one_line_and_exit_2(tmp_path, text, extra, words):
    name = "missing.toml" if text is None else "scenario.toml"
    if text is not None:
        (tmp_path / name).write_text(text, encoding="utf-8")
    before = sorted(p.name for p in tmp_path.iterdir())
    out = "out" if "--out" not in extra else None
    args = ["simulate", "--scenario", name] + (["--out", out] if out else []) + extra
    proc = posforce(*args, cwd=tmp_path, timeout=120)
    line = _one_line(proc.stderr)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    for word in words:
        assert word in line, (word, line)
    assert proc.stdout == ""
    # nothing written: no output directory, no recording, no figures
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_bad_top_level_usage_is_one_line_and_exit_2(tmp_path):
    cases = (
        (["verify", "--bogus"], "unrecognized arguments: --bogus"),
        (["--bogus"], "error:"),  # argparse reports the missing command first
        (["frobnicate"], "invalid choice"),
        ([], "required"),
        (["inspect"], "required: file"),
    )
    for args, word in cases:
        proc = posforce(*args, cwd=tmp_path, timeout=60)
        assert proc.returncode == 2, (args, proc.stderr)
        assert word in _one_line(proc.stderr)


def test_inspect_missing_file_is_one_line_and_exit_2(tmp_path):
    proc = posforce("inspect", "nothere.rrd", "--json", cwd=tmp_path, timeout=60)
    assert proc.returncode == 2
    assert "no such file" in _one_line(proc.stderr)
    assert proc.stdout == ""


# ------------------------------------------------------------------ simulate

@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """``simulate --scenario short.toml --out out --json`` in a fresh directory."""
    cwd = tmp_path_factory.mktemp("simulate")
    shutil.copy(SHORT, cwd / "short.toml")
    proc = posforce("simulate", "--scenario", "short.toml", "--out", "out", "--json", cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    return cwd, proc, json.loads(proc.stdout)


def test_simulate_json_summary(simulated):
    cwd, proc, doc = simulated
    assert "Traceback" not in proc.stderr
    assert list(doc) == list(CASES)
    for case in CASES:
        s = doc[case]
        for key in SUMMARY_KEYS + ["recording", "figures", "trace_wall_s", "record_wall_s",
                                   "total_wall_s"]:
            assert key in s, (case, key)
        assert s["status"] == "completed"
        assert s["t_end"] == 2.0 and s["samples"] == 201
        assert isinstance(s["rhs_evaluations"], int) and s["rhs_evaluations"] > 0
        assert isinstance(s["integration_wall_s"], float) and s["integration_wall_s"] > 0
        assert s["integration_wall_s"] <= s["total_wall_s"]
        assert s["solver"] == "LSODA (C)" and s["force_loop"] == "exact"
        assert s["recording"] == str(Path("out") / f"{case}.rrd")
        assert all(np.isfinite(s[k]) for k in SUMMARY_KEYS if isinstance(s[k], float))
        # the constraint holds along the run (Baumgarte-stabilized, started on it)
        assert s["peak_abs_phi"] < 1e-8
    assert doc["nonadaptive"]["final_a_hat"] is None
    assert len(doc["adaptive"]["final_a_hat"]) == 1


def test_simulate_writes_recordings_and_figures(simulated):
    cwd, _, doc = simulated
    out = cwd / "out"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{c}.rrd" for c in CASES] + list(FIGURES))
    for case in CASES:
        assert (out / f"{case}.rrd").stat().st_size > 0
        assert doc[case]["figures"] == [str(Path("out") / f) for f in FIGURES]
    for fig in FIGURES:
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", fig


def test_simulate_does_not_overwrite_without_force(simulated, tmp_path):
    src, _, _ = simulated
    shutil.copytree(src / "out", tmp_path / "out")
    shutil.copy(SHORT, tmp_path / "short.toml")
    first = tmp_path / "out" / "nonadaptive.rrd"
    digest = _digest(first)
    args = ("simulate", "--scenario", "short.toml", "--out", "out", "--case", "nonadaptive",
            "--json", "--no-figures")

    proc = posforce(*args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    line = _one_line(proc.stderr)
    assert "nonadaptive-1.rrd" in line and "--force" in line, line
    doc = json.loads(proc.stdout)
    assert doc["nonadaptive"]["recording"] == str(Path("out") / "nonadaptive-1.rrd")
    assert _digest(first) == digest  # untouched
    assert read_recording(tmp_path / "out" / "nonadaptive-1.rrd")[0].size == 201

    proc = posforce(*args, "--force", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "exists" not in proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["nonadaptive"]["recording"] == str(Path("out") / "nonadaptive.rrd")
    assert _digest(first) != digest  # rewritten (a new recording id at least)
    assert not (tmp_path / "out" / "nonadaptive-2.rrd").exists()
    t, signals, meta = read_recording(first)
    assert t.size == 201 and check_recording(t, signals, meta) == []


def test_a_rerun_without_force_names_its_figures_with_its_recording(simulated, tmp_path):
    src, _, _ = simulated
    shutil.copytree(src / "out", tmp_path / "out")
    shutil.copy(SHORT, tmp_path / "short.toml")
    out = tmp_path / "out"
    before = {p.name: _digest(p) for p in out.iterdir()}
    proc = posforce("simulate", "--scenario", "short.toml", "--out", "out", "--case",
                    "nonadaptive", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    line = _one_line(proc.stderr)
    assert "nonadaptive-1.rrd" in line and "*-1.png" in line and "--force" in line, line
    doc = json.loads(proc.stdout)["nonadaptive"]
    new = [f.replace(".png", "-1.png") for f in FIGURES[:3]]  # no Fig. 5 without adaptive
    assert doc["recording"] == str(Path("out") / "nonadaptive-1.rrd")
    assert doc["figures"] == [str(Path("out") / f) for f in new]
    # the earlier run's recordings and figures are untouched
    assert {p.name: _digest(p) for p in out.iterdir() if p.name in before} == before
    assert sorted(p.name for p in out.iterdir()) == sorted([*before, "nonadaptive-1.rrd", *new])
    for f in new:
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f


# ------------------------------------------------------------------ snapshot

@pytest.mark.parametrize("when", ["-5", "1e6", "nan"])
def test_a_snapshot_time_outside_the_recording_is_one_line_and_exit_2(simulated, when):
    cwd, _, _ = simulated
    proc = posforce("snapshot", "out/nonadaptive.rrd", "--time", when, "-o", "snap.png",
                    cwd=cwd, timeout=120)
    assert proc.returncode == 2, proc.stderr
    line = _one_line(proc.stderr)
    assert f"--time {float(when):g}" in line and "outside" in line and "[0, 2] s" in line, line
    assert not (cwd / "snap.png").exists()


# ------------------------------------------------------------------ inspect

@pytest.mark.parametrize("case", CASES)
def test_inspect_agrees_with_simulate(simulated, case):
    cwd, _, sim = simulated
    proc = posforce("inspect", f"out/{case}.rrd", "--json", cwd=cwd, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["ok"] is True and doc["problems"] == []
    assert doc["case"] == case
    assert doc["t_span"] == [0.0, 2.0]
    assert doc["unknowns"] == (["b"] if case == "adaptive" else [])
    _assert_summary_equal(doc["summary"], sim[case])
    # the plain-text form too
    text = posforce("inspect", f"out/{case}.rrd", cwd=cwd, timeout=120)
    assert text.returncode == 0 and "checks: passed" in text.stdout


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """An adaptive run simulated in this process and recorded, with its RunResult."""
    from posforce.recording.schema import static_metadata
    from posforce.recording.writer import open_recording
    from posforce.simulation.runner import simulate
    from posforce.simulation.scenario import load_scenario

    was_strict = rr.strict_mode()
    rr.set_strict_mode(True)
    try:
        # 1 s in 3 segments: segment bounds fall between output samples
        scenario = replace(load_scenario(SHORT), horizon=1.0, segments=3)
        path = tmp_path_factory.mktemp("roundtrip") / "adaptive.rrd"
        recorder = open_recording(path, "adaptive", static_metadata(scenario, "adaptive"),
                                  notify=lambda message: None)
        run = simulate(scenario, "adaptive", recorder=recorder, progress=False)
        # at least the 3 segment ends (the runner also flushes every FLUSH_WALL_S of wall)
        assert recorder.path == path and recorder.segments >= 3
        yield run, read_recording(path)
    finally:
        rr.set_strict_mode(was_strict)


def test_recording_round_trips_the_simulated_signals(recorded_run):
    run, (t, signals, meta) = recorded_run
    assert run.status == "completed"
    assert t.size == run.t.size == 101
    np.testing.assert_allclose(t, run.t, rtol=0, atol=1e-9)  # integer nanoseconds
    names = ["e", "lambda_h", "e_lambda", "phi", "u", "a_hat", "V"]
    names += ["lambda_d", "u_f", "q", "dw", "zeta", "zeta_d", "u_p"]
    for name in names:
        assert signals[name].shape == run.signals[name].shape, name
        np.testing.assert_allclose(signals[name], run.signals[name], rtol=1e-12, atol=0,
                                   err_msg=name)
    assert signals["a_hat"].shape == (t.size, 1)
    assert meta["case"] == "adaptive" and meta["unknowns"] == ["b"]
    assert meta["extra"]["status"] == "completed"
    assert meta["extra"]["rhs_evaluations"] == run.summary["rhs_evaluations"]
    assert meta["scenario"]["simulation"]["horizon"] == 1.0
    assert check_recording(t, signals, meta) == []


# ------------------------------------------------------------------ Ctrl-C

def _catches_sigint(pid: int) -> bool | None:
    """Whether the process has a SIGINT handler installed and does not ignore it (Linux)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    masks = dict(line.split(":\t", 1) for line in status.splitlines() if ":\t" in line)
    bit = 1 << (signal.SIGINT - 1)
    return not int(masks["SigIgn"], 16) & bit and bool(int(masks["SigCgt"], 16) & bit)


#: restore SIGINT's default disposition, then exec the command (same pid): a process
#: started in the background by a non-interactive shell inherits SIGINT *ignored*, and
#: Python then installs no KeyboardInterrupt handler (no preexec_fn: the test process
#: runs threads, e.g. rerun's)
_DEFAULT_SIGINT = (
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
    "os.execv(sys.argv[1], sys.argv[1:])"
)


def test_sigint_stops_a_real_run_and_keeps_its_recording(tmp_path):
    shutil.copy(INTERRUPT, tmp_path / "interrupt.toml")
    path = tmp_path / "out" / "adaptive.rrd"
    argv = [sys.executable, "-m", "posforce", "simulate", "--scenario", "interrupt.toml",
            "--case", "adaptive", "--out", "out"]
    proc = subprocess.Popen(
        [sys.executable, "-c", _DEFAULT_SIGINT, *argv],
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # its own session: the SIGINT below reaches it only
    )
    seen = tmp_path / "seen.rrd"  # the file as it was on disk just before the SIGINT
    partial = partial_path(path)  # its name while it is written (renamed when closed)
    try:
        deadline = time.monotonic() + 300  # a guard against a hang, not a speed target
        # beyond the static data (~150 kB): segments on disk (a copy is taken at once and
        # read afterwards: reading the growing file itself takes longer than the run)
        while not (partial.exists() and partial.stat().st_size > 1_000_000):
            assert proc.poll() is None, f"run ended before the SIGINT: {proc.communicate()}"
            assert time.monotonic() < deadline, "no segment recorded in time"
            time.sleep(0.01)
        shutil.copyfile(partial, seen)
        assert proc.poll() is None, f"run ended before the SIGINT: {proc.communicate()}"
        caught = _catches_sigint(proc.pid)
        assert caught in (True, None), "the run does not handle SIGINT"
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, (proc.returncode, stderr)
    line = _one_line(stderr)
    assert "interrupted" in line and "adaptive.rrd" in line, line
    assert "KeyboardInterrupt" not in stderr
    assert not list((tmp_path / "out").glob("*.png"))  # no figures of a partial run

    try:  # a file still being written reads back, once its header is there
        t_seen = read_recording(seen)[0]
    except RecordingError as exc:
        pytest.fail(f"the file on disk before the SIGINT does not read back: {exc}")
    assert t_seen.size > 1  # more than the initial point
    t_first = float(t_seen[-1])
    t, signals, meta = read_recording(path)
    print(f"SIGINT after the segment ending at t = {t_first:.2f} s; recorded up to {t[-1]:.2f} s")
    horizon = 200.0
    assert t.size > 1 and 0.0 < t[-1] < horizon
    assert t[-1] >= t_first  # what was on disk before the SIGINT is kept
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    for name in ("e", "lambda_h", "e_lambda", "phi", "u", "a_hat", "V"):
        assert signals[name].shape[0] == t.size, name
        assert np.all(np.isfinite(signals[name])), name
    assert meta["extra"]["status"] == "interrupted"
    assert abs(meta["extra"]["t_end"] - t[-1]) < 1e-9
    said = re.search(r"recorded up to t = ([0-9.]+) s", line)
    assert said and abs(float(said.group(1)) - t[-1]) <= 0.005 + 1e-9, (line, t[-1])
    assert check_recording(t, signals, meta) == [
        "run status: interrupted",
        f"time ends at {t[-1]:.6g} s, not at the horizon {horizon:.6g} s",
    ]


def _default_sigint() -> None:
    """In the child before exec: a process started in the background inherits SIGINT
    ignored, and Python then installs no KeyboardInterrupt handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _mapped(pid: int, fragment: str) -> bool:
    """Whether the process has a shared library whose path holds ``fragment`` (Linux)."""
    try:
        return fragment in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux)."""
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _interrupt_when(argv, cwd: Path, ready, env=None, delay: float = 0.0):
    """Start ``argv``, wait until ``ready(proc)`` (then ``delay`` s), send SIGINT.

    Returns (returncode, stderr); fails if the process ends before the moment comes.
    """
    proc = subprocess.Popen(argv, cwd=cwd, env=env or _env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_default_sigint)
    try:
        deadline = time.monotonic() + 300  # a guard against a hang, not a speed target
        while not ready(proc):
            assert proc.poll() is None, f"ended before the moment came: {proc.communicate()}"
            assert time.monotonic() < deadline, "the moment never came"
            time.sleep(0.005)
        if delay:
            time.sleep(delay)
        assert proc.poll() is None, f"ended before the SIGINT: {proc.communicate()}"
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, stderr


_MODULE = [sys.executable, "-m", "posforce"]
_SCRIPT = [str(Path(sys.executable).with_name("posforce"))]


def _startup_moments():
    """(id, entry, ready, delay, cold cache): moments of a ``simulate`` start-up."""
    return [
        # numpy's extension mapped: the heavy imports under way
        ("imports", _MODULE, lambda p: _mapped(p.pid, "_multiarray_umath"), 0.0, False),
        # later in the imports (scipy, control): where CPython once ended with -2, not 130
        ("imports-later", _MODULE, lambda p: _mapped(p.pid, "_multiarray_umath"), 0.35, False),
        ("imports-console-script", _SCRIPT, lambda p: _mapped(p.pid, "_multiarray_umath"),
         0.0, False),
        # an empty cache: the model is being derived (SymPy, seconds)
        ("model-derivation", _MODULE, lambda p: _mapped(p.pid, "_multiarray_umath"), 1.0, True),
        # rerun's bindings mapped in the recording process: the recordings being set up
        ("recording-setup", _MODULE,
         lambda p: any(_mapped(c, "rerun_bindings") for c in _children(p.pid)), 0.0, False),
    ]


@pytest.mark.parametrize(("entry", "ready", "delay", "cold"),
                         [m[1:] for m in _startup_moments()],
                         ids=[m[0] for m in _startup_moments()])
def test_sigint_at_a_moment_of_start_up_exits_130_in_one_line(tmp_path, entry, ready, delay,
                                                               cold):
    if not Path(entry[0]).exists():
        pytest.skip(f"no {entry[0]}")
    shutil.copy(SHORT, tmp_path / "short.toml")
    env = _env()
    if cold:
        env["POSFORCE_CACHE_DIR"] = str(tmp_path / "cache")
    code, stderr = _interrupt_when(
        [*entry, "simulate", "--scenario", "short.toml", "--out", "out"], tmp_path, ready,
        env=env, delay=delay)
    assert code == 130, (code, stderr)
    line = _one_line(stderr)
    assert "interrupted" in line and "Exception ignored" not in stderr, stderr
    # nothing half-made: a recording left behind holds samples, no PNG is partial
    for rrd in (tmp_path / "out").glob("*.rrd") if (tmp_path / "out").exists() else ():
        assert read_recording(rrd)[0].size > 0, rrd
    assert not list(tmp_path.rglob("*.tmp"))


def test_sigint_while_the_figures_are_drawn_keeps_the_recordings_and_no_partial_png(tmp_path):
    shutil.copy(SHORT, tmp_path / "short.toml")
    out = tmp_path / "out"
    code, stderr = _interrupt_when(
        [*_MODULE, "simulate", "--scenario", "short.toml", "--out", "out",
         "--case", "nonadaptive"], tmp_path,
        lambda p: any(out.glob("fig2_platform_path*")) if out.exists() else False)
    assert code == 130, (code, stderr)
    line = _one_line(stderr)
    assert "interrupted" in line and "nonadaptive.rrd" in line, line
    t, signals, meta = read_recording(out / "nonadaptive.rrd")
    assert t.size == 201 and meta["extra"]["status"] == "completed"
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
    assert not list(out.glob(".*.tmp"))


def test_sigint_while_the_adaptive_run_integrates_keeps_series(tmp_path):
    # the first 0.5 s of simulated time hold most of the adaptive run's computing: the
    # runner must hand the recorder what it has integrated while it integrates. The
    # SIGINT comes 0.25 s after the file opens; the scenario's 2000 s keep the
    # integration going well beyond that (tests/data/interrupt_long.toml)
    shutil.copy(INTERRUPT_LONG, tmp_path / "interrupt.toml")
    path = tmp_path / "out" / "adaptive.rrd"
    code, stderr = _interrupt_when(
        [*_MODULE, "simulate", "--scenario", "interrupt.toml", "--out", "out", "--case",
         "adaptive", "--no-figures"], tmp_path, lambda p: partial_path(path).exists(),
        delay=0.25)
    assert code == 130, (code, stderr)
    line = _one_line(stderr)
    assert "interrupted" in line, line
    assert path.exists(), f"no recording kept: {line}"
    t, signals, meta = read_recording(path)
    print(f"SIGINT 0.25 s after the file opened: recorded up to t = {t[-1]:.3f} s")
    assert t.size > 1 and t[0] == 0.0 and t[-1] < 2000.0
    for name in ("e", "e_lambda", "phi", "a_hat", "V"):
        assert signals[name].shape[0] == t.size and np.all(np.isfinite(signals[name])), name
    assert meta["extra"]["status"] == "interrupted"

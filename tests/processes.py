"""Process and signal helpers for the tests: a ``posforce simulate`` killed while it records,
a process's state read from /proc, and Python's own SIGINT handling for a test that sends
itself a Ctrl-C."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path

from posforce.recording.paths import partial_path
from tests.test_cli import _children

DATA = Path(__file__).resolve().parent / "data"
GUARD = 300  # s: a guard against a hang, not a speed target


def alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (Linux /proc)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@dataclass
class RecordingCommand:
    """A running ``posforce simulate`` whose recording process has begun to write."""

    proc: subprocess.Popen
    path: Path  #: the recording's final name (``out/adaptive.rrd``)
    children: list[int] = field(default_factory=list)  #: the recording process, at least


@contextmanager
def recording_command(tmp_path: Path, env: dict[str, str] | None = None
                      ) -> Iterator[RecordingCommand]:
    """``posforce simulate`` of tests/data/interrupt_long.toml's adaptive case in
    ``tmp_path``, in a session of its own, handed over once its recording process has written to the
    partial recording (and 0.3 s more, so that the run is under way).  On leaving, the
    command and its child processes are killed if they are still alive."""
    shutil.copy(DATA / "interrupt_long.toml", tmp_path / "interrupt.toml")
    path = tmp_path / "out" / "adaptive.rrd"
    proc = subprocess.Popen(
        [sys.executable, "-m", "posforce", "simulate", "--scenario", "interrupt.toml",
         "--case", "adaptive", "--out", "out", "--no-figures"],
        cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True, start_new_session=True)
    run = RecordingCommand(proc, path)
    try:
        deadline = time.monotonic() + GUARD
        while not (partial_path(path).exists() and partial_path(path).stat().st_size > 0):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no recording in time"
            time.sleep(0.02)
        run.children = _children(proc.pid)
        assert run.children, "no recording process"
        time.sleep(0.3)
        yield run
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for c in run.children:
            if alive(c):
                with suppress(ProcessLookupError):
                    os.kill(c, signal.SIGKILL)


def wait_until_ended(pids: list[int], what: str) -> None:
    """Wait (at most :data:`GUARD` s) until none of ``pids`` is alive."""
    deadline = time.monotonic() + GUARD
    while any(alive(p) for p in pids):
        assert time.monotonic() < deadline, f"{what} did not end"
        time.sleep(0.02)


@contextmanager
def python_sigint() -> Iterator[None]:
    """Python's own SIGINT handling (``signal.default_int_handler``) for the block, then the
    disposition the process had before.

    Python installs its handler at start-up only if SIGINT is not ignored then, and a
    command started in the background by a shell without job control (``cmd &`` in a
    script, as CI runs and test-runner wrappers do) starts with SIGINT ignored: a test
    that sends itself a Ctrl-C would see none.
    """
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)


__all__ = ["GUARD", "RecordingCommand", "alive", "python_sigint", "recording_command",
           "wait_until_ended"]

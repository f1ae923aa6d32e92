"""The recording's own process: ``posforce simulate`` writes its ``.rrd`` files beside the run.

Importing Rerun (and pandas, which pyarrow loads on Rerun's first text) takes about
0.5 s, a quarter of a ``posforce simulate`` that takes 2 s.  The command therefore
starts one child process first thing, ``python -m posforce.recording.sink``, which
imports Rerun while the command itself imports python-control, SciPy and CasADi and
builds the diagrams and their engines (on a machine with a second core the two run
side by side), and hands it each recording's calls: :class:`RecordingProcess` is the
parent's end, :class:`RemoteRecorder` a recorder with the interface of
:class:`posforce.recording.writer.Recorder` whose calls become messages, and
:func:`serve` the child's loop, which makes them on real recorders.  The recorded
files are the same: the child runs the same :class:`~posforce.recording.writer.Recorder`.

Starting the process imports nothing but the standard library here (the command is
still importing; a Ctrl-C there must find the order of imports unchanged).
Messages are pickled tuples, each framed by its length, on the child's stdin; a
reader thread takes them in from the start, so the parent never waits on the pipe
while the child imports.  Nothing is answered until the end: :meth:`RecordingProcess.end`
closes the pipe and waits for the child to write everything it was handed, then
reads its one-line JSON status (the first error, and which files it kept).

What a Ctrl-C or a killed run leaves:

- the child runs in its own session: a Ctrl-C typed in the terminal reaches the
  command only, which finishes its recordings as it would in-process (their
  end-of-run data included) and waits for the child before it exits 130;
- the parent killed outright: the child reads the end of its stdin, closes every
  recording with all it was handed (no end-of-run data), and exits;
- the child killed: the parent notices at its next message or at the end and says so
  in one line (the run goes on; the command then exits 1) and removes what the child
  left half-written (``posforce simulate`` writes under temporary names).

A recording is created on its first sample, as in-process: a command that stops
before any sample (bad input, a Ctrl-C during the imports) kills the child, and no
file is left.  The Python API (:func:`posforce.simulate` with
:func:`~posforce.recording.writer.open_recording`) records in-process.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import signal
import struct
import subprocess
import sys
from collections.abc import Callable, Mapping
from pathlib import Path

from ..errors import RecordingError
from ..interrupts import sigint_deferred
from .paths import free_path, partial_path

#: the frame header: the pickled message's length
_HEADER = struct.Struct("<Q")
#: how long :meth:`RecordingProcess.end` waits for the child to write what it holds (s)
END_TIMEOUT = 120.0


def _default_notify(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _first_line(exc: BaseException) -> str:
    """An exception as one line: its message's first line, or its type's name."""
    lines = str(exc).splitlines()
    return lines[0] if lines else type(exc).__name__


class RecordingProcess:
    """The parent's end of the recording process (started by the constructor).

    Parameters
    ----------
    notify : called with a one-line message when the child is found gone.
    python : the interpreter of the child (default: this one).
    """

    def __init__(self, notify: Callable[[str], None] | None = None,
                 python: str | None = None) -> None:
        self.notify = notify or _default_notify
        env = dict(os.environ)
        # Rerun's own log lines (a file it cannot write: several ERROR lines) are not the
        # command's one line: the recorder reports the failure itself
        env.setdefault("RUST_LOG", "off")
        self.proc = subprocess.Popen(
            [python or sys.executable, "-m", "posforce.recording.sink"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None, env=env,
            start_new_session=True,  # a Ctrl-C in the terminal reaches the command only
        )
        self.recorders: list[RemoteRecorder] = []
        #: the first failure (the child gone, or its error), one line; None while all is well
        self.error: str | None = None
        #: whether ``notify`` has said it already (the child found gone during the run)
        self.notified = False
        self._ended = False

    def send(self, *message) -> None:
        """Hand the child one message (a Ctrl-C meanwhile waits until it is whole)."""
        if self.error is not None or self._ended:
            return
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        with sigint_deferred():
            try:
                self.proc.stdin.write(_HEADER.pack(len(data)))
                self.proc.stdin.write(data)
                self.proc.stdin.flush()
            except (BrokenPipeError, OSError, ValueError) as exc:
                self._lost(exc)

    def _lost(self, exc: BaseException | None = None) -> None:
        code = self.proc.poll()
        why = f"exit status {code}" if code is not None else type(exc).__name__
        self.error = (f"the recording process ended early ({why}): no recording of this run "
                      "is kept")
        self.notified = True
        self.notify(self.error)

    def open(self, path: str | os.PathLike, case: str, static: Mapping, *,
             force: bool = False, notify: Callable[[str], None] | None = None,
             **options) -> RemoteRecorder:
        """A recorder of one run to ``path`` (see
        :func:`posforce.recording.writer.open_recording`), written by the child."""
        recorder = RemoteRecorder(self, len(self.recorders), path, case, static, force=force,
                                  notify=notify or self.notify, **options)
        self.recorders.append(recorder)
        return recorder

    def end(self, timeout: float = END_TIMEOUT) -> str | None:
        """Let the child write everything it was handed and exit; returns the first
        failure as one line, or None.

        A child that holds no sample (nothing was recorded) is killed instead: there is
        nothing to wait for.  Called more than once, it returns the same.
        """
        if self._ended:
            return self.error
        self._ended = True
        proc = self.proc
        if not any(r.samples for r in self.recorders):
            proc.kill()
            proc.wait()
            proc.stdin.close()
            proc.stdout.close()
            return self.error
        with sigint_deferred():  # a Ctrl-C now takes effect once the files are whole
            try:  # communicate closes the child's stdin: the child's end of input
                out, _ = proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
                self.error = self.error or f"the recording process did not end in {timeout:g} s"
            if self.error is None:
                try:
                    status = json.loads(out.decode().strip().splitlines()[-1])
                except (ValueError, IndexError):
                    status = {"error": f"the recording process ended with status {proc.returncode} "
                                       "and no status"}
                self.error = status.get("error")
            if self.error is not None and proc.returncode != 0:
                self._remove_partial()
        return self.error

    def _remove_partial(self) -> None:
        """Remove what a recording process that died (or failed) left half-written."""
        for recorder in self.recorders:
            if recorder.partial:
                partial_path(recorder.path).unlink(missing_ok=True)


class RemoteRecorder:
    """A recorder whose calls the recording process makes (see the module docstring).

    The same interface and checks as :class:`posforce.recording.writer.Recorder`:
    ``log_segment``, ``send_pending``, ``finish``, ``close``, ``path``, ``kept``,
    ``segments``, ``samples``.
    """

    def __init__(self, sink: RecordingProcess, rid: int, path: str | os.PathLike, case: str,
                 static: Mapping, *, force: bool = False,
                 notify: Callable[[str], None] | None = None, **options) -> None:
        self.sink, self.rid, self.case = sink, rid, case
        #: written under a temporary name, renamed when closed (posforce simulate)
        self.partial = bool(options.get("partial", False))
        notify = notify or sink.notify
        requested = Path(path)
        self.path = free_path(requested, force)
        if self.path != requested:
            notify(f"{requested} exists: recording to {self.path} (use --force to overwrite)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.segments = 0
        self.samples = 0
        self.finished = False
        self._closed = False
        self._t_last = -math.inf
        # the child picked no name of its own: this one is free (or to be overwritten)
        sink.send("open", rid, str(self.path), case, dict(static), dict(options, force=True))

    @property
    def kept(self) -> bool:
        """Whether the run leaves a file: the child creates it with the first sample."""
        return self.samples > 0 and self.sink.error is None

    def log_segment(self, t, signals: Mapping) -> None:
        """Record one segment: ``t`` (N,) seconds, signals (N, dim) as in the data contract."""
        if self._closed:
            raise RuntimeError(f"recording {self.path} is closed")
        from .schema import checked_segment  # numpy: the command has it by now

        with sigint_deferred():  # a Ctrl-C meanwhile takes effect once it is handed over
            t, sig = checked_segment(t, signals, self._t_last)
            if t.size == 0:
                return
            self._t_last = float(t[-1])
            self.segments += 1
            self.samples += t.size
            self.sink.send("segment", self.rid, t, sig)

    def send_pending(self) -> None:
        """Have the child send what it holds of this recording."""
        if not self._closed:
            self.sink.send("send", self.rid)

    def finish(self, extra: Mapping | None = None) -> Path:
        """The end-of-run data (``/meta/extra``), then the file closed (by the child)."""
        if self._closed:
            raise RuntimeError(f"recording {self.path} is closed")
        self.sink.send("finish", self.rid, dict(extra or {}))
        self.finished = self._closed = True
        return self.path

    def close(self) -> None:
        """Close the file without end-of-run data (if ``finish`` was not called)."""
        if not self._closed:
            self._closed = True
            self.sink.send("close", self.rid)

    def __enter__(self) -> RemoteRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


# ------------------------------------------------------------------- the child


def _failure(op: str, exc: BaseException) -> str:
    """The status line of a failed call: a RecordingError's own words (it names the
    file), else the call and the exception."""
    if isinstance(exc, RecordingError):
        return _first_line(exc)
    return f"recording {op}: {_first_line(exc)}"


def _read_frames(stream, put) -> None:
    """The reader thread: every whole frame of ``stream`` to ``put``, then None."""
    try:
        while True:
            head = stream.read(_HEADER.size)
            if len(head) < _HEADER.size:
                break
            (n,) = _HEADER.unpack(head)
            body = stream.read(n)
            if len(body) < n:  # the parent died while writing it: dropped
                break
            put(body)
    finally:
        put(None)


def serve(stream=None, out=None) -> int:
    """The child's loop: read the messages, make the calls, write the status; exit status."""
    import queue
    import threading

    stream = stream or sys.stdin.buffer
    out = out or sys.stdout
    frames: queue.SimpleQueue = queue.SimpleQueue()
    threading.Thread(target=_read_frames, args=(stream, frames.put), daemon=True).start()

    from .writer import open_recording  # Rerun: imported while the parent works

    recorders: dict = {}
    unsent: set = set()
    error = None
    while (body := frames.get()) is not None:
        op, rid, *rest = pickle.loads(body)
        try:
            if op == "open":
                path, case, static, options = rest
                # sent when this process has caught up with the run (below), not by the clock
                options.setdefault("send_every", math.inf)
                recorders[rid] = open_recording(path, case, static, notify=_default_notify,
                                                **options)
            elif rid not in recorders:  # its opening failed: reported already
                continue
            elif op == "segment":
                recorders[rid].log_segment(*rest)
                unsent.add(rid)
            elif op == "send":
                recorders[rid].send_pending()
            elif op == "finish":
                recorders[rid].finish(rest[0])
            elif op == "close":
                recorders[rid].close()
        except Exception as exc:  # the first failure is the status; the others go on
            error = error or _failure(op, exc)
            rec = recorders.pop(rid, None)
            if rec is not None:  # e.g. a full disk: nothing half-made is left
                rec.discard()
        if frames.empty():  # caught up with the run: what it handed over goes to disk
            for rid in unsent & recorders.keys():
                try:
                    recorders[rid].send_pending()
                except Exception as exc:
                    error = error or _failure("send", exc)
                    recorders.pop(rid).discard()
            unsent.clear()
    for rec in recorders.values():  # the end (or the parent gone): all it was handed
        try:
            rec.close()
        except Exception as exc:
            error = error or _failure("close", exc)
    kept = {str(rec.path): rec.kept for rec in recorders.values()}
    try:
        out.write(json.dumps({"error": error, "kept": kept}) + "\n")
        out.flush()
    except (BrokenPipeError, OSError, ValueError):  # the parent is gone (killed): the
        pass  # files are closed and renamed all the same; nobody waits for the status
    return 0 if error is None else 1


def main() -> None:
    """The child: serve, then exit at once (the files are closed and the status written:
    the interpreter's teardown of Rerun, pyarrow and pandas would only delay the parent,
    which waits for this exit)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when it ends
    code = serve()
    try:
        sys.stderr.flush()
    except OSError:
        pass
    os._exit(code)


__all__ = ["END_TIMEOUT", "RecordingProcess", "RemoteRecorder", "serve"]


if __name__ == "__main__":
    main()

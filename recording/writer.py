"""Record a run to a Rerun ``.rrd`` file (and optionally stream it to a viewer).

A run is recorded segment by segment (see :mod:`posforce.simulation.metrics` for the signals);
:class:`Recorder` writes the segments with ``send_columns`` on the timeline
``sim_time`` (a duration, seconds) and flushes the file after each send.  It sends
the first segment at once and then what has come in at most every ``send_every``
seconds of wall time (0.25 s by default: each send costs a few milliseconds
whatever its length, so a fast run sent segment by segment would spend most of its
time recording), and everything pending when it is finished or closed.  A run
stopped midway by Ctrl-C therefore leaves a readable file with every segment it
handed over (a Ctrl-C during a send, or while the recording is set up or closed,
takes effect once that is done); a process killed outright loses at most the last
``send_every`` seconds.  The file (and the stream to a viewer) is
created with the first sample, the static data first: a run closed before its first
sample leaves no file.  :func:`posforce.recording.reader.read_recording` reads it
back.  With ``connect`` (or ``spawn``) the same data also streams to a Rerun viewer;
a viewer that is not there, or goes away, costs one line on stderr and the file is
written regardless.

The entity paths are listed in :mod:`posforce.recording.schema`.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import socket
import sys
import time
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rerun as rr

from ..errors import RecordingError
from ..interrupts import sigint_deferred
from .blueprint import build_blueprint
from .paths import (  # noqa: F401 (free_suffix, with_suffix: re-exported)
    finish_output,
    free_path,
    free_suffix,
    partial_path,
    with_suffix,
)
from .schema import (
    _PALETTE,
    _SERIES_COLOURS,
    _SERIES_NAMES,
    _VECTOR_NAMES,
    APPLICATION_ID,
    DRAWING_POINTS,
    FORMAT_VERSION,
    OPTIONAL_VECTOR_ENTITIES,
    SCALAR_ENTITIES,
    TIMELINE,
    VECTOR_ENTITIES,
    adaptation_entities,
    checked_segment,
    jsonable,
)
from .world import World

# ----------------------------------------------------------------------- streaming


def viewer_url(connect: str | int) -> tuple[str, str, int]:
    """Normalize ``connect`` (a URL, ``host:port`` or a port) to (url, host, port)."""
    text = str(connect).strip()
    if text.isdigit():
        host, port = "127.0.0.1", int(text)
    else:
        if "://" not in text:
            text = "rerun+http://" + text
        parts = urlsplit(text)
        host = parts.hostname or "127.0.0.1"
        port = parts.port or 9876
    return f"rerun+http://{host}:{port}/proxy", host, port


def viewer_listening(host: str, port: int, timeout: float = 0.3) -> bool:
    """True when something accepts TCP connections at host:port."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def _default_notify(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _first_line(exc: BaseException) -> str:
    lines = str(exc).splitlines()
    return lines[0] if lines else type(exc).__name__


def _why(path: Path, exc: BaseException) -> str:
    """Why a file could not be written: Rerun's writer thread says only that it stopped;
    a full disk is named when it is one."""
    try:
        st = os.statvfs(path.parent)
        if st.f_bavail * st.f_frsize < (1 << 20):
            return "No space left on device"
    except (OSError, AttributeError):
        pass
    return _first_line(exc)



def _markdown(case: str, static: Mapping) -> str:
    lines = [f"# posforce run: {case}", ""]
    params = static.get("params") or {}
    if params:
        lines += ["## Parameters", "", "| name | value |", "| --- | --- |"]
        lines += [f"| {k} | {jsonable(v)} |" for k, v in params.items()]
        lines.append("")
    for key in ("r", "l"):
        if key in static and key not in params:
            lines.append(f"- {key} = {static[key]}")
    gains = static.get("gains") or {}
    if gains:
        lines += ["## Gains", "", "| gain | value |", "| --- | --- |"]
        lines += [f"| {k} | {jsonable(v)} |" for k, v in gains.items()]
        lines.append("")
    lines += ["## Unknown parameters", "", ", ".join(static.get("unknowns") or []) or "none", ""]
    versions = static.get("versions") or {}
    if versions:
        lines += ["## Versions", "", "| package | version |", "| --- | --- |"]
        lines += [f"| {k} | {v} |" for k, v in versions.items()]
    return "\n".join(lines)


# ------------------------------------------------------------------------ recorder


class Recorder:
    """One run recorded to an ``.rrd`` file through its own ``RecordingStream``.

    Use :func:`open_recording` to make one.  ``path`` is the file actually written
    (a new name is chosen when the requested one exists and ``force`` is false).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        case: str,
        static: Mapping,
        *,
        spawn: bool = False,
        connect: str | int | None = None,
        force: bool = False,
        rate_3d: float | None = 30.0,
        force_scale: float | None = None,
        notify: Callable[[str], None] | None = None,
        send_every: float = 0.25,
        partial: bool = False,
    ) -> None:
        self.notify = notify or _default_notify
        self.case = case
        self.static = dict(static)
        requested = Path(path)
        self.path = free_path(requested, force)
        if self.path != requested:
            self.notify(f"{requested} exists: recording to {self.path} (use --force to overwrite)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        #: the file written: ``path``, or with ``partial`` its temporary name
        #: (:func:`posforce.recording.paths.partial_path`), renamed to ``path`` (and its
        #: claim dropped) when the recording is closed
        self.file = partial_path(self.path) if partial else self.path
        self.unknowns = list(self.static.get("unknowns") or [])
        self.rate_3d = rate_3d
        #: wall seconds between two sends of pending segments (0: every segment at once)
        self.send_every = float(send_every)
        self._pending: list[tuple[np.ndarray, dict]] = []
        self._last_send = -math.inf
        params = self.static.get("params") or {}
        self.r = float(self.static.get("r", params.get("r", 0.1)))
        self.l = float(self.static.get("l", params.get("l", 0.3)))
        self.d = float(params.get("d", 0.1))
        if force_scale is None:
            force_scale = float(self.static.get("force_scale", 0.05))
        self.force_scale = force_scale
        self.streaming_url: str | None = None
        self.segments = 0
        self.samples = 0
        self.finished = False
        self._closed = False
        self.world = World(self.r, self.l, self.d, force_scale, rate_3d)
        self._t_last = -math.inf
        self._warned_ahat = False
        self._viewer_lost = False

        self.rec: rr.RecordingStream | None = None
        self._created = False
        try:
            # a Ctrl-C arriving while the stream and its sinks are set up takes effect
            # once they are consistent (a RecordingStream interrupted inside its
            # constructor has no ``inner`` and fails again when collected); what was set
            # up is then taken down and the file removed
            # Rerun stores float32: a finite but absurd input (an amplitude of 1e300) is
            # stored as inf, without a warning on the command's stderr
            with sigint_deferred(), np.errstate(over="ignore", invalid="ignore"):
                self._open(case, params, spawn, connect)
        except BaseException:
            self._discard()
            raise
        # a script that ends without closing its recorder (an uncaught Ctrl-C included)
        # still writes what it handed over
        atexit.register(self.close)

    def _open(self, case: str, params: Mapping, spawn: bool, connect) -> None:
        """The stream, with its static data held in memory until the first sample."""
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        height = max(2 * self.r, float(params.get("l1", 0.9)) + float(params.get("l2", 1.0)))
        self.blueprint = build_blueprint(self.unknowns, self.static.get("desired_path"), height)
        self.streaming_url = self._viewer_sink(spawn, connect)
        self.rec.send_recording_name(f"posforce {case}")
        self._log_static()
        self.world.log_static(self.rec, self.static.get("desired_path"))

    def _attach(self) -> None:
        """Create the file (and the viewer's stream) on the first sample.

        A new stream keeps what is logged in memory until it has sinks; setting them
        sends the static data first, so the file is complete from its first sample
        on, and a run that stops before it has any sample leaves no file at all.
        """
        sinks = [rr.FileSink(str(self.file))]
        self._created = True
        if self.streaming_url is not None:
            sinks.append(rr.GrpcSink(self.streaming_url))
        try:
            self.rec.set_sinks(*sinks, default_blueprint=self.blueprint)
        except RuntimeError as exc:  # e.g. "Failed to write: No space left on device"
            raise RecordingError(f"cannot write {self.path} ({_why(self.path, exc)})"
                                 ) from None

    def _discard(self) -> None:
        """Take down a stream whose set-up did not complete, and remove its file."""
        self._closed = True
        rec = self.rec
        if rec is not None:
            try:
                rec.disconnect()
            except Exception:  # best effort: the set-up already failed
                pass
        if self._created:
            self.file.unlink(missing_ok=True)

    @property
    def kept(self) -> bool:
        """Whether the run left a file: a run closed before its first sample leaves none."""
        return self._created and (self.path.exists() or self.file.exists())

    def _flush(self, timeout_sec: float = 1e38) -> None:
        """Flush to the file; a viewer that goes away costs one notice, not the run.

        When the gRPC sink fails, flush raises (every time, from then on) but the file
        sink keeps receiving everything: the file of a run whose viewer was killed
        midway reads back complete.
        """
        try:
            self.rec.flush(timeout_sec=timeout_sec)
        except RuntimeError as exc:
            if self._viewer_lost:
                return
            if self.streaming_url is None:  # the file sink failed (e.g. a full disk)
                raise RecordingError(f"cannot write {self.path} ({_why(self.path, exc)})"
                                     ) from None
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.notify(
                f"lost the Rerun viewer at {self.streaming_url} ({first}): "
                f"recording to {self.path} only"
            )
            self.streaming_url = None
            self._viewer_lost = True

    # -- setup ----------------------------------------------------------------

    def _viewer_sink(self, spawn: bool, connect) -> str | None:
        if connect is not None:
            url, host, port = viewer_url(connect)
            if viewer_listening(host, port):
                return url
            self.notify(f"no Rerun viewer at {url}: recording to {self.path} only")
            return None
        if not spawn:
            return None
        port = 9876
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        if viewer_listening("127.0.0.1", port):
            return url  # a viewer already runs there: use it
        if sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        ):
            self.notify(f"no display for a Rerun viewer: recording to {self.path} only")
            return None
        try:
            self.rec.spawn(port=port, connect=False)
        except Exception as exc:  # any failure: carry on with the file only
            self.notify(f"could not start a Rerun viewer ({exc}): recording to {self.path} only")
            return None
        if not viewer_listening("127.0.0.1", port, timeout=1.0):
            self.notify(f"the Rerun viewer did not start: recording to {self.path} only")
            return None
        return url

    def _log_static(self) -> None:
        rec, st = self.rec, self.static
        meta = {k: v for k, v in st.items() if k not in ("desired_path", "extra")}
        meta.update(
            case=self.case,
            format_version=FORMAT_VERSION,
            force_scale=self.force_scale,
            rate_3d=self.rate_3d,
            timeline=TIMELINE,
        )
        rec.log(
            "/meta/static",
            rr.TextDocument(json.dumps(jsonable(meta), indent=1), media_type="text/plain"),
            static=True,
        )
        rec.log(
            "/meta/parameters",
            rr.TextDocument(_markdown(self.case, st), media_type="text/markdown"),
            static=True,
        )
        rec.log(
            "/meta/scenario",
            rr.TextDocument(str(st.get("scenario_text", "")), media_type="text/plain"),
            static=True,
        )
        for path, name in _SERIES_NAMES.items():
            rec.log(path, rr.SeriesLines(names=name, colors=_SERIES_COLOURS[path]), static=True)
        for i, path in enumerate(adaptation_entities(self.unknowns)):
            colour = _PALETTE[(i + 2) % len(_PALETTE)]
            rec.log(path, rr.SeriesLines(names=path.rsplit("/", 1)[1], colors=colour), static=True)
        for path, name in VECTOR_ENTITIES.items():
            rec.log(path, rr.SeriesLines(names=_VECTOR_NAMES[name]), static=True)

    def log_segment(self, t, signals: Mapping[str, np.ndarray]) -> None:
        """Record one segment: ``t`` (N,) seconds, signals (N, dim) as in the data contract."""
        if self._closed:
            raise RuntimeError(f"recording {self.path} is closed")
        with sigint_deferred():  # a Ctrl-C meanwhile takes effect once it is held
            t, sig = checked_segment(t, signals, self._t_last)
            n = t.size
            if n == 0:
                return
            self._pending.append((t, sig))
            self._t_last = float(t[-1])
            self.segments += 1
            self.samples += n
        if time.perf_counter() - self._last_send >= self.send_every:
            self.send_pending()

    def send_pending(self) -> None:
        """Send the segments logged since the last send, as one, and flush the file.

        A Ctrl-C arriving meanwhile takes effect once they are on disk.
        """
        if not self._pending:
            return
        with sigint_deferred():
            pending, self._pending = self._pending, []
            if len(pending) == 1:
                t, sig = pending[0]
            else:
                t = np.concatenate([p[0] for p in pending])
                sig = {k: np.concatenate([p[1][k] for p in pending]) for k in pending[0][1]
                       if all(k in p[1] for p in pending)}
            if not self._created:
                self._attach()
            self._send(t, sig)
        self._last_send = time.perf_counter()

    def _send(self, t: np.ndarray, sig: Mapping[str, np.ndarray]) -> None:
        # Rerun stores float32: a finite but absurd value (a state of 1e300 before a run
        # diverges) is stored as inf, without a warning on the command's stderr
        with np.errstate(over="ignore", invalid="ignore"):
            self._send_columns(t, sig)

    def _send_columns(self, t: np.ndarray, sig: Mapping[str, np.ndarray]) -> None:
        rec = self.rec
        idx = [rr.TimeColumn(TIMELINE, duration=t)]
        for path, (name, col) in SCALAR_ENTITIES.items():
            if name in sig and sig[name].shape[1] > col:
                rec.send_columns(
                    path, indexes=idx, columns=rr.Scalars.columns(scalars=sig[name][:, col])
                )
        ahat = sig.get("a_hat")
        if ahat is not None and ahat.shape[1]:
            names = list(self.unknowns)
            if len(names) != ahat.shape[1]:
                if not self._warned_ahat:
                    self.notify(
                        f"a_hat has {ahat.shape[1]} columns but unknowns are {names}: "
                        "recording them as a0_hat, a1_hat, ..."
                    )
                    self._warned_ahat = True
                names = [f"a{i}" for i in range(ahat.shape[1])]
            for i, name in enumerate(names):
                rec.send_columns(
                    f"/adaptation/{name}_hat",
                    indexes=idx,
                    columns=rr.Scalars.columns(scalars=ahat[:, i]),
                )
        for path, name in VECTOR_ENTITIES.items():
            if name in sig and sig[name].shape[1]:
                rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=sig[name]))
        named = self.__dict__.setdefault("_optional_named", set())
        for path, name in OPTIONAL_VECTOR_ENTITIES.items():  # with actuator limits only
            if name in sig and sig[name].shape[1]:
                if path not in named:
                    rec.log(path, rr.SeriesLines(names=_VECTOR_NAMES[name]), static=True)
                    named.add(path)
                rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=sig[name]))
        if all(p in sig for p in DRAWING_POINTS) and "q" in sig:
            self.world.log(self.rec, t, sig)
        # make the segment durable before returning (readable file if the run stops here)
        self._flush()

    # -- end ------------------------------------------------------------------

    def finish(self, extra: Mapping | None = None) -> Path:
        """Log the end-of-run data (``/meta/extra``), flush and close the file."""
        if self._closed:
            raise RuntimeError(f"recording {self.path} is closed")
        data = dict(extra or {})
        with sigint_deferred():
            self.send_pending()
            if "unilateral_events" in data:  # a unilateral floor: its events (/events)
                self._log_events(data)
            self.rec.log(
                "/meta/extra",
                rr.TextDocument(json.dumps(jsonable(data), indent=1), media_type="text/plain"),
                static=True,
            )
            self.finished = True
            self.close()
        return self.path

    def _log_events(self, data: Mapping) -> None:
        """Every lift-off and landing of a unilateral floor as a text log on ``/events`` at
        its time, and a last entry at the run's end with their count."""
        for ev in data["unilateral_events"]:
            self.rec.set_time(TIMELINE, duration=float(ev["t"]))
            speed = ev.get("normal_velocity")
            text = ev["kind"] + ("" if speed is None else f" (normal velocity {speed:.6g} m/s)")
            self.rec.log("/events", rr.TextLog(f"{text} at t = {ev['t']:.9g} s"))
        self.rec.set_time(TIMELINE, duration=float(data.get("t_end", 0.0)))
        self.rec.log("/events", rr.TextLog(f"{data.get('lift_offs', 0)} lift-offs, "
                                           f"{data.get('landings', 0)} landings"))

    def close(self) -> None:
        """Flush and close the sinks (without end-of-run data if ``finish`` was not called).

        A recording closed before its first sample (a run that failed or was stopped
        before it computed anything) holds nothing worth keeping: its file is removed,
        so that it does not push the next run onto a new name.
        """
        if self._closed:
            return
        atexit.unregister(self.close)
        with sigint_deferred():
            try:
                self.send_pending()
            finally:
                self._closed = True
            failed = None
            if self._created:
                try:
                    self._flush(timeout_sec=10.0)
                except Exception as exc:
                    if self.streaming_url is None:  # the file itself (e.g. a full disk)
                        failed = exc
                    else:  # a stuck viewer must not lose the file
                        self.notify(f"flushing the recording failed ({_first_line(exc)})")
            self.rec.disconnect()
            if failed is not None:  # nothing half-made is left
                self._discard()
                if isinstance(failed, RecordingError):
                    raise failed
                raise RecordingError(f"cannot write {self.path} ({_why(self.path, failed)})")
            if self._created and self.file != self.path:
                finish_output(self.file, self.path)

    def discard(self) -> None:
        """Close without keeping anything: the recording's file is removed (a recording
        that failed midway, e.g. on a full disk, leaves nothing half-made)."""
        if not self._closed:
            atexit.unregister(self.close)
        self._discard()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


def open_recording(
    path: str | os.PathLike,
    case: str,
    static: Mapping,
    spawn: bool = False,
    connect: str | int | None = None,
    force: bool = False,
    **options,
) -> Recorder:
    """A recorder of one run to ``path`` (a new name if it exists and not ``force``).

    The static data is logged at once and written, with the file, on the first sample.

    ``spawn`` starts a viewer (port 9876) and streams to it too; ``connect`` (URL,
    ``host:port`` or port) streams to a running viewer, after checking that something
    listens there (if not: one line on stderr, and the file only).  ``options`` go to
    :class:`Recorder` (``rate_3d``, ``force_scale``, ``notify``).  The returned
    recorder's ``path`` is the file written.
    """
    return Recorder(path, case, static, spawn=spawn, connect=connect, force=force, **options)

"""Record a run to a Rerun ``.rrd`` file (and optionally stream it to a viewer).

A run is recorded segment by segment (see :mod:`blocks.summary` for the signals);
:class:`Recorder` writes each segment with ``send_columns`` on the timeline
``sim_time`` (a duration, seconds) and flushes the file after every segment, so a
run stopped midway (Ctrl-C included) leaves a readable file up to its last
completed segment (a Ctrl-C during a segment takes effect once the segment is
written).  :func:`blocks.inspect.read_recording` reads it back.  With ``connect``
(or ``spawn``) the same data also streams to a Rerun viewer; a viewer that is not
there, or goes away, costs one line on stderr and the file is written regardless.

Entity paths
------------
Time series (one ``Scalars`` per entity, one row per sample):

====================================  ==========================================
``/errors/e1``, ``/errors/e2``,       position errors e = zeta - zeta_d
``/errors/e3``
``/force/lambda``                     contact force lambda_h [N]
``/force/lambda_d``                   desired force lambda_d [N]
``/force/error``                      force error e_lambda = lambda_h - lambda_d [N]
``/constraint/phi``                   holonomic constraint phi [m]
``/adaptation/<name>_hat``            estimate of each unknown (e.g. ``/adaptation/b_hat``);
                                      adaptive case only (``a0_hat``, ``a1_hat``... if a_hat
                                      and the unknowns differ in length)
``/control/tau_l``, ``/control/tau_r``,  torques u [N m]
``/control/tau_1``, ``/control/tau_2``
``/control/u_f``                      force-control signal u_f [N]
``/lyapunov/V``                       Lyapunov function V [J]
``/signals/q``, ``/signals/dw``,      the remaining signals of the data contract, whole
``/signals/zeta``, ``/signals/zeta_d``,  vectors (several scalars per row); not plotted,
``/signals/u_p``                      kept so the recording round-trips every signal
====================================  ==========================================

3D scene (world frame, z up, ``ViewCoordinates.RIGHT_HAND_Z_UP``; decimated to at
most ``rate_3d`` samples per second, default 30 Hz, plus the last sample of each
segment):

====================================  ==========================================
``/world``                            view coordinates (static)
``/world/platform``                   LineStrips3D: platform outline and heading arrow
``/world/wheels``                     LineStrips3D: both wheels (circles of radius r centred
                                      at p_wheel_left/right, in the heading plane), the axle,
                                      and a spoke per wheel turning with phi_l/phi_r
``/world/link1``                      LineStrips3D: p_base -> p_hinge
``/world/link2``                      LineStrips3D: p_hinge -> p_tip
``/world/tip``                        Points3D: p_tip
``/world/force``                      Arrows3D at p_tip, vector (0, 0, lambda_h * force_scale)
``/world/desired_path``               LineStrips3D (static): desired xi_1 path at z = 0
``/world/guidance_path``              LineStrips3D: one short strip per 3D sample, from the
                                      previous guidance point zeta[:2] to the current one
                                      (z = 0); the blueprint shows it from t = 0 up to the
                                      time cursor, i.e. the path travelled so far
====================================  ==========================================

Static documents (``TextDocument``, static):

====================================  ==========================================
``/meta/parameters``                  markdown: case, parameters, gains, unknowns, versions
``/meta/scenario``                    the scenario text
``/meta/static``                      JSON of the static metadata (all but desired_path)
``/meta/extra``                       JSON of the end-of-run data given to ``finish``
                                      (integration_wall_s, rhs_evaluations, status, ...);
                                      absent when the process ended before ``finish``
====================================  ==========================================

The file also carries a blueprint: the 3D view (tabs with the parameter and scenario
documents) beside a column of time-series views for /errors, /force, /constraint,
/adaptation, /control and /lyapunov.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import sys
import threading
import uuid
from collections.abc import Callable, Mapping
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

APPLICATION_ID = "posforce"
TIMELINE = "sim_time"
FORMAT_VERSION = 1

#: scalar entities: entity path -> (signal, column)
SCALAR_ENTITIES: dict[str, tuple[str, int]] = {
    "/errors/e1": ("e", 0),
    "/errors/e2": ("e", 1),
    "/errors/e3": ("e", 2),
    "/force/lambda": ("lambda_h", 0),
    "/force/lambda_d": ("lambda_d", 0),
    "/force/error": ("e_lambda", 0),
    "/constraint/phi": ("phi", 0),
    "/control/tau_l": ("u", 0),
    "/control/tau_r": ("u", 1),
    "/control/tau_1": ("u", 2),
    "/control/tau_2": ("u", 3),
    "/control/u_f": ("u_f", 0),
    "/lyapunov/V": ("V", 0),
}

#: whole-vector entities: entity path -> signal (several scalars per row)
VECTOR_ENTITIES: dict[str, str] = {
    "/signals/q": "q",
    "/signals/dw": "dw",
    "/signals/zeta": "zeta",
    "/signals/zeta_d": "zeta_d",
    "/signals/u_p": "u_p",
}

#: the 3D entities
WORLD_ENTITIES: list[str] = [
    "/world/platform",
    "/world/wheels",
    "/world/link1",
    "/world/link2",
    "/world/tip",
    "/world/force",
    "/world/desired_path",
    "/world/guidance_path",
]

META_ENTITIES: list[str] = ["/meta/parameters", "/meta/scenario", "/meta/static", "/meta/extra"]

#: drawing points needed for the 3D scene
DRAWING_POINTS = ("p_centre", "p_base", "p_hinge", "p_tip", "p_wheel_left", "p_wheel_right")

_SERIES_NAMES = {
    "/errors/e1": "e1",
    "/errors/e2": "e2",
    "/errors/e3": "e3",
    "/force/lambda": "lambda_h",
    "/force/lambda_d": "lambda_d",
    "/force/error": "e_lambda",
    "/constraint/phi": "phi",
    "/control/tau_l": "tau_l",
    "/control/tau_r": "tau_r",
    "/control/tau_1": "tau_1",
    "/control/tau_2": "tau_2",
    "/control/u_f": "u_f",
    "/lyapunov/V": "V",
}

_PALETTE = [
    [66, 135, 245],  # blue
    [245, 150, 40],  # orange
    [80, 200, 100],  # green
    [230, 60, 60],  # red
    [180, 110, 230],  # purple
    [170, 170, 170],  # grey
]
_SERIES_COLOURS = {
    "/errors/e1": _PALETTE[0],
    "/errors/e2": _PALETTE[1],
    "/errors/e3": _PALETTE[2],
    "/force/lambda": _PALETTE[3],
    "/force/lambda_d": _PALETTE[5],
    "/force/error": _PALETTE[4],
    "/constraint/phi": _PALETTE[4],
    "/control/tau_l": _PALETTE[0],
    "/control/tau_r": _PALETTE[1],
    "/control/tau_1": _PALETTE[2],
    "/control/tau_2": _PALETTE[3],
    "/control/u_f": _PALETTE[4],
    "/lyapunov/V": _PALETTE[2],
}

_VECTOR_NAMES = {
    "q": ["x", "y", "theta", "phi_l", "phi_r", "q1", "q2"],
    "dw": ["dw1", "dw2", "dw3", "dw4"],
    "zeta": ["xi1_x", "xi1_y", "q1"],
    "zeta_d": ["xi1_x_d", "xi1_y_d", "q1_d"],
    "u_p": ["u_p1", "u_p2", "u_p3", "u_p4"],
}

_COLOURS = {
    "platform": [110, 150, 200],
    "wheels": [200, 200, 200],
    "link1": [240, 140, 40],
    "link2": [240, 180, 60],
    "tip": [230, 60, 60],
    "force": [60, 210, 90],
    "desired_path": [90, 140, 255],
    "guidance_path": [255, 220, 60],
}


_RECORDED = {
    *(name for name, _ in SCALAR_ENTITIES.values()),
    *VECTOR_ENTITIES.values(),
    *DRAWING_POINTS,
    "a_hat",
}


@contextmanager
def _sigint_deferred():
    """Hold a SIGINT back until the block is done, then raise KeyboardInterrupt.

    Only in the main thread and only when Python's default handler is installed
    (someone else's handler is left alone).
    """
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield
        return
    caught: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if caught:
        raise KeyboardInterrupt


def adaptation_entities(unknowns) -> list[str]:
    """``/adaptation/<name>_hat`` for each unknown."""
    return [f"/adaptation/{name}_hat" for name in (unknowns or [])]


def entity_paths(unknowns=()) -> list[str]:
    """Every entity a complete recording holds, sorted (``/meta/extra`` included)."""
    paths = [*SCALAR_ENTITIES, *VECTOR_ENTITIES, *WORLD_ENTITIES, *META_ENTITIES, "/world"]
    return sorted(paths + adaptation_entities(unknowns))


# --------------------------------------------------------------------------- files


def free_path(path: str | os.PathLike, force: bool = False) -> Path:
    """``path`` itself if it does not exist or ``force``, else ``stem-1.rrd``, ``stem-2.rrd``..."""
    path = Path(path)
    if force or not path.exists():
        return path
    k = 1
    while True:
        candidate = path.with_name(f"{path.stem}-{k}{path.suffix}")
        if not candidate.exists():
            return candidate
        k += 1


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


# ------------------------------------------------------------------------- helpers


def _jsonable(value):
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return str(value)


def _markdown(case: str, static: Mapping) -> str:
    lines = [f"# posforce run: {case}", ""]
    params = static.get("params") or {}
    if params:
        lines += ["## Parameters", "", "| name | value |", "| --- | --- |"]
        lines += [f"| {k} | {_jsonable(v)} |" for k, v in params.items()]
        lines.append("")
    for key in ("r", "l"):
        if key in static and key not in params:
            lines.append(f"- {key} = {static[key]}")
    gains = static.get("gains") or {}
    if gains:
        lines += ["## Gains", "", "| gain | value |", "| --- | --- |"]
        lines += [f"| {k} | {_jsonable(v)} |" for k, v in gains.items()]
        lines.append("")
    lines += ["## Unknown parameters", "", ", ".join(static.get("unknowns") or []) or "none", ""]
    versions = static.get("versions") or {}
    if versions:
        lines += ["## Versions", "", "| package | version |", "| --- | --- |"]
        lines += [f"| {k} | {v} |" for k, v in versions.items()]
    return "\n".join(lines)


def _as_2d(name: str, value, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim != 2 or arr.shape[0] != n:
        raise ValueError(f"signal {name!r} has shape {arr.shape}, expected ({n}, dim)")
    return arr


def _heading_frame(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit heading and lateral (left) vectors, each (n, 3)."""
    c, s = np.cos(theta), np.sin(theta)
    z = np.zeros_like(theta)
    return np.stack([c, s, z], axis=1), np.stack([-s, c, z], axis=1)


def build_blueprint(unknowns=(), desired_path=None, height: float = 1.0) -> rrb.Blueprint:
    """3D view (with parameter/scenario tabs) beside a column of time series.

    The 3D camera frames the desired path (and the start at the origin) from the
    south-west, high enough for a robot ``height`` metres tall (wheels included).
    """
    eye = None
    if desired_path is not None and np.size(desired_path):
        xy = np.vstack([np.asarray(desired_path, dtype=float)[:, :2], [[0.0, 0.0]]])
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        centre = (lo + hi) / 2
        span = float(max(np.max(hi - lo), height, 1.0))
        target = [float(centre[0]), float(centre[1]), 0.3 * height]
        position = [target[0] - 0.6 * span, target[1] - 1.4 * span, 0.5 * span + 0.5 * height]
        eye = rrb.EyeControls3D(position=position, look_target=target, eye_up=[0, 0, 1])
    guidance_trail = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
    )
    view3d = rrb.Spatial3DView(
        origin="/world",
        name="robot",
        eye_controls=eye,
        overrides={"/world/guidance_path": guidance_trail},
    )
    left = rrb.Tabs(
        view3d,
        rrb.TextDocumentView(origin="/meta/parameters", name="parameters"),
        rrb.TextDocumentView(origin="/meta/scenario", name="scenario"),
        active_tab=0,
    )
    legend = rrb.PlotLegend(rrb.Corner2D.RightTop)
    series = [
        rrb.TimeSeriesView(origin=origin, name=name, plot_legend=legend)
        for origin, name in (
            ("/errors", "errors e = zeta - zeta_d"),
            ("/force", "force lambda_h, lambda_d, e_lambda [N]"),
            ("/constraint", "constraint phi [m]"),
            ("/adaptation", "estimates a_hat"),
            ("/control", "torques u [N m], u_f [N]"),
            ("/lyapunov", "Lyapunov function V"),
        )
    ]
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Vertical(*series), column_shares=[1.15, 1.0]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )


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
    ) -> None:
        self.notify = notify or _default_notify
        self.case = case
        self.static = dict(static)
        requested = Path(path)
        self.path = free_path(requested, force)
        if self.path != requested:
            self.notify(f"{requested} exists: recording to {self.path} (use --force to overwrite)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.unknowns = list(self.static.get("unknowns") or [])
        self.rate_3d = rate_3d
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
        self._next_3d = -math.inf
        self._last_guidance: np.ndarray | None = None
        self._t_last = -math.inf
        self._warned_ahat = False
        self._viewer_lost = False

        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        height = max(2 * self.r, float(params.get("l1", 0.9)) + float(params.get("l2", 1.0)))
        self.blueprint = build_blueprint(self.unknowns, self.static.get("desired_path"), height)
        sinks = [rr.FileSink(str(self.path))]
        url = self._viewer_sink(spawn, connect)
        if url is not None:
            sinks.append(rr.GrpcSink(url))
            self.streaming_url = url
        self.rec.set_sinks(*sinks, default_blueprint=self.blueprint)
        self.rec.send_recording_name(f"posforce {case}")
        self._log_static()
        self._flush()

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
            if self.streaming_url is None:
                raise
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
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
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
            rr.TextDocument(json.dumps(_jsonable(meta), indent=1), media_type="text/plain"),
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
        radius = 0.02
        styles = {
            "/world/platform": ([_COLOURS["platform"]] * 3, [radius, radius, radius]),
            "/world/wheels": ([_COLOURS["wheels"]] * 5, [radius, radius, radius, radius, radius]),
            "/world/link1": ([_COLOURS["link1"]], [0.035]),
            "/world/link2": ([_COLOURS["link2"]], [0.03]),
            "/world/guidance_path": ([_COLOURS["guidance_path"]], [0.015]),
        }
        for path, (colours, radii) in styles.items():
            rec.log(path, rr.LineStrips3D.from_fields(colors=colours, radii=radii), static=True)
        rec.log(
            "/world/tip",
            rr.Points3D.from_fields(colors=[_COLOURS["tip"]], radii=[0.05]),
            static=True,
        )
        rec.log(
            "/world/force",
            rr.Arrows3D.from_fields(colors=[_COLOURS["force"]], radii=[0.025]),
            static=True,
        )
        path = st.get("desired_path")
        if path is not None and np.size(path):
            xy = np.asarray(path, dtype=float)[:, :2]
            pts = np.column_stack([xy, np.zeros(len(xy))])
            rec.log(
                "/world/desired_path",
                rr.LineStrips3D([pts], colors=[_COLOURS["desired_path"]], radii=[0.012]),
                static=True,
            )

    # -- segments -------------------------------------------------------------

    def _decimate(self, t: np.ndarray) -> np.ndarray:
        if not self.rate_3d:
            return np.arange(t.size)
        step = 1.0 / self.rate_3d
        keep = []
        for i, ti in enumerate(t):
            if ti >= self._next_3d - 1e-9 * step:
                keep.append(i)
                self._next_3d = ti + step
        if keep[-1:] != [t.size - 1]:
            keep.append(t.size - 1)
        return np.asarray(keep, dtype=int)

    def log_segment(self, t, signals: Mapping[str, np.ndarray]) -> None:
        """Record one segment: ``t`` (N,) seconds, signals (N, dim) as in the data contract."""
        if self._closed:
            raise RuntimeError(f"recording {self.path} is closed")
        t = np.asarray(t, dtype=float).reshape(-1)
        n = t.size
        if n == 0:
            return
        if not np.all(np.isfinite(t)):
            raise ValueError("segment times are not finite")
        if np.any(np.diff(t) < 0) or t[0] < self._t_last:
            raise ValueError("segment times go backwards")
        sig = {k: _as_2d(k, v, n) for k, v in signals.items() if v is not None and k in _RECORDED}
        # a Ctrl-C arriving while the segment is sent takes effect once it is on disk
        with _sigint_deferred():
            self._send(t, sig)
        self._t_last = float(t[-1])
        self.segments += 1
        self.samples += n

    def _send(self, t: np.ndarray, sig: Mapping[str, np.ndarray]) -> None:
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
        if all(p in sig for p in DRAWING_POINTS) and "q" in sig:
            self._log_world(t, sig)
        # make the segment durable before returning (readable file if the run stops here)
        self._flush()

    def _log_world(self, t: np.ndarray, sig: Mapping[str, np.ndarray]) -> None:
        k = self._decimate(t)
        m = k.size
        rec = self.rec
        idx = [rr.TimeColumn(TIMELINE, duration=t[k])]
        q = sig["q"][k]
        heading, lateral = _heading_frame(q[:, 2])
        up = np.array([0.0, 0.0, 1.0])
        centre = sig["p_centre"][k]
        # platform: outline, heading shaft, arrow head
        a, b = max(self.d + 0.3, self.l), 0.8 * self.l
        corners = [(a, b), (-a, b), (-a, -b), (a, -b), (a, b)]
        outline = np.stack([centre + u * heading + v * lateral for u, v in corners], axis=1)
        nose = centre + (a + 0.35) * heading
        shaft = np.stack([centre, nose], axis=1)
        head = np.stack(
            [nose - 0.15 * heading + 0.1 * lateral, nose, nose - 0.15 * heading - 0.1 * lateral],
            axis=1,
        )
        strips = [s for i in range(m) for s in (outline[i], shaft[i], head[i])]
        rec.send_columns(
            "/world/platform",
            indexes=idx,
            columns=rr.LineStrips3D.columns(strips=strips).partition([3] * m),
        )
        # wheels: circles in the heading/up plane, axle, spokes turning with phi_l / phi_r
        ang = np.linspace(0.0, 2 * np.pi, 33)
        ring = np.cos(ang)[None, :, None] * heading[:, None, :] + np.sin(ang)[None, :, None] * up
        wl, wr = sig["p_wheel_left"][k], sig["p_wheel_right"][k]
        circ_l = wl[:, None, :] + self.r * ring
        circ_r = wr[:, None, :] + self.r * ring
        axle = np.stack([wl, wr], axis=1)

        def spoke(c, phi):
            tip = c + self.r * (np.sin(phi)[:, None] * heading + np.cos(phi)[:, None] * up)
            return np.stack([c, tip], axis=1)

        sp_l, sp_r = spoke(wl, q[:, 3]), spoke(wr, q[:, 4])
        strips = [s for i in range(m) for s in (circ_l[i], circ_r[i], axle[i], sp_l[i], sp_r[i])]
        rec.send_columns(
            "/world/wheels",
            indexes=idx,
            columns=rr.LineStrips3D.columns(strips=strips).partition([5] * m),
        )
        base, hinge, tip = sig["p_base"][k], sig["p_hinge"][k], sig["p_tip"][k]
        for path, p0, p1 in (("/world/link1", base, hinge), ("/world/link2", hinge, tip)):
            seg = np.stack([p0, p1], axis=1)
            rec.send_columns(
                path,
                indexes=idx,
                columns=rr.LineStrips3D.columns(strips=list(seg)).partition([1] * m),
            )
        rec.send_columns(
            "/world/tip", indexes=idx, columns=rr.Points3D.columns(positions=tip).partition([1] * m)
        )
        if "lambda_h" in sig:
            lam = sig["lambda_h"][k, 0]
            vec = np.column_stack([np.zeros(m), np.zeros(m), lam * self.force_scale])
            rec.send_columns(
                "/world/force",
                indexes=idx,
                columns=rr.Arrows3D.columns(origins=tip, vectors=vec).partition([1] * m),
            )
        if "zeta" in sig:
            g = np.column_stack([sig["zeta"][k, :2], np.zeros(m)])
            prev = np.vstack(
                [g[:1] if self._last_guidance is None else self._last_guidance, g[:-1]]
            )
            seg = np.stack([prev, g], axis=1)
            rec.send_columns(
                "/world/guidance_path",
                indexes=idx,
                columns=rr.LineStrips3D.columns(strips=list(seg)).partition([1] * m),
            )
            self._last_guidance = g[-1:]

    # -- end ------------------------------------------------------------------

    def finish(self, extra: Mapping | None = None) -> Path:
        """Log the end-of-run data (``/meta/extra``), flush and close the file."""
        if self._closed:
            raise RuntimeError(f"recording {self.path} is closed")
        data = dict(extra or {})
        with _sigint_deferred():
            self.rec.log(
                "/meta/extra",
                rr.TextDocument(json.dumps(_jsonable(data), indent=1), media_type="text/plain"),
                static=True,
            )
            self.finished = True
            self.close()
        return self.path

    def close(self) -> None:
        """Flush and close the sinks (without end-of-run data if ``finish`` was not called)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._flush(timeout_sec=10.0)
        except Exception as exc:  # a stuck viewer must not lose the file
            self.notify(f"flushing the recording failed ({str(exc).splitlines()[0]})")
        self.rec.disconnect()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


def package_versions() -> dict[str, str]:
    """Versions of the packages a recording depends on (recorded as static data)."""
    from importlib import metadata

    out = {}
    for pkg in ("posforce", "control", "sympy", "numpy", "scipy", "rerun-sdk", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    out["python"] = sys.version.split()[0]
    return out


def static_metadata(scenario, case: str) -> dict:
    """The static data of a recording of one case of a scenario (see :func:`open_recording`)."""
    from .runner import desired_path
    from .scenario import scenario_to_dict

    d = scenario_to_dict(scenario)
    return {
        "case": case,
        "params": d.get("params", {}),
        "gains": d.get("gains", {}),
        "unknowns": list(scenario.unknowns) if case == "adaptive" else [],
        "scenario_text": scenario.source_text,
        "scenario": d,
        "versions": package_versions(),
        "r": float(scenario.params["r"]),
        "l": float(scenario.params["l"]),
        "desired_path": desired_path(scenario),
    }


def open_recording(
    path: str | os.PathLike,
    case: str,
    static: Mapping,
    spawn: bool = False,
    connect: str | int | None = None,
    force: bool = False,
    **options,
) -> Recorder:
    """Create the ``.rrd`` file (a new name if it exists and not ``force``) and log the static data.

    ``spawn`` starts a viewer (port 9876) and streams to it too; ``connect`` (URL,
    ``host:port`` or port) streams to a running viewer, after checking that something
    listens there (if not: one line on stderr, and the file only).  ``options`` go to
    :class:`Recorder` (``rate_3d``, ``force_scale``, ``notify``).  The returned
    recorder's ``path`` is the file written.
    """
    return Recorder(path, case, static, spawn=spawn, connect=connect, force=force, **options)


# ------------------------------------------------------------------- synthetic data


def synthetic_run(
    n: int = 2000, segments: int = 4, t_end: float = 20.0, adaptive: bool = False, seed: int = 0
) -> tuple[list[tuple[np.ndarray, dict[str, np.ndarray]]], dict]:
    """A made-up run in the data contract's shapes, for tests and demos (not a simulation).

    Returns ``(segments, static)``: a list of ``(t, signals)`` and the static metadata.
    The platform follows a circle, the arm keeps its tip on the floor.
    """
    rng = np.random.default_rng(seed)
    p = dict(l1=0.9, l2=1.0, m1=20.0, m2=20.0, mc=50.0, Ic=3.0, l=0.3, r=1.5, d=0.1, e=0.2, g=9.81)
    t_all = np.linspace(0.0, t_end, n)
    out = []
    for t in np.array_split(t_all, segments):
        x, y = 1.5 * np.sin(t) - 0.2 * np.exp(-t), 1.5 * np.cos(t) - 1.5 * np.exp(-t)
        theta = -t
        q1 = np.pi / 4 * (1 - np.cos(t)) + 0.1 * np.exp(-t)
        q2 = np.full_like(t, np.arcsin(-p["l1"] / p["l2"]))
        phi_l, phi_r = (1.5 + p["l"]) * t / p["r"], (1.5 - p["l"]) * t / p["r"]
        q = np.column_stack([x, y, theta, phi_l, phi_r, q1, q2])
        c, s = np.cos(theta), np.sin(theta)
        zeta = np.column_stack([x + p["e"] * c, y + p["e"] * s, q1])
        zeta_d = np.column_stack([1.5 * np.sin(t), 1.5 * np.cos(t), np.pi / 4 * (1 - np.cos(t))])
        e = zeta - zeta_d
        lam = 10.0 + 5.0 * np.exp(-2 * t) * np.cos(5 * t)
        z = np.zeros_like(t)
        base = np.column_stack([x + p["d"] * c, y + p["d"] * s, z])
        hinge = base + np.array([0.0, 0.0, p["l1"]])
        yaw = theta + q1
        tip = hinge + p["l2"] * np.column_stack(
            [np.cos(q2) * np.cos(yaw), np.cos(q2) * np.sin(yaw), np.sin(q2)]
        )
        u = np.column_stack([np.sin(t), np.cos(t), 0.5 * np.sin(2 * t), 196.0 + np.exp(-t)])
        sig = {
            "q": q,
            "dw": np.column_stack([np.cos(t), -np.sin(t), np.sin(t), z]),
            "zeta": zeta,
            "zeta_d": zeta_d,
            "e": e,
            "lambda_h": lam[:, None],
            "lambda_d": np.full((t.size, 1), 10.0),
            "e_lambda": (lam - 10.0)[:, None],
            "phi": (1e-6 * rng.standard_normal(t.size))[:, None],
            "u": u,
            "u_p": u + 0.01,
            "u_f": (lam - 10.0)[:, None],
            "a_hat": (p["m2"] * p["l2"] ** 2 / 3 * (1 - 0.5 * np.exp(-t)))[:, None]
            if adaptive
            else np.zeros((t.size, 0)),
            "V": (np.sum(e**2, axis=1) + 0.5 * (lam - 10.0) ** 2)[:, None],
            "p_centre": np.column_stack([x, y, z]),
            "p_base": base,
            "p_hinge": hinge,
            "p_tip": tip,
            "p_wheel_left": np.column_stack([x - p["l"] * s, y + p["l"] * c, z]),
            "p_wheel_right": np.column_stack([x + p["l"] * s, y - p["l"] * c, z]),
        }
        out.append((t, sig))
    tp = np.linspace(0.0, t_end, 400)
    static = {
        "case": "adaptive" if adaptive else "nonadaptive",
        "params": p,
        "gains": {"Kp": [1000.0] * 3, "Kd": [100.0] * 3, "Kf": [100.0]},
        "unknowns": ["b"] if adaptive else [],
        "scenario_text": "synthetic run (tests)\nzeta_d = (1.5 sin t, 1.5 cos t, pi/4 (1 - cos t))",
        "versions": {"numpy": np.__version__, "rerun-sdk": rr.__version__},
        "r": p["r"],
        "l": p["l"],
        "desired_path": np.column_stack([1.5 * np.sin(tp), 1.5 * np.cos(tp)]),
    }
    return out, static

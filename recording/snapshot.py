"""A PNG of a recording as Rerun's own viewer shows it, rendered headless.

:func:`snapshot` starts the viewer of the installed ``rerun-sdk`` with
``--headless --window-size WxH`` on a free port, drives it through
``rerun.experimental.ViewerClient`` (open the file, which carries the blueprint of
:mod:`posforce.recording.writer`; move the ``sim_time`` cursor; take a screenshot), and stops
it.  It needs a Vulkan driver; a container without a GPU can use Mesa's software
rasterizer lavapipe (Debian: ``apt-get install mesa-vulkan-drivers``; see
``.ci/install-renderer.sh``).
"""

from __future__ import annotations

import glob
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..errors import RendererUnavailable, SnapshotError
from .schema import TIMELINE

INSTALL_HINT = "install Debian's mesa-vulkan-drivers (apt-get install mesa-vulkan-drivers)"

_TOAST_S = 2.0  # seconds the viewer's start-up notification may stay on screen (seen: ~1.3 s)

_ICD_DIRS = (
    "/usr/share/vulkan/icd.d",
    "/etc/vulkan/icd.d",
    "/usr/local/share/vulkan/icd.d",
    os.path.expanduser("~/.local/share/vulkan/icd.d"),
)
_RENDERER_FAILURES = (
    "failed to get render context",
    "no graphics adapter",
    "no suitable graphics adapter",
    "failed to create wgpu adapter",
    "failed to initialize graphics",
)


def time_problem(rrd_path: str | os.PathLike, time_s: float) -> str | None:
    """Why ``time_s`` cannot be shown from this recording (outside its span), or None."""
    from ..errors import RecordingError
    from .reader import time_span

    try:
        span = time_span(rrd_path)
    except RecordingError as exc:
        return str(exc).split(": ", 1)[-1]
    if span is None:
        return f"holds no {TIMELINE} samples"
    lo, hi = span
    t = float(time_s)
    if not math.isfinite(t) or t < lo - 1e-9 or t > hi + 1e-9:
        return f"time {t:g} s is outside the recording's {TIMELINE} range [{lo:g}, {hi:g}] s"
    return None


def output_problem(out_png: str | os.PathLike) -> str | None:
    """Why a PNG cannot be written to ``out_png`` (checked before the viewer renders), or
    None: a directory in its place, a parent that is a file or cannot be written."""
    out = Path(out_png)
    if out.is_dir():
        return "is a directory (give the PNG's file name)"
    if out.exists() and not out.is_file():
        return "is not a regular file"
    parent = out.parent
    while not parent.exists() and parent != parent.parent:  # made by the snapshot
        parent = parent.parent
    if not parent.is_dir():
        return f"{parent} is not a directory"
    try:  # a real write, not the permission bits (root, read-only mounts)
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        return f"cannot write in {parent} ({exc.strerror or type(exc).__name__})"
    return None


def vulkan_icds() -> list[str]:
    """The Vulkan driver manifests found (Linux); the environment's override wins."""
    for var in ("VK_DRIVER_FILES", "VK_ICD_FILENAMES"):
        if os.environ.get(var):
            return [p for p in os.environ[var].split(os.pathsep) if p and os.path.exists(p)]
    found: list[str] = []
    for d in _ICD_DIRS:
        found += sorted(glob.glob(os.path.join(d, "*.json")))
    return found


def renderer_problem() -> str | None:
    """Why the headless viewer cannot render here, or None when it may."""
    if sys.platform.startswith("linux") and not vulkan_icds():
        return f"no Vulkan driver found for the headless Rerun viewer: {INSTALL_HINT}"
    if _viewer_executable() is None:
        return "the Rerun viewer executable was not found (is rerun-sdk installed?)"
    return None


def _viewer_executable() -> str | None:
    """The viewer binary bundled with rerun-sdk (not the python shim), else ``rerun`` on PATH."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name("rerun" + (".exe" if os.name == "nt" else ""))
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    return shutil.which("rerun")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


class _HeadlessViewer:
    """A headless viewer process of our own, stopped (by its pid) on exit."""

    def __init__(self, width: int, height: int, timeout: float = 30.0) -> None:
        exe = _viewer_executable()
        if exe is None:
            raise SnapshotError(
                "the Rerun viewer executable was not found (is rerun-sdk installed?)"
            )
        self.tmp = tempfile.TemporaryDirectory(prefix="posforce-viewer-")
        self.log_path = Path(self.tmp.name) / "viewer.log"
        self.port = _free_port()
        env = dict(os.environ)
        env.update(RERUN_APP_ONLY="true", RUST_LOG=env.get("RUST_LOG", "error"))
        env.setdefault("XDG_RUNTIME_DIR", self.tmp.name)
        args = [
            exe,
            "--headless",
            "--port",
            str(self.port),
            "--window-size",
            f"{int(width)}x{int(height)}",
            "--hide-welcome-screen",
            "--memory-limit",
            "2GB",
        ]
        self._log = open(self.log_path, "wb")  # closed in close()
        self.proc = subprocess.Popen(
            args,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )
        deadline = time.monotonic() + timeout
        while not _listening(self.port):
            if self.proc.poll() is not None:
                self.fail("the headless Rerun viewer exited at start")
            if time.monotonic() > deadline:
                self.fail("the headless Rerun viewer did not start in time")
            time.sleep(0.05)
        self.url = f"rerun+http://127.0.0.1:{self.port}/proxy"
        self.started = time.monotonic()

    def log_text(self) -> str:
        try:
            self._log.flush()
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def fail(self, what: str, exc: BaseException | None = None):
        """Raise the right one-line error for a failure of the viewer."""
        time.sleep(0.2)
        text = self.log_text()
        low = text.lower()
        self.close()
        if any(s in low for s in _RENDERER_FAILURES):
            raise RendererUnavailable(
                f"the headless Rerun viewer found no usable renderer: {INSTALL_HINT}"
            )
        panic = [ln.strip() for ln in text.splitlines() if "panicked" in ln or "Error" in ln]
        detail = panic[0] if panic else (str(exc).splitlines()[0] if exc and str(exc) else "")
        raise SnapshotError(f"{what}" + (f": {detail}" if detail else ""))

    def close(self) -> None:
        proc = getattr(self, "proc", None)
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)  # its own session: the viewer and nothing else
            except (ProcessLookupError, PermissionError):
                proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        if not self._log.closed:
            self._log.close()
        self.tmp.cleanup()


def snapshot(
    rrd_path: str | os.PathLike,
    time_s: float,
    out_png: str | os.PathLike,
    width: int = 1600,
    height: int = 900,
    timeout: float = 60.0,
) -> Path:
    """Render ``rrd_path`` at ``sim_time = time_s`` to ``out_png``.

    Uses the blueprint stored in the file.  Raises :class:`RendererUnavailable` (one
    line, saying to install mesa-vulkan-drivers) when there is no Vulkan renderer and
    :class:`SnapshotError` for other failures (missing file, a time outside the
    recorded span, viewer did not start...).  Returns the PNG's path.
    """
    from rerun.experimental import ViewerClient

    rrd = Path(rrd_path).resolve()
    out = Path(out_png)
    if not rrd.is_file():
        raise SnapshotError(f"{rrd_path}: no such file")
    problem = time_problem(rrd, time_s)
    if problem is not None:
        raise SnapshotError(f"{rrd_path}: {problem}")
    problem = output_problem(out)
    if problem is not None:  # before rendering (it had been an IsADirectoryError after)
        raise SnapshotError(f"-o {out_png}: {problem}")
    problem = renderer_problem()
    if problem is not None:
        cls = RendererUnavailable if "Vulkan" in problem else SnapshotError
        raise cls(problem)
    viewer = _HeadlessViewer(width, height)
    try:
        try:
            client = ViewerClient.connect(viewer.url)
            client.get_state()
        except Exception as exc:  # the viewer dies on its first frame without a renderer
            viewer.fail("the headless Rerun viewer stopped", exc)
        try:
            opened = client.open(str(rrd))
        except Exception as exc:
            viewer.fail(f"the Rerun viewer could not open {rrd_path}", exc)
        store = opened.store_ids[0] if opened.store_ids else None
        deadline = time.monotonic() + timeout
        recording = None
        while True:
            state = client.get_state()
            recording = next(
                (r for r in state.recordings if store is None or r.store_id == store), None
            )
            timeline = None
            if recording is not None:
                timeline = next((tl for tl in recording.timelines if tl.name == TIMELINE), None)
            if not state.loading and timeline is not None and timeline.end is not None:
                break
            if time.monotonic() > deadline:
                raise SnapshotError(f"{rrd_path}: the viewer did not load a {TIMELINE} timeline")
            time.sleep(0.1)
        t_ns = int(round(float(time_s) * 1e9))
        t_ns = min(max(t_ns, timeline.start or 0), timeline.end)
        client.set_time(
            TIMELINE, duration=t_ns * 1e-9, play_state="paused", recording=recording.store_id
        )
        # The first frames lay the views out and fit the plots, and the viewer's start-up
        # notification ("Listening for gRPC connections...") stays on screen for a
        # second or so: wait for two identical frames, at least _TOAST_S after start.
        png, previous = b"", None
        settle = time.monotonic() + 10.0
        while True:
            png = client.take_screenshot()
            now = time.monotonic()
            if png == previous and now - viewer.started >= _TOAST_S or now > settle:
                break
            previous = png
            time.sleep(0.2)
        if not png:
            raise SnapshotError("the viewer returned an empty screenshot")
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.tmp")  # never a half-written PNG under out
        try:
            tmp.write_bytes(png)
            os.replace(tmp, out)
        except OSError as exc:
            raise SnapshotError(f"cannot write {out_png} "
                                f"({exc.strerror or type(exc).__name__})") from None
        finally:
            tmp.unlink(missing_ok=True)
        return out
    finally:
        viewer.close()


def snapshot_main(
    rrd_path: str, time_s: float, out_png: str, width: int = 1600, height: int = 900
) -> int:
    """CLI helper: 0 on success, 1 when no renderer, 2 on other failures; one-line errors."""
    try:
        path = snapshot(rrd_path, time_s, out_png, width, height)
    except RendererUnavailable as exc:
        print(f"posforce snapshot: {exc}", file=sys.stderr)
        return 1
    except SnapshotError as exc:
        print(f"posforce snapshot: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0

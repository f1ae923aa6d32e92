"""Holding Ctrl-C back while something must finish (a recording's segment, a run's end).

Only in the main thread and only while Python's default SIGINT handler is installed
(someone else's handler is left alone).  Imports nothing but the standard library,
so the runner and the recorder share it without pulling each other in.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


def hold_sigint() -> list[int] | None:
    """Hold SIGINT back: returns the list the held signals go to, or None if nothing
    was changed (not the main thread, or a handler other than Python's default)."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        return None
    held: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    return held


def release_sigint(held: list[int] | None) -> None:
    """Undo :func:`hold_sigint`; a SIGINT that arrived meanwhile is raised now."""
    if held is None:
        return
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if held:
        raise KeyboardInterrupt


@contextmanager
def sigint_deferred():
    """The block runs to its end; a Ctrl-C that arrived meanwhile is raised after it."""
    held = hold_sigint()
    try:
        yield
    finally:
        if held is not None:
            signal.signal(signal.SIGINT, signal.default_int_handler)
    if held:
        raise KeyboardInterrupt


__all__ = ["hold_sigint", "release_sigint", "sigint_deferred"]

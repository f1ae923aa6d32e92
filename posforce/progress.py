"""A line on the terminal for every phase that takes longer than a second.

    with phase("nonadaptive: compiling the engine"):
        ...

prints nothing if the phase ends within :data:`AFTER_S` seconds.  Otherwise a line
appears on stderr, ``posforce: nonadaptive: compiling the engine ... 3 s``, rewritten
in place every second while the phase runs (the count is wall time), and ended with
the phase's total when it finishes (``... done in 41.2 s``) or fails (``... stopped
after 2.0 s``).  Only on a terminal: on a pipe or a file (CI logs, a command's captured
stderr) nothing is written, so an error stays the one line it is.  ``POSFORCE_PROGRESS``
set to ``1`` writes the lines anyway (tests), ``0`` never.

The ticking is done by a daemon thread that only writes; the phase's own code runs
in the calling thread as before (a Ctrl-C reaches it as usual).  Imports nothing but the
standard library.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO

#: a phase shorter than this shows nothing [s]
AFTER_S = 1.0
#: how often the line is rewritten [s]
EVERY_S = 1.0


def _wanted(stream: TextIO) -> bool:
    forced = os.environ.get("POSFORCE_PROGRESS", "")
    if forced in ("0", "1"):
        return forced == "1"
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # closed or not a file
        return False


@contextmanager
def phase(label: str, stream: TextIO | None = None) -> Iterator[None]:
    """Show ``label`` with the elapsed time while the block runs longer than a second
    (see the module docstring)."""
    stream = stream if stream is not None else sys.stderr
    if not _wanted(stream):
        yield
        return
    t0 = time.monotonic()
    done = threading.Event()
    shown = threading.Event()
    lock = threading.Lock()

    def write(text: str) -> None:
        with lock:
            try:
                stream.write(text)
                stream.flush()
            except (OSError, ValueError):  # the terminal went away
                pass

    def tick() -> None:
        if done.wait(AFTER_S):
            return
        while True:
            shown.set()
            write(f"\rposforce: {label} ... {time.monotonic() - t0:.0f} s")
            if done.wait(EVERY_S):
                return

    ticker = threading.Thread(target=tick, name=f"posforce progress: {label}", daemon=True)
    ticker.start()
    ok = False
    try:
        yield
        ok = True
    finally:
        done.set()
        ticker.join()
        if shown.is_set():
            elapsed = time.monotonic() - t0
            end = f"done in {elapsed:.1f} s" if ok else f"stopped after {elapsed:.1f} s"
            write(f"\rposforce: {label} ... {end}\n")


__all__ = ["AFTER_S", "phase"]

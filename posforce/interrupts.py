"""Holding Ctrl-C back while something must finish (a recording's segment, a run's end).

Only in the main thread and only while Python's default SIGINT handler is installed
(someone else's handler is left alone).  Imports nothing but the standard library,
so the runner and the recorder share it without pulling each other in.
"""

from __future__ import annotations

import importlib.machinery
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


def is_interrupt(exc: BaseException | None) -> bool:
    """Whether ``exc`` is a Ctrl-C: a KeyboardInterrupt, or any exception whose chain of
    causes and contexts holds one.

    A KeyboardInterrupt does not always arrive as itself.  An extension module whose
    initialization runs Python code (an import, say) and is interrupted there reports
    the failure its own way: pybind11's modules (matplotlib's ``ft2font``) raise
    ``ImportError: initialization failed`` from the KeyboardInterrupt, and a C function
    that returns while the KeyboardInterrupt is set a ``SystemError`` ("returned a
    result with an exception set").  The chain is walked through ``__cause__`` and
    ``__context__`` alike (a bounded walk: chains can be long, never cyclic here).
    """
    stack = [exc]
    seen: set[int] = set()
    while stack and len(seen) < 64:
        current = stack.pop()
        if current is None or id(current) in seen:
            continue
        if isinstance(current, KeyboardInterrupt):
            return True
        seen.add(id(current))
        stack += [current.__cause__, current.__context__]
    return False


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


def _deferred_during(call):
    """``call(loader, spec_or_module)`` with Ctrl-C held back (see
    :func:`guard_extension_imports`)."""

    def guarded(loader, arg):
        with sigint_deferred():
            return call(loader, arg)

    guarded.__wrapped__ = call
    guarded.__doc__ = call.__doc__
    return guarded


def guard_extension_imports() -> None:
    """Hold Ctrl-C back while an extension module initializes; take it right after.

    A KeyboardInterrupt raised inside an extension's initialization (which imports
    Python modules, and so runs Python code where the interrupt is delivered) does not
    always come out as itself: numpy's ``_multiarray_umath`` reports it as
    ``PyCapsule_Import could not import module "datetime"``, Cython modules as "cannot
    initialise module strings", pybind11's (matplotlib's ``ft2font``) as
    ``ImportError: initialization failed`` (and the half-made module aborts the
    interpreter when it shuts down).  So the creation and execution of every
    extension module (``importlib.machinery.ExtensionFileLoader``) run with SIGINT
    held (:func:`sigint_deferred`, main thread and Python's default handler only), and
    a Ctrl-C that arrived meanwhile is raised as a KeyboardInterrupt once the module is
    whole, in Python code, where the command's handler sees it as what it is.
    Installed once per process by :mod:`posforce.cli` when it is imported; idempotent.
    """
    loader = importlib.machinery.ExtensionFileLoader
    if getattr(loader, "_posforce_sigint_guard", False):
        return
    loader.create_module = _deferred_during(loader.create_module)
    loader.exec_module = _deferred_during(loader.exec_module)
    loader._posforce_sigint_guard = True


__all__ = ["guard_extension_imports", "hold_sigint", "is_interrupt", "release_sigint",
           "sigint_deferred"]

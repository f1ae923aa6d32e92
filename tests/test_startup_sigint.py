"""Ctrl-C while an extension module initializes: exit 130 and one line, every time.

A SIGINT that lands inside an extension's initialization is turned by the extension
into an error of its own (numpy: ``PyCapsule_Import could not import module
"datetime"``; Cython: "cannot initialise module strings"; pybind11:
``ImportError: initialization failed``, then an abort at shutdown), so a test that
sends SIGINT at a random moment of start-up failed now and then.  Here the moment is
not left to chance: a ``sitecustomize`` hook on ``PYTHONPATH`` sends the process
SIGINT from inside the named extension's initialization (at the first import that
initialization makes) and leaves a marker file saying it did.  The command under test
is the real one (``python -m posforce``, the console script), the extensions are the
real ones it imports.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from posforce.interrupts import guard_extension_imports, is_interrupt

from .test_cli import SHORT, _default_sigint, _env, _one_line

HOOK = '''
import builtins, os, signal
import importlib.machinery as machinery

target = os.environ.pop("POSFORCE_TEST_SIGINT_IN", None)  # not for child processes
marker = os.environ.pop("POSFORCE_TEST_SIGINT_MARKER", None)
if target:
    state = {"inside": False, "sent": False}
    plain_import = builtins.__import__

    def hooked_import(*args, **kwargs):
        if state["inside"] and not state["sent"]:
            state["sent"] = True
            with open(marker, "w") as f:
                f.write(target)
            os.kill(os.getpid(), signal.SIGINT)
        return plain_import(*args, **kwargs)

    def inside(call):
        def wrapped(self, arg):
            if getattr(arg, "name", getattr(arg, "__name__", None)) != target:
                return call(self, arg)
            state["inside"] = True
            try:
                return call(self, arg)
            finally:
                state["inside"] = False
        return wrapped

    machinery.ExtensionFileLoader.create_module = inside(
        machinery.ExtensionFileLoader.create_module)
    machinery.ExtensionFileLoader.exec_module = inside(
        machinery.ExtensionFileLoader.exec_module)
    builtins.__import__ = hooked_import
'''

#: extensions ``posforce simulate`` imports, one of each kind of initialization:
#: numpy's (single-phase; loses the interrupt), a Cython module's, pybind11's (wraps
#: it in "initialization failed"), a plain C++ one's
EXTENSIONS = ["numpy._core._multiarray_umath", "scipy.stats._stats", "matplotlib.ft2font",
              "kiwisolver._cext"]

_SCRIPT = str(Path(sys.executable).with_name("posforce"))


def _interrupted_inside(extension: str, tmp_path: Path, entry: list[str]):
    """Run ``simulate`` with SIGINT sent from inside ``extension``'s initialization."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(HOOK)
    shutil.copy(SHORT, tmp_path / "short.toml")
    marker = tmp_path / "sent"
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(hook), env.get("PYTHONPATH")]))
    env["POSFORCE_TEST_SIGINT_IN"] = extension
    env["POSFORCE_TEST_SIGINT_MARKER"] = str(marker)
    proc = subprocess.run(
        [*entry, "simulate", "--scenario", "short.toml", "--out", "out", "--case",
         "nonadaptive"], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=600, preexec_fn=_default_sigint)
    return proc, marker


@pytest.mark.parametrize("extension", EXTENSIONS)
def test_sigint_inside_an_extensions_initialization_exits_130_in_one_line(tmp_path,
                                                                          extension):
    proc, marker = _interrupted_inside(extension, tmp_path, [sys.executable, "-m",
                                                              "posforce"])
    assert marker.exists(), f"{extension} was not initialized by the command: {proc.stderr}"
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    line = _one_line(proc.stderr)
    assert "interrupted" in line and "Traceback" not in proc.stderr, proc.stderr
    assert not list(tmp_path.rglob("*.tmp"))


def test_the_console_script_too(tmp_path):
    if not Path(_SCRIPT).exists():
        pytest.skip(f"no {_SCRIPT}")
    proc, marker = _interrupted_inside("numpy._core._multiarray_umath", tmp_path, [_SCRIPT])
    assert marker.exists(), proc.stderr
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    assert "interrupted" in _one_line(proc.stderr)


def test_a_ctrl_c_reported_as_another_exception_is_a_ctrl_c():
    # what pybind11 raises, and the SystemError of a C function that returns with the
    # KeyboardInterrupt set
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc
    except ImportError as wrapped:
        assert is_interrupt(wrapped)
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("<built-in f> returned a result with an exception set") from None
    except SystemError as hidden:  # "from None" still keeps the context
        assert is_interrupt(hidden)
    try:
        raise ImportError("initialization failed") from ValueError("a real failure")
    except ImportError as plain:
        assert not is_interrupt(plain)
    assert is_interrupt(KeyboardInterrupt())
    assert not is_interrupt(SystemError("a real one")) and not is_interrupt(ValueError())


def test_the_guard_is_installed_once_and_keeps_the_loaders_working():
    import importlib.machinery

    guard_extension_imports()
    before = importlib.machinery.ExtensionFileLoader.exec_module
    guard_extension_imports()
    assert importlib.machinery.ExtensionFileLoader.exec_module is before
    assert hasattr(before, "__wrapped__")


def test_main_called_as_a_function_leaves_the_callers_sigint_handler(monkeypatch, capsys):
    # a Ctrl-C inside main() called in-process (a test, a notebook) is reported as one
    # line, and the caller's SIGINT handler is not replaced by SIG_IGN
    import signal

    from posforce import cli

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_cache", interrupted)
    before = signal.getsignal(signal.SIGINT)
    assert cli.main(["cache"]) == 130
    assert signal.getsignal(signal.SIGINT) is before
    assert capsys.readouterr().err.strip() == "posforce cache: interrupted"

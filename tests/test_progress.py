"""posforce.progress: a line for every phase longer than a second, on a terminal only."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import time

import pytest

from posforce import progress
from posforce.progress import phase


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def quick(monkeypatch):
    """A phase shows itself after 0.05 s and ticks every 0.05 s."""
    monkeypatch.setattr(progress, "AFTER_S", 0.05)
    monkeypatch.setattr(progress, "EVERY_S", 0.05)
    monkeypatch.delenv("POSFORCE_PROGRESS", raising=False)


def test_a_long_phase_shows_its_label_the_time_and_its_end(quick):
    out = Terminal()
    with phase("compiling", stream=out):
        time.sleep(0.3)
    text = out.getvalue()
    assert text.startswith("\rposforce: compiling ... ") and text.endswith("\n")
    assert "done in 0." in text.rsplit("\r", 1)[-1]
    assert text.count("\n") == 1  # one line, rewritten in place


def test_a_short_phase_shows_nothing(quick, monkeypatch):
    monkeypatch.setattr(progress, "AFTER_S", 5.0)
    out = Terminal()
    with phase("loading", stream=out):
        pass
    assert out.getvalue() == ""


def test_not_on_a_pipe_unless_asked(quick, monkeypatch):
    plain = io.StringIO()
    with phase("compiling", stream=plain):
        time.sleep(0.2)
    assert plain.getvalue() == ""
    monkeypatch.setenv("POSFORCE_PROGRESS", "1")
    with phase("compiling", stream=plain):
        time.sleep(0.2)
    assert "posforce: compiling ... done in" in plain.getvalue()
    monkeypatch.setenv("POSFORCE_PROGRESS", "0")
    out = Terminal()
    with phase("compiling", stream=out):
        time.sleep(0.2)
    assert out.getvalue() == ""


def test_a_phase_that_fails_says_it_stopped_and_the_error_goes_on(quick):
    out = Terminal()
    with pytest.raises(KeyboardInterrupt), phase("deriving", stream=out):
        time.sleep(0.2)
        raise KeyboardInterrupt
    assert "deriving ... stopped after" in out.getvalue()


def test_the_model_derivation_shows_its_phase(tmp_path):
    # an empty cache: the model is derived (SymPy, seconds), and says so
    env = dict(os.environ, POSFORCE_CACHE_DIR=str(tmp_path / "cache"), POSFORCE_PROGRESS="1")
    proc = subprocess.run(
        [sys.executable, "-c", "from posforce.derivation import numeric_model; numeric_model()"],
        env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "posforce: deriving the model and generating its code" in proc.stderr
    assert "done in" in proc.stderr

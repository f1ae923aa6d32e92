"""The cache of generated and compiled code stays within its bound (derivation.cache)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from posforce.derivation import cache

ROOT = Path(__file__).resolve().parents[2]
DAY = 86400.0


def _module(cache: Path, stem: str, size: int, used_days_ago: float) -> list[Path]:
    """A generated module with its bytecode (``size`` bytes each), or an engine's library."""
    pycache = cache / "__pycache__"
    pycache.mkdir(parents=True, exist_ok=True)
    if stem.startswith("engine_"):
        files = [cache / f"{stem}.so"]
        size *= 2  # one file where a module has two
    else:
        files = [cache / f"{stem}.py", pycache / f"{stem}.cpython-311.pyc"]
    for f in files:
        f.write_bytes(b"x" * size)
    when = time.time() - used_days_ago * DAY
    os.utime(files[0], (when, when - DAY))
    return files


def test_loading_a_generated_module_marks_it_used_and_keeps_its_mtime(tmp_path):
    path = tmp_path / "model_0123.py"
    path.write_text("VALUE = 42\n")
    long_ago = time.time() - 30 * DAY
    os.utime(path, (long_ago, long_ago))
    mtime = path.stat().st_mtime_ns
    assert cache.load_generated(path).VALUE == 42
    assert time.time() - path.stat().st_atime < 60  # used now
    assert path.stat().st_mtime_ns == mtime


def test_the_cache_is_pruned_least_recently_used_first_down_to_its_bound(tmp_path):
    old = _module(tmp_path, "model_aaaa", 1000, used_days_ago=10)
    older_engine = _module(tmp_path, "engine_bbbb", 1000, used_days_ago=3)
    recent = _module(tmp_path, "engine_cccc", 1000, used_days_ago=2)
    other = tmp_path / "notes.py"  # not generated: never touched
    other.write_text("x = 1\n")
    removed = cache.prune_cache(tmp_path, max_bytes=2500)
    assert removed == [old[0], older_engine[0]]
    assert not any(f.exists() for f in old + older_engine)
    assert all(f.exists() for f in recent) and other.exists()
    assert sum(e[3] for e in cache.cache_entries(tmp_path)) == 2000


def test_a_module_used_within_the_grace_period_is_never_pruned(tmp_path):
    in_use = _module(tmp_path, "engine_dddd", 1000, used_days_ago=0.5)
    assert cache.prune_cache(tmp_path, max_bytes=1) == []
    assert all(f.exists() for f in in_use)


def test_writing_a_new_generated_module_prunes_the_cache(tmp_path, monkeypatch):
    stale = _module(tmp_path, "model_eeee", 100_000, used_days_ago=40)
    monkeypatch.setenv("POSFORCE_CACHE_MAX_MB", "0.1")
    cache.write_generated(tmp_path / "model_ffff.py", "VALUE = 1\n")
    assert not stale[0].exists() and (tmp_path / "model_ffff.py").exists()


def test_a_real_engines_library_is_a_cache_entry():
    # the naming the pruning relies on, checked against a real engine's library
    from posforce.simulation.diagram import build_diagram
    from posforce.simulation.engine import Engine
    from posforce.simulation.scenario import paper_scenario

    engine = Engine(build_diagram(paper_scenario(), "nonadaptive"))
    entries = cache.cache_entries(engine.library.parent)
    entry = next(e for e in entries if e[0] == engine.library)
    assert entry[3] == engine.library.stat().st_size > 0
    assert time.time() - entry[2] < 3600  # just used
    # and the index file that names it
    assert any(e[0].name.startswith("index_") and e[0].read_text().strip() == engine.library.name
               for e in entries)


def _cli(*args, cache: Path, **env) -> subprocess.CompletedProcess:
    environ = dict(os.environ, POSFORCE_CACHE_DIR=str(cache), **env)
    environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [environ.get("PYTHONPATH")])])
    return subprocess.run([sys.executable, "-m", "posforce", "cache", *args], env=environ,
                          capture_output=True, text=True, timeout=120)


def test_the_cache_command_reports_prunes_and_clears(tmp_path):
    _module(tmp_path, "engine_1111", 300_000, used_days_ago=5)
    _module(tmp_path, "engine_2222", 300_000, used_days_ago=4)
    shown = _cli(cache=tmp_path)
    assert shown.returncode == 0 and "2 generated modules, 1.2 MB" in shown.stdout, shown
    pruned = _cli("--prune", cache=tmp_path, POSFORCE_CACHE_MAX_MB="0.9")
    assert pruned.returncode == 0 and "removed 1 least recently used" in pruned.stdout, pruned
    assert not (tmp_path / "engine_1111.so").exists() and (tmp_path / "engine_2222.so").exists()
    cleared = _cli("--clear", cache=tmp_path)
    assert cleared.returncode == 0 and "removed 1 generated modules, 0.6 MB" in cleared.stdout
    assert not list(tmp_path.rglob("engine_*"))


@pytest.mark.parametrize("value", ["abc", "0", "-5", "nan"])
def test_a_bad_cache_bound_is_one_line_and_exit_2(tmp_path, value):
    proc = _cli(cache=tmp_path, POSFORCE_CACHE_MAX_MB=value)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "POSFORCE_CACHE_MAX_MB" in lines[0] and repr(value) in lines[0]


def test_a_bad_cache_bound_is_a_usage_error_not_a_scenario_error(monkeypatch):
    # the environment is the command's input: a bad POSFORCE_CACHE_MAX_MB is not a bad
    # scenario (issue 19)
    from posforce.derivation.cache import cache_bound
    from posforce.errors import ScenarioError, UsageError

    monkeypatch.setenv("POSFORCE_CACHE_MAX_MB", "abc")
    with pytest.raises(UsageError, match="POSFORCE_CACHE_MAX_MB = 'abc'") as info:
        cache_bound()
    assert not isinstance(info.value, ScenarioError)

"""The cache of generated code (:func:`posforce.derivation.codegen.cache_dir`) within its bound.

Every new diagram structure, constraint or set of unknowns is a new file in the cache
(the model's generated code, ``model_*.py`` with its bytecode, an engine's compiled
library, ``engine_*.so``, and the index file naming it, ``index_*.key``): without a
bound the cache only grows.  :func:`write_generated` writes a new module and the
engine writes a new library, then the cache is pruned down to
``$POSFORCE_CACHE_MAX_MB`` (default :data:`CACHE_MAX_MB`), least recently used first;
:func:`load_generated` imports a module and marks it used (its access time; the
modification time is kept).  A file used in the last :data:`CACHE_GRACE_S` seconds is
never removed (another process may be loading it).  A removed file is generated and
compiled again when it is next needed.  (Kept apart from :mod:`~posforce.derivation.codegen`, whose
source is part of the generated model's cache key.)
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from types import ModuleType

from .codegen import cache_dir, load_module, write_atomically


def load_generated(path: Path) -> ModuleType:
    """Import a generated module from its file (:func:`~.codegen.load_module`), marked used."""
    module = load_module(path)
    mark_used(path)
    return module


def write_generated(path: Path, text: str) -> None:
    """Write a new generated module into the cache, then keep the cache within its
    bound (:func:`prune_cache`: a new module is where the cache grows)."""
    write_atomically(path, text)
    prune_cache(path.parent)


#: the generated files' name prefixes (the model's code, the engines' libraries)
GENERATED = ("model_", "engine_", "index_")
#: the generated files' suffixes (an index file names the library built from an engine's
#: Functions)
SUFFIXES = (".py", ".so", ".key")
#: default bound of the cache, in MB (``$POSFORCE_CACHE_MAX_MB`` overrides it)
CACHE_MAX_MB = 512.0
#: a module used more recently than this (s) is never pruned (another process may be
#: loading it)
CACHE_GRACE_S = 86400.0


def mark_used(path: Path) -> None:
    """Record that ``path`` was used: its access time is set to now and its modification
    time kept."""
    try:
        st = path.stat()
        os.utime(path, ns=(time.time_ns(), st.st_mtime_ns))
    except OSError:  # a read-only cache: nothing is pruned there either
        pass


def cache_entries(directory: Path | None = None) -> list[tuple[Path, list[Path], float, int]]:
    """The generated files of the cache, least recently used first: (file, its files (a
    module and its bytecode, or a library), last use, bytes)."""
    directory = directory or cache_dir()
    pycache = directory / "__pycache__"
    compiled: dict[str, list[Path]] = {}
    if pycache.is_dir():
        for f in pycache.iterdir():
            compiled.setdefault(f.name.split(".", 1)[0], []).append(f)
    entries = []
    for module in directory.iterdir():
        if not (module.name.startswith(GENERATED) and module.suffix in SUFFIXES):
            continue
        files = [module, *compiled.get(module.stem, [])]
        try:
            used = module.stat().st_atime
            size = sum(f.stat().st_size for f in files)
        except OSError:  # removed meanwhile by another process
            continue
        entries.append((module, files, used, size))
    return sorted(entries, key=lambda e: e[2])


def cache_bound() -> float:
    """The cache's bound in bytes: ``$POSFORCE_CACHE_MAX_MB``, else :data:`CACHE_MAX_MB`
    (UsageError naming the variable and value if it is not a positive number: the
    environment is the command's input, not a scenario)."""
    value = os.environ.get("POSFORCE_CACHE_MAX_MB")
    if value is None:
        return CACHE_MAX_MB * 1e6
    try:
        mb = float(value)
    except ValueError:
        mb = math.nan
    if not mb > 0:
        from ..errors import UsageError

        raise UsageError(f"POSFORCE_CACHE_MAX_MB = {value!r}: must be a positive number")
    return mb * 1e6


def _remove(files: list[Path]) -> int:
    freed = 0
    for f in files:
        try:
            size = f.stat().st_size
            f.unlink()
            freed += size
        except OSError:  # gone already
            pass
    return freed


def prune_cache(directory: Path | None = None, max_bytes: float | None = None,
                grace_s: float = CACHE_GRACE_S) -> list[Path]:
    """Remove the least recently used generated modules (with their compiled code) until
    the cache holds at most ``max_bytes`` (default ``$POSFORCE_CACHE_MAX_MB``, else
    :data:`CACHE_MAX_MB`); modules used within ``grace_s`` seconds are kept whatever
    the size.  A removed module is generated and compiled again when next needed.
    Returns the modules removed."""
    bound = cache_bound() if max_bytes is None else max_bytes
    entries = cache_entries(directory)
    total = sum(e[3] for e in entries)
    now = time.time()
    removed = []
    for module, files, used, _ in entries:
        if total <= bound or now - used < grace_s:
            break
        total -= _remove(files)
        removed.append(module)
    return removed


def clear_cache(directory: Path | None = None) -> tuple[int, int]:
    """Remove every generated module and its compiled code: (modules, bytes) removed."""
    entries = cache_entries(directory)
    return len(entries), sum(_remove(files) for _, files, _, _ in entries)


__all__ = ["CACHE_GRACE_S", "CACHE_MAX_MB", "GENERATED", "cache_bound", "cache_entries",
           "clear_cache", "load_generated", "mark_used", "prune_cache", "write_generated"]

"""Names of a run's output files (no Rerun import: ``--no-record`` runs use them too)."""

from __future__ import annotations

import os
from pathlib import Path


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


def free_suffix(paths, force: bool = False) -> str:
    """The suffix ``""``, ``"-1"``, ``"-2"``... that no file of a run's outputs has yet.

    One suffix for all of a run's files (its recordings and its figures), so that a
    rerun without ``force`` neither overwrites the previous run's figures nor gives
    its recordings names that do not match its figures.
    """
    paths = [Path(p) for p in paths]
    if force or not any(p.exists() for p in paths):
        return ""
    k = 1
    while any(with_suffix(p, f"-{k}").exists() for p in paths):
        k += 1
    return f"-{k}"


def with_suffix(path: str | os.PathLike, suffix: str) -> Path:
    """``dir/stem.ext`` as ``dir/stem<suffix>.ext``."""
    path = Path(path)
    return path.with_name(f"{path.stem}{suffix}{path.suffix}")


__all__ = ["free_path", "free_suffix", "with_suffix"]

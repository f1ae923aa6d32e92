"""Names of a run's output files (no Rerun import: ``--no-record`` runs use them too).

``posforce simulate`` claims its names before it runs (:func:`claim_outputs`): one
suffix for all of its files (``""``, ``-1``, ``-2``...), free of existing files and of
the claims of runs still going, taken under a lock of the directory, so that two runs
into one ``--out`` never share a file.  A claim is a hidden file beside the output,
``.NAME.claim``, holding the process ids of the run and of its recording process; a
claim whose processes are all gone (a run killed outright) is stale and taken over.
The lock is ``flock`` on the directory's own descriptor (no lock file is left).
The outputs are written under temporary names (:func:`partial_path` for a recording,
the figures' own) and renamed when complete; the claim goes with the rename.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
from pathlib import Path

from ..errors import UsageError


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


#: the highest suffix a run's outputs get (``stem-10000.rrd``)
MAX_SUFFIX = 10_000


def partial_path(path: str | os.PathLike) -> Path:
    """The temporary name a recording is written under until it is closed."""
    path = Path(path)
    return path.with_name(f".{path.name}.part")


def claim_path(path: str | os.PathLike) -> Path:
    """The hidden file that claims ``path`` for a run."""
    path = Path(path)
    return path.with_name(f".{path.name}.claim")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    except OSError:
        return False
    return True


def claim_owners(path: str | os.PathLike) -> list[int]:
    """The live processes that hold a claim on ``path`` (empty: free, or a stale claim)."""
    try:
        pids = json.loads(claim_path(path).read_text() or "[]")
    except (FileNotFoundError, NotADirectoryError):
        return []
    except (OSError, ValueError):  # unreadable: taken (claims are written whole)
        return [-1]
    return [p for p in pids if isinstance(p, int) and p > 0 and _alive(p)]


@contextlib.contextmanager
def _directory_lock(directory: Path):
    """An exclusive lock of ``directory``'s claims (released by the kernel if we die)."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): the claims are written all the same, but
        yield  # two runs claiming in the same instant may pick the same suffix
        return
    # the directory itself (Linux and the BSDs lock a directory's descriptor): no
    # lock file is left beside the outputs
    fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


class Claims:
    """The names a run claimed (:func:`claim_outputs`); :meth:`release` gives them back."""

    def __init__(self, tag: str, paths: list[Path], pids: list[int]) -> None:
        #: the suffix of every output of the run
        self.tag = tag
        #: the claimed output paths (with the suffix)
        self.paths = paths
        self.pids = pids

    def release(self) -> None:
        """Remove the claims still there that are ours (a rename removed the others)."""
        for path in self.paths:
            claim = claim_path(path)
            try:
                mine = json.loads(claim.read_text() or "[]") == self.pids
            except (OSError, ValueError):
                continue
            if mine:
                claim.unlink(missing_ok=True)


def claim_outputs(paths, force: bool = False, pids: list[int] | None = None) -> Claims:
    """Claim a run's outputs: the first suffix under which none of ``paths`` exists or
    is claimed by a live run (with ``force``: the paths themselves, existing or not).

    Raises :class:`~posforce.errors.UsageError` (exit 2) when ``force`` asks for names
    another running run holds, and when the directory cannot be written.
    """
    paths = [Path(p) for p in paths]
    pids = list(pids or [os.getpid()])
    if not paths:
        return Claims("", [], pids)
    directory = paths[0].parent
    try:
        with _directory_lock(directory):
            k = 0
            while k <= MAX_SUFFIX:
                tag = "" if k == 0 else f"-{k}"
                named = [with_suffix(p, tag) for p in paths]
                held = next(((p, claim_owners(p)) for p in named if claim_owners(p)), None)
                if force and held is not None:
                    pid = held[1][0]
                    raise UsageError(
                        f"--force: {held[0]} is being written by another posforce run"
                        + (f" (process {pid})" if pid > 0 else "") + "; wait for it or "
                        "choose another --out")
                if force or (held is None and not any(p.exists() for p in named)):
                    break
                k += 1
            else:
                raise UsageError(f"--out {directory}: no free name for this run's outputs "
                                 f"up to the suffix -{MAX_SUFFIX} (clean the directory)")
            for p in named:
                _write_claim(claim_path(p), pids)
    except OSError as exc:
        raise UsageError(f"--out {directory}: cannot write there "
                         f"({exc.strerror or type(exc).__name__})") from None
    return Claims(tag, named, pids)


def _write_claim(claim: Path, pids: list[int]) -> None:
    """Write a claim (a stale one is replaced) without ever showing a half-written one."""
    tmp = claim.with_name(f"{claim.name}.{os.getpid()}")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except OSError as exc:
        if exc.errno != errno.EEXIST:
            raise
        tmp.unlink()
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    with os.fdopen(fd, "w") as stream:
        stream.write(json.dumps(pids))
    os.replace(tmp, claim)


def remove_if_empty(directory: str | os.PathLike) -> bool:
    """Remove ``directory`` if it holds nothing but this process's own claims (a run
    that made it and wrote nothing); whether it was removed."""
    directory = Path(directory)
    try:
        entries = list(directory.iterdir())
        for entry in entries:
            if not entry.name.endswith(".claim"):
                return False
            pids = json.loads(entry.read_text() or "[]")
            if not isinstance(pids, list) or os.getpid() not in pids:
                return False
        for entry in entries:
            entry.unlink(missing_ok=True)
        directory.rmdir()
    except (OSError, ValueError):  # not empty after all, gone, or someone else's claim
        return False
    return True


def finish_output(tmp: str | os.PathLike, path: str | os.PathLike) -> None:
    """Give a complete output its name (``tmp`` renamed to ``path``) and drop its claim."""
    os.replace(tmp, path)
    claim_path(path).unlink(missing_ok=True)


__all__ = ["Claims", "claim_outputs", "claim_owners", "claim_path", "finish_output",
           "free_path", "free_suffix", "partial_path", "remove_if_empty", "with_suffix"]

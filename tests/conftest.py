"""The suite's cache of generated and compiled code: one directory for the whole run.

Every test, and every process a test starts (they inherit the environment), reads and
writes the model's generated code and the engines' libraries in one directory,
``$POSFORCE_CACHE_DIR``: each model and engine is derived or compiled once in a run (the
cache is keyed by what it was built from, so sharing it can never hand a test stale
code), and the suite neither reads nor prunes the user's ``~/.cache/posforce``.  Unless
the variable is set before pytest starts (a cache of one's own, or an empty directory
to time the suite cold), it is the checkout's ``.cache-posforce/`` (ignored by git): a
fresh clone starts with it empty, later runs in the same checkout find what earlier
ones built, and the cache keeps itself within its bound.  Under pytest-xdist the
workers inherit the variable from the controller and share the directory (a library or
module is written under a temporary name and renamed: a concurrent reader never sees a
partial one).  Tests of a cold cache (the model's derivation and its progress line, a
Ctrl-C while the model is derived, the cache's own bound) set their own empty directory.
"""

from __future__ import annotations

import os
from pathlib import Path

#: the environment variable of the cache directory (derivation.codegen.cache_dir)
CACHE_ENV = "POSFORCE_CACHE_DIR"
#: the suite's cache when the variable is not set (in .gitignore)
SUITE_CACHE = Path(__file__).resolve().parents[1] / ".cache-posforce"


def pytest_configure(config) -> None:
    # pytest_configure, not a fixture: test modules build scenarios (and so load the
    # model) at import, before any fixture runs; an xdist worker inherits the variable
    if not os.environ.get(CACHE_ENV):
        os.environ[CACHE_ENV] = str(SUITE_CACHE)

"""The one error hierarchy of posforce.

Every error the software raises on purpose is a :class:`PosforceError`; the CLI
(:mod:`posforce.cli`) maps them to exit codes: bad input (:attr:`PosforceError.exit_code`
= 2) or a failure of the run (1).  Anything else -- a ``TypeError``, an
``IndexError``, an unexpected ``ValueError`` -- is a programming error and surfaces
as a traceback.
"""

from __future__ import annotations

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class PosforceError(Exception):
    """Base class of the errors posforce raises on purpose."""

    #: exit status of the CLI for this error
    exit_code: int = EXIT_FAILED


class UsageError(PosforceError):
    """Bad command-line input (a missing file, an unusable --out directory)."""

    exit_code = EXIT_BAD_INPUT


class ScenarioError(PosforceError, ValueError):
    """A scenario (or sweep) file or value is invalid; the message names the key and value."""

    exit_code = EXIT_BAD_INPUT


class ModelError(PosforceError, ValueError):
    """The model cannot be built for these inputs (parameters, constraint, unknowns)."""

    exit_code = EXIT_BAD_INPUT


class AlgebraicLoopError(PosforceError, ValueError):
    """The declared feedthrough of a diagram's blocks forms a cycle."""

    exit_code = EXIT_BAD_INPUT


class IntegrationError(PosforceError, RuntimeError):
    """The integration failed: the solver gave up, the state diverged or the step collapsed."""


class BudgetExceeded(IntegrationError):
    """More right-hand-side evaluations than the run's budget allows (a stalled integration)."""


class SweepInterrupted(PosforceError):
    """A sweep was stopped by Ctrl-C; the finished rows are on disk."""

    exit_code = EXIT_INTERRUPTED


class RecordingError(PosforceError):
    """A recording cannot be written, read or checked."""


class SnapshotError(RecordingError):
    """A snapshot of a recording cannot be rendered."""


class RendererUnavailable(SnapshotError):
    """No software renderer for the headless viewer (Debian's mesa-vulkan-drivers)."""


__all__ = [
    "EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_INTERRUPTED", "AlgebraicLoopError",
    "BudgetExceeded", "IntegrationError", "ModelError", "PosforceError", "RecordingError",
    "RendererUnavailable", "ScenarioError", "SnapshotError", "SweepInterrupted", "UsageError",
]

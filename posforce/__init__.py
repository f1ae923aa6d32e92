"""posforce: position-force control of a nonholonomic mobile manipulator.

The public API, in the order a run uses it::

    import posforce

    scenario = posforce.load_scenario()             # the paper's scenario (package data)
    model = posforce.numeric_model(scenario.params)  # Q, C, D, ML, CL, DL, ...
    diagram = posforce.build_diagram(scenario, "adaptive")
    run = posforce.simulate(scenario, "adaptive")    # t, signals, summary

Subpackages: :mod:`posforce.derivation` (the symbolic model and its generated code),
:mod:`posforce.blocks` (the control laws as python-control systems),
:mod:`posforce.simulation` (scenario, diagram, engine, runner),
:mod:`posforce.recording` (Rerun), :mod:`posforce.report` (summary, figures),
:mod:`posforce.verification` (identities, the paper's print, the theorems).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__all__ = ["build_diagram", "load_scenario", "numeric_model", "simulate"]

if TYPE_CHECKING:  # pragma: no cover
    from .derivation import numeric_model
    from .simulation.diagram import build_diagram
    from .simulation.runner import simulate
    from .simulation.scenario import load_scenario

_LAZY = {
    "numeric_model": ("derivation", "numeric_model"),
    "load_scenario": ("simulation.scenario", "load_scenario"),
    "build_diagram": ("simulation.diagram", "build_diagram"),
    "simulate": ("simulation.runner", "simulate"),
}


def __getattr__(name: str) -> Any:
    """The public functions, imported on first use (``import posforce`` stays cheap)."""
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(f".{module}", __name__), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'posforce' has no attribute {name!r}")

"""The summary table of a run, shared by ``posforce simulate`` and ``posforce inspect``."""

from __future__ import annotations

import math

from ..simulation.metrics import ACTUATORS

#: row labels of the table where the summary's key alone does not say what a list holds
LABELS: dict[str, str] = {
    "peak_abs_torque_each": f"peak_abs_torque_each ({', '.join(ACTUATORS)})",
    "peak_abs_torque_each_t": "peak_abs_torque_each_t [s]",
    "peak_abs_torque_t": "peak_abs_torque_t [s]",
    "peak_abs_u_f_t": "peak_abs_u_f_t [s]",
}


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, float):
        if value == 0 or (1e-3 <= abs(value) < 1e5):
            return f"{value:.4g}"
        return f"{value:.3e}" if math.isfinite(value) else str(value)
    return str(value)


def format_summary(summaries: dict[str, dict]) -> str:
    """A plain-text table: one row per quantity (labelled as in :data:`LABELS`), one
    column per case."""
    cases = list(summaries)
    keys: list[str] = []
    for s in summaries.values():
        keys += [k for k in s if k not in keys]
    labels = [LABELS.get(k, k) for k in keys]
    width = max(len(k) for k in labels) + 2
    cells = {c: [_fmt(summaries[c].get(k)) for k in keys] for c in cases}
    colw = {c: max(14, len(c) + 2, *(len(v) + 2 for v in cells[c])) for c in cases}
    lines = ["".ljust(width) + "".join(c.rjust(colw[c]) for c in cases)]
    for i, k in enumerate(labels):
        lines.append(k.ljust(width) + "".join(cells[c][i].rjust(colw[c]) for c in cases))
    return "\n".join(lines)

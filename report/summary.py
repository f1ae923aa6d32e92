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
    "peak_abs_torque_cmd_each": f"peak_abs_torque_cmd_each ({', '.join(ACTUATORS)})",
    "peak_abs_torque_cmd_each_t": "peak_abs_torque_cmd_each_t [s]",
    "peak_abs_torque_cmd_t": "peak_abs_torque_cmd_t [s]",
    "saturation_time_each": f"saturation_time_each ({', '.join(ACTUATORS)}) [s]",
    "saturation_time": "saturation_time (longest) [s]",
    "negative_lambda_h_time": "negative_lambda_h_time [s]",
    "negative_lambda_h_span": "negative_lambda_h_span (first start, last end) [s]",
    "min_lambda_h": "min_lambda_h [N]",
    "min_lambda_h_t": "min_lambda_h_t [s]",
    "time_in_air": "time_in_air [s]",
    "highest_lift": "highest_lift (max phi) [m]",
    "highest_lift_t": "highest_lift_t [s]",
    "landing_speeds": "landing_speeds (J_w w_dot before each landing) [m/s]",
}

#: keys the table leaves to ``--json`` (a unilateral floor's event list: the table has
#: its counts)
NOT_SHOWN = frozenset({"unilateral_events"})

#: the summary's key of the negative-contact intervals, shown one interval a row
INTERVALS_KEY = "negative_lambda_h_intervals"

#: how many of those intervals the table shows (``--json`` has the summary's first
#: :data:`~posforce.simulation.metrics.NEGATIVE_INTERVALS_LISTED`)
INTERVALS_SHOWN = 5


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


def _interval_rows(summaries: dict[str, dict]) -> list[tuple[str, dict[str, str]]]:
    """The rows of the negative-contact intervals: the first :data:`INTERVALS_SHOWN`,
    ``start .. end``, one a row, and how many the table does not show (``--json`` lists
    the first :data:`~posforce.simulation.metrics.NEGATIVE_INTERVALS_LISTED`)."""
    lists = {c: s.get(INTERVALS_KEY) or [] for c, s in summaries.items()}
    rows = []
    for i in range(min(INTERVALS_SHOWN, max(len(v) for v in lists.values()))):
        cells = {c: f"{_fmt(v[i][0])} .. {_fmt(v[i][1])}" if i < len(v) else "-"
                 for c, v in lists.items()}
        rows.append((f"negative_lambda_h interval {i + 1} [s]", cells))
    hidden = {}
    for c, s in summaries.items():
        if INTERVALS_KEY in s:
            count = int(s.get("negative_lambda_h_count", len(lists[c])))
            hidden[c] = count - min(INTERVALS_SHOWN, len(lists[c]))
    if any(hidden.values()):
        rows.append(("negative_lambda_h intervals not shown",
                     {c: str(hidden[c]) if c in hidden else "-" for c in summaries}))
    return rows


def format_summary(summaries: dict[str, dict]) -> str:
    """A plain-text table: one row per quantity (labelled as in :data:`LABELS`), one
    column per case; the negative-contact intervals one a row (the first
    :data:`INTERVALS_SHOWN`, then how many more there are)."""
    cases = list(summaries)
    keys: list[str] = []
    for s in summaries.values():
        keys += [k for k in s if k not in keys and k not in NOT_SHOWN]
    rows: list[tuple[str, dict[str, str]]] = []
    for k in keys:
        if k == INTERVALS_KEY:
            rows += _interval_rows(summaries)
        else:
            rows.append((LABELS.get(k, k), {c: _fmt(summaries[c].get(k)) for c in cases}))
    width = max((len(label) for label, _ in rows), default=0) + 2
    colw = {c: max(14, len(c) + 2, *(len(r[c]) + 2 for _, r in rows)) for c in cases}
    lines = ["".ljust(width) + "".join(c.rjust(colw[c]) for c in cases)]
    for label, r in rows:
        lines.append(label.ljust(width) + "".join(r[c].rjust(colw[c]) for c in cases))
    return "\n".join(lines)

"""The metrics of one sweep point, computed from its run (``RunResult``).

Peaks come from the run's summary, which takes them over the whole transient (the
output grid, every accepted solver step and the dense output at its midpoint, see
:func:`posforce.simulation.metrics.summarize`), never from the output grid alone: a
run whose summary has no such peak raises :class:`DensePeakMissing`.  "Steady" is
the last ``steady_window`` seconds of the run (at most its second half).  Names:

=========================  =====================================================
``final_abs_e1..3``        |e_i| at the end of the run [m, rad]
``peak_abs_e1..3``         max |e_i| over the run
``steady_mean_e_lambda``   mean of e_lambda = lambda_h - lambda_d over the steady window [N]
``peak_abs_e_lambda``      max |e_lambda| [N]
``peak_abs_torque``        max |u| over all four torques [N m]
``peak_abs_u_f``           max |u_f|, the force controller's output of (26) [N]
``final_a_hat``            a_hat at the end, one column ``final_<name>_hat`` per unknown
``a_hat_settle_time``      the time from which a_hat stays within 1 % of the plant's true
                           value, ``settle_<name>_hat`` [s] (NaN: not by the end)
``predicted_e_lambda``     the software's prediction of the steady force error,
                           mean of lambda_0 / (1 + K_f) over the steady window, lambda_0 =
                           the contact force the position torques alone produce
                           (:mod:`posforce.verification.theorems`, (*)); on request only
``steady_std_e_lambda``    standard deviation of e_lambda over the steady window (on the
                           output grid) [N]; on request only
``saturation_time``        the longest time any actuator saturated (|u_cmd| > its
                           ``[actuators] torque_limit``, the summary's) [s]; NaN without
                           limits; on request only
``peak_abs_torque_cmd``    max |u_cmd|, the commanded torque before the limits, over the
                           run (the summary's) [N m]; NaN without limits; on request only
``lift_offs``              lift-offs of the tip from a unilateral floor (the summary's);
                           NaN on the bilateral constraint; on request only
``time_in_air``            the time the tip spent off a unilateral floor [s]; NaN on
                           the bilateral constraint; on request only
``highest_lift``           phi's largest value in the air (a unilateral floor) [m]; on
                           request only
``negative_contact_time``  the time in which a bilateral run's contact force was
                           negative (the floor pulled; the summary's) [s]; on request only
``rhs_evaluations``        right-hand-side evaluations of the run
``wall_s``                 wall time of the point (scenario, run and metrics) [s]
=========================  =====================================================
"""

from __future__ import annotations

import math

import numpy as np

#: the metrics read from the run's summary as they are: metric -> summary key (NaN where
#: the run has no such entry: no actuator limits, a bilateral or a unilateral floor)
SUMMARY_METRICS: dict[str, str] = {
    "saturation_time": "saturation_time", "peak_abs_torque_cmd": "peak_abs_torque_cmd",
    "lift_offs": "lift_offs", "time_in_air": "time_in_air", "highest_lift": "highest_lift",
    "negative_contact_time": "negative_lambda_h_time",
}
#: the metrics a sweep file may name
METRICS: tuple[str, ...] = (
    "final_abs_e1", "final_abs_e2", "final_abs_e3",
    "peak_abs_e1", "peak_abs_e2", "peak_abs_e3",
    "steady_mean_e_lambda", "peak_abs_e_lambda", "peak_abs_torque",
    "peak_abs_u_f", "final_a_hat", "a_hat_settle_time", "predicted_e_lambda",
    "rhs_evaluations", "wall_s",
) + ("steady_std_e_lambda",) + tuple(SUMMARY_METRICS)
#: computed only when a sweep file asks for them
OPTIONAL_METRICS: tuple[str, ...] = ("predicted_e_lambda", "steady_std_e_lambda",
                                     *SUMMARY_METRICS)
#: the default list of a sweep file
STANDARD_METRICS: tuple[str, ...] = tuple(m for m in METRICS if m not in OPTIONAL_METRICS)
#: a_hat within this fraction of the true value counts as converged
SETTLE_FRACTION = 0.01


def metric_columns(metric: str, unknowns) -> list[str]:
    """The result columns of one metric (one per unknown for the a_hat metrics)."""
    if metric == "final_a_hat":
        return [f"final_{u}_hat" for u in unknowns]
    if metric == "a_hat_settle_time":
        return [f"settle_{u}_hat" for u in unknowns]
    return [metric]


def steady_mask(t: np.ndarray, window: float) -> np.ndarray:
    """The samples of the steady window: the last ``window`` s, at most the second half."""
    if not t.size:
        return np.zeros(0, dtype=bool)
    width = min(float(window), 0.5 * float(t[-1] - t[0]))
    return t >= t[-1] - width


def settle_time(t: np.ndarray, estimate: np.ndarray, truth: float,
                fraction: float = SETTLE_FRACTION) -> float:
    """The first time from which ``estimate`` stays within ``fraction`` of ``truth``."""
    outside = np.abs(estimate - truth) > fraction * abs(truth)
    if not outside.any():
        return float(t[0])
    last = int(np.nonzero(outside)[0][-1])
    return float(t[last + 1]) if last + 1 < t.size else math.nan


def predicted_force_error(run, scenario, window: float) -> float:
    """Mean over the steady window of lambda_0 / (1 + K_f) (nonadaptive, one constraint).

    lambda_0 = lam_free + lam_gain u_p: the contact force the plant would produce
    under the position torques alone, from the plant's own terms along the run.
    """
    from ..blocks.plant import PlantCore
    from ..blocks.ports import as_matrix
    from ..simulation.diagram import plant_model_for

    t = np.asarray(run.t, float)
    mask = steady_mask(t, window)
    core = PlantCore(plant_model_for(scenario))
    q, dw = np.asarray(run.signals["q"])[mask], np.asarray(run.signals["dw"])[mask]
    up = np.asarray(run.signals["u_p"])[mask]
    lam0 = np.empty(int(mask.sum()))
    for i in range(lam0.size):
        terms = core.terms(np.concatenate((q[i], dw[i])), scenario.alpha, scenario.beta)
        lam_free, lam_gain = terms[5], terms[6]
        lam0[i] = (lam_free + lam_gain @ up[i])[0]
    Kf = float(as_matrix(scenario.gains.Kf, 1)[0, 0])
    return float(np.mean(lam0)) / (1.0 + Kf)


class DensePeakMissing(RuntimeError):
    """A metric needs a peak over the whole transient and the run's summary has none.

    Not a :class:`~posforce.errors.PosforceError`: a completed run always has its dense
    peaks, so this is an error in the code (a summary made without ``dense``), never
    replaced by the output grid's value.
    """


#: the metrics that are peaks over the whole transient, read from the run's summary
DENSE_PEAKS: tuple[str, ...] = ("peak_abs_e1", "peak_abs_e2", "peak_abs_e3",
                                "peak_abs_e_lambda", "peak_abs_torque", "peak_abs_u_f")


def dense_peak(summary: dict, key: str) -> float:
    """The peak ``key`` of a run's summary, taken over its dense output as well.

    Raises
    ------
    DensePeakMissing
        when the summary has no such peak, or took its peaks over the grid alone
        (``peak_dense_samples`` missing or 0).
    """
    samples = summary.get("peak_dense_samples")
    if not samples:
        raise DensePeakMissing(f"{key}: the run's summary has no peaks over its solver "
                               f"steps (peak_dense_samples = {samples!r}); the output "
                               "grid's would miss the transient")
    value = summary.get(key)
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise DensePeakMissing(f"{key}: not in the run's summary (got {value!r})")
    return float(value)


def measure(run, scenario, metrics, window: float) -> dict:
    """The metrics (columns, see the module docstring) of one completed run.

    Raises
    ------
    DensePeakMissing
        when the run's summary lacks a peak over the whole transient.
    """
    t = np.asarray(run.t, float)
    s = run.signals
    summary = run.summary or {}
    e = np.asarray(s["e"], float)
    el = np.asarray(s["e_lambda"], float)[:, 0]
    mask = steady_mask(t, window)
    out: dict = {}
    for i in range(3):
        out[f"final_abs_e{i + 1}"] = float(abs(e[-1, i]))
    for key in DENSE_PEAKS:
        out[key] = dense_peak(summary, key)
    out["steady_mean_e_lambda"] = float(np.mean(el[mask]))
    a_hat = np.asarray(s.get("a_hat", np.zeros((t.size, 0))), float)
    for j, name in enumerate(run.unknowns):
        has = a_hat.ndim == 2 and a_hat.shape[1] > j
        out[f"final_{name}_hat"] = float(a_hat[-1, j]) if has else math.nan
        out[f"settle_{name}_hat"] = (settle_time(t, a_hat[:, j], run.a_true[j]) if has
                                     else math.nan)
    if "steady_std_e_lambda" in metrics:
        out["steady_std_e_lambda"] = float(np.std(el[mask]))
    for metric, key in SUMMARY_METRICS.items():
        if metric in metrics:
            value = summary.get(key)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            out[metric] = float(value) if ok else math.nan
    if "predicted_e_lambda" in metrics:
        out["predicted_e_lambda"] = predicted_force_error(run, scenario, window)
    return out


__all__ = ["DENSE_PEAKS", "METRICS", "OPTIONAL_METRICS", "SETTLE_FRACTION", "STANDARD_METRICS",
           "SUMMARY_METRICS", "DensePeakMissing", "dense_peak", "measure", "metric_columns",
           "predicted_force_error", "settle_time", "steady_mask"]

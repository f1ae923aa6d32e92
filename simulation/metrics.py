"""The numbers a run reports: final and peak values of its signals.

A run is described by its time vector ``t`` (N,) and a dict of signals, each an
array (N, dim); see :data:`SIGNALS`.
"""

from __future__ import annotations

import numpy as np

#: the signals of a run: name -> (description, unit)
SIGNALS: dict[str, tuple[str, str]] = {
    "q": ("generalized coordinates (x, y, theta, phi_l, phi_r, q1, q2)", "m, rad"),
    "dw": ("velocity in linearizing coordinates (xi1_dot, q1_dot, q2_dot)", "m/s, rad/s"),
    "zeta": ("free coordinates zeta = (xi1, q1)", "m, rad"),
    "zeta_d": ("desired zeta_d (50)", "m, rad"),
    "e": ("position error e = zeta - zeta_d", "m, rad"),
    "lambda_h": ("contact force lambda_h", "N"),
    "lambda_d": ("desired force lambda_d", "N"),
    "e_lambda": ("force error lambda_h - lambda_d", "N"),
    "phi": ("holonomic constraint value phi", "m"),
    "u": ("torques (tau_l, tau_r, tau_1, tau_2): applied (clipped by the actuators' limits, "
          "if any)", "N m"),
    "u_cmd": ("commanded torques (the allocation's (24)), with actuator limits only", "N m"),
    "t_sat": ("time each actuator saturated so far (|u_cmd| > limit), with actuator limits "
              "only", "s"),
    "u_p": ("position-control torques u_p of (24)-(25)", "N m"),
    "u_f": ("force-control signal u_f of (26)", "N"),
    "a_hat": ("parameter estimates a_hat (36)", "SI"),
    "V": ("Lyapunov function V (27) or V_a (37)", "J"),
}


#: the actuators of the torque u, in its order (the columns of ``peak_abs_torque_each``)
ACTUATORS: tuple[str, ...] = ("tau_l", "tau_r", "tau_1", "tau_2")


def peak_abs(t: np.ndarray, values: np.ndarray, dense_t: np.ndarray | None = None,
             dense_values: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The peak of |values| per column and the time it is reached, over all samples.

    ``values`` (N, k) at the times ``t`` (N,) and, given, ``dense_values`` (M, k) at
    ``dense_t`` (M,) (the accepted steps and their midpoints, ``RunResult.dense``).
    Returns ``(peaks, times)``, each (k,); the first time of a peak reached twice.
    A peak is the largest sample: the largest value the run computed, not an
    extrapolation between samples.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    v = v[:, None] if v.ndim == 1 else v
    if dense_values is not None:
        if dense_t is None:
            raise ValueError("peak_abs: dense_values without their times dense_t")
        dt = np.asarray(dense_t, dtype=float)
        dv = np.asarray(dense_values, dtype=float)
        dv = dv[:, None] if dv.ndim == 1 else dv
        t, v = np.concatenate((t, dt)), np.concatenate((v, dv))
    if not t.size:
        return np.zeros(v.shape[1]), np.zeros(v.shape[1])
    a = np.abs(v)
    # the earliest sample of each column's peak (grid and dense interleaved in time)
    order = np.argsort(t, kind="stable")
    k = order[np.argmax(a[order], axis=0)]
    columns = np.arange(a.shape[1])
    return a[k, columns], t[k]


#: how many of the negative-contact intervals the summary lists (their count is always whole)
NEGATIVE_INTERVALS_LISTED = 20


def negative_intervals(t: np.ndarray, values: np.ndarray, dense_t: np.ndarray | None = None,
                       dense_values: np.ndarray | None = None,
                       listed: int = NEGATIVE_INTERVALS_LISTED) -> dict:
    """The intervals in which a scalar signal is negative, and its most negative value.

    Parameters
    ----------
    t, values
        The output grid (N,) and the signal there, (N,) or (N, 1).
    dense_t, dense_values
        Given, the same signal at more times (M,) (``RunResult.dense``: every accepted
        solver step and the solver's dense output at its midpoint).
    listed
        How many intervals are listed (the first ones); the count covers all.

    Returns
    -------
    dict
        ``count`` (int), ``total`` (the summed length [s]), ``intervals`` (the first
        ``listed`` as ``[start, end]``), ``span`` (``[start, end]`` from the first
        interval's start to the last one's end, None without any), ``min`` and ``min_t``
        (the smallest sample and the first time it is reached; 0 and 0 without samples).

    Notes
    -----
    The grid and the dense samples are merged in time order. An interval is a run of
    consecutive negative samples; it starts and ends at the zero crossings, located by
    linear interpolation between the negative sample and its non-negative neighbour
    (at the negative sample itself if that neighbour is not finite), or at the first
    or last sample when the signal is negative there. The crossings are as accurate as
    the samples are dense (for a run: within one half of a solver step), and a sign
    change that no sample catches is not seen. Zero is not negative; a non-finite
    sample is not negative. ``min`` is a sample, not an extrapolation.
    """
    t = np.asarray(t, dtype=float).ravel()
    v = np.asarray(values, dtype=float).reshape(t.size, -1)[:, 0]
    if dense_values is not None:
        if dense_t is None:
            raise ValueError("negative_intervals: dense_values without their times dense_t")
        dt = np.asarray(dense_t, dtype=float).ravel()
        dv = np.asarray(dense_values, dtype=float).reshape(dt.size, -1)[:, 0]
        t, v = np.concatenate((t, dt)), np.concatenate((v, dv))
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    out: dict = {"count": 0, "total": 0.0, "intervals": [], "span": None, "min": 0.0,
                 "min_t": 0.0}
    finite = np.isfinite(v)
    if finite.any():
        k = int(np.argmin(np.where(finite, v, np.inf)))
        out["min"], out["min_t"] = float(v[k]), float(t[k])
    neg = finite & (v < 0)
    if not neg.any():
        return out
    edge = np.diff(neg.astype(np.int8))
    first = np.flatnonzero(edge == 1) + 1  # the first negative sample of a run
    last = np.flatnonzero(edge == -1)  # the last negative sample of a run
    if neg[0]:
        first = np.concatenate(([0], first))
    if neg[-1]:
        last = np.concatenate((last, [v.size - 1]))

    def crossing(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        # between the negative sample i and its non-negative neighbour j (one step away)
        with np.errstate(invalid="ignore", divide="ignore"):
            f = v[i] / (v[i] - v[j])
        f = np.where(np.isfinite(f), f, 0.0)
        return t[i] + f * (t[j] - t[i])

    start, end = t[first].copy(), t[last].copy()
    inner = first > 0
    start[inner] = crossing(first[inner], first[inner] - 1)
    inner = last < v.size - 1
    end[inner] = crossing(last[inner], last[inner] + 1)
    out["count"] = int(start.size)
    out["total"] = float(np.sum(end - start))
    out["intervals"] = np.column_stack((start, end))[:listed].tolist()
    out["span"] = [float(start[0]), float(end[-1])]
    return out


def summarize(t: np.ndarray, signals: dict[str, np.ndarray], extra: dict | None = None,
              dense: dict[str, np.ndarray] | None = None,
              dense_t: np.ndarray | None = None) -> dict:
    """Final and peak values of the errors, constraint, torques and estimates.

    Peaks are taken over the whole run, like the paper's figures: over the output
    grid and, given ``dense`` (the same signals at every accepted solver step and
    the solver's dense output at its midpoint, at the times ``dense_t``, see
    ``RunResult.dense``), over those too, so a peak between two output points is not
    missed; ``peak_dense_samples`` counts them (0: the peaks are the grid's alone).  The
    torque's peak is reported over all four actuators (``peak_abs_torque``, at
    ``peak_abs_torque_t``) and per actuator (``peak_abs_torque_each``, at
    ``peak_abs_torque_each_t``, in the order of :data:`ACTUATORS`), the force
    controller's output likewise (``peak_abs_u_f``, ``peak_abs_u_f_t``).  Where the
    contact force ``lambda_h`` was negative (the floor had to pull the tip), over the
    same samples (:func:`negative_intervals`): ``negative_lambda_h_count`` intervals,
    ``negative_lambda_h_time`` seconds in all, the first
    :data:`NEGATIVE_INTERVALS_LISTED` of them as ``[start, end]``
    (``negative_lambda_h_intervals``), the first one's start and the last one's end
    (``negative_lambda_h_span``), and the most negative value, or the smallest if
    none is negative (``min_lambda_h``, at ``min_lambda_h_t``).  With actuator limits
    (signals ``u_cmd`` and ``t_sat``, :mod:`posforce.blocks.actuator`) the torque's
    peaks are the applied torque's; the commanded torque's are
    ``peak_abs_torque_cmd`` (at ``peak_abs_torque_cmd_t``) and per actuator
    ``peak_abs_torque_cmd_each`` (at ``peak_abs_torque_cmd_each_t``), and
    ``saturation_time_each`` is the time each actuator saturated (|u_cmd| > limit;
    ``t_sat`` at the end, integrated by the solver as a state) and
    ``saturation_time`` the longest of them.  The final
    ``e_lambda`` is signed.  ``extra`` (wall time, right-hand-side evaluations, ...)
    is appended as given.
    """
    t = np.asarray(t, dtype=float)
    dense = dense or {}
    if dense and dense_t is None:
        raise ValueError("summarize: dense signals without their times dense_t")
    dense_t = np.asarray(dense_t if dense_t is not None else np.zeros(0), dtype=float)

    def peaks(name: str) -> tuple[np.ndarray, np.ndarray]:
        if name in dense:
            return peak_abs(t, signals[name], dense_t, dense[name])
        return peak_abs(t, signals[name])

    def peak(name: str, column: int) -> float:
        return float(peaks(name)[0][column])

    e = np.asarray(signals["e"], dtype=float)
    el = np.asarray(signals["e_lambda"], dtype=float)[:, 0]
    phi = np.asarray(signals["phi"], dtype=float)[:, 0]
    out: dict = {
        "t_end": float(t[-1]) if t.size else 0.0,
        "samples": int(t.size),
        "peak_dense_samples": int(dense_t.size) if dense else 0,
    }
    for i in range(e.shape[1]):
        out[f"final_abs_e{i + 1}"] = float(abs(e[-1, i]))
        out[f"peak_abs_e{i + 1}"] = peak("e", i)
    out["final_e_lambda"] = float(el[-1])
    out["peak_abs_e_lambda"] = peak("e_lambda", 0)
    out["final_abs_phi"] = float(abs(phi[-1]))
    out["peak_abs_phi"] = peak("phi", 0)
    for signal, key in (("u", "peak_abs_torque"), ("u_cmd", "peak_abs_torque_cmd")):
        if signal in signals:  # applied, then commanded torque
            values, times = peaks(signal)
            k = int(np.argmax(values))
            out[key] = float(values[k])
            out[f"{key}_t"] = float(times[k])
            out[f"{key}_each"] = [float(v) for v in values]
            out[f"{key}_each_t"] = [float(v) for v in times]
    if "t_sat" in signals and t.size:
        each = np.asarray(signals["t_sat"], dtype=float)[-1]
        out["saturation_time_each"] = [float(v) for v in each]
        out["saturation_time"] = float(each.max())
    if "u_f" in signals:
        values, times = peaks("u_f")
        k = int(np.argmax(values))
        out["peak_abs_u_f"] = float(values[k])
        out["peak_abs_u_f_t"] = float(times[k])
    if "lambda_h" in signals:
        neg = negative_intervals(t, signals["lambda_h"], dense_t if "lambda_h" in dense else None,
                                 dense.get("lambda_h"))
        out["negative_lambda_h_count"] = neg["count"]
        out["negative_lambda_h_time"] = neg["total"]
        out["negative_lambda_h_intervals"] = neg["intervals"]
        out["negative_lambda_h_span"] = neg["span"]
        out["min_lambda_h"] = neg["min"]
        out["min_lambda_h_t"] = neg["min_t"]
    if "a_hat" in signals and np.asarray(signals["a_hat"]).size:
        ah = np.asarray(signals["a_hat"], dtype=float)
        out["final_a_hat"] = [float(v) for v in ah[-1]]
        both = np.concatenate([ah] + ([np.asarray(dense["a_hat"], float)]
                                      if "a_hat" in dense else []))
        out["min_a_hat"] = [float(v) for v in both.min(axis=0)]
        out["max_a_hat"] = [float(v) for v in both.max(axis=0)]
        out["peak_abs_a_hat"] = [float(v) for v in np.abs(both).max(axis=0)]
    else:
        out["final_a_hat"] = None
    out.update(extra or {})
    return out

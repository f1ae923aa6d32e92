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
    "u": ("torques (tau_l, tau_r, tau_1, tau_2)", "N m"),
    "u_p": ("position-control torques u_p of (24)-(25)", "N m"),
    "u_f": ("force-control signal u_f of (26)", "N"),
    "a_hat": ("parameter estimates a_hat (36)", "SI"),
    "V": ("Lyapunov function V (27) or V_a (37)", "J"),
}


def summarize(t: np.ndarray, signals: dict[str, np.ndarray], extra: dict | None = None,
              dense: dict[str, np.ndarray] | None = None) -> dict:
    """Final and peak values of the errors, constraint and estimates.

    Peaks are taken over the whole run, like the paper's figures: over the output
    grid and, given ``dense`` (the same signals at every accepted solver step and
    the solver's dense output between, see ``RunResult.dense``), over those too,
    so a peak between two output points is not missed.  The final ``e_lambda`` is
    signed.  ``extra`` (wall time, right-hand-side evaluations, ...) is appended as
    given.
    """
    t = np.asarray(t, dtype=float)

    def peak(name: str, column: int | None = None) -> float:
        parts = [signals[name]] + ([dense[name]] if dense and name in dense else [])
        values = np.concatenate([np.asarray(v, dtype=float) for v in parts])
        values = values if column is None else values[:, column]
        return float(np.max(np.abs(values))) if values.size else 0.0

    e = np.asarray(signals["e"], dtype=float)
    el = np.asarray(signals["e_lambda"], dtype=float)[:, 0]
    phi = np.asarray(signals["phi"], dtype=float)[:, 0]
    out: dict = {
        "t_end": float(t[-1]) if t.size else 0.0,
        "samples": int(t.size),
    }
    for i in range(e.shape[1]):
        out[f"final_abs_e{i + 1}"] = float(abs(e[-1, i]))
        out[f"peak_abs_e{i + 1}"] = peak("e", i)
    out["final_e_lambda"] = float(el[-1])
    out["peak_abs_e_lambda"] = peak("e_lambda", 0)
    out["final_abs_phi"] = float(abs(phi[-1]))
    out["peak_abs_phi"] = peak("phi", 0)
    if "a_hat" in signals and np.asarray(signals["a_hat"]).size:
        ah = np.asarray(signals["a_hat"], dtype=float)
        out["final_a_hat"] = [float(v) for v in ah[-1]]
        both = np.concatenate([ah] + ([np.asarray(dense["a_hat"], float)]
                                      if dense and "a_hat" in dense else []))
        out["min_a_hat"] = [float(v) for v in both.min(axis=0)]
        out["max_a_hat"] = [float(v) for v in both.max(axis=0)]
        out["peak_abs_a_hat"] = [float(v) for v in np.abs(both).max(axis=0)]
    else:
        out["final_a_hat"] = None
    out.update(extra or {})
    return out

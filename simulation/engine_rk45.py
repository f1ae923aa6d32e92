"""A compiled Dormand-Prince 5(4) integrator: scipy's ``RK45``, step for step, in numba.

The same tableau (taken from ``scipy.integrate.RK45`` when the engine module is
written), the same error norm, step-size control, initial step and quartic dense
output.  The functions below are templates: :mod:`posforce.simulation.engine`
copies them into the generated engine module of a diagram, where the global
``rhs`` is that diagram's compiled right-hand side, and compiles them there.

:func:`rk45_advance` integrates until a stop time, a number of steps or a
failure, and returns to Python, so that the runner can flush, draw progress and
see Ctrl-C between chunks.  It fills the output grid from the dense output, and
keeps every accepted step's end point and midpoint (the samples of the peaks).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import RK45

#: status codes of :func:`rk45_advance`
RUNNING, DONE, STEP_TOO_SMALL, DIVERGED, BUDGET = 0, 1, 2, 3, 4
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
TABLEAU = {"A": np.ascontiguousarray(RK45.A, dtype=np.float64),
           "B": np.ascontiguousarray(RK45.B, dtype=np.float64),
           "C": np.ascontiguousarray(RK45.C, dtype=np.float64),
           "E": np.ascontiguousarray(RK45.E, dtype=np.float64),
           "P": np.ascontiguousarray(RK45.P, dtype=np.float64)}
TABLEAU_A, TABLEAU_B, TABLEAU_C, TABLEAU_E, TABLEAU_P = (TABLEAU[k] for k in "ABCEP")
ERROR_EXPONENT = -1.0 / (RK45.error_estimator_order + 1)
INITIAL_ORDER = RK45.error_estimator_order


def rhs(t, x, P):  # pragma: no cover - replaced by the diagram's compiled rhs
    raise RuntimeError("engine_rk45's functions run only inside a generated engine module")


def rms(v):
    """The root-mean-square norm of scipy's solvers."""
    return np.sqrt(np.sum(v * v) / v.shape[0])


def initial_trial_step(t0, y0, f0, t_bound, rtol, atol):
    """scipy's ``select_initial_step`` for RK45 (Hairer, Norsett, Wanner II.4), first half:
    the trial step h0 (the caller evaluates the right-hand side at t0 + h0, then calls
    :func:`initial_step`; neither calls ``rhs``, so neither links the diagram's code)."""
    interval = abs(t_bound - t0)
    scale = atol + np.abs(y0) * rtol
    d0 = rms(y0 / scale)
    d1 = rms(f0 / scale)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    return min(h0, interval)


def initial_step(t0, y0, f0, f1, h0, t_bound, rtol, atol):
    """The second half of ``select_initial_step``: f1 = rhs(t0 + h0, y0 + h0 f0)."""
    interval = abs(t_bound - t0)
    scale = atol + np.abs(y0) * rtol
    d1 = rms(f0 / scale)
    d2 = rms((f1 - f0) / scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (INITIAL_ORDER + 1))
    return min(100.0 * h0, h1, interval)


def rk45_advance(state, y, f, K, t_bound, t_stop, max_steps, rtol, atol, max_state,
                 budget, P, grid, out_y, peak_t, peak_y):  # P: the engine's theta
    """Integrate from ``state[0]`` until ``t_stop`` (or ``max_steps`` accepted steps).

    ``state`` = [t, h_abs, nfev, next grid index, number of peak samples, status]
    (float64, updated in place; h_abs = 0 at the start: the initial step is chosen as
    scipy does, with one evaluation); ``y``, ``f`` the state and its derivative at t
    (updated in place); ``K`` the stage work array (7, n).  Grid points reached are
    written into ``out_y``; each accepted step's end point and midpoint into
    ``peak_t``, ``peak_y`` (until they are full: the runner empties them).
    Returns the status (RUNNING, DONE or a failure code).
    """
    A, B, C, E, Pd = TABLEAU_A, TABLEAU_B, TABLEAU_C, TABLEAU_E, TABLEAU_P
    n = y.shape[0]
    t = state[0]
    h_abs = state[1]
    nfev = int(state[2])
    gi = int(state[3])
    npk = int(state[4])
    steps = 0
    status = RUNNING
    if h_abs <= 0.0:
        h0 = initial_trial_step(t, y, f, t_bound, rtol, atol)
        f1 = rhs(t + h0, y + h0 * f, P)
        nfev += 1
        h_abs = initial_step(t, y, f, f1, h0, t_bound, rtol, atol)
    while steps < max_steps and t < t_stop:
        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        accepted = False
        rejected = False
        y_new = y
        h = h_abs
        while not accepted:
            if h_abs < min_step:
                status = STEP_TOO_SMALL
                break
            if nfev > budget:
                status = BUDGET
                break
            h = h_abs
            t_new = t + h
            if t_new > t_bound:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            K[0] = f
            for s in range(1, 6):
                dy = np.zeros(n)
                for j in range(s):
                    dy += A[s, j] * K[j]
                K[s] = rhs(t + C[s] * h, y + h * dy, P)
            dy = np.zeros(n)
            for j in range(6):
                dy += B[j] * K[j]
            y_new = y + h * dy
            f_new = rhs(t + h, y_new, P)
            K[6] = f_new
            nfev += 6
            err = np.zeros(n)
            for j in range(7):
                err += E[j] * K[j]
            err *= h
            scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
            error_norm = rms(err / scale)
            if error_norm < 1.0:
                if error_norm == 0.0:
                    factor = MAX_FACTOR
                else:
                    factor = min(MAX_FACTOR, SAFETY * error_norm ** ERROR_EXPONENT)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                h_abs *= max(MIN_FACTOR, SAFETY * error_norm ** ERROR_EXPONENT)
                rejected = True
        if not accepted:
            break
        # dense output on (t, t_new]: y(t + x h) = y + h Q [x, x^2, x^3, x^4], Q = K^T P
        Q = np.zeros((n, 4))
        for j in range(7):
            for m in range(4):
                Q[:, m] += K[j] * Pd[j, m]
        while gi < grid.shape[0] and grid[gi] <= t_new:
            xx = (grid[gi] - t) / h
            out_y[gi] = y + h * (Q[:, 0] * xx + Q[:, 1] * xx ** 2 + Q[:, 2] * xx ** 3
                                 + Q[:, 3] * xx ** 4)
            gi += 1
        if npk + 2 <= peak_t.shape[0]:
            peak_t[npk] = t + 0.5 * h
            peak_y[npk] = y + h * (Q[:, 0] * 0.5 + Q[:, 1] * 0.25 + Q[:, 2] * 0.125
                                   + Q[:, 3] * 0.0625)
            peak_t[npk + 1] = t_new
            peak_y[npk + 1] = y_new
            npk += 2
        t = t_new
        y[:] = y_new
        f[:] = f_new
        steps += 1
        big = 0.0
        finite = True
        for i in range(n):
            if not np.isfinite(y[i]):
                finite = False
            elif abs(y[i]) > big:
                big = abs(y[i])
        if not finite or big > max_state:
            status = DIVERGED
            break
        if t >= t_bound:
            status = DONE
            break
        if npk + 2 > peak_t.shape[0]:
            break  # the peak buffer is full: back to Python to empty it
    state[0] = t
    state[1] = h_abs
    state[2] = nfev
    state[3] = gi
    state[4] = npk
    state[5] = status
    return status


#: the templates the engine module compiles, in order
TEMPLATES = (rms, initial_trial_step, initial_step, rk45_advance)

"""A compiled Dormand-Prince 5(4) integrator: scipy's ``RK45``, step for step, in numba.

The same tableau (taken from ``scipy.integrate.RK45`` when the engine module is
written), the same error norm, step-size control, initial step and quartic dense
output.  The functions below are templates: :mod:`posforce.simulation.engine`
copies them into the generated engine module of a diagram, where the global
``rhs_into(t, x, P, W, out)`` is that diagram's compiled right-hand side (it writes
dx/dt into ``out`` and returns nothing), and compiles them there.

:func:`rk45_advance` integrates until a stop time, a number of steps or a
failure, and returns to Python, so that the runner can flush, draw progress and
see Ctrl-C between chunks.  It fills the output grid from the dense output, and
keeps every accepted step's end point and midpoint (the samples of the peaks).
It allocates nothing: every temporary is a row of the caller's work array ``K``
(``K_ROWS`` x n, see :func:`rk45_advance`).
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


#: rows of rk45_advance's work array K (the templates write the literal: the engine
#: module gets only the constants engine.py lists)
K_ROWS = 13


def rhs_into(t, x, P, W, out):  # pragma: no cover - replaced by the diagram's compiled rhs
    raise RuntimeError("engine_rk45's functions run only inside a generated engine module")


def initial_trial_step(t0, y0, f0, t_bound, rtol, atol):
    """scipy's ``select_initial_step`` for RK45 (Hairer, Norsett, Wanner II.4), first half:
    the trial step h0 (the caller evaluates the right-hand side at t0 + h0, then calls
    :func:`initial_step`; neither calls ``rhs_into``, so neither links the diagram's
    code).  Norms are scipy's RMS norm, scale = atol + |y0| rtol; no allocation."""
    n = y0.shape[0]
    interval = abs(t_bound - t0)
    s0 = 0.0
    s1 = 0.0
    for i in range(n):
        scale = atol + abs(y0[i]) * rtol
        a = y0[i] / scale
        b = f0[i] / scale
        s0 += a * a
        s1 += b * b
    d0 = np.sqrt(s0 / n)
    d1 = np.sqrt(s1 / n)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    return min(h0, interval)


def initial_step(t0, y0, f0, f1, h0, t_bound, rtol, atol, order):
    """The second half of ``select_initial_step``: f1 = rhs(t0 + h0, y0 + h0 f0);
    ``order`` is the method's error estimator order (RK45: INITIAL_ORDER = 4, BDF: 1)."""
    n = y0.shape[0]
    interval = abs(t_bound - t0)
    s1 = 0.0
    s2 = 0.0
    for i in range(n):
        scale = atol + abs(y0[i]) * rtol
        b = f0[i] / scale
        c = (f1[i] - f0[i]) / scale
        s1 += b * b
        s2 += c * c
    d1 = np.sqrt(s1 / n)
    d2 = np.sqrt(s2 / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1, interval)


def diverged(y, max_state):
    """Whether a state is not finite or exceeds max_state in a component (both integrators
    stop with DIVERGED then)."""
    for i in range(y.shape[0]):
        if not np.isfinite(y[i]) or abs(y[i]) > max_state:
            return True
    return False


def rk45_advance(state, y, f, K, t_bound, t_stop, max_steps, rtol, atol, max_state,
                 budget, P, W, grid, out_y, peak_t, peak_y):
    """Integrate from ``state[0]`` until ``t_stop`` (or ``max_steps`` accepted steps).

    ``state`` = [t, h_abs, nfev, next grid index, number of peak samples, status]
    (float64, updated in place; h_abs = 0 at the start: f(t0, y0) is evaluated into
    ``f`` and the initial step chosen as scipy does, with one more evaluation); ``y``,
    ``f`` the state and its derivative at t (updated in place).  ``P`` (the engine's
    theta) and ``W`` (its float64 work array) are passed through to
    ``rhs_into(t, x, P, W, out)``.  Grid points reached are
    written into ``out_y``; each accepted step's end point and midpoint into
    ``peak_t``, ``peak_y`` (until they are full: the runner empties them).

    ``K`` is the work array, float64, shape (K_ROWS = 13, n), C-contiguous; nothing
    else is allocated.  Its rows:

    - 0..6: the stages k1..k7 of the last step tried (row 6 = f(t + h, y_new));
    - 7: the argument of the stage being evaluated (and y0 + h0 f0 for the
      initial step, whose derivative goes into row 1);
    - 8: y_new, the candidate end point of the step;
    - 9..12: Q^T of the accepted step's dense output (row 9 + m = column m of
      scipy's Q = K^T P): y(t + x h) = y + h sum_m x^(m+1) K[9 + m].

    The error estimate and its scale are summed per component into a scalar and
    need no row.  Returns the status (RUNNING, DONE or a failure code); raises
    ValueError if K has fewer than 13 rows or not n columns.
    """
    A, B, C, E, Pd = TABLEAU_A, TABLEAU_B, TABLEAU_C, TABLEAU_E, TABLEAU_P
    n = y.shape[0]
    if K.shape[0] < 13 or K.shape[1] != n:
        raise ValueError("rk45_advance: the work array K must be of shape (13, n)")
    ys = K[7]
    yn = K[8]
    t = state[0]
    h_abs = state[1]
    nfev = int(state[2])
    gi = int(state[3])
    npk = int(state[4])
    steps = 0
    status = RUNNING
    if h_abs <= 0.0:
        rhs_into(t, y, P, W, f)  # f(t0, y0)
        nfev += 1
        h0 = initial_trial_step(t, y, f, t_bound, rtol, atol)
        for i in range(n):
            ys[i] = y[i] + h0 * f[i]
        rhs_into(t + h0, ys, P, W, K[1])
        nfev += 1
        h_abs = initial_step(t, y, f, K[1], h0, t_bound, rtol, atol, INITIAL_ORDER)
    while steps < max_steps and t < t_stop:
        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        accepted = False
        rejected = False
        h = h_abs
        t_new = t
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
            for i in range(n):
                K[0, i] = f[i]
            for s in range(1, 6):
                for i in range(n):
                    acc = 0.0
                    for j in range(s):
                        acc += A[s, j] * K[j, i]
                    ys[i] = y[i] + h * acc
                rhs_into(t + C[s] * h, ys, P, W, K[s])
            for i in range(n):
                acc = 0.0
                for j in range(6):
                    acc += B[j] * K[j, i]
                yn[i] = y[i] + h * acc
            rhs_into(t + h, yn, P, W, K[6])
            nfev += 6
            # scipy: norm(h K^T E / (atol + max(|y|, |y_new|) rtol))
            ssq = 0.0
            for i in range(n):
                acc = 0.0
                for j in range(7):
                    acc += E[j] * K[j, i]
                a = abs(y[i])
                b = abs(yn[i])
                big = a if a >= b else b  # a NaN y_new gives a NaN scale, as np.maximum
                e = h * acc / (atol + big * rtol)
                ssq += e * e
            error_norm = np.sqrt(ssq / n)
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
        for m in range(4):
            for i in range(n):
                acc = 0.0
                for j in range(7):
                    acc += K[j, i] * Pd[j, m]
                K[9 + m, i] = acc
        while gi < grid.shape[0] and grid[gi] <= t_new:
            x1 = (grid[gi] - t) / h
            x2 = x1 * x1
            x3 = x2 * x1
            x4 = x3 * x1
            for i in range(n):
                out_y[gi, i] = y[i] + h * (K[9, i] * x1 + K[10, i] * x2 + K[11, i] * x3
                                           + K[12, i] * x4)
            gi += 1
        if npk + 2 <= peak_t.shape[0]:
            peak_t[npk] = t + 0.5 * h
            peak_t[npk + 1] = t_new
            for i in range(n):
                peak_y[npk, i] = y[i] + h * (K[9, i] * 0.5 + K[10, i] * 0.25
                                             + K[11, i] * 0.125 + K[12, i] * 0.0625)
                peak_y[npk + 1, i] = yn[i]
            npk += 2
        t = t_new
        for i in range(n):
            y[i] = yn[i]
            f[i] = K[6, i]
        steps += 1
        if diverged(y, max_state):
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
TEMPLATES = (initial_trial_step, initial_step, diverged, rk45_advance)

"""A compiled variable-order BDF integrator: scipy's ``BDF``, step for step, in numba.

A port of ``scipy.integrate._ivp.bdf`` (orders 1 to 5, quasi-constant step size,
the NDF coefficients kappa, gamma, alpha and the error constants taken from a
scipy ``BDF`` solver when the engine module is written), with scipy's choices one
by one: the initial step (``select_initial_step`` with error estimator order 1),
the predictor ``sum(D[:order + 1])``, the simplified Newton iteration of
``solve_bdf_system`` (at most ``NEWTON_MAXITER`` iterations, the same convergence
rate test and tolerance), the Jacobian kept over steps and evaluated again only
when Newton fails with an old one, the LU factorization of ``I - c J`` kept until
scipy drops it (step halved, step clipped to ``t_bound``, order or step changed
after ``order + 1`` equal steps, a new Jacobian; not after an error rejection),
the error estimate ``error_const[order] d``, ``change_D`` and the order and step
selection, and ``num_jac``'s forward-difference Jacobian with its adaptive
per-column ``factor`` (``scipy.integrate._ivp.common``, dense case).  The dense
output is ``BdfDenseOutput``: the interpolating polynomial through the last
``order + 1`` points, in the differences D after the step's own order and step
change, as scipy builds it.

The functions below are templates: :mod:`posforce.simulation.engine` copies them
into the generated engine module of a diagram (beside those of
:mod:`posforce.simulation.engine_rk45`, whose initial-step functions they call),
where ``rhs_into(t, x, P, W, out)`` is that diagram's compiled right-hand side,
and compiles them there with ``njit(cache=True, _nrt=False)``.  Nothing is
allocated: the LU factorization with partial pivoting and the triangular solves
are written out, in place; every temporary is a row of the work array ``K`` or
a matrix of ``M`` (see :func:`bdf_advance`).  Run as plain Python (with a Python
``rhs_into`` set on this module) they are the same algorithm, slowly: what the
tests use to see a wrong coefficient caught.

What cannot be the same to the last bit: the hand-written LU and triangular
solves, the sums of ``change_D``'s matrix products, the dense output's dot
products and the RMS norms are summed in their natural order, LAPACK's
``getrf``/``getrs`` and BLAS's ``dot``/``gemv`` in theirs: the trajectories agree
to roundoff (~1e-13 relative), and the step sequence is the same unless a
decision (Newton's rate test, ``error_norm > 1``, the order choice) falls within
roundoff of its threshold.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import BDF
from scipy.integrate._ivp import bdf as _scipy_bdf
from scipy.integrate._ivp import common as _scipy_common

from .engine_rk45 import (
    BUDGET,
    DIVERGED,
    DONE,
    RUNNING,
    STEP_TOO_SMALL,
    diverged,
    initial_step,
    initial_trial_step,
)

#: scipy's NDF modifiers (``BDF.__init__``: ``kappa``), orders 0..5
KAPPA = np.array([0, -0.1850, -1 / 9, -0.0823, -0.0415, 0])


def coefficients(kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """gamma, alpha and the error constants of the NDF with modifiers ``kappa``,
    computed as ``scipy.integrate.BDF.__init__`` does."""
    gamma = np.hstack((0, np.cumsum(1 / np.arange(1, MAX_ORDER + 1))))
    alpha = (1 - kappa) * gamma
    error_const = kappa * gamma + 1 / np.arange(1, MAX_ORDER + 2)
    return gamma, alpha, error_const


MAX_ORDER = _scipy_bdf.MAX_ORDER
NEWTON_MAXITER = _scipy_bdf.NEWTON_MAXITER
BDF_MIN_FACTOR = float(_scipy_bdf.MIN_FACTOR)
BDF_MAX_FACTOR = float(_scipy_bdf.MAX_FACTOR)
EPS = float(_scipy_common.EPS)
NUM_JAC_DIFF_REJECT = float(_scipy_common.NUM_JAC_DIFF_REJECT)
NUM_JAC_DIFF_SMALL = float(_scipy_common.NUM_JAC_DIFF_SMALL)
NUM_JAC_DIFF_BIG = float(_scipy_common.NUM_JAC_DIFF_BIG)
NUM_JAC_MIN_FACTOR = float(_scipy_common.NUM_JAC_MIN_FACTOR)
NUM_JAC_FACTOR_INCREASE = float(_scipy_common.NUM_JAC_FACTOR_INCREASE)
NUM_JAC_FACTOR_DECREASE = float(_scipy_common.NUM_JAC_FACTOR_DECREASE)

# the coefficients of scipy's own solver (the same as coefficients(KAPPA))
_solver = BDF(lambda t, y: -y, 0.0, np.ones(1), 1.0)
BDF_COEFFICIENTS = {"GAMMA": np.ascontiguousarray(_solver.gamma, dtype=np.float64),
                    "ALPHA": np.ascontiguousarray(_solver.alpha, dtype=np.float64),
                    "ERROR_CONST": np.ascontiguousarray(_solver.error_const, dtype=np.float64)}
del _solver
BDF_GAMMA, BDF_ALPHA, BDF_ERROR_CONST = (BDF_COEFFICIENTS[k]
                                         for k in ("GAMMA", "ALPHA", "ERROR_CONST"))

#: rows of bdf_advance's work array K, matrices of its work array M, entries of its
#: state vector (the templates write the literals: see bdf_advance)
BDF_K_ROWS = 29
BDF_M_ROWS = 2
BDF_STATE_SIZE = 12


def rhs_into(t, x, P, W, out):  # pragma: no cover - replaced by the diagram's compiled rhs
    raise RuntimeError("engine_bdf's functions run only inside a generated engine module "
                       "(or with a Python rhs_into set on engine_bdf)")


def bdf_rms(x, s):
    """scipy's ``norm(x / s)``: the RMS norm of x / s (no allocation)."""
    n = x.shape[0]
    ssq = 0.0
    for i in range(n):
        v = x[i] / s[i]
        ssq += v * v
    return np.sqrt(ssq) / n ** 0.5


def bdf_r_entry(i, j, factor):
    """``compute_R(order, factor)[i, j]`` (i, j <= order): the cumulative product down
    column j of scipy's M, M[0] = 1, M[k, 0] = 0, M[k, j] = (k - 1 - factor j) / k."""
    if i == 0:
        return 1.0
    if j == 0:
        return 0.0
    r = 1.0
    for k in range(1, i + 1):
        r *= (k - 1 - factor * j) / k
    return r


def bdf_change_D(K, order, factor):
    """scipy's ``change_D``: D[:order + 1] = (R U)^T D[:order + 1], in place (D = K[0:8];
    rows 23..28 hold the old differences)."""
    n = K.shape[1]
    for k in range(order + 1):
        for c in range(n):
            K[23 + k, c] = K[k, c]
            K[k, c] = 0.0
    for k in range(order + 1):
        for i in range(order + 1):
            ru = 0.0
            for m in range(order + 1):
                ru += bdf_r_entry(k, m, factor) * bdf_r_entry(m, i, 1.0)
            for c in range(n):
                K[i, c] += ru * K[23 + k, c]


def bdf_lu(A, piv):
    """LU factorization with partial pivoting (as LAPACK's getrf: the first largest
    |pivot|), in place: A = P L U, unit L below the diagonal, U on and above it; the
    row interchanges into ``piv`` (row k was swapped with row piv[k], as floats)."""
    n = A.shape[0]
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            v = abs(A[i, k])
            if v > big:
                big = v
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                tmp = A[k, j]
                A[k, j] = A[p, j]
                A[p, j] = tmp
        pivot = A[k, k]
        if pivot != 0.0:  # a singular matrix: U has a zero, the solve gives NaN
            r = 1.0 / pivot
            for i in range(k + 1, n):
                A[i, k] *= r
                lik = A[i, k]
                if lik != 0.0:
                    for j in range(k + 1, n):
                        A[i, j] -= lik * A[k, j]


def bdf_lu_solve(A, piv, b):
    """Solve (P L U) x = b in place (b becomes x), with :func:`bdf_lu`'s factors; a zero
    on U's diagonal gives NaN (scipy's ``lu_solve`` gives inf or NaN there)."""
    n = A.shape[0]
    for k in range(n):
        p = int(piv[k])
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for i in range(n):
        acc = b[i]
        for j in range(i):
            acc -= A[i, j] * b[j]
        b[i] = acc
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= A[i, j] * b[j]
        d = A[i, i]
        b[i] = acc / d if d != 0.0 else np.nan


def bdf_column_max(fn, f):
    """``argmax(|fn - f|)`` (the first one; the first NaN if any, as numpy) and that
    |difference|."""
    n = f.shape[0]
    mi = 0
    md = abs(fn[0] - f[0])
    for i in range(1, n):
        ad = abs(fn[i] - f[i])
        if ad > md or (ad != ad and md == md):
            md = ad
            mi = i
    return mi, md


def bdf_jacobian(t, y, threshold, K, J, P, W):
    """scipy's ``jac_wrapped`` with ``num_jac`` (dense ``_dense_num_jac``): f = rhs(t, y)
    into K[13], then the forward-difference Jacobian at (t, y) into J, the step factors
    K[15] updated (scipy's returned ``factor``).  Evaluates in scipy's order: f, all n
    columns, then those whose difference was too small again, with 10 times the
    factor.  Rows 16..21 of K are its temporaries; returns the number of right-hand-side
    evaluations (n + 1 and the retried columns).

    All evaluations are one loop with one call of ``rhs_into`` (k = -1: f; 0..n-1: the
    columns; n..2n-1: the retries): numba compiles a right-hand side into its caller
    once per call site, so each site costs seconds of cold compilation (see INLINE)."""
    n = y.shape[0]
    f = K[13]
    factor = K[15]
    yp = K[16]
    fn = K[17]
    hh = K[18]
    ysc = K[19]
    mdiff = K[20]
    sc = K[21]
    nev = 0
    new_factor = 0.0
    h_new = 0.0
    for k in range(-1, 2 * n):
        j = k - n if k >= n else k
        if k >= n:
            if not mdiff[j] < NUM_JAC_DIFF_REJECT * sc[j]:
                continue
            new_factor = NUM_JAC_FACTOR_INCREASE * factor[j]
            h_new = (y[j] + new_factor * ysc[j]) - y[j]
            yp[j] = y[j] + h_new
        elif k >= 0:
            yp[j] = y[j] + hh[j]
        x = y if k < 0 else yp
        out = f if k < 0 else fn
        rhs_into(t, x, P, W, out)
        nev += 1
        if k < 0:
            # the steps, from f's signs
            for i in range(n):
                sign = 1.0 if f[i] >= 0.0 else -1.0
                a = abs(y[i])
                big = threshold if threshold > a else a  # np.maximum: a NaN |y| stays NaN
                ysc[i] = sign * big
                h = (y[i] + factor[i] * ysc[i]) - y[i]
                while h == 0.0:
                    factor[i] *= 10
                    h = (y[i] + factor[i] * ysc[i]) - y[i]
                hh[i] = h
            for i in range(n):
                yp[i] = y[i]
            continue
        yp[j] = y[j]
        mi, md = bdf_column_max(fn, f)
        a = abs(f[mi])
        b = abs(fn[mi])
        sc_new = a if a > b or a != a else b
        if k < n:
            for i in range(n):
                J[i, j] = fn[i] - f[i]
            mdiff[j] = md
            sc[j] = sc_new
        elif mdiff[j] * sc_new < md * sc[j]:
            factor[j] = new_factor
            hh[j] = h_new
            for i in range(n):
                J[i, j] = fn[i] - f[i]
            sc[j] = sc_new
            mdiff[j] = md
    for j in range(n):
        for i in range(n):
            J[i, j] /= hh[j]
    for j in range(n):
        if mdiff[j] < NUM_JAC_DIFF_SMALL * sc[j]:
            factor[j] *= NUM_JAC_FACTOR_INCREASE
        if mdiff[j] > NUM_JAC_DIFF_BIG * sc[j]:
            factor[j] *= NUM_JAC_FACTOR_DECREASE
        if factor[j] < NUM_JAC_MIN_FACTOR:
            factor[j] = NUM_JAC_MIN_FACTOR
    return nev


def bdf_newton(t_new, c, tol, K, LU, P, W):
    """scipy's ``solve_bdf_system`` from the predictor K[8] with scale K[9] and psi
    K[10]: the iterate into K[11] (y_new), the sum of the corrections into K[12] (d);
    K[13] (f) and K[14] (dy) are its temporaries.  Returns (converged, number of
    iterations, evaluations)."""
    n = K.shape[1]
    yp = K[8]
    scale = K[9]
    psi = K[10]
    y = K[11]
    d = K[12]
    f = K[13]
    dy = K[14]
    piv = K[22]
    for i in range(n):
        y[i] = yp[i]
        d[i] = 0.0
    dy_norm_old = -1.0  # scipy's None
    converged = False
    nev = 0
    k = 0
    for k in range(NEWTON_MAXITER):
        rhs_into(t_new, y, P, W, f)
        nev += 1
        finite = True
        for i in range(n):
            if not np.isfinite(f[i]):
                finite = False
        if not finite:
            break
        for i in range(n):
            dy[i] = c * f[i] - psi[i] - d[i]
        bdf_lu_solve(LU, piv, dy)
        dy_norm = bdf_rms(dy, scale)
        has_rate = dy_norm_old >= 0.0 or dy_norm_old != dy_norm_old
        rate = dy_norm / dy_norm_old if has_rate else 0.0
        if has_rate and (rate >= 1.0 or rate ** float(NEWTON_MAXITER - k) / (1.0 - rate)
                         * dy_norm > tol):
            break
        for i in range(n):
            y[i] += dy[i]
            d[i] += dy[i]
        if dy_norm == 0.0 or (has_rate and rate / (1.0 - rate) * dy_norm < tol):
            converged = True
            break
        dy_norm_old = dy_norm
    return converged, k + 1, nev


def bdf_order_factor(norm, exponent):
    """``norm ** exponent`` (exponent < 0) with numpy's limits: 0 -> inf, inf -> 0."""
    if norm == 0.0:
        return np.inf
    if norm == np.inf:
        return 0.0
    return norm ** exponent


def bdf_dense(K, order, t, h_abs, s, out):
    """scipy's ``BdfDenseOutput(t_old, t, h_abs, order, D[:order + 1])`` at s, into out:
    y(s) = D[0] + sum_j D[j] prod_{m < j} (s - (t - m h_abs)) / ((m + 1) h_abs)."""
    n = out.shape[0]
    for i in range(n):
        out[i] = 0.0
    p = 1.0
    for j in range(1, order + 1):
        p *= (s - (t - h_abs * (j - 1))) / (h_abs * j)
        for i in range(n):
            out[i] += K[j, i] * p
    for i in range(n):
        out[i] += K[0, i]


def bdf_advance(state, y, f, K, M, t_bound, t_stop, max_steps, rtol, atol, max_state,
                budget, P, W, grid, out_y, peak_t, peak_y):
    """Integrate from ``state[0]`` until ``t_stop`` (or ``max_steps`` accepted steps).

    The arguments are :func:`~posforce.simulation.engine_rk45.rk45_advance`'s, with
    the matrix work array ``M``: ``y`` the state at t (updated in place); ``f`` the
    derivative f(t0, y0), evaluated into it at the start (h_abs = 0) and not updated
    after (BDF carries its derivatives in the differences D); ``P`` and ``W`` are passed through
    to ``rhs_into``; grid points reached go into ``out_y``, each accepted step's
    midpoint (dense output at (t_old + t) / 2) and end point into ``peak_t``,
    ``peak_y`` (until they are full: the runner empties them).

    ``state`` (float64, BDF_STATE_SIZE = 12, updated in place):

    - 0: t; 1: h_abs (0 at the start: f(t0, y0) is evaluated, the initial step is
      chosen as scipy does, with one more evaluation, and the first Jacobian is
      evaluated at (t0, y0));
    - 2: nfev, every right-hand-side evaluation, the Jacobians' included (n + 1
      and the retried columns each).  scipy's ``BDF.nfev`` does not count
      ``num_jac``'s calls (it calls ``fun_single``/``fun_vectorized``, which do
      not count): scipy's nfev is this minus those; a counting right-hand side
      (``CompiledEngine.rhs``) sees all of them, as this does;
    - 3: the next grid index; 4: the number of peak samples in peak_t;
    - 5: the status (RUNNING, DONE, STEP_TOO_SMALL, DIVERGED, BUDGET);
    - 6: the order (1 at the start); 7: n_equal_steps; 8: njev; 9: nlu;
    - 10: 1 if M[1] holds the LU factors in use, 0 for scipy's ``LU = None``;
    - 11: the number of accepted steps.

    ``K`` (float64, (BDF_K_ROWS = 29, n), C-contiguous), its rows:

    - 0..7: D, the differences (scipy's ``D``, MAX_ORDER + 3 rows);
    - 8: y_predict; 9: scale; 10: psi; 11: y_new (Newton's iterate); 12: d;
      13: f (Newton's evaluation, the Jacobian's f); 14: dy;
    - 15: num_jac's ``factor`` (kept from Jacobian to Jacobian);
    - 16..21: num_jac's perturbed state, its derivative, steps, y_scale, max_diff
      and scale (16, 17 also y0 + h0 f0 and its derivative for the initial step);
    - 22: the LU's row interchanges (as floats);
    - 23..28: change_D's copy of D[:order + 1].

    ``M`` (float64, (BDF_M_ROWS = 2, n, n)): M[0] the Jacobian J, M[1] the LU
    factors of I - c J.  Nothing else is allocated.  Returns the status; raises
    ValueError if the work arrays have the wrong shape.
    """
    n = y.shape[0]
    if K.shape[0] < 29 or K.shape[1] != n or M.shape[0] < 2 or M.shape[1] != n \
            or M.shape[2] != n or state.shape[0] < 12:
        raise ValueError("bdf_advance: work arrays of shapes K (29, n), M (2, n, n) and a "
                         "state of 12 entries needed")
    J = M[0]
    LU = M[1]
    piv = K[22]
    yp = K[8]
    scale = K[9]
    psi = K[10]
    yn = K[11]
    d = K[12]
    t = state[0]
    h_abs = state[1]
    nfev = int(state[2])
    gi = int(state[3])
    npk = int(state[4])
    order = int(state[6])
    n_equal = int(state[7])
    njev = int(state[8])
    nlu = int(state[9])
    lu_ok = state[10] != 0.0
    n_steps = int(state[11])
    newton_tol = max(10 * EPS / rtol, min(0.03, rtol ** 0.5))
    status = RUNNING
    steps = 0
    if h_abs <= 0.0:
        # BDF.__init__: f(t0, y0), the initial step (order 1), D, the first Jacobian;
        # f and the trial step's evaluation through one call site (see INLINE)
        h0 = 0.0
        for k in range(2):
            if k == 1:
                h0 = initial_trial_step(t, y, f, t_bound, rtol, atol)
                for i in range(n):
                    K[16, i] = y[i] + h0 * f[i]
            x = y if k == 0 else K[16]
            out = f if k == 0 else K[17]
            rhs_into(t + h0, x, P, W, out)
            nfev += 1
        h_abs = initial_step(t, y, f, K[17], h0, t_bound, rtol, atol, 1)
        for i in range(n):
            K[0, i] = y[i]
            K[1, i] = f[i] * h_abs * 1.0
            K[15, i] = EPS ** 0.5
        # the first Jacobian, at (t0, y0), is evaluated by the first step's Newton loop
        # before anything else (njev = 0: pending), through the one call site below
        order = 1
        n_equal = 0
        lu_ok = False
    while steps < max_steps and t < t_stop:
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        if h_abs < min_step:
            bdf_change_D(K, order, min_step / h_abs)
            h_abs = min_step
            n_equal = 0
        current_jac = False
        accepted = False
        t_new = t
        n_iter = 0
        safety = 0.9
        error_norm = 0.0
        while not accepted:
            if h_abs < min_step:
                status = STEP_TOO_SMALL
                break
            if nfev > budget:
                status = BUDGET
                break
            h = h_abs
            t_new = t + h
            if t_new - t_bound > 0:
                t_new = t_bound
                bdf_change_D(K, order, abs(t_new - t) / h_abs)
                n_equal = 0
                lu_ok = False
            h = t_new - t
            h_abs = abs(h)
            for i in range(n):
                acc = K[0, i]
                for j in range(1, order + 1):
                    acc += K[j, i]
                yp[i] = acc
                scale[i] = atol + rtol * abs(acc)
                acc = 0.0
                for j in range(1, order + 1):
                    acc += K[j, i] * BDF_GAMMA[j]
                psi[i] = acc / BDF_ALPHA[order]
            converged = False
            c = h / BDF_ALPHA[order]
            jac_now = False
            while not converged:
                if njev == 0 or jac_now:
                    # the first Jacobian at (t0, y0) (scipy's __init__), or a new one at
                    # the predictor after Newton failed with an old one
                    tj = t if njev == 0 else t_new
                    yj = y if njev == 0 else yp
                    nfev += bdf_jacobian(tj, yj, atol, K, J, P, W)
                    if jac_now:
                        current_jac = True
                    njev += 1
                    lu_ok = False
                    jac_now = False
                if not lu_ok:
                    for i in range(n):
                        for j in range(n):
                            LU[i, j] = (1.0 if i == j else 0.0) - c * J[i, j]
                    bdf_lu(LU, piv)
                    nlu += 1
                    lu_ok = True
                converged, n_iter, nev = bdf_newton(t_new, c, newton_tol, K, LU, P, W)
                nfev += nev
                if not converged:
                    if current_jac:
                        break
                    jac_now = True
            if not converged:
                h_abs *= 0.5
                bdf_change_D(K, order, 0.5)
                n_equal = 0
                lu_ok = False
                continue
            safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
            ssq = 0.0
            for i in range(n):
                scale[i] = atol + rtol * abs(yn[i])
                e = BDF_ERROR_CONST[order] * d[i] / scale[i]
                ssq += e * e
            error_norm = np.sqrt(ssq) / n ** 0.5
            if error_norm > 1:
                factor = max(BDF_MIN_FACTOR, safety * error_norm ** (-1 / (order + 1)))
                h_abs *= factor
                bdf_change_D(K, order, factor)
                n_equal = 0
                # as scipy: no convergence problem, the LU is kept
            else:
                accepted = True
        if not accepted:
            break
        n_equal += 1
        t_old = t
        t = t_new
        for i in range(n):
            y[i] = yn[i]
        # the differences of the new interpolating polynomial (scipy's "elegant code")
        for i in range(n):
            K[order + 2, i] = d[i] - K[order + 1, i]
            K[order + 1, i] = d[i]
        for j in range(order, -1, -1):
            for i in range(n):
                K[j, i] += K[j + 1, i]
        if n_equal >= order + 1:
            if order > 1:
                ssq = 0.0
                for i in range(n):
                    e = BDF_ERROR_CONST[order - 1] * K[order, i] / scale[i]
                    ssq += e * e
                error_m_norm = np.sqrt(ssq) / n ** 0.5
            else:
                error_m_norm = np.inf
            if order < MAX_ORDER:
                ssq = 0.0
                for i in range(n):
                    e = BDF_ERROR_CONST[order + 1] * K[order + 2, i] / scale[i]
                    ssq += e * e
                error_p_norm = np.sqrt(ssq) / n ** 0.5
            else:
                error_p_norm = np.inf
            f_m = bdf_order_factor(error_m_norm, -1 / order)
            f_0 = bdf_order_factor(error_norm, -1 / (order + 1))
            f_p = bdf_order_factor(error_p_norm, -1 / (order + 2))
            # np.argmax: the first of the largest
            delta = -1
            best = f_m
            if f_0 > best:
                delta = 0
                best = f_0
            if f_p > best:
                delta = 1
                best = f_p
            order += delta
            factor = min(BDF_MAX_FACTOR, safety * best)
            h_abs *= factor
            bdf_change_D(K, order, factor)
            n_equal = 0
            lu_ok = False
        while gi < grid.shape[0] and grid[gi] <= t:
            bdf_dense(K, order, t, h_abs, grid[gi], out_y[gi])
            gi += 1
        if npk + 2 <= peak_t.shape[0]:
            s = 0.5 * (t_old + t)
            peak_t[npk] = s
            peak_t[npk + 1] = t
            bdf_dense(K, order, t, h_abs, s, peak_y[npk])
            for i in range(n):
                peak_y[npk + 1, i] = y[i]
            npk += 2
        steps += 1
        n_steps += 1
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
    state[6] = order
    state[7] = n_equal
    state[8] = njev
    state[9] = nlu
    state[10] = 1.0 if lu_ok else 0.0
    state[11] = n_steps
    return status


#: the templates that call ``rhs_into``, compiled ``inline='always'`` into their callers.
#: numba compiles every function that calls the diagram's right-hand side into a library
#: of its own with the whole right-hand side linked in and optimized again, and LLVM
#: inlines it at every call site: inlined at numba's level, only ``bdf_advance`` holds
#: it, with three call sites (the start, the Jacobian, Newton) instead of six in four
#: functions (the BDF entry point's cold compile for the paper's diagram: 27 s -> 17 s;
#: the compiled RK45's 8 s)
INLINE = ("bdf_jacobian", "bdf_newton")

#: the templates the engine module compiles, in order (after engine_rk45's)
TEMPLATES = (bdf_rms, bdf_r_entry, bdf_change_D, bdf_lu, bdf_lu_solve, bdf_column_max,
             bdf_jacobian, bdf_newton, bdf_order_factor, bdf_dense, bdf_advance)

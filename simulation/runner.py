"""The simulation step: integrate a diagram in chunks, trace its signals, record them.

The horizon is integrated on one of two engines (``[simulation] engine``, ``--engine``):

* ``"compiled"`` (default): the diagram as one CasADi Function
  (:mod:`posforce.simulation.engine`, compiled C or CasADi's virtual machine),
  integrated by SUNDIALS' CVODES (``method = "auto"``, ``"cvodes-bdf"``,
  ``"cvodes-adams"``) in chunks, or by one of scipy's solvers stepping the same
  Function (``"RK45"``, ``"DOP853"``, ``"LSODA"``, ...: cross-checks).  A diagram with
  a block that has no CasADi law (a user's own Python block) runs on the python
  engine, with one line on stderr saying so.
* ``"python"``: scipy's solver stepping the blocks' Python functions in the
  schedule of :mod:`posforce.simulation.evaluate`.

CVODES integrates chunk by chunk, each over whole output intervals ending at a
segment end (``horizon / segments``) or before it, sized by the CVODES steps of the chunk
before (:data:`CHUNK_STEPS`; a run does not depend on the machine's load), so that a
chunk takes a few hundredths of a second of wall time.  A Ctrl-C is seen between chunks
and inside one (CasADi looks for it while CVODES evaluates the right-hand side, and the
run ends as interrupted): what was integrated before the chunk is kept.  The new points
are traced (all block outputs, the Lyapunov function, the drawing points) and handed to
the recorder at every segment end and at least every :data:`FLUSH_WALL_S` seconds of
wall time.

Peaks over the whole transient (``RunResult.dense``): inside a chunk CVODES also
reports the state at a finer grid (about one point per two solver steps, from its own
interpolant); the monitored signals m (:data:`posforce.simulation.engine.MONITORED`)
are evaluated there, and where a sub-sample, or an extremum of the cubic Hermite
interpolant of m and m_dot = dm/dx f + dm/dt between sub-samples, would raise a
signal's running peak (or extreme, for a_hat and lambda_h), the extremum is located on
a fine integration: CVODES from the sub-sample before it over those sub-intervals with
:data:`FINE` outputs per sub-interval, the best fine sample and the root of the Hermite
interpolant's derivative on a fine bracket beside it, the state there by the cubic
Hermite interpolant of the state (values and right-hand side at the bracket's ends: on
1/FINE of a sub-interval far below the solver's tolerance).  These are dense samples;
the peaks are taken over the grid and them.  Where the contact force lambda_h may
change sign between two sub-samples (a sign change, or a root of its Hermite
interpolant), its crossings are located on the same fine integration: the fine samples
either side and the states at the crossings are dense samples (the negative-contact
intervals of the summary start and end there).  Candidates at most :data:`FINE_GAP`
sub-intervals apart share one fine integration.  On scipy's solvers the dense samples
are every accepted step's end and its dense midpoint.
"""

from __future__ import annotations

import re
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate

from ..blocks.ports import as_matrix
from ..blocks.position import lyapunov_value
from ..blocks.reference import OUT_OF_REACH, RESIDUAL_TOL
from ..errors import BudgetExceeded, IntegrationError
from ..interrupts import hold_sigint, is_interrupt, release_sigint
from ..progress import phase
from .diagram import Diagram, build_diagram
from .evaluate import CompiledDiagram
from .metrics import summarize
from .scenario import Scenario, check_limits

SOLVERS = {
    "RK45": integrate.RK45, "RK23": integrate.RK23, "DOP853": integrate.DOP853,
    "Radau": integrate.Radau, "BDF": integrate.BDF, "LSODA": integrate.LSODA,
}
#: the CVODES methods (linear multistep method of casadi.integrator)
CVODES = {"cvodes-bdf": "bdf", "cvodes-adams": "adams"}
DRAWING = ("centre", "base", "hinge", "tip", "wheel_left", "wheel_right")
#: a state component beyond this (m, rad, m/s, rad/s, or an estimate in SI units) is
#: taken as divergence of the closed loop
MAX_STATE = 1e5
#: right-hand-side evaluations one solver step, and a whole run, may take
MAX_EVALS_PER_STEP = 20_000
MAX_EVALS = 2_000_000
#: CVODES steps one chunk may take
MAX_STEPS_PER_CHUNK = 200_000
#: the recorder gets what was integrated at least this often (wall time, seconds)
FLUSH_WALL_S = 0.25
#: the CVODES steps a chunk aims at (chunks grow below, shrink above): a few hundredths of
#: a second of wall time, so a Ctrl-C is seen well within FLUSH_WALL_S
CHUNK_STEPS = (2000, 8000)
#: the finest sub-sampling of an output interval for the peaks (points per interval)
MAX_SUBSAMPLES = 4096
#: sub-samples per CVODES step on which the monitored signals' extrema are looked for
SUBSAMPLES_PER_STEP = 0.5
#: ``method = "auto"`` on the compiled engine: the CVODES method and its tolerances
#: relative to the scenario's (rtol, atol): CVODES' error control is not RK45's, and at
#: the scenario's own tolerances it ends farther from the reference; these were chosen
#: by benchmarks/accuracy.py so that the default run is at least as accurate as the
#: numba engine's default was (final e, e_lambda, b_hat and the transient's peaks
#: against a rtol-1e-12 reference); 5e-3 rather than 1e-2 since the chunks are longer
#: (fewer CVODES restarts), so that the default run stays at least as accurate as with
#: the short chunks at 1e-2 on both measures, with fewer evaluations
#: (benchmarks/casadi_engine.py)
AUTO_METHODS = {"nonadaptive": "cvodes-bdf", "adaptive": "cvodes-adams"}
AUTO_SENSOR = "cvodes-bdf"
AUTO_TOLERANCE_FACTOR = 5e-3


def resolve_method(method: str, case: str, compiled: bool, force_loop: str = "exact") -> str:
    """The solver a run uses: ``method``, or for "auto" the case's (:data:`AUTO_METHODS`,
    :data:`AUTO_SENSOR` with the sensor loop) on the compiled engine, LSODA on the
    python engine."""
    if method != "auto":
        if method in CVODES and not compiled:
            return "LSODA"
        return method
    if not compiled:
        return "LSODA"
    return AUTO_SENSOR if force_loop == "sensor" else AUTO_METHODS.get(case, "cvodes-bdf")


@dataclass
class RunResult:
    """What a run produced (also when it stopped early).

    ``status`` is "completed", "interrupted" (Ctrl-C) or "failed" (solver or
    model failure, with ``message``).  ``t``, ``signals``: the output grid;
    ``dense_t``, ``dense``: the same signals at every accepted solver step and at
    the solver's dense output midway through it (what peaks are taken over, with
    the grid).
    """

    case: str
    t: np.ndarray
    signals: dict[str, np.ndarray]
    summary: dict
    status: str = "completed"
    message: str = ""
    extra: dict = field(default_factory=dict)
    #: names and true values of the estimated parameters (adaptive case)
    unknowns: list = field(default_factory=list)
    a_true: list = field(default_factory=list)
    dense_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    dense: dict = field(default_factory=dict)
    #: the engine the run used ("compiled" or "python")
    engine: str = "python"
    #: the integration method the run used (``method = "auto"`` resolved), a name scipy's
    #: ``solve_ivp`` knows ("RK45", "BDF", "LSODA", ...; compiled or not: ``extra["solver"]``)
    method: str = ""


class Tracer:
    """Turns states into the named signals of :data:`metrics.SIGNALS` (the python engine)."""

    def __init__(self, diagram: Diagram, compiled: CompiledDiagram):
        self.d = diagram
        self.c = compiled
        self.idx = compiled.signal_index()
        self.model = diagram.model
        g = diagram.scenario.gains
        self.Kp = as_matrix(g.Kp, 3)
        na = len(diagram.a_true)
        self.Gamma_inv = np.linalg.inv(as_matrix(g.Gamma, na)) if na else np.zeros((0, 0))

    def __call__(self, ts: np.ndarray, xs: np.ndarray) -> dict[str, np.ndarray]:
        from .engine import signals_from

        ts = np.asarray(ts, dtype=float)
        ys = np.array([self.c.outputs(t, x) for t, x in zip(ts, xs, strict=True)])
        ys = ys.reshape(len(ts), self.c.n_outputs)
        ix = self.idx
        adaptive = "a_hat" in ix
        V = np.empty(len(ts))
        points = np.empty((len(ts), len(DRAWING), 3))
        fn, p = self.model.fn, self.model.p
        for n, y in enumerate(ys):
            q = y[ix["q"]]
            at = y[ix["a_hat"]] - self.d.a_true if adaptive else None
            V[n] = lyapunov_value(self.model.ML(q), y[ix["s"]], y[ix["e"]], self.Kp, at,
                                  self.Gamma_inv if adaptive else None)
            for m, value in enumerate(fn.drawing(q, p)):
                points[n, m] = value
        return signals_from(ys, ix, V, points)


def _notice(message: str) -> None:
    print(f"posforce: {message}", file=sys.stderr, flush=True)


def _progress(case: str, t: float, horizon: float, stream) -> None:
    width = 30
    done = int(width * min(t / horizon, 1.0)) if horizon > 0 else width
    stream.write(f"\r{case:>12} [{'#' * done}{'.' * (width - done)}] t = {t:6.2f} / {horizon:g} s")
    stream.flush()


_ENGINES: dict = {}
#: the engines of a sweep's diagrams made from a template
#: (:func:`posforce.simulation.diagram.sweep_diagram`), by template and thread: (the
#: template, its engine), the most recently used :data:`SWEEP_ENGINES_KEPT`
_SWEEP_ENGINES: dict[tuple[int, int], tuple] = {}
SWEEP_ENGINES_KEPT = 16


def _engine_for(diagram: Diagram, compiled: CompiledDiagram, name: str):
    """The CasADi engine of the diagram, or None (python engine; a notice says why).

    A diagram made from a template (a sweep point's) takes the engine of its template's
    earlier diagrams with its own parameter values, its structure not looked at again
    (the template's blocks are its blocks)."""
    if name != "compiled":
        return None
    from .engine import NoLaw, engine_for

    template = getattr(diagram, "template", None)
    key = (id(template), threading.get_ident()) if template is not None else None
    if key is not None:
        held = _SWEEP_ENGINES.pop(key, None)
        if held is not None and held[0] is template:
            _SWEEP_ENGINES[key] = held  # the most recently used last
            held[1].rebind(diagram, compiled)
            return held[1]
    try:
        eng = engine_for(diagram, compiled)  # one per structure: new parameters only
    except NoLaw as exc:
        _notice(f"block {exc} has no CasADi law: running {diagram.case} on the "
                "python engine")
        return None
    if key is not None:
        _SWEEP_ENGINES[key] = (template, eng)
        while len(_SWEEP_ENGINES) > SWEEP_ENGINES_KEPT:
            _SWEEP_ENGINES.pop(next(iter(_SWEEP_ENGINES)))
    return eng


def _check_residual(sig: dict, ts: np.ndarray) -> None:
    """The reference's constraint solve converged at every traced point (else the run fails
    with :data:`posforce.blocks.reference.OUT_OF_REACH`)."""
    res = sig.get("residual")
    if res is None or res.size == 0:
        return
    bad = ~(np.abs(res) <= RESIDUAL_TOL).all(axis=1)
    if np.any(bad):
        t = float(ts[int(np.argmax(bad))])
        raise IntegrationError(f"{OUT_OF_REACH} (at t = {t:.4g} s)")


_FLAG = re.compile(r"(CV_[A-Z_]+)")
_AT_T = re.compile(r"t\s*=\s*([-+0-9.eE]+)")


def _cvodes_failure(exc: RuntimeError, t_start: float, method: str) -> Exception:
    """The run's failure for a CVODES error (one line)."""
    text = str(exc)
    if "nterrupt" in text:
        return KeyboardInterrupt()
    flag = _FLAG.search(text)
    flag = flag.group(1) if flag else "error"
    at = _AT_T.search(text)
    t = float(at.group(1)) if at else t_start
    if flag == "CV_TOO_MUCH_WORK":
        return BudgetExceeded(f"CVODES took more than {MAX_STEPS_PER_CHUNK} steps of one "
                              f"chunk near t = {t:.6g} s")
    return IntegrationError(f"the state diverged at t = {t:.4g} s or the loop is too stiff "
                            f"for {method} (CVODES: {flag})")


class _Hermite:
    """The extrema of the cubic Hermite interpolants of sampled signals (values ``m`` and
    time derivatives ``md`` at the times ``ts``, columns = signals): for each column the
    candidate instants and values where the interpolant's derivative vanishes."""

    @staticmethod
    def extrema(ts: np.ndarray, m: np.ndarray, md: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(interval index, column, t*, value) of every interior extremum, flattened."""
        h = np.diff(ts)[:, None]
        y0, y1, d0, d1 = m[:-1], m[1:], md[:-1] * h, md[1:] * h
        c2 = 3.0 * (y1 - y0) - 2.0 * d0 - d1
        c3 = 2.0 * (y0 - y1) + d0 + d1
        # p'(s) = d0 + 2 c2 s + 3 c3 s^2 on s in [0, 1]
        a, b, c = 3.0 * c3, 2.0 * c2, d0
        with np.errstate(invalid="ignore", divide="ignore"):
            disc = b * b - 4.0 * a * c
            sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
            quad = np.abs(a) > 1e-14 * (np.abs(b) + np.abs(c) + 1e-300)
            r1 = np.where(quad, (-b + sq) / (2.0 * a), -c / b)
            r2 = np.where(quad, (-b - sq) / (2.0 * a), np.nan)
        out_s, out_i, out_j = [], [], []
        for r in (r1, r2):
            ok = np.isfinite(r) & (r > 0.0) & (r < 1.0)
            i, j = np.nonzero(ok)
            out_s.append(r[i, j])
            out_i.append(i)
            out_j.append(j)
        s = np.concatenate(out_s)
        i = np.concatenate(out_i)
        j = np.concatenate(out_j)
        value = (y0[i, j] + d0[i, j] * s + c2[i, j] * s ** 2 + c3[i, j] * s ** 3)
        return i, j, ts[i] + s * h[i, 0], value


class _PeakTracker:
    """The running peaks of the monitored signals over what the run recorded, and the
    instants to add as dense samples where a chunk's sub-samples or located extrema would
    raise them (see the module docstring)."""

    def __init__(self, engine):
        self.slices = engine.monitor_slices
        n = engine.n_monitored
        # a_hat's and lambda_h's columns: both extremes count (min and max are reported)
        self.signed = np.zeros(n, dtype=bool)
        self.signed[self.slices["a_hat"]] = True
        self.signed[self.slices["lambda_h"]] = True
        self.hi = np.full(n, -np.inf)
        self.lo = np.full(n, np.inf)

    def record(self, m: np.ndarray) -> None:
        """Samples that are recorded (grid or dense points): they set the running peaks."""
        if m.size == 0:
            return
        val = np.where(self.signed, m, np.abs(m))
        self.hi = np.maximum(self.hi, val.max(axis=0))
        self.lo = np.minimum(self.lo, m.min(axis=0))

    def raising(self, cols: np.ndarray, value: np.ndarray) -> list[tuple[int, int]]:
        """Of candidate values ``value`` of the monitored signals ``cols`` (one each), those
        that would raise a running peak (or lower a signed signal's running minimum), the
        largest per signal and direction: (index into the candidates, direction +1 / -1)."""
        best = []
        for sign in (1, -1):
            if sign > 0:
                score = np.where(self.signed[cols], value, np.abs(value))
                up = score > self.hi[cols]
            else:
                score = np.where(self.signed[cols], -value, -np.inf)
                up = score > -self.lo[cols]
            for col in np.unique(cols[up]):
                sel = np.flatnonzero(up & (cols == col))
                best.append((int(sel[np.argmax(score[sel])]), sign))
        return best

    def candidates(self, m: np.ndarray) -> tuple[list[int], list[int]]:
        """From sub-samples ``m`` (n, n_monitored): the samples that would raise a running
        peak (per signal and direction, the largest), and the samples around which an
        extremum between samples could (a discrete local extremum within
        :data:`PEAK_MARGIN` of the running peak): their neighbours' intervals are where
        the extremum is located."""
        samples: set[int] = set()
        around: set[int] = set()
        n = m.shape[0]
        val = np.where(self.signed, m, np.abs(m))
        # per column (signal and direction) at once: the largest sample, the running
        # peak it would make (the record unless it is larger), the discrete local
        # extrema and the chunk's ends within PEAK_MARGIN of that peak
        for values, record in ((val, self.hi), (-m[:, self.signed], -self.lo[self.signed])):
            if values.shape[1] == 0 or n == 0:
                continue
            k = np.argmax(values, axis=0)
            top = values[k, np.arange(values.shape[1])]
            up = top > record
            samples.update(k[up].tolist())
            if n < 3:
                continue
            best = np.where(up, top, record)
            ok = np.isfinite(best)
            floor = best - PEAK_MARGIN * np.abs(best)
            inner = (values[1:-1] >= values[:-2]) & (values[1:-1] >= values[2:])
            rows, _ = np.nonzero(inner & (values[1:-1] >= floor) & ok)
            around.update((rows + 1).tolist())
            # an extremum next to the chunk's ends
            for e in (0, n - 1):
                if np.any((values[e] >= floor) & ok):
                    around.add(e)
        return sorted(samples), sorted(around)


#: how close to a running peak a sampled local extremum must come to be located
PEAK_MARGIN = 0.05
#: output points per sub-interval of the fine integration that locates extrema and
#: crossings (see :meth:`_CvodesStepper._fine`): on a bracket of 1/FINE of a sub-interval
#: the cubic Hermite interpolants of the state and of a signal are accurate far below
#: the solver's tolerance
FINE = 32
#: sub-intervals to locate in that are at most this many apart share one fine integration,
#: which spans at most FINE_SPAN sub-intervals
FINE_GAP = 2
FINE_SPAN = 64
#: output intervals of the first chunk
FIRST_CHUNK = 1


def _sub_grid(ts: np.ndarray, k: int) -> tuple[np.ndarray, tuple]:
    """``k`` sub-samples of every interval of the output times ``ts``: the times and their
    normalized instants in (0, 1] (exactly j / n on a uniform grid, so that every chunk of
    the same size uses the same integrator)."""
    n = (ts.size - 1) * k
    steps = np.diff(ts)
    if np.allclose(steps, steps[0], rtol=1e-9, atol=0):
        tau = _uniform(n)
        return ts[0] + np.asarray(tau) * (ts[-1] - ts[0]), tau
    fine = np.concatenate([np.linspace(a, b, k + 1)[1:] for a, b in zip(ts[:-1], ts[1:],
                                                                         strict=True)])
    return fine, tuple(np.round((fine - ts[0]) / (ts[-1] - ts[0]), 15).tolist())


_UNIFORM: dict[int, tuple] = {}


def _uniform(n: int) -> tuple:
    """The normalized output instants j / n, j = 1..n (one tuple per n: the integrators'
    cache key)."""
    tau = _UNIFORM.get(n)
    if tau is None:
        tau = _UNIFORM[n] = tuple((np.arange(1, n + 1) / n).tolist())
    return tau


def _pow2(n: int) -> int:
    """The power of two at or above n (few distinct sub-grids: few integrators built)."""
    return 1 << max(0, int(np.ceil(np.log2(max(n, 1)))))


def _hermite(t, ta: float, xa: np.ndarray, fa: np.ndarray, tb: float, xb: np.ndarray,
             fb: np.ndarray) -> np.ndarray:
    """The cubic Hermite interpolant of the values ``xa``, ``xb`` and slopes ``fa``, ``fb``
    at the ends of [ta, tb], at ``t``."""
    h = tb - ta
    s = (t - ta) / h
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * xa + (s3 - 2 * s2 + s) * h * fa
            + (3 * s2 - 2 * s3) * xb + (s3 - s2) * h * fb)


def _cubic_roots(y0: float, y1: float, d0: float, d1: float, sign_change: bool) -> np.ndarray:
    """The roots in (0, 1) of the cubic Hermite interpolant of values ``y0``, ``y1`` and
    (interval-scaled) slopes ``d0``, ``d1`` on [0, 1]; where the values change sign and
    the interpolant has no root there, the linear one."""
    c2 = 3.0 * (y1 - y0) - 2.0 * d0 - d1
    c3 = 2.0 * (y0 - y1) + d0 + d1
    coeffs = np.array([c3, c2, d0, y0])
    if not np.all(np.isfinite(coeffs)) or not np.any(coeffs):
        return np.zeros(0)
    roots = np.roots(np.trim_zeros(coeffs, "f")) if np.any(coeffs[:3]) else np.zeros(0)
    roots = np.sort(roots[np.abs(roots.imag) <= 1e-9].real)
    roots = roots[(roots > 0.0) & (roots < 1.0)]
    if sign_change and roots.size == 0:
        roots = np.array([y0 / (y0 - y1)])
    return roots


def _crossing_candidates(lam: np.ndarray) -> tuple[list[int], np.ndarray]:
    """The intervals between samples of lambda_h where it may cross zero: a change of sign,
    or beside a discrete local minimum of |lambda_h| (two crossings between samples of
    one sign); and where it is negative."""
    finite = np.isfinite(lam)
    neg = finite & (lam < 0)
    intervals = set(np.flatnonzero(neg[:-1] != neg[1:]).tolist())
    a = np.abs(lam)
    if a.size >= 3:
        low = np.flatnonzero((a[1:-1] <= a[:-2]) & (a[1:-1] <= a[2:])) + 1
        intervals.update((low - 1).tolist())
        intervals.update(low.tolist())
    return sorted(i for i in intervals if finite[i] and finite[i + 1]), neg


def _groups(intervals: list[int]) -> list[tuple[int, int]]:
    """Runs ``[start, end)`` of the sorted sub-interval indices ``intervals``, joined where
    at most :data:`FINE_GAP` apart and at most :data:`FINE_SPAN` long."""
    out: list[list[int]] = []
    for i in intervals:
        if out and i <= out[-1][1] + FINE_GAP and i + 1 - out[-1][0] <= FINE_SPAN:
            out[-1][1] = max(out[-1][1], i + 1)
        else:
            out.append([i, i + 1])
    return [(a, b) for a, b in out]


class _CvodesStepper:
    """CVODES through the engine, chunk by chunk over the output grid (see the module
    docstring); ``advance(t_stop)`` integrates one chunk ending at or before ``t_stop``
    and returns the new grid points and the dense samples of the peaks."""

    def __init__(self, engine, scenario: Scenario, x0: np.ndarray, grid: np.ndarray,
                 method: str, auto: bool):
        self.engine = engine
        self.grid = grid
        self.horizon = float(scenario.horizon)
        scale = AUTO_TOLERANCE_FACTOR if auto else 1.0
        self.rtol, self.atol = float(scenario.rtol) * scale, float(scenario.atol) * scale
        self.method = CVODES[method]
        self.name = method
        self.x = np.asarray(x0, dtype=float).copy()
        self.gi = 0
        self.t = 0.0
        self.done = grid.size <= 1
        self.intervals = FIRST_CHUNK  # output intervals of the next chunk (grows and shrinks)
        self.sub = 4  # sub-samples per output interval
        self.nfev = 0
        self.nsteps = 0
        self.peaks = _PeakTracker(engine)
        self.peaks.record(engine.monitored(np.zeros(1), self.x[None, :]))

    def reached(self) -> float:
        return self.t

    def load(self) -> None:
        """Nothing to load: the library is loaded when the engine is built."""

    def _integrate(self, t0: float, H: float, tau: tuple, x0: np.ndarray) -> np.ndarray:
        e = self.engine
        F = e.integrator(tau, self.method, self.rtol, self.atol, MAX_STEPS_PER_CHUNK)
        # CasADi looks for a Ctrl-C while CVODES evaluates the right-hand side: it ends
        # the call with CV_RHSFUNC_FAIL and writes "rhs failed: KeyboardInterrupt" to
        # sys.stderr; in the main thread (where Ctrl-C arrives) that line is held here
        # and the Ctrl-C is raised as such (any other text goes on to stderr)
        held = _Held() if threading.current_thread() is threading.main_thread() else None
        saved = sys.stderr
        failure = None
        try:
            if held is not None:
                sys.stderr = held
            try:
                out = F(x0=x0, p=np.concatenate([e.theta, [t0, H]]))
            except RuntimeError as exc:
                failure = exc
        finally:
            if held is not None:
                sys.stderr = saved
        if held is not None and held.text:
            if "KeyboardInterrupt" in held.text:
                raise KeyboardInterrupt
            saved.write(held.text)
        if failure is not None:
            raise _cvodes_failure(failure, t0, self.name) from None
        st = F.stats()
        self.nfev += int(st.get("nfevals", 0))
        self.nsteps += int(st.get("nsteps", 0))
        X = np.asarray(out["xf"]).T
        if self.nfev > MAX_EVALS:
            # the budget spent on a state running away is a divergence, said as such
            bad = ~np.isfinite(X).all(axis=1) | (np.abs(X) > MAX_STATE).any(axis=1)
            if np.any(bad):
                at = t0 + H * float(tau[int(np.argmax(bad))])
                raise IntegrationError(f"the state diverged at t = {at:.4g} s "
                                       f"(|x| > {MAX_STATE:g})")
            raise BudgetExceeded(f"more than {MAX_EVALS} right-hand-side evaluations at "
                                 f"t = {t0 + H:.6g} s")
        return X

    def _fine(self, t_a: float, x_a: np.ndarray, t_b: float, count: int
              ) -> tuple[np.ndarray, np.ndarray]:
        """CVODES from ``(t_a, x_a)`` to ``t_b`` (``count`` sub-intervals) with
        :data:`FINE` outputs per sub-interval or more: the times and states, the start
        included."""
        n = FINE * _pow2(count)
        X = self._integrate(t_a, t_b - t_a, _uniform(n), x_a)
        ft = t_a + (t_b - t_a) * np.arange(n + 1) / n
        ft[-1] = t_b
        return ft, np.vstack([x_a[None, :], X])

    def _locate(self, ts, m, md, pairs) -> list[tuple[int, int, int]]:
        """The extrema of the Hermite interpolants on the intervals ``pairs`` (index of the
        interval's start in ``ts``) that would raise a running peak, the largest per
        signal and direction: (start index, column, direction +1 / -1)."""
        tr = self.peaks
        ivals, cols, _, value = _Hermite.extrema(ts, m, md)
        keep = np.isin(ivals, np.asarray(pairs))
        ivals, cols, value = ivals[keep], cols[keep], value[keep]
        found = [(int(ivals[k]), int(cols[k]), sign) for k, sign in tr.raising(cols, value)]
        return sorted(set(found))

    def _extremum(self, ft: np.ndarray, fx: np.ndarray, fm: np.ndarray, col: int,
                  sign: int, lo: int, hi: int) -> list[tuple[float, np.ndarray]]:
        """The extremum of the monitored signal ``col`` (its largest score, or for
        ``sign`` -1 its smallest value) among the fine samples ``lo..hi``, as dense
        samples: that sample, and where the cubic Hermite interpolant of the signal (its
        values and m_dot) on a fine bracket beside it has a better extremum, the state
        there by the cubic Hermite interpolant of the state (values and the right-hand
        side at the bracket's ends)."""
        signed = bool(self.peaks.signed[col])

        def score(v):
            return (v if signed else np.abs(v)) if sign > 0 else -v

        f = lo + int(np.argmax(score(fm[lo:hi + 1, col])))
        out = [(float(ft[f]), fx[f])]
        nb = [j for j in (f - 1, f, f + 1) if 0 <= j < ft.size]
        if len(nb) < 2:
            return out
        e = self.engine
        _, md = e.monitor(ft[nb], fx[nb])
        slopes = e.evaluate("rhs", ft[nb], fx[nb])[0]
        _, _, tstar, value = _Hermite.extrema(ft[nb], fm[nb][:, [col]], md[:, [col]])
        if tstar.size:
            k = int(np.argmax(score(value)))
            if score(value[k]) > score(fm[f, col]):
                a = int(np.searchsorted(ft[nb], tstar[k]) - 1)
                a = min(max(a, 0), len(nb) - 2)
                j0, j1 = nb[a], nb[a + 1]
                out.append((float(tstar[k]), _hermite(tstar[k], ft[j0], fx[j0], slopes[a],
                                                      ft[j1], fx[j1], slopes[a + 1])))
        return out

    def _crossing_intervals(self, ts: np.ndarray, xs: np.ndarray, m: np.ndarray) -> list[int]:
        """The sub-intervals of the sub-samples ``ts`` in which the contact force lambda_h
        may cross zero: where its sign changes, and beside every sub-sample at which
        |lambda_h| has a discrete local minimum where the cubic Hermite interpolant
        (values and m_dot at both ends) has a root."""
        sl = self.peaks.slices["lambda_h"]
        if sl.stop - sl.start == 0 or ts.size < 2:
            return []
        col = sl.start
        intervals, neg = _crossing_candidates(m[:, col])
        if not intervals:
            return []
        ends = sorted({j for i in intervals for j in (i, i + 1)})
        where = {j: n for n, j in enumerate(ends)}
        mm, md = self.engine.monitor(ts[ends], xs[ends])
        out = []
        for i in intervals:
            ia, ib = where[i], where[i + 1]
            h = float(ts[i + 1] - ts[i])
            if _cubic_roots(mm[ia, col], mm[ib, col], md[ia, col] * h, md[ib, col] * h,
                            bool(neg[i] != neg[i + 1])).size:
                out.append(i)
        return out

    def _crossings(self, ft: np.ndarray, fx: np.ndarray, fm: np.ndarray
                   ) -> list[tuple[float, np.ndarray]]:
        """The zero crossings of lambda_h between the fine samples ``ft`` (states ``fx``,
        monitored signals ``fm``), as dense samples: where the cubic Hermite interpolant of
        lambda_h on a fine bracket has roots (:func:`_crossing_candidates`), the bracket's
        two samples (the signs either side), the roots and between two roots the midpoint
        (the sign there), these at the cubic Hermite interpolant of the state.

        So the negative-contact intervals of the summary
        (:func:`posforce.simulation.metrics.negative_intervals`) start and end at
        located crossings, not at the output grid."""
        col = self.peaks.slices["lambda_h"].start
        intervals, neg = _crossing_candidates(fm[:, col])
        if not intervals:
            return []
        ends = sorted({j for i in intervals for j in (i, i + 1)})
        where = {j: n for n, j in enumerate(ends)}
        e = self.engine
        mm, md = e.monitor(ft[ends], fx[ends])
        slopes = e.evaluate("rhs", ft[ends], fx[ends])[0]
        out: list[tuple[float, np.ndarray]] = []
        for i in intervals:
            ia, ib = where[i], where[i + 1]
            t_a, h = float(ft[i]), float(ft[i + 1] - ft[i])
            roots = _cubic_roots(mm[ia, col], mm[ib, col], md[ia, col] * h, md[ib, col] * h,
                                 bool(neg[i] != neg[i + 1]))
            if roots.size == 0:
                continue
            out.extend(((t_a, fx[i]), (float(ft[i + 1]), fx[i + 1])))
            stops = list(roots) + [0.5 * (r0 + r1) for r0, r1 in zip(roots[:-1], roots[1:],
                                                                    strict=True)]
            for v in sorted(float(v) for v in stops if 0.0 < v < 1.0):
                tv = t_a + v * h
                out.append((tv, _hermite(tv, t_a, fx[i], slopes[ia], float(ft[i + 1]),
                                         fx[i + 1], slopes[ib])))
        return out

    def advance(self, t_stop: float):
        grid, gi = self.grid, self.gi
        ge = int(np.searchsorted(grid, t_stop - 1e-12, side="left"))
        ge = max(gi + 1, min(ge, gi + self.intervals, grid.size - 1))
        ts = grid[gi:ge + 1]
        t0, H = float(ts[0]), float(ts[-1] - ts[0])
        steps0 = self.nsteps
        k = self.sub
        fine_t, tau = _sub_grid(ts, k)
        X = self._integrate(t0, H, tau, self.x)
        steps = self.nsteps - steps0
        n_int = ge - gi
        # SUBSAMPLES_PER_STEP sub-samples per solver step (where extrema are looked for;
        # each is then located by root finding); a chunk whose steps outnumber its
        # sub-samples by more is integrated again on a finer sub-grid
        need = int(min(MAX_SUBSAMPLES, np.ceil(SUBSAMPLES_PER_STEP * steps / n_int)))
        if need > 2 * k and k < MAX_SUBSAMPLES:
            self.sub = k = _pow2(max(need, 1))
            fine_t, tau = _sub_grid(ts, k)
            X = self._integrate(t0, H, tau, self.x)
        else:
            self.sub = _pow2(max(1, min(MAX_SUBSAMPLES, need if need > 0 else 1, 2 * k)))
        bad = ~np.isfinite(X).all(axis=1) | (np.abs(X) > MAX_STATE).any(axis=1)
        if np.any(bad):
            first = int(np.argmax(bad))
            keep = first // k  # whole output intervals before the divergence
            self.x = X[keep * k - 1] if keep else self.x
            self.gi = gi + keep
            self.t = float(grid[self.gi])
            raise IntegrationError(f"the state diverged at t = {fine_t[first]:.4g} s "
                                   f"(|x| > {MAX_STATE:g})")
        xs = X[k - 1::k]
        # the peaks: sub-samples that would raise a running peak, and the extrema between
        # sub-samples that would, located on a fine integration over their sub-intervals
        all_t = np.concatenate([[t0], fine_t])
        all_x = np.vstack([self.x[None, :], X])
        m = self.engine.monitored(all_t, all_x)
        self.peaks.record(m[k::k])
        samples, around = self.peaks.candidates(m)
        dense = [(float(all_t[i]), all_x[i]) for i in samples]
        last = all_t.size - 1  # sub-intervals 0 .. last - 1
        targets: list[tuple[int, int, int]] = []
        if around:
            near = sorted({j for i in around for j in (i - 1, i, i + 1) if 0 <= j < all_t.size})
            nm, nmd = self.engine.monitor(all_t[near], all_x[near])
            # intervals between consecutive neighbours only
            pairs = [n for n in range(len(near) - 1) if near[n + 1] == near[n] + 1]
            targets = [(near[j], col, sign)
                       for j, col, sign in self._locate(all_t[near], nm, nmd, pairs)]
        crossing = self._crossing_intervals(all_t, all_x, m)
        wanted = set(crossing)
        for i, _, _ in targets:  # with the sub-intervals beside it
            wanted.update(range(max(i - 1, 0), min(i + 2, last)))
        for g0, g1 in _groups(sorted(wanted)):
            ft, fx = self._fine(float(all_t[g0]), all_x[g0], float(all_t[g1]), g1 - g0)
            fm = self.engine.monitored(ft, fx)
            for i, col, sign in targets:
                if g0 <= i < g1:
                    lo = int(np.searchsorted(ft, all_t[max(i - 1, g0)]))
                    hi = int(np.searchsorted(ft, all_t[min(i + 2, g1)]))
                    dense.extend(self._extremum(ft, fx, fm, col, sign, lo,
                                                min(hi, ft.size - 1)))
            if any(g0 <= i < g1 for i in crossing):
                dense.extend(self._crossings(ft, fx, fm))
        if dense:
            dt = np.array([d[0] for d in dense])
            dx = np.array([d[1] for d in dense])
            order = np.argsort(dt, kind="stable")
            dt, dx = dt[order], dx[order]
            keep = np.concatenate([[True], np.diff(dt) > 0])
            dt, dx = dt[keep], dx[keep]
            self.peaks.record(self.engine.monitored(dt, dx))
        else:
            dt, dx = np.zeros(0), np.zeros((0, self.x.size))
        self.x = X[-1].copy()
        self.gi = ge
        self.t = float(grid[ge])
        self.done = ge >= grid.size - 1
        # the next chunk's size from this one's CVODES steps (not from wall time: a run is
        # the same whatever the machine's load, so a point of a sweep rerun is the same)
        # (the steps of its first pass: a chunk outside CHUNK_STEPS is followed by one of
        # about their geometric mean, by a power of two, at most 16 times longer)
        if not CHUNK_STEPS[0] <= steps <= CHUNK_STEPS[1]:
            aim = np.sqrt(CHUNK_STEPS[0] * CHUNK_STEPS[1]) / max(steps, 1)
            factor = 2.0 ** min(4, max(-1, round(float(np.log2(aim)))))
            self.intervals = int(min(max(self.intervals * factor, 1), 4096))
        return (ts[1:].copy(), xs.copy()), (dt, dx)


class _Held:
    """Text written to ``sys.stderr`` while it is held back (:meth:`_CvodesStepper._integrate`)."""

    def __init__(self):
        self.text = ""

    def write(self, text: str) -> int:
        self.text += text
        return len(text)

    def flush(self) -> None:
        """Nothing to flush."""


class _Stepper:
    """One step-by-step integration by scipy's solver: ``advance(t_stop)`` takes one step
    and returns the new grid points (times, states) and the peak samples (times,
    states): the accepted step's midpoint (dense output) and end point."""

    def __init__(self, rhs_owner, engine, scenario: Scenario, x0: np.ndarray, grid: np.ndarray,
                 method: str):
        self.owner = rhs_owner
        self.grid = grid
        self.horizon = float(scenario.horizon)
        self.rtol, self.atol = float(scenario.rtol), float(scenario.atol)
        self.method = method
        self.t = 0.0
        self.next_grid = 1
        self.done = False
        options = {}
        if engine is not None and method in ("BDF", "Radau", "LSODA"):
            options["jac"] = engine.jac
        self.solver = SOLVERS[method](rhs_owner.rhs, 0.0, x0, self.horizon,
                                      rtol=self.rtol, atol=self.atol, **options)
        self.min_step = 1e-12 * max(self.horizon, 1.0)
        self.tiny_steps = 0

    @property
    def nfev(self) -> int:
        return int(self.owner.nfev)

    def reached(self) -> float:
        return float(self.solver.t)

    def load(self) -> None:
        """Nothing to load."""

    def advance(self, t_stop: float):
        solver = self.solver
        # a step that needs this many evaluations is a stalled integration
        self.owner.budget = min(self.owner.nfev + MAX_EVALS_PER_STEP, MAX_EVALS)
        t_old = solver.t
        msg = solver.step()
        if solver.status == "failed":
            raise IntegrationError(f"solver failed at t = {solver.t:.4g} s: {msg}")
        t_new = solver.t
        # a diverging closed loop (e.g. gains of the wrong sign) would otherwise
        # shrink the step forever
        if not np.all(np.isfinite(solver.y)) or np.max(np.abs(solver.y)) > MAX_STATE:
            raise IntegrationError(f"the state diverged at t = {t_new:.4g} s "
                                   f"(|x| > {MAX_STATE:g})")
        self.tiny_steps = self.tiny_steps + 1 if (solver.step_size or 0.0) < self.min_step else 0
        if self.tiny_steps > 100:
            raise IntegrationError(f"the solver's step collapsed below {self.min_step:g} s "
                                   f"at t = {t_new:.6g} s (diverging or too stiff)")
        dense = solver.dense_output()
        hi = np.searchsorted(self.grid, t_new, side="right")
        pts = self.grid[self.next_grid:hi]
        xs = dense(pts).T if pts.size else np.zeros((0, solver.y.size))
        self.next_grid = hi
        mid = 0.5 * (t_old + t_new)
        peaks = (np.array([mid, t_new]), np.array([dense(mid), solver.y.copy()]))
        self.t = t_new
        self.done = solver.status != "running"
        return (pts.copy(), xs), peaks


class _Counted:
    """The engine's right-hand side for scipy's solvers, with an evaluation budget."""

    def __init__(self, engine):
        self.engine = engine
        self.nfev = 0
        self.budget = np.inf

    def rhs(self, t, x):
        self.nfev += 1
        if self.nfev > self.budget:
            raise BudgetExceeded(f"more than {self.budget:.0f} right-hand-side evaluations "
                                 f"at t = {t:.6g} s")
        return self.engine.rhs(t, x)


def simulate(
    scenario: Scenario,
    case: str = "nonadaptive",
    *,
    recorder=None,
    progress: bool | None = None,
    force_loop: str | None = None,
    on_segment: Callable[[np.ndarray, dict], None] | None = None,
    engine: str | None = None,
    diagram: Diagram | None = None,
) -> RunResult:
    """Simulate one case of a scenario.

    Parameters
    ----------
    recorder : object with ``log_segment(t, signals)`` and ``finish(extra)``
        (see :mod:`posforce.recording.writer`), or None.
    progress : draw a progress bar on stderr (default: when stderr is a terminal).
    force_loop : override of the scenario's force loop ("exact" or "sensor").
    on_segment : called with each flushed chunk (t, signals), after the recorder.
    engine : override of the scenario's engine ("compiled" or "python").
    diagram : a diagram of the scenario's case to run instead of the one
        :func:`build_diagram` assembles (e.g. with a block of one's own).

    Raises
    ------
    ScenarioError
        when a scenario made or changed in Python exceeds a run's limits (files are
        checked when read).
    """
    check_limits(scenario, scenario.name or "<scenario>")
    diagram = diagram or build_diagram(scenario, case, force_loop=force_loop)
    compiled = CompiledDiagram(diagram.system, getattr(diagram, "params", None) or None)
    wall0 = time.perf_counter()
    with phase(f"{case}: building the engine"):
        eng = _engine_for(diagram, compiled, engine or getattr(scenario, "engine", "compiled"))
    compile_s = time.perf_counter() - wall0
    tracer = eng.trace if eng is not None else Tracer(diagram, compiled)
    method = resolve_method(scenario.method, case, eng is not None,
                            force_loop or scenario.force_loop)
    horizon = float(scenario.horizon)
    grid = np.arange(0.0, horizon + 0.5 * scenario.output_dt, scenario.output_dt)
    grid[-1] = min(grid[-1], horizon)
    bounds = np.linspace(0.0, horizon, int(scenario.segments) + 1)[1:]
    if progress is None:
        progress = sys.stderr.isatty()

    # (times, signals) chunks, each appended in one step so that a Ctrl-C between two
    # statements cannot leave times and signals of different lengths
    chunks: list[tuple[np.ndarray, dict]] = []
    dense_chunks: list[tuple[np.ndarray, dict]] = []
    pending_t: list[np.ndarray] = [np.zeros(1)]
    pending_x: list[np.ndarray] = [diagram.x0.copy()[None, :]]
    peak_t: list[np.ndarray] = [np.zeros(1)]
    peak_x: list[np.ndarray] = [diagram.x0.copy()[None, :]]
    status, message = "completed", ""
    integration_s = trace_s = record_s = 0.0
    last_flush = time.perf_counter()

    def flush() -> None:
        nonlocal trace_s, record_s, last_flush
        last_flush = time.perf_counter()
        if not pending_t:
            return
        t0 = time.perf_counter()
        ts, xs = np.concatenate(pending_t), np.concatenate(pending_x)
        if peak_t:
            pts, pxs = np.concatenate(peak_t), np.concatenate(peak_x)
        else:
            pts, pxs = np.zeros(0), np.zeros((0, xs.shape[1]))
        pending_t.clear(), pending_x.clear(), peak_t.clear(), peak_x.clear()
        if pts.size:
            dense_chunks.append((pts, tracer(pts, pxs)))
        if ts.size == 0:
            trace_s += time.perf_counter() - t0
            return
        sig = tracer(ts, xs)
        trace_s += time.perf_counter() - t0
        _check_residual(sig, ts)
        chunks.append((ts, sig))
        t0 = time.perf_counter()
        if recorder is not None:
            recorder.log_segment(ts, sig)
        if on_segment is not None:
            on_segment(ts, sig)
        record_s += time.perf_counter() - t0
        last_flush = time.perf_counter()

    held = None
    try:
        try:
            t0 = time.perf_counter()
            if getattr(scenario, "sample_period", None) is not None:
                from .sampled import SampledStepper  # a sampled-data loop

                stepper = SampledStepper(eng, scenario, diagram.x0, grid, method,
                                         auto=scenario.method == "auto")
                method = stepper.name  # "auto": Adams (functional iteration) per sample
            elif getattr(scenario, "unilateral", False):
                from .unilateral import UnilateralStepper  # a floor that only pushes

                stepper = UnilateralStepper(eng, scenario, diagram.x0, grid, method,
                                            auto=scenario.method == "auto")
                method = stepper.name  # "auto": BDF
            elif eng is not None and method in CVODES:
                stepper = _CvodesStepper(eng, scenario, diagram.x0, grid, method,
                                         auto=scenario.method == "auto")
            elif eng is not None:
                stepper = _Stepper(_Counted(eng), eng, scenario, diagram.x0, grid, method)
            else:
                stepper = _Stepper(compiled, None, scenario, diagram.x0, grid, method)
            integration_s += time.perf_counter() - t0
            seg = 0
            while not stepper.done:
                t0 = time.perf_counter()
                t_stop = bounds[seg] if seg < len(bounds) else horizon
                if isinstance(stepper, _CvodesStepper):
                    # a chunk may cross segment ends (each is flushed after it): CVODES
                    # restarts at every chunk, and its chunks are sized by wall time
                    t_stop = horizon
                (pts, xs), (kt, kx) = stepper.advance(t_stop)
                if pts.size:
                    pending_t.append(pts)
                    pending_x.append(xs)
                if kt.size:
                    peak_t.append(kt)
                    peak_x.append(kx)
                integration_s += time.perf_counter() - t0
                crossed = False
                while seg < len(bounds) and stepper.t >= bounds[seg] - 1e-12:
                    seg += 1
                    crossed = True
                if crossed or time.perf_counter() - last_flush >= FLUSH_WALL_S:
                    flush()
                    if progress:
                        _progress(case, stepper.t, horizon, sys.stderr)
        except KeyboardInterrupt:
            status, message = "interrupted", "interrupted (Ctrl-C)"
        except SystemError as exc:
            # Ctrl-C inside compiled code may surface as a SystemError whose context is the
            # KeyboardInterrupt
            if not is_interrupt(exc):
                raise
            status, message = "interrupted", "interrupted (Ctrl-C)"
        except BudgetExceeded as exc:
            status, message = "failed", (f"the integration stalled ({exc}): the closed loop "
                                         f"diverges or is too stiff for {method}")
        except (ZeroDivisionError, OverflowError, FloatingPointError) as exc:
            # arithmetic beyond floating point inside the run (a gain of 1e300, a mass of
            # 1e-300, a state of 1e300): the closed loop diverged, at the time reached
            reached = stepper.reached() if "stepper" in locals() else 0.0
            status, message = "failed", (f"the state diverged at t = {reached:.4g} s "
                                         f"({type(exc).__name__} in the integration: the "
                                         "arithmetic left floating point)")
        except (IntegrationError, np.linalg.LinAlgError) as exc:
            # the run's own failures and a singular matrix at a diverging state; anything
            # else is a programming error and propagates
            status, message = "failed", str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        finally:
            # from here to the recording's end-of-run data a Ctrl-C is held back (and raised
            # after it): what was integrated is traced, summarized and recorded in any case
            held = hold_sigint()
            # a failed run keeps the whole chunks integrated before the failure too (the
            # chunk that failed is not among them): what it records does not depend on
            # when the last flush happened to be
            # (a run that failed before it integrated anything beyond its initial state
            # records nothing: "nothing recorded", no file of one sample)
            began = bool(chunks) or sum(p.size for p in pending_t) > 1
            if status == "completed" or (status == "failed" and began):
                try:
                    flush()
                except (KeyboardInterrupt, SystemError) as exc:  # Ctrl-C in the last flush
                    if not is_interrupt(exc):
                        raise
                    status, message = "interrupted", "interrupted (Ctrl-C)"
                except IntegrationError as exc:  # the reference's residual, say
                    if status == "completed":
                        status, message = "failed", str(exc).splitlines()[0]
            if status != "completed":
                # (interrupted) points integrated since the last flush are dropped
                pending_t.clear(), pending_x.clear(), peak_t.clear(), peak_x.clear()
            if recorder is not None and hasattr(recorder, "send_pending"):
                # a recorder that batches its sends (posforce.recording.writer.Recorder)
                # sends what it holds now, on the recording's clock, not in finish()
                t0 = time.perf_counter()
                recorder.send_pending()
                record_s += time.perf_counter() - t0
            if progress:
                sys.stderr.write("\n")
        wall = time.perf_counter() - wall0
        if chunks:
            t = np.concatenate([c[0] for c in chunks])
            signals = {k: np.concatenate([c[1][k] for c in chunks]) for k in chunks[0][1]}
        else:
            t = np.zeros(0)
            signals = {}
        if dense_chunks:
            d_t = np.concatenate([c[0] for c in dense_chunks])
            dense = {k: np.concatenate([c[1][k] for c in dense_chunks])
                     for k in dense_chunks[0][1]}
            keep = d_t <= (t[-1] if t.size else 0.0) + 1e-12  # not beyond what was recorded
            d_t, dense = d_t[keep], {k: v[keep] for k, v in dense.items()}
        else:
            d_t, dense = np.zeros(0), {}
        nfev = stepper.nfev if "stepper" in locals() else 0
        extra = {
            "status": status,
            "integration_wall_s": round(integration_s, 4),
            "rhs_evaluations": int(nfev),
            "trace_wall_s": round(trace_s, 4),
            "record_wall_s": round(record_s, 4),
            "compile_wall_s": round(compile_s, 4),
            "total_wall_s": round(wall, 4),
            "solver": method + (f" ({eng.backend})" if eng is not None else "")
            + (" [auto]" if scenario.method == "auto" else ""),
            "engine": "compiled" if eng is not None else "python",
            "force_loop": force_loop or scenario.force_loop,
        }
        if hasattr(locals().get("stepper"), "report"):  # lift-offs, landings, ...
            extra.update(stepper.report())
        summary = dict(extra)
        try:
            if t.size:
                summary = summarize(t, signals, extra, dense=dense, dense_t=d_t)
        finally:  # the recording gets its end-of-run data even if Ctrl-C lands here
            if recorder is not None:
                recorder.finish(summary)
    finally:
        release_sigint(held)
    return RunResult(case=case, t=t, signals=signals, summary=summary, status=status,
                     message=message, extra=extra, unknowns=list(scenario.unknowns),
                     a_true=[float(v) for v in diagram.a_true], dense_t=d_t, dense=dense,
                     engine=extra["engine"], method=method)


def desired_path(scenario: Scenario, n: int = 1000) -> np.ndarray:
    """The desired xi_1 path over the horizon, (n, 2)."""
    ref = scenario.reference
    t = np.linspace(0.0, scenario.horizon, n)[:, None]
    z = np.asarray(ref.offset) + np.asarray(ref.amplitude) * np.sin(
        np.asarray(ref.frequency) * t + np.asarray(ref.phase))
    return z[:, :2]


__all__ = ["AUTO_METHODS", "AUTO_SENSOR", "RunResult", "SOLVERS", "Tracer", "build_diagram",
           "desired_path",
           "resolve_method", "simulate"]

"""The simulation step: integrate a diagram in chunks, trace its signals, record them.

The horizon is integrated by one adaptive solver over the diagram, on one of two
engines (``[simulation] engine``, ``--engine``):

* ``"compiled"`` (default): the diagram's compiled engine
  (:mod:`posforce.simulation.engine`).  With ``method = "RK45"`` or ``"BDF"`` the
  integrator is compiled too (:mod:`posforce.simulation.engine_rk45`,
  :mod:`posforce.simulation.engine_bdf`: scipy's RK45 and BDF step for step) and
  returns to Python in chunks; any other method is scipy's solver stepping the
  compiled right-hand side.  A diagram with a block that has no
  kernel (a user's own Python block) runs on the python engine, with one line on
  stderr saying so.
* ``"python"``: scipy's solver stepping the blocks' Python functions in the
  schedule of :mod:`posforce.simulation.evaluate`.

Output points on a uniform grid come from the solver's dense output; the new
points are traced (all block outputs, the Lyapunov function, the drawing points)
and handed to the recorder at every segment end (``horizon / segments``) and at
least every :data:`FLUSH_WALL_S` seconds of wall time, so a run stopped midway
keeps everything up to its last flush and a viewer sees the transient as it is
computed.  Every accepted step's end point and the dense output at its midpoint
are traced too (``RunResult.dense``): the run's peaks are taken over them as well.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate

from ..blocks.ports import as_matrix
from ..blocks.position import lyapunov
from ..errors import BudgetExceeded, IntegrationError
from ..interrupts import hold_sigint, is_interrupt, release_sigint
from ..progress import phase
from . import engine_bdf, engine_rk45
from .diagram import Diagram, build_diagram
from .evaluate import CompiledDiagram
from .metrics import summarize
from .scenario import Scenario, check_limits

SOLVERS = {
    "RK45": integrate.RK45, "RK23": integrate.RK23, "DOP853": integrate.DOP853,
    "Radau": integrate.Radau, "BDF": integrate.BDF, "LSODA": integrate.LSODA,
}
DRAWING = ("centre", "base", "hinge", "tip", "wheel_left", "wheel_right")
#: a state component beyond this (m, rad, m/s, rad/s, or an estimate in SI units) is
#: taken as divergence of the closed loop
MAX_STATE = 1e5
#: right-hand-side evaluations one solver step, and a whole run, may take
MAX_EVALS_PER_STEP = 20_000
MAX_EVALS = 2_000_000
#: the recorder gets what was integrated at least this often (wall time, seconds)
FLUSH_WALL_S = 0.25
#: accepted steps the compiled integrator takes before it returns to Python
CHUNK_STEPS = 256
#: the methods the compiled engine integrates with a compiled integrator (scipy's, step
#: for step: engine_rk45, engine_bdf); any other runs scipy's solver on the compiled rhs
COMPILED = ("RK45", "BDF")
#: ``method = "auto"`` on the compiled engine: the compiled integrator of each case that
#: integrates the paper's 20 s scenario fastest (benchmarks/diagram_speed.py, best of 2
#: to 4 alternated runs).  The nonadaptive loop is mildly stiff (a Jacobian eigenvalue
#: near -120 1/s): the compiled RK45 needs 15158 evaluations (0.031 s of integration,
#: 0.083 s in all), the compiled BDF 3185 with its 98 Jacobians (0.008 s, 0.046 s).  In
#: the adaptive start-up transient (oscillatory, growing modes up to ~ 470 +- 8900j 1/s)
#: BDF takes more and smaller steps: 21582 evaluations in 0.049 s of integration, RK45
#: 29996 in 0.056 s, but with 1.6 times the steps' samples to trace the whole run takes
#: longer (0.139 s against RK45's 0.121 s) and lands farther from LSODA's final state
#: (2.5e-3 against 8.1e-4): RK45 there.  With the force sensor's lag (``force_loop =
#: "sensor"``, tau = 1 ms) both cases are stiff (AUTO_SENSOR): the compiled RK45 stalls
#: (2 million evaluations in 5 s of the adaptive case), the compiled BDF integrates 20 s
#: in 0.08 s (adaptive, 26876 evaluations; scipy's LSODA 0.56 s).  On the python engine
#: "auto" is LSODA.
AUTO_METHODS = {"nonadaptive": "BDF", "adaptive": "RK45"}
AUTO_SENSOR = "BDF"


def resolve_method(method: str, case: str, compiled: bool, force_loop: str = "exact") -> str:
    """The solver a run uses: ``method``, or for "auto" the case's (:data:`AUTO_METHODS`,
    :data:`AUTO_SENSOR` with the sensor loop) on the compiled engine, LSODA on the
    python engine."""
    if method != "auto":
        return method
    if not compiled:
        return "LSODA"
    return AUTO_SENSOR if force_loop == "sensor" else AUTO_METHODS.get(case, "LSODA")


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
            V[n] = lyapunov(self.model.ML(q), y[ix["s"]], y[ix["e"]], self.Kp, at,
                            self.Gamma_inv)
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


def _engine_for(diagram: Diagram, compiled: CompiledDiagram, name: str):
    """The compiled engine of the diagram, or None (python engine; a notice says why)."""
    if name != "compiled":
        return None
    from .engine import NoKernel, compiled_engine

    try:
        return compiled_engine(diagram, compiled)
    except NoKernel as exc:
        _notice(f"block {exc} has no compiled kernel: running {diagram.case} on the "
                "python engine")
        return None


class _Stepper:
    """One step-by-step integration (scipy's solver, or the compiled RK45 or BDF in chunks).

    ``advance(t_stop)`` integrates to ``t_stop`` at most (chunks of the compiled
    integrator may stop earlier) and returns the new grid points (times, states) and
    the peak samples (times, states): each accepted step's midpoint (dense output)
    and end point.
    """

    def __init__(self, rhs_owner, engine, scenario: Scenario, x0: np.ndarray, grid: np.ndarray,
                 method: str):
        self.owner = rhs_owner
        self.engine = engine
        self.grid = grid
        self.horizon = float(scenario.horizon)
        self.rtol, self.atol = float(scenario.rtol), float(scenario.atol)
        self.method = method
        #: the compiled integrator that steps the run (None: scipy's solver)
        self.compiled_method = method if engine is not None and method in COMPILED else None
        self.t = 0.0
        self.next_grid = 1
        self.done = False
        n = x0.size
        if self.compiled_method is not None:
            self.y = np.ascontiguousarray(x0, dtype=np.float64).copy()
            # f(t0, y0): the compiled integrator evaluates it (h_abs = 0 below), so that
            # a run loads no allocating entry point (``rhs``) from numba's cache
            self.f = np.zeros(n)
            if self.compiled_method == "RK45":
                # h_abs = 0: rk45_advance evaluates f and chooses the initial step
                self.state = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
                self.K = np.zeros((engine_rk45.K_ROWS, n))
            else:
                # t, h_abs = 0 (bdf_advance evaluates f, chooses the initial step and
                # evaluates the first Jacobian), nfev, next grid index, peaks, status,
                # order 1, ...
                self.state = np.zeros(engine_bdf.BDF_STATE_SIZE)
                self.state[2:7] = (0.0, 1.0, 0.0, 0.0, 1.0)
                self.K = np.zeros((engine_bdf.BDF_K_ROWS, n))
                self.M = np.zeros((engine_bdf.BDF_M_ROWS, n, n))
            self.out_y = np.zeros((grid.size, n))
            self.peak_t = np.zeros(2 * CHUNK_STEPS + 2)
            self.peak_y = np.zeros((2 * CHUNK_STEPS + 2, n))
        else:
            self.solver = SOLVERS[method](rhs_owner.rhs, 0.0, x0, self.horizon,
                                                   rtol=self.rtol, atol=self.atol)
            self.min_step = 1e-12 * max(self.horizon, 1.0)
            self.tiny_steps = 0

    @property
    def nfev(self) -> int:
        if self.compiled_method is not None:
            return int(self.state[2])
        return int(self.owner.nfev)

    def reached(self) -> float:
        """The time the integration has reached (also inside a chunk that failed)."""
        if self.compiled_method is not None:
            return float(self.state[0])
        return float(self.solver.t)

    def load(self) -> None:
        """Load the compiled integrator from numba's cache (a first call, of no step, on
        copies of the integration's arrays), so that the integration's clock does not
        count it (~0.05-0.1 s)."""
        if self.compiled_method is None:
            return
        e, n = self.engine, self.y.size
        state, y, f, K = self.state.copy(), self.y.copy(), self.f.copy(), self.K.copy()
        grid, out_y = self.grid[:1], np.zeros((1, n))
        peak_t, peak_y = np.zeros(2), np.zeros((2, n))
        common = (0.0, 0, self.rtol, self.atol, MAX_STATE, float(MAX_EVALS), e.theta,
                  e.work.copy(), grid, out_y, peak_t, peak_y)
        if self.compiled_method == "RK45":
            e.module.advance(state, y, f, K, self.horizon, *common)
        else:
            e.module.advance_bdf(state, y, f, K, self.M.copy(), self.horizon, *common)

    def advance(self, t_stop: float):
        if self.compiled_method is not None:
            return self._advance_compiled(t_stop)
        return self._advance_scipy()

    def _advance_compiled(self, t_stop: float):
        e, st = self.engine, self.state
        gi0 = int(st[3])
        if self.compiled_method == "RK45":
            status = e.module.advance(st, self.y, self.f, self.K, self.horizon, t_stop,
                                      CHUNK_STEPS, self.rtol, self.atol, MAX_STATE,
                                      float(MAX_EVALS), e.theta, e.work, self.grid,
                                      self.out_y, self.peak_t, self.peak_y)
        else:
            status = e.module.advance_bdf(st, self.y, self.f, self.K, self.M, self.horizon,
                                          t_stop, CHUNK_STEPS, self.rtol, self.atol,
                                          MAX_STATE, float(MAX_EVALS), e.theta, e.work,
                                          self.grid, self.out_y, self.peak_t, self.peak_y)
        self.t = float(st[0])
        gi, npk = int(st[3]), int(st[4])
        st[4] = 0.0
        new = (self.grid[gi0:gi].copy(), self.out_y[gi0:gi].copy())
        peaks = (self.peak_t[:npk].copy(), self.peak_y[:npk].copy())
        if status == 1:
            self.done = True
        elif status == 2:
            raise IntegrationError(f"the solver's step collapsed at t = {self.t:.6g} s "
                                   "(diverging or too stiff)")
        elif status == 3:
            raise IntegrationError(f"the state diverged at t = {self.t:.4g} s "
                                   f"(|x| > {MAX_STATE:g})")
        elif status == 4:
            raise BudgetExceeded(f"more than {MAX_EVALS} right-hand-side evaluations "
                                 f"at t = {self.t:.6g} s")
        return new, peaks

    def _advance_scipy(self):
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
    compiled = CompiledDiagram(diagram.system)
    wall0 = time.perf_counter()
    with phase(f"{case}: building the engine"):
        eng = _engine_for(diagram, compiled, engine or getattr(scenario, "engine", "compiled"))
    tracer = eng.trace if eng is not None else Tracer(diagram, compiled)
    method = resolve_method(scenario.method, case, eng is not None,
                            force_loop or scenario.force_loop)
    owner = eng if eng is not None else compiled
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
    compile_s = 0.0
    last_flush = time.perf_counter()

    def flush() -> None:
        nonlocal trace_s, record_s, last_flush
        last_flush = time.perf_counter()
        if not pending_t:
            return
        t0 = time.perf_counter()
        ts, xs = np.concatenate(pending_t), np.concatenate(pending_x)
        pts, pxs = np.concatenate(peak_t), np.concatenate(peak_x)
        pending_t.clear(), pending_x.clear(), peak_t.clear(), peak_x.clear()
        if pts.size:
            dense_chunks.append((pts, tracer(pts, pxs)))
        if ts.size == 0:
            trace_s += time.perf_counter() - t0
            return
        sig = tracer(ts, xs)
        trace_s += time.perf_counter() - t0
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
            # compile, or load from numba's cache, before the clock runs (a line on a
            # terminal if it takes longer than a second: the first run of a structure)
            with phase(f"{case}: compiling (or loading) the engine (numba: compiled once per "
                       "diagram structure)"):
                t0 = time.perf_counter()
                if eng is not None:
                    if method not in COMPILED:  # scipy's solver calls the engine's rhs
                        eng.rhs(0.0, diagram.x0)
                    eng.trace(np.zeros(1), diagram.x0[None, :])
                    eng.nfev = 0
                compile_s = time.perf_counter() - t0
                t0 = time.perf_counter()
                stepper = _Stepper(owner, eng, scenario, diagram.x0, grid, method)
                integration_s += time.perf_counter() - t0
                t0 = time.perf_counter()
                stepper.load()
                compile_s += time.perf_counter() - t0
            seg = 0
            while not stepper.done:
                t0 = time.perf_counter()
                t_stop = bounds[seg] if seg < len(bounds) else horizon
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
            # Ctrl-C while a compiled (numba) function runs surfaces as a SystemError whose
            # context is the KeyboardInterrupt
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
            if status == "completed":
                try:
                    flush()
                except (KeyboardInterrupt, SystemError) as exc:  # Ctrl-C in the last flush
                    if not is_interrupt(exc):
                        raise
                    status, message = "interrupted", "interrupted (Ctrl-C)"
            if status != "completed":
                # points integrated since the last flush are dropped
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
            "solver": method + (" (compiled)" if eng is not None and method in COMPILED else "")
            + (" [auto]" if scenario.method == "auto" else ""),
            "engine": "compiled" if eng is not None else "python",
            "force_loop": force_loop or scenario.force_loop,
        }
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

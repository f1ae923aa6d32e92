"""The simulation step: integrate a diagram in segments, trace its signals, record them.

The horizon is integrated by one adaptive solver (scipy's ``RK45``, ``LSODA``,
... stepped by hand, exactly as ``solve_ivp`` does) over the compiled diagram
(:mod:`posforce.simulation.evaluate`).  Output points on a uniform grid come from the
solver's dense output; every ``horizon / segments`` seconds of simulated time
the new points are traced (all block outputs, the Lyapunov function, the
drawing points) and handed to the recorder, so a run stopped midway keeps
everything up to its last completed segment.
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
from .diagram import Diagram, build_diagram
from .evaluate import CompiledDiagram
from .metrics import summarize
from .scenario import Scenario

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


@dataclass
class RunResult:
    """What a run produced (also when it stopped early).

    ``status`` is "completed", "interrupted" (Ctrl-C) or "failed" (solver or
    model failure, with ``message``).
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


class Tracer:
    """Turns states on the output grid into the named signals of :data:`summary.SIGNALS`."""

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
        ys = np.array([self.c.outputs(t, x) for t, x in zip(ts, xs, strict=True)])
        ix = self.idx
        sig = {name: ys[:, ix[name]] for name in
               ("q", "dw", "zeta_d", "e", "lambda_h", "lambda_d", "phi", "u", "u_p", "u_f", "s")}
        sig["zeta"] = sig["e"] + sig["zeta_d"]
        sig["e_lambda"] = sig["lambda_h"] - sig["lambda_d"]
        adaptive = "a_hat" in ix
        sig["a_hat"] = ys[:, ix["a_hat"]] if adaptive else np.zeros((len(ts), 0))
        V = np.empty((len(ts), 1))
        fn, p = self.model.fn, self.model.p
        points = {name: np.empty((len(ts), 3)) for name in DRAWING}
        for n, (q, s, e) in enumerate(zip(sig["q"], sig["s"], sig["e"], strict=True)):
            at = sig["a_hat"][n] - self.d.a_true if adaptive else None
            V[n, 0] = lyapunov(self.model.ML(q), s, e, self.Kp, at, self.Gamma_inv)
            for name, value in zip(DRAWING, fn.drawing(q, p), strict=True):
                points[name][n] = value
        sig["V"] = V
        for name, arr in points.items():
            sig[f"p_{name}"] = arr
        return sig


def _progress(case: str, t: float, horizon: float, stream) -> None:
    width = 30
    done = int(width * min(t / horizon, 1.0)) if horizon > 0 else width
    stream.write(f"\r{case:>12} [{'#' * done}{'.' * (width - done)}] t = {t:6.2f} / {horizon:g} s")
    stream.flush()


def simulate(
    scenario: Scenario,
    case: str = "nonadaptive",
    *,
    recorder=None,
    progress: bool | None = None,
    force_loop: str | None = None,
    on_segment: Callable[[np.ndarray, dict], None] | None = None,
) -> RunResult:
    """Simulate one case of a scenario.

    Parameters
    ----------
    recorder : object with ``log_segment(t, signals)`` and ``finish(extra)``
        (see :mod:`posforce.recording.writer`), or None.
    progress : draw a progress bar on stderr (default: when stderr is a terminal).
    force_loop : override of the scenario's force loop ("exact" or "sensor").
    """
    diagram = build_diagram(scenario, case, force_loop=force_loop)
    compiled = CompiledDiagram(diagram.system)
    tracer = Tracer(diagram, compiled)
    horizon = float(scenario.horizon)
    grid = np.arange(0.0, horizon + 0.5 * scenario.output_dt, scenario.output_dt)
    grid[-1] = min(grid[-1], horizon)
    bounds = np.linspace(0.0, horizon, int(scenario.segments) + 1)[1:]
    if progress is None:
        progress = sys.stderr.isatty()
    solver_cls = SOLVERS[scenario.method]

    ts_all: list[np.ndarray] = []
    sig_all: list[dict] = []
    pending_t: list[float] = [0.0]
    pending_x: list[np.ndarray] = [diagram.x0.copy()]
    status, message = "completed", ""
    integration_s = 0.0
    trace_s = 0.0
    record_s = 0.0

    def flush() -> None:
        nonlocal trace_s, record_s
        if not pending_t:
            return
        ts = np.array(pending_t)
        xs = np.array(pending_x)
        pending_t.clear()
        pending_x.clear()
        t0 = time.perf_counter()
        sig = tracer(ts, xs)
        trace_s += time.perf_counter() - t0
        ts_all.append(ts)
        sig_all.append(sig)
        t0 = time.perf_counter()
        if recorder is not None:
            recorder.log_segment(ts, sig)
        if on_segment is not None:
            on_segment(ts, sig)
        record_s += time.perf_counter() - t0

    wall0 = time.perf_counter()
    try:
        t0 = time.perf_counter()
        solver = solver_cls(compiled.rhs, 0.0, diagram.x0, horizon,
                            rtol=scenario.rtol, atol=scenario.atol)
        integration_s += time.perf_counter() - t0
        next_grid = 1
        seg = 0
        min_step = 1e-12 * max(horizon, 1.0)
        tiny_steps = 0
        while solver.status == "running":
            t0 = time.perf_counter()
            # a step that needs this many evaluations is a stalled integration
            compiled.budget = min(compiled.nfev + MAX_EVALS_PER_STEP, MAX_EVALS)
            msg = solver.step()
            if solver.status == "failed":
                raise IntegrationError(f"solver failed at t = {solver.t:.4g} s: {msg}")
            t_new = solver.t
            # a diverging closed loop (e.g. gains of the wrong sign) would otherwise
            # shrink the step forever
            if not np.all(np.isfinite(solver.y)) or np.max(np.abs(solver.y)) > MAX_STATE:
                raise IntegrationError(f"the state diverged at t = {t_new:.4g} s "
                                   f"(|x| > {MAX_STATE:g})")
            tiny_steps = tiny_steps + 1 if (solver.step_size or 0.0) < min_step else 0
            if tiny_steps > 100:
                raise IntegrationError(f"the solver's step collapsed below {min_step:g} s "
                                   f"at t = {t_new:.6g} s (diverging or too stiff)")
            hi = np.searchsorted(grid, t_new, side="right")
            if hi > next_grid:
                dense = solver.dense_output()
                pts = grid[next_grid:hi]
                xs = dense(pts).T
                pending_t.extend(pts.tolist())
                pending_x.extend(xs)
                next_grid = hi
            integration_s += time.perf_counter() - t0
            while seg < len(bounds) and t_new >= bounds[seg] - 1e-12:
                seg += 1
                flush()
                if progress:
                    _progress(case, t_new, horizon, sys.stderr)
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted (Ctrl-C)"
    except BudgetExceeded as exc:
        status, message = "failed", (f"the integration stalled ({exc}): the closed loop "
                                     f"diverges or is too stiff for {scenario.method}")
    except (IntegrationError, np.linalg.LinAlgError) as exc:
        # the run's own failures and a singular matrix at a diverging state; anything
        # else is a programming error and propagates
        status, message = "failed", str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    finally:
        if status == "completed":
            flush()
        else:
            # points integrated past the last completed segment are dropped
            pending_t.clear()
            pending_x.clear()
        if progress:
            sys.stderr.write("\n")
    wall = time.perf_counter() - wall0
    if ts_all:
        t = np.concatenate(ts_all)
        signals = {k: np.concatenate([s[k] for s in sig_all]) for k in sig_all[0]}
    else:
        t = np.zeros(0)
        signals = {}
    extra = {
        "status": status,
        "integration_wall_s": round(integration_s, 4),
        "rhs_evaluations": int(compiled.nfev),
        "trace_wall_s": round(trace_s, 4),
        "record_wall_s": round(record_s, 4),
        "total_wall_s": round(wall, 4),
        "solver": scenario.method,
        "force_loop": force_loop or scenario.force_loop,
    }
    summary = summarize(t, signals, extra) if t.size else dict(extra)
    if recorder is not None:
        recorder.finish(summary)
    return RunResult(case=case, t=t, signals=signals, summary=summary, status=status,
                     message=message, extra=extra, unknowns=list(scenario.unknowns),
                     a_true=[float(v) for v in diagram.a_true])


def desired_path(scenario: Scenario, n: int = 1000) -> np.ndarray:
    """The desired xi_1 path over the horizon, (n, 2)."""
    ref = scenario.reference
    t = np.linspace(0.0, scenario.horizon, n)[:, None]
    z = np.asarray(ref.offset) + np.asarray(ref.amplitude) * np.sin(
        np.asarray(ref.frequency) * t + np.asarray(ref.phase))
    return z[:, :2]


__all__ = ["RunResult", "SOLVERS", "Tracer", "build_diagram", "desired_path", "simulate"]

"""Events: zero crossings of functions of the state, located, and a state reset there.

:func:`integrate_with_events` integrates ``dx/dt = f(t, x, p)`` with CVODES (through
``casadi.integrator``) and watches ``g(t, x, p)`` (a vector of event functions).
Between two output points it samples the state on :data:`SUBSAMPLES` sub-intervals
(CVODES' own interpolant); where a component of g changes sign in the chosen
``direction``, the crossing is located by a safeguarded Newton iteration on
g(t) = 0 with g_dot = dg/dx f + dg/dt (built symbolically), each iterate's state
integrated exactly from the sub-interval's start, to :data:`EVENT_TOL` in time;
there ``reset(index, t, x, p)`` gives the state the integration restarts from.  The
sampled-data control and unilateral contact of the next issue are built on this.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import IntegrationError

#: sub-intervals of each output interval on which the event functions are sampled
SUBSAMPLES = 16
#: a located crossing is accepted when its time changes by less than this [s]
EVENT_TOL = 1e-14
#: Newton iterations a crossing may take
EVENT_ITER = 60


@dataclass
class Event:
    """One located crossing: its time, the event function's index, the state before and
    after the reset."""

    t: float
    index: int
    x_before: np.ndarray
    x_after: np.ndarray


@dataclass
class EventResult:
    """The states at the output times and the events, in time order."""

    t: np.ndarray
    x: np.ndarray
    events: list[Event] = field(default_factory=list)


class _Flow:
    """CVODES over [t0, t0 + H] in normalized time, for one right-hand side."""

    def __init__(self, f: ca.Function, nx: int, np_: int, rtol: float, atol: float,
                 method: str):
        T, X = ca.MX.sym("tau"), ca.MX.sym("x", nx)
        P = ca.MX.sym("p", np_ + 2)
        p, t0, H = P[:np_], P[np_], P[np_ + 1]
        self.dae = {"t": T, "x": X, "p": P, "ode": H * f(t0 + H * T, X, p)}
        self.opts = {"abstol": atol, "reltol": rtol, "linear_multistep_method": method,
                     "max_num_steps": 1_000_000}
        self.cache: dict[int, ca.Function] = {}

    def __call__(self, t0: float, H: float, n: int, x0: np.ndarray, p: np.ndarray
                 ) -> np.ndarray:
        """The states at t0 + H k / n, k = 1..n, (n, nx)."""
        if n not in self.cache:
            tau = [k / n for k in range(1, n + 1)]
            self.cache[n] = ca.integrator("events", "cvodes", self.dae, 0.0, tau, self.opts)
        try:
            out = self.cache[n](x0=x0, p=np.concatenate([p, [t0, H]]))
        except RuntimeError as exc:
            first = (str(exc).strip().splitlines() or ["error"])[-1]
            raise IntegrationError(f"CVODES failed near t = {t0:.6g} s: {first}") from None
        return np.asarray(out["xf"]).T


def integrate_with_events(f: ca.Function, g: ca.Function, reset: ca.Function,
                          x0, p, t_out, *, direction: int = 0, rtol: float = 1e-12,
                          atol: float = 1e-14, method: str = "adams",
                          max_events: int = 10_000) -> EventResult:
    """Integrate with zero crossings of ``g`` located and the state reset there.

    Parameters
    ----------
    f : ``f(t, x, p) -> dx``, a casadi.Function.
    g : ``g(t, x, p) -> (n_g,)``, the event functions.
    reset : ``reset(index, t, x, p) -> x``, the state after the crossing of ``g[index]``.
    direction : 0 (any crossing), -1 (from positive to negative), +1 (negative to positive).
    t_out : output times (increasing, from the initial time).
    """
    x = np.asarray(x0, dtype=float).ravel().copy()
    p = np.asarray(p, dtype=float).ravel()
    t_out = np.asarray(t_out, dtype=float)
    nx = x.size
    flow = _Flow(f, nx, p.size, rtol, atol, method)
    ts, xs = ca.SX.sym("t"), ca.SX.sym("x", nx)
    ps = ca.SX.sym("p", p.size)
    gs = g(ts, xs, ps)
    gdot = ca.mtimes(ca.jacobian(gs, xs), f(ts, xs, ps)) + ca.jacobian(gs, ts)
    G = ca.Function("g_gdot", [ts, xs, ps], [gs, gdot])

    def gval(t, xv):
        a, b = G(t, xv, p)
        return np.asarray(a).ravel(), np.asarray(b).ravel()

    def crossed(ga, gb):
        if direction < 0:
            hit = (ga > 0) & (gb <= 0)
        elif direction > 0:
            hit = (ga < 0) & (gb >= 0)
        else:
            hit = ((ga > 0) & (gb <= 0)) | ((ga < 0) & (gb >= 0))
        return np.flatnonzero(hit)

    out = [x.copy()]
    events: list[Event] = []
    t = float(t_out[0])
    for t_next in t_out[1:]:
        while t < t_next:
            H = float(t_next - t)
            sub = flow(t, H, SUBSAMPLES, x, p)
            times = t + H * np.arange(1, SUBSAMPLES + 1) / SUBSAMPLES
            ga, _ = gval(t, x)
            start_t, start_x = t, x
            hit = None
            for k in range(SUBSAMPLES):
                gb, _ = gval(times[k], sub[k])
                idx = crossed(ga, gb)
                if idx.size:
                    hit = (k, idx)
                    break
                ga, start_t, start_x = gb, times[k], sub[k]
            if hit is None:
                x, t = sub[-1], float(t_next)
                continue
            k, idx = hit
            t_star, x_star, i = _locate(flow, gval, p, start_t, start_x, float(times[k]),
                                        idx)
            x_after = np.asarray(reset(i, t_star, x_star, p)).ravel()
            events.append(Event(t_star, int(i), x_star, x_after))
            if len(events) > max_events:
                raise IntegrationError(f"more than {max_events} events by t = {t_star:.6g} s")
            x, t = x_after, t_star
        out.append(x.copy())
    return EventResult(t_out.copy(), np.asarray(out), events)


def _locate(flow, gval, p, t_a, x_a, t_b, candidates):
    """The earliest crossing in (t_a, t_b] among the event functions ``candidates``: a
    Newton iteration on g_i(t) = 0 kept inside its bracket (bisection where a step leaves
    it), each iterate's state integrated from (t_a, x_a)."""
    best = None
    for i in candidates:
        lo, hi = t_a, t_b
        g_lo = gval(t_a, x_a)[0][i]
        t = 0.5 * (lo + hi)
        x = x_a
        for _ in range(EVENT_ITER):
            x = flow(t_a, t - t_a, 1, x_a, p)[-1] if t > t_a else x_a
            gi, gd = gval(t, x)
            gi, gd = gi[i], gd[i]
            if gi == 0.0:
                break
            if np.sign(gi) == np.sign(g_lo):
                lo, g_lo = t, gi
            else:
                hi = t
            new = t - gi / gd if gd != 0.0 else 0.5 * (lo + hi)
            if not lo < new < hi:
                new = 0.5 * (lo + hi)
            if abs(new - t) <= EVENT_TOL or hi - lo <= EVENT_TOL:
                t = new
                x = flow(t_a, t - t_a, 1, x_a, p)[-1] if t > t_a else x_a
                break
            t = new
        if best is None or t < best[0]:
            best = (t, x, int(i))
    return best


def locate(flow, gval, p, t_a: float, x_a: np.ndarray, t_b: float, candidates
           ) -> tuple[float, np.ndarray, int]:
    """The earliest crossing in (t_a, t_b] among the event functions ``candidates``:
    ``(t, x, index)``, by the iteration of :func:`integrate_with_events`.  ``flow(t0, H,
    n, x0, p)`` gives the states at t0 + H k / n (k = 1..n), ``gval(t, x)`` the event
    functions and their time derivatives (the unilateral floor,
    :mod:`posforce.simulation.unilateral`, locates its lift-offs and landings with it)."""
    return _locate(flow, gval, p, t_a, x_a, t_b, candidates)


__all__ = ["Event", "EventResult", "integrate_with_events", "locate"]

"""A floor that only pushes: lift-off and landing of the tip, located as events.

``[constraint] unilateral = true`` (absent or false: the bilateral constraint of the
paper, the run unchanged) builds the plant with a mode state ``contact``
(:func:`posforce.blocks.plant.plant`, ``unilateral=True``: 1 in contact, the constrained
dynamics with the stabilization W(phi); 0 in the air, the unconstrained dynamics
M1 w_dd + n1 = B1 u, lambda_h = 0 reported, phi free) and integrates the closed loop with
:class:`UnilateralStepper` (the runner's hook, as for a sampled-data loop):

* **lift-off**: in contact, lambda_h crosses 0 downward; the mode becomes 0 (the state is
  continuous).  A run that starts in contact with lambda_h(0) < 0 lifts off at t = 0.
* **landing**: in the air, phi crosses 0 downward (the tip reaches the floor, phi > 0 is
  above it); the impact is perfectly inelastic (:func:`posforce.blocks.plant.impact`:
  w_dot+ = (I - M1^-1 J_w^T (J_w M1^-1 J_w^T)^-1 J_w) w_dot-, so J_w w_dot+ = 0) and the
  mode becomes 1.
* **touch-and-go** (the rule against chattering): if the contact force right after the
  impact, lambda_h(x+), is negative, the tip lifts off again at the same instant (a
  landing and a lift-off at one t, no time in contact); its normal velocity is then 0 and
  the free motion leaves the floor (phi_dd > 0, the force the floor would need is
  negative).  A landing is only seen as phi going from > 0 to <= 0, so the tip must rise
  before it can land again.  More than :data:`ZENO_EVENTS` events within
  :data:`ZENO_WINDOW` seconds end the run as failed (one line: Zeno behaviour), never a
  silent loop.

Events are located by root finding on the state, not by fixed steps: the event function
(lambda_h in contact, phi in the air; from the engine's monitored signals) is sampled at
:data:`SUBSAMPLES` points per output interval of each CVODES chunk (CVODES' own
interpolant); on a sign change, or where the cubic Hermite interpolant of g and g_dot
between two samples dips below 0 (a crossing and a return between samples), the crossing
is located by :func:`posforce.simulation.events.locate` (a safeguarded Newton iteration,
each iterate's state integrated from the sample before it, to
:data:`~posforce.simulation.events.EVENT_TOL` in time), the reset applied there and the
integration restarted from it.  The highest point of every flight (phi's maximum, where
phi_dot = J_w w_dot crosses 0 downward) is located by Brent's method on the state.

The peaks (the summary's, over the whole transient): as the sampled-data stepper's
(:mod:`posforce.simulation.sampled`), the sub-samples that raise a running peak and the
extrema of the Hermite interpolants near one, integrated to, plus the states on both
sides of every landing (lambda_h jumps there) and after every lift-off.

:meth:`UnilateralStepper.report` gives the summary's entries: ``lift_offs``, ``landings``,
``time_in_air`` [s], ``highest_lift`` [m] (phi's largest value, at ``highest_lift_t``),
``landing_speeds`` [m/s] (the normal velocity J_w w_dot- before each impact, negative:
towards the floor) and ``unilateral_events`` (every event: time, kind, normal velocity).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from ..blocks.plant import UNILATERAL_STATES, impact_function
from ..errors import BudgetExceeded, IntegrationError
from .events import EVENT_TOL, locate
from .sampled import _cvodes_settings, _quiet_call

#: sub-samples per output interval on which the event function is sampled
SUBSAMPLES = 4
#: output intervals one CVODES chunk integrates in contact (a Ctrl-C is seen between
#: chunks), and in the air: there the free motion past a landing not yet seen (through
#: the floor) is integrated to the chunk's end, fast and wild, or fails CVODES (the chunk
#: is then halved)
CHUNK_INTERVALS = 1024
AIR_CHUNK_INTERVALS = 4
#: a state within this of the floor (|phi| [m]) starts in contact
CONTACT_TOL = 1e-9
#: more than ZENO_EVENTS events within ZENO_WINDOW seconds: the run fails as Zeno
ZENO_EVENTS = 20
ZENO_WINDOW = 1e-6

#: the CVODES method of ``method = "auto"`` (the case's own, Adams in the adaptive case,
#: stalls in the air, where the controllers built for contact drive the arm hard)
AUTO_METHOD = "cvodes-bdf"

LIFT_OFF, LANDING = "lift-off", "landing"


def initial_mode(model, q0) -> float:
    """The mode at t = 0: 1 (in contact) where |phi(q0)| <= :data:`CONTACT_TOL`, 0 (in the
    air) above the floor.

    Raises
    ------
    ValueError
        for a tip below the floor (phi < 0).
    """
    phi = float(np.asarray(model.fn.tangent(np.asarray(q0, dtype=float), np.zeros(4),
                                            model.p)[0]).ravel()[0])
    if phi < -CONTACT_TOL:
        raise ValueError(f"[constraint] unilateral = true: the tip starts below the floor "
                         f"(phi = {phi:.4g} m)")
    return 1.0 if phi <= CONTACT_TOL else 0.0


class UnilateralStepper:
    """The closed loop on a floor that only pushes (see the module docstring), with the
    interface of the runner's CVODES stepper: ``advance(t_stop)`` returns the new grid
    points (times, states) and the dense samples of the peaks (times, states)."""

    def __init__(self, engine, scenario, x0: np.ndarray, grid: np.ndarray, method: str,
                 auto: bool):
        from .runner import CVODES, _PeakTracker

        # "auto": BDF (in the air the controllers, built for contact, make the loop stiff)
        self.name, self.rtol, self.atol = _cvodes_settings(
            engine, scenario, method, auto, "[constraint] unilateral = true",
            lambda: AUTO_METHOD)
        self.method = CVODES[self.name]
        self.engine = engine
        self.grid = grid
        plant = next(b for b in engine.compiled.blocks if b["name"] == "plant")
        off = plant["x"].start
        S = UNILATERAL_STATES
        if plant["x"].stop - off != S.size:
            raise IntegrationError("[constraint] unilateral = true: the diagram's plant has "
                                   "no contact mode")
        self.i_q = slice(off + S["q"].start, off + S["q"].stop)
        self.i_dw = slice(off + S["dw"].start, off + S["dw"].stop)
        self.i_mode = off + S["contact"].start
        self.impact = impact_function(engine.diagram.model)
        self.col = {"contact": engine.monitor_slices["lambda_h"].start,
                    "air": engine.monitor_slices["phi"].start}
        self.x = np.asarray(x0, dtype=float).copy()
        self.t = 0.0
        self.gi = 1
        self.intervals = CHUNK_INTERVALS  # output intervals of the next chunk
        self.done = grid.size <= 1
        self.nfev = 0
        self.events: list[dict] = []
        self.flights: list[dict] = []  # per flight: start, end (None: in the air), top
        self.peaks = _PeakTracker(engine)
        self.peaks.record(engine.monitored(np.zeros(1), self.x[None, :]))
        self._pending: list[tuple[float, np.ndarray]] = []
        if self.in_air:
            self.flights.append({"t_start": 0.0, "t_end": None, "top": None})
        elif self._g(0.0, self.x)[0] < 0:  # pulled at t = 0: it lifts off at once
            self.x = self._lift_off(0.0, self.x)

    # ----------------------------------------------------------------- helpers
    @property
    def in_air(self) -> bool:
        return self.x[self.i_mode] < 0.5

    def reached(self) -> float:
        return self.t

    def load(self) -> None:
        """Nothing to load: the library is loaded when the engine is built."""

    def _theta_p(self, t0: float, H: float) -> np.ndarray:
        return np.concatenate([self.engine.theta, [t0, H]])

    def _flow(self, t0: float, H: float, n: int, x0: np.ndarray, p=None) -> np.ndarray:
        """The states at t0 + H k / n, k = 1..n, (n, nx) (CVODES through the engine)."""
        from .runner import MAX_STEPS_PER_CHUNK, _cvodes_failure

        tau = tuple(k / n for k in range(1, n + 1))
        F = self.engine.integrator(tau, self.method, self.rtol, self.atol,
                                   MAX_STEPS_PER_CHUNK)
        # CasADi's text of a failed call is dropped (the run's failure is one line), a
        # Ctrl-C inside CVODES is raised as such (as the sampled-data stepper's)
        out = _quiet_call(F, lambda exc: _cvodes_failure(exc, t0, self.name), x0=x0,
                          p=self._theta_p(t0, H))
        self.nfev += int(F.stats().get("nfevals", 0))
        return np.asarray(out["xf"]).T

    def _to(self, t_a: float, x_a: np.ndarray, t: float) -> np.ndarray:
        if t <= t_a:
            return np.asarray(x_a, dtype=float).copy()
        return self._flow(t_a, t - t_a, 1, x_a)[-1]

    def _column(self, x: np.ndarray) -> int:
        return self.col["air" if x[self.i_mode] < 0.5 else "contact"]

    def _g(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The event function of the state's mode and its time derivative."""
        m, md = self.engine.monitor(np.array([t]), np.asarray(x)[None, :])
        c = self._column(x)
        return m[0, c:c + 1], md[0, c:c + 1]

    def _event(self, t: float, kind: str, **data) -> None:
        self.events.append({"t": float(t), "kind": kind, **data})
        recent = [e for e in self.events if e["t"] >= t - ZENO_WINDOW]
        if len(recent) > ZENO_EVENTS:
            raise IntegrationError(f"Zeno behaviour of the unilateral floor: {len(recent)} "
                                   f"lift-offs and landings within {ZENO_WINDOW:g} s at "
                                   f"t = {t:.6g} s")

    def _lift_off(self, t: float, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float).copy()
        x[self.i_mode] = 0.0
        self._event(t, LIFT_OFF)
        self.flights.append({"t_start": float(t), "t_end": None, "top": None})
        self._pending.append((t, x.copy()))  # lambda_h = 0 from here on
        return x

    def _land(self, t: float, x_before: np.ndarray) -> np.ndarray:
        x = np.asarray(x_before, dtype=float).copy()
        p = self.engine.theta[self.engine.layout.slices["plant_p"]]
        dw_plus, vn = self.impact(x[self.i_q], x[self.i_dw], p)
        speed = float(np.asarray(vn).ravel()[0])
        x[self.i_dw] = np.asarray(dw_plus).ravel()
        x[self.i_mode] = 1.0
        self._event(t, LANDING, normal_velocity=speed)
        flight = self.flights[-1]
        flight["t_end"] = float(t)
        flight["landing_speed"] = speed
        self._pending.append((t, x_before.copy()))
        lam = float(self._g(t, x)[0][0])
        if lam < 0:  # touch-and-go: the floor would have to pull
            return self._lift_off(t, x)
        self._pending.append((t, x.copy()))
        return x

    # ----------------------------------------------------------------- stepping
    def advance(self, t_stop: float):
        from .runner import MAX_STATE

        grid, gi = self.grid, self.gi
        t0, x0 = self.t, self.x.copy()
        if t0 < grid[gi - 1] + 1e-15 * max(1.0, abs(t0)) and t0 >= grid[gi - 1]:
            # on the grid: up to CHUNK_INTERVALS output intervals (across the runner's
            # segment ends, as its CVODES stepper's chunks: each is flushed after it)
            most = AIR_CHUNK_INTERVALS if self.in_air else CHUNK_INTERVALS
            ge = min(gi + min(self.intervals, most) - 1, grid.size - 1)
        else:  # after an event: to the next grid point
            ge = gi
        while True:
            t1 = float(grid[ge])
            n = SUBSAMPLES * (ge - gi + 1)
            try:
                X = self._flow(t0, t1 - t0, n, x0)
                break
            except IntegrationError as exc:
                # the free motion past an event the chunk has not seen yet (the tip
                # through the floor) may fail CVODES: the chunk is halved, down to one
                # output interval (a chunk out of steps is not retried: a stall)
                if ge == gi or isinstance(exc, BudgetExceeded):
                    raise
                ge = gi + (ge - gi) // 2
                self.intervals = max(1, (ge - gi + 1))
        self.intervals = min(2 * self.intervals, CHUNK_INTERVALS)
        T = t0 + (t1 - t0) * np.arange(1, n + 1) / n
        T[-1] = t1
        bad = ~np.isfinite(X).all(axis=1) | (np.abs(X) > MAX_STATE).any(axis=1)
        if np.any(bad):
            raise IntegrationError(f"the state diverged at t = {T[int(np.argmax(bad))]:.4g} s "
                                   f"(|x| > {MAX_STATE:g})")
        all_t = np.concatenate([[t0], T])
        all_x = np.vstack([x0[None, :], X])
        m = self.engine.monitored(all_t, all_x)
        rates = _Rates(self.engine, all_t, all_x)
        c = self._column(x0)
        hit = self._first_crossing(all_t, all_x, m[:, c], rates, c)
        end = all_t.size - 1
        if hit is not None:
            i, t_b = hit
            gval = self._g
            t_e, x_e, _ = locate(self._flow, lambda t, x: gval(t, x), None,
                                 float(all_t[i]), all_x[i], t_b, [0])
            end = i  # the samples up to the event's bracket are kept
        if self.in_air:
            self._tops(all_t[:end + 1], all_x[:end + 1], m[:end + 1], rates)
            # the samples' highest (where the flight is highest at a sample, e.g. at its
            # start when released at rest: no phi_dot = 0 between samples to locate)
            j = int(np.argmax(m[:end + 1, self.col["air"]]))
            top = (float(all_t[j]), float(m[j, self.col["air"]]))
            flight = self.flights[-1]
            if flight["top"] is None or top[1] > flight["top"][1]:
                flight["top"] = top
        dense = self._dense(all_t[:end + 1], all_x[:end + 1], m[:end + 1], rates)
        if hit is None:
            self.x, self.t = X[-1].copy(), t1
        else:
            if self.in_air:
                self.x = self._land(t_e, x_e)
            else:
                self.x = self._lift_off(t_e, x_e)
            self.t = float(t_e)
        # the grid points reached (an event at t_e: those before it, from the samples)
        hi = int(np.searchsorted(grid, self.t + 1e-12 * max(1.0, self.t), side="right"))
        pts = grid[gi:hi].copy()
        xs = np.empty((pts.size, self.x.size))
        for j, tp in enumerate(pts):
            k = int(np.argmin(np.abs(all_t - tp)))
            if abs(all_t[k] - tp) <= 1e-12 * max(1.0, tp) and (hit is None or k <= end):
                xs[j] = all_x[k]
            else:  # between the last sample kept and the event
                xs[j] = self._to(float(all_t[end]), all_x[end], float(tp))
        self.gi = hi
        self.done = self.gi >= grid.size and self.t >= grid[-1] - 1e-12
        for tp, xp in self._pending:
            dense.append((tp, xp))
        self._pending.clear()
        if dense:
            dt = np.array([d[0] for d in dense])
            dx = np.array([d[1] for d in dense])
            order = np.argsort(dt, kind="stable")
            dt, dx = dt[order], dx[order]
            self.peaks.record(self.engine.monitored(dt, dx))
        else:
            dt, dx = np.zeros(0), np.zeros((0, self.x.size))
        return (pts, xs), (dt, dx)

    def _first_crossing(self, ts, xs, g, rates, col) -> tuple[int, float] | None:
        """The first sub-interval (its start's index, the bracket's end) where the event
        function crosses 0 downward: a sign change from > 0 to <= 0, or a dip of its cubic
        Hermite interpolant below 0 that the state at the dip confirms (looked for where
        both ends are within twice the local sample-to-sample change of 0)."""
        pos = g > 0
        down = np.flatnonzero(pos[:-1] & ~pos[1:])
        first = int(down[0]) if down.size else g.size
        step = np.abs(np.diff(g))
        local = np.maximum.reduce([step, np.r_[step[1:], 0.0], np.r_[0.0, step[:-1]]])
        near = np.flatnonzero(pos[:-1] & pos[1:] & (np.minimum(g[:-1], g[1:]) < 2 * local))
        near = near[near < first]
        if near.size:
            d = rates.at(np.unique(np.r_[near, near + 1]))[:, col]
            d_at = dict(zip(np.unique(np.r_[near, near + 1]).tolist(), d, strict=True))
            h = ts[near + 1] - ts[near]
            s_min, v_min = _cubic_minimum(g[near], g[near + 1],
                                          np.array([d_at[i] for i in near]) * h,
                                          np.array([d_at[i + 1] for i in near]) * h)
            for k in np.flatnonzero(v_min < 0):
                i = int(near[k])
                t_s = float(ts[i] + s_min[k] * h[k])
                x_s = self._to(float(ts[i]), xs[i], t_s)
                if self._g(t_s, x_s)[0][0] <= 0:
                    return i, t_s
        if down.size:
            return first, float(ts[first + 1])
        return None

    def _tops(self, ts, xs, m, rates) -> None:
        """The flight's highest point: at a discrete maximum of phi, phi_dot crossing 0
        downward beside it, located by Brent's method on the state integrated from the
        sample before."""
        col = self.col["air"]
        phi = m[:, col]
        n = phi.size
        if n < 2:
            return
        left = np.r_[-np.inf, phi[:-1]]
        right = np.r_[phi[1:], -np.inf]
        peaks = np.flatnonzero((phi >= left) & (phi >= right))
        flight = self.flights[-1]
        for k in peaks:
            idx = [j for j in (k - 1, k, k + 1) if 0 <= j < n]
            v = dict(zip(idx, rates.at(np.array(idx))[:, col], strict=True))
            if v[k] > 0 and k + 1 < n and v[k + 1] <= 0:
                a, b = k, k + 1
            elif v[k] <= 0 and k - 1 >= 0 and v[k - 1] > 0:
                a, b = k - 1, k
            else:
                continue
            t_a, x_a = float(ts[a]), xs[a]

            def phidot(t, t_a=t_a, x_a=x_a):
                return float(self.engine.monitor(np.array([t]),
                                                 self._to(t_a, x_a, t)[None, :])[1][0, col])

            t_top = brentq(phidot, t_a, float(ts[b]), xtol=EVENT_TOL, rtol=1e-15) \
                if v[b] < 0 else float(ts[b])
            x_top = self._to(t_a, x_a, t_top)
            value = float(self.engine.monitored(np.array([t_top]), x_top[None, :])[0, col])
            if flight["top"] is None or value > flight["top"][1]:
                flight["top"] = (t_top, value)
            self._pending.append((t_top, x_top))

    def _dense(self, ts, xs, m, rates) -> list[tuple[float, np.ndarray]]:
        """The sub-samples that raise a running peak and the extrema of the Hermite
        interpolants near one (the state integrated to the located instant)."""
        from .runner import _Hermite

        tracker = self.peaks
        if ts.size < 2:
            return []
        samples, around = tracker.candidates(m)
        out = [(float(ts[i]), xs[i]) for i in samples]
        near = np.array(sorted({j for i in around for j in (i - 1, i, i + 1)
                                if 0 <= j < ts.size}), dtype=int)
        if near.size < 2:
            return out
        ivals, cols, tstar, value = _Hermite.extrema(ts[near], m[near], rates.at(near))
        keep = near[np.minimum(ivals + 1, near.size - 1)] == near[ivals] + 1
        ivals, cols, tstar, value = ivals[keep], cols[keep], tstar[keep], value[keep]
        found = {(int(near[ivals[best]]), float(tstar[best]))
                 for best, _ in tracker.raising(cols, value)}
        for i, t in sorted(found):
            out.append((t, self._to(float(ts[i]), xs[i], t)))
        return out

    # ----------------------------------------------------------------- summary
    def report(self) -> dict:
        """The summary's entries of the floor (see the module docstring)."""
        air = 0.0
        for f in self.flights:
            end = f["t_end"] if f["t_end"] is not None else self.t
            air += max(0.0, end - f["t_start"])
        tops = [f["top"] for f in self.flights if f["top"] is not None]
        best = max(tops, key=lambda v: v[1]) if tops else None
        return {
            "lift_offs": sum(e["kind"] == LIFT_OFF for e in self.events),
            "landings": sum(e["kind"] == LANDING for e in self.events),
            "time_in_air": air,
            "highest_lift": best[1] if best else 0.0,
            "highest_lift_t": best[0] if best else None,
            "landing_speeds": [e["normal_velocity"] for e in self.events
                               if e["kind"] == LANDING],
            "unilateral_events": [dict(e) for e in self.events],
        }


class _Rates:
    """The monitored signals' time derivatives at a chunk's samples, evaluated only where
    asked (the engine's ``monitor``), each sample once."""

    def __init__(self, engine, ts: np.ndarray, xs: np.ndarray):
        self.engine, self.ts, self.xs = engine, ts, xs
        self.rows: dict[int, np.ndarray] = {}

    def at(self, idx) -> np.ndarray:
        idx = np.asarray(idx, dtype=int).ravel()
        new = sorted({int(i) for i in idx} - set(self.rows))
        if new:
            _, md = self.engine.monitor(self.ts[new], self.xs[new])
            self.rows.update(zip(new, md, strict=True))
        return np.array([self.rows[int(i)] for i in idx]).reshape(idx.size, -1)


def _cubic_minimum(y0, y1, d0, d1) -> tuple[np.ndarray, np.ndarray]:
    """(s, value) of the smallest interior value of each cubic Hermite interpolant on
    s in (0, 1) (values y0, y1, slopes d0, d1 per unit s); value inf where it has no
    interior minimum."""
    c2, c3 = 3 * (y1 - y0) - 2 * d0 - d1, 2 * (y0 - y1) + d0 + d1
    a, b, c = 3 * c3, 2 * c2, d0
    best_s = np.full(np.shape(y0), 0.5)
    best_v = np.full(np.shape(y0), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = np.sqrt(np.where(b * b - 4 * a * c >= 0, b * b - 4 * a * c, np.nan))
        quad = np.abs(a) > 1e-14 * (np.abs(b) + np.abs(c) + 1e-300)
        r1 = np.where(quad, (-b + disc) / (2 * a), -c / b)
        r2 = np.where(quad, (-b - disc) / (2 * a), np.nan)
    for r in (r1, r2):
        ok = np.isfinite(r) & (r > 0) & (r < 1)
        v = np.where(ok, y0 + d0 * r + c2 * r * r + c3 * r ** 3, np.inf)
        better = v < best_v
        best_s, best_v = np.where(better, r, best_s), np.where(better, v, best_v)
    return best_s, best_v


__all__ = ["CHUNK_INTERVALS", "LANDING", "LIFT_OFF", "SUBSAMPLES", "UnilateralStepper",
           "ZENO_EVENTS", "ZENO_WINDOW", "initial_mode"]

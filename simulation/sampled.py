"""Sampled-data control: the controllers act at t_k = k T_s, the torques are held between.

``[control] sample_period = T_s`` (absent: the continuous loop of the paper, unchanged)
and ``[control] delay = 0 | 1`` (samples of computation delay) make the diagram a
sampled-data loop (:func:`sampled_blocks`, called by
:func:`posforce.simulation.diagram.build_diagram`):

* the allocation's torque (24), now the signal ``u_ctrl`` (the controllers' torque
  from the current state), passes through a zero-order hold
  (:func:`posforce.blocks.hold.hold`) whose output keeps the allocation's name (``u``, or
  ``u_cmd`` before an actuator block): the torque is latched at every t_k and held
  until t_{k+1} (with ``delay = 1`` the torque computed at t_{k-1});
* the adaptation law (36) is discretized at the samples by forward Euler,
  a_hat_{k+1} = a_hat_k + T_s (-Gamma Y^T s)(t_k), the projection (if any) clipping
  a_hat into its bounds after the step (:func:`posforce.blocks.adaptation.euler_step`);
  a_hat is held between samples.  As T_s -> 0 the sampled loop converges to the
  continuous one at order 1 (``tests/simulation/test_sampled.py`` fits the order).

With ``[sensor] encoder_resolution`` the controllers read the wheels' and joints' angles
quantized (:func:`sampled_blocks`); with ``[sensor] noise_std`` the force sensor's
reading at t_k carries a Gaussian draw (below).

The held values and a_hat are states with zero dynamics that only the engine's
``jump(t, x, theta) -> x+`` changes (:mod:`posforce.simulation.engine`: every block's
:attr:`~posforce.blocks.ports.Law.jump` with its inputs computed from the state before the
instant).  Both registers of the hold start at the torque of the initial state (the loop
at rest at t < 0), so the jump at t_0 = 0 leaves them as they are.

Force-sensor noise (``[sensor] noise_std = sigma > 0``, ``[sensor] seed``; the sensor
loop): the reading the controllers get at t_k is lambda_lag(t_k) + bias + n_k, n_k the
row k of ``sigma * default_rng(seed).standard_normal((number of instants, k))``
(:mod:`posforce.blocks.noise`).  The noise is the sensor's register ``lambda_noise``
(:func:`posforce.blocks.sensor.force_sensor`), a state with zero dynamics: the initial
state holds n_0; the step below sets it to n_{k+1} right after t_k's resets (the value
passed in, a column of a matrix mapped over the chunk's samples, drawn chunk by chunk
from one generator), so that it holds n_{k+1} on (t_k, t_{k+1}].  The exact timing:
the torque latched at t_k (held on [t_k, t_{k+1}) with ``delay = 0``; applied on
[t_{k+1}, t_{k+2}) with ``delay = 1``) and the adaptation's step at t_k are computed
from the reading with n_k, and with that only (each n_k is read at one instant); the
recorded u_f and lambda_meas at t_k (left-continuous) carry n_k, between t_k and
t_{k+1} they carry n_{k+1} (nothing reads them there).  The register is constant
inside every integration interval: the noise puts no discontinuity into CVODES'
intervals, and the right-hand side does not depend on it (only the jumps read the
controllers' outputs).  The same seed gives the same draws, hence a bit-identical run;
noise_std = 0 adds no register, the run is the noiseless one.

Integration (:class:`SampledStepper`): one Function ``step(x_k, t_k, H_k[, w_k]) ->
(x_{k+1}^-, x_k^+)`` applies the jump at t_k (and sets the noise register to w_k =
n_{k+1}) and integrates the plant with CVODES over [t_k, t_k + H_k]
(H_k = T_s, the last one up to the horizon), so every sample instant is hit exactly;
``step.mapaccum(N)`` runs N samples in one C++ call, chunk after chunk (16 samples first,
doubling to 1024: deterministic, a rerun is the same; a Ctrl-C is seen between chunks
and inside one, and what was integrated before the chunk is kept).  CVODES restarts at
every instant; ``method = "auto"`` is Adams with functional iteration (no Jacobian to
set up at every restart), BDF with Newton's iteration where the diagram has a fast
first-order lag (the force sensor, a rate-limited actuator), at the run's tolerances
(the scenario's times ``AUTO_TOLERANCE_FACTOR``, as on the continuous loop).

What is recorded: the output grid is left-continuous, a signal at t_k is its value just
before the instant's resets (at t = 0 the initial state): the held torque on (t_k, t_{k+1}]
is u_ctrl(t_k) (delay 0).  A grid point between two sample instants is integrated from
the state after the last one.  The peaks (the summary's, over the whole transient) are
taken over the grid and dense samples: the states on both sides of every sample instant
(before and after the resets; so the held torque's peak, piecewise constant, is exact),
those that raise a running peak being kept; inside a sample interval, where the signals
are smooth, for the intervals whose ends come within 5 % of a running peak
(``runner.PEAK_MARGIN``), the extremum of the cubic Hermite interpolant of m, dm/dt at
the interval's ends is located and the state there integrated (a sample at the located
instant: a lower bound of the peak within the interpolant's error of the instant, not
refined further).  A sign change of the contact force lambda_h across an instant's
resets is kept as the two one-sided samples at t_k (the negative-contact interval starts
or ends exactly there); one inside an interval is located at the root of the
interpolant of lambda_h and the state there integrated.  ``rhs_evaluations`` counts
the single integrations only (grid points between instants, located extrema and
crossings): CasADi's mapped steps do not report theirs.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import tempfile
import threading
from collections.abc import Callable

import casadi as ca
import numpy as np

from ..blocks.hold import DELAYS, hold
from ..blocks.noise import NOISE_STATE, NoiseStream
from ..blocks.ports import block
from ..errors import IntegrationError
from ..interrupts import sigint_deferred
from .evaluate import CompiledDiagram

#: the name of the controllers' (continuous) torque in a sampled-data diagram
CONTROL_SIGNAL = "u_ctrl"
#: samples the first chunk (one C++ call) integrates, and the most a chunk does (they
#: double from the first)
CHUNK_SAMPLES = (16, 1024)
#: a grid time within this fraction of T_s from a sample instant is that instant
COINCIDE = 1e-9


def _renamed(b, inputs: dict[str, str] | None = None, outputs: dict[str, str] | None = None,
             name: str | None = None):
    """A stateless feedthrough block ``b`` again with signals renamed (``{old: new}``)."""
    def rename(labels, names):
        out = []
        for label in labels:
            base, bracket, rest = label.partition("[")
            out.append(names.get(base, base) + bracket + rest)
        return out

    return block(b.law, name=name or b.name, inputs=rename(b.input_labels, inputs or {}),
                 outputs=rename(b.output_labels, outputs or {}), params=dict(b.params),
                 feedthrough=True)


#: the blocks that read the encoders' q_meas instead of q (the controllers)
ENCODER_READERS = ("position", "force", "allocation")


def sampled_blocks(blocks: list, delay: int, encoder_resolution=None) -> list:
    """The blocks of a sampled-data loop from those of the continuous one: the
    allocation's output renamed :data:`CONTROL_SIGNAL` and a hold (``delay`` samples of
    computation delay) from it to the allocation's former output.  (The adaptation
    block of a sampled-data loop is built as such:
    ``adaptation_law(..., sample_period=T_s)``.)

    With ``encoder_resolution`` ([wheel, joint] rad, ``[sensor] encoder_resolution``) the
    controllers (:data:`ENCODER_READERS`) read the encoders' quantized coordinates
    ``q_meas`` (:func:`posforce.blocks.sensor.encoder`) instead of q, and the position
    controller's errors e, s from them are ``e_meas``, ``s_meas``; a second instance of
    the position law (``position_true``, on the true q) gives the recorded e, s (and V)
    of the true state, its torque and regressor unused.  (On the exact force loop the
    force controller's lam_free, lam_gain, the plant's own contact-force map, stay the
    true state's.)  Only the jumps read the
    controllers' outputs: the quantization's steps are seen at the sample instants and
    put no discontinuity into the integration."""
    if delay not in DELAYS:
        raise ValueError(f"[control] delay = {delay!r}: must be one of {DELAYS}")
    quantized = encoder_resolution is not None
    out = []
    for b in blocks:
        to_meas = {"q": "q_meas"} if quantized and b.name in ENCODER_READERS else {}
        if b.name == "allocation":
            base = b.output_labels[0].split("[")[0]
            n = b.noutputs
            out.append(_renamed(b, to_meas, {base: CONTROL_SIGNAL}))
            out.append(hold(n, delay, inputs=CONTROL_SIGNAL, outputs=base))
        elif b.name == "position" and quantized:
            out.append(_renamed(b, to_meas, {"e": "e_meas", "s": "s_meas"}))
            out.append(_renamed(b, {}, {"u_p": "u_p_true", "Ys": "Ys_true"},
                                name="position_true"))
        elif to_meas:
            out.append(_renamed(b, to_meas))
        else:
            out.append(b)
    if not any(s.name == "hold" for s in out):
        raise ValueError("sampled-data loop: the diagram has no allocation block to hold")
    if quantized:
        from ..blocks.sensor import encoder
        from .scenario import COORDINATES

        out.append(encoder(COORDINATES, encoder_resolution))
    return out


def initial_registers(system, x0: np.ndarray) -> np.ndarray:
    """``x0`` with the hold's registers at the controllers' torque of the initial state."""
    compiled = CompiledDiagram(system)
    y = compiled.outputs(0.0, x0)
    idx = compiled.signal_index()
    x0 = np.asarray(x0, dtype=float).copy()
    u0 = y[idx[CONTROL_SIGNAL]]
    for b in compiled.blocks:
        if b["name"] == "hold":
            n = u0.size
            for j in range(b["x"].start, b["x"].stop, n):
                x0[j:j + n] = u0
    return x0


def sample_instants(sample_period: float, horizon: float) -> np.ndarray:
    """t_k = k T_s up to the horizon (the last one at the horizon if it is not one)."""
    n = int(np.floor(horizon / sample_period * (1 + 1e-12)))
    t = np.arange(n + 1) * sample_period
    if horizon - t[-1] > COINCIDE * sample_period:
        t = np.append(t, horizon)
    else:
        t[-1] = horizon
    return t


class SampledStepper:
    """The sampled-data loop integrated chunk by chunk (see the module docstring), with
    the interface of the runner's CVODES stepper: ``advance(t_stop)`` returns the new grid
    points (times, states) and the dense samples of the peaks (times, states)."""

    def __init__(self, engine, scenario, x0: np.ndarray, grid: np.ndarray, method: str,
                 auto: bool):
        from .runner import CVODES, _PeakTracker

        # "auto": Adams' functional iteration (CVODES restarts at every sample instant,
        # where BDF's Newton iteration would set up its Jacobian again; within one sample
        # interval the step is bounded by T_s), BDF where a fast lag makes the loop stiff
        self.name, self.rtol, self.atol = _cvodes_settings(
            engine, scenario, method, auto,
            f"[control] sample_period = {scenario.sample_period!r}",
            lambda: "cvodes-bdf" if _has_lag(engine) else "cvodes-adams")
        method = self.name
        self.engine = engine
        self.grid = grid
        self.T_s = float(scenario.sample_period)
        self.instants = sample_instants(self.T_s, float(scenario.horizon))
        self.x = np.asarray(x0, dtype=float).copy()
        self.k = 0  # the next sample instant to apply
        self.gi = 1  # the next grid point to produce
        self.t = 0.0
        self.done = self.instants.size <= 1
        self.samples = CHUNK_SAMPLES[0]
        #: right-hand-side evaluations of the single integrations (grid points between
        #: instants, located extrema and crossings); the mapped per-sample steps' own are
        #: not available from CasADi's map
        self.nfev = 0
        self._maps: dict[int, ca.Function] = {}
        self.integrator = _interval_integrator(engine, CVODES[method], self.rtol, self.atol)
        X = ca.MX.sym("x", engine.nx)
        tk, H = ca.MX.sym("t_k"), ca.MX.sym("H")
        theta = ca.MX.sym("theta", engine.layout.size)
        xj = engine.fn["jump"](tk, X, theta)
        args, names = [X, tk, H, theta], ["x", "t_k", "H", "theta"]
        # the force sensor's noise register: n_{k+1} set right after the resets at t_k
        self.noise_rows = noise_register(engine)
        sigma = float(getattr(scenario, "sensor_noise_std", 0.0))
        self.noise: NoiseStream | None = None
        if sigma > 0 and self.noise_rows is None:
            raise IntegrationError(f"[sensor] noise_std = {sigma!r}: the engine's diagram "
                                   "has no noise register (built without noise)")
        if self.noise_rows is not None:
            a, b = self.noise_rows.start, self.noise_rows.stop
            self._noise_args = (sigma, int(getattr(scenario, "sensor_seed", 0)), b - a)
            self.noise = NoiseStream(*self._noise_args)
            self.noise.draw(1)  # n_0: in the initial state (build_diagram)
            W = ca.MX.sym("w", b - a)
            xj = ca.vertcat(xj[:a], W, xj[b:])
            args, names = [*args, W], [*names, "w"]
        xe = self.integrator(x0=xj, p=ca.vertcat(theta, tk, H))["xf"]
        self.step = ca.Function("sampled_step", args, [xe, xj], names, ["x_end", "x_jump"])
        # the sample period in theta is the scenario's (a sweep may change the scenario
        # of an engine built before)
        self.theta = np.asarray(engine.theta, dtype=float).copy()
        if "sample_period" in engine.layout.slices:
            self.theta[engine.layout.slices["sample_period"]] = self.T_s
        self.peaks = _PeakTracker(engine)
        self.peaks.record(engine.monitored(np.zeros(1), self.x[None, :]))

    def reached(self) -> float:
        return self.t

    def load(self) -> None:
        """Nothing to load: the library is loaded when the engine is built."""

    def _mapped(self, n: int) -> ca.Function:
        if n not in self._maps:
            self._maps[n] = self.step.mapaccum("sampled_steps", n)
        return self._maps[n]

    def _failure(self, exc: RuntimeError, t0: float, t1: float) -> BaseException:
        from .runner import _cvodes_failure

        err = _cvodes_failure(exc, t0, self.name)
        if isinstance(err, KeyboardInterrupt):
            return err
        return type(err)(f"{err} (in the sample intervals from t = {t0:.6g} s to "
                         f"{t1:.6g} s)")

    def _run(self, k0: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The states after the resets at t_k0..t_{k0+n-1} and before those at
        t_{k0+1}..t_{k0+n}, (n, nx) each."""
        t = self.instants
        tk = t[k0:k0 + n]
        H = t[k0 + 1:k0 + n + 1] - tk
        args = [self.x, tk[None, :], H[None, :], self.theta]
        if self.noise is not None:
            args.append(self._noise(k0, n).T)
        xe, xj = _quiet_call(lambda: self._mapped(n)(*args), lambda exc: self._failure(
            exc, float(tk[0]), float(tk[-1] + H[-1])))
        return np.asarray(xj).T, np.asarray(xe).T

    def _noise(self, k0: int, n: int) -> np.ndarray:
        """n_{k0+1} .. n_{k0+n}, (n, k): the noise registers' values after the resets at
        t_k0 .. t_{k0+n-1} (the stream drawn again up to k0 if it is elsewhere: a chunk
        run twice gets the same draws)."""
        if self.noise.drawn != k0 + 1:
            self.noise = NoiseStream(*self._noise_args)
            self.noise.draw(k0 + 1)
        return self.noise.draw(n)

    def _to(self, t_a: float, x_a: np.ndarray, t: float) -> np.ndarray:
        """The state at ``t`` in a sample interval from the state ``x_a`` after the resets
        at its start ``t_a`` (the continuous loop, integrated by the interval's CVODES)."""
        if t <= t_a:
            return np.asarray(x_a, dtype=float).copy()
        out = _quiet_call(self.integrator, lambda exc: self._failure(exc, t_a, t),
                          x0=x_a, p=np.concatenate([self.theta, [t_a, t - t_a]]))
        self.nfev += int(self.integrator.stats().get("nfevals", 0))
        return np.asarray(out["xf"]).ravel()

    def advance(self, t_stop: float):
        from .runner import MAX_STATE

        t = self.instants
        k0 = self.k
        # whole sample intervals up to t_stop (at least one); the chunks grow to
        # CHUNK_SAMPLES[1] by a rule of their own (not by wall time: a rerun is the same)
        k_stop = int(np.searchsorted(t, t_stop - COINCIDE * self.T_s, side="left"))
        n = max(1, min(self.samples, k_stop - k0, t.size - 1 - k0))
        self.samples = min(2 * self.samples, CHUNK_SAMPLES[1])
        xj, xe = self._run(k0, n)
        bad = ~np.isfinite(xe).all(axis=1) | (np.abs(xe) > MAX_STATE).any(axis=1)
        if np.any(bad):
            first = int(np.argmax(bad))
            raise IntegrationError(f"the state diverged at t = {t[k0 + first + 1]:.4g} s "
                                   f"(|x| > {MAX_STATE:g})")
        t_a, t_b = t[k0:k0 + n], t[k0 + 1:k0 + n + 1]
        grid_t, grid_x = self._grid(t_a, t_b, xj, xe)
        dense_t, dense_x, dense_o = self._dense(t_a, t_b, xj, xe, grid_t, grid_x)
        self.x = xe[-1].copy()
        self.k = k0 + n
        self.t = float(t[self.k])
        self.done = self.k >= t.size - 1
        order = np.lexsort((dense_o, dense_t))
        return (grid_t, grid_x), (dense_t[order], dense_x[order])

    def _grid(self, t_a, t_b, xj, xe) -> tuple[np.ndarray, np.ndarray]:
        """The output grid's points in (t_a[0], t_b[-1]]: the state before the resets at a
        sample instant, else integrated from the state after the last one."""
        grid = self.grid
        hi = int(np.searchsorted(grid, t_b[-1] + COINCIDE * self.T_s, side="right"))
        pts = grid[self.gi:hi].copy()
        self.gi = hi
        if pts.size == 0:
            return pts, np.zeros((0, self.x.size))
        out = np.empty((pts.size, self.x.size))
        # the interval (t_a[i], t_b[i]] of every point
        i = np.clip(np.searchsorted(t_b, pts - COINCIDE * self.T_s, side="left"), 0,
                    t_b.size - 1)
        at_end = np.abs(pts - t_b[i]) <= COINCIDE * self.T_s
        out[at_end] = xe[i[at_end]]
        pts[at_end] = t_b[i[at_end]]
        for j in np.flatnonzero(~at_end):
            out[j] = self._to(float(t_a[i[j]]), xj[i[j]], float(pts[j]))
        return pts, out

    def _dense(self, t_a, t_b, xj, xe, grid_t, grid_x):
        """The peaks' dense samples of a chunk (see the module docstring): times, states
        and an order key (0 before an instant's resets, 1 after, 0.5 inside an interval)."""
        from .runner import _Hermite

        eng, tracker = self.engine, self.peaks
        n = t_a.size
        # the one-sided samples in time order: t_k after the resets, t_{k+1} before them
        seq_t = np.empty(2 * n)
        seq_t[0::2], seq_t[1::2] = t_a, t_b
        seq_x = np.empty((2 * n, self.x.size))
        seq_x[0::2], seq_x[1::2] = xj, xe
        seq_o = np.tile([1.0, 0.0], n)
        if grid_t.size:
            tracker.record(eng.monitored(grid_t, grid_x))
        m = eng.monitored(seq_t, seq_x)
        samples, around = tracker.candidates(m)
        keep = set(samples)
        found: list[tuple[int, float]] = []  # (interval, instant) to integrate to
        sl = tracker.slices["lambda_h"]
        lam_col = sl.start if sl.stop > sl.start else None
        crossing = []
        if lam_col is not None:
            lam = m[:, lam_col]
            neg = np.isfinite(lam) & (lam < 0)
            # across an instant's resets: both sides (the interval starts or ends there)
            for c in np.flatnonzero(neg[:-1] != neg[1:]):
                if c % 2 == 1:
                    keep.update((int(c), int(c) + 1))
            crossing = np.flatnonzero(neg[0::2] != neg[1::2]).tolist()
        # inside the intervals: the extrema near a running peak and the contact force's
        # crossings, from the cubic Hermite interpolants of m, dm/dt at the interval's ends
        intervals = sorted({j // 2 for j in around} | set(crossing))
        if intervals:
            ends = np.array([e for i in intervals for e in (2 * i, 2 * i + 1)])
            nm, nmd = eng.monitor(seq_t[ends], seq_x[ends])
            ivals, cols, tstar, value = _Hermite.extrema(seq_t[ends], nm, nmd)
            inside = ivals % 2 == 0  # (after t_k, before t_{k+1}); not across an instant
            ivals, cols, tstar, value = (v[inside] for v in (ivals, cols, tstar, value))
            for best, _ in tracker.raising(cols, value):
                found.append((intervals[ivals[best] // 2], float(tstar[best])))
            if lam_col is not None:
                for i in crossing:
                    r = intervals.index(i)
                    a, b = 2 * r, 2 * r + 1
                    h = t_b[i] - t_a[i]
                    y0, y1 = nm[a, lam_col], nm[b, lam_col]
                    d0, d1 = nmd[a, lam_col] * h, nmd[b, lam_col] * h
                    roots = np.roots([2 * (y0 - y1) + d0 + d1, 3 * (y1 - y0) - 2 * d0 - d1,
                                      d0, y0])
                    roots = np.sort(roots[np.abs(roots.imag) <= 1e-9].real)
                    roots = roots[(roots > 0) & (roots < 1)]
                    if roots.size == 0:
                        roots = np.array([y0 / (y0 - y1)])  # linear
                    keep.update((2 * i, 2 * i + 1))
                    found.extend((i, float(t_a[i] + v * h)) for v in roots)
        out_t, out_x = [], []
        for i, ts in sorted(set(found)):
            out_t.append(ts)
            out_x.append(self._to(float(t_a[i]), xj[i], ts))
        idx = sorted(keep)
        dt = np.concatenate([seq_t[idx], np.asarray(out_t, dtype=float)])
        dx = np.concatenate([seq_x[idx], np.asarray(out_x, dtype=float).reshape(-1,
                                                                                self.x.size)])
        do = np.concatenate([seq_o[idx], np.full(len(out_t), 0.5)])
        if dt.size:
            tracker.record(eng.monitored(dt, dx))
        return dt, dx, do


class _Call:
    """What :func:`_quiet_failure` learnt of a call: whether it failed, whether a Ctrl-C
    arrived during it."""

    def __init__(self) -> None:
        self.failed = False
        self.interrupted = False

    def failure(self) -> None:
        self.failed = True


@contextlib.contextmanager
def _quiet_failure():
    """A CasADi call that may fail, on the main thread: CasADi prints the inputs of every
    nested Function whose evaluation fails (the interval's integrator, the step, the
    mapped steps) on the process' stderr before it raises; that text is caught here and
    dropped when the call failed (``call.failure()``: the run's failure is one line),
    else passed on as it was.  A Ctrl-C inside the call makes CVODES fail (its
    right-hand side's evaluation is interrupted) with a message that does not say so:
    ``call.interrupted`` does.  The descriptor and the handler are swapped and restored
    with Ctrl-C held back (a Ctrl-C never leaves stderr redirected).  Other threads (a
    sweep's workers) share the descriptor and are left alone."""
    call = _Call()
    if threading.current_thread() is not threading.main_thread():
        yield call
        return
    saved = buf = handler = None

    def noted(signum, frame):
        call.interrupted = True
        raise KeyboardInterrupt

    try:
        with sigint_deferred():
            sys.stderr.flush()
            buf = tempfile.TemporaryFile()
            saved = os.dup(2)
            os.dup2(buf.fileno(), 2)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            handler = signal.signal(signal.SIGINT, noted)
        yield call
    finally:
        if handler is not None:
            signal.signal(signal.SIGINT, handler)
        text = b""
        with sigint_deferred():
            if saved is not None:
                os.dup2(saved, 2)
                os.close(saved)
            if buf is not None:
                if not call.failed:
                    buf.seek(0)
                    text = buf.read()
                buf.close()
        if text:
            os.write(2, text)


def _quiet_call(fn: Callable, failure: Callable[[RuntimeError], Exception], *args,
                **kwargs):
    """``fn(*args, **kwargs)`` inside :func:`_quiet_failure`.

    Parameters
    ----------
    fn
        A CasADi Function (CVODES inside it), or a callable that builds and calls one.
    failure
        The run's error of a failed call, from CasADi's exception.
    *args, **kwargs
        The call's arguments.

    Returns
    -------
    object
        ``fn``'s result.

    Raises
    ------
    KeyboardInterrupt
        for a Ctrl-C inside the call (CVODES' failure then does not say so).
    Exception
        ``failure(exc)`` for any other failure, CasADi's text dropped.
    """
    with _quiet_failure() as call:
        try:
            return fn(*args, **kwargs)
        except RuntimeError as exc:
            call.failure()
            if call.interrupted:
                raise KeyboardInterrupt from None
            raise failure(exc) from None


#: the states of the blocks that are fast first-order lags (the force sensor's, a
#: rate-limited actuator's): with one, ``method = "auto"`` integrates by BDF
LAG_STATES = ("lambda_meas_state", "u_state")


def noise_register(engine) -> slice | None:
    """The rows of the force sensor's noise register (``lambda_noise``) in the
    engine's state, or None without one."""
    for b in engine.compiled.blocks:
        labels = [label.split("[")[0] for label in b["sys"].state_labels]
        rows = [i for i, name in enumerate(labels) if name == NOISE_STATE]
        if rows:
            return slice(b["x"].start + rows[0], b["x"].start + rows[-1] + 1)
    return None


def _cvodes_settings(engine, scenario, method: str, auto: bool, what: str,
                     auto_method: Callable[[], str]) -> tuple[str, float, float]:
    """The CVODES method and tolerances of a stepper built on the compiled engine (the
    sampled-data loop's, the unilateral floor's).

    Parameters
    ----------
    engine
        The compiled engine (:class:`posforce.simulation.engine.Engine`), None on the
        python engine.
    scenario
        The scenario (its ``rtol`` and ``atol``).
    method
        The runner's method name.
    auto
        ``method = "auto"``: the method is ``auto_method()``'s and the tolerances are
        the scenario's times the runner's ``AUTO_TOLERANCE_FACTOR``.
    what
        The scenario key that needs CVODES, for the error's line.
    auto_method
        The CVODES method of ``method = "auto"`` (called with a compiled engine only).

    Returns
    -------
    tuple
        (the CVODES method name, rtol, atol).

    Raises
    ------
    IntegrationError
        on the python engine or a method that is not CVODES.
    """
    from .runner import AUTO_TOLERANCE_FACTOR, CVODES

    if engine is None or method not in CVODES:
        raise IntegrationError(
            f"{what} needs the compiled engine and CVODES ([simulation] method = \"auto\" "
            f"or cvodes-*), not {method} on the "
            f"{'compiled' if engine is not None else 'python'} engine")
    scale = AUTO_TOLERANCE_FACTOR if auto else 1.0
    return (auto_method() if auto else method, float(scenario.rtol) * scale,
            float(scenario.atol) * scale)


def _has_lag(engine) -> bool:
    """Whether the diagram has a block with a fast lag's states (:data:`LAG_STATES`)."""
    return any(label.split("[")[0] in LAG_STATES
               for b in engine.compiled.blocks for label in b["sys"].state_labels)


def _interval_integrator(engine, method: str, rtol: float, atol: float) -> ca.Function:
    """CVODES over one sample interval [t_k, t_k + H] in the normalized time
    tau = (t - t_k) / H, ``p = (theta, t_k, H)``, the output at tau = 1: the engine's
    integrator (:meth:`posforce.simulation.engine.Engine.integrator`) but with Adams'
    functional iteration (no Jacobian) for ``method = "adams"``."""
    from .runner import MAX_STEPS_PER_CHUNK

    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": MAX_STEPS_PER_CHUNK,
            "linear_multistep_method": method, "show_eval_warnings": False,
            "disable_internal_warnings": True}
    if method == "adams":
        opts["nonlinear_solver_iteration"] = "functional"
    T, X = ca.MX.sym("tau"), ca.MX.sym("x", engine.nx)
    P = ca.MX.sym("p", engine.layout.size + 2)
    n = engine.layout.size
    theta, t0, H = P[:n], P[n], P[n + 1]
    ode = H * engine.fn["rhs"](t0 + H * T, X, theta)
    return ca.integrator("cvodes_sample", "cvodes", {"t": T, "x": X, "p": P, "ode": ode},
                         0.0, [1.0], opts)


__all__ = ["CHUNK_SAMPLES", "CONTROL_SIGNAL", "ENCODER_READERS", "SampledStepper",
           "initial_registers", "noise_register", "sample_instants", "sampled_blocks"]

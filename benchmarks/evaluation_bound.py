"""Benchmark: the least time in which the compiled engine could integrate the adaptive scenario.

The compiled engine's integration time is (right-hand-side evaluations) x (cost of
one).  This measures both factors for the paper's 20 s adaptive scenario at its
tolerances, and the python engine beside them in the same run:

1. *Evaluations.*  The fewest any of scipy's methods (RK45, DOP853, BDF, LSODA) needs,
   per phase: the start-up transient [0, t_s] and the rest [t_s, 20] (started from
   the state at t_s of a DOP853 run at rtol 1e-10), for several t_s.  Every call of
   the right-hand side is counted, a finite-difference Jacobian's too.  The sum of the
   two phases' best, at the best t_s, is what a method switching at t_s (and at no
   cost) would need: a lower bound for every method tried, one or two.
2. *Cost of one evaluation.*  The compiled right-hand side (the engine's
   ``rhs_into``) in a numba loop over the very states and times at which scipy's RK45
   evaluates it over the 20 s; and, at the same states, the generated model
   functions alone that the blocks' kernels call once per evaluation (plant,
   position, force, zeta, allocation, the reference's two tangent calls): the part
   of the right-hand side that is the model's closed-form matrices.
3. *The python engine* (engine = "python", method auto: LSODA): its integration wall
   time, best of ``--repeat``.

Printed: the table of evaluations, the two costs, their product (the lower bound of the
compiled integration, with no integrator overhead at all) and its ratio to the python
engine, against issue 8's target of 0.03, and what one evaluation would have to cost to
meet that target with the fewest evaluations.

    python benchmarks/evaluation_bound.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from posforce.simulation.diagram import build_diagram
from posforce.simulation.engine import compiled_engine
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario

METHODS = ("RK45", "DOP853", "BDF", "LSODA")
SPLITS = (0.05, 0.1, 0.2, 0.5, 1.0)
RATIO_TARGET = 0.03


class Counted:
    """The engine's right-hand side called from Python, every call counted (and, when
    ``keep``, its arguments kept)."""

    def __init__(self, eng):
        self.eng = eng
        self.calls = 0
        self.keep = False
        self.points: list[tuple[float, np.ndarray]] = []

    def __call__(self, t, x):
        self.calls += 1
        if self.keep:
            self.points.append((float(t), np.array(x, dtype=np.float64)))
        return self.eng.rhs(t, x)


def evaluations(f: Counted, t0: float, t1: float, x0: np.ndarray, method: str, sc) -> int:
    f.calls = 0
    sol = solve_ivp(f, (t0, t1), x0, method=method, rtol=sc.rtol, atol=sc.atol)
    if sol.status != 0:
        return 10**9
    return f.calls


@njit  # not cached: the functions it is handed are arguments, cached by name
def _rhs_loop(rhs_into, ts, xs, PP, W, dx):
    for k in range(ts.shape[0]):
        rhs_into(ts[k], xs[k], PP, W, dx)


@njit  # not cached: the functions it is handed are arguments, cached by name
def _model_loop(plant_into, position_into, force_into, zeta_into, allocation_into,
                tangent_into, xs, p):
    q_out = (np.zeros((7, 4)), np.zeros((4, 4)), np.zeros(4), np.zeros((4, 4)), np.zeros(1),
             np.zeros((1, 4)), np.zeros(1))
    known, Y, LtB1 = np.zeros(3), np.zeros((3, 1)), np.zeros((3, 4))
    M1, Jw, BJ, w = np.zeros((4, 4)), np.zeros((1, 4)), np.zeros((4, 1)), np.zeros(4)
    phi, dphi, L, Ld = np.zeros(1), np.zeros((1, 1)), np.zeros((4, 3)), np.zeros((4, 3))
    zr = np.ones(3)
    acc = 0.0
    for k in range(xs.shape[0]):
        q = xs[k, 0:7]
        dw = xs[k, 7:11]
        plant_into(q, dw, p, *q_out)
        tangent_into(q, dw, p, phi, dphi, L, Ld)
        tangent_into(q, dw, p, phi, dphi, L, Ld)
        zeta_into(q, p, w)
        position_into(q, dw, zr, zr, p, known, Y, LtB1)
        force_into(q, p, M1, Jw, BJ, w)
        allocation_into(q, p, BJ)
        acc += q_out[1][0, 0] + known[0] + M1[0, 0] + BJ[0, 0] + L[0, 0]
    return acc


def best_of(repeat: int, func) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="timings repeated, best kept")
    args = ap.parse_args()
    sc = paper_scenario()
    d = build_diagram(sc, "adaptive")
    eng = compiled_engine(d)
    T = float(sc.horizon)
    theta0, work0 = eng.theta.copy(), eng.work.copy()
    f = Counted(eng)

    # 1. evaluations per phase
    ref = solve_ivp(f, (0.0, T), d.x0, method="DOP853", rtol=1e-10, atol=1e-12,
                    dense_output=True)
    whole = {m: evaluations(f, 0.0, T, d.x0, m, sc) for m in METHODS}
    print(f"20 s adaptive scenario, rtol {sc.rtol:g}, atol {sc.atol:g}: right-hand-side "
          "evaluations (scipy's solvers on the compiled rhs, every call counted)")
    print("  whole run: " + ", ".join(f"{m} {n}" for m, n in whole.items()))
    print(f"  {'t_s':>5}  {'[0, t_s]: best':>22}  {'[t_s, 20]: best':>22}  {'sum':>6}")
    fewest = (min(whole.values()), None, min(whole, key=whole.get), None)
    for ts in SPLITS:
        head = {m: evaluations(f, 0.0, ts, d.x0, m, sc) for m in METHODS}
        x_s = ref.sol(ts)
        tail = {m: evaluations(f, ts, T, x_s, m, sc) for m in METHODS}
        h, t = min(head, key=head.get), min(tail, key=tail.get)
        total = head[h] + tail[t]
        print(f"  {ts:5.2f}  {head[h]:>12} ({h:>7})  {tail[t]:>12} ({t:>7})  {total:>6}")
        if total < fewest[0]:
            fewest = (total, ts, h, t)
    n_min, ts_min, h_min, t_min = fewest
    how = (f"{h_min} to t_s = {ts_min:g} s, then {t_min}" if ts_min is not None
           else f"{h_min} throughout")
    print(f"  fewest: {n_min} ({how})")

    # 2. the cost of one evaluation, at RK45's own evaluation points
    eng.theta, eng.work = theta0.copy(), work0.copy()
    f.keep, f.points = True, []
    solve_ivp(f, (0.0, T), d.x0, method="RK45", rtol=sc.rtol, atol=sc.atol)
    f.keep = False
    ts_pts = np.array([p[0] for p in f.points])
    xs_pts = np.ascontiguousarray(np.array([p[1] for p in f.points]))
    m = eng.module
    PP, W, dx = m.unpack(theta0.copy()), work0.copy(), np.zeros(d.x0.size)
    _rhs_loop(m.rhs_into, ts_pts[:2], xs_pts[:2], PP, W, dx)
    rhs_s = best_of(args.repeat, lambda: _rhs_loop(m.rhs_into, ts_pts, xs_pts, PP, W, dx))
    jit, p = d.model.jit, np.ascontiguousarray(d.model.p, dtype=np.float64)
    fns = (jit.plant_into, jit.position_into, jit.force_into, jit.zeta_into,
           jit.allocation_into, jit.tangent_into)
    _model_loop(*fns, xs_pts[:2], p)
    model_s = best_of(args.repeat, lambda: _model_loop(*fns, xs_pts, p))
    n_pts = ts_pts.size
    rhs_us, model_us = rhs_s / n_pts * 1e6, model_s / n_pts * 1e6
    print(f"one evaluation of the compiled rhs, at the {n_pts} points where RK45 evaluates "
          f"it: {rhs_us:.2f} us; of it the generated model functions alone {model_us:.2f} us "
          f"({model_us / rhs_us:.0%}), the blocks' own work {rhs_us - model_us:.2f} us")

    # 3. the python engine, and the bound
    simulate(replace(sc, horizon=0.01, segments=1), "adaptive", engine="python",
             progress=False)
    runs = [simulate(sc, "adaptive", engine="python", progress=False).extra
            for _ in range(args.repeat)]
    a_s = min(r["integration_wall_s"] for r in runs)
    bound = n_min * rhs_us * 1e-6
    print(f"python engine (a), LSODA: {runs[0]['rhs_evaluations']} evaluations, integration "
          f"{a_s:.4f} s (best of {args.repeat})")
    print(f"lower bound of the compiled integration: {n_min} x {rhs_us:.2f} us = "
          f"{bound:.4f} s (no integrator overhead, the switch free); ratio to (a) "
          f"{bound / a_s:.3f}")
    need = RATIO_TARGET * a_s / n_min * 1e6
    verdict = ("not excluded by this bound" if bound / a_s <= RATIO_TARGET
               else "excluded by this bound")
    print(f"issue 8's ratio <= {RATIO_TARGET:g}: {verdict} with today's right-hand side; "
          f"it needs {RATIO_TARGET * a_s:.4f} s, i.e. at most {need:.2f} us an evaluation "
          f"all-in with the fewest evaluations (the model functions alone take "
          f"{model_us:.2f} us)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

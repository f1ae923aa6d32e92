"""The compiled BDF (posforce.simulation.engine_bdf): scipy's BDF, step for step.

On the compiled right-hand side of the paper's nonadaptive loop, over 1.5 s, the
compiled BDF takes scipy's steps: the same number of steps, evaluations, Jacobians
and LU decompositions, the same orders, the accepted times and states, the grid and
the midpoints from the same dense output.  Not to the last bit: the hand-written LU
and the sums in their natural order differ from LAPACK and BLAS by roundoff, which
the finite-difference Jacobian (columns of f(y + h e_j) - f(y) with h ~ 1e-8 |y|)
magnifies when it is evaluated again at a predictor that differs by roundoff: the
states agree to < 10 % of the tolerance (atol + rtol |y|), the times to ~1e-9
relative.  Over the whole 20 s the drift grows (2e-7 in the times, a few tolerances
in the states by t = 5.5 s) until, at t ~ 5.6 s, one step-size decision goes the
other way and the step sequences part (596 steps in scipy, 581 here; both runs are
equally valid, and as far from LSODA's final state).  The same
comparison fails for a wrong NDF coefficient and for a wrong Jacobian; the failure
statuses reach the runner as RK45's do.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import BDF

from posforce.simulation import engine_bdf, runner
from posforce.simulation.diagram import build_diagram
from posforce.simulation.engine import compiled_engine
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario

HORIZON = 1.5


@pytest.fixture(scope="module")
def loop():
    """The nonadaptive diagram, its compiled engine and the blocks' parameters as built
    (the reference block's warm start lives in theta: every run starts from a copy)."""
    s = paper_scenario()
    d = build_diagram(s, "nonadaptive")
    eng = compiled_engine(d)
    return s, d, eng, eng.theta.copy(), eng.work.copy()


def _scipy(loop, horizon=HORIZON):
    """scipy's BDF on the compiled right-hand side: per step (t, y, order), the grid and
    the midpoints from its dense output, and the counts (nfev: every evaluation)."""
    s, d, eng, theta, work = loop
    eng.theta, eng.work, eng.nfev = theta.copy(), work.copy(), 0
    grid = np.linspace(0.0, horizon, 31)
    solver = BDF(eng.rhs, 0.0, d.x0, horizon, rtol=s.rtol, atol=s.atol)
    ts, ys, orders, mids, out = [], [], [], [], [d.x0.copy()]
    gi = 1
    while solver.status == "running":
        t_old = solver.t
        solver.step()
        dense = solver.dense_output()
        ts.append(solver.t)
        ys.append(solver.y.copy())
        orders.append(solver.order)
        mids.append(dense(0.5 * (t_old + solver.t)))
        while gi < grid.size and grid[gi] <= solver.t:
            out.append(dense(grid[gi]))
            gi += 1
    return {"t": np.array(ts), "y": np.array(ys), "mid": np.array(mids), "grid": np.array(out),
            "order": orders[-1], "steps": len(ts), "nfev": eng.nfev, "njev": solver.njev,
            "nlu": solver.nlu}


def _ours(loop, advance, horizon=HORIZON):
    """The same with ``advance`` (the engine's compiled advance_bdf, or the templates run
    as Python): one call, a peak buffer for every step."""
    s, d, eng, theta, work = loop
    th, w = theta.copy(), work.copy()
    n = d.x0.size
    y = d.x0.copy()
    f = np.zeros(n)  # bdf_advance evaluates f(t0, y0) itself (h_abs = 0)
    state = np.zeros(engine_bdf.BDF_STATE_SIZE)
    state[2:7] = (0.0, 1.0, 0.0, 0.0, 1.0)
    K = np.zeros((engine_bdf.BDF_K_ROWS, n))
    M = np.zeros((engine_bdf.BDF_M_ROWS, n, n))
    grid = np.linspace(0.0, horizon, 31)
    out = np.zeros((grid.size, n))
    out[0] = d.x0
    peak_t, peak_y = np.zeros(20_000), np.zeros((20_000, n))
    status = advance(state, y, f, K, M, horizon, horizon, 10**9, s.rtol, s.atol, 1e5, 2e6, th,
                     w, grid, out, peak_t, peak_y)
    assert status == engine_bdf.DONE
    npk = int(state[4])
    return {"t": peak_t[1:npk:2], "y": peak_y[1:npk:2], "mid": peak_y[0:npk:2], "grid": out,
            "order": int(state[6]), "steps": int(state[11]), "nfev": int(state[2]),
            "njev": int(state[8]), "nlu": int(state[9])}


def _mismatches(ours, theirs, rtol, atol) -> list[str]:
    """What differs: the counts exactly, the times beyond 1e-7 relative, the states,
    midpoints and grid points beyond half the tolerance atol + rtol |y| (measured here:
    1.5e-9; 0.05, 0.08 and 5e-7 of the tolerance, the most in the velocity of the
    constrained coordinate, whose values are ~1e-11; a wrong NDF coefficient of order 3
    is off by 1e-2 and 1e5)."""
    bad = [k for k in ("steps", "nfev", "njev", "nlu", "order") if ours[k] != theirs[k]]
    if "steps" in bad:
        return bad
    if np.max(np.abs(ours["t"] - theirs["t"]) / theirs["t"]) > 1e-7:
        bad.append("t")
    for key in ("y", "mid", "grid"):
        tol = atol + rtol * np.abs(theirs[key])
        if np.max(np.abs(ours[key] - theirs[key]) / tol) > 0.5:
            bad.append(key)
    return bad


@pytest.fixture
def as_python(loop, monkeypatch):
    """bdf_advance run as plain Python on the compiled right-hand side."""
    s, d, eng, theta, work = loop

    def rhs_into(t, x, P, W, out):  # P is theta here: the engine's rhs unpacks it
        out[:] = eng.module.rhs(t, x, P, W)

    monkeypatch.setattr(engine_bdf, "rhs_into", rhs_into)
    return engine_bdf.bdf_advance


def test_the_compiled_bdf_steps_as_scipys_bdf_on_the_compiled_right_hand_side(loop):
    s, d, eng, _, _ = loop
    theirs = _scipy(loop)
    ours = _ours(loop, eng.module.advance_bdf)
    assert theirs["steps"] > 150 and theirs["njev"] >= 3 and theirs["order"] == 5
    assert _mismatches(ours, theirs, s.rtol, s.atol) == []
    # scipy's own nfev leaves out the Jacobians' evaluations (n + 1 each, or more)
    assert ours["nfev"] >= theirs["njev"] * (d.x0.size + 1)


def test_the_ndf_coefficients_are_scipys():
    gamma, alpha, error_const = engine_bdf.coefficients(engine_bdf.KAPPA)
    np.testing.assert_array_equal(alpha, engine_bdf.BDF_ALPHA)
    np.testing.assert_array_equal(error_const, engine_bdf.BDF_ERROR_CONST)
    np.testing.assert_array_equal(gamma, engine_bdf.BDF_GAMMA)


def test_a_wrong_ndf_coefficient_is_caught_step_for_step(loop, as_python, monkeypatch):
    s = loop[0]
    theirs = _scipy(loop, 0.3)
    assert _mismatches(_ours(loop, as_python, 0.3), theirs, s.rtol, s.atol) == []
    kappa = engine_bdf.KAPPA.copy()
    kappa[3] = -0.0800  # scipy: -0.0823
    _, alpha, error_const = engine_bdf.coefficients(kappa)
    monkeypatch.setattr(engine_bdf, "BDF_ALPHA", alpha)
    monkeypatch.setattr(engine_bdf, "BDF_ERROR_CONST", error_const)
    assert _mismatches(_ours(loop, as_python, 0.3), theirs, s.rtol, s.atol) != []


def test_a_wrong_jacobian_is_caught_step_for_step(loop, as_python, monkeypatch):
    """Newton with a Jacobian 20 % off still converges, to other iterates, in other
    numbers of iterations."""
    s = loop[0]
    theirs = _scipy(loop, 0.3)
    real = engine_bdf.bdf_jacobian

    def off(t, y, threshold, K, J, P, W):
        nev = real(t, y, threshold, K, J, P, W)
        J *= 1.2
        return nev

    monkeypatch.setattr(engine_bdf, "bdf_jacobian", off)
    assert _mismatches(_ours(loop, as_python, 0.3), theirs, s.rtol, s.atol) != []


def test_a_wrong_error_estimate_is_caught_step_for_step(loop, as_python, monkeypatch):
    s = loop[0]
    theirs = _scipy(loop, 0.3)
    monkeypatch.setattr(engine_bdf, "BDF_ERROR_CONST", 1.5 * engine_bdf.BDF_ERROR_CONST)
    assert _mismatches(_ours(loop, as_python, 0.3), theirs, s.rtol, s.atol) != []


def test_method_bdf_on_the_compiled_engine_is_the_compiled_bdf(loop):
    s = replace(loop[0], horizon=0.3, segments=2, method="BDF")
    run = simulate(s, "nonadaptive", progress=False)
    assert run.summary["solver"] == "BDF (compiled)" and run.status == "completed"
    slow = simulate(s, "nonadaptive", progress=False, engine="python")
    assert slow.summary["solver"] == "BDF"
    np.testing.assert_allclose(run.signals["q"], slow.signals["q"], rtol=0, atol=1e-6)
    assert run.dense_t.size > 100 and np.all(np.diff(run.dense_t) > 0)


def test_a_diverging_loop_stops_the_compiled_bdf_with_diverged():
    scenario = replace(paper_scenario(), horizon=5.0, method="BDF")
    scenario.gains.Kd = -100.0 * np.eye(3)  # the wrong sign, as in test_run_failure
    run = simulate(scenario, "nonadaptive", progress=False)
    assert run.summary["solver"] == "BDF (compiled)"
    assert run.status == "failed" and "diverged" in run.message and "\n" not in run.message
    assert 0.0 < run.t[-1] < scenario.horizon


def test_the_evaluation_budget_stops_the_compiled_bdf(monkeypatch):
    monkeypatch.setattr(runner, "MAX_EVALS", 300)
    run = simulate(replace(paper_scenario(), horizon=2.0, method="BDF"), "nonadaptive",
                   progress=False)
    assert run.status == "failed" and "stalled" in run.message and "more than 300" in run.message
    assert run.extra["rhs_evaluations"] > 300


def test_a_step_that_collapses_is_step_too_small_and_reaches_the_runner(monkeypatch, loop):
    # the template, as Python, on a right-hand side that turns NaN at t = 0.01: Newton
    # fails, the step is halved until it is below 10 ulp of t
    def rhs_into(t, x, P, W, out):
        out[0] = -x[0] if t < 0.01 else np.nan
        out[1] = -100.0 * x[1]

    monkeypatch.setattr(engine_bdf, "rhs_into", rhs_into)
    state = np.zeros(engine_bdf.BDF_STATE_SIZE)
    state[2:7] = (0.0, 1.0, 0.0, 0.0, 1.0)
    y = np.ones(2)
    f = np.zeros(2)  # evaluated by bdf_advance (h_abs = 0)
    status = engine_bdf.bdf_advance(
        state, y, f, np.zeros((engine_bdf.BDF_K_ROWS, 2)), np.zeros((engine_bdf.BDF_M_ROWS, 2, 2)),
        1.0, 1.0, 10**6, 1e-6, 1e-8, 1e5, 1e6, None, None, np.zeros(0), np.zeros((0, 2)),
        np.zeros(1000), np.zeros((1000, 2)))
    assert status == engine_bdf.STEP_TOO_SMALL and 0.009 < state[0] < 0.01
    # and the runner says so, in one line
    module = loop[2].module  # the generated module, as every engine of the diagram loads it

    def collapsed(state, *args):
        state[5] = engine_bdf.STEP_TOO_SMALL
        return engine_bdf.STEP_TOO_SMALL

    monkeypatch.setattr(module, "advance_bdf", collapsed)
    run = simulate(replace(paper_scenario(), horizon=0.5, method="BDF"), "nonadaptive",
                   progress=False)
    assert run.status == "failed" and "collapsed" in run.message

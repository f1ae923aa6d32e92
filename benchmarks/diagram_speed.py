"""Benchmark: what the block structure costs, and what the compiled engine saves, side by side.

Times the paper's 20 s scenario (both cases by default) through
  (a) the python engine (posforce.simulation.runner.simulate, engine="python": the
      blocks' Python functions, which call the blocks' compiled kernels, in the
      schedule of posforce.simulation.evaluate, with scipy's LSODA),
  (b) plain control.input_output_response on the same diagram (--with-b: slow),
  (c) one hand-fused right-hand side written directly from the same generated
      functions, handed to scipy.integrate.solve_ivp.  It keeps its own deliberate
      copy of the laws (a baseline that must not share code with what it measures),
  (d) the compiled engine with scipy's LSODA stepping the compiled right-hand side,
  (e) the compiled engine with the compiled RK45 integrator (method = "RK45"),
  (e') the compiled engine with the compiled BDF integrator (method = "BDF":
      posforce.simulation.engine_bdf, scipy's BDF step for step),
  (f) the compiled engine with method = "auto" (runner.AUTO_METHODS: per case the
      fastest of (d), (e) and (e'); the scenario's default),
and prints right-hand-side evaluations, microseconds per evaluation, integration
and total wall time, the ratios to (a), and issue 8's targets for the integration
wall time of the compiled engine (met or not).  (a), (c), (d), (e), (e'), (f) are
alternated --repeat times and the best of each kept (the machine's noise only adds
time).

    python benchmarks/diagram_speed.py [--case adaptive|nonadaptive|both] [--with-b]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import control as ct
import numpy as np
from scipy.integrate import solve_ivp

from posforce.blocks.ports import as_matrix
from posforce.simulation.diagram import build_diagram
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario


def fused_rhs(scenario, diagram):
    """The whole closed loop as one function: same generated functions, same math."""
    m = diagram.model
    fn, p = m.fn, m.p
    g = scenario.gains
    Kp, Kd, Lam = as_matrix(g.Kp, 3), as_matrix(g.Kd, 3), as_matrix(g.Lambda, 3)
    Kf, K0, K1 = as_matrix(g.Kf, 1), as_matrix(g.K0, 4), as_matrix(g.K1, 4)
    Gamma = as_matrix(g.Gamma, 1)
    lamd = np.atleast_1d(np.asarray(g.lambda_d, float))
    alpha, beta = scenario.alpha, scenario.beta
    ref = scenario.reference
    off, amp, freq, ph = (np.asarray(v, float) for v in
                          (ref.offset, ref.amplitude, ref.frequency, ref.phase))
    adaptive = diagram.case == "adaptive"
    a_true = diagram.a_true
    unknown = np.array(m.unknown_index)
    qref = m.initial_state()
    zero4 = np.zeros(4)
    counter = [0]

    def rhs(t, x):
        counter[0] += 1
        q, dw = x[:7], x[7:11]
        a_hat = x[11:12] if adaptive else a_true
        # reference (50), w_d on the constraint (Newton, warm-started)
        arg = freq * t + ph
        sn, cs = np.sin(arg), np.cos(arg)
        zd, dzd, ddzd = off + amp * sn, amp * freq * cs, -amp * freq * freq * sn
        qref[5] = zd[2]
        for _ in range(20):
            phi_d, dphi, L, _ = fn.tangent(qref, zero4, p)
            if abs(phi_d[0]) < 1e-13:
                break
            qref[6] -= phi_d[0] / dphi[0, 0]
        wd = np.array([zd[0], zd[1], zd[2], qref[6]])
        dwd = L @ dzd
        ddwd = L @ ddzd + fn.tangent(qref, dwd, p)[3] @ dzd
        # plant terms (13), (22)-(23) with stabilization
        T, M1, n1, B1, phi, Jw, Jd = fn.plant(q, dw, p)
        X = np.linalg.solve(M1, np.column_stack((Jw.T, B1, n1)))
        MJ, MB, Mn = X[:, :1], X[:, 1:5], X[:, 5]
        S = (Jw @ MJ)[0, 0]
        stab = Jd + 2.0 * alpha * (Jw @ dw) + beta * beta * phi
        lam_free = (Jw @ Mn - stab) / S
        lam_gain = -(Jw @ MB) / S
        # position controller (25)/(35)
        w = fn.zeta(q, p)[0]
        e = w[:3] - zd
        de = dw[:3] - dzd
        dzr, ddzr = dzd - Lam @ e, ddzd - Lam @ de
        s = de + Lam @ e
        known, Y, LtB1 = fn.position(q, dw, dzr, ddzr, p)
        tau = known + Y @ a_hat - Kd @ s - Kp @ e
        up = np.zeros(4)
        up[:3] = np.linalg.solve(LtB1[:, :3], tau)
        # force controller (26), exact loop
        pc = p
        if adaptive:
            pc = p.copy()
            pc[unknown] = a_hat
        M1c, Jwc, BJ, wc = fn.force(q, pc)
        try:
            ZM1 = Jwc / (Jwc @ np.linalg.solve(M1c, Jwc.T))[0, 0]
        except np.linalg.LinAlgError:
            ZM1 = np.linalg.pinv(Jwc @ np.linalg.pinv(M1c) @ Jwc.T) @ Jwc
        v = ZM1 @ (ddwd - K1 @ (dw - dwd) - K0 @ (wc - wd))
        Sf = -lam_gain @ BJ
        lam_p = lam_free + lam_gain @ up
        uf = (v + lamd - Kf @ (lam_p - lamd)) / (1.0 + (Kf @ Sf)[0, 0])
        # allocation (24)
        u = up - fn.allocation(q, p)[0] @ uf
        lam = lam_free + lam_gain @ u
        ddw = MB @ u + MJ @ lam - Mn
        dx = np.concatenate((T @ dw, ddw))
        if adaptive:
            dx = np.concatenate((dx, -Gamma @ (Y.T @ s)))
        return dx

    return rhs, counter


#: issue 8's targets: integration wall time of the 20 s scenario (s), ratio to (a)
TARGETS = {"adaptive": (0.1, 0.03), "nonadaptive": (0.02, None)}


def _bench(sc, case: str, repeat: int, with_b: bool) -> None:
    grid = np.arange(0.0, sc.horizon + 0.5 * sc.output_dt, sc.output_dt)
    diagram = build_diagram(sc, case)
    sc = replace(sc, method="LSODA")  # (a), (c), (d): scipy's LSODA
    rk = replace(sc, method="RK45")
    bdf = replace(sc, method="BDF")
    auto = replace(sc, method="auto")
    best: dict[str, tuple] = {}

    def keep(key, label, nfev, integ, total, state):
        if key not in best or integ < best[key][2]:
            best[key] = (label, nfev, integ, total, state)

    def final(run):
        return np.concatenate([run.signals["q"][-1], run.signals["dw"][-1],
                               run.signals["a_hat"][-1]])

    simulate(sc, case, progress=False)  # load the compiled engine once (numba's cache)
    simulate(rk, case, progress=False)
    simulate(bdf, case, progress=False)
    simulate(auto, case, progress=False)
    for _ in range(repeat):
        for key, label, scen, engine in (
                ("a", f"python engine, {sc.method}", sc, "python"),
                ("d", f"compiled engine, scipy {sc.method}", sc, "compiled"),
                ("e", "compiled engine, compiled RK45", rk, "compiled"),
                ("e'", "compiled engine, compiled BDF", bdf, "compiled"),
                ("f", "compiled engine, method auto (default)", auto, "compiled")):
            t0 = time.perf_counter()
            run = simulate(scen, case, progress=False, engine=engine)
            total = time.perf_counter() - t0
            keep(key, label, run.extra["rhs_evaluations"], run.extra["integration_wall_s"],
                 total, final(run))
        rhs, counter = fused_rhs(sc, diagram)
        t0 = time.perf_counter()
        sol = solve_ivp(rhs, (0.0, sc.horizon), diagram.x0, method=sc.method, t_eval=grid,
                        rtol=sc.rtol, atol=sc.atol)
        wall_c = time.perf_counter() - t0
        keep("c", f"hand-fused RHS + solve_ivp, {sc.method}", counter[0], wall_c, wall_c,
             sol.y[:, -1])
    if with_b:
        system = diagram.system
        inner, calls = system._rhs, [0]

        def counted(t, x, u):  # count python-control's right-hand-side evaluations
            calls[0] += 1
            return inner(t, x, u)

        system._rhs = counted
        t0 = time.perf_counter()
        resp = ct.input_output_response(
            diagram.system, grid, 0.0, diagram.x0, solve_ivp_method=sc.method,
            solve_ivp_kwargs={"rtol": sc.rtol, "atol": sc.atol}, return_x=True)
        wall_b = time.perf_counter() - t0
        best["b"] = ("control.input_output_response", calls[0], wall_b, wall_b,
                     resp.states[:, -1])
    print(f"\n{sc.horizon:g} s {case} scenario, rtol {sc.rtol:g}, atol {sc.atol:g}, "
          f"{len(grid)} output points; best of {repeat} alternated runs")
    print(f"{'path':44s} {'RHS evals':>10s} {'us/eval':>8s} {'integration s':>14s} "
          f"{'total s':>8s} {'integ./(a)':>10s}")
    a_int = best["a"][2]
    for key in ("a", "b", "c", "d", "e", "e'", "f"):
        if key not in best:
            continue
        label, nfev, integ, total, _ = best[key]
        per = 1e6 * integ / nfev if nfev > 0 else float("nan")
        print(f"{'(' + key + ')':4s} {label:40s} {nfev:10d} {per:8.1f} {integ:14.4f} {total:8.3f} "
              f"{integ / a_int:10.3f}")
    x_a = best["a"][4]
    diffs = ", ".join(f"|x_{k} - x_a| = {np.max(np.abs(best[k][4] - x_a)):.1e}"
                      for k in ("c", "d", "e", "e'", "f", "b") if k in best)
    print(f"final states: {diffs}")
    wall_target, ratio_target = TARGETS[case]
    f_int = best["f"][2]
    verdict = "met" if f_int <= wall_target else "NOT met"
    line = (f"target (issue 8): {case} integration with method auto <= {wall_target:g} s: "
            f"{f_int:.4f} s, {verdict}")
    if ratio_target is not None:
        ok = "met" if f_int / a_int <= ratio_target else "NOT met"
        line += f"; ratio to (a) <= {ratio_target:g}: {f_int / a_int:.3f}, {ok}"
    print(line)
    if ratio_target is not None:
        # (a) calls the compiled kernels (issue 8, item 1); (c) keeps the numerics in
        # Python, as the python engine of the 3.3 s did
        print(f"  (for comparison: ratio of (f) to (c), the right-hand side with Python "
              f"numerics: {f_int / best['c'][2]:.3f})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="both", choices=("adaptive", "nonadaptive", "both"))
    ap.add_argument("--with-b", action="store_true", help="also plain input_output_response")
    ap.add_argument("--repeat", type=int, default=3, help="alternated runs, best kept")
    args = ap.parse_args()
    sc = paper_scenario()
    cases = ("nonadaptive", "adaptive") if args.case == "both" else (args.case,)
    for case in cases:
        _bench(sc, case, args.repeat, args.with_b)
    return 0


if __name__ == "__main__":
    sys.exit(main())

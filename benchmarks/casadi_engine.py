"""The CasADi engine side by side in one run: build, integration, accuracy.

    python benchmarks/casadi_engine.py [--repeat 3]

For the paper's 20 s scenario, both cases:

* build: a fresh cache directory, the engine built once cold (SX composition, C
  generation, gcc) and once warm (the library found by its index), and on CasADi's
  virtual machine (no compiler);
* integration (best of ``--repeat``, alternated): the default run (``method = "auto"``:
  CVODES at AUTO_TOLERANCE_FACTOR of the scenario's tolerances, compiled C), the same on
  the virtual machine, CVODES at the scenario's own tolerances, scipy's LSODA stepping
  the compiled Function, the numba engine's old default (scipy's BDF / RK45 on the same
  Function: the compiled ones were scipy's step for step, so their accuracy is this
  row's), and the python engine (python-control's blocks evaluating
  their casadi.Functions one by one, LSODA); and the lower bound of the default run:
  CVODES alone, one call over the horizon with the output grid (the same compiled
  Function, method and tolerances; no chunks, no peaks, no tracing);
* accuracy: each run's final e, e_lambda, b_hat and its transient peaks (the summary's,
  over the whole transient) against a reference run at rtol 1e-12 (CVODES Adams at
  AUTO_TOLERANCE_FACTOR of it, i.e. 1e-14), as the largest relative deviation.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np
from _measures import deviation  # this folder: the script's own (sys.path[0])

#: the numba engine's default: its compiled BDF (nonadaptive) and RK45 (adaptive) were scipy's
#: BDF and RK45 step for step (its tests checked it), with the same peak samples (every
#: accepted step and its dense midpoint), which the runner still takes on scipy's solvers
OLD_DEFAULT = {"nonadaptive": "BDF", "adaptive": "RK45"}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cache = tempfile.mkdtemp(prefix="posforce-bench-")
    os.environ["POSFORCE_CACHE_DIR"] = cache

    from posforce.simulation import runner
    from posforce.simulation.diagram import build_diagram
    from posforce.simulation.engine import Engine
    from posforce.simulation.runner import simulate
    from posforce.simulation.scenario import paper_scenario

    t0 = time.perf_counter()
    s = paper_scenario()  # its checks derive the model (cold cache)
    t_model = time.perf_counter() - t0
    print(f"20 s paper scenario, rtol {s.rtol:g}, atol {s.atol:g}, output every "
          f"{s.output_dt:g} s; cache {cache}")
    t0 = time.perf_counter()
    build_diagram(s, "nonadaptive")
    print(f"model derivation with the scenario's checks (cold cache): {t_model:.2f} s; "
          f"a diagram: {time.perf_counter() - t0:.2f} s")
    for case in ("nonadaptive", "adaptive"):
        d = build_diagram(s, case)
        t0 = time.perf_counter()
        cold = Engine(d)
        t_cold = time.perf_counter() - t0
        from posforce.simulation import engine as engine_module

        engine_module._LOADED.clear()
        t0 = time.perf_counter()
        Engine(d)
        t_warm = time.perf_counter() - t0
        t0 = time.perf_counter()
        Engine(d, use_compiler=False)
        t_vm = time.perf_counter() - t0
        print(f"{case}: engine cold (compose, C, gcc) {t_cold:.2f} s; warm (library found) "
              f"{t_warm:.2f} s; virtual machine {t_vm:.2f} s; rhs "
              f"{cold.sx['rhs'].n_instructions()} SX instructions, library "
              f"{cold.library.stat().st_size / 1e6:.2f} MB")

    def run(case, **kw):
        engine = kw.pop("engine", None)
        use_vm = kw.pop("vm", False)
        sc = replace(s, **kw)
        if use_vm:
            saved = engine_module.compiler
            engine_module.compiler = lambda: None
            try:
                return simulate(sc, case, progress=False, engine=engine)
            finally:
                engine_module.compiler = saved
        return simulate(sc, case, progress=False, engine=engine)

    paths = [
        ("auto (default), C", {}),
        ("auto, virtual machine", {"vm": True}),
        ("CVODES at the scenario's rtol", {"method": None}),
        ("CVODES at 1e-3 of the tolerances", {"method": None, "rtol": 1e-9, "atol": 1e-11}),
        ("scipy LSODA on the C Function", {"method": "LSODA"}),
        ("numba's old default (scipy's, same steps)", {"method": "OLD"}),
        ("python engine, LSODA (once)", {"engine": "python"}),
    ]
    def bare(case):
        """CVODES alone over the horizon (the default run's method and tolerances): wall s."""
        eng = Engine(build_diagram(s, case))
        grid = np.arange(0.0, s.horizon + 0.5 * s.output_dt, s.output_dt)
        n = grid.size - 1
        tau = tuple((np.arange(1, n + 1) / n).tolist())
        f = runner.AUTO_TOLERANCE_FACTOR
        F = eng.integrator(tau, runner.CVODES[runner.AUTO_METHODS[case]], s.rtol * f,
                           s.atol * f, runner.MAX_STEPS_PER_CHUNK)
        p = np.concatenate([eng.theta, [0.0, float(grid[-1])]])
        x0 = build_diagram(s, case).x0
        t0 = time.perf_counter()
        F(x0=x0, p=p)
        return time.perf_counter() - t0, int(F.stats()["nfevals"])

    for case in ("nonadaptive", "adaptive"):
        ref = run(case, rtol=1e-12, atol=1e-14, method="cvodes-adams")
        method = runner.AUTO_METHODS[case]
        best: dict[str, float] = {}
        runs: dict = {}
        for _ in range(args.repeat):
            for label, kw in paths:
                kw = dict(kw)
                if kw.get("method", "") is None:
                    kw["method"] = method
                if kw.get("method") == "OLD":
                    kw["method"] = OLD_DEFAULT[case]
                if label.startswith("python") and _ > 0:
                    continue  # slow; once
                r = run(case, **kw)
                w = r.summary["integration_wall_s"]
                best[label] = min(best.get(label, np.inf), w)
                runs[label] = r
            w, evals = bare(case)
            best["bare"] = min(best.get("bare", np.inf), w)
        print(f"\n{case} ({method} in auto; reference: cvodes-adams at rtol 1e-12)")
        print(f"  {'path':<42}{'integration s':>14}{'RHS evals':>11}{'final dev.':>12}"
              f"{'peak dev.':>11}")
        for label, _ in paths:
            r = runs[label]
            fin, pk = deviation(r, ref)
            print(f"  {label:<42}{best[label]:>14.4f}{r.summary['rhs_evaluations']:>11}"
                  f"{fin:>12.2e}{pk:>11.2e}")
        print(f"  {'CVODES alone (lower bound of the default)':<42}{best['bare']:>14.4f}"
              f"{evals:>11}{'-':>12}{'-':>11}")
        r = runs["auto (default), C"]
        print(f"  default run: integration {best['auto (default), C']:.4f} s = "
              f"{best['auto (default), C'] / best['bare']:.1f} x CVODES alone; its tracing "
              f"{r.summary['trace_wall_s']:.4f} s (last run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

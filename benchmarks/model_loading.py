"""Benchmark: cold and warm start-up of the model and the compiled engine, in fresh processes.

cold: empty cache directories (POSFORCE_CACHE_DIR and NUMBA_CACHE_DIR), so the
      process derives the model with SymPy, writes the generated module, the
      blocks' kernel module and the diagram's engine module, and numba compiles
      them; warm: a later process with the same cache,
      which imports the generated modules (never SymPy) and loads every compiled
      function from numba's cache.  Printed: the process's wall time, the time to
      the numeric model, the time to both cases' compiled engines ready and run for
      10 ms (the diagram built, the engine module imported, what a run calls --
      the tracer and the compiled integrator of method auto -- loaded from numba's
      cache: the engines' start-up), and whether SymPy was imported.

    python benchmarks/model_loading.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

PROBE = (
    "import time, sys; t = time.perf_counter(); import numpy as np; "
    "from posforce.derivation import numeric_model; "
    "m = numeric_model(); m.ML(m.initial_state()); t_model = time.perf_counter() - t; "
    "from dataclasses import replace; "
    "from posforce.simulation.scenario import paper_scenario; "
    "from posforce.simulation.runner import simulate; t1 = time.perf_counter(); "
    "s = replace(paper_scenario(), horizon=0.01, segments=1); "
    "[simulate(s, c, progress=False) for c in ('nonadaptive', 'adaptive')]; "
    "t_engine = time.perf_counter() - t1; "
    "print(f'{t_model:.4f} {t_engine:.4f} {int(\"sympy\" in sys.modules)}')"
)


def run(cache: str) -> tuple[float, float, float, bool]:
    # both caches empty at first: posforce's generated code and numba's compiled code
    # (the block laws' cache would otherwise stay in __pycache__ or ~/.cache/numba)
    env = dict(os.environ, POSFORCE_CACHE_DIR=cache,
               NUMBA_CACHE_DIR=os.path.join(cache, "numba"))
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    wall = time.perf_counter() - t0
    return wall, float(out[0]), float(out[1]), out[2] == "1"


def main() -> int:
    with tempfile.TemporaryDirectory() as cache:
        cold = run(cache)
        warm = [run(cache) for _ in range(3)]
    best = min(warm, key=lambda r: r[0])
    print(f"{'':6s} {'process wall s':>15s} {'numeric_model() s':>18s} "
          f"{'engines ready s':>16s} {'sympy imported':>15s}")
    print(f"{'cold':6s} {cold[0]:15.3f} {cold[1]:18.3f} {cold[2]:16.3f} {str(cold[3]):>15s}")
    print(f"{'warm':6s} {best[0]:15.3f} {best[1]:18.3f} {best[2]:16.3f} {str(best[3]):>15s}"
          "  (best of 3)")
    print(f"warm engine start-up (both cases, from the cache) = {best[2]:.3f} s; "
          f"target <= 0.5 s: {'met' if best[2] <= 0.5 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

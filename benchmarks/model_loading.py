"""Benchmark: cold and warm loading of the numeric model, in fresh processes.

cold: an empty cache directory, so the process derives the model with SymPy and
      writes the generated module; warm: a second process with the same cache,
      which imports the generated module (and never imports SymPy).

    python benchmarks/model_loading.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

PROBE = (
    "import time, sys; t = time.perf_counter(); import derivation; "
    "m = derivation.numeric_model(); m.ML(m.initial_state()); "
    "print(f'{time.perf_counter() - t:.4f} {int(\"sympy\" in sys.modules)}')"
)


def run(cache: str) -> tuple[float, float, bool]:
    env = dict(os.environ, POSFORCE_CACHE_DIR=cache)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    wall = time.perf_counter() - t0
    return wall, float(out[0]), out[1] == "1"


def main() -> int:
    with tempfile.TemporaryDirectory() as cache:
        cold = run(cache)
        warm = [run(cache) for _ in range(3)]
    best = min(warm, key=lambda r: r[0])
    print(f"{'':6s} {'process wall s':>15s} {'numeric_model() s':>18s} {'sympy imported':>15s}")
    print(f"{'cold':6s} {cold[0]:15.3f} {cold[1]:18.3f} {str(cold[2]):>15s}")
    print(f"{'warm':6s} {best[0]:15.3f} {best[1]:18.3f} {str(best[2]):>15s}  (best of 3)")
    print(f"cold/warm (in-process) = {cold[1] / best[1]:.1f}x; warm target < 1 s: "
          f"{'met' if best[1] < 1.0 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

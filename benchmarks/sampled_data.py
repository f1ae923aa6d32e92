"""Sampled-data control side by side with the continuous loop in one run.

    python benchmarks/sampled_data.py [--repeat 3] [--period 1e-3]

For the 20 s paper scenario (nonadaptive, adaptive) and the adaptive case with
``[adaptation] projection = [0.2, 5.0]``, alternated ``--repeat`` times (best of):

* the continuous run (``method = "auto"``, the runner's CVODES stepper);
* the sampled-data run at ``[control] sample_period = --period`` (20 000 sample instants
  at 1 ms), delay 0 and delay 1: the integration's wall time (``integration_wall_s``:
  the per-sample steps, the grid and the peaks), and the part of it spent in the mapped
  per-sample steps alone (jump + CVODES over each interval, one C++ call per chunk);
* the sampled run's own integration error: the same sampled loop at 1e-3 of the
  tolerances, as the largest relative deviation of the final e, e_lambda, a_hat (to
  their peaks) and of the summary's peaks (in the adaptive cases b_hat's extrema too;
  ``benchmarks/_measures.py``, shared with ``casadi_engine.py``); and the sampling's
  effect, the same deviations of the sampled run from the continuous one (the
  sampling's, not the integrator's, when the integration error is far smaller).

The issue's target: the adaptive 20 s run at T_s = 1 ms integrates in at most 0.5 s.
The paper's adaptive loop diverges when sampled at 1 ms (b_hat crosses zero in its
first 10 ms; the row says where it failed), so the target is measured on the adaptive
loop with projection, which stays stable when sampled.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from dataclasses import replace

from _measures import deviation  # this folder: the script's own (sys.path[0])

TARGET_S = 0.5


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--period", type=float, default=1e-3)
    args = ap.parse_args()
    cache = tempfile.mkdtemp(prefix="posforce-bench-")
    os.environ["POSFORCE_CACHE_DIR"] = cache

    from posforce.simulation import sampled
    from posforce.simulation.runner import simulate
    from posforce.simulation.scenario import paper_scenario

    step_wall = [0.0]
    original = sampled.SampledStepper._run

    def timed(self, k0, n):
        t0 = time.perf_counter()
        try:
            return original(self, k0, n)
        finally:
            step_wall[0] += time.perf_counter() - t0

    sampled.SampledStepper._run = timed
    s = paper_scenario()
    T = float(args.period)
    n = int(round(s.horizon / T))
    print(f"20 s paper scenario, output every {s.output_dt:g} s, sample period {T:g} s "
          f"({n} sample instants); best of {args.repeat}; cache {cache}")
    loops = [
        ("nonadaptive", "nonadaptive", {}),
        ("adaptive", "adaptive", {}),
        ("adaptive, projection [0.2, 5]", "adaptive", {"projection": (0.2, 5.0)}),
    ]
    rows = [
        ("continuous (auto)", {}),
        ("sampled, delay 0", {"sample_period": T}),
        ("sampled, delay 1", {"sample_period": T, "delay": 1}),
    ]
    met = None
    for label, case, kw in loops:
        base = replace(s, **kw)
        for _, extra in rows:  # warm-up: every engine built once (not timed)
            simulate(replace(base, horizon=2 * T, output_dt=T, **extra), case,
                     progress=False)
        best: dict[str, tuple[float, float]] = {}
        runs: dict = {}
        for _ in range(args.repeat):
            for row, extra in rows:
                step_wall[0] = 0.0
                r = simulate(replace(base, **extra), case, progress=False)
                w = r.summary["integration_wall_s"]
                if row not in best or w < best[row][0]:
                    best[row] = (w, step_wall[0])
                runs[row] = r
        tight = simulate(replace(base, sample_period=T, rtol=base.rtol * 1e-3,
                                 atol=base.atol * 1e-3), case, progress=False)
        print(f"\n{label}")
        print(f"  {'run':<22}{'status':<34}{'integration s':>14}{'of it steps s':>14}"
              f"{'vs continuous':>14}{'int. error':>22}{'sampling effect':>22}")
        cont = best[rows[0][0]][0]
        for row, extra in rows:
            r = runs[row]
            w, sw = best[row]
            status = r.status
            if r.status != "completed":
                where = re.search(r"from t = ([^ ]+) s to ([^ ]+) s|at t = ([^ ]+) s",
                                  r.message)
                span = (f"{where.group(1)}-{where.group(2)} s" if where and where.group(1)
                        else f"{where.group(3)} s" if where else "")
                kind = "diverged" if "diverged" in r.message else "stalled"
                status = f"{r.status} ({kind}, t = {span})"
            err = ""
            if row == "sampled, delay 0" and r.status == "completed" and \
                    tight.status == "completed":
                fin, pk = deviation(r, tight)
                err = f"{fin:.1e} / {pk:.1e}"
            steps = f"{sw:.4f}" if extra else ""
            effect = ""
            if extra and r.status == "completed" and runs[rows[0][0]].status == "completed":
                fin, pk = deviation(r, runs[rows[0][0]])
                effect = f"{fin:.1e} / {pk:.1e}"
            if r.status != "completed":  # a failed run's times are not an integration's
                print(f"  {row:<22}{status:<34}{'-':>14}{'-':>14}{'-':>14}{err:>22}")
                continue
            print(f"  {row:<22}{status:<34}{w:>14.4f}{steps:>14}{w / cont:>14.2f}"
                  f"{err:>22}{effect:>22}")
        if kw and runs["sampled, delay 0"].status == "completed":
            met = best["sampled, delay 0"][0]
    print("\nint. error: the sampled run against the same sampled loop at 1e-3 of the "
          "tolerances; sampling effect: the sampled run against the continuous one "
          "(finals / peaks, relative: final e, e_lambda, a_hat to their peaks; the peaks "
          "with b_hat's min and max in the adaptive cases)")
    if met is not None:
        verdict = "met" if met <= TARGET_S else "NOT met"
        print(f"target: the adaptive 20 s run at T_s = {T:g} s integrates in at most "
              f"{TARGET_S} s: {met:.3f} s, {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

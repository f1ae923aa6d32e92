"""Sampled-data runs at short periods: integration error against sampling error.

    python benchmarks/sampled_tolerance.py

The adaptive case with projection onto [0.2 b, 5 b], 3 s, sampled at T_s = 1, 0.5, 0.2
and 0.1 ms at the scenario's rtol 1e-6 and at 1e-8 (atol 1e-2 rtol; ``method = "auto"``
runs CVODES at AUTO_TOLERANCE_FACTOR of them), beside the continuous run: the final |e1|
and b_hat of each. As T_s shrinks the sampled loop should approach the continuous one;
CVODES restarts at every sample instant, so at a loose tolerance the integration error of
the many short intervals can outgrow the sampling's effect.
"""

from __future__ import annotations

from dataclasses import replace

from posforce.simulation.runner import simulate
from posforce.simulation.scenario import check_limits, paper_scenario

PERIODS = (1e-3, 5e-4, 2e-4, 1e-4)
RTOLS = (1e-6, 1e-8)


def run(base, **changes) -> tuple[str, float, float]:
    s = replace(base, **changes)
    check_limits(s)
    r = simulate(s, "adaptive", progress=False)
    return r.status, float(abs(r.signals["e"][-1][0])), float(r.signals["a_hat"][-1][0])


def main() -> int:
    base = replace(paper_scenario(), horizon=3.0, projection=(0.2, 5.0))
    status, e1, b = run(base)
    print(f"continuous                 {status:9s} final |e1| {e1 * 1e3:.5f} mm  b_hat {b:.6f}")
    for rtol in RTOLS:
        for Ts in PERIODS:
            status, e1, b = run(base, sample_period=Ts, rtol=rtol, atol=rtol * 1e-2)
            print(f"rtol {rtol:g}  T_s {Ts * 1e3:4.1f} ms  {status:9s} final |e1| "
                  f"{e1 * 1e3:.5f} mm  b_hat {b:.6f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

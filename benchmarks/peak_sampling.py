"""Check: how close the summary's peak torque is to the transient's, over the points of
the adaptive_startup study (issue 22).

For each point (Gamma x b_hat(0)/b x projection, the study's axes) the 20 s run gives
the summary's ``peak_abs_torque`` (the output grid, every accepted step and its
midpoint) and the 10 ms grid's own max |u| (what the study reported before); the
same point is then run again to just past its peak (at least 0.3 s) with the output
sampled every 2 us (every 10 us past 0.3 s), far finer than the solver's steps there,
as the reference.  Prints one line a point and the worst ratios:
summary / reference (a largest sample is at most the peak: <= 1) and grid / summary.

With ``--paper``: the paper's point alone (Gamma = 1000, b_hat(0) = 0.5 b, 0.3 s),
each actuator's peak in the summary and in the same run sampled at 50 us and 2 us.

    python benchmarks/peak_sampling.py [--printed-only | --paper]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools

import numpy as np

from posforce.simulation.metrics import ACTUATORS
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario
from posforce.studies.sweepfile import load_sweep


def paper_point() -> None:
    s = dataclasses.replace(paper_scenario(), horizon=0.3)
    run = simulate(s, "adaptive", progress=False)
    each = np.asarray(run.summary["peak_abs_torque_each"])
    print("actuators          " + "".join(f"{a:>12}" for a in ACTUATORS))
    print("summary            " + "".join(f"{v:12.5e}" for v in each))
    print("10 ms grid alone   " + "".join(f"{v:12.5e}"
                                          for v in np.abs(run.signals["u"]).max(axis=0)))
    for dt in (5e-5, 2e-6):
        fine = simulate(dataclasses.replace(s, output_dt=dt), "adaptive", progress=False)
        grid = np.abs(fine.signals["u"]).max(axis=0)
        print(f"{dt * 1e6:g} us grid" .ljust(19) + "".join(f"{v:12.5e}" for v in grid))
        print("  / summary - 1    " + "".join(f"{v:+12.2e}" for v in grid / each - 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--printed-only", action="store_true",
                    help="only the points without projection (the law as printed)")
    ap.add_argument("--paper", action="store_true",
                    help="per actuator, the paper's point at 10 ms, 50 us and 2 us")
    args = ap.parse_args()
    if args.paper:
        paper_point()
        return
    axes = {a.key: list(a.values) for a in load_sweep("adaptive_startup").axes}
    gammas = axes["gains.Gamma"]
    ratios = axes["adaptation.a_hat0_ratio"]
    projections = [None if p is False else tuple(p) for p in axes["adaptation.projection"]]
    projections = [p for p in projections if p is None or not args.printed_only]
    base = paper_scenario()
    worst_summary, grid_ratios = [], []
    print(f"{'Gamma':>8} {'b0/b':>5} {'projection':>11} {'t_peak [s]':>10} "
          f"{'grid 10 ms':>11} {'summary':>11} {'2 us ref':>11} {'summary/ref':>11} "
          f"{'grid/summary':>12}")
    for gamma, ratio, proj in itertools.product(gammas, ratios, projections):
        s = dataclasses.replace(base, gains=dataclasses.replace(base.gains, Gamma=gamma),
                                a_hat0_ratio=ratio, projection=proj)
        run = simulate(s, "adaptive", progress=False)
        peak, t_peak = run.summary["peak_abs_torque"], run.summary["peak_abs_torque_t"]
        grid = float(np.max(np.abs(run.signals["u"])))
        horizon = max(0.3, 1.2 * t_peak + 1e-3)
        dt = 2e-6 if horizon <= 0.3 + 1e-9 else 1e-5
        ref_run = simulate(dataclasses.replace(s, horizon=horizon, output_dt=dt), "adaptive",
                           progress=False)
        ref = max(float(np.max(np.abs(ref_run.signals["u"]))),
                  ref_run.summary["peak_abs_torque"])
        worst_summary.append(peak / ref)
        grid_ratios.append(grid / peak)
        print(f"{gamma:8g} {ratio:5g} {str(proj or 'no'):>11} {t_peak:10.5f} {grid:11.4e} "
              f"{peak:11.4e} {ref:11.4e} {peak / ref:11.5f} {grid / peak:12.3f}", flush=True)
    print(f"summary / 2 us reference: {min(worst_summary):.5f} .. {max(worst_summary):.5f}")
    print(f"10 ms grid / summary:     {min(grid_ratios):.3f} .. {max(grid_ratios):.3f}")


if __name__ == "__main__":
    main()

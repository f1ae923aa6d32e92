"""The contact force's spread due to force-sensor noise against K_f sigma, in one run.

    python benchmarks/sensor_noise.py [--seed 1] [--horizon 0.02]

The nonadaptive paper scenario on the sampled sensor loop (``[loop] force_loop =
"sensor"``, the sensor's first-order lag tau = 1 ms; ``[control] sample_period =
10 us``, where the loop with K_f = 100 is stable: sampled at 50 us it diverges), over
``--horizon`` s on a 10 us output grid.  For K_f = 30 and 100, the noiseless run and
the runs with ``[sensor] noise_std`` sigma = 0.01, 0.1, 1 N (``[sensor] seed``); each
row: the standard deviation and the mean, over the last 3/4 of the horizon (15 ms of
20 ms), of lambda_h(noisy) - lambda_h(noiseless), the contact force's error that the
noise alone makes, also as a multiple of K_f sigma (the force controller (26) feeds
the reading's noise into the contact force through K_f, filtered by the loop), and the
runs' wall times.

The contact force lambda_h is an algebraic function of the held torque, so it jumps
with the noise at every sample; the 10 us grid sees every held value once.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace

import numpy as np

#: the gains and noise levels of the rows
KF = (30.0, 100.0)
SIGMAS = (0.01, 0.1, 1.0)
#: the sample period and the output grid [s]
SAMPLE_PERIOD = 1e-5


def run(scenario) -> tuple[np.ndarray, float]:
    """lambda_h on the grid and the wall time of one nonadaptive run."""
    from posforce.simulation.runner import simulate

    t0 = time.perf_counter()
    r = simulate(scenario, "nonadaptive", progress=False)
    wall = time.perf_counter() - t0
    if r.status != "completed":
        raise SystemExit(f"sensor_noise: the run did not complete: {r.message.splitlines()[0]}")
    return np.asarray(r.signals["lambda_h"], float)[:, 0], wall


def main(argv: list[str] | None = None) -> int:
    """Print one row per (K_f, sigma)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1, help="[sensor] seed (default 1)")
    parser.add_argument("--horizon", type=float, default=0.02,
                        help="the runs' horizon [s] (default 0.02)")
    args = parser.parse_args(argv)
    from posforce.simulation.scenario import paper_scenario

    base = replace(paper_scenario(), horizon=args.horizon, output_dt=SAMPLE_PERIOD,
                   force_loop="sensor", sample_period=SAMPLE_PERIOD)
    skip = int(round(0.25 * args.horizon / SAMPLE_PERIOD))
    print(f"sensor loop (tau = {base.sensor_tau:g} s), T_s = {SAMPLE_PERIOD:g} s, "
          f"nonadaptive, {args.horizon:g} s; statistics over the last "
          f"{args.horizon - skip * SAMPLE_PERIOD:g} s; seed {args.seed}; "
          f"load average {os.getloadavg()[0]:.1f}")
    for Kf in KF:
        s = replace(base, gains=replace(base.gains, Kf=np.array([[Kf]])))
        ref, wall0 = run(s)
        for sigma in SIGMAS:
            lam, wall = run(replace(s, sensor_noise_std=sigma, sensor_seed=args.seed))
            d = (lam - ref)[skip:]
            print(f"K_f = {Kf:5g}  sigma = {sigma:5g} N: std of the noise's force error "
                  f"{d.std():.4g} N = {d.std() / (Kf * sigma):.3f} K_f sigma; mean "
                  f"{d.mean():+.3g} N; wall {wall:.2f} s (noiseless {wall0:.2f} s)",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A floor that only pushes side by side with the bilateral constraint, in one run.

    python benchmarks/unilateral.py [--repeat 3]

For each row, the bilateral run (the paper's model: the floor may pull) and the same
scenario with ``[constraint] unilateral = true`` (:mod:`posforce.simulation.unilateral`),
alternated ``--repeat`` times (best of), on the compiled engine with
``method = "auto"``:

* ``paper nonadaptive``, ``paper adaptive``: the 20 s paper scenario;
* ``adaptive b_hat(0) = 0.9 b``: the adaptive case nearer its estimate;
* ``adaptive, projection``: with ``[adaptation] projection = [0.2, 5.0]`` (its contact
  force stays positive: the unilateral run's cost of watching for events);
* ``nonadaptive, dropped 5 cm``: the tip released 5 cm above the floor (the bilateral run
  starts off the constraint and W(phi) pulls it down).

Columns: the integration's wall time (``integration_wall_s``) of both and their ratio
(issue 18's target: the unilateral run at most 2x the bilateral one), the unilateral
run's status, lift-offs, landings, time in the air, highest lift, first landing speeds,
and the bilateral run's negative-contact count and time (where the paper's floor pulls).
A failed unilateral run (the ratio is then not a measure: ``integration_wall_s`` leaves
out the chunk that failed) gets a line with its message and its whole wall time; only
completed runs count for the target.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from dataclasses import replace

import numpy as np

TARGET = 2.0


def rows():
    from posforce.simulation.diagram import model_for
    from posforce.simulation.scenario import paper_scenario

    s = paper_scenario()
    m = model_for(s)
    q0 = m.initial_state()
    q0[6] = np.arcsin((0.05 - m.params["l1"]) / m.params["l2"])
    return [
        ("paper nonadaptive", s, "nonadaptive"),
        ("paper adaptive", s, "adaptive"),
        ("adaptive b_hat(0) = 0.9 b", replace(s, a_hat0_ratio=0.9), "adaptive"),
        ("adaptive, projection", replace(s, projection=(0.2, 5.0)), "adaptive"),
        ("nonadaptive, dropped 5 cm", replace(s, q0=q0, on_constraint=False), "nonadaptive"),
    ]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    os.environ.setdefault("POSFORCE_CACHE_DIR", tempfile.mkdtemp(prefix="posforce-bench-"))
    from posforce.simulation.runner import simulate

    print(f"{'row':28s} {'bilateral s':>11s} {'unilateral s':>12s} {'ratio':>6s}  "
          f"{'status':10s} {'lift-offs':>9s} {'landings':>8s} {'air s':>8s} "
          f"{'lift m':>8s}  landing speeds m/s (first 3) | bilateral lambda_h < 0: count, s")
    worst = 0.0
    for name, s, case in rows():
        best = {False: np.inf, True: np.inf}
        runs = {}
        for _ in range(args.repeat):
            for uni in (False, True):
                r = simulate(replace(s, unilateral=uni), case, progress=False)
                best[uni] = min(best[uni], r.summary["integration_wall_s"])
                runs[uni] = r
        b, u = runs[False], runs[True]
        ratio = best[True] / best[False]
        us = u.summary
        if u.status == "completed":
            worst = max(worst, ratio)
        speeds = ", ".join(f"{v:.3g}" for v in us.get("landing_speeds", [])[:3]) or "-"
        print(f"{name:28s} {best[False]:11.3f} {best[True]:12.3f} {ratio:6.2f}  "
              f"{u.status:10s} {us.get('lift_offs', 0):9d} {us.get('landings', 0):8d} "
              f"{us.get('time_in_air', 0.0):8.4f} {us.get('highest_lift', 0.0):8.4f}  "
              f"{speeds} | {b.summary.get('negative_lambda_h_count', 0)}, "
              f"{b.summary.get('negative_lambda_h_time', 0.0):.4g}")
        if u.status != "completed":
            first = [(round(e["t"], 6), e["kind"]) for e in us.get("unilateral_events", [])[:3]]
            print(f"{'':28s} unilateral: {u.message} (first events: {first}; the whole "
                  f"run took {us['total_wall_s']:.1f} s, the failing chunk included, which "
                  "integration_wall_s leaves out)")
    print(f"largest ratio of the completed unilateral runs: {worst:.2f} "
          f"(target <= {TARGET:g}: {'met' if worst <= TARGET else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

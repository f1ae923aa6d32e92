"""Benchmark: a sweep of the adaptive scenario on a LocalCluster against a serial loop.

The same points (the paper's adaptive scenario, 20 s each, b_hat(0) / b drawn
uniformly in [0.45, 0.55]) are run, in one invocation, first by a serial loop in
this process (after one warm-up run) and then by ``posforce sweep``'s Dask
execution on a LocalCluster of worker processes (one per core by default).
Printed: the engine that ran, points per second of each, their ratio (target
>= 1.8 on 2 cores) and the per-task overhead of the Dask execution::

    overhead per point = (workers * compute time - sum of the points' own wall times) / N

where the compute time runs from the first task submitted to the last row written
(the cluster's start and the workers' warm-up are printed apart).  Target: <= 20 ms
a point.

With ``--ceiling``, the machine's own ceiling is measured too, after the sweep: the same
points split between ``--workers`` independent processes (no Dask), each running the
serial loop over its share after its own warm-up, all starting at one instant; their
ratio to the one-process loop is what any pool of that many processes can reach here.

    python benchmarks/sweep_throughput.py [--points 40] [--horizon 20] [--workers 2]
        [--ceiling]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

SWEEP = """
name = "throughput"
scenario = "paper"
cases = ["adaptive"]
seed = 0
draws = {points}
metrics = ["peak_abs_torque", "peak_abs_e3", "final_a_hat", "rhs_evaluations", "wall_s"]

[set]
"simulation.horizon" = {horizon}

[axes]
"adaptation.a_hat0_ratio" = {{uniform = [0.45, 0.55]}}
"""


def _share(text: str, indices: list[int], start_at: float) -> float:
    """In a fresh process: warm up, wait for ``start_at`` (wall clock), run the serial loop
    over the points ``indices`` of the sweep ``text``; its wall time [s]."""
    from posforce.studies.execution import options_for, run_serially, warm_up
    from posforce.studies.sweepfile import parse_sweep, sweep_points

    points = sweep_points(parse_sweep(text, "throughput.toml"))
    first = points[0]
    warm_up(points.scenario_text(first), first.label, ("adaptive",))
    time.sleep(max(0.0, start_at - time.time()))
    t0 = time.perf_counter()
    run_serially(points, options_for(points, ["b"]), indices=indices)
    return time.perf_counter() - t0


def ceiling(text: str, n: int, workers: int) -> float:
    """The points per second of ``workers`` independent processes over ``n`` points."""
    shares = [list(range(i, n, workers)) for i in range(workers)]
    start_at = time.time() + 20.0  # every process imported and warmed up by then
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        walls = list(pool.map(_share, [text] * workers, shares, [start_at] * workers))
    return n / max(walls)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--points", type=int, default=40)
    parser.add_argument("--horizon", type=float, default=20.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--ceiling", action="store_true",
                        help="also run the points in independent processes, no Dask")
    args = parser.parse_args()

    from posforce.studies.execution import options_for, run_serially, run_sweep, warm_up
    from posforce.studies.results import read_results
    from posforce.studies.sweepfile import parse_sweep, sweep_points

    text = SWEEP.format(points=args.points, horizon=float(args.horizon))
    sweep = parse_sweep(text, "throughput.toml")
    points = sweep_points(sweep)
    print(f"{len(points)} points: the adaptive case, {args.horizon:g} s each")

    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    first = points[0]
    warm_up(points.scenario_text(first), first.label, ("adaptive",))
    warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    serial_rows = run_serially(points, options_for(points, ["b"]))
    serial = time.perf_counter() - t0
    load1 = os.getloadavg()[0]
    engines = sorted({r["engine"] for r in serial_rows})

    with tempfile.TemporaryDirectory() as out:
        outcome = run_sweep(sweep, out, workers=args.workers, progress=False)
        rows = read_results(out).to_pylist()
    own = sum(r["wall_s"] for r in rows)
    engines_dask = sorted({r["engine"] for r in rows})
    statuses = {s: sum(r["status"] == s for r in rows) for s in ("completed", "diverged",
                                                                 "failed")}
    n = len(points)
    serial_rate = n / serial
    dask_rate = n / outcome.compute_s
    overhead = (outcome.workers * outcome.compute_s - own) / n
    print(f"engine: serial {', '.join(engines)}; dask {', '.join(engines_dask)}")
    print(f"serial loop, 1 process   : {serial:8.2f} s  {serial_rate:7.3f} points/s "
          f"(warm-up {warm:.2f} s apart)")
    print(f"LocalCluster, {outcome.workers} workers  : {outcome.compute_s:8.2f} s  "
          f"{dask_rate:7.3f} points/s (with cluster start and warm-up: "
          f"{outcome.wall_s:.2f} s; {outcome.tasks} tasks of up to {outcome.batch_size} "
          "points)")
    print(f"ratio                    : {dask_rate / serial_rate:8.2f}  (target >= 1.8 on 2 "
          "cores)")
    print(f"per-task overhead        : {1000 * overhead:8.1f} ms a point (target <= 20 ms)")
    if args.ceiling:
        load2 = os.getloadavg()[0]
        rate = ceiling(text, n, outcome.workers)
        print(f"{outcome.workers} independent processes: {rate:7.3f} points/s, ratio "
              f"{rate / serial_rate:.2f} to the serial loop (no Dask: the machine's ceiling; "
              f"load {load2:.1f} at its start)")
    print(f"points: {statuses}")
    print(f"load average (1 min) at the serial loop's start, the sweep's start and its end: "
          f"{load0:.1f}, {load1:.1f}, {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")


if __name__ == "__main__":
    main()

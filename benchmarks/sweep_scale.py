"""Benchmark: the sweep driver's cost against the number of points, side by side in one run.

A Monte Carlo sweep of the nonadaptive case (``plant.m2`` drawn uniformly in [16, 24]
kg, horizon 2 s) for each point count given.  For each count:

* **prepare**: validating the sweep and making its points (``sweep_points``) [s];
* with ``--run``: the sweep itself on a LocalCluster of ``--workers`` processes (or on
  ``--scheduler ADDRESS``), and

      driver overhead = (prepare + the driver's CPU time from the first task submitted
                         to the last part file written) / compute

  where compute is the sum of the points' own wall times (what the workers did for
  the points) and the driver's CPU time includes everything the driver process does:
  scheduling, receiving rows, writing the part files, and, for a LocalCluster, its
  scheduler, which runs in the driver's process.  Target: <= 5 % at 10 000 points.
  Also printed: the efficiency sum(point wall) / (workers x elapsed compute time),
  the tasks and their size, and the driver's peak resident memory (ru_maxrss, the
  whole process's peak over its life).  On a loaded machine a point's wall time grows
  with the load and the driver's CPU time does not, so the overhead is also printed
  against the workers' CPU time (their processes' CPU time over the sweep, warm-up
  included), which the load does not inflate, and the points' own CPU time (each
  point's thread CPU time, sent with its row) is printed a point; the 1-minute load
  average is printed at the start and the end of each run, with its lowest, mean and
  highest value sampled every 5 s while it runs.  Without ``--scheduler`` the LocalCluster is
  the one ``posforce sweep`` starts (same configuration), started here so that the
  workers' CPU time can be read.

Prepare target: <= 2 s for 100 000 points.

    python benchmarks/sweep_scale.py [--points 1000 10000 100000] [--run 1000 10000]
        [--workers 2] [--scheduler tcp://127.0.0.1:8786]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import threading
import time

SWEEP = """
name = "scale"
scenario = "paper"
cases = ["nonadaptive"]
seed = 0
draws = {points}
metrics = ["final_abs_e1", "peak_abs_e3", "steady_mean_e_lambda", "peak_abs_torque",
           "rhs_evaluations", "wall_s"]

[set]
"simulation.horizon" = 2.0

[axes]
"plant.m2" = {{uniform = [16.0, 24.0]}}
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--points", type=int, nargs="*", default=[1000, 10000, 100000],
                        help="point counts whose prepare is timed")
    parser.add_argument("--run", type=int, nargs="*", default=[],
                        help="point counts run as a sweep")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scheduler", default=None)
    args = parser.parse_args()

    from posforce.studies.execution import CPU_KEY, _connect, run_sweep
    from posforce.studies.results import read_results
    from posforce.studies.sweepfile import parse_sweep, sweep_points

    sweep_points(parse_sweep(SWEEP.format(points=10), "scale.toml"))  # imports, model
    print("prepare (validate the sweep, make its points):")
    for n in args.points:
        sweep = parse_sweep(SWEEP.format(points=n), "scale.toml")
        t0 = time.perf_counter()
        points = sweep_points(sweep)
        prepare = time.perf_counter() - t0
        t0 = time.perf_counter()
        last = points[len(points) - 1]  # a point is made from its index
        one = time.perf_counter() - t0
        print(f"  {n:>9} points: {prepare:7.3f} s  (a point from its index: "
              f"{1e6 * one:.0f} us; draw {last.draw}: m2 = {last.values['plant.m2']:.3f})")
    where = args.scheduler or f"a LocalCluster of {args.workers} workers"
    for n in args.run:
        sweep = parse_sweep(SWEEP.format(points=n), "scale.toml")
        load0 = os.getloadavg()[0]
        loads: list[float] = []
        stop = threading.Event()

        def sample(loads=loads, stop=stop) -> None:
            while not stop.wait(5.0):
                loads.append(os.getloadavg()[0])

        sampler = threading.Thread(target=sample, daemon=True)
        point_cpu: list[float] = []
        client, cluster = _connect(args.scheduler, args.workers)
        try:
            sampler.start()
            cpu0 = client.run(time.process_time)
            with tempfile.TemporaryDirectory() as out:
                outcome = run_sweep(sweep, out, scheduler=cluster.scheduler_address
                                    if cluster is not None else args.scheduler,
                                    progress=False,
                                    on_row=lambda row, kept=point_cpu:
                                    kept.append(row.get(CPU_KEY, 0.0)))
                table = read_results(out, columns=["point", "status", "wall_s"])
            cpu1 = client.run(time.process_time)
        finally:
            stop.set()
            client.close()
            if cluster is not None:
                cluster.close()
        worker_cpu = sum(cpu1[w] - cpu0[w] for w in cpu1 if w in cpu0)
        compute = sum(table.column("wall_s").to_pylist())
        statuses = table.column("status").to_pylist()
        driver = outcome.prepare_s + outcome.driver_cpu_s
        efficiency = compute / (outcome.workers * outcome.compute_s)
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"sweep of {n} points on {where}: {table.num_rows} rows "
              f"({statuses.count('completed')} completed), {outcome.tasks} tasks of up to "
              f"{outcome.batch_size} points")
        print(f"  compute (sum of the points' wall): {compute:9.2f} s "
              f"({1000 * compute / n:.1f} ms a point)")
        print(f"  elapsed, first task to last row : {outcome.compute_s:9.2f} s "
              f"(efficiency {efficiency:.3f}; with the cluster's start: {outcome.wall_s:.2f} s)")
        print(f"  driver: prepare {outcome.prepare_s:.3f} s + CPU {outcome.driver_cpu_s:.2f} s "
              f"= {100 * driver / compute:.2f} % of the compute (target <= 5 %); "
              f"{1000 * driver / n:.2f} ms a point")
        print(f"  workers' CPU time: {worker_cpu:9.2f} s ({1000 * worker_cpu / n:.1f} ms a "
              f"point; the points' own: {1000 * sum(point_cpu) / n:.1f} ms a point); the "
              f"driver's = {100 * driver / worker_cpu:.2f} % of it (target <= 5 %)")
        print(f"  driver peak memory (ru_maxrss, the process so far): {rss:.0f} MiB")
        print(f"  load average (1 min) at the start and the end: {load0:.1f}, "
              f"{os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)"
              + (f"; while it ran (every 5 s): {min(loads):.1f} to {max(loads):.1f}, mean "
                 f"{sum(loads) / len(loads):.1f}" if loads else ""))


if __name__ == "__main__":
    main()

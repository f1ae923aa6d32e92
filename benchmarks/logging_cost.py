"""Benchmark: what Rerun recording adds to a 20 s run, side by side with logging off.

Runs each case of the paper's scenario in one process, without and with a recorder
(to a temporary .rrd, no viewer), alternated --repeat times after one unmeasured
run (numba's cache loaded), and prints the best wall times, the difference, the
recorder's own time inside the run and the file sizes.  What a process pays once
to record at all (importing Rerun, which imports pandas through pyarrow: about
0.4 s) is not in these numbers: ``benchmarks/simulate_total.py`` shows it.

    python benchmarks/logging_cost.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from posforce.recording.schema import static_metadata
from posforce.recording.writer import open_recording
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="alternated runs, best kept")
    args = ap.parse_args()
    sc = paper_scenario()
    print(f"{'case':12s} {'off s':>8s} {'on s':>8s} {'added s':>8s} {'added %':>8s} "
          f"{'record s':>9s} {'file MB':>8s}")
    with tempfile.TemporaryDirectory() as tmp:
        for case in ("nonadaptive", "adaptive"):
            simulate(sc, case, progress=False)  # numba's cache loaded, not measured
            off = on = record = float("inf")
            for k in range(args.repeat):
                t0 = time.perf_counter()
                simulate(sc, case, progress=False)
                off = min(off, time.perf_counter() - t0)
                rec = open_recording(Path(tmp) / f"{case}-{k}.rrd", case,
                                     static_metadata(sc, case), notify=lambda m: None)
                t0 = time.perf_counter()
                run = simulate(sc, case, recorder=rec, progress=False)
                on = min(on, time.perf_counter() - t0)
                record = min(record, run.extra["record_wall_s"])
                size = rec.path.stat().st_size / 1e6
            print(f"{case:12s} {off:8.3f} {on:8.3f} {on - off:8.3f} {100 * (on - off) / off:7.1f}% "
                  f"{record:9.3f} {size:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: what Rerun recording adds to a 20 s run, side by side with logging off.

Runs each case of the paper's scenario twice in one process, without and with a
recorder (to a temporary .rrd, no viewer), and prints the wall times, the
difference and the file sizes.

    python benchmarks/logging_cost.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from posforce.recording.schema import static_metadata
from posforce.recording.writer import open_recording
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario


def main() -> int:
    sc = paper_scenario()
    print(f"{'case':12s} {'off s':>8s} {'on s':>8s} {'added s':>8s} {'added %':>8s} "
          f"{'record s':>9s} {'file MB':>8s}")
    with tempfile.TemporaryDirectory() as tmp:
        for case in ("nonadaptive", "adaptive"):
            t0 = time.perf_counter()
            simulate(sc, case, progress=False)
            off = time.perf_counter() - t0
            rec = open_recording(Path(tmp) / f"{case}.rrd", case, static_metadata(sc, case),
                                 notify=lambda m: None)
            t0 = time.perf_counter()
            run = simulate(sc, case, recorder=rec, progress=False)
            on = time.perf_counter() - t0
            size = rec.path.stat().st_size / 1e6
            print(f"{case:12s} {off:8.3f} {on:8.3f} {on - off:8.3f} {100 * (on - off) / off:7.1f}% "
                  f"{run.extra['record_wall_s']:9.3f} {size:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

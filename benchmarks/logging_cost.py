"""Benchmark: what Rerun recording adds to a 20 s run, side by side with recording off.

Each case of the paper's scenario is run in one process on the CasADi engine (one
unmeasured run first: the engine's library built or loaded, the CVODES integrators
built), then --repeat times, alternated:

* off: ``simulate(scenario, case)`` with no recorder;
* in-process: with a recorder of :func:`posforce.recording.writer.open_recording` (the
  Python API's and the sweeps' way), to a temporary .rrd, no viewer;
* recording process: with a recorder of :class:`posforce.recording.sink.RecordingProcess`
  (``posforce simulate``'s way: a child process, started before the runs, writes the
  file from the segments it is handed), and the wait at its end
  (:meth:`RecordingProcess.end`: the child writes all it was handed and exits; it
  includes what of the child's start, Rerun's import, the three runs did not cover).

Printed: the best wall times, what each recording adds, the recorder's own time
inside the in-process run (the summary's ``record_wall_s``), the end's wait, the
file sizes and the load average.  What a process pays once to record in-process at all
(importing Rerun, which imports pandas through pyarrow: about 0.5 s) is not in these
numbers; the recording process pays it beside the command:
``benchmarks/simulate_total.py`` shows the whole command.

    python benchmarks/logging_cost.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from posforce.recording.schema import static_metadata
from posforce.recording.sink import RecordingProcess
from posforce.recording.writer import open_recording
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario


def _quiet(message: str) -> None:
    print(f"logging_cost: {message}", file=sys.stderr)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="alternated runs, best kept")
    args = ap.parse_args()
    sc = paper_scenario()
    print("a 20 s run (2001 samples) of the paper's scenario; best of "
          f"{args.repeat} alternated runs, s; load average {os.getloadavg()[0]:.1f}")
    print(f"{'case':12s} {'off':>7s} {'in-proc':>8s} {'added':>7s} {'added %':>8s} "
          f"{'recorder':>9s} {'via proc':>9s} {'added':>7s} {'end wait':>9s} "
          f"{'MB in-proc':>10s} {'MB proc':>8s}")
    with tempfile.TemporaryDirectory() as tmp:
        for case in ("nonadaptive", "adaptive"):
            simulate(sc, case, progress=False)  # library loaded, integrators built
            best = dict(off=float("inf"), on=float("inf"), record=float("inf"),
                        remote=float("inf"), end=float("inf"))
            for k in range(args.repeat):
                # started first, as posforce simulate does: it imports Rerun meanwhile
                sink = RecordingProcess(notify=_quiet)
                t0 = time.perf_counter()
                simulate(sc, case, progress=False)
                best["off"] = min(best["off"], time.perf_counter() - t0)

                rec = open_recording(Path(tmp) / f"{case}-{k}.rrd", case,
                                     static_metadata(sc, case), notify=_quiet)
                t0 = time.perf_counter()
                run = simulate(sc, case, recorder=rec, progress=False)
                best["on"] = min(best["on"], time.perf_counter() - t0)
                best["record"] = min(best["record"], run.extra["record_wall_s"])
                size = rec.path.stat().st_size / 1e6

                remote = sink.open(Path(tmp) / f"{case}-{k}-proc.rrd", case,
                                   static_metadata(sc, case))
                t0 = time.perf_counter()
                simulate(sc, case, recorder=remote, progress=False)
                remote.close()
                best["remote"] = min(best["remote"], time.perf_counter() - t0)
                t0 = time.perf_counter()
                failed = sink.end()
                best["end"] = min(best["end"], time.perf_counter() - t0)
                if failed:
                    sys.exit(f"logging_cost: the recording process failed: {failed}")
                size_proc = remote.path.stat().st_size / 1e6
            off = best["off"]
            print(f"{case:12s} {off:7.3f} {best['on']:8.3f} {best['on'] - off:7.3f} "
                  f"{100 * (best['on'] - off) / off:7.1f}% {best['record']:9.3f} "
                  f"{best['remote']:9.3f} {best['remote'] - off:7.3f} {best['end']:9.3f} "
                  f"{size:10.2f} {size_proc:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

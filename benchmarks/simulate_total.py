"""Benchmark: the whole `posforce simulate --case both --no-figures`, from process start.

Runs the command in fresh processes (warm cache: a first, unmeasured run fills it),
alternating with and without a recording (`--no-record`), --repeat times each, and
keeps the best of each (the machine's noise only adds time).  Prints the wall times,
what the recording adds (the difference, and the recorder's own time inside the
runs), the runs' own parts from the summary (`--json`: loading the compiled engine
from numba's cache, integration, tracing, recording), what importing the modules
costs (a process that only imports what the command imports), the CPU time of the
command with and without a recording (its recording process included: the command
records through a process of its own, posforce.recording.sink, which imports Rerun
beside it), and issue 8's targets: total <= 2.5 s; recording below 10 % of the total.

    python benchmarks/simulate_total.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time

COMMAND = [sys.executable, "-m", "posforce.cli", "simulate", "--case", "both",
           "--no-figures", "--force", "--json"]
IMPORTS = ("import posforce.cli, posforce.simulation.runner, posforce.recording.sink, "
           "posforce.recording.schema, posforce.report.summary")


def _cpu() -> float:
    """CPU seconds (user + system) of this process's finished, waited-for descendants
    (the command's recording process included: the command waits for it)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(argv: list[str], cwd: str) -> tuple[float, str, float]:
    """Wall time, stdout and CPU time of one command."""
    c0, t0 = _cpu(), time.perf_counter()
    out = subprocess.run(argv, cwd=cwd, check=True, capture_output=True, text=True).stdout
    return time.perf_counter() - t0, out, _cpu() - c0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="alternated runs, best kept")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as out:
        with_rec = COMMAND + ["--out", out]
        without = COMMAND + ["--out", out, "--no-record"]
        timed(with_rec, out)  # fills the caches if they are cold
        best: dict[str, tuple[float, str]] = {}
        cpu: dict[str, float] = {}
        for _ in range(args.repeat):
            for key, argv in (("record", with_rec), ("no-record", without),
                              ("imports", [sys.executable, "-c", IMPORTS]),
                              ("python", [sys.executable, "-c", "pass"])):
                wall, text, used = timed(argv, out)
                if key not in best or wall < best[key][0]:
                    best[key] = (wall, text)
                cpu[key] = min(cpu.get(key, used), used)
    total, text = best["record"]
    runs = json.loads(text)
    bare = best["no-record"][0]
    print(f"posforce simulate --case both --no-figures (warm cache, from process start), "
          f"best of {args.repeat} alternated runs")
    print(f"  with a recording        {total:6.3f} s")
    print(f"  without (--no-record)   {bare:6.3f} s")
    print(f"  python -c pass          {best['python'][0]:6.3f} s")
    print(f"  importing the modules   {best['imports'][0]:6.3f} s (a process that imports them)")
    print("  the runs themselves (the summary's parts, s):")
    parts = ("compile_wall_s", "integration_wall_s", "trace_wall_s", "record_wall_s",
             "total_wall_s")
    print(f"    {'case':12s} {'solver':24s} " + " ".join(f"{p[:-7]:>11s}" for p in parts))
    for case, s in runs.items():
        print(f"    {case:12s} {s['solver']:24s} " + " ".join(f"{s[p]:11.4f}" for p in parts))
    in_runs = sum(s["total_wall_s"] for s in runs.values())
    recorder = sum(s["record_wall_s"] for s in runs.values())
    added = total - bare
    print(f"  the remainder: {total - in_runs:.3f} s of imports, scenario and diagram checks, "
          "opening the recordings, the summary, process start and exit")
    print(f"  recording: adds {added:.3f} s ({100 * added / total:.1f} % of the total; the "
          f"recording process's start and its last writes included), of which {recorder:.3f} s "
          f"({100 * recorder / total:.1f} %) handing the segments over during the runs")
    extra_cpu = cpu["record"] - cpu["no-record"]
    print(f"  CPU time (user + system, the recording process included): {cpu['record']:.3f} s "
          f"with a recording, {cpu['no-record']:.3f} s without: the recording costs "
          f"{extra_cpu:.3f} s of CPU, most of it in the recording process (Rerun's and "
          "pandas' imports), beside the command on the second core")
    ok_total = "met" if total <= 2.5 else "NOT met"
    ok_rec = "met" if added < 0.1 * total else "NOT met"
    print(f"target (issue 8): total <= 2.5 s: {total:.3f} s, {ok_total}; recording < 10 % of "
          f"the total: {100 * added / total:.1f} %, {ok_rec}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

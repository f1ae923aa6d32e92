"""Benchmark: the whole ``posforce simulate`` process, cold (a new user) and warm, by phase.

``posforce simulate --case both`` (recordings and figures: the Quick start's command) is
run as a new user runs it right after installing: a fresh ``HOME`` (so an empty
``~/.cache/posforce`` -- no generated model, no compiled engine -- and no matplotlib
font cache; ``POSFORCE_CACHE_DIR``, ``XDG_CACHE_HOME`` and ``MPLCONFIGDIR`` unset), then
warm in the same ``HOME``.  Each is run two ways side by side: as the console script
itself (the totals, untouched) and under a probe, a process (one more fresh ``HOME``
when cold) that runs the same console function with timers wrapped around the
functions that make up each phase, so that a reader sees where a new user's seconds
go.  Times are exclusive (a phase called inside another counts in its own row; a row
with indented parts is their sum and its own); wall and CPU seconds (user + system,
the children the process waited for included: gcc, the recording process):

* process start and exit: the interpreter's start to the probe's first line, and the
  command's return to the process's end (atexit handlers, the interpreter's shutdown);
* imports: every module imported (CasADi, python-control, which imports matplotlib --
  cold: matplotlib builds its font cache here --, SciPy, NumPy, the package), except
  inside the model's phase;
* scenario and diagram: loading and checking the scenario, the block diagrams;
* model: the generated model (warm: its module imported from the cache) and its
  CasADi Functions; cold: SymPy's import, SymPy's derivation, and generating and
  writing the module's code;
* engine: composing the diagram on SX symbols, finding the library through its index
  and loading it; cold: generating C and compiling it with gcc;
* integration: CVODES, chunk by chunk, with the peaks' root finding;
* tracing and summary: the recorded signals on the output grid, the run's summary;
* recording: starting the recording process, opening the recordings, handing them the
  segments, and waiting at the end for the recording process to write its files (it
  imports Rerun beside the command, on the second core: its wall time here is only
  what the command waits for; its CPU time is all of it);
* figures: drawing and writing the four PNG figures;
* other: the rest (argument parsing, output checks, printing the summary).

Warm numbers are the best of ``--repeat`` alternated runs; also printed: the imports'
own times by top-level package (one warm run under ``python -X importtime``), the warm
``--no-figures`` and ``--no-figures --no-record`` commands, ``python -c pass``, each
case's own parts from the summary (``--json``), the load average, and issue 17's
targets: cold at most 15 s; warm ``--no-figures`` at most 1.5 s.

    python benchmarks/simulate_total.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SCRIPT = str(Path(sys.executable).with_name("posforce"))
ARGS = ["simulate", "--case", "both", "--force", "--json"]

#: (phase, dotted target) wrapped by the probe; ``module:Class.method`` or ``module:func``
TARGETS = [
    ("scenario and diagram", "posforce.cli:_load_scenario"),
    ("scenario and diagram", "posforce.cli:_preflight"),
    ("scenario and diagram", "posforce.simulation.diagram:build_diagram"),
    ("scenario and diagram", "posforce.simulation.evaluate:CompiledDiagram.__init__"),
    ("model", "posforce.derivation.numeric:generated_module"),
    ("model", "posforce.derivation.symbolic:casadi_model"),
    ("model: SymPy derivation", "posforce.derivation.model:SymbolicModel.__init__"),
    ("model: SymPy derivation", "posforce.derivation.bundles:bundles"),
    ("model: code generation", "posforce.derivation.codegen:generate_source"),
    ("engine", "posforce.simulation.engine:Engine.__init__"),
    ("engine: generating C", "posforce.simulation.engine:Engine.c_sources"),
    ("engine: gcc", "posforce.simulation.engine:Engine._build_library"),
    ("integration", "posforce.simulation.runner:_CvodesStepper.__init__"),
    ("integration", "posforce.simulation.runner:_CvodesStepper.advance"),
    ("tracing and summary", "posforce.simulation.engine:Engine.trace"),
    ("tracing and summary", "posforce.simulation.metrics:summarize"),
    ("recording", "posforce.recording.sink:RecordingProcess.__init__"),
    ("recording", "posforce.recording.sink:RecordingProcess.open"),
    ("recording", "posforce.recording.sink:RecordingProcess.end"),
    ("recording", "posforce.recording.sink:RemoteRecorder.log_segment"),
    ("recording", "posforce.recording.sink:RemoteRecorder.send_pending"),
    ("recording", "posforce.recording.sink:RemoteRecorder.finish"),
    ("recording", "posforce.recording.sink:RemoteRecorder.close"),
    ("recording", "posforce.recording.schema:static_metadata"),
    ("figures", "posforce.report.figures:paper_figures"),
]
#: the table's rows: (label, the probe's phases summed in it); an indented row is a
#: part of the row above it
ROWS = [
    ("process start and exit", ("process start", "exit")),
    ("imports", ("imports",)),
    ("scenario and diagram", ("scenario and diagram",)),
    ("model", ("model", "model: imports", "model: SymPy derivation",
               "model: code generation")),
    ("  SymPy's import", ("model: imports",)),
    ("  SymPy's derivation", ("model: SymPy derivation",)),
    ("  generating the module's code", ("model: code generation",)),
    ("engine", ("engine", "engine: generating C", "engine: gcc")),
    ("  generating C", ("engine: generating C",)),
    ("  gcc", ("engine: gcc",)),
    ("integration", ("integration",)),
    ("tracing and summary", ("tracing and summary",)),
    ("recording", ("recording",)),
    ("figures", ("figures",)),
    ("other", ("other",)),
]

#: the probe: the console script's own function under timers (argv: result file,
#: targets as JSON, then the command's arguments)
PROBE = r'''
import atexit, builtins, functools, json, os, sys, time
T0 = time.time()
OUT, TARGETS, ARGV = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3:]
#: imports inside these phases are shown as that phase's (SymPy's)
OWN = {"model": "model: imports"}
perf = time.perf_counter


def cpu():  # user + system of this process and of its waited-for children (gcc, the
    return sum(os.times()[:4])  # recording process)


CPU0 = cpu()
acc, stack = {}, []  # acc: phase -> [wall, cpu], exclusive; stack: [wall0, cpu0, child
#                      wall, child cpu, phase]


def enter(name):
    stack.append([perf(), cpu(), 0.0, 0.0, name])


def leave():
    w0, c0, cw, cc, name = stack.pop()
    w, c = perf() - w0, cpu() - c0
    got = acc.setdefault(name, [0.0, 0.0])
    got[0] += w - cw
    got[1] += c - cc
    if stack:
        stack[-1][2] += w
        stack[-1][3] += c


def timed(name, fn):
    @functools.wraps(fn)
    def wrapper(*a, **k):
        enter(name)
        try:
            return fn(*a, **k)
        finally:
            leave()
    return wrapper


pending = {}
for name, target in TARGETS:
    mod, attr = target.split(":")
    pending.setdefault(mod, []).append((name, attr))


def patch():
    for mod in [m for m in pending if m in sys.modules]:
        module = sys.modules[mod]
        if getattr(getattr(module, "__spec__", None), "_initializing", False):
            continue  # still executing: patched after its import
        swapped = {}
        for name, attr in pending.pop(mod):
            owner, _, meth = attr.rpartition(".")
            holder = getattr(module, owner) if owner else module
            orig = vars(holder)[meth]
            if isinstance(orig, staticmethod):
                setattr(holder, meth, staticmethod(timed(name, orig.__func__)))
            else:
                setattr(holder, meth, timed(name, orig))
            if not owner:
                swapped[id(orig)] = getattr(module, meth)
        if swapped:  # the same function bound elsewhere by `from module import func`
            for m in list(sys.modules.values()):
                if getattr(m, "__name__", "").startswith("posforce"):
                    d = vars(m)
                    for k, v in list(d.items()):
                        if id(v) in swapped:
                            d[k] = swapped[id(v)]


real_import = builtins.__import__


def traced_import(*a, **k):
    # timed as "imports" (inside a phase that owns its imports, as that phase's); then
    # the targets imported by now are patched
    top = stack[-1][4] if stack else ""
    kind = next((v for k, v in OWN.items() if top.startswith(k)), "imports")
    timing = not top.endswith("imports")
    if timing:
        enter(kind)
    try:
        return real_import(*a, **k)
    finally:
        if timing:
            leave()
        if pending:
            patch()


builtins.__import__ = traced_import


@atexit.register
def _write():
    with open(OUT, "w") as f:
        json.dump({"t0": T0, "t1": time.time(), "cpu": cpu() - CPU0, "phases": acc}, f)


sys.argv = ["posforce"] + ARGV
import posforce.cli
posforce.cli.console()
'''


def _cpu() -> float:
    """CPU seconds of this process's finished, waited-for descendants (the recording
    process included: the command waits for it)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _env(home: Path) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("POSFORCE_CACHE_DIR", "XDG_CACHE_HOME", "MPLCONFIGDIR")}
    env["HOME"] = str(home)
    return env


def _run(argv: list[str], home: Path, cwd: Path) -> str:
    """The stdout of a command that must succeed (else its stderr's end, and exit 1)."""
    proc = subprocess.run(argv, cwd=cwd, env=_env(home), capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"{argv[0]} {' '.join(argv[-8:])} failed ({proc.returncode}):\n"
                 + proc.stderr[-2000:])
    return proc.stdout


def plain(argv: list[str], home: Path, cwd: Path) -> tuple[float, float, str]:
    """Wall time, CPU time and stdout of one command."""
    c0, t0 = _cpu(), time.perf_counter()
    out = _run(argv, home, cwd)
    return time.perf_counter() - t0, _cpu() - c0, out


def probed(args: list[str], home: Path, cwd: Path) -> tuple[float, float, dict, dict]:
    """Wall and CPU time, phases ({phase: [wall, cpu]}) and the JSON summary of one
    probed command."""
    result = cwd / "probe.json"
    argv = [sys.executable, "-c", PROBE, str(result), json.dumps(TARGETS), *args]
    c0, t_spawn, t0 = _cpu(), time.time(), time.perf_counter()
    out = _run(argv, home, cwd)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    t_end = time.time()
    data = json.loads(result.read_text())
    phases = dict(data["phases"])
    inside = data["t1"] - data["t0"]
    timed_wall = sum(w for w, _ in phases.values())
    timed_cpu = sum(c for _, c in phases.values())
    phases["process start"] = [data["t0"] - t_spawn, cpu - data["cpu"]]
    phases["exit"] = [t_end - data["t1"], 0.0]  # (its CPU is in "process start")
    phases["other"] = [inside - timed_wall, data["cpu"] - timed_cpu]
    return wall, cpu, phases, json.loads(out)


def imports_by_package(args: list[str], home: Path, cwd: Path) -> dict[str, float]:
    """Seconds of each top-level package's own import time (``-X importtime``'s self
    times, summed) in one run of the command."""
    argv = [sys.executable, "-X", "importtime", "-m", "posforce.cli", *args]
    proc = subprocess.run(argv, cwd=cwd, env=_env(home), capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"-X importtime run failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    out: dict[str, float] = {}
    for line in proc.stderr.splitlines():
        if line.startswith("import time:") and "|" in line and "self [us]" not in line:
            own, _, name = line[len("import time:"):].split("|")
            top = name.strip().split(".")[0]
            out[top] = out.get(top, 0.0) + int(own) / 1e6
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="alternated warm runs, best kept")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        homes = {k: tmp / k for k in ("plain", "probed")}
        for h in homes.values():
            h.mkdir()
        out = tmp / "out"
        out.mkdir()
        full = ARGS + ["--out", str(out)]
        # cold: a new user's first command (one fresh HOME for each of the two runs)
        cold_wall, cold_cpu, _ = plain([SCRIPT, *full], homes["plain"], tmp)
        cold_probe = probed(full, homes["probed"], tmp)
        cache = homes["plain"] / ".cache" / "posforce"
        cache_files = sorted(p.name for p in cache.iterdir())
        variants = {
            "full": full,
            "no-figures": full + ["--no-figures"],
            "no-figures, no-record": full + ["--no-figures", "--no-record"],
        }
        best: dict[str, tuple[float, float]] = {}
        warm_probe: tuple = (float("inf"),)
        for _ in range(args.repeat):
            for key, argv in variants.items():
                wall, cpu, _ = plain([SCRIPT, *argv], homes["plain"], tmp)
                if key not in best or wall < best[key][0]:
                    best[key] = (wall, cpu)
            wall, cpu, _ = plain([sys.executable, "-c", "pass"], homes["plain"], tmp)
            if "python" not in best or wall < best["python"][0]:
                best["python"] = (wall, cpu)
            run = probed(full, homes["probed"], tmp)
            if run[0] < warm_probe[0]:
                warm_probe = run
        by_package = imports_by_package(full, homes["probed"], tmp)
    load = os.getloadavg()[0]

    def cells(phases: dict, keys: tuple) -> str:
        wall = sum(phases.get(k, [0.0, 0.0])[0] for k in keys)
        cpu = sum(phases.get(k, [0.0, 0.0])[1] for k in keys)
        return f"{wall:8.3f} {cpu:7.3f}"

    print("posforce simulate --case both (recordings and figures), from process start; "
          f"cold: a fresh HOME, warm: best of {args.repeat} alternated runs; load average "
          f"{load0:.1f} at the start, {load:.1f} at the end")
    print(f"  {'':40s} {'cold s':>8s} {'CPU s':>7s} {'warm s':>8s} {'CPU s':>7s}")
    print(f"  {'the command (console script)':40s} {cold_wall:8.3f} {cold_cpu:7.3f} "
          f"{best['full'][0]:8.3f} {best['full'][1]:7.3f}")
    print(f"  {'the command under the probe, by phase':40s} {cold_probe[0]:8.3f} "
          f"{cold_probe[1]:7.3f} {warm_probe[0]:8.3f} {warm_probe[1]:7.3f}")
    for label, keys in ROWS:
        print(f"    {label:38s} {cells(cold_probe[2], keys)} {cells(warm_probe[2], keys)}")
    top = sorted(by_package.items(), key=lambda kv: -kv[1])
    shown = ", ".join(f"{name} {sec:.2f}" for name, sec in top[:8])
    rest = sum(sec for _, sec in top[8:])
    print(f"  imports by package (warm, one run under -X importtime, own times, s): {shown}, "
          f"the other {len(top) - 8} {rest:.2f}; in all {sum(by_package.values()):.2f}")
    print("  warm, other commands:")
    for key in ("no-figures", "no-figures, no-record", "python"):
        label = "python -c pass" if key == "python" else f"--{key.replace(', ', ' --')}"
        print(f"    {label:38s} {'':16s} {best[key][0]:8.3f} {best[key][1]:7.3f}")
    print("  the runs' own parts (the summary's fields, s), cold | warm:")
    fields = ("compile_wall_s", "integration_wall_s", "trace_wall_s", "record_wall_s",
              "total_wall_s")
    print(f"    {'case':12s} {'solver':24s} " + " ".join(f"{f[:-7]:>17s}" for f in fields))
    for case in cold_probe[3]:
        c, w = cold_probe[3][case], warm_probe[3][case]
        print(f"    {case:12s} {c['solver']:24s} "
              + " ".join(f"{c[f]:8.3f} |{w[f]:7.3f}" for f in fields))
    print(f"  cache after the cold run: {', '.join(cache_files)}")
    ok_cold = "met" if cold_wall <= 15 else "NOT met"
    nf = best["no-figures"][0]
    ok_nf = "met" if nf <= 1.5 else "NOT met"
    print(f"targets (issue 17): cold <= 15 s: {cold_wall:.2f} s, {ok_cold}; warm --no-figures "
          f"<= 1.5 s: {nf:.2f} s, {ok_nf}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

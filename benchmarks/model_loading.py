"""Benchmark: start-up of the model and the CasADi engine, cold and warm, in fresh processes.

Each row is one fresh process that imports the modules, loads the scenario and the
numeric model (``paper_scenario``, whose check of the constraint loads the model, and
``model_for``: the generated model from the cache, else SymPy derives it and its code
is generated and written), then builds both cases' engines and runs each for 10 ms
(``simulate``: the diagram, the engine composed on SX symbols, its library found
through the index and loaded with ``casadi.external``, else C generated and compiled
with gcc into the cache directory; the CVODES integrator built; 10 ms integrated and
traced):

* cold: an empty cache directory (``POSFORCE_CACHE_DIR``): the derivation, and two
  libraries generated and compiled;
* warm: a later process with the same cache (best of 3): the generated module imported
  (SymPy never is) and both libraries loaded;
* new structure: the plane 0.2 m up (``phi = "l1 + l2*sin(q2) - 0.2"``) in a copy of
  the warm cache: the paper's model and engines are there, this model and its two
  engines are not (issue 17's target: at most 8 s for the derivation and the builds);
* no C compiler, cold and warm: ``CC`` names no program, so the engines run on CasADi's
  SX virtual machine (one line says so) and nothing is compiled.

Printed per row: the process's wall time and CPU time (user + system, gcc's
included), the imports, the scenario and model, both engines ready and run for 10 ms,
the libraries built in the process (new ``engine_*.so`` files in the cache), the
engines' backend, whether SymPy was imported; and the load average.

    python benchmarks/model_loading.py
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PLANE = "l1 + l2*sin(q2) - 0.2"
PROBE = r"""
import json, sys, time
from pathlib import Path
t = time.perf_counter()
from dataclasses import replace
from posforce.derivation import codegen
from posforce.simulation.diagram import model_for
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario
t_imports = time.perf_counter() - t
before = set(codegen.cache_dir().glob("engine_*.so"))
t = time.perf_counter()
s = paper_scenario()  # its check of the constraint loads (or derives) the paper's model
if sys.argv[1]:
    s = replace(s, constraint=(sys.argv[1],))
s = replace(s, horizon=0.01, segments=1)
model_for(s).ML(model_for(s).initial_state())
t_model = time.perf_counter() - t
t = time.perf_counter()
runs = [simulate(s, c, progress=False) for c in ("nonadaptive", "adaptive")]
t_engines = time.perf_counter() - t
built = len(set(codegen.cache_dir().glob("engine_*.so")) - before)
assert all(r.status == "completed" for r in runs), [r.message for r in runs]
print(json.dumps({"imports": t_imports, "model": t_model, "engines": t_engines,
                  "built": built,
                  "backend": sorted({r.extra["solver"].split("(")[1].split(")")[0]
                                     for r in runs}),
                  "sympy": "sympy" in sys.modules}))
"""


def _cpu() -> float:
    """CPU seconds (user + system) of this process's waited-for descendants (gcc's
    included)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(cache: Path, constraint: str = "", compiler: bool = True) -> dict:
    """One fresh process on ``cache``: its wall time and the probe's parts."""
    env = dict(os.environ, POSFORCE_CACHE_DIR=str(cache))
    if not compiler:
        env["CC"] = "/nonexistent/cc"
    c0, t0 = _cpu(), time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", PROBE, constraint], env=env,
                          capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    if proc.returncode != 0:
        sys.exit(f"the probe failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return dict(json.loads(proc.stdout), wall=wall, cpu=cpu)


def main() -> int:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cache, plane, vm = Path(tmp) / "cache", Path(tmp) / "plane", Path(tmp) / "vm"
        rows.append(("cold", run(cache)))
        warm = [run(cache) for _ in range(3)]
        rows.append(("warm (best of 3)", min(warm, key=lambda r: r["wall"])))
        shutil.copytree(cache, plane)
        rows.append(("new structure (plane 0.2 m up)", run(plane, PLANE)))
        rows.append(("no C compiler, cold", run(vm, compiler=False)))
        rows.append(("no C compiler, warm", run(vm, compiler=False)))
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'':32s} {'process s':>9s} {'CPU s':>6s} {'imports s':>9s} {'scenario, model s':>17s} "
          f"{'engines s':>9s} {'built':>5s} {'backend':>7s} {'sympy':>5s}")
    for name, r in rows:
        print(f"{name:32s} {r['wall']:9.3f} {r['cpu']:6.2f} {r['imports']:9.3f} {r['model']:17.3f} "
              f"{r['engines']:9.3f} {r['built']:5d} {'/'.join(r['backend']):>7s} "
              f"{str(r['sympy']):>5s}")
    print("engines s: both cases' engines built or loaded and run for 10 ms; built: "
          "libraries compiled in the process")
    ns = dict(rows)["new structure (plane 0.2 m up)"]
    new = ns["model"] + ns["engines"]
    print(f"target (issue 17): a new structure <= 8 s (derivation and both builds): "
          f"{new:.2f} s, {'met' if new <= 8 else 'NOT met'} (the process: {ns['wall']:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

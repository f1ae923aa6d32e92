"""The engine: the whole block diagram as one CasADi Function, integrated by SUNDIALS.

From the interconnected system's connection map and the blocks' declared
feedthrough (the schedule of :class:`~posforce.simulation.evaluate.CompiledDiagram`),
:class:`Engine` composes every block's law (``sys.law``, :class:`posforce.blocks.ports.Law`)
on SX symbols into

* ``rhs(t, x, theta) -> dx``, the closed loop's state derivative, and its Jacobian,
* ``outputs(t, x, theta) -> (y, V, points)``: all block outputs, the Lyapunov function
  V of (27)/(37) with the true model and the drawing points (what the tracer records),
* ``jump(t, x, theta) -> x+``: the state after the resets of a sampled-data loop's
  sample instant (each block's :attr:`~posforce.blocks.ports.Law.jump` with its inputs
  before the instant; the identity without such blocks),
* ``monitor(t, x, theta) -> (m, m_dot)``: the signals whose peaks a run reports
  (:data:`MONITORED`) and their time derivatives, dm/dt = dm/dx f + dm/dt (the peaks
  are located where m_dot vanishes, :mod:`posforce.simulation.runner`),

with ``theta`` the flat vector of all blocks' parameters in a named layout
(:attr:`Engine.layout`: new gains are new values, nothing is built again).  CasADi
writes C for the four Functions; the system's C compiler (``$CC``, else ``cc`` or
``gcc`` on PATH) builds a shared library in the cache directory whose name is the
hash of that C text (so a changed law, block, diagram or model is a new library and
an old one is never loaded), and ``casadi.external`` loads it.  Without a compiler
the same Functions run on CasADi's SX virtual machine (one line says so).

Integration (:meth:`Engine.integrator`): CVODES through ``casadi.integrator`` over an
interval [t0, t0 + H] in the normalized time tau = (t - t0) / H, so one integrator
serves every interval with the same relative output points; its ``p`` is
``(theta, t0, H)``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import casadi as ca
import numpy as np

from ..blocks.ports import ParamLayout
from ..derivation import cache, codegen
from ..derivation.symbolic import casadi_model
from ..errors import IntegrationError
from .diagram import Diagram
from .evaluate import CompiledDiagram

#: the drawing points the tracer records (names of the model's ``drawing`` outputs)
DRAWING = ("centre", "base", "hinge", "tip", "wheel_left", "wheel_right")
#: the signals whose peaks (or extremes) the summary reports, by the name of the
#: output that carries them (e_lambda is lambda_h - lambda_d, :func:`monitored`);
#: lambda_h for its most negative value and its zero crossings (the negative-contact
#: intervals); u_cmd, the commanded torque, with an actuator block (else empty)
MONITORED = ("e", "e_lambda", "phi", "u", "u_f", "a_hat", "lambda_h", "u_cmd")
#: the Functions of the engine's library
FUNCTIONS = ("rhs", "jac_rhs", "outputs", "monitor", "monitored", "jump")
#: the C compiler's flags for every Function's file, and its optimization level: the
#: right-hand side and the outputs, evaluated most, at -O2; the Jacobian (ten times the
#: right-hand side's code, evaluated once every few steps by BDF) and the monitored
#: signals' derivatives at -O0, where gcc takes seconds instead of half a minute
CFLAGS = ("-fPIC",)
OPTIMIZE = {"rhs": ("-O2",), "outputs": ("-O2",), "monitored": ("-O2",), "jac_rhs": ("-O0",),
            "monitor": ("-O0",), "jump": ("-O2",)}


#: libraries loaded in this process, by their index file: (library, its Functions)
_LOADED: dict[str, tuple[Path, dict]] = {}
#: the CVODES integrators and mapped Functions built on a library in this process, by
#: library and thread: a casadi.Function called from Python evaluates in its one default
#: memory, so two threads calling the same integrator at once (a sweep's threaded
#: workers) corrupt each other's work arrays (a segmentation fault seen here); each thread
#: builds its own
_INTEGRATORS: dict[tuple[str, int], dict] = {}
_MAPS: dict[tuple[str, int], dict] = {}


#: the sizes of the mapped evaluations (points per call): n points are evaluated as the
#: largest blocks that fit, so that few mapped Functions are ever built
BLOCKS = (256, 32, 4, 1)


class _Batch:
    """One of the engine's Functions of ``(t, x, theta)`` mapped over ``n`` points with
    ``theta`` shared (CasADi's ``reduce_in``: not repeated per point) and called through
    a :class:`casadi.FunctionBuffer` on arrays of its own (no conversion to DM)."""

    def __init__(self, f: ca.Function, n: int, nx: int, n_theta: int):
        mapped = f.map(f"{f.name()}_{n}", "serial", n, [2], [])
        if not all(mapped.sparsity_out(i).is_dense() for i in range(mapped.n_out())):
            T, X = ca.MX.sym("t", 1, n), ca.MX.sym("x", nx, n)
            P = ca.MX.sym("theta", n_theta)
            mapped = ca.Function(f"{f.name()}_{n}_dense", [T, X, P],
                                 [ca.densify(v) for v in mapped(T, X, P)])
        self.f = mapped
        self.t, self.x, self.theta = np.zeros(n), np.zeros((n, nx)), np.zeros(n_theta)
        self.out = [np.zeros((n, mapped.nnz_out(i) // n)) for i in range(mapped.n_out())]
        self.buffer, self.trigger = mapped.buffer()
        for i, a in enumerate((self.t, self.x, self.theta)):
            self.buffer.set_arg(i, memoryview(a))
        for i, o in enumerate(self.out):
            self.buffer.set_res(i, memoryview(o))

    def __call__(self, ts: np.ndarray, xs: np.ndarray, theta: np.ndarray,
                 outs: list[np.ndarray]) -> None:
        self.t[:], self.x[:], self.theta[:] = ts, xs, theta
        self.trigger()
        for dst, src in zip(outs, self.out, strict=True):
            dst[:] = src


class NoLaw(Exception):
    """A block of the diagram has no CasADi law (a user's own Python block; its name is
    the message)."""


def compiler() -> str | None:
    """The C compiler the engine uses: ``$CC``, else ``cc`` or ``gcc`` on PATH, else None."""
    env = os.environ.get("CC")
    if env:
        return shutil.which(env)
    for name in ("cc", "gcc"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _notice(message: str) -> None:
    print(f"posforce: {message}", file=sys.stderr, flush=True)


def diagram_layout(compiled: CompiledDiagram) -> ParamLayout:
    """The named layout of all blocks' parameters (each name once, in block order)."""
    decl: dict[str, tuple] = {}
    for b in compiled.blocks:
        layout = b["sys"].law.layout
        for name, shape in layout.shapes.items():
            if name in decl and decl[name] != shape:
                raise ValueError(f"parameter {name}: shape {shape} in block {b['name']}, "
                                 f"{decl[name]} elsewhere")
            decl.setdefault(name, shape)
    return ParamLayout(*decl.items())


def monitored(y, idx: dict) -> dict:
    """The monitored signals (:data:`MONITORED`) from all outputs ``y`` (by index)."""
    def pick(name):
        return ca.vertcat(*[y[int(i)] for i in idx[name]]) if name in idx else ca.SX(0, 1)

    return {"e": pick("e"), "e_lambda": pick("lambda_h") - pick("lambda_d"),
            "phi": pick("phi"), "u": pick("u"), "u_f": pick("u_f"), "a_hat": pick("a_hat"),
            "lambda_h": pick("lambda_h"), "u_cmd": pick("u_cmd")}


class Engine:
    """The engine of one diagram (see the module docstring).

    Attributes
    ----------
    layout : the named layout of ``theta`` (python-control's parameter names).
    theta : the parameter values of the diagram, flat; :meth:`set_params` refills it.
    sx : the SX Functions (``rhs``, ``jac_rhs``, ``outputs``, ``monitor``).
    fn : what runs: the compiled library's Functions, or ``sx`` on the virtual machine.
    backend : ``"C"`` (compiled, ``library`` its path) or ``"VM"``.
    monitor_slices : the monitored signals' rows of ``monitor``'s outputs, by name.
    """

    def __init__(self, diagram: Diagram, compiled: CompiledDiagram | None = None, *,
                 use_compiler: bool | None = None):
        self.diagram = diagram
        self.compiled = compiled = compiled or CompiledDiagram(diagram.system)
        missing = [b["name"] for b in compiled.blocks if getattr(b["sys"], "law", None) is None]
        if missing:
            raise NoLaw(", ".join(missing))
        self.layout = diagram_layout(compiled)
        self.theta = self.layout.flat(compiled.params)
        self.idx = compiled.signal_index()
        self.nx = int(compiled.system.nstates)
        self.n_outputs = compiled.n_outputs
        self._build_sx()
        self.library: Path | None = None
        self.built_now = False
        cc = compiler() if use_compiler in (None, True) else None
        if cc is None:
            if use_compiler is None:
                _notice("no C compiler on PATH: the engine runs on CasADi's virtual machine")
            self.fn, self.backend = self.sx, "VM"
        else:
            self.fn, self.backend = self._compile(cc), "C"
        self._integrators: dict = {}
        self._map: dict = {}

    # ------------------------------------------------------------------ composing
    def _build_sx(self) -> None:
        c = self.compiled
        t, x = ca.SX.sym("t"), ca.SX.sym("x", self.nx)
        theta = ca.SX.sym("theta", self.layout.size)
        named = {n: theta[s] for n, s in self.layout.slices.items()}
        y: list = [None] * c.n_outputs
        dx: list = [None] * self.nx

        def block_p(b):
            names = list(b["sys"].law.layout.shapes)
            return ca.vertcat(*[named[n] for n in names]) if names else ca.SX(0, 1)

        def gather(b):
            return ca.vertcat(*[y[int(j)] for j in b["in"]]) if b["in"].size else ca.SX(0, 1)

        for i in c.order:
            b = c.blocks[i]
            law = b["sys"].law
            xs = x[b["x"]] if b["x"].stop > b["x"].start else ca.SX(0, 1)
            u = gather(b) if b["feedthrough"] else ca.SX.zeros(b["in"].size)
            out = law.out(t, xs, u, block_p(b))
            for n, j in enumerate(range(b["y"].start, b["y"].stop)):
                y[j] = out[n]
        for b in c.blocks:
            law = b["sys"].law
            if law.upd is None:
                continue
            xs = x[b["x"]]
            d = law.upd(t, xs, gather(b), block_p(b))
            for n, j in enumerate(range(b["x"].start, b["x"].stop)):
                dx[j] = d[n]
        # the jump map of a sampled-data loop (posforce.simulation.sampled): the blocks'
        # resets with their inputs before the instant; a block without one keeps its state
        xp = [x[j] for j in range(self.nx)]
        for b in c.blocks:
            if getattr(b["sys"].law, "jump", None) is not None:
                d = b["sys"].law.jump(t, x[b["x"]], gather(b), block_p(b))
                for n, j in enumerate(range(b["x"].start, b["x"].stop)):
                    xp[j] = d[n]
        f = ca.vertcat(*dx)
        yv = ca.vertcat(*y)
        V, points = self._tracer_terms(yv, named)
        m = monitored(yv, self.idx)
        self.monitor_slices: dict[str, slice] = {}
        at = 0
        for name in MONITORED:
            self.monitor_slices[name] = slice(at, at + m[name].shape[0])
            at += m[name].shape[0]
        mv = ca.vertcat(*[m[n] for n in MONITORED])
        mdot = ca.mtimes(ca.jacobian(mv, x), f) + ca.jacobian(mv, t)
        args, names = [t, x, theta], ["t", "x", "theta"]
        rhs = ca.Function("rhs", args, [f], names, ["dx"])
        self.sx = {
            "rhs": rhs,
            "jac_rhs": rhs.jacobian(),
            "outputs": ca.Function("outputs", args, [yv, V, points], names,
                                   ["y", "V", "points"]),
            "monitor": ca.Function("monitor", args, [mv, mdot], names, ["m", "mdot"]),
            "monitored": ca.Function("monitored", args, [mv], names, ["m"]),
            "jump": ca.Function("jump", args, [ca.vertcat(*xp)], names, ["x_plus"]),
        }
        self.n_monitored = at
        self._sym = (t, x, theta, f)

    def _tracer_terms(self, y, named):
        """V of (27)/(37) with the true (plant) model and the drawing points."""
        from ..blocks.position import lyapunov

        d = self.diagram
        cm = casadi_model(d.model)
        ix = self.idx

        def pick(name):
            return ca.vertcat(*[y[int(i)] for i in ix[name]])

        q = pick("q")
        p = named["plant_p"]
        ML = cm.call("reduced", q, ca.SX.zeros(4), p)[0]
        def matrix(name):
            rows, cols = self.layout.shapes[name]
            return ca.reshape(named[name], cols, rows).T

        Kp = matrix("pos_Kp")
        if "a_hat" in ix:
            Gamma = matrix("adapt_Gamma")
            a_true = ca.vertcat(*[p[int(i)] for i in d.model.unknown_index])  # from theta
            V = lyapunov(ML, pick("s"), pick("e"), Kp, pick("a_hat") - a_true,
                         ca.inv(Gamma))
        else:
            V = lyapunov(ML, pick("s"), pick("e"), Kp)
        points = cm.call("drawing", q, p)
        return V, ca.horzcat(*points).T  # 6 x 3

    # ------------------------------------------------------------------ compiling
    def c_sources(self) -> dict[str, str]:
        """The C text of each of the engine's Functions (what the library's name hashes)."""
        out = {}
        with tempfile.TemporaryDirectory() as tmp:
            for name in FUNCTIONS:
                gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
                gen.add(self.sx[name])
                gen.generate(tmp + os.sep)
                out[name] = (Path(tmp) / f"{name}.c").read_text()
        return out

    def _compile(self, cc: str) -> dict:
        """The library of the engine's Functions: found by the hash of the Functions'
        serialization (an index file points to the library built from them), else
        generated as C and compiled into ``engine_<hash of the C text>.so``."""
        from ..progress import phase

        # the index key: the right-hand side and the outputs as serialized (the Jacobian
        # and the monitored signals are derived from them by this module's code, whose
        # text is in the key too), the compiler and its flags, CasADi's version
        key = hashlib.sha256()
        for name in ("rhs", "outputs", "jump"):
            key.update(self.sx[name].serialize().encode())
        key.update(Path(__file__).read_bytes())
        key.update(repr((OPTIMIZE, CFLAGS, cc, ca.__version__)).encode())
        directory = codegen.cache_dir()
        index = directory / f"index_{key.hexdigest()[:20]}.key"
        loaded = _LOADED.get(str(index))
        if loaded is not None and loaded[0].exists():
            self.library = loaded[0]
            cache.mark_used(loaded[0])
            return loaded[1]
        so = None
        if index.exists():
            so = directory / index.read_text().strip()
            if not (so.name.startswith("engine_") and so.suffix == ".so" and so.exists()):
                so = None
        self.built_now = so is None
        if so is None:
            label = (f"{self.diagram.case}: generating and compiling the engine "
                     f"(C, {Path(cc).name}; once per diagram structure)")
            with phase(label):
                sources = self.c_sources()
                digest = hashlib.sha256()
                for name in FUNCTIONS:
                    flags = " ".join(OPTIMIZE[name] + CFLAGS)
                    digest.update(f"{name} {flags}\n".encode())
                    digest.update(sources[name].encode())
                so = directory / f"engine_{digest.hexdigest()[:20]}.so"
                if not so.exists():
                    self._build_library(cc, sources, so)
                codegen.write_atomically(index, so.name)
                cache.prune_cache(directory)
        cache.mark_used(so)
        cache.mark_used(index)
        self.library = so
        fn = {name: ca.external(name, str(so)) for name in FUNCTIONS}
        _LOADED[str(index)] = (so, fn)
        return fn

    @staticmethod
    def _build_library(cc: str, sources: dict[str, str], so: Path) -> None:
        """Compile every Function's C file (in parallel, each at its optimization level)
        and link them into ``so``, written under a temporary name and renamed (a
        concurrent reader never sees a partial library)."""
        with tempfile.TemporaryDirectory(dir=so.parent, prefix=".build_") as tmp:
            procs = []
            objects = []
            for name, text in sources.items():
                c_path = Path(tmp) / f"{name}.c"
                c_path.write_text(text)
                obj = Path(tmp) / f"{name}.o"
                objects.append(str(obj))
                procs.append(subprocess.Popen(
                    [cc, *OPTIMIZE[name], *CFLAGS, "-c", str(c_path), "-o", str(obj)],
                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
            failed = []
            for proc in procs:
                _, err = proc.communicate()
                if proc.returncode != 0:
                    failed.append((err.strip().splitlines() or ["no message"])[0])
            tmp_so = Path(tmp) / so.name
            if not failed:
                link = subprocess.run([cc, "-shared", *objects, "-o", str(tmp_so), "-lm"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                      text=True)
                if link.returncode != 0:
                    failed.append((link.stderr.strip().splitlines() or ["no message"])[0])
            if failed:
                raise IntegrationError(f"the C compiler {cc} failed on the engine: {failed[0]}")
            os.replace(tmp_so, so)

    # ------------------------------------------------------------------ parameters
    def rebind(self, diagram: Diagram, compiled: CompiledDiagram) -> None:
        """This engine for another diagram of the same structure (:func:`structure_key`):
        that diagram's parameter values, nothing built again."""
        self.diagram, self.compiled = diagram, compiled
        self.theta = self.layout.flat(compiled.params)
        self.built_now = False

    def set_params(self, params: dict) -> None:
        """New parameter values (python-control's names, e.g. ``force_Kf``), merged over
        the diagram's: only ``theta`` changes, nothing is built again.

        Raises
        ------
        ValueError
            naming a value of another shape than the layout's.
        """
        merged = dict(self.compiled.params, **params)
        self.theta = self.layout.flat(merged)

    # ------------------------------------------------------------------ evaluating
    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """The state derivative at (t, x) (for scipy's solvers)."""
        return np.asarray(self.fn["rhs"](float(t), x, self.theta)).ravel()

    def jac(self, t: float, x: np.ndarray) -> np.ndarray:
        """d rhs / d x at (t, x) (for scipy's implicit solvers)."""
        out = self.fn["jac_rhs"](float(t), x, self.theta, np.zeros(self.nx))
        return np.asarray(ca.densify(out[1]))

    def outputs(self, t: float, x: np.ndarray) -> np.ndarray:
        """All blocks' outputs (system order) at (t, x)."""
        return np.asarray(self.fn["outputs"](float(t), x, self.theta)[0]).ravel()

    def _batch(self, name: str, n: int) -> _Batch:
        key = (name, n)
        if self.library is not None:  # shared by the engines of one library
            self._map = _MAPS.setdefault((str(self.library), threading.get_ident()), {})
        batch = self._map.get(key)
        if batch is None:
            batch = self._map[key] = _Batch(self.fn[name], n, self.nx, self.layout.size)
        return batch

    def evaluate(self, name: str, ts: np.ndarray, xs: np.ndarray) -> list[np.ndarray]:
        """The Function ``name`` (of ``(t, x, theta)``) at the times ``ts`` and states ``xs``
        (n, nstates): each output as an (n, its entries in column-major order) array.

        The points are evaluated in blocks of :data:`BLOCKS` points by mapped Functions
        that take ``theta`` once (not repeated per point) through CasADi's buffers (no
        conversion of the arrays)."""
        ts = np.asarray(ts, dtype=float).ravel()
        n = ts.size
        xs = np.asarray(xs, dtype=float).reshape(n, self.nx)
        f = self.fn[name]
        outs = [np.empty((n, f.nnz_out(i))) for i in range(f.n_out())]
        at = 0
        while at < n:
            size = next(b for b in BLOCKS if b <= n - at)
            self._batch(name, size)(ts[at:at + size], xs[at:at + size], self.theta,
                                    [o[at:at + size] for o in outs])
            at += size
        return outs

    def trace(self, ts: np.ndarray, xs: np.ndarray) -> dict[str, np.ndarray]:
        """The recorded signals at the states ``xs`` (n, nstates) at times ``ts``."""
        ts = np.asarray(ts, dtype=float).ravel()
        n = ts.size
        y, V, pts = self.evaluate("outputs", ts, xs)
        # each point's 6 x 3 drawing points, column by column
        pts = pts.reshape(n, 3, len(DRAWING)).transpose(0, 2, 1)
        return signals_from(y, self.idx, V.ravel(), pts)

    def monitor(self, ts: np.ndarray, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The monitored signals and their time derivatives, (n, n_monitored) each."""
        m, md = self.evaluate("monitor", ts, xs)
        return m, md

    def monitored(self, ts: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """The monitored signals alone, (n, n_monitored)."""
        return self.evaluate("monitored", ts, xs)[0]

    # ------------------------------------------------------------------ integrating
    def integrator(self, tau: tuple[float, ...], method: str, rtol: float, atol: float,
                   max_steps: int) -> ca.Function:
        """CVODES over [t0, t0 + H] with outputs at the normalized times ``tau`` (in (0, 1]);
        ``p = (theta, t0, H)``.  ``method``: "bdf" or "adams"."""
        key = (tau, method, rtol, atol, max_steps)
        if self.library is not None:  # shared by the engines of one library
            self._integrators = _INTEGRATORS.setdefault(
                (str(self.library), threading.get_ident()), {})
        if key in self._integrators:
            return self._integrators[key]
        opts = {"abstol": atol, "reltol": rtol, "max_num_steps": int(max_steps),
                "linear_multistep_method": method, "show_eval_warnings": False,
                "disable_internal_warnings": True}
        if self.backend == "C":
            T, X = ca.MX.sym("tau"), ca.MX.sym("x", self.nx)
            P = ca.MX.sym("p", self.layout.size + 2)
            theta, t0, H = P[:self.layout.size], P[self.layout.size], P[self.layout.size + 1]
            ode = H * self.fn["rhs"](t0 + H * T, X, theta)
        else:
            t, x, theta_s, f = self._sym
            T, X = ca.SX.sym("tau"), x
            P = ca.SX.sym("p", self.layout.size + 2)
            t0, H = P[self.layout.size], P[self.layout.size + 1]
            ode = H * ca.substitute(f, ca.vertcat(t, theta_s),
                                    ca.vertcat(t0 + H * T, P[:self.layout.size]))
        dae = {"t": T, "x": X, "p": P, "ode": ode}
        F = ca.integrator("cvodes", "cvodes", dae, 0.0, list(tau), opts)
        self._integrators[key] = F
        return F


def signals_from(ys: np.ndarray, idx: dict, V: np.ndarray, points: np.ndarray
                 ) -> dict[str, np.ndarray]:
    """The named signals of :data:`posforce.simulation.metrics.SIGNALS` from all outputs."""
    sig = {name: ys[:, idx[name]] for name in
           ("q", "dw", "zeta_d", "e", "lambda_h", "lambda_d", "phi", "u", "u_p", "u_f", "s")}
    sig["zeta"] = sig["e"] + sig["zeta_d"]
    sig["e_lambda"] = sig["lambda_h"] - sig["lambda_d"]
    sig["a_hat"] = ys[:, idx["a_hat"]] if "a_hat" in idx else np.zeros((len(ys), 0))
    sig["V"] = np.asarray(V, dtype=float).reshape(-1, 1)
    for m, name in enumerate(DRAWING):
        sig[f"p_{name}"] = np.asarray(points[:, m, :], dtype=float)
    if "residual" in idx:
        sig["residual"] = ys[:, idx["residual"]]
    for name in ("u_cmd", "t_sat"):  # with an actuator block (posforce.blocks.actuator)
        if name in idx:
            sig[name] = ys[:, idx[name]]
    return sig


#: engines built in this process, by their diagram's structure and thread (engine_for);
#: the most recently used :data:`ENGINES_KEPT`
_ENGINES: dict[tuple[str, int], Engine] = {}
ENGINES_KEPT = 16


def structure_key(diagram: Diagram, compiled: CompiledDiagram) -> str:
    """What an engine is built from besides its parameter values (``theta``): each block's
    law Functions as serialized (with any constant a law holds), the wiring, the case and
    the model's unknowns (which entries of ``plant_p`` V's true unknowns are).

    Raises
    ------
    NoLaw
        naming the blocks without a CasADi law.
    """
    missing = [b["name"] for b in compiled.blocks if getattr(b["sys"], "law", None) is None]
    if missing:
        raise NoLaw(", ".join(missing))
    key = hashlib.sha256()
    for b in compiled.blocks:
        law = b["sys"].law
        key.update(f"{b['name']} {b['in'].tolist()} {b['x']} {b['y']} {b['feedthrough']}\n"
                   .encode())
        for f in (law.out, law.upd, getattr(law, "jump", None)):
            key.update(f.serialize().encode() if f is not None else b"-")
    key.update(repr((compiled.order, sorted(compiled.signal_index().items(), key=str),
                     int(compiled.system.nstates), diagram.case,
                     list(diagram.model.unknown_index))).encode())
    return key.hexdigest()


def engine_for(diagram: Diagram, compiled: CompiledDiagram | None = None) -> Engine:
    """The engine of a diagram: the one built before in this thread for a diagram of the
    same structure (:func:`structure_key`), given this diagram's parameter values (nothing
    is built again), else a new one.

    Raises
    ------
    NoLaw
        naming a block without a law.
    """
    compiled = compiled or CompiledDiagram(diagram.system)
    key = (structure_key(diagram, compiled), threading.get_ident())
    eng = _ENGINES.pop(key, None)
    if eng is None:
        eng = Engine(diagram, compiled)
    else:
        eng.rebind(diagram, compiled)
    _ENGINES[key] = eng  # the most recently used last
    while len(_ENGINES) > ENGINES_KEPT:
        _ENGINES.pop(next(iter(_ENGINES)))
    return eng


__all__ = ["DRAWING", "Engine", "MONITORED", "NoLaw", "compiler", "diagram_layout",
           "engine_for", "signals_from", "structure_key"]

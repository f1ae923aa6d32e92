"""The compiled engine: one numba right-hand side for a whole block diagram.

From the interconnected system's connection map and the blocks' declared
feedthrough (the schedule :class:`~posforce.simulation.evaluate.CompiledDiagram`
computes), :func:`compiled_engine` writes one module into the cache directory of
the generated code: a right-hand side that calls every block's compiled kernel
(:mod:`posforce.blocks.kernels`) in schedule order, an output function of all
block outputs, the tracing of the recorded signals (with the Lyapunov function and
the drawing points) and the compiled Dormand-Prince integrator
(:mod:`posforce.simulation.engine_rk45`), each ``njit(cache=True)``.  The file's
name is a hash of its text, so numba's cache beside it is reused by every later
process and invalidated by any change of the diagram's structure, a block or the
model.  Parameter values are arguments (the blocks' ``kernel_pack`` of the merged
python-control parameters), not constants: new gains do not recompile.

A diagram with a block that has no kernel (a user's own Python block) has no
compiled engine: :func:`compiled_engine` raises :class:`NoKernel` naming it.
"""

from __future__ import annotations

import hashlib
import inspect
import textwrap

import numpy as np

from ..blocks.kernels import kernels
from ..derivation import codegen
from . import engine_rk45
from .diagram import Diagram
from .evaluate import CompiledDiagram

#: the drawing points the tracer records (names of the model's ``drawing`` outputs)
DRAWING = ("centre", "base", "hinge", "tip", "wheel_left", "wheel_right")


class NoKernel(Exception):
    """A block of the diagram has no compiled kernel (its name is the message)."""


def _ref(func) -> tuple[str, str]:
    py = getattr(func, "py_func", None)
    if py is None:
        raise TypeError(f"{func!r} is not a numba dispatcher")
    return py.__module__, py.__name__


def _gather(idx: np.ndarray, name: str, consts: list[str]) -> str:
    """Source of ``y[idx]``: a slice where the indices are a run, else a constant array."""
    if idx.size == 0:
        return "EMPTY"
    if np.all(np.diff(idx) == 1):
        return f"y[{int(idx[0])}:{int(idx[-1]) + 1}]"
    consts.append(f"{name} = np.array({idx.tolist()!r}, dtype=np.int64)")
    return f"y[{name}]"


def engine_source(diagram: Diagram, compiled: CompiledDiagram) -> tuple[str, list]:
    """The engine module's text and the blocks' ``pack`` functions (system order)."""
    subs = compiled.system.syslist
    missing = [s.name for s in subs if getattr(s, "kernel", None) is None]
    if missing:
        raise NoKernel(", ".join(missing))
    imports: dict[tuple[str, str], str] = {}

    def alias(func, key: tuple[str, str] | None = None) -> str:
        key = key or _ref(func)
        if key not in imports:
            imports[key] = f"k{len(imports)}_{key[1]}"
        return imports[key]

    consts: list[str] = []

    def block_lines(order: list[int], with_updates: bool) -> list[str]:
        lines, updates = [], []
        for i in order:
            b = compiled.blocks[i]
            out, upd, _ = b["sys"].kernel
            xs = b["x"]
            xv = f"x[{xs.start}:{xs.stop}]" if xs.stop > xs.start else "EMPTY"
            uv = _gather(b["in"], f"IN{i}", consts)
            u = f"np.ascontiguousarray({uv})" if uv != "EMPTY" else "EMPTY"
            ys = b["y"]
            u_out = u if b["feedthrough"] else "EMPTY"
            lines.append(f"    y[{ys.start}:{ys.stop}] = {alias(out)}(t, {xv}, {u_out}, P[{i}])")
            if with_updates and upd is not None:
                updates.append(f"    dx[{xs.start}:{xs.stop}] = {alias(upd)}(t, {xv}, {u}, P[{i}])")
        return lines + ([f"    dx = np.empty({compiled.system.nstates})"] + updates
                        if with_updates else [])

    rhs = (["def rhs(t, x, P):", f"    y = np.empty({compiled.n_outputs})"]
           + block_lines(compiled.rhs_order, True) + ["    return dx"])
    outputs = (["def outputs(t, x, P):", f"    y = np.empty({compiled.n_outputs})"]
               + block_lines(compiled.order, False) + ["    return y"])

    # the tracer: all outputs, V of (27)/(37) with the true model, the drawing points
    idx = compiled.signal_index()
    kern = kernels(diagram.model)
    lyap = alias(kern.lyapunov_at)
    drawing = alias(None, (diagram.model.jit.__name__, "drawing"))
    adaptive = "a_hat" in idx
    q_i, s_i, e_i = (idx[k] for k in ("q", "s", "e"))
    a_i = idx["a_hat"] if adaptive else np.zeros(0, dtype=int)
    trace = [
        "def trace(ts, xs, P, Kp, a_true, Gamma_inv, p):",
        "    n = ts.shape[0]",
        f"    Y = np.empty((n, {compiled.n_outputs}))",
        "    V = np.empty(n)",
        f"    pts = np.empty((n, {len(DRAWING)}, 3))",
        "    for j in range(n):",
        "        y = outputs(ts[j], np.ascontiguousarray(xs[j]), P)",
        "        Y[j] = y",
        f"        q = np.ascontiguousarray({_gather(q_i, 'TQ', consts)})",
        f"        at = {_gather(a_i, 'TA', consts)} - a_true" if adaptive else
        "        at = np.zeros(0)",
        f"        V[j] = {lyap}(q, np.ascontiguousarray({_gather(s_i, 'TS', consts)}), "
        f"np.ascontiguousarray({_gather(e_i, 'TE', consts)}), Kp, at, Gamma_inv, p)",
        f"        points = {drawing}(q, p)",
        f"        for m in range({len(DRAWING)}):",
        "            pts[j, m] = points[m]",
        "    return Y, V, pts",
    ]
    T = engine_rk45.TABLEAU
    rk = [f"TABLEAU_{k} = np.array({v.tolist()!r}, dtype=np.float64)" for k, v in T.items()]
    rk += [f"{k} = {getattr(engine_rk45, k)!r}" for k in
           ("RUNNING", "DONE", "STEP_TOO_SMALL", "DIVERGED", "BUDGET", "SAFETY", "MIN_FACTOR",
            "MAX_FACTOR", "ERROR_EXPONENT", "INITIAL_ORDER")]
    rk_src = []
    for func in engine_rk45.TEMPLATES:
        rk_src += ["", "", textwrap.dedent(inspect.getsource(func)),
                   f"{func.__name__} = njit(cache=True)({func.__name__})"]

    head = ['"""Generated by posforce.simulation.engine -- do not edit.', "",
            f"Diagram {compiled.system.name}: blocks "
            f"{', '.join(compiled.blocks[i]['name'] for i in compiled.order)}.", '"""', "",
            "import numpy as np", "from numba import njit", ""]
    head += [f"from {m} import {n} as {a}" for (m, n), a in imports.items()]
    text = "\n".join(
        head + ["", "EMPTY = np.zeros(0)"] + consts + rk + ["", ""] + rhs
        + ["", "", "rhs = njit(cache=True)(rhs)", "", ""] + outputs
        + ["", "", "outputs = njit(cache=True)(outputs)", "", ""] + trace
        + ["", "", "trace = njit(cache=True)(trace)"] + rk_src) + "\n"
    packs = [s.kernel[2] for s in subs]
    return text, packs


class CompiledEngine:
    """The compiled engine of one diagram (see the module docstring).

    Attributes
    ----------
    module : the generated, compiled module (``rhs``, ``outputs``, ``trace``,
        ``rk45_advance``, ``rk45_initial_step``).
    P : the blocks' kernel parameters (system order), from the merged parameters.
    nfev : right-hand-side evaluations through :meth:`rhs` and the integrator.
    """

    def __init__(self, diagram: Diagram, compiled: CompiledDiagram):
        from ..blocks.ports import as_matrix

        self.diagram = diagram
        self.compiled = compiled
        text, packs = engine_source(diagram, compiled)
        digest = hashlib.sha256(text.encode()).hexdigest()[:20]
        path = codegen.cache_dir() / f"engine_{digest}.py"
        if not path.exists() or path.read_text() != text:
            codegen.write_atomically(path, text)
        self.path = path
        self.module = codegen.load_module(path)
        self.P = tuple(pack(compiled.params) for pack in packs)
        self.nfev = 0
        self.budget = np.inf
        g = diagram.scenario.gains
        na = len(diagram.a_true)
        self._trace_args = (
            np.ascontiguousarray(as_matrix(g.Kp, 3), dtype=np.float64),
            np.ascontiguousarray(diagram.a_true, dtype=np.float64),
            np.ascontiguousarray(np.linalg.inv(as_matrix(g.Gamma, na)) if na
                                 else np.zeros((0, 0)), dtype=np.float64),
            np.ascontiguousarray(diagram.model.p, dtype=np.float64))
        self.idx = compiled.signal_index()

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """The state derivative (for scipy's solvers; counts evaluations)."""
        from ..errors import BudgetExceeded

        self.nfev += 1
        if self.nfev > self.budget:
            raise BudgetExceeded(f"more than {self.budget:.0f} right-hand-side evaluations "
                                 f"at t = {t:.6g} s")
        return self.module.rhs(float(t), np.ascontiguousarray(x, dtype=np.float64), self.P)

    def outputs(self, t: float, x: np.ndarray) -> np.ndarray:
        """All blocks' outputs (system order) at (t, x)."""
        return self.module.outputs(float(t), np.ascontiguousarray(x, dtype=np.float64), self.P)

    def trace(self, ts: np.ndarray, xs: np.ndarray) -> dict[str, np.ndarray]:
        """The recorded signals at the states ``xs`` (n, nstates) at times ``ts``."""
        ts = np.ascontiguousarray(ts, dtype=np.float64)
        xs = np.ascontiguousarray(np.reshape(xs, (len(ts), -1)), dtype=np.float64)
        ys, V, pts = self.module.trace(ts, xs, self.P, *self._trace_args)
        return signals_from(ys, self.idx, V, pts)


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
    return sig


def compiled_engine(diagram: Diagram, compiled: CompiledDiagram | None = None
                    ) -> CompiledEngine:
    """The compiled engine of a diagram (raises :class:`NoKernel` naming a block without one)."""
    return CompiledEngine(diagram, compiled or CompiledDiagram(diagram.system))


__all__ = ["CompiledEngine", "DRAWING", "NoKernel", "compiled_engine", "engine_source",
           "signals_from"]

"""The compiled engine: one numba right-hand side for a whole block diagram.

From the interconnected system's connection map and the blocks' declared
feedthrough (the schedule :class:`~posforce.simulation.evaluate.CompiledDiagram`
computes), :func:`compiled_engine` writes one module into the cache directory of
the generated code: a right-hand side that calls every block's compiled kernel
(:mod:`posforce.blocks.kernels`) in schedule order, an output function of all
block outputs, the tracing of the recorded signals (with the Lyapunov function and
the drawing points) and the compiled integrators, Dormand-Prince
(:mod:`posforce.simulation.engine_rk45`) and BDF (:mod:`posforce.simulation.engine_bdf`),
each ``njit(cache=True)``.  Nothing in
the right-hand side allocates: every kernel writes into the array it is given (a
block's outputs into the engine's work array ``W``, its state derivative into
``dx``), with the blocks' own work arrays in their parameter tuples, which
``unpack(theta)`` builds once per integration chunk.  The file's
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
from ..derivation import cache, codegen
from . import engine_bdf, engine_rk45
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
    line = f"{name} = np.array({idx.tolist()!r}, dtype=np.int64)"
    if line not in consts:  # the rhs and the output function gather the same inputs
        consts.append(line)
    return f"y[{name}]"


class ParameterLayout:
    """Where the blocks' parameters live: floats in one flat array, the rest in the text.

    A block's ``pack(params)`` is a tuple of port bounds, flags, index arrays and
    float arrays or scalars (gains, the model's parameter vector, the plant's memo
    and the reference's warm start).  The float data of all blocks is laid end to end
    in ``theta`` (float64); the engine's text rebuilds each block's tuple from views
    of ``theta`` and from the structure, written as literals and constant arrays:
    ``source[i]`` is block i's tuple as source.  A call from Python then passes two
    flat arrays (no nested tuple to type), and new gains are new values in ``theta``,
    not a new text (no recompilation).
    """

    def __init__(self, packs: list[tuple], consts: list[str]):
        self.size = 0
        self._consts = consts
        self._const_names: dict[str, str] = {}
        self.source = [self._walk(P) for P in packs]
        self.structure = self._structure(packs)

    def _walk(self, item) -> str:
        if isinstance(item, tuple):
            return "(" + "".join(f"{self._walk(v)}, " for v in item) + ")"
        if isinstance(item, (bool, np.bool_)):
            return repr(bool(item))
        if isinstance(item, (int, np.integer)):
            return repr(int(item))
        if isinstance(item, (float, np.floating)):
            self.size += 1
            return f"theta[{self.size - 1}]"
        if isinstance(item, np.ndarray) and item.dtype == np.float64:
            a, self.size = self.size, self.size + item.size
            view = f"theta[{a}:{self.size}]"
            return view if item.ndim == 1 else f"{view}.reshape({item.shape!r})"
        if isinstance(item, np.ndarray) and item.dtype.kind in "iub":
            text = f"np.array({item.tolist()!r}, dtype=np.{item.dtype.name})"
            if text not in self._const_names:
                self._const_names[text] = f"S{len(self._const_names)}"
                self._consts.append(f"{self._const_names[text]} = {text}")
            return self._const_names[text]
        raise TypeError(f"a kernel parameter of type {type(item).__name__} "
                        f"({getattr(item, 'dtype', '')}) has no place in the engine")

    @staticmethod
    def _structure(packs) -> list:
        """Everything but the float values: what a new ``theta`` must not change."""

        def shape(item):
            if isinstance(item, tuple):
                return tuple(shape(v) for v in item)
            if isinstance(item, np.ndarray):
                if item.dtype == np.float64:
                    return ("f64", item.shape)
                return (item.dtype.name, item.shape, item.tobytes())
            if isinstance(item, (float, np.floating)):
                return "float"
            return (type(item).__name__, item)

        return [shape(P) for P in packs]

    def theta(self, packs: list[tuple]) -> np.ndarray:
        """The flat array of the float data of ``packs`` (of the same structure)."""
        if self._structure(packs) != self.structure:
            raise ValueError("the blocks' parameters changed structure (a shape, a flag "
                             "or an index): build a new engine")
        out: list[np.ndarray] = []

        def walk(item):
            if isinstance(item, tuple):
                for v in item:
                    walk(v)
            elif isinstance(item, np.ndarray) and item.dtype == np.float64:
                out.append(item.ravel())
            elif isinstance(item, (float, np.floating)) and not isinstance(item, bool):
                out.append(np.array([float(item)]))

        for P in packs:
            walk(P)
        theta = np.concatenate(out) if out else np.zeros(0)
        assert theta.size == self.size
        return np.ascontiguousarray(theta, dtype=np.float64)


def parameter_layout(packs: list[tuple], consts: list[str]) -> ParameterLayout:
    """The :class:`ParameterLayout` of the blocks' parameter tuples (constants go to
    ``consts``, as source lines)."""
    return ParameterLayout(packs, consts)


def engine_source(diagram: Diagram, compiled: CompiledDiagram
                  ) -> tuple[str, list, ParameterLayout]:
    """The engine module's text, the blocks' ``pack`` functions (system order) and the
    layout of their parameters in the flat array ``theta``."""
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
    # the work array W: all outputs y first, then the inputs of each block whose inputs
    # are not one run of y, gathered
    inputs_at: dict[int, int] = {}
    work_size = compiled.n_outputs
    for i, b in enumerate(compiled.blocks):
        if _gather(b["in"], f"IN{i}", consts).startswith("y[IN"):
            inputs_at[i] = work_size
            work_size += b["in"].size

    def gather(i: int) -> tuple[list[str], str]:
        """Lines that gather block i's inputs from y, and the array that holds them."""
        src = _gather(compiled.blocks[i]["in"], f"IN{i}", consts)
        if i not in inputs_at:
            return [], src
        a, n = inputs_at[i], compiled.blocks[i]["in"].size
        return ([f"    u{i} = W[{a}:{a + n}]", f"    for j in range({n}):",
                 f"        u{i}[j] = {src[:-1]}[j]]"], f"u{i}")

    def block_lines(order: list[int], with_updates: bool) -> list[str]:
        lines, updates = [], []
        for i in order:
            b = compiled.blocks[i]
            out, upd, _ = b["sys"].kernel
            xs = b["x"]
            xv = f"x[{xs.start}:{xs.stop}]" if xs.stop > xs.start else "EMPTY"
            pre, u = gather(i)
            lines += pre
            ys = b["y"]
            u_out = u if b["feedthrough"] else "EMPTY"
            lines.append(f"    {alias(out)}(t, {xv}, {u_out}, P{i}, y[{ys.start}:{ys.stop}])")
            if with_updates and upd is not None:
                updates.append(f"    {alias(upd)}(t, {xv}, {u}, P{i}, dx[{xs.start}:{xs.stop}])")
        return lines + updates

    # the blocks' parameters: floats are views of the flat array theta, the structure
    # (port bounds, index arrays, flags, shapes) is written into the text; unpack builds
    # the blocks' tuples once (a reshape costs more than a small kernel's arithmetic)
    packs = [s.kernel[2] for s in subs]
    layout = parameter_layout([pack(compiled.params) for pack in packs], consts)
    n_blocks = len(subs)
    everyone = ", ".join(f"P{i}" for i in range(n_blocks)) + ("," if n_blocks == 1 else "")
    unpack = (["def unpack(theta):"] + [f"    P{i} = {layout.source[i]}" for i in range(n_blocks)]
              + [f"    return ({everyone})"])
    n_x = compiled.system.nstates
    rhs = (["def rhs_into(t, x, PP, W, dx):", f"    {everyone} = PP",
            f"    y = W[0:{compiled.n_outputs}]"]
           + block_lines(compiled.rhs_order, True)
           + ["", "", "rhs_into = njit(cache=True, _nrt=False)(rhs_into)", "", "",
              "def rhs(t, x, theta, W):", f"    dx = np.empty({n_x})",
              "    rhs_into(t, x, unpack(theta), W, dx)", "    return dx"])
    outputs = (["def outputs_into(t, x, PP, W):", f"    {everyone} = PP",
                f"    y = W[0:{compiled.n_outputs}]"]
               + block_lines(compiled.order, False)
               + ["", "", "outputs_into = njit(cache=True, _nrt=False)(outputs_into)", "", "",
                  "def outputs(t, x, theta, W):",
                  "    outputs_into(t, x, unpack(theta), W)",
                  f"    return W[0:{compiled.n_outputs}].copy()"])

    # the tracer: all outputs, V of (27)/(37) with the true model, the drawing points
    idx = compiled.signal_index()
    kern = kernels(diagram.model)
    lyap = alias(kern.lyapunov_at)
    drawing = alias(None, (diagram.model.jit.__name__, "drawing"))
    adaptive = "a_hat" in idx
    q_i, s_i, e_i = (idx[k] for k in ("q", "s", "e"))
    a_i = idx["a_hat"] if adaptive else np.zeros(0, dtype=int)
    trace = [
        "def trace(ts, xs, theta, W, Kp, a_true, Gamma_inv, p):",
        "    PP = unpack(theta)",
        "    n = ts.shape[0]",
        f"    Y = np.empty((n, {compiled.n_outputs}))",
        "    V = np.empty(n)",
        f"    pts = np.empty((n, {len(DRAWING)}, 3))",
        "    for j in range(n):",
        "        outputs_into(ts[j], np.ascontiguousarray(xs[j]), PP, W)",
        f"        y = W[0:{compiled.n_outputs}]",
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
    advance = [
        "def advance(state, y, f, K, t_bound, t_stop, max_steps, rtol, atol, max_state, budget,",
        "            theta, W, grid, out_y, peak_t, peak_y):",
        '    """rk45_advance with the blocks\' tuples unpacked once per chunk."""',
        "    return rk45_advance(state, y, f, K, t_bound, t_stop, max_steps, rtol, atol,",
        "                        max_state, budget, unpack(theta), W, grid, out_y, peak_t,",
        "                        peak_y)",
    ]
    advance_bdf = [
        "def advance_bdf(state, y, f, K, M, t_bound, t_stop, max_steps, rtol, atol, max_state,",
        "                budget, theta, W, grid, out_y, peak_t, peak_y):",
        '    """bdf_advance with the blocks\' tuples unpacked once per chunk."""',
        "    return bdf_advance(state, y, f, K, M, t_bound, t_stop, max_steps, rtol, atol,",
        "                       max_state, budget, unpack(theta), W, grid, out_y, peak_t,",
        "                       peak_y)",
    ]
    T = engine_rk45.TABLEAU
    rk = [f"TABLEAU_{k} = np.array({v.tolist()!r}, dtype=np.float64)" for k, v in T.items()]
    rk += [f"{k} = {getattr(engine_rk45, k)!r}" for k in
           ("RUNNING", "DONE", "STEP_TOO_SMALL", "DIVERGED", "BUDGET", "SAFETY", "MIN_FACTOR",
            "MAX_FACTOR", "ERROR_EXPONENT", "INITIAL_ORDER", "K_ROWS")]
    rk += [f"BDF_{k} = np.array({v.tolist()!r}, dtype=np.float64)"
           for k, v in engine_bdf.BDF_COEFFICIENTS.items()]
    rk += [f"{k} = {getattr(engine_bdf, k)!r}" for k in
           ("MAX_ORDER", "NEWTON_MAXITER", "BDF_MIN_FACTOR", "BDF_MAX_FACTOR", "EPS",
            "NUM_JAC_DIFF_REJECT", "NUM_JAC_DIFF_SMALL", "NUM_JAC_DIFF_BIG",
            "NUM_JAC_MIN_FACTOR", "NUM_JAC_FACTOR_INCREASE", "NUM_JAC_FACTOR_DECREASE",
            "BDF_K_ROWS", "BDF_M_ROWS", "BDF_STATE_SIZE")]
    rk_src = []
    for func in engine_rk45.TEMPLATES + engine_bdf.TEMPLATES:
        inline = ", inline='always'" if func.__name__ in engine_bdf.INLINE else ""
        rk_src += ["", "", textwrap.dedent(inspect.getsource(func)),
                   f"{func.__name__} = njit(cache=True, _nrt=False{inline})({func.__name__})"]

    head = ['"""Generated by posforce.simulation.engine -- do not edit.', "",
            f"Diagram {compiled.system.name}: blocks "
            f"{', '.join(compiled.blocks[i]['name'] for i in compiled.order)}.", '"""', "",
            "import numpy as np", "from numba import njit", ""]
    head += [f"from {m} import {n} as {a}" for (m, n), a in imports.items()]
    text = "\n".join(
        head + ["", "EMPTY = np.zeros(0)", f"WORK_SIZE = {work_size}"] + consts + rk
        + ["", ""] + unpack + ["", "", "unpack = njit(cache=True)(unpack)", "", ""] + rhs
        + ["", "", "rhs = njit(cache=True)(rhs)", "", ""] + outputs
        + ["", "", "outputs = njit(cache=True)(outputs)", "", ""] + trace
        + ["", "", "trace = njit(cache=True)(trace)"] + rk_src
        + ["", ""] + advance + ["", "", "advance = njit(cache=True)(advance)"]
        + ["", ""] + advance_bdf + ["", "", "advance_bdf = njit(cache=True)(advance_bdf)"]) + "\n"
    return text, packs, layout


class CompiledEngine:
    """The compiled engine of one diagram (see the module docstring).

    Attributes
    ----------
    module : the generated, compiled module (``unpack``, ``rhs_into``, ``rhs``,
        ``outputs``, ``trace``, ``rk45_advance``, ``advance``, ``bdf_advance``,
        ``advance_bdf``).
    theta : the float data of the blocks' kernel parameters, flat (see
        :class:`ParameterLayout`); :meth:`set_params` refills it.
    nfev : right-hand-side evaluations through :meth:`rhs` and the integrator.
    """

    def __init__(self, diagram: Diagram, compiled: CompiledDiagram):
        from ..blocks.ports import as_matrix

        self.diagram = diagram
        self.compiled = compiled
        text, packs, layout = engine_source(diagram, compiled)
        digest = hashlib.sha256(text.encode()).hexdigest()[:20]
        path = codegen.cache_dir() / f"engine_{digest}.py"
        if not path.exists() or path.read_text() != text:
            cache.write_generated(path, text)
        self.path = path
        self.module = cache.load_generated(path)
        self._packs = packs
        self.layout = layout
        self.theta = layout.theta([pack(compiled.params) for pack in packs])
        self._rhs = self.module.rhs
        #: the engine's work array: all block outputs, then the gathered inputs
        self.work = np.zeros(self.module.WORK_SIZE)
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

    def set_params(self, params: dict) -> None:
        """New parameter values (python-control's names, e.g. ``force_Kf``), merged over
        the diagram's: only ``theta`` changes, nothing is compiled again.

        Raises
        ------
        ValueError
            if a value changes the structure (a shape), which needs a new engine.
        """
        merged = dict(self.compiled.params, **params)
        self.theta = self.layout.theta([pack(merged) for pack in self._packs])

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """The state derivative (for scipy's solvers; counts evaluations)."""
        self.nfev += 1
        if self.nfev > self.budget:
            from ..errors import BudgetExceeded

            raise BudgetExceeded(f"more than {self.budget:.0f} right-hand-side evaluations "
                                 f"at t = {t:.6g} s")
        if x.dtype != np.float64 or not x.flags.c_contiguous:
            x = np.ascontiguousarray(x, dtype=np.float64)
        return self._rhs(float(t), x, self.theta, self.work)

    def outputs(self, t: float, x: np.ndarray) -> np.ndarray:
        """All blocks' outputs (system order) at (t, x)."""
        return self.module.outputs(float(t), np.ascontiguousarray(x, dtype=np.float64),
                                   self.theta, self.work)

    def trace(self, ts: np.ndarray, xs: np.ndarray) -> dict[str, np.ndarray]:
        """The recorded signals at the states ``xs`` (n, nstates) at times ``ts``."""
        ts = np.ascontiguousarray(ts, dtype=np.float64)
        xs = np.ascontiguousarray(np.reshape(xs, (len(ts), -1)), dtype=np.float64)
        ys, V, pts = self.module.trace(ts, xs, self.theta, self.work, *self._trace_args)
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


__all__ = ["CompiledEngine", "DRAWING", "NoKernel", "ParameterLayout", "compiled_engine",
           "engine_source", "parameter_layout", "signals_from"]

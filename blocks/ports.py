"""Port and parameter helpers shared by the blocks; a block is a ``control.nlsys`` over
``casadi.Function`` laws.

A block declares its ports once, as :class:`Ports` (vector signals are ``name[i]``),
and its parameters once, as a :class:`ParamLayout` (python-control's parameter names
and shapes): its laws read inputs through the named slices (``u[inp["q"]]``) and
parameters by name, never through literal offsets.  Every block's law is a
``casadi.Function`` of ``(t, x, u, p)`` (``p`` the block's parameters laid end to end
by its layout); the block's ``updfcn``/``outfcn`` evaluate those Functions, and the
engine (:mod:`posforce.simulation.engine`) composes the same Functions into one.
"""

from __future__ import annotations

import casadi as ca
import control as ct
import numpy as np


def vec(name: str, n: int) -> list[str]:
    """``['name[0]', ..., 'name[n-1]']``."""
    return [f"{name}[{i}]" for i in range(n)]


class Ports:
    """An ordered declaration of vector ports, ``Ports(("q", 7), ("dw", 4), ...)``.

    ``ports["q"]`` is the slice of ``q`` in the concatenated vector, ``ports.labels``
    the signal names (``q[0]``, ..., ``dw[3]``, ...) and ``ports.size`` its length.
    Ports of size 0 are allowed (they take no room).
    """

    def __init__(self, *declaration: tuple[str, int]) -> None:
        self.slices: dict[str, slice] = {}
        self.labels: list[str] = []
        offset = 0
        for name, n in declaration:
            if name in self.slices:
                raise ValueError(f"port {name!r} declared twice")
            n = int(n)
            self.slices[name] = slice(offset, offset + n)
            self.labels += vec(name, n)
            offset += n
        self.size = offset

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def __contains__(self, name: object) -> bool:
        return name in self.slices

    def __iter__(self):
        return iter(self.slices)

    def split(self, v) -> dict:
        """The ports of the vector ``v`` (numeric or symbolic) by name."""
        return {name: v[s] for name, s in self.slices.items()}

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}[{s.stop - s.start}]" for k, s in self.slices.items())
        return f"Ports({inner})"


class ParamLayout:
    """A block's parameters laid end to end in one vector, by name and shape.

    ``ParamLayout(("pos_Kp", (3, 3)), ("pos_model_p", (13,)))``: matrices row-major.
    :meth:`flat` is the numeric vector of a python-control parameter dict,
    :meth:`symbols` the named (reshaped) pieces of a symbolic vector.
    """

    def __init__(self, *declaration: tuple[str, tuple[int, ...]]) -> None:
        self.shapes: dict[str, tuple[int, ...]] = {}
        self.slices: dict[str, slice] = {}
        offset = 0
        for name, shape in declaration:
            shape = tuple(int(n) for n in shape)
            size = int(np.prod(shape)) if shape else 1
            self.shapes[name] = shape
            self.slices[name] = slice(offset, offset + size)
            offset += size
        self.size = offset

    def flat(self, params: dict) -> np.ndarray:
        """The parameter vector of ``params`` (ValueError naming a value of another shape)."""
        out = np.empty(self.size)
        for name, shape in self.shapes.items():
            value = np.asarray(params[name], dtype=float)
            size = self.slices[name].stop - self.slices[name].start
            if value.size != size:
                raise ValueError(f"parameter {name}: {value.size} values, expected shape "
                                 f"{shape}")
            out[self.slices[name]] = value.ravel()
        return out

    def symbols(self, p) -> dict:
        """The named parameters of the symbolic (or numeric) vector ``p``, reshaped."""
        out = {}
        for name, shape in self.shapes.items():
            piece = p[self.slices[name]]
            if len(shape) == 2:
                piece = ca.reshape(piece, shape[1], shape[0]).T  # row-major
            out[name] = piece
        return out


class Law:
    """A block's laws as ``casadi.Function``: ``out(t, x, u, p) -> y`` and, with states,
    ``upd(t, x, u, p) -> dx``, with ``p`` laid out by ``layout``; optionally
    ``jump(t, x, u, p) -> x+``, the state's reset at a sample instant of a sampled-data
    loop (:mod:`posforce.simulation.sampled`; ``u`` the inputs before the reset)."""

    def __init__(self, out: ca.Function, upd: ca.Function | None, layout: ParamLayout,
                 jump: ca.Function | None = None):
        self.out, self.upd, self.layout, self.jump = out, upd, layout, jump

    @classmethod
    def build(cls, name: str, nx: int, nu: int, layout: ParamLayout, out_expr, upd_expr=None,
              jump_expr=None) -> Law:
        """The Functions of the expressions ``out_expr(t, x, u, P)`` (and ``upd_expr``,
        ``jump_expr``) on SX symbols, ``P`` the named parameters
        (:meth:`ParamLayout.symbols`)."""
        t, x, u = ca.SX.sym("t"), ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        p = ca.SX.sym("p", layout.size)
        P = layout.symbols(p)
        args, names = [t, x, u, p], ["t", "x", "u", "p"]
        out = ca.Function(f"{name}_out", args, [ca.vec(out_expr(t, x, u, P))], names, ["y"])
        upd = None
        if upd_expr is not None:
            upd = ca.Function(f"{name}_upd", args, [ca.vec(upd_expr(t, x, u, P))], names,
                              ["dx"])
        jump = None
        if jump_expr is not None:
            jump = ca.Function(f"{name}_jump", args, [ca.vec(jump_expr(t, x, u, P))], names,
                               ["x_plus"])
        return cls(out, upd, layout, jump)


def _numeric(value) -> np.ndarray:
    return np.asarray(value, dtype=float).ravel()


def block(
    law: Law,
    *,
    name: str,
    inputs: list[str],
    outputs: list[str],
    states: list[str] | int | None = None,
    params: dict | None = None,
    feedthrough: bool,
) -> ct.NonlinearIOSystem:
    """A ``control.nlsys`` whose update and output functions evaluate the block's ``law``.

    ``feedthrough`` is what the diagram evaluator (:mod:`posforce.simulation.evaluate`) uses
    to order the blocks; a block declared without feedthrough must compute its
    outputs from (t, x) only.  The engine composes ``sys.law`` (:class:`Law`) of every
    block into one Function.
    """
    layout = law.layout

    def outfcn(t, x, u, params):
        return _numeric(law.out(float(t), _numeric(x), _numeric(u), layout.flat(params)))

    updfcn = None
    if law.upd is not None:
        def updfcn(t, x, u, params):
            return _numeric(law.upd(float(t), _numeric(x), _numeric(u), layout.flat(params)))

    kwargs = {"states": states} if updfcn is not None else {}
    sys = ct.nlsys(updfcn, outfcn, inputs=inputs, outputs=outputs, params=params or {},
                   name=name, **kwargs)
    sys.feedthrough = feedthrough
    sys.law = law
    return sys


def as_matrix(value, n: int) -> np.ndarray:
    """Scalar -> value * I_n, 1-D -> diag, 2-D -> as is."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr) * np.eye(n)
    if arr.ndim == 1:
        return np.diag(arr)
    return arr


def index(idx) -> slice | np.ndarray:
    """A slice for a contiguous run of indices (a view, cheaper than fancy indexing)."""
    arr = np.asarray(idx, dtype=int)
    if arr.size and np.all(np.diff(arr) == 1):
        return slice(int(arr[0]), int(arr[-1]) + 1)
    return arr


def f64(value) -> np.ndarray:
    """A C-contiguous float64 array."""
    return np.ascontiguousarray(value, dtype=np.float64)





def spd_solve(A, B):
    """X with A X = B for a symmetric positive definite A (LDL^T without pivoting, on
    CasADi expressions or numbers): a fraction of the expressions of ``casadi.solve``'s
    symbolic QR, and stable for the inertia matrices it is used on."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d = d - L[j][k] * L[j][k] * D[k]
        D[j] = d
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v = v - L[i][k] * L[j][k] * D[k]
            L[i][j] = v / d
    cols = []
    for c in range(B.shape[1]):
        y = [None] * n
        for i in range(n):
            v = B[i, c]
            for k in range(i):
                v = v - L[i][k] * y[k]
            y[i] = v
        z = [y[i] / D[i] for i in range(n)]
        x = [None] * n
        for i in reversed(range(n)):
            v = z[i]
            for k in range(i + 1, n):
                v = v - L[k][i] * x[k]
            x[i] = v
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)
__all__ = ["Law", "ParamLayout", "Ports", "as_matrix", "block", "f64", "index", "spd_solve", "vec"]

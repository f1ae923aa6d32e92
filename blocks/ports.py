"""Port helpers shared by the blocks: vector signals are ``name[i]``, ports are named slices.

A block declares its ports once, as :class:`Ports`; its functions read their inputs
through the slices computed from that declaration (``u[inp["q"]]``), never through
literal offsets, so changing a port list cannot silently shift another.
"""

from __future__ import annotations

import control as ct
import numpy as np
from numba import njit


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

    def bounds(self) -> tuple[tuple[int, int], ...]:
        """(start, stop) of every port in declaration order: how a compiled kernel
        (:mod:`posforce.blocks.kernels`) receives the slices, unpacked by port name."""
        return tuple((s.start, s.stop) for s in self.slices.values())

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}[{s.stop - s.start}]" for k, s in self.slices.items())
        return f"Ports({inner})"


def block(
    updfcn,
    outfcn,
    *,
    name: str,
    inputs: list[str],
    outputs: list[str],
    states: list[str] | int | None = None,
    params: dict | None = None,
    feedthrough: bool,
    kernel: tuple | None = None,
) -> ct.NonlinearIOSystem:
    """A ``control.nlsys`` that also declares whether its outputs depend on its inputs.

    ``feedthrough`` is what the diagram evaluator (:mod:`posforce.simulation.evaluate`) uses
    to order the blocks; a block declared without feedthrough must compute its
    outputs from (t, x) only.  ``kernel = (out, upd, pack)``: the block's compiled
    kernels ``out(t, x, u, P, y)`` and ``upd(t, x, u, P, dx)`` (None without states),
    which write the outputs into ``y`` (the state derivative into ``dx``) and which its
    own ``outfcn``/``updfcn`` call with fresh arrays, and ``pack(params) -> P`` (see
    :mod:`posforce.blocks.kernels`); the compiled engine runs only blocks that have one.
    """
    kwargs = {"states": states} if updfcn is not None else {}
    sys = ct.nlsys(updfcn, outfcn, inputs=inputs, outputs=outputs, params=params or {},
                   name=name, **kwargs)
    sys.feedthrough = feedthrough
    sys.kernel = kernel
    return sys


@njit(cache=True, _nrt=False)
def state_out(t, x, u, P, y):
    """The output kernel of a block whose output is its state (adaptation, sensor)."""
    for i in range(x.shape[0]):
        y[i] = x[i]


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
    """A C-contiguous float64 array (what the compiled kernels are specialized for)."""
    return np.ascontiguousarray(value, dtype=np.float64)

"""How the diagram is evaluated: a compiled schedule over a ``control.InterconnectedSystem``.

python-control's own evaluation of an interconnected system iterates every
block's output function (feedthrough depth + 2) times per right-hand-side
call.  :class:`CompiledDiagram` reads the same system's connection map once,
orders the blocks by their declared feedthrough (``block.feedthrough``, see
:func:`blocks.signals.block`) and then evaluates each block's output function
exactly once per call, gathering its inputs with precomputed index arrays.
The blocks' own ``updfcn``/``outfcn`` are called with the same merged
parameter dict python-control would pass, so both paths compute the same
numbers.
"""

from __future__ import annotations

import numpy as np
import control as ct


class AlgebraicLoopError(ValueError):
    """The declared feedthrough of the blocks forms a cycle."""


class CompiledDiagram:
    """Evaluation schedule of an interconnected system.

    Parameters
    ----------
    system : the interconnected system (its blocks are evaluated, not copied).
    params : parameter overrides, merged over the blocks' own parameters.
    """

    def __init__(self, system: ct.InterconnectedSystem, params: dict | None = None):
        self.system = system
        subs = system.syslist
        cmap = np.asarray(system.connect_map)
        if not np.all(np.isin(cmap, (0.0, 1.0))) or np.any(cmap.sum(axis=1) > 1):
            raise ValueError("only unit, single-source connections are supported")
        merged: dict = {}
        for sub in subs:
            merged.update(sub.params)
        merged.update(system.params)
        merged.update(params or {})
        self.params = merged
        self.n_outputs = int(sum(s.noutputs for s in subs))
        src = np.where(cmap.sum(axis=1) > 0, cmap.argmax(axis=1), -1)
        self.blocks = []
        producers: dict[int, int] = {}
        for i, sub in enumerate(subs):
            o0 = system.output_offset[i]
            for j in range(sub.noutputs):
                producers[o0 + j] = i
        deps: list[set[int]] = []
        for i, sub in enumerate(subs):
            i0 = system.input_offset[i]
            idx = src[i0:i0 + sub.ninputs]
            if np.any(idx < 0):
                missing = [sub.input_labels[j] for j in np.flatnonzero(idx < 0)]
                raise ValueError(f"block {sub.name}: unconnected inputs {missing}")
            deps.append({producers[int(j)] for j in idx})
            x0 = system.state_offset[i]
            o0 = system.output_offset[i]
            self.blocks.append({
                "sys": sub,
                "name": sub.name,
                "in": idx.astype(np.intp),
                "x": slice(x0, x0 + sub.nstates),
                "y": slice(o0, o0 + sub.noutputs),
                "feedthrough": bool(getattr(sub, "feedthrough", True)),
            })
        self.order = self._schedule(deps)
        self._out_plan = [
            (b["sys"].outfcn, b["x"], b["y"], b["in"] if b["feedthrough"] else None)
            for b in (self.blocks[i] for i in self.order)
        ]
        self._upd_plan = [
            (b["sys"].updfcn, b["x"], b["in"]) for b in self.blocks if b["sys"].nstates
        ]
        self._no_input = np.zeros(0)
        self.nfev = 0

    def _schedule(self, deps: list[set[int]]) -> list[int]:
        """Order: blocks without feedthrough first, then feedthrough blocks after their sources."""
        order: list[int] = []
        state: dict[int, int] = {}

        def visit(i: int, path: list[str]) -> None:
            if state.get(i) == 2:
                return
            if state.get(i) == 1:
                names = " -> ".join(path + [self.blocks[i]["name"]])
                raise AlgebraicLoopError(f"algebraic loop through feedthrough blocks: {names}")
            state[i] = 1
            if self.blocks[i]["feedthrough"]:
                for j in sorted(deps[i]):
                    if j != i:
                        visit(j, path + [self.blocks[i]["name"]])
            state[i] = 2
            order.append(i)

        for i in sorted(range(len(self.blocks)), key=lambda i: self.blocks[i]["feedthrough"]):
            visit(i, [])
        return order

    def outputs(self, t: float, x: np.ndarray) -> np.ndarray:
        """All blocks' outputs (the concatenation in system order) at (t, x)."""
        y = np.empty(self.n_outputs)
        P = self.params
        no_input = self._no_input
        for outfcn, xs, ys, idx in self._out_plan:
            y[ys] = outfcn(t, x[xs], no_input if idx is None else y[idx], P)
        return y

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """State derivative of the interconnected system."""
        self.nfev += 1
        y = self.outputs(t, x)
        dx = np.empty_like(x)
        P = self.params
        for updfcn, xs, idx in self._upd_plan:
            dx[xs] = updfcn(t, x[xs], y[idx], P)
        return dx

    def signal_index(self) -> dict[str, np.ndarray]:
        """Base signal name -> indices into :meth:`outputs` (e.g. 'q' -> 7 indices)."""
        out: dict[str, list[int]] = {}
        for b in self.blocks:
            for j, label in enumerate(b["sys"].output_labels):
                base = label.split("[")[0]
                out.setdefault(base, []).append(b["y"].start + j)
        return {k: np.array(v) for k, v in out.items()}

"""How the diagram is evaluated: a compiled schedule over a ``control.InterconnectedSystem``.

python-control's own evaluation of an interconnected system iterates every
block's output function (feedthrough depth + 2) times per right-hand-side
call.  :class:`CompiledDiagram` reads the same system's connection map once,
orders the blocks by their declared feedthrough (``block.feedthrough``, see
:func:`posforce.blocks.ports.block`) and then evaluates each block's output function
exactly once per call, gathering its inputs with precomputed index arrays.
The blocks' own ``updfcn``/``outfcn`` are called with the same merged
parameter dict python-control would pass, so both paths compute the same
numbers.
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..blocks.ports import index
from ..errors import AlgebraicLoopError, BudgetExceeded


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
        # blocks the state derivative depends on: dynamic blocks and, transitively, the
        # sources of their inputs; the others (e.g. a force read-out nobody consumes)
        # are evaluated for the recorded outputs only
        needed: set[int] = set()
        stack = [i for i, s in enumerate(subs) if s.nstates]
        while stack:
            i = stack.pop()
            if i not in needed:
                needed.add(i)
                stack.extend(deps[i])
        self.rhs_order = [i for i in self.order if i in needed]
        # one plan in schedule order: (outfcn, updfcn or None, state slice, output slice,
        # inputs); inputs are a slice of the output vector where they are contiguous
        def plan(order):
            return [
                (b["sys"].outfcn, b["sys"].updfcn if b["sys"].nstates else None, b["x"],
                 b["y"], index(b["in"]) if b["feedthrough"] or b["sys"].nstates
                 else None)
                for b in (self.blocks[i] for i in order)
            ]

        self._plan = plan(self.order)
        self._feed = [self.blocks[i]["feedthrough"] for i in self.order]
        self._rhs_plan = plan(self.rhs_order)
        self._rhs_feed = [self.blocks[i]["feedthrough"] for i in self.rhs_order]
        self._y = np.empty(self.n_outputs)
        self._no_input = np.zeros(0)
        self.nfev = 0
        #: evaluations allowed before :meth:`rhs` raises BudgetExceeded (a diverging or
        #: stalled integration); the runner sets it
        self.budget = np.inf
        #: ``rhs(t, x)``: the state derivative of the interconnected system -- the
        #: unrolled schedule of :meth:`_compile_rhs`: each block's output function once,
        #: in feedthrough order, then the update functions.  A block's output and update
        #: function get the same state view (blocks may memoize on it, see
        #: :class:`blocks.plant.PlantCore`).
        self.rhs = self._compile_rhs()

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
        for (outfcn, _, xs, ys, idx), ft in zip(self._plan, self._feed, strict=True):
            y[ys] = outfcn(t, x[xs], y[idx] if ft else no_input, P)
        return y

    def _compile_rhs(self):
        """Straight-line Python for :meth:`rhs`: the schedule unrolled, one statement per
        block output and update, with the slices and index arrays bound as constants."""
        ns: dict = {"np": np, "NOIN": self._no_input, "EMPTY": np.zeros(0),
                    "self": self, "BudgetExceeded": BudgetExceeded}
        body = ["def rhs(t, x):",
                "    self.nfev += 1",
                "    if self.nfev > self.budget:",
                "        raise BudgetExceeded(f'more than {self.budget:.0f} right-hand-side "
                "evaluations at t = {t:.6g} s')",
                "    y = Y",
                "    P = self.params"]
        ns["Y"] = self._y
        updates = []
        for n, ((outfcn, updfcn, xs, ys, idx), ft) in enumerate(
                zip(self._rhs_plan, self._rhs_feed, strict=True)):
            ns[f"out{n}"], ns[f"ys{n}"], ns[f"in{n}"] = outfcn, ys, idx
            xv = "EMPTY"
            if xs.stop > xs.start:
                ns[f"xs{n}"] = xs
                body.append(f"    x{n} = x[xs{n}]")
                xv = f"x{n}"
            u = f"y[in{n}]" if ft else "NOIN"
            body.append(f"    y[ys{n}] = out{n}(t, {xv}, {u}, P)")
            if updfcn is not None:
                ns[f"upd{n}"] = updfcn
                updates.append(f"    dx[xs{n}] = upd{n}(t, {xv}, y[in{n}], P)")
        body.append("    dx = np.empty_like(x)")
        body += updates
        body.append("    return dx")
        exec(compile("\n".join(body), f"<compiled diagram {self.system.name}>", "exec"), ns)
        return ns["rhs"]

    def signal_index(self) -> dict[str, np.ndarray]:
        """Base signal name -> indices into :meth:`outputs` (e.g. 'q' -> 7 indices)."""
        out: dict[str, list[int]] = {}
        for b in self.blocks:
            for j, label in enumerate(b["sys"].output_labels):
                base = label.split("[")[0]
                out.setdefault(base, []).append(b["y"].start + j)
        return {k: np.array(v) for k, v in out.items()}

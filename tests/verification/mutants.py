"""Mutants of the software's real objects, for the tests that show a check can fail.

Each mutant is installed with ``monkeypatch.setattr`` on the attribute the software
itself reads (an attribute of the generated module, an entry of the CasADi model's
``functions``, an attribute of :mod:`posforce.blocks.force`),
so the check under test meets it on the path the simulation takes.
"""

from __future__ import annotations

import ast
import inspect
from types import FunctionType, ModuleType

import numpy as np


def with_wrong_M1(force, M1_wrong):
    """The generated ``force(q, p)`` (Python) with M1 replaced by ``M1_wrong(M1)``."""

    def mutant(q, p):
        M1, Jw, B1inv_JwT, w = force(q, p)
        return M1_wrong(M1), Jw, B1inv_JwT, w

    return mutant


def casadi_force_with(cm, change):
    """The CasADi Function of the generated ``force`` bundle (what the force block's law
    calls) with its outputs (M1, Jw, B1inv_JwT, w) passed through ``change``."""
    import casadi as ca

    real = cm.function("force")
    q, p = ca.SX.sym("q", 7), ca.SX.sym("p", 13)
    outs = change(*real.call([q, p]))
    return ca.Function("force", [q, p], list(outs), ["q", "p"], ["M1", "Jw", "B1inv_JwT", "w"])


def wrong_M1(M1_wrong):
    """A ``change`` for :func:`casadi_force_with`: M1 replaced by ``M1_wrong(M1)``."""
    import casadi as ca

    def change(M1, Jw, B, w):
        return ca.SX(ca.DM(np.asarray(M1_wrong(None), dtype=float))), Jw, B, w

    return change


def reversed_Jw(M1, Jw, B, w):
    """A ``change`` for :func:`casadi_force_with`: J_w with its columns in reverse order (the
    constraint's gradient put on the wrong coordinates)."""
    return M1, Jw[:, [3, 2, 1, 0]], B, w


def unweighted_z_m1(M1, Jw):
    """(J_w J_w^T)^-1 J_w M1: the Z M1 of the unweighted pseudo-inverse (also a left
    inverse of J_w^T, but not the Z of (23)); the signature of blocks.force.z_m1."""
    import casadi as ca

    return ca.mtimes(ca.solve(ca.mtimes(Jw, Jw.T), Jw), M1)


class _DropLastTerm(ast.NodeTransformer):
    """In ``function``, the assignment to ``output``: entry ``index`` of its array
    literal loses the last operand of its top-level sum."""

    def __init__(self, function: str, output: str, index: tuple[int, ...]):
        self.function, self.output, self.index = function, output, index
        self.dropped: str | None = None

    def visit_FunctionDef(self, node):
        if node.name != self.function:
            return node
        node.decorator_list = []
        for stmt in node.body:
            if (isinstance(stmt, ast.Assign) and len(stmt.targets) == 1
                    and isinstance(stmt.targets[0], ast.Name)
                    and stmt.targets[0].id == self.output):
                container = stmt.value.args[0]
                for i in self.index[:-1]:
                    container = container.elts[i]
                entry = container.elts[self.index[-1]]
                if not (isinstance(entry, ast.BinOp) and isinstance(entry.op, ast.Add | ast.Sub)):
                    raise ValueError(f"{self.output}{self.index} is not a sum")
                self.dropped = ast.unparse(entry.right)
                container.elts[self.index[-1]] = entry.left
        return node


def drop_term(module: ModuleType, function: str, output: str,
              index: tuple[int, ...]) -> tuple[FunctionType, str]:
    """The generated ``module.function`` recompiled from its source with one additive
    term of ``output[index]`` removed.  Returns (the mutant function, the dropped term)."""
    tree = ast.parse(inspect.getsource(module))
    mutator = _DropLastTerm(function, output, index)
    tree = ast.fix_missing_locations(mutator.visit(tree))
    if mutator.dropped is None:
        raise ValueError(f"no assignment to {output} in {function}")
    namespace: dict = {}
    exec(compile(tree, f"<mutant of {module.__name__}.{function}>", "exec"), namespace)
    return namespace[function], mutator.dropped

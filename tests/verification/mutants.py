"""Mutants of the software's real objects, for the tests that show a check can fail.

Each mutant is installed with ``monkeypatch.setattr`` on the attribute the software
itself reads (an attribute of the generated module, of :mod:`posforce.blocks.force`),
so the check under test meets it on the path the simulation takes.
"""

from __future__ import annotations

import ast
import inspect
from types import FunctionType, ModuleType

import numpy as np


def with_wrong_M1(force, M1_wrong):
    """The generated ``force(q, p)`` with M1 replaced by ``M1_wrong(M1)``."""

    def mutant(q, p):
        M1, Jw, B1inv_JwT, w = force(q, p)
        return M1_wrong(M1), Jw, B1inv_JwT, w

    return mutant


def into_with_wrong_M1(force_into, M1_wrong):
    """The generated ``force_into(q, p, M1, Jw, B1inv_JwT, w)`` (what the force block's
    kernel calls) writing ``M1_wrong(M1)`` into M1."""

    def mutant(q, p, M1, Jw, B1inv_JwT, w):
        force_into(q, p, M1, Jw, B1inv_JwT, w)
        M1[:, :] = M1_wrong(M1.copy())

    return mutant


def into_with_reversed_Jw(force_into):
    """The generated ``force_into`` writing J_w with its columns in reverse order (the
    constraint's gradient put on the wrong coordinates)."""

    def mutant(q, p, M1, Jw, B1inv_JwT, w):
        force_into(q, p, M1, Jw, B1inv_JwT, w)
        Jw[:, :] = Jw[:, ::-1].copy()

    return mutant


def unweighted_z_m1(M1, Jw, out, work):
    """(J_w J_w^T)^-1 J_w M1 into ``out``: the Z M1 of the unweighted pseudo-inverse (also
    a left inverse of J_w^T, but not the Z of (23)); the signature of blocks.force.z_m1."""
    out[:, :] = np.linalg.solve(Jw @ Jw.T, Jw) @ M1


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

"""Bounds on a constraint's text before SymPy reads it, and on the derivation's time.

SymPy evaluates the constants of an expression exactly: ``0*10**10**10`` asks it
for an integer of ten billion digits (an uninterruptible big-number power), and a
power such as ``(l1 + sin(q2))**100000`` asks for an expansion of that many terms.
:func:`check_constraint_text` therefore refuses, before anything is handed to SymPy,
a text longer than :data:`MAX_TEXT`, with more than :data:`MAX_NODES` syntax nodes,
a constant part whose magnitude exceeds :data:`MAX_CONSTANT` (folded in floating
point, so ``10**10`` is ``1e10``) and a constant exponent beyond :data:`MAX_EXPONENT`.
What passes may still make a derivation that takes long; :func:`derivation_time_limit`
stops one that runs past :func:`derivation_timeout` seconds with a
:class:`DerivationTimeout` (one line).

Imports nothing but the standard library (a scenario file is checked without SymPy).
"""

from __future__ import annotations

import ast
import math
import os
import signal
import threading
from contextlib import contextmanager

from ..errors import ModelError

#: the longest constraint text [characters]
MAX_TEXT = 1000
#: the most syntax nodes of one constraint
MAX_NODES = 400
#: the largest magnitude of a constant part of a constraint (m, rad, or the
#: parameters' units: a constraint of a 1 m arm has no use for 1e6)
MAX_CONSTANT = 1e6
#: the largest magnitude of a constant exponent (``q2**2`` is common; SymPy expands
#: powers of sums term by term)
MAX_EXPONENT = 16
#: default of POSFORCE_DERIVATION_TIMEOUT [s]: a new constraint's derivation took 9 s
#: (load_scenario of a new phi, empty cache, this machine)
DEFAULT_DERIVATION_TIMEOUT = 600.0

_MATH = {
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
    "atan": math.atan, "atan2": math.atan2, "sinh": math.sinh, "cosh": math.cosh,
    "tanh": math.tanh, "exp": math.exp, "log": math.log, "sqrt": math.sqrt, "Abs": abs,
}


class ExpressionTooLarge(ModelError):
    """A constraint's text exceeds the bounds of :mod:`posforce.derivation.expressions`."""


class DerivationTimeout(ModelError):
    """The model's derivation ran past its time limit."""


def _shown(node: ast.AST) -> str:
    text = ast.unparse(node)
    return text if len(text) <= 40 else text[:37] + "..."


def _fold(node: ast.AST) -> float | None:
    """The value of a constant part of the expression in floating point, None where it
    depends on a name; raises ExpressionTooLarge past the bounds."""
    if isinstance(node, ast.Expression):
        return _fold(node.body)
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, int | float):
            return None
        try:
            value = float(node.value)
        except OverflowError:  # an integer literal beyond floating point
            value = math.inf
        return _bounded(node, value)
    if isinstance(node, ast.Name) and node.id == "pi":
        return math.pi
    if isinstance(node, ast.UnaryOp):
        inner = _fold(node.operand)
        if inner is None:
            return None
        return -inner if isinstance(node.op, ast.USub) else inner
    if isinstance(node, ast.BinOp):
        left, right = _fold(node.left), _fold(node.right)
        if isinstance(node.op, ast.Pow) and right is not None and abs(right) > MAX_EXPONENT:
            raise ExpressionTooLarge(
                f"the exponent {_shown(node.right)} = {right:.3g} exceeds {MAX_EXPONENT} in "
                "magnitude")
        if left is None or right is None:
            return None
        try:
            if isinstance(node.op, ast.Add):
                value = left + right
            elif isinstance(node.op, ast.Sub):
                value = left - right
            elif isinstance(node.op, ast.Mult):
                value = left * right
            elif isinstance(node.op, ast.Div):
                value = left / right
            elif isinstance(node.op, ast.Pow):
                value = math.pow(left, right)
            else:
                return None
        except ZeroDivisionError:
            raise ExpressionTooLarge(f"{_shown(node)} divides by zero") from None
        except OverflowError:
            value = math.inf
        except ValueError:  # e.g. a negative base to a fractional power: SymPy's to judge
            return None
        return _bounded(node, value)
    if isinstance(node, ast.Call):
        args = [_fold(a) for a in node.args]
        fn = _MATH.get(getattr(node.func, "id", ""))
        if fn is None or any(a is None for a in args):
            return None
        try:
            value = float(fn(*args))
        except OverflowError:
            value = math.inf
        except (ValueError, TypeError, ZeroDivisionError):  # outside the domain, arity
            return None
        return _bounded(node, value)
    for child in ast.iter_child_nodes(node):  # names, other nodes: fold what is below
        _fold(child)
    return None


def _bounded(node: ast.AST, value: float) -> float:
    if not math.isfinite(value):
        raise ExpressionTooLarge(f"the constant {_shown(node)} is beyond floating point "
                                 f"(the limit is {MAX_CONSTANT:g} in magnitude)")
    if abs(value) > MAX_CONSTANT:
        raise ExpressionTooLarge(
            f"the constant {_shown(node)} = {value:.3g} exceeds {MAX_CONSTANT:g} in magnitude")
    return value


def check_constraint_text(text: str) -> None:
    """Raise :class:`ExpressionTooLarge` (one line) when ``text`` exceeds the bounds above.

    Only the bounds: whether it is an expression of q1, q2 and the parameters is the
    reader's check (:mod:`posforce.simulation.scenario`) and SymPy's.  A text that does
    not parse is left to them.
    """
    if len(text) > MAX_TEXT:
        raise ExpressionTooLarge(f"{len(text)} characters, more than the limit of {MAX_TEXT}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, MemoryError, RecursionError):
        return
    nodes = sum(1 for _ in ast.walk(tree))
    if nodes > MAX_NODES:
        raise ExpressionTooLarge(f"{nodes} terms and operators, more than the limit of "
                                 f"{MAX_NODES}")
    _fold(tree)


def derivation_timeout() -> float:
    """POSFORCE_DERIVATION_TIMEOUT [s] (default :data:`DEFAULT_DERIVATION_TIMEOUT`;
    0 or less: no limit)."""
    text = os.environ.get("POSFORCE_DERIVATION_TIMEOUT", "")
    if not text.strip():
        return DEFAULT_DERIVATION_TIMEOUT
    try:
        value = float(text)
    except ValueError:
        raise ModelError(f"POSFORCE_DERIVATION_TIMEOUT = {text!r}: expected a number of "
                         "seconds") from None
    if math.isnan(value):
        raise ModelError(f"POSFORCE_DERIVATION_TIMEOUT = {text!r}: expected a number of "
                         "seconds")
    return value


@contextmanager
def derivation_time_limit(what: str = "the model's derivation"):
    """The block is stopped with :class:`DerivationTimeout` once it has run
    :func:`derivation_timeout` seconds.

    A timer signal (SIGALRM) of the main thread; elsewhere (a Dask worker's thread),
    or when a timer is already set, the block runs unbounded.
    """
    seconds = derivation_timeout()
    if (seconds <= 0 or not math.isfinite(seconds) or not hasattr(signal, "setitimer")
            or threading.current_thread() is not threading.main_thread()
            or signal.getitimer(signal.ITIMER_REAL)[0] > 0):
        yield
        return

    def expired(signum, frame):
        raise DerivationTimeout(
            f"constraint: {what} ran past the limit of {seconds:g} s "
            "(POSFORCE_DERIVATION_TIMEOUT; a simpler phi derives faster)")

    previous = signal.signal(signal.SIGALRM, expired)
    # again every half second after the first: SymPy catches exceptions in places
    signal.setitimer(signal.ITIMER_REAL, seconds, 0.5)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


__all__ = ["DEFAULT_DERIVATION_TIMEOUT", "MAX_CONSTANT", "MAX_EXPONENT", "MAX_NODES",
           "MAX_TEXT", "DerivationTimeout", "ExpressionTooLarge", "check_constraint_text",
           "derivation_time_limit", "derivation_timeout"]

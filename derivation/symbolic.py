"""The model's matrices as CasADi Functions: the derivation's generated code on SX symbols.

:mod:`posforce.derivation.codegen` writes every bundle of the model
(:mod:`~posforce.derivation.bundles`) once, as cse'd straight-line Python over
``math`` and ``_array`` (derived from the SymPy matrices and cached by the
derivation's key).  :func:`casadi_model` runs the same code objects with ``math``
bound to CasADi's elementary functions and ``_array`` to CasADi's concatenation,
on the entries of SX symbols: each bundle becomes one ``casadi.Function`` of the
bundle's argument vectors returning its matrices, with the very expressions (and
common subexpressions) of the generated code, no second printer.  Building all of
them takes a few hundredths of a second; nothing is compiled here (the engine
generates C for the whole closed loop, :mod:`posforce.simulation.engine`).
"""

from __future__ import annotations

import inspect
import math
import types
from types import SimpleNamespace

import casadi as ca
import numpy as np

from .numeric import NumericModel, generated_module
from .parameters import ModelInputs

#: the names the generated code calls on ``math`` (SymPy's Python printer), on SX
CASADI_MATH = SimpleNamespace(
    sin=ca.sin, cos=ca.cos, tan=ca.tan, asin=ca.asin, acos=ca.acos, atan=ca.atan,
    atan2=ca.atan2, sinh=ca.sinh, cosh=ca.cosh, tanh=ca.tanh, asinh=ca.asinh,
    acosh=ca.acosh, atanh=ca.atanh, exp=ca.exp, log=ca.log, sqrt=ca.sqrt, fabs=ca.fabs,
    pow=lambda a, b: a ** b, floor=ca.floor, ceil=ca.ceil, pi=math.pi, e=math.e,
    copysign=lambda a, b: ca.fabs(a) * ca.sign(b), log10=lambda a: ca.log(a) / math.log(10),
    log2=lambda a: ca.log(a) / math.log(2), erf=ca.erf, hypot=lambda a, b: ca.sqrt(a * a + b * b),
)


def _sx(entry) -> ca.SX:
    return entry if isinstance(entry, ca.SX) else ca.SX(float(entry))


def _array(rows, dtype=None) -> ca.SX:
    """``np.array`` of the generated code on SX: a list is a column, a list of lists a
    matrix (row-major as written)."""
    if rows and isinstance(rows[0], list):
        return ca.vertcat(*[ca.horzcat(*[_sx(v) for v in row]) for row in rows])
    return ca.vertcat(*[_sx(v) for v in rows])


_NAMESPACE = {"math": CASADI_MATH, "_array": _array,
              "np": SimpleNamespace(float64=np.float64), "__builtins__": __builtins__}

#: the bundles' argument vectors and their lengths (see derivation/bundles.py)
ARG_SIZES = {"q": 7, "dq": 7, "ddq": 7, "dw": 4, "zr_d": None, "zr_dd": None, "p": 13}


class CasadiModel:
    """Every bundle of one generated model as a ``casadi.Function`` (SX).

    ``model.fn["plant"]`` is the Function ``plant(q, dw, p) -> (T, M1, n1, B1, phi, Jw,
    Jwdot_dw)``; ``model.call("plant", q, dw, p)`` evaluates the bundle's code on
    symbols (SX or MX) and returns its matrices, for composing into a larger
    Function.
    """

    def __init__(self, module: types.ModuleType, n_zeta: int):
        self.module = module
        self.n_zeta = n_zeta
        self.functions: dict[str, ca.Function] = {}
        self.outputs: dict[str, list[str]] = {}
        self.args: dict[str, list[str]] = {}
        self._source: dict = {}
        # the bundles as the module was loaded (derivation.numeric.generated_module), not
        # its attributes now: one replaced meanwhile (a test's mutant of a generated
        # function) is not what the model's CasADi Functions are built from
        for name, value in module.BUNDLES.items():
            self.args[name] = list(inspect.signature(value).parameters)
            self._source[name] = value

    @property
    def names(self) -> list[str]:
        """The bundles' names."""
        return list(self._source)

    def function(self, name: str) -> ca.Function:
        """The bundle ``name`` as a Function (built on first use)."""
        if name not in self.functions:
            self._build(name, self._source[name], self.args[name])
        return self.functions[name]

    @property
    def fn(self) -> dict[str, ca.Function]:
        """Every bundle as a Function, by name."""
        return {name: self.function(name) for name in self._source}

    def _size(self, arg: str) -> int:
        size = ARG_SIZES[arg]
        return self.n_zeta if size is None else size

    def _rebind(self, func) -> types.FunctionType:
        return types.FunctionType(func.__code__, _NAMESPACE, func.__name__)

    def _build(self, name: str, func, args: list[str]) -> None:
        syms = [ca.SX.sym(a, self._size(a)) for a in args]
        outs = self._rebind(func)(*[ca.vertsplit(s) for s in syms])
        doc = func.__doc__ or ""
        names = [part.strip().split(" ")[0] for part in
                 doc.replace("Returns", "").rstrip(".").split("),") if part.strip()]
        self.outputs[name] = names
        self.functions[name] = ca.Function(name, syms, list(outs), args, names)

    def call(self, name: str, *args):
        """The bundle's matrices at symbolic (or numeric) arguments, as a tuple."""
        out = self.function(name).call(list(args))
        return tuple(out)


_MODELS: dict[str, CasadiModel] = {}


def casadi_model(inputs: ModelInputs | NumericModel | None = None) -> CasadiModel:
    """The CasADi Functions of the generated model for these derivation inputs."""
    if isinstance(inputs, NumericModel):
        inputs = inputs.inputs
    inputs = inputs or ModelInputs()
    module = generated_module(inputs)
    key = module.__name__
    if key not in _MODELS:
        n_zeta = 4 - len(inputs.constraint)
        _MODELS[key] = CasadiModel(module, n_zeta)
    return _MODELS[key]


__all__ = ["CASADI_MATH", "CasadiModel", "casadi_model"]

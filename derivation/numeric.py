"""The numeric model: generated functions bound to parameter values.

Importing this module does not import SymPy; only a cache miss does.  The
generated functions are Python (``NumericModel.fn``); the engine evaluates the same
code on CasADi symbols (:mod:`posforce.derivation.symbolic`).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import ModuleType

import numpy as np

from ..errors import ModelError
from . import cache, codegen
from .parameters import (
    LUMPED_NAMES,
    PARAM_NAMES,
    VECTOR_NAMES,
    ModelInputs,
    lumped,
    validate_params,
)

_MODULES: dict[str, ModuleType] = {}


def generated_module(inputs: ModelInputs | None = None) -> ModuleType:
    """The generated module for these derivation inputs (from the disk cache if present)."""
    inputs = inputs or ModelInputs()
    key = codegen.cache_key(inputs.as_dict())
    if key in _MODULES:
        return _MODULES[key]
    path = codegen.cache_dir() / f"model_{key}.py"
    if not path.exists():
        from ..progress import phase
        from .bundles import bundles
        from .expressions import derivation_time_limit
        from .model import SymbolicModel

        # past the time limit: DerivationTimeout, one line
        with phase("deriving the model and generating its code (SymPy; cached afterwards)"), \
                derivation_time_limit():
            model = SymbolicModel(inputs, compact=True)
            source = codegen.generate_source(bundles(model), header=repr(inputs.as_dict()))
            cache.write_generated(path, source)
    module = cache.load_generated(path)
    module.INPUTS = inputs
    # the bundles as loaded (name -> function), before anyone replaces an attribute of
    # the module (a test's mutant): what posforce.derivation.symbolic evaluates on SX
    module.BUNDLES = {
        name: value for name, value in vars(module).items()
        if callable(value) and getattr(value, "__module__", None) == module.__name__
        and not name.startswith("_") and not name.endswith(("_nb", "_into"))}
    _MODULES[key] = module
    return module


class NumericModel:
    """The paper's model evaluated numerically.

    Coordinates: q = (x, y, theta, phi_l, phi_r, q1, q2), q_dot in the same
    order; w = (xi_1, q1, q2) and w_dot; zeta = (xi_1, q1) for the default
    constraint (generally w without the constrained coordinates).

    Parameters
    ----------
    params : physical parameters by name (defaults: the paper and docs/conventions.md).
    inputs : derivation inputs (constraint, constrained coordinates, unknowns).
    lumped_override : values for a and/or b instead of m2 l2 / 2, m2 l2^2 / 3
        (a model with other values of the lumped parameters; see with_params).
    """

    def __init__(
        self,
        params: Mapping[str, float] | None = None,
        inputs: ModelInputs | None = None,
        lumped_override: Mapping[str, float] | None = None,
    ):
        self.inputs = inputs or ModelInputs()
        self.params = validate_params(params)
        self.fn = generated_module(self.inputs)
        values = dict(self.params)
        values.update(lumped(self.params))
        for key, value in (lumped_override or {}).items():
            if key not in LUMPED_NAMES:
                raise ModelError(f"unknown lumped parameter {key!r}")
            values[key] = float(value)
        self.values = values
        self.p = np.array([values[n] for n in VECTOR_NAMES], dtype=float)
        self.unknown_index = [VECTOR_NAMES.index(u) for u in self.inputs.unknowns]
        names = ("x", "y", "theta", "phi_l", "phi_r", "q1", "q2")
        self.constrained_q = [names.index(c) for c in self.inputs.constrained]
        nw = 4
        self.constrained_w = [2 + names.index(c) - 5 for c in self.inputs.constrained]
        self.free_w = [i for i in range(nw) if i not in self.constrained_w]

    def with_params(self, **overrides: float) -> NumericModel:
        """A copy with some parameter values (or the lumped a, b) changed."""
        phys = {k: v for k, v in overrides.items() if k in PARAM_NAMES}
        lump = {k: v for k, v in overrides.items() if k in LUMPED_NAMES}
        other = set(overrides) - set(phys) - set(lump)
        if other:
            raise ModelError(f"unknown parameter {sorted(other)[0]!r}")
        params = dict(self.params, **phys)
        return NumericModel(params, self.inputs, lump or None)

    def theta_vector(self) -> np.ndarray:
        """Values of the unknown parameters a (the adaptive case's true values)."""
        return self.p[self.unknown_index].copy()

    # ----------------------------------------------- generalized coordinates
    def Q(self, q) -> np.ndarray:
        """Inertia matrix Q(q), 7x7."""
        return self.fn.generalized(q, np.zeros(7), self.p)[0]

    def C(self, q, dq) -> np.ndarray:
        """Coriolis matrix C(q, q_dot), 7x7 (Christoffel form)."""
        return self.fn.generalized(q, dq, self.p)[1]

    def D(self, q) -> np.ndarray:
        """Gravity vector D(q), 7."""
        return self.fn.generalized(q, np.zeros(7), self.p)[2]

    def w_dot(self, q, dq) -> np.ndarray:
        """w_dot = (dh/dq_m q_dot_m, q_r_dot) from the generalized velocity."""
        return self.fn.kinematics(q, self.p)[2] @ np.asarray(dq, dtype=float)

    # ----------------------------------------------- reduced model (21)
    def ML(self, q) -> np.ndarray:
        """Reduced inertia M_L at configuration q (3x3)."""
        return self.fn.reduced(q, np.zeros(4), self.p)[0]

    def CL(self, q, dq) -> np.ndarray:
        """Reduced Coriolis matrix C_L at (q, q_dot) (3x3)."""
        return self.fn.reduced(q, self.w_dot(q, dq), self.p)[1]

    def DL(self, q) -> np.ndarray:
        """Reduced gravity D_L at q (3)."""
        return self.fn.reduced(q, np.zeros(4), self.p)[2]

    # ----------------------------------------------- linearizing coordinates
    def M1(self, q) -> np.ndarray:
        return self.fn.force(q, self.p)[0]

    # ----------------------------------------------- constraint surface
    def solve_constrained(self, q, tol: float = 1e-12, iters: int = 50) -> np.ndarray:
        """q with its constrained coordinates moved onto phi(q_r) = 0 (Newton).

        Raises
        ------
        ValueError
            if the arm cannot reach the constraint surface, or reaches it only
            where J is singular (e.g. l1 >= l2 for the default constraint).
        """
        q = np.array(q, dtype=float)
        idx = self.constrained_q
        starts = [q[idx].copy()] + [np.full(len(idx), s) for s in (-0.5, 0.5, -1.2, 1.2, -2.5)]
        for start in starts:
            q[idx] = start
            for _ in range(iters):
                phi, dphi, _, _ = self.fn.tangent(q, np.zeros(4), self.p)
                if not np.all(np.isfinite(phi)):
                    break
                if np.max(np.abs(phi)) < tol:
                    if abs(np.linalg.det(dphi)) < 1e-6:
                        raise ModelError(
                            "constraint: reached only where d phi / d q_2r is singular "
                            f"({self._constraint_text()})"
                        )
                    return q
                try:
                    step = np.linalg.solve(dphi, phi)
                except np.linalg.LinAlgError:
                    break
                q[idx] -= step
        raise ModelError(f"constraint: the arm cannot reach {self._constraint_text()}")

    def _constraint_text(self) -> str:
        vals = ", ".join(f"{k}={v:g}" for k, v in self.params.items() if k in ("l1", "l2"))
        return f"phi = {' ; '.join(self.inputs.constraint)} = 0 with {vals}"

    def initial_state(self) -> np.ndarray:
        """The default initial configuration (docs/conventions.md): q_2r on the constraint, all
        else zero."""
        return self.solve_constrained(np.zeros(7))


def numeric_model(
    params: Mapping[str, float] | None = None, inputs: ModelInputs | None = None
) -> NumericModel:
    """The numeric model of the paper.

    Parameters
    ----------
    params : dict with keys among m1, m2, mc, Ic, l1, l2, l, r, d, e, g.
    inputs : derivation inputs (holonomic constraint, unknown parameters).

    Returns
    -------
    NumericModel with ``Q(q)``, ``C(q, dq)``, ``D(q)`` (7x7, 7x7, 7) and
    ``ML(q)``, ``CL(q, dq)``, ``DL(q)`` (3x3, 3x3, 3), such that
    ``Q ddq + C dq + D`` is the generalized force.

    Raises
    ------
    ValueError
        naming an unknown key or a non-positive mass or length.
    """
    return NumericModel(params, inputs)


__all__ = ["NumericModel", "generated_module", "numeric_model"]

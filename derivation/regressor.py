"""Linear parametrization for the adaptive law (35): tau = known + Y a, extracted
automatically from any expression that is affine in the unknown parameters."""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp

from ..errors import ModelError


class NotLinearError(ModelError):
    """The expression is not affine in the requested unknown parameters."""


def linear_parametrization(
    tau: sp.Matrix, unknowns: Sequence[sp.Symbol], expand: bool = True
) -> tuple[sp.Matrix, sp.Matrix]:
    """Split tau into (known, Y) with tau == known + Y a, exactly.

    ``expand=False`` returns the unexpanded forms (for code generation); the
    exactness check expands either way.

    Raises
    ------
    NotLinearError
        if tau is not affine in the unknowns (checked symbolically).
    """
    unknowns = list(unknowns)
    Y = tau.jacobian(sp.Matrix(unknowns))
    for ai in unknowns:
        if any(sp.expand(entry.diff(ai)) != 0 for entry in Y):
            raise NotLinearError(f"the model is not linear in the unknown parameter {ai}")
    for col, ai in enumerate(unknowns):
        if all(entry == 0 for entry in Y[:, col]):
            raise NotLinearError(f"the unknown parameter {ai} does not enter the reduced "
                                 "dynamics (its regressor is zero): nothing to estimate")
    known = tau.xreplace({ai: 0 for ai in unknowns})
    if expand:
        Y, known = Y.applyfunc(sp.expand), known.applyfunc(sp.expand)
    residual = (tau - known - Y * sp.Matrix(unknowns)).applyfunc(sp.expand)
    if any(entry != 0 for entry in residual):  # pragma: no cover - guaranteed by the above
        raise NotLinearError("tau != known + Y a")
    return known, Y

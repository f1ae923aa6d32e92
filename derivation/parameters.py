"""Physical parameters and derivation inputs, as plain data (no SymPy here).

Names follow the paper: m1, m2, mc, Ic, l1, l2, l, r, d, e, g, and the lumped
parameters of link 2, a = m2 l2 / 2 and b = m2 l2^2 / 3 (below (40)).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from ..errors import ModelError

#: the physical parameters, in the order of the numeric parameter vector
PARAM_NAMES: tuple[str, ...] = ("m1", "m2", "mc", "Ic", "l1", "l2", "l", "r", "d", "e", "g")
#: lumped parameters appended to the parameter vector
LUMPED_NAMES: tuple[str, ...] = ("a", "b")
VECTOR_NAMES: tuple[str, ...] = PARAM_NAMES + LUMPED_NAMES

#: the paper's values (section 5) and the project's defaults (e, Ic; docs/conventions.md)
DEFAULT_PARAMS: dict[str, float] = {
    "m1": 20.0, "m2": 20.0, "mc": 50.0, "Ic": 3.0, "l1": 0.9, "l2": 1.0,
    "l": 0.3, "r": 1.5, "d": 0.1, "e": 0.2, "g": 9.81,
}
_KIND = {
    "m1": "mass", "m2": "mass", "mc": "mass", "Ic": "inertia", "l1": "length",
    "l2": "length", "l": "length", "r": "length", "d": "length",
    "e": "guidance-point distance", "g": "gravity",
}

#: the paper's holonomic constraint (43): the tip on the floor plane z = 0
DEFAULT_CONSTRAINT = "l1 + l2*sin(q2)"
#: the constrained manipulator coordinates q_2r (one per constraint)
DEFAULT_CONSTRAINED = ("q2",)
#: the default unknown parameters of the adaptive case
DEFAULT_UNKNOWNS = ("b",)


def lumped(params: Mapping) -> dict:
    """a = m2 l2 / 2 and b = m2 l2^2 / 3 (thin uniform rod, about the hinge).

    The one definition of the lumped parameters: numbers give numbers, SymPy
    symbols give the expressions :mod:`posforce.derivation.robot` uses.
    """
    return {"a": params["m2"] * params["l2"] / 2, "b": params["m2"] * params["l2"] ** 2 / 3}


def validate_params(params: Mapping[str, float] | None) -> dict[str, float]:
    """Defaults filled in; an unknown key or a non-positive value raises ValueError.

    ``d`` may be zero (arm base over the axle); every other parameter must be
    strictly positive.  e = 0 makes R of (46) singular and is refused by name.
    """
    out = dict(DEFAULT_PARAMS)
    for key, value in (params or {}).items():
        if key not in DEFAULT_PARAMS:
            raise ModelError(f"unknown parameter {key!r} (known: {', '.join(PARAM_NAMES)})")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ModelError(f"parameter {key} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ModelError(f"parameter {key} must be finite, got {value!r}")
        if key == "e" and value == 0.0:
            raise ModelError("parameter e = 0: the guidance point is singular (det R = -l/(2e))")
        if key == "d":
            if value < 0:
                raise ModelError(f"parameter d ({_KIND[key]}) must be >= 0, got {value!r}")
        elif value <= 0:
            raise ModelError(f"parameter {key} ({_KIND[key]}) must be positive, got {value!r}")
        out[key] = value
    return out


@dataclass(frozen=True)
class ModelInputs:
    """What the derivation depends on (and what the numeric cache is keyed by).

    Parameters
    ----------
    constraint : the holonomic constraints phi(q_r) = 0 of (6), as expressions in
        the coordinate and parameter names (e.g. ``"l1 + l2*sin(q2)"``).
    constrained : the coordinates q_2r the constraints determine (one each).
    unknowns : parameters whose values the adaptive controller estimates.
    auxiliary : choice of auxiliary velocities eta (``"paper"`` or ``"unicycle"``).
    """

    constraint: tuple[str, ...] = (DEFAULT_CONSTRAINT,)
    constrained: tuple[str, ...] = DEFAULT_CONSTRAINED
    unknowns: tuple[str, ...] = DEFAULT_UNKNOWNS
    auxiliary: str = "paper"

    def __post_init__(self) -> None:
        for name in ("constraint", "constrained", "unknowns"):
            value = getattr(self, name)
            if isinstance(value, str):
                object.__setattr__(self, name, (value,))
            else:
                object.__setattr__(self, name, tuple(value))
        bad = [u for u in self.unknowns if u not in VECTOR_NAMES]
        if bad:
            raise ModelError(f"unknown parameter to estimate: {bad[0]!r}")

    def as_dict(self) -> dict:
        return {
            "constraint": list(self.constraint),
            "constrained": list(self.constrained),
            "unknowns": list(self.unknowns),
            "auxiliary": self.auxiliary,
        }

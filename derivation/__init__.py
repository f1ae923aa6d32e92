"""Symbolic derivation of the paper's model and the numeric functions generated from it.

``derivation.numeric_model()`` is the entry point for numeric work; it does not
import SymPy when the generated functions are already cached on disk.
``derivation.symbolic_model()`` gives the SymPy matrices (imports SymPy).
"""

from __future__ import annotations

from .numeric import NumericModel, generated_module, numeric_model
from .parameters import DEFAULT_PARAMS, PARAM_NAMES, ModelInputs, validate_params


def symbolic_model(*args, **kwargs):
    """The symbolic model (see :func:`derivation.model.symbolic_model`)."""
    from .model import symbolic_model as _symbolic_model

    return _symbolic_model(*args, **kwargs)


__all__ = [
    "DEFAULT_PARAMS", "PARAM_NAMES", "ModelInputs", "NumericModel", "generated_module",
    "numeric_model", "symbolic_model", "validate_params",
]

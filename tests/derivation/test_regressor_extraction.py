"""The regressor of (35) is extracted for any parameter the reduced model is linear in."""

from __future__ import annotations

import pytest
import sympy as sp

from posforce.derivation.model import symbolic_model, zr_d, zr_dd
from posforce.derivation.regressor import NotLinearError, linear_parametrization


def test_the_inertia_of_link_2_is_a_linear_unknown():
    M = symbolic_model()
    residual = (M.tau_reduced - M.known - M.Y * sp.Matrix([sp.Symbol("b", positive=True)]))
    assert all(sp.expand(r) == 0 for r in residual)
    assert M.Y.shape == (3, 1)


def test_two_unknowns_give_two_regressor_columns():
    M = symbolic_model(unknowns=["b", "a"])
    assert M.Y.shape == (3, 2)


def test_a_parameter_entering_as_a_square_is_refused_by_name():
    with pytest.raises(NotLinearError, match="not linear in the unknown parameter d"):
        _ = symbolic_model(unknowns=["d"]).Y


def test_a_parameter_absent_from_the_reduced_dynamics_is_refused_by_name():
    with pytest.raises(NotLinearError, match="l2 does not enter the reduced dynamics"):
        _ = symbolic_model(unknowns=["l2"]).Y


def test_extraction_is_exact_on_a_small_affine_example():
    x, y, th = sp.symbols("x y theta")
    tau = sp.Matrix([3 * th * x + y, sp.sin(x) * th])
    known, Y = linear_parametrization(tau, [th])
    assert known == sp.Matrix([y, 0]) and Y == sp.Matrix([[3 * x], [sp.sin(x)]])
    with pytest.raises(NotLinearError):
        linear_parametrization(sp.Matrix([th**2 * x]), [th])
    assert zr_d.shape == zr_dd.shape == (3, 1)

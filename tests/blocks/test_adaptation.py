"""The adaptation law (36), a_hat_dot = -Gamma Y^T s, with and without projection."""

from __future__ import annotations

import numpy as np
import pytest

from posforce.blocks.adaptation import adaptation_law

from .hand import agree, pack, unpack


def rate(sys, a_hat, Ys):
    return sys.dynamics(0.0, np.asarray(a_hat, float), pack(sys.input_labels, Ys=Ys))


def test_the_adaptation_law_is_36_at_a_random_point():
    rng = np.random.default_rng(99)
    Gamma = rng.normal(size=(3, 3)) * 1000  # a full matrix: a transpose would show
    a_hat, Ys = rng.normal(size=3), rng.normal(size=3)
    sys = adaptation_law(3, Gamma)
    by_hand = [-sum(Gamma[i, j] * Ys[j] for j in range(3)) for i in range(3)]
    assert agree(rate(sys, a_hat, Ys), by_hand)
    assert not agree(rate(sys, a_hat, Ys), -Gamma.T @ Ys)
    assert not agree(rate(sys, a_hat, Ys), Gamma @ Ys)
    assert np.array_equal(unpack(sys.output_labels, sys.output(0.0, a_hat, Ys), "a_hat"), a_hat)


def test_the_adaptation_reads_Gamma_from_its_params():
    rng = np.random.default_rng(98)
    Gamma, Ys = rng.normal(size=(2, 2)), rng.normal(size=2)
    sys = adaptation_law(2, np.eye(2))
    got = sys.dynamics(0.0, np.zeros(2), Ys, params={"adapt_Gamma": Gamma})
    assert agree(got, -Gamma @ Ys)


@pytest.fixture(scope="module")
def projected_case():
    """Four estimates: at the low bound pushed out, at the high bound pushed in,
    inside, and beyond the high bound pushed further out."""
    low, high = np.array([0.0, -1.0, 1.0, 2.0]), np.array([1.0, 2.0, 5.0, 3.0])
    a_hat = np.array([0.0, 2.0, 3.0, 3.5])
    Gamma = np.diag([10.0, 20.0, 30.0, 40.0])
    Ys = np.array([0.5, 0.25, -0.1, -0.2])  # rates -5, -5, +3, +8
    return adaptation_law(4, Gamma, projection=(low, high)), a_hat, Ys


def test_the_projection_freezes_exactly_the_estimates_pushed_out_of_their_bounds(
        projected_case):
    sys, a_hat, Ys = projected_case
    assert agree(rate(sys, a_hat, Ys), [0.0, -5.0, 3.0, 0.0])


def test_an_unprojected_law_would_be_caught_by_the_projection_test(projected_case):
    sys, a_hat, Ys = projected_case
    assert not agree(rate(sys, a_hat, Ys), [-5.0, -5.0, 3.0, 8.0])
    assert not agree(rate(sys, a_hat, Ys), [0.0, 0.0, 3.0, 0.0])


def test_inside_its_bounds_the_projected_law_is_36():
    Gamma, Ys = np.diag([3.0, 4.0]), np.array([1.0, -2.0])
    sys = adaptation_law(2, Gamma, projection=([-10.0, -10.0], [10.0, 10.0]))
    assert agree(rate(sys, [0.1, -0.2], Ys), [-3.0, 8.0])

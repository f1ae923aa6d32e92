"""The allocation against (24), B1 u = B1 u_p - J_w^T u_f, with B1 and J_w by hand.

B1 = T^T [B 0; 0 I] maps the torques (tau_l, tau_r, tau_1, tau_2) to forces along w,
J_w = J T the constraint's gradient in w (hand model).
"""

from __future__ import annotations

import numpy as np
import pytest

from posforce.blocks.allocation import allocation

from .hand import TRUE, agree, pack, unpack


@pytest.fixture(scope="module")
def point():
    rng = np.random.default_rng(4242)
    q = np.concatenate((rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi, 1),
                        rng.uniform(-5, 5, 2), rng.uniform(-1, 1, 2)))
    return q, rng.normal(0, 100, 4), rng.normal(0, 50, 1)


def forces(hand, q, u, u_p, u_f, sign=-1.0):
    """Both sides of (24) in w: B1 u and B1 u_p + sign * J_w^T u_f."""
    B1 = hand.linearized(q, np.zeros(4), TRUE)[3]
    return B1 @ u, B1 @ u_p + sign * hand.Jw(q, TRUE).T @ u_f


def test_the_allocation_solves_24_at_a_random_point(hand, model, point):
    q, u_p, u_f = point
    sys = allocation(model)
    u = unpack(sys.output_labels,
               sys.output(0.0, [], pack(sys.input_labels, u_p=u_p, u_f=u_f, q=q)), "u")
    assert agree(*forces(hand, q, u, u_p, u_f))
    assert not agree(*forces(hand, q, u, u_p, u_f, sign=+1.0))
    assert not agree(*forces(hand, q, u, u_p, u_f * (1 + 1e-6)))


def test_the_allocation_leaves_u_p_alone_without_a_force_command(model, point):
    q, u_p, _ = point
    sys = allocation(model)
    u = unpack(sys.output_labels,
               sys.output(0.0, [], pack(sys.input_labels, u_p=u_p, u_f=[0.0], q=q)), "u")
    assert agree(u, u_p, rtol=1e-15)


def test_an_allocation_built_on_a_wrong_model_is_caught(hand, model, point):
    # for the tip-on-the-floor constraint B1^-1 J_w^T = (0, 0, 0, l2 cos q2): only l2 enters
    q, u_p, u_f = point
    sys = allocation(model.with_params(l2=1.1011))
    u = unpack(sys.output_labels,
               sys.output(0.0, [], pack(sys.input_labels, u_p=u_p, u_f=u_f, q=q)), "u")
    assert not agree(*forces(hand, q, u, u_p, u_f))

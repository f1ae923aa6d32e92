"""The plant and the contact force against the constrained motion computed by hand.

The hand computation works in the generalized coordinates q: it solves the equations
of motion with the no-slip multipliers and the contact force together with the
stabilized constraint phi_dd + 2 alpha phi_d + beta^2 phi = 0, then converts
q_ddot to w_ddot.  The plant works in w with the nonholonomic constraints eliminated.
"""

from __future__ import annotations

import numpy as np
import pytest

from posforce.blocks.plant import contact_force, plant

from .hand import PHYSICAL, TRUE, agree, pack, unpack

ALPHA, BETA = 3.0, 7.0
#: the plant's states by name: q, then w_dot = (xi_1_dot, q1_dot, q2_dot)
STATES = ("x", "y", "theta", "phi_l", "phi_r", "q1", "q2", "dxi1", "dxi2", "dq1", "dq2")


@pytest.fixture(scope="module")
def point():
    """A fixed random state off the constraint surface (so beta matters) and a torque."""
    rng = np.random.default_rng(20240607)
    q = np.concatenate((rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi, 1),
                        rng.uniform(-5, 5, 2), rng.uniform(-1, 1, 1),
                        [np.arcsin(-TRUE["l1"] / TRUE["l2"]) + 0.07]))
    dw = rng.normal(0.0, 1.0, 4)
    u = rng.normal(0.0, 30.0, 4)
    return q, dw, u


@pytest.fixture(scope="module")
def block(model):
    return plant(model, alpha=ALPHA, beta=BETA)


def evaluate(block, q, dw, u):
    """The plant's state derivative and its outputs, through the nlsys interface."""
    named = dict(zip(STATES, np.concatenate((q, dw)), strict=True))
    x = np.array([named[label] for label in block.state_labels])
    return block.dynamics(0.0, x, u), block.output(0.0, x, u)


def contact(lam_free, lam_gain, u, k=1):
    """lambda_h from the contact-force block, through its nlsys interface."""
    sys = contact_force(k)
    return sys.output(0.0, [], pack(sys.input_labels, lam_free=lam_free,
                                    lam_gain=lam_gain, u=u))


def test_the_plant_moves_as_the_constrained_equations_of_motion_say(block, hand, point):
    q, dw, u = point
    dq, _, _, ddw = hand.constrained_motion(q, dw, u, TRUE, ALPHA, BETA)
    dx, _ = evaluate(block, q, dw, u)
    assert agree(dx[:7], dq)
    assert agree(dx[7:], ddw)


def test_the_plant_keeps_the_stabilized_constraint_and_the_no_slip_conditions(block, hand,
                                                                              point):
    q, dw, u = point
    dx, _ = evaluate(block, q, dw, u)
    # phi = l1 + l2 sin q2: phi_dd = l2 cos q2 ddq2 - l2 sin q2 dq2^2
    l2, q2, dq2, ddq2 = TRUE["l2"], q[6], dw[3], dx[10]
    phi = TRUE["l1"] + l2 * np.sin(q2)
    phi_d, phi_dd = l2 * np.cos(q2) * dq2, l2 * np.cos(q2) * ddq2 - l2 * np.sin(q2) * dq2**2
    assert abs(phi_dd + 2 * ALPHA * phi_d + BETA**2 * phi) < 1e-9 * BETA**2
    # the velocity part: the wheels roll without slipping, xi_1 moves with dw
    assert agree(hand.A(q, TRUE) @ dx[:7], np.zeros(3))
    assert agree(hand.H(q, TRUE) @ dx[:7], dw[:2])


def test_the_plant_reports_its_state_and_phi(block, point):
    q, dw, u = point
    _, y = evaluate(block, q, dw, u)
    labels = block.output_labels
    assert np.array_equal(unpack(labels, y, "q"), q)
    assert np.array_equal(unpack(labels, y, "dw"), dw)
    assert agree(unpack(labels, y, "phi"), [TRUE["l1"] + TRUE["l2"] * np.sin(q[6])])


def test_the_contact_force_is_the_normal_force_of_the_constrained_motion(block, hand, point):
    q, dw, u = point
    lam = hand.constrained_motion(q, dw, u, TRUE, ALPHA, BETA)[2]
    _, y = evaluate(block, q, dw, np.zeros(4))  # the plant's outputs do not depend on u
    labels = block.output_labels
    lam_h = contact(unpack(labels, y, "lam_free"), unpack(labels, y, "lam_gain"), u)
    assert agree(lam_h, lam)


def test_the_contact_force_block_forms_lam_free_plus_lam_gain_u_row_by_row():
    rng = np.random.default_rng(7)
    lam_free, lam_gain, u = rng.normal(size=2), rng.normal(size=(2, 4)), rng.normal(size=4)
    by_hand = [lam_free[i] + sum(lam_gain[i, j] * u[j] for j in range(4)) for i in range(2)]
    assert agree(contact(lam_free, lam_gain, u, k=2), by_hand)
    assert not agree(contact(lam_free, lam_gain, u, k=2),
                     lam_free + lam_gain.T.reshape(2, 4) @ u)


@pytest.mark.parametrize("mistake", [
    {"alpha": ALPHA * 1.001}, {"beta": BETA * 1.001}, {"m2": TRUE["m2"] * 1.001},
    {"b": TRUE["b"] * 1.001}, {"Ic": TRUE["Ic"] * 1.001}, {"u": 1e-3},
], ids=lambda m: next(iter(m)))
def test_a_small_mistake_in_the_hand_computation_is_caught(block, hand, point, mistake):
    q, dw, u = point
    p = dict(TRUE, **{k: v for k, v in mistake.items() if k in TRUE})
    u_wrong = u + mistake.get("u", 0.0)
    dq, _, lam, ddw = hand.constrained_motion(q, dw, u_wrong, p, mistake.get("alpha", ALPHA),
                                              mistake.get("beta", BETA))
    dx, y = evaluate(block, q, dw, u)
    labels = block.output_labels
    lam_h = contact(unpack(labels, y, "lam_free"), unpack(labels, y, "lam_gain"), u)
    assert not (agree(dx[7:], ddw) and agree(lam_h, lam))


@pytest.mark.parametrize("wrong", [{"m2": 23.02}, {"Ic": 2.71}, {"e": 0.2502}, {"d": 0.1202}])
def test_a_plant_built_on_a_wrong_model_is_caught(model, hand, point, wrong):
    q, dw, u = point
    _, _, _, ddw = hand.constrained_motion(q, dw, u, TRUE, ALPHA, BETA)
    dx, _ = evaluate(plant(model.with_params(**wrong), alpha=ALPHA, beta=BETA), q, dw, u)
    assert not agree(dx[7:], ddw)


# --------------------------------------------------------------------- a unilateral floor
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from posforce.blocks.plant import impact_function  # noqa: E402

#: a configuration, a velocity and a torque: q2 near the floor's (the tip up or down)
POINTS = st.tuples(
    st.lists(st.floats(-2, 2), min_size=2, max_size=2),
    st.floats(-np.pi, np.pi), st.lists(st.floats(-5, 5), min_size=2, max_size=2),
    st.floats(-1, 1), st.floats(-0.6, 0.6),
    st.lists(st.floats(-3, 3), min_size=4, max_size=4),
    st.lists(st.floats(-50, 50), min_size=4, max_size=4))


def _point(sample):
    xy, th, wheels, q1, dq2, dw, u = sample
    q = np.array([*xy, th, *wheels, q1, np.arcsin(-TRUE["l1"] / TRUE["l2"]) + dq2])
    return q, np.array(dw), np.array(u)


def evaluate_unilateral(block, q, dw, u, contact_mode):
    named = dict(zip(STATES + ("contact",), np.concatenate((q, dw, [contact_mode])),
                     strict=True))
    x = np.array([named[label] for label in block.state_labels])
    return block.dynamics(0.0, x, u), block.output(0.0, x, u)


@pytest.fixture(scope="module")
def floor(model):
    return plant(model, alpha=ALPHA, beta=BETA, unilateral=True)


@settings(max_examples=25, deadline=None)
@given(POINTS)
def test_in_the_air_the_plant_moves_by_its_unconstrained_equations(floor, hand, sample):
    """M1 w_dd + C1 w_d + D1 = B1 u (the hand's (14)): no contact force, no W(phi)."""
    q, dw, u = _point(sample)
    dx, y = evaluate_unilateral(floor, q, dw, u, 0.0)
    M1, C1, D1, B1 = hand.linearized(q, dw, TRUE)
    assert agree(dx[:7], hand.T(q, TRUE) @ dw)
    assert agree(dx[7:11], np.linalg.solve(M1, B1 @ u - C1 @ dw - D1), rtol=1e-8)
    assert dx[11] == 0.0
    labels = floor.output_labels
    assert np.all(unpack(labels, y, "lam_free") == 0) and np.all(unpack(labels, y,
                                                                        "lam_gain") == 0)
    assert agree(unpack(labels, y, "phi"), [TRUE["l1"] + TRUE["l2"] * np.sin(q[6])])
    assert unpack(labels, y, "contact")[0] == 0.0
    # the constrained motion is not what the plant does in the air
    _, _, lam, ddw = hand.constrained_motion(q, dw, u, TRUE, ALPHA, BETA)
    assert not agree(dx[7:11], ddw) or abs(lam[0]) < 1e-9


@settings(max_examples=25, deadline=None)
@given(POINTS)
def test_in_contact_the_unilateral_plant_is_the_bilateral_one(floor, block, sample):
    q, dw, u = _point(sample)
    dx, y = evaluate_unilateral(floor, q, dw, u, 1.0)
    dx_b, y_b = evaluate(block, q, dw, u)
    assert np.array_equal(dx[:11], dx_b) and dx[11] == 0.0
    assert np.array_equal(y[:len(y_b)], y_b) and y[-1] == 1.0


def test_the_bilateral_plant_has_no_mode(block):
    assert list(block.state_labels) == list(STATES)
    assert "contact[0]" not in block.output_labels


@settings(max_examples=40, deadline=None)
@given(POINTS, st.floats(0.5, 2.0))
def test_the_landing_projects_the_velocity_onto_the_floor_inertia_weighted(model, hand,
                                                                           sample, scale):
    """dw+ = (I - M1^-1 Jw^T (Jw M1^-1 Jw^T)^-1 Jw) dw-: the normal velocity vanishes, the
    change is an impulse (in the range of M1^-1 Jw^T), the kinetic energy does not grow,
    and a second impact changes nothing; on the hand's M1 and Jw (masses scaled)."""
    q, dw, _ = _point(sample)
    p = {k: v * scale if k in ("m1", "m2", "mc", "Ic") else v for k, v in PHYSICAL.items()}
    m = model.with_params(**p)
    true = dict(TRUE, **p, a=p["m2"] * p["l2"] / 2, b=p["m2"] * p["l2"] ** 2 / 3)
    f = impact_function(m)
    plus, vn = (np.asarray(v).ravel() for v in f(q, dw, m.p))
    M1, Jw = hand.linearized(q, dw, true)[0], hand.Jw(q, true)
    assert agree(vn, Jw @ dw)
    assert abs((Jw @ plus)[0]) <= 1e-9 * max(1.0, np.abs(dw).max())
    MJ = np.linalg.solve(M1, Jw.T)
    mu = np.linalg.lstsq(MJ, dw - plus, rcond=None)[0]
    assert agree(MJ @ mu, dw - plus)
    assert plus @ M1 @ plus <= dw @ M1 @ dw * (1 + 1e-12)
    again = np.asarray(f(q, plus, m.p)[0]).ravel()
    assert agree(again, plus)
    expected = dw - MJ @ np.linalg.solve(Jw @ MJ, Jw @ dw)
    assert agree(plus, expected)
    # the projection without the inertia weighting is another law, and is told apart
    unweighted = dw - Jw.T @ np.linalg.solve(Jw @ Jw.T, Jw @ dw)
    if np.abs(unweighted - expected).max() > 1e-6 * max(1.0, np.abs(dw).max()):
        assert not agree(plus, unweighted)


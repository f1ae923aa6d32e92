"""The force controller against (26) with Z M1 computed by hand.

    u_f = Z M1 (w_d_dd - K1 e_w_d - K0 e_w) + lambda_d - K_f e_lambda,
    Z M1 = (J_w M1^-1 J_w^T)^-1 J_w,   e_w = w - w_d,   e_lambda = lambda_h - lambda_d.

In the exact loop the block's u_f must satisfy (26) with the force lambda_h it itself
produces: lambda_h = lam_free + lam_gain u with the torque u = u_p - B1^-1 J_w^T u_f of
the allocation (24).  The test checks that relation with M1, B1, J_w from the hand
Lagrangian, and once more with the contact force of the hand's constrained motion.
"""

from __future__ import annotations

import numpy as np
import pytest

from posforce.blocks.force import force_controller
from posforce.blocks.plant import plant

from .hand import TRUE, agree, pack, unpack

ALPHA, BETA = 10.0, 10.0


@pytest.fixture(scope="module")
def point():
    """A fixed random state, desired motion, plant coefficients, u_p and gains."""
    rng = np.random.default_rng(2718)
    q = np.concatenate((rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi, 1),
                        rng.uniform(-5, 5, 2), rng.uniform(-1, 1, 1),
                        [np.arcsin(-TRUE["l1"] / TRUE["l2"]) + 0.03]))
    pt = {"q": q, "dw": rng.normal(size=4), "w_d": rng.normal(size=4),
          "dw_d": rng.normal(size=4), "ddw_d": rng.normal(size=4),
          "lambda_d": rng.uniform(5, 15, 1), "lam_free": rng.normal(0, 50, 1),
          "lam_gain": rng.normal(0, 1, 4), "u_p": rng.normal(0, 100, 4),
          "lambda_meas": rng.normal(10, 3, 1)}
    pt["Kf"] = np.array([[rng.uniform(50, 150)]])
    pt["K0"] = 100.0 * (np.eye(4) + 0.3 * rng.normal(size=(4, 4)))
    pt["K1"] = 10.0 * (np.eye(4) + 0.3 * rng.normal(size=(4, 4)))
    return pt


def feedback(hand, pt, p=TRUE, K0=None, K1=None):
    """v = Z M1 (w_d_dd - K1 e_w_d - K0 e_w), the feedback part of (26), by hand."""
    K0 = pt["K0"] if K0 is None else K0
    K1 = pt["K1"] if K1 is None else K1
    q = pt["q"]
    M1 = hand.linearized(q, pt["dw"], p)[0]
    Jw = hand.Jw(q, TRUE)
    ZM1 = np.linalg.inv(Jw @ np.linalg.inv(M1) @ Jw.T) @ Jw
    e_w, e_dw = hand.w(q, TRUE) - pt["w_d"], pt["dw"] - pt["dw_d"]
    return ZM1 @ (pt["ddw_d"] - K1 @ e_dw - K0 @ e_w)


def law_26(v, pt, lambda_h, Kf=None):
    """u_f of (26) for a given force lambda_h."""
    Kf = pt["Kf"] if Kf is None else Kf
    return v + pt["lambda_d"] - Kf @ (lambda_h - pt["lambda_d"])


def torque(hand, pt, u_f):
    """The allocation (24) by hand: B1 u = B1 u_p - J_w^T u_f."""
    q = pt["q"]
    B1 = hand.linearized(q, pt["dw"], TRUE)[3]
    return np.linalg.solve(B1, B1 @ pt["u_p"] - hand.Jw(q, TRUE).T @ u_f)


def run(model, pt, loop, a_hat=None):
    """u_f of the block at the point, through its nlsys interface."""
    sys = force_controller(model, pt["Kf"], pt["K0"], pt["K1"], loop=loop,
                           adaptive=a_hat is not None)
    names = ["q", "dw", "w_d", "dw_d", "ddw_d", "lambda_d"]
    names += ["lam_free", "lam_gain", "u_p"] if loop == "exact" else ["lambda_meas"]
    signals = {n: pt[n] for n in names}
    if a_hat is not None:
        signals["a_hat"] = a_hat
    return unpack(sys.output_labels, sys.output(0.0, [], pack(sys.input_labels, **signals)),
                  "u_f")


def exact_26(hand, pt, u_f, p=TRUE, Kf=None, **gains):
    """The right-hand side of (26) evaluated with the force that u_f produces."""
    lambda_h = pt["lam_free"] + pt["lam_gain"] @ torque(hand, pt, u_f)
    return law_26(feedback(hand, pt, p, **gains), pt, lambda_h, Kf)


def test_the_force_controller_satisfies_26_with_the_force_it_produces(hand, model, point):
    u_f = run(model, point, "exact")
    assert agree(u_f, exact_26(hand, point, u_f))


@pytest.mark.parametrize("mistake", ["Kf sign", "K0 transposed", "K1 transposed",
                                     "b of the model", "u_p perturbed"])
def test_a_wrong_law_in_the_hand_computation_of_26_is_caught(hand, model, point, mistake):
    u_f = run(model, point, "exact")
    pt, kw = dict(point), {}
    if mistake == "Kf sign":
        kw["Kf"] = -point["Kf"]
    elif mistake == "K0 transposed":
        kw["K0"] = point["K0"].T
    elif mistake == "K1 transposed":
        kw["K1"] = point["K1"].T
    elif mistake == "b of the model":
        kw["p"] = dict(TRUE, b=TRUE["b"] * 1.001)
    else:
        pt["u_p"] = point["u_p"] + 1e-6
    assert not agree(u_f, exact_26(hand, pt, u_f, **kw))


def test_the_exact_loop_holds_26_with_the_contact_force_of_the_robots_motion(
        hand, model, point):
    # the plant's own lambda_h coefficients at this state; the force they imply is then
    # checked against the hand's constrained motion under the allocated torque
    pl = plant(model, alpha=ALPHA, beta=BETA)
    q, dw = point["q"], point["dw"]
    y = pl.output(0.0, np.concatenate((q, dw)), np.zeros(4))
    pt = dict(point, lam_free=unpack(pl.output_labels, y, "lam_free"),
              lam_gain=unpack(pl.output_labels, y, "lam_gain"))
    u_f = run(model, pt, "exact")
    lambda_h = hand.constrained_motion(q, dw, torque(hand, pt, u_f), TRUE, ALPHA, BETA)[2]
    assert agree(u_f, law_26(feedback(hand, pt), pt, lambda_h))
    assert not agree(u_f, law_26(feedback(hand, pt), pt, lambda_h * (1 + 1e-6)))


def test_the_sensor_loop_applies_26_to_the_measured_force(hand, model, point):
    u_f = run(model, point, "sensor")
    assert agree(u_f, law_26(feedback(hand, point), point, point["lambda_meas"]))
    assert not agree(u_f, law_26(feedback(hand, point), point, point["lambda_meas"] + 1e-6))
    assert not agree(u_f, law_26(feedback(hand, point), point, point["lambda_meas"],
                                 Kf=-point["Kf"]))


A_HAT = 1.9 * TRUE["b"]


def test_the_adaptive_force_controller_uses_the_estimate_in_Z_M1(hand, model, point):
    estimate = dict(TRUE, b=A_HAT)
    u_f = run(model, point, "sensor", a_hat=[A_HAT])
    assert agree(u_f, law_26(feedback(hand, point, estimate), point, point["lambda_meas"]))
    assert not agree(u_f, law_26(feedback(hand, point), point, point["lambda_meas"]))
    u_f = run(model, point, "exact", a_hat=[A_HAT])
    assert agree(u_f, exact_26(hand, point, u_f, estimate))
    assert not agree(u_f, exact_26(hand, point, u_f))


@pytest.mark.parametrize("wrong", [{"m1": 17.02}, {"e": 0.2502}, {"l2": 1.1011}])
def test_a_force_controller_built_on_a_wrong_model_is_caught(hand, model, point, wrong):
    u_f = run(model.with_params(**wrong), point, "exact")
    assert not agree(u_f, exact_26(hand, point, u_f))


# ------------------------------------------------------------------ z_m1's fallback (issue 19)
def _z_m1_by_hand(M1, Jw):
    return np.linalg.solve(Jw @ np.linalg.solve(M1, Jw.T), Jw)


def test_z_m1_is_the_weighted_inverse_also_on_a_singular_model(hand, point):
    from posforce.blocks.force import z_m1_of

    q = point["q"]
    M1, Jw = hand.linearized(q, point["dw"], TRUE)[0], hand.Jw(q, TRUE)
    assert agree(z_m1_of(M1, Jw), _z_m1_by_hand(M1, Jw))
    # a singular controller model (b = 0 and a = 0: link 2 without inertia): the
    # saddle-point form stays regular and gives (J_w M1^+ J_w^T)^+ J_w there
    M1s = M1.copy()
    M1s[3, :] = 0.0
    M1s[:, 3] = 0.0
    want = np.linalg.pinv(Jw @ np.linalg.pinv(M1s) @ Jw.T) @ Jw
    assert agree(z_m1_of(M1s, Jw), want)


def test_a_shape_error_in_z_m1_surfaces_instead_of_returning_a_value(hand, point):
    # M1 of another size than J_w's columns: a programming error, never a plausible Z M1
    from posforce.blocks.force import z_m1_of

    q = point["q"]
    M1, Jw = hand.linearized(q, point["dw"], TRUE)[0], hand.Jw(q, TRUE)
    with pytest.raises(RuntimeError):
        z_m1_of(M1[:3, :3].copy(), Jw)
    with pytest.raises(RuntimeError):
        z_m1_of(M1, np.vstack([Jw, Jw])[:, :3])

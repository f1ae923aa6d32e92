"""The position controller against (25) and (35) with M_L, C_L, D_L computed by hand.

The hand side forms e, s and the reference velocities from their definitions, the
reduced model from the hand Lagrangian (:mod:`tests.blocks.hand`), and checks the
block's torque through the relation it must satisfy,

    L^T B1 u_p = M_L zeta_r_dd + C_L zeta_r_d + D_L - K_d s - K_p e,

with u_p zero on the channel of the constrained coordinate q2 (section 3).
"""

from __future__ import annotations

import numpy as np
import pytest

from posforce.blocks.position import position_controller

from .hand import TRUE, agree, pack, unpack

#: the constrained coordinate q2 is driven by input channel 3 (tau_2)
CONSTRAINED_CHANNEL = 3


@pytest.fixture(scope="module")
def point():
    """A fixed random configuration, velocity, desired trajectory and gains.

    The gains are full, non-symmetric matrices, so that a transposed or swapped gain
    shows.
    """
    rng = np.random.default_rng(31415)
    q = np.concatenate((rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi, 1),
                        rng.uniform(-5, 5, 2), rng.uniform(-1, 1, 1),
                        [np.arcsin(-TRUE["l1"] / TRUE["l2"])]))
    dw = rng.normal(0.0, 1.0, 4)
    zeta_d, dzeta_d, ddzeta_d = (rng.normal(0.0, 1.0, 3) for _ in range(3))

    def gain(scale):
        return scale * (np.eye(3) + 0.3 * rng.normal(size=(3, 3)))

    return {"q": q, "dw": dw, "zeta_d": zeta_d, "dzeta_d": dzeta_d, "ddzeta_d": ddzeta_d,
            "Kp": gain(1000.0), "Kd": gain(100.0), "Lambda": gain(10.0)}


def expected(hand, pt, p=TRUE, Kp=None, Kd=None, Lambda=None):
    """e, s and the right-hand side of (25) by hand (the model part with parameters p)."""
    Kp = pt["Kp"] if Kp is None else Kp
    Kd = pt["Kd"] if Kd is None else Kd
    Lambda = pt["Lambda"] if Lambda is None else Lambda
    q, dw = pt["q"], pt["dw"]
    e = hand.zeta(q, TRUE) - pt["zeta_d"]
    de = dw[:3] - pt["dzeta_d"]  # zeta_dot: the free part of w_dot
    dzr, ddzr, s = pt["dzeta_d"] - Lambda @ e, pt["ddzeta_d"] - Lambda @ de, de + Lambda @ e
    ML, CL, DL = hand.reduced(q, dw, p)
    return e, s, ML @ ddzr + CL @ dzr + DL - Kd @ s - Kp @ e


def lhs(hand, pt, u_p):
    """L^T B1 u_p with the hand L and B1."""
    q = pt["q"]
    B1 = hand.linearized(q, pt["dw"], TRUE)[3]
    return hand.L(q, TRUE).T @ B1 @ u_p


def run(sys, pt, a_hat=None):
    """The block's outputs at the point, through its nlsys interface."""
    signals = {k: pt[k] for k in ("q", "dw", "zeta_d", "dzeta_d", "ddzeta_d")}
    if a_hat is not None:
        signals["a_hat"] = a_hat
    y = sys.output(0.0, [], pack(sys.input_labels, **signals))
    names = ("u_p", "e", "s") + (("Ys",) if a_hat is not None else ())
    return {n: unpack(sys.output_labels, y, n) for n in names}


@pytest.fixture(scope="module")
def nonadaptive(model, point):
    return run(position_controller(model, point["Kp"], point["Kd"], point["Lambda"]), point)


def test_the_position_controller_solves_25_at_a_random_point(hand, point, nonadaptive):
    e, s, tau = expected(hand, point)
    u_p = nonadaptive["u_p"]
    assert agree(lhs(hand, point, u_p), tau)
    assert u_p[CONSTRAINED_CHANNEL] == 0.0
    assert agree(nonadaptive["e"], e)
    assert agree(nonadaptive["s"], s)


@pytest.mark.parametrize("mistake", ["Kp sign", "Kd transposed", "Lambda transposed",
                                     "b of the model", "zeta_d perturbed"])
def test_a_wrong_law_in_the_hand_computation_of_25_is_caught(hand, point, nonadaptive,
                                                            mistake):
    pt = dict(point)
    kw = {}
    if mistake == "Kp sign":
        kw["Kp"] = -point["Kp"]
    elif mistake == "Kd transposed":
        kw["Kd"] = point["Kd"].T
    elif mistake == "Lambda transposed":
        kw["Lambda"] = point["Lambda"].T
    elif mistake == "b of the model":
        kw["p"] = dict(TRUE, b=TRUE["b"] * 1.001)
    else:
        pt["zeta_d"] = point["zeta_d"] + 1e-6
    _, _, tau = expected(hand, pt, **kw)
    assert not agree(lhs(hand, point, nonadaptive["u_p"]), tau)


def test_the_position_controller_reads_its_gains_from_its_params(hand, model, point):
    sys = position_controller(model, np.eye(3), np.eye(3), np.eye(3))
    gains = {"pos_Kp": point["Kp"], "pos_Kd": point["Kd"], "pos_Lambda": point["Lambda"]}
    signals = {k: point[k] for k in ("q", "dw", "zeta_d", "dzeta_d", "ddzeta_d")}
    y = sys.output(0.0, [], pack(sys.input_labels, **signals), params=gains)
    u_p = unpack(sys.output_labels, y, "u_p")
    assert agree(lhs(hand, point, u_p), expected(hand, point)[2])


A_HAT = 0.37 * TRUE["b"]


@pytest.fixture(scope="module")
def adaptive(model, point):
    sys = position_controller(model, point["Kp"], point["Kd"], point["Lambda"], adaptive=True)
    return run(sys, point, a_hat=[A_HAT])


def test_the_adaptive_position_controller_solves_35_with_the_estimate(hand, point, adaptive):
    _, s, tau = expected(hand, point, p=dict(TRUE, b=A_HAT))
    assert agree(lhs(hand, point, adaptive["u_p"]), tau)
    assert adaptive["u_p"][CONSTRAINED_CHANNEL] == 0.0
    assert agree(adaptive["s"], s)


def test_the_adaptive_position_controller_drives_the_adaptation_with_Y_transposed_s(
        hand, point, adaptive):
    # (25) is linear in b: Y is the change of its right-hand side per unit of b
    _, s, tau0 = expected(hand, point, p=dict(TRUE, b=0.0))
    Y = expected(hand, point, p=dict(TRUE, b=1.0))[2] - tau0
    assert agree(adaptive["Ys"], [Y @ s])
    assert not agree(adaptive["Ys"], [Y @ (s + 1e-6)])


def test_the_adaptive_controller_with_the_true_value_is_the_nonadaptive_one(
        model, point, nonadaptive):
    sys = position_controller(model, point["Kp"], point["Kd"], point["Lambda"], adaptive=True)
    assert agree(run(sys, point, a_hat=[TRUE["b"]])["u_p"], nonadaptive["u_p"])


def test_a_position_controller_that_ignored_the_estimate_would_be_caught(hand, point,
                                                                           nonadaptive):
    _, _, tau = expected(hand, point, p=dict(TRUE, b=A_HAT))
    assert not agree(lhs(hand, point, nonadaptive["u_p"]), tau)


@pytest.mark.parametrize("wrong", [{"mc": 41.04}, {"d": 0.1202}, {"a": TRUE["a"] * 1.001}])
def test_a_position_controller_built_on_a_wrong_model_is_caught(hand, model, point, wrong):
    sys = position_controller(model.with_params(**wrong), point["Kp"], point["Kd"],
                              point["Lambda"])
    assert not agree(lhs(hand, point, run(sys, point)["u_p"]), expected(hand, point)[2])

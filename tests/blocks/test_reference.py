"""The reference against zeta_d (50) and its derivatives written out by hand.

zeta_d,i = offset_i + amplitude_i sin(frequency_i t + phase_i); w_d completes zeta_d
with the q2 that keeps the tip on the floor, l1 + l2 sin q2 = 0, on the branch of the
initial configuration (q2 = asin(-l1/l2)); w_d_dot = L zeta_d_dot and
w_d_ddot = L zeta_d_ddot + L_dot zeta_d_dot (17) with the hand L.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from posforce.blocks.reference import reference

from .hand import TRUE, agree, unpack

NAMES = ("zeta_d", "dzeta_d", "ddzeta_d", "w_d", "dw_d", "ddw_d", "lambda_d")


@pytest.fixture(scope="module")
def trajectory():
    """A fixed random trajectory (no component is the paper's) and lambda_d."""
    rng = np.random.default_rng(1618)
    return SimpleNamespace(offset=rng.normal(size=3), amplitude=rng.uniform(0.2, 2, 3),
                           frequency=rng.uniform(0.3, 3, 3), phase=rng.uniform(-3, 3, 3),
                           lambda_d=rng.uniform(5, 20))


def by_hand(hand, ref, t):
    """The reference's outputs at time t, from the formulas of the module docstring."""
    arg = ref.frequency * t + ref.phase
    z = ref.offset + ref.amplitude * np.sin(arg)
    dz = ref.amplitude * ref.frequency * np.cos(arg)
    ddz = -ref.amplitude * ref.frequency**2 * np.sin(arg)
    q2_d = np.arcsin(-TRUE["l1"] / TRUE["l2"])
    # a configuration with the desired manipulator coordinates (L, L_dot depend on q_r)
    q = np.array([0.0, 0.0, 0.0, 0.0, 0.0, z[2], q2_d])
    L = hand.L(q, TRUE)
    dw = L @ dz
    return {"zeta_d": z, "dzeta_d": dz, "ddzeta_d": ddz, "w_d": np.append(z, q2_d),
            "dw_d": dw, "ddw_d": L @ ddz + hand.Ldot(q, dw, TRUE) @ dz,
            "lambda_d": np.array([ref.lambda_d])}


def outputs(sys, t, params=None):
    y = sys.output(t, [], [], params=params)
    return {n: unpack(sys.output_labels, y, n) for n in NAMES}


@pytest.mark.parametrize("t", [0.0, 0.37, 13.1, 2.2])
def test_the_reference_gives_zeta_d_w_d_and_their_derivatives_at_any_time(
        hand, model, trajectory, t):
    sys = reference(model, trajectory, trajectory.lambda_d)
    want, got = by_hand(hand, trajectory, t), outputs(sys, t)
    for name in NAMES:
        assert agree(got[name], want[name]), name


def test_the_reference_stays_on_the_hand_trajectory_when_called_out_of_order(
        hand, model, trajectory):
    # the constraint solve is warm-started from the previous call
    sys = reference(model, trajectory, trajectory.lambda_d)
    for t in (5.0, 0.1, 9.7, 0.1):
        want, got = by_hand(hand, trajectory, t), outputs(sys, t)
        assert all(agree(got[n], want[n]) for n in NAMES)


def test_the_reference_reads_its_trajectory_from_its_params(hand, model, trajectory):
    sys = reference(model, SimpleNamespace(offset=np.zeros(3), amplitude=np.ones(3),
                                           frequency=np.ones(3), phase=np.zeros(3)), 1.0)
    params = {"ref_offset": trajectory.offset, "ref_amplitude": trajectory.amplitude,
              "ref_frequency": trajectory.frequency, "ref_phase": trajectory.phase,
              "ref_lambda_d": np.array([trajectory.lambda_d])}
    want, got = by_hand(hand, trajectory, 0.9), outputs(sys, 0.9, params)
    assert all(agree(got[n], want[n]) for n in NAMES)


@pytest.mark.parametrize("mistake", ["phase", "frequency", "amplitude", "time"])
def test_a_wrong_trajectory_in_the_hand_computation_is_caught(hand, model, trajectory,
                                                              mistake):
    t = 0.37
    sys = reference(model, trajectory, trajectory.lambda_d)
    wrong = SimpleNamespace(**vars(trajectory))
    if mistake == "time":
        t_hand = t + 1e-7
    else:
        t_hand = t
        setattr(wrong, mistake, getattr(trajectory, mistake) * (1 + 1e-7))
    want, got = by_hand(hand, wrong, t_hand), outputs(sys, t)
    assert not all(agree(got[n], want[n]) for n in NAMES)


def test_a_desired_q2_off_the_floor_in_the_hand_computation_is_caught(hand, model,
                                                                     trajectory):
    sys = reference(model, trajectory, trajectory.lambda_d)
    want = by_hand(hand, trajectory, 0.37)
    want["w_d"][3] += 1e-7
    assert not agree(outputs(sys, 0.37)["w_d"], want["w_d"])


def test_a_reference_built_on_a_wrong_arm_is_caught(hand, model, trajectory):
    sys = reference(model.with_params(l1=0.8008), trajectory, trajectory.lambda_d)
    assert not agree(outputs(sys, 0.37)["w_d"], by_hand(hand, trajectory, 0.37)["w_d"])

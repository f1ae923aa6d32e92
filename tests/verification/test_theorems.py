"""The paper's theorems on simulated runs (verification/theorems.py).

Every check passes on the paper's scenario (or, for the force error (34), fails
there for a reason the derivation explains) and has a counterpart where a broken
controller -- or a check told other gains than the run used -- makes it fail.
Runs are cached per module; the whole file takes well under a minute.
"""

from __future__ import annotations

import dataclasses
import math

import control as ct
import numpy as np
import pytest

import posforce.simulation.diagram
from posforce.blocks.allocation import allocation
from posforce.blocks.ports import vec
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import Reference, paper_scenario
from posforce.verification import theorems as T

PAPER = paper_scenario()


def _gains(**kw):
    return dataclasses.replace(PAPER.gains, **kw)


def _scenario(**kw):
    return dataclasses.replace(PAPER, **kw)


def _off_constraint(**kw):
    """Start q2 0.05 rad above the constraint surface (phi(0) > 0), velocities zero."""
    p = PAPER.params
    q0 = np.zeros(7)
    q0[6] = math.asin(-p["l1"] / p["l2"]) + 0.05
    return _scenario(q0=q0, on_constraint=False, horizon=3.0, **kw)


#: the robot at rest at its initial configuration (zeta_d constant = zeta(0))
REST_REFERENCE = Reference(offset=np.array([0.2, 0.0, 0.0]), amplitude=np.zeros(3),
                           frequency=np.ones(3), phase=np.zeros(3))


# ------------------------------------------------------------------ cached runs

@pytest.fixture(scope="module")
def paper_run():
    run = simulate(PAPER, "nonadaptive", progress=False)
    assert run.status == "completed"
    return run


@pytest.fixture(scope="module")
def adaptive_run():
    run = simulate(PAPER, "adaptive", progress=False)
    assert run.status == "completed"
    return run


@pytest.fixture(scope="module")
def wrong_sign_Kp_run():
    # K_d Lambda + K_p = 0: e has a zero-stiffness mode and stops converging
    return simulate(_scenario(gains=_gains(Kp=-1000.0 * np.eye(3)), horizon=2.0),
                    "nonadaptive", progress=False)


@pytest.fixture(scope="module")
def negative_Kd_run():
    # M_L Lambda + K_d < 0 for q1 (M_L[2,2] ~ 1.27): the q1 error grows ~ e^{6 t}
    return simulate(_scenario(gains=_gains(Kd=-20.0 * np.eye(3)), horizon=1.0),
                    "nonadaptive", progress=False)


@pytest.fixture(scope="module")
def wrong_sign_adaptation_run():
    # a_hat_dot = +1000 Y^T s; the estimate runs away (the solver stalls near t = 0.3 s)
    return simulate(_scenario(gains=_gains(Gamma=-1000.0 * np.eye(1)), horizon=0.25),
                    "adaptive", progress=False)


@pytest.fixture(scope="module")
def off_constraint_run():
    s = _off_constraint()
    return s, simulate(s, "nonadaptive", progress=False)


@pytest.fixture(scope="module")
def sweep():
    runs: dict = {}
    result = T.force_error_sweep(PAPER, Kf_values=(10.0, 100.0, 1000.0), horizon=20.0,
                                 runs=runs)
    return result, runs


@pytest.fixture(scope="module")
def loop_runs():
    runs: dict = {}
    result = T.loop_choice_invariance(PAPER, horizon=5.0, runs=runs)
    return result, runs


# ------------------------------------------------------------------ (27), (30)

def test_V_never_increases_in_the_paper_scenario(paper_run):
    res = T.lyapunov_nonincreasing(paper_run)
    assert res.holds, str(res)
    assert res.measured["largest_increase_rel"] < 1e-9
    # V really decays: 13 decades over the run
    assert res.measured["V_end"] < 1e-10 * res.measured["V0"]


def _hand():
    from tests.blocks.hand import hand_model, with_rod

    return hand_model(), with_rod(PAPER.params)


def _hand_V(run, every: int = 50):
    """V of (27) by the hand model (tests/blocks/hand.py): M_L = L^T M1 L of the hand
    Lagrangian, e = zeta - zeta_d with the reference written out here, s = e_dot + 10 e."""
    hand, p = _hand()
    R = PAPER.reference
    idx = np.arange(0, run.t.size, every)
    V = []
    for n in idx:
        t, q, dw = run.t[n], run.signals["q"][n], run.signals["dw"][n]
        arg = R.frequency * t + R.phase
        zd, dzd = R.offset + R.amplitude * np.sin(arg), R.amplitude * R.frequency * np.cos(arg)
        e = hand.zeta(q, p) - zd
        s = (dw[:3] - dzd) + 10.0 * e  # zeta_dot = (xi_1_dot, q1_dot), Lambda = 10 I
        ML = hand.reduced(q, dw, p)[0]
        V.append(0.5 * s @ ML @ s + 0.5 * 1000.0 * e @ e)
    return idx, np.array(V)


def test_V_recomputed_from_the_run_equals_V_by_the_hand_model(paper_run):
    # independent of the position block and of the derivation: the hand Lagrangian's M_L,
    # the reference and the paper's Lambda, K_p written out
    idx, V_hand = _hand_V(paper_run)
    V_check = T._lyapunov(paper_run, PAPER, adaptive=False)[idx]
    V_rec = paper_run.signals["V"][idx, 0]
    assert np.allclose(V_check, V_hand, rtol=1e-9, atol=1e-12 * V_hand[0])
    assert np.allclose(V_rec, V_hand, rtol=1e-9, atol=1e-12 * V_hand[0])


def test_e_and_s_are_built_without_the_position_blocks_outputs(paper_run):
    e, s = T.tracking_errors(paper_run, PAPER)
    assert np.allclose(e, paper_run.signals["e"], rtol=0, atol=1e-12)
    assert np.allclose(s, paper_run.signals["s"], rtol=0, atol=1e-9)
    # told another Lambda, s is another one: it is not read from the run
    other = _scenario(gains=_gains(Lambda=3.0 * np.eye(3)))
    s3 = T.tracking_errors(paper_run, other)[1]
    assert np.allclose(s3 - s, -7.0 * e, rtol=0, atol=1e-12)


def _position_controller_with_Lambda(factor):
    from posforce.blocks.position import position_controller

    def build(model, Kp, Kd, Lambda, **kw):
        return position_controller(model, Kp, Kd, factor * np.asarray(Lambda), **kw)

    return build


@pytest.mark.parametrize("case", ["nonadaptive", "adaptive"])
def test_V_check_catches_a_position_block_with_a_wrong_Lambda(monkeypatch, case):
    # the run's own V (with the block's s, Lambda = 3 I) decreases; V of the claimed
    # Lambda = 10 I, from the run's states, does not
    monkeypatch.setattr(posforce.simulation.diagram, "position_controller",
                        _position_controller_with_Lambda(0.3))
    s = _scenario(horizon=3.0)
    run = simulate(s, case, progress=False)
    assert run.status == "completed"
    check = (T.lyapunov_nonincreasing if case == "nonadaptive"
             else T.adaptive_lyapunov_nonincreasing)
    assert check(run).holds  # the block's own s: what the check read before issue 19
    res = check(run, scenario=s)
    assert not res.holds, str(res)
    assert res.measured["largest_increase_rel"] > 1e-3


def test_V_check_catches_a_wrong_sign_Kp(wrong_sign_Kp_run):
    res = T.lyapunov_nonincreasing(wrong_sign_Kp_run)  # V with the run's K_p = -1000 I
    assert not res.holds, str(res)
    assert res.measured["largest_increase_rel"] > 1e-4


def test_V_check_catches_a_negative_Kd(negative_Kd_run):
    for scenario in (None, PAPER):  # the run's own V and the V of the claimed gains
        res = T.lyapunov_nonincreasing(negative_Kd_run, scenario=scenario)
        assert not res.holds, str(res)
        assert res.measured["largest_increase_rel"] > 1.0


# ------------------------------------------------------------------ (28)-(32)

def _hand_sup_lambda_max_ML() -> float:
    """sup of lambda_max(M_L) of the hand model over the configurations on the floor:
    M_L depends on q1 and q2 only (checked at two headings), q2 on either root of
    l1 + l2 sin q2 = 0; a grid of 720 values of q1, then a bounded scalar search."""
    from scipy.optimize import minimize_scalar

    hand, p = _hand()
    root = math.asin(-p["l1"] / p["l2"])

    def lam(q1, q2, theta=0.0):
        q = np.array([0.3, -0.2, theta, 0.0, 0.0, q1, q2])
        return float(np.linalg.eigvalsh(hand.reduced(q, np.zeros(4), p)[0])[-1])

    best = -np.inf
    for q2 in (root, math.pi - root):
        assert lam(0.4, q2, theta=1.1) == pytest.approx(lam(0.4, q2), rel=1e-12)
        grid = np.linspace(-math.pi, math.pi, 720, endpoint=False)
        vals = [lam(q1, q2) for q1 in grid]
        j = int(np.argmax(vals))
        h = grid[1] - grid[0]
        res = minimize_scalar(lambda x, q2=q2: -lam(x, q2), bounds=(grid[j] - h, grid[j] + h),
                              method="bounded", options={"xatol": 1e-10})
        best = max(best, vals[j], -float(res.fun))
    return best


def test_exponential_bound_holds_in_the_paper_scenario(paper_run):
    res = T.exponential_bound(paper_run, PAPER)
    assert res.holds, str(res)
    m = res.measured
    assert m["alpha"] == pytest.approx(500.0)          # 1/2 lambda_max(K_p) dominates
    assert m["beta"] == pytest.approx(100.0)           # lambda_min(K_d)
    # sup lambda_max(M_L) on the constraint by the hand model: ~139 kg, M_L does not set alpha
    assert m["sup_lambda_max_ML"] == pytest.approx(_hand_sup_lambda_max_ML(), rel=1e-7)
    assert m["worst_ratio"] < 1.0
    # the bound is conservative: the observed decay is an order of magnitude faster
    assert m["observed_rate_min_instantaneous"] > m["bound_rate"]
    assert m["observed_rate_fit"] > 5.0 * m["bound_rate"]
    # even the sharper rate of the same proof, 2 * 100 / 139 = 1.44 1/s, holds
    assert m["sharper_rate"] == pytest.approx(200.0 / m["sup_lambda_max_ML"])
    assert m["sharper_worst_ratio"] <= 1.0


def test_exponential_bound_check_catches_a_wrong_sign_Kp(wrong_sign_Kp_run):
    res = T.exponential_bound(wrong_sign_Kp_run, PAPER)
    assert not res.holds, str(res)
    assert res.measured["worst_ratio"] > 1.05


def test_exponential_bound_check_catches_a_negative_Kd(negative_Kd_run):
    res = T.exponential_bound(negative_Kd_run, PAPER)
    assert not res.holds, str(res)
    assert res.measured["worst_ratio"] > 10.0


# ------------------------------------------------------------------ (37), (39)

def test_V_a_never_increases_in_the_adaptive_paper_scenario(adaptive_run):
    for scenario in (None, PAPER):
        res = T.adaptive_lyapunov_nonincreasing(adaptive_run, scenario=scenario)
        assert res.holds, str(res)
    # V_a includes 1/2 a~^T Gamma^-1 a~ with a~(0) = -b/2
    b = PAPER.params["m2"] * PAPER.params["l2"] ** 2 / 3
    V0_na = T._lyapunov(adaptive_run, PAPER, adaptive=False)[0]
    assert res.measured["V0"] - V0_na == pytest.approx(0.5 * (b / 2) ** 2 / 1000.0)


def test_V_a_check_catches_a_wrong_sign_adaptation_law(wrong_sign_adaptation_run):
    res = T.adaptive_lyapunov_nonincreasing(wrong_sign_adaptation_run, scenario=PAPER)
    assert not res.holds, str(res)
    assert res.measured["largest_increase_rel"] > 0.1


def test_V_a_built_with_the_wrong_sign_Gamma_still_decreases(wrong_sign_adaptation_run):
    # why the check must be told the claimed Gamma: (39) cancels the a~ terms for
    # either sign of Gamma, so the indefinite V_a of the broken run still decreases
    res = T.adaptive_lyapunov_nonincreasing(wrong_sign_adaptation_run)
    assert res.holds, str(res)


# ------------------------------------------------------------------ W(phi)

def test_constraint_violation_decays_as_the_stabilization_predicts(off_constraint_run):
    s, run = off_constraint_run
    res = T.constraint_decay(run, s)
    assert res.holds, str(res)
    m = res.measured
    assert m["phi0"] > 0.02
    assert m["max_deviation_rel"] < 1e-5
    assert m["predicted_asymptotic_rate"] == pytest.approx(10.0)  # double root -alpha
    assert m["fitted_rate"] == pytest.approx(m["analytic_fitted_rate"], rel=1e-3)


@pytest.mark.parametrize("alpha, beta", [(20.0, 10.0), (5.0, 10.0)],
                         ids=["overdamped", "underdamped"])
def test_constraint_decay_matches_for_distinct_roots(alpha, beta):
    s = _off_constraint(alpha=alpha, beta=beta)
    run = simulate(s, "nonadaptive", progress=False)
    res = T.constraint_decay(run, s)
    assert res.holds, str(res)


def test_constraint_check_catches_a_plant_with_other_alpha_beta():
    run = simulate(_off_constraint(alpha=5.0, beta=5.0), "nonadaptive", progress=False)
    res = T.constraint_decay(run, _off_constraint())  # told alpha = beta = 10
    assert not res.holds, str(res)
    assert res.measured["max_deviation_rel"] > 0.1


# ------------------------------------------------------------------ (33)-(34)

def _hand_lambda_0_plus_v(run, window: float = 2.0 * math.pi) -> float:
    """The mean over the last ``window`` seconds of lambda_0 + v by the hand model
    (tests/blocks/hand.py): lambda_0 = Z (C1 w_dot + D1 - B1 u_p), the contact force of
    the position torques alone on the constraint, and v = Z M1 (w_d_dd - K1 e_w_d -
    K0 e_w) of (26), Z M1 = (J_w M1^-1 J_w^T)^-1 J_w; Z M1 sees only the q2 component,
    whose desired value is the constant root of l1 + l2 sin q2 = 0."""
    hand, p = _hand()
    q2_d = math.asin(-p["l1"] / p["l2"])
    last = np.flatnonzero(run.t >= run.t[-1] - window)
    vals = []
    for n in last:
        q, dw, up = run.signals["q"][n], run.signals["dw"][n], run.signals["u_p"][n]
        M1, C1, D1, B1 = hand.linearized(q, dw, p)
        Jw = hand.Jw(q, p)
        ZM1 = np.linalg.solve(Jw @ np.linalg.solve(M1, Jw.T), Jw)
        lam0 = ZM1 @ np.linalg.solve(M1, C1 @ dw + D1 - B1 @ up)
        x = np.zeros(4)
        x[3] = -10.0 * dw[3] - 100.0 * (q[6] - q2_d)  # K1 = 10 I, K0 = 100 I
        vals.append(float((lam0 + ZM1 @ x)[0]))
    return float(np.mean(vals))


def test_force_error_follows_the_derived_relation_for_every_Kf(sweep):
    result, _ = sweep
    assert result.derived.holds, str(result.derived)
    for row in result.table:
        assert row["ratio"] == pytest.approx(1.0, abs=1e-6)


def test_force_error_scales_as_one_over_one_plus_Kf(sweep):
    result, _ = sweep
    scaled = [row["scaled"] for row in result.table]
    assert np.ptp(scaled) < 1e-3 * np.mean(scaled)
    # (1 + K_f) e_lambda averages lambda_0 + v over the last period: ~70.5 N, computed
    # by the hand model from each run's states
    _, runs = sweep
    for row in result.table:
        assert row["scaled"] == pytest.approx(_hand_lambda_0_plus_v(runs[row["Kf"]]), rel=1e-6)


def test_force_error_does_not_vanish_contrary_to_34(sweep):
    result, _ = sweep
    claim = result.paper_claim
    assert not claim.holds, str(claim)
    # the position errors have converged and the right side of (34) is zero ...
    assert claim.measured["max_final_abs_position_error"] < 1e-4
    assert claim.measured["max_abs_paper_34_prediction"] < 1e-9
    # ... but the steady force error is lambda_0 / (1 + K_f), not 0
    _, runs = sweep
    row = {r["Kf"]: r for r in result.table}[100.0]
    assert row["steady_e_lambda"] == pytest.approx(_hand_lambda_0_plus_v(runs[100.0]) / 101.0,
                                                   rel=1e-6)


def test_force_relation_check_catches_a_wrong_Kf(sweep):
    _, runs = sweep
    told = _scenario(gains=_gains(Kf=10.0 * np.eye(1)))
    assert T.force_relation(runs[100.0], _scenario(gains=_gains(Kf=100.0 * np.eye(1)))).holds
    res = T.force_relation(runs[100.0], told)
    assert not res.holds, str(res)


def test_steady_force_error_at_rest_is_half_the_weight_of_link2_over_one_plus_Kf():
    # an independent check of (*): at rest, with no torque on q2, link 2 rests on the
    # floor and lambda_0 = m2 g / 2 by the moment balance about its hinge
    s = _scenario(reference=REST_REFERENCE)
    result = T.force_error_sweep(s, Kf_values=(100.0,), horizon=2.0, window=1.0)
    row = result.table[0]
    half_weight = PAPER.params["m2"] * PAPER.params["g"] / 2
    assert row["steady_lambda_0"] == pytest.approx(half_weight, rel=1e-6)
    assert row["steady_e_lambda"] == pytest.approx(half_weight / 101.0, rel=1e-6)
    assert not result.paper_claim.holds


def test_34_check_can_hold_when_lambda_0_vanishes():
    # the claim check is not rigged to fail: with (almost) no gravity and the robot at
    # rest, lambda_0 ~ 0 and e_lambda -> 0 as (34) says
    s = _scenario(reference=REST_REFERENCE, params=dict(PAPER.params, g=1e-6))
    result = T.force_error_sweep(s, Kf_values=(100.0,), horizon=2.0, window=1.0)
    assert result.paper_claim.holds, str(result.paper_claim)
    assert result.derived.holds, str(result.derived)


# ------------------------------------------------------------------ force loop

def test_position_errors_do_not_depend_on_the_force_loop(loop_runs):
    res, runs = loop_runs
    assert res.holds, str(res)
    assert res.measured["relative_difference"] < 1e-4
    # the loops do differ in the force (the sensor's lag), just not in position
    assert res.measured["max_abs_e_lambda_difference"] > 1.0


def test_position_errors_do_not_depend_on_the_force_loop_with_a_slow_sensor():
    res = T.loop_choice_invariance(_scenario(sensor_tau=0.05), horizon=2.0)
    assert res.holds, str(res)


def _leaky_allocation(model, name="allocation", output="u"):
    """A broken (24): part of u_f also drives joint 1, which is not along J^T (the
    signature of blocks.allocation.allocation)."""
    fn, p = model.fn.allocation, model.p
    k = len(model.inputs.constraint)
    leak = np.array([0.0, 0.0, 0.5, 0.0])

    def outfcn(t, x, u, params):
        B1inv_JwT = fn(u[4 + k:11 + k], p)[0]
        return u[:4] - B1inv_JwT @ u[4:4 + k] + leak * u[4]

    sys = ct.nlsys(None, outfcn, name=name, inputs=vec("u_p", 4) + vec("u_f", k) + vec("q", 7),
                   outputs=vec(output, 4))
    sys.feedthrough = True
    return sys


def test_loop_check_catches_force_control_leaking_into_position(monkeypatch):
    assert posforce.simulation.diagram.allocation is allocation
    monkeypatch.setattr(posforce.simulation.diagram, "allocation", _leaky_allocation)
    res = T.loop_choice_invariance(PAPER, horizon=2.0)
    assert not res.holds, str(res)
    assert res.measured["relative_difference"] > 3e-4


# ------------------------------------------------------------------ any constraint (issue 10)
PLANE = "l1 + l2*sin(q2) - 0.2"
#: the plane 0.2 m above the floor, and l1 = 1.05 with that plane (asin(-l1/l2) is
#: undefined there: the tip reaches the plane only because it is raised)
PLANE_SCENARIOS = {
    "plane 0.2 m": _scenario(constraint=(PLANE,)),
    "plane 0.2 m, l1 = 1.05": _scenario(constraint=(PLANE,), params=dict(PAPER.params, l1=1.05)),
}


@pytest.mark.parametrize("name", list(PLANE_SCENARIOS))
def test_the_off_constraint_start_is_a_stated_offset_from_the_solvers_point(name):
    from posforce.simulation.diagram import model_for
    from posforce.verification.report import OFF_CONSTRAINT_OFFSET, off_constraint

    s = PLANE_SCENARIOS[name]
    # the arm also starts moving: phi_dot(0) = J_w w_dot(0) != 0
    off = off_constraint(dataclasses.replace(s, horizon=1.0,
                                             dq0=np.array([0, 0, 0, 0, 0, 0, 0.3])))
    model = model_for(s)
    on = model.solve_constrained(np.zeros(7))
    assert off.q0[6] - on[6] == pytest.approx(OFF_CONSTRAINT_OFFSET, abs=1e-12)
    assert off.horizon == 1.0 and not off.on_constraint
    phi0 = model.fn.tangent(off.q0, np.zeros(4), model.p)[0][0]
    # a small violation of the plane, not the floor's 0.2 m below it: phi = l1 + l2 sin q2
    # - 0.2 written out, with sin q2 = (0.2 - l1) / l2 on the plane
    l1, l2 = s.params["l1"], s.params["l2"]
    assert math.sin(on[6]) == pytest.approx((0.2 - l1) / l2, rel=1e-12)
    assert phi0 == pytest.approx(l1 + l2 * math.sin(on[6] + OFF_CONSTRAINT_OFFSET) - 0.2,
                                 rel=1e-9)
    run = simulate(off, "nonadaptive", progress=False)
    res = T.constraint_decay(run, off)
    assert res.holds, str(res)
    assert res.measured["phi0"] == pytest.approx(phi0, rel=1e-9)
    assert res.measured["dphi0"] == pytest.approx(
        s.params["l2"] * math.cos(run.signals["q"][0, 6]) * 0.3, rel=1e-9)


def test_phi_dot_of_the_decay_check_comes_from_the_constraint_jacobian():
    # phi depends on q1 as well: phi_dot = J_w w_dot has a q1 part that the paper's
    # l2 cos(q2) dq2 does not have; compare with a central difference of phi along
    # q_dot = T w_dot (no simulation needed: this is the rate the decay check uses)
    from posforce.simulation.diagram import model_for

    s = _scenario(constraint=("l1 + l2*sin(q2) + 0.1*sin(q1) - 0.2",))
    model = model_for(s)
    q = model.solve_constrained(np.array([0.3, -0.2, 0.4, 0, 0, 0.7, -0.5]))
    dw = np.array([0.2, -0.1, 0.8, 0.3])
    T_ = model.fn.plant(q, dw, model.p)[0]
    h = 1e-6
    phi = [model.fn.tangent(q + sgn * h * (T_ @ dw), np.zeros(4), model.p)[0][0]
           for sgn in (1, -1)]
    rate = float(T.constraint_rate(model, q, dw)[0])
    assert rate == pytest.approx((phi[0] - phi[1]) / (2 * h), rel=1e-7)
    paper_rate = PAPER.params["l2"] * math.cos(q[6]) * dw[3]
    assert abs(rate - paper_rate) > 0.05  # the q1 term 0.1 cos(q1) dq1


def test_the_Kf_sweep_runs_over_the_scenarios_horizon():
    s = _scenario(horizon=1.5)
    runs: dict = {}
    result = T.force_error_sweep(s, Kf_values=(100.0,), window=0.5, runs=runs)
    assert runs[100.0].t[-1] == pytest.approx(1.5)
    assert result.paper_claim.measured["horizon"] == 1.5
    assert "t = 1.5 s" in result.paper_claim.detail and "t = 20" not in result.paper_claim.detail
    assert result.derived.holds, str(result.derived)


@pytest.mark.parametrize("name", list(PLANE_SCENARIOS))
def test_the_theorem_checks_hold_on_the_plane_above_the_floor(name):
    from posforce.verification.report import run_theorems

    s = dataclasses.replace(PLANE_SCENARIOS[name], horizon=1.0)
    report = run_theorems(s)
    claim = report["sweep"].paper_claim.name
    bad = [str(r) for r in report["results"] if not r.holds and r.name != claim]
    assert not bad, "\n".join(bad)
    # the sup of lambda_max(M_L) ran over both roots of the plane's constraint
    bound = next(r for r in report["results"] if r.name == "exponential bound")
    assert bound.measured["ML_samples"] == 2 * 61 * 121


def test_theorems_command_accepts_l1_1_05_on_the_plane(tmp_path, capsys):
    from posforce.cli import main

    path = tmp_path / "plane.toml"
    path.write_text('[params]\nl1 = 1.05\n[constraint]\nphi = "l1 + l2*sin(q2) - 0.2"\n'
                    "[simulation]\nhorizon = 1.0\n")
    assert main(["theorems", "--scenario", str(path), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "constraint stabilization" in out and (tmp_path / "theorems.png").exists()


# ------------------------------------------------------------------ force relation (issue 10)
@pytest.fixture(scope="module")
def off_constraint_short():
    """0.5 s from 0.05 rad off the constraint: e_w != 0 in the constrained coordinate,
    so the feedback v of (26) is not zero."""
    from posforce.verification.report import off_constraint

    s = off_constraint(dataclasses.replace(PAPER, horizon=0.5))
    return s, simulate(s, "nonadaptive", progress=False)


def test_the_force_relation_check_does_not_compute_with_the_force_blocks_code(
        off_constraint_short, monkeypatch):
    # break every piece of the force block's own code the check could borrow: the
    # generated force function and its CasADi Function (M1 inside Z), z_m1 and
    # force_feedback.  The check's
    # lambda_0, v and Z M1 do not come from them, so on the same good run it still holds.
    from posforce.blocks import force as force_block
    from posforce.derivation.symbolic import casadi_model
    from posforce.simulation.diagram import model_for

    from . import mutants

    s, run = off_constraint_short
    res = T.force_relation(run, s)
    assert res.holds, str(res)
    assert res.measured["max_abs_v"] > 1.0
    model = model_for(s)
    fn = model.fn
    monkeypatch.setattr(fn, "force", mutants.with_wrong_M1(fn.force, lambda M1: 7.0 * np.eye(4)))
    monkeypatch.setattr(force_block, "z_m1", mutants.unweighted_z_m1)
    # and the model's CasADi Function force, which the force block's law is built from
    cm = casadi_model(model)
    monkeypatch.setitem(cm.functions, "force", mutants.casadi_force_with(
        cm, mutants.wrong_M1(lambda M1: 7.0 * np.eye(4))))
    monkeypatch.setattr(force_block, "force_feedback", lambda *a: np.zeros(1))
    res2 = T.force_relation(run, s)
    assert res2.holds, str(res2)
    assert res2.measured["max_deviation_derived"] == res.measured["max_deviation_derived"]


def _force_controller_with_wrong_inertia(model, *args, **kwargs):
    """The force block built on a model whose link 2 is three times too heavy (its M1,
    hence its Z M1, are wrong; the plant and the position controller are right)."""
    from posforce.blocks.force import force_controller

    return force_controller(model.with_params(m2=3.0 * model.params["m2"]), *args, **kwargs)


def test_the_force_relation_check_sees_a_wrong_inertia_inside_the_force_blocks_Z(
        off_constraint_short, monkeypatch):
    s, _ = off_constraint_short
    monkeypatch.setattr(posforce.simulation.diagram, "force_controller",
                        _force_controller_with_wrong_inertia)
    bad = simulate(s, "nonadaptive", progress=False)
    res = T.force_relation(bad, s)
    assert not res.holds, str(res)
    assert res.measured["max_deviation_derived_rel"] > 1e-3


def test_lambda_0_is_the_true_plants_contact_force():
    # a plant heavier than the controllers' model: lambda_0 is what the plant itself
    # presses on the floor under u_p, so (*) still holds sample by sample
    s = _scenario(plant={"m2": 26.0}, horizon=0.5)
    run = simulate(s, "nonadaptive", progress=False)
    res = T.force_relation(run, s)
    assert res.holds, str(res)


def test_the_reference_of_the_force_check_matches_the_reference_block():
    # the check's own w_d (closed form + the model's solver) is the reference block's
    from posforce.blocks.reference import reference, reference_outputs
    from posforce.simulation.diagram import model_for

    model = model_for(PAPER)
    R = PAPER.reference
    sys = reference(model, R, np.array([10.0]))
    ports = reference_outputs(1)
    q = model.initial_state()
    for t in (0.0, 0.7, 3.1):
        out = sys.output(t, [], [])
        wd, dwd, ddwd, q = T.desired_w(model, R, t, q)
        for name, mine in (("w_d", wd), ("dw_d", dwd), ("ddw_d", ddwd)):
            assert np.allclose(out[ports[name]], mine, rtol=1e-10, atol=1e-12), name

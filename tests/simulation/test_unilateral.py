"""A floor that only pushes (issue 18, item 4): lift-off and landing located as events,
the inelastic impact, the summary's counts, the recording's /events, bad input.

The landing is checked against a fine fixed-step reference written here: classical RK4
at 1e-5 s on the unconstrained dynamics M1 w_dd + n1 = B1 u (the model's matrices,
numpy), the torque u the controllers' output of the engine at the reference's own state,
its landing located by the cubic Hermite interpolant of phi between two RK4 steps.
"""

from __future__ import annotations

import dataclasses
import json

import casadi as ca
import numpy as np
import pytest

from posforce.derivation.symbolic import casadi_model
from posforce.recording.reader import check_recording, read_recording
from posforce.simulation.diagram import build_diagram, model_for
from posforce.simulation.engine import Engine
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import ScenarioError, paper_scenario, parse_scenario
from tests.test_cli import _one_line, posforce

#: the tip's height above the floor at release [m]
DROP = 0.05


def _q_above(height: float) -> np.ndarray:
    s = paper_scenario()
    m = model_for(s)
    q0 = m.initial_state()
    q0[6] = np.arcsin((height - m.params["l1"]) / m.params["l2"])
    return q0


def _drop(horizon: float = 0.3, **changes):
    s = paper_scenario()
    return dataclasses.replace(s, unilateral=True, q0=_q_above(DROP), on_constraint=False,
                               horizon=horizon, segments=3, **changes)


def _touch_and_go(horizon: float):
    """Released moving down (q2_dot = -5 rad/s) with a desired force that pulls
    (lambda_d = -20 N): its first landing is a touch-and-go."""
    s = _drop(horizon=horizon)
    dq0 = np.zeros(7)
    dq0[6] = -5.0
    return dataclasses.replace(s, dq0=dq0, gains=dataclasses.replace(s.gains, lambda_d=-20.0))


@pytest.fixture(scope="module")
def dropped():
    s = _drop()
    return s, simulate(s, "nonadaptive", progress=False)


def _reference_landing(scenario, h: float = 1e-5, t_max: float = 0.2):
    """(t, normal velocity) of the first landing by RK4 at step h on the free dynamics."""
    d = build_diagram(scenario, "nonadaptive")
    eng = Engine(d)
    plant = next(b for b in eng.compiled.blocks if b["name"] == "plant")
    off = plant["x"].start
    assert eng.nx == off + 12, "the reference assumes the plant's states are all there are"
    cm = casadi_model(d.model)
    p = np.asarray(d.model.p, dtype=float)
    f = cm.function("plant")
    u_idx = eng.idx["u"]

    def rhs(t, z):  # z = (q, dw)
        x = np.zeros(eng.nx)
        x[off:off + 11] = z  # mode 0: in the air
        u = eng.outputs(t, x)[u_idx]
        T, M1, n1, B1, phi, Jw, _ = (np.asarray(v) for v in f(z[:7], z[7:], p))
        return np.concatenate([T @ z[7:], np.linalg.solve(M1, B1 @ u - n1.ravel())])

    def phi_and_rate(z):
        _, _, _, _, phi, Jw, _ = (np.asarray(v) for v in f(z[:7], z[7:], p))
        return float(phi.ravel()[0]), float((Jw @ z[7:]).ravel()[0])

    z = d.x0[off:off + 11].copy()
    t = 0.0
    g0, v0 = phi_and_rate(z)
    while t < t_max:
        k1 = rhs(t, z)
        k2 = rhs(t + h / 2, z + h / 2 * k1)
        k3 = rhs(t + h / 2, z + h / 2 * k2)
        k4 = rhs(t + h, z + h * k3)
        z1 = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        g1, v1 = phi_and_rate(z1)
        if g0 > 0 >= g1:
            # the root of phi's cubic Hermite interpolant on the step
            c = [2 * (g0 - g1) + (v0 + v1) * h, 3 * (g1 - g0) - (2 * v0 + v1) * h, v0 * h, g0]
            r = np.roots(c)
            s = float(min(v.real for v in r if abs(v.imag) < 1e-12 and 0 <= v.real <= 1))
            # the normal velocity there, from the Hermite interpolant's slope
            vn = (3 * c[0] * s * s + 2 * c[1] * s + c[2]) / h
            return t + s * h, vn
        z, t, g0, v0 = z1, t + h, g1, v1
    raise AssertionError("the reference never landed")


def test_a_desired_force_that_pulls_lifts_off_at_once():
    s = paper_scenario()
    sc = dataclasses.replace(s, unilateral=True, horizon=0.2, segments=2,
                             gains=dataclasses.replace(s.gains, lambda_d=-10.0))
    r = simulate(sc, "nonadaptive", progress=False)
    assert r.status == "completed", r.message
    ev = r.summary["unilateral_events"]
    assert ev[0] == {"t": 0.0, "kind": "lift-off"}
    assert r.summary["lift_offs"] >= 1
    air_end = ev[1]["t"] if len(ev) > 1 else np.inf
    air = (r.t > 0) & (r.t < air_end)
    # in the air the floor exerts nothing, and the tip has left it
    assert np.all(r.signals["lambda_h"][air, 0] == 0.0)
    assert np.all(r.signals["phi"][air, 0][1:] > 0)
    assert r.summary["highest_lift"] > 0 and r.summary["time_in_air"] > 0
    # the bilateral run of the same scenario is held by a pulling floor: no such events
    b = simulate(dataclasses.replace(sc, unilateral=False), "nonadaptive", progress=False)
    assert "lift_offs" not in b.summary
    assert b.summary["negative_lambda_h_count"] >= 1


def test_a_tip_released_above_the_floor_lands_where_a_fine_rk4_says(dropped):
    s, r = dropped
    assert r.status == "completed", r.message
    ev = r.summary["unilateral_events"]
    assert [e["kind"] for e in ev] == ["landing"]
    t_ref, v_ref = _reference_landing(s)
    assert abs(ev[0]["t"] - t_ref) < 1e-9, (ev[0]["t"], t_ref)  # 4e-11 s seen
    assert abs(ev[0]["normal_velocity"] - v_ref) < 1e-6 * abs(v_ref), (ev, v_ref)  # 6e-9
    assert r.summary["landing_speeds"] == [ev[0]["normal_velocity"]]
    assert r.summary["time_in_air"] == pytest.approx(ev[0]["t"], abs=1e-15)
    assert r.summary["highest_lift"] == pytest.approx(DROP, abs=1e-12)  # it never rose
    # after the landing the constraint holds and the floor pushes
    after = r.t > ev[0]["t"]
    assert np.abs(r.signals["phi"][after, 0]).max() < 1e-9
    assert r.signals["lambda_h"][after, 0].min() > 0
    before = r.t < ev[0]["t"]
    assert np.all(r.signals["lambda_h"][before, 0] == 0.0)


def test_a_wrong_free_dynamics_misses_the_reference_landing(dropped, monkeypatch):
    """The check above sees a plant whose free law is wrong (half the torque in the air)."""
    import posforce.blocks.plant as plant_module

    right = plant_module.free_derivative

    def half(T, dw, u, MB, Mn):
        return right(T, dw, 0.5 * u, MB, Mn)

    monkeypatch.setattr(plant_module, "free_derivative", half)
    s, good = dropped
    r = simulate(s, "nonadaptive", progress=False)
    t_ref, _ = _reference_landing(s)
    landing = [e["t"] for e in r.summary["unilateral_events"] if e["kind"] == "landing"]
    assert not landing or abs(landing[0] - t_ref) > 1e-9
    assert abs(good.summary["unilateral_events"][0]["t"] - t_ref) < 1e-9


def test_a_landing_whose_floor_would_pull_is_a_touch_and_go():
    """The stated rule: a negative contact force right after the impact lifts off at the
    same instant (no time in contact); the tip, its normal velocity now 0, leaves the
    floor.  Released moving down (q2_dot = -5 rad/s) with a desired force that pulls: the
    arm swings up and over (the highest lift is the reach l1 + l2) and lands again."""
    s = _touch_and_go(horizon=0.3)
    r = simulate(s, "nonadaptive", progress=False)
    assert r.status == "completed", r.message
    ev = r.summary["unilateral_events"]
    assert [e["kind"] for e in ev[:2]] == ["landing", "lift-off"]
    assert ev[0]["t"] == ev[1]["t"] and ev[0]["normal_velocity"] < 0
    later = (r.t > ev[1]["t"]) & (r.t < (ev[2]["t"] if len(ev) > 2 else np.inf))
    assert np.all(r.signals["phi"][later, 0] > 0)
    assert np.all(r.signals["lambda_h"][later, 0] == 0.0)
    assert r.summary["lift_offs"] == r.summary["landings"]
    assert r.summary["landings"] >= 2
    # the highest lift is located: never below the samples, never above the arm's reach
    m = model_for(s)
    phi = r.signals["phi"][:, 0]
    assert phi.max() <= r.summary["highest_lift"] <= m.params["l1"] + m.params["l2"] + 1e-12
    assert r.summary["highest_lift"] > phi.max()


def test_the_bilateral_paper_run_is_unchanged_and_reports_where_the_floor_pulled():
    s = paper_scenario()
    assert s.unilateral is False
    d = build_diagram(s, "adaptive")
    plant = next(b for b in d.system.syslist if b.name == "plant")
    assert plant.nstates == 11 and "contact[0]" not in plant.output_labels
    r = simulate(s, "adaptive", progress=False)
    assert r.status == "completed"
    assert r.summary["negative_lambda_h_count"] >= 1
    assert r.summary["min_lambda_h"] < -1e3  # the paper's floor pulls with about 1.5 kN
    start, end = r.summary["negative_lambda_h_span"]
    assert 0 <= start < end <= s.horizon
    for key in ("lift_offs", "landings", "unilateral_events"):
        assert key not in r.summary


def test_the_engine_of_a_unilateral_floor_has_the_mode_and_its_output():
    d = build_diagram(_drop(), "nonadaptive")
    eng = Engine(d)
    plant = next(b for b in eng.compiled.blocks if b["name"] == "plant")
    assert plant["x"].stop - plant["x"].start == 12
    assert d.x0[plant["x"].start + 11] == 0.0  # released above the floor: in the air
    d_on = build_diagram(dataclasses.replace(_drop(), q0=None, on_constraint=True),
                         "nonadaptive")
    assert d_on.x0[plant["x"].start + 11] == 1.0
    y = eng.outputs(0.0, d.x0)
    assert y[eng.idx["lambda_h"]][0] == 0.0
    assert ca.DM(y[eng.idx["contact"]]).full().ravel()[0] == 0.0


@pytest.mark.parametrize("value", ['"yes"', "1", "[true]"])
def test_unilateral_not_a_boolean_is_refused_in_one_line(tmp_path, value):
    (tmp_path / "s.toml").write_text(f"[constraint]\nunilateral = {value}\n"
                                     "[simulation]\nhorizon = 0.5\n", encoding="utf-8")
    proc = posforce("simulate", "--scenario", "s.toml", "--out", "out", cwd=tmp_path,
                    timeout=120)
    line = _one_line(proc.stderr)
    assert proc.returncode == 2, proc.stderr
    assert "[constraint] unilateral = " in line and "expected true or false" in line, line
    assert not (tmp_path / "out").exists()


def test_unilateral_with_a_sample_period_or_the_python_engine_is_refused():
    with pytest.raises(ScenarioError, match="unilateral = true: not with"):
        parse_scenario("[constraint]\nunilateral = true\n[control]\nsample_period = 0.001\n")
    with pytest.raises(ScenarioError, match="unilateral = true: needs"):
        parse_scenario('[constraint]\nunilateral = true\n[simulation]\nengine = "python"\n')
    assert parse_scenario("[constraint]\nunilateral = true\n").unilateral is True
    assert parse_scenario("[constraint]\nunilateral = false\n").unilateral is False


def test_the_recording_marks_every_event(tmp_path):
    q = ", ".join(repr(float(v)) for v in _q_above(DROP))
    (tmp_path / "s.toml").write_text(
        f"[constraint]\nunilateral = true\n[initial]\nq = [{q}]\non_constraint = false\n"
        "[simulation]\nhorizon = 0.2\nsegments = 2\n", encoding="utf-8")
    proc = posforce("simulate", "--scenario", "s.toml", "--case", "nonadaptive", "--out",
                    "out", "--no-figures", "--json", cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rrd = sorted((tmp_path / "out").glob("*.rrd"))
    assert rrd
    t, signals, static = read_recording(rrd[0])
    assert "/events" in static["entities"]
    assert check_recording(t, signals, static) == []
    events = static["extra"]["unilateral_events"]
    assert [e["kind"] for e in events] == ["landing"]
    assert static["scenario"]["constraint"]["unilateral"] is True
    summary = json.loads(proc.stdout)
    assert "landing" in json.dumps(summary)


def test_a_chunk_that_fails_past_an_unseen_landing_is_halved(dropped, monkeypatch):
    """A 3 s horizon with chunks of 1024 output intervals in the air too: the first chunk
    runs the free motion through the floor past the landing and CVODES fails there; the
    halved chunks find the same landing."""
    import posforce.simulation.unilateral as unilateral

    monkeypatch.setattr(unilateral, "AIR_CHUNK_INTERVALS", 1024)
    _, short = dropped
    r = simulate(_drop(horizon=3.0), "nonadaptive", progress=False)
    assert r.status == "completed", r.message
    ev, ref = r.summary["unilateral_events"], short.summary["unilateral_events"]
    assert [e["kind"] for e in ev] == ["landing"]
    assert abs(ev[0]["t"] - ref[0]["t"]) < 1e-12


def test_the_summary_table_shows_the_floor_counts_not_the_event_list(dropped):
    from posforce.report.summary import format_summary

    _, r = dropped
    table = format_summary({"nonadaptive": r.summary})
    rows = {line.split("  ")[0] for line in table.splitlines()}
    assert {"lift_offs", "landings", "time_in_air [s]", "highest_lift (max phi) [m]",
            "landing_speeds (J_w w_dot before each landing) [m/s]"} <= rows
    assert "unilateral_events" not in table


def test_unilateral_is_a_sweep_axis():
    from posforce.studies.sweepfile import parse_sweep, point_scenario_text, sweep_points

    sweep = parse_sweep('name = "floor"\ncases = ["nonadaptive"]\nmetrics = ["peak_abs_torque"]\n'
                        '[axes]\n"constraint.unilateral" = [false, true]\n')
    points = sweep_points(sweep)
    got = [parse_scenario(point_scenario_text(points.base, points[i])).unilateral
           for i in range(len(points))]
    assert got == [False, True]


def test_more_events_than_the_zeno_guard_allows_fail_the_run_in_one_line(monkeypatch):
    """The guard: more than ZENO_EVENTS events within ZENO_WINDOW end the run as failed
    (here lowered to 1, so the touch-and-go's landing and lift-off at one instant trip it)."""
    import posforce.simulation.unilateral as unilateral

    monkeypatch.setattr(unilateral, "ZENO_EVENTS", 1)
    r = simulate(_touch_and_go(horizon=0.1), "nonadaptive", progress=False)
    assert r.status == "failed"
    assert r.message.startswith("Zeno behaviour of the unilateral floor: 2 lift-offs and "
                                "landings within 1e-06 s at t = ")
    assert "\n" not in r.message

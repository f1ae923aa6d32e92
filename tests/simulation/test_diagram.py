"""The closed loop as a python-control diagram (posforce.simulation.diagram) and its evaluation.

Same blocks in both cases, every input wired, the compiled schedule
(posforce.simulation.evaluate) equal to python-control's own evaluation, algebraic loops
refused by name, the two force loops alike, and the adaptation law with and
without parameter projection.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import control as ct
import numpy as np
import pytest

from posforce.errors import AlgebraicLoopError
from posforce.simulation.diagram import build_diagram
from posforce.simulation.evaluate import CompiledDiagram
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import load_scenario

SHORT = Path(__file__).resolve().parents[1] / "data" / "short.toml"
BASE = ["plant", "reference", "position", "force", "allocation", "contact"]
VARIANTS = [("nonadaptive", "exact"), ("nonadaptive", "sensor"), ("adaptive", "exact"),
            ("adaptive", "sensor")]
IDS = [f"{c}-{loop}" for c, loop in VARIANTS]


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SHORT)


@pytest.fixture(scope="module")
def diagrams(scenario):
    return {(c, loop): build_diagram(scenario, c, force_loop=loop) for c, loop in VARIANTS}


def _blocks(d) -> dict:
    return {sub.name: sub for sub in d.system.syslist}


# ------------------------------------------------------------------ structure

@pytest.mark.parametrize(("case", "loop"), VARIANTS, ids=IDS)
def test_block_names(diagrams, case, loop):
    d = diagrams[case, loop]
    assert isinstance(d.system, ct.InterconnectedSystem)
    names = BASE + (["sensor"] if loop == "sensor" else [])
    names += ["adaptation"] if case == "adaptive" else []
    assert [sub.name for sub in d.system.syslist] == names
    for sub in d.system.syslist:
        assert isinstance(sub, ct.NonlinearIOSystem), sub.name
        assert isinstance(sub.feedthrough, bool), sub.name
    # only the plant, the sensor and the adaptation have states (and no feedthrough)
    dynamic = {sub.name for sub in d.system.syslist if sub.nstates}
    assert dynamic == {"plant", "sensor", "adaptation"} & set(names)
    assert all(not _blocks(d)[n].feedthrough for n in dynamic)
    assert d.x0.shape == (d.system.nstates,)


@pytest.mark.parametrize("loop", ["exact", "sensor"])
def test_both_cases_share_the_blocks(diagrams, loop):
    """The adaptive loop is the nonadaptive one plus the adaptation (and a_hat wiring)."""
    na, ad = _blocks(diagrams["nonadaptive", loop]), _blocks(diagrams["adaptive", loop])
    assert set(ad) - set(na) == {"adaptation"}
    for name, sub in na.items():
        other = ad[name]
        assert other.feedthrough == sub.feedthrough, name
        assert other.state_labels == sub.state_labels, name
        extra_in = [s for s in other.input_labels if s not in sub.input_labels]
        extra_out = [s for s in other.output_labels if s not in sub.output_labels]
        assert set(sub.input_labels) <= set(other.input_labels), name
        assert set(sub.output_labels) <= set(other.output_labels), name
        if name in ("position", "force"):
            assert extra_in == ["a_hat[0]"], name  # the controllers use the estimate
        else:
            assert extra_in == [], name
        assert extra_out == (["Ys[0]"] if name == "position" else []), name
    # the adaptation closes the loop position --Ys--> adaptation --a_hat--> controllers
    adapt = ad["adaptation"]
    assert adapt.input_labels == ["Ys[0]"] and adapt.output_labels == ["a_hat[0]"]


@pytest.mark.parametrize(("case", "loop"), VARIANTS, ids=IDS)
def test_every_input_is_connected(diagrams, case, loop):
    system = diagrams[case, loop].system
    unused_inputs, unused_outputs = system.unused_signals()
    assert unused_inputs == {}
    # unused outputs are read-outs only (recorded, not fed back)
    assert set(unused_outputs.values()) <= {
        f"{b}.{s}" for b, s in [("plant", "phi[0]"), ("position", "e[0]"), ("position", "e[1]"),
                                ("position", "e[2]"), ("position", "s[0]"),
                                ("position", "s[1]"), ("position", "s[2]"),
                                ("contact", "lambda_h[0]"), ("reference", "residual[0]")]
    }
    # every input has exactly one source, and the source is a block output
    cmap = np.asarray(system.connect_map)
    assert np.all(cmap.sum(axis=1) == 1)
    assert np.all(np.isin(cmap, (0.0, 1.0)))
    CompiledDiagram(system)  # raises on an unconnected input


def test_connection_table_runs(diagrams, capsys):
    system = diagrams["adaptive", "sensor"].system
    system.connection_table(show_names=True)
    table = capsys.readouterr().out
    assert table.splitlines()[0].split() == ["signal", "|", "source", "|", "destination"]
    for name in BASE + ["sensor", "adaptation"]:
        assert name in table, name
    rows = {line.split("|")[0].strip(): line for line in table.splitlines()[2:]}
    assert "adaptation" in rows["Ys[0]"].split("|")[2]
    assert "sensor" in rows["lambda_h[0]"].split("|")[2]
    assert "force" in rows["lambda_meas[0]"].split("|")[2]
    system.connection_table()  # the default (system numbers) as well
    assert capsys.readouterr().out


# ------------------------------------------------------------------ evaluation

def _random_states(d, rng, n):
    """States around the initial one: the arm off the constraint, moving, estimates off."""
    states = []
    for _ in range(n):
        x = d.x0.copy()
        x[:7] += rng.uniform(-0.3, 0.3, 7)
        x[7:11] = rng.uniform(-1.0, 1.0, 4)
        for sub, off in zip(d.system.syslist, d.system.state_offset, strict=True):
            if sub.name == "adaptation":
                x[off:off + sub.nstates] = rng.uniform(0.3, 1.5) * d.a_true
            elif sub.name == "sensor":
                x[off:off + sub.nstates] = rng.uniform(-20.0, 40.0, sub.nstates)
        states.append((float(rng.uniform(0.0, 20.0)), x))
    return states


@pytest.mark.parametrize(("case", "loop"), VARIANTS, ids=IDS)
def test_compiled_evaluation_equals_python_control(diagrams, case, loop):
    d = diagrams[case, loop]
    compiled = CompiledDiagram(d.system)
    rng = np.random.default_rng(7)
    no_input = np.zeros(0)
    for t, x in [(0.0, d.x0.copy())] + _random_states(d, rng, 8):
        want = d.system._rhs(t, x, no_input)
        got = compiled.rhs(t, x.copy())
        assert np.all(np.isfinite(want))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))
        # all block outputs, too (python-control's static io, outputs first)
        _, ylist = d.system._compute_static_io(t, x, no_input)
        y = compiled.outputs(t, x.copy())
        np.testing.assert_allclose(y, ylist[:y.size], rtol=1e-12,
                                   atol=1e-12 * np.max(np.abs(ylist)))
    assert compiled.nfev == 9


def _two_block_loop():
    """a = b + 1 and b = 2 a, both static with feedthrough: no fixed point iteration converges."""
    a = ct.nlsys(None, lambda t, x, u, p: u + 1.0, name="blockA", inputs=["b"], outputs=["a"])
    b = ct.nlsys(None, lambda t, x, u, p: 2.0 * u, name="blockB", inputs=["a"], outputs=["b"])
    a.feedthrough = b.feedthrough = True
    return ct.interconnect([a, b], inplist=[], outlist=["a", "b"], name="loop",
                           check_unused=False)


def test_feedthrough_cycle_is_an_algebraic_loop():
    system = _two_block_loop()
    with pytest.raises(AlgebraicLoopError, match="algebraic loop") as info:
        CompiledDiagram(system)
    message = str(info.value)
    assert "blockA" in message and "blockB" in message, message
    assert isinstance(info.value, ValueError)
    # python-control itself gives up on the same system
    with pytest.raises(RuntimeError, match="algebraic loop"):
        system._rhs(0.0, np.zeros(0), np.zeros(0))
    # declared without feedthrough, the same wiring is scheduled (a state-only block)
    c = ct.nlsys(lambda t, x, u, p: -x + u, lambda t, x, u, p: x, name="blockC", inputs=["b"],
                 outputs=["a"], states=1)
    b = ct.nlsys(None, lambda t, x, u, p: 2.0 * u, name="blockB", inputs=["a"], outputs=["b"])
    c.feedthrough, b.feedthrough = False, True
    ok = ct.interconnect([c, b], inplist=[], outlist=["a", "b"], check_unused=False)
    compiled = CompiledDiagram(ok)
    x = np.array([0.5])
    np.testing.assert_allclose(compiled.rhs(0.0, x), ok._rhs(0.0, x, np.zeros(0)), rtol=1e-15)


# ------------------------------------------------------------------ runs

@pytest.fixture(scope="module")
def loops(scenario):
    """The nonadaptive case over 1 s with the exact and with the sensor force loop."""
    s = replace(scenario, horizon=1.0, segments=2)
    return {loop: simulate(s, "nonadaptive", force_loop=loop, progress=False)
            for loop in ("exact", "sensor")}


def test_exact_and_sensor_loops_agree(loops, scenario):
    exact, sensor = loops["exact"], loops["sensor"]
    assert exact.status == sensor.status == "completed"
    assert exact.summary["force_loop"] == "exact" and sensor.summary["force_loop"] == "sensor"
    np.testing.assert_array_equal(exact.t, sensor.t)
    # the position errors: the same (the force loop acts on the constrained direction)
    np.testing.assert_allclose(sensor.signals["e"], exact.signals["e"], rtol=0, atol=2e-5)
    np.testing.assert_allclose(sensor.signals["phi"], exact.signals["phi"], rtol=0, atol=1e-9)
    # the force: nearly the same once the sensor (tau = 1 ms) has caught up
    tau = scenario.sensor_tau
    late = exact.t >= 50 * tau
    diff = np.abs(sensor.signals["lambda_h"] - exact.signals["lambda_h"])[late, 0]
    scale = float(np.max(np.abs(exact.signals["lambda_h"][late])))
    assert diff.max() < 0.02 * scale, (diff.max(), scale)
    assert np.abs(sensor.signals["e_lambda"][-1, 0] - exact.signals["e_lambda"][-1, 0]) < 0.05


def test_projection_keeps_the_estimate_within_its_bounds(scenario):
    lo, hi = 0.25, 2.0
    s = replace(scenario, horizon=1.0, segments=2, projection=(lo, hi))
    run = simulate(s, "adaptive", progress=False)
    assert run.status == "completed"
    b = run.a_true[0]
    a_hat = run.signals["a_hat"][:, 0]
    assert a_hat[0] == pytest.approx(s.a_hat0_ratio * b)
    slack = 1e-5 * b  # the solver may step a hair past a bound before the law freezes
    assert a_hat.min() >= lo * b - slack, a_hat.min() / b
    assert a_hat.max() <= hi * b + slack, a_hat.max() / b
    assert a_hat.min() <= lo * b * (1 + 1e-3)  # the lower bound is reached: it does act
    assert np.all(np.isfinite(run.signals["e"]))


def test_without_projection_the_printed_law_leaves_the_bounds(scenario):
    s = replace(scenario, horizon=0.02, segments=1, output_dt=0.001)
    assert s.projection is None
    run = simulate(s, "adaptive", progress=False)
    assert run.status == "completed"
    ratio = run.signals["a_hat"][:, 0] / run.a_true[0]
    assert ratio[0] == pytest.approx(0.5)
    assert ratio.min() < 0.0  # far below the bound 0.25 b, even negative
    assert ratio.max() > 2.0
    assert run.t[np.argmin(ratio)] < 0.1


# ------------------------------------------------------------------ actuators, sensor bias

def _paper_text() -> str:
    from posforce.simulation.scenario import packaged_scenario_text

    return packaged_scenario_text("paper")[0]


@pytest.mark.parametrize("case", ["nonadaptive", "adaptive"])
def test_the_paper_scenario_is_unchanged_by_absent_actuators_and_a_zero_bias(case):
    from posforce.simulation.engine import Engine
    from posforce.simulation.scenario import parse_scenario

    paper = parse_scenario(_paper_text(), "paper.toml")
    # an [actuators] table without a limit and a zero bias: the features off
    off = parse_scenario(_paper_text() + "\n[actuators]\n\n[sensor]\nbias = 0.0\n", "off.toml")
    assert off.torque_limit is None and paper.torque_limit is None
    d_paper, d_off = build_diagram(paper, case), build_diagram(off, case)
    names = [sub.name for sub in d_off.system.syslist]
    assert names == [sub.name for sub in d_paper.system.syslist]
    assert "actuators" not in names and "u_cmd" not in CompiledDiagram(
        d_off.system).signal_index()
    e_paper, e_off = Engine(d_paper), Engine(d_off)
    assert e_off.sx["rhs"].serialize() == e_paper.sx["rhs"].serialize()
    assert np.array_equal(e_off.theta, e_paper.theta)
    horizon = 0.5
    runs = [simulate(replace(s, horizon=horizon), case, progress=False) for s in (paper, off)]
    # every signal but the drawing points p_*: at this commit Engine.trace lays them out
    # by the number of points a flush traces, which depends on wall time (not on the
    # diagram), so two runs of one diagram can differ there
    for name, value in runs[0].signals.items():
        if not name.startswith("p_"):
            assert np.array_equal(runs[1].signals[name], value), name
    assert np.array_equal(runs[1].dense_t, runs[0].dense_t)
    # and a limit puts the block in: the run then differs
    limited = replace(paper, torque_limit=np.full(4, 100.0))
    d = build_diagram(limited, case)
    assert [sub.name for sub in d.system.syslist][:7] == BASE + ["actuators"]
    assert Engine(d).sx["rhs"].serialize() != e_paper.sx["rhs"].serialize()


def test_a_sensor_bias_shifts_the_steady_force_by_kf_over_1_plus_kf():
    """With the sensor loop the force law (26) feeds back lambda_meas = lambda_lag + bias;
    the allocation (24) keeps u_f out of the motion, so at steady state the contact force
    changes by d lambda_h = -K_f (d lambda_h + bias): -K_f / (1 + K_f) bias."""
    from posforce.simulation.scenario import paper_scenario

    base = replace(paper_scenario(), force_loop="sensor", horizon=3.0)
    bias = 2.0
    runs = {b: simulate(replace(base, sensor_bias=np.array([b])), "nonadaptive",
                        progress=False) for b in (0.0, bias, -bias)}
    kf = float(base.gains.Kf[0, 0])
    for b in (bias, -bias):
        shift = runs[b].summary["final_e_lambda"] - runs[0.0].summary["final_e_lambda"]
        assert abs(shift - (-kf / (1 + kf) * b)) <= 1e-6 * abs(b), (b, shift)
    # the diagram refuses a bias on the exact loop (it has no sensor)
    with pytest.raises(ValueError, match="bias"):
        build_diagram(replace(base, sensor_bias=np.array([bias])), force_loop="exact")

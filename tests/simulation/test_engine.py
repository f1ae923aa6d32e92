"""The engine (posforce.simulation.engine): the diagram as one CasADi Function.

Its right-hand side and outputs equal python-control's own evaluation of the
diagram; control.input_output_response on the diagram agrees with a run; CVODES on
it agrees with scipy's DOP853 at rtol 1e-10, peaks (located between output points)
to 1e-8 against a 2 us sampling; new gains are new values, not a new library; an
edited law is a new library and the old one is never loaded; a second process
loads the library without building it; without a C compiler the engine runs on
CasADi's virtual machine; a user's own Python block runs on the python engine
with one notice; the recorder is fed between segments.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import control as ct
import numpy as np
import pytest

from posforce.blocks.ports import vec
from posforce.errors import ScenarioError
from posforce.simulation import runner
from posforce.simulation.diagram import build_diagram
from posforce.simulation.engine import Engine, NoLaw
from posforce.simulation.evaluate import CompiledDiagram
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import load_scenario, paper_scenario, scenario_from_dict

SHORT = Path(__file__).resolve().parents[1] / "data" / "short.toml"
VARIANTS = [("nonadaptive", "exact"), ("nonadaptive", "sensor"), ("adaptive", "exact"),
            ("adaptive", "sensor")]
RECORDED = ("q", "dw", "e", "lambda_h", "e_lambda", "phi", "u", "u_p", "u_f", "s", "a_hat", "V",
            "p_tip")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SHORT)


def _states(d, rng, n):
    out = []
    for _ in range(n):
        x = d.x0.copy()
        x[:7] += rng.uniform(-0.3, 0.3, 7)
        x[7:11] = rng.uniform(-1.0, 1.0, 4)
        x[11:] += rng.uniform(-0.5, 0.5, x.size - 11)
        out.append((float(rng.uniform(0.0, 20.0)), x))
    return out


@pytest.mark.parametrize(("case", "loop"), VARIANTS, ids=[f"{c}-{x}" for c, x in VARIANTS])
def test_the_compiled_right_hand_side_equals_python_controls_evaluation(scenario, case, loop):
    d = build_diagram(scenario, case, force_loop=loop)
    eng = Engine(d)
    rng = np.random.default_rng(3)
    for t, x in [(0.0, d.x0.copy())] + _states(d, rng, 6):
        want = d.system._rhs(t, x, np.zeros(0))
        got = eng.rhs(t, x)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))
        _, ylist = d.system._compute_static_io(t, x, np.zeros(0))
        y = eng.outputs(t, x)
        np.testing.assert_allclose(y, ylist[:y.size], rtol=1e-12,
                                   atol=1e-12 * np.max(np.abs(ylist)))


def test_a_wrong_gain_in_the_compiled_engine_is_caught(scenario):
    """The comparison above can fail: the engine's parameters are its own arguments."""
    d = build_diagram(scenario, "nonadaptive")
    eng = Engine(d)
    eng.set_params({"pos_Kp": 1.01 * eng.compiled.params["pos_Kp"]})  # one per cent off
    x = d.x0.copy()
    x[7:11] = 0.5
    want = d.system._rhs(0.5, x, np.zeros(0))
    assert np.max(np.abs(eng.rhs(0.5, x) - want)) > 1e-6 * np.max(np.abs(want))


def test_new_gains_are_new_values_of_theta_not_a_new_library(scenario):
    """A sweep over K_f: the same library, the python-control answer with the new gain; a
    value of another shape is refused, naming the parameter."""
    d = build_diagram(scenario, "nonadaptive")
    eng = Engine(d)
    x = d.x0.copy()
    x[7:11] = 0.3
    for kf in (0.5, 2.0, 7.0):
        params = {"force_Kf": np.array([[kf]])}
        eng.set_params(params)
        again = Engine(d)
        assert again.library == eng.library and not again.built_now
        d.system._update_params(params)  # python-control's own way to new parameters
        want = d.system._rhs(0.2, x, np.zeros(0))
        got = eng.rhs(0.2, x)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))
    assert "force_Kf" in eng.layout.slices
    with pytest.raises(ValueError, match="pos_Kp"):
        eng.set_params({"pos_Kp": np.eye(2)})


def _peaks_2us(s, case, rtol):
    """The monitored signals' peaks from a 2 us sampling of scipy's DOP853 (dense output)
    stepping the engine's right-hand side, over the whole horizon."""
    from scipy.integrate import solve_ivp

    d = build_diagram(s, case)
    eng = Engine(d)
    sol = solve_ivp(eng.rhs, (0.0, s.horizon), d.x0, method="DOP853", rtol=rtol,
                    atol=rtol * 1e-2, dense_output=True)
    t = np.append(np.arange(0.0, s.horizon, 2e-6), s.horizon)
    m = np.vstack([eng.monitored(t[i:i + 20000], sol.sol(t[i:i + 20000]).T)
                   for i in range(0, t.size, 20000)])
    # each extreme sample refined on a 2 ns sampling of the dense output around it
    best = {}
    for j in range(m.shape[1]):
        for score in (np.abs(m[:, j]), m[:, j], -m[:, j]):
            k = int(np.argmax(score))
            tt = np.linspace(t[max(k - 1, 0)], t[min(k + 1, t.size - 1)], 2001)
            fine = eng.monitored(tt, sol.sol(tt).T)[:, j]
            best.setdefault(j, []).append(fine)
    out = {}
    for name, sl in eng.monitor_slices.items():
        cols = range(sl.start, sl.stop)
        v = [np.concatenate([m[:, j]] + best[j]) for j in cols]
        out[name] = (np.array([np.abs(c).max() for c in v]), np.array([c.min() for c in v]),
                     np.array([c.max() for c in v]))
    return out, sol


@pytest.mark.parametrize("case", ["nonadaptive", "adaptive"])
def test_the_engine_against_scipys_dop853_at_rtol_1e_10_peaks_to_1e_8(case):
    """The default method (CVODES, at AUTO_TOLERANCE_FACTOR of the scenario's rtol 1e-10)
    against scipy's DOP853 at rtol 1e-10 on the same Function, sampled every 2 us (each
    extreme sample refined on a 2 ns sampling of DOP853's dense output): the summary's
    peaks (located between the output points, see runner) agree to 1e-8 of each peak,
    and so do the final states."""
    s = replace(paper_scenario(), horizon=0.3, segments=1, rtol=1e-10, atol=1e-12,
                method="auto")
    run = simulate(s, case, progress=False)
    assert run.engine == "compiled" and run.status == "completed"
    ref, sol = _peaks_2us(s, case, 1e-10)
    summ = run.summary
    checks = [(summ[f"peak_abs_e{i + 1}"], ref["e"][0][i]) for i in range(3)]
    checks += [(summ["peak_abs_e_lambda"], ref["e_lambda"][0][0]),
               (summ["peak_abs_u_f"], ref["u_f"][0][0])]
    checks += [(v, w) for v, w in zip(summ["peak_abs_torque_each"], ref["u"][0], strict=True)]
    if case == "adaptive":
        checks += [(summ["max_a_hat"][0], ref["a_hat"][2][0]),
                   (summ["min_a_hat"][0], ref["a_hat"][1][0])]
    for got, want in checks:
        assert abs(got - want) <= 1e-8 * abs(want), (got, want)
    x_end = sol.sol(s.horizon)
    q_end = run.signals["q"][-1]
    np.testing.assert_allclose(q_end, x_end[:7], rtol=0, atol=1e-8 * np.max(np.abs(x_end)))


def test_the_located_peaks_are_not_below_a_2us_sampling_at_default_tolerances():
    """The default run's peaks over the adaptive start-up transient: never below the
    2 us sampling of the same run's accuracy class by more than its own integration
    error, and above what the 10 ms grid alone shows."""
    s = replace(paper_scenario(), horizon=0.3, segments=1)
    run = simulate(s, "adaptive", progress=False)
    ref, _ = _peaks_2us(s, "adaptive", 1e-10)
    for key, name in (("peak_abs_e_lambda", "e_lambda"), ("peak_abs_u_f", "u_f")):
        want = ref[name][0][0]
        assert abs(run.summary[key] - want) <= 1e-4 * want, (key, run.summary[key], want)
        assert run.summary[key] > float(np.max(np.abs(run.signals[name])))


def test_input_output_response_on_the_diagram_agrees_with_the_compiled_engine(scenario):
    # 0.05 s of the transient (python-control evaluates the diagram block by block in
    # Python: about 15 s of LSODA for it on 2 loaded cores; 0.15 s took 58 s)
    s = replace(scenario, horizon=0.05, segments=1, output_dt=0.05)
    d = build_diagram(s, "adaptive")
    run = simulate(s, "adaptive", progress=False)
    resp = ct.input_output_response(d.system, run.t, 0.0, d.x0, solve_ivp_method="LSODA",
                                    solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10},
                                    return_x=True)
    q = resp.states[:7].T
    assert q.shape == (2, 7)
    np.testing.assert_allclose(q, run.signals["q"], rtol=0, atol=1e-5)


def _saturated(d, limit):
    """The diagram with a torque saturation (a plain Python block) before the plant."""
    subs = list(d.system.syslist)
    i = [s.name for s in subs].index("allocation")
    alloc = subs[i].copy(name="allocation")
    alloc.update_names(outputs=vec("u_cmd", 4))
    sat = ct.nlsys(None, lambda t, x, u, p: np.clip(u, -limit, limit), name="saturation",
                   inputs=vec("u_cmd", 4), outputs=vec("u", 4))
    subs[i] = alloc
    subs.append(sat)
    system = ct.interconnect(subs, inplist=[], outlist=d.outlist, name="saturated",
                             check_unused=False)
    return replace(d, system=system, x0=np.concatenate((d.x0, np.zeros(0))))


def test_a_users_python_block_runs_on_the_python_engine_with_one_notice(scenario, capfd):
    s = replace(scenario, horizon=0.2, segments=1)
    d = build_diagram(s, "nonadaptive")
    limit = 200.0
    sat = _saturated(d, limit)
    with pytest.raises(NoLaw, match="saturation"):
        Engine(sat)
    capfd.readouterr()
    run = simulate(s, "nonadaptive", diagram=sat, progress=False)
    err = capfd.readouterr().err.strip().splitlines()
    assert run.status == "completed" and run.engine == "python"
    assert len(err) == 1 and "saturation" in err[0] and "python engine" in err[0], err
    assert np.max(np.abs(run.signals["u"])) <= limit
    free = simulate(s, "nonadaptive", progress=False)
    assert np.max(np.abs(free.signals["u"])) > limit  # the saturation acts


def test_the_engine_key_is_validated():
    with pytest.raises(ScenarioError, match=r"\[simulation\] engine = 'fast'"):
        scenario_from_dict({"simulation": {"engine": "fast"}})
    assert scenario_from_dict({"simulation": {"engine": "python"}}).engine == "python"
    assert paper_scenario().engine == "compiled"


def test_peaks_do_not_grow_when_the_output_grid_is_ten_times_finer():
    s = replace(paper_scenario(), horizon=0.3, segments=1, output_dt=0.01)
    coarse = simulate(s, "adaptive", progress=False)
    fine = simulate(replace(s, output_dt=0.001), "adaptive", progress=False)
    for key in ("peak_abs_e_lambda", "peak_abs_e3"):
        assert fine.summary[key] <= coarse.summary[key] * (1 + 1e-6), key
    assert fine.summary["peak_abs_a_hat"][0] <= coarse.summary["peak_abs_a_hat"][0] * (1 + 1e-6)
    # and the grid alone would have missed the peak of the transient
    grid_peak = float(np.max(np.abs(coarse.signals["e_lambda"])))
    assert coarse.summary["peak_abs_e_lambda"] > grid_peak
    assert coarse.dense_t.size > 0 and np.all(np.diff(coarse.dense_t) > 0)


class _Recorder:
    def __init__(self):
        self.calls = []

    def log_segment(self, t, signals):
        self.calls.append(np.asarray(t).copy())

    def finish(self, summary):
        self.summary = summary


def test_the_recorder_is_fed_between_segment_ends(monkeypatch, scenario):
    s = replace(scenario, horizon=0.5, segments=1)
    monkeypatch.setattr(runner, "FLUSH_WALL_S", 0.0)  # flush after every chunk
    rec = _Recorder()
    run = simulate(s, "nonadaptive", recorder=rec, progress=False)
    assert run.status == "completed"
    assert len(rec.calls) > 3  # one segment, yet several flushes
    np.testing.assert_array_equal(np.concatenate(rec.calls), run.t)


def test_an_interrupt_keeps_everything_up_to_the_last_flush(monkeypatch, scenario):
    s = replace(scenario, horizon=1.0, segments=1)
    monkeypatch.setattr(runner, "FLUSH_WALL_S", 0.0)
    rec = _Recorder()

    def stop_late(t, signals):
        if t[-1] > 0.5:
            raise KeyboardInterrupt

    run = simulate(s, "nonadaptive", recorder=rec, progress=False, on_segment=stop_late)
    assert run.status == "interrupted"
    assert 0.5 < run.t[-1] < 1.0
    np.testing.assert_array_equal(np.concatenate(rec.calls), run.t)
    assert rec.summary["status"] == "interrupted"


def test_the_compiled_schedule_is_the_python_one(scenario):
    d = build_diagram(scenario, "adaptive")
    c = CompiledDiagram(d.system)
    names = [c.blocks[i]["name"] for i in c.rhs_order]
    assert names.index("plant") < names.index("position") < names.index("allocation")
    assert "contact" not in names
    eng = Engine(d, c)
    assert eng.backend == "C" and eng.library.name.startswith("engine_")


def test_method_auto_is_cvodes_with_each_cases_method(scenario):
    s = replace(scenario, horizon=0.1, segments=1, method="auto")
    adaptive = simulate(s, "adaptive", progress=False)
    assert adaptive.summary["solver"] == f"{runner.AUTO_METHODS['adaptive']} (C) [auto]"
    nonadaptive = simulate(s, "nonadaptive", progress=False)
    assert nonadaptive.summary["solver"] == f"{runner.AUTO_METHODS['nonadaptive']} (C) [auto]"
    slow = simulate(s, "adaptive", progress=False, engine="python")
    assert slow.summary["solver"] == "LSODA [auto]"
    assert runner.resolve_method("auto", "adaptive", True, "sensor") == runner.AUTO_SENSOR


def test_scipys_solvers_run_on_the_same_function(scenario):
    s = replace(scenario, horizon=0.1, segments=1, rtol=1e-9, atol=1e-11)
    ref = simulate(replace(s, method="cvodes-bdf"), "nonadaptive", progress=False)
    for method in ("RK45", "LSODA"):
        run = simulate(replace(s, method=method), "nonadaptive", progress=False)
        assert run.summary["solver"] == f"{method} (C)" and run.engine == "compiled"
        np.testing.assert_allclose(run.signals["q"], ref.signals["q"], rtol=0, atol=1e-6)


def test_the_sensor_loop_runs_on_cvodes_bdf(scenario):
    """tau = 1 ms makes the loop stiff: BDF with the compiled Jacobian."""
    s = replace(scenario, horizon=0.05, segments=1, method="auto", force_loop="sensor")
    run = simulate(s, "nonadaptive", progress=False)
    assert run.status == "completed" and run.method == runner.AUTO_SENSOR == "cvodes-bdf"


CHILD = textwrap.dedent("""
    import json, sys
    from dataclasses import replace
    import posforce.blocks.force as frc
    if sys.argv[1] == "edited":
        law = frc.force_law
        frc.force_law = lambda v, lambda_d, Kf, lambda_h: 1.0001 * law(v, lambda_d, Kf, lambda_h)
    from posforce.simulation.scenario import paper_scenario
    from posforce.simulation.diagram import build_diagram
    from posforce.simulation.engine import Engine
    s = replace(paper_scenario(), force_loop="sensor")
    d = build_diagram(s, "nonadaptive")
    eng = Engine(d)
    maps = open("/proc/self/maps").read()
    loaded = sorted({line.split()[-1] for line in maps.splitlines()
                     if "/engine_" in line and line.endswith(".so")})
    print(json.dumps({"library": str(eng.library), "built": eng.built_now, "loaded": loaded,
                      "rhs": list(eng.rhs(0.1, d.x0 + 0.01))}))
""")


def _child(*args, env=None):
    import json

    out = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True,
                         timeout=600, env=env)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


def test_a_second_process_loads_the_library_without_building_it():
    _child("original")
    again, _ = _child("original")
    assert not again["built"] and again["loaded"] == [again["library"]]


def test_editing_a_law_builds_a_new_library_and_never_loads_the_old_one():
    original, _ = _child("original")
    edited, _ = _child("edited")
    assert edited["library"] != original["library"]
    assert original["library"] not in edited["loaded"]
    assert edited["loaded"] == [edited["library"]]
    assert not np.allclose(edited["rhs"], original["rhs"], rtol=1e-9, atol=0)


def test_a_path_without_a_c_compiler_runs_on_the_virtual_machine(tmp_path):
    import os

    env = dict(os.environ, PATH=str(tmp_path))
    env.pop("CC", None)
    vm, err = _child("original", env=env)
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and "no C compiler" in lines[0] and "virtual machine" in lines[0]
    assert vm["library"] == "None" and vm["loaded"] == []
    compiled, _ = _child("original")
    np.testing.assert_allclose(vm["rhs"], compiled["rhs"], rtol=1e-12, atol=1e-9)



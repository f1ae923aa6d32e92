"""The compiled engine (posforce.simulation.engine): the same numbers as the python engine.

The compiled right-hand side equals python-control's own evaluation of the
diagram; runs on both engines agree (tight tolerances: to 1e-8 of each signal's
peak, start-up transient included; default tolerances: adaptive after 2 s to 1e-3,
nonadaptive throughout to 1e-6); a user's own Python block runs on the python
engine with one notice; a second process loads every compiled function from
numba's cache; peaks are taken between output points; the recorder is fed
between segments.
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
from posforce.simulation.engine import NoKernel, compiled_engine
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
    eng = compiled_engine(d)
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
    eng = compiled_engine(d)
    eng.set_params({"pos_Kp": 1.01 * eng.compiled.params["pos_Kp"]})  # one per cent off
    x = d.x0.copy()
    x[7:11] = 0.5
    want = d.system._rhs(0.5, x, np.zeros(0))
    assert np.max(np.abs(eng.rhs(0.5, x) - want)) > 1e-6 * np.max(np.abs(want))


def test_new_gains_are_new_values_of_theta_not_a_new_compilation(scenario):
    """A sweep over K_f: the same engine text and compiled rhs, the python-control answer
    with the new gain; a change of shape is refused."""
    d = build_diagram(scenario, "nonadaptive")
    eng = compiled_engine(d)
    x = d.x0.copy()
    x[7:11] = 0.3
    eng.rhs(0.2, x)
    signatures = len(eng.module.rhs.signatures)
    for kf in (0.5, 2.0, 7.0):
        params = {"force_Kf": np.array([[kf]])}
        eng.set_params(params)
        again = compiled_engine(d)
        assert again.path == eng.path
        d.system._update_params(params)  # python-control's own way to new parameters
        want = d.system._rhs(0.2, x, np.zeros(0))
        got = eng.rhs(0.2, x)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))
    assert len(eng.module.rhs.signatures) == signatures
    assert "theta" in eng.path.read_text() and "force_Kf" not in eng.path.read_text()
    with pytest.raises(ValueError, match="structure"):
        eng.set_params({"pos_Kp": np.eye(2)})


def test_the_compiled_integrator_steps_as_scipys_rk45(scenario):
    """engine_rk45 is scipy's RK45 step for step: same evaluations, same trajectory."""
    s = replace(scenario, horizon=0.3, method="RK45", segments=1)
    fast = simulate(s, "nonadaptive", progress=False)
    slow = simulate(s, "nonadaptive", progress=False, engine="python")
    assert fast.summary["solver"] == "RK45 (compiled)" and slow.summary["solver"] == "RK45"
    assert fast.extra["rhs_evaluations"] == slow.extra["rhs_evaluations"]
    np.testing.assert_allclose(fast.signals["q"], slow.signals["q"], rtol=0, atol=1e-9)


def _agree(a, b, rel, after=0.0, floor=1e-12):
    """Every recorded signal within rel of its peak (plus ``floor``, for phi: roundoff on
    the constraint, ~1e-13 m, whose 'peak' is noise)."""
    keep = a.t >= after
    np.testing.assert_array_equal(a.t, b.t)
    for name in RECORDED:
        x, y = a.signals[name][keep], b.signals[name][keep]
        if not x.size:
            continue
        scale = max(float(np.max(np.abs(y))), 1e-300)
        err = float(np.max(np.abs(x - y)))
        assert err <= rel * scale + floor, (name, err, scale)


@pytest.mark.parametrize("case", ["nonadaptive", "adaptive"])
def test_at_tight_tolerances_the_engines_agree_to_1e_8_of_each_peak(case):
    """rtol 1e-10, atol 1e-12, against the python engine's DOP853, transient included.

    The same solver on the compiled engine agrees to 1e-8; another solver (the compiled
    RK45 and BDF, LSODA) too in the nonadaptive case, while in the adaptive transient the
    reference's own integration error is larger than that (DOP853 at rtol 1e-10 and at
    1e-12 differ by 6e-8 of the peak of b_hat), so there they agree to 1e-6.
    """
    s = replace(paper_scenario(), horizon=0.5, segments=2, rtol=1e-10, atol=1e-12)
    ref = simulate(replace(s, method="DOP853"), case, engine="python", progress=False)
    assert ref.engine == "python"
    for method in ("DOP853", "RK45", "BDF", "LSODA"):
        run = simulate(replace(s, method=method), case, engine="compiled", progress=False)
        assert run.engine == "compiled"
        assert run.summary["solver"].endswith("(compiled)") == (method in ("RK45", "BDF"))
        rel = 1e-8 if method == "DOP853" or case == "nonadaptive" else 1e-6
        _agree(run, ref, rel)


def test_at_default_tolerances_the_engines_agree_after_the_transient():
    """The default path (method auto: the compiled BDF nonadaptive, the compiled RK45
    adaptive) against the python engine with scipy's solver of the same method.  (Two
    different methods at rtol 1e-6 differ by their own errors, ~1e-6 of the peak: the
    engines would not be what is compared.)"""
    s = replace(paper_scenario(), horizon=4.0, segments=4)
    assert s.method == "auto"
    for case, rel, after in (("nonadaptive", 1e-6, 0.0), ("adaptive", 1e-3, 2.0)):
        fast = simulate(s, case, progress=False)
        method = runner.AUTO_METHODS[case]
        assert fast.summary["solver"] == f"{method} (compiled) [auto]"
        slow = simulate(replace(s, method=method), case, engine="python", progress=False)
        assert slow.summary["solver"] == method
        _agree(fast, slow, rel, after)


def test_input_output_response_on_the_diagram_agrees_with_the_compiled_engine(scenario):
    s = replace(scenario, horizon=0.15, segments=1, output_dt=0.05)
    d = build_diagram(s, "adaptive")
    run = simulate(s, "adaptive", progress=False)
    resp = ct.input_output_response(d.system, run.t, 0.0, d.x0, solve_ivp_method=s.method,
                                    solve_ivp_kwargs={"rtol": s.rtol, "atol": s.atol},
                                    return_x=True)
    q = resp.states[:7].T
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
    with pytest.raises(NoKernel, match="saturation"):
        compiled_engine(sat)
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


PROBE = textwrap.dedent("""
    import json, sys
    from dataclasses import replace
    from posforce.simulation.scenario import paper_scenario
    from posforce.simulation.runner import simulate
    from posforce.simulation.engine import compiled_engine
    from posforce.simulation.diagram import build_diagram
    import numba
    s = replace(paper_scenario(), horizon=0.05, segments=1)  # method auto, as a user's run
    for case in ("nonadaptive", "adaptive"):
        simulate(s, case, progress=False)
    eng = compiled_engine(build_diagram(s, "adaptive"))
    mods = [eng.module, sys.modules[eng.module.k0_plant_out.py_func.__module__]]
    import posforce.blocks.position as pos, posforce.blocks.force as frc
    mods += [pos, frc]
    hits = misses = 0
    for m in mods:
        for v in vars(m).values():
            if isinstance(v, numba.core.registry.CPUDispatcher):
                hits += sum(v.stats.cache_hits.values())
                misses += sum(v.stats.cache_misses.values())
    print(json.dumps({"hits": hits, "misses": misses}))
""")


def test_a_second_process_loads_the_compiled_engine_from_the_cache():
    import json

    def run():
        out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                             timeout=900, check=True).stdout
        return json.loads(out.strip().splitlines()[-1])

    run()  # compiles what is not cached yet
    second = run()
    assert second["misses"] == 0, second
    # the engine's entry points a compiled run calls (trace, the integrator's advance)
    # load from the cache; the kernels and laws they call are linked into them and are
    # not compiled again
    assert second["hits"] >= 2, second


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
    text = compiled_engine(d, c).path.read_text()
    names = [c.blocks[i]["name"] for i in c.rhs_order]
    assert names.index("plant") < names.index("position") < names.index("allocation")
    assert "contact" not in names and "rhs = njit(cache=True)(rhs)" in text


def _variant_mismatches(fn, model, rng) -> list[str]:
    """The generated bundles whose numba variants (``name_nb``, the tracer's, and
    ``name_into``, what the compiled kernels call, given arrays full of NaN that it must
    overwrite) differ from the Python function (what the verification checks) at random
    points; run as Python, a variant is the very code numba compiles."""
    import inspect

    sizes = {"q": 7, "dq": 7, "ddq": 7, "dw": 4, "zr_d": 3, "zr_dd": 3}
    bad = []
    for name in sorted(n[:-3] for n in vars(fn) if n.endswith("_nb")):
        for _ in range(3):
            args = [model.p if a == "p" else rng.uniform(-1.0, 1.0, sizes[a])
                    for a in inspect.signature(getattr(fn, name)).parameters]
            want = getattr(fn, name)(*args)
            got = getattr(fn, name + "_nb")(*args)
            into = tuple(np.full(w.shape, np.nan) for w in want)
            getattr(fn, name + "_into")(*args, *into)
            for variant, out in (("_nb", got), ("_into", into)):
                if len(out) != len(want) or not all(
                        g.shape == w.shape and np.allclose(g, w, rtol=1e-13, atol=1e-13)
                        for g, w in zip(out, want, strict=True)):
                    bad.append(name + variant)
            if bad:
                break
    return bad


def test_the_numba_variant_of_every_generated_function_equals_the_python_one(scenario):
    model = build_diagram(scenario, "adaptive").model
    rng = np.random.default_rng(5)
    assert _variant_mismatches(model.fn, model, rng) == []
    assert model.jit.plant_into.py_func is model.fn.plant_into  # what the kernels call


def test_a_wrong_entry_in_a_numba_variant_is_caught(scenario, monkeypatch):
    model = build_diagram(scenario, "adaptive").model
    real = model.fn.plant_nb

    def mutant(q, dw, p):
        T, M1, *rest = real(q, dw, p)
        M1 = M1.copy()
        M1[3, 3] *= 1.0 + 1e-9
        return (T, M1, *rest)

    monkeypatch.setattr(model.fn, "plant_nb", mutant)
    assert _variant_mismatches(model.fn, model, np.random.default_rng(5)) == ["plant_nb"]


def test_an_entry_an_into_variant_leaves_unwritten_is_caught(scenario, monkeypatch):
    """plant_into must write every entry (zeros included): the kernels' work arrays hold
    the last evaluation's values."""
    model = build_diagram(scenario, "adaptive").model
    real = model.fn.plant_into

    def mutant(q, dw, p, T, M1, *rest):
        real(q, dw, p, T, M1, *rest)
        M1[0, 3] = np.nan  # as if the entry were skipped

    monkeypatch.setattr(model.fn, "plant_into", mutant)
    assert _variant_mismatches(model.fn, model, np.random.default_rng(5)) == ["plant_into"]


def test_a_run_compiles_no_bundle_that_compiled_code_does_not_call(scenario):
    import re

    from posforce.blocks.kernels import kernel_source

    s = replace(scenario, horizon=0.05, segments=1)
    run = simulate(s, "adaptive", progress=False)
    assert run.engine == "compiled"
    d = build_diagram(s, "adaptive")
    jit = d.model.jit
    # what compiled code calls: the kernels' fn.<bundle> and the tracer's drawing points
    called = set(re.findall(r"\bfn\.(\w+)\(", kernel_source(d.model)))
    assert called == {"plant_into", "position_into", "force_into", "allocation_into",
                      "zeta_into", "tangent_into", "reduced"}
    assert f"from {jit.__name__} import drawing" in compiled_engine(d).path.read_text()
    # the others are dispatchers that were never compiled (numba compiles on first call)
    for name in ("energy", "generalized", "linearized", "platform", "kinematics"):
        assert getattr(jit, name).signatures == [], name
        assert getattr(jit, name + "_into").signatures == [], name


def test_method_auto_picks_the_faster_compiled_integrator_of_each_case(scenario):
    s = replace(scenario, horizon=0.1, segments=1, method="auto")
    assert runner.AUTO_METHODS == {"nonadaptive": "BDF", "adaptive": "RK45"}
    adaptive = simulate(s, "adaptive", progress=False)
    assert adaptive.summary["solver"] == "RK45 (compiled) [auto]"
    nonadaptive = simulate(s, "nonadaptive", progress=False)
    assert nonadaptive.summary["solver"] == "BDF (compiled) [auto]"
    slow = simulate(s, "adaptive", progress=False, engine="python")
    assert slow.summary["solver"] == "LSODA [auto]"
    rk = simulate(replace(s, method="RK45"), "adaptive", progress=False)
    np.testing.assert_array_equal(rk.signals["q"], adaptive.signals["q"])
    bdf = simulate(replace(s, method="BDF"), "nonadaptive", progress=False)
    np.testing.assert_array_equal(bdf.signals["q"], nonadaptive.signals["q"])


def test_method_auto_with_the_force_sensor_lag_is_the_compiled_bdf_in_both_cases(scenario):
    """tau = 1 ms makes the loop stiff: the compiled RK45 would stall, BDF does not."""
    s = replace(scenario, horizon=0.05, segments=1, method="auto", force_loop="sensor")
    assert runner.AUTO_SENSOR == "BDF"
    run = simulate(s, "nonadaptive", progress=False)
    assert run.status == "completed" and run.summary["solver"] == "BDF (compiled) [auto]"
    assert run.method == "BDF"
    # the adaptive case resolves alike (its sensor engine compiles BDF for ~20 s: the
    # resolution is what is checked, a run of BDF is test_engine_bdf's)
    assert runner.resolve_method("auto", "adaptive", True, "sensor") == "BDF"
    assert runner.resolve_method("auto", "adaptive", True, "exact") == "RK45"
    assert runner.resolve_method("auto", "adaptive", False, "sensor") == "LSODA"

"""Force-sensor noise on the sampled-data loop (posforce.blocks.noise, the sensor's noise
register, posforce.simulation.sampled).

The draws are numpy's default_rng(seed) whatever the chunks; the reading the
controllers get at t_k carries n_k (the register before t_k's resets holds n_k, the
torque latched at t_k is the controllers' of that state); the same seed gives a
bit-identical run, another seed another run, noise_std = 0 the noiseless run; the
steady force error's spread scales with sigma; the keys are recorded and a sweep axis
(``posforce sweep`` with a ``sensor.seed`` axis); bad input is one line, exit 2,
nothing written.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posforce.blocks.noise import NOISE_STATE, NoiseStream, noise_draws
from posforce.errors import IntegrationError, ScenarioError
from posforce.simulation.diagram import build_diagram
from posforce.simulation.engine import Engine
from posforce.simulation.runner import simulate
from posforce.simulation.sampled import CONTROL_SIGNAL, SampledStepper, noise_register
from posforce.simulation.scenario import (
    TABLES,
    check_limits,
    paper_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from tests.simulation.common import assert_file_refused, assert_table_round_trip, run_stepper
from tests.test_cli import posforce

#: the sensor loop (tau = 1 ms, K_f = 100) holds only sampled well below its lag
#: (test_sampled.py::test_the_sensor_loop_is_stable_only_sampled_well_below_its_lag)
T_S = 1e-5


def _noisy(sigma=0.1, seed=0, horizon=0.004, output_dt=T_S, **changes):
    s = replace(paper_scenario(), horizon=horizon, output_dt=output_dt, force_loop="sensor",
                sample_period=T_S, sensor_noise_std=sigma, sensor_seed=seed, **changes)
    check_limits(s)
    return s


def _run(s, case="nonadaptive"):
    r = simulate(s, case, progress=False)
    assert r.status == "completed", r.message
    return r


# ------------------------------------------------------------------ the draws
@settings(max_examples=40, deadline=None)
@given(chunks=st.lists(st.integers(0, 40), min_size=1, max_size=8),
       seed=st.integers(0, 2**32), sigma=st.floats(1e-6, 1e3), k=st.integers(1, 3))
def test_chunked_draws_are_one_draw_of_default_rng(chunks, seed, sigma, k):
    stream = NoiseStream(sigma, seed, k)
    got = np.concatenate([stream.draw(n) for n in chunks])
    want = sigma * np.random.default_rng(seed).standard_normal((sum(chunks), k))
    assert np.array_equal(got, want)
    assert np.array_equal(noise_draws(sigma, seed, sum(chunks), k), want)
    assert stream.drawn == sum(chunks)


def test_the_register_holds_n_k_before_t_k_and_the_latched_torque_reads_it():
    # the stepper itself on a grid of the instants (left-continuous: the state before
    # each instant's resets): the register at t_k is n_k of the generator's one draw, and
    # the torque held on (t_k, t_{k+1}] is the controllers' torque of that state
    s = _noisy(sigma=0.3, seed=11, horizon=0.003)
    d = build_diagram(s, "nonadaptive")
    e = Engine(d)
    rows = noise_register(e)
    assert rows is not None and rows.stop - rows.start == 1
    grid = np.arange(301) * T_S
    grid[-1] = s.horizon
    stepper, t, x = run_stepper(e, s, d.x0, grid)
    assert t.size == 301 and stepper.noise.drawn == 301
    n = noise_draws(0.3, 11, 301)
    assert np.array_equal(x[:, rows], n)  # n_0 in x0, then n_k at t_k
    hold = next(b for b in e.compiled.blocks if b["name"] == "hold")["x"]
    u_ctrl = np.array([e.outputs(ti, xi)[e.idx[CONTROL_SIGNAL]]
                       for ti, xi in zip(t, x, strict=True)])
    assert np.allclose(x[1:, hold], u_ctrl[:-1], rtol=1e-12, atol=1e-9)
    # the controllers' torque at t_k does read n_k: the same state with another noise
    # value gives another torque (the force controller's K_f times the difference)
    x1 = x[50].copy()
    x1[rows] += 1.0
    du = e.outputs(t[50], x1)[e.idx["u_f"]] - e.outputs(t[50], x[50])[e.idx["u_f"]]
    Kf = float(np.asarray(s.gains.Kf).ravel()[0])
    assert du == pytest.approx(-Kf, rel=1e-9)


def test_a_chunk_run_again_gets_the_same_draws():
    s = _noisy(sigma=1.0, seed=4, horizon=0.002)
    d = build_diagram(s, "nonadaptive")
    e = Engine(d)
    stepper = SampledStepper(e, s, d.x0, np.array([0.0, s.horizon]), "cvodes-bdf", True)
    first = stepper._run(0, 16)
    stepper._run(0, 64)
    again = stepper._run(0, 16)
    for a, b in zip(first, again, strict=True):
        assert np.array_equal(a, b)
    rows = noise_register(e)
    assert np.array_equal(first[0][:, rows], noise_draws(1.0, 4, 17)[1:])


def test_an_engine_without_the_register_refuses_a_noisy_scenario():
    quiet = _noisy(sigma=0.0)
    d = build_diagram(quiet, "nonadaptive")
    e = Engine(d)
    assert noise_register(e) is None
    with pytest.raises(IntegrationError, match=r"\[sensor\] noise_std = 0.5"):
        SampledStepper(e, replace(quiet, sensor_noise_std=0.5), d.x0,
                       np.array([0.0, quiet.horizon]), "cvodes-bdf", True)


# ------------------------------------------------------------------ reproducibility
@pytest.mark.parametrize("case", ["nonadaptive", "adaptive"])
def test_the_same_seed_is_bit_identical_and_another_seed_differs(case):
    changes = {"a_hat0_ratio": 0.9} if case == "adaptive" else {}
    s = _noisy(sigma=0.5, seed=7, **changes)
    if case == "adaptive":
        s = replace(s, gains=replace(s.gains, Gamma=np.array([[0.1]])))
    a, b = _run(s, case), _run(s, case)
    c = _run(replace(s, sensor_seed=8), case)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.t, c.t)
    assert set(a.signals) == set(b.signals)
    for key in a.signals:
        assert np.array_equal(a.signals[key], b.signals[key], equal_nan=True), key
    timing = {k for k in a.summary if k.endswith("_wall_s")}
    assert {k: v for k, v in a.summary.items() if k not in timing} == {
        k: v for k, v in b.summary.items() if k not in timing}
    for key in ("lambda_h", "u_f", "u", "q"):
        assert not np.array_equal(a.signals[key], c.signals[key]), key
    assert np.abs(a.signals["u_f"] - c.signals["u_f"]).max() > 1.0


def test_noise_std_zero_is_the_noiseless_run_bit_for_bit():
    base = _noisy(sigma=0.0, seed=0)
    zero = replace(base, sensor_seed=123)
    d = build_diagram(zero, "nonadaptive")
    assert not any(label.startswith(NOISE_STATE) for label in d.system.state_labels)
    a, b = _run(base), _run(zero)
    for key in a.signals:
        assert np.array_equal(a.signals[key], b.signals[key], equal_nan=True), key
    # and a little noise changes it
    c = _run(replace(base, sensor_noise_std=1e-3))
    assert not np.array_equal(a.signals["u_f"], c.signals["u_f"])


# ------------------------------------------------------------------ statistics
def test_the_steady_force_errors_spread_scales_with_sigma():
    # the force error's part due to the noise (the noisy run minus the noiseless one) over
    # 1500 samples after a 5 ms start: its standard deviation over sigma is the same for
    # sigma = 0.05 N and 0.2 N (other seeds: independent draws) within 10 % (the
    # estimate's own spread is about 1/sqrt(2 * 1500) = 2 % for white errors); and it is
    # about K_f sigma (the reading's noise times the force loop's gain), not 0
    s = _noisy(sigma=0.0, horizon=0.02, output_dt=T_S)
    lam_d = float(np.atleast_1d(s.gains.lambda_d)[0])
    Kf = float(np.asarray(s.gains.Kf).ravel()[0])
    ref = _run(s).signals["lambda_h"][:, 0]
    steady = slice(500, None)
    spread = {}
    for sigma, seed in ((0.05, 1), (0.2, 2)):
        r = _run(replace(s, sensor_noise_std=sigma, sensor_seed=seed))
        err = r.signals["lambda_h"][:, 0] - lam_d
        spread[sigma] = np.std((err - (ref - lam_d))[steady])
    ratio = (spread[0.2] / spread[0.05]) / (0.2 / 0.05)
    assert abs(ratio - 1) < 0.10, (spread, ratio)
    for sigma, value in spread.items():
        assert 0.3 * Kf * sigma < value < 3 * Kf * sigma, (sigma, value)


# ------------------------------------------------------------------ keys, metadata, sweeps
def test_sensor_keys_are_read_recorded_and_a_sweep_axis():
    assert TABLES["sensor"] == ("bias", "noise_std", "seed", "encoder_resolution")
    s = scenario_from_dict({"sensor": {"noise_std": 0.25, "seed": 5},
                            "loop": {"force_loop": "sensor"},
                            "control": {"sample_period": T_S}})
    assert (s.sensor_noise_std, s.sensor_seed) == (0.25, 5)
    assert_table_round_trip(s, "sensor", {"bias": [0.0], "noise_std": 0.25, "seed": 5,
                                          "encoder_resolution": None}, "nonadaptive",
                            ("sensor.seed", "sensor.noise_std", "sensor.encoder_resolution"))
    assert scenario_to_dict(paper_scenario())["sensor"] == {
        "bias": [0.0], "noise_std": 0.0, "seed": 0, "encoder_resolution": None}


def test_posforce_sweep_with_a_seed_axis_has_the_seed_as_a_column(tmp_path):
    import pyarrow.parquet as pq

    (tmp_path / "noise.toml").write_text(
        'name = "noise_seed"\nscenario = "paper"\ncases = ["nonadaptive"]\n'
        'metrics = ["steady_mean_e_lambda", "peak_abs_e_lambda"]\nsteady_window = 0.001\n'
        '[set]\n"loop.force_loop" = "sensor"\n"control.sample_period" = 1e-5\n'
        '"sensor.noise_std" = 0.1\n"simulation.horizon" = 0.003\n'
        '"simulation.output_dt" = 0.001\n'
        '[axes]\n"sensor.seed" = [0, 1, 0]\n', encoding="utf-8")
    proc = posforce("sweep", "noise.toml", "--out", "out", "--workers", "1", "--no-figures",
                    cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    table = pq.read_table(tmp_path / "out" / "results").to_pandas().sort_values("point")
    assert list(table["status"]) == ["completed"] * 3
    assert list(table["sensor.seed"]) == [0, 1, 0]
    e = table["steady_mean_e_lambda"].to_numpy()
    assert e[0] == e[2] and e[0] != e[1]


@pytest.mark.parametrize(("changes", "words"), [
    ({"sensor_noise_std": -0.1}, ["[sensor] noise_std = -0.1", "non-negative"]),
    ({"sensor_noise_std": float("nan")}, ["[sensor] noise_std = nan", "finite"]),
    ({"sensor_noise_std": 0.1, "sample_period": None}, ["[sensor] noise_std = 0.1",
                                                        "sample_period"]),
    ({"sensor_noise_std": 0.1, "force_loop": "exact"}, ["[sensor] noise_std = 0.1",
                                                        "force_loop"]),
    ({"sensor_seed": 1.5}, ["[sensor] seed = 1.5", "integer"]),
    ({"sensor_seed": -1}, ["[sensor] seed = -1", "integer >= 0"]),
    ({"sensor_seed": True}, ["[sensor] seed = true", "integer"]),
])
def test_bad_noise_in_python_names_the_key(changes, words):
    s = replace(paper_scenario(), force_loop="sensor", sample_period=T_S)
    with pytest.raises(ScenarioError) as info:
        check_limits(replace(s, **changes))
    for w in words:
        assert w in str(info.value)


SENSOR_LOOP = '[loop]\nforce_loop = "sensor"\n'
SAMPLED = "[control]\nsample_period = 1e-5\n"


@pytest.mark.parametrize(("text", "words"), [
    (SENSOR_LOOP + SAMPLED + "[sensor]\nnoise_std = -0.5\n",
     ["[sensor] noise_std = -0.5", "non-negative"]),
    (SENSOR_LOOP + "[sensor]\nnoise_std = 0.5\n",
     ["[sensor] noise_std = 0.5", "sample_period"]),
    (SAMPLED + "[sensor]\nnoise_std = 0.5\n", ["[sensor] noise_std = 0.5", "force_loop"]),
    (SENSOR_LOOP + SAMPLED + "[sensor]\nnoise_std = 0.5\nseed = 2.5\n",
     ["[sensor] seed = 2.5", "integer"]),
    (SENSOR_LOOP + SAMPLED + "[sensor]\nnoise_std = 0.5\nseed = \"7\"\n",
     ["[sensor] seed = '7'", "integer"]),
    (SENSOR_LOOP + SAMPLED + "[sensor]\nnoise_std = \"0.5 N\"\n",
     ["[sensor] noise_std = '0.5 N'", "number"]),
])
def test_bad_noise_in_a_file_is_one_line_exit_2_and_nothing_written(tmp_path, text, words):
    assert_file_refused(tmp_path, text, words)

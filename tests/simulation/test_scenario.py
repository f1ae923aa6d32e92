"""Scenario files: the shipped paper scenario, defaults, and every kind of bad input."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from posforce.derivation.parameters import DEFAULT_PARAMS
from posforce.simulation.scenario import (
    Gains,
    Reference,
    Scenario,
    ScenarioError,
    check_limits,
    load_scenario,
    paper_scenario,
    parse_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper.toml"


def _toml_value(value) -> str:
    """A Python number / list (of lists) as TOML (repr of floats round-trips)."""
    if isinstance(value, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(float(value))


# ------------------------------------------------------------------ the paper

def test_shipped_file_equals_the_defaults():
    s = load_scenario(PAPER)
    assert s == paper_scenario()
    assert s == Scenario()
    assert s.source_text == PAPER.read_text(encoding="utf-8")
    assert s.q0 is None and s.projection is None


def test_paper_defaults_match_the_paper_and_conventions():
    s = paper_scenario()
    assert s.params == DEFAULT_PARAMS
    np.testing.assert_array_equal(s.gains.Kp, 1000 * np.eye(3))
    np.testing.assert_array_equal(s.gains.lambda_d, [10.0])
    # (50): zeta_d(t) = (1.5 sin t, 1.5 cos t, pi/4 (1 - cos t))
    ref = s.reference
    for t in np.linspace(0.0, 7.0, 15):
        zd = ref.offset + ref.amplitude * np.sin(ref.frequency * t + ref.phase)
        np.testing.assert_allclose(
            zd, [1.5 * math.sin(t), 1.5 * math.cos(t), math.pi / 4 * (1 - math.cos(t))],
            atol=1e-15,
        )


def test_empty_file_takes_the_defaults():
    s = parse_scenario("", "empty.toml")
    assert s == paper_scenario()
    assert s.source_text == ""


def test_equality_sees_array_differences():
    s = paper_scenario()
    other = paper_scenario()
    other.gains.Kp = other.gains.Kp.copy()
    other.gains.Kp[0, 0] = 999.0
    assert s != other
    assert Gains() == Gains() and Reference() == Reference()


def test_to_dict_is_json_and_round_trips():
    s = load_scenario(PAPER)
    record = json.loads(json.dumps(scenario_to_dict(s)))
    back = scenario_from_dict(record)
    assert back == s
    assert back.source_text == s.source_text
    assert record["gains"]["Kp"] == (1000 * np.eye(3)).tolist()
    assert record["initial"]["q"] is None


def test_to_dict_round_trips_non_defaults():
    text = """
name = "custom"
[params]
l1 = 0.5
[initial]
q = [0.1, 0.2, 0.3, 0, 0, 0.4, -0.5]
dq = [0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0]
[adaptation]
unknowns = ["b", "a"]
a_hat0_ratio = 0.8
projection = [0.1, 10.0]
[loop]
force_loop = "sensor"
sensor_tau = 0.01
[simulation]
method = "Radau"
segments = 3
"""
    s = parse_scenario(text, "custom.toml")
    assert s.name == "custom" and s.params["l1"] == 0.5
    assert s.unknowns == ("b", "a") and s.projection == (0.1, 10.0)
    np.testing.assert_array_equal(s.gains.Gamma, 1000 * np.eye(2))
    np.testing.assert_array_equal(s.q0, [0.1, 0.2, 0.3, 0, 0, 0.4, -0.5])
    assert s.force_loop == "sensor" and s.method == "Radau" and s.segments == 3
    back = scenario_from_dict(json.loads(json.dumps(scenario_to_dict(s))))
    assert back == s


def test_gain_forms():
    text = """
[gains]
Kp = [[2.0, 0.5, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 1.0]]
Kd = [1.0, 2.0, 3.0]
Lambda = 4
K0 = [[1.0, 5.0, 0.0, 0.0], [-5.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
Kf = [[7.0]]
lambda_d = 3.0
"""
    g = parse_scenario(text, "g.toml").gains
    np.testing.assert_array_equal(g.Kp, [[2.0, 0.5, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(g.Kd, np.diag([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(g.Lambda, 4 * np.eye(3))
    # K0 need not be symmetric, only positive definite (x^T K0 x > 0)
    assert g.K0[0, 1] == 5.0 and g.K0[1, 0] == -5.0
    np.testing.assert_array_equal(g.Kf, [[7.0]])
    np.testing.assert_array_equal(g.lambda_d, [3.0])


# ------------------------------------------------------------------ bad input

BAD = [
    # ([table] key = value text, regex the message must match)
    ("[params]\nm1 = -3.0", r"^scenario bad\.toml: \[params\] m1 = -3\.0: must be positive$"),
    ("[params]\nl2 = 0", r"\[params\] l2 = 0: must be positive"),
    ("[params]\nd = -0.1", r"\[params\] d = -0\.1: must be >= 0"),
    ("[params]\ne = 0", r"\[params\] e = 0: singular guidance point \(det R = -l/\(2e\)\)"),
    ("[params]\ng = 'x'", r"\[params\] g = 'x': expected a number"),
    ("[params]\nmc = true", r"\[params\] mc = true: expected a number"),
    ("[params]\nm2 = inf", r"\[params\] m2 = inf: must be finite"),
    ("[params]\nm3 = 1.0", r"unknown key \[params\] m3"),
    ("[gains]\nKq = 1.0", r"unknown key \[gains\] Kq"),
    ("[foo]\na = 1", r"unknown table \[foo\]"),
    ("[constraint]\nphi = ['l1 + l2*sin(q2)', 'q1 - 0.3']\nconstrained = ['q2', 'q1']",
     r"\[constraint\] phi = .*: one holonomic constraint is supported"),
    ("foo = 1", r"unknown key foo at top level"),
    ("[params.sub]\na = 1", r"unknown key \[params\] sub"),
    ("params = 3", r"params = 3: expected a table \[params\]"),
    ("name = 3", r"name = 3: expected a string"),
    ("name = 'x'\n\n[params]\nm1 = ", r"TOML syntax error at line 4"),
    ("[params]\nm1 = 1\nm1 = 2", r"TOML syntax error at line 3"),
    ("[params]\nm1 = 1\n\nm1 == 2\n[gains]", r"TOML syntax error at line 4, column"),
    ("[simulation]\nhorizon = 'abc'", r"\[simulation\] horizon = 'abc': expected a number"),
    ("[simulation]\nhorizon = 0", r"\[simulation\] horizon = 0: must be positive"),
    ("[simulation]\nhorizon = -1.0", r"\[simulation\] horizon = -1\.0: must be positive"),
    ("[simulation]\nrtol = 0.0", r"\[simulation\] rtol = 0\.0: must be positive"),
    ("[simulation]\natol = -1e-9", r"\[simulation\] atol = -1e-09: must be positive"),
    ("[simulation]\nmethod = 'Euler'", r"\[simulation\] method = 'Euler': must be one of RK45"),
    ("[simulation]\nsegments = 0", r"\[simulation\] segments = 0: must be >= 1"),
    ("[simulation]\nsegments = 2.5", r"\[simulation\] segments = 2\.5: expected an integer"),
    ("[simulation]\noutput_dt = 0", r"\[simulation\] output_dt = 0: must be positive"),
    ("[simulation]\nhorizon = 1.0\noutput_dt = 2.0",
     r"\[simulation\] output_dt = 2\.0: exceeds the horizon"),
    ("[loop]\nsensor_tau = 0", r"\[loop\] sensor_tau = 0: must be positive"),
    ("[loop]\nforce_loop = 'magic'", r"\[loop\] force_loop = 'magic': must be one of exact"),
    ("[constraint]\nalpha = 0", r"\[constraint\] alpha = 0: must be positive"),
    ("[constraint]\nbeta = -10.0", r"\[constraint\] beta = -10\.0: must be positive"),
    ("[constraint]\nphi = 3", r"\[constraint\] phi = 3: expected a string or a list of strings"),
    ("[constraint]\nphi = 'l1 + l2*sin(q3)'", r"\[constraint\] phi = .*unknown name 'q3'"),
    ("[constraint]\nphi = 'l1 + l2*sinh(q2'", r"\[constraint\] phi = .*cannot parse"),
    ("[constraint]\nphi = 'l1 ^ q2'", r"\[constraint\] phi = .*'\^' is not allowed"),
    ("[constraint]\nphi = 'foo(q2)'", r"\[constraint\] phi = .*unknown function 'foo'"),
    ("[constraint]\nphi = 'l1 + l2'", r"\[constraint\] phi = .*does not depend on q1 or q2"),
    ("[constraint]\nconstrained = ['x']", r"\[constraint\] constrained = \['x'\]: 'x' is not"),
    ("[constraint]\nconstrained = ['q1', 'q2']",
     r"\[constraint\] constrained = \['q1', 'q2'\]: expected 1 name"),
    ("[params]\nl1 = 1.2", r"\[constraint\] phi = 'l1 \+ l2\*sin\(q2\)': the arm cannot reach"),
    ("[params]\nl1 = 1.0\nl2 = 1.0", r"\[constraint\] phi = .*singular"),
    ("[gains]\nKp = [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
     r"\[gains\] Kp = .*: not symmetric"),
    ("[gains]\nLambda = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.0, 1.0]]",
     r"\[gains\] Lambda = .*: not symmetric"),
    ("[gains]\nKp = [1.0, -1.0, 2.0]", r"\[gains\] Kp = \[1\.0, -1\.0, 2\.0\]: not positive "
     r"definite \(eigenvalue -1\)"),
    ("[gains]\nKd = 0", r"\[gains\] Kd = 0: not positive definite"),
    ("[gains]\nGamma = -1.0", r"\[gains\] Gamma = -1\.0: not positive definite"),
    ("[gains]\nKf = [[-2.0]]", r"\[gains\] Kf = \[\[-2\.0\]\]: not positive definite"),
    ("[gains]\nK1 = [[1.0, 3.0, 0.0, 0.0], [3.0, 1.0, 0.0, 0.0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]",
     r"\[gains\] K1 = .*: not positive definite \(eigenvalue of the symmetric part -2\)"),
    ("[gains]\nK0 = [1.0, 2.0, 3.0]", r"\[gains\] K0 = .*: expected a number, a list of 4"),
    ("[gains]\nKp = 'big'", r"\[gains\] Kp = 'big': expected a number"),
    ("[gains]\nKf = [1.0, 2.0]", r"\[gains\] Kf = \[1\.0, 2\.0\]: expected a number"),
    ("[gains]\nlambda_d = [1.0, 2.0]", r"\[gains\] lambda_d = \[1\.0, 2\.0\]: expected a list"),
    ("[adaptation]\nunknowns = ['b', 'a']\n[gains]\nGamma = [[1.0]]",
     r"\[gains\] Gamma = \[\[1\.0\]\]: expected a number, a list of 2 numbers or a 2x2"),
    ("[reference]\noffset = [0.0, 1.0]", r"\[reference\] offset = \[0\.0, 1\.0\]: expected a "
     r"list of 3 numbers"),
    ("[reference]\nphase = [0.0, 'a', 1.0]", r"\[reference\] phase = .*: expected a list"),
    ("[reference]\namplitude = [0.0, nan, 1.0]", r"\[reference\] amplitude = .*: must be finite"),
    ("[initial]\nq = [0.0, 0.0]", r"\[initial\] q = \[0\.0, 0\.0\]: expected a list of 7"),
    ("[initial]\ndq = 0", r"\[initial\] dq = 0: expected a list of 7 numbers"),
    ("[adaptation]\nunknowns = ['zz']", r"\[adaptation\] unknowns = \['zz'\]: 'zz' is not a "
     r"parameter"),
    ("[adaptation]\nunknowns = ['b', 'b']", r"\[adaptation\] unknowns = .*'b' given twice"),
    ("[adaptation]\nunknowns = []", r"\[adaptation\] unknowns = \[\]: expected at least one"),
    ("[adaptation]\na_hat0_ratio = -0.5", r"\[adaptation\] a_hat0_ratio = -0\.5: must be >= 0"),
    ("[simulation]\nhorizon = 1e9", r"\[simulation\] horizon = 1000000000\.0: exceeds the limit"),
    ("[simulation]\noutput_dt = 1e-6",
     r"\[simulation\] output_dt = 1e-06: horizon / output_dt gives 20000001 samples, more"),
    ("[simulation]\nsegments = 1000000000", r"\[simulation\] segments = 1000000000: exceeds"),
    ("[adaptation]\nprojection = true",
     r"\[adaptation\] projection = true: expected \[low, high\]"),
    ("[adaptation]\nprojection = [2.0, 1.0]", r"\[adaptation\] projection = \[2\.0, 1\.0\]: "
     r"need 0 < low < high"),
    ("[adaptation]\nprojection = [0.6, 2.0]", r"\[adaptation\] projection = .*a_hat0_ratio = 0\.5"
     r" is outside"),
]


@pytest.mark.parametrize(("text", "pattern"), BAD, ids=[b[1][:40] for b in BAD])
def test_bad_input_raises_one_line_naming_the_key(text, pattern):
    with pytest.raises(ScenarioError, match=pattern) as info:
        parse_scenario(text, "bad.toml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("scenario bad.toml: ")
    assert isinstance(info.value, ValueError)


def test_missing_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match=r"cannot read"):
        load_scenario(tmp_path / "nope.toml")


def test_source_text_is_not_a_key():
    with pytest.raises(ScenarioError, match=r"unknown key source_text"):
        parse_scenario("source_text = 'x'", "bad.toml")


# ------------------------------------------------------------------ properties

positive = st.floats(min_value=1e-3, max_value=1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kp=st.lists(positive, min_size=3, max_size=3),
    kd=st.lists(positive, min_size=3, max_size=3),
    lam=st.lists(positive, min_size=3, max_size=3),
    k0=st.lists(positive, min_size=4, max_size=4),
    k1=st.lists(positive, min_size=4, max_size=4),
    kf=st.lists(positive, min_size=1, max_size=1),
    gamma=st.lists(positive, min_size=1, max_size=1),
    full=st.booleans(),
)
def test_diagonal_positive_gains_round_trip(kp, kd, lam, k0, k1, kf, gamma, full):
    values = {"Kp": kp, "Kd": kd, "Lambda": lam, "K0": k0, "K1": k1, "Kf": kf, "Gamma": gamma}
    lines = ["[gains]"]
    for key, diag in values.items():
        written = np.diag(diag).tolist() if full else diag
        lines.append(f"{key} = {_toml_value(written)}")
    s = parse_scenario("\n".join(lines), "diag.toml")
    for key, diag in values.items():
        np.testing.assert_array_equal(getattr(s.gains, key), np.diag(diag))
    record = json.loads(json.dumps(scenario_to_dict(s)))
    assert scenario_from_dict(record) == s


@settings(max_examples=40, deadline=None)
@given(
    key=st.sampled_from(["Kp", "Kd", "Lambda", "K0", "K1"]),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    negative=st.floats(min_value=-100.0, max_value=-0.01),
    others=st.lists(st.floats(min_value=-100.0, max_value=100.0), min_size=3, max_size=3),
)
def test_symmetric_matrix_with_a_negative_eigenvalue_is_rejected(key, seed, negative, others):
    n = 4 if key in ("K0", "K1") else 3
    rng = np.random.default_rng(seed)
    rotation, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eigenvalues = np.array([negative] + others[: n - 1])
    M = rotation @ np.diag(eigenvalues) @ rotation.T
    M = (M + M.T) / 2  # exactly symmetric
    assert np.min(np.linalg.eigvalsh(M)) < 0
    text = f"[gains]\n{key} = {_toml_value(M.tolist())}"
    with pytest.raises(ScenarioError, match=rf"\[gains\] {key} = .*not positive definite") as info:
        parse_scenario(text, "neg.toml")
    assert "\n" not in str(info.value)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    skew=st.floats(min_value=1e-3, max_value=10.0),
)
def test_non_symmetric_matrix_is_rejected(seed, skew):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((3, 3))
    M = A @ A.T + 3 * np.eye(3)
    M[0, 1] += skew
    text = f"[gains]\nKd = {_toml_value(M.tolist())}"
    with pytest.raises(ScenarioError, match=r"\[gains\] Kd = .*: not symmetric"):
        parse_scenario(text, "skew.toml")


# ------------------------------------------------------------------ limits and the model

def test_a_zero_initial_estimate_is_allowed():
    s = parse_scenario("[adaptation]\na_hat0_ratio = 0", "zero.toml")
    assert s.a_hat0_ratio == 0.0


def test_an_unknown_the_model_is_not_linear_in_names_the_file_and_the_key():
    with pytest.raises(ScenarioError) as info:
        parse_scenario("[adaptation]\nunknowns = ['d']", "d.toml")
    message = str(info.value)
    assert message.startswith("scenario d.toml: [adaptation] unknowns = ['d']: ")
    assert "not linear" in message and "\n" not in message


def test_more_samples_than_half_the_memory_is_refused(monkeypatch):
    import posforce.simulation.scenario as scenario_module

    # 2001 samples of the paper's run against a machine of 1 MiB
    monkeypatch.setattr(scenario_module, "_memory_bytes", lambda: 2**20)
    with pytest.raises(ScenarioError, match=r"\[simulation\] output_dt = 0\.01: 2001 "
                                            r"samples need about 3\.91 MiB, more than half"):
        parse_scenario("", "small.toml")
    monkeypatch.setattr(scenario_module, "_memory_bytes", lambda: 2**30)
    assert parse_scenario("", "large.toml").output_dt == 0.01


def test_check_limits_catches_a_scenario_changed_in_python():
    from dataclasses import replace

    from posforce.simulation.scenario import MAX_HORIZON, check_limits

    s = paper_scenario()
    check_limits(s)  # the paper's run is within the limits
    with pytest.raises(ScenarioError,
                       match=r"^scenario code: \[simulation\] horizon = 1000000000\.0: exceeds"):
        check_limits(replace(s, horizon=1e9), "code")
    with pytest.raises(ScenarioError, match=r"output_dt = 1e-05: .* more than the limit"):
        check_limits(replace(s, output_dt=1e-5), "code")
    check_limits(replace(s, horizon=MAX_HORIZON, output_dt=0.1))


def test_simulate_refuses_a_scenario_changed_in_python_beyond_the_limits():
    from dataclasses import replace

    from posforce.simulation.runner import simulate

    with pytest.raises(ScenarioError, match=r"\[simulation\] horizon = 1000000000\.0: exceeds"):
        simulate(replace(paper_scenario(), horizon=1e9), "nonadaptive")


@pytest.mark.parametrize(("key", "value"), [("atol", 0.0), ("rtol", -1e-6),
                                            ("output_dt", float("nan")), ("horizon", 0.0)])
def test_a_solver_number_changed_in_python_to_zero_or_less_is_refused(key, value):
    """The compiled integrators divide by atol + rtol |y|: a ZeroDivisionError otherwise."""
    from dataclasses import replace

    from posforce.simulation.runner import simulate

    with pytest.raises(ScenarioError, match=rf"\[simulation\] {key} = {value}: must be positive"):
        simulate(replace(paper_scenario(), **{"horizon": 0.1, key: value}), "nonadaptive")


# ------------------------------------------------ what is a bad scenario (issue 19)
@pytest.mark.parametrize("text, unknowns", [("", None),
                                             ("[adaptation]\nunknowns = ['a']\n", ("a",))],
                         ids=["reachability", "unknowns"])
def test_a_programming_error_in_the_scenarios_checks_is_not_a_bad_scenario(monkeypatch, text,
                                                                          unknowns):
    # the two checks that derive the model catch the derivation's own errors (ModelError,
    # its ValueErrors) as a bad scenario, and nothing else: a TypeError surfaces as it is
    import posforce.derivation

    real = posforce.derivation.numeric_model
    calls = []

    def broken(params, inputs):
        if unknowns is None or tuple(inputs.unknowns) == unknowns:
            calls.append(inputs)
            raise TypeError("a programming error inside the derivation")
        return real(params, inputs=inputs)

    monkeypatch.setattr(posforce.derivation, "numeric_model", broken)
    with pytest.raises(TypeError, match="a programming error"):
        parse_scenario(text, "s.toml")
    assert len(calls) == 1


def test_the_derivations_own_errors_are_still_a_bad_scenario():
    with pytest.raises(ScenarioError, match=r"\[adaptation\] unknowns = \['d'\]: .*not linear"):
        parse_scenario("[adaptation]\nunknowns = ['d']", "d.toml")
    with pytest.raises(ScenarioError, match=r"\[constraint\] phi = .*the arm cannot reach"):
        parse_scenario("[params]\nl1 = 1.2", "l1.toml")


# ------------------------------------------------------------------ hostile files (issue 21)

def test_a_scenario_file_is_read_with_a_size_limit(tmp_path):
    from posforce.simulation.scenario import MAX_FILE_BYTES

    # /dev/zero had been read whole (a MemoryError); a large file is refused unread
    with pytest.raises(ScenarioError, match=r"/dev/zero: larger than the limit of 1 MiB"):
        load_scenario("/dev/zero")
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * MAX_FILE_BYTES + "\n")
    with pytest.raises(ScenarioError, match="larger than the limit"):
        load_scenario(big)


@pytest.mark.parametrize(("text", "pattern"), [
    # 100 000 nested arrays had been a RecursionError of the TOML parser
    ("[gains]\nKp = " + "[" * 100_000 + "]" * 100_000 + "\n",
     r"line 2: arrays or tables nested more than 16 deep"),
    ("x = " + "{a = " * 50 + "1" + "}" * 50 + "\n", r"nested more than 16 deep"),
    # a dotted key of 100 000 parts: tomllib's time grows as its square (minutes)
    ("a" + ".a" * 100_000 + " = 1\n", r"line 1: a dotted key of more than 16 parts"),
])
def test_a_scenario_file_is_read_with_a_nesting_limit(text, pattern):
    with pytest.raises(ScenarioError, match=pattern) as info:
        parse_scenario(text, "deep.toml")
    assert "\n" not in str(info.value)


def test_brackets_in_strings_and_comments_are_not_nesting():
    text = ('name = "[[[[[[[[[[[[[[[[[[[[[[{{{{{{{{{{{{{{{{{{"  # [[[[[[[[[[[[[[[[[[[[[[[\n'
            "[simulation]\nhorizon = 1.0\n")
    assert parse_scenario(text, "fine.toml").name.startswith("[[[")


def test_a_utf8_bom_is_accepted():
    # "\ufeff" had been "TOML syntax error at line 1, column 1: Invalid statement"
    scenario = parse_scenario("\ufeff[simulation]\nhorizon = 1.5\n", "bom.toml")
    assert scenario.horizon == 1.5 and not scenario.source_text.startswith("\ufeff")


def test_a_huge_sample_count_is_printed_compactly():
    # output_dt = 1e-300 had printed the count's 300 digits
    with pytest.raises(ScenarioError) as info:
        parse_scenario("[simulation]\nhorizon = 0.5\noutput_dt = 1e-300\n", "dt.toml")
    assert "gives 5e+299 samples, more than the limit of 1000000" in str(info.value)
    assert len(str(info.value)) < 200


@pytest.mark.parametrize(("phi", "pattern"), [
    # had passed validation and hung in SymPy (an integer of ten billion digits)
    ("l1 + l2*sin(q2) + 0*10**10**10", r"the constant 10 \*\* 10 = 1e\+10 exceeds 1e\+06"),
    ("l1 + l2*sin(q2) + 0*exp(exp(exp(10)))",
     r"the constant exp\(exp\(10\)\) is beyond floating point"),
    ("(l1 + l2*sin(q2))**100000", r"the exponent 100000 = 1e\+05 exceeds 16"),
    ("l1 + l2*sin(q2) + q1*(1/0)", r"1 / 0 divides by zero"),
    ("l1 + l2*sin(q2)" + " + 0*q1" * 200, r"1415 characters, more than the limit of 1000"),
])
def test_a_constraint_is_bounded_before_sympy_sees_it(phi, pattern):
    with pytest.raises(ScenarioError, match=r"\[constraint\] phi = .*: " + pattern):
        parse_scenario(f'[constraint]\nphi = "{phi}"\n', "phi.toml")


def test_the_derivation_refuses_an_unbounded_constraint_given_in_python():
    from posforce.derivation import ModelInputs
    from posforce.derivation.model import SymbolicModel

    with pytest.raises(ValueError, match=r"^constraint: .*exceeds 1e\+06"):
        SymbolicModel(ModelInputs(constraint=("l1 + l2*sin(q2) + 0*10**10**10",)))


def test_a_derivation_past_its_time_limit_is_stopped_in_one_line(tmp_path, monkeypatch):
    import time

    from posforce.derivation.expressions import DerivationTimeout, derivation_time_limit

    monkeypatch.setenv("POSFORCE_DERIVATION_TIMEOUT", "0.2")
    start = time.monotonic()
    with pytest.raises(DerivationTimeout, match=r"^constraint: .* past the limit of 0.2 s"):
        with derivation_time_limit():
            while time.monotonic() - start < 30:  # a derivation that would not end
                sum(range(1000))
    assert time.monotonic() - start < 10  # a guard: the limit stopped it
    # a new constraint, derived in an empty cache: stopped, and a bad scenario
    monkeypatch.setenv("POSFORCE_CACHE_DIR", str(tmp_path / "cache"))
    with pytest.raises(ScenarioError, match=r"\[constraint\] phi = .*past the limit of 0.2 s"):
        parse_scenario('[constraint]\nphi = "l1 + l2*sin(q2) + 0.00123*q1"\n', "slow.toml")


# ------------------------------------------------------------------ [actuators], [sensor]

def test_actuator_limits_and_a_sensor_bias_are_read_and_round_trip():
    s = parse_scenario("[actuators]\ntorque_limit = [10, 20.5, 30, 40]\n[loop]\n"
                       "force_loop = 'sensor'\n[sensor]\nbias = -0.25\n", "dev.toml")
    np.testing.assert_array_equal(s.torque_limit, [10.0, 20.5, 30.0, 40.0])
    np.testing.assert_array_equal(s.sensor_bias, [-0.25])
    record = json.loads(json.dumps(scenario_to_dict(s)))
    assert record["actuators"] == {"torque_limit": [10.0, 20.5, 30.0, 40.0],
                                   "rate_limit": None, "time_constant": None}
    assert record["sensor"] == {"bias": [-0.25], "noise_std": 0.0, "seed": 0,
                                "encoder_resolution": None}
    assert scenario_from_dict(record) == s
    assert scenario_from_dict(record) != replace(s, torque_limit=np.array([10, 20.5, 30, 41.0]))
    # a number is every actuator's limit; no table, an empty one, or false: no limits
    one = parse_scenario("[actuators]\ntorque_limit = 7.5\n", "one.toml")
    np.testing.assert_array_equal(one.torque_limit, np.full(4, 7.5))
    for text in ("", "[actuators]\n", "[actuators]\ntorque_limit = false\n"):
        off = parse_scenario(text, "off.toml")
        assert off.torque_limit is None and off == Scenario()
        assert scenario_to_dict(off)["actuators"]["torque_limit"] is None
        np.testing.assert_array_equal(off.sensor_bias, [0.0])


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(1e-6, 1e9), min_size=4, max_size=4), st.floats(-1e3, 1e3))
def test_any_positive_limits_and_finite_bias_round_trip(limits, bias):
    text = (f"[actuators]\ntorque_limit = {limits!r}\n[loop]\nforce_loop = 'sensor'\n"
            f"[sensor]\nbias = {bias!r}\n")
    s = parse_scenario(text, "h.toml", check_constraint=False)
    np.testing.assert_array_equal(s.torque_limit, limits)
    assert scenario_from_dict(scenario_to_dict(s), check_constraint=False) == s


DEVICE_BAD = [
    ("[actuators]\ntorque_limit = 0", r"\[actuators\] torque_limit = 0: must be positive"),
    ("[actuators]\ntorque_limit = -5.0",
     r"\[actuators\] torque_limit = -5\.0: must be positive"),
    ("[actuators]\ntorque_limit = [10.0, 10.0, 0.0, 10.0]",
     r"\[actuators\] torque_limit = \[10\.0, 10\.0, 0\.0, 10\.0\]: must be positive"),
    ("[actuators]\ntorque_limit = [10.0, 10.0, 10.0]",
     r"\[actuators\] torque_limit = \[10\.0, 10\.0, 10\.0\]: expected a list of 4 numbers "
     r"or a number"),
    ("[actuators]\ntorque_limit = [1, 2, 3, 4, 5]",
     r"\[actuators\] torque_limit = \[1, 2, 3, 4, 5\]: expected a list of 4"),
    ("[actuators]\ntorque_limit = 'strong'",
     r"\[actuators\] torque_limit = 'strong': expected a list of 4"),
    ("[actuators]\ntorque_limit = inf", r"\[actuators\] torque_limit = inf: must be finite"),
    ("[actuators]\nslew = 3.0", r"unknown key \[actuators\] slew"),
    ("[sensor]\nbias = 0.5",
     r"\[sensor\] bias = 0\.5: needs \[loop\] force_loop = \"sensor\""),
    ("[loop]\nforce_loop = 'sensor'\n[sensor]\nbias = [1.0, 2.0]",
     r"\[sensor\] bias = \[1\.0, 2\.0\]: expected a list of 1 number or a number"),
    ("[loop]\nforce_loop = 'sensor'\n[sensor]\nbias = nan", r"\[sensor\] bias = nan: must be"),
    ("[loop]\nforce_loop = 'sensor'\n[sensor]\nbias = 'x'", r"\[sensor\] bias = 'x': expected"),
    ("[sensor]\nnoise = 0.1", r"unknown key \[sensor\] noise"),
]


@pytest.mark.parametrize(("text", "pattern"), DEVICE_BAD, ids=[b[0][:40] for b in DEVICE_BAD])
def test_bad_actuator_or_sensor_keys_raise_one_line_naming_the_key(text, pattern):
    with pytest.raises(ScenarioError, match=pattern) as info:
        parse_scenario(text, "bad.toml")
    assert "\n" not in str(info.value) and str(info.value).startswith("scenario bad.toml: ")


@pytest.mark.parametrize(("change", "pattern"), [
    ({"torque_limit": np.array([1.0, -1.0, 1.0, 1.0])}, r"torque_limit = .*must be positive"),
    ({"torque_limit": np.array([1.0, 1.0])}, r"torque_limit = \[1\.0, 1\.0\]: expected a list"),
    ({"torque_limit": np.array([1.0, np.inf, 1.0, 1.0])}, r"torque_limit = .*must be finite"),
    ({"sensor_bias": np.array([0.5])}, r"\[sensor\] bias = \[0\.5\]: needs \[loop\]"),
    ({"sensor_bias": np.array([np.nan]), "force_loop": "sensor"}, r"bias = \[nan\]: must be"),
])
def test_check_limits_catches_actuators_or_a_bias_changed_in_python(change, pattern):
    with pytest.raises(ScenarioError, match=pattern):
        check_limits(replace(paper_scenario(), **change), "py")


#: (scenario text, words of the one line): refused by the CLI with exit 2, nothing written
CLI_BAD = [
    ("[actuators]\ntorque_limit = -1.0\n", ["[actuators] torque_limit = -1.0", "positive"]),
    ("[actuators]\ntorque_limit = [1.0, 2.0]\n",
     ["[actuators] torque_limit = [1.0, 2.0]", "list of 4"]),
    ("[sensor]\nbias = 1.0\n", ["[sensor] bias = 1.0", "force_loop"]),
]


@pytest.mark.parametrize(("text", "words"), CLI_BAD, ids=["non-positive", "length", "bias"])
def test_the_cli_refuses_bad_actuators_or_bias_in_one_line_exit_2(tmp_path, text, words):
    from tests.test_cli import _one_line, posforce

    (tmp_path / "scenario.toml").write_text(text, encoding="utf-8")
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = posforce("simulate", "--scenario", "scenario.toml", "--out", "out",
                    cwd=tmp_path, timeout=120)
    line = _one_line(proc.stderr)
    assert proc.returncode == 2, proc.stderr
    for word in words:
        assert word in line, (word, line)
    assert proc.stdout == "" and sorted(p.name for p in tmp_path.iterdir()) == before


def test_the_cli_refuses_a_bias_when_loop_exact_overrides_the_file(tmp_path):
    from tests.test_cli import _one_line, posforce

    (tmp_path / "scenario.toml").write_text(
        "[loop]\nforce_loop = 'sensor'\n[sensor]\nbias = 1.0\n", encoding="utf-8")
    proc = posforce("simulate", "--scenario", "scenario.toml", "--out", "out", "--loop",
                    "exact", cwd=tmp_path, timeout=120)
    line = _one_line(proc.stderr)
    assert proc.returncode == 2 and "[sensor] bias = [1.0]" in line and "exact" in line, line
    assert not (tmp_path / "out").exists()


def test_a_rate_limit_is_read_with_its_time_constant_and_round_trips():
    s = parse_scenario("[actuators]\ntorque_limit = 50\nrate_limit = [1e3, 2e3, 3e3, 4e3]\n",
                       "rate.toml")
    np.testing.assert_array_equal(s.rate_limit, [1e3, 2e3, 3e3, 4e3])
    assert s.actuator_time_constant == 1e-3  # DEFAULT_TIME_CONSTANT, recorded as such
    record = json.loads(json.dumps(scenario_to_dict(s)))
    assert record["actuators"] == {"torque_limit": [50.0] * 4,
                                   "rate_limit": [1e3, 2e3, 3e3, 4e3], "time_constant": 1e-3}
    assert scenario_from_dict(record) == s
    t = parse_scenario("[actuators]\ntorque_limit = 50\nrate_limit = 10\ntime_constant = 0.02",
                       "rate.toml")
    assert t.actuator_time_constant == 0.02 and t != s
    off = scenario_to_dict(Scenario())["actuators"]
    assert off == {"torque_limit": None, "rate_limit": None, "time_constant": None}


@pytest.mark.parametrize(("text", "pattern"), [
    ("[actuators]\ntorque_limit = 5\nrate_limit = 0",
     r"\[actuators\] rate_limit = 0: must be positive"),
    ("[actuators]\ntorque_limit = 5\nrate_limit = [1.0, 2.0]",
     r"\[actuators\] rate_limit = \[1\.0, 2\.0\]: expected a list of 4"),
    ("[actuators]\nrate_limit = 100.0", r"\[actuators\] rate_limit = 100\.0: needs "
     r"\[actuators\] torque_limit"),
    ("[actuators]\ntorque_limit = 5\nrate_limit = 10\ntime_constant = -1",
     r"\[actuators\] time_constant = -1: must be positive"),
    ("[actuators]\ntorque_limit = 5\ntime_constant = 0.01",
     r"\[actuators\] time_constant = 0\.01: needs \[actuators\] rate_limit"),
])
def test_bad_rate_limits_raise_one_line_naming_the_key(text, pattern):
    with pytest.raises(ScenarioError, match=pattern) as info:
        parse_scenario(text, "bad.toml")
    assert "\n" not in str(info.value)

"""Plant-controller mismatch: [plant] drives the plant block, [params] the controllers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from posforce.errors import ScenarioError
from posforce.recording.schema import static_metadata
from posforce.simulation.diagram import build_diagram
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import parse_scenario, scenario_to_dict

SHORT = """
[simulation]
horizon = 1.0
segments = 2
"""


def _scenario(extra: str = ""):
    return parse_scenario(SHORT + extra, "mismatch.toml")


def test_the_plant_block_uses_plant_and_the_controllers_use_params():
    s = _scenario("[plant]\nm2 = 24.0\nIc = 3.3\n")
    d = build_diagram(s, "adaptive")
    assert d.model.params["m2"] == 24.0 and d.model.params["Ic"] == 3.3
    assert d.controller_model.params["m2"] == 20.0 and d.controller_model.params["Ic"] == 3.0
    # the adaptive case's true value is the plant's b = m2 l2^2 / 3
    assert d.a_true == pytest.approx([24.0 / 3])
    assert static_metadata(s, "adaptive")["plant"] == {"m2": 24.0, "Ic": 3.3}
    assert scenario_to_dict(s)["plant"] == {"m2": 24.0, "Ic": 3.3}


def test_a_mismatched_plant_changes_the_run_and_a_matching_one_does_not():
    base = simulate(_scenario(), "nonadaptive", progress=False)
    same = simulate(_scenario("[plant]\nm2 = 20.0\n"), "nonadaptive", progress=False)
    other = simulate(_scenario("[plant]\nm2 = 26.0\n"), "nonadaptive", progress=False)
    assert base.status == same.status == other.status == "completed"
    np.testing.assert_array_equal(same.signals["e"], base.signals["e"])
    # the controllers' model is wrong: tracking and force differ from the matched run
    assert not np.allclose(other.signals["e_lambda"], base.signals["e_lambda"], atol=1e-3)
    # and the plant is really heavier: its own (controller-free) model is used, so a
    # plant with m2 = 26 driven by a controller that knows it matches neither
    known = dataclasses.replace(_scenario(), params=dict(_scenario().params, m2=26.0))
    informed = simulate(known, "nonadaptive", progress=False)
    assert not np.allclose(informed.signals["e_lambda"], other.signals["e_lambda"], atol=1e-3)


@pytest.mark.parametrize(("table", "pattern"), [
    ("[plant]\nm2 = -1.0\n", r"\[plant\] m2 = -1.0: must be positive"),
    ("[plant]\nm7 = 1.0\n", r"unknown key \[plant\] m7"),
    ("[plant]\nl2 = 0.5\n", r"\[constraint\] phi = .*\(with \[plant\]\)"),
])
def test_a_bad_plant_value_is_one_line_naming_the_key(table, pattern):
    with pytest.raises(ScenarioError, match=pattern) as info:
        _scenario(table)
    assert "\n" not in str(info.value)

"""A sweep point's diagram made from an earlier point's (simulation.diagram.sweep_diagram):
the same parameters, initial state and rows as a diagram built for it alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from posforce.simulation import diagram as diagram_module
from posforce.simulation import engine, runner
from posforce.simulation.diagram import build_diagram, diagram_structure, sweep_diagram
from posforce.simulation.evaluate import CompiledDiagram
from posforce.simulation.scenario import parse_scenario
from posforce.studies.sweepfile import parse_sweep, sweep_points

VALUES = """
name = "values"
scenario = "paper"
cases = ["nonadaptive", "adaptive"]
metrics = ["final_abs_e1", "peak_abs_e3", "steady_mean_e_lambda", "peak_abs_torque",
           "final_a_hat", "rhs_evaluations"]

[set]
"simulation.horizon" = 0.2

[axes]
"plant.m2" = [20.0, 26.0]
"gains.Kf" = [10.0, 1000.0]
"gains.lambda_d" = [5.0, 20.0]
"constraint.alpha" = [5.0, 10.0]
"adaptation.a_hat0_ratio" = [0.5, 2.0]
"""
#: the columns that depend on where and when a point ran, not on the point
CIRCUMSTANCES = {"wall_s", "cpu_s", "worker", "sweep_run", "model_preloaded"}


def _clear() -> None:
    """No diagram, engine or template kept from before."""
    engine._ENGINES.clear()
    diagram_module._TEMPLATES.clear()
    runner._SWEEP_ENGINES.clear()


def _scenarios(text: str = VALUES):
    points = sweep_points(parse_sweep(text, "values.toml"))
    return points, [(parse_scenario(points.scenario_text(p), p.label, check_constraint=False),
                     p.case) for p in (points[i] for i in range(len(points)))]


def _assert_same(made, built) -> None:
    a = CompiledDiagram(made.system, made.params or None).params
    b = CompiledDiagram(built.system).params
    assert set(a) == set(b)
    for name in b:
        assert np.array_equal(np.asarray(a[name]), np.asarray(b[name])), name
    assert np.array_equal(made.x0, built.x0)
    assert np.array_equal(made.a_true, built.a_true)
    assert made.case == built.case and made.outlist == built.outlist


@pytest.mark.parametrize("loop", ["exact", "sensor"])
def test_a_sweep_diagram_has_the_parameters_and_initial_state_of_one_built_for_it(loop):
    _clear()
    text = VALUES.replace("[set]", f'[set]\n"loop.force_loop" = "{loop}"')
    _, scenarios = _scenarios(text)
    reused = 0
    for scenario, case in scenarios:
        made = sweep_diagram(scenario, case)
        reused += made.template is not None
        _assert_same(made, build_diagram(scenario, case))
    assert reused == len(scenarios) - 2  # all but the first of each case


def test_a_structure_whose_blocks_hold_other_parameters_is_built_for_every_point(monkeypatch):
    """The first diagram of a structure is checked against parameter_values: where they
    disagree (here a wrong plant_p), no point is made from it."""
    _clear()
    real = diagram_module.parameter_values

    def wrong(scenario, model, true_model):
        return dict(real(scenario, model, true_model), plant_p=2.0 * true_model.p)

    monkeypatch.setattr(diagram_module, "parameter_values", wrong)
    _, scenarios = _scenarios()
    for scenario, case in scenarios[:6]:
        made = sweep_diagram(scenario, case)
        assert made.template is None and not made.params
        _assert_same(made, build_diagram(scenario, case))


def test_the_controllers_model_the_case_and_the_force_loop_are_other_structures():
    """The controllers' model (``[params]``: the reference's law holds its initial
    configuration) is structure; the plant's values are not."""
    import dataclasses

    _, scenarios = _scenarios()
    base, case = scenarios[0]
    other_plant = dataclasses.replace(base, plant={**base.plant, "m2": 30.0})
    other_params = dataclasses.replace(base, params={**base.params, "m2": 30.0})
    assert diagram_structure(other_plant, case) == diagram_structure(base, case)
    assert diagram_structure(other_params, case) != diagram_structure(base, case)
    assert diagram_structure(base, case) != diagram_structure(base, "adaptive")
    assert diagram_structure(base, case) != diagram_structure(base, case, "sensor")
    projected = dataclasses.replace(base, projection=(0.2, 5.0))
    assert diagram_structure(projected, case) is None  # its bounds are in its law


def test_the_rows_of_points_made_from_a_template_are_those_of_a_fresh_diagram_and_engine():
    """Every column of every point (both cases, 32 points each) equals the row of the same
    point run alone, with nothing kept from before (its diagram built, its engine new)."""
    from posforce.studies.execution import options_for, run_batch

    points, _ = _scenarios()
    options = options_for(points, ["b"])
    chosen = [points[i] for i in range(0, len(points), 3)]
    _clear()
    rows = run_batch(chosen, options)
    assert all(r["status"] == "completed" for r in rows), [r["reason"] for r in rows]
    fresh = []
    for point in chosen:
        _clear()
        fresh += run_batch([point], options)
    assert len({r["final_abs_e1"] for r in rows}) == len(rows)
    for a, b in zip(rows, fresh, strict=True):
        assert set(a) == set(b)
        for key, value in b.items():
            if key in CIRCUMSTANCES:
                continue
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(a[key]), key
            else:
                assert a[key] == value, (key, a["point"])

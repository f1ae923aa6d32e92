"""Sweep files: the points they make, and one line naming the axis for a bad one."""

from __future__ import annotations

import pytest

from posforce.cli import main
from posforce.errors import ScenarioError
from posforce.simulation.scenario import parse_scenario
from posforce.studies import sweepfile
from posforce.studies.sweepfile import (
    MAX_POINTS,
    PACKAGE_SWEEPS,
    draws,
    load_sweep,
    mismatch,
    parse_sweep,
    sweep_points,
)

GRID = """
name = "g"
cases = ["nonadaptive", "adaptive"]
seed = 7
draws = 3
[set]
"simulation.horizon" = 2.0
[axes]
"gains.Kf" = [10, 100]
"plant.m2" = {uniform = [16.0, 24.0]}
"plant.Ic" = {normal = [3.0, 0.1]}
"""


def test_grids_draws_and_cases_make_the_product_of_points():
    points = sweep_points(parse_sweep(GRID, "g.toml"))
    assert len(points) == 2 * 3 * 2
    assert [p.index for p in points] == list(range(12))
    assert len({p.point_id for p in points}) == 12
    assert {p.case for p in points} == {"nonadaptive", "adaptive"}
    # draw i is the same for every grid point (common random numbers)
    by_draw = {}
    for p in points:
        by_draw.setdefault(p.draw, set()).add((p.values["plant.m2"], p.values["plant.Ic"]))
    assert all(len(v) == 1 for v in by_draw.values())
    assert all(16.0 <= p.values["plant.m2"] <= 24.0 for p in points)


def test_a_point_s_scenario_text_is_the_base_with_the_point_s_values():
    points = sweep_points(parse_sweep(GRID, "g.toml"))
    point = points[5]
    scenario = parse_scenario(points.scenario_text(point), "point")
    assert scenario.horizon == 2.0
    assert scenario.gains.Kf[0, 0] == point.values["gains.Kf"]
    assert scenario.plant == {"m2": point.values["plant.m2"], "Ic": point.values["plant.Ic"]}
    assert scenario.params["m2"] == 20.0  # the controllers keep the paper's model
    assert mismatch(scenario.params, scenario.plant) == pytest.approx(
        ((point.values["plant.m2"] / 20 - 1) ** 2 + (point.values["plant.Ic"] / 3 - 1) ** 2)
        ** 0.5)


def test_the_same_seed_gives_the_same_points_and_another_seed_others():
    a = sweep_points(parse_sweep(GRID, "g.toml"))
    b = sweep_points(parse_sweep(GRID, "g.toml"))
    c = sweep_points(parse_sweep(GRID.replace("seed = 7", "seed = 8"), "g.toml"))
    assert [p.point_id for p in a] == [p.point_id for p in b]
    assert [p.values for p in a] == [p.values for p in b]
    assert not {p.point_id for p in a} & {p.point_id for p in c}


BAD = [
    ('"gains.Kf" = [10, -1]', r"axis gains.Kf = -1: \[gains\] Kf = -1: not positive"),
    ('"plant.m2" = [20, 0]', r"axis plant.m2 = 0: \[plant\] m2 = 0: must be positive"),
    ('"plant.m2" = {normal = [1.0, 5.0]}',
     r"axis plant.m2 \(draw \d+, point \d+, seed 0\) = -[\d.]+: \[plant\] m2"),
    ('"gains.Kx" = [1]', r"axis gains.Kx: unknown key \[gains\] Kx"),
    ('"plant.m2" = {triangular = [1, 2]}', r"axis plant.m2 = .*: expected one of"),
    ('"plant.m2" = {uniform = [3, 2]}', r"axis plant.m2 = .*: need low < high"),
    ('"plant.m2" = []', r"axis plant.m2 = \[\]: expected at least one value"),
    ('"params.m3" = [1]', r"axis params.m3: unknown key \[params\] m3"),
]


@pytest.mark.parametrize(("axis", "pattern"), BAD, ids=[b[0] for b in BAD])
def test_a_bad_axis_is_named_in_one_line(axis, pattern):
    draws = 20 if "{" in axis else 1  # a normal draw around 1 with std 5 goes negative
    text = f'name = "bad"\ndraws = {draws}\n[axes]\n{axis}\n'
    with pytest.raises(ScenarioError, match=pattern) as info:
        sweep_points(parse_sweep(text, "bad.toml"))
    assert "\n" not in str(info.value)
    assert str(info.value).startswith("sweep bad.toml: ")


def test_a_combination_that_is_invalid_only_together_is_caught_before_anything_runs():
    text = """
[axes]
"adaptation.a_hat0_ratio" = [0.5, 3.0]
"adaptation.projection" = [false, [0.2, 2.0]]
"""
    with pytest.raises(ScenarioError, match=r"axes adaptation.a_hat0_ratio = 3.0, "
                                            r"adaptation.projection = \[0.2, 2.0\]"):
        sweep_points(parse_sweep(text, "combo.toml"))


def test_a_bad_sweep_file_exits_2_with_one_line_and_creates_nothing(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('[axes]\n"gains.Kf" = [10, -1]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("posforce sweep: error: sweep ")
    assert "gains.Kf = -1" in err[0]
    assert not out.exists()


def test_an_existing_results_file_needs_resume(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('[set]\n"simulation.horizon" = 0.5\n[axes]\n"gains.Kf" = [10]\n')
    (tmp_path / "out" / "results").mkdir(parents=True)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "--resume" in capsys.readouterr().err


@pytest.mark.parametrize("name", PACKAGE_SWEEPS)
def test_the_shipped_studies_are_valid_sweeps(name):
    sweep = load_sweep(name)
    points = sweep_points(sweep)
    assert sweep.name == name and len(points) >= 9


def test_the_points_are_the_same_as_one_scalar_draw_after_another():
    """The vectorized draws are the numbers the scalar generator gives, draw after draw
    and axis after axis (the shipped studies' points, and their ids, are unchanged)."""
    import math

    import numpy as np

    text = ('seed = 3\ndraws = 50\n[axes]\n"plant.m2" = {uniform = [16.0, 24.0]}\n'
            '"gains.Gamma" = {loguniform = [10.0, 1e4]}\n')
    sweep = parse_sweep(text, "u.toml")
    rng = np.random.default_rng(3)
    for row in draws(sweep):
        assert row["plant.m2"] == float(rng.uniform(16.0, 24.0))
        assert row["gains.Gamma"] == pytest.approx(
            math.exp(rng.uniform(math.log(10.0), math.log(1e4))), rel=1e-15)


def test_a_billion_draws_are_refused_before_anything_is_drawn(monkeypatch):
    """Before: the driver built every point's scenario text and grew by 100 MB/s until the
    kernel killed it.  Now the point count is checked when the file is read."""
    called = []
    monkeypatch.setattr(sweepfile, "draw_table", lambda sweep: called.append(1))
    text = 'draws = 1000000000\n[axes]\n"plant.m2" = {uniform = [16.0, 24.0]}\n'
    with pytest.raises(ScenarioError, match=rf"draws = 1000000000: 1000000000 points .* "
                                            rf"more than {MAX_POINTS}"):
        parse_sweep(text, "big.toml")
    assert not called


def test_a_sweep_beyond_the_driver_s_memory_is_refused_before_anything_is_drawn(monkeypatch):
    text = 'draws = 1000000\n[axes]\n"plant.m2" = {uniform = [16.0, 24.0]}\n'
    sweep = parse_sweep(text, "mem.toml")
    monkeypatch.setattr(sweepfile, "available_memory", lambda: 10 * 2**20)  # 10 MiB left
    monkeypatch.setattr(sweepfile, "draw_table", lambda sweep: pytest.fail("drawn"))
    with pytest.raises(ScenarioError, match=r"draws = 1000000: 1000000 points need \d+ MiB on "
                                            r"the driver, more than half of the 10 MiB"):
        sweep_points(sweep)


def test_a_big_cli_sweep_exits_2_in_one_line_and_creates_nothing(tmp_path, capsys):
    path = tmp_path / "big.toml"
    path.write_text('draws = 1000000000\n[axes]\n"plant.m2" = {uniform = [16.0, 24.0]}\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1000000000 points" in err[0]
    assert not (tmp_path / "out").exists()


def test_prepare_validates_each_structure_once_whatever_the_draws(monkeypatch):
    """Before: every point's scenario was built as text and parsed (4.5 ms a point: 44.7 s
    for 10 000 draws).  Now the validations do not grow with the draws, and a sweep over a
    structure axis (the force loop: two diagrams) validates each structure once."""
    calls = []
    real = sweepfile.parse_scenario

    def counting(text, name="<string>", check_constraint=True):
        calls.append(text)
        return real(text, name, check_constraint=check_constraint)

    monkeypatch.setattr(sweepfile, "parse_scenario", counting)
    template = ('cases = ["nonadaptive", "adaptive"]\ndraws = {n}\n[axes]\n'
                '"loop.force_loop" = ["exact", "sensor"]\n'
                '"plant.m2" = {{uniform = [16.0, 24.0]}}\n')
    counts = {}
    for n in (5, 20000):
        calls.clear()
        points = sweep_points(parse_sweep(template.format(n=n), "s.toml"))
        assert len(points) == 2 * n * 2
        counts[n] = len(calls)
        assert len(set(calls)) == len(calls)  # no scenario validated twice
        assert sum('force_loop = "sensor"' in c for c in calls) == 1
    assert counts[5] == counts[20000] <= 5
    assert sorted(points.structures()) == sorted(
        (case, f'loop.force_loop = "{loop}"') for case in ("nonadaptive", "adaptive")
        for loop in ("exact", "sensor"))


def test_dry_run_prints_the_points_structures_and_an_estimate_and_makes_nothing(tmp_path,
                                                                                 capsys):
    path = tmp_path / "d.toml"
    path.write_text('draws = 100000\n[set]\n"simulation.horizon" = 0.2\n[axes]\n'
                    '"loop.force_loop" = ["exact"]\n"plant.m2" = {uniform = [16.0, 24.0]}\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--dry-run", "--workers", "2"]) == 0
    text = capsys.readouterr().out
    assert "100000 points (1 grid combinations x 100000 draws x 1 cases)" in text
    assert 'structures (1): nonadaptive, loop.force_loop = "exact"' in text
    assert "from 3 points run here: completed, completed, completed" in text
    assert "on 2 workers; nothing was run or written" in text
    assert not out.exists()

"""Sweep files: a base scenario, the axes to vary, the cases and the metrics to report.

A sweep file is TOML::

    name = "kf"                  # label of the sweep (default: the file's stem)
    scenario = "paper"           # a packaged scenario, or a file (relative to this one)
    cases = ["nonadaptive"]      # "nonadaptive", "adaptive" or both
    metrics = ["steady_mean_e_lambda", "predicted_e_lambda"]   # default: the standard set
    seed = 0                     # seed of the random draws
    draws = 1                    # number of draws of the random axes
    steady_window = 6.283185307179586   # "steady" = the last window seconds [s]

    [set]                        # fixed changes of the base scenario, for every point
    "simulation.horizon" = 20.0

    [axes]                       # any scenario key "table.key"
    "gains.Kf" = [1, 10, 100]                  # a grid: the list of values
    "plant.m2" = {uniform = [16, 24]}          # a random draw per point: uniform,
    "plant.Ic" = {normal = [3.0, 0.3]}         # normal (mean, std) or
    "gains.Gamma" = {loguniform = [10, 1e4]}   # loguniform (low, high)

The points are the product of the grid axes (in file order), the draws and the
cases.  Draw ``i`` samples every random axis from one generator seeded by
``seed``, so draw ``i`` is the same for every grid point (common random
numbers) and the sweep is reproducible.  Every point's scenario is built (its
text is a complete scenario file) and validated before anything runs; a bad
value raises :class:`ScenarioError`, one line naming the axis.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from ..simulation.diagram import CASES
from ..simulation.scenario import (
    PACKAGE_SCENARIOS,
    TABLES,
    packaged_scenario_text,
    parse_scenario,
)
from .measures import METRICS, OPTIONAL_METRICS, STANDARD_METRICS

#: the keys of a sweep file
SWEEP_KEYS: tuple[str, ...] = ("name", "description", "scenario", "cases", "metrics", "seed",
                               "draws", "steady_window", "set", "axes")
#: random draws: name -> number of arguments
DISTRIBUTIONS: dict[str, str] = {
    "uniform": "[low, high]", "normal": "[mean, std]", "loguniform": "[low, high]",
}
#: the study files shipped in the package (``posforce.studies``), by name
PACKAGE_SWEEPS: tuple[str, ...] = ("kf", "adaptive_startup", "mismatch")


@dataclass(frozen=True)
class Axis:
    """One axis: ``key`` = "table.key"; a grid (``values``) or a random draw."""

    key: str
    values: tuple = ()
    distribution: str | None = None
    arguments: tuple[float, float] = (0.0, 0.0)

    @property
    def random(self) -> bool:
        """True for a random draw."""
        return self.distribution is not None

    @property
    def table(self) -> str:
        return self.key.split(".", 1)[0]

    @property
    def name(self) -> str:
        return self.key.split(".", 1)[1]


@dataclass(frozen=True)
class Point:
    """One simulation of a sweep: a case of one scenario.

    ``values`` maps each axis key to its value here; ``scenario_text`` is the
    point's complete scenario file; ``point_id`` identifies the point across runs
    (a hash of case, values, draw and seed).
    """

    index: int
    point_id: str
    case: str
    draw: int
    seed: int
    values: dict
    scenario_text: str
    label: str
    #: relative plant-controller mismatch sqrt(sum((plant_k / params_k - 1)^2))
    plant_mismatch: float = 0.0


@dataclass
class Sweep:
    """A parsed sweep file (its points come from :func:`sweep_points`)."""

    name: str
    source: str
    text: str
    scenario: str = "paper"
    cases: tuple[str, ...] = ("nonadaptive",)
    metrics: tuple[str, ...] = STANDARD_METRICS
    seed: int = 0
    draws: int = 1
    steady_window: float = 2.0 * math.pi
    fixed: dict = field(default_factory=dict)
    axes: tuple[Axis, ...] = ()
    description: str = ""
    directory: Path | None = None

    @property
    def grid_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if not a.random)

    @property
    def random_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.random)


def _fmt(value, limit: int = 60) -> str:
    text = json.dumps(value) if not isinstance(value, float) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class _Fail:
    def __init__(self, source: str):
        self.source = source

    def __call__(self, message: str) -> ScenarioError:
        return ScenarioError(f"sweep {self.source}: {message}".replace("\n", " "))


def _scenario_key(key, fail: _Fail, what: str) -> str:
    if not isinstance(key, str) or key.count(".") != 1:
        raise fail(f"{what} {_fmt(key)}: expected \"table.key\" (e.g. \"gains.Kf\")")
    table, name = key.split(".")
    if table not in TABLES:
        raise fail(f"{what} {key}: unknown table [{table}] (known: {', '.join(TABLES)})")
    if name not in TABLES[table]:
        raise fail(f"{what} {key}: unknown key [{table}] {name} "
                   f"(known: {', '.join(TABLES[table])})")
    return key


def _axis(key, spec, fail: _Fail) -> Axis:
    key = _scenario_key(key, fail, "axis")
    if isinstance(spec, list):
        if not spec:
            raise fail(f"axis {key} = []: expected at least one value")
        return Axis(key, values=tuple(spec))
    if isinstance(spec, dict):
        if len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
            raise fail(f"axis {key} = {_fmt(spec)}: expected one of "
                       + ", ".join(f"{{{d} = {a}}}" for d, a in DISTRIBUTIONS.items()))
        dist, args = next(iter(spec.items()))
        if not (isinstance(args, list) and len(args) == 2 and all(map(_is_number, args))
                and all(math.isfinite(float(v)) for v in args)):
            raise fail(f"axis {key} = {_fmt(spec)}: {dist} takes {DISTRIBUTIONS[dist]}, "
                       "two finite numbers")
        a, b = (float(v) for v in args)
        if dist in ("uniform", "loguniform") and not a < b:
            raise fail(f"axis {key} = {_fmt(spec)}: need low < high")
        if dist == "loguniform" and a <= 0:
            raise fail(f"axis {key} = {_fmt(spec)}: need 0 < low")
        if dist == "normal" and b <= 0:
            raise fail(f"axis {key} = {_fmt(spec)}: need std > 0")
        return Axis(key, distribution=dist, arguments=(a, b))
    raise fail(f"axis {key} = {_fmt(spec)}: expected a list of values (a grid) or a random "
               "draw such as {uniform = [low, high]}")


def parse_sweep(text: str, source: str = "<string>", directory: Path | None = None) -> Sweep:
    """A Sweep from TOML text, its layout checked (the points are checked by
    :func:`sweep_points`).

    Raises
    ------
    ScenarioError
        one line naming the key or axis.
    """
    fail = _Fail(source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise fail(f"TOML syntax error: {exc}") from None
    for key in data:
        if key not in SWEEP_KEYS:
            raise fail(f"unknown key {key} (known: {', '.join(SWEEP_KEYS)})")
    stem = Path(source).stem if source != "<string>" else "sweep"
    name = data.get("name", stem)
    if not isinstance(name, str) or not name or "/" in name:
        raise fail(f"name = {_fmt(name)}: expected a non-empty string without '/'")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise fail(f"description = {_fmt(description)}: expected a string")
    scenario = data.get("scenario", "paper")
    if not isinstance(scenario, str) or not scenario:
        raise fail(f"scenario = {_fmt(scenario)}: expected a packaged scenario name "
                   f"({', '.join(PACKAGE_SCENARIOS)}) or a file")
    cases = data.get("cases", ["nonadaptive"])
    if isinstance(cases, str):
        cases = [cases]
    if (not isinstance(cases, list) or not cases or any(c not in CASES for c in cases)
            or len(set(cases)) != len(cases)):
        raise fail(f"cases = {_fmt(cases)}: expected distinct names among {', '.join(CASES)}")
    metrics = data.get("metrics", list(STANDARD_METRICS))
    if isinstance(metrics, str):
        metrics = [metrics]
    if not isinstance(metrics, list) or not metrics:
        raise fail(f"metrics = {_fmt(metrics)}: expected a list of metric names")
    for m in metrics:
        if m not in METRICS:
            raise fail(f"metrics = {_fmt(metrics)}: unknown metric {_fmt(m)} "
                       f"(known: {', '.join(METRICS)})")
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise fail(f"seed = {_fmt(seed)}: expected an integer >= 0")
    window = data.get("steady_window", 2.0 * math.pi)
    if not _is_number(window) or not math.isfinite(window) or window <= 0:
        raise fail(f"steady_window = {_fmt(window)}: expected a positive number [s]")
    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise fail(f"set = {_fmt(fixed)}: expected a table [set]")
    for key in fixed:
        _scenario_key(key, fail, "[set]")
    table = data.get("axes", {})
    if not isinstance(table, dict):
        raise fail(f"axes = {_fmt(table)}: expected a table [axes]")
    axes = tuple(_axis(k, v, fail) for k, v in table.items())
    for axis in axes:
        if axis.key in fixed:
            raise fail(f"axis {axis.key}: also given in [set]")
    has_random = any(a.random for a in axes)
    draws = data.get("draws", 1)
    if not isinstance(draws, int) or isinstance(draws, bool) or draws < 1:
        raise fail(f"draws = {_fmt(draws)}: expected an integer >= 1")
    if draws > 1 and not has_random:
        raise fail(f"draws = {draws}: no axis is a random draw (give draws only with "
                   "{uniform = [low, high]} or the like)")
    return Sweep(name=name, source=source, text=text, scenario=scenario, cases=tuple(cases),
                 metrics=tuple(metrics), seed=seed, draws=draws, steady_window=float(window),
                 fixed=dict(fixed), axes=axes, description=description, directory=directory)


def packaged_sweep_text(name: str) -> tuple[str, str]:
    """The text of a study shipped with posforce and its label (``posforce.studies``)."""
    from importlib import resources

    if name not in PACKAGE_SWEEPS:
        raise ScenarioError(f"sweep {name!r}: not a packaged study "
                            f"(known: {', '.join(PACKAGE_SWEEPS)})")
    text = resources.files("posforce.studies").joinpath(f"{name}.toml").read_text("utf-8")
    return text, f"{name}.toml"


def load_sweep(path: str | Path) -> Sweep:
    """A Sweep from a file, or from a packaged study's name (``kf``, ...)."""
    p = Path(path)
    if not p.exists() and str(path) in PACKAGE_SWEEPS:
        text, label = packaged_sweep_text(str(path))
        return parse_sweep(text, label, directory=None)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        known = ", ".join(PACKAGE_SWEEPS)
        raise ScenarioError(f"sweep {path}: cannot read ({exc}); the packaged studies are "
                            f"{known}".replace("\n", " ")) from None
    return parse_sweep(text, str(path), directory=p.resolve().parent)


# ------------------------------------------------------------------ scenario text

def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value)
                                                          else ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if value is None:
        return "false"
    raise TypeError(f"cannot write {type(value).__name__} as a TOML value")


def scenario_text(data: dict) -> str:
    """A scenario mapping (top-level keys and tables) as TOML text."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for table, values in data.items():
        if isinstance(values, dict):
            lines += ["", f"[{table}]"]
            lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def _base_text(sweep: Sweep) -> tuple[str, str]:
    if sweep.scenario in PACKAGE_SCENARIOS and not (
            sweep.directory and (sweep.directory / sweep.scenario).exists()):
        return packaged_scenario_text(sweep.scenario)
    path = Path(sweep.scenario)
    if not path.is_absolute() and sweep.directory is not None:
        path = sweep.directory / path
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except (OSError, UnicodeDecodeError) as exc:
        raise _Fail(sweep.source)(f"scenario = {_fmt(sweep.scenario)}: cannot read {path} "
                                  f"({exc.strerror or type(exc).__name__}; packaged: "
                                  f"{', '.join(PACKAGE_SCENARIOS)})") from None


def _draw(axis: Axis, rng: np.random.Generator) -> float:
    a, b = axis.arguments
    if axis.distribution == "uniform":
        return float(rng.uniform(a, b))
    if axis.distribution == "normal":
        return float(rng.normal(a, b))
    return float(math.exp(rng.uniform(math.log(a), math.log(b))))


def draws(sweep: Sweep) -> list[dict]:
    """The values of the random axes for each draw (empty dicts without random axes)."""
    rng = np.random.default_rng(sweep.seed)
    return [{a.key: _draw(a, rng) for a in sweep.random_axes} for _ in range(sweep.draws)]


def point_id(case: str, values: dict, draw: int, seed: int) -> str:
    """A stable identity of a point (the same in every run of the same sweep)."""
    text = json.dumps({"case": case, "values": values, "draw": draw, "seed": seed},
                      sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def mismatch(params: dict, plant: dict) -> float:
    """sqrt(sum((plant_k / params_k - 1)^2)) over the [plant] keys (absolute where 0)."""
    total = 0.0
    for key, value in plant.items():
        ref = params[key]
        total += ((value / ref - 1.0) if ref else value) ** 2
    return math.sqrt(total)


def _apply(base: dict, changes: dict) -> dict:
    data = copy.deepcopy(base)
    for key, value in changes.items():
        table, name = key.split(".")
        data.setdefault(table, {})[name] = value
    return data


def _reason(message: str) -> str:
    """A scenario error's message without its ``scenario LABEL:`` head."""
    head, sep, rest = message.partition(": ")
    return rest if sep and head.startswith("scenario ") else message


def sweep_points(sweep: Sweep) -> list[Point]:
    """Every point of the sweep, each scenario validated.

    Raises
    ------
    ScenarioError
        one line naming the axis (and value) that makes a scenario invalid.
    """
    fail = _Fail(sweep.source)
    text, label = _base_text(sweep)
    try:
        base = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise fail(f"scenario = {_fmt(sweep.scenario)}: TOML syntax error in {label}: "
                   f"{exc}") from None
    base = _apply(base, sweep.fixed)
    try:
        parse_scenario(scenario_text(base), label)
    except ScenarioError as exc:
        raise fail(f"[set] with scenario {label}: {_reason(str(exc))}") from None
    except TypeError as exc:
        raise fail(f"[set]: {exc}") from None
    # each value of each axis alone, so that an error names its axis
    drawn = draws(sweep)
    for axis in sweep.axes:
        values = axis.values if not axis.random else [d[axis.key] for d in drawn]
        for i, value in enumerate(values):
            what = (f"axis {axis.key} = {_fmt(value)}" if not axis.random
                    else f"axis {axis.key} (draw {i}) = {_fmt(value)}")
            try:
                parse_scenario(scenario_text(_apply(base, {axis.key: value})), label)
            except ScenarioError as exc:
                raise fail(f"{what}: {_reason(str(exc))}") from None
            except TypeError as exc:
                raise fail(f"{what}: {exc}") from None
    # then every combination
    points = []
    grids = [a.values for a in sweep.grid_axes]
    for combo in itertools.product(*grids):
        grid_values = dict(zip((a.key for a in sweep.grid_axes), combo, strict=True))
        for d, random_values in enumerate(drawn):
            values = {**grid_values, **random_values}
            data = _apply(base, values)
            data["name"] = f"{sweep.name}-{len(points) // len(sweep.cases):04d}"
            text_i = scenario_text(data)
            names = ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items())
            label_i = f"{sweep.name} point ({names})"
            try:
                scenario = parse_scenario(text_i, label_i)
            except ScenarioError as exc:
                raise fail(f"axes {names}: {_reason(str(exc))}") from None
            for case in sweep.cases:
                points.append(Point(index=len(points),
                                    point_id=point_id(case, values, d, sweep.seed),
                                    case=case, draw=d, seed=sweep.seed, values=values,
                                    scenario_text=text_i, label=label_i,
                                    plant_mismatch=mismatch(scenario.params, scenario.plant)))
    return points


__all__ = ["Axis", "DISTRIBUTIONS", "OPTIONAL_METRICS", "PACKAGE_SWEEPS", "Point", "Sweep",
           "draws", "load_sweep", "mismatch", "packaged_sweep_text", "parse_sweep", "point_id",
           "scenario_text", "sweep_points"]

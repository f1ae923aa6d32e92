"""Sweep files: a base scenario, the axes to vary, the cases and the metrics to report.

A sweep file is TOML::

    name = "kf"                  # label of the sweep (default: the file's stem)
    scenario = "paper"           # a packaged scenario, or a file (relative to this one)
    cases = ["nonadaptive"]      # "nonadaptive", "adaptive" or both
    metrics = ["steady_mean_e_lambda", "predicted_e_lambda"]   # default: the standard set
    seed = 0                     # seed of the random draws
    draws = 1                    # number of draws of the random axes
    steady_window = 6.283185307179586   # "steady" = the last window seconds [s]
    batch_size = 0               # points a task (default 0: about a second of work each)

    [set]                        # fixed changes of the base scenario, for every point
    "simulation.horizon" = 20.0

    [axes]                       # any scenario key "table.key"
    "gains.Kf" = [1, 10, 100]                  # a grid: the list of values
    "plant.m2" = {uniform = [16, 24]}          # a random draw per point: uniform,
    "plant.Ic" = {normal = [3.0, 0.3]}         # normal (mean, std) or
    "gains.Gamma" = {loguniform = [10, 1e4]}   # loguniform (low, high)

The points are the product of the grid axes (in file order), the draws and the
cases, at most :data:`MAX_POINTS`.  Draw ``i`` samples every random axis from one
generator seeded by ``seed``, so draw ``i`` is the same for every grid point (common
random numbers) and the sweep is reproducible.  A point is its index, its axis values
and its seed (:class:`SweepPoints` makes it from the index); its scenario text is
built where it runs.  Before anything runs the sweep is validated in O(structures),
not O(points) (:func:`sweep_points`); a bad value raises :class:`ScenarioError`, one
line naming the axis.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Iterator, Sequence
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
                               "draws", "steady_window", "batch_size", "set", "axes")
#: the most points a sweep may have (grid combinations x draws x cases)
MAX_POINTS = 10_000_000
#: the largest ``batch_size`` a sweep file may give
MAX_BATCH_SIZE = 100_000
#: random draws: name -> number of arguments
DISTRIBUTIONS: dict[str, str] = {
    "uniform": "[low, high]", "normal": "[mean, std]", "loguniform": "[low, high]",
}
#: the study files shipped in the package (``posforce.studies``), by name
PACKAGE_SWEEPS: tuple[str, ...] = ("kf", "adaptive_startup", "mismatch", "sample_period",
                                   "torque_limits", "unilateral", "sensor_noise")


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

    ``values`` maps each axis key to its value here; ``point_id`` identifies the
    point across runs (a hash of case, values, draw and seed); its scenario file is
    the sweep's base with its values (:func:`point_scenario_text`), named
    ``scenario_name``.
    """

    index: int
    point_id: str
    case: str
    draw: int
    seed: int
    values: dict
    scenario_name: str
    label: str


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
    #: points a task; 0: chosen from the first points' wall time (about a second)
    batch_size: int = 0

    @property
    def count(self) -> int:
        """The number of points: grid combinations x draws x cases."""
        return (math.prod(len(a.values) for a in self.grid_axes) * self.draws
                * len(self.cases))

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
    batch = data.get("batch_size", 0)
    if (not isinstance(batch, int) or isinstance(batch, bool) or not
            0 <= batch <= MAX_BATCH_SIZE):
        raise fail(f"batch_size = {_fmt(batch)}: expected an integer from 1 to "
                   f"{MAX_BATCH_SIZE} (0: about a second of work a task)")
    sweep = Sweep(name=name, source=source, text=text, scenario=scenario, cases=tuple(cases),
                  metrics=tuple(metrics), seed=seed, draws=draws, steady_window=float(window),
                  fixed=dict(fixed), axes=axes, description=description, directory=directory,
                  batch_size=batch)
    if sweep.count > MAX_POINTS:  # before anything is drawn or built
        grid = math.prod(len(a.values) for a in sweep.grid_axes)
        head = f"draws = {draws}" if draws > 1 else "axes"
        raise fail(f"{head}: {sweep.count} points ({grid} grid combinations x "
                   f"{draws} draws x {len(cases)} cases), more than {MAX_POINTS} a sweep")
    return sweep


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


#: the random draws: how each axis maps a uniform number u in [0, 1) (``rng.random``)
_UNIFORM = ("uniform", "loguniform")


def draw_table(sweep: Sweep) -> np.ndarray:
    """The values of the random axes, one row per draw and one column per random axis.

    Draw ``i`` takes, axis after axis in file order, one number of one generator
    seeded by ``seed``.  Uniform and loguniform axes only (the usual case): one
    vectorized ``rng.random((draws, axes))``, the same numbers as the scalar calls;
    with a normal axis the numbers come one call at a time (0.5 us a number).
    """
    axes = sweep.random_axes
    rng = np.random.default_rng(sweep.seed)
    if not axes:
        return np.zeros((sweep.draws, 0))
    if all(a.distribution in _UNIFORM for a in axes):
        u = rng.random((sweep.draws, len(axes)))
        out = np.empty_like(u)
        for j, axis in enumerate(axes):
            a, b = axis.arguments
            if axis.distribution == "uniform":
                out[:, j] = a + (b - a) * u[:, j]
            else:
                la, lb = math.log(a), math.log(b)
                out[:, j] = np.exp(la + (lb - la) * u[:, j])
        return out
    out = np.empty((sweep.draws, len(axes)))
    for i in range(sweep.draws):
        for j, axis in enumerate(axes):
            a, b = axis.arguments
            if axis.distribution == "uniform":
                out[i, j] = rng.uniform(a, b)
            elif axis.distribution == "normal":
                out[i, j] = rng.normal(a, b)
            else:
                out[i, j] = math.exp(rng.uniform(math.log(a), math.log(b)))
    return out


def draws(sweep: Sweep) -> list[dict]:
    """The values of the random axes for each draw (empty dicts without random axes)."""
    keys = [a.key for a in sweep.random_axes]
    return [dict(zip(keys, map(float, row), strict=True)) for row in draw_table(sweep)]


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


def point_scenario_text(base: dict, point: Point) -> str:
    """The complete scenario file of one point: the base (with ``[set]``) and its values."""
    data = _apply(base, point.values)
    data["name"] = point.scenario_name
    return scenario_text(data)


#: the keys that change what is derived, built and compiled for a point (with its case)
STRUCTURE_KEYS: frozenset[str] = frozenset(
    {f"constraint.{k}" for k in TABLES["constraint"]}
    | {"adaptation.unknowns", "adaptation.projection", "loop.force_loop", "simulation.engine",
       "simulation.method", "control.sample_period", "control.delay", "sensor.noise_std",
       "sensor.encoder_resolution", "actuators.rate_limit"})
#: every combination of grid values is validated up to this many, else each pair of axes
MAX_VALIDATED_COMBINATIONS = 2000
#: the driver's memory per point [bytes]: its drawn values (8 a random axis, per draw),
#: its place in the done mask and in the list of points to run, its row on the way to
#: the results (a part file holds at most ``results.PART_ROWS`` of them)
BYTES_PER_POINT = 24


def available_memory() -> int | None:
    """The memory this machine has available now [bytes] (None where the OS does not say)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def driver_bytes(sweep: Sweep) -> int:
    """What the driver holds for the sweep's points [bytes] (see :data:`BYTES_PER_POINT`)."""
    return (sweep.count * BYTES_PER_POINT
            + 8 * sweep.draws * len(sweep.random_axes) * 2)  # the draws and their scratch


def check_memory(sweep: Sweep, available: int | None = None) -> None:
    """Refuse a sweep whose points would take more than half of the available memory.

    Raises
    ------
    ScenarioError
        one line naming the point count and the memory.
    """
    need = driver_bytes(sweep)
    have = available_memory() if available is None else available
    if have is not None and need > have // 2:
        raise _Fail(sweep.source)(
            f"draws = {sweep.draws}: {sweep.count} points need {need / 2**20:.0f} MiB on the "
            f"driver, more than half of the {have / 2**20:.0f} MiB available")


class SweepPoints(Sequence):
    """The points of a sweep, made on demand from their index (O(1) memory a point).

    Point ``i`` of ``len(grid combinations) x draws x cases``: ``i = (g * draws + d) *
    cases + c``; its values are grid combination ``g`` (mixed radix over the grid
    axes, in file order) and row ``d`` of :attr:`drawn`.  The base scenario (with
    ``[set]``) is :attr:`base`; a point's scenario text is built where it runs
    (:func:`point_scenario_text`).
    """

    def __init__(self, sweep: Sweep, base: dict, label: str, drawn: np.ndarray):
        self.sweep = sweep
        self.base = base
        self.label = label
        self.drawn = drawn
        self._grid = [a.values for a in sweep.grid_axes]
        self._grid_keys = [a.key for a in sweep.grid_axes]
        self._random_keys = [a.key for a in sweep.random_axes]
        self.combinations = math.prod(len(v) for v in self._grid)
        self._n = self.combinations * sweep.draws * len(sweep.cases)

    def __len__(self) -> int:
        return self._n

    def grid_values(self, g: int) -> dict:
        """The grid axes' values of grid combination ``g`` (the last axis fastest)."""
        out = {}
        for key, values in zip(reversed(self._grid_keys), reversed(self._grid), strict=True):
            g, r = divmod(g, len(values))
            out[key] = values[r]
        return {k: out[k] for k in self._grid_keys}

    def locate(self, i: int) -> tuple[int, int, int]:
        """(grid combination, draw, case index) of point ``i``."""
        rest, c = divmod(int(i), len(self.sweep.cases))
        g, d = divmod(rest, self.sweep.draws)
        return g, d, c

    def values(self, i: int) -> dict:
        g, d, _ = self.locate(i)
        random = dict(zip(self._random_keys, map(float, self.drawn[d]), strict=True))
        return {**self.grid_values(g), **random}

    def __getitem__(self, i):  # noqa: ANN001 - an int, or a slice as Sequence's
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self._n))]
        i = int(i)
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError(i)
        g, d, c = self.locate(i)
        values = self.values(i)
        case = self.sweep.cases[c]
        names = ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items())
        return Point(index=i, point_id=point_id(case, values, d, self.sweep.seed), case=case,
                     draw=d, seed=self.sweep.seed, values=values,
                     scenario_name=f"{self.sweep.name}-{i // len(self.sweep.cases):04d}",
                     label=f"{self.sweep.name} point ({names})")

    def __iter__(self):
        return (self[i] for i in range(self._n))

    def scenario_text(self, point: Point) -> str:
        """The point's complete scenario file."""
        return point_scenario_text(self.base, point)

    def structures(self) -> list[tuple]:
        """The distinct structures of the sweep: (case, the structure keys' grid values)."""
        keys = [k for k in self._grid_keys if k in STRUCTURE_KEYS]
        grids = [a.values for a in self.sweep.grid_axes if a.key in STRUCTURE_KEYS]
        out = []
        for case in self.sweep.cases:
            for combo in itertools.product(*grids):
                out.append((case, *(f"{k} = {_fmt(v)}" for k, v in zip(keys, combo,
                                                                       strict=True))))
        return out

    def structure_of(self, point: Point) -> tuple:
        """The structure (see :meth:`structures`) of one point."""
        return (point.case, *(f"{k} = {_fmt(point.values[k])}" for k in self._grid_keys
                              if k in STRUCTURE_KEYS))


def _combinations_to_check(sweep: Sweep) -> Iterator[dict]:
    """The grid combinations validated before anything runs: all of them up to
    :data:`MAX_VALIDATED_COMBINATIONS`, else every pair of values of every two axes
    (the others at their first value)."""
    grid = sweep.grid_axes
    if len(grid) < 2:
        return
    if math.prod(len(a.values) for a in grid) <= MAX_VALIDATED_COMBINATIONS:
        for combo in itertools.product(*(a.values for a in grid)):
            yield dict(zip((a.key for a in grid), combo, strict=True))
        return
    first = {a.key: a.values[0] for a in grid}
    for a, b in itertools.combinations(grid, 2):
        for va, vb in itertools.product(a.values, b.values):
            yield {**first, a.key: va, b.key: vb}


def sweep_points(sweep: Sweep) -> SweepPoints:
    """The sweep's points, validated in O(structures), not O(points).

    Checked before anything runs: the base scenario with ``[set]`` (with the
    constraint's reachability), each value of each grid axis alone, the grid
    combinations (see :func:`_combinations_to_check`) and, for each random axis, its
    smallest and its largest draw (a draw outside a valid range is reported with its
    draw, point and seed).  A point made invalid otherwise (a combination of drawn
    values) fails on its own, as a row with the reason.

    Raises
    ------
    ScenarioError
        one line naming the axis (and value) that makes a scenario invalid.
    """
    fail = _Fail(sweep.source)
    check_memory(sweep)
    text, label = _base_text(sweep)
    try:
        base = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise fail(f"scenario = {_fmt(sweep.scenario)}: TOML syntax error in {label}: "
                   f"{exc}") from None
    base = _apply(base, sweep.fixed)
    seen: set[str] = set()

    def check(changes: dict, what: str) -> None:
        try:
            data_text = scenario_text(_apply(base, changes))
        except TypeError as exc:
            raise fail(f"{what}: {exc}") from None
        if data_text in seen:
            return
        seen.add(data_text)
        try:
            parse_scenario(data_text, label)
        except ScenarioError as exc:
            raise fail(f"{what}: {_reason(str(exc))}") from None

    try:
        base_text = scenario_text(base)
        parse_scenario(base_text, label)
    except ScenarioError as exc:
        raise fail(f"[set] with scenario {label}: {_reason(str(exc))}") from None
    except TypeError as exc:
        raise fail(f"[set]: {exc}") from None
    seen.add(base_text)
    drawn = draw_table(sweep)
    points = SweepPoints(sweep, base, label, drawn)
    for axis in sweep.grid_axes:  # each value of each axis alone, so that an error names it
        for value in axis.values:
            check({axis.key: value}, f"axis {axis.key} = {_fmt(value)}")
    for j, axis in enumerate(sweep.random_axes):
        column = drawn[:, j]
        for d in dict.fromkeys((int(np.argmin(column)), int(np.argmax(column)))):
            value = float(column[d])
            check({axis.key: value}, f"axis {axis.key} (draw {d}, point "
                  f"{d * len(sweep.cases)}, seed {sweep.seed}) = {_fmt(value)}")
    for combo in _combinations_to_check(sweep):
        names = ", ".join(f"{k} = {_fmt(v)}" for k, v in combo.items())
        check(combo, f"axes {names}")
    return points


__all__ = ["Axis", "BYTES_PER_POINT", "DISTRIBUTIONS", "MAX_POINTS",
           "MAX_VALIDATED_COMBINATIONS", "OPTIONAL_METRICS", "PACKAGE_SWEEPS", "Point",
           "STRUCTURE_KEYS", "Sweep", "SweepPoints", "available_memory", "check_memory",
           "draw_table", "draws", "driver_bytes", "load_sweep", "mismatch",
           "packaged_sweep_text", "parse_sweep", "point_id", "point_scenario_text",
           "scenario_text", "sweep_points"]

"""A simulation scenario: physical parameters, gains, reference, initial state, solver.

The paper's scenario (section 5 with the defaults of docs/conventions.md) is
``paper_scenario()``, read from the package data ``posforce/scenarios/paper.toml``
(``load_scenario()`` with no path); the dataclass defaults below hold the same values.

Scenario files are TOML::

    name = "paper"
    [params]      m1, m2, mc, Ic, l1, l2, l, r, d, e, g
    [plant]       any key of [params]: the true plant's value where it differs
    [gains]       Kp, Kd, Lambda, Kf, K0, K1, Gamma, lambda_d
    [reference]   offset, amplitude, frequency, phase
    [constraint]  phi, constrained, alpha, beta, unilateral
    [initial]     q, dq
    [adaptation]  unknowns, a_hat0_ratio, projection
    [loop]        force_loop, sensor_tau
    [sensor]      bias, noise_std, seed, encoder_resolution
    [actuators]   torque_limit, rate_limit, time_constant
    [control]     sample_period, delay
    [simulation]  horizon, rtol, atol, method, segments, output_dt

Missing tables and keys take the defaults of the dataclasses below.  A gain is a
number (times the identity), a list (the diagonal) or a list of lists (the
matrix).  Sizes: with k constraints (k = 1 is accepted: the blocks need
n_zeta = 3) and n_a unknowns, Kp, Kd, Lambda and the reference vectors have
n_zeta = 4 - k entries, K0, K1 are 4x4,
Kf is k x k, lambda_d has k entries and Gamma is n_a x n_a.  When k or n_a
differ from the paper's, a missing gain is the paper's diagonal value times the
identity of the right size (and a missing reference is the paper's, cut to
n_zeta components).

``[actuators] torque_limit`` (absent by default: no limits) is the motors' torque limit
tau_max [N m], a number for all four actuators or a list of four in the order of u
(tau_l, tau_r, tau_1, tau_2), each positive: the plant gets the allocation's torque
clipped to [-tau_max, tau_max] (:mod:`posforce.blocks.actuator`); with
``rate_limit`` R [N m/s] (a number or four, positive; needs ``torque_limit``) the
applied torque is a state following the clipped command as a first-order lag of
``time_constant`` T_a [s] (default :data:`DEFAULT_TIME_CONSTANT` with a rate limit,
given only with one) whose rate is bounded by R.  ``[sensor] bias``
(0 by default; a number or k numbers [N]) is added to the force sensor's reading; it
needs the sensor loop (``[loop] force_loop = "sensor"``: the exact loop has no sensor).
``[sensor] noise_std`` sigma [N] (0 by default: no noise; non-negative) is the standard
deviation of the Gaussian noise n_k added to the reading the controllers get at every
sample instant, drawn from ``numpy.random.default_rng([sensor] seed)`` (an integer >= 0,
0 by default; :mod:`posforce.blocks.noise`); a positive one needs the sensor loop and
``[control] sample_period`` (between samples nothing reads the sensor).
``[sensor] encoder_resolution`` (absent by default: exact coordinates) is [wheel, joint]
[rad] or one number for both, positive: on a sampled-data loop (it needs
``[control] sample_period``) the controllers read the wheels' and the joints' angles
rounded to it (:func:`posforce.blocks.sensor.encoder`).

``[control] sample_period`` (absent by default: the continuous loop) is T_s [s] of a
sampled-data loop, 0 < T_s <= horizon: the controllers and the adaptation law act at
t_k = k T_s and the torques are held in between (:mod:`posforce.simulation.sampled`);
``[control] delay`` (0 by default) is 0 or 1 sample of computation delay.

``[constraint] unilateral`` (false by default: the paper's bilateral constraint, which may
pull) is true or false: true makes a floor that only pushes, the tip lifting off where the
contact force would become negative and landing by a perfectly inelastic impact
(:mod:`posforce.simulation.unilateral`); it needs the compiled engine and CVODES, and is
not taken with ``[control] sample_period``.

``[params]`` is the model the controllers use; ``[plant]`` (empty by default)
gives the true plant's physical parameters where they differ from it (a
plant-controller mismatch): the plant block uses ``[params]`` updated by
``[plant]``, and the adaptive case's true values a are the plant's.

Every problem raises :class:`ScenarioError`, one line that names the key and
its value, e.g. ``scenario paper.toml: [params] m1 = -3.0: must be positive``.
"""

from __future__ import annotations

import ast
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from ..derivation.expressions import ExpressionTooLarge, check_constraint_text
from ..derivation.parameters import (
    DEFAULT_CONSTRAINED,
    DEFAULT_CONSTRAINT,
    DEFAULT_PARAMS,
    DEFAULT_UNKNOWNS,
    PARAM_NAMES,
    VECTOR_NAMES,
    validate_params,
)
from ..errors import ScenarioError


def _values_equal(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if a is None or b is None:
            return False
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and bool(np.array_equal(a, b))
    return a == b


@dataclass(eq=False)
class Gains:
    """Controller gains, named as in the paper (section 5.4).

    Kp, Kd, Lambda : (n_zeta x n_zeta) of (25); K0, K1 : (n_w x n_w) of (26);
    Kf : (k x k) of (26); Gamma : (n_a x n_a) of (36); lambda_d : (k,) desired force.
    """

    Kp: np.ndarray = field(default_factory=lambda: 1000.0 * np.eye(3))
    Kd: np.ndarray = field(default_factory=lambda: 100.0 * np.eye(3))
    Lambda: np.ndarray = field(default_factory=lambda: 10.0 * np.eye(3))
    Kf: np.ndarray = field(default_factory=lambda: 100.0 * np.eye(1))
    K0: np.ndarray = field(default_factory=lambda: 100.0 * np.eye(4))
    K1: np.ndarray = field(default_factory=lambda: 10.0 * np.eye(4))
    Gamma: np.ndarray = field(default_factory=lambda: 1000.0 * np.eye(1))
    lambda_d: np.ndarray = field(default_factory=lambda: np.array([10.0]))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Gains):
            return NotImplemented
        return all(_values_equal(getattr(self, f.name), getattr(other, f.name))
                   for f in fields(self))


@dataclass(eq=False)
class Reference:
    """zeta_d(t) = offset + amplitude * sin(frequency * t + phase), per component.

    The paper's (50): (1.5 sin t, 1.5 cos t, pi/4 (1 - cos t)).
    """

    offset: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, math.pi / 4]))
    amplitude: np.ndarray = field(default_factory=lambda: np.array([1.5, 1.5, -math.pi / 4]))
    frequency: np.ndarray = field(default_factory=lambda: np.ones(3))
    phase: np.ndarray = field(default_factory=lambda: np.array([0.0, math.pi / 2, math.pi / 2]))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Reference):
            return NotImplemented
        return all(_values_equal(getattr(self, f.name), getattr(other, f.name))
                   for f in fields(self))


@dataclass(eq=False)
class Scenario:
    """Everything a run needs.  Defaults: the paper's scenario.

    ``==`` compares every field except ``source_text`` (arrays element-wise), so a
    scenario read from a file equals the one built in code with the same values.
    """

    name: str = "paper"
    params: dict = field(default_factory=lambda: dict(DEFAULT_PARAMS))
    #: the true plant's parameters where they differ from ``params`` (the controllers')
    plant: dict = field(default_factory=dict)
    gains: Gains = field(default_factory=Gains)
    reference: Reference = field(default_factory=Reference)
    #: holonomic constraint(s) phi(q_r) = 0 and the coordinates they fix
    constraint: tuple[str, ...] = ("l1 + l2*sin(q2)",)
    constrained: tuple[str, ...] = ("q2",)
    #: constraint stabilization W(phi) = phi_dd + 2 alpha phi_d + beta^2 phi
    alpha: float = 10.0
    beta: float = 10.0
    #: a floor that only pushes (the tip lifts off where the contact force would become
    #: negative, posforce.simulation.unilateral); False: the bilateral constraint
    unilateral: bool = False
    #: initial generalized coordinates (None: docs/conventions.md's, q_2r on the constraint)
    q0: np.ndarray | None = None
    #: initial generalized velocity (only its admissible part is used)
    dq0: np.ndarray = field(default_factory=lambda: np.zeros(7))
    #: move q0's constrained coordinates onto phi = 0 (False: start off the constraint)
    on_constraint: bool = True
    #: adaptive case: estimated parameters, initial estimate as a fraction of the truth
    unknowns: tuple[str, ...] = ("b",)
    a_hat0_ratio: float = 0.5
    #: parameter projection: None (the law as printed) or (low, high) as fractions of truth
    projection: tuple[float, float] | None = None
    #: force loop: "exact" (the affine algebraic loop solved exactly) or "sensor"
    force_loop: str = "exact"
    sensor_tau: float = 1e-3
    #: the force sensor's bias [N], (k,) (added to its reading; the sensor loop only)
    sensor_bias: np.ndarray = field(default_factory=lambda: np.zeros(1))
    #: the force sensor's noise: standard deviation [N] of the Gaussian draw at every
    #: sample instant (0: none; the sampled-data sensor loop only) and its generator's seed
    sensor_noise_std: float = 0.0
    sensor_seed: int = 0
    #: the encoders' resolution [rad], (2,) = (wheel, joint); None: exact coordinates
    encoder_resolution: np.ndarray | None = None
    #: the actuators' torque limits tau_max [N m], (4,) in the order of u; None: no limits
    #: (no actuator block in the diagram)
    torque_limit: np.ndarray | None = None
    #: their slew-rate limits R [N m/s], (4,) (None: no rate limit) and the time constant
    #: T_a [s] of the applied torque's lag (None without a rate limit)
    rate_limit: np.ndarray | None = None
    actuator_time_constant: float | None = None
    #: sampled-data control: the sample period T_s [s] (None: the continuous loop) and the
    #: computation delay in samples (0 or 1)
    sample_period: float | None = None
    delay: int = 0
    #: solver
    horizon: float = 20.0
    rtol: float = 1e-6
    atol: float = 1e-8
    method: str = "auto"
    segments: int = 40
    output_dt: float = 0.01
    #: how the diagram is evaluated: "compiled" (one CasADi Function of the whole diagram,
    #: compiled to C, posforce.simulation.engine) or "python" (the blocks' Python
    #: functions, posforce.simulation.evaluate)
    engine: str = "compiled"
    #: text of the file it was read from (recorded as static data)
    source_text: str = ""

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return all(_values_equal(getattr(self, f.name), getattr(other, f.name))
                   for f in fields(self) if f.name != "source_text")


# ====================================================================== reading

#: the keys of each table (and the order in which scenario_to_dict writes them)
TABLES: dict[str, tuple[str, ...]] = {
    "params": PARAM_NAMES,
    "plant": PARAM_NAMES,
    "gains": ("Kp", "Kd", "Lambda", "Kf", "K0", "K1", "Gamma", "lambda_d"),
    "reference": ("offset", "amplitude", "frequency", "phase"),
    "constraint": ("phi", "constrained", "alpha", "beta", "unilateral"),
    "initial": ("q", "dq", "on_constraint"),
    "adaptation": ("unknowns", "a_hat0_ratio", "projection"),
    "loop": ("force_loop", "sensor_tau"),
    "sensor": ("bias", "noise_std", "seed", "encoder_resolution"),
    "actuators": ("torque_limit", "rate_limit", "time_constant"),
    "control": ("sample_period", "delay"),
    "simulation": ("horizon", "rtol", "atol", "method", "segments", "output_dt", "engine"),
}
TOP_LEVEL_KEYS: tuple[str, ...] = ("name",)
#: "auto": per case the fastest on the engine (posforce.simulation.runner.AUTO_METHODS)
METHODS: tuple[str, ...] = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA", "cvodes-bdf",
                            "cvodes-adams", "auto")
ENGINES: tuple[str, ...] = ("compiled", "python")
FORCE_LOOPS: tuple[str, ...] = ("exact", "sensor")
COORDINATES: tuple[str, ...] = ("x", "y", "theta", "phi_l", "phi_r", "q1", "q2")
#: manipulator coordinates q_r: those a holonomic constraint may fix
MANIPULATOR_COORDINATES: tuple[str, ...] = ("q1", "q2")
N_W = 4  # w = (xi_1, q_r)
N_U = 4  # u = (tau_l, tau_r, tau_1, tau_2)
#: the time constant T_a of a rate-limited actuator's torque lag when none is given [s]
DEFAULT_TIME_CONSTANT = 1e-3
#: function names allowed in a constraint expression (as SymPy reads them)
_FUNCTIONS = frozenset({
    "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh",
    "exp", "log", "sqrt", "Abs",
})
_CONSTANTS = frozenset({"pi"})
_OPERATORS = {
    ast.BitXor: "^", ast.BitAnd: "&", ast.BitOr: "|", ast.Mod: "%", ast.FloorDiv: "//",
    ast.MatMult: "@", ast.LShift: "<<", ast.RShift: ">>", ast.Invert: "~", ast.Not: "not",
}
_SYMMETRIC = ("Kp", "Kd", "Lambda", "Gamma")  # symmetric positive definite (25), (36)
_POSITIVE = ("Kf", "K0", "K1")                # positive definite (26)


def _fmt(value, limit: int = 72) -> str:
    """A value as it would read in the file, on one line and not too long."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, np.ndarray):
        text = repr(value.tolist())
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k} = {_fmt(v, limit)}" for k, v in value.items()) + "}"
    else:
        text = repr(value)
    text = text.replace("\n", " ").replace("\r", " ")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class _Reader:
    """Validates one scenario mapping; every error names its source, table and key."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, message: str) -> ScenarioError:
        return ScenarioError(f"scenario {self.source}: {message}".replace("\n", " "))

    def where(self, table: str | None, key: str, value=None, show: bool = True) -> str:
        head = f"[{table}] {key}" if table else key
        return f"{head} = {_fmt(value)}" if show else head

    # ---------------------------------------------------------- scalars
    def number(self, table, key, value) -> float:
        if not _is_number(value):
            raise self.fail(f"{self.where(table, key, value)}: expected a number")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(f"{self.where(table, key, value)}: must be finite")
        return value

    def positive(self, table, key, value) -> float:
        out = self.number(table, key, value)
        if out <= 0:
            raise self.fail(f"{self.where(table, key, value)}: must be positive")
        return out

    def string(self, table, key, value) -> str:
        if not isinstance(value, str):
            raise self.fail(f"{self.where(table, key, value)}: expected a string")
        return value

    def choice(self, table, key, value, options) -> str:
        value = self.string(table, key, value)
        if value not in options:
            raise self.fail(
                f"{self.where(table, key, value)}: must be one of {', '.join(options)}"
            )
        return value

    def names(self, table, key, value, options, what: str) -> tuple[str, ...]:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.fail(f"{self.where(table, key, value)}: expected a list of names")
        for v in value:
            if v not in options:
                raise self.fail(
                    f"{self.where(table, key, value)}: {v!r} is not {what} "
                    f"(known: {', '.join(options)})"
                )
        dup = sorted({v for v in value if value.count(v) > 1})
        if dup:
            raise self.fail(f"{self.where(table, key, value)}: {dup[0]!r} given twice")
        return tuple(value)

    # ---------------------------------------------------------- arrays
    def vector(self, table, key, value, n: int, scalar_ok: bool = False) -> np.ndarray:
        if scalar_ok and _is_number(value):
            return np.full(n, self.number(table, key, value))
        if not isinstance(value, list) or len(value) != n or not all(map(_is_number, value)):
            expected = (f"a list of {n} number{'s' if n > 1 else ''}"
                        + (" or a number" if scalar_ok else ""))
            raise self.fail(f"{self.where(table, key, value)}: expected {expected}")
        out = np.array([float(v) for v in value])
        if not np.all(np.isfinite(out)):
            raise self.fail(f"{self.where(table, key, value)}: must be finite")
        return out

    def matrix(self, key, value, n: int, symmetric: bool) -> np.ndarray:
        table = "gains"
        if _is_number(value):
            K = self.number(table, key, value) * np.eye(n)
        elif isinstance(value, list) and len(value) == n and all(map(_is_number, value)):
            K = np.diag([float(v) for v in value])
        elif (
            isinstance(value, list) and len(value) == n
            and all(isinstance(row, list) and len(row) == n and all(map(_is_number, row))
                    for row in value)
        ):
            K = np.array([[float(v) for v in row] for row in value])
        else:
            raise self.fail(
                f"{self.where(table, key, value)}: expected a number, a list of {n} "
                f"number{'s' if n > 1 else ''} or a {n}x{n} list of lists"
            )
        if not np.all(np.isfinite(K)):
            raise self.fail(f"{self.where(table, key, value)}: must be finite")
        scale = max(1.0, float(np.max(np.abs(K))))
        if symmetric and not np.allclose(K, K.T, rtol=0.0, atol=1e-12 * scale):
            raise self.fail(f"{self.where(table, key, value)}: not symmetric")
        sym = (K + K.T) / 2
        low = float(np.min(np.linalg.eigvalsh(sym)))
        if low <= 0:
            part = "" if symmetric else " of the symmetric part"
            raise self.fail(
                f"{self.where(table, key, value)}: not positive definite "
                f"(eigenvalue{part} {low:g})"
            )
        return sym if symmetric else K

    # ---------------------------------------------------------- constraint text
    def expression(self, value, text: str) -> None:
        """phi must be an arithmetic expression in q1, q2 and the parameters."""
        where = self.where("constraint", "phi", value)
        try:  # its size and its constants bounded, before anything reaches SymPy
            check_constraint_text(text)
        except ExpressionTooLarge as exc:
            raise self.fail(f"{where}: {exc}") from None
        try:
            tree = ast.parse(text.strip(), mode="eval")
        except SyntaxError as exc:
            raise self.fail(f"{where}: cannot parse {text!r} ({exc.msg})") from None
        allowed_names = set(MANIPULATOR_COORDINATES) | set(PARAM_NAMES) | _CONSTANTS
        ops = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd)
        for node in ast.walk(tree):
            if isinstance(node, ast.Expression | ast.Load) or isinstance(node, ops):
                continue
            if isinstance(node, ast.BinOp | ast.UnaryOp):
                continue
            if isinstance(node, ast.Constant) and _is_number(node.value):
                continue
            if isinstance(node, ast.Call):
                if (not isinstance(node.func, ast.Name) or node.func.id not in _FUNCTIONS
                        or node.keywords):
                    name = getattr(node.func, "id", ast.unparse(node.func))
                    raise self.fail(
                        f"{where}: unknown function {name!r} "
                        f"(known: {', '.join(sorted(_FUNCTIONS))})"
                    )
                continue
            if isinstance(node, ast.Name):
                if node.id in _FUNCTIONS:
                    continue
                if node.id not in allowed_names:
                    raise self.fail(
                        f"{where}: unknown name {node.id!r} "
                        "(phi(q_r) may use q1, q2 and the parameters "
                        f"{', '.join(PARAM_NAMES)})"
                    )
                continue
            shown = _OPERATORS.get(type(node)) or ast.unparse(node) or type(node).__name__
            raise self.fail(
                f"{where}: {shown!r} is not allowed in a constraint "
                "(use numbers, + - * / **, functions and names)"
            )
        used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
        if not used & set(MANIPULATOR_COORDINATES):
            raise self.fail(f"{where}: does not depend on q1 or q2")


def _tables(data: Mapping, reader: _Reader) -> dict[str, dict]:
    """Check the layout: known tables, known keys; returns table -> mapping."""
    out: dict[str, dict] = {}
    for key, value in data.items():
        if key in TABLES:
            if not isinstance(value, Mapping):
                raise reader.fail(f"{reader.where(None, key, value)}: expected a table [{key}]")
            out[key] = dict(value)
        elif key in TOP_LEVEL_KEYS:
            continue
        elif isinstance(value, Mapping):
            raise reader.fail(f"unknown table [{key}] (known: {', '.join(TABLES)})")
        else:
            raise reader.fail(
                f"unknown key {key} at top level (known: {', '.join(TOP_LEVEL_KEYS)} "
                f"and the tables {', '.join(f'[{t}]' for t in TABLES)})"
            )
    for table, keys in TABLES.items():
        for key in out.get(table, {}):
            if key not in keys:
                raise reader.fail(f"unknown key [{table}] {key} (known: {', '.join(keys)})")
    return out


def _default_matrix(default: np.ndarray, n: int) -> np.ndarray:
    if default.shape[0] == n:
        return default.copy()
    return float(default[0, 0]) * np.eye(n)


def _as_lists(value):
    """Tuples and arrays (from Python callers) as the lists TOML would give."""
    if isinstance(value, Mapping):
        return {k: _as_lists(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_as_lists(v) for v in value]
    if isinstance(value, np.ndarray):
        return _as_lists(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def scenario_from_dict(data: Mapping, source: str = "<dict>", source_text: str = "",
                       check_constraint: bool = True) -> Scenario:
    """A validated Scenario from a mapping laid out like the TOML file.

    ``source`` names the origin in error messages; ``source_text`` is stored in
    Scenario.source_text.  A key ``source_text`` in ``data`` (as written by
    :func:`scenario_to_dict`) is used when ``source_text`` is not given.
    ``check_constraint`` (default True) checks with the numeric model that the arm
    can reach the constraint surface (this may run the derivation once for a
    constraint other than the paper's).
    """
    reader = _Reader(source)
    data = _as_lists(dict(data))
    stored_text = data.pop("source_text", "")
    if not source_text and isinstance(stored_text, str):
        source_text = stored_text
    tables = _tables(data, reader)
    base = Scenario()

    # ---------------------------------------------------------- name
    name = base.name
    if "name" in data:
        name = reader.string(None, "name", data["name"])

    # ---------------------------------------------------------- [params], [plant]
    def physical(table: str) -> dict[str, float]:
        out: dict[str, float] = {}
        for key, value in tables.get(table, {}).items():
            number = reader.number(table, key, value)
            where = reader.where(table, key, value)
            if key == "e" and number == 0.0:
                raise reader.fail(f"{where}: singular guidance point (det R = -l/(2e))")
            if key == "d":
                if number < 0:
                    raise reader.fail(f"{where}: must be >= 0")
            elif number <= 0:
                raise reader.fail(f"{where}: must be positive")
            out[key] = number
        return out

    params = physical("params")
    try:
        params = validate_params(params)
    except ValueError as exc:  # whatever validate_params knows beyond the checks above
        raise reader.fail(f"[params] {_fmt(params)}: {exc}") from None
    plant_params = physical("plant")
    try:
        validate_params(dict(params, **plant_params))
    except ValueError as exc:
        raise reader.fail(f"[plant] {_fmt(plant_params)}: {exc}") from None

    # ---------------------------------------------------------- [constraint]
    tc = tables.get("constraint", {})
    constraint = tuple(base.constraint)
    if "phi" in tc:
        value = tc["phi"]
        items = [value] if isinstance(value, str) else value
        if (not isinstance(items, list) or not items
                or not all(isinstance(v, str) and v.strip() for v in items)):
            raise reader.fail(
                f"{reader.where('constraint', 'phi', value)}: "
                "expected a string or a list of strings"
            )
        if len(items) > 1:
            # the blocks are built for zeta = (xi_1, q_1r) of dimension 3 (one constraint)
            raise reader.fail(
                f"{reader.where('constraint', 'phi', value)}: one holonomic constraint is "
                "supported (the position controller acts on zeta of dimension 3)"
            )
        for text in items:
            reader.expression(value, text)
        constraint = tuple(items)
    k = len(constraint)
    constrained = tuple(base.constrained)
    if "constrained" in tc:
        constrained = reader.names("constraint", "constrained", tc["constrained"],
                                   MANIPULATOR_COORDINATES, "a manipulator coordinate")
    if len(constrained) != k:
        raise reader.fail(
            f"{reader.where('constraint', 'constrained', list(constrained))}: "
            f"expected {k} name{'s' if k > 1 else ''} (one per constraint phi)"
        )
    alpha = reader.positive("constraint", "alpha", tc.get("alpha", base.alpha))
    beta = reader.positive("constraint", "beta", tc.get("beta", base.beta))
    unilateral = tc.get("unilateral", base.unilateral)
    if not isinstance(unilateral, bool):
        raise reader.fail(f"{reader.where('constraint', 'unilateral', unilateral)}: "
                          "expected true or false")
    n_zeta = N_W - k

    # ---------------------------------------------------------- [adaptation]
    ta = tables.get("adaptation", {})
    unknowns = tuple(base.unknowns)
    if "unknowns" in ta:
        unknowns = reader.names("adaptation", "unknowns", ta["unknowns"], VECTOR_NAMES,
                                "a parameter")
        if not unknowns:
            raise reader.fail(
                f"{reader.where('adaptation', 'unknowns', ta['unknowns'])}: "
                "expected at least one parameter"
            )
    n_a = len(unknowns)
    # a_hat(0) = 0 is a common choice; a negative initial estimate is refused
    ratio = reader.number("adaptation", "a_hat0_ratio", ta.get("a_hat0_ratio",
                                                               base.a_hat0_ratio))
    if ratio < 0:
        raise reader.fail(f"{reader.where('adaptation', 'a_hat0_ratio', ratio)}: "
                          "must be >= 0")
    projection = base.projection
    if "projection" in ta and ta["projection"] is not False and ta["projection"] is not None:
        value = ta["projection"]
        where = reader.where("adaptation", "projection", value)
        if not (isinstance(value, list | tuple) and len(value) == 2
                and all(map(_is_number, value))):
            raise reader.fail(f"{where}: expected [low, high] or false")
        low, high = (reader.number("adaptation", "projection", v) for v in value)
        if not 0 < low < high:
            raise reader.fail(f"{where}: need 0 < low < high")
        if not low <= ratio <= high:
            raise reader.fail(
                f"{where}: the initial estimate [adaptation] a_hat0_ratio = {ratio!r} "
                "is outside [low, high]"
            )
        projection = (low, high)

    # ---------------------------------------------------------- [gains]
    tg = tables.get("gains", {})
    sizes = {"Kp": n_zeta, "Kd": n_zeta, "Lambda": n_zeta, "K0": N_W, "K1": N_W,
             "Kf": k, "Gamma": n_a}
    gain_values = {}
    for key, n in sizes.items():
        if key in tg:
            gain_values[key] = reader.matrix(key, tg[key], n, symmetric=key in _SYMMETRIC)
        else:
            gain_values[key] = _default_matrix(getattr(base.gains, key), n)
    if "lambda_d" in tg:
        lambda_d = reader.vector("gains", "lambda_d", tg["lambda_d"], k, scalar_ok=True)
    else:
        lambda_d = np.full(k, float(base.gains.lambda_d[0]))
    gains = Gains(lambda_d=lambda_d, **gain_values)

    # ---------------------------------------------------------- [reference]
    tr = tables.get("reference", {})
    ref_values = {}
    for key in TABLES["reference"]:
        if key in tr:
            ref_values[key] = reader.vector("reference", key, tr[key], n_zeta)
        else:
            ref_values[key] = getattr(base.reference, key)[:n_zeta].copy()
    reference = Reference(**ref_values)

    # ---------------------------------------------------------- [initial]
    ti = tables.get("initial", {})
    q0 = None
    if ti.get("q") is not None and ti.get("q") is not False:
        q0 = reader.vector("initial", "q", ti["q"], len(COORDINATES))
    dq0 = base.dq0.copy()
    if "dq" in ti:
        dq0 = reader.vector("initial", "dq", ti["dq"], len(COORDINATES))
    on_constraint = ti.get("on_constraint", base.on_constraint)
    if not isinstance(on_constraint, bool):
        raise ScenarioError(f"scenario {reader.source}: [initial] on_constraint = "
                            f"{on_constraint!r}: expected true or false")

    # ---------------------------------------------------------- [loop]
    tl = tables.get("loop", {})
    force_loop = reader.choice("loop", "force_loop", tl.get("force_loop", base.force_loop),
                               FORCE_LOOPS)
    sensor_tau = reader.positive("loop", "sensor_tau", tl.get("sensor_tau", base.sensor_tau))

    # ---------------------------------------------------------- [sensor], [actuators]
    tsen = tables.get("sensor", {})
    sensor_bias = np.zeros(k)
    if "bias" in tsen:
        sensor_bias = reader.vector("sensor", "bias", tsen["bias"], k, scalar_ok=True)
        if np.any(sensor_bias != 0) and force_loop != "sensor":
            raise reader.fail(f"{reader.where('sensor', 'bias', tsen['bias'])}: needs [loop] "
                              f"force_loop = \"sensor\" (the {force_loop} loop has no force "
                              "sensor)")
    noise_std = base.sensor_noise_std
    if "noise_std" in tsen:
        noise_std = reader.number("sensor", "noise_std", tsen["noise_std"])
    sensor_seed = tsen.get("seed", base.sensor_seed)
    encoder_resolution = base.encoder_resolution
    if tsen.get("encoder_resolution") is not None and tsen.get("encoder_resolution") is not False:
        encoder_resolution = reader.vector("sensor", "encoder_resolution",
                                           tsen["encoder_resolution"], 2, scalar_ok=True)
    tact = tables.get("actuators", {})
    torque_limit = None
    if tact.get("torque_limit") is not None and tact.get("torque_limit") is not False:
        value = tact["torque_limit"]
        torque_limit = reader.vector("actuators", "torque_limit", value, N_U, scalar_ok=True)
        if not np.all(torque_limit > 0):
            raise reader.fail(f"{reader.where('actuators', 'torque_limit', value)}: "
                              "must be positive")
    rate_limit = time_constant = None
    if tact.get("rate_limit") is not None and tact.get("rate_limit") is not False:
        value = tact["rate_limit"]
        rate_limit = reader.vector("actuators", "rate_limit", value, N_U, scalar_ok=True)
        if not np.all(rate_limit > 0):
            raise reader.fail(f"{reader.where('actuators', 'rate_limit', value)}: "
                              "must be positive")
        if torque_limit is None:
            raise reader.fail(f"{reader.where('actuators', 'rate_limit', value)}: needs "
                              "[actuators] torque_limit")
        time_constant = reader.positive("actuators", "time_constant",
                                        tact.get("time_constant", DEFAULT_TIME_CONSTANT))
    elif tact.get("time_constant") is not None:
        raise reader.fail(f"{reader.where('actuators', 'time_constant', tact['time_constant'])}"
                          ": needs [actuators] rate_limit (the lag is the rate limit's model)")

    # ---------------------------------------------------------- [simulation]
    ts = tables.get("simulation", {})
    horizon = reader.positive("simulation", "horizon", ts.get("horizon", base.horizon))

    # ---------------------------------------------------------- [control]
    tcl = tables.get("control", {})
    sample_period = base.sample_period
    if tcl.get("sample_period") is not None and tcl.get("sample_period") is not False:
        sample_period = reader.number("control", "sample_period", tcl["sample_period"])
    delay = tcl.get("delay", base.delay)
    rtol = reader.positive("simulation", "rtol", ts.get("rtol", base.rtol))
    atol = reader.positive("simulation", "atol", ts.get("atol", base.atol))
    method = reader.choice("simulation", "method", ts.get("method", base.method), METHODS)
    segments = ts.get("segments", base.segments)
    if not isinstance(segments, int) or isinstance(segments, bool):
        raise reader.fail(f"{reader.where('simulation', 'segments', segments)}: "
                          "expected an integer")
    if segments < 1:
        raise reader.fail(f"{reader.where('simulation', 'segments', segments)}: must be >= 1")
    output_dt = reader.positive("simulation", "output_dt", ts.get("output_dt", base.output_dt))
    engine = reader.choice("simulation", "engine", ts.get("engine", base.engine), ENGINES)
    if output_dt > horizon:
        raise reader.fail(
            f"{reader.where('simulation', 'output_dt', output_dt)}: "
            f"exceeds the horizon {horizon!r}"
        )

    scenario = Scenario(
        name=name, params=params, plant=plant_params, gains=gains, reference=reference,
        constraint=constraint, constrained=constrained, alpha=alpha, beta=beta,
        unilateral=unilateral, q0=q0, dq0=dq0, on_constraint=on_constraint, unknowns=unknowns,
        a_hat0_ratio=ratio, projection=projection,
        force_loop=force_loop, sensor_tau=sensor_tau, sensor_bias=sensor_bias,
        sensor_noise_std=noise_std, sensor_seed=sensor_seed,
        encoder_resolution=encoder_resolution,
        torque_limit=torque_limit, rate_limit=rate_limit,
        actuator_time_constant=time_constant, sample_period=sample_period, delay=delay,
        horizon=horizon, rtol=rtol,
        atol=atol, method=method, segments=segments, output_dt=output_dt, engine=engine,
        source_text=source_text,
    )
    _check_limits(scenario, reader)
    if check_constraint:
        _check_reachable(scenario, reader)
        _check_unknowns(scenario, reader)
    return scenario


# ====================================================================== limits

#: the longest simulated horizon one run may ask for [s]
MAX_HORIZON = 1e4
#: the most output samples (horizon / output_dt + 1) one run may hold
MAX_SAMPLES = 1_000_000
#: the most recording segments one run may ask for
MAX_SEGMENTS = 100_000
#: memory one output sample costs, all signals traced, kept and concatenated (an
#: overestimate: about 60 signal columns, the state and the solver's points, twice)
BYTES_PER_SAMPLE = 2048


def _memory_bytes() -> int | None:
    """The machine's physical memory in bytes (None where the OS does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def _count(n: int) -> str:
    """A count as digits, or in three significant digits beyond a billion (1e-300 as an
    output step gives a count of 300 digits)."""
    return str(n) if n < 10**9 else f"{float(n):.3g}"


def _size(nbytes: float) -> str:
    """Bytes as MiB or GiB, three digits."""
    return f"{nbytes / 2**20:.3g} MiB" if nbytes < 2**30 else f"{nbytes / 2**30:.3g} GiB"


def _check_limits(s: Scenario, reader: _Reader) -> None:
    """The solver's numbers positive (a scenario changed in Python is not read by the
    file's checks), bounds on the horizon, the number of samples, the segments and the
    memory."""
    where = reader.where
    for key in ("horizon", "rtol", "atol", "output_dt"):
        value = getattr(s, key)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise reader.fail(f"{where('simulation', key, value)}: must be positive")
    if s.horizon > MAX_HORIZON:
        raise reader.fail(f"{where('simulation', 'horizon', s.horizon)}: exceeds the limit "
                          f"of {MAX_HORIZON:g} s of one run")
    samples = math.floor(s.horizon / s.output_dt + 1e-9) + 1
    if samples > MAX_SAMPLES:
        raise reader.fail(
            f"{where('simulation', 'output_dt', s.output_dt)}: horizon / output_dt gives "
            f"{_count(samples)} samples, more than the limit of {MAX_SAMPLES} "
            "(raise output_dt or shorten the horizon)"
        )
    if s.segments > MAX_SEGMENTS:
        raise reader.fail(f"{where('simulation', 'segments', s.segments)}: exceeds the "
                          f"limit of {MAX_SEGMENTS} segments")
    _check_devices(s, reader)
    _check_control(s, reader)
    memory = _memory_bytes()
    need = samples * BYTES_PER_SAMPLE
    if memory is not None and need > memory // 2:
        raise reader.fail(
            f"{where('simulation', 'output_dt', s.output_dt)}: {samples} samples need "
            f"about {_size(need)}, more than half of this machine's memory "
            f"({_size(memory)}; raise output_dt or shorten the horizon)"
        )


def _check_devices(s: Scenario, reader: _Reader) -> None:
    """The actuators' limits positive (four of them), the sensor's bias finite (k of
    them) and only on the sensor loop: for a scenario read from a file and one changed
    in Python (``--loop exact`` over a file with a bias)."""
    where = reader.where
    k = len(s.constraint)
    if s.torque_limit is not None:
        value = s.torque_limit
        arr = np.asarray(value, dtype=float) if _is_numeric(value) else None
        shown = _plain(value)
        if arr is None or arr.shape != (N_U,):
            raise reader.fail(f"{where('actuators', 'torque_limit', shown)}: expected a list "
                              f"of {N_U} numbers or a number")
        if not np.all(np.isfinite(arr)):
            raise reader.fail(f"{where('actuators', 'torque_limit', shown)}: must be finite")
        if not np.all(arr > 0):
            raise reader.fail(f"{where('actuators', 'torque_limit', shown)}: must be positive")
    if s.rate_limit is not None:
        value = s.rate_limit
        arr = np.asarray(value, dtype=float) if _is_numeric(value) else None
        shown = _plain(value)
        if arr is None or arr.shape != (N_U,) or not np.all(np.isfinite(arr)) or not np.all(
                arr > 0):
            raise reader.fail(f"{where('actuators', 'rate_limit', shown)}: expected "
                              f"{N_U} positive numbers or one")
        if s.torque_limit is None:
            raise reader.fail(f"{where('actuators', 'rate_limit', shown)}: needs "
                              "[actuators] torque_limit")
        T = s.actuator_time_constant
        if T is not None and not (_is_number(T) and math.isfinite(T) and T > 0):
            raise reader.fail(f"{where('actuators', 'time_constant', T)}: must be positive")
    value = s.sensor_bias
    arr = np.asarray(value, dtype=float) if _is_numeric(value) else None
    shown = _plain(value)
    if arr is None or arr.shape != (k,):
        raise reader.fail(f"{where('sensor', 'bias', shown)}: expected a list of {k} "
                          f"number{'s' if k > 1 else ''} or a number")
    if not np.all(np.isfinite(arr)):
        raise reader.fail(f"{where('sensor', 'bias', shown)}: must be finite")
    if np.any(arr != 0) and s.force_loop != "sensor":
        raise reader.fail(f"{where('sensor', 'bias', shown)}: needs [loop] force_loop = "
                          f"\"sensor\" (the {s.force_loop} loop has no force sensor)")
    _check_noise(s, reader)


def _check_noise(s: Scenario, reader: _Reader) -> None:
    """``[sensor] noise_std`` a finite number >= 0, positive only on the sampled-data
    sensor loop; ``[sensor] seed`` an integer >= 0."""
    where = reader.where
    sigma, seed = s.sensor_noise_std, s.sensor_seed
    if not _is_number(sigma) or not math.isfinite(float(sigma)):
        raise reader.fail(f"{where('sensor', 'noise_std', sigma)}: expected a finite number")
    if sigma < 0:
        raise reader.fail(f"{where('sensor', 'noise_std', sigma)}: must be non-negative")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise reader.fail(f"{where('sensor', 'seed', seed)}: expected an integer >= 0")
    if sigma > 0 and s.force_loop != "sensor":
        raise reader.fail(f"{where('sensor', 'noise_std', sigma)}: needs [loop] force_loop = "
                          f"\"sensor\" (the {s.force_loop} loop has no force sensor)")
    if sigma > 0 and s.sample_period is None:
        raise reader.fail(f"{where('sensor', 'noise_std', sigma)}: needs [control] "
                          "sample_period (the noise is drawn at the sample instants)")
    res = s.encoder_resolution
    if res is not None:
        arr = np.asarray(res, dtype=float) if _is_numeric(res) else None
        shown = _plain(res)
        if arr is None or arr.shape != (2,) or not np.all(np.isfinite(arr)) or not np.all(
                arr > 0):
            raise reader.fail(f"{where('sensor', 'encoder_resolution', shown)}: expected "
                              "[wheel, joint] positive numbers [rad] or one")
        if s.sample_period is None:
            raise reader.fail(f"{where('sensor', 'encoder_resolution', shown)}: needs "
                              "[control] sample_period (the controllers read the encoders "
                              "at the sample instants)")


#: the most sample instants (horizon / sample_period) one sampled-data run may ask for
MAX_SAMPLE_INSTANTS = 10_000_000


def _check_control(s: Scenario, reader: _Reader) -> None:
    """``[control]``: a sample period in (0, horizon] (at most
    :data:`MAX_SAMPLE_INSTANTS` instants), a delay of 0 or 1 sample, for a scenario read
    from a file and one changed in Python."""
    where = reader.where
    T = s.sample_period
    if T is not None:
        if not _is_number(T) or not math.isfinite(float(T)):
            raise reader.fail(f"{where('control', 'sample_period', T)}: expected a finite "
                              "number")
        if T <= 0:
            raise reader.fail(f"{where('control', 'sample_period', T)}: must be positive")
        if T > s.horizon:
            raise reader.fail(f"{where('control', 'sample_period', T)}: exceeds the horizon "
                              f"{s.horizon!r}")
        if s.horizon / T > MAX_SAMPLE_INSTANTS:
            raise reader.fail(f"{where('control', 'sample_period', T)}: "
                              f"{_count(int(s.horizon / T))} sample instants exceed the "
                              f"limit of {MAX_SAMPLE_INSTANTS}")
        if s.engine != "compiled" or not (s.method == "auto" or s.method.startswith("cvodes")):
            raise reader.fail(f"{where('control', 'sample_period', T)}: needs [simulation] "
                              f"engine = \"compiled\" and method = \"auto\" or cvodes-* "
                              f"(not {s.engine!r}, {s.method!r})")
    d = s.delay
    if not isinstance(d, int) or isinstance(d, bool) or d not in (0, 1):
        raise reader.fail(f"{where('control', 'delay', d)}: expected 0 or 1 (samples of "
                          "computation delay)")
    if d and T is None:
        raise reader.fail(f"{where('control', 'delay', d)}: needs [control] sample_period")
    u = getattr(s, "unilateral", False)
    if not isinstance(u, bool):
        raise reader.fail(f"{where('constraint', 'unilateral', u)}: expected true or false")
    if u and T is not None:
        raise reader.fail(f"{where('constraint', 'unilateral', u)}: not with [control] "
                          "sample_period (a unilateral floor runs the continuous loop)")
    if u and (s.engine != "compiled"
              or not (s.method == "auto" or s.method.startswith("cvodes"))):
        raise reader.fail(f"{where('constraint', 'unilateral', u)}: needs [simulation] "
                          f"engine = \"compiled\" and method = \"auto\" or cvodes-* "
                          f"(not {s.engine!r}, {s.method!r})")


def _is_numeric(value) -> bool:
    """A number, or an array or list of numbers (not of strings or booleans)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return False
    return arr.dtype.kind in "iuf"


def check_limits(s: Scenario, source: str = "<scenario>") -> None:
    """Raise :class:`ScenarioError` when a scenario built in code exceeds a run's limits.

    Files are checked when read; this is for a :class:`Scenario` made or changed in
    Python (``dataclasses.replace(scenario, horizon=1e9)``).
    """
    _check_limits(s, _Reader(source))


def _check_unknowns(s: Scenario, reader: _Reader) -> None:
    """The model must be linear in the unknowns (the regressor of (35)); derives it once."""
    from ..derivation import ModelInputs, numeric_model

    if not s.unknowns:
        return
    where = reader.where("adaptation", "unknowns", list(s.unknowns))
    try:
        numeric_model(s.params, inputs=ModelInputs(constraint=s.constraint,
                                                   constrained=s.constrained,
                                                   unknowns=s.unknowns))
    except ValueError as exc:  # NotLinearError, a zero regressor, the derivation's checks
        # (ModelError and the derivation's ValueErrors); anything else is a programming
        # error and surfaces
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise reader.fail(f"{where}: {first}") from None


def _check_reachable(s: Scenario, reader: _Reader) -> None:
    """The arm must reach phi = 0 where d phi / d q_2r is regular (numeric model)."""
    phi = s.constraint[0] if len(s.constraint) == 1 else list(s.constraint)
    where = reader.where("constraint", "phi", phi)
    start = np.zeros(len(COORDINATES)) if s.q0 is None else s.q0
    # the controllers' model, and the true plant's when [plant] differs from it
    sets = [("", s.params)] + ([(" (with [plant])", dict(s.params, **s.plant))]
                               if s.plant else [])
    for label, values in sets:
        _check_reachable_with(s, reader, f"{where}{label}", start, values)


def _check_reachable_with(s: Scenario, reader: _Reader, where: str, start: np.ndarray,
                          values: dict) -> None:
    from ..derivation import ModelInputs, numeric_model

    try:
        # the reachability does not depend on the unknowns: keep the paper's, so that
        # only a new constraint needs a new derivation
        inputs = ModelInputs(constraint=s.constraint, constrained=s.constrained,
                             unknowns=DEFAULT_UNKNOWNS)
        model = numeric_model(values, inputs=inputs)
        q = model.solve_constrained(start)
        dphi = np.atleast_2d(model.fn.tangent(q, np.zeros(N_W), model.p)[1])
    except ValueError as exc:
        message = str(exc)
        if message.startswith("constraint:"):  # from solve_constrained or the derivation
            raise reader.fail(f"{where}: {message[len('constraint:'):].strip()}") from None
        raise reader.fail(f"{where}: cannot derive the model ({type(exc).__name__}: "
                          f"{message})") from None
    # (only ValueError: ModelError and the derivation's checks of its inputs; anything
    # else is a programming error and surfaces as a traceback)
    smallest = float(np.min(np.linalg.svd(dphi, compute_uv=False)))
    if smallest < 1e-4:
        vals = ", ".join(f"{n}={values[n]:g}" for n in ("l1", "l2"))
        raise reader.fail(
            f"{where}: reached only where d phi / d q_2r is singular "
            f"(smallest singular value {smallest:.3g}; {vals})"
        )


_LINE = re.compile(r"\(at line (\d+), column (\d+)\)")

#: the largest scenario file read [bytes] (the paper's is 3 kB; the text is recorded)
MAX_FILE_BYTES = 1 << 20
#: the deepest nesting of arrays, inline tables and tables a scenario may have (the
#: deepest of the format, a gain matrix in [gains], is 3)
MAX_NESTING = 16
#: the TOML a nesting scan skips (strings, comments) and the brackets it counts
_KEY = r"""(?:[A-Za-z0-9_-]+|"[^"\n]*"|'[^'\n]*')"""
_NESTING_TOKENS = re.compile(
    # a dotted key of more than MAX_NESTING parts (tomllib takes quadratic time on them)
    rf"(?<![A-Za-z0-9_-]){_KEY}(?:[ \t]*\.[ \t]*{_KEY}){{{MAX_NESTING},}}"
    r'|"""(?:[^\\]|\\.)*?"""|\'\'\'.*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\''
    r"|#[^\n]*|[\[\]{}]|\n", re.DOTALL)
#: the byte order mark some editors write at the start of a UTF-8 file
BOM = "\ufeff"


def _check_nesting(text: str, name: str) -> None:
    """Refuse brackets nested deeper than :data:`MAX_NESTING` before the TOML parser
    recurses into them (100 000 ``[`` had been a RecursionError)."""
    if text.count("[") + text.count("{") + text.count(".") <= MAX_NESTING:
        return
    depth, line = 0, 1
    for match in _NESTING_TOKENS.finditer(text):
        token = match.group()
        if len(token) > 1 and token[0] not in "\"'#\n":
            raise ScenarioError(f"scenario {name}: line {line}: a dotted key of more than "
                                f"{MAX_NESTING} parts")
        if token in "[{":
            depth += 1
            if depth > MAX_NESTING:
                raise ScenarioError(f"scenario {name}: line {line}: arrays or tables nested "
                                    f"more than {MAX_NESTING} deep")
        elif token in "]}":
            depth = max(0, depth - 1)
        else:
            line += token.count("\n")


def _depth(data) -> int:
    """How deep tables and arrays nest in parsed TOML (without recursion)."""
    deepest, stack = 0, [(data, 0)]
    while stack:
        value, level = stack.pop()
        if isinstance(value, dict):
            children = value.values()
        elif isinstance(value, list):
            children = value
        else:
            continue
        deepest = max(deepest, level + 1)
        if deepest > MAX_NESTING:
            return deepest
        stack.extend((child, level + 1) for child in children)
    return deepest


def parse_scenario(text: str, name: str = "<string>", check_constraint: bool = True
                   ) -> Scenario:
    """A validated Scenario from TOML text; ``name`` labels the source in messages.

    Raises
    ------
    ScenarioError
        one line naming the key and its value (or the TOML syntax error's line).
    """
    if text.startswith(BOM):  # a UTF-8 byte order mark: not TOML, but harmless
        text = text[len(BOM):]
    _check_nesting(text, name)
    try:
        data = tomllib.loads(text)
    except RecursionError:  # a nesting the scan above did not see (it knows TOML's strings)
        raise ScenarioError(f"scenario {name}: arrays or tables nested more than "
                            f"{MAX_NESTING} deep") from None
    except tomllib.TOMLDecodeError as exc:
        message = str(exc).replace("\n", " ")
        match = _LINE.search(message)
        if match:
            detail = _LINE.sub("", message).strip()
            raise ScenarioError(
                f"scenario {name}: TOML syntax error at line {match.group(1)}, "
                f"column {match.group(2)}: {detail}"
            ) from None
        if "(at end of document)" in message:
            detail = message.replace("(at end of document)", "").strip()
            raise ScenarioError(
                f"scenario {name}: TOML syntax error at line {max(1, len(text.splitlines()))}"
                f" (end of document): {detail}"
            ) from None
        raise ScenarioError(f"scenario {name}: TOML syntax error: {message}") from None
    if _depth(data) > MAX_NESTING:  # e.g. dotted keys a.b.c... thousands deep
        deepest = next(k for k, v in data.items() if _depth(v) >= MAX_NESTING)
        raise ScenarioError(f"scenario {name}: {deepest}: tables or arrays nested more than "
                            f"{MAX_NESTING} deep")
    if "source_text" in data:
        raise ScenarioError(f"scenario {name}: unknown key source_text at top level "
                            "(it is recorded, not read)")
    return scenario_from_dict(data, source=name, source_text=text,
                              check_constraint=check_constraint)


#: the scenario files shipped in the package (``posforce.scenarios``), by name
PACKAGE_SCENARIOS: tuple[str, ...] = ("paper",)


def packaged_scenario_text(name: str = "paper") -> tuple[str, str]:
    """The text of a scenario file shipped with posforce, and its label for messages.

    Read with :mod:`importlib.resources`; a missing file is an error, never a
    silent fallback to built-in values.
    """
    from importlib import resources

    if name not in PACKAGE_SCENARIOS:
        raise ScenarioError(f"scenario {name!r}: not a packaged scenario "
                            f"(known: {', '.join(PACKAGE_SCENARIOS)})")
    resource = resources.files("posforce.scenarios").joinpath(f"{name}.toml")
    try:
        text = resource.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"scenario posforce.scenarios/{name}.toml: cannot read the "
                            f"packaged file ({exc})".replace("\n", " ")) from None
    return text, f"{name}.toml"


def read_scenario_text(path: str | Path, limit: int = MAX_FILE_BYTES) -> str:
    """A scenario file's text, read as UTF-8 up to ``limit`` bytes (ScenarioError beyond:
    ``--scenario /dev/zero`` had filled the memory); newlines as ``read_text`` gives them."""
    try:
        with open(path, "rb") as stream:
            data = stream.read(limit + 1)
    except OSError as exc:
        raise ScenarioError(f"scenario {path}: cannot read ({exc})".replace("\n", " ")
                            ) from None
    if len(data) > limit:
        raise ScenarioError(f"scenario {path}: larger than the limit of {_size(limit)} "
                            "(a scenario file is a few kB of TOML)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"scenario {path}: cannot read ({exc})".replace("\n", " ")
                            ) from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def load_scenario(path: str | Path | None = None, check_constraint: bool = True) -> Scenario:
    """A validated Scenario read from a TOML file (its text kept in source_text).

    Parameters
    ----------
    path : a scenario file; None for the paper's scenario as shipped in the package
        (``posforce/scenarios/paper.toml``, read byte for byte).

    Raises
    ------
    ScenarioError
        one line naming the file, the key and the value.
    """
    if path is None:
        text, label = packaged_scenario_text("paper")
        return parse_scenario(text, label, check_constraint=check_constraint)
    text = read_scenario_text(path)
    return parse_scenario(text, str(path), check_constraint=check_constraint)


def paper_scenario() -> Scenario:
    """The paper's scenario (section 5 with the project's defaults), from the packaged file."""
    return load_scenario(None)


# ====================================================================== recording

def _plain(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def scenario_to_dict(s: Scenario) -> dict:
    """JSON-serializable record of a scenario, laid out like the TOML file.

    Gains are full matrices (lists of lists), vectors lists; ``[initial] q`` is
    None for the default initial state and ``[adaptation] projection`` is None for
    the law as printed; ``[actuators] torque_limit`` is None without limits,
    ``rate_limit`` and ``time_constant`` None without a rate limit.
    ``scenario_from_dict`` reads it back (the constraint
    ``phi`` is always a list here; ``source_text`` is kept as a top-level key).
    """
    return {
        "name": s.name,
        "params": {k: float(s.params[k]) for k in PARAM_NAMES if k in s.params},
        "plant": {k: float(s.plant[k]) for k in PARAM_NAMES if k in s.plant},
        "gains": {k: _plain(getattr(s.gains, k)) for k in TABLES["gains"]},
        "reference": {k: _plain(getattr(s.reference, k)) for k in TABLES["reference"]},
        "constraint": {
            "phi": list(s.constraint), "constrained": list(s.constrained),
            "alpha": float(s.alpha), "beta": float(s.beta),
            "unilateral": bool(s.unilateral),
        },
        "initial": {"q": None if s.q0 is None else _plain(np.asarray(s.q0, dtype=float)),
                    "dq": _plain(np.asarray(s.dq0, dtype=float)),
                    "on_constraint": bool(s.on_constraint)},
        "adaptation": {
            "unknowns": list(s.unknowns), "a_hat0_ratio": float(s.a_hat0_ratio),
            "projection": None if s.projection is None else [float(v) for v in s.projection],
        },
        "loop": {"force_loop": s.force_loop, "sensor_tau": float(s.sensor_tau)},
        "sensor": {"bias": _plain(np.asarray(s.sensor_bias, dtype=float)),
                   "noise_std": float(s.sensor_noise_std), "seed": int(s.sensor_seed),
                   "encoder_resolution": None if s.encoder_resolution is None
                   else _plain(np.asarray(s.encoder_resolution, dtype=float))},
        "control": {"sample_period": None if s.sample_period is None
                    else float(s.sample_period), "delay": int(s.delay)},
        "actuators": {"torque_limit": None if s.torque_limit is None
                      else _plain(np.asarray(s.torque_limit, dtype=float)),
                      "rate_limit": None if s.rate_limit is None
                      else _plain(np.asarray(s.rate_limit, dtype=float)),
                      "time_constant": None if s.actuator_time_constant is None
                      else float(s.actuator_time_constant)},
        "simulation": {
            "horizon": float(s.horizon), "rtol": float(s.rtol), "atol": float(s.atol),
            "method": s.method, "segments": int(s.segments), "output_dt": float(s.output_dt),
            "engine": s.engine,
        },
        "source_text": s.source_text,
    }


__all__ = [
    "DEFAULT_CONSTRAINED", "DEFAULT_CONSTRAINT", "ENGINES", "FORCE_LOOPS", "Gains", "MAX_HORIZON",
    "MAX_SAMPLES", "MAX_SEGMENTS", "METHODS",
    "PACKAGE_SCENARIOS", "Reference", "Scenario", "ScenarioError", "TABLES", "check_limits",
    "load_scenario",
    "packaged_scenario_text", "paper_scenario",
    "parse_scenario", "scenario_from_dict", "scenario_to_dict",
]

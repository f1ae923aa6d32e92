"""Exact sensitivities: d(monitored signal at t)/d(scenario key) by CVODES forward sensitivities.

For scenario keys that are numbers (``gains.Kf``, ``gains.Gamma``, ``params.m2``,
``constraint.alpha``, ``reference.offset[1]``, ...), :func:`sensitivities` builds the
diagram once, finds how the engine's flat parameter vector theta and the initial
state x0 depend on each key (the scenario-to-diagram map: exact for the gains, which
enter theta linearly; a central difference of that algebraic map, not of a
simulation, for keys that enter nonlinearly, such as a length in the lumped
parameters or the initial configuration), and differentiates the integrator's output,
the monitored signals (e, e_lambda, phi, u, u_f, a_hat,
:data:`posforce.simulation.engine.MONITORED`) at every output time, with respect to
the keys: ``casadi.jacobian`` of a CVODES integrator is CVODES' forward sensitivity
analysis, one direction per key, with its own error control.

A key whose value is a matrix counts as a number when it is a multiple of the
identity (a scalar gain in the file is read as c I): the derivative is the one with
respect to c.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import UsageError
from .diagram import build_diagram
from .engine import Engine
from .scenario import Scenario

#: the tables whose numeric keys are parameters of the closed loop
TABLES = ("params", "plant", "gains", "reference", "constraint", "adaptation", "loop")
#: where a key of the [constraint], [adaptation] and [loop] tables lives on a Scenario
_ATTRIBUTES = {("constraint", "alpha"): "alpha", ("constraint", "beta"): "beta",
               ("adaptation", "a_hat0_ratio"): "a_hat0_ratio",
               ("loop", "sensor_tau"): "sensor_tau"}
_KEY = re.compile(r"^([a-z_]+)\.([A-Za-z_0-9]+)(?:\[(\d+)\])?$")


@dataclass
class SensitivityResult:
    """The monitored signals and their sensitivities at the output times.

    ``values[name]`` is (n_t, n_components); ``d[name]`` is (n_t, n_components, n_keys),
    the derivative with respect to ``keys`` (in that order) at ``base`` (the keys'
    values)."""

    keys: list[str]
    base: list[float]
    t: np.ndarray
    values: dict[str, np.ndarray] = field(default_factory=dict)
    d: dict[str, np.ndarray] = field(default_factory=dict)


def _parse(key: str) -> tuple[str, str, int | None]:
    m = _KEY.match(key)
    if not m or m.group(1) not in TABLES:
        raise UsageError(f"--sensitivity {key!r}: not a scenario key of a table "
                         f"{'/'.join(TABLES)} (e.g. gains.Kf, params.m2, reference.offset[0])")
    return m.group(1), m.group(2), None if m.group(3) is None else int(m.group(3))


def key_value(scenario: Scenario, key: str) -> float:
    """The number a key stands for (a multiple of the identity counts as its multiple)."""
    table, name, index = _parse(key)
    value = _get(scenario, table, name, key)
    arr = np.asarray(value, dtype=float)
    if index is not None:
        if arr.ndim != 1 or index >= arr.size:
            raise UsageError(f"--sensitivity {key!r}: {table}.{name} has no entry {index}")
        return float(arr[index])
    if arr.ndim == 0:
        return float(arr)
    if arr.ndim == 2 and arr.shape[0] == arr.shape[1] and np.allclose(
            arr, arr[0, 0] * np.eye(arr.shape[0]), rtol=0, atol=0):
        return float(arr[0, 0])
    raise UsageError(f"--sensitivity {key!r}: {table}.{name} = {arr.tolist()} is not a number "
                     "(a vector entry is name[i])")


def _get(s: Scenario, table: str, name: str, key: str):
    if table in ("params", "plant"):
        values = getattr(s, table)
        if name not in values:
            raise UsageError(f"--sensitivity {key!r}: the scenario has no {table}.{name}")
        return values[name]
    if table in ("gains", "reference"):
        obj = getattr(s, table)
        if not hasattr(obj, name):
            raise UsageError(f"--sensitivity {key!r}: the scenario has no {table}.{name}")
        return getattr(obj, name)
    attr = _ATTRIBUTES.get((table, name))
    if attr is None:
        raise UsageError(f"--sensitivity {key!r}: not a numeric parameter of [{table}]")
    return getattr(s, attr)


def with_key(scenario: Scenario, key: str, value: float) -> Scenario:
    """A copy of the scenario with the key set to ``value`` (see :func:`key_value`)."""
    table, name, index = _parse(key)
    s = copy.deepcopy(scenario)
    old = np.asarray(_get(s, table, name, key), dtype=float)
    if index is not None:
        new = old.copy()
        new[index] = value
    elif old.ndim == 2:
        new = value * np.eye(old.shape[0])
    else:
        new = float(value)
    if table in ("params", "plant"):
        getattr(s, table)[name] = float(new)
    elif table in ("gains", "reference"):
        setattr(getattr(s, table), name, new)
    else:
        setattr(s, _ATTRIBUTES[(table, name)], float(new))
    return s


def _theta_x0(scenario: Scenario, case: str, engine: Engine) -> tuple[np.ndarray, np.ndarray]:
    d = build_diagram(scenario, case)
    params = dict(engine.compiled.params)
    for sub in d.system.syslist:
        params.update(sub.params)
    return engine.layout.flat(params), np.asarray(d.x0, dtype=float)


def sensitivities(scenario: Scenario, case: str, keys: list[str],
                  times: np.ndarray | None = None) -> SensitivityResult:
    """The monitored signals and their derivatives with respect to ``keys`` at ``times``
    (default: the scenario's output grid), by CVODES forward sensitivities on the SX
    expressions of the diagram (CasADi's virtual machine), at CVODES tolerances of the
    scenario's (rtol, atol) times :data:`posforce.simulation.runner.AUTO_TOLERANCE_FACTOR`.

    Raises
    ------
    UsageError
        naming a key that is not a number of the scenario.
    """
    from .runner import AUTO_TOLERANCE_FACTOR

    base = [key_value(scenario, k) for k in keys]
    diagram = build_diagram(scenario, case)
    engine = Engine(diagram, use_compiler=False)
    theta0, x00 = engine.theta, np.asarray(diagram.x0, dtype=float)
    n_k = len(keys)
    J_theta = np.zeros((theta0.size, n_k))
    J_x0 = np.zeros((x00.size, n_k))
    for j, (key, v) in enumerate(zip(keys, base, strict=True)):
        h = 1e-4 * max(abs(v), 1e-3)
        tp, xp = _theta_x0(with_key(scenario, key, v + h), case, engine)
        tm, xm = _theta_x0(with_key(scenario, key, v - h), case, engine)
        J_theta[:, j] = (tp - tm) / (2 * h)
        J_x0[:, j] = (xp - xm) / (2 * h)
        # a key the case does not depend on (Gamma without adaptation) has zero derivatives
    if times is None:
        times = np.arange(0.0, scenario.horizon + 0.5 * scenario.output_dt, scenario.output_dt)
        times[-1] = min(times[-1], scenario.horizon)
    times = np.asarray(times, dtype=float)
    t, x, theta, f = engine._sym
    dae = {"t": t, "x": x, "p": theta, "ode": f}
    rtol = float(scenario.rtol) * AUTO_TOLERANCE_FACTOR
    atol = float(scenario.atol) * AUTO_TOLERANCE_FACTOR
    F = ca.integrator("sensitivity", "cvodes", dae, float(times[0]), list(times[1:]),
                      {"reltol": rtol, "abstol": atol, "max_num_steps": 10_000_000,
                       "linear_multistep_method": "bdf", "show_eval_warnings": False})
    s = ca.MX.sym("s", n_k)
    ds = s - ca.DM(base)
    th = ca.DM(theta0) + ca.mtimes(ca.DM(J_theta), ds)
    xs0 = ca.DM(x00) + ca.mtimes(ca.DM(J_x0), ds)
    X = ca.horzcat(xs0, F(x0=xs0, p=th)["xf"])
    n = times.size
    M = engine.sx["monitored"].map(n)(ca.DM(times).T, X, th)
    flat = ca.vec(M)  # column-major: signal index fastest
    G = ca.Function("sens", [s], [flat, ca.jacobian(flat, s)])
    value, jac = G(ca.DM(base))
    nm = engine.n_monitored
    value = np.asarray(value).reshape(n, nm)
    jac = np.asarray(jac).reshape(n, nm, n_k)
    out = SensitivityResult(list(keys), base, times)
    for name, sl in engine.monitor_slices.items():
        out.values[name] = value[:, sl]
        out.d[name] = jac[:, sl, :]
    return out


def table(result: SensitivityResult) -> str:
    """The final values' sensitivities as a plain-text table (what the CLI prints)."""
    lines = [f"sensitivities at t = {result.t[-1]:g} s (CVODES forward sensitivities)",
             f"  {'signal':<12}" + "".join(f"{'d/d ' + k:>22}" for k in result.keys)]
    for name, d in result.d.items():
        for i in range(d.shape[1]):
            label = f"{name}[{i}]" if d.shape[1] > 1 else name
            lines.append(f"  {label:<12}" + "".join(f"{v:>22.6e}" for v in d[-1, i, :]))
    return "\n".join(lines)


__all__ = ["SensitivityResult", "key_value", "sensitivities", "table", "with_key"]

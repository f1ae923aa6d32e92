"""The recording's schema: timeline, entity paths, series names and colours, static metadata.

Every entity a recording holds (written by :mod:`posforce.recording.writer`,
read back by :mod:`posforce.recording.reader`).

Entity paths
------------
Time series (one ``Scalars`` per entity, one row per sample):

====================================  ==========================================
``/errors/e1``, ``/errors/e2``,       position errors e = zeta - zeta_d
``/errors/e3``
``/force/lambda``                     contact force lambda_h [N]
``/force/lambda_d``                   desired force lambda_d [N]
``/force/error``                      force error e_lambda = lambda_h - lambda_d [N]
``/constraint/phi``                   holonomic constraint phi [m]
``/adaptation/<name>_hat``            estimate of each unknown (e.g. ``/adaptation/b_hat``);
                                      adaptive case only (``a0_hat``, ``a1_hat``... if a_hat
                                      and the unknowns differ in length)
``/control/tau_l``, ``/control/tau_r``,  torques u [N m]
``/control/tau_1``, ``/control/tau_2``
``/control/u_f``                      force-control signal u_f [N]
``/lyapunov/V``                       Lyapunov function V [J]
``/signals/q``, ``/signals/dw``,      the remaining signals of the data contract, whole
``/signals/zeta``, ``/signals/zeta_d``,  vectors (several scalars per row); not plotted,
``/signals/u_p``                      kept so the recording round-trips every signal
``/signals/u_cmd``, ``/signals/t_sat``   with actuator limits only (``[actuators]``): the
                                      commanded torque u_cmd [N m] (``/control/tau_*``
                                      are the applied torque u) and the time each
                                      actuator saturated so far [s]
====================================  ==========================================

3D scene (world frame, z up, ``ViewCoordinates.RIGHT_HAND_Z_UP``; decimated to at
most ``rate_3d`` samples per second, default 30 Hz, plus the last sample of each
segment):

====================================  ==========================================
``/world``                            view coordinates (static)
``/world/platform``                   LineStrips3D: platform outline and heading arrow
``/world/wheels``                     LineStrips3D: both wheels (circles of radius r centred
                                      at p_wheel_left/right, in the heading plane), the axle,
                                      and a spoke per wheel turning with phi_l/phi_r
``/world/link1``                      LineStrips3D: p_base -> p_hinge
``/world/link2``                      LineStrips3D: p_hinge -> p_tip
``/world/tip``                        Points3D: p_tip
``/world/force``                      Arrows3D at p_tip, vector (0, 0, lambda_h * force_scale)
``/world/desired_path``               LineStrips3D (static): desired xi_1 path at z = 0
``/world/guidance_path``              LineStrips3D: one short strip per 3D sample, from the
                                      previous guidance point zeta[:2] to the current one
                                      (z = 0); the blueprint shows it from t = 0 up to the
                                      time cursor, i.e. the path travelled so far
====================================  ==========================================

Static documents (``TextDocument``, static):

====================================  ==========================================
``/meta/parameters``                  markdown: case, parameters, gains, unknowns, versions
``/meta/scenario``                    the scenario text
``/meta/static``                      JSON of the static metadata (all but desired_path)
``/meta/extra``                       JSON of the end-of-run data given to ``finish``
                                      (integration_wall_s, rhs_evaluations, status, ...);
                                      absent when the process ended before ``finish``
====================================  ==========================================

The file also carries a blueprint: the 3D view (tabs with the parameter and scenario
documents) beside a column of time-series views for /errors, /force, /constraint,
/adaptation, /control and /lyapunov.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping

import numpy as np

APPLICATION_ID = "posforce"
TIMELINE = "sim_time"
FORMAT_VERSION = 1

#: scalar entities: entity path -> (signal, column)
SCALAR_ENTITIES: dict[str, tuple[str, int]] = {
    "/errors/e1": ("e", 0),
    "/errors/e2": ("e", 1),
    "/errors/e3": ("e", 2),
    "/force/lambda": ("lambda_h", 0),
    "/force/lambda_d": ("lambda_d", 0),
    "/force/error": ("e_lambda", 0),
    "/constraint/phi": ("phi", 0),
    "/control/tau_l": ("u", 0),
    "/control/tau_r": ("u", 1),
    "/control/tau_1": ("u", 2),
    "/control/tau_2": ("u", 3),
    "/control/u_f": ("u_f", 0),
    "/lyapunov/V": ("V", 0),
}

#: whole-vector entities: entity path -> signal (several scalars per row)
VECTOR_ENTITIES: dict[str, str] = {
    "/signals/q": "q",
    "/signals/dw": "dw",
    "/signals/zeta": "zeta",
    "/signals/zeta_d": "zeta_d",
    "/signals/u_p": "u_p",
}

#: whole-vector entities a run has only with actuator limits (``[actuators]``): entity
#: path -> signal
OPTIONAL_VECTOR_ENTITIES: dict[str, str] = {
    "/signals/u_cmd": "u_cmd",
    "/signals/t_sat": "t_sat",
}

#: the 3D entities
WORLD_ENTITIES: list[str] = [
    "/world/platform",
    "/world/wheels",
    "/world/link1",
    "/world/link2",
    "/world/tip",
    "/world/force",
    "/world/desired_path",
    "/world/guidance_path",
]

META_ENTITIES: list[str] = ["/meta/parameters", "/meta/scenario", "/meta/static", "/meta/extra"]

#: drawing points needed for the 3D scene
DRAWING_POINTS = ("p_centre", "p_base", "p_hinge", "p_tip", "p_wheel_left", "p_wheel_right")

_SERIES_NAMES = {
    "/errors/e1": "e1",
    "/errors/e2": "e2",
    "/errors/e3": "e3",
    "/force/lambda": "lambda_h",
    "/force/lambda_d": "lambda_d",
    "/force/error": "e_lambda",
    "/constraint/phi": "phi",
    "/control/tau_l": "tau_l",
    "/control/tau_r": "tau_r",
    "/control/tau_1": "tau_1",
    "/control/tau_2": "tau_2",
    "/control/u_f": "u_f",
    "/lyapunov/V": "V",
}

_PALETTE = [
    [66, 135, 245],  # blue
    [245, 150, 40],  # orange
    [80, 200, 100],  # green
    [230, 60, 60],  # red
    [180, 110, 230],  # purple
    [170, 170, 170],  # grey
]
_SERIES_COLOURS = {
    "/errors/e1": _PALETTE[0],
    "/errors/e2": _PALETTE[1],
    "/errors/e3": _PALETTE[2],
    "/force/lambda": _PALETTE[3],
    "/force/lambda_d": _PALETTE[5],
    "/force/error": _PALETTE[4],
    "/constraint/phi": _PALETTE[4],
    "/control/tau_l": _PALETTE[0],
    "/control/tau_r": _PALETTE[1],
    "/control/tau_1": _PALETTE[2],
    "/control/tau_2": _PALETTE[3],
    "/control/u_f": _PALETTE[4],
    "/lyapunov/V": _PALETTE[2],
}

_VECTOR_NAMES = {
    "q": ["x", "y", "theta", "phi_l", "phi_r", "q1", "q2"],
    "dw": ["dw1", "dw2", "dw3", "dw4"],
    "zeta": ["xi1_x", "xi1_y", "q1"],
    "zeta_d": ["xi1_x_d", "xi1_y_d", "q1_d"],
    "u_p": ["u_p1", "u_p2", "u_p3", "u_p4"],
    "u_cmd": ["tau_l_cmd", "tau_r_cmd", "tau_1_cmd", "tau_2_cmd"],
    "t_sat": ["t_sat_l", "t_sat_r", "t_sat_1", "t_sat_2"],
}

_COLOURS = {
    "platform": [110, 150, 200],
    "wheels": [200, 200, 200],
    "link1": [240, 140, 40],
    "link2": [240, 180, 60],
    "tip": [230, 60, 60],
    "force": [60, 210, 90],
    "desired_path": [90, 140, 255],
    "guidance_path": [255, 220, 60],
}


_RECORDED = {
    *(name for name, _ in SCALAR_ENTITIES.values()),
    *VECTOR_ENTITIES.values(),
    *OPTIONAL_VECTOR_ENTITIES.values(),
    *DRAWING_POINTS,
    "a_hat",
}



def checked_segment(t, signals: Mapping, t_last: float) -> tuple[np.ndarray, dict]:
    """One segment as a recorder keeps it: ``t`` (N,) float seconds, the recorded signals
    (:data:`_RECORDED`) as (N, dim) float arrays.

    Raises
    ------
    ValueError
        if the times are not finite, go backwards (within the segment or before
        ``t_last``, the previous segment's end), or a signal has not N rows.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    n = t.size
    if n == 0:
        return t, {}
    if not np.all(np.isfinite(t)):
        raise ValueError("segment times are not finite")
    if np.any(np.diff(t) < 0) or t[0] < t_last:
        raise ValueError("segment times go backwards")
    sig = {}
    for name, value in signals.items():
        if value is None or name not in _RECORDED:
            continue
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 1:
            arr = arr.reshape(-1, 1)
        if arr.ndim != 2 or arr.shape[0] != n:
            raise ValueError(f"signal {name!r} has shape {arr.shape}, expected ({n}, dim)")
        sig[name] = arr
    return t, sig


def adaptation_entities(unknowns) -> list[str]:
    """``/adaptation/<name>_hat`` for each unknown."""
    return [f"/adaptation/{name}_hat" for name in (unknowns or [])]


def optional_entities(static: Mapping) -> list[str]:
    """The optional entities a recording of this static metadata holds (the actuators'
    with ``[actuators] torque_limit``, ``/events`` with ``[constraint] unilateral``)."""
    scenario = static.get("scenario") or {}
    out = []
    if (scenario.get("actuators") or {}).get("torque_limit") is not None:
        out += list(OPTIONAL_VECTOR_ENTITIES)
    if (scenario.get("constraint") or {}).get("unilateral"):  # its events' text log
        out.append("/events")
    return out


def entity_paths(unknowns=()) -> list[str]:
    """Every entity a complete recording holds, sorted (``/meta/extra`` included)."""
    paths = [*SCALAR_ENTITIES, *VECTOR_ENTITIES, *WORLD_ENTITIES, *META_ENTITIES, "/world"]
    return sorted(paths + adaptation_entities(unknowns))



def jsonable(value):
    """A value made JSON-serializable (arrays to lists, non-finite floats to strings)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return str(value)




def package_versions() -> dict[str, str]:
    """Versions of the packages a recording depends on (recorded as static data)."""
    from importlib import metadata

    out = {}
    for pkg in ("posforce", "control", "sympy", "numpy", "scipy", "rerun-sdk", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    out["python"] = sys.version.split()[0]
    return out


def static_metadata(scenario, case: str) -> dict:
    """The static data of a recording of one case of a scenario (see :func:`open_recording`)."""
    from ..simulation.runner import desired_path
    from ..simulation.scenario import scenario_to_dict

    d = scenario_to_dict(scenario)
    return {
        "case": case,
        "params": d.get("params", {}),
        # the true plant's parameters where they differ from the controllers' [params]
        "plant": d.get("plant", {}),
        "gains": d.get("gains", {}),
        "unknowns": list(scenario.unknowns) if case == "adaptive" else [],
        "scenario_text": scenario.source_text,
        "scenario": d,
        "versions": package_versions(),
        # the drawn geometry is the true plant's
        "r": float(scenario.plant.get("r", scenario.params["r"])),
        "l": float(scenario.plant.get("l", scenario.params["l"])),
        "desired_path": desired_path(scenario),
    }



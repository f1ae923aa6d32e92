"""The closed loop as a ``control.interconnect`` diagram, wired by signal names.

    reference --zeta_d..--> position --u_p--> allocation --u--> plant --q, dw--> ...
        \\--w_d, lambda_d--> force ------u_f--/        \\--> contact --lambda_h--> (sensor)
    adaptation --a_hat--> position, force;  position --Ys--> adaptation

The nonadaptive and adaptive loops are made of the same blocks; the adaptive
loop adds the adaptation law and feeds a_hat to both controllers.  With the
scenario's ``[actuators] torque_limit`` an actuator block stands between the
allocation and the plant (allocation --u_cmd--> actuators --u--> plant, contact);
without it the diagram has no such block and the allocation's output is ``u``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field, fields

import control as ct
import numpy as np

from ..blocks.actuator import actuators
from ..blocks.adaptation import adaptation_law
from ..blocks.allocation import allocation
from ..blocks.force import force_controller
from ..blocks.noise import NoiseStream
from ..blocks.plant import contact_force, plant
from ..blocks.ports import as_matrix, vec
from ..blocks.position import position_controller
from ..blocks.reference import reference
from ..blocks.sensor import force_sensor
from ..derivation import ModelInputs, NumericModel, numeric_model
from .sampled import initial_registers, sampled_blocks
from .scenario import DEFAULT_TIME_CONSTANT, Scenario

CASES = ("nonadaptive", "adaptive")


@dataclass
class Diagram:
    """An assembled closed loop, ready to simulate.

    Attributes
    ----------
    system : the ``control.InterconnectedSystem``.
    x0 : initial state of the interconnected system.
    model : the true (plant) numeric model: ``[params]`` updated by the scenario's
        ``[plant]``.
    controller_model : the model the controllers use (``[params]``; the same as
        ``model`` without a ``[plant]`` table; in the adaptive case its unknown
        parameters are replaced by a_hat inside the blocks).
    a_true : the plant's values of the unknown parameters.
    """

    system: ct.InterconnectedSystem
    x0: np.ndarray
    model: NumericModel
    case: str
    scenario: Scenario
    a_true: np.ndarray
    outlist: list[str] = field(default_factory=list)
    controller_model: NumericModel | None = None
    #: parameter values over the blocks' own (python-control's names): a sweep point's
    #: diagram made from another point's (:func:`sweep_diagram`); empty otherwise
    params: dict = field(default_factory=dict)
    #: the diagram whose blocks this one shares (:func:`sweep_diagram`), or None
    template: Diagram | None = field(default=None, repr=False)


def model_for(scenario: Scenario) -> NumericModel:
    """The numeric model a scenario describes."""
    inputs = ModelInputs(constraint=tuple(scenario.constraint),
                         constrained=tuple(scenario.constrained),
                         unknowns=tuple(scenario.unknowns))
    return numeric_model(scenario.params, inputs)


def plant_model_for(scenario: Scenario, controller_model: NumericModel | None = None
                    ) -> NumericModel:
    """The true plant's numeric model: ``[params]`` updated by ``[plant]``."""
    model = controller_model or model_for(scenario)
    return model.with_params(**scenario.plant) if scenario.plant else model


def build_diagram(scenario: Scenario, case: str = "nonadaptive",
                  force_loop: str | None = None) -> Diagram:
    """Assemble the closed loop of the scenario for one case."""
    if case not in CASES:
        raise ValueError(f"case must be one of {CASES}, not {case!r}")
    adaptive = case == "adaptive"
    loop = force_loop or scenario.force_loop
    model = model_for(scenario)
    true_model = plant_model_for(scenario, model)
    k = len(model.inputs.constraint)
    a_true = true_model.theta_vector()
    na = len(a_true)
    gm = gain_matrices(scenario, k, na)
    bias = np.asarray(scenario.sensor_bias, dtype=float)
    if loop != "sensor" and np.any(bias != 0):
        raise ValueError(f"[sensor] bias = {bias.tolist()} needs the sensor force loop, "
                         f"not {loop!r}")
    limited = scenario.torque_limit is not None
    # the sensor's noise register (posforce.blocks.noise) only with noise: a noiseless run
    # has the states it had
    noisy = _noisy(scenario, loop)
    blocks = [
        plant(true_model, alpha=scenario.alpha, beta=scenario.beta,
              unilateral=getattr(scenario, "unilateral", False)),
        reference(model, scenario.reference, scenario.gains.lambda_d),
        position_controller(model, gm["Kp"], gm["Kd"], gm["Lambda"], adaptive=adaptive),
        force_controller(model, gm["Kf"], gm["K0"], gm["K1"], loop=loop, adaptive=adaptive),
        allocation(model, output="u_cmd" if limited else "u"),
        contact_force(k),
    ]
    if limited:
        blocks.append(actuators(scenario.torque_limit, scenario.rate_limit,
                                scenario.actuator_time_constant or DEFAULT_TIME_CONSTANT))
    if loop == "sensor":
        blocks.append(force_sensor(k, scenario.sensor_tau, bias=bias, noise=noisy))
    if adaptive:
        proj = None
        if scenario.projection is not None:
            lo, hi = scenario.projection
            proj = (lo * a_true, hi * a_true)
        blocks.append(adaptation_law(na, gm["Gamma"], proj,
                                     sample_period=scenario.sample_period))
    outlist = (vec("q", 7) + vec("dw", 4) + vec("e", 3) + vec("lambda_h", k) + vec("u", 4)
               + vec("u_f", k) + (vec("a_hat", na) if adaptive else [])
               + (vec("u_cmd", 4) + vec("t_sat", 4) if limited else []))
    # the outputs carry the signal names (system.output_labels: 'q[0]', ..., 'e[0]', ...),
    # so input_output_response(...).outputs can be indexed by name (output_index)
    if scenario.sample_period is not None:  # a sampled-data loop: the torque held
        blocks = sampled_blocks(blocks, scenario.delay,
                                getattr(scenario, "encoder_resolution", None))
    system = ct.interconnect(blocks, inplist=[], outlist=outlist, outputs=outlist,
                             name=f"posforce_{case}", check_unused=False)
    x0 = initial_state(system, scenario, true_model, loop)
    return Diagram(system=system, x0=x0, model=true_model, case=case, scenario=scenario,
                   a_true=a_true, outlist=outlist, controller_model=model)


def _noisy(scenario: Scenario, loop: str) -> bool:
    """Whether the diagram has the sensor's noise register (the sensor loop with noise)."""
    return loop == "sensor" and float(getattr(scenario, "sensor_noise_std", 0.0)) > 0


def gain_matrices(scenario: Scenario, k: int, na: int) -> dict[str, np.ndarray]:
    """The controllers' gains as the blocks take them (k constraints, na unknowns)."""
    g = scenario.gains
    return {"Kp": as_matrix(g.Kp, 3), "Kd": as_matrix(g.Kd, 3), "Lambda": as_matrix(g.Lambda, 3),
            "Kf": as_matrix(g.Kf, k), "K0": as_matrix(g.K0, 4), "K1": as_matrix(g.K1, 4),
            "Gamma": as_matrix(g.Gamma, na)}


def initial_state(system: ct.InterconnectedSystem, scenario: Scenario,
                  true_model: NumericModel, loop: str, params: dict | None = None
                  ) -> np.ndarray:
    """The interconnected system's initial state: the plant's, then the adaptation's,
    the sensor's, the hold's registers and the actuators' (``params``: values over the
    blocks' own, as in :attr:`Diagram.params`)."""
    k = len(true_model.inputs.constraint)
    a_true = true_model.theta_vector()
    na = len(a_true)
    if scenario.q0 is None:
        q0 = true_model.initial_state()
    elif scenario.on_constraint:
        q0 = true_model.solve_constrained(scenario.q0)
    else:
        q0 = np.asarray(scenario.q0, dtype=float)
    dw0 = true_model.w_dot(q0, scenario.dq0)
    x0 = np.zeros(system.nstates)
    for sys, off in zip(system.syslist, system.state_offset, strict=True):
        if sys.name == "plant":
            x0[off:off + 11] = np.concatenate((q0, dw0))
            if sys.nstates > 11:  # a unilateral floor: the mode (posforce...unilateral)
                from .unilateral import initial_mode

                x0[off + 11] = initial_mode(true_model, q0)
        elif sys.name == "adaptation":
            x0[off:off + na] = scenario.a_hat0_ratio * a_true
        elif sys.name == "sensor":
            x0[off:off + k] = np.atleast_1d(scenario.gains.lambda_d)
            if _noisy(scenario, loop):  # n_0, the noise of the reading at t = 0
                x0[off + k:off + 2 * k] = NoiseStream(scenario.sensor_noise_std,
                                                      scenario.sensor_seed, k).draw(1)[0]
    if scenario.sample_period is not None:  # the hold's registers: the torque of t = 0
        x0 = initial_registers(system, x0)
    if scenario.torque_limit is not None and scenario.rate_limit is not None:
        # a rate-limited actuator starts at the clipped command of t = 0 (which does not
        # depend on the actuators' states)
        from .evaluate import CompiledDiagram

        c = CompiledDiagram(system, params or None)
        u_cmd = c.outputs(0.0, x0)[c.signal_index()["u_cmd"]]
        limit = np.asarray(scenario.torque_limit, dtype=float)
        for sys, off in zip(system.syslist, system.state_offset, strict=True):
            if sys.name == "actuators":
                x0[off:off + 4] = np.clip(u_cmd, -limit, limit)
    return x0


# ====================================================================== a sweep's points

#: the scenario fields that a sweep point's diagram takes from the point without building
#: the blocks again (:func:`sweep_diagram`): what only the blocks' parameter values and
#: the initial state depend on (not ``params``, the controllers' model: the reference's
#: law holds the model's initial configuration as constants); points whose other fields
#: differ are of different structures
VALUE_FIELDS = frozenset({"name", "plant", "gains", "reference", "alpha", "beta", "q0", "dq0",
                          "a_hat0_ratio", "horizon", "rtol", "atol", "method", "segments",
                          "output_dt", "engine", "source_text"})
#: the diagrams built by :func:`sweep_diagram` in this process, by structure and thread
#: (None: a structure whose diagrams are all built); the most recently used
#: :data:`TEMPLATES_KEPT`
_TEMPLATES: dict[tuple, Diagram | None] = {}
TEMPLATES_KEPT = 16


def _frozen(value):
    """A hashable form of a scenario field's value."""
    if isinstance(value, np.ndarray):
        return ("array", value.shape, tuple(value.ravel().tolist()))
    if isinstance(value, dict):
        return tuple(sorted((k, _frozen(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def diagram_structure(scenario: Scenario, case: str, force_loop: str | None = None
                      ) -> tuple | None:
    """What a point's diagram is built from besides :data:`VALUE_FIELDS` (hashable); None
    where :func:`sweep_diagram` builds every diagram (a sampled-data loop, whose hold
    registers start from the diagram's own evaluation, and a projection, whose bounds
    are constants of the adaptation's law)."""
    if scenario.sample_period is not None or scenario.projection is not None:
        return None
    return (case, force_loop or scenario.force_loop,
            tuple((f.name, _frozen(getattr(scenario, f.name))) for f in fields(scenario)
                  if f.name not in VALUE_FIELDS))


def parameter_values(scenario: Scenario, model: NumericModel, true_model: NumericModel
                     ) -> dict:
    """The blocks' parameters that depend on :data:`VALUE_FIELDS`, by python-control's
    names, as :func:`build_diagram`'s blocks hold them (:func:`sweep_diagram` checks them
    against the first diagram of each structure)."""
    k = len(model.inputs.constraint)
    gm = gain_matrices(scenario, k, len(true_model.theta_vector()))
    ref = scenario.reference
    return {"plant_alpha": float(scenario.alpha), "plant_beta": float(scenario.beta),
            "plant_p": np.asarray(true_model.p, dtype=float),
            "ref_offset": np.asarray(ref.offset, float),
            "ref_amplitude": np.asarray(ref.amplitude, float),
            "ref_frequency": np.asarray(ref.frequency, float),
            "ref_phase": np.asarray(ref.phase, float),
            "ref_lambda_d": np.atleast_1d(np.asarray(scenario.gains.lambda_d, float)),
            "pos_Kp": gm["Kp"], "pos_Kd": gm["Kd"], "pos_Lambda": gm["Lambda"],
            "force_Kf": gm["Kf"], "force_K0": gm["K0"], "force_K1": gm["K1"],
            "adapt_Gamma": gm["Gamma"]}


def merged_params(system: ct.InterconnectedSystem) -> dict:
    """The blocks' own parameters, merged as :class:`~posforce.simulation.evaluate.
    CompiledDiagram` merges them."""
    merged: dict = {}
    for sub in system.syslist:
        merged.update(sub.params)
    merged.update(system.params)
    return merged


def _values_of(scenario: Scenario, model: NumericModel, true_model: NumericModel,
               own: dict) -> dict:
    return {n: v for n, v in parameter_values(scenario, model, true_model).items() if n in own}


def sweep_diagram(scenario: Scenario, case: str = "nonadaptive",
                  force_loop: str | None = None) -> Diagram:
    """The diagram of a sweep point: what :func:`build_diagram` assembles, made from the
    diagram of an earlier point of the same structure (:func:`diagram_structure`) in this
    process and thread when there is one: its blocks shared, this point's parameter
    values (:attr:`Diagram.params`, :func:`parameter_values`) and initial state
    (:func:`initial_state`), nothing built again.

    The first diagram of a structure is built, and its blocks' own parameters are checked
    against :func:`parameter_values` of its scenario: a structure where they differ is
    built anew for every point."""
    structure = diagram_structure(scenario, case, force_loop)
    if structure is None:
        return build_diagram(scenario, case, force_loop=force_loop)
    key = (structure, threading.get_ident())
    if key not in _TEMPLATES:
        built = build_diagram(scenario, case, force_loop=force_loop)
        own = merged_params(built.system)
        values = _values_of(scenario, built.controller_model, built.model, own)
        same = all(np.array_equal(np.asarray(v), np.asarray(own[n])) for n, v in values.items())
        _TEMPLATES[key] = built if same else None
        while len(_TEMPLATES) > TEMPLATES_KEPT:
            _TEMPLATES.pop(next(iter(_TEMPLATES)))
        return built
    template = _TEMPLATES.pop(key)
    _TEMPLATES[key] = template  # the most recently used last
    if template is None:
        return build_diagram(scenario, case, force_loop=force_loop)
    model = model_for(scenario)
    true_model = plant_model_for(scenario, model)
    params = _values_of(scenario, model, true_model, merged_params(template.system))
    x0 = initial_state(template.system, scenario, true_model, force_loop or scenario.force_loop,
                       params)
    return Diagram(system=template.system, x0=x0, model=true_model, case=case,
                   scenario=scenario, a_true=true_model.theta_vector(),
                   outlist=template.outlist, controller_model=model, params=params,
                   template=template)

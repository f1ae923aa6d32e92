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

from dataclasses import dataclass, field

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
    g = scenario.gains
    bias = np.asarray(scenario.sensor_bias, dtype=float)
    if loop != "sensor" and np.any(bias != 0):
        raise ValueError(f"[sensor] bias = {bias.tolist()} needs the sensor force loop, "
                         f"not {loop!r}")
    limited = scenario.torque_limit is not None
    # the sensor's noise register (posforce.blocks.noise) only with noise: a noiseless run
    # has the states it had
    noisy = loop == "sensor" and float(getattr(scenario, "sensor_noise_std", 0.0)) > 0
    blocks = [
        plant(true_model, alpha=scenario.alpha, beta=scenario.beta,
              unilateral=getattr(scenario, "unilateral", False)),
        reference(model, scenario.reference, g.lambda_d),
        position_controller(model, as_matrix(g.Kp, 3), as_matrix(g.Kd, 3),
                            as_matrix(g.Lambda, 3), adaptive=adaptive),
        force_controller(model, as_matrix(g.Kf, k), as_matrix(g.K0, 4), as_matrix(g.K1, 4),
                         loop=loop, adaptive=adaptive),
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
        blocks.append(adaptation_law(na, as_matrix(g.Gamma, na), proj,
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
    # initial state: the plant's, then the adaptation's and sensor's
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
            x0[off:off + k] = np.atleast_1d(g.lambda_d)
            if noisy:  # n_0, the noise of the reading at t = 0
                x0[off + k:off + 2 * k] = NoiseStream(scenario.sensor_noise_std,
                                                      scenario.sensor_seed, k).draw(1)[0]
    if scenario.sample_period is not None:  # the hold's registers: the torque of t = 0
        x0 = initial_registers(system, x0)
    if limited and scenario.rate_limit is not None:
        # a rate-limited actuator starts at the clipped command of t = 0 (which does not
        # depend on the actuators' states)
        from .evaluate import CompiledDiagram

        c = CompiledDiagram(system)
        u_cmd = c.outputs(0.0, x0)[c.signal_index()["u_cmd"]]
        limit = np.asarray(scenario.torque_limit, dtype=float)
        for sys, off in zip(system.syslist, system.state_offset, strict=True):
            if sys.name == "actuators":
                x0[off:off + 4] = np.clip(u_cmd, -limit, limit)
    return Diagram(system=system, x0=x0, model=true_model, case=case, scenario=scenario,
                   a_true=a_true, outlist=outlist, controller_model=model)

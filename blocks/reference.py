"""The reference (block ``reference``): zeta_d (50), its derivatives, w_d and lambda_d.

zeta_d,i(t) = offset_i + amplitude_i sin(frequency_i t + phase_i).  The desired
w_d = phi(zeta_d) of (16) completes zeta_d with the constrained coordinates
q_2r,d that solve phi(q_r) = 0: :data:`NEWTON_STEPS` Newton steps, unrolled in the
expression, from the constraint's initial configuration (the branch of the model's
initial state), and w_d_dot = L zeta_d_dot, w_d_ddot = L zeta_d_ddot + L_dot
zeta_d_dot (17).  The constraint's residual at the solution is an output; the
runner fails the run with "reference: the desired zeta_d leaves the constraint's
reach" where it exceeds :data:`RESIDUAL_TOL`.

States  : none
Inputs  : none
Outputs : zeta_d[3], dzeta_d[3], ddzeta_d[3], w_d[4], dw_d[4], ddw_d[4], lambda_d[k],
          residual[k] (phi at the solved q_2r,d)
Params  : ref_offset, ref_amplitude, ref_frequency, ref_phase (3 each), ref_lambda_d (k),
          ref_model_p (the controllers' model parameters)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..derivation import NumericModel
from ..derivation.symbolic import casadi_model
from .ports import Law, ParamLayout, Ports, block

#: Newton steps of the constraint solve (quadratic convergence from the initial branch)
NEWTON_STEPS = 10
#: the largest |phi| at the solved reference configuration a run accepts
RESIDUAL_TOL = 1e-9
#: the failure a run reports where the residual exceeds RESIDUAL_TOL
OUT_OF_REACH = "reference: the desired zeta_d leaves the constraint's reach"

#: the prefix of the block's parameter names (python-control passes every block the
#: union of all blocks' parameters)
PREFIX = "ref_"


def reference_outputs(k: int) -> Ports:
    """The reference's output ports (see the module docstring)."""
    return Ports(("zeta_d", 3), ("dzeta_d", 3), ("ddzeta_d", 3), ("w_d", 4), ("dw_d", 4),
                 ("ddw_d", 4), ("lambda_d", k), ("residual", k))


def desired_zeta(t, offset, amplitude, frequency, phase):
    """The reference (50): zeta_d and its first two derivatives."""
    arg = frequency * t + phase
    return (offset + amplitude * ca.sin(arg), amplitude * frequency * ca.cos(arg),
            -amplitude * frequency * frequency * ca.sin(arg))


def reference_law(model: NumericModel) -> Law:
    """The reference's output Function for the model's structure."""
    cm = casadi_model(model)
    k = len(model.inputs.constraint)
    free, cons, cons_q = model.free_w, model.constrained_w, model.constrained_q
    # zeta components that are manipulator coordinates (w index i >= 2 is q index i + 3)
    zeta_r = [j for j, i in enumerate(free) if i >= 2]
    q_r_free = [i + 3 for i in free if i >= 2]
    q_start = model.initial_state()  # q_2r on the constraint: the branch Newton starts on
    layout = ParamLayout(("ref_offset", (3,)), ("ref_amplitude", (3,)),
                         ("ref_frequency", (3,)), ("ref_phase", (3,)), ("ref_lambda_d", (k,)),
                         (PREFIX + "model_p", (model.p.size,)))

    def out(t, x, u, P):
        p = P[PREFIX + "model_p"]
        z, dz, ddz = desired_zeta(t, P["ref_offset"], P["ref_amplitude"],
                                  P["ref_frequency"], P["ref_phase"])
        q = [ca.SX(v) for v in q_start]
        for j, i in zip(zeta_r, q_r_free, strict=True):
            q[i] = z[j]
        zero = ca.SX.zeros(4)
        for _ in range(NEWTON_STEPS):
            phi, dphi, _, _ = cm.call("tangent", ca.vertcat(*q), zero, p)
            step = ca.solve(dphi, phi)
            for n, i in enumerate(cons_q):
                q[i] = q[i] - step[n]
        qv = ca.vertcat(*q)
        phi, _, L, _ = cm.call("tangent", qv, zero, p)
        w = [None] * 4
        for n, i in enumerate(free):
            w[i] = z[n]
        for i, j in zip(cons, cons_q, strict=True):
            w[i] = q[j]
        dw = ca.mtimes(L, dz)
        _, _, _, Ldot = cm.call("tangent", qv, dw, p)
        ddw = ca.mtimes(L, ddz) + ca.mtimes(Ldot, dz)
        return ca.vertcat(z, dz, ddz, ca.vertcat(*w), dw, ddw, P["ref_lambda_d"], phi)

    return Law.build("reference", 0, 0, layout, out)


def reference(model: NumericModel, scenario_reference, lambda_d, name: str = "reference"):
    """The reference block (see the module docstring)."""
    ref = scenario_reference
    k = len(model.inputs.constraint)
    sys = block(
        reference_law(model), name=name, inputs=[],
        outputs=reference_outputs(k).labels,
        params={
            "ref_offset": np.asarray(ref.offset, float),
            "ref_amplitude": np.asarray(ref.amplitude, float),
            "ref_frequency": np.asarray(ref.frequency, float),
            "ref_phase": np.asarray(ref.phase, float),
            "ref_lambda_d": np.atleast_1d(np.asarray(lambda_d, float)),
            PREFIX + "model_p": np.asarray(model.p, dtype=float),
        },
        feedthrough=False,
    )
    return sys

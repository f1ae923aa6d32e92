"""The reference (block ``reference``): zeta_d (50), its derivatives, w_d and lambda_d.

zeta_d,i(t) = offset_i + amplitude_i sin(frequency_i t + phase_i).  The desired
w_d = phi(zeta_d) of (16) completes zeta_d with the constrained coordinates
q_2r,d that solve phi(q_r) = 0 (Newton, warm-started), and
w_d_dot = L zeta_d_dot, w_d_ddot = L zeta_d_ddot + L_dot zeta_d_dot (17).

States  : none
Inputs  : none
Outputs : zeta_d[3], dzeta_d[3], ddzeta_d[3], w_d[4], dw_d[4], ddw_d[4], lambda_d[k]
Params  : ref_offset, ref_amplitude, ref_frequency, ref_phase (3 each), ref_lambda_d (k)
"""

from __future__ import annotations

import numpy as np

from ..derivation import NumericModel
from ..errors import IntegrationError
from .ports import Ports, block, index, solve


def reference_outputs(k: int) -> Ports:
    """The reference's output ports (see the module docstring)."""
    return Ports(("zeta_d", 3), ("dzeta_d", 3), ("ddzeta_d", 3), ("w_d", 4), ("dw_d", 4),
                 ("ddw_d", 4), ("lambda_d", k))


class ReferenceCore:
    """Evaluates the reference; warm-starts the constraint solve from the last call."""

    def __init__(self, model: NumericModel):
        self.model = model
        self.tangent = model.fn.tangent
        self.p = model.p
        self.free = index(model.free_w)
        self.cons = index(model.constrained_w)
        self.cons_q = index(model.constrained_q)
        self.q = model.initial_state()  # q_2r on the constraint
        # zeta components that are manipulator coordinates (w index i >= 2 is q index i + 3)
        self.zeta_r = index([j for j, i in enumerate(model.free_w) if i >= 2])
        self.q_r_free = index([i + 3 for i in model.free_w if i >= 2])
        self.zero4 = np.zeros(4)
        #: the output ports :meth:`evaluate` fills
        self.ports = reference_outputs(len(model.inputs.constraint))

    def evaluate(self, t, offset, amplitude, frequency, phase, lambda_d):
        arg = frequency * t + phase
        s, c = np.sin(arg), np.cos(arg)
        z = offset + amplitude * s
        dz = amplitude * frequency * c
        ddz = -amplitude * frequency * frequency * s
        q = self.q
        q[self.q_r_free] = z[self.zeta_r]
        for _ in range(20):
            phi, dphi, L, _ = self.tangent(q, self.zero4, self.p)
            if np.abs(phi).max() < 1e-13:
                break
            q[self.cons_q] -= solve(dphi, phi)
        else:
            raise IntegrationError("reference: the desired zeta_d leaves the constraint's reach")
        w = np.empty(4)
        w[self.free] = z
        w[self.cons] = q[self.cons_q]
        dw = L @ dz
        Ldot = self.tangent(q, dw, self.p)[3]
        ddw = L @ ddz + Ldot @ dz
        out, P = np.empty(self.ports.size), self.ports
        out[P["zeta_d"]], out[P["dzeta_d"]], out[P["ddzeta_d"]] = z, dz, ddz
        out[P["w_d"]], out[P["dw_d"]], out[P["ddw_d"]], out[P["lambda_d"]] = w, dw, ddw, lambda_d
        return out


def reference(model: NumericModel, scenario_reference, lambda_d, name: str = "reference"):
    """The reference block (see the module docstring)."""
    core = ReferenceCore(model)
    ref = scenario_reference

    def outfcn(t, x, u, params):
        return core.evaluate(t, params["ref_offset"], params["ref_amplitude"],
                             params["ref_frequency"], params["ref_phase"],
                             params["ref_lambda_d"])

    sys = block(
        None, outfcn, name=name, inputs=[],
        outputs=core.ports.labels,
        params={
            "ref_offset": np.asarray(ref.offset, float),
            "ref_amplitude": np.asarray(ref.amplitude, float),
            "ref_frequency": np.asarray(ref.frequency, float),
            "ref_phase": np.asarray(ref.phase, float),
            "ref_lambda_d": np.atleast_1d(np.asarray(lambda_d, float)),
        },
        feedthrough=False,
    )
    sys.core = core
    return sys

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
from .kernels import fn, kernels, model_kernel
from .linalg import matvec, solve
from .ports import Ports, block, f64

EMPTY = np.zeros(0)


def reference_outputs(k: int) -> Ports:
    """The reference's output ports (see the module docstring)."""
    return Ports(("zeta_d", 3), ("dzeta_d", 3), ("ddzeta_d", 3), ("w_d", 4), ("dw_d", 4),
                 ("ddw_d", 4), ("lambda_d", k))


def reference_work(k: int) -> tuple:
    """The work arrays of :func:`reference_out` for k constraints: zero w_dot, phi,
    d phi / d q_2r, L, L_dot, the Newton step, its elimination matrix."""
    return (np.zeros(4), np.zeros(k), np.zeros((k, k)), np.zeros((4, 4 - k)),
            np.zeros((4, 4 - k)), np.zeros(k), np.zeros((k, k)))


@model_kernel
def reference_out(t, x, u, P, out):
    """The reference block's kernel: (50), w_d on the constraint (Newton, warm-started from
    the work array ``q``), w_d_dot = L zeta_d_dot, w_d_ddot = L zeta_d_ddot + L_dot zeta_d_dot."""
    (ports, p, offset, amplitude, frequency, phase, lambda_d, q, free, cons, cons_q,
     zeta_r, q_r_free, work) = P
    zero4, phi, dphi, L, Ldot, step, U = work
    o_z, o_dz, o_ddz, o_w, o_dw, o_ddw, o_lam = ports
    z = out[o_z[0]:o_z[1]]
    dz = out[o_dz[0]:o_dz[1]]
    ddz = out[o_ddz[0]:o_ddz[1]]
    for i in range(offset.shape[0]):
        arg = frequency[i] * t + phase[i]
        sn = np.sin(arg)
        z[i] = offset[i] + amplitude[i] * sn
        dz[i] = amplitude[i] * frequency[i] * np.cos(arg)
        ddz[i] = -amplitude[i] * frequency[i] * frequency[i] * sn
    for i in range(q_r_free.shape[0]):
        q[q_r_free[i]] = z[zeta_r[i]]
    for i in range(4):
        zero4[i] = 0.0
    converged = False
    for _ in range(20):
        fn.tangent_into(q, zero4, p, phi, dphi, L, Ldot)
        big = 0.0
        for i in range(phi.shape[0]):
            big = max(big, abs(phi[i]))
        if big < 1e-13:
            converged = True
            break
        solve(dphi, phi, step, U)
        for i in range(cons_q.shape[0]):
            q[cons_q[i]] -= step[i]
    if not converged:
        raise IntegrationError("reference: the desired zeta_d leaves the constraint's reach")
    w = out[o_w[0]:o_w[1]]
    dw = out[o_dw[0]:o_dw[1]]
    ddw = out[o_ddw[0]:o_ddw[1]]
    for i in range(free.shape[0]):
        w[free[i]] = z[i]
    for i in range(cons.shape[0]):
        w[cons[i]] = q[cons_q[i]]
    matvec(L, dz, dw)
    fn.tangent_into(q, dw, p, phi, dphi, L, Ldot)  # at the same q: L, phi unchanged
    for i in range(4):
        acc = 0.0
        for j in range(dz.shape[0]):
            acc += L[i, j] * ddz[j] + Ldot[i, j] * dz[j]
        ddw[i] = acc
    for i in range(lambda_d.shape[0]):
        out[o_lam[0] + i] = lambda_d[i]


def _ints(idx) -> np.ndarray:
    return np.asarray(idx, dtype=np.int64)


class ReferenceCore:
    """Evaluates the reference; warm-starts the constraint solve from the last call."""

    def __init__(self, model: NumericModel):
        self.model = model
        self.kern = kernels(model)
        self.p = f64(model.p)
        self.free = _ints(model.free_w)
        self.cons = _ints(model.constrained_w)
        self.cons_q = _ints(model.constrained_q)
        self.q = f64(model.initial_state())  # q_2r on the constraint
        self.work = reference_work(len(model.inputs.constraint))
        # zeta components that are manipulator coordinates (w index i >= 2 is q index i + 3)
        self.zeta_r = _ints([j for j, i in enumerate(model.free_w) if i >= 2])
        self.q_r_free = _ints([i + 3 for i in model.free_w if i >= 2])
        #: the output ports :meth:`evaluate` fills
        self.ports = reference_outputs(len(model.inputs.constraint))

    def pack(self, offset, amplitude, frequency, phase, lambda_d) -> tuple:
        """The kernel's parameters (the work array ``q`` is the warm start)."""
        return (self.ports.bounds(), self.p, f64(offset), f64(amplitude), f64(frequency),
                f64(phase), f64(np.atleast_1d(lambda_d)), self.q, self.free, self.cons,
                self.cons_q, self.zeta_r, self.q_r_free, self.work)

    def evaluate(self, t, offset, amplitude, frequency, phase, lambda_d):
        out = np.empty(self.ports.size)
        self.kern.reference_out(float(t), EMPTY, EMPTY,
                                self.pack(offset, amplitude, frequency, phase, lambda_d), out)
        return out


def reference(model: NumericModel, scenario_reference, lambda_d, name: str = "reference"):
    """The reference block (see the module docstring)."""
    core = ReferenceCore(model)
    ref = scenario_reference

    def pack(params):
        return core.pack(params["ref_offset"], params["ref_amplitude"],
                         params["ref_frequency"], params["ref_phase"], params["ref_lambda_d"])

    def outfcn(t, x, u, params):
        return core.evaluate(t, params["ref_offset"], params["ref_amplitude"],
                             params["ref_frequency"], params["ref_phase"], params["ref_lambda_d"])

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
        kernel=(core.kern.reference_out, None, pack),
    )
    sys.core = core
    return sys

"""The allocation (block ``allocation``): torques from the two control parts, (24).

    B1 u = B1 u_p - J_w^T u_f   =>   u = u_p - B1^-1 J_w^T u_f

States  : none
Inputs  : u_p[4], u_f[k], q[7]
Outputs : u[4] = (tau_l, tau_r, tau_1, tau_2)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..derivation import NumericModel
from .kernels import fn, kernels, model_kernel
from .linalg import matvec
from .ports import Ports, block, f64, vec

EMPTY = np.zeros(0)


@njit(cache=True)
def allocate(u_p: np.ndarray, u_f: np.ndarray, B1inv_JwT: np.ndarray) -> np.ndarray:
    """The allocation (24): u = u_p - B1^-1 J_w^T u_f."""
    return u_p - matvec(B1inv_JwT, u_f)


@model_kernel
def allocation_out(t, x, u, P):
    """The allocation block's kernel: (24) with B1^-1 J_w^T of the controllers' model."""
    ports, p = P
    i_up, i_uf, i_q = ports
    B1inv_JwT = fn.allocation(np.ascontiguousarray(u[i_q[0]:i_q[1]]), p)[0]
    return allocate(np.ascontiguousarray(u[i_up[0]:i_up[1]]),
                    np.ascontiguousarray(u[i_uf[0]:i_uf[1]]), B1inv_JwT)


def allocation(model: NumericModel, name: str = "allocation"):
    """The allocation block (see the module docstring)."""
    kern = kernels(model)
    k = len(model.inputs.constraint)
    inp = Ports(("u_p", 4), ("u_f", k), ("q", 7))
    P = (inp.bounds(), f64(model.p))

    def outfcn(t, x, u, params):
        return kern.allocation_out(float(t), EMPTY, f64(u), P)

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=vec("u", 4),
                 feedthrough=True, kernel=(kern.allocation_out, None, lambda params: P))

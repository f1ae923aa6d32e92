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
from .ports import Ports, block, f64, vec

EMPTY = np.zeros(0)


@njit(cache=True, _nrt=False)
def allocate(u_p: np.ndarray, u_f: np.ndarray, B1inv_JwT: np.ndarray,
             out: np.ndarray) -> None:
    """The allocation (24): u = u_p - B1^-1 J_w^T u_f."""
    n, k = B1inv_JwT.shape
    for i in range(n):
        acc = u_p[i]
        for j in range(k):
            acc -= B1inv_JwT[i, j] * u_f[j]
        out[i] = acc


@model_kernel
def allocation_out(t, x, u, P, y):
    """The allocation block's kernel: (24) with B1^-1 J_w^T of the controllers' model."""
    ports, p, B1inv_JwT = P
    i_up, i_uf, i_q = ports
    fn.allocation_into(u[i_q[0]:i_q[1]], p, B1inv_JwT)
    allocate(u[i_up[0]:i_up[1]], u[i_uf[0]:i_uf[1]], B1inv_JwT, y)


def allocation(model: NumericModel, name: str = "allocation"):
    """The allocation block (see the module docstring)."""
    kern = kernels(model)
    k = len(model.inputs.constraint)
    inp = Ports(("u_p", 4), ("u_f", k), ("q", 7))
    P = (inp.bounds(), f64(model.p), np.zeros((4, k)))  # the work matrix B1^-1 J_w^T

    def outfcn(t, x, u, params):
        y = np.empty(4)
        kern.allocation_out(float(t), EMPTY, f64(u), P, y)
        return y

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=vec("u", 4),
                 feedthrough=True, kernel=(kern.allocation_out, None, lambda params: P))

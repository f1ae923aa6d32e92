"""The allocation (block ``allocation``): torques from the two control parts, (24).

    B1 u = B1 u_p - J_w^T u_f   =>   u = u_p - B1^-1 J_w^T u_f

States  : none
Inputs  : u_p[4], u_f[k], q[7]
Outputs : u[4] = (tau_l, tau_r, tau_1, tau_2)
"""

from __future__ import annotations

import numpy as np

from ..derivation import NumericModel
from .ports import Ports, block, vec


def allocate(u_p: np.ndarray, u_f: np.ndarray, B1inv_JwT: np.ndarray) -> np.ndarray:
    """The allocation (24): u = u_p - B1^-1 J_w^T u_f."""
    return u_p - B1inv_JwT @ u_f


def allocation(model: NumericModel, name: str = "allocation"):
    """The allocation block (see the module docstring)."""
    fn, p = model.fn.allocation, model.p
    k = len(model.inputs.constraint)
    inp = Ports(("u_p", 4), ("u_f", k), ("q", 7))
    i_up, i_uf, i_q = inp["u_p"], inp["u_f"], inp["q"]

    def outfcn(t, x, u, params):
        return allocate(u[i_up], u[i_uf], fn(u[i_q], p)[0])

    return block(None, outfcn, name=name, inputs=inp.labels, outputs=vec("u", 4),
                 feedthrough=True)

"""The allocation (block ``allocation``): torques from the two control parts, (24).

    B1 u = B1 u_p - J_w^T u_f   =>   u = u_p - B1^-1 J_w^T u_f

States  : none
Inputs  : u_p[4], u_f[k], q[7]
Outputs : u[4] = (tau_l, tau_r, tau_1, tau_2)
"""

from __future__ import annotations

from ..derivation import NumericModel
from .ports import block, vec


def allocation(model: NumericModel, name: str = "allocation"):
    """The allocation block (see the module docstring)."""
    fn, p = model.fn.allocation, model.p
    k = len(model.inputs.constraint)

    def outfcn(t, x, u, params):
        B1inv_JwT = fn(u[4 + k:11 + k], p)[0]
        return u[:4] - B1inv_JwT @ u[4:4 + k]

    return block(None, outfcn, name=name, inputs=vec("u_p", 4) + vec("u_f", k) + vec("q", 7),
                 outputs=vec("u", 4), feedthrough=True)

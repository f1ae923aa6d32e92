"""The allocation (block ``allocation``): torques from the two control parts, (24).

    B1 u = B1 u_p - J_w^T u_f   =>   u = u_p - B1^-1 J_w^T u_f

States  : none
Inputs  : u_p[4], u_f[k], q[7]
Outputs : u[4] = (tau_l, tau_r, tau_1, tau_2) (named ``u_cmd`` when an actuator block,
          :mod:`posforce.blocks.actuator`, stands between the allocation and the plant)
Params  : alloc_model_p (the controllers' model parameters)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..derivation import NumericModel
from ..derivation.symbolic import casadi_model
from .ports import Law, ParamLayout, Ports, block, vec

#: the prefix of the block's parameter names (python-control passes every block the
#: union of all blocks' parameters)
PREFIX = "alloc_"


def allocate(u_p, u_f, B1inv_JwT):
    """The allocation (24): u = u_p - B1^-1 J_w^T u_f."""
    return u_p - ca.mtimes(B1inv_JwT, u_f)


def allocation(model: NumericModel, name: str = "allocation", output: str = "u"):
    """The allocation block (see the module docstring); ``output`` names its torque
    signal (``"u_cmd"``: the commanded torque an actuator block limits)."""
    cm = casadi_model(model)
    k = len(model.inputs.constraint)
    inp = Ports(("u_p", 4), ("u_f", k), ("q", 7))
    layout = ParamLayout((PREFIX + "model_p", (model.p.size,)))

    def out(t, x, u, P):
        (B1inv_JwT,) = cm.call("allocation", u[inp["q"]], P[PREFIX + "model_p"])
        return allocate(u[inp["u_p"]], u[inp["u_f"]], B1inv_JwT)

    law = Law.build("allocation", 0, inp.size, layout, out)
    sys = block(law, name=name, inputs=inp.labels, outputs=vec(output, 4),
                params={PREFIX + "model_p": np.asarray(model.p, dtype=float)}, feedthrough=True)
    return sys

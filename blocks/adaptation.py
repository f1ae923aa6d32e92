"""The adaptation law (block ``adaptation``), (36): a_hat_dot = -Gamma Y^T s.

With ``projection=(low, high)`` the estimate is kept in [low, high]
componentwise: a component at a bound whose update points outward is frozen
(the standard projection for a diagonal Gamma); without it, the law as printed.

States  : a_hat[n_a]
Inputs  : Ys[n_a] = Y^T s (from the position controller)
Outputs : a_hat[n_a]
Params  : adapt_Gamma (n_a x n_a)
"""

from __future__ import annotations

import numpy as np

from .ports import block, vec


def adaptation_law(n_a: int, Gamma, projection=None, name: str = "adaptation"):
    """The adaptation block (see the module docstring).

    Parameters
    ----------
    projection : None, or (low, high) arrays of bounds for a_hat.
    """
    def updfcn(t, x, u, params):
        return -params["adapt_Gamma"] @ u

    if projection is not None:
        lo = np.asarray(projection[0], float)
        hi = np.asarray(projection[1], float)
        if lo.shape != (n_a,) or hi.shape != (n_a,) or np.any(lo >= hi):
            raise ValueError("projection: need low < high, one pair per estimated parameter")

        def updfcn(t, x, u, params):  # noqa: F811 - the projected law
            da = -params["adapt_Gamma"] @ u
            frozen = ((x <= lo) & (da < 0)) | ((x >= hi) & (da > 0))
            return np.where(frozen, 0.0, da) if frozen.any() else da

    def outfcn(t, x, u, params):
        return x

    return block(updfcn, outfcn, name=name, inputs=vec("Ys", n_a), outputs=vec("a_hat", n_a),
                 states=vec("a_hat_state", n_a),
                 params={"adapt_Gamma": np.asarray(Gamma, float)},
                 feedthrough=False)

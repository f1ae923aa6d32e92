"""The adaptation law (block ``adaptation``), (36): a_hat_dot = -Gamma Y^T s.

With ``projection=(low, high)`` the estimate is kept in [low, high]
componentwise: a component at a bound whose update points outward is frozen
(the standard projection for a diagonal Gamma); without it, the law as printed.

States  : a_hat[n_a]
Inputs  : Ys[n_a] = Y^T s (from the position controller)
Outputs : a_hat[n_a]
Params  : adapt_Gamma (n_a x n_a), adapt_low, adapt_high (n_a; -inf/inf without projection)
"""

from __future__ import annotations

import numpy as np

from .signals import block, vec


def adaptation_law(n_a: int, Gamma, projection=None, name: str = "adaptation"):
    """The adaptation block (see the module docstring).

    Parameters
    ----------
    projection : None, or (low, high) arrays of bounds for a_hat.
    """
    low = np.full(n_a, -np.inf) if projection is None else np.asarray(projection[0], float)
    high = np.full(n_a, np.inf) if projection is None else np.asarray(projection[1], float)

    def updfcn(t, x, u, params):
        da = -params["adapt_Gamma"] @ u
        lo, hi = params["adapt_low"], params["adapt_high"]
        frozen = ((x <= lo) & (da < 0)) | ((x >= hi) & (da > 0))
        if frozen.any():
            da = np.where(frozen, 0.0, da)
        return da

    def outfcn(t, x, u, params):
        return x

    return block(updfcn, outfcn, name=name, inputs=vec("Ys", n_a), outputs=vec("a_hat", n_a),
                 states=vec("a_hat_state", n_a),
                 params={"adapt_Gamma": np.asarray(Gamma, float), "adapt_low": low,
                         "adapt_high": high},
                 feedthrough=False)

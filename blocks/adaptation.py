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

import casadi as ca
import numpy as np

from .ports import Law, ParamLayout, Ports, block, f64


def adaptation_rate(Ys, Gamma):
    """The adaptation law (36): a_hat_dot = -Gamma Y^T s (``Ys`` = Y^T s)."""
    return -ca.mtimes(Gamma, Ys)


def projected(rate, a_hat, low, high):
    """The rate with the components frozen that sit at a bound and point outward."""
    out = []
    for i in range(rate.shape[0]):
        frozen = ca.logic_or(ca.logic_and(a_hat[i] <= low[i], rate[i] < 0),
                             ca.logic_and(a_hat[i] >= high[i], rate[i] > 0))
        out.append(ca.if_else(frozen, 0.0, rate[i]))
    return ca.vertcat(*out)


def adaptation_law(n_a: int, Gamma, projection=None, name: str = "adaptation"):
    """The adaptation block (see the module docstring).

    Parameters
    ----------
    projection : None, or (low, high) arrays of bounds for a_hat.
    """
    inp, out = Ports(("Ys", n_a)), Ports(("a_hat", n_a))
    if projection is not None:
        lo = f64(projection[0])
        hi = f64(projection[1])
        if lo.shape != (n_a,) or hi.shape != (n_a,) or np.any(lo >= hi):
            raise ValueError("projection: need low < high, one pair per estimated parameter")
    layout = ParamLayout(("adapt_Gamma", (n_a, n_a)))

    def upd(t, x, u, P):
        rate = adaptation_rate(u, P["adapt_Gamma"])
        return rate if projection is None else projected(rate, x, lo, hi)

    law = Law.build("adaptation", n_a, inp.size, layout, lambda t, x, u, P: x, upd)
    return block(law, name=name, inputs=inp.labels, outputs=out.labels,
                 states=[f"a_hat_state[{i}]" for i in range(n_a)],
                 params={"adapt_Gamma": np.asarray(Gamma, float)}, feedthrough=False)

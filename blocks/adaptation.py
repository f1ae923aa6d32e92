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
from numba import njit

from .ports import Ports, block, f64, state_out


@njit(cache=True, _nrt=False)
def adaptation_rate(Ys: np.ndarray, Gamma: np.ndarray,
                    out: np.ndarray) -> None:
    """The adaptation law (36): a_hat_dot = -Gamma Y^T s (``Ys`` = Y^T s)."""
    n = Ys.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc -= Gamma[i, j] * Ys[j]
        out[i] = acc


@njit(cache=True, _nrt=False)
def projected(rate: np.ndarray, a_hat: np.ndarray, low: np.ndarray,
              high: np.ndarray, out: np.ndarray) -> None:
    """The rate with the components frozen that sit at a bound and point outward."""
    for i in range(rate.shape[0]):
        frozen = (a_hat[i] <= low[i] and rate[i] < 0) or (a_hat[i] >= high[i] and rate[i] > 0)
        out[i] = 0.0 if frozen else rate[i]


@njit(cache=True, _nrt=False)
def adaptation_upd(t, x, u, P, dx):
    """The adaptation block's update kernel: (36), projected if bounds are given."""
    Gamma, bounded, low, high = P
    adaptation_rate(u, Gamma, dx)
    if bounded:
        projected(dx, x, low, high, dx)


def adaptation_law(n_a: int, Gamma, projection=None, name: str = "adaptation"):
    """The adaptation block (see the module docstring).

    Parameters
    ----------
    projection : None, or (low, high) arrays of bounds for a_hat.
    """
    inp, out = Ports(("Ys", n_a)), Ports(("a_hat", n_a))
    if projection is None:
        lo = hi = np.zeros(n_a)
    else:
        lo = f64(projection[0])
        hi = f64(projection[1])
        if lo.shape != (n_a,) or hi.shape != (n_a,) or np.any(lo >= hi):
            raise ValueError("projection: need low < high, one pair per estimated parameter")
    bounded = projection is not None

    def pack(params):
        return (f64(params["adapt_Gamma"]), bounded, lo, hi)

    def updfcn(t, x, u, params):
        dx = np.empty(n_a)
        adaptation_upd(float(t), f64(x), f64(u), pack(params), dx)
        return dx

    def outfcn(t, x, u, params):
        y = np.empty(n_a)
        state_out(float(t), f64(x), f64(u), pack(params), y)
        return y

    return block(updfcn, outfcn, name=name, inputs=inp.labels, outputs=out.labels,
                 states=[f"a_hat_state[{i}]" for i in range(n_a)],
                 params={"adapt_Gamma": np.asarray(Gamma, float)},
                 feedthrough=False, kernel=(state_out, adaptation_upd, pack))

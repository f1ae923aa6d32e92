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

from .linalg import matvec
from .ports import Ports, block, f64


@njit(cache=True)
def adaptation_rate(Ys: np.ndarray, Gamma: np.ndarray) -> np.ndarray:
    """The adaptation law (36): a_hat_dot = -Gamma Y^T s (``Ys`` = Y^T s)."""
    return -matvec(Gamma, Ys)


@njit(cache=True)
def projected(rate: np.ndarray, a_hat: np.ndarray, low: np.ndarray,
              high: np.ndarray) -> np.ndarray:
    """The rate with the components frozen that sit at a bound and point outward."""
    frozen = ((a_hat <= low) & (rate < 0)) | ((a_hat >= high) & (rate > 0))
    return np.where(frozen, 0.0, rate) if frozen.any() else rate


@njit(cache=True)
def adaptation_out(t, x, u, P):
    """The adaptation block's output kernel: the estimate is its state."""
    return x.copy()


@njit(cache=True)
def adaptation_upd(t, x, u, P):
    """The adaptation block's update kernel: (36), projected if bounds are given."""
    Gamma, bounded, low, high = P
    rate = adaptation_rate(u, Gamma)
    if bounded:
        return projected(rate, x, low, high)
    return rate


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
        return adaptation_upd(float(t), f64(x), f64(u), pack(params))

    def outfcn(t, x, u, params):
        return adaptation_out(float(t), f64(x), f64(u), pack(params))

    return block(updfcn, outfcn, name=name, inputs=inp.labels, outputs=out.labels,
                 states=[f"a_hat_state[{i}]" for i in range(n_a)],
                 params={"adapt_Gamma": np.asarray(Gamma, float)},
                 feedthrough=False, kernel=(adaptation_out, adaptation_upd, pack))

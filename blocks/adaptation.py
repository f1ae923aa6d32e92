"""The adaptation law (block ``adaptation``), (36): a_hat_dot = -Gamma Y^T s.

With ``projection=(low, high)`` the estimate is kept in [low, high]
componentwise: a component at a bound whose update points outward is frozen
(the standard projection for a diagonal Gamma); without it, the law as printed.
In a sampled-data loop (``sample_period``) the law is stepped at the samples by
forward Euler and the projection clips after the step (:func:`euler_step`).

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


def euler_step(a_hat, rate, sample_period, low=None, high=None):
    """The adaptation law discretized at the samples (forward Euler):
    a_hat_{k+1} = a_hat_k + T_s rate(t_k), clipped into [low, high] after the step when
    bounds are given (the projection of the sampled law)."""
    stepped = a_hat + sample_period * rate
    return stepped if low is None else ca.fmin(ca.fmax(stepped, low), high)


def adaptation_law(n_a: int, Gamma, projection=None, name: str = "adaptation",
                   sample_period: float | None = None):
    """The adaptation block (see the module docstring).

    Parameters
    ----------
    projection : None, or (low, high) arrays of bounds for a_hat.
    sample_period : None (the continuous law), or T_s > 0: the law of a sampled-data loop,
        a_hat held between samples (zero dynamics) and stepped by :func:`euler_step` in the
        block's jump at every sample instant (parameter ``sample_period``).
    """
    inp, out = Ports(("Ys", n_a)), Ports(("a_hat", n_a))
    lo = hi = None
    if projection is not None:
        lo = f64(projection[0])
        hi = f64(projection[1])
        if lo.shape != (n_a,) or hi.shape != (n_a,) or np.any(lo >= hi):
            raise ValueError("projection: need low < high, one pair per estimated parameter")
    params = {"adapt_Gamma": np.asarray(Gamma, float)}
    states = [f"a_hat_state[{i}]" for i in range(n_a)]
    if sample_period is not None:
        layout = ParamLayout(("adapt_Gamma", (n_a, n_a)), ("sample_period", ()))

        def jump(t, x, u, P):
            return euler_step(x, adaptation_rate(u, P["adapt_Gamma"]), P["sample_period"],
                              lo, hi)

        law = Law.build("adaptation", n_a, inp.size, layout, lambda t, x, u, P: x,
                        lambda t, x, u, P: ca.SX.zeros(n_a), jump)
        return block(law, name=name, inputs=inp.labels, outputs=out.labels, states=states,
                     params=dict(params, sample_period=float(sample_period)),
                     feedthrough=False)
    layout = ParamLayout(("adapt_Gamma", (n_a, n_a)))

    def upd(t, x, u, P):
        rate = adaptation_rate(u, P["adapt_Gamma"])
        return rate if projection is None else projected(rate, x, lo, hi)

    law = Law.build("adaptation", n_a, inp.size, layout, lambda t, x, u, P: x, upd)
    return block(law, name=name, inputs=inp.labels, outputs=out.labels, states=states,
                 params=params, feedthrough=False)

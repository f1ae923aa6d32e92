"""The force sensor's measurement noise: Gaussian, seeded, one draw per sample instant.

On a sampled-data loop (:mod:`posforce.simulation.sampled`) the controllers read the
force sensor at the sample instants t_k = k T_s only; the reading they get at t_k is

    lambda_meas(t_k) = lambda_lag(t_k) + bias + n_k,   n_k ~ N(0, sigma^2) (per component)

with ``sigma = [sensor] noise_std`` [N].  The draws for the whole horizon are those of
one generator, ``numpy.random.default_rng(seed)`` (``[sensor] seed``)::

    n = sigma * default_rng(seed).standard_normal((number of instants, k))

row j being n_j, the noise of t_j (j = 0 at t = 0, the last at the horizon).  The
stepper draws them chunk by chunk from one :class:`NoiseStream` (consecutive draws of one
generator are the rows of one draw of them all, so a chunked run has exactly these
values, whatever its chunks).
"""

from __future__ import annotations

import numpy as np

#: the label of the sensor's noise register (the state holding n_k until t_k)
NOISE_STATE = "lambda_noise"


class NoiseStream:
    """The noise draws n_0, n_1, ... of one run (see the module docstring).

    Parameters
    ----------
    sigma : the noise's standard deviation [N] (``[sensor] noise_std``), >= 0.
    seed : the generator's seed (``[sensor] seed``), an integer >= 0.
    k : the number of force components.
    """

    def __init__(self, sigma: float, seed: int, k: int = 1):
        self.sigma, self.seed, self.k = float(sigma), int(seed), int(k)
        self.rng = np.random.default_rng(self.seed)
        #: how many rows have been drawn (the index of the next one)
        self.drawn = 0

    def draw(self, n: int) -> np.ndarray:
        """The next ``n`` rows n_j, (n, k)."""
        out = self.sigma * self.rng.standard_normal((int(n), self.k))
        self.drawn += int(n)
        return out


def noise_draws(sigma: float, seed: int, n: int, k: int = 1) -> np.ndarray:
    """n_0 .. n_{n-1} of a run in one draw, (n, k) (what the chunked stream gives)."""
    return NoiseStream(sigma, seed, k).draw(n)


__all__ = ["NOISE_STATE", "NoiseStream", "noise_draws"]

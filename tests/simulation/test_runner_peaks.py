"""The peak tracker's candidates, computed for all signals at once, are those of the
signal-by-signal rule (the runner's until this change, kept here as the reference)."""

from __future__ import annotations

import numpy as np
import pytest

from posforce.simulation import runner


def _one_by_one(tracker, m):
    samples, around = set(), set()
    val = np.where(tracker.signed, m, np.abs(m))
    for values, record, cols in ((val, tracker.hi, np.arange(m.shape[1])),
                                 (-m, -tracker.lo, np.flatnonzero(tracker.signed))):
        for j in cols:
            v = values[:, j]
            k = int(np.argmax(v))
            if v[k] > record[j]:
                samples.add(k)
            best = max(record[j], v[k])
            if v.size < 3 or not np.isfinite(best):
                continue
            inner = (v[1:-1] >= v[:-2]) & (v[1:-1] >= v[2:])
            near = v[1:-1] >= best - runner.PEAK_MARGIN * abs(best)
            around.update((np.flatnonzero(inner & near) + 1).tolist())
            for e in (0, v.size - 1):
                if v[e] >= best - runner.PEAK_MARGIN * abs(best):
                    around.add(e)
    return sorted(samples), sorted(around)


class _Tracker(runner._PeakTracker):
    def __init__(self, signed, hi, lo):
        self.signed, self.hi, self.lo = signed, hi, lo


@pytest.mark.parametrize("seed", range(40))
def test_candidates_are_the_signal_by_signal_ones(seed):
    rng = np.random.default_rng(seed)
    n, c = int(rng.integers(2, 60)), int(rng.integers(1, 9))
    t = np.linspace(0.0, 1.0, n)[:, None]
    m = np.sin(rng.uniform(1, 30, c) * t + rng.uniform(0, 6, c)) * rng.uniform(0.1, 5, c)
    m += 0.05 * rng.standard_normal((n, c))
    if seed % 5 == 0:
        m[rng.integers(n), rng.integers(c)] = np.nan
    signed = rng.random(c) < 0.4
    hi = np.where(rng.random(c) < 0.3, -np.inf, rng.uniform(0, 5, c))
    lo = np.where(rng.random(c) < 0.3, np.inf, -rng.uniform(0, 5, c))
    tracker = _Tracker(signed, hi, lo)
    assert tracker.candidates(m) == _one_by_one(tracker, m)

"""Sensitivities (posforce.simulation.sensitivity) against central finite differences.

d e_lambda(t_end)/d K_f (nonadaptive) and d a_hat(t_end), d e_lambda(t_end)/d Gamma
(adaptive) by CVODES forward sensitivities agree to 1e-5 relative with central
differences of two runs each (relative steps 1e-3 for K_f, 1e-5 for Gamma; the runs at
rtol 1e-12).  The sensitivities at the scenario's rtol 1e-9 (CVODES at 1e-11, on the SX
virtual machine): at 1e-10 they took twice as long and moved the adaptive case's
largest relative difference from the central differences, 3.9e-6, in the fourth digit
only (the central differences' own error).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from posforce.errors import UsageError
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario
from posforce.simulation.sensitivity import key_value, sensitivities, with_key

BASE = replace(paper_scenario(), horizon=0.2, segments=1, rtol=1e-9, atol=1e-11)


def _central(case, key, names, rel=1e-5):
    s = replace(BASE, method="cvodes-bdf", rtol=1e-12, atol=1e-14)
    v = key_value(s, key)
    h = rel * abs(v)
    plus = simulate(with_key(s, key, v + h), case, progress=False)
    minus = simulate(with_key(s, key, v - h), case, progress=False)
    return {n: (plus.signals[n][-1] - minus.signals[n][-1]) / (2 * h) for n in names}


@pytest.mark.parametrize(("case", "key", "names", "step"), [
    ("nonadaptive", "gains.Kf", ("e_lambda", "u_f"), 1e-3),
    ("adaptive", "gains.Gamma", ("e_lambda", "a_hat"), 1e-5),
])
def test_sensitivities_agree_with_central_differences(case, key, names, step):
    # the steps: small enough for the difference's own error (the adaptive transient is
    # strongly nonlinear in Gamma: 1e-3 misses by 27 %), large enough for the runs' noise
    res = sensitivities(BASE, case, [key])
    assert res.keys == [key] and res.t[-1] == pytest.approx(BASE.horizon)
    fd = _central(case, key, names, step)
    for name in names:
        got = res.d[name][-1, :, 0]
        assert np.all(np.abs(fd[name]) > 1e-8), (name, fd[name])  # a derivative to compare
        np.testing.assert_allclose(got, fd[name], rtol=1e-5, atol=0, err_msg=name)


def test_a_key_that_is_not_a_number_is_one_usage_error():
    with pytest.raises(UsageError, match="gains.Kq"):
        key_value(BASE, "gains.Kq")
    with pytest.raises(UsageError, match="simulation.horizon"):
        key_value(BASE, "simulation.horizon")

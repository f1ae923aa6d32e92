"""The engine's evaluations at many points (mapped in blocks, theta shared) equal its
Functions called point by point."""

from __future__ import annotations

import numpy as np
import pytest

from posforce.simulation import engine as engine_module
from posforce.simulation.diagram import build_diagram
from posforce.simulation.engine import DRAWING, Engine
from posforce.simulation.scenario import paper_scenario


@pytest.fixture(scope="module", params=["C", "VM"])
def engines(request):
    s = paper_scenario()
    out = {}
    for case in ("nonadaptive", "adaptive"):
        d = build_diagram(s, case)
        out[case] = (d, Engine(d, use_compiler=request.param == "C"))
    return out


@pytest.mark.parametrize("case", ["nonadaptive", "adaptive"])
@pytest.mark.parametrize("n", [0, 1, 3, 37, 300])
def test_traced_and_monitored_signals_equal_the_pointwise_functions(engines, case, n):
    """n points cut into blocks of engine.BLOCKS (the last ones smaller): every point's
    outputs, V, drawing points, monitored signals and their derivatives are the
    Functions' own at that point (the drawing points had come out transposed)."""
    d, eng = engines[case]
    rng = np.random.default_rng(n)
    xs = d.x0 + 0.1 * rng.standard_normal((n, eng.nx))
    ts = rng.uniform(0.0, 20.0, n)
    sig = eng.trace(ts, xs)
    m, md = eng.monitor(ts, xs)
    mm = eng.monitored(ts, xs)
    assert sig["V"].shape == (n, 1) and m.shape == md.shape == mm.shape == (n, eng.n_monitored)
    for i in sorted({0, n // 2, n - 1} & set(range(n))):
        y, V, P = (np.asarray(v) for v in eng.fn["outputs"](ts[i], xs[i], eng.theta))
        for k, name in enumerate(DRAWING):
            np.testing.assert_array_equal(sig[f"p_{name}"][i], P[k])
        assert sig["V"][i, 0] == V.item()
        for name in ("q", "e", "u", "lambda_h"):
            np.testing.assert_array_equal(sig[name][i], y.ravel()[eng.idx[name]])
        a, b = (np.asarray(v).ravel() for v in eng.fn["monitor"](ts[i], xs[i], eng.theta))
        np.testing.assert_array_equal(m[i], a)
        np.testing.assert_array_equal(md[i], b)
        np.testing.assert_array_equal(mm[i], a)


def test_new_parameters_reach_the_shared_blocks(engines):
    """Two engines of one library share the mapped blocks, each with its own theta."""
    d, eng = engines["nonadaptive"]
    other = Engine(d, use_compiler=eng.backend == "C")
    other.set_params({"force_Kf": 2.0 * np.asarray(other.compiled.params["force_Kf"])})
    x = np.tile(d.x0, (5, 1)) + 0.01
    t = np.linspace(0.0, 1.0, 5)
    mine, theirs = eng.monitored(t, x), other.monitored(t, x)
    want = np.asarray(other.fn["monitored"](t[2], x[2], other.theta)).ravel()
    np.testing.assert_array_equal(theirs[2], want)
    assert not np.array_equal(mine, theirs)
    np.testing.assert_array_equal(
        mine[2], np.asarray(eng.fn["monitored"](t[2], x[2], eng.theta)).ravel())
    assert engine_module.BLOCKS[-1] == 1

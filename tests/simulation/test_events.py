"""Events: a bouncing point mass against its analytic motion.

A mass dropped from h0 under gravity g bounces on the floor x = 0 with restitution
e: first impact at t1 = sqrt(2 h0 / g) with speed v1 = sqrt(2 g h0), then flights of
2 e^k v1 / g.  The located impacts and the height at every output time agree with
the formulas to 1e-9.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from posforce.simulation.events import integrate_with_events

G, E, H0 = 9.81, 0.8, 1.0


def _functions():
    t, x, p = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    f = ca.Function("f", [t, x, p], [ca.vertcat(x[1], -p[0])])
    g = ca.Function("g", [t, x, p], [x[0]])
    i = ca.SX.sym("i")
    reset = ca.Function("reset", [i, t, x, p], [ca.vertcat(0.0, -p[1] * x[1])])
    return f, g, reset


def analytic(tq, restitution=E):
    """Height of the bouncing mass at time tq, and the impact times up to it."""
    t1, v = np.sqrt(2 * H0 / G), np.sqrt(2 * G * H0)
    impacts = [t1]
    if tq < t1:
        return H0 - 0.5 * G * tq ** 2, []
    tc, vk = t1, restitution * v
    while True:
        T = 2 * vk / G
        if tq < tc + T:
            s = tq - tc
            return vk * s - 0.5 * G * s ** 2, impacts
        tc += T
        vk *= restitution
        impacts.append(tc)


def test_a_bouncing_point_mass_agrees_with_its_analytic_motion_to_1e_9():
    f, g, reset = _functions()
    t_out = np.linspace(0.0, 3.0, 301)
    res = integrate_with_events(f, g, reset, [H0, 0.0], [G, E], t_out, direction=-1)
    want = np.array([analytic(t)[0] for t in t_out])
    assert np.max(np.abs(res.x[:, 0] - want)) <= 1e-9
    impacts = analytic(3.0)[1]
    got = [ev.t for ev in res.events]
    assert len(got) == len(impacts) >= 5
    np.testing.assert_allclose(got, impacts, rtol=0, atol=1e-9)
    for ev in res.events:
        assert abs(ev.x_before[0]) <= 1e-9 and ev.x_after[1] == pytest.approx(-E * ev.x_before[1])


def test_a_wrong_reset_is_seen_by_the_same_comparison():
    f, g, _ = _functions()
    t, x, p, i = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("p", 2), ca.SX.sym("i")
    lossy = ca.Function("reset", [i, t, x, p], [ca.vertcat(0.0, -0.99 * p[1] * x[1])])
    t_out = np.linspace(0.0, 3.0, 301)
    res = integrate_with_events(f, g, lossy, [H0, 0.0], [G, E], t_out, direction=-1)
    want = np.array([analytic(t)[0] for t in t_out])
    assert np.max(np.abs(res.x[:, 0] - want)) > 1e-3

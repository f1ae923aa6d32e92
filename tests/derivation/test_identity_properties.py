"""The model's identities hold for the NUMERIC model (the generated functions of
derivation.numeric_model), for any sensible physical parameters, configuration
and velocity -- property tests with hypothesis.  Time derivatives are central
finite differences along the motion, so these tests also check that the
generated C, C1, C_L and the energy rate are consistent with Q, M1, M_L and E."""

from __future__ import annotations

import functools
import math
import re

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from posforce.blocks import force as force_block
from posforce.derivation import numeric_model

SETTINGS = settings(max_examples=40, deadline=None)
#: step of the central finite differences (error O(h^2), round-off O(eps / h))
H = 1e-6
#: tolerance of a finite-difference identity, relative to the magnitude of its terms
FD_RTOL = 1e-6
#: tolerance of an exact identity, relative to the magnitude of its terms
RTOL = 1e-9


def _f(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


params_st = st.fixed_dictionaries({
    "m1": _f(1.0, 100.0), "m2": _f(1.0, 100.0), "mc": _f(1.0, 200.0), "Ic": _f(0.1, 20.0),
    "l1": _f(0.2, 2.0), "l2": _f(0.2, 2.0), "l": _f(0.1, 1.0), "r": _f(0.05, 2.0),
    "d": _f(0.0, 0.5), "e": _f(0.05, 1.0), "g": _f(1.0, 20.0),
})
# q = (x, y, theta, phi_l, phi_r, q1, q2); q2 away from +-pi/2 (link 2 vertical, where
# q1 has no inertia and Q, M1, M_L are singular)
q_st = st.tuples(
    _f(-5, 5), _f(-5, 5), _f(-math.pi, math.pi), _f(-math.pi, math.pi), _f(-math.pi, math.pi),
    _f(-math.pi, math.pi), _f(-1.3, 1.3),
).map(np.array)


def vec(n: int, bound: float):
    return st.tuples(*[_f(-bound, bound)] * n).map(np.array)


def outputs(bundle, *args) -> dict[str, np.ndarray]:
    """The outputs of a generated bundle by name (names from its docstring)."""
    names = re.findall(r"(\w+) \(\d+, \d+\)", bundle.__doc__)
    values = bundle(*args)
    assert len(names) == len(values), bundle.__doc__
    return dict(zip(names, values, strict=True))


def energy(m, q, dq) -> float:
    """T + V at (q, dq)."""
    E = outputs(m.fn.energy, q, dq, np.zeros(7), m.p)
    return float(E["kinetic"][0] + E["potential"][0])


def mag(*arrays) -> float:
    """Magnitude of the terms of an identity (at least 1)."""
    return max([1.0] + [float(np.max(np.abs(a))) for a in arrays])


def assert_symmetric_psd(A: np.ndarray) -> None:
    assert np.max(np.abs(A - A.T)) <= RTOL * mag(A)
    eig = np.linalg.eigvalsh(A)
    assert eig[0] >= -1e-12 * abs(eig[-1])


def assert_pd(A: np.ndarray) -> None:
    assert np.max(np.abs(A - A.T)) <= RTOL * mag(A)
    eig = np.linalg.eigvalsh((A + A.T) / 2)
    assert eig[0] > 1e-12 * abs(eig[-1]), eig


def assert_skew(N: np.ndarray, scale: float) -> None:
    assert np.max(np.abs(N + N.T)) <= FD_RTOL * scale, np.max(np.abs(N + N.T)) / scale


# --------------------------------------------------------------- generalized coordinates
@SETTINGS
@given(params_st, q_st)
def test_Q_is_symmetric_semidefinite_and_singular_only_in_the_wheels(params, q):
    m = numeric_model(params)
    Q = m.Q(q)
    assert_symmetric_psd(Q)
    assert np.all(Q[3:5, :] == 0) and np.all(Q[:, 3:5] == 0)
    rest = [0, 1, 2, 5, 6]
    assert_pd(Q[np.ix_(rest, rest)])


@SETTINGS
@given(params_st, q_st, vec(7, 2.0))
def test_Q_dot_minus_2C_is_skew_along_a_finite_difference_of_Q(params, q, dq):
    m = numeric_model(params)
    Q_dot = (m.Q(q + H * dq) - m.Q(q - H * dq)) / (2 * H)
    C = m.C(q, dq)
    assert_skew(Q_dot - 2 * C, mag(Q_dot, C, m.Q(q) * np.max(np.abs(dq))))


@SETTINGS
@given(params_st, q_st, vec(7, 2.0), vec(7, 5.0))
def test_energy_rate_equals_the_power_of_the_generalized_forces(params, q, dq, ddq):
    m = numeric_model(params)
    E = outputs(m.fn.energy, q, dq, ddq, m.p)
    kinetic, potential, dE, power = E["kinetic"], E["potential"], E["dE"], E["power"]
    Q, C, D = m.Q(q), m.C(q, dq), m.D(q)
    terms = [dq @ Q @ ddq, dq @ C @ dq, dq @ D]
    assert abs(dE[0] - power[0]) <= RTOL * mag(*terms)
    # and dE is the time derivative of T + V along (dq, ddq)
    Ep, Em = (energy(m, q + s * H * dq, dq + s * H * ddq) for s in (1, -1))
    assert abs((Ep - Em) / (2 * H) - dE[0]) <= FD_RTOL * mag(*terms, kinetic + abs(potential))


# --------------------------------------------------------------- nonholonomic platform
@SETTINGS
@given(params_st, q_st)
def test_G_spans_the_kernel_of_A_and_R_inverts_the_decoupling_matrix(params, q):
    m = numeric_model(params)
    P = outputs(m.fn.platform, q, m.p)
    A, G, R, dh = P["A"], P["G"], P["R"], P["dh"]
    assert np.max(np.abs(A @ G)) <= RTOL * mag(A, G)
    assert np.max(np.abs(dh @ G @ R - np.eye(2))) <= 1e-7 * mag(dh, G, R)
    Qv = m.Q(q)[:5, :5]
    assert_pd(G.T @ Qv @ G)


# --------------------------------------------------------------- linearizing coordinates
def _direction(m, q, dw):
    """q_dot = T(q) w_dot."""
    return outputs(m.fn.kinematics, q, m.p)["T"] @ dw


@SETTINGS
@given(params_st, q_st)
def test_M1_and_ML_are_positive_definite(params, q):
    m = numeric_model(params)
    assert_pd(m.M1(q))
    assert_pd(m.ML(q))


@SETTINGS
@given(params_st, q_st, vec(4, 2.0))
def test_M1_dot_minus_2C1_is_skew_along_q_dot_equal_T_w_dot(params, q, dw):
    m = numeric_model(params)
    v = _direction(m, q, dw)
    M1_dot = (m.M1(q + H * v) - m.M1(q - H * v)) / (2 * H)
    C1 = outputs(m.fn.linearized, q, dw, m.p)["C1"]
    assert_skew(M1_dot - 2 * C1, mag(M1_dot, C1, m.M1(q) * np.max(np.abs(v))))


@SETTINGS
@given(params_st, q_st, vec(4, 2.0))
def test_ML_dot_minus_2CL_is_skew_along_q_dot_equal_T_w_dot(params, q, dw):
    m = numeric_model(params)
    v = _direction(m, q, dw)
    ML_dot = (m.ML(q + H * v) - m.ML(q - H * v)) / (2 * H)
    CL = outputs(m.fn.reduced, q, dw, m.p)["CL"]
    assert_skew(ML_dot - 2 * CL, mag(ML_dot, CL, m.ML(q) * np.max(np.abs(v))))


# --------------------------------------------------------------- constrained dynamics
@SETTINGS
@given(params_st, q_st)
def test_tangent_basis_annihilates_the_constraint_jacobian(params, q):
    m = numeric_model(params)
    Jw = outputs(m.fn.linearized, q, np.zeros(4), m.p)["Jw"]
    L = outputs(m.fn.reduced, q, np.zeros(4), m.p)["L"]
    assert np.max(np.abs(Jw @ L)) <= RTOL * mag(Jw, L)


def _kkt_multiplier(M1: np.ndarray, Jw: np.ndarray, f: np.ndarray) -> np.ndarray:
    """lambda of [[M1, -J_w^T], [J_w, 0]] [w_dd; lambda] = [-f; 0]: the multiplier of the
    constrained dynamics (13) with J_w w_dd = 0, which (23) writes as Z f."""
    k = Jw.shape[0]
    K = np.block([[M1, -Jw.T], [Jw, np.zeros((k, k))]])
    return np.linalg.solve(K, np.concatenate([-f, np.zeros(k)]))[M1.shape[0]:]


@SETTINGS
@given(params_st, q_st, vec(4, 100.0))
def test_the_force_blocks_Z_M1_is_the_Z_of_23_times_M1(params, q, f):
    # Z M1 as the force block computes it (its generated function, blocks.force.z_m1),
    # against the plant's own M1 and J_w and the multiplier of a constrained solve
    m = numeric_model(params)
    M1f, Jwf = m.fn.force(q, m.p)[:2]
    ZM1 = force_block.z_m1_of(M1f, Jwf)
    P = outputs(m.fn.plant, q, np.zeros(4), m.p)
    M1, Jw = P["M1"], P["Jw"]
    L = outputs(m.fn.reduced, q, np.zeros(4), m.p)["L"]
    Z = np.linalg.solve(M1.T, ZM1.T).T
    assert np.max(np.abs(Z @ Jw.T - np.eye(Jw.shape[0]))) <= 1e-9
    assert np.max(np.abs(ZM1 @ L)) <= RTOL * mag(ZM1) * mag(L)
    lam = _kkt_multiplier(M1, Jw, f)
    assert np.max(np.abs(Z @ f - lam)) <= 1e-8 * mag(lam, Z @ f)


# --------------------------------------------------------------- regressor (35)
@SETTINGS
@given(params_st, q_st, vec(4, 2.0), vec(3, 2.0), vec(3, 5.0))
def test_regressor_reproduces_the_reduced_model(params, q, dw, zr_d, zr_dd):
    m = numeric_model(params)
    P = outputs(m.fn.position, q, dw, zr_d, zr_dd, m.p)
    known, Y = P["known"], P["Y"]
    R = outputs(m.fn.reduced, q, dw, m.p)
    ML, CL, DL = R["ML"], R["CL"], R["DL"]
    tau = ML @ zr_dd + CL @ zr_d + DL
    a = m.theta_vector()
    residual = known + np.reshape(Y, (3, -1)) @ a - tau
    assert np.max(np.abs(residual)) <= RTOL * mag(ML @ zr_dd, CL @ zr_d, DL)


@SETTINGS
@given(params_st, q_st, vec(4, 2.0), vec(3, 2.0), vec(3, 5.0))
def test_regressor_known_part_does_not_depend_on_the_unknown(params, q, dw, zr_d, zr_dd):
    m = numeric_model(params)
    P = outputs(m.fn.position, q, dw, zr_d, zr_dd, m.p)
    known, Y = P["known"], P["Y"]
    other = m.with_params(b=3.7 * m.values["b"])
    P2 = outputs(other.fn.position, q, dw, zr_d, zr_dd, other.p)
    known2, Y2 = P2["known"], P2["Y"]
    assert np.allclose(known, known2, rtol=1e-12, atol=0) and np.allclose(Y, Y2, rtol=1e-12)


# ------------------------------------------- a former defect: R = adj / det, not inv + simplify
#: where tan(theta) = l / e, simplify(Rinv.inv()) once left R[0,0] as 0/0
@given(eps=st.floats(-1e-6, 1e-6, allow_nan=False), k=st.integers(0, 1))
@settings(max_examples=20, deadline=None)
def test_R_is_accurate_where_tan_theta_equals_l_over_e(eps, k):
    m = numeric_model()
    q = np.zeros(7)
    q[2] = math.atan2(m.params["l"], m.params["e"]) + k * math.pi + eps
    P = outputs(m.fn.platform, q, m.p)
    G, R, dh = P["G"], P["R"], P["dh"]
    assert np.max(np.abs(dh @ G @ R - np.eye(2))) <= 1e-9


def _recorded(monkeypatch, module, name: str) -> list[tuple]:
    """Calls of ``module.name`` from now on: a list of the argument tuples (copies)."""
    calls: list[tuple] = []
    real = getattr(module, name)

    @functools.wraps(real)
    def spy(*args):
        calls.append(tuple(a if isinstance(a, tuple) else np.array(a, dtype=float, copy=True)
                           for a in args))
        return real(*args)

    monkeypatch.setattr(module, name, spy)
    return calls


def test_the_drawn_angles_reach_R_near_tan_theta_equal_l_over_e(monkeypatch):
    # the property test above must try both branches theta0 and theta0 + pi and a
    # neighbourhood of each, not one point
    m = numeric_model()
    theta0 = math.atan2(m.params["l"], m.params["e"])
    calls = _recorded(monkeypatch, m.fn, "platform")
    test_R_is_accurate_where_tan_theta_equals_l_over_e()
    thetas = np.array([c[0][2] for c in calls])
    assert len(calls) >= 10
    offsets = np.where(np.abs(thetas - theta0) < 1e-3, thetas - theta0, thetas - theta0 - math.pi)
    assert np.all(np.abs(offsets) <= 1e-6 + 1e-15)
    assert np.any(np.abs(thetas - theta0) < 1e-3) and np.any(np.abs(thetas - theta0 - math.pi)
                                                             < 1e-3)
    assert len(set(np.round(offsets, 15))) >= 3


def test_the_drawn_parameters_and_configurations_reach_the_force_blocks_Z(monkeypatch):
    m = numeric_model()
    calls = _recorded(monkeypatch, force_block, "z_m1")
    gen = _recorded(monkeypatch, m.fn, "force")
    test_the_force_blocks_Z_M1_is_the_Z_of_23_times_M1()
    assert len(calls) == len(gen) >= 10
    qs = np.array([c[0] for c in gen])
    ps = np.array([c[1] for c in gen])
    assert len({tuple(q) for q in qs}) >= 10      # distinct configurations ...
    assert len({tuple(p) for p in ps}) >= 10      # ... and distinct physical parameters
    assert np.ptp(qs[:, 6]) > 0.5                 # q2 spread over its range

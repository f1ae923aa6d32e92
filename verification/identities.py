"""The identities the paper's derivation and proofs rely on, checked on a model.

Each ``check_*`` function takes a *model-like* object (default: the derived
:class:`~derivation.model.SymbolicModel`) and reads from it only the matrices it
checks, so a test can hand it a copy with one matrix corrupted
(:func:`corrupted`).  Each returns a :class:`CheckResult`.

Three checks evaluate the software's own objects instead (``numeric``: the
:class:`~posforce.derivation.numeric.NumericModel` whose generated module the
blocks run, default: the one generated for the model's inputs):
:func:`check_Z_inverse` and :func:`check_Z_annihilates_tangent` take the Z M1 the
force block computes from the block's own law, the ``casadi.Function``
(``force.law.out``) that the diagram's evaluation and the engine's composed
right-hand side call (:func:`force_block`; the law is built from the CasADi Function
of the generated ``force`` bundle and :func:`posforce.blocks.force.z_m1`:
:func:`force_law_callees`), and :func:`check_generated_matches_symbolic`
compares every generated function (and its CasADi Function) with the symbolic
matrices at random points, which carries the identities proven symbolically over to
the code that runs.  The identities that hold by construction of the derivation say so
(:data:`BY_CONSTRUCTION`).

Method: an identity is first attempted symbolically -- ``sp.expand`` of the
residual, then, if needed, a trigonometric normal form (``expand_trig``, clear
denominators, reduce modulo ``sin^2 + cos^2 - 1`` for every angle), which is a
proof.  A symbolic attempt that is too large or too slow is given up, and the
residual is evaluated instead (``sympy.lambdify``) at random configurations,
velocities and random positive physical parameters; the verdict is then
numeric, with the largest residual reported.  Definiteness is always checked
numerically (eigenvalues at the sampled points).

Command line::

    python -m verification.identities [--samples N] [--seed S]

prints the table of :func:`format_results` and exits with 1 if any identity fails.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import sympy as sp

#: default number of random points of a numeric check
DEFAULT_SAMPLES = 40
#: relative tolerance of a numeric identity (residual / magnitude of its terms)
RTOL = 1e-8
#: a matrix is called definite where lambda_min > DEF_RTOL * lambda_max
DEF_RTOL = 1e-12
#: symbolic effort: entries with more operations than this are not normal-formed
MAX_OPS = 4000
#: symbolic effort: seconds per check before giving up and sampling
SYMBOLIC_BUDGET = 6.0

#: sampled ranges of the physical parameters (uniform), name -> (low, high)
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "m1": (1.0, 100.0), "m2": (1.0, 100.0), "mc": (1.0, 200.0), "Ic": (0.1, 20.0),
    "l1": (0.2, 2.0), "l2": (0.2, 2.0), "l": (0.1, 1.0), "r": (0.05, 2.0),
    "d": (0.0, 0.5), "e": (0.05, 1.0), "g": (1.0, 20.0),
}
#: sampled ranges of the coordinates, by name; angles not listed: (-pi, pi).
#: q2 stays away from +-pi/2, where link 2 is vertical and q1 carries no inertia
#: (Q is then singular beyond the wheel coordinates -- see check_Q_semidefinite).
COORD_RANGES: dict[str, tuple[float, float]] = {
    "x": (-5.0, 5.0), "y": (-5.0, 5.0), "q2": (-1.3, 1.3),
}
VELOCITY_RANGE = (-2.0, 2.0)
ACCELERATION_RANGE = (-5.0, 5.0)


# =============================================================== results
@dataclass(frozen=True)
class CheckResult:
    """The outcome of one identity check.

    Attributes
    ----------
    name : the identity, in words.
    equation : the paper's equation it belongs to, e.g. ``"(1)"``.
    holds : whether the identity holds.
    method : ``"symbolic"`` (proven) or ``"numeric"`` (sampled).
    residual : largest absolute residual over the samples (0.0 when proven).
    samples : number of sampled points (0 when proven).
    detail : how it was established, or where it fails.
    by_construction : why the derivation makes the identity hold, if it does (it then
        checks the derivation's code, not the model's physics).
    """

    name: str
    equation: str
    holds: bool
    method: str
    residual: float
    samples: int
    detail: str
    by_construction: str | None = None


def all_hold(results: Iterable[CheckResult]) -> bool:
    """True if every check holds."""
    return all(r.holds for r in results)


def format_results(results: Sequence[CheckResult]) -> str:
    """A plain-text table: identity, equation, method, residual, verdict, and a note for the
    identities that hold by construction of the derivation (each explained below)."""
    header = ("identity", "equation", "method", "residual", "verdict", "note")
    rows = [
        (r.name, r.equation, r.method if r.method == "symbolic" else f"numeric ({r.samples})",
         f"{r.residual:.2e}", "holds" if r.holds else "FAILS",
         "by construction" if r.by_construction else "")
        for r in results
    ]
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    line = "  ".join(f"{{:<{w}}}" for w in widths)
    out = [line.format(*header), line.format(*("-" * w for w in widths))]
    out += [line.format(*row) for row in rows]
    failed = [r for r in results if not r.holds]
    out.append("")
    out.append(f"{len(results) - len(failed)} of {len(results)} identities hold")
    for r in results:
        if r.by_construction:
            out.append(f"by construction: {r.name} {r.equation}: {r.by_construction}")
    for r in failed:
        out.append(f"FAILS {r.name} {r.equation}: {r.detail}")
    return "\n".join(out)


# =============================================================== models
@lru_cache(maxsize=1)
def default_model():
    """The derived symbolic model (built once per process)."""
    from ..derivation.model import symbolic_model

    return symbolic_model()


def _model(model):
    return default_model() if model is None else model


# =============================================================== symbolic proof
def _trig_normal_zero(expr: sp.Expr) -> bool | None:
    """Decide expr == 0 (True/False) by a trigonometric normal form; None: gave up.

    Angles are expanded to sines and cosines of single symbols, denominators
    cleared, and the numerator reduced modulo s^2 + c^2 - 1 for every angle
    (a Groebner basis in lex order with every s before its c); the remainder is
    zero exactly when expr vanishes identically.
    """
    e = sp.expand_trig(expr)
    num = sp.expand(sp.fraction(sp.together(e))[0])
    if num == 0:
        return True
    trig = num.atoms(sp.sin, sp.cos)
    if any(not a.args[0].is_Symbol for a in trig):
        return None
    angles = sorted({a.args[0] for a in trig}, key=lambda s: s.name)
    if not angles:
        return False
    sins = {th: sp.Dummy(f"s_{th.name}") for th in angles}
    coss = {th: sp.Dummy(f"c_{th.name}") for th in angles}
    repl = {sp.sin(th): sins[th] for th in angles}
    repl.update({sp.cos(th): coss[th] for th in angles})
    poly = num.xreplace(repl)
    if poly.atoms(sp.sin, sp.cos):
        return None
    gens = [g for th in angles for g in (sins[th], coss[th])]
    others = sorted(poly.free_symbols - set(gens), key=lambda s: s.name)
    relations = [sins[th] ** 2 + coss[th] ** 2 - 1 for th in angles]
    _, remainder = sp.reduced(poly, relations, *gens, *others, order="lex")
    return sp.expand(remainder) == 0


def prove_zero(matrix: sp.MatrixBase, budget: float = SYMBOLIC_BUDGET) -> tuple[bool | None, str]:
    """Try to prove every entry of ``matrix`` identically zero.

    Returns
    -------
    (True, how) if proven; (False, why) if an entry is shown not to vanish;
    (None, why) if the attempt was given up (too large or over ``budget`` seconds).
    """
    start = time.perf_counter()
    matrix = sp.Matrix(matrix)
    used_trig = False
    for idx, entry in enumerate(matrix):
        if time.perf_counter() - start > budget:
            return None, f"symbolic attempt given up after {budget:g} s"
        e = sp.expand(entry)
        if e == 0:
            continue
        if sp.count_ops(e) > MAX_OPS:
            return None, "symbolic attempt given up (expression too large)"
        verdict = _trig_normal_zero(e)
        if verdict is None:
            return None, "symbolic attempt given up (no trigonometric normal form)"
        if verdict is False:
            i, j = divmod(idx, matrix.shape[1])
            return False, f"symbolic normal form of entry ({i}, {j}) is not zero"
        used_trig = True
    how = "expand + trigonometric normal form" if used_trig else "sp.expand"
    return True, f"proven: residual == 0 by {how}"


# =============================================================== numeric sampling
def _zr_symbols(model):
    from ..derivation import model as model_module

    return (getattr(model, "zr_d", model_module.zr_d), getattr(model, "zr_dd", model_module.zr_dd))


def _symbol_groups(model) -> list[tuple[str, list[sp.Symbol]]]:
    zr_d, zr_dd = _zr_symbols(model)
    return [
        ("q", list(model.q)), ("dq", list(model.dq)), ("ddq", list(model.ddq)),
        ("dw", list(model.dw)), ("zr_d", list(zr_d)), ("zr_dd", list(zr_dd)),
        ("p", list(model.parameter_symbols)),
    ]


def sample_parameters(rng: np.random.Generator) -> dict[str, float]:
    """Random positive physical parameters, with the lumped a = m2 l2/2, b = m2 l2^2/3."""
    p = {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in PARAM_RANGES.items()}
    p["a"] = p["m2"] * p["l2"] / 2
    p["b"] = p["m2"] * p["l2"] ** 2 / 3
    return p


def sample_points(model, n: int, seed: int = 0) -> list[dict[sp.Symbol, float]]:
    """``n`` random points: a value for every coordinate, velocity, acceleration,
    reference and parameter symbol of the model."""
    rng = np.random.default_rng(seed)
    points = []
    for _ in range(n):
        point: dict[sp.Symbol, float] = {}
        params = sample_parameters(rng)
        for group, syms in _symbol_groups(model):
            for s in syms:
                if group == "q":
                    lo, hi = COORD_RANGES.get(s.name, (-np.pi, np.pi))
                elif group == "p":
                    if s.name not in params:
                        raise ValueError(f"no sampling range for parameter {s.name}")
                    point[s] = params[s.name]
                    continue
                elif group == "ddq" or group == "zr_dd":
                    lo, hi = ACCELERATION_RANGE
                else:
                    lo, hi = VELOCITY_RANGE
                point[s] = float(rng.uniform(lo, hi))
        points.append(point)
    return points


def evaluate(model, exprs: Sequence[sp.MatrixBase], n: int, seed: int = 0):
    """Values of the matrices ``exprs`` at ``n`` sampled points (list of lists of arrays)."""
    exprs = [sp.Matrix(e) for e in exprs]
    known = {s for _, syms in _symbol_groups(model) for s in syms}
    free = set().union(*(e.free_symbols for e in exprs))
    unknown = free - known
    if unknown:
        names = ", ".join(sorted(s.name for s in unknown))
        raise ValueError(f"cannot sample the symbols {names}")
    syms = sorted(free, key=lambda s: s.name)
    fn = sp.lambdify(syms, exprs, modules="numpy")
    out = []
    for point in sample_points(model, n, seed):
        values = fn(*[point[s] for s in syms])
        out.append([np.asarray(v, dtype=float).reshape(e.shape) for v, e in zip(values, exprs,
                                                                                strict=True)])
    return out


def _max_abs(a: np.ndarray) -> float:
    return float(np.max(np.abs(a))) if a.size else 0.0


def _identity(
    name: str, equation: str, model, residual: sp.MatrixBase, scale: Sequence[sp.MatrixBase],
    n: int, seed: int, claim: str, extra_failure: str | None = None,
) -> CheckResult:
    """Check residual == 0: symbolic proof, else numeric with tolerance relative to scale."""
    verdict, how = prove_zero(residual)
    if verdict is True:
        holds = extra_failure is None
        detail = f"{claim}; {how}" + (f"; but {extra_failure}" if extra_failure else "")
        return CheckResult(name, equation, holds, "symbolic", 0.0, 0, detail)
    values = evaluate(model, [residual, *scale], n, seed)
    worst_abs, worst_rel = 0.0, 0.0
    for res, *terms in values:
        mag = max([1.0] + [_max_abs(t) for t in terms])
        r = _max_abs(res)
        worst_abs = max(worst_abs, r)
        worst_rel = max(worst_rel, r / mag)
    if not np.isfinite(worst_abs):
        worst_rel = np.inf
    holds = bool(worst_rel <= RTOL) and extra_failure is None
    detail = (
        f"{claim}; {how}; sampled: max |residual| = {worst_abs:.3g}, "
        f"relative to the terms {worst_rel:.3g} (tolerance {RTOL:g})"
    )
    if extra_failure:
        detail += f"; and {extra_failure}"
    return CheckResult(name, equation, holds, "numeric", worst_abs, n, detail)


def _definite(
    name: str, equation: str, model, matrix: sp.MatrixBase, n: int, seed: int, what: str,
) -> CheckResult:
    """Numeric check that a symmetric matrix is positive definite at sampled points."""
    worst_ratio, worst_min, worst_asym = np.inf, np.inf, 0.0
    for (value,) in evaluate(model, [matrix], n, seed):
        worst_asym = max(worst_asym, _max_abs(value - value.T) / max(1.0, _max_abs(value)))
        eig = np.linalg.eigvalsh((value + value.T) / 2)
        worst_min = min(worst_min, float(eig[0]))
        worst_ratio = min(worst_ratio, float(eig[0] / max(abs(eig[-1]), 1e-300)))
    symmetric = worst_asym <= RTOL
    holds = bool(worst_ratio > DEF_RTOL) and symmetric
    detail = (
        f"{what}: min eigenvalue over the samples {worst_min:.3g}, "
        f"min lambda_min / lambda_max = {worst_ratio:.3g} (needs > {DEF_RTOL:g})"
    )
    if not symmetric:
        detail += f"; not symmetric (relative asymmetry {worst_asym:.3g})"
    return CheckResult(name, equation, holds, "numeric", max(0.0, -worst_min), n, detail)


def _time_derivative(matrix: sp.MatrixBase, q: sp.Matrix, qdot: sp.Matrix) -> sp.Matrix:
    """d/dt of a matrix of q along q_dot: sum_i d(matrix)/dq_i qdot_i."""
    out = sp.zeros(*matrix.shape)
    for qi, vi in zip(q, qdot, strict=True):
        if vi != 0:
            out += matrix.diff(qi) * vi
    return out


def _skew(name, equation, model, inertia, coriolis, qdot, n, seed, claim) -> CheckResult:
    """(d/dt inertia - 2 coriolis) + its transpose == 0."""
    inertia_dot = _time_derivative(inertia, model.q, qdot)
    N = inertia_dot - 2 * coriolis
    return _identity(name, equation, model, N + N.T, [inertia_dot, coriolis], n, seed, claim)


# =============================================================== the identities
#: the identities the derivation makes hold by how it computes the matrices, and how
BY_CONSTRUCTION = {
    "A G = 0": "the derivation solves A dq_m = 0 for G (constraints.auxiliary_basis), so "
               "it checks that solve, not the physics",
    "L^T J_w^T = 0": "the derivation builds L as the kernel basis of J_w "
                     "(reduction.tangent_basis), so it checks that construction",
    "regressor": "the derivation extracts Y as d tau / d a and the known part as tau at "
                 "a = 0, and refuses a model not linear in a (regressor.py, NotLinearError), "
                 "so it checks that extraction",
}
def check_Q_symmetric(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """Q = Q^T, (1)."""
    M = _model(model)
    return _identity("Q symmetric", "(1)", M, M.Q - M.Q.T, [M.Q], samples, seed, "Q - Q^T == 0")


def check_Q_semidefinite(
    model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0,
    null_coordinates: Sequence[str] = ("phi_l", "phi_r"),
) -> CheckResult:
    """Q >= 0, singular exactly in the (massless) wheel coordinates, (1)/(40).

    The paper calls Q positive definite; with massless wheels its rows and
    columns phi_l, phi_r vanish, so it is only positive semi-definite.  Holds if
    Q is PSD at every sample and its null space is spanned by the coordinates
    ``null_coordinates`` (rows/columns identically zero, the rest definite).
    """
    M = _model(model)
    Q = sp.Matrix(M.Q)
    names = [s.name for s in M.q]
    zero = [i for i in range(Q.shape[0])
            if all(sp.expand(Q[i, j]) == 0 and sp.expand(Q[j, i]) == 0 for j in range(Q.shape[1]))]
    zero_names = [names[i] for i in zero]
    rest = [i for i in range(Q.shape[0]) if i not in zero]
    Qrest = Q.extract(rest, rest)
    worst_min, worst_abs, worst_ratio, worst_asym = np.inf, np.inf, np.inf, 0.0
    for Qv, Qr in evaluate(M, [Q, Qrest], samples, seed):
        worst_asym = max(worst_asym, _max_abs(Qv - Qv.T) / max(1.0, _max_abs(Qv)))
        eig = np.linalg.eigvalsh((Qv + Qv.T) / 2)
        scale = max(abs(eig[-1]), 1e-300)
        worst_min = min(worst_min, float(eig[0]) / scale)
        worst_abs = min(worst_abs, float(eig[0]))
        if Qr.size:
            eig_r = np.linalg.eigvalsh((Qr + Qr.T) / 2)
            worst_ratio = min(worst_ratio, float(eig_r[0]) / max(abs(eig_r[-1]), 1e-300))
    psd = worst_min >= -DEF_RTOL and worst_asym <= RTOL
    rest_pd = worst_ratio > DEF_RTOL
    null_ok = set(zero_names) == set(null_coordinates)
    holds = bool(psd and rest_pd and null_ok)
    parts = []
    if zero_names:
        parts.append(f"rows/columns {', '.join(zero_names)} of Q are identically zero (symbolic)")
    else:
        parts.append("no row/column of Q vanishes identically")
    parts.append(
        f"Q restricted to ({', '.join(names[i] for i in rest)}) has min lambda_min/lambda_max "
        f"{worst_ratio:.3g} over {samples} samples"
    )
    if psd and rest_pd:
        if zero_names:
            parts.append(
                f"so Q is positive SEMI-definite with null space span({', '.join(zero_names)}) "
                "(the paper's 'positive definite' holds only off the wheel coordinates; "
                "Q is also singular where cos q2 = 0, link 2 vertical, q1 inertia-free)"
            )
        else:
            parts.append("so Q is positive definite")
    if not psd:
        parts.append(f"Q has a negative eigenvalue (min lambda/lambda_max = {worst_min:.3g})")
    if worst_asym > RTOL:
        parts.append(f"Q is not symmetric (relative asymmetry {worst_asym:.3g})")
    if not null_ok:
        parts.append(
            f"expected null space span({', '.join(null_coordinates)}), "
            f"found span({', '.join(zero_names) or 'nothing'})"
            + ("" if rest_pd else " plus directions among the other coordinates")
        )
    return CheckResult(
        "Q positive semi-definite, null in phi_l, phi_r", "(1), (40)", holds, "numeric",
        max(0.0, -worst_abs), samples, "; ".join(parts),
    )


def check_platform_inertia_definite(
    model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0
) -> CheckResult:
    """G^T Q_v G > 0, the platform inertia in auxiliary velocities, (10)."""
    M = _model(model)
    n = M.G.shape[0]
    Qv = sp.Matrix(M.Q)[:n, :n]
    return _definite("G^T Q_v G positive definite", "(10)", M, M.G.T * Qv * M.G, samples, seed,
                     "G^T Q_v G")


def check_M1_definite(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """M1 > 0, the inertia in linearizing coordinates, (13)-(14)."""
    M = _model(model)
    return _definite("M1 positive definite", "(13)-(14)", M, M.M1, samples, seed, "M1")


def check_ML_definite(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """M_L > 0, the reduced inertia, (21) and the Lyapunov function (27)."""
    M = _model(model)
    return _definite("M_L positive definite", "(21), (27)", M, M.ML, samples, seed, "M_L")


def check_AG_zero(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """A G = 0: G spans the kernel of the Pfaffian matrix, (9)."""
    M = _model(model)
    return dataclasses.replace(
        _identity("A G = 0", "(9)", M, M.A * M.G, [M.A, M.G], samples, seed, "A G == 0"),
        by_construction=BY_CONSTRUCTION["A G = 0"])


def check_dhGR_identity(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """(dh/dq_m) G R = I: R inverts the decoupling matrix, (12)."""
    M = _model(model)
    k = M.R.shape[1]
    res = M.dh * M.G * M.R - sp.eye(k)
    return _identity("(dh/dq_m) G R = I", "(12)", M, res, [M.dh, M.G, M.R], samples, seed,
                     "(dh/dq_m) G R - I == 0")


def check_euler_lagrange(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """Q ddq + C dq + D = d/dt dT/d(dq) - dT/dq + dV/dq, the left side of (1)."""
    M = _model(model)
    Tk, V = M.kinetic, M.potential
    p = sp.Matrix([Tk.diff(v) for v in M.dq])
    dp = _time_derivative(p, M.q, M.dq) + _time_derivative(p, M.dq, M.ddq)
    lagrange = dp - sp.Matrix([Tk.diff(c) for c in M.q]) + sp.Matrix([V.diff(c) for c in M.q])
    model_side = M.Q * M.ddq + M.C * M.dq + M.D
    return _identity(
        "Q ddq + C dq + D = Euler-Lagrange of T - V", "(1), (41)", M, model_side - lagrange,
        [M.Q * M.ddq, M.C * M.dq, M.D], samples, seed,
        "Q ddq + C dq + D - (d/dt dT/ddq - dT/dq + dV/dq) == 0",
    )


def check_Q_skew(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """Q_dot - 2C skew-symmetric, Q_dot = sum_i dQ/dq_i dq_i, (1)."""
    M = _model(model)
    return _skew("Q_dot - 2C skew-symmetric", "(1)", M, M.Q, M.C, M.dq, samples, seed,
                 "(Q_dot - 2C) + (Q_dot - 2C)^T == 0")


def check_M1_skew(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """M1_dot - 2 C1 skew-symmetric, M1_dot along q_dot = T w_dot, (13)-(14)."""
    M = _model(model)
    return _skew("M1_dot - 2 C1 skew-symmetric", "(13)-(14)", M, M.M1, M.C1, M.T * M.dw,
                 samples, seed, "(M1_dot - 2C1) + (M1_dot - 2C1)^T == 0, q_dot = T w_dot")


def check_ML_skew(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """M_L_dot - 2 C_L skew-symmetric, M_L_dot along q_dot = T w_dot, used in (39)."""
    M = _model(model)
    return _skew("M_L_dot - 2 C_L skew-symmetric", "(21), (39)", M, M.ML, M.CL, M.T * M.dw,
                 samples, seed, "(M_L_dot - 2C_L) + (M_L_dot - 2C_L)^T == 0, q_dot = T w_dot")


def check_tangent_orthogonal(
    model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0
) -> CheckResult:
    """L^T J_w^T = 0: the tangent basis annihilates the constraint forces, (18)."""
    M = _model(model)
    return dataclasses.replace(
        _identity("L^T J_w^T = 0", "(18)", M, M.L.T * M.Jw.T, [M.L, M.Jw], samples, seed,
                  "L^T J_w^T == 0"), by_construction=BY_CONSTRUCTION["L^T J_w^T = 0"])


# =============================================================== the software's objects
def _software(model, numeric):
    """The numeric model whose generated functions the software runs (default: the one
    generated for ``model``'s derivation inputs)."""
    if numeric is not None:
        return numeric
    from ..derivation.numeric import NumericModel

    return NumericModel(inputs=model.inputs)


def _arrays(model, point: dict[sp.Symbol, float]) -> dict[str, np.ndarray]:
    """A sampled point as the argument vectors of the generated functions."""
    return {group: np.array([point[s] for s in syms], dtype=float)
            for group, syms in _symbol_groups(model)}


def force_law_callees(numeric) -> tuple:
    """(casadi model, z_m1): what the force block's law is built from to compute Z M1 of
    (23) -- the CasADi Function of the generated model's ``force`` bundle
    (``casadi_model(numeric).functions["force"]``, :mod:`posforce.derivation.symbolic`)
    and :func:`posforce.blocks.force.z_m1` -- the lookups
    :func:`posforce.blocks.force.force_law_function` makes while a block is built, so a
    mutant installed there is in every force block built afterwards (the checks' own,
    :func:`force_block`, included)."""
    from ..blocks import force
    from ..derivation.symbolic import casadi_model

    return casadi_model(numeric), force.z_m1


def force_block(numeric, force=None):
    """The force block whose law the Z checks evaluate: ``force`` as given (a block of a
    diagram, the ``control.nlsys`` of :func:`posforce.blocks.force.force_controller`),
    else one built for ``numeric`` by that constructor (what
    :func:`posforce.simulation.diagram.build_diagram` calls; exact loop, non-adaptive,
    gains zero).  Built at each call, so a mutant installed where the constructor looks
    (the model's CasADi Functions, :func:`posforce.blocks.force.z_m1`:
    :func:`force_law_callees`) is in it."""
    if force is not None:
        return force
    from ..blocks.force import force_controller

    k = len(numeric.inputs.constraint)
    return force_controller(numeric, np.zeros((k, k)), np.zeros((4, 4)), np.zeros((4, 4)))


def _port_indices(labels: Sequence[str]) -> dict[str, list[int]]:
    """The input indices of each vector port, from labels ``name[i]``."""
    out: dict[str, list[int]] = {}
    for n, label in enumerate(labels):
        out.setdefault(label.split("[", 1)[0], []).append(n)
    return out


def _force_block_z_m1(model, numeric, extra: Sequence[sp.MatrixBase], samples: int,
                      seed: int, force=None):
    """At the sampled points: Z M1 from the force block's own law (the ``casadi.Function``
    ``force.law.out`` that the block's output function, python-control's evaluation of
    the diagram and the engine's composed right-hand side call), and the symbolic
    ``extra`` matrices.

    The law (26) is evaluated with K_f = K0 = K1 = 0, lambda_d = 0 and every other
    input zero but q (and a_hat = the sampled unknowns, for an adaptive block): then
    u_f = Z M1 ddw_d, so column j of Z M1 is u_f at ddw_d = e_j.  ``force.law.out`` is
    looked up at each call, so a mutant installed there is what the check meets.

    Returns (list of (Z M1, *extra values), error text or None).
    """
    from ..blocks.force import PREFIX

    software = _software(model, numeric)
    block = force_block(software, force)
    law = block.law
    ports = _port_indices(block.input_labels)
    params = dict(block.params)
    for name in ("force_Kf", "force_K0", "force_K1"):
        params[name] = np.zeros_like(np.asarray(params[name], dtype=float))
    nw = model.Jw.shape[1]
    unknown = list(software.unknown_index)
    points = sample_points(model, samples, seed)
    values = evaluate(model, list(extra), samples, seed)
    x = np.zeros(0)
    out = []
    for point, ex in zip(points, values, strict=True):
        a = _arrays(model, point)
        params[PREFIX + "model_p"] = a["p"]
        theta = law.layout.flat(params)
        u = np.zeros(len(block.input_labels))
        u[ports["q"]] = a["q"]
        if "a_hat" in ports:
            u[ports["a_hat"]] = a["p"][unknown]
        columns = []
        try:
            for j in range(nw):
                uj = u.copy()
                uj[ports["ddw_d"][j]] = 1.0
                columns.append(np.asarray(law.out(0.0, x, uj, theta), dtype=float).ravel())
        except (ArithmeticError, RuntimeError) as exc:
            # a numeric failure of the law (CasADi's evaluation errors are RuntimeError)
            # fails the check; anything else is a programming error and surfaces
            first = (str(exc).splitlines() or [""])[0]
            return [], f"the force block's Z M1 cannot be evaluated: {type(exc).__name__}: {first}"
        ZM1 = np.column_stack(columns)
        if not np.all(np.isfinite(ZM1)):
            return [], "the force block's Z M1 is not finite at a sampled point"
        out.append((ZM1, *ex))
    return out, None


#: how the Z checks name the object they evaluate
_Z_SOURCE = ("Z M1 from the force block's law (force.law.out, the casadi.Function the "
             "diagram's evaluation and the engine call)")


def check_Z_inverse(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0,
                    numeric=None, force=None) -> CheckResult:
    """Z J_w^T = I, (23), for the Z M1 the force block computes.

    Z M1 comes from the software's own path: the force block's law, the
    ``casadi.Function`` the diagram's evaluation and the engine call (:func:`force_block`,
    ``force`` a diagram's force block or, default, one built by
    :func:`posforce.blocks.force.force_controller`; its M1 and J_w come from the model's
    CasADi Function ``force``, its Z M1 from :func:`posforce.blocks.force.z_m1`:
    :func:`force_law_callees`).  Z = (Z M1) M1^-1 and J_w are then
    taken from the derivation (the symbolic M1, J_w), so a wrong M1 or J_w inside
    the force block's Z, or a wrong formula in ``z_m1``, makes the residual nonzero.
    """
    M = _model(model)
    values, error = _force_block_z_m1(M, numeric, [M.M1, M.Jw], samples, seed, force)
    name, eq = "Z J_w^T = I (the force block's Z M1)", "(23)"
    if error:
        return CheckResult(name, eq, False, "numeric", float("inf"), samples, error)
    worst = 0.0
    for ZM1, M1, Jw in values:
        k = Jw.shape[0]
        if ZM1.shape != Jw.shape:
            return CheckResult(name, eq, False, "numeric", float("inf"), samples,
                               f"the force block's Z M1 is {ZM1.shape}, J_w is {Jw.shape}")
        Z = np.linalg.solve(M1.T, ZM1.T).T  # (Z M1) M1^-1
        worst = max(worst, _max_abs(Z @ Jw.T - np.eye(k)))
    holds = bool(worst <= RTOL)
    detail = (f"{_Z_SOURCE}, M1 and J_w from the derivation; max |Z J_w^T - I| = "
              f"{worst:.3g} over {samples} samples")
    return CheckResult(name, eq, holds, "numeric", worst, samples, detail)


def check_Z_annihilates_tangent(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0,
                                numeric=None, force=None) -> CheckResult:
    """Z M1 L = 0, (23), (33), for the Z M1 the force block computes (as
    :func:`check_Z_inverse`).

    Tells the inertia-weighted Z of (23) from the other left inverses of J_w^T (e.g.
    the unweighted (J_w J_w^T)^-1 J_w, whose Z M1 is (J_w J_w^T)^-1 J_w M1), which
    also pass Z J_w^T = I.  It does NOT see a wrong M1 inside the Z: any
    (J_w X J_w^T)^-1 J_w is annihilated by L, because J_w L = 0 (the identity
    L^T J_w^T = 0, checked on its own); that is Z J_w^T = I's job.
    """
    M = _model(model)
    values, error = _force_block_z_m1(M, numeric, [M.L], samples, seed, force)
    name, eq = "Z M1 L = 0 (the force block's Z M1)", "(23), (33)"
    if error:
        return CheckResult(name, eq, False, "numeric", float("inf"), samples, error)
    worst_abs, worst_rel = 0.0, 0.0
    for ZM1, L in values:
        if ZM1.shape[1] != L.shape[0]:
            return CheckResult(name, eq, False, "numeric", float("inf"), samples,
                               f"the force block's Z M1 is {ZM1.shape}, L is {L.shape}")
        r = _max_abs(ZM1 @ L)
        worst_abs = max(worst_abs, r)
        worst_rel = max(worst_rel, r / max(1.0, _max_abs(ZM1) * _max_abs(L)))
    holds = bool(worst_rel <= RTOL)
    detail = (f"{_Z_SOURCE}, L from the derivation; max |Z M1 L| = {worst_abs:.3g}, "
              f"relative {worst_rel:.3g} over {samples} samples (does not see a wrong M1 "
              "inside Z: J_w L = 0 already annihilates any (J_w X J_w^T)^-1 J_w)")
    return CheckResult(name, eq, holds, "numeric", worst_abs, samples, detail)


def _bundle_arguments(args, a: dict[str, np.ndarray]) -> list[np.ndarray]:
    return [a[name] for name, _ in args]


def casadi_functions(numeric) -> list[str]:
    """The bundles of the generated model as CasADi Functions
    (:mod:`posforce.derivation.symbolic`): what the blocks' laws are built from."""
    from ..derivation.symbolic import casadi_model

    return casadi_model(numeric).names


def check_generated_matches_symbolic(model=None, samples: int = DEFAULT_SAMPLES // 4,
                                     seed: int = 0, numeric=None) -> CheckResult:
    """Every generated numeric function equals the symbolic matrices it stands for.

    The generated functions (the module of ``numeric``, default: the one generated for
    ``model``'s inputs) are called at random points and compared, output by output,
    with the matrices of :func:`posforce.derivation.bundles.bundles` of ``model``
    evaluated by ``sympy.lambdify``: the list-returning ``fn.<bundle>`` (the Python
    API, the verification) and the same bundle as a CasADi Function, what the blocks'
    laws are built from (:func:`casadi_functions`, ``casadi_model(numeric).functions``,
    looked up at call time).  This carries the identities proven on the symbolic model over
    to the code that runs (a stale cache, a codegen slip, a tampered file).
    """
    from ..derivation.bundles import bundles
    from ..derivation.symbolic import casadi_model

    M = _model(model)
    software = _software(M, numeric)
    fn, cm = software.fn, casadi_model(software)
    into = set(casadi_functions(software))
    spec = bundles(M)
    points = sample_points(M, samples, seed)
    worst_rel, worst_abs, where = 0.0, 0.0, ""
    n_outputs = 0
    name = "generated functions = symbolic matrices"

    def failed(text: str) -> CheckResult:
        return CheckResult(name, "(1)-(48)", False, "numeric", float("inf"), samples, text)

    for bname, (args, outputs) in spec.items():
        syms = [s for _, ss in args for s in ss]
        mats = [sp.Matrix(o[1]) for o in outputs]
        f_sym = sp.lambdify(syms, mats, modules="numpy", cse=True)
        variants = [(bname, getattr(fn, bname), False)]
        if bname in into:
            variants.append((f"casadi.{bname}", cm.function(bname), True))
        n_outputs += len(outputs)
        for point in points:
            a = _arrays(M, point)
            vec = _bundle_arguments(args, a)
            flat = [float(x) for v in vec for x in v]
            want = f_sym(*flat)
            for label, f_gen, writes in variants:
                try:
                    if writes:
                        res = f_gen(*vec)
                        got = [np.asarray(r) for r in (res if isinstance(res, (list, tuple))
                                                       else [res])]
                    else:
                        got = f_gen(*vec)
                except (ArithmeticError, ValueError, TypeError, RuntimeError) as exc:
                    return failed(f"{label}: {type(exc).__name__}: {exc}")
                for (oname, *_), g, w, m in zip(outputs, got, want, mats, strict=True):
                    w = np.asarray(w, dtype=float).reshape(m.shape)
                    g = np.asarray(g, dtype=float)
                    if g.size != w.size:
                        return failed(f"{label}.{oname}: shape {g.shape}, symbolic {m.shape}")
                    err = _max_abs(g.reshape(w.shape) - w)
                    rel = err / max(1.0, _max_abs(w))
                    if not np.isfinite(rel):
                        rel = np.inf
                    if rel > worst_rel:
                        worst_rel, worst_abs, where = rel, err, f"{label}.{oname}"
    holds = bool(worst_rel <= RTOL)
    detail = (f"{n_outputs} outputs of {len(spec)} generated functions and of the "
              f"{len(into)} CasADi Functions the blocks' laws are built from"
              f" at {samples} random points: max |generated - symbolic| relative "
              f"{worst_rel:.3g}"
              + (f" (at {where}, absolute {worst_abs:.3g})" if where else "")
              + f", tolerance {RTOL:g}")
    return CheckResult(name, "(1)-(48)", holds, "numeric", worst_abs, samples, detail)


def check_regressor(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """M_L zr_dd + C_L zr_d + D_L == known + Y a, known and Y free of a, (35)."""
    M = _model(model)
    zr_d, zr_dd = _zr_symbols(M)
    a = sp.Matrix(list(M.unknowns))
    tau = M.ML * zr_dd + M.CL * zr_d + M.DL
    res = tau - (M.known + M.Y * a)
    hidden = sorted(
        {s.name for s in (M.known.free_symbols | M.Y.free_symbols) & set(M.unknowns)}
    )
    extra = f"known part / Y depend on the unknowns {', '.join(hidden)}" if hidden else None
    return dataclasses.replace(_identity(
        "M_L zr_dd + C_L zr_d + D_L = known + Y a", "(25), (35)", M, res,
        [M.ML * zr_dd, M.CL * zr_d, M.DL], samples, seed,
        f"residual == 0 with a = ({', '.join(s.name for s in M.unknowns)})", extra,
    ), by_construction=BY_CONSTRUCTION["regressor"])


def check_power_balance(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> CheckResult:
    """d/dt (T + V) = dq^T (Q ddq + C dq + D) (= dq^T B u unconstrained), (1)-(2)."""
    M = _model(model)
    E = M.kinetic + M.potential
    dE = sum((M.kinetic.diff(v) * acc for v, acc in zip(M.dq, M.ddq, strict=True)), sp.S.Zero)
    dE += sum((E.diff(c) * v for c, v in zip(M.q, M.dq, strict=True)), sp.S.Zero)
    power = (M.dq.T * (M.Q * M.ddq + M.C * M.dq + M.D))[0]
    return _identity(
        "power balance d(T+V)/dt = dq^T(Q ddq + C dq + D)", "(1)-(2)", M,
        sp.Matrix([dE - power]),
        [sp.Matrix([dE]), M.dq.T * M.Q * M.ddq, M.dq.T * M.C * M.dq, M.dq.T * M.D],
        samples, seed, "d(T+V)/dt - dq^T(Q ddq + C dq + D) == 0",
    )


#: every check, in the order of the paper
CHECKS: tuple[Callable[..., CheckResult], ...] = (
    check_Q_symmetric,
    check_Q_semidefinite,
    check_euler_lagrange,
    check_Q_skew,
    check_power_balance,
    check_AG_zero,
    check_platform_inertia_definite,
    check_dhGR_identity,
    check_M1_definite,
    check_M1_skew,
    check_tangent_orthogonal,
    check_ML_definite,
    check_ML_skew,
    check_Z_inverse,
    check_Z_annihilates_tangent,
    check_regressor,
    check_generated_matches_symbolic,
)


def run_all(model=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> list[CheckResult]:
    """Every identity on ``model`` (default: the derived symbolic model)."""
    M = _model(model)
    return [check(M, samples=samples, seed=seed) for check in CHECKS]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m verification.identities",
        description="Check the identities of the paper's model on the derived model.",
    )
    parser.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                        help="random points per numeric check")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampled points")
    parser.add_argument("--verbose", "-v", action="store_true", help="print every detail")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    results = run_all(samples=args.samples, seed=args.seed)
    print(format_results(results))
    if args.verbose:
        print()
        for r in results:
            print(f"{r.name} {r.equation}: {r.detail}")
    print(f"({time.perf_counter() - start:.1f} s)")
    return 0 if all_hold(results) else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""The paper's printed equations of section 5 (and its other testable statements)
compared with the first-principles derivation, entry by entry.

Equivalence is decided numerically: ``printed - derived`` evaluated at several
random points (random positive parameters, random angles and velocities, with
a = m2 l2 / 2 and b = m2 l2^2 / 3 substituted).  Where an entry differs, a
bounded search looks for a SIMPLE CORRECTION that reconciles the print with
the derivation and names it in text:

(a) symbol typos (capital L -> l, R -> r);
(b) a swapped angle inside one trig factor of one term (theta <-> theta + q1 <-> q1);
(c) a missing or an extra term (the difference, expanded and trig-simplified on
    that small entry only, is a single monomial);
(d) a sign flip of one additive term or of the whole entry;
(e) for R (46): the matrix of the other auxiliary basis eta = (v, omega);
plus a missing factor in one term and, failing everything, a term-by-term
account of the difference.  Each candidate is tested numerically, so the
search is fast and never claims an agreement the numbers do not support.

``run_paper_check()`` returns :class:`Row` records; ``format_table`` and
``summary`` render them.  The derivation is not edited here: where it is the
print that is wrong, the row says "differs" and carries the correction.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass

import numpy as np
import sympy as sp

from ..derivation import paper, robot
from ..derivation.lagrange import time_derivative

AGREES = "agrees"
DIFFERS = "differs"

_N_POINTS = 4
_RTOL = 1e-8
_SEED = 20240517


@dataclass(frozen=True)
class Row:
    """One comparison: a printed entry or statement against the derivation."""

    equation: str
    entry: str
    printed: str
    derived: str
    verdict: str
    correction: str | None = None

    def as_dict(self) -> dict:
        """Exactly the keys equation, entry, printed, derived, verdict, correction."""
        return asdict(self)


# ====================================================================== notation
_ANGLES = (robot.theta, robot.q1, robot.theta + robot.q1)
_SHORT = {
    sp.cos(robot.theta): sp.Symbol("c0"), sp.sin(robot.theta): sp.Symbol("s0"),
    sp.cos(robot.q1): sp.Symbol("c1"), sp.sin(robot.q1): sp.Symbol("s1"),
    sp.cos(robot.q2): sp.Symbol("c2"), sp.sin(robot.q2): sp.Symbol("s2"),
    sp.cos(robot.theta + robot.q1): sp.Symbol("c01"),
    sp.sin(robot.theta + robot.q1): sp.Symbol("s01"),
}
_PRINT_ATOMS = set(_SHORT)
#: factors a term may be missing (correction search)
_FACTORS = tuple(_SHORT) + (robot.a, robot.b, robot.d)


def short(expr) -> str:
    """An expression in the paper's notation (c0 = cos(theta), s01 = sin(theta+q1), ...)."""
    if isinstance(expr, str):
        return expr
    return sp.sstr(sp.sympify(expr).xreplace(_SHORT))


def _to_lumped(expr: sp.Expr) -> sp.Expr:
    """Write m2 l2^2 as 3 b and m2 l2 as 2 a (the print mixes both notations)."""
    return sp.sympify(expr).subs(robot.m2 * robot.l2**2, 3 * robot.b).subs(
        robot.m2 * robot.l2, 2 * robot.a
    )


def _uses_print_atoms(expr: sp.Expr) -> bool:
    """True when every trig function in expr is one of c0, s0, c1, s1, c2, s2, c01, s01."""
    return all(f in _PRINT_ATOMS for f in expr.atoms(sp.sin, sp.cos))


_SYM = {f: sp.Dummy(str(v)) for f, v in _SHORT.items()}
_UNSYM = {v: k for k, v in _SYM.items()}
#: (cos, sin) pairs of the print's atoms, for sin^2 + cos^2 = 1
_PAIRS = [(_SYM[sp.cos(x)], _SYM[sp.sin(x)])
          for x in (robot.theta, robot.q1, robot.q2, robot.theta + robot.q1)]


def _pythagorean(expr: sp.Expr, base: bool) -> sp.Expr | None:
    """Normal form modulo sin^2 + cos^2 = 1, in the print's atoms (base=False) or in the
    single angles theta, q1, q2 (base=True, fully canonical).  None if not polynomial."""
    ex = sp.expand(sp.expand_trig(expr)) if base else sp.expand(expr)
    num, den = sp.fraction(sp.together(ex.xreplace(_SYM)))
    if num.atoms(sp.sin, sp.cos) or den.atoms(sp.sin, sp.cos):
        return None
    out = []
    for part in (num, den):
        present = part.free_symbols
        rels, gens = [], []
        for c, s_ in _PAIRS:
            if c in present or s_ in present:
                rels.append(s_**2 + c**2 - 1)
                gens.append(s_)
        gens += [c for c, s_ in _PAIRS if c in present or s_ in present]
        if rels:
            part = sp.reduced(part, rels, *gens, order="lex")[1]
        out.append(sp.expand(part))
    return sp.cancel(out[0] / out[1]).xreplace(_UNSYM) if out[1] != 1 else out[0].xreplace(
        _UNSYM)


def simplify_small(expr: sp.Expr) -> sp.Expr:
    """Expanded, and reduced modulo sin^2 + cos^2 = 1 (polynomial division, fast).

    Of the expanded form, the normal form in the print's atoms and the normal form
    in the single angles, the one with the fewest operations is returned.
    """
    ex = sp.expand(_to_lumped(expr))
    if ex == 0:
        return ex
    cands = [ex]
    for base in (False, True):
        try:
            red = _pythagorean(ex, base)
        except (sp.PolynomialError, sp.CoercionFailed, ValueError):  # pragma: no cover
            red = None
        if red is not None:
            if red == 0:
                return sp.S.Zero
            cands.append(red)
    print_form = [c for c in cands if _uses_print_atoms(c)]
    pool = print_form or cands
    return min(pool, key=lambda c: (sp.count_ops(c), len(sp.Add.make_args(c))))


def display(expr) -> str:
    """A derived expression, simplified when small, in the paper's notation."""
    return short(simplify_small(expr))


# ====================================================================== numerics
class _Evaluator:
    """Values of expressions at fixed random points (vectorised over the points)."""

    def __init__(self, n_points: int = _N_POINTS, seed: int = _SEED):
        rng = np.random.default_rng(seed)
        positive = list(robot.PARAMS.values()) + [paper.L_print, paper.R_print]
        angles = list(robot.q)
        velocities = list(robot.dq) + list(sp.symbols("dxi1 dxi2 dq1 dq2 eta1 eta2", real=True))
        self.points: list[dict] = []
        for _ in range(n_points):
            pt = {s: sp.Float(rng.uniform(0.5, 2.0)) for s in positive}
            pt.update({s: sp.Float(rng.uniform(-math.pi, math.pi)) for s in angles})
            pt.update({s: sp.Float(rng.uniform(-2.0, 2.0)) for s in velocities})
            lumped = {k: v.xreplace(pt) for k, v in robot.LUMPED.items()}
            pt.update(lumped)
            self.points.append(pt)
        self._cache: dict = {}

    def vals(self, expr) -> np.ndarray:
        expr = sp.sympify(expr)
        hit = self._cache.get(expr)
        if hit is not None:
            return hit
        out = []
        for pt in self.points:
            v = expr.xreplace(pt)
            try:
                out.append(complex(v))
            except TypeError as exc:
                names = sorted(s.name for s in v.free_symbols)
                raise ValueError(f"cannot evaluate {expr}: free symbols {names}") from exc
        arr = np.array(out)
        self._cache[expr] = arr
        return arr

    @staticmethod
    def close(u: np.ndarray, v: np.ndarray) -> bool:
        scale = 1.0 + np.abs(u) + np.abs(v)
        return bool(np.all(np.abs(u - v) <= _RTOL * scale))

    def equivalent(self, p, q) -> bool:
        return self.close(self.vals(p), self.vals(q))


# ====================================================================== corrections
def _terms(expr: sp.Expr) -> list[sp.Expr]:
    """Additive terms as printed (top-level) and after expansion, without repeats."""
    seen, out = set(), []
    for t in list(sp.Add.make_args(expr)) + list(sp.Add.make_args(sp.expand(expr))):
        if t not in seen and t != 0:
            seen.add(t)
            out.append(t)
    return out


def _swaps(term: sp.Expr) -> Iterable[tuple[sp.Expr, str]]:
    """The term with one trig factor's angle replaced (theta, q1, theta+q1)."""
    for f in sorted(term.atoms(sp.sin, sp.cos), key=sp.default_sort_key):
        if f.args[0] not in _ANGLES:
            continue
        for alt in _ANGLES:
            if alt == f.args[0]:
                continue
            g = f.func(alt)
            yield term.xreplace({f: g}), f"{short(f)} -> {short(g)}"


def find_correction(printed: sp.Expr, derived: sp.Expr, ev: _Evaluator | None = None,
                    max_terms: int = 24) -> str:
    """Text naming a simple correction that turns ``printed`` into ``derived``.

    Tried in order: symbol typos (L -> l, R -> r), whole-entry sign, one
    term's sign, an extra term, a swapped angle in one trig factor of one term,
    a missing term (single monomial difference), a missing factor in one term,
    a swapped angle plus a missing factor; failing all, a term-by-term account
    of ``derived - printed``.  Every candidate is checked numerically.
    """
    ev = ev or _Evaluator()
    printed, derived = sp.sympify(printed), sp.sympify(derived)
    target = ev.vals(derived)
    prefix = ""
    typos = {s: t for s, t in ((paper.L_print, robot.l), (paper.R_print, robot.r))
             if s in printed.free_symbols}
    if typos:
        printed = printed.xreplace(typos)
        prefix = "symbol typo " + ", ".join(f"{s} -> {t}" for s, t in typos.items())
        if ev.close(ev.vals(printed), target):
            return prefix
        prefix += "; then "

    def ok(values) -> bool:
        return ev.close(values, target)

    P = ev.vals(printed)
    if ok(-P):
        return prefix + "sign flip of the whole entry"
    terms = _terms(printed)[:max_terms]
    tv = [ev.vals(t) for t in terms]
    for t, v in zip(terms, tv, strict=True):
        if ok(P - 2 * v):
            return prefix + f"sign flip of the term {short(t)}"
    for t, v in zip(terms, tv, strict=True):
        if ok(P - v):
            return prefix + f"extra term {short(t)} (delete it)"
    for t, v in zip(terms, tv, strict=True):
        for t2, what in _swaps(t):
            if ok(P - v + ev.vals(t2)):
                return prefix + f"swapped angle in the term {short(t)}: {what}"
    diff = simplify_small(derived - printed)
    if diff != 0 and not isinstance(diff, sp.Add) and _uses_print_atoms(diff):
        sign = "" if str(diff).startswith("-") else "+"
        return prefix + f"missing term {sign}{short(diff)}"
    for t, v in zip(terms, tv, strict=True):
        for f in _FACTORS:
            if f.is_Symbol and f in t.free_symbols:
                continue
            if ok(P - v + ev.vals(t * f)):
                return prefix + f"missing factor {short(f)} in the term {short(t)}"
    if len(terms) <= 8:
        for t, v in zip(terms, tv, strict=True):
            for t2, what in _swaps(t):
                for f in _FACTORS:
                    if ok(P - v + ev.vals(t2 * f)):
                        return prefix + (
                            f"in the term {short(t)}: swapped angle {what} "
                            f"and missing factor {short(f)}"
                        )
    return prefix + _account(printed, derived, ev)


def _common_factor_note(extra: list[sp.Expr], terms: list[sp.Expr], derived: sp.Expr) -> str:
    """', i.e. every term in m1*l1' when the extra terms are exactly those with some symbols."""
    common = set.intersection(*(t.free_symbols for t in extra)) - sp.sympify(derived).free_symbols
    if not common:
        return ""
    others = [t for t in terms if t not in extra]
    if any(common & t.free_symbols for t in others):
        return ""
    names = "*".join(sorted(s.name for s in common))
    return f", i.e. every term in {names}"


def _account(printed: sp.Expr, derived: sp.Expr, ev: _Evaluator, max_terms: int = 24,
             max_subset: int = 3) -> str:
    """Describe derived - printed as extra and missing terms (no single correction).

    First: is the print the derived entry plus up to ``max_subset`` of its own
    (expanded) terms?  Then: the simplified difference term by term, each
    either the negative of a printed term (extra) or a missing term.
    """
    terms = list(sp.Add.make_args(sp.expand(printed)))[:max_terms]
    tv = [ev.vals(t) for t in terms]
    P, target = ev.vals(printed), ev.vals(derived)
    for k in range(2, max_subset + 1):
        for sub in itertools.combinations(range(len(terms)), k):
            if ev.close(P - sum(tv[i] for i in sub), target):
                text = "extra terms " + ", ".join(short(terms[i]) for i in sub) + " (delete them"
                return text + _common_factor_note([terms[i] for i in sub], terms, derived) + ")"
    diff = simplify_small(derived - printed)
    pieces = list(sp.Add.make_args(diff))
    if len(pieces) > 6:
        text = short(diff)
        if len(text) > 160:
            text = text[:157] + "..."
        return f"no simple correction found; derived - printed = {text}"
    missing, extra = [], []
    used: set[int] = set()
    for piece in pieces:
        pv = ev.vals(piece)
        match = next((i for i, v in enumerate(tv) if i not in used and ev.close(-pv, v)), None)
        if match is not None:
            used.add(match)
            extra.append(short(terms[match]))
        else:
            sign = "" if str(piece).startswith("-") else "+"
            missing.append(sign + short(piece))
    parts = []
    if missing:
        parts.append(("missing term " if len(missing) == 1 else "missing terms ")
                     + ", ".join(missing))
    if extra:
        parts.append(("extra term " if len(extra) == 1 else "extra terms ") + ", ".join(extra))
    return "no single simple correction; " + "; ".join(parts)


def compare(equation: str, entry: str, printed, derived, ev: _Evaluator | None = None,
            note: str | None = None) -> Row:
    """Compare one printed entry with the derived one (numeric equivalence test)."""
    ev = ev or _Evaluator()
    shown = short(printed)
    printed, derived = _to_lumped(printed), sp.sympify(derived)
    if ev.equivalent(printed, derived):
        return Row(equation, entry, shown, display(derived), AGREES, note)
    return Row(equation, entry, shown, display(derived), DIFFERS,
               find_correction(printed, derived, ev))


# ====================================================================== entry tables
def _derived_matrices(model) -> dict[str, sp.Matrix]:
    return {"40": model.Q, "41": model.C, "D": model.D, "42": model.A, "45": model.G,
            "46": model.R, "48": model.Jw}


def _matrix_rows(equation: str, printed: Mapping[str, sp.Expr], derived: sp.Matrix,
                 ev: _Evaluator) -> list[Row]:
    """Entry rows where printed or derived is nonzero, then one row for the printed zeros."""
    letter, rows, cols = paper.matrix_shape(equation)
    out, zeros_bad, n_zero = [], [], 0
    for i in range(rows):
        for j in range(cols):
            name = paper.entry_name(equation, i, j)
            p = sp.sympify(printed.get(name, 0))
            dd = derived[i, j]
            if dd != 0 and ev.equivalent(dd, 0):
                dd = simplify_small(dd)  # e.g. b (s^2 + c^2) - b
            if p == 0 and dd == 0:
                n_zero += 1
                continue
            if p == 0:
                zeros_bad.append(name)
            out.append(compare(equation, name, p, dd, ev))
    if n_zero or zeros_bad:
        verdict = DIFFERS if zeros_bad else AGREES
        corr = (f"printed zero where the derivation has a term: {', '.join(zeros_bad)}"
                if zeros_bad else None)
        out.append(Row(equation, f"{letter} zeros", f"{n_zero + len(zeros_bad)} printed zeros",
                       f"{n_zero} of them zero", verdict, corr))
    return out


def _coriolis_vector_rows(model, printed_C: sp.Matrix, ev: _Evaluator) -> list[Row]:
    """(f) C is not unique; the Coriolis vector C(q, dq) dq is. Compare it row by row."""
    pv = printed_C * model.dq
    dv = model.C * model.dq
    rows = []
    for k in range(len(model.dq)):
        p, dd = sp.expand(pv[k]), sp.expand(dv[k])
        if p == 0 and dd == 0:
            continue
        rows.append(compare("41", f"(C dq)_{k + 1}", p, dd, ev))
    return rows


def _nice_inverse(Rinv: sp.Matrix) -> sp.Matrix:
    """R = adj(R^-1) / det(R^-1), with the determinant reduced (for display only)."""
    det = simplify_small(Rinv.det())
    return Rinv.adjugate().applyfunc(lambda x: sp.factor(sp.cancel(sp.expand(x / det))))


def _R_rows(model, unicycle, printed: Mapping[str, sp.Expr], ev: _Evaluator) -> list[Row]:
    """(46) entrywise against the derived R of G (45)'s basis, and against eta = (v, omega)."""
    basis = "eta = (r dphi_r/2, r dphi_l/2)"
    text = ("R (46) belongs to the unicycle basis eta = (v, omega) (derived R of that basis: "
            "{u}), while G (45) uses " + basis)
    rows = []
    nice = _nice_inverse(model.Rinv)
    for i in range(2):
        for j in range(2):
            name = paper.entry_name("46", i, j)
            p = _to_lumped(printed[name])
            dd = model.R[i, j]
            shown = short(nice[i, j]) if ev.equivalent(nice[i, j], dd) else display(dd)
            if ev.equivalent(p, dd):
                rows.append(Row("46", name, short(p), shown, AGREES))
            elif ev.equivalent(p, unicycle.R[i, j]):
                rows.append(Row("46", name, short(p), shown, DIFFERS,
                                text.format(u=display(unicycle.R[i, j]))))
            else:
                rows.append(Row("46", name, short(p), shown, DIFFERS,
                                find_correction(p, dd, ev)))
    det_p = sp.sympify(printed["det R"])
    det_d = sp.simplify(model.R.det())
    det_u = sp.simplify(unicycle.R.det())
    if ev.equivalent(det_p, det_d):
        rows.append(Row("46", "det R", short(det_p), short(det_d), AGREES))
    else:
        corr = (f"det R = {short(det_d)} for G (45)'s basis {basis}"
                + (f"; the printed {short(det_p)} is det R of the unicycle basis eta = (v, omega)"
                   if ev.equivalent(det_p, det_u) else ""))
        rows.append(Row("46", "det R", short(det_p), short(det_d), DIFFERS, corr))
    return rows


# ====================================================================== numeric blocks
def _numeric(matrix: sp.Matrix, pt: dict) -> np.ndarray:
    return np.array(matrix.xreplace(pt).evalf(), dtype=float)


def _blocks(X: np.ndarray, n: int):
    return X[:n, :n], X[:n, n:], X[n:, :n], X[n:, n:]


def _close(u: np.ndarray, v: np.ndarray, rtol: float = _RTOL) -> tuple[bool, float]:
    err = float(np.max(np.abs(u - v))) if u.size else 0.0
    scale = 1.0 + max(float(np.max(np.abs(u))), float(np.max(np.abs(v)))) if u.size else 1.0
    return err <= rtol * scale, err


def _block_rows(equation: str, names: list[str], printed_text: list[str],
                derived_text: list[str], pairs: list[list[tuple[np.ndarray, np.ndarray]]],
                corrections: Mapping[int, tuple[str, list[tuple[np.ndarray, np.ndarray]]]]
                ) -> list[Row]:
    rows = []
    for k, name in enumerate(names):
        agree, errs = True, []
        for p, dd in pairs[k]:
            a_k, err = _close(p, dd)
            agree &= a_k
            errs.append(err)
        if agree:
            rows.append(Row(equation, name, printed_text[k], derived_text[k], AGREES))
            continue
        corr = f"no simple correction found (max |printed - derived| = {max(errs):.3g})"
        if k in corrections:
            text, cand = corrections[k]
            if all(_close(c, dd)[0] for c, dd in cand):
                corr = text
        rows.append(Row(equation, name, printed_text[k], derived_text[k], DIFFERS, corr))
    return rows


def _eq10_rows(model, ev: _Evaluator) -> list[Row]:
    """(10): blocks of the model in auxiliary velocities, T = blockdiag(G, I)."""
    n, p = model.n, model.p
    eta = sp.Matrix(sp.symbols("eta1 eta2", real=True))
    qdot = (model.G * eta).col_join(model.dq[n:, :])
    Gdot = time_derivative(model.G, model.q_m, model.G * eta)
    Cq = model.C.xreplace(dict(zip(model.dq, qdot, strict=True)))
    names = ["M block 11", "M block 12", "M block 21", "M block 22",
             "C block 11", "C block 12", "C block 21", "C block 22", "B"]
    ptxt = ["G^T Qv G", "G^T Qva", "Qav G", "Qa", "G^T (Cv G + Qv Gdot)", "G^T Cva",
            "Cav Gdot + Qav G", "Ca", "[[G^T B, 0], [0, I]]"]
    dtxt = ["T^T Q T (block 11), T = blockdiag(G, I)", "T^T Q T (block 12)",
            "T^T Q T (block 21)", "T^T Q T (block 22)",
            "T^T (C T + Q Tdot) (block 11)", "T^T (C T + Q Tdot) (block 12)",
            "T^T (C T + Q Tdot) (block 21) = Cav G + Qav Gdot",
            "T^T (C T + Q Tdot) (block 22)", "T^T [[B, 0], [0, I]]"]
    pairs = [[] for _ in names]
    cand21 = []
    for pt in ev.points:
        Q, C, G, Gd = (_numeric(X, pt) for X in (model.Q, Cq, model.G, Gdot))
        B = np.array(model.B, dtype=float)
        T = np.zeros((n + p, G.shape[1] + p))
        T[:n, :G.shape[1]] = G
        T[n:, G.shape[1]:] = np.eye(p)
        Td = np.zeros_like(T)
        Td[:n, :G.shape[1]] = Gd
        M10 = T.T @ Q @ T
        C10 = T.T @ (C @ T + Q @ Td)
        B10 = T.T @ np.array(model.Bfull, dtype=float)
        m = G.shape[1]
        Qv, Qva, Qav, Qa = _blocks(Q, n)
        Cv, Cva, Cav, Ca = _blocks(C, n)
        Mb, Cb = _blocks(M10, m), _blocks(C10, m)
        printed_blocks = [G.T @ Qv @ G, G.T @ Qva, Qav @ G, Qa,
                          G.T @ (Cv @ G + Qv @ Gd), G.T @ Cva, Cav @ Gd + Qav @ G, Ca]
        derived_blocks = list(Mb) + list(Cb)
        for k in range(8):
            pairs[k].append((printed_blocks[k], derived_blocks[k]))
        Bp = np.block([[G.T @ B, np.zeros((m, p))], [np.zeros((p, B.shape[1])), np.eye(p)]])
        pairs[8].append((Bp, B10))
        cand21.append((Cav @ G + Qav @ Gd, Cb[2]))
    corr = {6: ("G and Gdot swapped: the block is Cav G + Qav Gdot (from q_m_dd = G eta_dot "
                "+ Gdot eta)", cand21)}
    return _block_rows("10", names, ptxt, dtxt, pairs, corr)


def _eq14_rows(model, ev: _Evaluator) -> list[Row]:
    """(14): the printed block formulas, from the derived blocks, vs M.M1, M.C1, M.D1, M.B1."""
    n, p, m = model.n, model.p, model.m
    qdot = model.T * model.dw
    Cq = model.C.xreplace(dict(zip(model.dq, qdot, strict=True)))
    Gdot = time_derivative(model.G, model.q, qdot)
    Rdot = time_derivative(model.R, model.q, qdot)
    names = ["M1 block 11", "M1 block 12", "M1 block 21", "M1 block 22",
             "C1 block 11", "C1 block 12", "C1 block 21", "C1 block 22", "D1", "B1"]
    ptxt = ["R^T G^T Qv G R", "R^T G^T Qva", "Qav G R", "Qa",
            "R^T G^T [Cv G R + Qv (Gdot R + G Rdot)]", "R^T G^T Cva",
            "Cav G R + Qav (G Rdot + Gdot R)", "Ca", "(0, D_a)", "[[R^T G^T B, 0], [0, I]]"]
    dtxt = ["M1 = T^T Q T (block 11), T = blockdiag(G R, I)", "M1 (block 12)", "M1 (block 21)",
            "M1 (block 22)", "C1 = T^T (C T + Q Tdot) (block 11)", "C1 (block 12)",
            "C1 (block 21)", "C1 (block 22)", "D1 = T^T D", "B1 = T^T [[B, 0], [0, I]]"]
    pairs = [[] for _ in names]
    for pt in ev.points:
        Q, C, G, Gd, R, Rd = (_numeric(X, pt) for X in (model.Q, Cq, model.G, Gdot,
                                                         model.R, Rdot))
        D = _numeric(model.D, pt)
        B = np.array(model.B, dtype=float)
        M1, C1 = _numeric(model.M1, pt), _numeric(model.C1, pt)
        D1, B1 = _numeric(model.D1, pt), _numeric(model.B1, pt)
        Qv, Qva, Qav, Qa = _blocks(Q, n)
        Cv, Cva, Cav, Ca = _blocks(C, n)
        GR = G @ R
        printed_blocks = [GR.T @ Qv @ GR, GR.T @ Qva, Qav @ GR, Qa,
                          GR.T @ (Cv @ GR + Qv @ (Gd @ R + G @ Rd)), GR.T @ Cva,
                          Cav @ GR + Qav @ (G @ Rd + Gd @ R), Ca]
        derived_blocks = list(_blocks(M1, m)) + list(_blocks(C1, m))
        for k in range(8):
            pairs[k].append((printed_blocks[k], derived_blocks[k]))
        pairs[8].append((np.concatenate([np.zeros((m, 1)), D[n:]]), D1))
        B1p = np.block([[GR.T @ B, np.zeros((m, p))], [np.zeros((p, B.shape[1])), np.eye(p)]])
        pairs[9].append((B1p, B1))
    return _block_rows("14", names, ptxt, dtxt, pairs, {})


# ====================================================================== constrained dynamics
def _constraint_points(model, ev: _Evaluator, n_points: int = _N_POINTS, seed: int = _SEED + 1):
    """Random states ON the constraint l1 + l2 sin q2 = 0 (dq2 = 0), with l1 < l2."""
    rng = np.random.default_rng(seed)
    pts = []
    for base in ev.points[:n_points]:
        pt = dict(base)
        l2v = rng.uniform(1.0, 2.0)
        l1v = rng.uniform(0.2, 0.9) * l2v
        pt[robot.l1], pt[robot.l2] = sp.Float(l1v), sp.Float(l2v)
        pt[robot.q2] = sp.Float(math.asin(-l1v / l2v))
        pt.update({k: v.xreplace(pt) for k, v in robot.LUMPED.items()})
        dw = sp.symbols("dxi1 dxi2 dq1 dq2", real=True)
        pt[dw[3]] = sp.Float(0.0)
        pts.append(pt)
    return pts


def _constrained_solve(M1, C1w, D1, Jw, Jd_w, B1u):
    """[M1 -J^T; J 0] [wdd; lambda] = [B1 u - C1 w_d - D1; -Jdot w_d]."""
    k = Jw.shape[0]
    K = np.block([[M1, -Jw.T], [Jw, np.zeros((k, k))]])
    rhs = np.concatenate([B1u - C1w - D1, -Jd_w])
    sol = np.linalg.solve(K, rhs)
    return sol[: M1.shape[0]], sol[M1.shape[0]:]


def _constrained_rows(model, ev: _Evaluator) -> list[Row]:
    """(18), (19), (21), (22)-(23), (33)-(34)."""
    rows: list[Row] = []
    L, Jw = model.L, model.Jw
    # (18)
    LJ = (L.T * Jw.T).applyfunc(sp.simplify)
    zero = LJ.is_zero_matrix
    rows.append(Row("18", "L^T J_w^T", "0", "0 (3x1)" if zero else short(LJ.T),
                    AGREES if zero else DIFFERS, None if zero else "L^T J_w^T does not vanish"))
    Ldot_zero = model.Ldot.is_zero_matrix
    # (19)
    rows.append(Row(
        "19", "velocity term", "C1 zeta_d (C1 is 4x4, zeta_d has 3 entries)",
        "(M1 Ldot + C1 L) zeta_d" + (" = C1 L zeta_d (Ldot = 0)" if Ldot_zero else ""),
        DIFFERS,
        "ill-formed as printed: read C1 w_d = C1 L zeta_d, and add M1 Ldot zeta_d from "
        "w_dd = L zeta_dd + Ldot zeta_d" + (" (which vanishes here: Ldot = 0)" if Ldot_zero
                                            else " (nonzero here)")))
    # (21) C_L: printed L^T C1 read as L^T C1 L, vs derived L^T (M1 Ldot + C1 L)
    CL_print = L.T * model.C1 * L
    pts = _constraint_points(model, ev) + ev.points
    ok = all(_close(_numeric(CL_print, pt), _numeric(model.CL, pt))[0] for pt in pts)
    rows.append(Row(
        "21", "C_L", "L^T C1 (3x4; read as L^T C1 L)", "L^T (M1 Ldot + C1 L)",
        AGREES if ok else DIFFERS,
        ("agrees only because Ldot = 0 for this constraint (L constant); in general "
         "C_L = L^T (M1 Ldot + C1 L)") if ok and Ldot_zero else
        (None if ok else "C_L = L^T (M1 Ldot + C1 L): the printed formula omits L^T M1 Ldot")))
    rows.append(Row("21", "Ldot", "(omitted)", short(model.Ldot.T) if not Ldot_zero else "0",
                    AGREES if Ldot_zero else DIFFERS,
                    None if Ldot_zero else "the term L^T M1 Ldot is missing from C_L"))
    # (22) Jdot_w w_d on the constraint
    cpts = _constraint_points(model, ev)
    jd = [float(model.Jw_dot_dw.xreplace(pt)[0]) for pt in cpts]
    ok = max(abs(v) for v in jd) < 1e-9
    rows.append(Row("22", "Jdot_w w_d on the constraint", "0 (J_xi_dot = 0)",
                    short(model.Jw_dot_dw[0]) + " = 0 (dq2 = 0 there)" if ok else
                    short(model.Jw_dot_dw[0]), AGREES if ok else DIFFERS,
                    None if ok else "Jdot_w w_d does not vanish on the constraint"))

    # numeric states on the constraint
    rng = np.random.default_rng(_SEED + 2)
    z_err, lam23_err, lam33_ok, lam33_gap, e34_ok, e34_gap, zm_wdd = [], [], [], [], [], [], []
    for pt in cpts:
        M1, C1, D1, B1 = (_numeric(X, pt) for X in (model.M1, model.C1, model.D1, model.B1))
        J = _numeric(Jw, pt)
        wd = np.array([float(pt[s]) for s in model.dw])
        Jd_w = np.array([float(model.Jw_dot_dw.xreplace(pt)[0])])
        Minv = np.linalg.inv(M1)
        Z = np.linalg.inv(J @ Minv @ J.T) @ J @ Minv
        z_err.append(float(np.max(np.abs(Z @ J.T - np.eye(1)))))
        # (23) with a random input u
        u = rng.uniform(-5, 5, 4)
        wdd, lam = _constrained_solve(M1, C1 @ wd, D1.ravel(), J, Jd_w, B1 @ u)
        lam23 = Z @ (C1 @ wd + D1.ravel() - B1 @ u)
        lam23_err.append(float(np.max(np.abs(lam - lam23))))
        # (24), (33): B1 u = B1 u_p - J^T u_f
        u_p = rng.uniform(-5, 5, 4)
        u_p[model.constrained_idx] = 0.0  # "for constrained coordinates u_p = 0"
        u_f = rng.uniform(-5, 5, 1)
        wdd, lam = _constrained_solve(M1, C1 @ wd, D1.ravel(), J, Jd_w, B1 @ u_p - J.T @ u_f)
        lam0 = Z @ (C1 @ wd + D1.ravel() - B1 @ u_p)
        zm_wdd.append(float(np.max(np.abs(Z @ M1 @ wdd))))
        lam33_ok.append(_close(lam, lam0 + u_f)[0])
        lam33_gap.append(float(np.max(np.abs(lam - (-Z @ M1 @ wdd + u_f)))))
        # (26), (34): u_f = Z M1 (wdd_d - K1 e_w_d - K0 e_w) + lambda_d - Kf e_lambda
        K0, K1, Kf, lam_d = rng.uniform(1, 10), rng.uniform(1, 10), rng.uniform(1, 10), 10.0
        e_w, e_wd, wdd_d = rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 4)
        X = Z @ M1 @ (wdd_d - K1 * e_wd - K0 * e_w) + lam_d
        # lambda = lambda0 + u_f and u_f = X - Kf (lambda - lambda_d): solve for lambda
        lam = (lam0 + X + Kf * lam_d) / (1 + Kf)
        u_f = X - Kf * (lam - lam_d)
        wdd, lam_chk = _constrained_solve(M1, C1 @ wd, D1.ravel(), J, Jd_w,
                                          B1 @ u_p - J.T @ u_f)
        e_lam = lam_chk - lam_d
        e_wdd = wdd - wdd_d
        lhs = (1 + Kf) * e_lam
        rhs_print = -Z @ M1 @ (e_wdd + K1 * e_wd + K0 * e_w)
        rhs_derived = lam0 + rhs_print
        e34_ok.append(_close(lhs, rhs_derived, 1e-7)[0])
        e34_gap.append(float(np.max(np.abs(lhs - rhs_print))))
    ok = max(z_err) < 1e-9
    rows.append(Row(
        "23", "Z", "(J M1^-1 J)^-1 J M1^-1", "(J_w M1^-1 J_w^T)^-1 J_w M1^-1", DIFFERS,
        "missing transpose: (J M1^-1 J^T)^-1 (J M1^-1 J is 1x4 . 4x4 . 1x4); with it "
        + (f"Z J_w^T = I (max error {max(z_err):.1e})" if ok
           else f"Z J_w^T != I (max error {max(z_err):.3g})")))
    ok = max(lam23_err) < 1e-7
    rows.append(Row("23", "lambda_h", "Z (C1 w_d + D1 - B1 u)",
                    "multiplier of the constrained solve of (13) with J_w w_dd = -Jdot_w w_d",
                    AGREES if ok else DIFFERS,
                    None if ok else f"max |lambda - Z(...)| = {max(lam23_err):.3g}"))
    ok = all(lam33_ok)
    rows.append(Row(
        "33", "lambda_h", "-Z M1 w_dd + u_f",
        "Z (C1 w_d + D1 - B1 u_p) + u_f = lambda_0 + u_f  (Z M1 w_dd = 0 on the constraint, "
        f"max {max(zm_wdd):.1e})",
        DIFFERS if max(lam33_gap) > 1e-7 else AGREES,
        (f"missing lambda_0 = Z (C1 w_d + D1 - B1 u_p) (from (23) with B1 u = B1 u_p - J^T u_f); "
         f"the printed -Z M1 w_dd vanishes on the constraint (max gap {max(lam33_gap):.3g})")
        if ok and max(lam33_gap) > 1e-7 else
        (None if max(lam33_gap) <= 1e-7 else "no simple correction found")))
    ok = all(e34_ok)
    rows.append(Row(
        "34", "force error", "(I + Kf) e_lambda = -Z M1 (e_w_dd + K1 e_w_d + K0 e_w)",
        "(I + Kf) e_lambda = lambda_0 - Z M1 (e_w_dd + K1 e_w_d + K0 e_w)",
        DIFFERS if max(e34_gap) > 1e-7 else AGREES,
        (f"missing lambda_0 = Z (C1 w_d + D1 - B1 u_p) on the right side (max gap "
         f"{max(e34_gap):.3g} at random states on the constraint)")
        if ok and max(e34_gap) > 1e-7 else
        (None if max(e34_gap) <= 1e-7 else "no simple correction found")))
    return rows


# ====================================================================== driver
def run_paper_check(model=None, printed: Mapping[str, Mapping[str, sp.Expr]] | None = None,
                    unicycle=None) -> list[Row]:
    """Compare every printed entry and statement with the derivation.

    Parameters
    ----------
    model : the derived :class:`~derivation.model.SymbolicModel` (default: the
        paper's, eta = (r dphi_r/2, r dphi_l/2)).
    printed : the printed entries, keyed like :data:`derivation.paper.PRINTED`
        (default: that transcription); missing equations fall back to it.
    unicycle : the model in the basis eta = (v, omega), for (46) (default: derived).
    """
    from ..derivation.model import symbolic_model

    model = model or symbolic_model()
    unicycle = unicycle or symbolic_model(auxiliary="unicycle")
    table = {**paper.PRINTED, **(printed or {})}
    ev = _Evaluator()
    derived = _derived_matrices(model)
    rows: list[Row] = []
    for eq in ("40", "41", "D", "42", "45"):
        rows += _matrix_rows(eq, table[eq], derived[eq], ev)
        if eq == "41":
            pc = sp.Matrix(7, 7, lambda i, j: table["41"].get(paper.entry_name("41", i, j), 0))
            rows += _coriolis_vector_rows(model, pc, ev)
    rows += _R_rows(model, unicycle, table["46"], ev)
    rows += _matrix_rows("48", table["48"], derived["48"], ev)
    rows += _eq10_rows(model, ev)
    rows += _eq14_rows(model, ev)
    rows += _constrained_rows(model, ev)
    return rows


def _cut(text: str | None, width: int) -> str:
    text = "" if text is None else " ".join(str(text).split())
    return text if len(text) <= width else text[: width - 3] + "..."


def format_table(rows: Iterable[Row], width: int = 44, correction_width: int = 90) -> str:
    """A plain-text table; long expressions are cut to ``width`` characters."""
    rows = list(rows)
    head = ("eq", "entry", "printed", "derived", "verdict", "correction")
    data = [(r.equation, r.entry, _cut(r.printed, width), _cut(r.derived, width), r.verdict,
             _cut(r.correction, correction_width)) for r in rows]
    widths = [max(len(h), *(len(d[k]) for d in data)) if data else len(h)
              for k, h in enumerate(head)]
    line = "  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))
    out = [line, "-" * len(line)]
    for d in data:
        out.append("  ".join(c.ljust(w) for c, w in zip(d, widths, strict=True)).rstrip())
    return "\n".join(out)


_KINDS = (
    ("symbol typo", "symbol typo (L -> l, R -> r)"),
    ("unicycle basis", "R of the unicycle basis eta = (v, omega)"),
    ("swapped angle", "swapped angle in a trig factor"),
    ("sign flip of the whole", "sign flip of the whole entry"),
    ("sign flip of the term", "sign flip of one term"),
    ("missing factor", "missing factor in a term"),
    ("missing term", "missing term(s)"),
    ("extra term", "extra term(s)"),
    ("transpose", "missing transpose"),
    ("swapped", "G and Gdot swapped"),
    ("lambda_0", "missing lambda_0 in the force relation"),
    ("ill-formed", "ill-formed (dimension) as printed"),
    ("no simple correction", "no simple correction found"),
)


def correction_kinds(text: str | None) -> list[str]:
    """The kinds of correction a correction text names (for :func:`summary`)."""
    if not text:
        return []
    kinds = []
    for key, label in _KINDS:
        if key in text and label not in kinds:
            if key == "swapped" and "swapped angle" in text:
                continue
            kinds.append(label)
    return kinds


def summary(rows: Iterable[Row]) -> str:
    """Counts of agreeing and differing rows and the kinds of correction found."""
    rows = list(rows)
    n_ok = sum(r.verdict == AGREES for r in rows)
    n_bad = sum(r.verdict == DIFFERS for r in rows)
    kinds: Counter = Counter()
    for r in rows:
        if r.verdict == DIFFERS:
            kinds.update(correction_kinds(r.correction))
    by_eq: dict[str, int] = {}
    for r in rows:
        if r.verdict == DIFFERS:
            by_eq[r.equation] = by_eq.get(r.equation, 0) + 1
    lines = [f"{len(rows)} comparisons: {n_ok} agree, {n_bad} differ."]
    if by_eq:
        lines.append("differing rows by equation: "
                     + ", ".join(f"({k}) {v}" for k, v in by_eq.items()))
    if kinds:
        lines.append("corrections found: " + "; ".join(f"{k} x{v}" for k, v in kinds.items()))
    caveats = [r for r in rows if r.verdict == AGREES and r.correction]
    for r in caveats:
        lines.append(f"note ({r.equation}) {r.entry}: {r.correction}")
    return "\n".join(lines)


def _main() -> None:  # pragma: no cover - convenience
    rows = run_paper_check()
    print(format_table(rows))
    print()
    print(summary(rows))


if __name__ == "__main__":  # pragma: no cover
    _main()


__all__ = ["AGREES", "DIFFERS", "Row", "compare", "correction_kinds", "display",
           "find_correction", "format_table", "run_paper_check", "short", "simplify_small",
           "summary"]


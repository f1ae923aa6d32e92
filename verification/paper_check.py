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
(e) for R (46): the auxiliary basis the printed R belongs to, solved from the
    print (:func:`implied_basis`);
plus a missing factor in one term and, failing everything, a term-by-term
account of the difference.  Printed statements are corrected by single edits of
their parsed sides (transposes, factors, exchanged symbols, terms of the statement
they come from).  Each candidate is tested numerically, so the search is fast and
never claims an agreement the numbers do not support.

Which rows cannot fail because of the model is computed: the check runs once more
on the mutated models of :data:`MUTANTS`, and a row whose verdict and correction do
not move is ``model_independent`` (:func:`mark_model_independent`).

``run_paper_check()`` returns :class:`Row` records; ``format_table`` and
``summary`` render them.  The derivation is not edited here: where it is the
print that is wrong, the row says "differs" and carries the correction.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import itertools
import math
from collections import Counter, OrderedDict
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


#: the kinds of row: an entry of a printed matrix, a printed statement (a block
#: formula, a relation, a claim), or a check the derivation adds (zero patterns,
#: the Coriolis vector C q_dot, L_dot)
ENTRY, STATEMENT, DERIVED = "printed entry", "printed statement", "derived check"


@dataclass(frozen=True)
class Row:
    """One comparison: a printed entry or statement against the derivation.

    ``kind`` is :data:`ENTRY`, :data:`STATEMENT` or :data:`DERIVED`;
    ``model_independent`` is computed (:func:`mark_model_independent`): True when the
    verdict and the correction stay the same on every mutated model of :data:`MUTANTS`
    (the row tests the print's algebra, not the derivation's matrices), None when not
    computed; ``by_construction`` says why the derivation makes the row hold, if it does;
    ``residual`` is a statement's largest relative residual (None for entries);
    ``moved_by`` the mutants of :data:`MUTANTS` that moved the row.
    """

    equation: str
    entry: str
    printed: str
    derived: str
    verdict: str
    correction: str | None = None
    kind: str = ENTRY
    by_construction: str | None = None
    model_independent: bool | None = None
    residual: float | None = None
    moved_by: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        """The keys equation, entry, printed, derived, verdict, correction, kind,
        model_independent and by_construction (what ``posforce verify --json`` prints)."""
        d = asdict(self)
        return {k: d[k] for k in ("equation", "entry", "printed", "derived", "verdict",
                                  "correction", "kind", "model_independent",
                                  "by_construction")}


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


#: expressions whose simplified form (:func:`simplify_small`) or correction
#: (:func:`find_correction`) a process keeps: the mutated models of
#: :func:`mark_model_independent` leave most entries as they are, and a run repeats them
_MEMO_SIZE = 4096


@functools.lru_cache(maxsize=_MEMO_SIZE)
def simplify_small(expr: sp.Expr) -> sp.Expr:
    """Expanded, and reduced modulo sin^2 + cos^2 = 1 (polynomial division, fast).

    Of the expanded form, the normal form in the print's atoms and the normal form
    in the single angles, the one with the fewest operations is returned (remembered
    for the last :data:`_MEMO_SIZE` expressions: the result is a function of ``expr``).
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
    """Values of expressions at fixed random points (vectorised over the points).

    ``reference`` is None in a check whose rows are returned.  In a run on a mutated
    model (:func:`mark_model_independent`) it holds the unmutated check's rows by
    (equation, entry): only each row's verdict is needed then, and its correction only
    where the reference row differs too (a verdict that moves moves the row whatever
    the correction), so the display of the derived side and the other corrections are
    not computed (:meth:`shows`, :meth:`needs_correction`).
    """

    def __init__(self, n_points: int = _N_POINTS, seed: int = _SEED,
                 reference: Mapping[tuple[str, str], Row] | None = None):
        self.reference = reference
        #: what the points are a function of
        self.points_key = (n_points, seed)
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

    @property
    def shows(self) -> bool:
        """Whether the rows' display text (the derived side) is needed."""
        return self.reference is None

    def needs_correction(self, equation: str, entry: str) -> bool:
        """Whether a differing row's correction is needed (always, unless the reference
        row agrees or is missing: then the verdict alone moves the row)."""
        if self.reference is None:
            return True
        ref = self.reference.get((equation, entry))
        return ref is not None and ref.verdict == DIFFERS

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


_CORRECTIONS: OrderedDict[tuple, str] = OrderedDict()


def find_correction(printed: sp.Expr, derived: sp.Expr, ev: _Evaluator | None = None,
                    max_terms: int = 24) -> str:
    """Text naming a simple correction that turns ``printed`` into ``derived``.

    Tried in order: symbol typos (L -> l, R -> r), whole-entry sign, one
    term's sign, an extra term, a swapped angle in one trig factor of one term,
    a missing term (single monomial difference), a missing factor in one term,
    a swapped angle plus a missing factor; failing all, a term-by-term account
    of ``derived - printed``.  Every candidate is checked numerically.  The text is a
    function of the two expressions and the evaluator's points: the last
    :data:`_MEMO_SIZE` are remembered.
    """
    ev = ev or _Evaluator()
    printed, derived = sp.sympify(printed), sp.sympify(derived)
    key = (ev.points_key, max_terms, printed, derived)
    text = _CORRECTIONS.get(key)
    if text is None:
        text = _CORRECTIONS[key] = _search_correction(printed, derived, ev, max_terms)
        if len(_CORRECTIONS) > _MEMO_SIZE:
            _CORRECTIONS.popitem(last=False)
    else:
        _CORRECTIONS.move_to_end(key)
    return text


def _search_correction(printed: sp.Expr, derived: sp.Expr, ev: _Evaluator,
                       max_terms: int) -> str:
    """:func:`find_correction`'s search, not remembered."""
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
    text = display(derived) if ev.shows else ""
    if ev.equivalent(printed, derived):
        return Row(equation, entry, shown, text, AGREES, note)
    return Row(equation, entry, shown, text, DIFFERS,
               find_correction(printed, derived, ev)
               if ev.needs_correction(equation, entry) else None)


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
                       f"{n_zero} of them zero", verdict, corr, kind=DERIVED))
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
        rows.append(dataclasses.replace(compare("41", f"(C dq)_{k + 1}", p, dd, ev),
                                        kind=DERIVED))
    return rows


def _nice_inverse(Rinv: sp.Matrix) -> sp.Matrix:
    """R = adj(R^-1) / det(R^-1), with the determinant reduced (for display only)."""
    det = simplify_small(Rinv.det())
    return Rinv.adjugate().applyfunc(lambda x: sp.factor(sp.cancel(sp.expand(x / det))))


def implied_basis(model, R_printed: sp.Matrix, ev: _Evaluator) -> sp.Matrix | None:
    """The auxiliary velocities eta a printed R belongs to, solved from the print:
    eta = R (dh/dq_m) q_m_dot on the no-slip constraints, i.e. R R_derived^-1 applied to
    the model's own auxiliary velocities (here in the wheel rates).  None when that is no
    basis with constant coefficients (R R_derived^-1 changes with the heading theta, or
    is singular): then R is not the R of any fixed basis."""
    change = R_printed * model.Rinv
    turned = change.xreplace({robot.theta: robot.theta + sp.Rational(13, 10)})
    if not all(ev.equivalent(a, b) for a, b in zip(change, turned, strict=True)):
        return None
    if ev.close(ev.vals(change.det()), 0 * ev.vals(change.det())):
        return None
    change = change.applyfunc(lambda x: sp.cancel(sp.trigsimp(sp.expand(x))))
    return (change * sp.Matrix(model.spec.auxiliary)).applyfunc(sp.expand)


def _R_rows(model, unicycle, printed: Mapping[str, sp.Expr], ev: _Evaluator) -> list[Row]:
    """(46) entrywise against the derived R of G (45)'s basis; where it differs, the
    basis the printed R belongs to is solved for (:func:`implied_basis`) and compared
    with the derived unicycle model's eta = (v, omega)."""
    basis = "eta = (r dphi_r/2, r dphi_l/2)"
    Rp = sp.Matrix(2, 2, lambda i, j: _to_lumped(printed[paper.entry_name("46", i, j)]))
    implied = implied_basis(model, Rp, ev)
    text = None
    if implied is not None:
        text = ("R (46) is the R of the auxiliary velocities eta = ("
                + ", ".join(short(x) for x in implied) + ") (solved from the print: eta = "
                "R (dh/dq_m) q_m_dot on the no-slip constraints), while G (45) uses " + basis)
        unicycle_eta = (unicycle.R * model.Rinv * sp.Matrix(model.spec.auxiliary))
        if all(ev.equivalent(a, b) for a, b in zip(implied, unicycle_eta, strict=True)):
            text += "; that is the unicycle basis eta = (v, omega) of the derived unicycle model"
    rows = []
    nice = _nice_inverse(model.Rinv) if ev.shows else None
    for i in range(2):
        for j in range(2):
            name = paper.entry_name("46", i, j)
            p = Rp[i, j]
            dd = model.R[i, j]
            if nice is None:
                shown = ""
            else:
                shown = short(nice[i, j]) if ev.equivalent(nice[i, j], dd) else display(dd)
            if ev.equivalent(p, dd):
                rows.append(Row("46", name, short(p), shown, AGREES))
            elif text is not None:
                rows.append(Row("46", name, short(p), shown, DIFFERS, text))
            else:
                rows.append(Row("46", name, short(p), shown, DIFFERS,
                                find_correction(p, dd, ev)
                                if ev.needs_correction("46", name) else None))
    det_p = sp.sympify(printed["det R"])
    det_d = sp.simplify(model.R.det())
    det_u = sp.simplify(unicycle.R.det())
    if ev.equivalent(det_p, det_d):
        rows.append(Row("46", "det R", short(det_p), short(det_d), AGREES, kind=STATEMENT))
    else:
        corr = (f"det R = {short(det_d)} for G (45)'s basis {basis}"
                + (f"; the printed {short(det_p)} is det R of the unicycle basis eta = (v, omega)"
                   if ev.equivalent(det_p, det_u) else ""))
        rows.append(Row("46", "det R", short(det_p), short(det_d), DIFFERS, corr,
                        kind=STATEMENT))
    return rows


# ====================================================================== printed statements
class IllFormed(ValueError):
    """A printed statement whose dimensions do not match."""


def _parse(text: str) -> ast.expr:
    return ast.parse(text, mode="eval").body


def _shape(x) -> tuple:
    return np.shape(x)


def _eval(node: ast.expr, env: Mapping[str, object]):
    """Value of a statement's expression (the notation of :data:`derivation.paper.STATEMENTS`)."""
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
        return float(node.value)
    if isinstance(node, ast.Name):
        if node.id not in env:
            raise KeyError(f"statement uses {node.id!r}, which the check has no value for")
        return env[node.id]
    if isinstance(node, ast.Attribute) and node.attr == "T":
        return np.transpose(_eval(node.value, env))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_eval(node.operand, env)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "inv":
        (arg,) = node.args
        X = np.asarray(_eval(arg, env))
        if X.ndim != 2 or X.shape[0] != X.shape[1]:
            raise IllFormed(f"inv of a {X.shape[0]}x{X.shape[1]} matrix"
                            if X.ndim == 2 else f"inv of shape {X.shape}")
        return np.linalg.inv(X)
    if isinstance(node, ast.BinOp):
        a, b = _eval(node.left, env), _eval(node.right, env)
        if isinstance(node.op, ast.MatMult):
            try:
                return np.matmul(a, b)
            except ValueError:
                raise IllFormed(f"{ast.unparse(node.left)} @ {ast.unparse(node.right)}: "
                                f"shapes {_shape(a)} and {_shape(b)}") from None
        if isinstance(node.op, ast.Mult):
            if np.ndim(a) and np.ndim(b):
                raise IllFormed(f"{ast.unparse(node)}: '*' needs a scalar factor")
            return a * b
        if isinstance(node.op, ast.Add | ast.Sub):
            if np.ndim(a) and np.ndim(b) and _shape(a) != _shape(b):
                raise IllFormed(f"{ast.unparse(node.left)} +- {ast.unparse(node.right)}: "
                                f"shapes {_shape(a)} and {_shape(b)}")
            return a + b if isinstance(node.op, ast.Add) else a - b
    raise ValueError(f"not in the statements' notation: {ast.unparse(node)}")


def _residual(lhs: ast.expr, rhs: ast.expr, env) -> tuple[float, float]:
    """(max |lhs - rhs|, scale) at one point; IllFormed if the sides do not match."""
    a, b = np.asarray(_eval(lhs, env), float), np.asarray(_eval(rhs, env), float)
    if a.ndim and b.ndim and a.size != b.size:
        raise IllFormed(f"left side {a.shape}, right side {b.shape}")
    if a.ndim and b.ndim:
        b = b.reshape(a.shape)
    r = a - b
    return float(np.max(np.abs(r))) if r.size else 0.0, 1.0 + float(
        max(np.max(np.abs(a)) if a.size else 0.0, np.max(np.abs(b)) if b.size else 0.0))


def statement_holds(lhs: ast.expr, rhs: ast.expr, envs) -> tuple[bool, float]:
    """Whether lhs = rhs at every point (relative tolerance); (False, inf) if ill-formed."""
    worst = 0.0
    for env in envs:
        err, scale = _residual(lhs, rhs, env)
        worst = max(worst, err / scale)
    return worst <= _RTOL, worst


def _names(node: ast.expr) -> list[ast.Name]:
    """The names of quantities in an expression (not of functions such as inv)."""
    funcs = {id(c.func) for c in ast.walk(node) if isinstance(c, ast.Call)}
    return [n for n in ast.walk(node) if isinstance(n, ast.Name) and id(n) not in funcs]


def _top_terms(node: ast.expr) -> list[tuple[int, ast.expr]]:
    """The top-level additive terms with their signs."""
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add | ast.Sub):
        right = _top_terms(node.right)
        if isinstance(node.op, ast.Sub):
            right = [(-s, t) for s, t in right]
        return _top_terms(node.left) + right
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return [(-s, t) for s, t in _top_terms(node.operand)]
    return [(1, node)]


def _join(terms: list[tuple[int, ast.expr]]) -> ast.expr:
    if not terms:
        return ast.Constant(0.0)
    s0, t0 = terms[0]
    out = t0 if s0 > 0 else ast.UnaryOp(ast.USub(), t0)
    for s, t in terms[1:]:
        out = ast.BinOp(out, ast.Add() if s > 0 else ast.Sub(), t)
    return out


def _copy(node: ast.expr) -> ast.expr:
    return _parse(ast.unparse(node))


def _edits(side: ast.expr, vocabulary: Iterable[str], pool: list[tuple[str, ast.expr]],
           shapes: Mapping[str, tuple] | None = None, exclude: frozenset = frozenset()):
    """Single edits of one side of a statement, as (description, new side).

    In order: a transpose added or removed at one name; two names exchanged; the sign
    of one term flipped; one term deleted; a factor inserted after one name; a term
    of ``pool`` added; one name replaced by another quantity of the same shape
    (``shapes``; not by a name in ``exclude``, the statement's own, which would make it
    another statement).
    """
    n_names = len(_names(side))
    for k in range(n_names):
        new = _copy(side)
        target = _names(new)[k]
        parent = next((p for p in ast.walk(new) for f, v in ast.iter_fields(p)
                       if v is target or (isinstance(v, list) and any(x is target for x in v))),
                      None)
        if isinstance(parent, ast.Attribute) and parent.attr == "T":
            continue  # removing a printed transpose: below
        wrapped = ast.Attribute(ast.Name(target.id), "T")
        new = _replace_name(new, k, wrapped)
        yield f"missing transpose: {target.id} -> {target.id}^T (read {ast.unparse(new)})", new
    for i in range(n_names):
        for j in range(i + 1, n_names):
            new = _copy(side)
            a, b = _names(new)[i], _names(new)[j]
            if a.id != b.id:
                ai, bi = a.id, b.id
                a.id, b.id = bi, ai
                yield f"{ai} and {bi} swapped (read {ast.unparse(new)})", new
    terms = _top_terms(side)
    for k, (_, t) in enumerate(terms):
        flipped = [(-x, y) if m == k else (x, y) for m, (x, y) in enumerate(terms)]
        yield f"sign flip of the term {ast.unparse(t)}", _join(flipped)
    if len(terms) > 1:
        for k, (s, t) in enumerate(terms):
            yield (f"extra term {'+' if s > 0 else '-'}{ast.unparse(t)} (delete it)",
                   _join([x for m, x in enumerate(terms) if m != k]))
    for k in range(n_names):
        for name in vocabulary:
            new = _copy(side)
            target = _names(new)[k]
            factor = ast.BinOp(ast.Name(target.id), ast.MatMult(), ast.Name(name))
            yield (f"missing factor {name} after {target.id} (read "
                   f"{ast.unparse(_replace_name(_copy(side), k, factor))})",
                   _replace_name(new, k, factor))
    for label, term in pool:
        for sign in (1, -1):
            yield (f"missing term {'+' if sign > 0 else '-'}{ast.unparse(term)} ({label})",
                   _join(terms + [(sign, term)]))
    for old, new, node in _exchanges(side, {k: v for k, v in (shapes or {}).items()
                                            if k not in exclude}):
        yield f"{new} for {old} (read {ast.unparse(node)})", node


def _replace_name(tree: ast.expr, k: int, new: ast.expr) -> ast.expr:
    """The tree with its k-th name replaced by ``new``."""
    target = _names(tree)[k]

    class _R(ast.NodeTransformer):
        def visit_Name(self, node):
            return new if node is target else node

    if tree is target:
        return new
    return _R().visit(tree)


def search_statement(lhs: ast.expr, rhs: ast.expr, envs, vocabulary: Iterable[str],
                     pool: list[tuple[str, ast.expr]], most: int = 2,
                     shapes: Mapping[str, tuple] | None = None) -> str | None:
    """The single edits (of either side, at most ``most``) that make the statement hold,
    joined by "; or ", or None if none does.  Each is checked at every point."""
    vocabulary = list(vocabulary)
    found: list[str] = []
    for which, side, other in (("right", rhs, lhs), ("left", lhs, rhs)):
        own = frozenset(n.id for n in _names(lhs) + _names(rhs))
        for text, new in _edits(side, vocabulary, pool if which == "right" else [],
                                shapes if which == "right" else None, own):
            try:
                ok, _ = (statement_holds(other, new, envs) if which == "right"
                         else statement_holds(new, other, envs))
            except (IllFormed, np.linalg.LinAlgError):
                continue
            if ok and text not in found:
                found.append(text)
                if len(found) == most:
                    return "; or ".join(found)
    return "; or ".join(found) or None


def _numeric(matrix: sp.Matrix, pt: dict) -> np.ndarray:
    return np.array(matrix.xreplace(pt).evalf(), dtype=float)


def _blocks(X: np.ndarray, n: int):
    return X[:n, :n], X[:n, n:], X[n:, :n], X[n:, n:]


def _block_names(prefix: str, X: np.ndarray, n: int) -> dict[str, np.ndarray]:
    return dict(zip((f"{prefix}_11", f"{prefix}_12", f"{prefix}_21", f"{prefix}_22"),
                    _blocks(X, n), strict=True))


def _platform_vocabulary(model, pt: dict, qdot: sp.Matrix, Gdot, Rdot) -> dict:
    n = model.n
    Cq = model.C.xreplace(dict(zip(model.dq, qdot, strict=True)))
    Q, C = _numeric(model.Q, pt), _numeric(Cq, pt)
    env = dict(zip(("Qv", "Qva", "Qav", "Qa"), _blocks(Q, n), strict=True))
    env.update(zip(("Cv", "Cva", "Cav", "Ca"), _blocks(C, n), strict=True))
    env.update(G=_numeric(model.G, pt), Gdot=_numeric(Gdot, pt), B=np.array(model.B, float),
               Da=_numeric(model.D, pt)[n:, 0])
    if Rdot is not None:
        env.update(R=_numeric(model.R, pt), Rdot=_numeric(Rdot, pt))
    return env


def _eq10_vocabulary(model, ev: _Evaluator) -> list[dict]:
    """(10): the model in (eta, q_r_dot): T = blockdiag(G, I), derived by T^T Q T etc."""
    n, p = model.n, model.p
    eta = sp.Matrix(sp.symbols("eta1 eta2", real=True))
    qdot = (model.G * eta).col_join(model.dq[n:, :])
    Gdot = time_derivative(model.G, model.q_m, model.G * eta)
    envs = []
    for pt in ev.points:
        env = _platform_vocabulary(model, pt, qdot, Gdot, None)
        G, Gd = env["G"], env["Gdot"]
        m = G.shape[1]
        T = np.zeros((n + p, m + p))
        T[:n, :m], T[n:, m:] = G, np.eye(p)
        Td = np.zeros_like(T)
        Td[:n, :m] = Gd
        Cq = _numeric(model.C.xreplace(dict(zip(model.dq, qdot, strict=True))), pt)
        Q = _numeric(model.Q, pt)
        env.update(_block_names("M", T.T @ Q @ T, m))
        env.update(_block_names("C", T.T @ (Cq @ T + Q @ Td), m))
        env["B_11"] = (T.T @ np.array(model.Bfull, float))[:m, :model.B.shape[1]]
        envs.append(env)
    return envs


def _eq14_vocabulary(model, ev: _Evaluator) -> list[dict]:
    """(14): the model's own M1, C1, D1, B1 (q_dot = T w_dot), blocks by (xi_1, q_r)."""
    m = model.m
    qdot = model.T * model.dw
    Gdot = time_derivative(model.G, model.q, qdot)
    Rdot = time_derivative(model.R, model.q, qdot)
    envs = []
    for pt in ev.points:
        env = _platform_vocabulary(model, pt, qdot, Gdot, Rdot)
        env.update(_block_names("M1", _numeric(model.M1, pt), m))
        env.update(_block_names("C1", _numeric(model.C1, pt), m))
        D1 = _numeric(model.D1, pt)[:, 0]
        env.update(D1_1=D1[:m], D1_2=D1[m:])
        env["B1_11"] = _numeric(model.B1, pt)[:m, :model.B.shape[1]]
        envs.append(env)
    return envs


def _constraint_points(model, ev: _Evaluator, n_points: int = _N_POINTS, seed: int = _SEED + 1):
    """Random configurations ON the constraint l1 + l2 sin q2 = 0, with l1 < l2."""
    rng = np.random.default_rng(seed)
    pts = []
    for base in ev.points[:n_points]:
        pt = dict(base)
        l2v = rng.uniform(1.0, 2.0)
        l1v = rng.uniform(0.2, 0.9) * l2v
        pt[robot.l1], pt[robot.l2] = sp.Float(l1v), sp.Float(l2v)
        pt[robot.q2] = sp.Float(math.asin(-l1v / l2v))
        pt.update({k: v.xreplace(pt) for k, v in robot.LUMPED.items()})
        pts.append(pt)
    return pts


def _kkt(M1, Jw, f, Jd_w):
    """(w_dd, lambda) of M1 w_dd = f + J_w^T lambda, J_w w_dd = -Jdot_w w_dot."""
    k = Jw.shape[0]
    K = np.block([[M1, -Jw.T], [Jw, np.zeros((k, k))]])
    sol = np.linalg.solve(K, np.concatenate([f, -Jd_w]))
    return sol[: M1.shape[0]], sol[M1.shape[0]:]


def _constrained_vocabulary(model, ev: _Evaluator) -> list[dict]:
    """States on the constraint, tangent velocity w_dot = L zeta_dot, under the force law
    (26) closed exactly: the values of the vocabulary of (18)-(34)."""
    rng = np.random.default_rng(_SEED + 2)
    envs = []
    for pt0 in _constraint_points(model, ev):
        pt = dict(pt0)
        L0 = _numeric(model.L, pt)
        dzeta = rng.uniform(-2, 2, L0.shape[1])
        dw = L0 @ dzeta
        pt.update({s: sp.Float(v) for s, v in zip(model.dw, dw, strict=True)})
        M1, C1 = _numeric(model.M1, pt), _numeric(model.C1, pt)
        D1, B1 = _numeric(model.D1, pt)[:, 0], _numeric(model.B1, pt)
        Jw, L = _numeric(model.Jw, pt), _numeric(model.L, pt)
        Jd_w = _numeric(model.Jw_dot_dw, pt).ravel()
        k, nw = Jw.shape
        # Z of (23), from the constrained solve alone: lambda = Z e_i for M1 w_dd = -e_i + J^T l
        Z = np.column_stack([_kkt(M1, Jw, -np.eye(nw)[i], np.zeros(k))[1] for i in range(nw)])
        u_p = rng.uniform(-5, 5, nw)
        u_p[model.constrained_idx] = 0.0  # "for constrained coordinates u_p = 0"
        B1inv_JwT = np.linalg.solve(B1, Jw.T)
        K0, K1, Kf = (float(x) for x in rng.uniform(1, 10, 3))
        lam_d = np.full(k, 10.0)
        e_w, de_w, ddw_des = (rng.uniform(-1, 1, nw) for _ in range(3))

        def lam_of(u_f, u_p=u_p, B1inv_JwT=B1inv_JwT, M1=M1, Jw=Jw, C1=C1, D1=D1, dw=dw,
                   B1=B1, Jd_w=Jd_w):
            u = u_p - B1inv_JwT @ u_f
            return _kkt(M1, Jw, B1 @ u - C1 @ dw - D1, Jd_w)

        # (26) with the force it produces: u_f = X - Kf (lambda(u_f) - lambda_d), affine
        X = Z @ M1 @ (ddw_des - K1 * de_w - K0 * e_w) + lam_d
        lam0 = lam_of(np.zeros(k))[1]
        S = np.column_stack([lam_of(np.eye(k)[i])[1] - lam0 for i in range(k)])
        u_f = np.linalg.solve(np.eye(k) + Kf * S, X - Kf * (lam0 - lam_d))
        u = u_p - B1inv_JwT @ u_f
        ddw, lam = lam_of(u_f)
        free = model.free_idx
        envs.append({
            "M1": M1, "C1": C1, "D1": D1, "B1": B1, "Jw": Jw, "L": L, "Z": Z,
            "C_L": _numeric(model.CL, pt), "Ldot": _numeric(model.Ldot, pt), "Jdot_dw": Jd_w,
            "dzeta": dzeta, "ddzeta": ddw[free], "dw": dw, "ddw": ddw,
            "u": u, "u_p": u_p, "u_f": u_f, "lambda_h": lam, "lambda_d": lam_d,
            "e_lambda": lam - lam_d, "e_w": e_w, "de_w": de_w, "dde_w": ddw - ddw_des,
            "ddw_des": ddw_des, "Kf": Kf, "K0": K0, "K1": K1,
        })
    return envs


#: what the left side of each statement is, as the check derives it
_DERIVED_SIDE = {
    "10": "block of T^T Q T, T^T (C T + Q Tdot), T^T [[B, 0], [0, I]] with T = blockdiag(G, I)",
    "14": "block of the derived M1, C1, D1, B1 (T = blockdiag(G R, I))",
    "18": "L, J_w of the derivation",
    "19": "the constrained solve of (13): M1 w_dd + C1 w_dot + D1 = B1 u + J_w^T lambda_h",
    "21": "C_L = L^T (M1 Ldot + C1 L) of the derivation",
    "22": "Jdot_w w_dot of the derivation, at tangent velocities w_dot = L zeta_dot",
    "23": "Z and lambda_h from the constrained solve (KKT system) of (13)",
    "33": "lambda_h from the constrained solve, u = u_p - B1^-1 J_w^T u_f, (26) closed exactly",
    "34": "e_lambda from the constrained solve, (26) closed exactly",
}

#: rows the derivation makes hold by its construction, and how (model-independence is
#: computed instead: :func:`mark_model_independent`)
BY_CONSTRUCTION = {
    "14": "holds by construction: the derivation computes M1, C1, D1, B1 as T^T Q T, "
          "T^T (C T + Q Tdot), T^T D, T^T [[B, 0], [0, I]] (reduction.linearized), the "
          "formulas printed; it fails if the derived M1, C1, D1, B1 do not (a wrong M1)",
    "18": "holds by construction: the derivation builds L as a basis of the kernel of J_w "
          "(reduction.tangent_basis; the identity L^T J_w^T = 0 proves it)",
}


def _exchanges(node: ast.expr, shapes: Mapping[str, tuple]) -> Iterable[tuple[str, str,
                                                                          ast.expr]]:
    """The expression with one of its names exchanged for another quantity of the same
    shape (``shapes``: name -> shape of its value), as (old, new, expression)."""
    for k, target in enumerate(_names(node)):
        shape = shapes.get(target.id)
        if shape is None:
            continue
        for other in sorted(shapes):
            if other != target.id and shapes[other] == shape:
                yield target.id, other, _replace_name(_copy(node), k, ast.Name(other))


def _source_pool(source: tuple[str, str], statements: Mapping,
                 shapes: Mapping[str, tuple]) -> list[tuple[str, ast.expr]]:
    """Terms a statement may be missing from the statement it says it comes from: that
    statement's right side, as printed and with one symbol exchanged for another of the
    same shape (e.g. u_p, the position part (24) of the input, for u)."""
    src = _parse(statements[source][1])
    pool = [(f"the right side of ({source[0]})", src)]
    for old, new, node in _exchanges(src, shapes):
        pool.append((f"lambda_0: the right side of ({source[0]}) with {new} for {old}", node))
    return pool


def statement_rows(model, statements: Mapping | None = None,
                   ev: _Evaluator | None = None) -> list[Row]:
    """Every printed statement, compared numerically with the derivation.

    ``statements``: keyed like :data:`derivation.paper.STATEMENTS` (default: that
    transcription); keys given replace the transcription's.  Each verdict is the
    comparison of the two sides at random states (:func:`statement_holds`); a
    statement that does not hold gets the single edits that make it hold
    (:func:`search_statement`): edits of its parsed sides, and terms of the statement
    it says it comes from (:data:`derivation.paper.SOURCES`, :func:`_source_pool`).
    """
    ev = ev or _Evaluator()
    statements = {**paper.STATEMENTS, **(statements or {})}
    envs = {"10": _eq10_vocabulary(model, ev), "14": _eq14_vocabulary(model, ev)}
    cons = _constrained_vocabulary(model, ev)
    rows = []
    for (eq, entry), (lhs_text, rhs_text) in statements.items():
        points = envs.get(eq, cons)
        vocabulary = sorted(k for k, v in points[0].items() if np.ndim(v) == 2)
        shapes = {k: np.shape(v) for k, v in points[0].items()}
        lhs, rhs = _parse(lhs_text), _parse(rhs_text)
        source = paper.SOURCES.get((eq, entry))
        pool = _source_pool(source, statements, shapes) if source else []
        printed = f"{lhs_text} = {rhs_text}"
        why, residual = "", None
        try:
            ok, residual = statement_holds(lhs, rhs, points)
        except IllFormed as exc:
            ok, why = False, f"ill-formed as printed: {exc}; "
        common = dict(kind=STATEMENT, by_construction=BY_CONSTRUCTION.get(eq),
                      residual=residual)
        if ok:
            rows.append(Row(eq, entry, printed, _DERIVED_SIDE.get(eq, ""), AGREES, None,
                            **common))
            continue
        if not ev.needs_correction(eq, entry):
            rows.append(Row(eq, entry, printed, "", DIFFERS, None, **common))
            continue
        found = search_statement(lhs, rhs, points, vocabulary, pool, shapes=shapes)
        corr = why + (found or "no single-edit correction found")
        rows.append(Row(eq, entry, printed, _DERIVED_SIDE.get(eq, ""), DIFFERS, corr,
                        **common))
    return rows


def _product_terms(shapes: Mapping[str, tuple], shape: tuple, most: int = 3
                   ) -> Iterable[ast.expr]:
    """Products of up to ``most`` of the model's matrices (``shapes``: the 2-D ones by
    name), each possibly transposed, that have the given shape: the terms a statement
    may be missing."""
    factors = [(ast.Name(n), sh) for n, sh in sorted(shapes.items()) if len(sh) == 2]
    factors += [(ast.Attribute(ast.Name(n), "T"), sh[::-1]) for n, sh in sorted(shapes.items())
                if len(sh) == 2]

    def grow(node, sh, left):
        if sh == shape:
            yield node
        if left == 0:
            return
        for f, fsh in factors:
            if fsh[0] == sh[1]:
                yield from grow(ast.BinOp(node, ast.MatMult(), f), (sh[0], fsh[1]), left - 1)

    for f, fsh in factors:
        yield from grow(f, fsh, most - 1)


def _extra_rows(model, ev: _Evaluator) -> list[Row]:
    """Derived checks the print does not state: L_dot, which (21)'s C_L leaves out.

    Agrees when L_dot = 0.  Otherwise the correction is searched: the terms of products
    of the model's quantities (:func:`_product_terms`) that, added to (21) read as
    L^T C1 L, give the derived C_L at states on the constraint.
    """
    Ldot_zero = model.Ldot.is_zero_matrix
    derived = "" if not ev.shows else "0" if Ldot_zero else short(model.Ldot.T)
    if Ldot_zero:
        return [Row("21", "Ldot", "(omitted by (21))", derived, AGREES, kind=DERIVED)]
    if not ev.needs_correction("21", "Ldot"):
        return [Row("21", "Ldot", "(omitted by (21))", derived, DIFFERS, kind=DERIVED)]
    points = _constrained_vocabulary(model, ev)
    shapes = {k: np.shape(v) for k, v in points[0].items() if np.ndim(v) == 2}
    lhs, rhs = _parse("C_L"), _parse("L.T @ C1 @ L")
    found = []
    for term in _product_terms(shapes, shapes["C_L"]):
        for sign in (1, -1):
            cand = _join([(1, rhs), (sign, term)])
            try:
                ok = statement_holds(lhs, cand, points)[0]
            except (IllFormed, np.linalg.LinAlgError):
                continue
            if ok:
                found.append(f"{'+' if sign > 0 else '-'}{ast.unparse(term)}")
        if len(found) == 2:
            break
    corr = ("C_L = L.T @ C1 @ L misses the term " + " or ".join(found) if found
            else "C_L = L.T @ C1 @ L misses a term no product of the model's quantities "
                 "gives")
    return [Row("21", "Ldot", "(omitted by (21))", derived, DIFFERS, corr, kind=DERIVED)]


# ====================================================================== driver
def _compare_all(model, unicycle, table: Mapping, statements: Mapping | None,
                 ev: _Evaluator | None = None) -> list[Row]:
    ev = ev or _Evaluator()
    derived = _derived_matrices(model)
    rows: list[Row] = []
    for eq in ("40", "41", "D", "42", "45"):
        rows += _matrix_rows(eq, table[eq], derived[eq], ev)
        if eq == "41":
            pc = sp.Matrix(7, 7, lambda i, j: table["41"].get(paper.entry_name("41", i, j), 0))
            rows += _coriolis_vector_rows(model, pc, ev)
    rows += _R_rows(model, unicycle, table["46"], ev)
    rows += _matrix_rows("48", table["48"], derived["48"], ev)
    rows += statement_rows(model, statements, ev)
    rows += _extra_rows(model, ev)
    return rows


class Mutated:
    """A model-like object: the given attributes replaced, all others from ``base``."""

    def __init__(self, base, **replaced):
        self._base, self._replaced = base, replaced

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        if name in self._replaced:
            return self._replaced[name]
        return getattr(self._base, name)


def _ones(rows: int, cols: int) -> sp.Matrix:
    """A constant matrix with every entry nonzero and distinct: (i + 1) + (j + 1) / 10."""
    return sp.Matrix(rows, cols, lambda i, j: sp.Rational(10 * (i + 1) + j + 1, 10))


def _tangent_basis(model, Jw: sp.Matrix) -> sp.Matrix:
    """L of (17)-(18) for another J_w (one constraint): the kernel basis with the
    identity on the free coordinates, as the derivation builds it."""
    free, (c,) = list(model.free_idx), list(model.constrained_idx)
    L = sp.zeros(Jw.shape[1], len(free))
    for col, i in enumerate(free):
        L[i, col] = 1
        L[c, col] = -Jw[0, i] / Jw[0, c]
    return L


def _mutate_generalized(model, unicycle):
    """Q -> 3 Q + K (symmetric), C -> 2 C + K', D -> -5 D + k, B -> 2 B + K'' (and its
    block form): the model of (1)-(2)."""
    n7 = len(model.q)
    K = _ones(n7, n7)
    B = 2 * model.B + _ones(*model.B.shape)
    Bfull = sp.Matrix(model.Bfull)
    Bfull[:B.shape[0], :B.shape[1]] = B
    return Mutated(model, Q=3 * model.Q + K + K.T, C=2 * model.C + _ones(n7, n7).T,
                   D=-5 * model.D + _ones(n7, 1), B=B, Bfull=Bfull), unicycle


def _mutate_linearized(model, unicycle):
    """M1 -> 3 M1 + diag(1, 2, 3, 4), C1 -> 2 C1, D1 -> -5 D1 + (1.1, 2.1, 3.1, 4.1),
    B1 -> 2 B1 + diag(1, 2, 3, 4): the model of (13)-(14)."""
    d4 = sp.diag(1, 2, 3, 4)
    return Mutated(model, M1=3 * model.M1 + d4, C1=2 * model.C1,
                   D1=-5 * model.D1 + _ones(4, 1), B1=2 * model.B1 + d4), unicycle


def _mutate_kinematics(model, unicycle):
    """A -> 2 A + K, G -> 2 G + K, R -> 2 R + K (both bases), J_w -> 3 J_w + K with L its
    kernel basis: the constraints and the linearizing output."""
    Jw = 3 * model.Jw + _ones(*model.Jw.shape)
    R = 2 * model.R + _ones(*model.R.shape)
    return (Mutated(model, A=2 * model.A + _ones(*model.A.shape),
                    G=2 * model.G + _ones(*model.G.shape), R=R, Rinv=R.inv(), Jw=Jw,
                    L=_tangent_basis(model, Jw)),
            Mutated(unicycle, R=2 * unicycle.R + _ones(*unicycle.R.shape)))


def _mutate_reduced(model, unicycle):
    """J_w_dot w_dot -> J_w_dot w_dot + 1.1, L_dot -> L_dot + K, C_L -> 2 C_L + K: the
    time derivatives on the constraint and the reduced model (21)."""
    return Mutated(model, Jw_dot_dw=model.Jw_dot_dw + _ones(*model.Jw_dot_dw.shape),
                   Ldot=model.Ldot + _ones(*model.Ldot.shape),
                   CL=2 * model.CL + _ones(*model.CL.shape)), unicycle


#: the mutated models of :func:`mark_model_independent`, by name: every matrix the check
#: reads is replaced by another in one of them (scaled, with a constant matrix K of
#: distinct nonzero entries added, so that zero entries become nonzero), keeping only
#: the relation the derivation builds L by (the kernel of J_w)
MUTANTS = {
    "Q, C, D, B": _mutate_generalized,
    "M1, C1, D1, B1": _mutate_linearized,
    "A, G, R, J_w, L": _mutate_kinematics,
    "J_w_dot w_dot, L_dot, C_L": _mutate_reduced,
}


def _key(row: Row) -> tuple:
    return row.verdict, row.correction


def mark_model_independent(rows: list[Row], model, unicycle, table: Mapping,
                           statements: Mapping | None) -> list[Row]:
    """The rows with ``model_independent`` computed: the check runs once more on every
    model of :data:`MUTANTS`, and a row whose verdict and correction do not move on any
    of them is model-independent (it tests the print's own algebra, e.g. a block
    product, or the constrained solve the check builds, not the derivation's matrices).
    """
    moved: dict[tuple[str, str], list[str]] = {}
    # the mutant runs compute only what decides whether a row moves (_Evaluator.reference)
    ev = _Evaluator(reference={(r.equation, r.entry): r for r in rows})
    for name, mutate in MUTANTS.items():
        m_model, m_unicycle = mutate(model, unicycle)
        other = {(r.equation, r.entry): r for r in _compare_all(m_model, m_unicycle, table,
                                                                  statements, ev)}
        for r in rows:
            o = other.get((r.equation, r.entry))
            if o is None or _key(o) != _key(r):
                moved.setdefault((r.equation, r.entry), []).append(name)
    return [dataclasses.replace(r, model_independent=(r.equation, r.entry) not in moved,
                                moved_by=tuple(moved.get((r.equation, r.entry), ())))
            for r in rows]


def run_paper_check(model=None, printed: Mapping[str, Mapping[str, sp.Expr]] | None = None,
                    unicycle=None, statements: Mapping | None = None,
                    independence: bool = True) -> list[Row]:
    """Compare every printed entry and statement with the derivation.

    Parameters
    ----------
    model : the derived :class:`~derivation.model.SymbolicModel` (default: the
        paper's, eta = (r dphi_r/2, r dphi_l/2)).
    printed : the printed entries, keyed like :data:`derivation.paper.PRINTED`
        (default: that transcription); missing equations fall back to it.
    unicycle : the model in the basis eta = (v, omega), for (46) (default: derived).
    statements : the printed statements, keyed like :data:`derivation.paper.STATEMENTS`
        (default: that transcription); missing keys fall back to it.
    independence : compute each row's ``model_independent``
        (:func:`mark_model_independent`: the check once more on each of
        :data:`MUTANTS`); False leaves it None.
    """
    from ..derivation.model import symbolic_model

    model = model or symbolic_model()
    unicycle = unicycle or symbolic_model(auxiliary="unicycle")
    table = {**paper.PRINTED, **(printed or {})}
    rows = _compare_all(model, unicycle, table, statements)
    if independence:
        rows = mark_model_independent(rows, model, unicycle, table, statements)
    return rows


def _cut(text: str | None, width: int) -> str:
    text = "" if text is None else " ".join(str(text).split())
    return text if len(text) <= width else text[: width - 3] + "..."


def _model_note(row: Row) -> str:
    """'independent' (computed), 'by constr.' (the derivation makes it hold), both, or ''."""
    notes = (["independent"] if row.model_independent else []) + (
        ["by constr."] if row.by_construction else [])
    return ", ".join(notes)


def format_table(rows: Iterable[Row], width: int = 44, correction_width: int = 90) -> str:
    """A plain-text table; long expressions are cut to ``width`` characters.  The column
    'model' says which rows are model-independent (computed) or hold by construction."""
    rows = list(rows)
    head = ("eq", "entry", "printed", "derived", "verdict", "model", "correction")
    data = [(r.equation, r.entry, _cut(r.printed, width), _cut(r.derived, width), r.verdict,
             _model_note(r), _cut(r.correction, correction_width)) for r in rows]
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
    ("missing factor", "missing factor"),
    ("missing term", "missing term(s)"),
    ("extra term", "extra term(s)"),
    ("transpose", "missing transpose"),
    ("swapped (read", "two symbols swapped"),
    ("lambda_0", "missing lambda_0 in the force relation"),
    ("ill-formed", "ill-formed (dimension) as printed"),
    ("no simple correction", "no simple correction found"),
    ("no single-edit correction", "no simple correction found"),
)


def correction_kinds(text: str | None) -> list[str]:
    """The kinds of correction a correction text names (for :func:`summary`)."""
    if not text:
        return []
    kinds = []
    for key, label in _KINDS:
        if key in text and label not in kinds:
            kinds.append(label)
    return kinds


def counts(rows: Iterable[Row]) -> dict[str, dict[str, int]]:
    """{kind: {"rows", "agree", "differ"}} for the kinds ENTRY, STATEMENT, DERIVED."""
    out = {}
    rows = list(rows)
    for kind in (ENTRY, STATEMENT, DERIVED):
        sel = [r for r in rows if r.kind == kind]
        out[kind] = {"rows": len(sel), "agree": sum(r.verdict == AGREES for r in sel),
                     "differ": sum(r.verdict == DIFFERS for r in sel)}
    return out


def summary(rows: Iterable[Row]) -> str:
    """Counts by kind of row, the kinds of correction found, the rows that are
    model-independent (computed) or hold by construction, and the readings taken of
    ambiguous places in the print."""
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
    for kind, c in counts(rows).items():
        plural = {ENTRY: "printed entries", STATEMENT: "printed statements",
                  DERIVED: "derived extra checks"}[kind]
        lines.append(f"  {c['rows']} {plural}: {c['agree']} agree, {c['differ']} differ")
    if by_eq:
        lines.append("differing rows by equation: "
                     + ", ".join(f"({k}) {v}" for k, v in by_eq.items()))
    if kinds:
        lines.append("corrections found: " + "; ".join(f"{k} x{v}" for k, v in kinds.items()))
    indep = [f"({r.equation}) {r.entry}" for r in rows if r.model_independent]
    if any(r.model_independent is not None for r in rows):
        lines.append(f"model-independent ({len(indep)} rows: verdict and correction unchanged "
                     f"on each of the {len(MUTANTS)} mutated models, with "
                     + "; ".join(MUTANTS) + f" replaced): {', '.join(indep)}")
        moved: dict[tuple[str, ...], list[str]] = {}
        for r in rows:
            if r.kind != ENTRY and r.moved_by and len(r.moved_by) < len(MUTANTS):
                moved.setdefault(r.moved_by, []).append(f"({r.equation}) {r.entry}")
        for by, which in moved.items():
            lines.append(f"moved only by replacing {' / '.join(by)}: " + ", ".join(which))
    fixed: dict[str, list[str]] = {}
    for r in rows:
        if r.by_construction:
            fixed.setdefault(r.by_construction, []).append(f"({r.equation}) {r.entry}")
    for why, which in fixed.items():
        lines.append(f"{len(which)} rows ({', '.join(which)}) {why}")
    compared = {r.equation for r in rows}
    for eq, notes in paper.NOTES.items():
        if eq in compared:
            for entry, note in notes.items():
                lines.append(f"reading ({eq}) {entry}: {note}")
    return "\n".join(lines)


def _main() -> None:  # pragma: no cover - convenience
    rows = run_paper_check()
    print(format_table(rows))
    print()
    print(summary(rows))


if __name__ == "__main__":  # pragma: no cover
    _main()


__all__ = ["AGREES", "DERIVED", "DIFFERS", "ENTRY", "MUTANTS", "STATEMENT", "Mutated", "Row",
           "compare", "counts", "correction_kinds", "display", "find_correction",
           "format_table", "implied_basis", "mark_model_independent", "run_paper_check",
           "search_statement",
           "short", "simplify_small", "statement_holds", "statement_rows", "summary"]


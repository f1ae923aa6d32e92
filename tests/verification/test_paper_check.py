"""The paper's printed equations (section 5 and the statements of sections 2-3)
against the first-principles derivation: what agrees, what differs, and the
correction the check names for each difference."""

from __future__ import annotations

import time

import numpy as np
import pytest
import sympy as sp

from posforce.derivation import paper, robot
from posforce.derivation.model import symbolic_model
from posforce.verification.paper_check import (
    AGREES,
    DERIVED,
    DIFFERS,
    ENTRY,
    STATEMENT,
    Row,
    compare,
    counts,
    find_correction,
    format_table,
    run_paper_check,
    statement_rows,
    summary,
)

FIELDS = ["equation", "entry", "printed", "derived", "verdict", "correction", "kind",
          "model_independent", "by_construction"]


@pytest.fixture(scope="module")
def models():
    return symbolic_model(), symbolic_model(auxiliary="unicycle")


@pytest.fixture(scope="module")
def run(models):
    model, unicycle = models
    t0 = time.perf_counter()
    rows = run_paper_check(model, unicycle=unicycle)
    return rows, time.perf_counter() - t0


@pytest.fixture(scope="module")
def rows(run):
    return run[0]


@pytest.fixture(scope="module")
def row(rows):
    table = {(r.equation, r.entry): r for r in rows}
    assert len(table) == len(rows), "duplicate (equation, entry) rows"
    return lambda eq, entry: table[(eq, entry)]


def _differs(r: Row, *words: str) -> None:
    assert r.verdict == DIFFERS, r
    for w in words:
        assert w in (r.correction or ""), (w, r.correction)


# ------------------------------------------------------------------ structure
def test_rows_have_exactly_the_documented_fields(rows):
    assert rows
    for r in rows:
        assert list(r.as_dict()) == FIELDS
        assert r.verdict in (AGREES, DIFFERS)
        assert r.kind in (ENTRY, STATEMENT, DERIVED)
        assert r.model_independent in (True, False)
        if r.verdict == DIFFERS:
            assert r.correction, r


def test_every_printed_entry_of_section_5_is_compared(rows):
    entries = {(r.equation, r.entry) for r in rows}
    for eq, table in paper.PRINTED.items():
        for name, expr in table.items():
            if expr != 0:
                assert (eq, name) in entries, (eq, name)
    for eq in ("40", "41", "D", "42", "45", "48"):
        letter = paper.matrix_shape(eq)[0]
        assert (eq, f"{letter} zeros") in entries



# ------------------------------------------------------------------ (40) Q
def test_printed_Q11_omits_the_platform_mass(row):
    for name in ("Q11", "Q22"):
        _differs(row("40", name), "missing term", "mc")


def test_printed_Q_platform_arm_coupling_uses_theta_where_the_arm_yaw_is_meant(row):
    expected = {"Q13": "s0 -> s01", "Q16": "s0 -> s01", "Q17": "c0 -> c01",
                "Q26": "c0 -> c01", "Q27": "s0 -> s01"}
    for name, swap in expected.items():
        _differs(row("40", name), "swapped angle", swap)
        transposed = name[0] + name[2] + name[1]
        _differs(row("40", transposed), "swapped angle", swap)


def test_printed_Q23_lacks_the_arm_yaw_and_the_factor_cos_q2(row):
    _differs(row("40", "Q23"), "c0 -> c01", "missing factor c2")


def test_printed_Q33_misses_Ic_and_m1_d2_and_has_a_spurious_link1_term(row):
    _differs(row("40", "Q33"), "missing terms", "Ic", "d**2*m1", "extra term", "l1*m1")


def test_printed_Q_arm_block_and_zero_pattern_agree(row):
    for name in ("Q36", "Q63", "Q37", "Q73", "Q66", "Q77", "Q zeros"):
        assert row("40", name).verdict == AGREES, row("40", name)


# ------------------------------------------------------------------ (41) C
def test_printed_C23_lacks_the_factor_a(row):
    _differs(row("41", "C23"), "missing factor a", "c01*dq2*s2")
    _differs(row("41", "(C dq)_2"), "missing factor a")


def test_printed_C_m1_l1_terms_are_spurious(row):
    _differs(row("41", "C33"), "extra terms", "l1*m1")
    _differs(row("41", "C36"), "extra term", "l1*m1")
    _differs(row("41", "C63"), "extra term", "l1*m1")
    _differs(row("41", "(C dq)_3"), "extra terms", "l1*m1")
    _differs(row("41", "(C dq)_6"), "extra term", "l1*m1")


def test_printed_C_other_entries_agree_with_the_christoffel_C(row):
    for name in ("C13", "C16", "C17", "C26", "C27", "C37", "C66", "C67", "C73", "C76",
                 "C zeros", "(C dq)_1", "(C dq)_7"):
        assert row("41", name).verdict == AGREES, row("41", name)


# ------------------------------------------------------------------ D, (42), (45), (46), (48)
def test_printed_gravity_has_the_wrong_sign(row):
    r = row("D", "D7")
    _differs(r, "sign flip of the whole entry")
    assert row("D", "D zeros").verdict == AGREES


def test_printed_A_agrees(rows):
    a_rows = [r for r in rows if r.equation == "42"]
    assert len(a_rows) == 11
    assert all(r.verdict == AGREES for r in a_rows)


def test_printed_G_agrees_up_to_the_L_R_typo(rows, row):
    for name in ("G31", "G32"):
        _differs(row("45", name), "symbol typo L -> l")
        assert "then" not in row("45", name).correction
    for name in ("G42", "G51"):
        _differs(row("45", name), "symbol typo R -> r")
        assert "then" not in row("45", name).correction
    for r in rows:
        if r.equation == "45" and r.entry not in ("G31", "G32", "G42", "G51"):
            assert r.verdict == AGREES, r


def test_printed_R_belongs_to_the_unicycle_basis(row):
    for name in ("R11", "R12", "R21", "R22"):
        _differs(row("46", name), "unicycle basis", "(v, omega)", "r dphi_r/2")
    det = row("46", "det R")
    _differs(det, "unicycle")
    assert det.printed == "1/e"
    assert det.derived == "-l/(2*e)"


def test_the_basis_a_printed_R_belongs_to_is_solved_from_the_print(models):
    # an R with its rows exchanged belongs to eta = (r dphi_l/2, r dphi_r/2): named by
    # solving eta = R (dh/dq_m) q_m_dot, not by comparing with a hand-picked model
    from posforce.verification.paper_check import _Evaluator, _R_rows

    model, unicycle = models
    swapped = {paper.entry_name("46", i, j): model.R[1 - i, j] for i in range(2)
               for j in range(2)}
    swapped["det R"] = paper.PRINTED["46"]["det R"]
    rows = {r.entry: r for r in _R_rows(model, unicycle, swapped, _Evaluator())}
    for name in ("R11", "R12", "R21", "R22"):
        _differs(rows[name], "eta = (dphi_l*r/2, dphi_r*r/2)", "solved from the print")
        assert "unicycle" not in rows[name].correction


def test_printed_J_zeta_agrees(row):
    assert row("48", "J14").verdict == AGREES
    assert row("48", "J zeros").verdict == AGREES


# ------------------------------------------------------------------ (10), (14)
def test_eq10_bottom_left_velocity_block_swaps_G_and_Gdot(rows, row):
    _differs(row("10", "C block 21"), "Gdot and G swapped", "Cav @ G + Qav @ Gdot")
    others = [r for r in rows if r.equation == "10" and r.entry != "C block 21"]
    assert len(others) == 8
    assert all(r.verdict == AGREES for r in others)


def test_eq14_block_formulas_agree_with_the_derived_M1_C1_D1_B1(rows):
    r14 = [r for r in rows if r.equation == "14"]
    assert len(r14) == 11
    assert all(r.verdict == AGREES for r in r14), [r for r in r14 if r.verdict != AGREES]


#: the rows whose verdict and correction no mutated model moves (computed)
MODEL_INDEPENDENT = {("10", f"{m} block {b}") for m, b in (
    ("M", 11), ("M", 12), ("M", 21), ("M", 22), ("C", 11), ("C", 12), ("C", 21), ("C", 22),
    ("B", 11))} | {("18", "L^T J_xi^T"), ("23", "Z")}


def test_exactly_these_rows_are_model_independent(rows):
    # computed by running the check on the mutated models of MUTANTS: (10)'s blocks are
    # block products of the model's own Q, C, G (C block 21 differs for any of them),
    # (23) Z is the KKT algebra of the check's constrained solve, and (18) holds for any
    # J_w with L built as its kernel
    assert {(r.equation, r.entry) for r in rows if r.model_independent} == MODEL_INDEPENDENT
    by_eq = {r.entry: r for r in rows if r.equation in ("19", "23", "33", "34")}
    # the relations after (23) depend on the model through J_w_dot w_dot = 0 (22)
    for entry in ("reduced dynamics", "lambda_h", "lambda_h rewritten", "force error"):
        assert "J_w_dot w_dot, L_dot, C_L" in by_eq[entry].moved_by, by_eq[entry]
    # no replaced matrix leaves an entry row unmoved
    assert all(r.moved_by for r in rows if r.kind == ENTRY)


def test_a_row_is_model_independent_only_if_no_mutant_moves_it(models, monkeypatch):
    # a mutant set that leaves Q, C, D alone cannot move the rows of (40): they would be
    # called model-independent -- so the marking really rests on the mutants
    from posforce.verification import paper_check as pc

    model, unicycle = models
    rows = pc._compare_all(model, unicycle, dict(paper.PRINTED), None)
    monkeypatch.setattr(pc, "MUTANTS", {k: v for k, v in pc.MUTANTS.items()
                                        if k != "Q, C, D, B"})
    marked = pc.mark_model_independent(rows, model, unicycle, dict(paper.PRINTED), None)
    q11 = next(r for r in marked if (r.equation, r.entry) == ("40", "Q11"))
    assert q11.model_independent and not q11.moved_by


def test_rows_held_by_construction_say_so(rows):
    for r in rows:
        if r.equation == "14":
            assert r.kind == STATEMENT and "reduction.linearized" in r.by_construction, r
        elif r.equation == "18":
            assert "kernel of J_w" in r.by_construction
        else:
            assert r.by_construction is None, r


# ------------------------------------------------------------------ (18)-(23)
def test_tangent_basis_annihilates_the_constraint_jacobian(row):
    assert row("18", "L^T J_xi^T").verdict == AGREES


def test_printed_reduced_dynamics_and_C_L_are_ill_formed_and_need_L(row):
    _differs(row("19", "reduced dynamics"), "ill-formed", "C1 @ dzeta", "missing factor L after C1")
    _differs(row("21", "C_L"), "ill-formed", "(3, 4)", "L.T @ (C1 @ L)")
    # ... which is right only because L_dot = 0 for this constraint
    assert row("21", "Ldot").verdict == AGREES and row("21", "Ldot").kind == DERIVED


def test_printed_Z_needs_a_transpose(row):
    _differs(row("23", "Z"), "ill-formed", "missing transpose",
             "inv(Jw @ inv(M1) @ Jw.T) @ Jw @ inv(M1)")
    assert row("23", "lambda_h").verdict == AGREES
    assert row("22", "Jdot_xi w_dot on the constraint").verdict == AGREES


# ------------------------------------------------------------------ (33)-(34)
def test_force_relation_33_misses_lambda_0(row):
    for entry in ("lambda_h rewritten", "lambda_h"):
        _differs(row("33", entry), "missing term +Z @ (C1 @ dw + D1 - B1 @ u_p)", "lambda_0")


def test_the_lambda_0_correction_is_found_for_a_rewritten_23(models):
    # the search exchanges symbols of the parsed source statement (u_p for u), whatever
    # the order of its terms; a string edit of "@ u)" found nothing here
    model, _ = models
    rewritten = {("23", "lambda_h"): ("lambda_h", "Z @ (C1 @ dw - B1 @ u + D1)")}
    after = {(r.equation, r.entry): r for r in statement_rows(model, rewritten)}
    assert after[("23", "lambda_h")].verdict == AGREES
    for key in (("33", "lambda_h rewritten"), ("33", "lambda_h"), ("34", "force error")):
        _differs(after[key], "missing term +Z @ (C1 @ dw - B1 @ u_p + D1)",
                 "lambda_0: the right side of (23) with u_p for u")


def test_the_L_dot_row_searches_its_correction(models):
    # a model whose L moves (L_dot != 0) with the C_L it then has: the check finds the
    # missing term of (21) among products of the model's quantities
    from posforce.verification.paper_check import Mutated, _Evaluator, _extra_rows

    model, _ = models
    Ldot = sp.zeros(4, 3)
    Ldot[3, 2] = sp.cos(robot.q1) * model.dw[2]
    CL = model.L.T * (model.M1 * Ldot + model.C1 * model.L)
    (r,) = _extra_rows(Mutated(model, Ldot=Ldot, CL=CL), _Evaluator())
    _differs(r, "misses the term +L.T @ M1 @ Ldot")
    (r0,) = _extra_rows(model, _Evaluator())
    assert r0.verdict == AGREES and r0.correction is None


def test_force_relation_34_misses_lambda_0(row):
    r = row("34", "force error")
    _differs(r, "missing term +Z @ (C1 @ dw + D1 - B1 @ u_p)", "lambda_0")
    assert r.printed.startswith("(1 + Kf) * e_lambda = -(Z @ M1 @")


# ------------------------------------------------------------------ statements as data
def test_every_printed_statement_comes_from_the_transcription(rows):
    stated = {(r.equation, r.entry) for r in rows if r.kind == STATEMENT}
    assert set(paper.STATEMENTS) <= stated
    assert stated - set(paper.STATEMENTS) == {("46", "det R")}
    for key, (lhs, rhs) in paper.STATEMENTS.items():
        r = next(x for x in rows if (x.equation, x.entry) == key)
        assert r.printed == f"{lhs} = {rhs}"


#: edits of printed statements: agreeing ones broken, differing ones corrected
EDITS = {
    ("14", "M1 block 12"): lambda lhs, rhs: (lhs, rhs.replace("Qva", "Qva.T @ G")),
    ("23", "lambda_h"): lambda lhs, rhs: (lhs, rhs.replace("- B1", "+ B1")),
    ("18", "L^T J_xi^T"): lambda lhs, rhs: ("L.T @ L", rhs),
    ("10", "C block 21"): lambda lhs, rhs: (lhs, "Cav @ G + Qav @ Gdot"),
    ("23", "Z"): lambda lhs, rhs: (lhs, rhs.replace("@ Jw)", "@ Jw.T)")),
    ("34", "force error"): lambda lhs, rhs: (lhs, rhs + " + Z @ (C1 @ dw + D1 - B1 @ u_p)"),
}


def test_editing_a_printed_statement_flips_its_verdict(models, row):
    model, _ = models
    edited = {key: edit(*paper.STATEMENTS[key]) for key, edit in EDITS.items()}
    after = {(r.equation, r.entry): r for r in statement_rows(model, edited)}
    for key in EDITS:
        assert after[key].verdict != row(*key).verdict, (row(*key), after[key])
    # the statements not edited keep their verdicts
    for key in paper.STATEMENTS:
        if key not in EDITS:
            assert after[key].verdict == row(*key).verdict, key


def test_statement_search_finds_only_corrections_that_hold():
    import ast as _ast

    from posforce.verification.paper_check import search_statement, statement_holds

    env = {"A": np.array([[1.0, 2.0], [3.0, 4.0]]), "x": np.array([1.0, -1.0]),
           "y": np.array([-1.0, 1.0])}
    lhs, rhs = _ast.parse("A @ x", mode="eval").body, _ast.parse("A.T @ x", mode="eval").body
    assert not statement_holds(lhs, rhs, [env])[0]
    found = search_statement(lhs, rhs, [env], ["A"], [])
    assert found.startswith("missing transpose") or "(read A @ x)" in found
    # nothing reconciles A x with a vector that no single edit reaches
    assert search_statement(lhs, _ast.parse("3 * x + 7 * y", mode="eval").body, [env], [],
                            []) is None


def test_summary_counts_entries_statements_and_derived_checks_separately(rows):
    c = counts(rows)
    assert c[ENTRY]["rows"] + c[STATEMENT]["rows"] + c[DERIVED]["rows"] == len(rows)
    assert c[STATEMENT]["rows"] == len(paper.STATEMENTS) + 1  # and the det R claim
    # zero patterns and the rows of C q_dot are the checker's own, not printed items
    derived = {r.entry for r in rows if r.kind == DERIVED}
    assert {"Q zeros", "C zeros", "(C dq)_2", "Ldot"} <= derived
    text = summary(rows)
    assert f"{c[ENTRY]['rows']} printed entries" in text
    assert f"{c[STATEMENT]['rows']} printed statements" in text
    assert f"{c[DERIVED]['rows']} derived extra checks" in text
    assert f"model-independent ({len(MODEL_INDEPENDENT)} rows" in text
    assert "holds by construction" in text


# ------------------------------------------------------------------ the check itself
def test_check_flags_a_corrupted_print(models):
    model, unicycle = models
    # flip the sign of an agreeing entry, through the full run
    corrupted = dict(paper.PRINTED["42"])
    corrupted["A11"] = -corrupted["A11"]
    rows = run_paper_check(model, printed={"42": corrupted}, unicycle=unicycle,
                           independence=False)
    a11 = next(r for r in rows if (r.equation, r.entry) == ("42", "A11"))
    _differs(a11, "sign flip of the whole entry")
    # a flipped term, a swapped angle, a dropped term, an extra term, a dropped factor
    th, q1, q2 = robot.theta, robot.q1, robot.q2
    c13 = paper.PRINTED["41"]["C13"]
    bad = c13 - 2 * robot.a * sp.sin(th + q1) * sp.sin(q2) * robot.dq[6]
    _differs(compare("41", "C13", bad, model.C[0, 2]), "sign flip of the term")
    bad = -robot.a * robot.d * sp.sin(th + q1) * sp.sin(q2)
    _differs(compare("40", "Q37", bad, model.Q[2, 6]), "swapped angle", "s01 -> s1")
    _differs(compare("40", "Q66", robot.b * sp.cos(q2) ** 2 + robot.mc, model.Q[5, 5]),
             "extra term mc")
    _differs(compare("40", "Q77", robot.b - robot.Ic, model.Q[6, 6]), "extra term")
    _differs(compare("40", "Q37", -robot.a * sp.sin(q1) * sp.sin(q2), model.Q[2, 6]),
             "missing factor d")
    _differs(compare("D", "D7", sp.S.Zero, model.D[6]), "missing term", "a*c2*g")


@pytest.mark.parametrize("eq", ["42", "45", "48"])
def test_check_flags_every_negated_entry(models, eq):
    model = models[0]
    derived = {"42": model.A, "45": model.G, "48": model.Jw}[eq]
    for name, expr in paper.PRINTED[eq].items():
        if expr == 0:
            continue
        letter, _, cols = paper.matrix_shape(eq)
        i, j = int(name[1]) - 1, int(name[2]) - 1
        r = compare(eq, name, -derived[i, j], derived[i, j])
        _differs(r, "sign flip of the whole entry")


def test_check_accepts_a_correct_print(models):
    model, unicycle = models
    r = compare("40", "Q11", model.Q[0, 0], model.Q[0, 0])
    assert r.verdict == AGREES and r.correction is None
    # the derived Q, C, D as the "printed" equations: every row of them agrees
    fixed = {
        "40": {paper.entry_name("40", i, j): model.Q[i, j] for i in range(7) for j in range(7)},
        "41": {paper.entry_name("41", i, j): model.C[i, j] for i in range(7) for j in range(7)},
        "D": {paper.entry_name("D", i): model.D[i] for i in range(7)},
    }
    rows = run_paper_check(model, printed=fixed, unicycle=unicycle, independence=False)
    for r in rows:
        if r.equation in fixed:
            assert r.verdict == AGREES, r


def test_an_equivalent_but_differently_written_print_agrees(models):
    model = models[0]
    th, q1, q2 = robot.theta, robot.q1, robot.q2
    # cos(theta + q1) written out, and a written with m2 l2 / 2
    written = -(robot.m2 * robot.l2 / 2) * sp.sin(q2) * (
        sp.cos(th) * sp.cos(q1) - sp.sin(th) * sp.sin(q1))
    assert compare("40", "Q17", written, model.Q[0, 6]).verdict == AGREES


def test_find_correction_names_the_typo_before_other_repairs(models):
    text = find_correction(2 / paper.R_print, 2 / robot.r)
    assert text == "symbol typo R -> r"
    text = find_correction(-2 / paper.R_print, 2 / robot.r)
    assert text.startswith("symbol typo R -> r; then sign flip")


# ------------------------------------------------------------------ rendering
def test_format_table_is_readable_and_cuts_long_expressions(rows):
    text = format_table(rows, width=40)
    lines = text.splitlines()
    assert lines[0].split()[:7] == ["eq", "entry", "printed", "derived", "verdict", "model",
                                    "correction"]
    assert len(lines) == len(rows) + 2
    assert "..." in text
    assert any(line.startswith("40") and "Q11" in line for line in lines)


def test_summary_counts_verdicts_and_lists_correction_kinds(rows):
    text = summary(rows)
    n_ok = sum(r.verdict == AGREES for r in rows)
    n_bad = len(rows) - n_ok
    assert f"{n_ok} agree, {n_bad} differ" in text
    for kind in ("symbol typo", "swapped angle", "missing term", "extra term",
                 "sign flip of the whole entry", "unicycle", "missing transpose",
                 "two symbols swapped", "lambda_0"):
        assert kind in text, kind

"""The identities the paper relies on hold for the derived model, and each check
rejects a model with the matrix it checks corrupted (verification.identities)."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from posforce.blocks import force as force_block
from posforce.derivation.numeric import NumericModel
from posforce.verification import identities as ids
from tests.doubles import corrupted

from . import mutants


@pytest.fixture(scope="module")
def M():
    return ids.default_model()


@pytest.fixture(scope="module")
def numeric(M):
    """The numeric model the software runs for M's inputs (its generated module)."""
    return NumericModel(inputs=M.inputs)


def flipped(matrix: sp.MatrixBase, i: int, j: int) -> sp.Matrix:
    """A copy with the sign of entry (i, j) flipped (which must not be zero)."""
    out = sp.Matrix(matrix)
    assert sp.expand(out[i, j]) != 0, "flip a non-zero entry"
    out[i, j] = -out[i, j]
    return out


def assert_holds(result: ids.CheckResult) -> None:
    assert isinstance(result, ids.CheckResult)
    assert result.holds, result.detail
    if result.method == "symbolic":
        assert result.residual == 0.0 and result.samples == 0
    else:
        assert result.method == "numeric" and result.samples > 0


def assert_fails(result: ids.CheckResult) -> None:
    assert not result.holds, result.detail


# --------------------------------------------------------------- generalized coordinates
def test_inertia_matrix_is_symmetric(M):
    result = ids.check_Q_symmetric(M)
    assert_holds(result)
    assert result.method == "symbolic" and result.equation == "(1)"


def test_symmetry_check_rejects_Q_with_one_entry_flipped(M):
    assert_fails(ids.check_Q_symmetric(corrupted(M, Q=flipped(M.Q, 0, 2))))


def test_Q_is_only_semidefinite_in_the_wheel_coordinates(M):
    result = ids.check_Q_semidefinite(M)
    assert_holds(result)
    assert "SEMI-definite" in result.detail
    assert "span(phi_l, phi_r)" in result.detail


def test_semidefinite_check_rejects_Q_with_a_negative_diagonal_entry(M):
    assert_fails(ids.check_Q_semidefinite(corrupted(M, Q=flipped(M.Q, 0, 0))))


def test_semidefinite_check_rejects_wheels_that_have_inertia(M):
    from posforce.derivation.robot import mc, r

    Q = sp.Matrix(M.Q)
    Q[4, 4] = mc * r**2 / 50  # phi_r no longer massless: null space is only phi_l
    result = ids.check_Q_semidefinite(corrupted(M, Q=Q))
    assert_fails(result)
    assert "found span(phi_l)" in result.detail


def test_equations_of_motion_are_the_euler_lagrange_equations_of_T_minus_V(M):
    result = ids.check_euler_lagrange(M)
    assert_holds(result)
    assert result.method == "symbolic"


def test_euler_lagrange_check_rejects_C_transposed_which_skew_and_power_accept(M):
    # C^T also makes Q_dot - 2C^T skew (C + C^T = Q_dot) and dq^T C^T dq = dq^T C dq,
    # so only the equations of motion themselves see the error.
    bad = corrupted(M, C=M.C.T)
    assert ids.check_Q_skew(bad).holds
    assert ids.check_power_balance(bad).holds
    assert_fails(ids.check_euler_lagrange(bad))


def test_inertia_is_skew_compatible_with_the_christoffel_C(M):
    result = ids.check_Q_skew(M)
    assert_holds(result)
    assert result.method == "symbolic"


def test_skew_check_rejects_C_with_a_flipped_sign(M):
    result = ids.check_Q_skew(corrupted(M, C=flipped(M.C, 0, 2)))
    assert_fails(result)
    assert result.method == "numeric" and result.residual > 1e-3


def test_energy_rate_equals_the_power_of_the_generalized_forces(M):
    result = ids.check_power_balance(M)
    assert_holds(result)
    assert result.method == "symbolic"


def test_power_balance_check_rejects_a_model_without_gravity(M):
    assert_fails(ids.check_power_balance(corrupted(M, D=sp.zeros(*M.D.shape))))


def test_power_balance_check_rejects_a_scaled_kinetic_energy(M):
    assert_fails(ids.check_power_balance(corrupted(M, kinetic=2 * M.kinetic)))


# --------------------------------------------------------------- nonholonomic platform
def test_G_spans_the_kernel_of_the_pfaffian_matrix(M):
    result = ids.check_AG_zero(M)
    assert_holds(result)
    assert result.method == "symbolic"


def test_kernel_check_rejects_G_with_a_flipped_yaw_rate(M):
    result = ids.check_AG_zero(corrupted(M, G=flipped(M.G, 2, 0)))
    assert_fails(result)
    assert "not zero" in result.detail


def test_platform_inertia_in_auxiliary_velocities_is_positive_definite(M):
    assert_holds(ids.check_platform_inertia_definite(M))


def test_platform_inertia_check_rejects_a_rank_deficient_G(M):
    G = sp.Matrix(M.G)
    G[:, 1] = G[:, 0]
    assert_fails(ids.check_platform_inertia_definite(corrupted(M, G=G)))


def test_R_inverts_the_decoupling_matrix(M):
    result = ids.check_dhGR_identity(M)
    assert_holds(result)
    assert result.method == "symbolic"


def test_decoupling_check_rejects_R_transposed(M):
    assert_fails(ids.check_dhGR_identity(corrupted(M, R=M.R.T)))


# --------------------------------------------------------------- linearizing coordinates
def test_inertia_in_linearizing_coordinates_is_positive_definite(M):
    assert_holds(ids.check_M1_definite(M))


def test_M1_definiteness_check_rejects_a_flipped_diagonal_entry(M):
    assert_fails(ids.check_M1_definite(corrupted(M, M1=flipped(M.M1, 3, 3))))


def test_linearized_inertia_is_skew_compatible_with_C1(M):
    result = ids.check_M1_skew(M)
    assert_holds(result)
    assert result.method == "symbolic"


def test_M1_skew_check_rejects_C1_without_the_T_dot_term(M):
    # C1 = T^T (C T + Q T_dot); dropping Q T_dot (the G_dot, R_dot terms of (14)) breaks it
    qdot = M.T * M.dw
    Cw = M.C.xreplace(dict(zip(M.dq, qdot, strict=True)))
    C1_bad = (M.T.T * Cw * M.T).applyfunc(sp.expand)
    assert_fails(ids.check_M1_skew(corrupted(M, C1=C1_bad)))


# --------------------------------------------------------------- constrained dynamics
def test_tangent_basis_annihilates_the_constraint_jacobian(M):
    result = ids.check_tangent_orthogonal(M)
    assert_holds(result)
    assert result.method == "symbolic"


def test_tangent_check_rejects_L_that_moves_the_constrained_joint(M):
    L = sp.Matrix(M.L)
    L[3, 2] = 1
    assert_fails(ids.check_tangent_orthogonal(corrupted(M, L=L)))


def test_reduced_inertia_is_positive_definite(M):
    assert_holds(ids.check_ML_definite(M))


def test_ML_definiteness_check_rejects_a_flipped_diagonal_entry(M):
    assert_fails(ids.check_ML_definite(corrupted(M, ML=flipped(M.ML, 2, 2))))


def test_reduced_inertia_is_skew_compatible_with_CL(M):
    result = ids.check_ML_skew(M)
    assert_holds(result)
    assert result.method == "symbolic"


def test_ML_skew_check_rejects_CL_with_a_flipped_sign(M):
    CL = sp.Matrix(M.CL)
    i, j = next((i, j) for i in range(3) for j in range(3) if sp.expand(CL[i, j]) != 0)
    assert_fails(ids.check_ML_skew(corrupted(M, CL=flipped(CL, i, j))))


def test_ML_skew_check_rejects_a_doubled_CL(M):
    assert_fails(ids.check_ML_skew(corrupted(M, CL=2 * M.CL)))


def test_Z_of_the_force_block_is_a_left_inverse_of_the_constraint_jacobian_transpose(M):
    result = ids.check_Z_inverse(M)
    assert_holds(result)
    assert "the force block's law (force.law.out" in result.detail


@pytest.mark.parametrize("wrong", [lambda M1: 7.0 * np.eye(4),
                                   lambda M1: np.diag([1.0, 2.0, 3.0, 4.0])],
                         ids=["7 I", "diag(1, 2, 3, 4)"])
def test_a_wrong_inertia_inside_Z_is_caught(M, numeric, monkeypatch, wrong):
    # the CasADi force bundle is what the force block's law calls: break its M1
    cm, _ = ids.force_law_callees(numeric)
    mutant = mutants.casadi_force_with(cm, mutants.wrong_M1(wrong))
    monkeypatch.setitem(cm.functions, "force", mutant)
    result = ids.check_Z_inverse(M, numeric=numeric)
    assert_fails(result)
    assert result.residual > 1e-3
    # Z M1 L = 0 cannot see it (J_w L = 0 annihilates any (J_w X J_w^T)^-1 J_w), as
    # its docstring says
    assert ids.check_Z_annihilates_tangent(M, numeric=numeric).holds


def test_a_wrong_Jw_inside_Z_is_caught(M, numeric, monkeypatch):
    cm, _ = ids.force_law_callees(numeric)
    monkeypatch.setitem(cm.functions, "force", mutants.casadi_force_with(cm, mutants.reversed_Jw))
    assert_fails(ids.check_Z_inverse(M, numeric=numeric))
    assert_fails(ids.check_Z_annihilates_tangent(M, numeric=numeric))


def test_Z_of_the_force_block_annihilates_tangent_motion(M):
    assert_holds(ids.check_Z_annihilates_tangent(M))


def test_the_unweighted_pseudo_inverse_in_the_force_block_is_caught_by_Z_M1_L(M, numeric,
                                                                             monkeypatch):
    # (J_w J_w^T)^-1 J_w is also a left inverse of J_w^T, but not the Z of (23); installed
    # where the force law finds z_m1 (its module's global)
    monkeypatch.setattr(force_block, "z_m1", mutants.unweighted_z_m1)
    assert ids.force_law_callees(numeric)[1] is mutants.unweighted_z_m1
    assert ids.check_Z_inverse(M, numeric=numeric).holds
    assert_fails(ids.check_Z_annihilates_tangent(M, numeric=numeric))


@pytest.fixture(scope="module")
def paper_diagrams():
    from posforce.simulation.diagram import build_diagram
    from posforce.simulation.scenario import paper_scenario

    return {case: build_diagram(paper_scenario(), case) for case in ("nonadaptive", "adaptive")}


def _force_of(diagram):
    return next(b for b in diagram.system.syslist if b.name == "force")


def test_the_Z_checks_evaluate_the_objects_a_force_block_is_built_from(M, paper_diagrams,
                                                                       monkeypatch):
    # a force block's law is built by calling the CasADi force bundle and z_m1 (looked up in
    # the force module); the Z checks build their block through the same objects, and its
    # law is the very Function of the paper diagram's force block
    from posforce.derivation.symbolic import casadi_model
    from posforce.simulation.diagram import build_diagram
    from posforce.simulation.scenario import paper_scenario

    diagram = paper_diagrams["nonadaptive"]
    numeric = diagram.controller_model
    cm, z_m1 = ids.force_law_callees(numeric)
    assert cm is casadi_model(numeric) and z_m1 is force_block.z_m1
    calls = []

    def spy(M1, Jw):
        calls.append(type(M1).__name__)
        return z_m1(M1, Jw)

    monkeypatch.setattr(force_block, "z_m1", spy)
    build_diagram(paper_scenario())  # the force block's law is built through it
    assert calls == ["SX"]
    assert_holds(ids.check_Z_inverse(M, samples=3, numeric=numeric))
    assert calls == ["SX", "SX"]  # the check's own block, built on symbols once
    default = ids.force_block(numeric)
    assert default.law.out.serialize() == _force_of(diagram).law.out.serialize()
    assert "force_Kf" in default.law.layout.slices


class _Spy:
    """Stands in for a casadi.Function and records every call (numeric or symbolic)."""

    def __init__(self, function):
        self.function, self.calls = function, []

    def __call__(self, *args):
        self.calls.append(args)
        return self.function(*args)


@pytest.mark.parametrize("case", ["nonadaptive", "adaptive"])
def test_the_Z_checks_evaluate_the_object_a_diagram_evaluation_calls(M, paper_diagrams, case,
                                                                    monkeypatch):
    import casadi as ca

    from posforce.simulation.engine import Engine

    diagram = paper_diagrams[case]
    block = _force_of(diagram)
    spy = _Spy(block.law.out)
    monkeypatch.setattr(block.law, "out", spy)
    # python-control's evaluation of the diagram calls the force block's law.out ...
    diagram.system.output(0.0, diagram.x0, np.zeros(0))
    assert len(spy.calls) >= 1
    # ... the engine composes it into its one right-hand side ...
    before = len(spy.calls)
    Engine(diagram, use_compiler=False)
    assert len(spy.calls) > before
    assert any(isinstance(a[2], ca.SX) for a in spy.calls[before:])  # on symbols
    # ... and the Z checks evaluate it, at their sampled points, and it holds
    before = len(spy.calls)
    result = ids.check_Z_inverse(M, samples=3, numeric=diagram.controller_model, force=block)
    assert_holds(result)
    calls = spy.calls[before:]
    assert len(calls) == 3 * 4  # a column of Z M1 per call
    assert len({tuple(np.asarray(c[2])[:7]) for c in calls}) == 3  # three distinct points
    assert_holds(ids.check_Z_annihilates_tangent(M, samples=3, numeric=diagram.controller_model,
                                                 force=block))


def test_a_mutant_of_the_diagrams_force_law_is_what_the_engine_runs_and_the_check_fails(
        M, paper_diagrams, monkeypatch):
    from posforce.blocks.force import force_law_function
    from posforce.simulation.engine import Engine

    diagram = paper_diagrams["nonadaptive"]
    block = _force_of(diagram)
    numeric = diagram.controller_model
    engine = Engine(diagram, use_compiler=False)
    u_f = engine.idx["u_f"]
    x = diagram.x0.copy()
    x[7:11] += 0.1  # off the reference (at x0 the feedback through Z M1 vanishes)
    good = engine.outputs(0.0, x)[u_f]
    # the law rebuilt with a wrong M1 in the model's force Function, installed on the
    # diagram's own block
    cm, _ = ids.force_law_callees(numeric)
    real = cm.function("force")
    with monkeypatch.context() as m:
        m.setitem(cm.functions, "force",
                  mutants.casadi_force_with(cm, mutants.wrong_M1(lambda M1: 7.0 * np.eye(4))))
        bad_law = force_law_function(numeric, "exact", False)
    monkeypatch.setattr(block.law, "out", bad_law.out)
    assert cm.function("force") is real  # only the block is broken
    assert_fails(ids.check_Z_inverse(M, numeric=numeric, force=block))
    assert ids.check_Z_inverse(M, numeric=numeric).holds  # a block built now is right
    # the engine composed from the diagram now runs the mutant: another u_f off x0
    bad = Engine(diagram, use_compiler=False).outputs(0.0, x)[u_f]
    assert np.all(np.isfinite(bad)) and not np.allclose(bad, good, rtol=1e-6, atol=0)


# --------------------------------------------------------------- generated code
def test_the_generated_functions_equal_the_symbolic_matrices(M):
    result = ids.check_generated_matches_symbolic(M, samples=4)
    assert_holds(result)
    assert "13 generated functions" in result.detail
    assert "13 CasADi Functions the blocks' laws are built from" in result.detail


@pytest.mark.parametrize("function, output, index", [("plant", "n1", (0,)),
                                                     ("generalized", "C", (0, 2))])
def test_a_dropped_coriolis_term_in_the_generated_code_is_caught(M, numeric, monkeypatch,
                                                                function, output, index):
    mutant, dropped = mutants.drop_term(numeric.fn, function, output, index)
    assert dropped  # one additive term of an entry of C (or of C1 w_dot + D1)
    monkeypatch.setattr(numeric.fn, function, mutant)
    result = ids.check_generated_matches_symbolic(M, samples=4, numeric=numeric)
    assert_fails(result)
    assert f"{function}.{output}" in result.detail


def test_a_wrong_entry_in_a_casadi_function_the_blocks_call_is_caught(M, numeric, monkeypatch):
    # the plant's law is built from the CasADi plant bundle: one entry of C1 w_dot + D1
    # off by 1e-6
    import casadi as ca

    from posforce.derivation.symbolic import casadi_model

    cm = casadi_model(numeric)
    assert "plant" in ids.casadi_functions(numeric)
    real = cm.function("plant")
    args = [ca.SX.sym(n, real.size1_in(i)) for i, n in enumerate(real.name_in())]
    outs = real.call(args)
    outs[2] = outs[2] + ca.vertcat(1e-6 * (1.0 + ca.fabs(outs[2][0])), ca.SX.zeros(3))
    mutant = ca.Function("plant", args, outs, real.name_in(), real.name_out())
    monkeypatch.setitem(cm.functions, "plant", mutant)
    result = ids.check_generated_matches_symbolic(M, samples=3, numeric=numeric)
    assert_fails(result)
    assert "casadi.plant.n1" in result.detail


def test_the_generated_code_check_evaluates_the_functions_the_blocks_and_engine_compose(
        M, monkeypatch):
    # every CasADi Function the blocks' laws and the engine fetch while a diagram is built
    # and composed is one the check evaluates (the same object)
    from posforce.derivation.symbolic import CasadiModel
    from posforce.simulation.diagram import build_diagram
    from posforce.simulation.engine import Engine
    from posforce.simulation.scenario import paper_scenario

    fetched: list = []
    real = CasadiModel.function

    def recording(self, name):
        f = real(self, name)
        fetched.append((name, f))
        return f

    monkeypatch.setattr(CasadiModel, "function", recording)
    diagram = build_diagram(paper_scenario(), "adaptive")
    Engine(diagram, use_compiler=False)
    used = dict(fetched)
    assert {"plant", "force", "allocation", "position", "tangent", "reduced"} <= set(used)
    fetched.clear()
    result = ids.check_generated_matches_symbolic(M, samples=2,
                                                  numeric=diagram.controller_model)
    assert_holds(result)
    checked = dict(fetched)
    for name, f in used.items():
        assert checked[name] is f, name


def test_a_wrong_inertia_in_the_generated_force_function_is_caught_by_the_comparison(
        M, numeric, monkeypatch):
    monkeypatch.setattr(numeric.fn, "force", mutants.with_wrong_M1(numeric.fn.force,
                                                                   lambda M1: 7 * np.eye(4)))
    result = ids.check_generated_matches_symbolic(M, samples=3, numeric=numeric)
    assert_fails(result)
    assert "force.M1" in result.detail


# --------------------------------------------------------------- regressor (35)
def test_reduced_model_is_linear_in_the_unknown_parameter(M):
    result = ids.check_regressor(M)
    assert_holds(result)
    assert result.method == "symbolic"


def test_regressor_check_rejects_a_scaled_regressor(M):
    assert_fails(ids.check_regressor(corrupted(M, Y=2 * M.Y)))


def test_regressor_check_rejects_a_known_part_that_hides_the_unknown(M):
    bad = corrupted(M, known=M.tau_reduced, Y=sp.zeros(*M.Y.shape))
    result = ids.check_regressor(bad)
    assert_fails(result)
    assert "depend on the unknowns b" in result.detail


# --------------------------------------------------------------- the machinery
def test_corrupted_copy_delegates_everything_else(M):
    bad = corrupted(M, Q=sp.zeros(7, 7))
    assert bad.Q == sp.zeros(7, 7)
    assert bad.C is M.C and bad.q is M.q
    with pytest.raises(AttributeError):
        bad.Q = M.Q


def test_prove_zero_uses_the_pythagorean_identity_and_refutes_a_nonzero_entry():
    x, y = sp.symbols("x y", real=True)
    assert ids.prove_zero(sp.Matrix([sp.sin(x + y) ** 2 + sp.cos(x + y) ** 2 - 1]))[0] is True
    assert ids.prove_zero(sp.Matrix([sp.sin(2 * x) - 2 * sp.sin(x) * sp.cos(x)]))[0] is True
    assert ids.prove_zero(sp.Matrix([sp.sin(x) ** 2 - 1]))[0] is False


def test_run_all_holds_on_the_derived_model_and_formats_a_table(M):
    results = ids.run_all(M)
    assert len(results) == len(ids.CHECKS)
    assert ids.all_hold(results), ids.format_results(results)
    table = ids.format_results(results)
    assert table.splitlines()[0].split() == ["identity", "equation", "method", "residual",
                                             "verdict", "note"]
    assert f"{len(results)} of {len(results)} identities hold" in table
    assert "FAILS" not in table


def test_the_identities_that_hold_by_construction_say_so_in_their_row(M):
    results = {r.name: r for r in ids.run_all(M, samples=3)}
    marked = {name for name, r in results.items() if r.by_construction}
    assert marked == {"A G = 0", "L^T J_w^T = 0", "M_L zr_dd + C_L zr_d + D_L = known + Y a"}
    assert "auxiliary_basis" in results["A G = 0"].by_construction
    assert "tangent_basis" in results["L^T J_w^T = 0"].by_construction
    table = ids.format_results(list(results.values()))
    lines = {line.split("  ")[0]: line for line in table.splitlines()}
    assert lines["A G = 0"].rstrip().endswith("by construction")
    assert not lines["Q symmetric"].rstrip().endswith("by construction")
    assert "by construction: L^T J_w^T = 0 (18): the derivation builds L" in table


def test_all_hold_and_the_table_report_a_failing_check(M):
    results = [ids.check_Q_symmetric(M), ids.check_Q_symmetric(
        corrupted(M, Q=flipped(M.Q, 0, 2)))]
    assert not ids.all_hold(results)
    assert "FAILS Q symmetric (1)" in ids.format_results(results)


def test_command_line_exits_zero_when_all_hold(capsys):
    assert ids.main(["--samples", "5"]) == 0
    out = capsys.readouterr().out
    assert "identities hold" in out


def test_a_check_falls_back_to_sampling_when_the_proof_is_given_up(M, monkeypatch):
    monkeypatch.setattr(ids, "MAX_OPS", 0)
    result = ids.check_dhGR_identity(M)
    assert_holds(result)
    assert result.method == "numeric" and "given up" in result.detail
    assert result.residual < 1e-9

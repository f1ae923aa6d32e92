"""The paper's theorems (sections 3-4) checked on simulated runs.

Each check takes a :class:`posforce.simulation.runner.RunResult` (and, where the theorem
needs the gains or the model, the scenario the theorem is *claimed* for) and
returns a :class:`TheoremResult`: the name, the equation, whether it holds, the
measured numbers and a one-paragraph account.

Where a scenario is passed, the Lyapunov functions are recomputed from the
run's states (q, w_dot, a_hat) with that scenario's reference and gains -- e, e_dot
and s = e_dot + Lambda e built here (:func:`tracking_errors`), not read from the
position block -- i.e. the function of the theorem as stated for the claimed gains;
the run may have been produced by a different (broken) controller, which is how the
tests show that a check can fail.  Without a scenario the run's recorded ``V`` is used.

Checks
------
* :func:`lyapunov_nonincreasing` -- V of (27) never increases (30).
* :func:`exponential_bound` -- V(t) <= V(0) exp(-(beta/alpha) t) of (28)-(32),
  with the observed decay rate for comparison.
* :func:`adaptive_lyapunov_nonincreasing` -- V_a of (37) never increases (39).
* :func:`constraint_decay` -- phi(t) follows phi_dd + 2 alpha phi_d + beta^2 phi = 0.
* :func:`force_error_sweep` -- the steady force error against the paper's (34)
  and against the relation the blocks imply, for several K_f.
* :func:`force_relation` -- that relation, sample by sample, on one run.
* :func:`loop_choice_invariance` -- "exact" and "sensor" force loops give the
  same position errors.

The force relation (derived from blocks/plant.py, blocks/force.py, blocks/allocation.py)
-------------------------------------------------------------------------------------
The plant chooses lambda_h so that phi_dd + 2 alpha phi_d + beta^2 phi = 0:
lambda_h = lam_free + lam_gain u with lam_free = S^-1 (J M1^-1 n1 - stab),
lam_gain = -S^-1 J M1^-1 B1, S = J M1^-1 J^T, n1 = C1 w_dot + D1,
stab = J_dot w_dot + 2 alpha J w_dot + beta^2 phi.  The allocation (24) gives
u = u_p - B1^-1 J^T u_f, and lam_gain B1^-1 J^T = -S^-1 S = -I, hence

    lambda_h = lambda_0 + u_f,   lambda_0 = lam_free + lam_gain u_p
             (= Z (C1 w_dot + D1 - B1 u_p) on the constraint, where stab = 0).

With (26), u_f = v + lambda_d - K_f e_lambda, v = Z M1 (w_d_dd - K1 e_w_d - K0 e_w):

    (I + K_f) e_lambda = lambda_0 + v.                                  (*)

The paper's (34) instead reads (I + K_f) e_lambda = -Z M1 (e_w_dd + K1 e_w_d + K0 e_w),
i.e. it replaces lambda_0 by -Z M1 w_dd; but on the constraint J w_dd = -J_dot w_dot
= 0, so Z M1 w_dd = S^-1 J w_dd = 0, and the paper's step drops lambda_0 entirely.
Moreover Z M1 x = S^-1 J x only sees the constrained component of x, and on the
constraint q2 = q2_d, q2_dot = q2_d_dot = 0: the right side of (34) and v vanish
identically, whatever the position errors.  (34) thus predicts e_lambda = 0 on the
constraint, while (*) gives e_lambda = lambda_0 / (1 + K_f): the contact force the
position torques alone would produce (dominated by link 2's weight resting on the
floor, u_p has no tau_2 component), divided by 1 + K_f.  Note that lambda_d does
not appear: (26) feeds lambda_d forward, so the steady error is
lambda_0 / (1 + K_f), not (lambda_0 - lambda_d) / (1 + K_f).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, optimize

from ..blocks.plant import PlantCore
from ..blocks.ports import as_matrix
from ..blocks.position import lyapunov_value
from ..errors import ModelError
from ..simulation.diagram import model_for, plant_model_for
from ..simulation.runner import RunResult, simulate
from ..simulation.scenario import Scenario

# ---------------------------------------------------------------------- results


@dataclass
class TheoremResult:
    """The outcome of one check.

    ``measured`` holds the numbers (floats) the verdict rests on; ``table`` rows
    (dicts) where the check is a sweep.
    """

    name: str
    equation: str
    holds: bool
    measured: dict = field(default_factory=dict)
    detail: str = ""
    table: list[dict] = field(default_factory=list)

    def __str__(self) -> str:
        verdict = "HOLDS" if self.holds else "FAILS"
        nums = ", ".join(f"{k} = {_num(v)}" for k, v in self.measured.items())
        return f"{self.name} [{self.equation}]: {verdict}; {nums}\n  {self.detail}"


@dataclass
class ForceSweep:
    """:func:`force_error_sweep`: the table and the two verdicts."""

    table: list[dict]
    paper_claim: TheoremResult  # (34): e_lambda -> 0 as the position errors vanish
    derived: TheoremResult      # (*): (1 + K_f) e_lambda = lambda_0 + v, 1/(1+K_f) scaling

    def format_table(self) -> str:
        cols = ("Kf", "steady_e_lambda", "predicted", "ratio", "paper_34", "scaled")
        head = ("K_f", "steady e_lam [N]", "predicted (*) [N]", "ratio", "(34) [N]",
                "(1+K_f) e_lam [N]")
        lines = [" | ".join(head), " | ".join("---" for _ in head)]
        for row in self.table:
            lines.append(" | ".join(_num(row[c]) for c in cols))
        return "\n".join(lines)


def _num(v) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        if v == 0 or (1e-3 <= abs(v) < 1e5):
            return f"{v:.4g}"
        return f"{v:.3e}"
    return str(v)


# ---------------------------------------------------------------------- helpers


def _check_run(run: RunResult) -> None:
    if run.t.size < 3:
        raise ValueError(f"run has {run.t.size} samples ({run.status}: {run.message})")


def reference_zeta(reference, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """zeta_d(t), zeta_d_dot(t), zeta_d_ddot(t) of the scenario's reference in closed form,
    zeta_d = offset + amplitude sin(frequency t + phase) (one row per time of an array t)."""
    off, amp, freq, ph = (np.asarray(getattr(reference, f), float)
                          for f in ("offset", "amplitude", "frequency", "phase"))
    arg = (np.outer(t, freq) if np.ndim(t) else freq * float(t)) + ph
    return off + amp * np.sin(arg), amp * freq * np.cos(arg), -amp * freq**2 * np.sin(arg)


def tracking_errors(run: RunResult, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """e and s of (25) along the run, built without the position block's outputs.

    e = zeta - zeta_d with zeta from the run's q (the model's kinematics) and zeta_d from
    the scenario's reference (:func:`reference_zeta`); e_dot = zeta_dot - zeta_d_dot with
    zeta_dot the free components of the run's w_dot; s = e_dot + Lambda e with the
    scenario's Lambda (the claimed one).
    """
    model = model_for(scenario)
    q = np.asarray(run.signals["q"], float)
    dw = np.asarray(run.signals["dw"], float)
    free = list(model.free_w)
    zeta = np.array([model.fn.zeta(qn, model.p)[0][free] for qn in q])
    zd, dzd, _ = reference_zeta(scenario.reference, run.t)
    e = zeta - zd
    de = dw[:, free] - dzd
    Lam = as_matrix(scenario.gains.Lambda, len(free))
    return e, de + e @ Lam.T


def _lyapunov(run: RunResult, scenario: Scenario | None, adaptive: bool) -> np.ndarray:
    """V of (27) (or V_a of (37)) along the run.

    Without a scenario: the run's recorded V.  With one: recomputed from q, w_dot (and
    a_hat) with that scenario's Lambda (in s, :func:`tracking_errors`, not the position
    block's s), K_p (and Gamma) and its true parameters.
    """
    if scenario is None:
        return np.asarray(run.signals["V"], float)[:, 0]
    model = model_for(scenario)
    Kp = as_matrix(scenario.gains.Kp, 3)
    q = np.asarray(run.signals["q"], float)
    e, s = tracking_errors(run, scenario)
    V = np.empty(len(run.t))
    a_true = model.theta_vector()
    Gi = np.linalg.inv(as_matrix(scenario.gains.Gamma, len(a_true))) if adaptive else None
    a_hat = np.asarray(run.signals["a_hat"], float) if adaptive else None
    for n in range(len(run.t)):
        at = a_hat[n] - a_true if adaptive else None
        V[n] = lyapunov_value(model.ML(q[n]), s[n], e[n], Kp, at, Gi)
    return V


def _largest_increase(t: np.ndarray, V: np.ndarray) -> tuple[float, float, float]:
    """Largest rise V(t_j) - min_{i<=j} V(t_i) (not just one step), and its times."""
    running_min = np.minimum.accumulate(V)
    rise = V - running_min
    j = int(np.argmax(rise))
    i = int(np.argmax(V[: j + 1] == running_min[j]))
    return float(rise[j]), float(t[i]), float(t[j])


def _nonincreasing(run: RunResult, scenario: Scenario | None, rel_tol: float,
                   adaptive: bool, name: str, equation: str) -> TheoremResult:
    _check_run(run)
    V = _lyapunov(run, scenario, adaptive)
    t = run.t
    V0 = float(V[0])
    rise, t_from, t_to = _largest_increase(t, V)
    scale = abs(V0) if V0 != 0 else 1.0
    holds = bool(np.all(np.isfinite(V))) and rise <= rel_tol * scale and V0 >= 0
    if run.status != "completed":
        holds = False
    step = float(np.max(np.diff(V)))
    measured = {
        "V0": V0, "V_end": float(V[-1]), "V_min": float(np.min(V)),
        "largest_increase": rise, "largest_increase_rel": rise / scale,
        "largest_step_increase": step, "rel_tol": rel_tol,
        "increase_from_t": t_from, "increase_to_t": t_to,
    }
    source = "recomputed with the claimed gains" if scenario is not None else "recorded"
    detail = (f"{source} V over {t.size} samples on [0, {t[-1]:g}] s ({run.status}): "
              f"V(0) = {V0:.6g}, V(end) = {V[-1]:.3g}; the largest rise above the running "
              f"minimum is {rise:.3g} ({rise / scale:.2e} of |V(0)|, tolerance "
              f"{rel_tol:.0e}) from t = {t_from:.2f} to {t_to:.2f} s")
    if V0 < 0:
        detail += "; V(0) < 0: the function is not positive definite"
    if run.status != "completed":
        detail += f"; the run did not complete ({run.message})"
    return TheoremResult(name, equation, holds, measured, detail)


# ---------------------------------------------------------------------- (27), (30)


def lyapunov_nonincreasing(run: RunResult, rel_tol: float = 1e-9,
                           scenario: Scenario | None = None) -> TheoremResult:
    """V = 1/2 s^T M_L s + 1/2 e^T K_p e (27) never increases along the run (30).

    The largest rise of V above its running minimum must stay below
    ``rel_tol * V(0)`` (integration error: on the paper's run V falls by 13 decades
    and the rise at the integration floor is ~1e-12 V(0)).  ``scenario``: see the
    module docstring.
    """
    return _nonincreasing(run, scenario, rel_tol, False, "V nonincreasing",
                          "(27), (30): dV/dt = -s^T K_d s - e^T K_p Lambda e <= 0")


def adaptive_lyapunov_nonincreasing(run: RunResult, rel_tol: float = 1e-9,
                                    scenario: Scenario | None = None) -> TheoremResult:
    """V_a = V + 1/2 a~^T Gamma^-1 a~ (37) never increases along an adaptive run (39)."""
    if not np.asarray(run.signals.get("a_hat", np.zeros((1, 0)))).size:
        raise ValueError("adaptive_lyapunov_nonincreasing needs an adaptive run")
    return _nonincreasing(run, scenario, rel_tol, True, "V_a nonincreasing",
                          "(37), (39): dV_a/dt = -s^T K_d s - e^T K_p Lambda e <= 0")


# ---------------------------------------------------------------------- (28)-(32)


def constraint_branches(model, q: np.ndarray) -> list[np.ndarray]:
    """The distinct values of the constrained coordinates on phi = 0 near q.

    The model's own solver (:meth:`NumericModel.solve_constrained`) started from the
    constrained coordinates of ``q``, from their mirror images pi - q_c, and from a few
    fixed values; roots that coincide (within 1e-9 modulo 2 pi) are kept once.
    """
    idx = model.constrained_q
    base = np.array(q, dtype=float)
    starts = [base[idx], math.pi - base[idx]] + [np.full(len(idx), v)
                                                  for v in (-1.2, -0.5, 0.5, 1.2)]
    roots: list[np.ndarray] = []
    for start in starts:
        trial = base.copy()
        trial[idx] = start
        try:
            root = model.solve_constrained(trial)[idx]
        except ModelError:
            continue
        wrapped = (root + math.pi) % (2 * math.pi) - math.pi
        if not any(np.max(np.abs(wrapped - r)) < 1e-9 for r in roots):
            roots.append(wrapped)
    if not roots:
        raise ModelError("constraint: the solver finds no point of phi = 0")
    return roots


def sup_lambda_max_ML(scenario: Scenario, n_theta: int = 61, n_q1: int = 121,
                      refine: bool = True) -> dict:
    """sup over configurations on the constraint of lambda_max(M_L(q)).

    M_L does not depend on (x, y) or the wheel angles; on the constraint the
    constrained coordinates take one of the roots of phi = 0 that the model's solver
    finds (:func:`constraint_branches`), so the sup is over (theta, q1, branch).  A
    grid of n_theta x n_q1 points on [-pi, pi)^2 for every branch, then a Nelder-Mead
    refinement from the best grid point.
    """
    model = model_for(scenario)
    q0 = model.initial_state()
    idx = model.constrained_q
    branches = constraint_branches(model, q0)

    def lam(theta: float, q1: float, branch: np.ndarray) -> float:
        q = q0.copy()
        q[2], q[5] = theta, q1
        q[idx] = branch
        return float(np.linalg.eigvalsh(model.ML(q))[-1])

    best, arg = -np.inf, None
    lam_min = np.inf
    thetas = np.linspace(-math.pi, math.pi, n_theta, endpoint=False)
    q1s = np.linspace(-math.pi, math.pi, n_q1, endpoint=False)
    theta_spread = 0.0  # how much lambda_max changes with theta at fixed q1
    q1_range = [np.inf, -np.inf]  # lambda_max's range over q1 (at the first theta)
    for b in branches:
        lmax = np.empty((n_theta, n_q1))
        for i, th in enumerate(thetas):
            for j, q1 in enumerate(q1s):
                q = q0.copy()
                q[2], q[5] = th, q1
                q[idx] = b
                ev = np.linalg.eigvalsh(model.ML(q))
                lam_min = min(lam_min, float(ev[0]))
                lmax[i, j] = ev[-1]
                if ev[-1] > best:
                    best, arg = float(ev[-1]), (float(th), float(q1), b)
        theta_spread = max(theta_spread, float(np.max(np.ptp(lmax, axis=0))))
        q1_range = [min(q1_range[0], float(lmax[0].min())), max(q1_range[1],
                                                                 float(lmax[0].max()))]
    grid_best = best
    if refine and arg is not None:
        res = optimize.minimize(lambda x: -lam(x[0], x[1], arg[2]), np.array(arg[:2]),
                                method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-10})
        best = max(best, float(-res.fun))
    return {"sup": best, "grid_sup": grid_best, "inf_lambda_min": lam_min,
            "theta_spread": theta_spread, "q1_min": q1_range[0], "q1_max": q1_range[1],
            "samples": len(branches) * n_theta * n_q1, "argmax_theta": arg[0],
            "argmax_q1": arg[1]}


def _fit_rate(t: np.ndarray, y: np.ndarray) -> float:
    """-slope of the least-squares line through (t, log y)."""
    if t.size < 2:
        return float("nan")
    slope = np.polyfit(t, np.log(y), 1)[0]
    return float(-slope)


def exponential_bound(run: RunResult, scenario: Scenario, floor_rel: float = 1e-9,
                      slack: float = 1e-9) -> TheoremResult:
    """V(t) <= V(0) exp(-(beta/alpha) t) (32).

    alpha = max(1/2 sup_q lambda_max(M_L), 1/2 lambda_max(K_p)) (28),
    beta = min(lambda_min(K_d), lambda_min(K_p Lambda)) (30), from ``scenario``'s
    gains (the claimed ones); V is recomputed with them.  The bound holds when
    V(t) <= bound(t) + slack V(0) for every sample.  Also reported: the decay rate
    observed, a least-squares fit of log V over the samples with V > floor_rel V(0)
    (below that the integration floor dominates), and the smallest instantaneous
    rate -d log V / dt over those samples -- the rate the proof bounds from below.
    """
    _check_run(run)
    g = scenario.gains
    Kp, Kd, Lam = (as_matrix(x, 3) for x in (g.Kp, g.Kd, g.Lambda))
    ml = sup_lambda_max_ML(scenario)
    alpha = max(0.5 * ml["sup"], 0.5 * float(np.max(np.linalg.eigvals(Kp).real)))
    beta = min(float(np.min(np.linalg.eigvalsh((Kd + Kd.T) / 2))),
               float(np.min(np.linalg.eigvals(Kp @ Lam).real)))
    rate = beta / alpha
    t = run.t
    V = _lyapunov(run, scenario, adaptive=False)
    V0 = float(V[0])
    bound = V0 * np.exp(-rate * t)
    ok = bool(np.all(np.isfinite(V))) and V0 > 0 and run.status == "completed"
    excess = V - bound
    holds = ok and bool(np.all(excess <= slack * abs(V0)))
    # the same proof with matched constants: s^T K_d s >= (2 lambda_min(K_d) / sup
    # lambda_max(M_L)) 1/2 s^T M_L s and e^T K_p Lambda e >= 2 mu 1/2 e^T K_p e, mu the
    # smallest generalized eigenvalue of (sym(K_p Lambda), K_p)
    try:
        mu = float(linalg.eigh((Kp @ Lam + (Kp @ Lam).T) / 2, (Kp + Kp.T) / 2,
                               eigvals_only=True)[0])
        sharper = min(2.0 * float(np.min(np.linalg.eigvalsh((Kd + Kd.T) / 2))) / ml["sup"],
                      2.0 * mu)
    except (np.linalg.LinAlgError, ValueError):
        sharper = float("nan")
    later = t > 0
    ratio = V[later] / bound[later]
    j = int(np.argmax(ratio))
    worst_ratio, worst_t = float(ratio[j]), float(t[later][j])
    keep = V > floor_rel * abs(V0) if V0 > 0 else np.zeros_like(V, bool)
    # the contiguous head above the floor
    end = int(np.argmin(keep)) if not keep.all() else keep.size
    tf, Vf = t[:end], V[:end]
    fitted = _fit_rate(tf, Vf) if end >= 2 and V0 > 0 else float("nan")
    if end >= 3:
        inst = -np.diff(np.log(Vf)) / np.diff(tf)
        inst_min = float(np.min(inst))
    else:
        inst_min = float("nan")
    # the sharper bound is checked where V is above the integration floor only: it
    # reaches the floor (~1e-12 V(0) at rtol = 1e-6) within the horizon
    sharp_ratio = (float(np.max(Vf[1:] / (V0 * np.exp(-sharper * tf[1:]))))
                   if math.isfinite(sharper) and end >= 2 else float("nan"))
    measured = {
        "alpha": alpha, "beta": beta, "bound_rate": rate, "sup_lambda_max_ML": ml["sup"],
        "grid_sup_lambda_max_ML": ml["grid_sup"], "ML_samples": ml["samples"],
        "lambda_max_ML_theta_spread": ml["theta_spread"],
        "worst_ratio": worst_ratio, "worst_ratio_t": worst_t,
        "observed_rate_fit": fitted, "observed_rate_min_instantaneous": inst_min,
        "fit_window_end_t": float(tf[-1]) if end else 0.0,
        "conservatism": fitted / rate if rate > 0 else float("inf"),
        "sharper_rate": sharper, "sharper_worst_ratio": sharp_ratio,
    }
    detail = (f"alpha = max(1/2 * {ml['sup']:.5g}, 1/2 * lambda_max(K_p)) = {alpha:.5g} "
              f"(sup lambda_max(M_L) over {ml['samples']} grid points in (theta, q1) x both "
              f"roots of the constraint, refined by Nelder-Mead; lambda_max(M_L) ranges over "
              f"[{ml['q1_min']:.4g}, {ml['q1_max']:.4g}] with q1 and changes by at most "
              f"{ml['theta_spread']:.1e} with theta; M_L does not depend on (x, y)), "
              f"beta = {beta:.5g}, bound rate beta/alpha = {rate:.4g} "
              f"1/s.  Worst V/bound over t > 0: {worst_ratio:.3g} at t = {worst_t:.2f} s.  "
              f"Observed decay: fit of log V on [0, {measured['fit_window_end_t']:.2f}] s "
              f"(V > {floor_rel:.0e} V(0)) gives {fitted:.4g} 1/s, the slowest instantaneous "
              f"rate {inst_min:.4g} 1/s: the bound's rate is {measured['conservatism']:.3g}x "
              "slower than the observed one.  The same proof with matched constants, "
              "min(2 lambda_min(K_d) / sup lambda_max(M_L), 2 mu(K_p Lambda, K_p)), gives "
              f"{sharper:.4g} 1/s (worst V/bound {sharp_ratio:.3g} over the fit window)")
    if not ok:
        detail += f"; run {run.status}, V(0) = {V0:.4g}"
    return TheoremResult("exponential bound", "(28)-(32): V(t) <= V(0) exp(-beta t / alpha)",
                         holds, measured, detail)


# ---------------------------------------------------------------------- W(phi)


def _phi_analytic(t: np.ndarray, phi0: float, dphi0: float, alpha: float,
                  beta: float) -> np.ndarray:
    """Solution of phi_dd + 2 alpha phi_d + beta^2 phi = 0 (matrix exponential)."""
    A = np.array([[0.0, 1.0], [-beta * beta, -2.0 * alpha]])
    x0 = np.array([phi0, dphi0])
    return np.array([(linalg.expm(A * tk) @ x0)[0] for tk in t])


def constraint_rate(model, q: np.ndarray, dw: np.ndarray) -> np.ndarray:
    """phi_dot = J_w(q) w_dot, with J_w = d phi / d w from the plant's generated code."""
    Jw = model.fn.plant(np.asarray(q, float), np.asarray(dw, float), model.p)[5]
    return Jw @ np.asarray(dw, float)


def constraint_decay(run: RunResult, scenario: Scenario, rel_tol: float = 1e-4,
                     rate_rtol: float = 0.02, floor_rel: float = 1e-6) -> TheoremResult:
    """phi(t) follows the stabilization phi_dd + 2 alpha phi_d + beta^2 phi = 0.

    ``scenario`` supplies the claimed alpha, beta and the constraint.  phi(0) is read
    from the run's first sample and phi_dot(0) = J_w(q(0)) w_dot(0) from the plant's
    own constraint Jacobian (any constraint the scenario accepts); the simulated
    phi(t) is compared with the analytic solution.
    Holds when max |phi - phi_analytic| <= rel_tol |phi(0)| and the fitted decay
    rate matches the analytic solution's over the same window within rate_rtol.
    The predicted asymptotic rate is -max Re(root of s^2 + 2 alpha s + beta^2)
    (alpha for the double root alpha = beta, where phi = (phi0 + (dphi0 + alpha
    phi0) t) e^{-alpha t} decays a little slower than e^{-alpha t} over a finite
    window -- hence the comparison with the analytic solution's own fit).
    """
    _check_run(run)
    t = run.t
    phi = np.asarray(run.signals["phi"], float)[:, 0]
    q = np.asarray(run.signals["q"], float)
    dw = np.asarray(run.signals["dw"], float)
    phi0 = float(phi[0])
    dphi0 = float(constraint_rate(plant_model_for(scenario), q[0], dw[0])[0])
    a, b = float(scenario.alpha), float(scenario.beta)
    ref = _phi_analytic(t, phi0, dphi0, a, b)
    roots = np.roots([1.0, 2.0 * a, b * b])
    predicted_rate = float(-np.max(roots.real))
    scale = abs(phi0)
    if scale == 0:
        raise ValueError("constraint_decay needs a run that starts off the constraint "
                         "(Scenario(on_constraint=False, q0=...))")
    dev = float(np.max(np.abs(phi - ref)))
    j = int(np.argmax(np.abs(phi - ref)))
    keep = np.abs(phi) > floor_rel * scale
    end = int(np.argmin(keep)) if not keep.all() else keep.size
    # fit over the window the simulated phi stays above the floor; an underdamped phi
    # crosses zero, so the fitted slope is only compared with the analytic solution's
    # fitted over the same samples (the paper's case alpha = beta has no crossings)
    tf = t[:end]
    sim_fit = _fit_rate(tf, np.abs(phi[:end])) if end >= 2 else float("nan")
    ref_fit = _fit_rate(tf, np.abs(ref[:end])) if end >= 2 else float("nan")
    rate_ok = (math.isfinite(sim_fit) and math.isfinite(ref_fit)
               and abs(sim_fit - ref_fit) <= rate_rtol * abs(ref_fit))
    holds = run.status == "completed" and dev <= rel_tol * scale and rate_ok
    measured = {
        "phi0": phi0, "dphi0": dphi0, "alpha": a, "beta": b,
        "max_deviation": dev, "max_deviation_rel": dev / scale, "max_deviation_t": float(t[j]),
        "fitted_rate": sim_fit, "analytic_fitted_rate": ref_fit,
        "predicted_asymptotic_rate": predicted_rate,
        "fit_window_end_t": float(tf[-1]) if end else 0.0,
        "phi_end": float(phi[-1]),
    }
    kind = ("double root" if math.isclose(a, b) else
            "real roots" if a > b else "complex roots")
    detail = (f"phi(0) = {phi0:.5g} m, phi_dot(0) = {dphi0:.3g} m/s; claimed alpha = {a:g}, "
              f"beta = {b:g} ({kind} {', '.join(f'{r:.4g}' for r in roots)}).  Max |phi - "
              f"analytic| = {dev:.3g} m = {dev / scale:.2e} |phi(0)| at t = {t[j]:.2f} s "
              f"(tolerance {rel_tol:.0e}).  Fitted decay rate of |phi| on [0, "
              f"{measured['fit_window_end_t']:.2f}] s: {sim_fit:.4g} 1/s (analytic solution, "
              f"same window: {ref_fit:.4g}; asymptotic {predicted_rate:.4g})")
    return TheoremResult("constraint stabilization",
                         "W(phi) = phi_dd + 2 alpha phi_d + beta^2 phi = 0", bool(holds),
                         measured, detail)


# ---------------------------------------------------------------------- (33)-(34)


def desired_w(model, reference, t: float, q: np.ndarray):
    """w_d, w_d_dot, w_d_ddot at time t, from the scenario's reference alone.

    zeta_d(t) = offset + amplitude sin(frequency t + phase) and its derivatives, in
    closed form; the constrained coordinates of w_d from the model's constraint
    solver (:meth:`NumericModel.solve_constrained`, started at ``q``);
    w_d_dot = L zeta_d_dot, w_d_ddot = L zeta_d_ddot + L_dot zeta_d_dot (17).  (The
    reference block computes the same quantities by its own warm-started Newton
    iteration; this is the check's independent account.)

    Returns
    -------
    (w_d, dw_d, ddw_d, q_d): q_d is q with the manipulator coordinates of w_d.
    """
    z, dz, ddz = reference_zeta(reference, t)
    qd = np.array(q, dtype=float)
    for j, i in enumerate(model.free_w):
        if i >= 2:  # a manipulator coordinate: w index i is q index i + 3
            qd[i + 3] = z[j]
    qd = model.solve_constrained(qd)
    idx = model.constrained_q
    for _ in range(2):  # polish the solver's 1e-12 to round-off (e_w is multiplied by K0)
        phi, dphi = model.fn.tangent(qd, np.zeros(4), model.p)[:2]
        qd[idx] -= np.linalg.solve(dphi, phi)
    wd = np.empty(4)
    wd[model.free_w] = z
    wd[model.constrained_w] = qd[model.constrained_q]
    L = model.fn.reduced(qd, np.zeros(4), model.p)[3]
    dwd = L @ dz
    Ldot = model.fn.tangent(qd, dwd, model.p)[3]
    return wd, dwd, L @ ddz + Ldot @ dz, qd


def _force_terms(run: RunResult, scenario: Scenario) -> dict[str, np.ndarray]:
    """Along a nonadaptive run, computed without the force block's code:

    * lambda_0: the plant's own contact force (:func:`posforce.blocks.plant.contact` of
      the true plant's lam_free, lam_gain) under the position torques u_p alone;
    * v = Z M1 (w_d_dd - K1 e_w_d - K0 e_w) of (26), with w_d from the scenario's
      reference (:func:`desired_w`), w from the plant's kinematics and
      Z M1 = (J_w M1^-1 J_w^T)^-1 J_w from the plant's generated M1 and J_w (of the
      controller's parameters), not from the force block's generated function or
      :func:`posforce.blocks.force.z_m1`;
    * the right side of the paper's (34) (without 1 + K_f), with the plant's w_dd;
    * e_lambda as recorded (lambda_h of the contact block minus lambda_d).
    """
    model = model_for(scenario)
    plant_model = plant_model_for(scenario, model)
    core = PlantCore(plant_model)
    g = scenario.gains
    k = len(model.inputs.constraint)
    K0, K1 = as_matrix(g.K0, 4), as_matrix(g.K1, 4)
    q = np.asarray(run.signals["q"], float)
    dw = np.asarray(run.signals["dw"], float)
    up = np.asarray(run.signals["u_p"], float)
    u = np.asarray(run.signals["u"], float)
    n = len(run.t)
    lam0, v, rhs34 = (np.empty((n, k)) for _ in range(3))
    q_guess = q[0]
    for i, ti in enumerate(run.t):
        x = np.concatenate((q[i], dw[i]))
        _, MJ, MB, Mn, _, lam_free, lam_gain = core.terms(x, scenario.alpha, scenario.beta)
        lam0[i] = lam_free + lam_gain @ up[i]
        wd, dwd, ddwd, q_guess = desired_w(model, scenario.reference, float(ti), q_guess)
        _, M1, _, _, _, Jw, _ = model.fn.plant(q[i], dw[i], model.p)
        w = model.fn.zeta(q[i], model.p)[0]
        ZM1 = np.linalg.solve(Jw @ np.linalg.solve(M1, Jw.T), Jw)
        v[i] = ZM1 @ (ddwd - K1 @ (dw[i] - dwd) - K0 @ (w - wd))
        lam_h = lam_free + lam_gain @ u[i]
        ddw = MB @ u[i] + MJ @ lam_h - Mn  # the plant's w_dd
        # the paper's (34) as printed: -Z M1 (e_w_dd + K1 e_w_d + K0 e_w)
        rhs34[i] = -ZM1 @ ((ddw - ddwd) + K1 @ (dw[i] - dwd) + K0 @ (w - wd))
    el = np.asarray(run.signals["e_lambda"], float)
    return {"lambda_0": lam0, "v": v, "rhs34": rhs34, "e_lambda": el}


def force_relation(run: RunResult, scenario: Scenario, rel_tol: float = 1e-6
                   ) -> TheoremResult:
    """(1 + K_f) e_lambda = lambda_0 + v (*) sample by sample on a nonadaptive run.

    ``scenario`` supplies the claimed K_f (and the model).  Tolerance relative to
    max |lambda_0|.  Also reported: the paper's (34), (1 + K_f) e_lambda =
    -Z M1 (e_w_dd + K1 e_w_d + K0 e_w), with its largest violation.
    """
    _check_run(run)
    terms = _force_terms(run, scenario)
    k = terms["e_lambda"].shape[1]
    Kf = as_matrix(scenario.gains.Kf, k)
    lhs = terms["e_lambda"] @ (np.eye(k) + Kf).T
    derived = terms["lambda_0"] + terms["v"]
    scale = float(np.max(np.abs(terms["lambda_0"])))
    dev = float(np.max(np.abs(lhs - derived)))
    dev34 = float(np.max(np.abs(lhs - terms["rhs34"])))
    holds = run.status == "completed" and dev <= rel_tol * scale
    measured = {
        "max_deviation_derived": dev, "max_deviation_derived_rel": dev / scale,
        "max_abs_lambda_0": scale, "max_abs_v": float(np.max(np.abs(terms["v"]))),
        "max_abs_rhs34": float(np.max(np.abs(terms["rhs34"]))),
        "max_deviation_34": dev34,
    }
    detail = (f"(1 + K_f) e_lambda - (lambda_0 + v): max {dev:.3g} N ({dev / scale:.2e} of "
              f"max |lambda_0| = {scale:.4g} N); |v| <= {measured['max_abs_v']:.2e} N, the "
              f"right side of (34) <= {measured['max_abs_rhs34']:.2e} N, so (34) misses "
              f"(1 + K_f) e_lambda by up to {dev34:.4g} N")
    return TheoremResult("force relation", "(1 + K_f) e_lambda = lambda_0 + v", bool(holds),
                         measured, detail)


def force_error_sweep(scenario: Scenario, Kf_values=(10.0, 100.0, 1000.0),
                      horizon: float | None = None, window: float = 2.0 * math.pi,
                      claim_tol: float = 1e-2, scaling_rtol: float = 1e-3,
                      runs: dict | None = None) -> ForceSweep:
    """Steady force error of the nonadaptive case for several K_f.

    Each run covers ``horizon`` seconds (None: the scenario's own horizon).
    "Steady" = mean of e_lambda over the last ``window`` seconds (default one period
    of the paper's reference; at most the horizon).  For each K_f:

    * predicted = mean of (lambda_0 + v) / (1 + K_f) over the same window, from the
      run's own states (the derived relation (*));
    * paper_34 = mean of -Z M1 (e_w_dd + K1 e_w_d + K0 e_w) / (1 + K_f) (the paper's (34));
    * scaled = (1 + K_f) * steady e_lambda, which the 1/(1+K_f) scaling says is the
      same for every K_f (the position trajectory does not depend on K_f).

    The paper's claim holds when |steady e_lambda| <= claim_tol * lambda_d for every
    K_f; the derived relation when every ratio is 1 within scaling_rtol and the
    scaled values agree within scaling_rtol.  ``runs`` (optional) collects
    {K_f: RunResult}.
    """
    rows = []
    relations = []
    lamd = float(np.atleast_1d(scenario.gains.lambda_d)[0])
    horizon = float(scenario.horizon if horizon is None else horizon)
    for Kf in Kf_values:
        s = dataclasses.replace(scenario, gains=dataclasses.replace(
            scenario.gains, Kf=float(Kf) * np.eye(1)), horizon=horizon)
        run = simulate(s, "nonadaptive", progress=False)
        if runs is not None:
            runs[Kf] = run
        _check_run(run)
        terms = _force_terms(run, s)
        last = run.t >= run.t[-1] - window
        steady = float(np.mean(terms["e_lambda"][last, 0]))
        pred = float(np.mean((terms["lambda_0"] + terms["v"])[last, 0])) / (1.0 + Kf)
        p34 = float(np.mean(terms["rhs34"][last, 0])) / (1.0 + Kf)
        rows.append({
            "Kf": float(Kf), "steady_e_lambda": steady, "predicted": pred,
            "ratio": steady / pred if pred else float("nan"), "paper_34": p34,
            "scaled": (1.0 + Kf) * steady,
            "steady_lambda_0": float(np.mean(terms["lambda_0"][last, 0])),
            "peak_abs_e_lambda": float(np.max(np.abs(terms["e_lambda"]))),
            "final_abs_e_max": float(np.max(np.abs(run.signals["e"][-1]))),
            "status": run.status,
        })
        relations.append(force_relation(run, s))
    steady_abs = max(abs(r["steady_e_lambda"]) for r in rows)
    paper_holds = all(abs(r["steady_e_lambda"]) <= claim_tol * lamd for r in rows)
    scaled = np.array([r["scaled"] for r in rows])
    spread = float((scaled.max() - scaled.min()) / abs(scaled.mean()))
    ratio_dev = max(abs(r["ratio"] - 1.0) for r in rows)
    derived_holds = (ratio_dev <= scaling_rtol and spread <= scaling_rtol
                     and all(rel.holds for rel in relations))
    worst_pos = max(r["final_abs_e_max"] for r in rows)
    paper = TheoremResult(
        "force error vanishes", "(34): (I + K_f) e_lambda = -Z M1 (e_w_dd + K1 e_w_d + K0 e_w)",
        bool(paper_holds),
        {"max_abs_steady_e_lambda": steady_abs, "claim_tol_N": claim_tol * lamd,
         "horizon": horizon,
         "max_final_abs_position_error": worst_pos,
         "max_abs_paper_34_prediction": max(abs(r["paper_34"]) for r in rows)},
        f"over [0, {horizon:g}] s, with the position errors at {worst_pos:.2e} at the end "
        f"(t = {horizon:g} s), (34) predicts "
        f"e_lambda -> 0 (its right side is <= "
        f"{max(abs(r['paper_34']) for r in rows):.1e} N here); the steady e_lambda is "
        + ", ".join(f"{r['steady_e_lambda']:.4g} N (K_f = {r['Kf']:g})" for r in rows)
        + f"; tolerance {claim_tol * lamd:.3g} N",
        table=rows)
    derived = TheoremResult(
        "force error = lambda_0 / (1 + K_f)", "(*): (I + K_f) e_lambda = lambda_0 + v",
        bool(derived_holds),
        {"max_ratio_deviation": ratio_dev, "scaled_spread_rel": spread,
         "scaled_mean": float(scaled.mean()),
         "max_pointwise_deviation_rel": max(r.measured["max_deviation_derived_rel"]
                                            for r in relations)},
        f"steady e_lambda / predicted within {ratio_dev:.2e} of 1; (1 + K_f) e_lambda = "
        + ", ".join(f"{x:.5g}" for x in scaled) + f" N (relative spread {spread:.2e}); "
        "pointwise (*) within "
        f"{max(r.measured['max_deviation_derived_rel'] for r in relations):.1e} of max "
        "|lambda_0|",
        table=rows)
    return ForceSweep(rows, paper, derived)


# ---------------------------------------------------------------------- force loop


def loop_choice_invariance(scenario: Scenario, horizon: float | None = 5.0,
                           rel_tol: float = 1e-4,
                           runs: dict | None = None) -> TheoremResult:
    """The position errors e(t) of the "exact" and "sensor" force loops agree.

    u_f cancels from the plant's acceleration: M1 w_dd = B1 u_p - J^T u_f + J^T
    lambda_h - n1 with lambda_h = lambda_0 + u_f, so whatever u_f the loop produces
    the position dynamics are the same.  Holds when max |e_exact - e_sensor| <=
    rel_tol * max |e_exact| (integration error only: ~4e-6 on the paper's scenario
    at rtol = 1e-6).  ``horizon`` None: the
    scenario's.  ``runs`` (optional) collects {"exact": ..., "sensor": ...}.
    """
    s = scenario if horizon is None else dataclasses.replace(scenario, horizon=float(horizon))
    out = {loop: simulate(s, "nonadaptive", progress=False, force_loop=loop)
           for loop in ("exact", "sensor")}
    if runs is not None:
        runs.update(out)
    ex, se = out["exact"], out["sensor"]
    n = min(ex.t.size, se.t.size)
    if n < 3:
        raise ValueError("a run produced fewer than 3 samples")
    de = np.abs(ex.signals["e"][:n] - se.signals["e"][:n])
    peak = float(np.max(np.abs(ex.signals["e"][:n])))
    diff = float(np.max(de))
    el_diff = float(np.max(np.abs(ex.signals["e_lambda"][:n] - se.signals["e_lambda"][:n])))
    holds = (ex.status == se.status == "completed" and ex.t.size == se.t.size
             and diff <= rel_tol * peak)
    measured = {"max_abs_difference": diff, "peak_abs_e": peak,
                "relative_difference": diff / peak, "max_abs_e_lambda_difference": el_diff,
                "sensor_tau": float(s.sensor_tau), "horizon": float(s.horizon),
                "wall_exact_s": float(ex.extra.get("total_wall_s", float("nan"))),
                "wall_sensor_s": float(se.extra.get("total_wall_s", float("nan")))}
    detail = (f"over [0, {s.horizon:g}] s with sensor_tau = {s.sensor_tau:g} s: max |e_exact - "
              f"e_sensor| = {diff:.3g} ({diff / peak:.2e} of the peak error {peak:.3g}); the "
              f"force errors differ by up to {el_diff:.3g} N (the sensor's lag)")
    return TheoremResult("force-loop choice does not affect position",
                         "L^T J^T u_f = 0", bool(holds), measured, detail)


__all__ = [
    "ForceSweep", "TheoremResult", "adaptive_lyapunov_nonincreasing", "constraint_branches",
    "constraint_decay", "constraint_rate", "desired_w",
    "exponential_bound", "force_error_sweep", "force_relation", "loop_choice_invariance",
    "lyapunov_nonincreasing", "reference_zeta", "sup_lambda_max_ML", "tracking_errors",
]

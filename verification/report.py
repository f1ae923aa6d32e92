"""The paper's theorems checked along the scenario's trajectories, with a figure.

``posforce theorems`` runs :func:`run_theorems` and writes ``theorems.png``:
(a) V of (27) and V_a of (37) on a log scale with the bound (32), (b) phi from an
initial state off the constraint against the stabilization's analytic solution,
(c) the force error for K_f = 10, 100, 1000 with the derived level
lambda_0 / (1 + K_f) and the paper's (34) level 0, (d) the difference of the
position errors between the exact and the sensor force loop.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..simulation.diagram import model_for
from ..simulation.runner import simulate
from ..simulation.scenario import Scenario
from . import theorems

#: the off-constraint start: this offset [rad] added to the constrained coordinates
OFF_CONSTRAINT_OFFSET = 0.05
#: and the horizon of that run [s] (at most the scenario's)
OFF_CONSTRAINT_HORIZON = 2.0
#: the horizon of the exact-vs-sensor force-loop comparison [s] (at most the scenario's)
LOOP_HORIZON = 5.0


def off_constraint(scenario: Scenario, offset: float = OFF_CONSTRAINT_OFFSET,
                   horizon: float = OFF_CONSTRAINT_HORIZON) -> Scenario:
    """The scenario started ``offset`` rad off its constraint, velocities as given.

    The point on the constraint is the model's own solution
    (:meth:`NumericModel.solve_constrained`) from the scenario's initial q; the
    constrained coordinates are then moved by ``offset``, for any constraint the
    scenario accepts.  The run is at most ``horizon`` s long.

    Raises
    ------
    ModelError
        if the offset leaves phi = 0 unchanged (a flat direction of phi).
    """
    model = model_for(scenario)
    start = np.zeros(7) if scenario.q0 is None else np.asarray(scenario.q0, float)
    q0 = model.solve_constrained(start)
    q0[model.constrained_q] += offset
    phi = model.fn.tangent(q0, np.zeros(4), model.p)[0]
    if not np.all(np.abs(phi) > 1e-9):
        raise ModelError(f"off_constraint: an offset of {offset:g} rad leaves phi = 0")
    return dataclasses.replace(scenario, q0=q0, on_constraint=False,
                               horizon=min(float(horizon), float(scenario.horizon)))


def run_theorems(scenario: Scenario) -> dict:
    """All theorem checks; returns {"results": [TheoremResult], "runs": {...}, "sweep": ...}."""
    runs = {"nonadaptive": simulate(scenario, "nonadaptive", progress=False),
            "adaptive": simulate(scenario, "adaptive", progress=False)}
    off = off_constraint(scenario)
    runs["off_constraint"] = simulate(off, "nonadaptive", progress=False)
    sweep_runs: dict = {}
    sweep = theorems.force_error_sweep(scenario, runs=sweep_runs)
    loop_runs: dict = {}
    results = [
        theorems.lyapunov_nonincreasing(runs["nonadaptive"], scenario=scenario),
        theorems.exponential_bound(runs["nonadaptive"], scenario),
        theorems.adaptive_lyapunov_nonincreasing(runs["adaptive"], scenario=scenario),
        theorems.constraint_decay(runs["off_constraint"], off),
        sweep.paper_claim,
        sweep.derived,
        theorems.loop_choice_invariance(scenario, horizon=min(LOOP_HORIZON, scenario.horizon),
                                        runs=loop_runs),
    ]
    return {"results": results, "runs": runs, "sweep": sweep, "sweep_runs": sweep_runs,
            "loop_runs": loop_runs, "off": off}


def theorem_figure(report: dict, scenario: Scenario, path: Path) -> Path:
    """The four-panel figure of the checks (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    runs = report["runs"]
    bound = next(r for r in report["results"] if r.name.startswith("exponential"))
    rate = float(bound.measured.get("bound_rate", 0.2))
    ax = axes[0, 0]
    for case, color in (("nonadaptive", "tab:blue"), ("adaptive", "tab:red")):
        run = runs[case]
        ax.semilogy(run.t, run.signals["V"][:, 0], color=color,
                    label="V (27), nonadaptive" if case == "nonadaptive" else "V_a (37), adaptive")
    run = runs["nonadaptive"]
    V0 = run.signals["V"][0, 0]
    ax.semilogy(run.t, V0 * np.exp(-rate * run.t), "k--",
                label=f"bound (32): V(0) exp(-{rate:.3g} t)")
    ax.set_ylim(max(1e-12, ax.get_ylim()[0]), None)
    ax.set_title("(a) V, V_a never increase (to the integration floor); (32) is loose",
                 fontsize=10)
    ax.set_ylabel("V [J]")

    ax = axes[0, 1]
    off = runs["off_constraint"]
    t = off.t
    phi = off.signals["phi"][:, 0]
    sc = report["off"]
    a, b = sc.alpha, sc.beta
    decay = next(r for r in report["results"] if r.name == "constraint stabilization")
    dphi0 = decay.measured["dphi0"]
    ax.plot(t, phi, color="tab:blue", lw=3, alpha=0.6, label=r"simulated $\phi(t)$")
    ax.plot(t, theorems._phi_analytic(t, phi[0], dphi0, a, b), "k--",
            label=rf"$\ddot\phi + 2\alpha\dot\phi + \beta^2\phi = 0$, $\alpha=\beta={a:g}$")
    ax.set_title("(b) constraint violation decays as W(phi) prescribes")
    ax.set_ylabel(r"$\phi$ [m]")

    ax = axes[1, 0]
    colors = ("tab:green", "tab:orange", "tab:purple")
    for (Kf, r), row, color in zip(report["sweep_runs"].items(), report["sweep"].table, colors,
                                   strict=False):
        ax.semilogy(r.t, np.abs(r.signals["e_lambda"][:, 0]), color=color,
                    label=rf"$K_f$ = {Kf:g}: $|e_\lambda|$")
        ax.axhline(abs(row["predicted"]), color=color, ls=":",
                   label=rf"derived $\lambda_0/(1+K_f)$ = {row['predicted']:.3g} N")
    ax.set_ylim(1e-3, None)
    ax.set_title(r"(c) steady force error $\approx\lambda_0/(1+K_f)$; (34) says 0")
    ax.set_ylabel(r"$|e_\lambda|$ [N]")

    ax = axes[1, 1]
    lr = report["loop_runs"]
    if lr:
        ex, se = lr["exact"], lr["sensor"]
        n = min(len(ex.t), len(se.t))
        diff = np.abs(ex.signals["e"][:n] - se.signals["e"][:n])
        for i in range(3):
            ax.semilogy(ex.t[:n], np.maximum(diff[:, i], 1e-16), label=f"|e{i + 1} exact - sensor|")
    ax.set_title("(d) position errors do not depend on the force loop")
    ax.set_ylabel("difference [m, rad]")
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_xlabel("time t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""Paper-style figures (Figs. 2-5 of section 5.4) from the runs of both cases."""

from __future__ import annotations

from pathlib import Path

import numpy as np

CASE_STYLE = {
    "nonadaptive": {"color": "tab:blue", "ls": "-", "label": "nonadaptive"},
    "adaptive": {"color": "tab:red", "ls": "--", "label": "adaptive"},
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, axes, plt, path: Path, xlabel: str | None = "time t [s]",
            legend_loc: str = "best") -> Path:
    """Grid, legends, x label on the last axes; save and close."""
    axes = list(np.atleast_1d(axes))
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=9, loc=legend_loc)
    if xlabel:
        axes[-1].set_xlabel(xlabel)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _style(case: str) -> dict:
    return CASE_STYLE.get(case, {"color": "k", "ls": "-", "label": case})


def figure_path(runs: dict, out: Path, plt) -> Path:
    """Fig. 2: the guidance point's path against the desired one in the xy plane."""
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    first = next(iter(runs.values()))
    zd = first.signals["zeta_d"]
    ax.plot(zd[:, 0], zd[:, 1], color="0.4", lw=3, alpha=0.5, label=r"desired $\xi_{1d}$")
    for case, run in runs.items():
        z = run.signals["zeta"]
        st = _style(case)
        ax.plot(z[:, 0], z[:, 1], color=st["color"], ls=st["ls"], label=f"{st['label']} $\\xi_1$")
        ax.plot(z[0, 0], z[0, 1], "o", color=st["color"], ms=5)
    ax.set_xlabel(r"$\xi_{1,x}$ = x + e cos$\theta$  [m]")
    ax.set_ylabel(r"$\xi_{1,y}$ = y + e sin$\theta$  [m]")
    ax.set_title("Fig. 2: trajectory tracking of the mobile platform (guidance point)")
    ax.set_aspect("equal", adjustable="datalim")
    return _finish(fig, ax, plt, out / "fig2_platform_path.png", xlabel=None,
                   legend_loc="lower left")


def figure_platform_errors(runs: dict, out: Path, plt) -> Path:
    """Fig. 3: platform tracking errors e1, e2."""
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    for i, ax in enumerate(axes):
        for case, run in runs.items():
            st = _style(case)
            ax.plot(run.t, run.signals["e"][:, i], color=st["color"], ls=st["ls"],
                    label=st["label"])
        ax.set_ylabel(f"$e_{i + 1} = \\zeta_{i + 1} - \\zeta_{{{i + 1}d}}$  [m]")
    axes[0].set_title("Fig. 3: tracking errors of the platform")
    return _finish(fig, axes, plt, out / "fig3_platform_errors.png")


def figure_arm_and_force(runs: dict, out: Path, plt) -> Path:
    """Fig. 4: e3 (joint q1) and the force error e_lambda."""
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    for case, run in runs.items():
        st = _style(case)
        axes[0].plot(run.t, run.signals["e"][:, 2], color=st["color"], ls=st["ls"],
                     label=st["label"])
        axes[1].plot(run.t, run.signals["e_lambda"][:, 0], color=st["color"], ls=st["ls"],
                     label=st["label"])
        axes[2].plot(run.t, run.signals["e_lambda"][:, 0], color=st["color"], ls=st["ls"],
                     label=st["label"])
    axes[0].set_ylabel(r"$e_3 = q_1 - q_{1d}$  [rad]")
    axes[1].set_ylabel(r"$e_\lambda = \lambda_h - \lambda_d$  [N]")
    axes[2].set_ylabel(r"$e_\lambda$ [N] (zoom)")
    steady = [run.signals["e_lambda"][len(run.t) // 2:, 0] for run in runs.values()]
    if steady:
        lo = min(float(np.min(s)) for s in steady)
        hi = max(float(np.max(s)) for s in steady)
        pad = max(0.5, 0.5 * (hi - lo))
        axes[2].set_ylim(lo - pad, hi + pad)
    axes[0].set_title("Fig. 4: tracking error of the unconstrained joint and force error")
    return _finish(fig, axes, plt, out / "fig4_joint_and_force_errors.png")


def figure_estimate(runs: dict, out: Path, plt) -> Path | None:
    """Fig. 5: the parameter estimate(s) in time (adaptive case): first second and whole run."""
    adaptive = {c: r for c, r in runs.items() if r.signals.get("a_hat") is not None
                and r.signals["a_hat"].shape[1] > 0}
    if not adaptive:
        return None
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.0))
    for case, run in adaptive.items():
        names = run.unknowns or [f"a{i}" for i in range(run.signals["a_hat"].shape[1])]
        early = run.t <= min(1.0, run.t[-1])
        for i, name in enumerate(names):
            for ax, mask in zip(axes, (early, slice(None)), strict=True):
                ax.plot(run.t[mask], run.signals["a_hat"][mask, i], color=_style(case)["color"],
                        label=f"estimate $\\hat{{{name}}}$ ({case})")
                if i < len(run.a_true):
                    ax.axhline(run.a_true[i], color="k", ls=":",
                               label=f"true {name} = {run.a_true[i]:.4g}")
        truth = np.asarray(run.a_true, dtype=float)
        if truth.size:
            late = run.signals["a_hat"][len(run.t) // 10:]
            lo = min(float(late.min()), float(truth.min()))
            hi = max(float(late.max()), float(truth.max()))
            pad = 0.25 * max(hi - lo, abs(hi))
            axes[1].set_ylim(lo - pad, hi + pad)
    axes[0].set_title("Fig. 5: parameter estimation in time (top: first second)")
    for ax in axes:
        ax.set_ylabel("estimate (SI units; b in kg m$^2$)")
    return _finish(fig, axes, plt, out / "fig5_parameter_estimate.png")


def paper_figures(runs: dict, out: Path) -> list[Path]:
    """Write Figs. 2-5 as PNG into ``out``; returns the paths written."""
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    paths = [figure_path(runs, out, plt), figure_platform_errors(runs, out, plt),
             figure_arm_and_force(runs, out, plt)]
    est = figure_estimate(runs, out, plt)
    if est is not None:
        paths.append(est)
    return paths

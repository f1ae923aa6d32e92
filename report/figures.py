"""Paper-style figures (Figs. 2-5 of section 5.4) from the runs of both cases.

The files are ``fig2_platform_path<suffix>.png`` ... ``fig5_parameter_estimate<suffix>.png``;
``posforce simulate`` gives them the suffix of the run's recordings (``-1``, ``-2``...
when an earlier run's files are there), so a rerun never overwrites an earlier run's
figures while it gives the recordings new names.  Each figure is written to a
temporary file and renamed, so an interrupted run leaves no half-written PNG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: the figures' file names, without the run's suffix; Fig. 5 only with an adaptive run
FIGURE_STEMS = ("fig2_platform_path", "fig3_platform_errors",
                "fig4_joint_and_force_errors", "fig5_parameter_estimate")

#: the unit of each parameter an adaptive run may estimate (derivation.parameters)
PARAMETER_UNITS = {
    "m1": "kg", "m2": "kg", "mc": "kg", "Ic": "kg m$^2$", "l1": "m", "l2": "m", "l": "m",
    "r": "m", "d": "m", "e": "m", "g": "m/s$^2$", "a": "kg m", "b": "kg m$^2$",
}


def figure_paths(out: Path, suffix: str = "", adaptive: bool = True) -> list[Path]:
    """The files :func:`paper_figures` writes into ``out`` (Fig. 5 only if ``adaptive``)."""
    stems = FIGURE_STEMS if adaptive else FIGURE_STEMS[:3]
    return [Path(out) / f"{stem}{suffix}.png" for stem in stems]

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
    _save(fig, plt, path)
    return path


def _save(fig, plt, path: Path) -> None:
    """Save to a temporary file, then rename: never a half-written PNG under ``path``.

    A file that cannot be written (a full disk, a directory in the figure's place) is
    one line, :class:`~posforce.errors.PosforceError` (exit 1), and leaves no file; the
    name's claim (:mod:`posforce.recording.paths`) goes with the rename.
    """
    from ..errors import PosforceError
    from ..recording.paths import finish_output

    tmp = path.with_name(f".{path.name}.tmp")
    try:
        fig.savefig(tmp, dpi=120, format="png")
        finish_output(tmp, path)
    except OSError as exc:
        raise PosforceError(f"cannot write the figure {path} "
                            f"({exc.strerror or type(exc).__name__})") from None
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)


def _style(case: str) -> dict:
    return CASE_STYLE.get(case, {"color": "k", "ls": "-", "label": case})


def figure_path(runs: dict, out: Path, plt, suffix: str = "") -> Path:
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
    return _finish(fig, ax, plt, out / f"fig2_platform_path{suffix}.png", xlabel=None,
                   legend_loc="lower left")


def figure_platform_errors(runs: dict, out: Path, plt, suffix: str = "") -> Path:
    """Fig. 3: platform tracking errors e1, e2."""
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    for i, ax in enumerate(axes):
        for case, run in runs.items():
            st = _style(case)
            ax.plot(run.t, run.signals["e"][:, i], color=st["color"], ls=st["ls"],
                    label=st["label"])
        ax.set_ylabel(f"$e_{i + 1} = \\zeta_{i + 1} - \\zeta_{{{i + 1}d}}$  [m]")
    axes[0].set_title("Fig. 3: tracking errors of the platform")
    return _finish(fig, axes, plt, out / f"fig3_platform_errors{suffix}.png")


def figure_arm_and_force(runs: dict, out: Path, plt, suffix: str = "") -> Path:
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
    return _finish(fig, axes, plt, out / f"fig4_joint_and_force_errors{suffix}.png")


def dense_series(run, name: str) -> tuple[np.ndarray, np.ndarray]:
    """A signal at every sample of a run (output grid and dense step samples), sorted."""
    t, y = np.asarray(run.t, float), np.asarray(run.signals[name], float)
    dense = getattr(run, "dense", None) or {}
    if name in dense and len(getattr(run, "dense_t", ())):
        t = np.concatenate((t, np.asarray(run.dense_t, float)))
        y = np.concatenate((y, np.asarray(dense[name], float)))
        order = np.argsort(t, kind="stable")
        t, y = t[order], y[order]
    return t, y


def figure_estimate(runs: dict, out: Path, plt, suffix: str = "") -> Path | None:
    """Fig. 5: the parameter estimates in time (adaptive case).

    One row per estimated parameter, in its own unit (b in kg m^2, a in kg m, m1 in
    kg...): the first second on the left, the whole run on the right; each estimate
    has its own colour and its true value is a dotted line of the same colour.
    """
    adaptive = {c: r for c, r in runs.items() if r.signals.get("a_hat") is not None
                and r.signals["a_hat"].shape[1] > 0}
    if not adaptive:
        return None
    rows = max(r.signals["a_hat"].shape[1] for r in adaptive.values())
    fig, axes = plt.subplots(rows, 2, figsize=(10.0, 2.2 + 2.6 * rows), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key().get("color") or ["tab:red"]
    for case, run in adaptive.items():
        a_hat = run.signals["a_hat"]
        names = list(run.unknowns) or [f"a{i}" for i in range(a_hat.shape[1])]
        # the transient panel from every sample the run has: the output grid and the
        # solver's accepted steps with their dense midpoints (the 10 ms grid alone
        # misses most of the start-up swing)
        t_fine, a_fine = dense_series(run, "a_hat")
        early = t_fine <= min(1.0, run.t[-1])
        for i in range(a_hat.shape[1]):
            name = names[i] if i < len(names) else f"a{i}"
            colour = colours[(i + 3) % len(colours)]
            unit = PARAMETER_UNITS.get(name, "SI")
            true = float(run.a_true[i]) if i < len(run.a_true) else None
            for ax, (ts, ys) in zip(axes[i], ((t_fine[early], a_fine[early, i]),
                                              (run.t, a_hat[:, i])), strict=True):
                ax.plot(ts, ys, color=colour, ls="-",
                        label=f"estimate $\\hat{{{name}}}$" + (f" ({case})" if len(adaptive) > 1
                                                              else ""))
                if true is not None:
                    ax.axhline(true, color=colour, ls=":", lw=1.5,
                               label=f"true {name} = {true:.4g} {unit.replace('$', '')}")
            axes[i, 0].set_ylabel(f"$\\hat{{{name}}}$  [{unit}]")
            if true is not None:
                late = a_hat[len(run.t) // 10:, i]
                lo, hi = min(float(late.min()), true), max(float(late.max()), true)
                pad = 0.25 * max(hi - lo, abs(hi), 1e-12)
                axes[i, 1].set_ylim(lo - pad, hi + pad)
    axes[0, 0].set_title("Fig. 5: parameter estimation, first second")
    axes[0, 1].set_title("whole run")
    for ax in axes[-1]:
        ax.set_xlabel("time t [s]")
    return _finish(fig, list(axes.ravel()), plt, out / f"fig5_parameter_estimate{suffix}.png",
                   xlabel=None)


def paper_figures(runs: dict, out: Path, suffix: str = "") -> list[Path]:
    """Write Figs. 2-5 as PNG into ``out``, names ending in ``suffix``; returns the paths."""
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    paths = [figure_path(runs, out, plt, suffix), figure_platform_errors(runs, out, plt, suffix),
             figure_arm_and_force(runs, out, plt, suffix)]
    est = figure_estimate(runs, out, plt, suffix)
    if est is not None:
        paths.append(est)
    return paths

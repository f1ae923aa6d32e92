"""The figures of a sweep, drawn from its results table (PNG in the sweep's directory).

* one numeric grid axis: each metric against the axis, one line per case (and per
  value of any other grid axis); with random draws the line is the mean over the
  draws and the band their range (``<metric>.png``);
* two or more numeric grid axes: a heatmap of each metric over the first two (the
  mean over draws), one panel per case and value of the other axes
  (``heatmap_<metric>.png``);
* random axes only: each metric against each drawn value, and against the plant's
  relative mismatch when ``[plant]`` values are drawn (``scatter_<metric>.png``);
* a grid axis of seeds (a key ending in ``.seed``, e.g. ``sensor.seed``) is a set of
  draws, not a dimension: each metric against the first other numeric axis, one line
  per value of the rest, the mean over the seeds with their range as the band and
  +- one standard deviation as error bars (``<metric>.png``), and the standard
  deviation over the seeds alone (``spread_<metric>.png``);
* one numeric axis (or seeds) and points that did not complete: each point's status
  against the axis, one row per line of the other figures (``status.png``): where a
  loop stops being stable.

Points that failed or diverged are left out of the lines and shown as empty cells;
the title counts them.  ``steady_mean_e_lambda`` is drawn with the prediction
``predicted_e_lambda`` (dashed) when the sweep computed it.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from .measures import metric_columns
from .sweepfile import Sweep

#: axis labels of the usual keys
LABELS = {
    "control.sample_period": "sample period T_s [s]",
    "actuators.torque_limit": "torque limit [N m]",
    "sensor.noise_std": "force-sensor noise sigma [N]", "constraint.unilateral": "unilateral",
    "gains.Kf": "K_f", "gains.Gamma": "Gamma", "adaptation.a_hat0_ratio": "a_hat(0) / a",
    "adaptation.projection": "projection", "plant_mismatch": "plant mismatch |p/p_c - 1|",
}
METRIC_LABELS = {
    "steady_mean_e_lambda": "steady mean e_lambda [N]",
    "predicted_e_lambda": "prediction lambda_0 / (1 + K_f) [N]",
    "peak_abs_e_lambda": "peak |e_lambda| [N]", "peak_abs_torque": "peak |torque| [N m]",
    "peak_abs_u_f": "peak |u_f| [N]",
    "steady_std_e_lambda": "std of e_lambda over the steady window [N]",
    "saturation_time": "longest saturated time of an actuator [s]",
    "peak_abs_torque_cmd": "peak |commanded torque| [N m]", "lift_offs": "lift-offs",
    "time_in_air": "time in the air [s]", "highest_lift": "highest lift [m]",
    "negative_contact_time": "time with a negative contact force [s]",
    "rhs_evaluations": "RHS evaluations", "wall_s": "wall time [s]",
}


def _label(key: str) -> str:
    return LABELS.get(key, key)


def _metric_label(column: str) -> str:
    if column in METRIC_LABELS:
        return METRIC_LABELS[column]
    if column.startswith("settle_") and column.endswith("_hat"):
        return f"{column[len('settle_'):]} within 1 % of the plant's from [s]"
    if column.startswith(("final_abs_e", "peak_abs_e")):
        kind, i = column.rsplit("_e", 1)
        return f"{'final' if kind.startswith('final') else 'peak'} |e{i}|"
    return column


def _unknowns(columns) -> list[str]:
    return [c[len("final_"):-len("_hat")] for c in columns
            if c.startswith("final_") and c.endswith("_hat")]


def _log_scale(values) -> bool:
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    return v.size > 1 and bool(np.all(v > 0)) and v.max() / v.min() >= 100


def _facets(df, keys: list[str]) -> list[tuple[dict, object]]:
    if not keys:
        return [({}, df)]
    out = []
    for values, group in df.groupby(keys, sort=True):
        values = values if isinstance(values, tuple) else (values,)
        out.append((dict(zip(keys, values, strict=True)), group))
    return out


def _facet_title(facet: dict) -> str:
    return ", ".join(f"{_label(k)} = {v}" for k, v in facet.items())


def _plottable(df, column: str):
    ok = df[df["status"] == "completed"]
    return ok[np.isfinite(ok[column].astype(float))]


def _status_note(df) -> str:
    bad = {s: int((df["status"] == s).sum()) for s in ("failed", "diverged")}
    parts = [f"{n} {s}" for s, n in bad.items() if n]
    return f" ({', '.join(parts)} not drawn)" if parts else ""


def _line_figure(df, sweep: Sweep, axis: str, column: str, facet_keys, path: Path,
                 seeds: int = 0, spread: bool = False):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    data = _plottable(df, column)
    colours = itertools.cycle(plt.rcParams["axes.prop_cycle"].by_key()["color"])
    ys = []
    for facet, group in _facets(data, facet_keys):
        colour = next(colours)
        stats = (group.groupby(axis)[column].agg(["mean", "min", "max", "count", "std"])
                 .sort_index())
        x = stats.index.to_numpy(float)
        name = _facet_title(facet) or column
        if spread:
            ax.plot(x, stats["std"], "o-", color=colour, label=name)
            ys.extend(stats["std"].to_numpy(float))
            continue
        ax.plot(x, stats["mean"], "o-", color=colour, label=name)
        ys.extend(group[column].astype(float))
        if sweep.draws > 1 or seeds > 1:
            ax.fill_between(x, stats["min"], stats["max"], color=colour, alpha=0.2)
        if seeds > 1:
            ax.errorbar(x, stats["mean"], yerr=stats["std"], fmt="none", ecolor=colour,
                        capsize=3)
        if column == "steady_mean_e_lambda" and "predicted_e_lambda" in group:
            pred = group.groupby(axis)["predicted_e_lambda"].mean().sort_index()
            ax.plot(pred.index.to_numpy(float), pred, "--", color="k", lw=1.2,
                    label=f"prediction lambda_0/(1+K_f){', ' + name if facet else ''}")
    if _log_scale(data[axis]):
        ax.set_xscale("log")
    if _log_scale(ys):
        ax.set_yscale("log")
    ax.set_xlabel(_label(axis))
    ax.set_ylabel(f"std over {seeds} seeds of {_metric_label(column)}" if spread
                  else _metric_label(column))
    draws = f", mean and range of {sweep.draws} draws" if sweep.draws > 1 else ""
    if seeds > 1:
        draws = (f", std over {seeds} seeds" if spread
                 else f", mean, +-1 std, range of {seeds} seeds")
    title = f"sweep {sweep.name}: {_metric_label(column)}{draws}{_status_note(df)}"
    if seeds > 1:  # two lines: the seeds' statistics below the metric
        title = (f"sweep {sweep.name}: {_metric_label(column)}\n{draws[2:]}"
                 f"{_status_note(df)}")
    ax.set_title(title, fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _heatmap_figure(df, sweep: Sweep, axes2: list[str], column: str, facet_keys, path: Path):
    import matplotlib.pyplot as plt

    xk, yk = axes2
    xs = np.sort(df[xk].astype(float).unique())
    ys = np.sort(df[yk].astype(float).unique())
    facets = _facets(df, facet_keys)
    ncol = min(len(facets), 3)
    nrow = math.ceil(len(facets) / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.8 * nrow), squeeze=False)
    ok = df[df["status"] == "completed"]
    values = ok[column].astype(float)
    finite = values[np.isfinite(values)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    from matplotlib.colors import LogNorm, Normalize

    norm = LogNorm(lo, hi) if _log_scale(finite) else Normalize(lo, hi)
    image = None
    for ax, (facet, group) in zip(axs.flat, facets, strict=False):
        grid = np.full((ys.size, xs.size), np.nan)
        good = group[group["status"] == "completed"]
        means = good.groupby([yk, xk])[column].mean()
        for (yv, xv), v in means.items():
            grid[np.searchsorted(ys, float(yv)), np.searchsorted(xs, float(xv))] = v
        image = ax.imshow(grid, origin="lower", aspect="auto", norm=norm, cmap="viridis")
        for (i, j), v in np.ndenumerate(grid):
            ax.text(j, i, "x" if not np.isfinite(v) else f"{v:.3g}", ha="center",
                    va="center", fontsize=7, color="w" if np.isfinite(v) else "r")
        ax.set_xticks(range(xs.size), [f"{v:g}" for v in xs], fontsize=7)
        ax.set_yticks(range(ys.size), [f"{v:g}" for v in ys], fontsize=7)
        ax.set_xlabel(_label(xk))
        ax.set_ylabel(_label(yk))
        ax.set_title(_facet_title(facet), fontsize=8)
    for ax in list(axs.flat)[len(facets):]:
        ax.axis("off")
    if image is not None:
        fig.colorbar(image, ax=axs.ravel().tolist(), label=_metric_label(column))
    fig.suptitle(f"sweep {sweep.name}: {_metric_label(column)}{_status_note(df)} "
                 "(x: failed or diverged)", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: the markers of the status figure
STATUS_STYLE = {"completed": ("o", "tab:green"), "diverged": ("x", "tab:red"),
                "failed": ("s", "tab:orange")}


def _status_figure(df, sweep: Sweep, axis: str, facet_keys, path: Path):
    """Each point's status against ``axis``, one row per facet (the lines' labels)."""
    import matplotlib.pyplot as plt

    facets = _facets(df, facet_keys)
    fig, ax = plt.subplots(figsize=(6.4, 1.2 + 0.45 * len(facets)))
    seen = set()
    for row, (_facet, group) in enumerate(facets):
        for status, (marker, colour) in STATUS_STYLE.items():
            x = group.loc[group["status"] == status, axis].astype(float).to_numpy()
            if x.size:
                ax.plot(x, np.full(x.size, row), marker, color=colour, ms=8, ls="none",
                        label=status if status not in seen else None)
                seen.add(status)
    ax.set_yticks(range(len(facets)), [_facet_title(f) or "all" for f, _ in facets],
                  fontsize=7)
    ax.set_ylim(-0.7, len(facets) - 0.3)
    if _log_scale(df[axis].astype(float)):
        ax.set_xscale("log")
    ax.set_xlabel(_label(axis))
    ax.grid(True, which="both", axis="x", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    counts = ", ".join(f"{int((df['status'] == s).sum())} {s}" for s in STATUS_STYLE)
    ax.set_title(f"sweep {sweep.name}: status of each point ({counts})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _scatter_figure(df, sweep: Sweep, xkeys: list[str], column: str, path: Path):
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, len(xkeys), figsize=(3.6 * len(xkeys), 3.4), squeeze=False)
    data = _plottable(df, column)
    for ax, key in zip(axs.flat, xkeys, strict=True):
        for case, group in data.groupby("case"):
            ax.plot(group[key].astype(float), group[column].astype(float), ".", label=case)
        ax.set_xlabel(_label(key))
        ax.grid(True, alpha=0.3)
    axs[0, 0].set_ylabel(_metric_label(column))
    axs[0, 0].legend(fontsize=7)
    fig.suptitle(f"sweep {sweep.name}: {_metric_label(column)}, {sweep.draws} draws"
                 f"{_status_note(df)}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sweep_figures(df, sweep: Sweep, out: str | Path) -> list[Path]:
    """Draw the sweep's figures into ``out`` (see the module docstring); their paths."""
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    unknowns = _unknowns(df.columns)
    columns = [c for m in sweep.metrics for c in metric_columns(m, unknowns)
               if c != "predicted_e_lambda" and c in df.columns]
    seeds = [a.key for a in sweep.grid_axes if a.key.endswith(".seed")]
    n_seeds = math.prod(len(a.values) for a in sweep.grid_axes if a.key in seeds)
    numeric = [a.key for a in sweep.grid_axes
               if df[a.key].dtype.kind == "f" and a.key not in seeds]
    other = [a.key for a in sweep.grid_axes if a.key not in numeric and a.key not in seeds]
    cases = ["case"] if df["case"].nunique() > 1 else []
    paths = []
    line_axis = numeric[0] if numeric and (seeds or len(numeric) == 1) else None
    for column in columns:
        if seeds and numeric:
            facets = numeric[1:] + other + cases
            path = out / f"{column}.png"
            _line_figure(df, sweep, numeric[0], column, facets, path, seeds=n_seeds)
            paths.append(path)
            path = out / f"spread_{column}.png"
            _line_figure(df, sweep, numeric[0], column, facets, path, seeds=n_seeds,
                         spread=True)
        elif len(numeric) >= 2:
            path = out / f"heatmap_{column}.png"
            _heatmap_figure(df, sweep, numeric[:2], column, numeric[2:] + other + cases, path)
        elif len(numeric) == 1:
            path = out / f"{column}.png"
            _line_figure(df, sweep, numeric[0], column, other + cases, path)
        elif sweep.random_axes:
            xkeys = [a.key for a in sweep.random_axes]
            if any(k.startswith("plant.") for k in xkeys) and "plant_mismatch" in df:
                xkeys.append("plant_mismatch")
            path = out / f"scatter_{column}.png"
            _scatter_figure(df, sweep, xkeys, column, path)
        else:
            continue
        paths.append(path)
    if line_axis is not None and (df["status"] != "completed").any():
        path = out / "status.png"
        _status_figure(df, sweep, line_axis, numeric[1:] + other + cases, path)
        paths.append(path)
    return paths


__all__ = ["sweep_figures"]

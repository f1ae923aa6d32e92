"""The Rerun blueprint: the 3D view (with parameter and scenario tabs) beside the time series."""

from __future__ import annotations

import numpy as np
import rerun.blueprint as rrb

from .schema import TIMELINE


def build_blueprint(unknowns=(), desired_path=None, height: float = 1.0) -> rrb.Blueprint:
    """3D view (with parameter/scenario tabs) beside a column of time series.

    The 3D camera frames the desired path (and the start at the origin) from the
    south-west, high enough for a robot ``height`` metres tall (wheels included).
    """
    eye = None
    if desired_path is not None and np.size(desired_path):
        xy = np.vstack([np.asarray(desired_path, dtype=float)[:, :2], [[0.0, 0.0]]])
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        centre = (lo + hi) / 2
        span = float(max(np.max(hi - lo), height, 1.0))
        target = [float(centre[0]), float(centre[1]), 0.3 * height]
        position = [target[0] - 0.6 * span, target[1] - 1.4 * span, 0.5 * span + 0.5 * height]
        eye = rrb.EyeControls3D(position=position, look_target=target, eye_up=[0, 0, 1])
    guidance_trail = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
    )
    view3d = rrb.Spatial3DView(
        origin="/world",
        name="robot",
        eye_controls=eye,
        overrides={"/world/guidance_path": guidance_trail},
    )
    left = rrb.Tabs(
        view3d,
        rrb.TextDocumentView(origin="/meta/parameters", name="parameters"),
        rrb.TextDocumentView(origin="/meta/scenario", name="scenario"),
        active_tab=0,
    )
    legend = rrb.PlotLegend(rrb.Corner2D.RightTop)
    series = [
        rrb.TimeSeriesView(origin=origin, name=name, plot_legend=legend)
        for origin, name in (
            ("/errors", "errors e = zeta - zeta_d"),
            ("/force", "force lambda_h, lambda_d, e_lambda [N]"),
            ("/constraint", "constraint phi [m]"),
            ("/adaptation", "estimates a_hat"),
            ("/control", "torques u [N m], u_f [N]"),
            ("/lyapunov", "Lyapunov function V"),
        )
    ]
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Vertical(*series), column_shares=[1.15, 1.0]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )

"""The 3D scene of a recording: platform, wheels, links, tip, contact force, paths (z up)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pyarrow as pa
import rerun as rr

from .schema import _COLOURS, TIMELINE

#: Rerun's Arrow type of a batch of line strips (list of fixed-size lists of 3 floats)
_STRIPS_TYPE = rr.components.LineStrip3DBatch([np.zeros((2, 3))]).pa_array.type


def strips_array(*groups: np.ndarray) -> pa.ListArray:
    """Line strips as one Arrow array: per sample, the strips of every group in order.

    Each group is an array (m, k, 3): one strip of k points per sample.  The result
    holds, for sample 0, the strip of each group, then those of sample 1, ... -- what
    ``[s for i in range(m) for s in (g[i] for g in groups)]`` gives, converted at once
    instead of strip by strip (Rerun converts a list of strips one at a time: 12 000
    conversions a run, most of the recording's cost).
    """
    m = groups[0].shape[0]
    lengths = np.array([g.shape[1] for g in groups], dtype=np.int32)
    flat = np.concatenate(groups, axis=1).astype(np.float32).reshape(-1)
    offsets = np.zeros(m * lengths.size + 1, dtype=np.int32)
    np.cumsum(np.tile(lengths, m), out=offsets[1:])
    points = pa.FixedSizeListArray.from_arrays(pa.array(flat), type=_STRIPS_TYPE.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets), points, type=_STRIPS_TYPE)


def _heading_frame(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit heading and lateral (left) vectors, each (n, 3)."""
    c, s = np.cos(theta), np.sin(theta)
    z = np.zeros_like(theta)
    return np.stack([c, s, z], axis=1), np.stack([-s, c, z], axis=1)


class World:
    """Draws the robot under ``/world``, decimated to ``rate_3d`` samples per second.

    Parameters
    ----------
    r, l, d : wheel radius, half axle length, arm base offset [m].
    force_scale : arrow length per newton of lambda_h [m/N].
    rate_3d : 3D samples per second of simulated time (None: every sample).
    """

    def __init__(self, r: float, l: float, d: float, force_scale: float,
                 rate_3d: float | None = 30.0) -> None:
        self.r, self.l, self.d = r, l, d
        self.force_scale = force_scale
        self.rate_3d = rate_3d
        self._next_3d = -math.inf
        self._last_guidance: np.ndarray | None = None

    def log_static(self, rec: rr.RecordingStream, desired_path=None) -> None:
        """The 3D entities' static styles and the desired path."""
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        radius = 0.02
        styles = {
            "/world/platform": ([_COLOURS["platform"]] * 3, [radius, radius, radius]),
            "/world/wheels": ([_COLOURS["wheels"]] * 5, [radius, radius, radius, radius, radius]),
            "/world/link1": ([_COLOURS["link1"]], [0.035]),
            "/world/link2": ([_COLOURS["link2"]], [0.03]),
            "/world/guidance_path": ([_COLOURS["guidance_path"]], [0.015]),
        }
        for path, (colours, radii) in styles.items():
            rec.log(path, rr.LineStrips3D.from_fields(colors=colours, radii=radii), static=True)
        rec.log(
            "/world/tip",
            rr.Points3D.from_fields(colors=[_COLOURS["tip"]], radii=[0.05]),
            static=True,
        )
        rec.log(
            "/world/force",
            rr.Arrows3D.from_fields(colors=[_COLOURS["force"]], radii=[0.025]),
            static=True,
        )
        path = desired_path
        if path is not None and np.size(path):
            xy = np.asarray(path, dtype=float)[:, :2]
            pts = np.column_stack([xy, np.zeros(len(xy))])
            rec.log(
                "/world/desired_path",
                rr.LineStrips3D([pts], colors=[_COLOURS["desired_path"]], radii=[0.012]),
                static=True,
            )

    # -- segments -------------------------------------------------------------

    def decimate(self, t: np.ndarray) -> np.ndarray:
        if not self.rate_3d:
            return np.arange(t.size)
        step = 1.0 / self.rate_3d
        keep = []
        for i, ti in enumerate(t):
            if ti >= self._next_3d - 1e-9 * step:
                keep.append(i)
                self._next_3d = ti + step
        if keep[-1:] != [t.size - 1]:
            keep.append(t.size - 1)
        return np.asarray(keep, dtype=int)


    def log(self, rec: rr.RecordingStream, t: np.ndarray, sig: Mapping[str, np.ndarray]) -> None:
        k = self.decimate(t)
        m = k.size
        idx = [rr.TimeColumn(TIMELINE, duration=t[k])]
        q = sig["q"][k]
        heading, lateral = _heading_frame(q[:, 2])
        up = np.array([0.0, 0.0, 1.0])
        centre = sig["p_centre"][k]
        # platform: outline, heading shaft, arrow head
        a, b = max(self.d + 0.3, self.l), 0.8 * self.l
        corners = [(a, b), (-a, b), (-a, -b), (a, -b), (a, b)]
        outline = np.stack([centre + u * heading + v * lateral for u, v in corners], axis=1)
        nose = centre + (a + 0.35) * heading
        shaft = np.stack([centre, nose], axis=1)
        head = np.stack(
            [nose - 0.15 * heading + 0.1 * lateral, nose, nose - 0.15 * heading - 0.1 * lateral],
            axis=1,
        )
        rec.send_columns(
            "/world/platform",
            indexes=idx,
            columns=rr.LineStrips3D.columns(
                strips=strips_array(outline, shaft, head)).partition([3] * m),
        )
        # wheels: circles in the heading/up plane, axle, spokes turning with phi_l / phi_r
        ang = np.linspace(0.0, 2 * np.pi, 33)
        ring = np.cos(ang)[None, :, None] * heading[:, None, :] + np.sin(ang)[None, :, None] * up
        wl, wr = sig["p_wheel_left"][k], sig["p_wheel_right"][k]
        circ_l = wl[:, None, :] + self.r * ring
        circ_r = wr[:, None, :] + self.r * ring
        axle = np.stack([wl, wr], axis=1)

        def spoke(c, phi):
            tip = c + self.r * (np.sin(phi)[:, None] * heading + np.cos(phi)[:, None] * up)
            return np.stack([c, tip], axis=1)

        sp_l, sp_r = spoke(wl, q[:, 3]), spoke(wr, q[:, 4])
        rec.send_columns(
            "/world/wheels",
            indexes=idx,
            columns=rr.LineStrips3D.columns(
                strips=strips_array(circ_l, circ_r, axle, sp_l, sp_r)).partition([5] * m),
        )
        base, hinge, tip = sig["p_base"][k], sig["p_hinge"][k], sig["p_tip"][k]
        for path, p0, p1 in (("/world/link1", base, hinge), ("/world/link2", hinge, tip)):
            seg = np.stack([p0, p1], axis=1)
            rec.send_columns(
                path,
                indexes=idx,
                columns=rr.LineStrips3D.columns(strips=strips_array(seg)).partition([1] * m),
            )
        rec.send_columns(
            "/world/tip", indexes=idx, columns=rr.Points3D.columns(positions=tip).partition([1] * m)
        )
        if "lambda_h" in sig:
            lam = sig["lambda_h"][k, 0]
            vec = np.column_stack([np.zeros(m), np.zeros(m), lam * self.force_scale])
            rec.send_columns(
                "/world/force",
                indexes=idx,
                columns=rr.Arrows3D.columns(origins=tip, vectors=vec).partition([1] * m),
            )
        if "zeta" in sig:
            g = np.column_stack([sig["zeta"][k, :2], np.zeros(m)])
            prev = np.vstack(
                [g[:1] if self._last_guidance is None else self._last_guidance, g[:-1]]
            )
            seg = np.stack([prev, g], axis=1)
            rec.send_columns(
                "/world/guidance_path",
                indexes=idx,
                columns=rr.LineStrips3D.columns(strips=strips_array(seg)).partition([1] * m),
            )
            self._last_guidance = g[-1:]


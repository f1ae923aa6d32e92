"""A PNG of a recording from Rerun's own viewer, headless (posforce.recording.snapshot)."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr

from posforce.recording.snapshot import (
    INSTALL_HINT,
    RendererUnavailable,
    SnapshotError,
    renderer_problem,
    snapshot,
)
from posforce.recording.writer import open_recording
from tests.doubles import synthetic_run


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    rr.set_strict_mode(True)
    segs, static = synthetic_run(400, 2, t_end=8.0, adaptive=True)
    path = tmp_path_factory.mktemp("snap") / "adaptive.rrd"
    rec = open_recording(path, "adaptive", static, notify=lambda m: None)
    for t, sig in segs:
        rec.log_segment(t, sig)
    rec.finish({})
    return rec.path


def _near(img: np.ndarray, rgb, tol=40) -> int:
    return int(np.sum(np.all(np.abs(img[..., :3] - np.asarray(rgb)) < tol, axis=-1)))


def test_snapshot_png(rrd, tmp_path):
    problem = renderer_problem()
    if problem is not None:
        pytest.skip(problem)
    out = tmp_path / "snap.png"
    try:
        snapshot(rrd, 5.0, out, width=1000, height=600)
    except RendererUnavailable as exc:
        pytest.skip(str(exc))
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 50_000
    import matplotlib.image as mpimg

    img = (mpimg.imread(out)[..., :3] * 255).astype(int)
    assert img.shape[:2] == (600, 1000)
    assert img.reshape(-1, 3).std(axis=0).max() > 10  # not a single colour
    left = img[:, : img.shape[1] // 2]  # the 3D view
    assert _near(left, [240, 140, 40]) > 100  # link 1 (orange)
    assert _near(left, [255, 220, 60]) > 100  # guidance path so far (yellow)
    assert _near(left, [90, 140, 255]) > 100  # desired path (blue)
    assert _near(img[:, img.shape[1] // 2 :], [66, 135, 245]) > 10  # e1 in the plots


def test_no_renderer_is_a_clear_error(rrd, tmp_path, monkeypatch):
    monkeypatch.setenv("VK_ICD_FILENAMES", "/nonexistent/icd.json")
    monkeypatch.delenv("VK_DRIVER_FILES", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(RendererUnavailable) as err:
        snapshot(rrd, 1.0, tmp_path / "x.png")
    assert "\n" not in str(err.value)
    assert "install Debian's mesa-vulkan-drivers" in str(err.value)
    assert INSTALL_HINT in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(SnapshotError, match="no such file"):
        snapshot(tmp_path / "missing.rrd", 1.0, tmp_path / "x.png")

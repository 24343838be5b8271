"""The covered area: every processed frame's footprint, joined."""

import numpy as np
import pytest

import fieldcount.export.coverage as cov
from fieldcount.frames.processor import FramePose, TrackedVideo
from fieldcount.geo.camera import Camera
from fieldcount.geo.frames import LocalFrame


def test_footprints_joined_in_batches_cover_the_same_area(monkeypatch, tmp_path):
    """The covered area is the union of every frame's footprint, joined a batch at a time."""
    cam = Camera(640, 360, 500.0, 500.0, 320.0, 180.0)
    R = np.diag([1.0, -1.0, -1.0])
    tv = TrackedVideo(frame_of_reference=LocalFrame(45.0, 7.0, 100.0), camera=cam)
    for k in range(300):  # a lawnmower of 3 passes
        x, y = (k % 100) * 1.5, (k // 100) * 15.0
        tv.frame_poses.append(FramePose(k, float(k), np.array([x, y, 30.0]), R, 0.0))
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    whole, _ = cov.write_coverage(tv, tmp_path / "a", 50)
    monkeypatch.setattr(cov, "UNION_BATCH", 7)
    parts, _ = cov.write_coverage(tv, tmp_path / "b", 50)
    assert parts == pytest.approx(whole, rel=1e-9) and whole > 0

"""The covered area: every processed frame's footprint, joined."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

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


@settings(max_examples=80, deadline=None)
@given(
    pts=hnp.arrays(float, st.tuples(st.integers(0, 60), st.just(3)), elements=st.floats(-50, 50)),
    tol=st.floats(0.01, 5.0),
)
def test_a_simplified_path_keeps_its_ends_and_every_point_near(pts, tol):
    """Douglas-Peucker in 3D: the ends kept; every dropped point within the tolerance of the
    kept segment around it."""
    keep = cov.simplified_path(pts, tol)
    assert keep.shape == (len(pts),)
    if len(pts) == 0:
        return
    assert keep[0] and keep[-1]
    kept = np.flatnonzero(keep)
    for a, b in zip(kept[:-1], kept[1:], strict=True):
        seg = pts[b] - pts[a]
        for p in pts[a + 1 : b]:
            t = np.clip((p - pts[a]) @ seg / (seg @ seg), 0, 1) if seg @ seg > 0 else 0.0
            assert np.linalg.norm(p - pts[a] - t * seg) <= tol + 1e-9


def test_the_flight_path_is_the_frames_path_within_its_tolerance(tmp_path):
    """A straight pass flown frame by frame is two positions; a turn keeps its corner; the
    heights follow the positions kept and the frames are all counted."""
    import json

    cam = Camera(640, 360, 500.0, 500.0, 320.0, 180.0)
    R = np.diag([1.0, -1.0, -1.0])
    fr = LocalFrame(45.0, 7.0, 100.0)
    tv = TrackedVideo(frame_of_reference=fr, camera=cam)
    for k in range(200):  # east 100 frames, then north 100, at 30 m
        x, y = (min(k, 99) * 0.5, max(k - 99, 0) * 0.5)
        tv.frame_poses.append(FramePose(k, float(k), np.array([x, y, 30.0]), R, 0.0))
    cov.write_coverage(tv, tmp_path, 50)
    line = json.loads((tmp_path / "flight_path.geojson").read_text())["features"][0]
    coords = np.array(line["geometry"]["coordinates"])
    assert len(coords) == 3 and line["properties"]["frames"] == 200
    lat, lon, alt = fr.to_geodetic(np.array([[0, 0, 30.0], [49.5, 0, 30.0], [49.5, 50.0, 30.0]]))
    assert np.allclose(coords, np.column_stack([lon, lat]), atol=1e-9)
    assert np.allclose(line["properties"]["alt_amsl_m"], alt, atol=0.01)

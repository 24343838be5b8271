"""Detection and tracking over a whole simulated video, with its outputs and scores."""

import dataclasses

import numpy as np
import pytest
from builders import read_csv

from fieldcount.config import Settings, load_camera
from fieldcount.export.tables import write_track_summary_csv, write_tracks_csv
from fieldcount.frames.processor import track_video, windows_off_crowns
from fieldcount.geo import Camera
from fieldcount.survey import build_inventory
from fieldcount.telemetry import read_log
from fieldcount.video.source import pyav_available

needs_pyav = pytest.mark.skipif(not pyav_available(), reason="needs PyAV (av)")


def test_tiny_flight_tracks_and_outputs(tiny_flight, tmp_path):
    out, meta = tiny_flight
    traj = read_log(out / "flight.tlog")
    cam = Camera.from_config(load_camera(out / "camera.toml"))
    st = Settings()
    st = dataclasses.replace(st, tracking=dataclasses.replace(st.tracking, motion="telemetry"))
    tv = track_video(str(out / "flight.mp4"), traj, cam, meta["video"]["start_unix_s"], st)
    assert tv.frames_processed == meta["video"]["frames"] and tv.skipped["no_pose"] == 0
    # the observations' geotags on their crowns' planes (the survey's parallax heights)
    inv = build_inventory(tv, st.survey)
    n = write_tracks_csv(tv, tmp_path / "tracks.csv", plane_of_track=inv.plane_of_track)
    write_track_summary_csv(tv, tmp_path / "track_summary.csv")
    rows = read_csv(tmp_path / "tracks.csv")
    assert n == len(rows) > 0
    assert list(rows[0])[:8] == ["frame", "time_utc", "track_id", "tree_id", "u", "v", "lat", "lon"]
    assert not list(tmp_path.glob(".*.part*"))
    summ = read_csv(tmp_path / "track_summary.csv")
    assert sum(r["confirmed"] == "1" for r in summ) == len(tv.confirmed)
    # a crown in plain view is detected in (nearly) every frame it is in view
    rates = [float(r["seen_rate"]) for r in summ if r["confirmed"] == "1" and r["seen_rate"]]
    assert len(rates) >= 0.5 * len(tv.confirmed) and np.median(rates) > 0.9
    # one pass, straight: each truth tree that is fully seen gets exactly one confirmed track
    truth = read_csv(out / "truth.csv")
    seen = sum(int(t["frames_full"]) >= st.tracking.min_hits for t in truth)
    assert abs(len(tv.confirmed) - seen) <= 1
    # every observation is geotagged near a truth tree (RTK demo, flat ground, on its crown)
    fr = traj.frame
    obs = fr.to_enu(
        np.array([float(r["lat"]) for r in rows]), np.array([float(r["lon"]) for r in rows])
    )
    trees = np.array([[float(t["east_m"]), float(t["north_m"])] for t in truth])
    full = np.array([r["partial"] == "0" for r in rows])
    d = np.min(np.linalg.norm(obs[full, None, :2] - trees[None], axis=2), axis=1)
    # the learned backend places centres on its 0.3 m heatmap cells: median within half a cell
    # (one pass of a few seconds: the crowns' heights, and so each geotag, are less sure)
    assert np.median(d) < 0.15 and np.percentile(d, 95) < 0.45


@pytest.mark.parametrize("pyav", [pytest.param(True, marks=needs_pyav), False])
def test_reduced_frames_give_the_same_trees(demo_flight, monkeypatch, pyav):
    """Detection and image motion from one whole-block average of each frame (the default;
    the demo's 960x540 frames halved) find the same trees, in the same places and sizes, as
    from the full-resolution frames: the average made by PyAV from the decoder's planes, or
    from the whole frame where OpenCV's reader decodes."""
    import fieldcount.frames.processor as proc
    import fieldcount.video.source as source

    out, meta = demo_flight
    traj = read_log(out / "flight.tlog")
    cam = Camera.from_config(load_camera(out / "camera.toml"))
    st = Settings()
    if not pyav:
        monkeypatch.setattr(source, "pyav_available", lambda: False)
    assert source.VideoFile(out / "flight.mp4").uses_pyav() == pyav
    runs = {}
    for reduce in (True, False):
        monkeypatch.setattr(proc, "REDUCE_FRAMES", reduce)
        tv = track_video(str(out / "flight.mp4"), traj, cam, meta["video"]["start_unix_s"], st)
        runs[reduce] = build_inventory(tv, st.survey)
    assert proc.block_factor(cam.width, cam.height, cam.width / proc.MOTION_WIDTH_PX) == 2
    small, full = runs[True], runs[False]
    assert small.count == full.count > 0
    d = np.linalg.norm(small.xy_enu[:, None] - full.xy_enu[None], axis=2)
    assert d.min(1).max() < 0.05  # each tree within 5 cm of its full-resolution twin
    j = d.argmin(1)
    np.testing.assert_allclose(small.diameter_m, full.diameter_m[j], atol=0.05)


def test_ground_corners_keep_their_windows_off_small_crowns():
    """A corner is no ground corner where its tracking window holds a crown smaller than the
    window (the crown's texture moves it), however far its own point is from the crown's
    margin; next to a crown larger than the window only the margin counts (the window sees an
    edge)."""
    half = np.array([28.0, 28.0])  # a 21 px window in a grey copy of 0.375 scale
    r_small, r_large = 11.0, 40.0  # crowns' radii (px): 100 m and 35 m above ground
    # the small crown's widened radius 1.7 * 11 + 4 = 22.7 px fits the window (28 px)
    crowns = np.array([[100.0, 100.0], [400.0, 100.0]])
    radii = np.array([r_small, r_large])
    corners = np.array(
        [
            [100.0 + 40.0, 100.0],  # beyond the margin (22.7), window over the small crown
            [100.0 + 60.0, 100.0],  # window (28 + 22.7 = 50.7 px reach) clear of it
            [100.0 + 20.0, 100.0],  # inside the small crown's margin
            [400.0 + 75.0, 100.0],  # beyond the large crown's margin (72 px): kept
            [400.0 + 70.0, 100.0],  # inside it
            [100.0 + 38.0, 100.0 + 38.0],  # diagonal: the window's corner 14 px off each axis
        ]
    )
    off = windows_off_crowns(corners, half, crowns, radii)
    assert off.tolist() == [False, True, False, True, False, False]
    # no crowns: every corner
    assert windows_off_crowns(corners, half, np.zeros((0, 2)), np.zeros(0)).all()


@pytest.mark.parametrize(
    ("backend", "min_height_m", "relief", "measured"),
    [
        ("classical", 0.4, True, True),
        ("classical", None, True, False),  # no height filter: nothing to tell cover from crowns
        ("classical", 0.4, False, False),
        ("learned", 0.4, True, True),
        ("learned", None, True, False),
    ],
)
def test_the_relief_is_measured_where_heights_judge(backend, min_height_m, relief, measured):
    from fieldcount.frames.processor import FrameProcessor
    from fieldcount.geo.frames import LocalFrame

    st = Settings()
    st = dataclasses.replace(
        st,
        detection=dataclasses.replace(st.detection, backend=backend, relief=relief),
        survey=dataclasses.replace(st.survey, min_height_m=min_height_m),
    )
    cam = Camera(1280, 720, 900.0, 900.0, 639.5, 359.5)
    fp = FrameProcessor(cam, 25.0, LocalFrame(45.0, 7.0, 100.0), st)
    assert (fp.relief is not None) is measured
    if measured:  # on the motion step's grey copy, its ring two and a half seconds long
        assert fp.relief.size == fp.grey_size and fp.relief.ring.maxlen == 63
    assert "relief" in fp.result().timings_ms


def test_views_of_are_the_frames_whose_image_holds_the_point_well_inside():
    """A nadir camera 30 m up flying north at 0.25 m a frame: a point on the ground is in view
    while it lies within the image's half height less the tracker's margin north or south of
    the camera (9.87 m), and never when it is off to the side beyond the half width; one
    without a camera has none; surely_below judges a rate on its upper bound."""
    from fieldcount.frames.processor import (
        FramePose,
        TrackedVideo,
        surely_below,
        views_of,
    )
    from fieldcount.geo.frames import LocalFrame
    from fieldcount.track.tracker import VIEW_MARGIN

    R = np.diag([1.0, -1.0, -1.0])  # camera x east, y south, looking down
    tv = TrackedVideo(frame_of_reference=LocalFrame(45.0, 7.0, 100.0))
    for k in range(200):
        tv.frame_poses.append(
            FramePose(k, float(k), np.array([0.0, -25.0 + 0.25 * k, 30.0]), R, 0.0)
        )
    assert [len(v) for v in views_of(tv, np.array([[0.0, 0.0]]))] == [0]  # no camera yet
    tv.camera = Camera(1280, 720, 900.0, 900.0, 639.5, 359.5)
    (on, off) = views_of(tv, np.array([[0.0, 0.0], [25.0, 0.0]]))
    reach = (359.5 - VIEW_MARGIN * 1280) * 30.0 / 900.0
    y = -25.0 + 0.25 * on
    assert np.abs(y).max() <= reach and len(on) == pytest.approx(2 * reach / 0.25, abs=2)
    assert len(off) == 0
    assert surely_below(np.array([3, 60, 7]), np.array([100, 100, 24]), 0.35).tolist() == [
        True,
        False,
        False,
    ]

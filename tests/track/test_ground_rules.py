"""The tracker's ground rules (re-identification, crown pieces, split tracks, the coasting
gate) and the in-view detection rate, on a geometric flight: a nadir camera at 30 m flying east
over trees on a flat field; detections are the trees' projections, their geotags the pixels
intersected with the ground again (as FrameProcessor does)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.config import CameraConfig, TrackingConfig
from fieldcount.frames.processor import FramePose, TrackedVideo, counted_tracks
from fieldcount.geo import Camera, body_to_enu, pixel_to_ground, world_to_pixel
from fieldcount.track import Tracker
from fieldcount.track.tracker import PIECE
from fieldcount.video.motion import telemetry_warp

FPS = 25.0
CAM = Camera.from_config(CameraConfig(width=1280, height=720, hfov_deg=70.0))
R_NADIR = body_to_enu(0.0, 0.0, 0.0) @ CAM.R_body_cam  # yaw north: image x points east


def orchard(rows=3, per_row=12, spacing=4.0, row_spacing=6.0):
    """Tree centres (N, 3) on the ground plane, ENU metres."""
    x, y = np.meshgrid(np.arange(per_row) * spacing, np.arange(rows) * row_spacing)
    return np.column_stack([x.ravel(), y.ravel() - row_spacing, np.zeros(x.size)])


def pose(k, speed=4.0, x0=-20.0, jump_at=None, jump_m=0.0):
    x = x0 + speed * k / FPS + (jump_m if jump_at is not None and k >= jump_at else 0.0)
    return np.array([x, 0.0, 30.0]), R_NADIR


def detections(trees, C, R, diameter_m=3.0):
    """Pixels of the trees well inside the image, their geotags and diameters."""
    uv, front = world_to_pixel(trees, C, R, CAM)
    m = 30
    inside = front & (uv[:, 0] > m) & (uv[:, 0] < CAM.width - m)
    inside &= (uv[:, 1] > m) & (uv[:, 1] < CAM.height - m)
    idx = np.flatnonzero(inside)
    return idx, uv[idx], np.full(len(idx), diameter_m)


def fly(
    trees,
    frames=300,
    *,
    ground=True,
    hide=None,
    extra=None,
    jump_at=None,
    jump_m=0.0,
    cfg=None,
    tv=None,
    geotag_error=None,
):
    """Run the tracker over the flight. ``hide(k, tree) -> bool`` drops a detection;
    ``extra(k, C, R) -> (uv (M, 2), diameter (M,))`` adds detections; ``geotag_error(k) -> (2,)``
    shifts every geotag of frame k (a GNSS walk). Returns the tracker and the ids each tree
    got."""
    tr = Tracker(cfg or TrackingConfig(motion="telemetry"), (CAM.width, CAM.height), FPS)
    ids: dict[int, set[int]] = {}
    prev = None
    for k in range(frames):
        C, R = pose(k, jump_at=jump_at, jump_m=jump_m)
        idx, uv, d = detections(trees, C, R)
        if hide is not None:
            keep = np.array([not hide(k, int(t)) for t in idx], bool)
            idx, uv, d = idx[keep], uv[keep], d[keep]
        n_trees = len(idx)
        if extra is not None:
            euv, ed = extra(k, C, R)
            uv, d = np.vstack([uv, euv]), np.r_[d, ed]
        g, _ = pixel_to_ground(uv, C, R, CAM)
        if geotag_error is not None:
            g[:, :2] += geotag_error(k)
        # a camera jump that the telemetry does not know about: no warp across it
        warp = None if prev is None or k == jump_at else telemetry_warp(*prev, C, R, CAM)
        fa = tr.step(
            k,
            uv,
            diameter_m=d,
            warp=warp,
            ground_xy=g[:, :2] if ground else None,
        )
        for t, i in zip(idx.tolist(), fa.track_id[:n_trees].tolist(), strict=True):
            ids.setdefault(t, set()).add(i)
        if tv is not None:
            tv.add(
                frame=np.full(len(uv), k),
                t_utc=np.full(len(uv), k / FPS),
                track_id=fa.track_id,
                uv=uv,
                partial=np.zeros(len(uv), bool),
                diameter_m=d,
                score=np.ones(len(uv)),
                ground_enu=g,
                shading_enu=np.zeros((len(uv), 2)),
            )
            tv.frame_poses.append(FramePose(k, k / FPS, C, R, 0.0))
        prev = (C, R)
    return tr, ids


def final_ids(tr, ids):
    """Each tree's distinct confirmed ids after the tracker's aliases."""
    conf = {s.track_id for s in tr.confirmed()}
    out = {}
    for t, s in ids.items():
        res = {int(x) for x in tr.resolve(np.array(sorted(s)))} & conf
        out[t] = res
    return out


def test_the_flight_gives_one_track_per_tree():
    trees = orchard()
    tr, ids = fly(trees)
    per = final_ids(tr, ids)
    assert all(len(v) == 1 for v in per.values())
    assert len(tr.confirmed()) == len(trees)
    assert tr.reidentified == 0 and tr.pieces == 0


def test_a_camera_jump_the_motion_model_missed_keeps_the_ids_by_ground():
    # the camera jumps 2.5 m east in one frame (a glitch the warp does not have): in the
    # image every tree moves ~100 px, far outside its gate
    trees = orchard()
    tr, ids = fly(trees, jump_at=150, jump_m=2.5)
    assert all(len(v) == 1 for v in final_ids(tr, ids).values())
    assert tr.reidentified > 0
    # without geotags the same flight starts new tracks for the trees in view at the jump
    tr0, ids0 = fly(trees, jump_at=150, jump_m=2.5, ground=False)
    assert sum(len(v) > 1 for v in final_ids(tr0, ids0).values()) >= 5


def test_a_tree_missed_longer_than_max_skipped_comes_back_with_its_id():
    trees = orchard()
    hidden = {14, 15, 16}

    def hide(k, t):  # in view, undetected for 20 frames (max_skipped is 8)
        return t in hidden and 120 <= k < 140

    tr, ids = fly(trees, hide=hide)
    per = final_ids(tr, ids)
    assert all(len(per[t]) == 1 for t in hidden)
    tr0, ids0 = fly(trees, hide=hide, ground=False)
    assert all(len(final_ids(tr0, ids0)[t]) == 2 for t in hidden)


def test_after_reid_s_a_tree_is_a_new_track():
    trees = orchard(rows=1, per_row=4, spacing=8.0)

    def hide(k, t):  # hidden for 4 s, longer than reid_s (3 s), while in view
        return t == 1 and 60 <= k < 160

    tr, ids = fly(trees, frames=240, hide=hide)
    assert len(final_ids(tr, ids)[1]) == 2


def test_a_crown_split_in_two_is_one_tree():
    trees = orchard()

    def hide(k, t):  # tree 5 split by the detector on every 4th frame
        return t == 5 and k % 4 == 0

    def extra(k, C, R):
        if k % 4:
            return np.zeros((0, 2)), np.zeros(0)
        c = trees[5]
        halves = np.array([c + [0.0, 0.64, 0.0], c - [0.0, 0.64, 0.0]])  # 3 m crown, 2 halves
        uv, _ = world_to_pixel(halves, C, R, CAM)
        inside = (uv[:, 0] > 30) & (uv[:, 0] < CAM.width - 30)
        return uv[inside], np.full(int(inside.sum()), 2.1)

    tr, ids = fly(trees, hide=hide, extra=extra)
    assert len(tr.confirmed()) == len(trees)
    assert tr.pieces > 10


def test_pieces_tracked_from_the_start_become_one_track():
    # tree 7 is seen as two pieces on every frame; both are tracked until one turns out to be
    # inside the other's crown
    trees = orchard()
    tv = TrackedVideo(camera=CAM)

    def hide(k, t):
        return t == 7

    def extra(k, C, R):
        c = trees[7]
        parts = np.array([c + [0.3, 0.0, 0.0], c - [0.3, 0.0, 0.0]])
        uv, _ = world_to_pixel(parts, C, R, CAM)
        inside = (uv[:, 0] > 30) & (uv[:, 0] < CAM.width - 30)
        return uv[inside], np.array([2.6, 2.2])[inside]

    tr, _ = fly(trees, hide=hide, extra=extra, tv=tv)
    assert len(tr.confirmed()) == len(trees)
    tid = tr.relabel(tv.frame, tv.track_id, tv.diameter_m)
    ok = tid >= 0
    pairs = set(zip(tv.frame[ok].tolist(), tid[ok].tolist(), strict=True))
    assert len(pairs) == int(ok.sum())  # one observation per track and frame
    assert (tid == PIECE).sum() > 100


def test_a_coasting_track_does_not_take_a_detection_off_its_crown():
    trees = orchard(rows=1, per_row=3, spacing=10.0)

    def hide(k, t):
        return t == 1 and 100 <= k < 104

    def extra(k, C, R):  # a weed 1.8 m from tree 1 shows up while tree 1 is undetected
        if k != 102:
            return np.zeros((0, 2)), np.zeros(0)
        uv, _ = world_to_pixel(trees[1:2] + [0.0, 1.8, 0.0], C, R, CAM)
        return uv, np.array([0.8])

    # a wide metric gate (40 px is 1.6 m here) would let the coasting track take the weed
    cfg = TrackingConfig(motion="telemetry", gate="metric", gate_px=60.0)
    tr, ids = fly(trees, frames=200, hide=hide, extra=extra, cfg=cfg)
    assert len(final_ids(tr, ids)[1]) == 1
    weed = [i for f, i in zip(*_log(tr), strict=True) if f == 102]
    tree_id = next(iter(final_ids(tr, ids)[1]))
    assert tree_id not in weed


def _log(tr):
    fr = np.concatenate([c[0] for c in tr._log])
    tid = np.concatenate([c[1] for c in tr._log])
    return fr, tid


def test_an_intermittent_patch_does_not_count_but_a_blurred_flight_does():
    trees = orchard()
    tv = TrackedVideo(camera=CAM)
    rng = np.random.default_rng(1)
    flicker = rng.random(400) < 0.3
    patch = np.array([[22.0, 3.0, 0.0]])  # between two rows: a weed clump

    def extra(k, C, R):
        if not flicker[k]:
            return np.zeros((0, 2)), np.zeros(0)
        uv, _ = world_to_pixel(patch, C, R, CAM)
        return uv, np.array([1.0])

    tr, _ = fly(trees, extra=extra, tv=tv, frames=300)
    tv.tracks = tr.summaries
    kept, dropped = counted_tracks(tv, tr.confirmed(), 0.6)
    assert len(dropped) == 1 and len(kept) == len(trees)
    # every crown detected in half the frames (a blurred flight): the rate is relative to
    # the flight's own, so nothing is dropped
    tv2 = TrackedVideo(camera=CAM)
    half = rng.random((400, 200)) < 0.5
    tr2, _ = fly(trees, hide=lambda k, t: half[k, t], tv=tv2, frames=300)
    kept2, dropped2 = counted_tracks(tv2, tr2.confirmed(), 0.6)
    assert dropped2 == []


def test_a_flicker_in_plain_view_does_not_count():
    """A weed clump detected in three frames in a row, in the middle of the 100 or so it is in
    view: its own span says seen every time, the whole time it was in view says not."""
    trees = orchard()
    tv = TrackedVideo(camera=CAM)
    patch = np.array([[22.0, 3.0, 0.0]])

    def extra(k, C, R):
        if not 150 <= k < 153:
            return np.zeros((0, 2)), np.zeros(0)
        uv, _ = world_to_pixel(patch, C, R, CAM)
        return uv, np.array([1.0])

    tr, _ = fly(trees, extra=extra, tv=tv, frames=300)
    tv.tracks = tr.summaries
    candidates = tr.confirmed()
    assert len(candidates) == len(trees) + 1
    kept, dropped = counted_tracks(tv, candidates, 0.6)
    assert len(kept) == len(trees) and [s.hits for s in dropped] == [3]


def test_a_crown_whose_track_broke_in_two_keeps_both_halves():
    """A crown lost for 20 frames (longer than the tracker coasts) in the middle of its view
    gets two tracks; each half's view is followed out only to where the other takes over, so
    neither looks seen half the time."""
    trees = orchard()
    tv = TrackedVideo(camera=CAM)

    def hide(k, t):
        return t == 5 and 180 <= k < 200

    tr, ids = fly(trees, hide=hide, tv=tv, frames=300, ground=False)  # no re-identification
    assert len(ids[5]) == 2
    tv.tracks = tr.summaries
    kept, dropped = counted_tracks(tv, tr.confirmed(), 0.6)
    assert dropped == [] and len(kept) == len(trees) + 1


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 30), st.integers(1, 12)), min_size=1, max_size=200))
def test_relabel_leaves_one_observation_per_track_and_frame(obs):
    tr = Tracker(TrackingConfig(), (100, 100), FPS)
    tr.alias = {3: 1, 5: 3, 7: 2, 9: 1}
    frame = np.array([f for f, _ in obs])
    tid = np.array([t for _, t in obs])
    diam = np.linspace(1.0, 2.0, len(obs))
    out = tr.relabel(frame, tid, diam)
    ok = out >= 0
    assert not set(out[ok].tolist()) & set(tr.alias)  # every alias resolved
    assert len(set(zip(frame[ok].tolist(), out[ok].tolist(), strict=True))) == int(ok.sum())
    # every (frame, final id) that had an observation keeps one
    want = {(f, int(tr.resolve(np.array([t]))[0])) for f, t in obs}
    assert set(zip(frame[ok].tolist(), out[ok].tolist(), strict=True)) == want


@pytest.mark.parametrize("reid_s", [0.0, 3.0])
def test_reid_off_or_on_both_track_a_plain_flight(reid_s):
    tr, ids = fly(orchard(), cfg=TrackingConfig(motion="telemetry", reid_s=reid_s))
    assert all(len(v) == 1 for v in final_ids(tr, ids).values())


@pytest.mark.parametrize("crown_h", [0.0, 3.0])
def test_crowns_are_geotagged_on_their_own_plane(crown_h):
    """A 3 m crown whose top is 3 m up, seen 25 deg off nadir: placed on the ground plane its
    geotag moves outward by the height times the tangent (about 1.4 m); on the crown plane
    (``crown_height_m``) it is where the crown stands, and its diameter is not inflated by the
    shorter range."""
    import dataclasses

    from builders import scene

    from fieldcount.config import Settings
    from fieldcount.frames.processor import FrameProcessor
    from fieldcount.geo.frames import LocalFrame
    from fieldcount.telemetry.trajectory import Poses

    st = Settings()
    # the geometry under test, with the classical chain's exact centroid (the learned
    # backend's centres sit on 0.3 m heatmap cells: a single frame's error is up to 0.2 m)
    st = dataclasses.replace(
        st,
        geolocation=dataclasses.replace(st.geolocation, crown_height_m=crown_h),
        detection=dataclasses.replace(st.detection, backend="classical"),
    )
    C = np.array([0.0, 0.0, 30.0])
    R_body = body_to_enu(np.radians(-25.0), 0.0, 0.0)  # rolled left: looking east of nadir
    R = R_body @ CAM.R_body_cam
    crown = np.array([30.0 * np.tan(np.radians(25.0)) * 27.0 / 30.0, 0.0, 3.0])
    (uv,), _ = world_to_pixel(crown[None], C, R, CAM)
    # its radius in pixels at the crown's own range
    edge, _ = world_to_pixel((crown + [0.0, 1.5, 0.0])[None], C, R, CAM)
    r_px = float(np.hypot(*(edge[0] - uv)))
    img = scene([(uv[0], uv[1], r_px)], size=(CAM.height, CAM.width))
    fp = FrameProcessor(CAM, FPS, LocalFrame(0.0, 0.0, 0.0), st)
    poses = Poses(
        t_utc=np.zeros(1),
        valid=np.ones(1, bool),
        pos_enu=C[None],
        R_enu_body=R_body[None],
        height_m=np.array([30.0]),
        vel_enu=np.zeros((1, 3)),
        h_acc_m=np.zeros(1),
    )
    assert fp.process(0, 0.0, img, poses) == 1
    g = fp.out.ground_enu[0]
    err = float(np.hypot(*(g[:2] - crown[:2])))
    d = float(fp.out.diameter_m[0])
    if crown_h:
        assert err < 0.15 and abs(d - 3.0) < 0.2
    else:
        assert 1.0 < err < 2.0 and g[0] > crown[0]  # outward, away from nadir
        assert d > 3.15  # measured at the ground's range: too large


def test_remove_drift_follows_a_gnss_walk():
    # the geotags walk 1.3 m a second (a poor GNSS fix) while three trees go undetected in view
    # for 40 frames: their old ground positions are 2.1 m off when they come back, beyond
    # their gate (1.5 m)
    trees = orchard()
    hidden = {14, 15, 16}

    def hide(k, t):
        return t in hidden and 120 <= k < 160

    def walk(k):
        return np.array([0.05 * k, -0.02 * k])

    on = TrackingConfig(motion="telemetry", remove_drift=True)
    tr, ids = fly(trees, hide=hide, geotag_error=walk, cfg=on)
    assert all(len(final_ids(tr, ids)[t]) == 1 for t in hidden)
    assert np.hypot(*tr.rules.drift_xy) > 5.0  # it followed the walk
    tr0, ids0 = fly(trees, hide=hide, geotag_error=walk)
    assert sum(len(final_ids(tr0, ids0)[t]) > 1 for t in hidden) >= 2

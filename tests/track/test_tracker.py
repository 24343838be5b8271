import numpy as np
import pytest

from fieldcount.config import TrackingConfig
from fieldcount.track import Tracker

W, H, FPS = 1280, 720, 25.0


def grid_world(n=30, spacing=90.0):
    """Tree positions on a ground grid, in 'world pixels' of the first frame."""
    xs, ys = np.meshgrid(np.arange(n) * spacing, np.arange(8) * spacing)
    return np.column_stack([xs.ravel(), ys.ravel()]) + [100.0, 40.0]


def run(world, warps, drop=0.0, blank=(), seed=0, cfg=None, noise=0.5):
    """Frames from a moving camera: each warp maps the previous image to the next."""
    rng = np.random.default_rng(seed)
    tr = Tracker(cfg or TrackingConfig(motion="telemetry"), (W, H), FPS)
    M = np.eye(3)
    seen: dict[int, set] = {}
    frames: dict[int, int] = {}
    for k, Wk in enumerate(warps):
        M = Wk @ M
        p = np.column_stack([world, np.ones(len(world))]) @ M.T
        uv = p[:, :2] / p[:, 2:]
        inside = (uv[:, 0] > 30) & (uv[:, 0] < W - 30) & (uv[:, 1] > 30) & (uv[:, 1] < H - 30)
        keep = inside & (rng.random(len(uv)) >= drop)
        if k in blank:
            keep[:] = False
        idx = np.flatnonzero(keep)
        fa = tr.step(k, uv[idx] + rng.normal(0, noise, (len(idx), 2)), warp=Wk if k else None)
        for tree, tid in zip(idx.tolist(), fa.track_id.tolist(), strict=True):
            seen.setdefault(tree, set()).add(tid)
            frames[tree] = frames.get(tree, 0) + 1
    tr.frames_seen = frames
    return tr, seen


def shift(dx, dy):
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def ids_per_tree(seen, tr):
    """Distinct confirmed track ids of each tree seen on enough frames to count (tentative
    tracks that never count are ignored)."""
    ok = {s.track_id for s in tr.confirmed()}
    return np.array(
        [len(ids & ok) for tree, ids in seen.items() if tr.frames_seen[tree] >= tr.cfg.min_hits]
    )


def test_a_pass_gives_one_id_per_tree():
    tr, seen = run(grid_world(), [shift(-6.0, 0.0)] * 200)
    assert (ids_per_tree(seen, tr) == 1).all()
    # every tree seen on at least min_hits frames counts, once
    assert len(tr.confirmed()) == sum(n >= tr.cfg.min_hits for n in tr.frames_seen.values())


def test_dropped_detections_and_blank_frames_keep_ids():
    tr, seen = run(grid_world(), [shift(-6.0, 0.0)] * 200, drop=0.2, blank=set(range(60, 65)))
    assert (ids_per_tree(seen, tr) == 1).mean() > 0.99


def test_a_90_degree_yaw_turn_in_2_seconds():
    # rotate about the image centre by 90 deg over 50 frames while moving
    c = np.array([W / 2, H / 2])
    a = np.radians(90.0 / 50)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    T = shift(*c) @ R @ shift(*-c)
    warps = [shift(-4.0, 0.0)] * 40 + [T @ shift(-2.0, 0.0)] * 50 + [shift(0.0, -4.0)] * 40
    world = grid_world(14) + [0.0, 0.0]
    tr, seen = run(world, warps)
    assert (ids_per_tree(seen, tr) == 1).mean() > 0.98


def test_plain_model_fails_where_motion_aware_does_not():
    cfg = TrackingConfig(motion="none")
    tr, seen = run(grid_world(), [shift(-25.0, 0.0)] * 60, cfg=cfg)
    tr2, seen2 = run(grid_world(), [shift(-25.0, 0.0)] * 60)
    assert (ids_per_tree(seen2, tr2) == 1).all()
    assert (ids_per_tree(seen, tr) != 1).mean() > 0.2  # fragments, or never confirmed


def test_tracks_coast_out_of_view_and_come_back():
    # the camera swings away and back: trees leave the image for 30 frames
    warps = (
        [shift(-6.0, 0.0)] * 20
        + [shift(0.0, 40.0)] * 15
        + [shift(0.0, -40.0)] * 15
        + [shift(-6.0, 0.0)] * 20
    )
    world = grid_world(12)
    tr, seen = run(world, warps, cfg=TrackingConfig(motion="telemetry", max_skipped=4))
    assert (ids_per_tree(seen, tr) == 1).mean() > 0.98


def test_partial_only_tracks_do_not_count():
    tr = Tracker(TrackingConfig(motion="none", min_hits=2), (W, H), FPS)
    for k in range(5):
        tr.step(
            k,
            np.array([[5.0, 300.0], [600.0, 300.0]]),
            partial=np.array([True, False]),
            diameter_m=np.array([1.0, 2.5]),
        )
    conf = tr.confirmed()
    assert len(conf) == 1 and conf[0].diameter_m == pytest.approx(2.5)

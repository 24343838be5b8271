"""A flight's observations on disk: the same rows as in memory, read back by frames and by
track windows, rewritten in place, and whole when the flight travels (pickle)."""

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fieldcount.frames.processor as proc
from fieldcount.frames.processor import TrackedVideo, summarise_video, track_spans
from fieldcount.track.tracker import summarise


def _fill(tv: TrackedVideo, frames: int, rng: np.random.Generator) -> None:
    """Tracks that live 3-40 frames, a few at a time, with pieces (-1) now and then."""
    live: dict[int, int] = {}
    next_id = 0
    for k in range(frames):
        while len(live) < 4:
            live[next_id] = int(rng.integers(3, 40))
            next_id += 1
        ids = np.array(list(live), np.int64)
        if rng.random() < 0.2:
            ids = np.r_[ids, -1]
        n = len(ids)
        tv.add(
            frame=np.full(n, k),
            t_utc=np.full(n, 100.0 + k / 25),
            track_id=ids,
            uv=rng.random((n, 2)) * 100,
            partial=rng.random(n) < 0.1,
            diameter_m=rng.random(n) * 3,
            score=rng.random(n),
            ground_enu=rng.random((n, 3)),
            shading_enu=rng.random((n, 2)),
            # a relief on some frames only (a ground cover), NaN on the others
            relief_m=rng.random(n) * 3 if k % 3 else None,
        )
        for t in list(live):
            live[t] -= 1
            if live[t] <= 0:
                del live[t]


@pytest.fixture
def small_chunks(monkeypatch):
    monkeypatch.setattr(proc, "JOIN_CHUNKS", 16)
    monkeypatch.setattr(proc, "WINDOW_FRAMES", 30)


def _pair(frames: int, seed: int = 0) -> tuple[TrackedVideo, TrackedVideo]:
    mem, disk = TrackedVideo(), TrackedVideo()
    disk.spill_to()
    _fill(mem, frames, np.random.default_rng(seed))
    _fill(disk, frames, np.random.default_rng(seed))
    return mem, disk


def _same(a, b) -> None:
    for k in proc.OBS_COLUMNS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def test_spilled_rows_equal_the_ones_in_memory(small_chunks):
    mem, disk = _pair(200)
    assert disk._spilled and len(disk._chunks) < proc.JOIN_CHUNKS  # most rows are on disk
    assert len(disk) == len(mem)
    _same(disk.table(), mem.table())
    _same(disk.frames_rows(37, 120), mem.table().take_frames(37, 120))
    assert set(np.unique(disk.frames_rows(37, 120).frame)) == set(range(37, 121))


def test_a_column_left_out_holds_its_default_and_a_needed_one_is_asked_for():
    rows = dict(frame=[4, 4], t_utc=1.0, track_id=[1, 2], uv=np.zeros((2, 2)), partial=False)
    rows |= dict(diameter_m=[1.0, 2.0], ground_enu=np.zeros((2, 3)), shading_enu=0.0)
    obs = proc.Observations.of(**rows)
    assert np.isnan(obs.score).all() and np.isnan(obs.relief_m).all()
    assert obs.frame.tolist() == [4, 4] and obs.shading_enu.shape == (2, 2)
    with pytest.raises(KeyError):
        proc.Observations.of(**{k: v for k, v in rows.items() if k != "ground_enu"})


def test_track_windows_give_every_track_all_its_rows_once(small_chunks):
    mem, disk = _pair(300, seed=3)
    ids, first, last = track_spans(disk)
    t = mem.table()
    tracked = t.track_id[t.track_id >= 0]
    assert ids.tolist() == np.unique(tracked).tolist()
    seen = []
    for pick, obs in disk.track_windows(ids, first, last):
        assert set(np.unique(obs.track_id)) <= set(ids[pick])
        for j in pick:
            rows = obs.track_id == ids[j]
            assert rows.sum() == (t.track_id == ids[j]).sum()  # all of the track's rows
            assert obs.frame[rows].min() == first[j] and obs.frame[rows].max() == last[j]
        seen.extend(pick.tolist())
    assert sorted(seen) == list(range(len(ids)))  # each track in exactly one window
    assert summarise_video(disk) == summarise(t.frame, t.track_id, t.partial, t.diameter_m, t.score)


def test_rewritten_on_disk_and_whole_when_pickled(small_chunks):
    mem, disk = _pair(150, seed=5)
    new = np.arange(len(disk), dtype=np.int64)
    disk.set_track_ids(new)
    np.testing.assert_array_equal(disk.track_id, new)
    back = pickle.loads(pickle.dumps(disk))
    assert not back._spilled and back._spill_dir is None
    _same(back.table(), disk.table())
    with pytest.raises(ValueError, match="track ids"):
        disk.set_track_ids(new[:-1])


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 120), st.integers(1, 60), st.integers(0, 10_000))
def test_frames_rows_is_the_frame_range(frames, span, seed):
    tv = TrackedVideo()
    tv.spill_to()
    with pytest.MonkeyPatch.context() as m:
        m.setattr(proc, "JOIN_CHUNKS", 7)
        _fill(tv, frames, np.random.default_rng(seed))
    t = tv.table()
    a = seed % frames
    got = tv.frames_rows(a, a + span)
    assert got.frame.tolist() == t.frame[(t.frame >= a) & (t.frame <= a + span)].tolist()


def test_a_full_disk_keeps_the_rest_in_memory(small_chunks, monkeypatch):
    """Spilling stops with a warning where the disk refuses a chunk: no row is lost, the rows
    already on disk are still read, in frame order."""
    mem = TrackedVideo()
    _fill(mem, 200, np.random.default_rng(9))
    disk = TrackedVideo()
    disk.spill_to()
    real = np.savez
    calls = [0]

    def savez(path, **cols):
        calls[0] += 1
        if calls[0] > 3:
            raise OSError(28, "No space left on device")
        real(path, **cols)

    monkeypatch.setattr(proc.np, "savez", savez)
    with pytest.warns(UserWarning, match="kept in memory"):
        _fill(disk, 200, np.random.default_rng(9))
    assert len(disk._spilled) == 3 and disk._chunks
    _same(disk.table(), mem.table())
    assert summarise_video(disk) == summarise_video(mem)


@settings(max_examples=30, deadline=None)
@given(frames=st.lists(st.integers(0, 10_000), min_size=0, max_size=700, unique=True))
def test_the_pose_log_gives_back_every_pose_as_added(frames):
    rng = np.random.default_rng(len(frames))
    poses = [
        proc.FramePose(k, k / 25.0, rng.normal(size=3), rng.normal(size=(3, 3)), float(k % 7))
        for k in frames
    ]
    log = proc.PoseLog(poses[: len(poses) // 2])
    for p in poses[len(poses) // 2 :]:
        log.append(p)  # grown past its first capacity
    assert len(log) == len(poses) and bool(log) == bool(poses)
    for a, b in zip(log, poses, strict=True):
        assert (a.frame, a.t_utc, a.ground_z_m) == (b.frame, b.t_utc, b.ground_z_m)
        np.testing.assert_array_equal(a.C_enu, b.C_enu)
        np.testing.assert_array_equal(a.R_cam_to_enu, b.R_cam_to_enu)
    if poses:
        assert log[-1].frame == poses[-1].frame
    with pytest.raises(IndexError):
        log[len(poses)]
    back = pickle.loads(pickle.dumps(log))
    np.testing.assert_array_equal(back.arrays()[2], log.arrays()[2])
    # the pose table is in frame order whatever the order they were added in
    tv = TrackedVideo(frame_poses=log)
    f, C, _, gz = tv.pose_table()
    order = np.argsort(frames, kind="stable")
    np.testing.assert_array_equal(f, np.asarray(frames, np.int64)[order])
    np.testing.assert_array_equal(C, np.array([p.C_enu for p in poses]).reshape(-1, 3)[order])
    # compacted: the same poses in columns no longer than the log, the table built afresh
    before, old_c = [a.copy() for a in log.arrays()], log._C
    tv.pose_table()  # a table of views of the old columns, which must not outlive them
    tv.compact_poses()
    assert all(len(a) == len(poses) for a in (log._frame, log._t, log._C, log._R, log._gz))
    for a, b in zip(log.arrays(), before, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.shares_memory(tv.pose_table()[1], old_c)
    np.testing.assert_array_equal(tv.pose_table()[0], np.asarray(frames, np.int64)[order])
    if poses:
        log.append(poses[0])  # and it grows again
        assert len(log) == len(poses) + 1 and log[-1].frame == poses[0].frame


def test_a_compacted_pose_log_holds_no_room_and_no_stale_table():
    # frames in order: the pose table is views of the log's columns, so it must be rebuilt
    rng = np.random.default_rng(3)
    log = proc.PoseLog(
        proc.FramePose(k, k / 25.0, rng.normal(size=3), np.eye(3), 0.0) for k in range(600)
    )
    assert len(log._C) == 1024  # grown by doubling
    tv = TrackedVideo(frame_poses=log)
    old = tv.pose_table()[1]
    assert np.shares_memory(old, log._C)
    tv.compact_poses()
    assert len(log._C) == 600 and not np.shares_memory(tv.pose_table()[1], old)
    np.testing.assert_array_equal(tv.pose_table()[1], old)

"""Segment plans cover every frame once; stitched segments equal one serial run."""

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from fieldcount.config import Settings
from fieldcount.pipeline import prepare_flight, track_flight
from fieldcount.scale.segments import plan_segments, stitch
from fieldcount.survey.trees import build_inventory


@given(
    n=st.integers(1, 5000),
    fps=st.floats(5.0, 60.0),
    seg=st.floats(0.5, 120.0),
    over=st.floats(0.0, 10.0),
    start=st.integers(0, 200),
    stride=st.integers(1, 5),
)
def test_plan_covers_each_frame_once(n, fps, seg, over, start, stride):
    segs = plan_segments(n, fps, segment_s=seg, overlap_s=over, start=start, stride=stride)
    if start >= n:
        assert segs == []
        return
    assert segs[0].core_start == start and segs[-1].core_stop == n
    for a, b in zip(segs, segs[1:], strict=False):
        assert a.core_stop == b.core_start  # no gap, no double
        assert (b.core_start - start) % stride == 0 and (b.run_start - start) % stride == 0
        assert start <= b.run_start <= b.core_start
    assert all(s.core_frames > 0 for s in segs)


def test_bad_plan_arguments():
    with pytest.raises(ValueError):
        plan_segments(100, 25.0, segment_s=0)


def test_stitched_segments_equal_the_serial_run(tiny_flight):
    out, meta = tiny_flight
    prep = prepare_flight(
        out / "flight.mp4",
        out / "flight.tlog",
        out / "camera.toml",
        video_start=meta["video"]["start_utc"],
    )
    st_ = Settings()
    serial = track_flight(prep, st_)
    segs = plan_segments(prep.info.frame_count, prep.info.fps, segment_s=1.5, overlap_s=1.0)
    assert len(segs) >= 3
    parts = [track_flight(prep, st_, start=s.run_start, stop=s.core_stop) for s in segs]
    tv = stitch(segs, parts, st_.tracking)
    assert tv.frames_processed == serial.frames_processed
    assert len(tv) == len(serial)
    assert np.array_equal(np.sort(tv.frame), np.sort(serial.frame))
    # one track per tree across the boundaries: as many confirmed tracks as the serial run
    assert len(tv.confirmed) == len(serial.confirmed)
    a, b = build_inventory(serial, st_.survey), build_inventory(tv, st_.survey)
    assert a.count == b.count
    d = cKDTree(b.xy_enu).query(a.xy_enu)[0]
    # the segments' ground reference has fewer corners (one followed across a boundary is cut
    # short; on this 6 s flight a third are left): the ground beside each crown, so its
    # height and the plane it is placed on, differ by centimetres
    assert np.median(d) < 0.03 and d.max() < 0.12
    assert json.dumps(tv.skipped) == json.dumps(serial.skipped)

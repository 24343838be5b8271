import cv2
import numpy as np
import pytest
from builders import tlog_bytes, vehicle_records

from fieldcount.config import load_camera
from fieldcount.errors import ConfigError, SyncError
from fieldcount.geo import Camera
from fieldcount.sync import (
    measure_image_motion,
    sync_auto,
    sync_from_event,
    sync_from_offset,
    sync_from_start,
)
from fieldcount.telemetry import read_log

BOOT = 1.75e9


def test_explicit_start_and_offset(tiny_flight):
    out, meta = tiny_flight
    s = sync_from_start(meta["video"]["start_utc"])
    assert s.video_start_utc == pytest.approx(meta["video"]["start_unix_s"], abs=1e-6)
    with pytest.raises(ConfigError, match="--video-start"):
        sync_from_start("10 o'clock")
    tr = read_log(out / "flight.tlog")
    s = sync_from_offset(tr, 12.5)
    assert s.video_start_utc == pytest.approx(min(tr.t_pos[0], tr.t_att[0]) + 12.5)


def test_camera_event(tmp_path):
    recs = vehicle_records(BOOT, 10.0, 30.0)
    recs.append(
        (
            BOOT + 15.3,
            1,
            1,
            lambda m: m.camera_feedback_encode(
                int((BOOT + 14.0) * 1e6), 1, 0, 3, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1
            ),
        )
    )
    p = tmp_path / "cam.tlog"
    p.write_bytes(tlog_bytes(recs))
    s = sync_from_event(read_log(p))
    assert s.video_start_utc == pytest.approx(BOOT + 14.0) and s.method == "camera_event"
    p2 = tmp_path / "nocam.tlog"
    p2.write_bytes(tlog_bytes(vehicle_records(BOOT, 10.0, 30.0)))
    with pytest.raises(SyncError, match="no camera event"):
        sync_from_event(read_log(p2))


def auto_case(folder, meta, offsets):
    tr = read_log(folder / "flight.tlog")
    cam = Camera.from_config(load_camera(folder / "camera.toml"))
    motion = measure_image_motion(str(folder / "flight.mp4"))
    true = meta["video"]["start_unix_s"]
    frame = 1.0 / meta["video"]["fps"]
    for off in offsets:
        s = sync_auto(tr, str(folder / "flight.mp4"), cam, guess_utc=true + off, motion=motion)
        assert abs(s.video_start_utc - true) < frame, (off, s.describe())
        assert s.confidence > 0.5
    return tr, cam, motion


def test_auto_sync_recovers_a_hidden_offset_on_the_demo(demo_flight):
    out, meta = demo_flight
    auto_case(out, meta, [0.0, 12.3, -7.9])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["calm", "windy"])
def test_auto_sync_on_calm_and_windy_up_to_30_s(scenario_flight, name):
    out, meta = scenario_flight(name)
    auto_case(out, meta, [-30.0, -11.1, 0.0, 4.4, 29.0])


def test_auto_sync_refuses_a_video_of_another_flight(demo_flight, tmp_path):
    out, meta = demo_flight
    tr = read_log(out / "flight.tlog")
    cam = Camera.from_config(load_camera(out / "camera.toml"))
    # a textured scene drifting randomly: image motion with nothing to do with this telemetry
    rng = np.random.default_rng(0)
    tex = cv2.resize(rng.integers(0, 255, (200, 300), dtype=np.uint8), (1500, 1000))
    p = tmp_path / "other.mp4"
    vw = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"mp4v"), 25, (480, 270))
    x, y = 300.0, 300.0
    for _ in range(300):
        x, y = x + rng.normal(0, 3), y + rng.normal(0, 3)
        crop = tex[int(y) : int(y) + 270, int(x) : int(x) + 480]
        vw.write(cv2.cvtColor(crop, cv2.COLOR_GRAY2BGR))
    vw.release()
    with pytest.raises(SyncError, match="not confident"):
        sync_auto(tr, str(p), cam.scaled(480, 270))

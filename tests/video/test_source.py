"""Video frames as a stream: seeking, prefetching, damaged stretches."""

import shutil
import subprocess
import threading

import numpy as np
import pytest

from fieldcount.errors import VideoError
from fieldcount.video.source import VideoFile, probe_video


def test_prefetch_gives_the_same_frames_and_seeking_is_exact(tiny_flight):
    path = tiny_flight[0] / "flight.mp4"
    v = VideoFile(path)
    plain = [(k, t, f) for k, t, f in v.frames(prefetch=0)]
    ahead = [(k, t, f) for k, t, f in v.frames(prefetch=3)]
    assert [k for k, _, _ in plain] == list(range(v.info.frame_count))
    assert [k for k, _, _ in ahead] == [k for k, _, _ in plain]
    assert all(np.array_equal(a[2], b[2]) for a, b in zip(plain, ahead, strict=True))
    k, t, f = next(iter(v.frames(start=57, stop=58)))
    assert k == 57 and t == pytest.approx(57 / v.info.fps) and np.array_equal(f, plain[57][2])
    strided = [k for k, _, _ in v.frames(start=3, stop=40, stride=5)]
    assert strided == list(range(3, 40, 5))


def test_stopping_early_ends_the_reader_thread(tiny_flight):
    v = VideoFile(tiny_flight[0] / "flight.mp4")
    before = threading.active_count()
    it = v.frames(prefetch=2)
    next(it)
    it.close()
    assert threading.active_count() == before


def test_damaged_stretch_is_skipped(tiny_flight, tmp_path):
    data = bytearray((tiny_flight[0] / "flight.mp4").read_bytes())
    start = data.find(b"mdat") + int(0.45 * (len(data) - data.find(b"mdat")))
    n = len(data) // 12
    data[start : start + n] = np.random.default_rng(1).integers(0, 256, n, np.uint8).tobytes()
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(bytes(data))
    v = VideoFile(bad)
    ks = [k for k, _, _ in v.frames()]
    assert v.undecodable and ks[-1] == v.info.frame_count - 1
    assert len(ks) + len(v.undecodable) == v.info.frame_count
    assert not set(ks) & set(v.undecodable)


def test_not_a_video(tmp_path):
    p = tmp_path / "x.mp4"
    p.write_bytes(b"definitely not a video" * 100)
    with pytest.raises(VideoError, match="x.mp4"):
        probe_video(p)


def test_variable_frame_rate_gets_its_presentation_times(tmp_path):
    """A recorder that drops frames (here one slot in every ten is left empty) writes a
    variable-frame-rate file: each frame keeps its own time, not index / fps."""
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        pytest.skip("needs Debian's ffmpeg (.ci/run installs it)")
    path = tmp_path / "vfr.mp4"
    subprocess.run(
        [
            ffmpeg,
            "-v",
            "error",
            "-y",
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=160x120:rate=25",
            "-frames:v",
            "60",
            "-vf",
            "setpts='PTS+0.04*floor(N/10)/TB'",
            "-fps_mode",
            "vfr",
            "-c:v",
            "libx264",
            "-g",
            "10",
            str(path),
        ],
        check=True,
    )
    v = VideoFile(path)
    got = np.array([t for _, t, _ in v.frames()])
    n = np.arange(len(got))
    assert len(got) == 60
    np.testing.assert_allclose(got, 0.04 * (n + n // 10), atol=1e-6)
    assert not np.allclose(got, n / v.info.fps, atol=0.01)  # index / fps would be wrong
    # a seek lands on the asked frame with its own time
    k, t, _ = next(iter(v.frames(start=35, stop=36)))
    assert k == 35 and t == pytest.approx(0.04 * (35 + 3), abs=1e-6)

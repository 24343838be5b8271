"""Video frames as a stream: seeking, prefetching, damaged stretches, the two decoders."""

import shutil
import subprocess
import threading

import cv2
import numpy as np
import pytest

import fieldcount.video.source as source
from fieldcount.errors import VideoError
from fieldcount.video.resample import shrink
from fieldcount.video.source import DecodedFrame, VideoFile, probe_video

needs_pyav = pytest.mark.skipif(not source.pyav_available(), reason="needs PyAV (av)")
DECODERS = [pytest.param("pyav", marks=needs_pyav), "opencv"]


def _encoded(tmp_path, name="h264.mp4", size="320x240", frames=40, codec=("-c:v", "libx264")):
    """A test card encoded by Debian's ffmpeg (skips without it); ``codec``: its arguments."""
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        pytest.skip("needs Debian's ffmpeg (.ci/run installs it)")
    path = tmp_path / name
    subprocess.run(
        [ffmpeg, "-v", "error", "-y", "-f", "lavfi", "-i", f"testsrc2=size={size}:rate=25"]
        + ["-frames:v", str(frames), *codec, "-g", "10", str(path)],
        check=True,
    )
    return path


def _rotated(tmp_path):
    """An H.264 file whose frames are to be shown turned a quarter (a phone held upright)."""
    plain = _encoded(tmp_path, "plain.mp4", frames=10)
    path = tmp_path / "rotated.mp4"
    subprocess.run(
        ["ffmpeg", "-v", "error", "-y", "-i", str(plain), "-c", "copy"]
        + ["-metadata:s:v:0", "rotate=90", str(path)],
        check=True,
    )
    return path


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


FILES = {
    "h264": ("-c:v", "libx264", "-pix_fmt", "yuv420p"),  # with B-frames
    "h264-full-range": ("-c:v", "libx264", "-pix_fmt", "yuvj420p"),
    "hevc-10-bit": ("-c:v", "libx265", "-pix_fmt", "yuv420p10le", "-x265-params", "log-level=0"),
}
CONTAINERS = {"h264-mov": "mov", "h264-mkv": "mkv"}  # the rest MP4
FILES |= {"h264-mov": FILES["h264"], "h264-mkv": FILES["h264"]}


@needs_pyav
@pytest.mark.parametrize("kind", ["simulator", *FILES, "rotated"])
def test_both_decoders_give_the_same_frames_and_times(tiny_flight, tmp_path, kind):
    """PyAV and OpenCV's reader run the same FFmpeg decoders and colour conversion: every
    whole frame to the bit, and every time, on the simulator's MPEG-4 file, on H.264 (with
    B-frames, and in full range; in MP4, MOV and Matroska), on 10-bit HEVC (a drone's
    high-quality mode), and on a file whose frames are stored turned (PyAV hands it to
    OpenCV's reader, which turns them)."""
    if kind == "simulator":
        path = tiny_flight[0] / "flight.mp4"
    elif kind == "rotated":
        path = _rotated(tmp_path)
    else:
        path = _encoded(tmp_path, f"{kind}.{CONTAINERS.get(kind, 'mp4')}", codec=FILES[kind])
    v = VideoFile(path, decoder="pyav")
    a = list(v.frames())
    b = list(VideoFile(path, decoder="opencv").frames())
    assert [k for k, _, _ in a] == [k for k, _, _ in b] == list(range(len(b)))
    np.testing.assert_allclose([t for _, t, _ in a], [t for _, t, _ in b], atol=1e-9)
    assert all(np.array_equal(fa, fb) for (_, _, fa), (_, _, fb) in zip(a, b, strict=True))
    assert a[0][2].shape == (v.info.height, v.info.width, 3)
    if kind == "rotated":
        assert (v.info.width, v.info.height) == (240, 320)


@needs_pyav
@pytest.mark.parametrize("kind", ["simulator", "h264"])
def test_pyav_seeks_to_the_asked_frame(tiny_flight, tmp_path, kind):
    """In a file of constant frame rate PyAV seeks to the key frame before the asked one and
    decodes on: the asked frames, their times and pixels, as read from the start."""
    if kind == "simulator":
        path = tiny_flight[0] / "flight.mp4"
    else:
        path = _encoded(tmp_path, codec=FILES["h264"], frames=60)
    v = VideoFile(path, decoder="pyav")
    whole = {k: (t, f) for k, t, f in v.frames()}
    for start, stop, stride in [(1, 4, 1), (13, 14, 1), (37, 55, 4), (len(whole) - 2, None, 1)]:
        got = list(v.frames(start=start, stop=stop, stride=stride))
        assert [k for k, _, _ in got] == list(range(start, stop or len(whole), stride))
        for k, t, f in got:
            assert t == pytest.approx(whole[k][0], abs=1e-9) and np.array_equal(f, whole[k][1])
        assert not v.undecodable


@needs_pyav
def test_a_reduced_frame_is_the_block_mean_of_the_whole_one(tiny_flight, tmp_path):
    """From PyAV a reduced frame is scaled from the decoder's planes, never made whole. On
    the simulator's frames it is the whole frame's block mean within two levels on average
    (1.2-1.7 measured; 270 rows do not divide by 4 or 8); on a test card of hard colour edges
    within a level in grey, and in colour by up to 5.4 on average (the colour planes have
    half the resolution, and such edges differ most)."""
    cases = [
        (tiny_flight[0] / "flight.mp4", 2.0, 1.6),
        (_encoded(tmp_path, size="640x360"), 6.0, 1.0),
    ]
    for path, colour_tol, grey_tol in cases:
        for _, _, fr in VideoFile(path, decoder="pyav").decoded(stop=3):
            h, w = fr.height, fr.width
            for n in (2, 4, 8):
                fresh = fr.uncached()
                red = fresh.reduced(n)
                assert red.shape == (h // n, w // n, 3) and red.dtype == np.uint8
                assert fresh.reduced(n) is red  # made once
                ref = DecodedFrame(fresh.bgr()).reduced(n)
                assert np.array_equal(ref, shrink(fresh.bgr(), (w // n, h // n)))
                assert np.abs(red.astype(int) - ref).mean() < colour_tol
                grey = [cv2.cvtColor(x, cv2.COLOR_BGR2GRAY).astype(int) for x in (red, ref)]
                assert np.abs(grey[0] - grey[1]).mean() < grey_tol
            assert fr.reduced(1) is fr.bgr()


def test_decoder_choice(tiny_flight, monkeypatch):
    path = tiny_flight[0] / "flight.mp4"
    assert not VideoFile(path, decoder="opencv").uses_pyav()
    with pytest.raises(ValueError, match="decoder"):
        VideoFile(path, decoder="gstreamer")  # type: ignore[arg-type]
    monkeypatch.setattr(source, "pyav_available", lambda: False)
    v = VideoFile(path)
    assert not v.uses_pyav()
    assert len(list(v.frames(stop=3))) == 3  # OpenCV's reader stands in
    with pytest.raises(VideoError, match="flight.mp4.*PyAV"):
        VideoFile(path, decoder="pyav")


@pytest.mark.parametrize("decoder", DECODERS)
def test_damaged_stretch_is_skipped(tiny_flight, tmp_path, decoder):
    data = bytearray((tiny_flight[0] / "flight.mp4").read_bytes())
    start = data.find(b"mdat") + int(0.45 * (len(data) - data.find(b"mdat")))
    n = len(data) // 12
    data[start : start + n] = np.random.default_rng(1).integers(0, 256, n, np.uint8).tobytes()
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(bytes(data))
    v = VideoFile(bad, decoder=decoder)
    got = list(v.frames())
    ks = [k for k, _, _ in got]
    assert v.undecodable and ks[-1] == v.info.frame_count - 1
    assert len(ks) + len(v.undecodable) == v.info.frame_count
    assert not set(ks) & set(v.undecodable)
    # past the damage each frame keeps its own time and pixels
    clean = {k: (t, f) for k, t, f in VideoFile(tiny_flight[0] / "flight.mp4").frames()}
    k, t, f = got[-1]
    assert t == pytest.approx(clean[k][0]) and np.array_equal(f, clean[k][1])


def test_not_a_video(tmp_path):
    p = tmp_path / "x.mp4"
    p.write_bytes(b"definitely not a video" * 100)
    with pytest.raises(VideoError, match="x.mp4"):
        probe_video(p)


@pytest.mark.parametrize("decoder", DECODERS)
def test_variable_frame_rate_gets_its_presentation_times(tmp_path, decoder):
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
    v = VideoFile(path, decoder=decoder)
    got = np.array([t for _, t, _ in v.frames()])
    n = np.arange(len(got))
    assert len(got) == 60
    np.testing.assert_allclose(got, 0.04 * (n + n // 10), atol=1e-6)
    assert not np.allclose(got, n / v.info.fps, atol=0.01)  # index / fps would be wrong
    # a seek lands on the asked frame with its own time
    k, t, _ = next(iter(v.frames(start=35, stop=36)))
    assert k == 35 and t == pytest.approx(0.04 * (35 + 3), abs=1e-6)

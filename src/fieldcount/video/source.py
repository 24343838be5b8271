"""Video files as a stream of frames with their times (bounded memory for any length).

A frame's time is its presentation timestamp in seconds from the stream's start, so a
variable-frame-rate file (phones, some drone recorders, a dropped-frame recording) gets its
true frame times, not ``k / fps``; with a sync (``video_start_utc``) that becomes UTC on the
vehicle clock. A stream without usable timestamps falls back to ``k / fps``.

Two decoders, the same FFmpeg underneath: PyAV (where installed) reads a file, and a frame is
made into BGR only as its user asks, whole or already averaged down (:class:`DecodedFrame`): a
4K frame the pipeline uses at 480x270 is never made whole, which was most of the frame work at
4K. OpenCV's reader stands in where PyAV is missing, and reads the files PyAV cannot give as
it would: frames stored turned, and seeks in a variable-frame-rate file. Whole frames are the
same pixels from both (H.264, MPEG-4 and 10-bit HEVC files checked to the bit, ``tests/video``).
"""

from __future__ import annotations

import heapq
import math
import os
import queue
import threading
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

# FFmpeg's own messages about a damaged stream would flood stderr; damage is counted instead
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from ..errors import InputFileError, VideoError
from .resample import shrink

__all__ = ["VideoInfo", "VideoFile", "DecodedFrame", "Decoder", "probe_video", "pyav_available"]

# "auto": PyAV where installed (but for the files ``VideoFile._decode_av`` names), OpenCV otherwise
Decoder = Literal["auto", "pyav", "opencv"]


def pyav_available() -> bool:
    """Whether PyAV (``av``) can be imported."""
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


class DecodedFrame:
    """One decoded frame, made into BGR uint8 only when asked: :meth:`bgr` the whole frame,
    :meth:`reduced` it averaged over blocks of n x n pixels; each made once. From PyAV the
    reduced copy is scaled from the decoder's YUV planes by FFmpeg's area filter (2.5 ms for
    a 4K frame to 480x270 on one core, against 15 ms to make it whole and 9 ms more to
    shrink that, measured); it is the whole frame's block mean within 0.8-1.7 levels on
    average on the simulator's frames (more in colour at hard colour edges, where the colour
    planes have half the resolution; ``tests/video``)."""

    __slots__ = ("width", "height", "_bgr", "_av", "_reduced")

    def __init__(self, bgr: np.ndarray | None = None, av_frame: Any = None):
        if bgr is None and av_frame is None:
            raise ValueError("a DecodedFrame needs pixels or a decoder's frame")
        self._bgr = bgr
        self._av = av_frame
        self._reduced: dict[int, np.ndarray] = {}
        if bgr is not None:
            self.height, self.width = int(bgr.shape[0]), int(bgr.shape[1])
        else:
            self.width, self.height = int(av_frame.width), int(av_frame.height)

    def uncached(self) -> DecodedFrame:
        """The same decoded frame without the conversions made so far (a bench's passes)."""
        return DecodedFrame(self._bgr if self._av is None else None, self._av)

    def bgr(self) -> np.ndarray:
        """The whole frame (H, W, 3) BGR uint8."""
        if self._bgr is None:
            # OpenCV's reader converts with bicubic chroma: the same pixels (a 10-bit file
            # differed by up to 114 levels with PyAV's default, bilinear)
            self._bgr = self._av.reformat(format="bgr24", interpolation="BICUBIC").to_ndarray()
        return self._bgr

    def reduced(self, n: int) -> np.ndarray:
        """The frame averaged over n x n blocks: (H // n, W // n, 3) BGR uint8."""
        if n <= 1:
            return self.bgr()
        got = self._reduced.get(n)
        if got is None:
            size = (self.width // n, self.height // n)
            if self._av is not None and self._bgr is None:
                got = self._av.reformat(
                    width=size[0], height=size[1], format="bgr24", interpolation="AREA"
                ).to_ndarray()
            else:
                got = shrink(self.bgr(), size)
            self._reduced[n] = got
        return got


@dataclass(frozen=True)
class VideoInfo:
    """A video file's facts: size, frame rate, frame count, duration and codec."""

    path: str
    width: int
    height: int
    fps: float
    frame_count: int
    codec: str

    @property
    def duration_s(self) -> float:
        return self.frame_count / self.fps if self.fps > 0 else 0.0


def _open(path: Path) -> cv2.VideoCapture:
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    if path.is_dir():
        raise InputFileError(f"{path}: is a directory, expected a video file")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise VideoError(f"{path}: not a video OpenCV can decode")
    return cap


def probe_video(path: str | Path) -> VideoInfo:
    """The ``VideoInfo`` of a file, or a ``VideoError`` naming it."""
    p = Path(path)
    cap = _open(p)
    try:
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cc = int(cap.get(cv2.CAP_PROP_FOURCC))
        codec = "".join(chr((cc >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00")
        if w <= 0 or h <= 0 or not cap.read()[0]:
            raise VideoError(f"{p}: no decodable frame")
        if not np.isfinite(fps) or fps <= 0:
            raise VideoError(f"{p}: the file states no frame rate")
        return VideoInfo(str(p), w, h, fps, n, codec)
    finally:
        cap.release()


def _needs_turning(fr: Any, info: VideoInfo) -> bool:
    """Whether a PyAV frame is stored turned from how the file says to show it (a display
    matrix: phones held upright), or is not of the probed size; PyAV does not turn it."""
    return bool(getattr(fr, "rotation", 0)) or (fr.width, fr.height) != (info.width, info.height)


class VideoFile:
    """Iterate a video's frames: ``for k, t_s, frame in VideoFile(path).frames(...)``, or
    ``decoded(...)`` for frames made into pixels only as asked (:class:`DecodedFrame`)."""

    def __init__(self, path: str | Path, info: VideoInfo | None = None, decoder: Decoder = "auto"):
        # ``info``: the file's probe already made (a 4K probe decodes a frame: 0.5-0.6 s measured)
        self.info = info if info is not None else probe_video(path)
        self.path = Path(path)
        self.undecodable: list[int] = []
        if decoder not in ("auto", "pyav", "opencv"):
            raise ValueError(f"decoder must be auto, pyav or opencv, got {decoder!r}")
        if decoder == "pyav" and not pyav_available():
            raise VideoError(f"{self.path}: the pyav decoder was asked for; PyAV is not installed")
        self.decoder = decoder

    def uses_pyav(self) -> bool:
        """Whether the frames go through PyAV (but for the files ``_decode_av`` names)."""
        if self.decoder == "opencv":
            return False
        return self.decoder == "pyav" or pyav_available()

    def frames(
        self,
        start: int = 0,
        stop: int | None = None,
        stride: int = 1,
        max_bad_run: int = 250,
        prefetch: int = 3,
    ) -> Generator[tuple[int, float, np.ndarray], None, None]:
        """Frames ``start, start + stride, ...`` below ``stop``: (index in presentation
        order, presentation time in seconds from the stream's start, BGR uint8 image); see
        :meth:`decoded`."""
        for k, t_s, frame in self.decoded(start, stop, stride, max_bad_run, prefetch):
            yield k, t_s, frame.bgr()

    def decoded(
        self,
        start: int = 0,
        stop: int | None = None,
        stride: int = 1,
        max_bad_run: int = 250,
        prefetch: int = 3,
    ) -> Generator[tuple[int, float, DecodedFrame], None, None]:
        """Frames ``start, start + stride, ...`` below ``stop``: (index in presentation order,
        presentation time in seconds from the stream's start, the frame). A frame that fails
        to decode (or that the decoder marks corrupt) is skipped and listed in
        ``undecodable``; OpenCV's reader seeks on past a damaged stretch; either reader gives
        up after ``max_bad_run`` bad frames in a row (the end of a truncated file). With
        ``prefetch`` > 0 a reader thread decodes up to that many frames ahead (the decoders
        release the GIL, so decoding overlaps the caller's work on another core)."""
        self.undecodable = []
        gen: Generator[tuple[int, float, DecodedFrame], None, None]
        if self.uses_pyav():
            gen = self._decode_av(start, stop, stride, max_bad_run)
        else:
            gen = self._decode(start, stop, stride, max_bad_run)
        if prefetch <= 0:
            yield from gen
            return
        q: queue.Queue = queue.Queue(maxsize=prefetch)
        done = object()
        halt = threading.Event()

        def reader() -> None:
            try:
                for item in gen:
                    while not halt.is_set():
                        try:
                            q.put(item, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    if halt.is_set():
                        break
            except BaseException as exc:  # handed to the consumer, raised there
                q.put(exc)
                return
            finally:
                gen.close()
            q.put(done)

        th = threading.Thread(target=reader, name="fieldcount-decode", daemon=True)
        th.start()
        try:
            while True:
                item = q.get()
                if item is done:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item
        finally:
            halt.set()
            while th.is_alive():  # unblock a reader waiting on a full queue
                try:
                    q.get_nowait()
                except queue.Empty:
                    th.join(0.05)

    def _decode_av(
        self, start: int, stop: int | None, stride: int, max_bad_run: int
    ) -> Generator[tuple[int, float, DecodedFrame], None, None]:
        """PyAV (see ``_av_frames``); where it cannot give the frames as OpenCV's reader
        would (frames stored turned; a seek in a variable-frame-rate file, or in one without
        timestamps) OpenCV's reader does, before any frame is given."""
        handed_over = yield from self._av_frames(start, stop, stride, max_bad_run)
        if handed_over:
            yield from self._decode(start, stop, stride, max_bad_run)

    def _av_frames(
        self, start: int, stop: int | None, stride: int, max_bad_run: int
    ) -> Generator[tuple[int, float, DecodedFrame], None, bool]:
        """PyAV; returns True, having given no frame, where OpenCV's reader must read instead.

        From the first frame, the index of a frame is its place in presentation order among
        the stream's packets: a packet whose frame never comes out (a decoding error, or a
        frame marked corrupt) is found as the frames after it come out, by its timestamp, and
        listed as undecodable; a stream without packet timestamps counts the frames that come
        out. From a later frame (a file of constant frame rate only: its timestamps are
        index / fps) the reader seeks to the key frame at or before it and decodes on, and a
        frame's index is its time times the frame rate."""
        import av

        n = self.info.frame_count
        end = stop if stop is not None else (n if n > 0 else None)
        try:
            container = av.open(str(self.path))
            # FFmpeg's best video stream, as OpenCV's reader takes (not a cover picture)
            stream: Any = container.streams.best("video")
            if stream is None:
                raise IndexError("no video stream")
        except (av.FFmpegError, IndexError) as exc:
            raise VideoError(f"{self.path}: not a video PyAV can decode ({exc})") from None
        try:
            # frame threads, FFmpeg's count (2 threads and the default alternately on this
            # 2-core machine: the default 5 % faster at 4K, within the spread at 1080p)
            stream.thread_type = "AUTO"
            tb = float(stream.time_base) if stream.time_base else 0.0
            t0_pts = stream.start_time or 0
            rate = stream.average_rate
            seeking = start > 0
            if seeking:
                if not (tb > 0 and rate and rate == stream.base_rate):
                    return True  # variable frame rate: an index is not a time
                fps_stream = float(rate)
                container.seek(t0_pts + int(start / fps_stream / tb), stream=stream, backward=True)
            pending: list[int] = []  # timestamps of packets sent whose frames have not come out
            k = start
            bad_run = 0
            first = True
            t_prev = -math.inf

            def lost() -> bool:  # one frame lost at index k; True: give up (a dead stream)
                nonlocal k, bad_run
                self.undecodable.append(k)
                k += 1
                bad_run += 1
                return bad_run >= max_bad_run

            def packets() -> Generator[Any, None, None]:
                it = container.demux(stream)
                while True:
                    try:
                        yield next(it)  # the last, empty, packet flushes the decoder
                    except StopIteration:
                        return
                    except av.FFmpegError:  # a damaged container: what was read is decoded
                        yield None
                        return

            for packet in packets():
                if packet is not None and packet.size and packet.pts is not None and not seeking:
                    heapq.heappush(pending, packet.pts)
                try:
                    out = packet.decode() if packet is not None else stream.codec_context.decode()
                except av.FFmpegError:  # a damaged packet: its frame is missed below
                    out = []
                for fr in out:
                    pts = fr.pts
                    if first:
                        if _needs_turning(fr, self.info) or (seeking and pts is None):
                            return True
                        first = False
                    if seeking:
                        if pts is None:
                            continue
                        at = round((pts - t0_pts) * tb * fps_stream)
                        if at < k:  # before the asked frame (decoded from the key frame)
                            continue
                        while k < at:  # frames between that never came
                            if (end is not None and k >= end) or lost():
                                return False
                    elif pts is not None:
                        while pending and pending[0] < pts:  # frames before this one never came
                            heapq.heappop(pending)
                            if (end is not None and k >= end) or lost():
                                return False
                        if pending and pending[0] == pts:
                            heapq.heappop(pending)
                    if end is not None and k >= end:
                        return False
                    if fr.is_corrupt:
                        if lost():
                            return False
                        continue
                    t = (pts - t0_pts) * tb if pts is not None and tb > 0 else math.nan
                    t = t_prev = self._rising(t, k, t_prev)
                    bad_run = 0
                    if (k - start) % stride == 0:
                        yield k, t, DecodedFrame(av_frame=fr)
                    k += 1
            while pending and (end is None or k < end):  # the last frames never came
                heapq.heappop(pending)
                self.undecodable.append(k)
                k += 1
        finally:
            container.close()
        return False

    def _decode(
        self, start: int, stop: int | None, stride: int, max_bad_run: int
    ) -> Generator[tuple[int, float, DecodedFrame], None, None]:
        n = self.info.frame_count
        end = stop if stop is not None else (n if n > 0 else None)
        cap = _open(self.path)
        try:
            if start > 0:
                cap.set(cv2.CAP_PROP_POS_FRAMES, start)
            k = start
            bad_run = 0
            t_prev = -math.inf
            while end is None or k < end:
                ok = cap.grab()
                if not ok:
                    if n <= 0 or k >= n - 1 or bad_run >= max_bad_run:
                        return
                    bad_run += 1
                    self.undecodable.append(k)
                    k += 1
                    cap.set(cv2.CAP_PROP_POS_FRAMES, k)  # resynchronise past the damage
                    continue
                t_s = self._time_of(cap, k, t_prev)
                t_prev = t_s
                if (k - start) % stride == 0:
                    ok, frame = cap.retrieve()
                    if ok and frame is not None:
                        bad_run = 0
                        yield k, t_s, DecodedFrame(frame)
                    else:
                        bad_run += 1
                        self.undecodable.append(k)
                else:
                    bad_run = 0
                k += 1
        finally:
            cap.release()

    def _time_of(self, cap: cv2.VideoCapture, k: int, t_prev: float) -> float:
        """The grabbed frame's presentation time (s from the stream's start), see ``_rising``."""
        return self._rising(cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0, k, t_prev)

    def _rising(self, t: float, k: int, t_prev: float) -> float:
        """Frame ``k``'s time ``t`` (s from the stream's start) where it is one and rises past
        the frame before's; else one nominal frame after that (or ``k / fps``)."""
        if math.isfinite(t) and t > t_prev and (t > 0 or k == 0):
            return t
        return t_prev + 1.0 / self.info.fps if math.isfinite(t_prev) else k / self.info.fps

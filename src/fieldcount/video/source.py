"""Video files as a stream of frames with their times (bounded memory for any length).

A frame's time is its presentation timestamp in seconds from the stream's start, so a
variable-frame-rate file (phones, some drone recorders, a dropped-frame recording) gets its
true frame times, not ``k / fps``; with a sync (``video_start_utc``) that becomes UTC on the
vehicle clock. A stream without usable timestamps falls back to ``k / fps``.
"""

from __future__ import annotations

import math
import os
import queue
import threading
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path

# FFmpeg's own messages about a damaged stream would flood stderr; damage is counted instead
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from ..errors import InputFileError, VideoError

__all__ = ["VideoInfo", "VideoFile", "probe_video"]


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


class VideoFile:
    """Iterate a video's frames: ``for k, t_s, frame in VideoFile(path).frames(...)``."""

    def __init__(self, path: str | Path, info: VideoInfo | None = None):
        # ``info``: the file's probe already made (a 4K probe decodes a frame: 0.5-0.6 s measured)
        self.info = info if info is not None else probe_video(path)
        self.path = Path(path)
        self.undecodable: list[int] = []

    def frames(
        self,
        start: int = 0,
        stop: int | None = None,
        stride: int = 1,
        max_bad_run: int = 250,
        prefetch: int = 3,
    ) -> Generator[tuple[int, float, np.ndarray], None, None]:
        """Frames ``start, start + stride, ...`` below ``stop``: (index in decoding order,
        presentation time in seconds from the stream's start, BGR uint8 image). A frame that
        fails to decode is skipped and listed in ``undecodable``; past a damaged stretch the
        reader seeks on to the next frame that decodes, and gives up after ``max_bad_run`` bad
        frames in a row (the end of a truncated file). With ``prefetch`` > 0 a reader thread
        decodes up to that many frames ahead (the decoder releases the GIL, so decoding
        overlaps the caller's work on another core)."""
        self.undecodable = []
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

    def _decode(
        self, start: int, stop: int | None, stride: int, max_bad_run: int
    ) -> Generator[tuple[int, float, np.ndarray], None, None]:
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
                        yield k, t_s, frame
                    else:
                        bad_run += 1
                        self.undecodable.append(k)
                else:
                    bad_run = 0
                k += 1
        finally:
            cap.release()

    def _time_of(self, cap: cv2.VideoCapture, k: int, t_prev: float) -> float:
        """The grabbed frame's presentation time (s from the stream's start); where the
        stream has none that rises, one nominal frame after the last (or ``k / fps``)."""
        t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        if math.isfinite(t) and t > t_prev and (t > 0 or k == 0):
            return t
        return t_prev + 1.0 / self.info.fps if math.isfinite(t_prev) else k / self.info.fps

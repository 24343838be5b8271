"""Live frames: a camera device, a network stream (RTSP/UDP/HTTP through OpenCV's FFmpeg
backend) or a file played at its own frame rate, into a bounded queue.

Each frame is stamped on this computer's clock when it arrives. When the consumer falls
behind, the oldest queued frame is dropped and counted, so latency stays bounded instead of
growing. A stream that stops delivering is reopened (a camera unplugged and plugged back, a
radio link that drops); a file ends the stream at its end.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = ["LiveFrame", "LiveFrames", "ReplayFrames"]


@dataclass(frozen=True)
class LiveFrame:
    """Frame ``k`` (arrival order), its arrival time on this computer, and, for a file with a
    known start, its time on the vehicle clock."""

    k: int
    t_host: float
    image: np.ndarray
    t_vehicle: float | None = None


def due_utc(video_start_utc: float, k: int, fps: float, lead_s: float) -> float:
    """The vehicle time (UTC) at which a recorded video's frame ``k`` is released: its own
    time plus ``lead_s``, so the telemetry after it has arrived."""
    return video_start_utc + k / fps + lead_s


class LiveFrames(threading.Thread):
    """The frame reader thread. ``source``: a device number, a URL or a file path.

    ``realtime`` plays a file at its frame rate; with ``video_start_utc`` and ``vehicle_now``
    (a callable giving the newest vehicle UTC heard on the link, or None) a file's frame k is
    released once the telemetry has passed ``video_start_utc + k / fps`` by ``lead_s``, so a
    recorded video plays in step with a telemetry replay, however that replay's pace drifts.
    """

    def __init__(
        self,
        source: str | int,
        *,
        queue_size: int = 4,
        realtime: bool = False,
        video_start_utc: float | None = None,
        vehicle_now: Callable[[], float | None] | None = None,
        reconnect_s: float = 1.0,
        lead_s: float = 0.15,
        open_timeout_s: float = 10.0,
        read_timeout_s: float = 3.0,
    ):
        super().__init__(name="fieldcount-frames", daemon=True)
        self.source = source
        self.is_file = isinstance(source, str) and Path(source).exists()
        self.realtime = realtime
        self.video_start_utc = video_start_utc
        self.vehicle_now = vehicle_now
        self.lead_s = lead_s
        self.reconnect_s = reconnect_s
        self.open_timeout_s = open_timeout_s
        self.read_timeout_s = read_timeout_s
        self.q: queue.Queue[LiveFrame] = queue.Queue(maxsize=queue_size)
        self.dropped = 0
        self.received = 0
        self.losses = 0
        self.state = "starting"
        self.fps: float | None = None
        self.size: tuple[int, int] | None = None
        self.ended = threading.Event()
        self._halt = threading.Event()

    def stop(self) -> None:
        """Stop reading."""
        self._halt.set()

    def _open(self) -> cv2.VideoCapture | None:
        src = self.source
        if isinstance(src, str) and src.isdigit():
            src = int(src)
        if isinstance(src, int):
            cap = cv2.VideoCapture(src)
        else:  # a stream that goes quiet must end a read, or a lost link would hang us
            params = [
                cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
                int(self.open_timeout_s * 1000),
                cv2.CAP_PROP_READ_TIMEOUT_MSEC,
                int(self.read_timeout_s * 1000),
            ]
            cap = cv2.VideoCapture(str(src), cv2.CAP_FFMPEG, params)
        if not cap.isOpened():
            cap.release()
            return None
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and 1.0 <= fps <= 240.0 else 25.0
        return cap

    def _wait_until(self, t_host: float) -> bool:
        while not self._halt.is_set():
            dt = t_host - time.time()
            if dt <= 0:
                return True
            time.sleep(min(dt, 0.05))
        return False

    def _push(self, frame: LiveFrame) -> None:
        while True:
            try:
                self.q.put_nowait(frame)
                return
            except queue.Full:
                try:
                    self.q.get_nowait()  # the consumer is behind: the oldest frame goes
                    self.dropped += 1
                except queue.Empty:
                    pass

    def run(self) -> None:
        """The reader thread: frames into ``q`` until the end or ``stop``."""
        k = 0
        while not self._halt.is_set():
            cap = self._open()
            if cap is None:
                if self.is_file:
                    self.state = "failed"
                    break
                self.state = "lost"
                self._halt.wait(self.reconnect_s)
                continue
            self.state = "streaming"
            fps = self.fps or 25.0  # set by _open
            t0, k_file = time.time(), 0
            while not self._halt.is_set():
                if self.is_file and self.realtime:
                    if self.video_start_utc is not None and self.vehicle_now is not None:
                        due = due_utc(self.video_start_utc, k_file, fps, self.lead_s)
                        while not self._halt.is_set():  # in step with the telemetry
                            v = self.vehicle_now()
                            if v is not None and v >= due:
                                break
                            self._halt.wait(0.01)
                        if self._halt.is_set():
                            break
                    elif not self._wait_until(t0 + k_file / fps):
                        break
                ok, img = cap.read()
                if not ok or img is None:
                    break
                now = time.time()
                self.size = (img.shape[1], img.shape[0])
                t_v = None
                if self.is_file and self.video_start_utc is not None:
                    t_v = self.video_start_utc + k_file / fps
                self._push(LiveFrame(k, now, img, t_v))
                self.received += 1
                k += 1
                k_file += 1
            cap.release()
            if self.is_file or self._halt.is_set():
                break
            self.losses += 1
            self.state = "lost"
            self._halt.wait(self.reconnect_s)
        if self.state != "failed":
            self.state = "ended"
        self.ended.set()


class ReplayFrames:
    """A video file released in step with the telemetry on any clock, without a thread: each
    time the clock moves (``ManualClock.on_advance``), the frames whose ``due_utc`` the vehicle
    clock has passed go into ``q`` (the oldest dropped when full), stamped with the host time.
    The frame source of a live run replayed on a manual clock (the tests)."""

    def __init__(
        self,
        path: str | Path,
        video_start_utc: float,
        vehicle_now: Callable[[], float | None],
        *,
        queue_size: int = 4,
        lead_s: float = 0.15,
    ) -> None:
        self.path = str(path)
        self.video_start_utc = video_start_utc
        self.vehicle_now = vehicle_now
        self.lead_s = lead_s
        self.q: queue.Queue[LiveFrame] = queue.Queue(maxsize=queue_size)
        self.ended = threading.Event()
        self.state = "connecting"
        self.received = self.dropped = self.losses = 0
        self.fps: float | None = None
        self._cap: cv2.VideoCapture | None = None

    def start(self) -> None:
        """Open the file (``state`` 'failed' and ``ended`` set when it cannot be)."""
        cap = cv2.VideoCapture(self.path)
        if not cap.isOpened():
            self.state = "failed"
            self.ended.set()
            return
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and 1.0 <= fps <= 240.0 else 25.0
        self._cap = cap
        self.state = "streaming"

    def tick(self, t_host: float) -> None:
        """Release the frames that are due (call whenever the clock moves)."""
        if self._cap is None or self.fps is None:
            return
        v = self.vehicle_now()
        while v is not None and v >= due_utc(
            self.video_start_utc, self.received, self.fps, self.lead_s
        ):
            ok, img = self._cap.read()
            if not ok or img is None:
                self.stop()
                return
            t_v = self.video_start_utc + self.received / self.fps
            frame = LiveFrame(self.received, t_host, img, t_v)
            if self.q.full():
                self.q.get_nowait()  # the consumer is behind: the oldest frame goes
                self.dropped += 1
            self.q.put_nowait(frame)
            self.received += 1

    def stop(self) -> None:
        """The end of the replay: the file closed, ``ended`` set."""
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        if self.state != "failed":
            self.state = "ended"
        self.ended.set()

    def join(self, timeout: float | None = None) -> None:
        """Nothing to wait for (no thread)."""
        pass

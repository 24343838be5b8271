"""Live mode: MAVLink telemetry and a camera stream in, trees geotagged while flying.

Threads: ``LiveLink`` receives and records the telemetry, ``LiveFrames`` reads the camera into
a bounded queue (dropping the oldest frame when processing falls behind), the status server
answers on loopback, and the caller's thread runs the same per-frame stages as post-flight
processing (``FrameProcessor``). Each frame is put on the vehicle clock (its arrival time minus
the estimated host-vehicle offset, less the camera's latency; or, for a file with a known
start, its own time) and waits, up to ``max_wait_s``, for telemetry after it so that its pose
is interpolated, never extrapolated.

Outputs while flying, in ``out``: ``telemetry.tlog`` (every packet of the vehicle, append-only),
``observations.csv`` and ``frames.csv`` (append-only, flushed as they grow: nothing is lost on a
crash), ``trees.geojson`` and ``summary.json`` rewritten atomically every ``publish_s``. The
tree count (and the missing trees, when a planting grid is found) goes back to the ground
station as NAMED_VALUE_INT "TREES"/"MISSING", with a STATUSTEXT now and then. On the end of the
stream, SIGINT or SIGTERM, the full post-flight outputs are written from the same data.
"""

from __future__ import annotations

import contextlib
import queue
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Literal, Protocol

import numpy as np

from ..config import CameraConfig, Settings, load_camera
from ..errors import FieldcountError, GeometryError, InputFileError
from ..export.summary import RunSummary
from ..frames.processor import FrameProcessor, TrackedVideo
from ..geo.camera import Camera, footprint_polygon
from ..pipeline import PreparedFlight, finish_flight
from ..sync import SyncResult
from ..telemetry.live import LinkStats, LiveClock, LiveLink
from ..telemetry.tlog import scan_tlog, trajectory_from_scan
from ..telemetry.trajectory import Trajectory
from ..timeutil import SYSTEM_CLOCK, Clock, parse_utc
from ..video.live import LiveFrame, LiveFrames
from ..video.source import VideoInfo
from .journal import Journal
from .publish import Count, Publisher
from .status import LinkStatus, LiveStatus, StatusServer

__all__ = ["FrameSource", "LiveOptions", "LiveSession", "TelemetrySource", "run_live"]


# the telemetry is "silent" on the status page after this long without a packet
SILENT_AFTER_S = 2.0
# the frames per second on the status page: those processed over this last stretch
FPS_WINDOW_S = 5.0
# the last count goes out on the link before it closes
LAST_SEND_S = 0.3
# how long the end waits for the frame and link threads
JOIN_S = 5.0
# a frame's wait for telemetry after it polls this often
POLL_S = 0.02
# the main loop's wait for a frame before it checks for the end
FRAME_WAIT_S = 0.2

State = Literal["created", "running", "finishing", "done"]


class TelemetrySource(Protocol):
    """What a session needs of its MAVLink link (``LiveLink``)."""

    clock: LiveClock
    stats: LinkStats
    sysid: int | None
    home: tuple[float, float, float] | None

    def start(self) -> None:
        """Start receiving (a thread, or nothing for a fed link)."""
        ...

    def wait_ready(self, timeout: float = 10.0) -> None:
        """Until the link is open; a ``TelemetryError`` if it cannot be."""
        ...

    def stop(self) -> None:
        """Stop receiving."""
        ...

    def join(self, timeout: float | None = None) -> None:
        """Wait for the receiver to end."""
        ...

    def age_s(self, now: float | None = None) -> float | None:
        """Seconds since the vehicle's last packet (None: none yet)."""
        ...

    def trajectory(self, max_age_s: float = 0.25) -> Trajectory | None:
        """The poses of the recent window (None before a position and an attitude)."""
        ...

    def send_named_int(self, name: str, value: int) -> None:
        """Send a NAMED_VALUE_INT to the ground station."""
        ...

    def send_text(self, text: str) -> None:
        """Send a STATUSTEXT to the ground station."""
        ...


class FrameSource(Protocol):
    """What a session needs of its camera (``LiveFrames``)."""

    q: queue.Queue[LiveFrame]
    ended: threading.Event
    state: str
    received: int
    dropped: int
    losses: int
    fps: float | None

    def start(self) -> None:
        """Start delivering frames into ``q``."""
        ...

    def stop(self) -> None:
        """Stop delivering frames."""
        ...

    def join(self, timeout: float | None = None) -> None:
        """Wait for the reader to end."""
        ...


@dataclass(frozen=True)
class LiveOptions:
    """The settings of a live run: the MAVLink link, the camera stream and its camera, the output
    folder, the status server, and the timing of publishing and waiting."""

    mavlink: str
    video: str
    camera: str | Path | CameraConfig
    out_dir: str | Path
    settings: Settings = field(default_factory=Settings)
    realtime: bool = False
    video_start: str | None = None
    video_latency_s: float = 0.0
    sysid: int | None = None
    status_host: str = "127.0.0.1"
    status_port: int | None = 8765  # None: no status server; 0: any free port
    publish_s: float = 2.0
    max_wait_s: float = 1.0
    queue_size: int = 12  # about half a second of video: a publish pass does not drop frames
    duration_s: float | None = None
    statustext_s: float = 30.0


class LiveSession:
    """One live run (see module doc), a context manager with an explicit ``state``:
    ``created`` -> ``running`` (entered: link, status server and camera started) ->
    ``finishing`` (the stream ended, ``duration_s`` passed or ``stop()``) -> ``done`` (the
    post-flight outputs written, the threads stopped). ``run()`` does all of it.

    ``clock``, ``link`` and ``frames`` are injectable (a ``ManualClock`` and a replayed link
    and video run a whole session in one thread, without waiting: the tests).

    Example:
        >>> opt = LiveOptions("udpin:127.0.0.1:14550", "rtsp://cam/1", "camera.toml", "out")
        >>> summary = LiveSession(opt).run()  # doctest: +SKIP
    """

    def __init__(
        self,
        opt: LiveOptions,
        say: Callable[[str], None] | None = None,
        *,
        clock: Clock = SYSTEM_CLOCK,
        link: TelemetrySource | None = None,
        frames: FrameSource | None = None,
    ):
        self.opt = opt
        self.say = say or (lambda _m: None)
        self.clock = clock
        self.state: State = "created"
        self.out = Path(opt.out_dir)
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputFileError(
                f"{self.out}: cannot create the output folder ({exc.strerror})"
            ) from None
        self.cam_cfg = (
            opt.camera if isinstance(opt.camera, CameraConfig) else load_camera(opt.camera)
        )
        self.video_start_utc = (
            parse_utc(opt.video_start, what="--video-start") if (opt.video_start) else None
        )
        src = str(opt.video)
        if frames is None and "://" not in src and not src.isdigit() and not Path(src).exists():
            raise InputFileError(
                f"{src}: no such file (expected a camera number, a stream URL or a video file)"
            )
        self.link: TelemetrySource = link or LiveLink(
            opt.mavlink, self.out / "telemetry.tlog", sysid=opt.sysid, host_clock=clock
        )
        self.frames: FrameSource = frames or LiveFrames(
            opt.video,
            queue_size=opt.queue_size,
            realtime=opt.realtime,
            video_start_utc=self.video_start_utc,
            vehicle_now=self.link.clock.vehicle_now,
        )
        self.server: StatusServer | None = None
        self.fp: FrameProcessor | None = None
        self.cam: Camera | None = None
        self.journal = Journal(self.out)
        self.publisher = Publisher(self.out, self.link, opt.settings.survey)
        self._stop = threading.Event()
        self._t0 = clock.now()
        self._processed_times: list[float] = []
        self.trees = 0
        self.missing: int | None = None
        self.skipped: dict[str, int] = {}
        self.footprint_lonlat: list[list[float]] = []
        self.position_lonlat: list[float] | None = None
        self.first_frame_utc: float | None = None
        self._lock = threading.Lock()

    # -- life cycle --------------------------------------------------------------------------
    def __enter__(self) -> LiveSession:
        """Start the link, the status server and the camera; open the journal."""
        opt = self.opt
        self.link.start()
        self.link.wait_ready()
        if opt.status_port is not None:
            self.server = StatusServer(
                lambda: self.status().as_dict(), self.out, opt.status_host, opt.status_port
            )
            self.server.start()
            self.say(f"status: {self.server.url}")
        self.frames.start()
        self.journal.__enter__()
        self.state = "running"
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Stop the camera and close the journal (the outputs are ``finish``'s)."""
        self.frames.stop()
        self.journal.__exit__(exc_type, exc, tb)
        if exc is not None:
            self._stop_threads()

    def stop(self) -> None:
        """End the run after the frame in hand (SIGINT, SIGTERM, the caller)."""
        self._stop.set()

    def run(self) -> dict:
        """The whole run: start, frames until the end, the post-flight outputs; the summary."""
        with self:
            self.loop()
        return self.finish()

    # -- status ------------------------------------------------------------------------------
    def status(self) -> LiveStatus:
        """The run now (thread-safe: the status server asks from its own thread)."""
        now = self.clock.now()
        recent = [t for t in self._processed_times[-200:] if t > now - FPS_WINDOW_S]
        age = self.link.age_s(now)
        warnings = []
        if age is None:
            warnings.append("no telemetry yet: frames are not geotagged")
        elif age > SILENT_AFTER_S:
            warnings.append(f"telemetry silent for {age:.0f} s: frames are not geotagged")
        if self.frames.state in ("lost", "failed"):
            warnings.append(f"video {self.frames.state}")
        st = self.link.stats
        with self._lock:
            return LiveStatus(
                trees=self.trees,
                missing=self.missing,
                fps=len(recent) / FPS_WINDOW_S,
                frames_received=self.frames.received,
                frames_processed=len(self._processed_times),
                frames_dropped=self.frames.dropped,
                frames_skipped=dict(self.skipped),
                video_state=self.frames.state,
                video_losses=self.frames.losses,
                telemetry_age_s=age,
                link=LinkStatus(
                    url=self.opt.mavlink,
                    sysid=self.link.sysid,
                    packets=st.packets,
                    bad_data=st.bad_data,
                    foreign=st.foreign,
                    reboots=st.reboots,
                    sent=st.sent,
                    clock=self.link.clock.method,
                    host_minus_vehicle_s=self.link.clock.host_minus_vehicle_s,
                ),
                footprint_lonlat=self.footprint_lonlat,
                position_lonlat=self.position_lonlat,
                warnings=warnings,
                uptime_s=now - self._t0,
            )

    # -- the frames --------------------------------------------------------------------------
    def loop(self) -> None:
        """Process frames until the stream ends, ``duration_s`` passes or ``stop()``; publish
        the count every ``publish_s`` and say it to the ground station every
        ``statustext_s``."""
        opt, clock = self.opt, self.clock
        last_pub = last_text = clock.now()
        while not self._stop.is_set():
            if opt.duration_s is not None and clock.now() - self._t0 > opt.duration_s:
                break
            try:
                fr = clock.get(self.frames.q, FRAME_WAIT_S)
            except queue.Empty:
                if self.frames.ended.is_set() and self.frames.q.empty():
                    break
                continue
            status, n = self._process(fr)
            self.journal.frame(fr.k, fr.t_host, self._frame_time(fr), status, n)
            now = clock.now()
            if now - last_pub >= opt.publish_s:
                self.journal.flush()
                self._publish(final=False)
                last_pub = now
            if now - last_text >= opt.statustext_s:
                self.link.send_text(f"fieldcount: {self.trees} trees")
                last_text = now
        self.state = "finishing"

    def _frame_time(self, fr: LiveFrame) -> float | None:
        if fr.t_vehicle is not None:
            return fr.t_vehicle
        off = self.link.clock.host_minus_vehicle_s
        return None if off is None else fr.t_host - off - self.opt.video_latency_s

    def _skip(self, k: int, reason: str) -> tuple[str, int]:
        with self._lock:
            self.skipped[reason] = self.skipped.get(reason, 0) + 1
        if self.fp is not None:
            self.fp.skip(k, reason)
        return reason, 0

    def _wait(self, deadline: float, ready: Callable[[], bool]) -> None:
        """Poll until ``ready()``, the deadline (host clock) or ``stop()``."""
        while not ready() and self.clock.now() < deadline and not self._stop.is_set():
            self.clock.sleep(POLL_S)

    def _process(self, fr: LiveFrame) -> tuple[str, int]:
        opt = self.opt
        deadline = fr.t_host + opt.max_wait_s
        self._wait(deadline, lambda: self._frame_time(fr) is not None)
        t_v = self._frame_time(fr)
        if t_v is None:
            return self._skip(fr.k, "no_clock")
        traj = self.link.trajectory()

        fetched = False

        def after_frame() -> bool:  # telemetry past the frame: its pose is interpolated
            nonlocal traj, fetched
            if fetched:  # polled again: the newest window
                traj = self.link.trajectory(max_age_s=0.0)
            fetched = True
            age = self.link.age_s()
            past = traj is not None and min(traj.t_pos[-1], traj.t_att[-1]) >= t_v
            # while the telemetry is silent, waiting only drops frames
            return past or age is None or age >= opt.max_wait_s

        self._wait(deadline, after_frame)
        if traj is None:
            return self._skip(fr.k, "no_pose")
        if self.fp is None or self.cam is None:
            h, w = fr.image.shape[:2]
            cam = Camera.from_config(self.cam_cfg)
            self.cam = cam if (cam.width, cam.height) == (w, h) else cam.scaled(w, h)
            self.journal.local_frame = traj.frame
            self.fp = FrameProcessor(
                self.cam,
                self.frames.fps or 25.0,
                traj.frame,
                opt.settings,
                observers=(self.journal,),
            )
            self.first_frame_utc = t_v
        poses = traj.poses_at(np.array([t_v]), opt.settings.geolocation.max_pose_gap_s)
        if not poses.valid[0]:  # telemetry silent, or a gap: keep going, geotag nothing
            return self._skip(fr.k, "no_pose")
        n = self.fp.process(fr.k, t_v, fr.image, poses)
        self._processed_times.append(self.clock.now())
        self._where_now(self.fp.out, self.cam)
        return "ok", n

    def _where_now(self, tv: TrackedVideo, cam: Camera) -> None:
        """The newest frame's footprint and the vehicle's position, for the status page."""
        if not tv.frame_poses:
            return
        last = tv.frame_poses[-1]
        C, R, gz = last.C_enu, last.R_cam_to_enu, last.ground_z_m
        try:
            ring = np.asarray(footprint_polygon(C, R, cam, gz, per_side=2).exterior.coords)
            la, lo, _ = tv.local_frame.to_geodetic(np.column_stack([ring, np.zeros(len(ring))]))
            fp_ll = [[round(float(a), 8), round(float(b), 8)] for a, b in zip(lo, la, strict=True)]
        except GeometryError:
            fp_ll = []
        la, lo, _ = tv.local_frame.to_geodetic(C[None, :])
        with self._lock:
            self.footprint_lonlat = fp_ll
            self.position_lonlat = [round(float(lo[0]), 8), round(float(la[0]), 8)]

    def _publish(self, final: bool) -> None:
        """The trees so far (``trees.geojson``, ``summary.json``) and the count on the link."""
        if self.fp is None:
            self.publisher.status_only(self.status().as_dict())
            return

        def status(count: Count) -> dict:
            with self._lock:
                self.trees, self.missing = count.trees, count.missing
            return self.status().as_dict()

        self.publisher.publish(self.fp.result(), status, grid=not final)

    # -- the end -----------------------------------------------------------------------------
    def finish(self) -> dict:
        """Write the full post-flight outputs from the same data and stop the threads; the
        summary."""
        self.frames.join(JOIN_S)
        live_status = self.status().as_dict()
        try:
            return self._final_outputs(live_status)
        finally:
            self.clock.sleep(LAST_SEND_S)
            self._stop_threads()
            self.state = "done"

    def _stop_threads(self) -> None:
        self.link.stop()
        self.link.join(JOIN_S)
        if self.server is not None:
            self.server.stop()
            self.server = None

    def _final_outputs(self, live_status: dict) -> dict:
        if self.fp is None or self.cam is None or not self.fp.out.frame_poses:
            self._publish(final=True)
            self.say("live: no frame was geotagged; nothing more to write")
            return {"live": live_status}
        tv = self.fp.result()
        tv.compact_poses()  # the frames have stopped
        traj = self.link.trajectory(max_age_s=0.0)
        # the whole recorded log (the window may have moved on); a damaged record costs nothing:
        # the window's trajectory is still right
        with contextlib.suppress(FieldcountError):
            traj = trajectory_from_scan(
                scan_tlog(self.out / "telemetry.tlog"), self.link.sysid, home=self.link.home
            )
        if traj is None:
            raise GeometryError(f"{self.out}: frames were geotagged but no trajectory is left")
        w, h = self.cam.width, self.cam.height
        info = VideoInfo(
            str(self.opt.video), w, h, float(self.frames.fps or 25.0), self.frames.received, "live"
        )
        prep = PreparedFlight(
            str(self.opt.video),
            info,
            self.cam_cfg,
            self.cam,
            traj.facts_only(),  # the outputs read the log's facts, not its samples
            SyncResult(
                self.first_frame_utc or 0.0, "live", detail=f": clock {self.link.clock.method}"
            ),
            (),
            {},
        )
        del traj  # its samples: the outputs need only the facts

        def live_sections(summary: RunSummary) -> None:
            summary.extra["live"] = live_status
            summary.counts["frames_dropped"] = live_status["frames_dropped"]

        res = finish_flight(
            prep,
            tv,
            self.out,
            self.opt.settings,
            frames_s=self.clock.now() - self._t0,
            amend=live_sections,
        )
        s = res.summary
        self.trees = s["counts"]["trees"]
        self.link.send_named_int("TREES", self.trees)
        self.say(
            f"live: {self.trees} trees, {live_status['frames_processed']} frames, "
            f"{live_status['frames_dropped']} dropped -> {self.out}"
        )
        return s


def run_live(opt: LiveOptions, say: Callable[[str], None] | None = None) -> dict:
    """Run a live session until the stream ends, ``duration_s`` passes, SIGINT or SIGTERM; the
    outputs are complete in every case."""
    sess = LiveSession(opt, say)
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda *_: sess.stop())
    try:
        return sess.run()
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)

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
import csv
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import CameraConfig, Settings, load_camera
from .errors import FieldcountError, GeometryError, InputFileError
from .geo.camera import Camera, footprint_polygon
from .outputs import write_json_atomic
from .pipeline import PreparedFlight, finish_flight, write_trees
from .statusserver import StatusServer
from .survey.trees import build_inventory
from .telemetry.live import LiveLink
from .telemetry.sync import SyncResult
from .telemetry.tlog import scan_tlog, trajectory_from_scan
from .timeutil import format_utc
from .track.video import FrameProcessor
from .video.live import LiveFrame, LiveFrames
from .video.source import VideoInfo

__all__ = ["LiveOptions", "LiveSession", "run_live"]


@dataclass(frozen=True)
class LiveOptions:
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
    """One live run (see module doc). ``run()`` blocks until the stream ends or ``stop()``."""

    def __init__(self, opt: LiveOptions, say: Callable[[str], None] | None = None):
        from .timeutil import parse_utc

        self.opt = opt
        self.say = say or (lambda _m: None)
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
        if "://" not in src and not src.isdigit() and not Path(src).exists():
            raise InputFileError(
                f"{src}: no such file (expected a camera number, a stream URL or a video file)"
            )
        self.link = LiveLink(opt.mavlink, self.out / "telemetry.tlog", sysid=opt.sysid)
        self.frames = LiveFrames(
            opt.video,
            queue_size=opt.queue_size,
            realtime=opt.realtime,
            video_start_utc=self.video_start_utc,
            vehicle_now=self.link.clock.vehicle_now,
        )
        self.server: StatusServer | None = None
        self.fp: FrameProcessor | None = None
        self.cam: Camera | None = None
        self._stop = threading.Event()
        self._t0 = time.time()
        self._processed_times: list[float] = []
        self.trees = 0
        self.missing: int | None = None
        self.skipped: dict[str, int] = {}
        self.footprint_lonlat: list[list[float]] = []
        self.position_lonlat: list[float] | None = None
        self.first_frame_utc: float | None = None
        self._lock = threading.Lock()

    # -- status ----------------------------------------------------------------------------
    def status(self) -> dict:
        now = time.time()
        recent = [t for t in self._processed_times[-200:] if t > now - 5.0]
        age = self.link.age_s(now)
        warnings = []
        if age is None:
            warnings.append("no telemetry yet: frames are not geotagged")
        elif age > 2.0:
            warnings.append(f"telemetry silent for {age:.0f} s: frames are not geotagged")
        if self.frames.state in ("lost", "failed"):
            warnings.append(f"video {self.frames.state}")
        st = self.link.stats
        with self._lock:
            return {
                "trees": self.trees,
                "missing": self.missing,
                "fps": len(recent) / 5.0,
                "frames_received": self.frames.received,
                "frames_processed": len(self._processed_times),
                "frames_dropped": self.frames.dropped,
                "frames_skipped": dict(self.skipped),
                "video_state": self.frames.state,
                "video_losses": self.frames.losses,
                "telemetry_age_s": age,
                "link": {
                    "url": self.opt.mavlink,
                    "sysid": self.link.sysid,
                    "packets": st.packets,
                    "bad_data": st.bad_data,
                    "foreign": st.foreign,
                    "reboots": st.reboots,
                    "sent": st.sent,
                    "clock": self.link.clock.method,
                    "host_minus_vehicle_s": self.link.clock.host_minus_vehicle_s,
                },
                "footprint_lonlat": self.footprint_lonlat,
                "position_lonlat": self.position_lonlat,
                "warnings": warnings,
                "uptime_s": now - self._t0,
            }

    # -- the run -----------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()

    def run(self) -> dict:
        opt = self.opt
        self.link.start()
        self.link.wait_ready()
        if opt.status_port is not None:
            self.server = StatusServer(self.status, self.out, opt.status_host, opt.status_port)
            self.server.start()
            self.say(f"status: {self.server.url}")

        self.frames.start()
        obs_f = open(self.out / "observations.csv", "a", newline="")  # noqa: SIM115
        frm_f = open(self.out / "frames.csv", "a", newline="")  # noqa: SIM115
        obs_w, frm_w = csv.writer(obs_f), csv.writer(frm_f)
        if obs_f.tell() == 0:
            obs_w.writerow(
                ["frame", "time_utc", "track_id", "u", "v", "lat", "lon", "partial", "diameter_m"]
            )
            frm_w.writerow(["frame", "t_host", "time_utc", "status", "detections"])
        last_pub = last_text = time.time()
        try:
            while not self._stop.is_set():
                if opt.duration_s is not None and time.time() - self._t0 > opt.duration_s:
                    break
                try:
                    fr = self.frames.q.get(timeout=0.2)
                except queue.Empty:
                    if self.frames.ended.is_set() and self.frames.q.empty():
                        break
                    continue
                status, n = self._process(fr, obs_w)
                t_v = self._frame_time(fr)
                frm_w.writerow(
                    [fr.k, f"{fr.t_host:.3f}", format_utc(t_v) if t_v else "", status, n]
                )
                now = time.time()
                if now - last_pub >= opt.publish_s:
                    obs_f.flush()
                    frm_f.flush()
                    self._publish(final=False)
                    last_pub = now
                if now - last_text >= opt.statustext_s:
                    self.link.send_text(f"fieldcount: {self.trees} trees")
                    last_text = now
        finally:
            self.frames.stop()
            obs_f.close()
            frm_f.close()
        summary = self._finish()
        return summary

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

    def _process(self, fr: LiveFrame, obs_w) -> tuple[str, int]:
        opt = self.opt
        deadline = fr.t_host + opt.max_wait_s
        t_v = self._frame_time(fr)
        while t_v is None and time.time() < deadline and not self._stop.is_set():
            time.sleep(0.02)
            t_v = self._frame_time(fr)
        if t_v is None:
            return self._skip(fr.k, "no_clock")
        traj = self.link.trajectory()

        def flowing() -> bool:  # while the telemetry is silent, waiting only drops frames
            age = self.link.age_s()
            return age is not None and age < opt.max_wait_s

        # wait for telemetry after the frame: its pose is interpolated, not extrapolated
        while (
            (traj is None or min(traj.t_pos[-1], traj.t_att[-1]) < t_v)
            and (time.time() < deadline)
            and flowing()
            and not self._stop.is_set()
        ):
            time.sleep(0.02)
            traj = self.link.trajectory(max_age_s=0.0)
        if traj is None:
            return self._skip(fr.k, "no_pose")
        if self.fp is None:
            h, w = fr.image.shape[:2]
            cam = Camera.from_config(self.cam_cfg)
            self.cam = cam if (cam.width, cam.height) == (w, h) else cam.scaled(w, h)
            self.fp = FrameProcessor(self.cam, self.frames.fps or 25.0, traj.frame, opt.settings)
            self.first_frame_utc = t_v
        poses = traj.poses_at(np.array([t_v]), opt.settings.geolocation.max_pose_gap_s)
        if not poses.valid[0]:  # telemetry silent, or a gap: keep going, geotag nothing
            return self._skip(fr.k, "no_pose")
        before = len(self.fp.out)
        n = self.fp.process(fr.k, t_v, fr.image, poses)
        self._processed_times.append(time.time())
        tv = self.fp.out
        if n:
            g = tv.ground_enu[before:]
            lat, lon, _ = tv.frame_of_reference.to_geodetic(g)
            for i in range(n):
                j = before + i
                obs_w.writerow(
                    [
                        fr.k,
                        format_utc(t_v),
                        int(tv.track_id[j]),
                        round(float(tv.uv[j, 0]), 2),
                        round(float(tv.uv[j, 1]), 2),
                        f"{lat[i]:.9f}",
                        f"{lon[i]:.9f}",
                        int(tv.partial[j]),
                        round(float(tv.diameter_m[j]), 3),
                    ]
                )
        if tv.frame_poses:
            _, _, C, R, gz = tv.frame_poses[-1]
            try:
                ring = np.asarray(footprint_polygon(C, R, self.cam, gz, per_side=2).exterior.coords)
                la, lo, _ = tv.frame_of_reference.to_geodetic(
                    np.column_stack([ring, np.zeros(len(ring))])
                )
                fp_ll = [
                    [round(float(a), 8), round(float(b), 8)] for a, b in zip(lo, la, strict=True)
                ]
            except GeometryError:
                fp_ll = []
            la, lo, _ = tv.frame_of_reference.to_geodetic(C[None, :])
            with self._lock:
                self.footprint_lonlat = fp_ll
                self.position_lonlat = [round(float(lo[0]), 8), round(float(la[0]), 8)]
        return "ok", n

    def _publish(self, final: bool) -> None:
        if self.fp is None:
            write_json_atomic(
                self.out / "summary.json", {"live": self.status()}, indent=2, default=str
            )
            return
        tv = self.fp.result()
        inv = build_inventory(tv, self.opt.settings.survey)
        write_trees(inv, self.out)
        missing = None
        if inv.count >= 8 and not final:
            from .survey.grid import fit_lattice, lattice_places

            lat = fit_lattice(inv.xy_enu)
            if lat.found:
                missing = len(lattice_places(lat, inv.xy_enu)[0])
        with self._lock:
            self.trees = inv.count
            if missing is not None:
                self.missing = missing
        self.link.send_named_int("TREES", inv.count)
        if self.missing is not None:
            self.link.send_named_int("MISSING", self.missing)
        write_json_atomic(
            self.out / "summary.json",
            {"counts": {"trees": inv.count}, "live": self.status()},
            indent=2,
            default=str,
        )

    def _finish(self) -> dict:
        """Stop the threads and write the full post-flight outputs from the same data."""
        self.frames.join(5.0)
        live_status = self.status()
        try:
            return self._final_outputs(live_status)
        finally:
            time.sleep(0.3)  # the last count goes out on the link before it closes
            self.link.stop()
            self.link.join(5.0)
            if self.server is not None:
                self.server.stop()

    def _final_outputs(self, live_status: dict) -> dict:
        if self.fp is None or not self.fp.out.frame_poses:
            self._publish(final=True)
            self.say("live: no frame was geotagged; nothing more to write")
            return {"live": live_status}
        tv = self.fp.result()
        traj = self.link.trajectory(max_age_s=0.0)
        # the whole recorded log (the window may have moved on); a damaged record costs nothing:
        # the window's trajectory is still right
        with contextlib.suppress(FieldcountError):
            traj = trajectory_from_scan(
                scan_tlog(self.out / "telemetry.tlog"), self.link.sysid, home=self.link.home
            )
        w, h = self.cam.width, self.cam.height
        info = VideoInfo(
            str(self.opt.video), w, h, float(self.frames.fps or 25.0), self.frames.received, "live"
        )
        prep = PreparedFlight(
            str(self.opt.video),
            info,
            self.cam_cfg,
            self.cam,
            traj,
            SyncResult(
                self.first_frame_utc or 0.0, "live", detail=f": clock {self.link.clock.method}"
            ),
            (),
            {},
        )
        res = finish_flight(prep, tv, self.out, self.opt.settings, frames_s=time.time() - self._t0)
        s = res.summary
        s["live"] = live_status
        s["counts"]["frames_dropped"] = live_status["frames_dropped"]
        write_json_atomic(self.out / "summary.json", s, indent=2, default=str)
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

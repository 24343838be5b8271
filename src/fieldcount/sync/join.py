"""Putting the video on the vehicle clock: the UTC time of its first frame.

Four ways: a given UTC start (``--video-start``), an offset from the first log time
(``--time-offset``), the first camera event in the log (CAMERA_FEEDBACK / CAMERA_TRIGGER /
CAMERA_IMAGE_CAPTURED / CAM), and ``auto``: the image motion measured between consecutive
frames (sparse optical flow, RANSAC similarity: translation and rotation of the image) is
matched against the motion the telemetry predicts for a camera on that trajectory, over a
window of candidate starts; the normalised correlation of the best start and its margin over
the next best are the confidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import SyncError
from ..geo.camera import Camera
from ..telemetry.trajectory import Trajectory
from ..timeutil import format_utc, has_time_zone, parse_utc
from ..video.motion import image_similarity, similarity_motion
from ..video.source import VideoFile

__all__ = [
    "SyncResult",
    "ImageMotion",
    "sync_from_start",
    "sync_from_offset",
    "sync_from_event",
    "measure_image_motion",
    "predict_image_motion",
    "sync_auto",
    "PoseOverlap",
    "pose_overlap",
    "MIN_POSE_SHARE",
    "resolve_sync",
]

# below this share of frames with a pose the run is refused (a wrong start, another log)
MIN_POSE_SHARE = 0.5


@dataclass(frozen=True)
class SyncResult:
    """The video's start on the log's UTC clock and how it was found (method, confidence,
    detail; ``assumed_utc`` when a start without a zone was taken as UTC)."""

    video_start_utc: float
    method: str
    confidence: float | None = None
    detail: str = ""
    assumed_utc: bool = False  # --video-start had no time zone: taken as UTC (say so)

    def describe(self) -> str:
        """The sync in words (the CLI's sync line)."""
        c = "" if self.confidence is None else f", confidence {self.confidence:.2f}"
        return f"video start {format_utc(self.video_start_utc)} ({self.method}{c}){self.detail}"


@dataclass(frozen=True)
class PoseOverlap:
    """How much of a video the log covers: frames that get a pose at the synced times."""

    frames: int
    frames_with_pose: int
    video_utc: tuple[float, float]  # first and last frame time
    log_utc: tuple[float, float]  # first and last pose time

    @property
    def share(self) -> float:
        return self.frames_with_pose / self.frames if self.frames else 0.0

    def describe(self) -> str:
        """The overlap in words: the share of frames with a pose and both time ranges."""
        v0, v1 = (format_utc(t) for t in self.video_utc)
        g0, g1 = (format_utc(t) for t in self.log_utc)
        return (
            f"{self.frames_with_pose} of {self.frames} frames have a pose ({self.share:.0%}); "
            f"video {v0} to {v1}, log {g0} to {g1}"
        )

    def likely_cause(self) -> str:
        """What most likely caused a poor overlap (a time zone, another log, a cut log)."""
        v0, v1 = self.video_utc
        g0, g1 = self.log_utc
        if v1 < g0 or v0 > g1:
            gap = g0 - v1 if v1 < g0 else v0 - g1
            return (
                f"no overlap at all ({gap:.0f} s apart): a wrong video start (time zone?) "
                "or the log of another flight"
            )
        if v0 < g0 or v1 > g1:
            return "the log starts after or ends before the video (a cut log, or a wrong start)"
        return "gaps in the log's position or attitude messages"

    def as_dict(self) -> dict[str, object]:
        """The ``time_overlap`` section of ``summary.json``."""
        return {
            "frames": self.frames,
            "frames_with_pose": self.frames_with_pose,
            "share": round(self.share, 4),
            "likely_cause": self.likely_cause(),
            "video_utc": [format_utc(t) for t in self.video_utc],
            "log_utc": [format_utc(t) for t in self.log_utc],
        }


def pose_overlap(
    traj: Trajectory,
    video_start_utc: float,
    frame_t_s: np.ndarray,
    max_gap_s: float = 0.5,
) -> PoseOverlap:
    """The share of frames at ``video_start_utc + frame_t_s`` (s, (N,)) with a pose, checked
    before any frame is decoded (on every 5th frame for long videos: a share, not a list)."""
    t = video_start_utc + np.asarray(frame_t_s, float)
    if len(t) == 0:
        return PoseOverlap(0, 0, (video_start_utc, video_start_utc), (traj.t_start, traj.t_end))
    step = max(1, len(t) // 2000)
    probe = t[::step]
    n_ok = traj.poses_at(probe, max_gap_s).n_valid
    share = n_ok / len(probe)
    return PoseOverlap(
        len(t),
        int(round(share * len(t))),
        (float(t[0]), float(t[-1])),
        (float(traj.t_start), float(traj.t_end)),
    )


def sync_from_start(text: str) -> SyncResult:
    """The sync from a given ``--video-start`` (ISO 8601; no zone: taken as UTC and said)."""
    naive = not has_time_zone(text)
    return SyncResult(
        parse_utc(text, what="--video-start"),
        "video_start",
        detail=" (no time zone given: taken as UTC)" if naive else "",
        assumed_utc=naive,
    )


def sync_from_offset(traj: Trajectory, offset_s: float) -> SyncResult:
    """Video start = the first time in the log + ``offset_s``."""
    t0 = float(min(traj.t_pos[0], traj.t_att[0]))
    return SyncResult(t0 + offset_s, "time_offset", detail=f": first log time + {offset_s:g} s")


def sync_from_event(traj: Trajectory) -> SyncResult:
    """The sync from the log's first camera event (the recording started with a trigger)."""
    if len(traj.t_events) == 0:
        raise SyncError(
            f"{traj.source}: no camera event in the log (CAMERA_FEEDBACK, CAMERA_TRIGGER, "
            "CAMERA_IMAGE_CAPTURED, CAM, TRIG) to start the video from"
        )
    return SyncResult(
        float(traj.t_events[0]), "camera_event", detail=f": first {traj.event_kinds[0]}"
    )


@dataclass(frozen=True)
class ImageMotion:
    """Frame-to-frame image motion at full resolution: for each pair (k, k+1), the video time
    of frame k (s), the image centre's shift (px) and the image rotation (rad)."""

    t_video_s: np.ndarray
    du: np.ndarray
    dv: np.ndarray
    dtheta: np.ndarray
    fps: float


def measure_image_motion(
    video: str, *, max_frames: int = 4000, work_width: int = 480
) -> ImageMotion:
    """Sparse optical flow (Shi-Tomasi corners, pyramidal LK) and a RANSAC similarity between
    consecutive frames, on frames scaled to ``work_width``."""
    vf = VideoFile(video)
    info = vf.info
    scale = min(1.0, work_width / info.width)
    prev = None
    ts, du, dv, dth = [], [], [], []
    cx, cy = (info.width - 1) / 2.0 * scale, (info.height - 1) / 2.0 * scale
    for _, t_s, frame in vf.frames(stop=max_frames):
        g = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if scale < 1.0:
            g = cv2.resize(g, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        if prev is not None:
            val = (np.nan, np.nan, np.nan)
            M = image_similarity(prev, g, min_points=8)
            if M is not None:
                dx, dy, th = similarity_motion(M, cx, cy)
                val = (dx / scale, dy / scale, th)
            ts.append(t_s - 1.0 / info.fps)
            du.append(val[0])
            dv.append(val[1])
            dth.append(val[2])
        prev = g
    return ImageMotion(np.array(ts), np.array(du), np.array(dv), np.array(dth), info.fps)


def predict_image_motion(
    traj: Trajectory, camera: Camera, t_utc: np.ndarray, dt_s: float, max_gap_s: float = 0.5
) -> np.ndarray:
    """Image motion of the image centre between t and t + dt (px) and the image rotation (rad)
    predicted from the telemetry over flat ground; (N, 3), NaN where no pose exists."""
    a = traj.poses_at(t_utc, max_gap_s)
    b = traj.poses_at(t_utc + dt_s, max_gap_s)
    ok = a.valid & b.valid
    out = np.full((len(t_utc), 3), np.nan)
    if not ok.any():
        return out
    Kinv = np.linalg.inv(camera.K)
    Ra = a.R_enu_body[ok] @ camera.R_body_cam
    Rb = b.R_enu_body[ok] @ camera.R_body_cam
    Ca, Cb = a.pos_enu[ok], b.pos_enu[ok]
    ground_z = Ca[:, 2] - a.height_m[ok]  # the ground under the vehicle, at home altitude
    pix = np.array([[camera.cx, camera.cy, 1.0], [camera.cx + 100.0, camera.cy, 1.0]])
    res = []
    behind = np.zeros(len(Ca), bool)
    for q in pix:
        d = Ra @ (Kinv @ q)
        s = (ground_z - Ca[:, 2]) / d[:, 2]
        behind |= ~(s > 0)
        G = Ca + s[:, None] * d
        pc = np.einsum("nji,nj->ni", Rb, G - Cb)  # Rb^T (G - Cb)
        uv = (camera.K @ (pc / pc[:, 2:3]).T).T[:, :2]
        res.append(uv)
    c0, c1 = res
    vec = c1 - c0
    rot = np.arctan2(vec[:, 1], vec[:, 0])
    out[ok, 0] = c0[:, 0] - camera.cx
    out[ok, 1] = c0[:, 1] - camera.cy
    out[ok, 2] = (rot + np.pi) % (2 * np.pi) - np.pi
    out[np.flatnonzero(ok)[behind]] = np.nan
    return out


def _ncc(meas: np.ndarray, pred: np.ndarray, weights: np.ndarray) -> float:
    ok = np.isfinite(meas).all(axis=1) & np.isfinite(pred).all(axis=1)
    if ok.sum() < 20:
        return -1.0
    m, p = meas[ok] * weights, pred[ok] * weights
    m = m - m.mean(axis=0)
    p = p - p.mean(axis=0)
    den = math.sqrt(float((m * m).sum()) * float((p * p).sum()))
    return float((m * p).sum() / den) if den > 0 else -1.0


def sync_auto(
    traj: Trajectory,
    video: str,
    camera: Camera,
    *,
    guess_utc: float | None = None,
    window_s: float = 30.0,
    min_confidence: float = 0.5,
    motion: ImageMotion | None = None,
) -> SyncResult:
    """Estimate the video start by matching measured and predicted image motion.

    With ``guess_utc`` the start is searched within +-``window_s`` of it; without, anywhere the
    whole video fits inside the log. Raises SyncError when the best match is weak or not clearly
    better than the next best.
    """
    m = motion if motion is not None else measure_image_motion(video)
    if len(m.t_video_s) < 25:
        raise SyncError(f"{video}: too few frames ({len(m.t_video_s) + 1}) to estimate the sync")
    meas = np.column_stack([m.du, m.dv, m.dtheta])
    if np.isfinite(meas).all(axis=1).mean() < 0.3:
        raise SyncError(f"{video}: image motion could not be measured on most frames (no texture?)")
    duration = float(m.t_video_s[-1])
    lo_log, hi_log = traj.t_start, traj.t_end - duration - 1.0 / m.fps
    if guess_utc is None:
        lo, hi = lo_log, hi_log
    else:
        lo, hi = max(lo_log, guess_utc - window_s), min(hi_log, guess_utc + window_s)
    if hi <= lo:
        raise SyncError(
            f"{video}: the video ({duration:.1f} s) does not fit inside the telemetry "
            f"({traj.t_end - traj.t_start:.1f} s) around the given start"
        )
    dt = 1.0 / m.fps
    grid_step = 0.01
    grid = np.arange(lo, hi + duration + grid_step, grid_step)
    pred_grid = predict_image_motion(traj, camera, grid, dt)
    # rotation in px at the image edge, so the channels are comparable
    w = np.array([1.0, 1.0, camera.width / 2.0])
    scale = np.nanstd(meas * w, axis=0)
    w = w / np.where(scale > 1e-9, scale, 1.0)

    def score(start: float) -> float:
        tq = start + m.t_video_s
        pred = np.column_stack(
            [np.interp(tq, grid, pred_grid[:, i], left=np.nan, right=np.nan) for i in range(3)]
        )
        return _ncc(meas, pred, w)

    coarse = np.arange(lo, hi + 1e-9, 0.1)
    sc = np.array([score(s) for s in coarse])
    best = int(np.nanargmax(sc))
    fine = np.arange(coarse[best] - 0.15, coarse[best] + 0.15, 0.002)
    fsc = np.array([score(s) for s in fine])
    fb = int(np.nanargmax(fsc))
    start = float(fine[fb])
    if 0 < fb < len(fine) - 1:  # parabolic peak
        y0, y1, y2 = fsc[fb - 1], fsc[fb], fsc[fb + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            start += 0.002 * 0.5 * (y0 - y2) / den
    r_best = float(fsc[fb])
    far = np.abs(coarse - start) > 2.0
    r_next = float(np.nanmax(sc[far])) if far.any() else -1.0
    confidence = max(0.0, r_best) * float(
        np.clip((r_best - r_next) / max(1e-6, 1.0 - r_next), 0, 1)
    )
    detail = (
        f": motion correlation {r_best:.3f}, next best {r_next:.3f} "
        f"({len(coarse)} starts searched over {hi - lo:.0f} s)"
    )
    if r_best < min_confidence or confidence < 0.25 * min_confidence:
        raise SyncError(
            f"{video}: automatic sync is not confident (correlation {r_best:.2f}, next best "
            f"{r_next:.2f}); give --video-start or --time-offset"
        )
    return SyncResult(start, "auto", confidence, detail)


def resolve_sync(
    traj: Trajectory,
    video: str,
    camera: Camera,
    *,
    video_start: str | None = None,
    time_offset_s: float | None = None,
    method: str | None = None,
    window_s: float = 30.0,
) -> SyncResult:
    """The sync a command line asks for: exactly one of ``video_start`` (UTC text),
    ``time_offset_s``, or ``method`` = 'event' | 'auto'. With 'auto', ``video_start`` or
    ``time_offset_s`` may also be given, as the guess to search around."""
    if method not in (None, "event", "auto"):
        raise SyncError(f"--sync: expected 'event' or 'auto', got {method!r}")
    given = [x is not None for x in (video_start, time_offset_s)]
    if sum(given) > 1:
        raise SyncError("give one of --video-start and --time-offset, not both")
    guess = None
    if video_start is not None:
        guess = sync_from_start(video_start)
    elif time_offset_s is not None:
        guess = sync_from_offset(traj, time_offset_s)
    if method == "auto":
        return sync_auto(
            traj,
            video,
            camera,
            window_s=window_s,
            guess_utc=None if guess is None else guess.video_start_utc,
        )
    if method == "event":
        if guess is not None:
            raise SyncError(
                "--sync event takes the start from the log: drop --video-start/--time-offset"
            )
        return sync_from_event(traj)
    if guess is None:
        raise SyncError(
            "no video sync: give --video-start UTC, --time-offset SECONDS, "
            "--sync event or --sync auto"
        )
    return guess

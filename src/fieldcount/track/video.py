"""Detect and track the trees of a whole video with its telemetry (the core of post-flight
processing): frames are streamed (bounded memory), each gets its pose from the trajectory at its
UTC time, detections use the GSD at their own pixel, and tracks are predicted with the camera's
motion from telemetry, the images, or both.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..config import Settings
from ..detect import detect_canopies
from ..geo.camera import Camera, camera_poses, gsd_at_centre, gsd_at_pixels, pixel_to_ground
from ..geo.frames import LocalFrame
from ..outputs import write_csv_atomic
from ..telemetry.trajectory import Trajectory
from ..video.source import VideoFile
from .motion import image_warp, telemetry_warp
from .tracker import Tracker, TrackSummary

__all__ = ["TrackedVideo", "track_video", "write_tracks_csv", "write_track_summary_csv"]


@dataclass
class TrackedVideo:
    """Observations (one row per detection assigned to a track) and the tracks."""

    frame: list[int] = field(default_factory=list)
    t_utc: list[float] = field(default_factory=list)
    track_id: list[int] = field(default_factory=list)
    uv: list[tuple[float, float]] = field(default_factory=list)
    partial: list[bool] = field(default_factory=list)
    diameter_m: list[float] = field(default_factory=list)
    ground_enu: list[tuple[float, float, float]] = field(default_factory=list)
    shading_enu: list[tuple[float, float]] = field(default_factory=list)
    frame_of_reference: LocalFrame | None = None
    frame_poses: list[tuple[int, float, np.ndarray, np.ndarray, float]] = field(
        default_factory=list
    )
    camera: Camera | None = None
    tracks: dict[int, TrackSummary] = field(default_factory=dict)
    confirmed: list[TrackSummary] = field(default_factory=list)
    frames_total: int = 0
    frames_processed: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    timings_ms: dict[str, float] = field(default_factory=dict)


def track_video(
    video: str,
    traj: Trajectory,
    camera: Camera,
    video_start_utc: float,
    settings: Settings | None = None,
    *,
    start: int = 0,
    stop: int | None = None,
    stride: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> TrackedVideo:
    st = settings or Settings()
    vf = VideoFile(video)
    info = vf.info
    cam = (
        camera
        if (camera.width, camera.height) == (info.width, info.height)
        else camera.scaled(info.width, info.height)
    )
    tracker = Tracker(st.tracking, (info.width, info.height), info.fps / stride)
    out = TrackedVideo(frames_total=info.frame_count, frame_of_reference=traj.frame, camera=cam)
    skipped = {"no_pose": 0, "no_ground": 0}
    t_det = t_trk = t_mot = 0.0
    prev_pose = None
    prev_grey = None
    motion = st.tracking.motion
    img_scale = min(1.0, 480.0 / info.width)
    n_expected = len(range(start, stop if stop is not None else info.frame_count, stride))
    done = 0
    for k, t_s, frame in vf.frames(start=start, stop=stop, stride=stride):
        t_utc = video_start_utc + t_s
        ps = traj.poses_at(np.array([t_utc]), st.geolocation.max_pose_gap_s)
        done += 1
        if progress is not None:
            progress(done, n_expected)
        if not ps.valid[0]:
            skipped["no_pose"] += 1
            prev_pose = None
            continue
        C, R = camera_poses(cam, ps.pos_enu, ps.R_enu_body, ps.R_enu_mount)
        C, R = C[0], R[0]
        ground_z = float(C[2] - ps.height_m[0])
        try:
            gsd = gsd_at_centre(C, R, cam, ground_z)
        except Exception:  # the principal ray misses the ground: a frame of sky
            skipped["no_ground"] += 1
            prev_pose = None
            continue
        t0 = time.perf_counter()
        warp = None
        if motion in ("image", "both"):
            g = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            g = cv2.resize(g, None, fx=img_scale, fy=img_scale, interpolation=cv2.INTER_AREA)
            if prev_grey is not None:
                warp = image_warp(prev_grey, g, img_scale)
            prev_grey = g
        if warp is None and motion in ("telemetry", "both") and prev_pose is not None:
            warp = telemetry_warp(prev_pose[0], prev_pose[1], C, R, cam, ground_z)
        t1 = time.perf_counter()
        det = detect_canopies(
            frame,
            gsd,
            st.detection,
            gsd_at=lambda uv, C=C, R=R, z=ground_z: gsd_at_pixels(uv, C, R, cam, z),
        )
        t2 = time.perf_counter()
        fa = tracker.step(
            k, det.uv, partial=det.partial, diameter_m=det.diameter_m, score=det.score, warp=warp
        )
        t3 = time.perf_counter()
        t_mot += t1 - t0
        t_det += t2 - t1
        t_trk += t3 - t2
        ground, _ = pixel_to_ground(det.uv, C, R, cam, ground_z)
        shade = np.zeros((len(det), 2))
        if det.shading is not None and len(det):
            # the image-axis shading vector on the ground: where the sunlit side of the crown is
            gu, _ = pixel_to_ground(det.uv + [1.0, 0.0], C, R, cam, ground_z)
            gv_, _ = pixel_to_ground(det.uv + [0.0, 1.0], C, R, cam, ground_z)
            eu, ev = gu[:, :2] - ground[:, :2], gv_[:, :2] - ground[:, :2]
            scale = np.maximum(np.linalg.norm(eu, axis=1), 1e-9)[:, None]
            shade = (det.shading[:, :1] * eu + det.shading[:, 1:2] * ev) / scale
        for i in range(len(det)):
            out.ground_enu.append(tuple(float(v) for v in ground[i]))
            out.shading_enu.append((float(shade[i, 0]), float(shade[i, 1])))
            out.frame.append(k)
            out.t_utc.append(t_utc)
            out.track_id.append(int(fa.track_id[i]))
            out.uv.append((float(det.uv[i, 0]), float(det.uv[i, 1])))
            out.partial.append(bool(det.partial[i]))
            out.diameter_m.append(float(det.diameter_m[i]))
        out.frames_processed += 1
        out.frame_poses.append((k, t_utc, C, R, ground_z))
        prev_pose = (C, R)
    out.tracks = tracker.summaries
    out.confirmed = tracker.confirmed()
    out.skipped = skipped
    n = max(out.frames_processed, 1)
    out.timings_ms = {
        "motion": 1000 * t_mot / n,
        "detect": 1000 * t_det / n,
        "track": 1000 * t_trk / n,
    }
    return out


def write_tracks_csv(
    tv: TrackedVideo, path, tree_of_track: dict[int, int] | None = None, confirmed_only: bool = True
) -> int:
    """``tracks.csv`` (DESIGN): ``frame,time_utc,track_id,tree_id,u,v,lat,lon`` plus
    ``partial,diameter_m``; one row per observation of a (confirmed) track. ``tree_of_track``
    maps tracks to surveyed trees (passes merged); without it a track is its own tree."""
    from ..timeutil import format_utc

    ok = {s.track_id for s in tv.confirmed} if confirmed_only else None
    g = np.array(tv.ground_enu).reshape(-1, 3)
    lat, lon, _ = tv.frame_of_reference.to_geodetic(g) if len(g) else (np.zeros(0),) * 3
    rows = []
    for i, tid in enumerate(tv.track_id):
        if ok is not None and tid not in ok:
            continue
        tree = tid if tree_of_track is None else tree_of_track.get(tid, -1)
        rows.append(
            [
                tv.frame[i],
                format_utc(tv.t_utc[i]),
                tid,
                tree,
                round(tv.uv[i][0], 2),
                round(tv.uv[i][1], 2),
                f"{lat[i]:.9f}",
                f"{lon[i]:.9f}",
                int(tv.partial[i]),
                round(tv.diameter_m[i], 3),
            ]
        )
    write_csv_atomic(
        path,
        [
            "frame",
            "time_utc",
            "track_id",
            "tree_id",
            "u",
            "v",
            "lat",
            "lon",
            "partial",
            "diameter_m",
        ],
        rows,
    )
    return len(rows)


def write_track_summary_csv(tv: TrackedVideo, path) -> int:
    """One row per track: frames seen, full-canopy frames, diameter (median of full-canopy
    observations), mean detection score, confirmed or not, first and last frame."""
    conf = {s.track_id for s in tv.confirmed}
    rows = []
    for tid, s in sorted(tv.tracks.items()):
        rows.append(
            [
                tid,
                s.first_frame,
                s.last_frame,
                s.hits,
                s.full_hits,
                round(s.diameter_m, 3) if np.isfinite(s.diameter_m) else "",
                round(float(np.mean(s.scores)), 3) if s.scores else "",
                int(tid in conf),
            ]
        )
    write_csv_atomic(
        path,
        [
            "track_id",
            "first_frame",
            "last_frame",
            "frames_seen",
            "full_frames",
            "diameter_m",
            "score",
            "confirmed",
        ],
        rows,
    )
    return len(rows)

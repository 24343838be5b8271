"""Detect and track the trees of a whole video with its telemetry (the core of post-flight
processing): frames are streamed (bounded memory), each gets its pose from the trajectory at its
UTC time, detections use the GSD at their own pixel, and tracks are predicted with the camera's
motion from telemetry, the images, or both.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import beta

from ..config import Settings
from ..detect import Detections, detect_canopies, max_reduction
from ..errors import GeometryError
from ..geo.camera import (
    Camera,
    camera_poses,
    gsd_at_centre,
    gsd_at_pixels,
    pixel_to_ground,
    pixel_to_ray_enu,
)
from ..geo.frames import LocalFrame
from ..geo.ground import ground_model, ray_to_ground
from ..geo.parallax import FIT_PLANE_Z, GroundParallax, GroundReference, onto_plane
from ..table import ColumnTable
from ..telemetry.trajectory import Poses, Trajectory
from ..track.tracker import Tracker, TrackSummary, confirmed_tracks, in_view, summarise
from ..video.motion import KLT_WINDOW_PX, PointTracker, image_warp, telemetry_warp
from ..video.relief import Relief, ReliefTracker
from ..video.resample import axis_scales, block_factor, shrink, to_full_res
from ..video.source import DecodedFrame, VideoFile, VideoInfo

__all__ = [
    "FrameObserver",
    "Observations",
    "FramePose",
    "PoseLog",
    "FrameResult",
    "TrackedVideo",
    "FrameProcessor",
    "seen_in_view",
    "counted_tracks",
    "surely_below",
    "views_of",
    "summarise_video",
    "track_spans",
    "track_video",
    "windows_off_crowns",
]


# a tracked image corner this close to a detected crown (its radius times this, plus pixels)
# is not taken for the ground: a crown's lobes reach past its equivalent radius (on the
# simulated calm flight, +-4 s reference: crown heights 0.075 m low with 1.3, 0.048 m with 1.7).
# Nor is one whose tracking window (``KLT_WINDOW_PX`` in the grey copy) reaches a crown that
# small, as small as the window or smaller: the window's texture is then that crown's, a blob
# that dominates the ground's weaker texture, and the corner moves with the crown's parallax
# (at 100 m above ground the window is 6 m of ground, and corners 1-3 m from a crown's edge,
# outside the margin, read 0.8-1.2 m above the ground: the simulated high flight 102). A crown
# larger than the window shows it only an edge, which the margin keeps clear of (at 35 m,
# corners 0.5-2 m from an edge read the ground's height: the hillside flight 101)
CROWN_MARGIN = 1.7
CROWN_MARGIN_PX = 4.0

# the image motion is measured on a grey copy this wide: enough for the affine fit, and its
# cost the same at 720p and 4K
MOTION_WIDTH_PX = 480.0

# detection and image motion from one whole-block average of the frame (off: each from the
# full-resolution frame; the same trees either way, see tests/frames)
REDUCE_FRAMES = True

# per-frame observation chunks are joined this many at a time while a flight is processed
JOIN_CHUNKS = 256
# the per-track consumers of a flight's observations read the tracks that start within this
# many frames of each other at once (about a minute of video)
WINDOW_FRAMES = 1500

# per-observation columns and their trailing shapes
OBS_COLUMNS: dict[str, tuple[tuple[int, ...], type]] = {
    "frame": ((), np.int64),
    "t_utc": ((), np.float64),
    "track_id": ((), np.int64),
    "uv": ((2,), np.float64),
    "partial": ((), np.bool_),
    "diameter_m": ((), np.float64),
    "score": ((), np.float64),
    "ground_enu": ((3,), np.float64),
    "shading_enu": ((2,), np.float64),
    "relief_m": ((), np.float64),
}
# the columns a frame's rows may leave out, and what they hold then (a detector without a
# score, a frame without a relief)
OBS_DEFAULTS: dict[str, float] = {"score": math.nan, "relief_m": math.nan}


@dataclass(frozen=True)
class Observations(ColumnTable):
    """Detections assigned to tracks, one row each (N,): the run's log of what was seen."""

    frame: np.ndarray  # (N,) int, the frame index
    t_utc: np.ndarray  # (N,) the frame's time, UTC s
    track_id: np.ndarray  # (N,) int, -1 for a piece of a crown tracked in the same frame
    uv: np.ndarray  # (N, 2) pixel centroid
    partial: np.ndarray  # (N,) bool, cut by the frame edge
    diameter_m: np.ndarray  # (N,) crown diameter on its own plane
    score: np.ndarray  # (N,) the detector's score (NaN: none)
    ground_enu: np.ndarray  # (N, 3) geotag, local ENU m
    shading_enu: np.ndarray  # (N, 2) the sunlit side's direction on the ground
    relief_m: np.ndarray  # (N,) the crown's height above the ground in its frame's relief (NaN)

    @classmethod
    def of(cls, **cols: np.ndarray | float | None) -> Observations:
        """One frame's rows: every column of ``OBS_COLUMNS`` (those of ``OBS_DEFAULTS`` may be
        left out, or None), scalars broadcast to its length."""
        n = len(np.asarray(cols["track_id"]))
        out = {}
        for k, (shape, dtype) in OBS_COLUMNS.items():
            v: np.ndarray | float | None = cols.get(k)
            if v is None:
                if k not in OBS_DEFAULTS:
                    raise KeyError(f"observations without their {k!r} column")
                v = OBS_DEFAULTS[k]
            a: np.ndarray = np.asarray(v, dtype)
            if a.shape != (n, *shape):
                a = np.broadcast_to(a, (n, *shape)).copy()
            out[k] = a
        return cls(**out)

    def take_frames(self, first_frame: int, last_frame: int) -> Observations:
        """The rows of frames ``first_frame`` to ``last_frame`` (rows in frame order)."""
        a = int(np.searchsorted(self.frame, first_frame, side="left"))
        b = int(np.searchsorted(self.frame, last_frame, side="right"))
        return self.take(np.arange(a, b))

    @classmethod
    def empty(cls) -> Observations:
        """No row."""
        return cls(**{k: np.zeros((0, *shape), dtype) for k, (shape, dtype) in OBS_COLUMNS.items()})


@dataclass(frozen=True, slots=True)
class FramePose:
    """Where the camera was for one processed frame: the joint between a frame's pose and
    everything that looks back at the frames (footprints, coverage, views of a crown)."""

    frame: int
    t_utc: float
    C_enu: np.ndarray  # (3,) camera centre, local ENU m
    R_cam_to_enu: np.ndarray  # (3, 3) camera axes (x right, y down, z forward) in ENU
    ground_z_m: float  # the ground's height in ENU under the camera

    @property
    def height_m(self) -> float:
        """The camera's height above the ground."""
        return float(self.C_enu[2] - self.ground_z_m)


class PoseLog:
    """The processed frames' ``FramePose`` s in columns, in the order added: 120 bytes a
    frame instead of a Python object with two arrays (about 470 bytes), so an hour's poses
    take 11 MB, not 42. A list's interface where the code reads poses (``len``, iteration,
    an index, ``append``, ``extend``); :meth:`arrays` gives the columns themselves."""

    __slots__ = ("_n", "_frame", "_t", "_C", "_R", "_gz")

    def __init__(self, poses: Iterable[FramePose] = ()) -> None:
        self._n = 0
        self._frame = np.zeros(0, np.int64)
        self._t = np.zeros(0)
        self._C = np.zeros((0, 3))
        self._R = np.zeros((0, 3, 3))
        self._gz = np.zeros(0)
        self.extend(poses)

    def _room(self, extra: int) -> None:
        need = self._n + extra
        if need <= len(self._frame):
            return
        cap = max(need, 2 * len(self._frame), 256)  # amortised: doubled when full

        def grown(a: np.ndarray) -> np.ndarray:
            b = np.zeros((cap, *a.shape[1:]), a.dtype)
            b[: self._n] = a[: self._n]
            return b

        self._frame, self._t, self._gz = grown(self._frame), grown(self._t), grown(self._gz)
        self._C, self._R = grown(self._C), grown(self._R)

    def append(self, pose: FramePose) -> None:
        """Add one frame's pose."""
        self._room(1)
        i = self._n
        self._frame[i], self._t[i], self._gz[i] = pose.frame, pose.t_utc, pose.ground_z_m
        self._C[i], self._R[i] = pose.C_enu, pose.R_cam_to_enu
        self._n += 1

    def extend(self, poses: Iterable[FramePose]) -> None:
        """Add frames' poses in order."""
        for p in poses:
            self.append(p)

    def compact(self) -> None:
        """Give back the room kept for more poses (the columns grow by doubling, so up to half
        of them is room): for a log that is complete. Views taken earlier keep the old
        columns alive (see ``TrackedVideo.compact_poses``)."""
        n = self._n
        self._frame, self._t, self._gz = (
            self._frame[:n].copy(),
            self._t[:n].copy(),
            self._gz[:n].copy(),
        )
        self._C, self._R = self._C[:n].copy(), self._R[:n].copy()

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i: int) -> FramePose:
        if not -self._n <= i < self._n:
            raise IndexError(f"pose {i} of {self._n}")
        i %= self._n
        return FramePose(
            int(self._frame[i]),
            float(self._t[i]),
            self._C[i].copy(),
            self._R[i].copy(),
            float(self._gz[i]),
        )

    def __iter__(self) -> Iterator[FramePose]:
        return (self[i] for i in range(self._n))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Views of the columns in the order added: frame (F,) int, t_utc (F,) s, camera
        centre (F, 3) ENU m, camera axes (F, 3, 3), ground height (F,) ENU m."""
        n = self._n
        return self._frame[:n], self._t[:n], self._C[:n], self._R[:n], self._gz[:n]

    def __getstate__(self) -> tuple[np.ndarray, ...]:  # only the rows in use travel
        return tuple(a.copy() for a in self.arrays())

    def __setstate__(self, state: tuple[np.ndarray, ...]) -> None:
        self._frame, self._t, self._C, self._R, self._gz = state
        self._n = len(self._frame)


@dataclass(frozen=True)
class FrameResult:
    """One processed frame as its observers see it: the image (BGR), its pose, its
    detections, their track ids (N,) (-1: a piece of a crown) and ground points (N, 3) ENU m."""

    image: np.ndarray
    pose: FramePose
    detections: Detections
    track_id: np.ndarray
    ground_enu: np.ndarray


class FrameObserver(Protocol):
    """Something that follows the frames as they are processed (the annotated video, a live
    map): called once per processed frame, in order."""

    def frame_done(self, result: FrameResult) -> None:
        """One frame processed (``result`` is not kept by the processor)."""
        ...


@dataclass
class TrackedVideo:
    """Observations (one row per detection assigned to a track) and the tracks.

    Observations are kept as one numpy chunk per frame (about 105 bytes an observation, so a
    long flight's memory grows with its trees, not with Python objects); the columns
    (``frame``, ``t_utc``, ``track_id``, ``uv`` (N, 2) px, ``partial``, ``diameter_m``,
    ``score``, ``ground_enu`` (N, 3) m, ``shading_enu`` (N, 2), ``relief_m``) are joined on
    first use.
    ``frame_poses`` holds the pose of each processed frame (:class:`PoseLog`) and
    ``skipped_frames`` (frame, reason) per skipped one.
    """

    frame_of_reference: LocalFrame | None = None
    frame_poses: PoseLog = field(default_factory=PoseLog)
    camera: Camera | None = None
    tracks: dict[int, TrackSummary] = field(default_factory=dict)
    confirmed: list[TrackSummary] = field(default_factory=list)
    # confirmed tracks the seen-rate rule did not count (see counted_tracks): the survey
    # counts one only where its parallax shows it standing up
    intermittent: list[TrackSummary] = field(default_factory=list)
    frames_total: int = 0
    frames_processed: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    skipped_frames: list[tuple[int, str]] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    # re-identified detections, crown pieces, tracks dropped as intermittent (see tracker)
    track_stats: dict[str, int] = field(default_factory=dict)
    # the ground's own parallax (its image corners' fitted heights): the crowns' heights are
    # taken against it (see fieldcount.geo.parallax)
    ground_reference: GroundReference | None = None
    # frames whose view left the configured ground model (a DEM that does not reach): their
    # geotags are on the home altitude's plane
    off_ground_model: int = 0
    _chunks: list[Observations] = field(default_factory=list, repr=False)
    _joined: int = field(default=0, repr=False)  # the leading chunks already joined
    _spill_dir: tempfile.TemporaryDirectory | None = field(default=None, repr=False)
    _spill_failed: bool = field(default=False, repr=False)
    # chunks on disk: first frame, last frame, rows, file
    _spilled: list[tuple[int, int, int, Path]] = field(default_factory=list, repr=False)
    _poses: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = field(
        default=None, repr=False
    )
    _poses_key: tuple[int, int] = field(default=(0, -1), repr=False)

    @property
    def local_frame(self) -> LocalFrame:
        """The flight's local ENU frame of the geotags (set by the processor)."""
        if self.frame_of_reference is None:
            raise GeometryError("observations without a frame of reference")
        return self.frame_of_reference

    @property
    def frame_camera(self) -> Camera:
        """The camera of the frames (set by the processor)."""
        if self.camera is None:
            raise GeometryError("observations without a camera")
        return self.camera

    def pose_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The processed frames' poses as arrays in frame order: frame (F,) int, camera centre
        (F, 3) ENU m, camera axes (F, 3, 3), ground height (F,); built again only when poses
        were added or the list replaced."""
        n = len(self.frame_poses)
        key = (id(self.frame_poses), n)
        if self._poses is None or self._poses_key != key:
            self._poses_key = key
            f, _, C, R, gz = self.frame_poses.arrays()
            if n > 1 and (np.diff(f) < 0).any():  # segments joined out of order
                o = np.argsort(f, kind="stable")
                f, C, R, gz = f[o], C[o], R[o], gz[o]
            self._poses = (f, C, R, gz)
        return self._poses

    def compact_poses(self) -> None:
        """Every frame's pose is in: the pose log's spare room given back, and the pose table
        (views of the old columns) built again when next asked."""
        self.frame_poses.compact()
        self._poses, self._poses_key = None, (0, -1)

    def cameras_at(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The camera centre (N, 3) ENU m and the ground's height under it (N,) for frame
        indices (N,) (NaN for a frame without a pose)."""
        frames = np.asarray(frames)
        n = len(frames)
        C, gz = np.full((n, 3), np.nan), np.full(n, np.nan)
        if not self.frame_poses or not n:
            return C, gz
        pf, all_c, _, all_z = self.pose_table()
        i = np.clip(np.searchsorted(pf, frames), 0, len(pf) - 1)
        hit = pf[i] == frames
        C[hit], gz[hit] = all_c[i[hit]], all_z[i[hit]]
        return C, gz

    def on_planes(self, obs: Observations, plane_z: np.ndarray) -> np.ndarray:
        """Geotags (N, 3) of observations ``obs`` (N rows of this flight's) moved from their
        frame's plane onto the plane at ENU height ``plane_z`` (N,) m along each
        observation's ray (see geo.parallax; NaN: left where it is)."""
        g = obs.ground_enu.copy()
        C, _ = self.cameras_at(obs.frame)
        z = np.asarray(plane_z, float)
        h = np.where(np.isfinite(z), z - g[:, 2], 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            g[:, :2] = onto_plane(g[:, :2], C[:, :2], C[:, 2] - g[:, 2], h)
        g[:, 2] += h
        return np.where(np.isfinite(g), g, obs.ground_enu)

    def add(self, **cols: np.ndarray | float | None) -> None:
        """Append one frame's observations (every column of ``OBS_COLUMNS``, same length)."""
        self.add_table(Observations.of(**cols))

    def add_table(self, obs: Observations) -> None:
        """Append observations as they are (in frame order); every ``JOIN_CHUNKS`` chunks are
        joined into one (a frame's nine small arrays cost more than its rows), and with
        :meth:`spill_to` that one is written to disk and dropped from memory."""
        self._chunks.append(obs)
        if len(self._chunks) >= self._joined + JOIN_CHUNKS:
            self._chunks[self._joined :] = [Observations.concat(self._chunks[self._joined :])]
            if self._spill_dir is not None and not self._spill_failed:
                self._spill(self._chunks.pop())
            else:
                self._joined += 1

    def spill_to(self, directory: str | Path | None = None) -> None:
        """Keep the observations on disk from now on (a temporary folder in ``directory``,
        removed with this object): memory then does not grow with the flight's length; the
        per-track consumers read them a window of frames at a time (:meth:`track_windows`)."""
        if self._spill_dir is not None:
            return
        try:
            self._spill_dir = tempfile.TemporaryDirectory(prefix="fieldcount-obs-", dir=directory)
        except OSError as exc:  # no writable temporary folder: the rows stay in memory
            warnings.warn(f"observations kept in memory: {exc}", stacklevel=2)
            return
        chunks, self._chunks, self._joined = self._chunks, [], 0
        for c in chunks:
            self._spill(c)

    def _spill(self, obs: Observations) -> None:
        """``obs`` to disk; where that fails (a full disk) it stays in memory, and so do the
        chunks after it (one warning)."""
        if not len(obs):
            return
        assert self._spill_dir is not None
        path = Path(self._spill_dir.name) / f"{len(self._spilled):06d}.npz"
        try:
            np.savez(path, **{k: getattr(obs, k) for k in OBS_COLUMNS})
        except OSError as exc:
            warnings.warn(
                f"observations kept in memory from frame {obs.frame[0]}: {exc}", stacklevel=3
            )
            path.unlink(missing_ok=True)
            self._spill_failed = True  # the chunks already there stay, and are read
            self._chunks.append(obs)
            self._joined = len(self._chunks)
            return
        self._spilled.append((int(obs.frame[0]), int(obs.frame[-1]), len(obs), path))

    @staticmethod
    def _load(path: Path) -> Observations:
        with np.load(path) as z:
            return Observations(**{k: z[k] for k in OBS_COLUMNS})

    def chunks(self) -> Iterator[Observations]:
        """The observations in frame order, one stored chunk at a time."""
        for *_, path in self._spilled:
            yield self._load(path)
        yield from self._chunks

    def frames_rows(
        self, first_frame: int, last_frame: int, cache: dict[Path, Observations] | None = None
    ) -> Observations:
        """The observations of frames ``first_frame`` to ``last_frame`` (both included);
        ``cache``: the stored chunks read last time, reused and replaced by this call's."""
        seen = cache if cache is not None else {}
        loaded = {
            path: seen[path] if path in seen else self._load(path)
            for f0, f1, _, path in self._spilled
            if f1 >= first_frame and f0 <= last_frame
        }
        if cache is not None:
            cache.clear()
            cache.update(loaded)
        parts = [c.take_frames(first_frame, last_frame) for c in loaded.values()]
        parts += [c.take_frames(first_frame, last_frame) for c in self._chunks if len(c)]
        parts = [q for q in parts if len(q)]
        return Observations.concat(parts) if parts else Observations.empty()

    def track_windows(
        self, track_id: np.ndarray, first_frame: np.ndarray, last_frame: np.ndarray
    ) -> Iterator[tuple[np.ndarray, Observations]]:
        """Tracks (K,) with their frame spans, in groups: (indices into the K tracks, every
        observation of those tracks, in frame order). Each group's tracks start within
        ``WINDOW_FRAMES`` frames of each other, so a group's rows are bounded by the flight's
        density, not its length (tracks are short: one pass over a crown)."""
        order = np.argsort(first_frame, kind="stable")
        cache: dict[Path, Observations] = {}  # consecutive windows share chunks: read once
        i = 0
        while i < len(order):
            j = int(np.searchsorted(first_frame[order], first_frame[order[i]] + WINDOW_FRAMES))
            j = max(j, i + 1)
            pick = order[i:j]
            a, b = int(first_frame[pick].min()), int(last_frame[pick].max())
            obs = self.frames_rows(a, b, cache)
            yield pick, obs.take(np.isin(obs.track_id, track_id[pick]))
            i = j

    def table(self) -> Observations:
        """Every observation so far (in memory: the chunks joined once, and kept joined; on
        disk: read whole, for the consumers that need every row at once)."""
        if self._spilled:
            parts = list(self.chunks())
            return Observations.concat(parts) if parts else Observations.empty()
        if len(self._chunks) > 1:
            self._chunks = [Observations.concat(self._chunks)]
            self._joined = 1
        return self._chunks[0] if self._chunks else Observations.empty()

    def set_track_ids(self, track_id: np.ndarray) -> None:
        """Replace every observation's ``track_id`` (N,) (tracks found to be one)."""
        if len(track_id) != len(self):
            raise ValueError(f"{len(track_id)} track ids for {len(self)} observations")
        track_id = np.asarray(track_id, np.int64)
        a = 0

        def replace(c: Observations) -> Observations:
            nonlocal a
            c = dataclasses.replace(c, track_id=track_id[a : a + len(c)])
            a += len(c)
            return c

        self.map_chunks(replace)

    def map_chunks(self, fn: Callable[[Observations], Observations]) -> None:
        """Replace every stored chunk by ``fn(chunk)`` (same rows, in order; on disk too)."""
        for i, (f0, f1, n, path) in enumerate(self._spilled):
            c = fn(self._load(path))
            if len(c) != n:
                raise ValueError(f"{len(c)} rows for a chunk of {n}")
            np.savez(path, **{k: getattr(c, k) for k in OBS_COLUMNS})
            self._spilled[i] = (f0, f1, n, path)
        self._chunks = [fn(c) for c in self._chunks]

    def __getstate__(self) -> dict:
        # a spilled flight travels whole (a Dask segment's result): its files stay behind
        state = dict(self.__dict__)
        if self._spilled:
            state["_chunks"], state["_joined"] = [self.table()], 1
        state["_spill_dir"], state["_spilled"], state["_spill_failed"] = None, [], False
        state["_poses"], state["_poses_key"] = None, (0, -1)  # views of frame_poses: rebuilt
        return state

    def column(self, name: str) -> np.ndarray:
        """One column of every observation (see ``Observations``)."""
        return getattr(self.table(), name)

    def __len__(self) -> int:
        return sum(c[2] for c in self._spilled) + sum(len(c) for c in self._chunks)

    frame = property(lambda self: self.column("frame"))
    t_utc = property(lambda self: self.column("t_utc"))
    track_id = property(lambda self: self.column("track_id"))
    uv = property(lambda self: self.column("uv"))
    partial = property(lambda self: self.column("partial"))
    diameter_m = property(lambda self: self.column("diameter_m"))
    score = property(lambda self: self.column("score"))
    ground_enu = property(lambda self: self.column("ground_enu"))
    shading_enu = property(lambda self: self.column("shading_enu"))
    relief_m = property(lambda self: self.column("relief_m"))


class FrameProcessor:
    """The per-frame work shared by post-flight, batch and live processing: pose -> camera,
    camera motion, detection, tracking, geotags; observations appended to ``out``.

    Each ``observers`` member's ``frame_done`` is called after each frame (the annotated
    video, the live map).
    """

    def __init__(
        self,
        camera: Camera,
        fps: float,
        frame_of_reference: LocalFrame,
        settings: Settings | None = None,
        frames_total: int = 0,
        observers: Sequence[FrameObserver] = (),
    ):
        self.st = (settings or Settings()).for_video()
        self.cam = camera
        self.tracker = Tracker(self.st.tracking, (camera.width, camera.height), fps, keep_log=False)
        self.out = TrackedVideo(
            frames_total=frames_total, frame_of_reference=frame_of_reference, camera=camera
        )
        self.out.skipped = {"no_pose": 0, "no_ground": 0}
        self.observers = tuple(observers)
        self.prev_pose: tuple[np.ndarray, np.ndarray] | None = None
        self.prev_grey: np.ndarray | None = None
        grey_scale = min(1.0, MOTION_WIDTH_PX / camera.width)
        self.grey_size = (
            round(camera.width * grey_scale),
            round(camera.height * grey_scale),
        )
        # the grey copy's own scale per axis (its sides are rounded each on its own)
        self.img_scale = axis_scales((camera.width, camera.height), self.grey_size)
        # the corners' tracking window's half sides in full-resolution pixels (2,)
        self.window_half_px = 0.5 * KLT_WINDOW_PX / self.img_scale
        # the whole factor each frame is first averaged by: its width stays at least the
        # motion step's (``MOTION_WIDTH_PX``); 1 with ``REDUCE_FRAMES`` off
        self.reduce_by = (
            block_factor(camera.width, camera.height, 1.0 / grey_scale) if REDUCE_FRAMES else 1
        )
        self.corners = PointTracker()
        self.ground = GroundParallax(fps)
        # each frame's heights above the ground, for the detector to tell a cover crop from
        # crowns (either backend): where those heights drop ground-level green anyway
        standing_m = self.st.survey.height_filter_m
        self.relief = (
            ReliefTracker(camera, self.grey_size, fps, standing_m)
            if standing_m is not None and self.st.detection.relief
            else None
        )
        # the ground the frames are geotagged on: None, the home altitude's plane
        self.ground_model = ground_model(self.st.geolocation, frame_of_reference)
        # seconds spent: image motion, detection, geotags (the detections' ground points and
        # sunlit sides, the observations' rows), tracking, the ground's parallax; and waiting
        # for the decoder (added by the caller that reads the frames)
        self.t_mot = self.t_det = self.t_geo = self.t_trk = self.t_par = self.t_wait = 0.0
        self.t_rel = 0.0  # the relief (where heights judge the tracks)
        self.t_rel_frame = 0.0  # this frame's relief, where the detector asked for it

    def skip(self, k: int, reason: str) -> None:
        """A frame that cannot be used (no pose, sky, undecodable): counted, motion reset."""
        self.out.skipped[reason] = self.out.skipped.get(reason, 0) + 1
        self.out.skipped_frames.append((k, reason))
        self.prev_pose = None
        self.corners.reset()
        if self.relief is not None:
            self.relief.reset()

    def process(self, k: int, t_utc: float, frame: np.ndarray | DecodedFrame, poses: Poses) -> int:
        """One frame (BGR uint8, or as decoded: made into pixels at the resolution each step
        takes) with its pose (``Poses`` of length 1); returns the detections tracked."""
        st, cam, out = self.st, self.cam, self.out
        img = frame if isinstance(frame, DecodedFrame) else DecodedFrame(frame)
        if not poses.valid[0]:
            self.skip(k, "no_pose")
            return 0
        C, R = camera_poses(cam, poses.pos_enu, poses.R_enu_body, poses.R_enu_mount)
        C, R = C[0], R[0]
        ground_z = self._ground_z(C, R, float(C[2] - poses.height_m[0]))
        # crowns stand above the ground: their geotags and sizes are taken on their own plane
        crown_z = ground_z + st.geolocation.crown_height_m
        try:
            gsd = gsd_at_centre(C, R, cam, crown_z)
        except Exception:  # the principal ray misses the ground: a frame of sky
            self.skip(k, "no_ground")
            return 0
        t0 = time.perf_counter()
        warp = None
        motion = st.tracking.motion
        # one whole-block average of the frame serves the motion step's grey copy and, where
        # the detector takes it, the detection: the full-resolution frame is read once (at 4K
        # that read is the frame work's largest cost); made only when one of them uses it
        n = self.reduce_by
        n_det = n if n <= max_reduction(gsd, st.detection) else 1
        image_motion = motion in ("image", "both")
        grey_needed = image_motion or self.relief is not None
        small = img.reduced(n) if n > 1 and (grey_needed or n_det > 1) else None
        g = None
        if grey_needed:
            if small is None:
                small = img.bgr()
            g = shrink(cv2.cvtColor(small, cv2.COLOR_BGR2GRAY), self.grey_size)
        if image_motion and g is not None:
            if self.prev_grey is not None:
                warp = image_warp(self.prev_grey, g, self.img_scale, self.corners)
            self.prev_grey = g
        if warp is None and motion in ("telemetry", "both") and self.prev_pose is not None:
            warp = telemetry_warp(self.prev_pose[0], self.prev_pose[1], C, R, cam, crown_z)
        t1 = time.perf_counter()
        relief_of = None
        if self.relief is not None and g is not None:
            self.relief.add(k, g, C, R, ground_z)
            relief_of = self._relief_now
        t_relief = time.perf_counter()

        def gsd_here(uv: np.ndarray) -> np.ndarray:  # metres per pixel at pixels (N, 2)
            return gsd_at_pixels(uv, C, R, cam, crown_z)

        if n_det > 1 and small is not None:
            det = detect_canopies(
                small,
                gsd,
                st.detection,
                gsd_at=gsd_here,
                reduced_by=n_det,
                relief=relief_of,
                standing_m=st.survey.height_filter_m or 0.0,
            )
        else:
            det = detect_canopies(
                img.bgr(),
                gsd,
                st.detection,
                gsd_at=gsd_here,
                relief=relief_of,
                standing_m=st.survey.height_filter_m or 0.0,
            )
        t_detected = time.perf_counter()
        ground, _ = pixel_to_ground(det.uv, C, R, cam, crown_z)
        t2 = time.perf_counter()
        fa = self.tracker.step(
            k,
            det.uv,
            partial=det.partial,
            diameter_m=det.diameter_m,
            score=det.score,
            warp=warp,
            ground_xy=ground[:, :2],
        )
        t3 = time.perf_counter()
        self._ground_corners(k, det, C, R, crown_z)
        t4 = time.perf_counter()
        shade = np.zeros((len(det), 2))
        if det.shading is not None and len(det):
            # the image-axis shading vector on the ground: where the sunlit side of the crown is
            gu, _ = pixel_to_ground(det.uv + [1.0, 0.0], C, R, cam, crown_z)
            gv_, _ = pixel_to_ground(det.uv + [0.0, 1.0], C, R, cam, crown_z)
            eu, ev = gu[:, :2] - ground[:, :2], gv_[:, :2] - ground[:, :2]
            scale = np.maximum(np.linalg.norm(eu, axis=1), 1e-9)[:, None]
            shade = (det.shading[:, :1] * eu + det.shading[:, 1:2] * ev) / scale
        out.add(
            frame=np.full(len(det), k),
            t_utc=np.full(len(det), t_utc),
            track_id=fa.track_id,
            uv=det.uv,
            partial=det.partial,
            diameter_m=det.diameter_m,
            score=det.score,
            ground_enu=ground,
            shading_enu=shade,
            relief_m=det.relief_m,
        )
        out.frames_processed += 1
        t5 = time.perf_counter()
        self.t_mot += t1 - t0
        self.t_det += t_detected - t_relief - self.t_rel_frame
        self.t_rel += t_relief - t1 + self.t_rel_frame
        self.t_rel_frame = 0.0
        self.t_geo += (t2 - t_detected) + (t5 - t4)
        self.t_trk += t3 - t2
        self.t_par += t4 - t3
        pose = FramePose(k, t_utc, C, R, ground_z)
        out.frame_poses.append(pose)
        self.prev_pose = (C, R)
        if self.observers:
            result = FrameResult(img.bgr(), pose, det, fa.track_id, ground)
            for obs in self.observers:
                obs.frame_done(result)
        return len(det)

    def _relief_now(self) -> Relief | None:
        """This frame's heights above the ground (the detector asks on every frame), timed
        apart from the detection."""
        assert self.relief is not None
        t = time.perf_counter()
        rel = self.relief.relief()
        # a carried relief's whole map is warped only where the classical chain asks for it (a
        # frame with a cover, or with enough vegetation to ask the relief whether it has one:
        # 1.0 ms a 480x270 copy on one core), inside the detection's time
        self.t_rel_frame += time.perf_counter() - t
        return rel

    def _ground_z(self, C: np.ndarray, R: np.ndarray, home_plane_z: float) -> float:
        """The ground's ENU height this frame is geotagged on: the home altitude's plane (the
        pose's own height above it), the configured constant plane, or the DEM where the
        view's centre meets it (the home plane, counted, where it does not)."""
        gm = self.ground_model
        if gm is None:
            return home_plane_z
        centre = np.array([[self.cam.cx, self.cam.cy]])
        pts, ok = ray_to_ground(C, pixel_to_ray_enu(centre, R, self.cam), gm)
        if not ok[0] or not np.isfinite(pts[0, 2]):
            self.out.off_ground_model += 1
            return home_plane_z
        return float(pts[0, 2])

    def _ground_corners(
        self, k: int, det: Detections, C: np.ndarray, R: np.ndarray, plane_z: float
    ) -> None:
        """This frame's tracked image corners off the detected crowns, geotagged on the
        ENU plane z = 0 (the home altitude's, whatever plane the frame's crowns are on: every
        parallax fit shares it), into the ground's parallax sums."""
        pts, ids = self.corners.points, self.corners.ids
        if pts is None or ids is None or not len(pts):
            return
        uv = to_full_res(pts.reshape(-1, 2), self.img_scale)  # back to full-resolution pixels
        off = windows_off_crowns(uv, self.window_half_px, det.uv, det.radius_px)
        uv, ids = uv[off], ids[off]
        g, _ = pixel_to_ground(uv, C, R, self.cam, FIT_PLANE_Z)
        self.ground.add(k, ids, g[:, :2], C[:2], float(C[2] - FIT_PLANE_Z))

    def result(self) -> TrackedVideo:
        """The observations so far with the tracks summarised (call again for a newer one)."""
        out = self.out
        if self.tracker.alias:  # frame by frame: a chunk holds whole frames
            tracker = self.tracker
            out.map_chunks(
                lambda c: dataclasses.replace(
                    c, track_id=tracker.relabel(c.frame, c.track_id, c.diameter_m)
                )
            )
        # the observations are the tracker's log: summarised once, from them
        out.ground_reference = self.ground.reference()
        out.tracks = summarise_video(out)
        out.confirmed, out.intermittent = counted_tracks(
            out,
            confirmed_tracks(out.tracks, self.st.tracking.min_hits),
            self.st.tracking.min_seen_rate,
        )
        out.track_stats = {
            "reidentified": self.tracker.reidentified,
            "crown_pieces": self.tracker.pieces,
            "intermittent": len(out.intermittent),
        }
        n = max(out.frames_processed, 1)
        out.timings_ms = {
            "decode_wait": 1000 * self.t_wait / n,
            "motion": 1000 * self.t_mot / n,
            "detect": 1000 * self.t_det / n,
            "geotag": 1000 * self.t_geo / n,
            "track": 1000 * self.t_trk / n,
            "parallax": 1000 * self.t_par / n,
            "relief": 1000 * self.t_rel / n,
        }
        return out


def windows_off_crowns(
    uv: np.ndarray, half_px: np.ndarray, crown_uv: np.ndarray, crown_radius_px: np.ndarray
) -> np.ndarray:
    """Corners (N,) bool at ``uv`` (N, 2) taken for the ground: away from every crown
    (centres ``crown_uv`` (M, 2), equivalent radii ``crown_radius_px`` (M,)) by its widened
    radius (``CROWN_MARGIN`` radii plus ``CROWN_MARGIN_PX``), and with their tracking windows
    (half sides ``half_px`` (2,) along x and y) clear of every crown whose widened radius is
    within the window's half side (the window's distance from the crown's centre under that
    radius). All pixels full-resolution."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    if not len(crown_uv):
        return np.ones(len(uv), bool)
    r = CROWN_MARGIN * np.asarray(crown_radius_px, float)[None, :] + CROWN_MARGIN_PX
    delta = np.abs(uv[:, None, :] - np.asarray(crown_uv, float)[None, :, :])
    on = (delta**2).sum(-1) < r**2
    small = r <= float(np.min(half_px))  # (1, M): a crown the window can hold
    gap = np.maximum(delta - np.asarray(half_px, float), 0.0)
    in_window = small & ((gap**2).sum(-1) < r**2)
    return ~(on | in_window).any(1)


def track_spans(tv: TrackedVideo) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every track's id, first and last frame (K,) int each, ids ascending, in one pass over
    the observations (pieces of crowns, -1, are no track)."""
    ids, first, last = [], [], []
    for c in tv.chunks():
        ok = c.track_id >= 0
        if not ok.any():
            continue
        u, inv = np.unique(c.track_id[ok], return_inverse=True)
        f = c.frame[ok]
        lo, hi = np.full(len(u), np.iinfo(np.int64).max), np.full(len(u), -1)
        np.minimum.at(lo, inv, f)
        np.maximum.at(hi, inv, f)
        ids.append(u)
        first.append(lo)
        last.append(hi)
    if not ids:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    u, inv = np.unique(np.concatenate(ids), return_inverse=True)
    lo, hi = np.full(len(u), np.iinfo(np.int64).max), np.full(len(u), -1)
    np.minimum.at(lo, inv, np.concatenate(first))
    np.maximum.at(hi, inv, np.concatenate(last))
    return u, lo, hi


def summarise_video(tv: TrackedVideo) -> dict[int, TrackSummary]:
    """Every track's summary (see ``summarise``), ids ascending, read a window at a time."""
    ids, first, last = track_spans(tv)
    out: dict[int, TrackSummary] = {}
    for _, obs in tv.track_windows(ids, first, last):
        out.update(summarise(obs.frame, obs.track_id, obs.partial, obs.diameter_m, obs.score))
    return dict(sorted(out.items()))


def seen_in_view(tv: TrackedVideo, tracks: list[TrackSummary]) -> tuple[np.ndarray, np.ndarray]:
    """Per track (K,): the frames it was detected well inside the image, and the frames its
    crown (the median of its full-canopy geotags) was well inside the image by the frames'
    poses (``in_view``) from its first detection to its last and on, either way, for as long
    as it stays in view (``_frames_in_view``). (K,) int each; a track without a full-canopy
    geotag gets 0 frames in view."""
    k = len(tracks)
    hits_in, frames_in = np.zeros(k, int), np.zeros(k, int)
    cam = tv.camera
    if cam is None or not tv.frame_poses or not k:
        return hits_in, frames_in
    pf, C, R, _ = tv.pose_table()
    ids = np.array([s.track_id for s in tracks], np.int64)
    first = np.array([s.first_frame for s in tracks], np.int64)
    last = np.array([s.last_frame for s in tracks], np.int64)
    X = np.full((k, 3), np.nan)
    for pick, obs in tv.track_windows(ids, first, last):
        tid, fr, g = obs.track_id, obs.frame, obs.ground_enu
        det_in = in_view(obs.uv, cam.width, cam.height)
        full = ~obs.partial & np.isfinite(g[:, 0])
        srt = np.argsort(tid, kind="stable")
        st_tid = tid[srt]
        for j in pick:
            t = ids[j]
            rows = srt[np.searchsorted(st_tid, t) : np.searchsorted(st_tid, t, "right")]
            hits_in[j] = len(np.unique(fr[rows[det_in[rows]]]))
            rf = rows[full[rows]]
            if len(rf):
                X[j] = np.median(g[rf], axis=0)
    a = np.searchsorted(pf, first)
    b = np.searchsorted(pf, last, "right")
    has = np.flatnonzero(np.isfinite(X[:, 0]))
    if not len(has):
        return hits_in, frames_in
    # the other tracks of the same crown (a track broken and begun again within a pass):
    # a track's view is followed out no farther than where another one of them takes over
    d = np.array([tracks[j].diameter_m for j in has], float)
    radius = np.maximum(np.nan_to_num(d, nan=SAME_CROWN_MIN_M), SAME_CROWN_MIN_M)
    near = cKDTree(X[has, :2]).query_ball_point(X[has, :2], radius)
    for q, j in enumerate(has):
        others = has[[n for n in near[q] if n != q]]
        lo = max([min(int(b[o]), int(a[j])) for o in others if a[o] < a[j]] + [0])
        hi = min([max(int(a[o]), int(b[j])) for o in others if b[o] > b[j]] + [len(pf)])
        frames_in[j] = _frames_in_view(X[j], C, R, cam, int(a[j]), int(b[j]), lo, hi)
    return hits_in, frames_in


# tracks whose crowns lie this close (m; or within the crown's diameter, if wider) are taken
# for one crown when following its view out (see seen_in_view)
SAME_CROWN_MIN_M = 1.0
# frames looked at per step while following a crown's view out from its track's span
VIEW_BLOCK = 64


def _frames_in_view(
    X: np.ndarray,
    C: np.ndarray,
    R: np.ndarray,
    cam: Camera,
    a: int,
    b: int,
    lo_limit: int = 0,
    hi_limit: int | None = None,
) -> int:
    """The frames (of poses ``C`` (F, 3) ENU m, ``R`` (F, 3, 3)) in which the point ``X`` (3,)
    ENU m is well inside the image (``in_view``): those of the span ``a:b`` and, on each side
    of it within ``lo_limit:hi_limit``, the unbroken run of them that the span continues. A
    crown in view for a whole pass but detected in three of its frames is a flicker, not a
    tree: judged over its span alone it would look seen every time."""
    hi_limit = len(C) if hi_limit is None else hi_limit

    def seen(lo: int, hi: int) -> np.ndarray:
        return _in_view_of_poses(X, C[lo:hi], R[lo:hi], cam)

    n = int(seen(a, b).sum())
    lo = a
    while lo > lo_limit:  # back from the span's start while the point stays in view
        s = max(lo_limit, lo - VIEW_BLOCK)
        v = seen(s, lo)
        run = len(v) - (int(np.flatnonzero(~v)[-1]) + 1 if (~v).any() else 0)
        n += run
        if run < len(v):
            break
        lo = s
    hi = b
    while hi < hi_limit:  # and on from its end
        e = min(hi_limit, hi + VIEW_BLOCK)
        v = seen(hi, e)
        run = int(np.flatnonzero(~v)[0]) if (~v).any() else len(v)
        n += run
        if run < len(v):
            break
        hi = e
    return n


# the confidence with which a track's detection rate must be below the flight's to drop it
SEEN_RATE_CONFIDENCE = 0.8


def surely_below(hits: np.ndarray, frames: np.ndarray, rate: float) -> np.ndarray:
    """Where ``hits`` (K,) detections in ``frames`` (K,) in view are surely (the rate's upper
    Clopper-Pearson bound at ``SEEN_RATE_CONFIDENCE``) a rate below ``rate`` (K,) bool: a
    crown seen briefly (7 of 24 frames in a blurred flight) is not judged on chance, a flicker
    (3 of 100) is."""
    n = np.maximum(frames, hits)
    upper = np.where(
        hits < n, beta.ppf(SEEN_RATE_CONFIDENCE, hits + 1, np.maximum(n - hits, 1)), 1.0
    )
    return upper < rate


def views_of(tv: TrackedVideo, xy_enu: np.ndarray) -> list[np.ndarray]:
    """For each ground point ``xy_enu`` (N, 2) ENU m (on the ground under each frame's
    camera, the pose table's ground height), the processed frames (sorted, int) whose image
    holds it well inside (``in_view``), over the whole flight."""
    cam = tv.camera
    if cam is None or not tv.frame_poses:
        return [np.zeros(0, np.int64) for _ in range(len(xy_enu))]
    pf, C, R, gz = tv.pose_table()
    out = []
    for x, y in np.asarray(xy_enu, float).reshape(-1, 2):
        X = np.column_stack([np.full(len(C), x), np.full(len(C), y), gz])
        out.append(pf[_in_view_of_poses(X, C, R, cam)])
    return out


def _in_view_of_poses(X: np.ndarray, C: np.ndarray, R: np.ndarray, cam: Camera) -> np.ndarray:
    """Whether the ENU point ``X`` (3,) m, or one per pose (F, 3), is in front of the camera
    and well inside its image (``in_view``) at each pose (``C`` (F, 3) ENU m, ``R`` (F, 3, 3))
    (F,) bool."""
    pc = np.einsum("ni,nij->nj", X - C, R)  # world_to_camera, pose by pose
    out = pc[:, 2] > 1e-9
    out[out] = in_view(cam.project(pc[out]), cam.width, cam.height)
    return out


def counted_tracks(
    tv: TrackedVideo, candidates: list[TrackSummary], min_seen_rate: float, min_frames: int = 10
) -> tuple[list[TrackSummary], list[TrackSummary]]:
    """The confirmed tracks that count, and those dropped as intermittent: a crown in
    plain view is detected in nearly every frame, while a weed clump or a patch of cover crop
    at the detector's thresholds comes and goes. The rate that is normal for this flight is
    the median over the tracks seen well in view for ``min_frames`` or more frames (blur or a
    harsh light lower it for every crown alike); such a track detected in fewer than
    ``min_seen_rate`` times that rate does not count."""
    if min_seen_rate <= 0 or not candidates:
        return list(candidates), []
    hits_in, frames_in = seen_in_view(tv, candidates)
    judged = frames_in >= min_frames
    if judged.sum() < 10:  # too few tracks to know what is normal here
        return list(candidates), []
    rate = np.minimum(hits_in / np.maximum(frames_in, 1), 1.0)
    normal = float(np.median(rate[judged]))
    drop = judged & surely_below(hits_in, frames_in, min_seen_rate * normal)
    return (
        [s for s, d in zip(candidates, drop, strict=True) if not d],
        [s for s, d in zip(candidates, drop, strict=True) if d],
    )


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
    observers: Sequence[FrameObserver] = (),
    info: VideoInfo | None = None,
) -> TrackedVideo:
    """Every frame ``start:stop:stride`` of a video file, streamed (see FrameProcessor);
    ``info``: the file's facts where the caller probed it already."""
    st = settings or Settings()
    vf = VideoFile(video, info)
    info = vf.info
    cam = (
        camera
        if (camera.width, camera.height) == (info.width, info.height)
        else camera.scaled(info.width, info.height)
    )
    fp = FrameProcessor(cam, info.fps / stride, traj.frame, st, info.frame_count, observers)
    fp.out.spill_to()  # a flight's observations on disk: memory flat in its length
    n_expected = len(range(start, stop if stop is not None else info.frame_count, stride))
    frames = vf.decoded(start=start, stop=stop, stride=stride)
    done = 0
    try:
        while True:
            t_ask = time.perf_counter()
            item = next(frames, None)
            fp.t_wait += time.perf_counter() - t_ask  # the decoder behind the frame work
            if item is None:
                break
            k, t_s, frame = item
            done += 1
            t_utc = video_start_utc + t_s
            if progress is not None:
                progress(done, n_expected)
            poses = traj.poses_at(np.array([t_utc]), st.geolocation.max_pose_gap_s)
            fp.process(k, t_utc, frame, poses)
    finally:
        frames.close()
    for k in vf.undecodable:
        if (k - start) % stride == 0:
            fp.skip(k, "undecodable")
    fp.out.compact_poses()  # the file's frames are all in
    return fp.result()

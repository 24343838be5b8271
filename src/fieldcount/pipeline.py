"""Post-flight processing: a video and its telemetry log in, the tree inventory out.

``process_flight`` reads the log, puts the video on the vehicle clock, detects and tracks every
frame with its pose (streamed: bounded memory), geotags every observation, builds the inventory
(one tree per track, passes merged) and writes the outputs of DESIGN (so far: trees.csv,
trees.geojson, tracks.csv, track_summary.csv, footprints.geojson, flight_path.geojson,
summary.json). Every file is written under a temporary name and renamed into place.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._version import __version__
from .config import CameraConfig, Settings, load_camera
from .errors import InputFileError, SyncError
from .export.coverage import write_coverage
from .export.results import surveyed_area, trees_columns, write_results
from .export.summary import RunSummary
from .export.tables import TREE_COLUMNS, tree_rows, write_track_summary_csv, write_tracks_csv
from .frames.processor import TrackedVideo, track_video
from .geo.camera import Camera
from .memory import release_freed_memory
from .sizes import SIZE_CLASSES
from .survey.trees import Inventory, build_inventory
from .sync import (
    MIN_POSE_SHARE,
    PoseOverlap,
    SyncResult,
    pose_overlap,
    resolve_sync,
)
from .telemetry import Trajectory, read_log
from .timeutil import format_utc
from .video.source import VideoInfo, probe_video

__all__ = [
    "FlightResult",
    "PreparedFlight",
    "process_flight",
    "prepare_flight",
    "track_flight",
    "finish_flight",
    "check_overlap",
    "ResultSet",
    "release_freed_memory",
]


@dataclass(frozen=True)
class FlightResult:
    """One processed flight: its results folder, the inventory, the tracked observations, the
    sync and the summary (``summary.json``'s content)."""

    out_dir: str
    inventory: Inventory
    tracked: TrackedVideo
    sync: SyncResult
    summary: dict


def systematic_sigma_m(prep: PreparedFlight, tv: TrackedVideo, st: Settings) -> float:
    """The per-axis geotag error no pass averages out, at nadir from the flight's median
    height: the GNSS accuracy the log reports and the attitude and height errors of the
    settings' error budget (geo/uncertainty.py)."""
    from .geo.uncertainty import ErrorBudget, ground_sigma_m

    if not tv.frame_poses:
        return float("nan")
    _, _, C, _, ground_z = tv.frame_poses.arrays()
    heights = C[:, 2] - ground_z
    H = float(np.median(heights))
    h_acc = prep.trajectory.h_acc_m
    h = float(np.nanmedian(h_acc)) if len(h_acc) and np.isfinite(h_acc).any() else None
    budget = ErrorBudget.from_config(st.geolocation)
    return float(
        ground_sigma_m(
            np.array([[0.0, 0.0, 0.0]]), np.array([0.0, 0.0, H]), prep.camera, budget, h_acc_m=h
        )[0]
    )


@dataclass(frozen=True)
class PreparedFlight:
    """A flight ready for its frames: the video's facts, the camera, the trajectory and the
    sync (what every segment of a batch needs; picklable)."""

    video: str
    info: VideoInfo
    camera_config: CameraConfig
    camera: Camera
    trajectory: Trajectory
    sync: SyncResult
    log_warnings: tuple[str, ...]
    timings: dict[str, float]

    def for_outputs(self) -> PreparedFlight:
        """This flight once its frames are tracked: the log's facts without its samples
        (:meth:`Trajectory.facts_only`), all that :func:`finish_flight` reads of it."""
        return dataclasses.replace(self, trajectory=self.trajectory.facts_only())


def prepare_flight(
    video: str | Path,
    telemetry: str | Path | Trajectory,
    camera: str | Path | CameraConfig,
    *,
    video_start: str | None = None,
    time_offset_s: float | None = None,
    sync: str | None = None,
    sysid: int | None = None,
) -> PreparedFlight:
    """Read the log, probe the video, load the camera and put the video on the vehicle clock."""
    info = probe_video(video)
    cam_cfg = camera if isinstance(camera, CameraConfig) else load_camera(camera)
    cam = Camera.from_config(cam_cfg)
    if (cam.width, cam.height) != (info.width, info.height):
        cam = cam.scaled(info.width, info.height)
    timings: dict[str, float] = {}
    t = time.perf_counter()
    log_warnings: list[str] = []
    if isinstance(telemetry, Trajectory):
        traj = telemetry
    else:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            traj = read_log(telemetry, sysid=sysid)
        log_warnings = [str(w.message) for w in caught]
    timings["telemetry_s"] = time.perf_counter() - t
    t = time.perf_counter()
    sres = resolve_sync(
        traj, str(video), cam, video_start=video_start, time_offset_s=time_offset_s, method=sync
    )
    timings["sync_s"] = time.perf_counter() - t
    return PreparedFlight(str(video), info, cam_cfg, cam, traj, sres, tuple(log_warnings), timings)


def track_flight(
    prep: PreparedFlight,
    settings: Settings | None = None,
    *,
    start: int = 0,
    stop: int | None = None,
    stride: int = 1,
    progress: Callable[[int, int], None] | None = None,
    annotated_video: str | Path | None = None,
) -> TrackedVideo:
    """Detect, track and geotag frames ``start:stop:stride`` of a prepared flight; with
    ``annotated_video``, also write the annotated frames there."""
    st = settings or Settings()
    av = None
    if annotated_video is not None:
        from .export.annotate import AnnotatedVideo

        av = AnnotatedVideo(
            annotated_video,
            prep.info.fps / stride,
            (prep.info.width, prep.info.height),
            st.tracking.min_hits,
            camera=prep.camera,
        )

    ok = False
    try:
        tv = track_video(
            prep.video,
            prep.trajectory,
            prep.camera,
            prep.sync.video_start_utc,
            st,
            start=start,
            stop=stop,
            stride=stride,
            progress=progress,
            observers=() if av is None else (av,),
            info=prep.info,
        )
        ok = True
    finally:
        if av is not None:
            av.close(ok)
    return tv


def _make_out(out_dir: str | Path) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputFileError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    return out


class ResultSet:
    """The result-set contract of ``process``: every output is written into a staging folder
    beside ``--out`` and moved into place as one set when the run succeeds, so ``--out``
    never mixes two runs and a failed run leaves nothing (nor an empty folder) behind.

    ``check()`` runs before any frame: an existing non-empty ``--out`` is refused unless
    ``overwrite``; a folder that cannot be written is found then, not after the last frame.
    """

    def __init__(self, out_dir: str | Path, overwrite: bool = False) -> None:
        self.out = Path(out_dir)
        self.overwrite = overwrite
        self.staging: Path | None = None

    def check(self) -> None:
        """Refuse an ``--out`` that is a file, or holds a run, unless ``overwrite``."""
        out = self.out
        if out.exists() and not out.is_dir():
            raise InputFileError(f"{out}: exists and is not a folder (--out expects a folder)")
        if out.is_dir() and any(out.iterdir()) and not self.overwrite:
            raise InputFileError(
                f"{out}: the output folder holds an earlier run; give --overwrite to replace "
                "it, or another --out"
            )

    def holds(self, path: str | Path) -> bool:
        """True when ``path`` lies inside ``--out``."""
        return Path(path).absolute().is_relative_to(self.out.absolute())

    def open(self) -> Path:
        """Create the staging folder (after the inputs passed their checks)."""
        import tempfile

        self.check()
        parent = self.out.absolute().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.staging = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.staging-", dir=parent))
        except OSError as exc:
            raise InputFileError(
                f"{parent}: cannot write the output folder there ({exc.strerror})"
            ) from None
        return self.staging

    def commit(self) -> Path:
        """Move the staged set into ``--out`` (an earlier run there is replaced whole)."""
        import shutil

        assert self.staging is not None
        old = None
        if self.out.exists():
            old = self.staging.with_name(self.staging.name.replace("staging", "old"))
            self.out.rename(old)
        self.staging.rename(self.out)
        self.staging = None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.out

    def discard(self) -> None:
        """Remove the staging folder (a failed run leaves nothing behind)."""
        import shutil

        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None


def check_overlap(
    prep: PreparedFlight,
    settings: Settings,
    start: int = 0,
    stop: int | None = None,
    stride: int = 1,
    allow_partial: bool = False,
) -> PoseOverlap:
    """The time-overlap check before any frame: frames that will get a pose. Below
    ``MIN_POSE_SHARE`` a :class:`SyncError` naming both time ranges and the likely cause,
    unless ``allow_partial``."""
    n = prep.info.frame_count
    ks = np.arange(start, n if stop is None else min(stop, n), stride)
    ov = pose_overlap(
        prep.trajectory,
        prep.sync.video_start_utc,
        ks / prep.info.fps if prep.info.fps > 0 else ks * 0.0,
        settings.geolocation.max_pose_gap_s,
    )
    if ov.share < MIN_POSE_SHARE and not allow_partial:
        raise SyncError(
            f"{prep.video}: {ov.describe()}: {ov.likely_cause()}; check --video-start / "
            "--time-offset and the log, or give --allow-partial"
        )
    return ov


def process_flight(
    video: str | Path,
    telemetry: str | Path | Trajectory,
    camera: str | Path | CameraConfig,
    out_dir: str | Path,
    *,
    settings: Settings | None = None,
    video_start: str | None = None,
    time_offset_s: float | None = None,
    sync: str | None = None,
    sysid: int | None = None,
    start: int = 0,
    stop: int | None = None,
    stride: int = 1,
    progress: Callable[[int, int], None] | None = None,
    annotated_video: str | Path | None = None,
    overwrite: bool = False,
    allow_partial: bool = False,
) -> FlightResult:
    """Process one flight into ``out_dir`` (see module doc).

    The inputs are checked first (video, log, camera, sync, the time overlap of video and
    log); only then is a staging folder made beside ``out_dir``, and the outputs move into
    ``out_dir`` as one set at the end (:class:`ResultSet`). An ``out_dir`` holding an earlier
    run is refused unless ``overwrite``; less than half the frames with a pose is refused
    unless ``allow_partial``.

    Example:
        >>> res = process_flight("f.mp4", "f.tlog", "sony_dsc_h90", "out",
        ...                      video_start="2026-05-01T10:00:40Z")  # doctest: +SKIP
        >>> res.inventory.count, res.summary["health"]["verdict"]  # doctest: +SKIP
        (142, 'ok')
    """
    t_all = time.perf_counter()
    st = (settings or Settings()).for_video()  # the summary records what the frames used
    rs = ResultSet(out_dir, overwrite)
    rs.check()
    prep = prepare_flight(
        video,
        telemetry,
        camera,
        video_start=video_start,
        time_offset_s=time_offset_s,
        sync=sync,
        sysid=sysid,
    )
    release_freed_memory()  # the log's parsed messages
    overlap = check_overlap(prep, st, start, stop, stride, allow_partial)
    staging = rs.open()
    if annotated_video is not None and rs.holds(annotated_video):
        # inside --out: written with the set, or it would be lost when the set moves in
        annotated_video = staging / Path(annotated_video).absolute().relative_to(rs.out.absolute())
        annotated_video.parent.mkdir(parents=True, exist_ok=True)
    try:
        t = time.perf_counter()
        tv = track_flight(
            prep,
            st,
            start=start,
            stop=stop,
            stride=stride,
            progress=progress,
            annotated_video=annotated_video,
        )
        frames_s = time.perf_counter() - t
        prep = prep.for_outputs()  # every frame has its pose: the log's samples go
        release_freed_memory()  # the frame loop's per-frame arrays and the log's samples
        res = finish_flight(
            prep,
            tv,
            staging,
            st,
            start=start,
            stop=stop,
            stride=stride,
            frames_s=frames_s,
            t_all=t_all,
            overlap=overlap,
        )
        final = rs.commit()
    except BaseException:
        rs.discard()
        raise
    return dataclasses.replace(res, out_dir=str(final))


def _height_summary(inv: Inventory, tv: TrackedVideo) -> dict:
    """``summary.json`` ``survey.crown_heights``: how many trees have a crown height from their
    parallax, its median and quartiles, and how many ground corners anchored it."""
    h = inv.height_m if inv.height_m is not None else np.zeros(0)
    ok = h[np.isfinite(h)]
    ref = tv.ground_reference
    out: dict = {
        "trees_with_height": int(len(ok)),
        "ground_corner_tracks": len(ref) if ref is not None else 0,
    }
    if len(ok):
        q = np.percentile(ok, [25, 50, 75])
        out.update(
            median_m=round(float(q[1]), 3),
            quartiles_m=[round(float(q[0]), 3), round(float(q[2]), 3)],
        )
    return out


def finish_flight(
    prep: PreparedFlight,
    tv: TrackedVideo,
    out_dir: str | Path,
    settings: Settings | None = None,
    *,
    start: int = 0,
    stop: int | None = None,
    stride: int = 1,
    frames_s: float = float("nan"),
    t_all: float | None = None,
    overlap: PoseOverlap | None = None,
    amend: Callable[[RunSummary], None] | None = None,
) -> FlightResult:
    """From tracked frames to the outputs: the inventory, every file of DESIGN, the analytics.
    ``amend`` adds the caller's sections to the summary (live, batch) before it is written,
    once."""
    st = settings or Settings()
    out = _make_out(out_dir)
    t_all = time.perf_counter() if t_all is None else t_all
    info, cam_cfg, traj, sres = prep.info, prep.camera_config, prep.trajectory, prep.sync
    log_warnings = list(prep.log_warnings)
    timings = dict(prep.timings)
    timings["frames_s"] = frames_s
    t = time.perf_counter()
    inv = build_inventory(
        tv,
        st.survey,
        systematic_sigma_m=systematic_sigma_m(prep, tv, st),
        height_systematic_sd_m=st.geolocation.height_sigma_m,
    )
    timings["survey_s"] = time.perf_counter() - t
    release_freed_memory()  # the survey's windows of observations
    t = time.perf_counter()
    write_tracks_csv(tv, out / "tracks.csv", inv.tree_of_track, plane_of_track=inv.plane_of_track)
    write_track_summary_csv(tv, out / "track_summary.csv")
    area_m2, coverage = write_coverage(tv, out, st.output.footprint_every)
    release_freed_memory()  # the footprints' union (GEOS) before the analytics
    export_notes: list[str] = []
    timings["export_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_all
    classes = {c: int((inv.size_class == c).sum()) for c in SIZE_CLASSES}
    summary = RunSummary(
        fieldcount_version=__version__,
        counts={
            "trees": inv.count,
            "size_classes": classes,
            "tracks_confirmed": len(tv.confirmed),
            "tracks_started": len(tv.tracks),
        },
        tracking=dict(tv.track_stats),
        area_covered_ha=area_m2 / 1e4,
        inputs={  # file names only: a results folder moves between machines
            "video": Path(prep.video).name,
            "frames": info.frame_count,
            "fps": info.fps,
            "size": [info.width, info.height],
            "telemetry": Path(traj.source).name if traj.source else traj.source,
            "log_kind": traj.kind,
            "sysid": traj.sysid,
            "home": list(traj.home),
        },
        sync={
            "video_start_utc": format_utc(sres.video_start_utc),
            "method": sres.method,
            "confidence": sres.confidence,
            "detail": sres.describe(),
            "assumed_utc": sres.assumed_utc,
        },
        frames={
            "processed": tv.frames_processed,
            "detections": len(tv),
            "skipped": tv.skipped,
            # geotagged on the home altitude's plane: their view left the DEM (geolocation)
            "off_ground_model": tv.off_ground_model,
            "range": [start, stop],
            "stride": stride,
        },
        telemetry={
            "clock": traj.clock.method,
            "skipped": traj.skipped,
            "warnings": list(traj.warnings) + [w for w in log_warnings if w not in traj.warnings],
        },
        outputs=sorted(p.name for p in out.iterdir() if not p.name.startswith(".")),
        output_notes=export_notes,
        survey={
            "merge_radius_m": inv.merge_radius_m,
            "flat_patches_rejected": inv.flat_rejected,
            "joined_at_one_grid_place": inv.lattice_joined,
            "fragments_dropped": inv.fragments_dropped,
            "low_green_dropped": inv.low_rejected,
            "heightless_dropped": inv.heightless_dropped,
            "away_from_standing_dropped": inv.outside_dropped,
            "ground_level_trees_dropped": inv.ground_level_dropped,
            "pieces_of_standing_crowns_dropped": inv.pieces_dropped,
            "ground_level_filter": (
                "stood_aside"
                if inv.height_filter_stood_aside
                else "on"
                if st.survey.height_filter_m is not None
                else "off"
            ),
            "crown_heights": _height_summary(inv, tv),
        },
        settings=dataclasses.asdict(st),
        camera=dataclasses.asdict(cam_cfg),
        timings={
            **timings,
            "ms_per_frame": {k: round(v, 3) for k, v in tv.timings_ms.items()},
            "fps": tv.frames_processed / max(timings["frames_s"], 1e-9)
            if np.isfinite(timings["frames_s"])
            else None,
        },
    )
    if overlap is not None:
        summary.time_overlap = overlap.as_dict()
    # the analytics (and the health verdict, which needs the planting grid) on the trees and
    # the coverage exactly as written, and the summary in its JSON form: `fieldcount report`
    # on this folder gives the same files
    t = time.perf_counter()
    summary = summary.normalised()
    trees = trees_columns(TREE_COLUMNS, tree_rows(inv))
    write_results(out, summary, trees, surveyed_area(coverage, out / "coverage.geojson"), st)
    summary.timings["analytics_s"] = time.perf_counter() - t
    if amend is not None:
        amend(summary)
    summary.write(out / "summary.json")
    return FlightResult(str(out), inv, tv, sres, summary.to_dict())

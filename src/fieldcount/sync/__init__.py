"""Sync: the video's frames joined to the telemetry's UTC time base (a start time, an offset, a
camera event, or the image motion matched to the poses), and how much of the video the log
covers."""

from .join import (
    MIN_POSE_SHARE,
    ImageMotion,
    PoseOverlap,
    SyncResult,
    measure_image_motion,
    pose_overlap,
    predict_image_motion,
    resolve_sync,
    sync_auto,
    sync_from_event,
    sync_from_offset,
    sync_from_start,
)

__all__ = [
    "MIN_POSE_SHARE",
    "ImageMotion",
    "PoseOverlap",
    "SyncResult",
    "measure_image_motion",
    "pose_overlap",
    "predict_image_motion",
    "resolve_sync",
    "sync_auto",
    "sync_from_event",
    "sync_from_offset",
    "sync_from_start",
]

"""Frames: the per-frame work shared by post-flight, live and batch processing (pose -> camera,
image motion, detection, geotags, tracking) and its observations."""

from .processor import FrameProcessor, TrackedVideo, counted_tracks, seen_in_view, track_video

__all__ = ["FrameProcessor", "TrackedVideo", "counted_tracks", "seen_in_view", "track_video"]

"""Frame sources with per-frame times."""

from .source import VideoFile, VideoInfo, probe_video

__all__ = ["VideoFile", "VideoInfo", "probe_video"]

"""Video: frame sources with per-frame times, and the image motion between frames."""

from .motion import image_warp, telemetry_warp
from .source import VideoFile, VideoInfo, probe_video

__all__ = ["VideoFile", "VideoInfo", "image_warp", "probe_video", "telemetry_warp"]

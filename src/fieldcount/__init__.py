"""fieldcount: count and map orchard trees from UAV video and MAVLink telemetry.

The public API; everything the command line does is reachable from here.
"""

from ._version import __version__
from .config import (
    CameraConfig,
    DetectionConfig,
    GeolocationConfig,
    MountConfig,
    OutputConfig,
    Settings,
    SurveyConfig,
    TrackingConfig,
    load_camera,
    load_settings,
)
from .detect import Detections, detect_canopies
from .errors import (
    ConfigError,
    EvaluationError,
    FieldcountError,
    GeometryError,
    InputFileError,
    ScenarioError,
    SyncError,
    TelemetryError,
    VideoError,
)
from .evaluate import Evaluation, TrackScores, TreeScores, evaluate, score_tracks, score_trees
from .geo import Camera, LocalFrame
from .pipeline import FlightResult, process_flight
from .sim import Scenario, load_scenario, simulate
from .sync import SyncResult, resolve_sync
from .telemetry import Poses, Trajectory, read_log

__all__ = [
    "__version__",
    "Camera",
    "CameraConfig",
    "ConfigError",
    "DetectionConfig",
    "Detections",
    "Evaluation",
    "EvaluationError",
    "FieldcountError",
    "FlightResult",
    "GeolocationConfig",
    "GeometryError",
    "InputFileError",
    "LocalFrame",
    "MountConfig",
    "OutputConfig",
    "Poses",
    "Scenario",
    "ScenarioError",
    "Settings",
    "SurveyConfig",
    "SyncError",
    "SyncResult",
    "TelemetryError",
    "TrackScores",
    "TrackingConfig",
    "Trajectory",
    "TreeScores",
    "VideoError",
    "detect_canopies",
    "evaluate",
    "load_camera",
    "load_scenario",
    "load_settings",
    "process_flight",
    "read_log",
    "resolve_sync",
    "score_tracks",
    "score_trees",
    "simulate",
]

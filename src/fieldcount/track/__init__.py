"""Tracking: Kalman filter bank, camera-motion-aware prediction, assignment, life cycle."""

from .kalman import KalmanBank, cv_matrices
from .motion import image_warp, telemetry_warp
from .tracker import FrameAssignment, Tracker, TrackSummary

__all__ = [
    "FrameAssignment",
    "KalmanBank",
    "TrackSummary",
    "Tracker",
    "cv_matrices",
    "image_warp",
    "telemetry_warp",
]

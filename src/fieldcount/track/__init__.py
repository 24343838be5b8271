"""Tracking: the Kalman filter bank, camera-motion-aware prediction, assignment and the
track life cycle."""

from .kalman import KalmanBank, cv_matrices
from .tracker import FrameAssignment, Tracker, TrackSummary

__all__ = ["FrameAssignment", "KalmanBank", "TrackSummary", "Tracker", "cv_matrices"]

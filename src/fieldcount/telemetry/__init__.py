"""Telemetry: flight logs (tlog, DataFlash, ULog) to a UTC-timed Trajectory, and video sync."""

from .reader import detect_log_kind, read_log
from .trajectory import ClockReport, Poses, Trajectory

__all__ = ["ClockReport", "Poses", "Trajectory", "detect_log_kind", "read_log"]

"""Synthetic orchards and flights with ground truth: video, MAVLink .tlog, truth files."""

from .draped import DrapedGround
from .scenario import (
    FlightConfig,
    GnssConfig,
    OrchardConfig,
    Scenario,
    SizeMix,
    SunConfig,
    TelemetrySimConfig,
    VideoSimConfig,
    load_scenario,
    scenario_path,
)
from .simulate import SimulatedFlight, prepare, simulate

__all__ = [
    "DrapedGround",
    "FlightConfig",
    "GnssConfig",
    "OrchardConfig",
    "Scenario",
    "SimulatedFlight",
    "SizeMix",
    "SunConfig",
    "TelemetrySimConfig",
    "VideoSimConfig",
    "load_scenario",
    "prepare",
    "scenario_path",
    "simulate",
]

"""Scenario files of the simulator: one frozen dataclass per TOML table, validated."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..config import (
    Validated,
    from_mapping,
    problem,
    read_toml,
    setting,
    shipped_or_path,
    to_toml,
)
from ..errors import ConfigError, ScenarioError
from ..timeutil import parse_utc

__all__ = [
    "SizeMix",
    "OrchardConfig",
    "SunConfig",
    "AppearanceConfig",
    "TerrainConfig",
    "Look",
    "draw_look",
    "FlightConfig",
    "GnssConfig",
    "TelemetrySimConfig",
    "VideoSimConfig",
    "Scenario",
    "load_scenario",
    "scenario_path",
]


@dataclass(frozen=True)
class SizeMix(Validated):
    """Share of each size class and the canopy diameters drawn for it (uniform in range)."""

    small: float = setting(0.1, lo=0.0, hi=1.0)
    young: float = setting(0.2, lo=0.0, hi=1.0)
    large: float = setting(0.7, lo=0.0, hi=1.0)
    small_range_m: tuple[float, float] = setting((0.8, 1.4), lo=0.1, hi=20.0)
    young_range_m: tuple[float, float] = setting((1.6, 2.4), lo=0.1, hi=20.0)
    large_range_m: tuple[float, float] = setting((2.6, 3.4), lo=0.1, hi=20.0)
    # total tree heights per class: a bigger crown in its class stands taller (see make_orchard)
    small_height_m: tuple[float, float] = setting((1.0, 2.0), lo=0.0, hi=60.0)
    young_height_m: tuple[float, float] = setting((2.0, 3.5), lo=0.0, hi=60.0)
    large_height_m: tuple[float, float] = setting((2.5, 5.0), lo=0.0, hi=60.0)

    def _check(self) -> None:
        if abs(self.small + self.young + self.large - 1.0) > 1e-6:
            raise problem("large", "small + young + large = 1", self.large)
        for name in (
            "small_range_m",
            "young_range_m",
            "large_range_m",
            "small_height_m",
            "young_height_m",
            "large_height_m",
        ):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise problem(name, "[min, max] with min <= max", [lo, hi])


@dataclass(frozen=True)
class OrchardConfig(Validated):
    """Planting lattice, trees, weeds, cover crop, soil."""

    rows: int = setting(6, lo=1, hi=500)
    trees_per_row: int = setting(25, lo=1, hi=5000)
    row_spacing_m: float = setting(6.0, lo=0.5, hi=100.0)
    tree_spacing_m: float = setting(4.0, lo=0.3, hi=100.0)
    row_azimuth_deg: float = setting(20.0, lo=0.0, hi=360.0, doc="direction of the rows")
    field_offset_m: tuple[float, float] = setting(
        (35.0, 40.0), lo=-5000.0, hi=5000.0, doc="field centre east, north of home"
    )
    position_jitter_m: float = setting(0.15, lo=0.0, hi=5.0)
    missing_fraction: float = setting(0.05, lo=0.0, hi=0.9)
    class_edges_m: tuple[float, float] = setting(
        (1.5, 2.5), lo=0.05, hi=50.0, doc="small < edge0 <= young < edge1 <= large"
    )
    sizes: SizeMix = field(default_factory=SizeMix)
    outline_irregularity: float = setting(0.10, lo=0.0, hi=0.4)
    colour_variation: float = setting(0.12, lo=0.0, hi=0.6)
    crown_depth_fraction: tuple[float, float] = setting(
        (0.45, 0.7), lo=0.05, hi=1.0, doc="crown depth / tree height (the crown's vertical extent)"
    )
    crown_shape: Literal["plane", "dome"] = setting(
        "plane", doc="a crown drawn on one plane at its centre height, or as a solid dome"
    )
    weeds_per_ha: float = setting(300.0, lo=0.0, hi=200000.0)
    weed_diameter_m: tuple[float, float] = setting((0.1, 0.4), lo=0.01, hi=2.0)
    cover_crop: bool = False
    cover_crop_width_m: float = setting(2.0, lo=0.1, hi=50.0)
    cover_crop_greenness: float = setting(0.5, lo=0.0, hi=1.0)
    soil_rgb: tuple[int, int, int] = setting((150, 118, 88), lo=0, hi=255)

    def _check(self) -> None:
        if self.class_edges_m[0] >= self.class_edges_m[1]:
            raise problem(
                "class_edges_m", "[small_max, young_max] increasing", list(self.class_edges_m)
            )


@dataclass(frozen=True)
class SunConfig(Validated):
    """The sun of a simulated flight: its direction and how dark the shadows are."""

    azimuth_deg: float = setting(135.0, lo=0.0, hi=360.0)
    elevation_deg: float = setting(50.0, lo=5.0, hi=90.0)
    shadow_strength: float = setting(0.45, lo=0.0, hi=0.95)


@dataclass(frozen=True)
class AppearanceConfig(Validated):
    """How the field looks: each range is drawn from (uniformly, with the scenario's seed) once
    per flight and recorded in ``scenario.json``, so a detector tuned to one look meets
    another. The defaults are the look of the first scenarios (sunny, textured crowns on soil);
    ``grass``, ``overcast`` and ``high`` draw from wide ranges."""

    overcast_probability: float = setting(
        0.0, lo=0.0, hi=1.0, doc="chance of an overcast sky: no lit side, soft faint shadows"
    )
    crown_texture: tuple[float, float] = setting(
        (0.22, 0.22), lo=0.0, hi=0.6, doc="leaf texture amplitude (brightness std / mean)"
    )
    ground_cover: tuple[float, float] = setting(
        (0.0, 0.0), lo=0.0, hi=1.0, doc="share of the ground under green grass or cover crop"
    )
    cover_greenness: tuple[float, float] = setting((0.55, 0.55), lo=0.0, hi=1.0)
    soil_jitter: float = setting(0.0, lo=0.0, hi=0.5, doc="relative change of the soil colour")
    white_balance: float = setting(0.0, lo=0.0, hi=0.3, doc="std of the per-channel gains")
    exposure: tuple[float, float] = setting((1.0, 1.0), lo=0.3, hi=2.0, doc="overall gain")
    bitrate_mbps: tuple[float, float] | None = setting(
        None, lo=0.5, hi=200.0, doc="H.264 re-encode at a drawn bitrate (needs ffmpeg); None: off"
    )

    def _check(self) -> None:
        for name in ("crown_texture", "ground_cover", "cover_greenness", "exposure"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise problem(name, "[min, max] with min <= max", [lo, hi])


@dataclass(frozen=True)
class TerrainConfig(Validated):
    """The ground's shape (a DEM), drawn once per flight from these ranges (its own random
    stream) and recorded in ``scenario.json``: a plane rising ``slope_percent`` toward a drawn
    azimuth, plus smooth hills about ``undulation_m`` high and ``undulation_wavelength_m`` long.
    Home, where the flight's altitudes are measured from, stays at height 0. Default: flat."""

    slope_percent: tuple[float, float] = setting(
        (0.0, 0.0), lo=0.0, hi=30.0, doc="the mean slope, rise per 100 m of run"
    )
    slope_azimuth_deg: tuple[float, float] = setting(
        (0.0, 360.0), lo=0.0, hi=360.0, doc="the direction the ground rises toward"
    )
    undulation_m: tuple[float, float] = setting((0.0, 0.0), lo=0.0, hi=30.0)
    undulation_wavelength_m: float = setting(100.0, lo=10.0, hi=5000.0)

    def _check(self) -> None:
        for name in ("slope_percent", "slope_azimuth_deg", "undulation_m"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise problem(name, "[min, max] with min <= max", [lo, hi])


@dataclass(frozen=True)
class Look:
    """One flight's drawn appearance (see :class:`AppearanceConfig`)."""

    overcast: bool
    crown_texture: float
    ground_cover: float
    cover_greenness: float
    soil_gain_rgb: tuple[float, float, float]
    wb_gain_bgr: tuple[float, float, float]
    exposure: float
    bitrate_mbps: float | None

    def as_dict(self) -> dict[str, Any]:
        """The section as plain values (``scenario.json``)."""
        return dataclasses.asdict(self)


def draw_look(cfg: AppearanceConfig, rng: Any) -> Look:
    """Draw one flight's look from ``cfg`` with a numpy Generator."""

    def u(r: tuple[float, float]) -> float:
        return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])

    soil = tuple(float(g) for g in 1.0 + cfg.soil_jitter * rng.uniform(-1, 1, 3))
    wb = tuple(float(g) for g in np.clip(rng.normal(1.0, cfg.white_balance, 3), 0.6, 1.4))
    return Look(
        overcast=bool(rng.random() < cfg.overcast_probability),
        crown_texture=u(cfg.crown_texture),
        ground_cover=u(cfg.ground_cover),
        cover_greenness=u(cfg.cover_greenness),
        soil_gain_rgb=soil,  # type: ignore[arg-type]
        wb_gain_bgr=wb,  # type: ignore[arg-type]
        exposure=u(cfg.exposure),
        bitrate_mbps=None if cfg.bitrate_mbps is None else u(cfg.bitrate_mbps),
    )


@dataclass(frozen=True)
class FlightConfig(Validated):
    """Lawnmower survey along the rows, with take-off, transit and disturbances."""

    altitude_m: float = setting(30.0, lo=3.0, hi=500.0, doc="above home")
    speed_mps: float = setting(5.0, lo=0.3, hi=30.0)
    turn_speed_mps: float = setting(3.0, lo=0.3, hi=30.0)
    climb_rate_mps: float = setting(3.0, lo=0.3, hi=20.0)
    accel_mps2: float = setting(1.5, lo=0.1, hi=10.0)
    side_overlap: float = setting(0.6, lo=0.0, hi=0.95)
    passes: int | None = setting(None, lo=1, hi=1000, doc="None: enough to cover the rows")
    lead_in_m: float = setting(12.0, lo=0.0, hi=1000.0)
    wind_speed_mps: float = setting(2.0, lo=0.0, hi=25.0)
    wind_from_deg: float = setting(270.0, lo=0.0, hi=360.0)
    gust_deg: float = setting(0.8, lo=0.0, hi=20.0, doc="std of roll/pitch disturbance")
    gust_tau_s: float = setting(1.5, lo=0.05, hi=60.0)
    yaw_wobble_deg: float = setting(0.5, lo=0.0, hi=30.0)
    vibration_deg: float = setting(0.08, lo=0.0, hi=5.0)
    height_wobble_m: float = setting(0.15, lo=0.0, hi=20.0)
    lateral_wobble_m: float = setting(0.15, lo=0.0, hi=20.0)
    video_lead_s: float = setting(2.0, lo=0.0, hi=600.0, doc="video starts before pass 1")
    video_tail_s: float = setting(2.0, lo=0.0, hi=600.0)
    max_video_s: float | None = setting(None, lo=0.5, hi=36000.0, doc="cut the video short")


@dataclass(frozen=True)
class GnssConfig(Validated):
    """Reported-position errors: a random-walk drift plus noise, and an attitude bias."""

    fix_type: int = setting(6, lo=0, hi=8, doc="GPS_FIX_TYPE: 3 = 3D, 5 = RTK float, 6 = RTK fixed")
    drift_m: float = setting(0.02, lo=0.0, hi=50.0, doc="horizontal drift std after 100 s")
    noise_m: float = setting(0.01, lo=0.0, hi=10.0)
    alt_drift_m: float = setting(0.05, lo=0.0, hi=50.0, doc="height drift std after 100 s")
    hdop: float = setting(0.6, lo=0.3, hi=50.0)
    h_acc_m: float = setting(0.02, lo=0.001, hi=100.0)
    satellites: int = setting(22, lo=0, hi=80)
    attitude_bias_deg: float = setting(0.1, lo=0.0, hi=10.0)
    attitude_noise_deg: float = setting(0.03, lo=0.0, hi=10.0)
    lock_after_s: float = setting(12.0, lo=0.0, hi=600.0, doc="boot to first fix")


@dataclass(frozen=True)
class TelemetrySimConfig(Validated):
    """The .tlog: message rates, vehicle clock, and the radio link's latency."""

    boot_utc: str = setting("2026-05-01T09:59:00Z", doc="UTC of time_boot_ms = 0")
    log_start_s: float = setting(5.0, lo=0.0, hi=3600.0, doc="after boot")
    takeoff_s: float = setting(25.0, lo=0.0, hi=36000.0, doc="after boot")
    position_hz: float = setting(10.0, lo=10.0, hi=100.0)
    attitude_hz: float = setting(25.0, lo=20.0, hi=400.0)
    gps_hz: float = setting(5.0, lo=1.0, hi=20.0)
    latency_s: float = setting(0.35, lo=0.0, hi=10.0)
    jitter_s: float = setting(0.1, lo=0.0, hi=10.0, doc="mean of the exponential jitter")
    burst_every_s: float = setting(25.0, lo=0.0, hi=3600.0, doc="0: no bursts")
    burst_s: float = setting(1.5, lo=0.0, hi=60.0, doc="extra delay at a burst's peak")
    loss_fraction: float = setting(0.005, lo=0.0, hi=0.5)
    system_time_jitter_ms: float = setting(2.0, lo=0.0, hi=1000.0)

    def _check(self) -> None:
        try:
            parse_utc(self.boot_utc)
        except ConfigError:
            raise problem(
                "boot_utc", "an ISO 8601 UTC time like 2026-05-01T09:59:00Z", self.boot_utc
            ) from None
        if self.takeoff_s < self.log_start_s:
            raise problem("takeoff_s", f">= log_start_s ({self.log_start_s})", self.takeoff_s)


@dataclass(frozen=True)
class VideoSimConfig(Validated):
    """The simulated video: frame rate, size (default the camera's), start and encoding."""

    fps: float = setting(25.0, lo=1.0, hi=240.0)
    width: int | None = setting(None, lo=16, hi=8000, doc="None: the camera's")
    height: int | None = setting(None, lo=16, hi=8000)
    blur_fraction: float = setting(0.02, lo=0.0, hi=1.0)
    blur_exposure_s: float = setting(0.02, lo=0.0, hi=0.5, doc="exposure of blurred frames")
    exposure_drift: float = setting(0.05, lo=0.0, hi=0.5)
    noise_sigma: float = setting(2.0, lo=0.0, hi=40.0, doc="grey levels")
    vignetting: float = setting(0.12, lo=0.0, hi=0.8)
    texture_oversample: float = setting(1.3, lo=0.5, hi=4.0, doc="ground texels per pixel")

    def _check(self) -> None:
        if (self.width is None) != (self.height is None):
            raise problem("height", "width and height together", self.height)


@dataclass(frozen=True)
class Scenario(Validated):
    """A whole simulated flight: orchard, flight, camera, telemetry, sun, look, terrain and
    video, from a scenario TOML (``sim_logs/``); validated like a settings file."""

    name: str = "unnamed"
    description: str = ""
    seed: int = setting(0, lo=0, hi=2**63 - 1)
    camera: str = setting("sony_dsc_h90", doc="camera profile name or path")
    home_lat_deg: float = setting(-34.45, lo=-89.0, hi=89.0)
    home_lon_deg: float = setting(150.88, lo=-180.0, hi=180.0)
    home_alt_amsl_m: float = setting(120.0, lo=-500.0, hi=9000.0)
    orchard: OrchardConfig = field(default_factory=OrchardConfig)
    sun: SunConfig = field(default_factory=SunConfig)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    flight: FlightConfig = field(default_factory=FlightConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    telemetry: TelemetrySimConfig = field(default_factory=TelemetrySimConfig)
    video: VideoSimConfig = field(default_factory=VideoSimConfig)

    def _check(self) -> None:
        if self.gnss.lock_after_s > self.telemetry.takeoff_s:
            raise problem(
                "gnss.lock_after_s",
                f"<= telemetry.takeoff_s ({self.telemetry.takeoff_s})",
                self.gnss.lock_after_s,
            )

    def replace(self, **sections: Any) -> Scenario:
        """A copy with some fields of some sections changed, e.g.
        ``replace(orchard={"rows": 2}, seed=3)``; validated like a file."""
        data = dataclasses.asdict(self)
        for key, value in sections.items():
            if isinstance(value, dict):
                data[key] = {**data[key], **value}
            else:
                data[key] = value
        return from_mapping(Scenario, _tuples_to_lists(data), source=f"scenario {self.name}")

    def to_toml(self) -> str:
        """The scenario as a TOML file that loads back to it."""
        return to_toml(self)


def _tuples_to_lists(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _tuples_to_lists(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, tuple):
        return list(obj)
    return obj


def scenario_path(name_or_path: str | Path) -> Path:
    """A scenario file by path, or by the name of a shipped one (``calm``, ``demo``, ...)."""
    try:
        return shipped_or_path(name_or_path, ("sim_logs",), "scenario")
    except ConfigError as exc:  # the scenario's own class, same one-line message
        raise ScenarioError(str(exc)) from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario TOML (one line naming the file and key on any problem)."""
    p = scenario_path(name_or_path)
    data = read_toml(p)
    try:
        return from_mapping(Scenario, data, source=str(p))
    except ConfigError as exc:  # same one-line message, as the scenario's own class
        raise ScenarioError(str(exc)) from None

"""How far a geotag can be off: a horizontal standard deviation per ground point.

Independent error sources, added in quadrature (metres, 1 sigma, horizontal):

- GNSS: the receiver's horizontal accuracy (``h_acc``, or eph);
- attitude: an angle error delta turns the ray; on flat ground at height H the point moves by
  H * delta / cos^2(theta) along the tilt (theta the ray's angle from nadir), so 1 deg at 50 m
  straight down is 0.87 m;
- sync: a time error dt at ground speed v moves the camera, and the point, by v * dt;
- height: an error dH moves an oblique point by dH * tan(theta) (nothing at nadir);
- the pixel: the detector's centroid error in pixels times the ground size of a pixel there
  (r / f / cos(theta)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import GeolocationConfig
from .camera import Camera

__all__ = ["ErrorBudget", "ground_sigma_m"]


@dataclass(frozen=True)
class ErrorBudget:
    """The 1-sigma error sources of a geotag: attitude (rad), sync (s), height above ground (m),
    GNSS horizontal (m), and the pixel error of a crown centre."""

    attitude_sigma_rad: float = np.radians(0.5)
    sync_sigma_s: float = 0.02
    height_sigma_m: float = 0.3
    pixel_sigma_px: float = 1.0
    default_h_acc_m: float = 2.0  # when the log does not say

    @classmethod
    def from_config(cls, cfg: GeolocationConfig, pixel_sigma_px: float = 1.0) -> ErrorBudget:
        """The error budget of the geolocation settings."""
        return cls(
            np.radians(cfg.attitude_sigma_deg), cfg.sync_sigma_s, cfg.height_sigma_m, pixel_sigma_px
        )


def ground_sigma_m(
    points_enu: np.ndarray,
    C_enu: np.ndarray,
    camera: Camera,
    budget: ErrorBudget,
    *,
    h_acc_m: float | None = None,
    speed_mps: float = 0.0,
) -> np.ndarray:
    """Horizontal 1-sigma error (N,) of ground points (N, 3) seen from camera centre C."""
    P = np.asarray(points_enu, float).reshape(-1, 3)
    C = np.asarray(C_enu, float)
    rel = P - C
    r = np.linalg.norm(rel, axis=1)
    H = np.maximum(C[2] - P[:, 2], 1e-6)
    cos_t = np.clip(H / np.maximum(r, 1e-9), 1e-3, 1.0)
    tan_t = np.sqrt(np.maximum(1.0 - cos_t**2, 0.0)) / cos_t
    gnss = budget.default_h_acc_m if h_acc_m is None or not np.isfinite(h_acc_m) else h_acc_m
    att = H * budget.attitude_sigma_rad / cos_t**2
    sync = speed_mps * budget.sync_sigma_s
    height = budget.height_sigma_m * tan_t
    pix = budget.pixel_sigma_px * r / camera.fx / cos_t
    return np.sqrt(gnss**2 + att**2 + sync**2 + height**2 + pix**2)

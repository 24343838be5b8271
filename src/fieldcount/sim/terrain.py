"""The simulated field's terrain: a gentle slope with smooth undulations (a DEM).

Heights are ENU z in metres, 0 at home (the take-off point, where the flight's altitudes are
measured from). A flight flies at a constant altitude above home, as a survey mission does, so
over a slope its height above the ground changes: what the processing must measure, not assume.
The DEM is drawn per flight (its own random stream) from :class:`TerrainConfig`; the default
is flat, and then nothing in a flight changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .scenario import TerrainConfig

__all__ = ["FLAT", "Terrain", "draw_terrain"]

# undulations are the sum of this many plane waves (directions and phases drawn): smooth hills
# and hollows with no one direction
N_WAVES = 3
# each wave's length is drawn within this factor either side of the configured one
WAVELENGTH_SPREAD = 1.4


@dataclass(frozen=True, eq=False)
class Terrain:
    """z(x, y) = slope . (x, y) + sum_i a_i cos(k_i . (x, y) + phi_i) - z(0, 0).

    ``slope_enu`` (2,) is the gradient (m per m east, north); ``wave_k`` (W, 2) the waves'
    vectors (rad per m), ``wave_amp_m`` (W,) and ``wave_phase_rad`` (W,) their amplitudes and
    phases. Also a ground model for :func:`fieldcount.geo.ray_to_ground` (``height_enu``)."""

    slope_enu: np.ndarray = field(default_factory=lambda: np.zeros(2))
    wave_k: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    wave_amp_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wave_phase_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def flat(self) -> bool:
        """The ground is the plane z = 0 everywhere."""
        return not np.any(self.slope_enu) and not np.any(self.wave_amp_m)

    def _raw(self, xy: np.ndarray) -> np.ndarray:
        z = xy @ self.slope_enu
        if len(self.wave_amp_m):
            z = z + (self.wave_amp_m * np.cos(xy @ self.wave_k.T + self.wave_phase_rad)).sum(-1)
        return z

    def height_enu(self, xy_enu: np.ndarray) -> np.ndarray:
        """The ground's height (ENU z, m) under ENU points (N, 2) -> (N,)."""
        xy = np.atleast_2d(np.asarray(xy_enu, float))[:, :2]
        if self.flat:
            return np.zeros(len(xy))
        return self._raw(xy) - float(self._raw(np.zeros((1, 2)))[0])

    def range_m(
        self, extent: tuple[float, float, float, float], step_m: float = 2.0
    ) -> tuple[float, float]:
        """Lowest and highest ground (m) over ``extent`` = (xmin, xmax, ymin, ymax) ENU m,
        sampled every ``step_m`` (the waves are tens of metres long)."""
        if self.flat:
            return 0.0, 0.0
        xmin, xmax, ymin, ymax = extent
        xs = np.arange(xmin, xmax + step_m, step_m)
        ys = np.arange(ymin, ymax + step_m, step_m)
        X, Y = np.meshgrid(xs, ys)
        z = self.height_enu(np.column_stack([X.ravel(), Y.ravel()]))
        return float(z.min()), float(z.max())

    def as_dict(self) -> dict[str, Any]:
        """The drawn terrain as plain values (``scenario.json``)."""
        grad = float(np.hypot(*self.slope_enu))
        return {
            "slope_percent": 100.0 * grad,
            "slope_azimuth_deg": math.degrees(math.atan2(*self.slope_enu)) % 360.0 if grad else 0.0,
            "waves": [
                {
                    "amplitude_m": float(a),
                    "wavelength_m": float(2.0 * math.pi / np.hypot(*k)),
                    "azimuth_deg": math.degrees(math.atan2(k[0], k[1])) % 360.0,
                    "phase_rad": float(p),
                }
                for k, a, p in zip(self.wave_k, self.wave_amp_m, self.wave_phase_rad, strict=True)
            ],
        }


FLAT = Terrain()


def draw_terrain(cfg: TerrainConfig, rng: np.random.Generator) -> Terrain:
    """One flight's terrain drawn from ``cfg`` (a numpy Generator of its own stream)."""
    if cfg.slope_percent[1] <= 0.0 and cfg.undulation_m[1] <= 0.0:
        return FLAT  # nothing drawn

    def u(r: tuple[float, float]) -> float:
        return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])

    grad = u(cfg.slope_percent) / 100.0
    az = math.radians(u(cfg.slope_azimuth_deg))  # the direction the ground rises toward
    slope = grad * np.array([math.sin(az), math.cos(az)])
    amp_total = u(cfg.undulation_m)
    if amp_total <= 0.0:
        return Terrain(slope_enu=slope)
    lam = cfg.undulation_wavelength_m * np.exp(
        rng.uniform(-math.log(WAVELENGTH_SPREAD), math.log(WAVELENGTH_SPREAD), N_WAVES)
    )
    dirs = rng.uniform(0.0, 2.0 * math.pi, N_WAVES)
    k = (2.0 * math.pi / lam)[:, None] * np.column_stack([np.sin(dirs), np.cos(dirs)])
    # the waves' sum has about amp_total / sqrt(2) RMS: hills about amp_total high
    amp = np.full(N_WAVES, amp_total / math.sqrt(N_WAVES))
    phase = rng.uniform(0.0, 2.0 * math.pi, N_WAVES)
    return Terrain(slope_enu=slope, wave_k=k, wave_amp_m=amp, wave_phase_rad=phase)

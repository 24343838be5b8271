"""Ground models: flat (home altitude or a constant), or a DEM GeoTIFF.

A ray meets a DEM by iteration: intersect the horizontal plane at the current height guess,
read the terrain height there, repeat until the height settles (centimetres within a few steps
for survey geometry: rays within ~45 deg of nadir over terrain flatter than the ray).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from scipy.ndimage import map_coordinates

from ..config import GeolocationConfig
from ..errors import GeometryError, InputFileError
from .camera import Camera, pixel_to_ray_enu
from .frames import LocalFrame

__all__ = [
    "FlatGround",
    "DemGround",
    "GroundModel",
    "ground_model",
    "ray_to_ground",
    "pixel_to_terrain",
]


class GroundModel(Protocol):
    """Anything that gives the ground's height under points: a flat ground, a DEM, a
    simulated terrain."""

    def height_enu(self, xy_enu: np.ndarray) -> np.ndarray:
        """The ground's height (ENU z, m) under ENU points (N, 2) -> (N,); NaN where unknown."""
        ...


@dataclass(frozen=True)
class FlatGround:
    """Horizontal ground at ENU height ``z_m`` (0 = home altitude)."""

    z_m: float = 0.0

    def height_enu(self, xy_enu: np.ndarray) -> np.ndarray:
        """The ground's height (ENU z, m) under ENU points (N, 2)."""
        return np.full(len(np.atleast_2d(xy_enu)), self.z_m)


@dataclass(frozen=True)
class DemGround:
    """Terrain heights from a DEM GeoTIFF (any CRS; heights in metres, as the file's vertical
    datum: AMSL for most DEMs, matching MAVLink altitudes), sampled bilinearly."""

    path: str
    frame: LocalFrame
    _z: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))
    _inv: Any = field(repr=False, default=None)  # rasterio's inverse Affine
    _to_crs: Any = field(repr=False, default=None)  # pyproj Transformer to the DEM's CRS

    @classmethod
    def open(cls, path: str | Path, frame: LocalFrame) -> DemGround:
        """A DEM GeoTIFF as ground, in the flight's local frame (needs rasterio)."""
        try:
            import rasterio
        except ImportError:
            raise GeometryError(
                "a DEM ground needs rasterio: pip install 'fieldcount[gis]'"
            ) from None
        from pyproj import Transformer

        p = Path(path)
        if not p.exists():
            raise InputFileError(f"{p}: no such file")
        try:
            with rasterio.open(p) as ds:
                if ds.crs is None:
                    raise GeometryError(f"{p}: the DEM has no CRS")
                z = ds.read(1, masked=True).astype(float).filled(np.nan)
                inv = ~ds.transform
                to_crs = Transformer.from_crs("EPSG:4326", ds.crs, always_xy=True)
        except rasterio.errors.RasterioIOError as exc:
            raise GeometryError(f"{p}: not a readable GeoTIFF DEM ({exc})") from None
        return cls(str(p), frame, z, inv, to_crs)

    def height_enu(self, xy_enu: np.ndarray) -> np.ndarray:
        """Terrain height in ENU (z) under ENU points (N, 2); NaN outside the DEM."""
        xy = np.atleast_2d(np.asarray(xy_enu, float))
        lat, lon, _ = self.frame.to_geodetic(np.column_stack([xy, np.zeros(len(xy))]))
        X, Y = self._to_crs.transform(lon, lat)
        t = self._inv
        X, Y = np.asarray(X), np.asarray(Y)
        col, row = t.a * X + t.b * Y + t.c, t.d * X + t.e * Y + t.f
        # pixel centres are at +0.5 in rasterio's transform
        h = map_coordinates(
            self._z,
            [np.asarray(row) - 0.5, np.asarray(col) - 0.5],
            order=1,
            mode="constant",
            cval=np.nan,
        )
        return self.frame.to_enu(lat, lon, h)[:, 2]


def ray_to_ground(
    C_enu: np.ndarray,
    d_enu: np.ndarray,
    ground: GroundModel,
    iterations: int = 30,
    tol_m: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray]:
    """Where rays from ``C_enu`` along unit directions ``d_enu`` (N, 3) meet the ground model.
    Returns points (N, 3) and a mask of rays that converged in front of the camera."""
    C = np.asarray(C_enu, float)
    d = np.asarray(d_enu, float).reshape(-1, 3)
    z = (
        ground.height_enu(C[None, :2]).repeat(len(d))
        if not isinstance(ground, FlatGround)
        else np.full(len(d), ground.z_m)
    )
    z = np.where(np.isfinite(z), z, 0.0)
    pts = np.full((len(d), 3), np.nan)
    done = np.zeros(len(d), bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(iterations):
            s = (z - C[2]) / d[:, 2]
            p = C + s[:, None] * d
            z_new = ground.height_enu(p[:, :2])
            step = z_new - z
            conv = np.abs(step) < tol_m
            z = np.where(np.isfinite(z_new), z + 0.7 * step, np.nan)  # damped: steep slopes
            newly = conv & ~done & (s > 0)
            pts[newly] = p[newly]
            done |= newly
            if done.all() or not np.isfinite(z).any():
                break
    return pts, done


def pixel_to_terrain(
    uv: np.ndarray,
    C_enu: np.ndarray,
    R_enu_cam: np.ndarray,
    camera: Camera,
    ground: GroundModel,
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) to points on a ground model (see :func:`ray_to_ground`)."""
    return ray_to_ground(C_enu, pixel_to_ray_enu(uv, R_enu_cam, camera), ground)


def ground_model(cfg: GeolocationConfig, frame: LocalFrame) -> FlatGround | DemGround | None:
    """The ground of ``geolocation.ground``: None for ``flat`` (the home altitude's plane,
    height above it from each pose), a plane at ``ground_alt_amsl_m`` for ``constant``, the
    GeoTIFF at ``dem_path`` for ``dem`` (a one-line error naming it when it cannot be read)."""
    if cfg.ground == "constant":
        assert cfg.ground_alt_amsl_m is not None  # the settings' own check
        return FlatGround(float(cfg.ground_alt_amsl_m) - frame.alt0_m)
    if cfg.ground == "dem":
        return DemGround.open(cfg.dem_path, frame)
    return None

"""Geodesy: WGS84 to and from the flight's local ENU frame, and the flight's UTM zone.

The local frame is a tangent plane at the home position (DESIGN: ``+proj=cart`` then
``+proj=topocentric``), exact on the ellipsoid, so it works in every hemisphere and across the
antimeridian (longitudes are only ever differenced inside PROJ).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from pyproj import CRS, Transformer

from ..errors import GeometryError

__all__ = ["LocalFrame", "utm_crs_for"]


@dataclass(frozen=True)
class LocalFrame:
    """East-north-up frame with its origin at (``lat0_deg``, ``lon0_deg``, ``alt0_m``).

    ``alt0_m`` is the ellipsoidal height of the origin. MAVLink altitudes are AMSL; fieldcount
    treats AMSL as ellipsoidal inside one flight (the geoid is constant to centimetres over a
    field, so only the vertical datum of the outputs shifts, never horizontal positions).
    """

    lat0_deg: float
    lon0_deg: float
    alt0_m: float = 0.0
    _tr: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat0_deg <= 90.0) or not np.isfinite(self.lon0_deg):
            raise GeometryError(
                f"local frame origin: expected lat in [-90, 90] and a finite lon, "
                f"got ({self.lat0_deg}, {self.lon0_deg})"
            )
        lon0 = ((self.lon0_deg + 180.0) % 360.0) - 180.0
        pipeline = (
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            "+step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.lat0_deg!r} "
            f"+lon_0={lon0!r} +h_0={self.alt0_m!r}"
        )
        object.__setattr__(self, "_tr", Transformer.from_pipeline(pipeline))

    def to_enu(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike | None = None
    ) -> np.ndarray:
        """Geodetic (degrees, metres) to ENU metres, shape (N, 3) (or (3,) for scalars)."""
        lat = np.asarray(lat_deg, dtype=float)
        lon = np.asarray(lon_deg, dtype=float)
        alt = np.full(lat.shape, self.alt0_m) if alt_m is None else np.asarray(alt_m, float)
        lat, lon, alt = np.broadcast_arrays(lat, lon, alt)
        e, n, u = self._tr.transform(lon, lat, alt)
        return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1)

    def to_geodetic(self, enu: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ENU metres, shape (..., 3), to (lat_deg, lon_deg, alt_m); lon wrapped to [-180, 180)."""
        xyz = np.asarray(enu, dtype=float)
        lon, lat, alt = self._tr.transform(
            xyz[..., 0], xyz[..., 1], xyz[..., 2], direction="INVERSE"
        )
        lon = ((np.asarray(lon) + 180.0) % 360.0) - 180.0
        return np.asarray(lat), lon, np.asarray(alt)


def utm_crs_for(lat_deg: float, lon_deg: float) -> CRS:
    """The WGS84 / UTM CRS of the zone containing a point (north or south)."""
    lon = ((lon_deg + 180.0) % 360.0) - 180.0
    zone = int((lon + 180.0) // 6.0) % 60 + 1
    # Norway and Svalbard exceptions of the UTM grid
    if 56.0 <= lat_deg < 64.0 and 3.0 <= lon < 12.0:
        zone = 32
    if lat_deg >= 72.0 and 0.0 <= lon < 42.0:
        zone = 31 if lon < 9.0 else 33 if lon < 21.0 else 35 if lon < 33.0 else 37
    epsg = (32600 if lat_deg >= 0 else 32700) + zone
    return CRS.from_epsg(epsg)

"""Field analytics from an inventory (pure: arrays and geometries in, an ``Analytics`` out):
planting grid, missing trees, density grid, management zones, all computed in the flight's UTM
zone. Writing them is ``export.results``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from pyproj import CRS, Proj, Transformer

from ..config import SurveyConfig, ZoneConfig
from ..geo.frames import utm_crs_for
from ..sizes import size_classes
from ..survey.grid import Lattice, fit_lattice, lattice_places
from .density import DensityGrid, density_grid
from .zones import Zone, management_zones

__all__ = ["Analytics", "analyse", "reproject"]


@dataclass(frozen=True)
class Analytics:
    """Everything ``analyse`` finds; metric arrays are in ``crs`` (UTM) metres."""

    crs: CRS
    tree_xy_m: np.ndarray  # (N, 2)
    size_class: np.ndarray  # (N,)
    lattice: Lattice
    missing_xy_m: np.ndarray  # (G, 2)
    missing_lat: np.ndarray
    missing_lon: np.ndarray
    missing_row: np.ndarray
    missing_position: np.ndarray
    surveyed_m: shapely.Geometry
    grid: DensityGrid
    zones: list[Zone]
    crown_height_m: np.ndarray | None = None  # (N,) m, NaN: unknown

    def to_dict(self) -> dict:
        """The ``analytics`` section of ``summary.json``."""
        per_row: dict[int, int] = {}
        for r in self.lattice.row[self.lattice.row > 0]:
            per_row[int(r)] = per_row.get(int(r), 0) + 1
        g = self.grid
        return {
            "utm_crs": self.crs.to_string(),
            "planting_grid": self.lattice.to_dict(),
            "trees_per_row": {str(k): v for k, v in sorted(per_row.items())},
            "trees_off_grid": int((self.lattice.row < 0).sum()) if self.lattice.found else None,
            "missing_trees": len(self.missing_xy_m),
            "surveyed_area_ha": round(self.surveyed_m.area / 1e4, 5),
            "density": {
                "cell_m": g.cell_m,
                "cells_covered": int(g.covered.sum()),
                "trees_in_cells": int(g.count.sum()),
                "mean_trees_per_ha": round(
                    float(g.count.sum() / max(self.surveyed_m.area / 1e4, 1e-9)), 2
                ),
            },
            "zones": [
                {
                    "name": z.name,
                    "rate": z.rate,
                    "unit": z.unit,
                    "area_ha": round(z.area_m2 / 1e4, 5),
                    "trees": z.trees,
                    "cells": z.cells,
                }
                for z in self.zones
            ],
        }


def reproject(geom: Any, tr: Transformer) -> Any:
    """A geometry, or an array of them, through a pyproj transformer (x, y order)."""
    if np.all(shapely.is_empty(geom)):
        return geom
    return shapely.transform(geom, lambda x, y: tr.transform(x, y), interleaved=False)


def _to_utm(crs: CRS) -> Transformer:
    return Transformer.from_crs("EPSG:4326", crs, always_xy=True)


def analyse(
    lat: np.ndarray,
    lon: np.ndarray,
    diameter_m: np.ndarray,
    surveyed_lonlat: shapely.Geometry,
    survey: SurveyConfig | None = None,
    zones: ZoneConfig | None = None,
    crown_height_m: np.ndarray | None = None,
) -> Analytics:
    """The field analytics of one inventory (see module doc); ``surveyed_lonlat`` is the area the
    frames covered, a (multi)polygon in longitude/latitude; ``crown_height_m`` (N,) the trees'
    crown heights (NaN: unknown; for zones by height)."""
    survey = survey or SurveyConfig()
    zones = zones or ZoneConfig()
    lat = np.asarray(lat, float).reshape(-1)
    lon = np.asarray(lon, float).reshape(-1)
    diam = np.asarray(diameter_m, float).reshape(-1)
    if len(lat):
        ref_lat, ref_lon = float(np.median(lat)), float(np.median(lon))
    else:
        c = surveyed_lonlat.centroid if not surveyed_lonlat.is_empty else shapely.Point(0, 0)
        ref_lat, ref_lon = c.y, c.x
    crs = utm_crs_for(ref_lat, ref_lon)
    fwd = _to_utm(crs)
    x, y = fwd.transform(lon, lat)
    xy = np.column_stack([x, y]).reshape(-1, 2)
    surveyed = (
        reproject(surveyed_lonlat, fwd) if not surveyed_lonlat.is_empty else shapely.Polygon()
    )
    classes = size_classes(diam, survey.small_max_m, survey.young_max_m)
    lattice = fit_lattice(xy)
    if lattice.found:  # the fit is in grid bearings; growers read bearings from true north
        conv = Proj(crs).get_factors(ref_lon, ref_lat).meridian_convergence
        lattice = dataclasses.replace(
            lattice, row_azimuth_deg=float((lattice.row_azimuth_deg + conv) % 180.0)
        )
    places, prow, ppos = lattice_places(lattice, xy, surveyed if not surveyed.is_empty else None)
    mlon, mlat = fwd.transform(places[:, 0], places[:, 1], direction="INVERSE")
    grid = density_grid(xy, classes, surveyed, survey.density_cell_m, crown_height_m)
    zs = management_zones(grid, zones, surveyed, xy)
    return Analytics(
        crs,
        xy,
        classes,
        lattice,
        places,
        np.asarray(mlat).reshape(-1),
        np.asarray(mlon).reshape(-1),
        prow,
        ppos,
        surveyed,
        grid,
        zs,
        None if crown_height_m is None else np.asarray(crown_height_m, float).reshape(-1),
    )

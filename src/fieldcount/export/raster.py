"""GeoTIFFs (rasterio, the ``gis`` extra), north-up in the flight's UTM CRS, nodata -9999 where
the frames never looked, written under a temporary name and renamed:

- ``density.tif``: float32 bands 1 ``trees_per_ha``, 2 ``coverage`` (fraction of the cell
  seen), 3-5 ``trees_per_ha_small``, ``_young``, ``_large``;
- ``canopy_height.tif``: one float32 band, metres above the ground: each tree's crown disc
  (its diameter) at its crown height (the taller crown where two overlap), 0 on the surveyed
  ground between them, nodata outside the surveyed area and on crowns of unknown height.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from ..analysis.density import DensityGrid
from ..errors import InputFileError
from ..outputs import atomic_output
from ..sizes import SIZE_CLASSES

__all__ = ["write_density_tif", "write_height_tif", "DENSITY_BANDS", "NODATA"]

# canopy_height.tif's cell (m), made coarser for a large survey so the raster stays this big
HEIGHT_CELL_M = 0.25
HEIGHT_MAX_CELLS = 40e6

NODATA = -9999.0
DENSITY_BANDS = ("trees_per_ha", "coverage", *(f"trees_per_ha_{c}" for c in SIZE_CLASSES))


def _rasterio(path: str | Path):
    try:
        import rasterio
        import rasterio.features  # noqa: F401
    except ImportError:
        raise InputFileError(
            f"{path}: writing a GeoTIFF needs rasterio: pip install 'fieldcount[gis]'"
        ) from None
    return rasterio


def write_height_tif(
    path: str | Path,
    tree_xy_m: np.ndarray,
    diameter_m: np.ndarray,
    crown_height_m: np.ndarray,
    surveyed_m: shapely.Geometry,
    crs_wkt: str,
) -> Path:
    """``canopy_height.tif`` (see module doc) from trees (N, 2) in ``crs_wkt`` metres with their
    diameters and crown heights (N,) m (NaN: unknown), over the surveyed area."""
    rasterio = _rasterio(path)
    from rasterio.transform import Affine

    if surveyed_m.is_empty:
        raise InputFileError(f"{path}: no surveyed area to map")
    x0, y0, x1, y1 = surveyed_m.bounds
    cell = HEIGHT_CELL_M
    while (x1 - x0) * (y1 - y0) / cell**2 > HEIGHT_MAX_CELLS:
        cell *= 2.0
    nx, ny = max(1, int(np.ceil((x1 - x0) / cell))), max(1, int(np.ceil((y1 - y0) / cell)))
    transform = Affine(cell, 0.0, x0, 0.0, -cell, y1)
    data = rasterio.features.rasterize(
        [(surveyed_m, 0.0)], (ny, nx), fill=NODATA, transform=transform, dtype="float32"
    )
    h = np.asarray(crown_height_m, float)
    d = np.asarray(diameter_m, float)
    discs = []
    for i in np.argsort(np.nan_to_num(h, nan=-1.0)):  # the taller crown drawn last, on top
        if not np.isfinite(d[i]) or d[i] <= 0:
            continue
        value = float(h[i]) if np.isfinite(h[i]) else NODATA
        discs.append((shapely.Point(tree_xy_m[i]).buffer(d[i] / 2.0, 16), value))
    if discs:
        crowns = rasterio.features.rasterize(
            discs, (ny, nx), fill=np.nan, transform=transform, dtype="float32"
        )
        data = np.where(np.isfinite(crowns) & (data != NODATA), crowns, data).astype("float32")
    profile = {
        "driver": "GTiff",
        "width": nx,
        "height": ny,
        "count": 1,
        "dtype": "float32",
        "crs": rasterio.crs.CRS.from_wkt(crs_wkt),
        "transform": transform,
        "nodata": NODATA,
        "compress": "deflate",
    }
    with atomic_output(path) as tmp, rasterio.open(tmp, "w", **profile) as dst:
        dst.write(data[None])
        dst.set_band_description(1, "crown_height_m")
        dst.update_tags(cell_m=str(cell), units="metres above the ground")
    return Path(path)


def write_density_tif(path: str | Path, grid: DensityGrid, crs_wkt: str) -> Path:
    """The density grid as a GeoTIFF (``DENSITY_BANDS``: trees per hectare, coverage, per class)
    in ``crs_wkt``; nodata outside the surveyed area. Returns the path written."""
    rasterio = _rasterio(path)
    from rasterio.transform import Affine

    covered = grid.covered
    bands = [grid.trees_per_ha, grid.coverage] + [
        grid.per_ha(grid.class_count[c]) for c in SIZE_CLASSES
    ]
    data = np.stack([np.where(covered, b, NODATA) for b in bands]).astype("float32")
    ny, nx = grid.shape
    profile = {
        "driver": "GTiff",
        "width": nx,
        "height": ny,
        "count": len(bands),
        "dtype": "float32",
        "crs": rasterio.crs.CRS.from_wkt(crs_wkt),
        "transform": Affine(*grid.transform),
        "nodata": NODATA,
        "compress": "deflate",
    }
    with atomic_output(path) as tmp, rasterio.open(tmp, "w", **profile) as dst:
        dst.write(data)
        for i, name in enumerate(DENSITY_BANDS, start=1):
            dst.set_band_description(i, name)
        dst.update_tags(cell_m=str(grid.cell_m), units="trees per hectare of cell")
    return Path(path)

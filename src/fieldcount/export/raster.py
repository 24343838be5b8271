"""``density.tif``: the density grid as a GeoTIFF (rasterio, the ``gis`` extra).

Float32 bands, north-up, the flight's UTM CRS, nodata -9999 where the frames never looked:
1 ``trees_per_ha``, 2 ``coverage`` (fraction of the cell seen), 3-5 ``trees_per_ha_small``,
``_young``, ``_large``. Written under a temporary name and renamed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.density import DensityGrid
from ..errors import InputFileError
from ..outputs import atomic_output
from ..sizes import SIZE_CLASSES

__all__ = ["write_density_tif", "DENSITY_BANDS", "NODATA"]

NODATA = -9999.0
DENSITY_BANDS = ("trees_per_ha", "coverage", *(f"trees_per_ha_{c}" for c in SIZE_CLASSES))


def write_density_tif(path: str | Path, grid: DensityGrid, crs_wkt: str) -> Path:
    """The density grid as a GeoTIFF (``DENSITY_BANDS``: trees per hectare, coverage, per class)
    in ``crs_wkt``; nodata outside the surveyed area. Returns the path written."""
    try:
        import rasterio
        from rasterio.transform import Affine
    except ImportError:
        raise InputFileError(
            f"{path}: writing a GeoTIFF needs rasterio: pip install 'fieldcount[gis]'"
        ) from None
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

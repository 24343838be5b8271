"""Density grids: trees per hectare in square cells of the flight's UTM grid.

Cells are aligned to multiples of ``cell_m`` in UTM easting and northing (so two flights of one
field share their cells) and cover the surveyed area; a cell's coverage is the fraction of its
area that the frames saw (exact polygon intersection). Density is the cell's tree count per
hectare of cell, so ``sum(trees_per_ha * cell_ha)`` is the tree count; cells the frames never saw
are nodata. Rows run north to south (row 0 is the northern edge), as in a north-up raster.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

__all__ = ["DensityGrid", "density_grid"]

from ..geo.parallax import group_median
from ..sizes import SIZE_CLASSES


@dataclass(frozen=True)
class DensityGrid:
    """``count``, ``coverage`` and each class count are (ny, nx); ``x0_m, y0_m`` the north-west
    corner in UTM metres; ``covered`` (ny, nx) bool says where there is data."""

    x0_m: float
    y0_m: float
    cell_m: float
    count: np.ndarray
    coverage: np.ndarray
    class_count: dict[str, np.ndarray]
    height_m: np.ndarray | None = None  # (ny, nx) median crown height of the cell's trees

    @property
    def shape(self) -> tuple[int, int]:
        return self.count.shape

    @property
    def cell_ha(self) -> float:
        return self.cell_m**2 / 1e4

    @property
    def covered(self) -> np.ndarray:
        return self.coverage > 0

    def per_ha(self, counts: np.ndarray) -> np.ndarray:
        """Counts to trees per hectare of cell; NaN where not covered."""
        return np.where(self.covered, counts / self.cell_ha, np.nan)

    @property
    def trees_per_ha(self) -> np.ndarray:
        return self.per_ha(self.count)

    @property
    def transform(self) -> tuple[float, float, float, float, float, float]:
        """GDAL geotransform order as an affine (a, b, c, d, e, f) for rasterio."""
        return (self.cell_m, 0.0, self.x0_m, 0.0, -self.cell_m, self.y0_m)

    def cell_boxes(self) -> np.ndarray:
        """Shapely boxes (ny, nx) of every cell, UTM metres."""
        ny, nx = self.shape
        jj, ii = np.meshgrid(np.arange(nx), np.arange(ny))
        x = self.x0_m + jj * self.cell_m
        y = self.y0_m - ii * self.cell_m
        return shapely.box(x, y - self.cell_m, x + self.cell_m, y)

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column (N,) of the cells holding points (N, 2); may fall outside the grid."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        col = np.floor((xy[:, 0] - self.x0_m) / self.cell_m).astype(int)
        row = np.floor((self.y0_m - xy[:, 1]) / self.cell_m).astype(int)
        return row, col


def density_grid(
    xy_m: np.ndarray,
    size_class: np.ndarray,
    surveyed: shapely.Geometry,
    cell_m: float = 10.0,
    height_m: np.ndarray | None = None,
) -> DensityGrid:
    """The grid over the surveyed area (a polygon in the same metric frame as ``xy_m`` (N, 2));
    with the trees' crown heights (N,) m (NaN: unknown), each cell's median of them."""
    if cell_m <= 0:
        raise ValueError(f"cell_m must be > 0, got {cell_m}")
    xy = np.asarray(xy_m, float).reshape(-1, 2)
    region = surveyed
    if len(xy):  # a tree is seen ground, even where a footprint edge cuts its crown
        region = shapely.union(region, shapely.MultiPoint(xy).buffer(0.05))
    xmin, ymin, xmax, ymax = region.bounds if not region.is_empty else (0.0, 0.0, 0.0, 0.0)
    x0 = np.floor(xmin / cell_m) * cell_m
    y0 = np.ceil(ymax / cell_m) * cell_m
    nx = max(1, int(np.ceil((xmax - x0) / cell_m)))
    ny = max(1, int(np.ceil((y0 - ymin) / cell_m)))
    empty = np.zeros((ny, nx))
    g = DensityGrid(float(x0), float(y0), float(cell_m), empty.astype(int), empty, {})
    boxes = g.cell_boxes()
    shapely.prepare(region)
    hit = shapely.intersects(region, boxes)
    coverage = np.zeros((ny, nx))
    if hit.any():
        coverage[hit] = shapely.area(shapely.intersection(boxes[hit], region)) / cell_m**2
    coverage = np.clip(coverage, 0.0, 1.0)
    row, col = g.cell_of(xy)
    ok = (row >= 0) & (row < ny) & (col >= 0) & (col < nx)
    count = np.zeros((ny, nx), int)
    np.add.at(count, (row[ok], col[ok]), 1)
    classes = np.asarray(size_class).reshape(-1)
    per_class = {}
    for c in SIZE_CLASSES:
        cc = np.zeros((ny, nx), int)
        m = ok & (classes == c)
        np.add.at(cc, (row[m], col[m]), 1)
        per_class[c] = cc
    # a cell with a tree has data even if the footprint polygon only grazes it
    coverage = np.where((count > 0) & (coverage <= 0), 1e-6, coverage)
    heights = None
    if height_m is not None:
        h = np.asarray(height_m, float).reshape(-1)
        heights = group_median(
            np.where(ok, row * nx + col, 0), np.where(ok, h, np.nan), ny * nx
        ).reshape(ny, nx)
    return DensityGrid(float(x0), float(y0), float(cell_m), count, coverage, per_class, heights)

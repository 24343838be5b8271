"""Management zones: density-grid cells classed by a rule table, dissolved into polygons.

Every covered cell gets one rule: by density (trees per hectare of the ground the frames saw in
that cell; the coverage is floored at a quarter so that a sliver at the field's edge does not
read as a forest), or by the cell's dominant size class (the most trees; a tie goes to the
larger class; "none" for a cell without trees), or by the median crown height of its trees.
Cells without a matching rule take the default rate. The cells of one rule, each cut to the
surveyed area, are dissolved into one zone, so the zones partition the surveyed area and every
tree lies in exactly one of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ..config import ZoneConfig, ZoneRule
from ..sizes import SIZE_CLASSES
from .density import DensityGrid

__all__ = ["Zone", "management_zones", "cell_rules"]

DEFAULT_ZONE = "default"


@dataclass(frozen=True)
class Zone:
    """One management zone: its rule, rate, geometry (grid metres), area and tree count."""

    name: str
    rate: float
    unit: str
    geometry: shapely.Geometry
    area_m2: float
    trees: int
    cells: int


def _rule_matches(rule: ZoneRule, density: float, dominant: str, height: float) -> bool:
    if rule.size_class is not None:
        return rule.size_class == dominant
    if rule.by_height:
        if not np.isfinite(height):
            return False
        lo = -np.inf if rule.min_height_m is None else rule.min_height_m
        hi = np.inf if rule.max_height_m is None else rule.max_height_m
        return bool(lo <= height < hi)
    lo = -np.inf if rule.min_per_ha is None else rule.min_per_ha
    hi = np.inf if rule.max_per_ha is None else rule.max_per_ha
    return bool(lo <= density < hi)


def _dominant(grid: DensityGrid) -> np.ndarray:
    """(ny, nx) the class with most trees per cell; ties go to the larger class."""
    stack = np.stack([grid.class_count[c] for c in SIZE_CLASSES])  # small, young, large
    best = len(SIZE_CLASSES) - 1 - np.argmax(stack[::-1], axis=0)
    names = np.array(SIZE_CLASSES, dtype=object)[best]
    return np.where(stack.sum(axis=0) > 0, names, "none")


def cell_rules(grid: DensityGrid, cfg: ZoneConfig) -> np.ndarray:
    """(ny, nx) index of the matching rule per cell (-1: default rate, -2: not covered)."""
    observed_ha = np.maximum(grid.coverage, 0.25) * grid.cell_ha
    density = grid.count / observed_ha
    dominant = _dominant(grid)
    height = grid.height_m if grid.height_m is not None else np.full(grid.shape, np.nan)
    out = np.full(grid.shape, -2, int)
    for i, j in zip(*np.nonzero(grid.covered), strict=True):
        out[i, j] = next(
            (
                k
                for k, r in enumerate(cfg.rules)
                if _rule_matches(r, float(density[i, j]), str(dominant[i, j]), float(height[i, j]))
            ),
            -1,
        )
    return out


def _polygonal(geom: shapely.Geometry) -> shapely.Geometry:
    """Only the areas of an overlay result (it may carry slivers of lines and points)."""
    parts = [p for p in shapely.get_parts(shapely.make_valid(geom)) if p.area > 0]
    polys = [q for p in parts for q in shapely.get_parts(p) if q.geom_type == "Polygon"]
    return shapely.MultiPolygon(polys) if polys else shapely.MultiPolygon()


def management_zones(
    grid: DensityGrid, cfg: ZoneConfig, surveyed: shapely.Geometry, xy_m: np.ndarray
) -> list[Zone]:
    """Zones (one per rule that some cell matched, plus the default) over the surveyed area."""
    if not cfg.rules:
        return []
    which = cell_rules(grid, cfg)
    boxes = grid.cell_boxes()
    xy = np.asarray(xy_m, float).reshape(-1, 2)
    region = surveyed
    if len(xy):  # as in the density grid: a tree's own crown is seen ground
        region = shapely.union(region, shapely.MultiPoint(xy).buffer(0.05))
    row, col = grid.cell_of(xy)
    inside = (row >= 0) & (row < grid.shape[0]) & (col >= 0) & (col < grid.shape[1])
    tree_rule = np.full(len(xy), -3)
    tree_rule[inside] = which[row[inside], col[inside]]
    zones = []
    for k in [*range(len(cfg.rules)), -1]:
        m = which == k
        if not m.any():
            continue
        geom = _polygonal(shapely.intersection(shapely.union_all(boxes[m]), region))
        if geom.is_empty:
            continue
        rule = cfg.rules[k] if k >= 0 else None
        zones.append(
            Zone(
                rule.name if rule else DEFAULT_ZONE,
                rule.rate if rule else cfg.default_rate,
                cfg.unit,
                geom,
                float(geom.area),
                int((tree_rule == k).sum()),
                int(m.sum()),
            )
        )
    return zones

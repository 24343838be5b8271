"""Flights over a real orthophoto instead of a simulated orchard: the photo draped over flat
ground, its mapped trees the truth.

The simulator's own crowns are what its renderer paints; a real photo has the light, cover,
texture and camera of a real field. A flight over one tests the whole chain (detection,
tracking, the survey) on real pixels. The photo has no relief: its crowns are painted on the
ground, so they show no parallax, and the ground-level filter must stand aside. That is a
property of draping, which this module cannot add, not of the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ScenarioError
from .ground import GroundTexture
from .orchard import OUTLINE_VERTICES, Orchard

__all__ = ["DrapedGround", "draped_orchard", "draped_texture"]

# pyramid levels below this side (pixels) are not made: a frame never sees the photo coarser
MIN_LEVEL_SIDE_PX = 64


@dataclass(frozen=True, eq=False)
class DrapedGround:
    """A north-up orthophoto on the ground plane and the trees mapped on it.

    ``bgr`` (H, W, 3) uint8; its pixel (i, j) is centred at ENU (``x0_m`` + j ``res_m``,
    ``y0_m`` - i ``res_m``) metres from home; ``tree_xy_enu`` (N, 2) ENU m; ``tree_diameter_m``
    (N,) m (a nominal size where the map gives none: it decides only when a crown counts as
    wholly in a frame). ``field_xy_enu`` (2, 2): the south-west and north-east corners of the
    rectangle the survey's passes cover (ENU m)."""

    bgr: np.ndarray
    x0_m: float
    y0_m: float
    res_m: float
    tree_xy_enu: np.ndarray
    tree_diameter_m: np.ndarray
    field_xy_enu: np.ndarray

    def __post_init__(self) -> None:
        if self.bgr.ndim != 3 or self.bgr.shape[2] != 3 or self.bgr.dtype != np.uint8:
            raise ScenarioError("draped ground: expected an (H, W, 3) uint8 BGR photo")
        if not (self.res_m > 0 and math.isfinite(self.res_m)):
            raise ScenarioError(f"draped ground: res_m must be positive, got {self.res_m!r}")
        (x0, y0), (x1, y1) = np.asarray(self.field_xy_enu, float)
        if not (x1 > x0 and y1 > y0):
            raise ScenarioError(
                "draped ground: field_xy_enu must be [[west, south], [east, north]] (ENU m)"
            )

    def extent_m(self) -> tuple[float, float, float, float]:
        """The photo's ground (ENU m: west, east, south, north edges)."""
        h, w = self.bgr.shape[:2]
        r = self.res_m
        return (
            self.x0_m - r / 2,
            self.x0_m + (w - 0.5) * r,
            self.y0_m - (h - 0.5) * r,
            self.y0_m + r / 2,
        )


def draped_texture(ground: DrapedGround) -> GroundTexture:
    """The photo as the renderer's ground texture (an image pyramid), with no crowns above it."""
    levels = [ground.bgr]
    while min(levels[-1].shape[:2]) >= 2 * MIN_LEVEL_SIDE_PX:
        levels.append(cv2.pyrDown(levels[-1]))
    return GroundTexture(tuple(levels), ground.x0_m, ground.y0_m, ground.res_m)


def draped_orchard(ground: DrapedGround) -> Orchard:
    """The mapped trees as the simulator's orchard: crowns flat on the ground, round at their
    diameters, in no rows (row and place 0); the field is ``ground.field_xy_enu``, its rows
    running north (the passes fly north and south)."""
    xy = np.asarray(ground.tree_xy_enu, float).reshape(-1, 2)
    d = np.broadcast_to(np.asarray(ground.tree_diameter_m, float), (len(xy),)).copy()
    n = len(xy)
    theta = np.linspace(0.0, 2.0 * np.pi, OUTLINE_VERTICES, endpoint=False)
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    outlines = xy[:, None, :] + (d[:, None, None] / 2.0) * ring[None]
    (x0, y0), (x1, y1) = np.asarray(ground.field_xy_enu, float)
    return Orchard(
        xy_enu=xy,
        diameter_m=d,
        size_class=np.full(n, "large"),
        height_m=np.zeros(n),
        crown_z_m=np.zeros(n),
        row=np.zeros(n, int),
        pos=np.zeros(n, int),
        outlines=outlines,
        tone_bgr=np.zeros((n, 3)),
        gap_xy_enu=np.zeros((0, 2)),
        gap_row=np.zeros(0, int),
        gap_pos=np.zeros(0, int),
        centre=np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0]),
        along=np.array([0.0, 1.0]),
        across=np.array([1.0, 0.0]),  # the right normal of north
        length_m=float(y1 - y0),
        width_m=float(x1 - x0),
    )

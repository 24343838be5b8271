"""The detector's output for one frame or image: a column table of canopies (the joint between
``detect`` and everything after it)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..table import ColumnTable

__all__ = ["Detections"]


@dataclass(frozen=True)
class Detections(ColumnTable):
    """One frame's canopies as parallel arrays (N,): pixel centroid ``uv`` (N, 2), area and
    equivalent radius in pixels, diameter in metres, bounding box (x, y, w, h), partial (cut
    by the frame edge: diameter not trusted), score in [0, 1], circularity, solidity; where the
    frame had a relief (a video's, see :mod:`fieldcount.video.relief`), each canopy's height
    above the ground there (N,) m, NaN where unknown."""

    uv: np.ndarray
    area_px: np.ndarray
    radius_px: np.ndarray
    diameter_m: np.ndarray
    bbox: np.ndarray
    partial: np.ndarray
    score: np.ndarray
    circularity: np.ndarray
    solidity: np.ndarray
    threshold: float = math.nan
    shading: np.ndarray | None = None  # (N, 2): brightness-centroid offset / radius (image axes)
    relief_m: np.ndarray | None = None  # (N,) height above the ground over its core, m

    def __len__(self) -> int:
        return len(self.uv)

    @classmethod
    def empty(cls, threshold: float = math.nan) -> Detections:
        """No canopy (``threshold``: the index threshold the frame had)."""
        z = np.zeros(0)
        return cls(
            np.zeros((0, 2)), z, z, z, np.zeros((0, 4), int), z.astype(bool), z, z, z, threshold
        )

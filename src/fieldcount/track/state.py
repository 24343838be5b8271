"""The tracker's per-track state: a column table beside the Kalman bank, in the bank's order."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..table import ColumnTable

__all__ = ["TrackTable"]

# the columns: (trailing shape, dtype, value of a new track)
_COLUMNS: dict[str, tuple[tuple[int, ...], type, Any]] = {
    "ids": ((), int, 0),
    "hits": ((), int, 0),
    "skipped": ((), int, 0),
    "out_of_view": ((), int, 0),
    "ground_xy": ((2,), float, np.nan),
    "ground_full": ((), bool, False),
    "recheck": ((), bool, False),
    "diameter_m": ((), float, np.nan),
    "first_frame": ((), int, 0),
    "last_frame": ((), int, 0),
}


@dataclass(frozen=True)
class TrackTable(ColumnTable):
    """Tracks (K,): their ids and detections, and what the ground says of them. The arrays are
    updated in place by the tracker; rows come and go with ``take`` and ``concat``."""

    ids: np.ndarray  # (K,) int, the track ids
    hits: np.ndarray  # (K,) int, detections so far
    skipped: np.ndarray  # (K,) int, frames missed in a row while predicted in view
    out_of_view: np.ndarray  # (K,) int, frames missed in a row while predicted out of view
    ground_xy: np.ndarray  # (K, 2) ground position estimate, local ENU m (NaN: unknown)
    ground_full: np.ndarray  # (K,) bool, that estimate comes from full-canopy observations
    recheck: np.ndarray  # (K,) bool, the estimate just became a full-canopy one
    diameter_m: np.ndarray  # (K,) crown diameter estimate from full canopies (NaN: none)
    first_frame: np.ndarray  # (K,) int, frame of the first detection
    last_frame: np.ndarray  # (K,) int, frame of the latest detection

    @classmethod
    def new(cls, n: int, **cols: np.ndarray) -> TrackTable:
        """``n`` tracks with the given columns and every other at a new track's value."""
        out = {}
        for k, (shape, dtype, fill) in _COLUMNS.items():
            v = cols.get(k)
            a: np.ndarray = np.full((n, *shape), fill, dtype) if v is None else np.asarray(v, dtype)
            out[k] = a.reshape(n, *shape)
        return cls(**out)

    @classmethod
    def empty(cls) -> TrackTable:
        """No track."""
        return cls.new(0)

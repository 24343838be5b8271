"""The size classes of a tree by its crown diameter (one definition for the detector, the
survey, the analytics, the simulator and the evaluation)."""

from __future__ import annotations

import numpy as np

__all__ = ["SIZE_CLASSES", "size_classes"]

SIZE_CLASSES = ("small", "young", "large")


def size_classes(diameter_m: np.ndarray, small_max_m: float, young_max_m: float) -> np.ndarray:
    """'small' below small_max_m, 'young' below young_max_m, else 'large' (N,) object array;
    an unknown (NaN) diameter is 'large' (no comparison holds)."""
    d = np.asarray(diameter_m, float)
    return np.where(d < small_max_m, "small", np.where(d < young_max_m, "young", "large")).astype(
        object
    )

"""Detection: vegetation indices, segmentation, canopy separation, orthomosaic tiling."""

from .canopy import Detections, detect_canopies, max_reduction
from .indices import INDICES, vegetation_index
from .segment import otsu, vegetation_threshold

__all__ = [
    "INDICES",
    "Detections",
    "detect_canopies",
    "max_reduction",
    "otsu",
    "vegetation_index",
    "vegetation_threshold",
]

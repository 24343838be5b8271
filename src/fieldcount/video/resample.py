"""Shrinking frames fast: OpenCV's area averaging over whole pixel blocks (an integer factor)
reads a 1080p frame in a third of the time it takes for a fractional factor, so a large
shrink is done as a whole-block average followed by a small fractional one on the result."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["block_factor", "shrink"]


def shrink(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``img`` (H, W[, C]) area-averaged to ``size`` = (width, height) <= its own: first by
    the largest whole factor n that divides both sides and is at most both ratios (the
    common frame sizes have many), then by what is left. The same picture as one
    ``INTER_AREA`` resize up to rounding: both average the pixels each output pixel covers."""
    h, w = img.shape[:2]
    wn, hn = size
    if (wn, hn) == (w, h):
        return img
    n = block_factor(w, h, min(w / wn, h / hn))
    if n >= 2:
        img = cv2.resize(img, (w // n, h // n), interpolation=cv2.INTER_AREA)
        if img.shape[1] == wn and img.shape[0] == hn:
            return img
    return cv2.resize(img, (wn, hn), interpolation=cv2.INTER_AREA)


def block_factor(w: int, h: int, at_most: float) -> int:
    """The largest whole n <= ``at_most`` dividing both ``w`` and ``h`` (1 if none)."""
    for n in range(int(at_most), 1, -1):
        if w % n == 0 and h % n == 0:
            return n
    return 1

"""Shrinking frames fast. OpenCV's area averaging has a vectorised path for exactly half the
size (a 2x2 mean) and a plain one for every other factor, four times slower on a 1080p frame
for a factor of 4 (4.9 ms against 1.1 ms for two halvings, one core) and 2.4 times at 4K for a
factor of 8; a fractional factor is slower still. So a large shrink is done as repeated
halvings (each an exact 2x2 mean, so their chain is the whole-block mean), then a whole-block
average by what whole factor is left, then a small fractional one on the result."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["axis_scales", "block_factor", "shrink", "to_full_res"]


def shrink(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``img`` (H, W[, C]) area-averaged to ``size`` = (width, height) <= its own: first by
    the largest whole factor n that divides both sides and is at most both ratios (the
    common frame sizes have many; its powers of two as halvings), then by what is left. The
    same picture as one ``INTER_AREA`` resize up to rounding: both average the pixels each
    output pixel covers."""
    h, w = img.shape[:2]
    wn, hn = size
    if (wn, hn) == (w, h):
        return img
    n = block_factor(w, h, min(w / wn, h / hn))
    while n % 2 == 0:
        h, w, n = h // 2, w // 2, n // 2
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    if n >= 2:
        h, w = h // n, w // n
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    if (w, h) == (wn, hn):
        return img
    return cv2.resize(img, (wn, hn), interpolation=cv2.INTER_AREA)


def block_factor(w: int, h: int, at_most: float) -> int:
    """The largest whole n <= ``at_most`` dividing both ``w`` and ``h`` (1 if none)."""
    for n in range(int(at_most), 1, -1):
        if w % n == 0 and h % n == 0:
            return n
    return 1


def axis_scales(full: tuple[int, int], small: tuple[int, int]) -> np.ndarray:
    """The small image's pixels per full-resolution pixel along x and along y (2,), for an
    image resized from ``full`` = (width, height) to ``small``: each side is rounded on its
    own, so one scale for both is off by up to half a pixel over a side (0.3 % of 154 rows),
    a scale error the geometry downstream reads as height."""
    return np.array([small[0] / full[0], small[1] / full[1]], float)


def scale_matrix(scales: np.ndarray) -> np.ndarray:
    """The 3x3 map from full-resolution pixels to those of an image resized by ``scales``
    (2,) (pixel centres: x_small = s (x + 0.5) - 0.5)."""
    sx, sy = float(scales[0]), float(scales[1])
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def to_full_res(uv: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Pixel positions (N, 2) in an image resized by ``scales`` (see :func:`axis_scales`)
    back in full-resolution pixels (pixel centres: x_small = s (x + 0.5) - 0.5)."""
    return (np.asarray(uv, float) + 0.5) / scales - 0.5

"""Vegetation indices on BGR uint8 images (float32 out, higher = more vegetation).

Chromatic coordinates r, g, b = R, G, B / (R + G + B) make ExG (2g - r - b) insensitive to
brightness, so shadows and exposure drift barely move it.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["vegetation_index", "INDICES"]

INDICES = ("exg", "exgr", "cive", "vari")


def vegetation_index(bgr: np.ndarray, kind: str = "exg") -> np.ndarray:
    """Index image (H, W) float32. ``exg``: 2g - r - b in [-1, 2]; ``exgr``: ExG - ExR with
    ExR = 1.4r - g; ``cive``: minus CIVE (0.441R - 0.811G + 0.385B + 18.787, in [0, 1] units)
    so that vegetation is high; ``vari``: (G - R) / (G + R - B), clipped to [-1, 1]."""
    if bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ValueError("expected a BGR image of shape (H, W, 3)")
    f = bgr.astype(np.float32)
    if kind in ("exg", "exgr"):
        # one pass: channel 0 = 2G - R - B (or ExG - ExR numerator), channel 1 = R + G + B
        m = (
            [[-1.0, 2.0, -1.0], [1.0, 1.0, 1.0]]
            if kind == "exg"
            else [[-1.0, 3.0, -2.4], [1.0, 1.0, 1.0]]
        )
        t = cv2.transform(f, np.array(m, np.float32))
        return t[..., 0] / (t[..., 1] + 1e-6)
    b, g, r = cv2.split(f)
    if kind == "cive":
        return -(0.441 * r - 0.811 * g + 0.385 * b) / 255.0 - 18.787 / 255.0
    if kind == "vari":
        den = g + r - b
        v = np.where(np.abs(den) > 1.0, (g - r) / np.where(np.abs(den) > 1.0, den, 1.0), 0.0)
        return np.clip(v, -1.0, 1.0).astype(np.float32)
    raise ValueError(f"unknown vegetation index {kind!r} (expected one of {', '.join(INDICES)})")

"""Camera motion between consecutive frames, as a homography from the previous image to this one.

- From telemetry: trees lie on the ground plane, so the image-to-image map is the composition of
  the two frames' ground-to-image homographies, G_k G_{k-1}^-1 (exact for flat ground and an
  undistorted camera; near the principal point distortion changes it by well under a pixel for
  survey lenses).
- From the images: Shi-Tomasi corners tracked by pyramidal Lucas-Kanade, a RANSAC similarity
  (rotation, scale, shift); ``None`` where too few points agree.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..geo.camera import Camera, ground_to_pixel_homography
from .resample import scale_matrix

# the side of the window (pixels of the image the corners are tracked in) a corner's motion
# is measured over: whatever lies in it moves the corner, not the corner's own point alone
KLT_WINDOW_PX = 21

__all__ = [
    "KLT_WINDOW_PX",
    "telemetry_warp",
    "image_similarity",
    "image_warp",
    "similarity_motion",
    "PointTracker",
]


def telemetry_warp(
    C0: np.ndarray,
    R0: np.ndarray,
    C1: np.ndarray,
    R1: np.ndarray,
    camera: Camera,
    ground_z: float = 0.0,
) -> np.ndarray:
    """The image motion (3x3 homography) of the ground plane at ``ground_z`` between two
    camera poses (C: (3,) ENU m, R: camera-to-ENU (3, 3))."""
    G0 = ground_to_pixel_homography(C0, R0, camera, ground_z)
    G1 = ground_to_pixel_homography(C1, R1, camera, ground_z)
    W = G1 @ np.linalg.inv(G0)
    return W / W[2, 2]


def image_similarity(
    prev: np.ndarray, cur: np.ndarray, min_points: int = 12, tracker: PointTracker | None = None
) -> np.ndarray | None:
    """2x3 similarity mapping ``prev`` to ``cur`` (greyscale images of one size), or None.

    With a ``tracker``, the corners that followed the last step are followed again and new
    corners are found only when too few are left (corner detection is the slow part)."""
    # where no motion is found, the corners carried so far are not followed on: the next step
    # finds corners afresh (a scratch tracker where the caller keeps none)
    tracker = tracker if tracker is not None else PointTracker()
    p0, ids = tracker.points, tracker.ids
    if p0 is None or len(p0) < max(min_points, 80):
        p0 = cv2.goodFeaturesToTrack(prev, maxCorners=300, qualityLevel=0.01, minDistance=7)
        if p0 is not None:
            ids = tracker.new_ids(len(p0))
    if p0 is None or len(p0) < min_points:
        tracker.reset()
        return None
    p1, st, _ = cv2.calcOpticalFlowPyrLK(
        prev, cur, p0, None, winSize=(KLT_WINDOW_PX, KLT_WINDOW_PX), maxLevel=3
    )
    good = st.ravel() == 1
    if good.sum() < min_points:  # lost: the corners left are not where they were any more
        tracker.reset()
        return None
    M, inl = cv2.estimateAffinePartial2D(
        p0[good], p1[good], method=cv2.RANSAC, ransacReprojThreshold=1.0
    )
    if M is None or inl is None or inl.sum() < min_points:
        tracker.reset()
        return None
    # the inliers, where they are now, start the next step
    h, w = cur.shape[:2]
    kept = inl.ravel() == 1
    q = p1[good][kept].reshape(-1, 1, 2)
    inside = (q[:, 0, 0] >= 8) & (q[:, 0, 0] < w - 8) & (q[:, 0, 1] >= 8) & (q[:, 0, 1] < h - 8)
    tracker.points = q[inside]
    tracker.ids = None if ids is None else ids[good][kept][inside]
    return M


class PointTracker:
    """Corners carried from one image-motion step to the next (``points``: (P, 1, 2) float32
    in the current image, or None to detect afresh), each with an id (``ids``: (P,) int) that
    it keeps for as long as it is followed (the parallax of the ground, see
    ``fieldcount.geo.parallax.GroundParallax``)."""

    def __init__(self) -> None:
        self.points: np.ndarray | None = None
        self.ids: np.ndarray | None = None
        self._next_id = 0

    def reset(self) -> None:
        """Carry no corner: the next step detects corners afresh, under new ids."""
        self.points = self.ids = None

    def new_ids(self, n: int) -> np.ndarray:
        """``n`` ids never given before (P,) int."""
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return ids


def image_warp(
    prev: np.ndarray,
    cur: np.ndarray,
    scale: float | np.ndarray,
    tracker: PointTracker | None = None,
) -> np.ndarray | None:
    """Full-resolution 3x3 warp from a similarity measured on images scaled by ``scale``
    (one for both axes, or (2,) along x and y: ``resample.axis_scales``)."""
    M = image_similarity(prev, cur, tracker=tracker)
    if M is None:
        return None
    S = scale_matrix(np.broadcast_to(np.asarray(scale, float), (2,)))
    W = np.linalg.inv(S) @ np.vstack([M, [0.0, 0.0, 1.0]]) @ S
    return W


def similarity_motion(M: np.ndarray, cx: float, cy: float) -> tuple[float, float, float]:
    """Shift of the point (cx, cy) and rotation (rad) of a 2x3 similarity."""
    c2 = M @ np.array([cx, cy, 1.0])
    return float(c2[0] - cx), float(c2[1] - cy), math.atan2(M[1, 0], M[0, 0])

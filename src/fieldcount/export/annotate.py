"""``--annotated-video``: the frames with their detections, track ids, the running count and a
small map of the trees found so far under the current footprint.

The writer is fed frame by frame by ``track_video`` (no second pass over the video) and writes
MP4 (OpenCV's mp4v) under a temporary name, renamed into place when the run completes.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from ..errors import GeometryError, InputFileError
from ..frames.processor import FrameResult
from ..geo.camera import Camera, footprint_polygon

__all__ = ["AnnotatedVideo"]

GREEN, YELLOW, WHITE, BLACK, RED = (
    (60, 220, 60),
    (0, 215, 255),
    (255, 255, 255),
    (0, 0, 0),
    (40, 40, 220),
)


class AnnotatedVideo:
    """Draws and writes one annotated frame per processed frame.

    ``min_hits`` is the tracker's confirmation count: a track is counted once it has that many
    observations, as the inventory would.
    """

    def __init__(
        self,
        path: str | Path,
        fps: float,
        size: tuple[int, int],
        min_hits: int = 3,
        map_px: int | None = None,
        camera: Camera | None = None,
    ):
        self.path = Path(path)
        self.tmp = self.path.with_name(f".{self.path.stem}.part{self.path.suffix or '.mp4'}")
        w, h = size
        self.size = (w, h)
        self.map_px = map_px or max(96, min(w, h) // 3)
        self.min_hits = min_hits
        self.hits: Counter[int] = Counter()
        self.where: dict[int, np.ndarray] = {}  # track -> latest ground point (ENU, m)
        self.writer = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter.fourcc(*"mp4v"), fps, (w, h))
        if not self.writer.isOpened():
            raise InputFileError(f"{self.path}: cannot write an MP4 video here")
        self.frames = 0
        self.camera = camera  # for the footprint in the map inset

    def frame_done(self, result: FrameResult) -> None:
        """A ``FrameObserver``: annotate and write the processed frame."""
        p = result.pose
        fp = None
        if self.camera is not None:
            try:
                poly = footprint_polygon(p.C_enu, p.R_cam_to_enu, self.camera, p.ground_z_m)
                fp = np.asarray(poly.exterior.coords)
            except GeometryError:
                fp = None
        d = result.detections
        self.add(
            result.image,
            p.frame,
            d.uv,
            d.radius_px,
            result.track_id,
            d.partial,
            result.ground_enu,
            fp,
        )

    @property
    def counted(self) -> int:
        return sum(1 for n in self.hits.values() if n >= self.min_hits)

    def add(
        self,
        frame: np.ndarray,
        k: int,
        uv: np.ndarray,
        radius_px: np.ndarray,
        track_id: np.ndarray,
        partial: np.ndarray,
        ground_enu: np.ndarray,
        footprint_enu: np.ndarray | None,
    ) -> None:
        """Annotate and write one frame (BGR, modified in place)."""
        for t, g in zip(track_id.tolist(), ground_enu, strict=True):
            if t < 0:  # a piece of a crown tracked in this frame
                continue
            self.hits[t] += 1
            if np.all(np.isfinite(g[:2])):
                self.where[t] = np.asarray(g[:2], float)
        for (u, v), r, t, p in zip(uv, radius_px, track_id.tolist(), partial, strict=True):
            colour = YELLOW if p else GREEN if self.hits[t] >= self.min_hits else WHITE
            c = (int(round(u)), int(round(v)))
            if t < 0:  # a piece of a crown: drawn thin, no id
                cv2.circle(frame, c, max(3, int(round(r))), WHITE, 1, cv2.LINE_AA)
                continue
            cv2.circle(frame, c, max(3, int(round(r))), colour, 2, cv2.LINE_AA)
            cv2.putText(
                frame,
                str(t),
                (c[0] + 4, c[1] - 4),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                colour,
                1,
                cv2.LINE_AA,
            )
        label = f"frame {k}   trees counted {self.counted}"
        cv2.rectangle(frame, (0, 0), (12 + 11 * len(label), 30), BLACK, -1)
        cv2.putText(frame, label, (8, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.6, WHITE, 1, cv2.LINE_AA)
        self._inset(frame, footprint_enu)
        self.writer.write(frame)
        self.frames += 1

    def _inset(self, frame: np.ndarray, footprint: np.ndarray | None) -> None:
        m = self.map_px
        h, w = frame.shape[:2]
        pts = [p for t, p in self.where.items() if self.hits[t] >= self.min_hits]
        allp = np.array(pts).reshape(-1, 2)
        if footprint is not None and len(footprint):
            allp = np.vstack([allp, footprint])
        if not len(allp):
            return
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        span = float(max(hi[0] - lo[0], hi[1] - lo[1], 10.0)) * 1.1
        mid = (lo + hi) / 2

        def px(xy: np.ndarray) -> np.ndarray:  # north up
            q = (np.asarray(xy) - mid) / span * (m - 8)
            return np.column_stack([m / 2 + q[:, 0], m / 2 - q[:, 1]]).astype(np.int32)

        x0, y0 = w - m - 6, h - m - 6
        roi = frame[y0 : y0 + m, x0 : x0 + m]
        roi[:] = (roi * 0.35).astype(np.uint8)
        if footprint is not None and len(footprint):
            cv2.polylines(roi, [px(footprint)], True, YELLOW, 1, cv2.LINE_AA)
        for p in px(np.array(pts).reshape(-1, 2)):
            cv2.circle(roi, (int(p[0]), int(p[1])), 1, GREEN, -1)
        cv2.rectangle(frame, (x0, y0), (x0 + m - 1, y0 + m - 1), WHITE, 1)

    def close(self, ok: bool = True) -> Path | None:
        """Finish the file: renamed into place when ``ok``, else removed."""
        self.writer.release()
        if ok and self.frames:
            self.tmp.replace(self.path)
            return self.path
        self.tmp.unlink(missing_ok=True)
        return None

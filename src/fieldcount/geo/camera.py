"""Pinhole camera with OpenCV distortion, and the geometry between pixels and the ground.

Conventions (DESIGN): camera x right, y down, z along the optical axis; pixel (0, 0) is the
centre of the top-left pixel, so the default principal point is ((W-1)/2, (H-1)/2). A pose is
the camera centre ``C_enu`` (metres, shape (3,)) and ``R_enu_cam`` (camera axes in ENU, (3, 3)).
All functions are vectorised over points, shape (N, 2) pixels or (N, 3) ENU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from ..config import CameraConfig
from ..errors import GeometryError
from .rotation import R_MOUNT_CAM, euler_zyx_to_matrix

__all__ = [
    "Camera",
    "world_to_camera",
    "world_to_pixel",
    "pixel_to_ray_enu",
    "pixel_to_ground",
    "ground_to_pixel_homography",
    "footprint_polygon",
    "gsd_at_centre",
]


@dataclass(frozen=True)
class Camera:
    """Intrinsics, distortion and static mount of one camera.

    ``dist`` holds OpenCV coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]) or is empty.
    ``R_body_cam`` maps camera axes to body FRD axes (the mount with its boresight).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = ()
    R_body_cam: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.R_body_cam is None:
            nadir = euler_zyx_to_matrix(0, -np.pi / 2, 0) @ R_MOUNT_CAM
            object.__setattr__(self, "R_body_cam", nadir)
        if any(self.dist):
            w, h = self.width - 1.0, self.height - 1.0
            t = np.linspace(0.0, 1.0, 17)
            border = np.concatenate(
                [
                    np.stack([t * w, 0 * t], 1),
                    np.stack([t * w, 0 * t + h], 1),
                    np.stack([0 * t, t * h], 1),
                    np.stack([0 * t + w, t * h], 1),
                ]
            )
            with np.errstate(all="ignore"):
                ok = np.isfinite(self.normalise(border)).all()
            if not ok:
                raise GeometryError(
                    f"camera distortion {list(self.dist)}: the lens model folds back inside the "
                    f"{self.width}x{self.height} image, so it cannot be inverted; check the "
                    "calibration (coefficients, or the image size they belong to)"
                )

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> Camera:
        w, h = cfg.width, cfg.height
        if cfg.fx is not None:
            fx = cfg.fx
            fy = cfg.fy if cfg.fy is not None else fx
            cx = cfg.cx if cfg.cx is not None else (w - 1) / 2.0
            cy = cfg.cy if cfg.cy is not None else (h - 1) / 2.0
        else:
            assert cfg.hfov_deg is not None  # guaranteed by CameraConfig
            fx = fy = (w / 2.0) / math.tan(math.radians(cfg.hfov_deg) / 2.0)
            cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
        m, b = cfg.mount, cfg.boresight
        R_body_mount = euler_zyx_to_matrix(
            math.radians(m.roll_deg), math.radians(m.pitch_deg), math.radians(m.yaw_deg)
        )
        R_bore = euler_zyx_to_matrix(
            math.radians(b.roll_deg), math.radians(b.pitch_deg), math.radians(b.yaw_deg)
        )
        return cls(w, h, fx, fy, cx, cy, tuple(cfg.distortion), R_body_mount @ R_bore @ R_MOUNT_CAM)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan((self.width / 2.0) / self.fx)

    @property
    def vfov_rad(self) -> float:
        return 2.0 * math.atan((self.height / 2.0) / self.fy)

    def scaled(self, width: int, height: int) -> Camera:
        """The same camera delivering frames of another size (a resize of every frame)."""
        sx, sy = width / self.width, height / self.height
        return Camera(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            self.dist,
            self.R_body_cam,
        )

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Normalised undistorted coordinates (N, 2) to normalised distorted ones."""
        xy = np.asarray(xy, float)
        if not any(self.dist):
            return xy
        d = list(self.dist) + [0.0] * (8 - len(self.dist))
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Points in camera coordinates (N, 3), z > 0, to pixels (N, 2)."""
        p = np.asarray(p_cam, float)
        xy = self.distort(p[:, :2] / p[:, 2:3])
        return np.stack([self.fx * xy[:, 0] + self.cx, self.fy * xy[:, 1] + self.cy], axis=1)

    def normalise(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) to normalised undistorted coordinates (N, 2).

        Undistortion solves distort(x) = x_d by Newton's method (vectorised, converged to
        1e-13), starting from OpenCV's fixed-point guess.
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        xd = np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy], 1)
        if not any(self.dist):
            return xd
        x = xd.copy()
        for _ in range(8):  # fixed point: a good start inside the model's valid range
            x = x - (self.distort(x) - xd)
        h = 1e-7
        for _ in range(20):  # Newton with a central-difference Jacobian
            f = self.distort(x) - xd
            if np.nanmax(np.abs(f), initial=0.0) < 1e-13:
                break
            jx = (self.distort(x + [h, 0.0]) - self.distort(x - [h, 0.0])) / (2 * h)
            jy = (self.distort(x + [0.0, h]) - self.distort(x - [0.0, h])) / (2 * h)
            det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
            dx = (jy[:, 1] * f[:, 0] - jy[:, 0] * f[:, 1]) / det
            dy = (-jx[:, 1] * f[:, 0] + jx[:, 0] * f[:, 1]) / det
            x = x - np.stack([dx, dy], 1)
        # no inverse where the model folds back (Jacobian not positive) or did not converge
        jx = (self.distort(x + [h, 0.0]) - self.distort(x - [h, 0.0])) / (2 * h)
        jy = (self.distort(x + [0.0, h]) - self.distort(x - [0.0, h])) / (2 * h)
        det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
        bad = ~(np.abs(self.distort(x) - xd).max(axis=1) < 1e-9) | ~(det > 0)
        x[bad] = np.nan
        return x


def world_to_camera(points_enu: np.ndarray, C_enu: np.ndarray, R_enu_cam: np.ndarray) -> np.ndarray:
    """ENU points (N, 3) into camera coordinates (N, 3)."""
    return (np.asarray(points_enu, float) - np.asarray(C_enu, float)) @ np.asarray(R_enu_cam)


def world_to_pixel(
    points_enu: np.ndarray, C_enu: np.ndarray, R_enu_cam: np.ndarray, camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """Project ENU points (N, 3) to pixels (N, 2); also returns the in-front mask (N,).

    Points behind the camera get NaN pixels.
    """
    p = world_to_camera(points_enu, C_enu, R_enu_cam)
    front = p[:, 2] > 1e-9
    uv = np.full((len(p), 2), np.nan)
    if front.any():
        uv[front] = camera.project(p[front])
    return uv, front


def pixel_to_ray_enu(uv: np.ndarray, R_enu_cam: np.ndarray, camera: Camera) -> np.ndarray:
    """Unit ray directions in ENU (N, 3) through pixels (N, 2)."""
    xy = camera.normalise(uv)
    d_cam = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    d = d_cam @ np.asarray(R_enu_cam).T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def pixel_to_ground(
    uv: np.ndarray,
    C_enu: np.ndarray,
    R_enu_cam: np.ndarray,
    camera: Camera,
    ground_z: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Intersect pixel rays with the horizontal plane z = ``ground_z`` (ENU metres).

    Returns the ground points (N, 3) and a mask (N,) of rays that meet the plane in front of
    the camera; the others get NaN.
    """
    d = pixel_to_ray_enu(uv, R_enu_cam, camera)
    C = np.asarray(C_enu, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (ground_z - C[2]) / d[:, 2]
    ok = np.isfinite(s) & (s > 0)
    pts = np.full((len(d), 3), np.nan)
    pts[ok] = C + s[ok, None] * d[ok]
    return pts, ok


def ground_to_pixel_homography(
    C_enu: np.ndarray, R_enu_cam: np.ndarray, camera: Camera, ground_z: float = 0.0
) -> np.ndarray:
    """3x3 homography from ground (x_enu, y_enu, 1) on z = ground_z to undistorted pixels."""
    Rt = np.asarray(R_enu_cam, float).T
    t = -Rt @ (np.asarray(C_enu, float) - np.array([0.0, 0.0, ground_z]))
    A = np.column_stack([Rt[:, 0], Rt[:, 1], t])
    return camera.K @ A


def footprint_polygon(
    C_enu: np.ndarray,
    R_enu_cam: np.ndarray,
    camera: Camera,
    ground_z: float = 0.0,
    per_side: int = 8,
) -> shapely.Polygon:
    """The frame's ground footprint in ENU (a polygon through ``per_side`` points per edge,
    so distortion bends its sides as it bends the image border)."""
    w, h = camera.width - 1.0, camera.height - 1.0
    s = np.linspace(0.0, 1.0, per_side, endpoint=False)
    border = np.concatenate(
        [
            np.stack([s * w, np.zeros_like(s)], 1),
            np.stack([np.full_like(s, w), s * h], 1),
            np.stack([w - s * w, np.full_like(s, h)], 1),
            np.stack([np.zeros_like(s), h - s * h], 1),
        ]
    )
    pts, ok = pixel_to_ground(border, C_enu, R_enu_cam, camera, ground_z)
    if not ok.all():
        raise GeometryError("footprint: part of the image sees above the horizon")
    return shapely.Polygon(pts[:, :2])


def gsd_at_centre(
    C_enu: np.ndarray, R_enu_cam: np.ndarray, camera: Camera, ground_z: float = 0.0
) -> float:
    """Ground sampling distance (metres per pixel) at the principal point."""
    uv = np.array(
        [[camera.cx, camera.cy], [camera.cx + 1.0, camera.cy], [camera.cx, camera.cy + 1.0]]
    )
    pts, ok = pixel_to_ground(uv, C_enu, R_enu_cam, camera, ground_z)
    if not ok.all():
        raise GeometryError("gsd: the principal ray does not meet the ground")
    gx = np.linalg.norm(pts[1] - pts[0])
    gy = np.linalg.norm(pts[2] - pts[0])
    return float(math.sqrt(gx * gy))

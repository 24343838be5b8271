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
from scipy.ndimage import map_coordinates

from ..config import CameraConfig
from ..errors import GeometryError
from .rotation import R_MOUNT_CAM, euler_zyx_to_matrix

__all__ = [
    "Camera",
    "camera_poses",
    "world_to_camera",
    "world_to_pixel",
    "pixel_to_ray_enu",
    "pixel_to_ground",
    "ground_to_pixel_homography",
    "footprint_polygon",
    "gsd_at_centre",
    "gsd_at_pixels",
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
    gimbal: bool = False  # the mount's attitude comes from telemetry, per frame
    R_mount_cam: np.ndarray = None  # type: ignore[assignment]  # camera in the mount (boresight)

    def __post_init__(self) -> None:
        if self.R_body_cam is None:
            nadir = euler_zyx_to_matrix(0, -np.pi / 2, 0) @ R_MOUNT_CAM
            object.__setattr__(self, "R_body_cam", nadir)
        if self.R_mount_cam is None:
            object.__setattr__(self, "R_mount_cam", R_MOUNT_CAM)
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
        """The camera model of a camera profile (intrinsics from the FOV or the calibration)."""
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
        R_mount_cam = R_bore @ R_MOUNT_CAM
        return cls(
            w,
            h,
            fx,
            fy,
            cx,
            cy,
            tuple(cfg.distortion),
            R_body_mount @ R_mount_cam,
            m.kind == "gimbal",
            R_mount_cam,
        )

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
            self.gimbal,
            self.R_mount_cam,
        )

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Normalised undistorted coordinates (N, 2) to normalised distorted ones."""
        xy = np.asarray(xy, float)
        if not any(self.dist):
            return xy
        return np.stack(self._distort_xy(xy[:, 0], xy[:, 1]), axis=1)

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Points in camera coordinates (N, 3), z > 0, to pixels (N, 2)."""
        p = np.asarray(p_cam, float)
        xy = self.distort(p[:, :2] / p[:, 2:3])
        return np.stack([self.fx * xy[:, 0] + self.cx, self.fy * xy[:, 1] + self.cy], axis=1)

    def _distort_jac(self, x: np.ndarray, y: np.ndarray):
        """Distorted coordinates and their analytic Jacobian at (x, y), each shape (N,)."""
        k1, k2, p1, p2, k3, k4, k5, k6 = (list(self.dist) + [0.0] * 8)[:8]
        r2 = x * x + y * y
        num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        rad = num / den
        dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
        dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
        drad = (dnum * den - num * dden) / (den * den)  # d rad / d r2
        xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        cross = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        j11 = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
        j22 = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
        return xd, yd, j11, cross, cross, j22

    def _distort_xy(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distorted coordinates only (the cheap half of :meth:`_distort_jac`)."""
        k1, k2, p1, p2, k3, k4, k5, k6 = (list(self.dist) + [0.0] * 8)[:8]
        xy = x * y
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if k4 or k5 or k6:
            rad = rad / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        return (
            x * rad + 2 * p1 * xy + p2 * (r2 + 2 * x * x),
            y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * xy,
        )

    def _newton(self, xd: np.ndarray, yd: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Solve distort(x, y) = (xd, yd) by Newton's method from (x, y), to 1e-10 (about 1e-7
        px); NaN where the model folds back (Jacobian not positive) or does not converge."""
        with np.errstate(all="ignore"):
            for _ in range(30):
                fx_, fy_, a, b, c, d = self._distort_jac(x, y)
                det = a * d - b * c
                ex, ey = fx_ - xd, fy_ - yd
                x = x - (d * ex - b * ey) / det
                y = y - (-c * ex + a * ey) / det
                gx_, gy_ = self._distort_xy(x, y)  # the residual at the new point
                err = np.abs(gx_ - xd) + np.abs(gy_ - yd)
                if np.nanmax(err, initial=0.0) < 1e-10:
                    break
            bad = ~(err < 1e-8) | ~(det > 0)
        x[bad] = np.nan
        y[bad] = np.nan
        return np.stack([x, y], 1)

    def normalise(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) to normalised undistorted coordinates (N, 2).

        Undistortion solves distort(x) = x_d by Newton's method with the model's analytic
        Jacobian (vectorised, to 1e-10 in normalised units, ~1e-7 px), starting from a
        per-camera table of solutions on a 16-pixel grid (one step finishes it); where the
        model folds back or does not converge the result is NaN rather than a wrong root.
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        xd = (uv[:, 0] - self.cx) / self.fx
        yd = (uv[:, 1] - self.cy) / self.fy
        if not any(self.dist):
            return np.stack([xd, yd], 1)
        lut = self._lut()
        if lut is None:
            k1, k2 = (list(self.dist) + [0.0, 0.0])[:2]
            r2 = xd * xd + yd * yd
            rad0 = 1.0 + r2 * (k1 + r2 * k2)
            x0, y0 = xd / rad0, yd / rad0
        else:
            step, gx, gy = lut
            rc = [uv[:, 1] / step, uv[:, 0] / step]
            x0 = map_coordinates(gx, rc, order=1, mode="nearest")
            y0 = map_coordinates(gy, rc, order=1, mode="nearest")
        return self._newton(xd, yd, x0, y0)

    def _lut(self):
        """(step, x grid, y grid) of undistorted coordinates over the image, built once."""
        cached = self.__dict__.get("_lut_cache")
        if cached is not None:
            return cached if cached != () else None
        step = 16.0
        us = np.arange(0.0, self.width + step, step)
        vs = np.arange(0.0, self.height + step, step)
        U, V = np.meshgrid(us, vs)
        xd, yd = (U.ravel() - self.cx) / self.fx, (V.ravel() - self.cy) / self.fy
        k1, k2 = (list(self.dist) + [0.0, 0.0])[:2]
        rad0 = 1.0 + (xd * xd + yd * yd) * (k1 + (xd * xd + yd * yd) * k2)
        sol = self._newton(xd, yd, xd / rad0, yd / rad0)
        if not np.isfinite(sol).all():
            object.__setattr__(self, "_lut_cache", ())  # the model folds back: no table
            return None
        lut = (step, sol[:, 0].reshape(U.shape), sol[:, 1].reshape(U.shape))
        object.__setattr__(self, "_lut_cache", lut)
        return lut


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
    xy = camera.normalise(uv)
    R = np.asarray(R_enu_cam, float)
    # ray direction R @ (x, y, 1), not normalised: the plane intersection does not need it
    d = xy @ R[:, :2].T + R[:, 2]
    C = np.asarray(C_enu, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (ground_z - C[2]) / d[:, 2]
    ok = np.isfinite(s) & (s > 0)
    pts = C + s[:, None] * d
    pts[~ok] = np.nan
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


def camera_poses(
    camera: Camera,
    pos_enu: np.ndarray,
    R_enu_body: np.ndarray,
    R_enu_mount: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera centres (N, 3) and camera-to-ENU rotations (N, 3, 3) from vehicle poses.

    A fixed or nadir mount rides on the body; a gimbal mount takes the mount frame's attitude
    from telemetry (``R_enu_mount``, stabilised against the horizon), where a frame without a
    gimbal sample gets NaN. The lever arm between GNSS antenna and camera (decimetres on a small
    multicopter) is not modelled.
    """
    pos = np.asarray(pos_enu, float).reshape(-1, 3)
    if camera.gimbal:
        if R_enu_mount is None:
            raise GeometryError(
                "camera mount is 'gimbal' but the telemetry has no gimbal attitude "
                "(GIMBAL_DEVICE_ATTITUDE_STATUS or MOUNT_STATUS)"
            )
        return pos, np.asarray(R_enu_mount, float).reshape(-1, 3, 3) @ camera.R_mount_cam
    return pos, np.asarray(R_enu_body, float).reshape(-1, 3, 3) @ camera.R_body_cam


def gsd_at_pixels(
    uv: np.ndarray, C_enu: np.ndarray, R_enu_cam: np.ndarray, camera: Camera, ground_z: float = 0.0
) -> np.ndarray:
    """Ground sampling distance (metres per pixel) at each pixel (N, 2): the square root of the
    ground area one pixel covers there, so that a tilted frame measures every crown right."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    p0, _ = pixel_to_ground(uv, C_enu, R_enu_cam, camera, ground_z)
    px, _ = pixel_to_ground(uv + [1.0, 0.0], C_enu, R_enu_cam, camera, ground_z)
    py, _ = pixel_to_ground(uv + [0.0, 1.0], C_enu, R_enu_cam, camera, ground_z)
    a, b = px[:, :2] - p0[:, :2], py[:, :2] - p0[:, :2]
    return np.sqrt(np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))

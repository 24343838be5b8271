"""Attitude conventions, converted once at the telemetry edge (DESIGN: World frame, Camera).

MAVLink attitude is body FRD relative to NED as ZYX Euler angles (yaw from north, clockwise).
Inside fieldcount a pose is a rotation matrix that maps camera axes to ENU:
``R_enu_cam = NED_TO_ENU @ R_ned_body @ R_body_cam``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "NED_TO_ENU",
    "euler_zyx_to_matrix",
    "matrix_to_euler_zyx",
    "body_to_enu",
    "mount_to_body",
    "R_MOUNT_CAM",
]

#: ENU coordinates of NED axes (x_enu = y_ned, y_enu = x_ned, z_enu = -z_ned); self-inverse.
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: Camera axes (x right, y down, z optical) in a mount frame whose x axis is the optical axis,
#: y right and z down (the gimbal's own FRD frame).
R_MOUNT_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def euler_zyx_to_matrix(
    roll_rad: ArrayLike, pitch_rad: ArrayLike, yaw_rad: ArrayLike
) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll): child axes expressed in the parent frame.

    Accepts scalars or arrays of shape (N,); returns (3, 3) or (N, 3, 3).
    """
    r, p, y = np.broadcast_arrays(
        np.asarray(roll_rad, float), np.asarray(pitch_rad, float), np.asarray(yaw_rad, float)
    )
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty(r.shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def matrix_to_euler_zyx(R: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`euler_zyx_to_matrix`: (roll, pitch, yaw) in radians, yaw in (-pi, pi]."""
    R = np.asarray(R, float)
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return roll, pitch, yaw


def body_to_enu(roll_rad: ArrayLike, pitch_rad: ArrayLike, yaw_rad: ArrayLike) -> np.ndarray:
    """Body FRD axes in ENU from MAVLink attitude (ZYX Euler relative to NED)."""
    return NED_TO_ENU @ euler_zyx_to_matrix(roll_rad, pitch_rad, yaw_rad)


def mount_to_body(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """Camera axes in the body frame for a mount at the given gimbal angles (degrees).

    Pitch -90 deg, roll 0, yaw 0 is the nadir mount: optical axis along body down, camera x
    along body right, image top toward the nose.
    """
    R_body_mount = euler_zyx_to_matrix(
        np.radians(roll_deg), np.radians(pitch_deg), np.radians(yaw_deg)
    )
    return R_body_mount @ R_MOUNT_CAM

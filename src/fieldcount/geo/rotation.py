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
    "quat_to_matrix",
    "slerp_quat",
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


#: Below this angle between two quaternions slerp is linear interpolation to 1e-12
SLERP_LINEAR_RAD = 1e-6


def quat_to_matrix(q: ArrayLike) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of quaternions (N, 4), scalar last (x, y, z, w), any norm."""
    qa: np.ndarray = np.asarray(q, float)
    qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
    x, y, z, w = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def slerp_quat(t_samples: np.ndarray, quats: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4), scalar last, at times ``t`` (N,) by spherical linear interpolation
    between the samples around each (``t_samples`` (M,) strictly rising, ``quats`` (M, 4));
    times outside the samples get the first or last one. The short way round (q and -q are
    one rotation), as ``scipy.spatial.transform.Slerp``, in a few array operations: building
    a scipy interpolator cost most of a frame's pose."""
    if len(t_samples) == 1:
        return np.repeat(np.asarray(quats[:1], float), len(t), axis=0)
    i = np.clip(np.searchsorted(t_samples, t, side="right") - 1, 0, len(t_samples) - 2)
    f = np.clip((t - t_samples[i]) / (t_samples[i + 1] - t_samples[i]), 0.0, 1.0)[:, None]
    q0 = quats[i] / np.linalg.norm(quats[i], axis=1, keepdims=True)
    q1 = quats[i + 1] / np.linalg.norm(quats[i + 1], axis=1, keepdims=True)
    d = (q0 * q1).sum(1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    angle = np.arccos(np.clip(np.abs(d), 0.0, 1.0))
    s = np.sin(angle)
    near = angle < SLERP_LINEAR_RAD
    safe = np.where(near, 1.0, s)
    w0 = np.where(near, 1.0 - f, np.sin((1.0 - f) * angle) / safe)
    w1 = np.where(near, f, np.sin(f * angle) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)

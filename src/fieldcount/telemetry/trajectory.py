"""The flight's telemetry on the UTC vehicle clock, and poses at any set of frame times.

A :class:`Trajectory` holds separate sample streams (position, attitude, GNSS quality, gimbal,
camera events), each with its own UTC times, as numpy columns. :meth:`Trajectory.poses_at`
interpolates position linearly in the flight's ENU frame and attitude by slerp; a time whose
bracketing samples are further apart than the gap limit (or outside the log) gets no pose.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from ..errors import TelemetryError
from ..geo.frames import LocalFrame
from ..geo.rotation import NED_TO_ENU, quat_to_matrix, slerp_quat

__all__ = [
    "Trajectory",
    "Poses",
    "ClockReport",
    "quat_enu_from_ned_euler",
    "quat_enu_from_ned_quat",
]


def quat_enu_from_ned_euler(
    roll_rad: ArrayLike, pitch_rad: ArrayLike, yaw_rad: ArrayLike
) -> np.ndarray:
    """Body-to-ENU rotations as scipy quaternions (x, y, z, w), shape (N, 4), from MAVLink
    Euler angles (body FRD vs NED, ZYX)."""
    r_ned_body = Rotation.from_euler("ZYX", np.column_stack([yaw_rad, pitch_rad, roll_rad]))
    return (Rotation.from_matrix(NED_TO_ENU) * r_ned_body).as_quat()


def quat_enu_from_ned_quat(q_wxyz: ArrayLike) -> np.ndarray:
    """Body-to-ENU rotations (x, y, z, w) from MAVLink/PX4 quaternions (w, x, y, z) that rotate
    body FRD into NED."""
    q = np.asarray(q_wxyz, float).reshape(-1, 4)
    r_ned_body = Rotation.from_quat(q[:, [1, 2, 3, 0]])
    return (Rotation.from_matrix(NED_TO_ENU) * r_ned_body).as_quat()


@dataclass(frozen=True)
class ClockReport:
    """How boot time was put on UTC: method per boot segment, spreads, link latency."""

    method: str
    segments: int
    residual_s: float
    latency_median_s: float | None = None
    latency_p99_s: float | None = None
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Poses:
    """Vehicle poses at requested times, shape (N, ...); ``valid`` False where none exists."""

    t_utc: np.ndarray
    valid: np.ndarray
    pos_enu: np.ndarray
    R_enu_body: np.ndarray
    height_m: np.ndarray
    vel_enu: np.ndarray
    h_acc_m: np.ndarray
    R_enu_mount: np.ndarray | None = None
    reasons: dict[str, int] = field(default_factory=dict)

    @property
    def n_valid(self) -> int:
        return int(self.valid.sum())


def _gap_ok(t_samples: np.ndarray, t: np.ndarray, max_gap_s: float) -> np.ndarray:
    """True where t is inside the samples and its bracketing samples are close enough."""
    if len(t_samples) == 0:
        return np.zeros(len(t), bool)
    j = np.searchsorted(t_samples, t, side="right")
    inside = (t >= t_samples[0]) & (t <= t_samples[-1])
    lo = np.clip(j - 1, 0, len(t_samples) - 1)
    hi = np.clip(j, 0, len(t_samples) - 1)
    gap = t_samples[hi] - t_samples[lo]
    exact = t_samples[lo] == t
    return inside & ((gap <= max_gap_s) | exact)


def _around(t_samples: np.ndarray, t: np.ndarray) -> tuple[int, int]:
    """The slice [a, b) of sorted ``t_samples`` that brackets every time of ``t`` (N >= 1),
    with a sample to spare either side (interpolating on it equals interpolating on all)."""
    a = max(int(np.searchsorted(t_samples, t.min(), side="right")) - 2, 0)
    b = min(int(np.searchsorted(t_samples, t.max(), side="left")) + 2, len(t_samples))
    return a, max(b, a + 1)


@dataclass(frozen=True)
class Trajectory:
    """Telemetry streams of one vehicle, times in UTC seconds (vehicle clock), sorted.

    Position (N): ``t_pos``, ``lat_deg``, ``lon_deg``, ``alt_amsl_m``, ``height_m`` (above home),
    ``pos_enu`` (N, 3), ``vel_enu`` (N, 3, NaN if not logged). Attitude (M): ``t_att``,
    ``quat_enu_body`` (M, 4, scipy x, y, z, w). GNSS quality (G): ``t_gnss``, ``fix_type``,
    ``h_acc_m`` (NaN if not logged), ``hdop``, ``satellites``. Gimbal (K, optional):
    ``t_gimbal``, ``quat_gimbal`` (K, 4: the mount frame against NED, roll and pitch against the
    horizon) and ``gimbal_yaw_absolute`` (K: yaw from north, else relative to the vehicle's
    heading), the MAVLink gimbal protocol v2 convention. Camera events (E): ``t_events``,
    ``event_kinds``.
    """

    source: str
    kind: str
    frame: LocalFrame
    t_pos: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    height_m: np.ndarray
    pos_enu: np.ndarray
    vel_enu: np.ndarray
    t_att: np.ndarray
    quat_enu_body: np.ndarray
    t_gnss: np.ndarray
    fix_type: np.ndarray
    h_acc_m: np.ndarray
    hdop: np.ndarray
    satellites: np.ndarray
    clock: ClockReport
    t_gimbal: np.ndarray = field(default_factory=lambda: np.zeros(0))
    quat_gimbal: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    gimbal_yaw_absolute: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    t_events: np.ndarray = field(default_factory=lambda: np.zeros(0))
    event_kinds: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=object))
    message_counts: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    sysid: int | None = None

    def __post_init__(self) -> None:
        for name in ("t_pos", "t_att", "t_gnss", "t_gimbal", "t_events"):
            t = getattr(self, name)
            if len(t) > 1 and np.any(np.diff(t) < 0):
                raise TelemetryError(f"{self.source}: {name} is not sorted in time")
        if len(self.t_pos) == 0:
            raise TelemetryError(f"{self.source}: no valid position (no GNSS fix in the log)")
        if len(self.t_att) == 0:
            raise TelemetryError(f"{self.source}: no attitude messages (ATTITUDE or quaternion)")

    def facts_only(self) -> Trajectory:
        """This log with only the first and last of its position, attitude and gimbal
        samples: its source, clock, home, time span, GNSS quality, counts and warnings, for
        what is written after every frame has its pose (an hour's samples are 10 MB). It
        gives no poses where its ends lie further apart than the gap limit (``poses_at``
        guesses none across a gap)."""

        def ends(a: np.ndarray) -> np.ndarray:
            return a[[0, -1]] if len(a) > 2 else a

        return dataclasses.replace(
            self,
            t_pos=ends(self.t_pos),
            lat_deg=ends(self.lat_deg),
            lon_deg=ends(self.lon_deg),
            alt_amsl_m=ends(self.alt_amsl_m),
            height_m=ends(self.height_m),
            pos_enu=ends(self.pos_enu),
            vel_enu=ends(self.vel_enu),
            t_att=ends(self.t_att),
            quat_enu_body=ends(self.quat_enu_body),
            t_gimbal=ends(self.t_gimbal),
            quat_gimbal=ends(self.quat_gimbal),
            gimbal_yaw_absolute=ends(self.gimbal_yaw_absolute),
        )

    @property
    def home(self) -> tuple[float, float, float]:
        return self.frame.lat0_deg, self.frame.lon0_deg, self.frame.alt0_m

    @property
    def t_start(self) -> float:
        return float(max(self.t_pos[0], self.t_att[0]))

    @property
    def t_end(self) -> float:
        return float(min(self.t_pos[-1], self.t_att[-1]))

    def poses_at(self, t_utc: ArrayLike, max_gap_s: float = 0.5) -> Poses:
        """Poses at times ``t_utc`` (N,). Position: linear in ENU; attitude: slerp; where the
        samples bracketing a time are more than ``max_gap_s`` apart, or the time is outside
        the log, ``valid`` is False (counted in ``reasons``), nothing is guessed."""
        t = np.atleast_1d(np.asarray(t_utc, float))
        ok_pos = _gap_ok(self.t_pos, t, max_gap_s)
        ok_att = _gap_ok(self.t_att, t, max_gap_s)
        valid = ok_pos & ok_att
        n = len(t)
        pos = np.full((n, 3), np.nan)
        vel = np.full((n, 3), np.nan)
        height = np.full(n, np.nan)
        R = np.full((n, 3, 3), np.nan)
        if valid.any():
            tv = t[valid]
            # only the samples around the asked times: np.interp copies a strided column
            # whole, which for one frame in an hour's log cost more than the frame's work
            a, b = _around(self.t_pos, tv)
            tp = self.t_pos[a:b]
            pos[valid] = np.column_stack(
                [np.interp(tv, tp, self.pos_enu[a:b, i]) for i in range(3)]
            )
            vel[valid] = np.column_stack(
                [np.interp(tv, tp, self.vel_enu[a:b, i]) for i in range(3)]
            )
            height[valid] = np.interp(tv, tp, self.height_m[a:b])
            R[valid] = self._slerp(self.t_att, self.quat_enu_body, tv)
        h_acc = np.full(n, np.nan)
        if len(self.t_gnss):
            a, b = _around(self.t_gnss, t)
            h_acc = np.interp(t, self.t_gnss[a:b], self.h_acc_m[a:b])
        gimbal = None
        if len(self.t_gimbal):
            gimbal = self._gimbal_at(t, R, max(max_gap_s, 2.0))
            valid = valid & np.isfinite(gimbal[:, 0, 0])
        outside = (t < self.t_start) | (t > self.t_end)
        reasons = {
            "outside_log": int(outside.sum()),
            "telemetry_gap": int((~valid & ~outside).sum()),
        }
        return Poses(t, valid, pos, R, height, vel, h_acc, gimbal, reasons)

    def _gimbal_at(self, t: np.ndarray, R_enu_body: np.ndarray, max_gap_s: float) -> np.ndarray:
        """Mount-frame axes in ENU (N, 3, 3), NaN where no gimbal sample is near."""
        out = np.full((len(t), 3, 3), np.nan)
        ok = _gap_ok(self.t_gimbal, t, max_gap_s) & np.isfinite(R_enu_body[:, 0, 0])
        if not ok.any():
            return out
        r_ned_q = self._slerp(self.t_gimbal, self.quat_gimbal, t[ok])
        j = np.clip(np.searchsorted(self.t_gimbal, t[ok]), 0, len(self.t_gimbal) - 1)
        relative = ~self.gimbal_yaw_absolute[j]
        if relative.any():
            R_ned_body = NED_TO_ENU @ R_enu_body[ok][relative]
            yaw = np.arctan2(R_ned_body[:, 1, 0], R_ned_body[:, 0, 0])
            Rz = Rotation.from_euler("Z", yaw).as_matrix()
            r_ned_q[relative] = Rz @ r_ned_q[relative]
        out[ok] = NED_TO_ENU @ r_ned_q
        return out

    @staticmethod
    def _slerp(t_samples: np.ndarray, quats: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Rotation matrices (N, 3, 3) at times ``t`` (N,), slerp between the samples."""
        # only the samples around the asked times: a frame's pose needs two of the log's
        # thousands
        if len(t):
            lo, hi = _around(t_samples, t)
            t_samples, quats = t_samples[lo:hi], quats[lo:hi]
        # duplicate sample times: keep the last of each
        keep = np.ones(len(t_samples), bool)
        keep[:-1] = np.diff(t_samples) > 0
        return quat_to_matrix(slerp_quat(t_samples[keep], quats[keep], t))

    def euler_deg(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Roll, pitch, yaw (degrees, MAVLink convention) of the attitude samples."""
        r_ned_body = Rotation.from_matrix(NED_TO_ENU) * Rotation.from_quat(self.quat_enu_body)
        yaw, pitch, roll = r_ned_body.as_euler("ZYX", degrees=True).T
        return roll, pitch, yaw % 360.0

"""The simulated flight: a lawnmower survey along the rows with take-off and landing.

The true states are sampled on a fixed grid (``STATE_HZ``) of vehicle time since boot; frames
and telemetry messages interpolate them. The attitude is the one a multicopter needs to fly
the path (thrust against gravity, acceleration and air drag in the wind) plus gusts, yaw
wobble and vibration. Reported states add what a real autopilot gets wrong: a GNSS random
walk, noise, and an attitude bias.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import gaussian_filter1d

from .orchard import Orchard
from .scenario import FlightConfig, GnssConfig

__all__ = ["STATE_HZ", "TrueStates", "ReportedStates", "plan_passes", "fly", "report"]

STATE_HZ = 200.0
GRAVITY = 9.80665
DRAG_PER_S = 0.17  # air drag / airspeed of a small multicopter: ~10 deg of tilt at 10 m/s


@dataclass(frozen=True)
class TrueStates:
    """True vehicle states on a uniform grid of ``t_boot_s`` (seconds since boot), shape (N,).

    ``pos_enu``/``vel_enu`` (N, 3) in metres; z is height above home. Attitude in radians,
    MAVLink convention (body FRD vs NED, ZYX), ``yaw_rad`` unwrapped (continuous).
    """

    t_boot_s: np.ndarray
    pos_enu: np.ndarray
    vel_enu: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    airborne: np.ndarray
    survey_start_s: float
    survey_end_s: float
    vibration_rad: np.ndarray | None = None  # (N, 2) roll, pitch: the part no 25 Hz log sees

    def at(self, t_boot_s: ArrayLike) -> dict[str, np.ndarray]:
        """Linear interpolation of every state at times ``t_boot_s`` (M,)."""
        return _states_at(self, t_boot_s)


@dataclass(frozen=True)
class ReportedStates:
    """What the autopilot believes, on the same grid: true + errors."""

    t_boot_s: np.ndarray
    pos_enu: np.ndarray
    vel_enu: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    gnss_error_enu: np.ndarray
    attitude_bias_rad: np.ndarray

    def at(self, t_boot_s: ArrayLike) -> dict[str, np.ndarray]:
        """Linear interpolation of every believed state at times ``t_boot_s`` (M,)."""
        return _states_at(self, t_boot_s)


def _states_at(s: TrueStates | ReportedStates, t_boot_s: ArrayLike) -> dict[str, np.ndarray]:
    """Position, velocity (M, 3) and the attitude angles (M,) interpolated at ``t_boot_s``."""
    t = np.atleast_1d(np.asarray(t_boot_s, float))
    out = {
        "pos_enu": np.stack([np.interp(t, s.t_boot_s, s.pos_enu[:, i]) for i in range(3)], 1),
        "vel_enu": np.stack([np.interp(t, s.t_boot_s, s.vel_enu[:, i]) for i in range(3)], 1),
    }
    for name in ("roll_rad", "pitch_rad", "yaw_rad"):
        out[name] = np.interp(t, s.t_boot_s, getattr(s, name))
    return out


def plan_passes(orchard: Orchard, cfg: FlightConfig, footprint_across_m: float) -> np.ndarray:
    """Cross-row offsets (metres, field frame) of the survey passes."""
    spacing = footprint_across_m * (1.0 - cfg.side_overlap)
    if cfg.passes is not None:
        n = cfg.passes
    else:
        n = max(1, int(math.ceil(orchard.width_m / spacing - 1e-9)) + 1)
    return (np.arange(n) - (n - 1) / 2.0) * spacing


def _polyline(points: list[np.ndarray], step: float) -> np.ndarray:
    out = [points[0][None]]
    for p, q in zip(points[:-1], points[1:], strict=True):
        n = max(1, int(math.ceil(np.linalg.norm(q - p) / step)))
        s = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.append(p + s * (q - p))
    return np.concatenate(out)


def _path(
    orchard: Orchard, cfg: FlightConfig, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense 3-D path (P, 3), target speed (P,), and a survey flag (P,) for the passes."""
    step = 0.05
    h = cfg.altitude_m
    half = orchard.length_m / 2.0 + cfg.lead_in_m
    segs: list[tuple[np.ndarray, float, bool, bool]] = []  # (points, speed, survey, stop at end)

    def to3(ac: np.ndarray, z: float) -> np.ndarray:
        xy = orchard.from_field(np.atleast_2d(ac))
        return np.column_stack([xy, np.full(len(xy), z)])

    home = np.array([0.0, 0.0, 0.0])
    top = np.array([0.0, 0.0, h])
    segs.append((_polyline([home, top], step), cfg.climb_rate_mps, False, True))
    first = to3(np.array([-half, offsets[0]]), h)[0]
    segs.append((_polyline([top, first], step), cfg.speed_mps, False, True))
    direction = 1.0
    for j, c in enumerate(offsets):
        a0, a1 = -half * direction, half * direction
        segs.append(
            (
                _polyline([to3(np.array([a0, c]), h)[0], to3(np.array([a1, c]), h)[0]], step),
                cfg.speed_mps,
                True,
                j + 1 == len(offsets),
            )
        )
        if j + 1 < len(offsets):
            c_next = offsets[j + 1]
            r = abs(c_next - c) / 2.0
            n = max(8, int(math.ceil(math.pi * r / step)))
            phi = np.linspace(0.0, math.pi, n + 1)[1:]
            mid = (c + c_next) / 2.0
            sgn = np.sign(c_next - c)
            ac = np.stack([a1 + direction * r * np.sin(phi), mid - sgn * r * np.cos(phi)], axis=1)
            segs.append((to3(ac, h), min(cfg.turn_speed_mps, cfg.speed_mps), False, False))
        direction = -direction
    last = segs[-1][0][-1]
    segs.append((_polyline([last, top], step), cfg.speed_mps, False, True))
    segs.append((_polyline([top, home], step), cfg.climb_rate_mps, False, True))

    pts: list[np.ndarray] = []
    speed: list[np.ndarray] = []
    survey: list[np.ndarray] = []
    for k, (p, v, s, stop) in enumerate(segs):
        if k > 0 and np.allclose(p[0], pts[-1][-1]):
            p = p[1:]
        pts.append(p)
        vv = np.full(len(p), v)
        if stop:  # corners of the path: slow right down (pass-to-turn joints are smooth)
            vv[-1] = min(v, 0.3)
        speed.append(vv)
        survey.append(np.full(len(p), s))
    return np.concatenate(pts), np.concatenate(speed), np.concatenate(survey)


def _ou(rng: np.random.Generator, n: int, sigma: float, tau_s: float, dt: float) -> np.ndarray:
    """Ornstein-Uhlenbeck process with stationary std ``sigma``, shape (n,)."""
    if sigma == 0.0:
        return np.zeros(n)
    a = math.exp(-dt / tau_s)
    w = rng.normal(0.0, sigma * math.sqrt(1.0 - a * a), n)
    x = np.empty(n)
    x[0] = rng.normal(0.0, sigma)
    # recursive filter: x[k] = a x[k-1] + w[k]
    from scipy.signal import lfilter

    x[1:] = lfilter([1.0], [1.0, -a], w[1:], zi=[a * x[0]])[0]
    return x


def _smooth_ou(
    rng: np.random.Generator,
    n: int,
    sigma: float,
    tau_s: float,
    dt: float,
    response_s: float = 0.15,
) -> np.ndarray:
    """An OU disturbance seen through the airframe's response (a first-order lag of
    ``response_s``: inertia and the attitude controller), rescaled to std ``sigma``. A bare OU
    path has white-noise angular acceleration, which no vehicle has."""
    from scipy.signal import lfilter

    x = _ou(rng, n, sigma, tau_s, dt)
    if sigma == 0.0 or n < 2:
        return x
    a = math.exp(-dt / response_s)
    y = lfilter([1.0 - a], [1.0, -a], x, zi=[a * x[0]])[0]
    return y * (sigma / max(float(y.std()), 1e-12))


def fly(
    orchard: Orchard,
    cfg: FlightConfig,
    footprint_across_m: float,
    takeoff_s: float,
    log_start_s: float,
    rng: np.random.Generator,
) -> TrueStates:
    """The true states from log start to landing (+2 s on the ground)."""
    offsets = plan_passes(orchard, cfg, footprint_across_m)
    path, v_target, survey = _path(orchard, cfg, offsets)
    ds = np.linalg.norm(np.diff(path, axis=0), axis=1)
    # speed limited by acceleration, forward then backward, from rest to rest
    v = v_target.copy()
    v[0] = 0.0
    for i in range(1, len(v)):
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * cfg.accel_mps2 * ds[i - 1]))
    v[-1] = 0.0
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * cfg.accel_mps2 * ds[i]))
    v_mid = np.maximum(0.5 * (v[1:] + v[:-1]), 0.02)
    t_path = np.concatenate([[0.0], np.cumsum(ds / v_mid)]) + takeoff_s

    dt = 1.0 / STATE_HZ
    t_end = t_path[-1] + 2.0
    t = np.arange(log_start_s, t_end, dt)
    n = len(t)
    pos = np.stack([np.interp(t, t_path, path[:, i]) for i in range(3)], axis=1)
    survey_t = t_path[survey.astype(bool)]
    airborne = (t > takeoff_s) & (t < t_path[-1])

    # disturbances while airborne, faded in and out over the climb
    fade = np.clip(pos[:, 2] / max(cfg.altitude_m, 1e-6), 0.0, 1.0)
    east_n, north_n = (
        _smooth_ou(rng, n, cfg.lateral_wobble_m / math.sqrt(2), 4.0, dt, 0.5) for _ in range(2)
    )
    up_n = _smooth_ou(rng, n, cfg.height_wobble_m, 3.0, dt, 0.5)
    pos = pos + fade[:, None] * np.stack([east_n, north_n, up_n], axis=1)
    vel = np.gradient(pos, dt, axis=0)
    vel_s = gaussian_filter1d(vel, sigma=0.15 * STATE_HZ, axis=0, mode="nearest")
    acc = gaussian_filter1d(
        np.gradient(vel_s, dt, axis=0), sigma=0.1 * STATE_HZ, axis=0, mode="nearest"
    )

    # yaw follows the horizontal course, rate-limited; held when hovering
    speed_h = np.hypot(vel_s[:, 0], vel_s[:, 1])
    course = np.arctan2(vel_s[:, 0], vel_s[:, 1])
    moving = speed_h > 0.4
    if moving.any():
        idx = np.where(moving, np.arange(n), 0)
        np.maximum.accumulate(idx, out=idx)
        first = np.argmax(moving)
        idx[:first] = first
        course = course[idx]
    else:
        course = np.zeros(n)
    course = np.unwrap(course)
    yaw = np.empty(n)
    yaw[0] = course[0]
    max_step = math.radians(60.0) * dt
    for i in range(1, n):
        yaw[i] = yaw[i - 1] + np.clip(course[i] - yaw[i - 1], -max_step, max_step)
    yaw = yaw + fade * _smooth_ou(rng, n, math.radians(cfg.yaw_wobble_deg), 3.0, dt)

    # thrust direction: specific force = acc + g + drag (ENU), expressed in the heading frame
    wdir = math.radians(cfg.wind_from_deg)
    wind = -cfg.wind_speed_mps * np.array([math.sin(wdir), math.cos(wdir), 0.0])
    f = acc + np.array([0.0, 0.0, GRAVITY]) + DRAG_PER_S * airborne[:, None] * (vel_s - wind)
    fwd = f[:, 0] * np.sin(yaw) + f[:, 1] * np.cos(yaw)
    right = f[:, 0] * np.cos(yaw) - f[:, 1] * np.sin(yaw)
    up = f[:, 2]
    norm = np.sqrt(fwd**2 + right**2 + up**2)
    roll = np.arcsin(np.clip(right / norm, -1, 1))
    pitch = np.arctan2(-fwd, up)
    gust = math.radians(cfg.gust_deg)
    vib = math.radians(cfg.vibration_deg)
    gust_r = _smooth_ou(rng, n, gust, cfg.gust_tau_s, dt)
    gust_p = _smooth_ou(rng, n, gust, cfg.gust_tau_s, dt)
    vibration = fade[:, None] * rng.normal(0, vib, (n, 2))
    roll = roll + fade * gust_r + vibration[:, 0]
    pitch = pitch + fade * gust_p + vibration[:, 1]
    on_ground = ~airborne & (pos[:, 2] < 0.05)
    roll[on_ground] = 0.0
    pitch[on_ground] = 0.0
    vibration[on_ground] = 0.0

    return TrueStates(
        t_boot_s=t,
        pos_enu=pos,
        vel_enu=vel_s,
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw,
        airborne=airborne,
        survey_start_s=float(survey_t[0]),
        survey_end_s=float(survey_t[-1]),
        vibration_rad=vibration,
    )


def report(truth: TrueStates, cfg: GnssConfig, rng: np.random.Generator) -> ReportedStates:
    """Reported states: GNSS random walk + noise on position, bias + noise on attitude."""
    n = len(truth.t_boot_s)
    dt = 1.0 / STATE_HZ
    step_h = cfg.drift_m / math.sqrt(2.0) * math.sqrt(dt / 100.0)
    step_v = cfg.alt_drift_m * math.sqrt(dt / 100.0)
    walk = np.cumsum(rng.normal(0.0, 1.0, (n, 3)) * np.array([step_h, step_h, step_v]), axis=0)
    # the autopilot's position is an EKF output: its noise is smooth from frame to frame
    # (correlated over about a second), not white; the magnitude is the scenario's noise_m
    noise = gaussian_filter1d(rng.normal(0.0, 1.0, (n, 3)), sigma=1.0 * STATE_HZ, axis=0)
    noise *= cfg.noise_m / max(noise.std(), 1e-12)
    err = walk + noise
    bias = np.radians(cfg.attitude_bias_deg) * rng.normal(0.0, 1.0, 3)
    att_noise = gaussian_filter1d(rng.normal(0.0, 1.0, (n, 3)), sigma=0.05 * STATE_HZ, axis=0)
    att_noise *= np.radians(cfg.attitude_noise_deg) / max(float(att_noise.std()), 1e-12)
    vib = truth.vibration_rad if truth.vibration_rad is not None else np.zeros((n, 2))
    vel_noise = gaussian_filter1d(rng.normal(0.0, 0.05, (n, 3)), sigma=0.05 * STATE_HZ, axis=0)
    return ReportedStates(
        t_boot_s=truth.t_boot_s,
        pos_enu=truth.pos_enu + err,
        vel_enu=truth.vel_enu + vel_noise,
        # the estimator filters the airframe's vibration out: it never reaches the log
        roll_rad=truth.roll_rad - vib[:, 0] + bias[0] + att_noise[:, 0],
        pitch_rad=truth.pitch_rad - vib[:, 1] + bias[1] + att_noise[:, 1],
        yaw_rad=truth.yaw_rad + bias[2] + att_noise[:, 2],
        gnss_error_enu=err,
        attitude_bias_rad=bias,
    )

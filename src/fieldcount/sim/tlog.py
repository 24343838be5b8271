"""A MAVLink 2 telemetry log (.tlog, ArduPilot dialect) of the simulated flight.

A .tlog is a sequence of records: an 8-byte big-endian receive time (microseconds since the
Unix epoch, on the ground station's clock) followed by one raw MAVLink packet. Message fields
carry the vehicle clock (``time_boot_ms``); the record times carry the radio link's latency and
bursty jitter, so only SYSTEM_TIME gives a precise mapping of boot time to UTC.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..geo.frames import LocalFrame
from .flight import ReportedStates, TrueStates
from .scenario import FlightConfig, GnssConfig, TelemetrySimConfig

__all__ = ["TlogStats", "write_tlog", "link_latency"]

VEHICLE_SYSID, VEHICLE_COMPID = 1, mavlink.MAV_COMP_ID_AUTOPILOT1
GCS_SYSID, GCS_COMPID = 255, mavlink.MAV_COMP_ID_MISSIONPLANNER
COPTER_AUTO_MODE = 3


@dataclass(frozen=True)
class TlogStats:
    """What the simulated telemetry writer did: messages per type, packets lost, latency."""

    messages: dict[str, int]
    lost: int
    latency_median_s: float
    latency_p99_s: float
    latency_max_s: float


def link_latency(
    t_send_s: np.ndarray, cfg: TelemetrySimConfig, rng: np.random.Generator
) -> np.ndarray:
    """Per-packet latency (s) for packets sent at sorted times ``t_send_s``; arrivals stay in
    order. Bursts stall the link: packets queue, then arrive together."""
    n = len(t_send_s)
    lat = cfg.latency_s + (rng.exponential(cfg.jitter_s, n) if cfg.jitter_s > 0 else np.zeros(n))
    if cfg.burst_every_s > 0 and n:
        t0, t1 = float(t_send_s[0]), float(t_send_s[-1])
        k = rng.poisson((t1 - t0) / cfg.burst_every_s)
        for tb in rng.uniform(t0, t1, k):
            peak = cfg.burst_s * rng.uniform(0.4, 1.0)
            inside = (t_send_s >= tb) & (t_send_s < tb + peak)
            lat[inside] = np.maximum(lat[inside], tb + peak - t_send_s[inside] + cfg.latency_s)
    recv = t_send_s + lat
    recv = np.maximum.accumulate(recv) + np.arange(n) * 1e-6  # in order, at least 1 us apart
    return recv - t_send_s


def _wrap_pi(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def write_tlog(
    path: Path,
    reported: ReportedStates,
    truth: TrueStates,
    frame: LocalFrame,
    home_alt_amsl_m: float,
    tcfg: TelemetrySimConfig,
    gcfg: GnssConfig,
    fcfg: FlightConfig,
    boot_utc: float,
    rng: np.random.Generator,
) -> TlogStats:
    """Write the .tlog of the flight; returns message counts and the link's latency figures."""
    t_first, t_last = float(reported.t_boot_s[0]), float(reported.t_boot_s[-1])
    lock = gcfg.lock_after_s

    def times(hz: float, phase: float) -> np.ndarray:
        t = np.arange(t_first + phase, t_last, 1.0 / hz)
        return t + rng.normal(0.0, 0.0008, len(t))  # scheduler jitter

    schedule = {
        "HEARTBEAT": times(1.0, 0.011),
        "SYSTEM_TIME": times(1.0, 0.213),
        "GLOBAL_POSITION_INT": times(tcfg.position_hz, 0.003),
        "GPS_RAW_INT": times(tcfg.gps_hz, 0.017),
        "ATTITUDE": times(tcfg.attitude_hz, 0.007),
        "VFR_HUD": times(4.0, 0.029),
        "HOME_POSITION": np.arange(max(lock, t_first) + 0.5, t_last, 10.0),
    }
    states = {name: reported.at(t) for name, t in schedule.items()}
    truth_air = {
        name: np.interp(t, truth.t_boot_s, truth.airborne.astype(float)) > 0.5
        for name, t in schedule.items()
    }

    home_lat, home_lon = frame.lat0_deg, frame.lon0_deg
    wdir = math.radians(fcfg.wind_from_deg)
    wind = -fcfg.wind_speed_mps * np.array([math.sin(wdir), math.cos(wdir), 0.0])
    # attitude rates from the reported angles on the state grid
    rates = {
        a: np.gradient(
            np.unwrap(getattr(reported, a)) if a == "yaw_rad" else getattr(reported, a),
            reported.t_boot_s,
        )
        for a in ("roll_rad", "pitch_rad", "yaw_rad")
    }

    mav = mavlink.MAVLink(None, srcSystem=VEHICLE_SYSID, srcComponent=VEHICLE_COMPID)
    entries: list[tuple[float, bytes, str]] = []

    def pack(t: float, msg: mavlink.MAVLink_message, name: str) -> None:
        entries.append((t, msg.pack(mav), name))
        mav.seq = (mav.seq + 1) % 256

    order = sorted((float(t), name, i) for name, ts in schedule.items() for i, t in enumerate(ts))
    geo_cache: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT"):
        geo_cache[name] = frame.to_geodetic(states[name]["pos_enu"])
    for t, name, i in order:
        s = states[name]
        ms = int(round(t * 1000.0))
        locked = t >= lock
        if name == "HEARTBEAT":
            air = bool(truth_air[name][i])
            base = (
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            )
            if air:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            msg = mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base,
                COPTER_AUTO_MODE if air else 0,
                mavlink.MAV_STATE_ACTIVE if air else mavlink.MAV_STATE_STANDBY,
                3,
            )
        elif name == "SYSTEM_TIME":
            unix_us = 0
            if locked:
                unix_us = int(
                    round((boot_utc + t + rng.normal(0, tcfg.system_time_jitter_ms / 1000.0)) * 1e6)
                )
            msg = mav.system_time_encode(unix_us, ms)
        elif name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT"):
            lat, lon, _ = geo_cache[name]
            e, n_, u = s["pos_enu"][i]
            ve, vn, vu = s["vel_enu"][i]
            lat_e7 = int(round(lat[i] * 1e7)) if locked else 0
            lon_e7 = int(round(lon[i] * 1e7)) if locked else 0
            alt_mm = int(round((home_alt_amsl_m + u) * 1000.0)) if locked else 0
            if name == "GLOBAL_POSITION_INT":
                hdg = int(round(math.degrees(s["yaw_rad"][i]) % 360.0 * 100.0)) % 36000
                msg = mav.global_position_int_encode(
                    ms,
                    lat_e7,
                    lon_e7,
                    alt_mm,
                    int(round(u * 1000.0)),
                    int(round(vn * 100)),
                    int(round(ve * 100)),
                    int(round(-vu * 100)),
                    hdg,
                )
            else:
                gs = math.hypot(ve, vn)
                cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0)) % 36000
                fix = gcfg.fix_type if locked else mavlink.GPS_FIX_TYPE_NO_FIX
                msg = mav.gps_raw_int_encode(
                    int(round(t * 1e6)),
                    fix,
                    lat_e7,
                    lon_e7,
                    alt_mm,
                    int(round(gcfg.hdop * 100)),
                    int(round(gcfg.hdop * 150)),
                    int(round(gs * 100)),
                    cog if gs > 0.2 else 0,
                    gcfg.satellites if locked else 3,
                    alt_mm,
                    int(round(gcfg.h_acc_m * 1000)),
                    int(round(gcfg.h_acc_m * 1500)),
                    int(round(0.05 * 1000)),
                    0,
                    0,
                )
        elif name == "ATTITUDE":
            k = min(int(round((t - t_first) * 200.0)), len(reported.t_boot_s) - 1)
            msg = mav.attitude_encode(
                ms,
                float(s["roll_rad"][i]),
                float(s["pitch_rad"][i]),
                float(_wrap_pi(s["yaw_rad"][i])),
                float(rates["roll_rad"][k]),
                float(rates["pitch_rad"][k]),
                float(rates["yaw_rad"][k]),
            )
        elif name == "VFR_HUD":
            v = s["vel_enu"][i]
            airspeed = float(np.linalg.norm((v - wind)[:2])) if truth_air[name][i] else 0.0
            msg = mav.vfr_hud_encode(
                airspeed,
                float(np.hypot(v[0], v[1])),
                int(round(math.degrees(s["yaw_rad"][i]))) % 360,
                45 if truth_air[name][i] else 0,
                float(home_alt_amsl_m + s["pos_enu"][i][2]),
                float(v[2]),
            )
        else:  # HOME_POSITION
            msg = mav.home_position_encode(
                int(round(home_lat * 1e7)),
                int(round(home_lon * 1e7)),
                int(round(home_alt_amsl_m * 1000)),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                int(round(t * 1e6)),
            )
        pack(t, msg, name)

    t_send = np.array([e[0] for e in entries])
    keep = rng.random(len(entries)) >= tcfg.loss_fraction
    latency = link_latency(t_send[keep], tcfg, rng)
    recv_utc = boot_utc + t_send[keep] + latency
    kept = [e for e, k in zip(entries, keep, strict=True) if k]

    # the ground station's own heartbeats, stamped on its own clock
    gcs = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    gcs_records = []
    for k, tg in enumerate(np.arange(boot_utc + t_first + 0.4, boot_utc + t_last, 1.0)):
        gcs.seq = k % 256
        buf = gcs.heartbeat_encode(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        ).pack(gcs)
        gcs_records.append((float(tg), buf))

    records = [(float(r), e[1]) for r, e in zip(recv_utc, kept, strict=True)] + gcs_records
    records.sort(key=lambda rec: rec[0])
    with open(path, "wb") as fh:
        for t_rx, buf in records:
            fh.write(struct.pack(">Q", int(round(t_rx * 1e6))) + buf)

    counts: dict[str, int] = {}
    for e in kept:
        counts[e[2]] = counts.get(e[2], 0) + 1
    counts["HEARTBEAT(GCS)"] = len(gcs_records)
    return TlogStats(
        messages=counts,
        lost=int((~keep).sum()),
        latency_median_s=float(np.median(latency)),
        latency_p99_s=float(np.percentile(latency, 99)),
        latency_max_s=float(latency.max()),
    )

"""MAVLink telemetry logs (.tlog) to a Trajectory.

A .tlog is records of an 8-byte big-endian receive time (microseconds, UTC, ground station
clock) and one raw MAVLink 1 or 2 packet. The scanner walks the records itself and decodes only
the message types geotagging needs, with pymavlink's message definitions and CRC (fastcrc), so a
one-hour log loads in seconds. Damaged records are skipped and counted: the scanner resyncs on
the next plausible record.
"""

from __future__ import annotations

import struct
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator import mavcrc

from ..errors import InputFileError, TelemetryError
from ..geo.frames import LocalFrame
from .clock import min_latency_offset, robust_offset, split_boots
from .trajectory import (
    ClockReport,
    Trajectory,
    quat_enu_from_ned_euler,
    quat_enu_from_ned_quat,
)

__all__ = ["scan_tlog", "read_tlog", "TlogScan", "WANTED"]

WANTED = (
    "HEARTBEAT", "SYSTEM_TIME", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "ATTITUDE",
    "ATTITUDE_QUATERNION", "HOME_POSITION", "VFR_HUD", "MOUNT_STATUS",
    "GIMBAL_DEVICE_ATTITUDE_STATUS", "CAMERA_FEEDBACK", "CAMERA_TRIGGER", "CAMERA_IMAGE_CAPTURED",
)  # fmt: skip

_MSG = {cls.id: cls for cls in mavlink.mavlink_map.values() if cls.msgname in WANTED}
_CRC_EXTRA = {cls.id: cls.crc_extra for cls in mavlink.mavlink_map.values()}
_LEN = {cls.id: cls.unpacker.size for cls in mavlink.mavlink_map.values()}
_TS = struct.Struct(">Q")
_MAX_SKEW_US = 7 * 86400 * 1_000_000  # a plausible record time is within a week of the last


def _crc16(buf: bytes) -> int:
    if mavcrc.mcrf4xx is not None:
        return mavcrc.mcrf4xx(buf, 0xFFFF)
    return mavcrc.x25crc_slow(buf).crc  # pragma: no cover - fastcrc ships with pymavlink


@dataclass
class TlogScan:
    """Decoded records per message name: lists of (t_rx_s, sysid, compid, fields dict)."""

    path: str
    records: dict[str, list[tuple[float, int, int, dict]]] = field(
        default_factory=lambda: defaultdict(list)
    )
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    packets: int = 0
    bad_crc: int = 0
    skipped_bytes: int = 0
    resyncs: int = 0
    truncated_tail: bool = False


def scan_tlog(path: str | Path) -> TlogScan:
    """Walk a .tlog's records and decode the wanted messages (see module doc)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputFileError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise InputFileError(f"{p}: is a directory, expected a .tlog file") from None
    except OSError as exc:
        raise InputFileError(f"{p}: cannot read ({exc.strerror})") from None
    scan = TlogScan(str(p))
    n = len(data)
    if n == 0:
        raise TelemetryError(f"{p}: empty file, expected a MAVLink .tlog")
    pos = 0
    last_ts = None
    while pos + 8 + 8 <= n:
        magic = data[pos + 8]
        ok = magic in (0xFD, 0xFE)
        if ok:
            plen = data[pos + 9]
            if magic == 0xFD:
                hdr = 10
                total = 8 + 12 + plen + (13 if data[pos + 10] & 0x01 else 0)
            else:
                hdr = 6
                total = 8 + 8 + plen
            if pos + total > n:
                scan.truncated_tail = True
                break
            ts = _TS.unpack_from(data, pos)[0]
            if last_ts is not None and abs(ts - last_ts) > _MAX_SKEW_US:
                ok = False
        if ok:
            if magic == 0xFD:
                sysid, compid = data[pos + 13], data[pos + 14]
                msgid = data[pos + 15] | (data[pos + 16] << 8) | (data[pos + 17] << 16)
            else:
                sysid, compid, msgid = data[pos + 11], data[pos + 12], data[pos + 13]
            extra = _CRC_EXTRA.get(msgid)
            end = pos + 8 + hdr + plen
            if extra is None:
                ok = last_ts is not None  # unknown id: trust framing only after good packets
            else:
                crc = _crc16(data[pos + 9 : end] + bytes((extra,)))
                ok = crc == (data[end] | (data[end + 1] << 8))
                if not ok:
                    scan.bad_crc += 1
        if not ok:
            # resync: the next byte where a plausible record starts
            scan.resyncs += 1
            nxt = pos + 1
            while nxt + 16 <= n:
                m1 = data.find(b"\xfd", nxt + 8)
                m2 = data.find(b"\xfe", nxt + 8)
                cands = [m for m in (m1, m2) if m >= 0]
                if not cands:
                    nxt = n
                    break
                nxt = min(cands) - 8
                ts = _TS.unpack_from(data, nxt)[0]
                if last_ts is None or abs(ts - last_ts) <= _MAX_SKEW_US:
                    if last_ts is None and not (9.46e14 < ts < 4.1e15):
                        nxt += 1
                        continue
                    break
                nxt += 1
            scan.skipped_bytes += nxt - pos
            pos = nxt
            continue
        last_ts = ts
        scan.packets += 1
        cls = _MSG.get(msgid)
        if cls is not None:
            fields = _decode_fields(cls, data[pos + 8 + hdr : pos + 8 + hdr + plen])
            scan.records[cls.msgname].append((ts / 1e6, sysid, compid, fields))
            scan.counts[cls.msgname] += 1
        else:
            scan.counts["other"] += 1
        pos += total
    if pos < n and not scan.truncated_tail:
        scan.skipped_bytes += n - pos
        scan.truncated_tail = n - pos > 0
    if scan.packets == 0:
        raise TelemetryError(
            f"{p}: no MAVLink packets found (expected a .tlog: 8-byte time + MAVLink 1/2 packet)"
        )
    return scan


_LAYOUT: dict[int, list[tuple[str, int, int]]] = {}


def _layout(cls) -> list[tuple[str, int, int]]:
    """(field name, first slot in the unpacked tuple, array length or 0) for a message class,
    as pymavlink's own decoder lays them out (wire order sorts fields by type size)."""
    lay = _LAYOUT.get(cls.id)
    if lay is None:
        lay = []
        for i, order in enumerate(cls.orders):
            length = cls.lengths[order]
            tip = sum(cls.lengths[:order])
            lay.append((cls.fieldnames[i], tip, length if length > 1 else 0))
        _LAYOUT[cls.id] = lay
    return lay


def _decode_fields(cls, payload: bytes) -> dict:
    size = cls.unpacker.size
    if len(payload) < size:  # MAVLink 2 trims trailing zero bytes
        payload = payload + bytes(size - len(payload))
    vals = cls.unpacker.unpack(payload[:size])
    out = {}
    for name, start, alen in _layout(cls):
        out[name] = vals[start : start + alen] if alen else vals[start]
    return out


_NON_AUTOPILOT_TYPES = {
    mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_TYPE_CAMERA,
    mavlink.MAV_TYPE_ADSB, mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
}  # fmt: skip


def _pick_system(scan: TlogScan, sysid: int | None) -> int:
    by_sys: dict[int, int] = defaultdict(int)
    for name in ("GLOBAL_POSITION_INT", "ATTITUDE", "ATTITUDE_QUATERNION", "GPS_RAW_INT"):
        for _, s, _, _ in scan.records.get(name, []):
            by_sys[s] += 1
    if sysid is not None:
        if sysid not in by_sys:
            have = ", ".join(str(s) for s in sorted(by_sys)) or "none"
            raise TelemetryError(
                f"{scan.path}: no position or attitude from system {sysid} (systems: {have})"
            )
        return sysid
    vehicles = set()
    for _, s, _, f in scan.records.get("HEARTBEAT", []):
        if (
            f["type"] not in _NON_AUTOPILOT_TYPES
            and f["autopilot"] != mavlink.MAV_AUTOPILOT_INVALID
        ):
            vehicles.add(s)
    cands = {s: c for s, c in by_sys.items() if not vehicles or s in vehicles}
    if not cands:
        raise TelemetryError(
            f"{scan.path}: no vehicle position or attitude messages "
            "(GLOBAL_POSITION_INT, GPS_RAW_INT, ATTITUDE)"
        )
    return max(cands, key=lambda s: cands[s])


def _cols(rows: list[tuple[float, int, int, dict]], *names: str) -> list[np.ndarray]:
    out = [np.array([r[0] for r in rows], float)]
    for nm in names:
        out.append(np.array([r[3][nm] for r in rows], float))
    return out


def read_tlog(path: str | Path, sysid: int | None = None) -> Trajectory:
    """Read a .tlog into a Trajectory of one vehicle (the autopilot by default)."""
    scan = scan_tlog(path)
    return trajectory_from_scan(scan, sysid)


def trajectory_from_scan(scan: TlogScan, sysid: int | None = None) -> Trajectory:
    src = scan.path
    sid = _pick_system(scan, sysid)
    # the autopilot component of that system: the one sending attitude
    rec = {k: [r for r in v if r[1] == sid] for k, v in scan.records.items()}
    att_comps = [r[2] for r in rec.get("ATTITUDE", []) + rec.get("ATTITUDE_QUATERNION", [])]
    if att_comps:
        comp = max(set(att_comps), key=att_comps.count)
        for k in ("ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "SYSTEM_TIME"):
            if k in rec:
                rec[k] = [r for r in rec[k] if r[2] == comp]
    warn: list[str] = []

    # boot segments over every message that carries time_boot_ms, in arrival order
    timed = []
    for name in ("SYSTEM_TIME", "GLOBAL_POSITION_INT", "ATTITUDE", "ATTITUDE_QUATERNION"):
        for r in rec.get(name, []):
            timed.append((r[0], r[3]["time_boot_ms"] / 1000.0))
    if not timed:
        raise TelemetryError(f"{src}: no messages with time_boot_ms from system {sid}")
    timed.sort()
    t_rx_all = np.array([a for a, _ in timed])
    t_boot_all = np.array([b for _, b in timed])
    seg_all = split_boots(t_boot_all)
    seg_starts = t_rx_all[np.r_[0, np.flatnonzero(np.diff(seg_all)) + 1]]

    def seg_of(t_rx: np.ndarray) -> np.ndarray:
        return np.searchsorted(seg_starts, t_rx, side="right") - 1

    offsets, methods, residuals = [], [], []
    lat_med, lat_p99 = [], []
    st = rec.get("SYSTEM_TIME", [])
    st_rx, st_unix, st_boot = _cols(st, "time_unix_usec", "time_boot_ms")
    st_seg = seg_of(st_rx)
    for k in range(len(seg_starts)):
        in_k = st_seg == k
        est = robust_offset(st_boot[in_k] / 1000.0, st_unix[in_k] / 1e6)
        sel = seg_all == k
        if est is not None:
            off, spread, _ = est
            methods.append("system_time")
            lag = t_rx_all[sel] - (t_boot_all[sel] + off)
            lat_med.append(float(np.median(lag)))
            lat_p99.append(float(np.percentile(lag, 99)))
        else:
            off, med, p99 = min_latency_offset(t_boot_all[sel], t_rx_all[sel])
            spread = med
            methods.append("receive_time")
            lat_med.append(med)
            lat_p99.append(p99)
            warn.append(
                f"{src}: boot segment {k + 1} has no SYSTEM_TIME with UTC: times come from the "
                f"ground station's receive times (minimum-latency method; latency above the "
                f"minimum: median {med:.2f} s, 99 % {p99:.2f} s)"
            )
        offsets.append(off)
        residuals.append(spread)
    offsets_a = np.array(offsets)
    if len(seg_starts) > 1:
        warn.append(f"{src}: the autopilot rebooted {len(seg_starts) - 1} time(s) in the log")

    def utc(rows: list, boot_field: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
        t_rx = np.array([r[0] for r in rows], float)
        boot = np.array([r[3][boot_field] for r in rows], float) / scale
        return boot + offsets_a[np.clip(seg_of(t_rx), 0, None)], t_rx

    # home
    home = None
    hp = rec.get("HOME_POSITION", [])
    if hp:
        lats = np.array([r[3]["latitude"] for r in hp]) / 1e7
        lons = np.array([r[3]["longitude"] for r in hp]) / 1e7
        alts = np.array([r[3]["altitude"] for r in hp]) / 1000.0
        good = (lats != 0) | (lons != 0)
        if good.any():
            # the last home set (re-arming moves it); HOME_POSITION repeats while flying
            home = (float(lats[good][-1]), float(lons[good][-1]), float(alts[good][-1]))

    # position: GLOBAL_POSITION_INT, else GPS_RAW_INT
    gpi = [r for r in rec.get("GLOBAL_POSITION_INT", []) if r[3]["lat"] != 0 or r[3]["lon"] != 0]
    gps = rec.get("GPS_RAW_INT", [])
    if gpi:
        t_pos, _ = utc(gpi, "time_boot_ms", 1000.0)
        lat = np.array([r[3]["lat"] for r in gpi]) / 1e7
        lon = np.array([r[3]["lon"] for r in gpi]) / 1e7
        alt = np.array([r[3]["alt"] for r in gpi]) / 1000.0
        rel = np.array([r[3]["relative_alt"] for r in gpi]) / 1000.0
        vel_ned = np.array([[r[3]["vx"], r[3]["vy"], r[3]["vz"]] for r in gpi], float) / 100.0
        vel = vel_ned[:, [1, 0, 2]] * [1, 1, -1]
        if home is None:
            home = (float(lat[0]), float(lon[0]), float(alt[0] - rel[0]))
    else:
        fix = [r for r in gps if r[3]["fix_type"] >= 3]
        if not fix:
            raise TelemetryError(
                f"{src}: no position: no GLOBAL_POSITION_INT and no GPS_RAW_INT with a 3D fix"
            )
        t_pos = _gps_time(fix, offsets_a, seg_of)
        lat = np.array([r[3]["lat"] for r in fix]) / 1e7
        lon = np.array([r[3]["lon"] for r in fix]) / 1e7
        alt = np.array([r[3]["alt"] for r in fix]) / 1000.0
        vel = np.full((len(fix), 3), np.nan)
        if home is None:
            home = (float(lat[0]), float(lon[0]), float(alt[0]))
        rel = alt - home[2]
        warn.append(f"{src}: no GLOBAL_POSITION_INT: positions from GPS_RAW_INT (raw GNSS)")

    frame = LocalFrame(*home)
    order = np.argsort(t_pos, kind="stable")
    t_pos, lat, lon, alt, rel, vel = (
        t_pos[order],
        lat[order],
        lon[order],
        alt[order],
        rel[order],
        vel[order],
    )
    pos_enu = frame.to_enu(lat, lon, alt)

    # attitude
    att = rec.get("ATTITUDE", [])
    if att:
        t_att, _ = utc(att, "time_boot_ms", 1000.0)
        r_, p_, y_ = (np.array([r[3][k] for r in att], float) for k in ("roll", "pitch", "yaw"))
        quat = quat_enu_from_ned_euler(r_, p_, y_)
    elif rec.get("ATTITUDE_QUATERNION"):
        aq = rec["ATTITUDE_QUATERNION"]
        t_att, _ = utc(aq, "time_boot_ms", 1000.0)
        quat = quat_enu_from_ned_quat(
            [[r[3]["q1"], r[3]["q2"], r[3]["q3"], r[3]["q4"]] for r in aq]
        )
    else:
        raise TelemetryError(
            f"{src}: no attitude (no ATTITUDE or ATTITUDE_QUATERNION from system {sid})"
        )
    finite = np.isfinite(quat).all(axis=1) & (np.linalg.norm(quat, axis=1) > 0.5)
    order = np.argsort(t_att[finite], kind="stable")
    t_att, quat = t_att[finite][order], quat[finite][order]

    # GNSS quality
    if gps:
        t_gnss = _gps_time(gps, offsets_a, seg_of)
        fix_type = np.array([r[3]["fix_type"] for r in gps], float)
        h_acc = np.array([r[3].get("h_acc", 0) for r in gps], float) / 1000.0
        h_acc[h_acc <= 0] = np.nan
        hdop = np.array([r[3]["eph"] for r in gps], float) / 100.0
        hdop[hdop >= 655.0] = np.nan
        sats = np.array([r[3]["satellites_visible"] for r in gps], float)
        sats[sats == 255] = np.nan
        o = np.argsort(t_gnss, kind="stable")
        t_gnss, fix_type, h_acc, hdop, sats = t_gnss[o], fix_type[o], h_acc[o], hdop[o], sats[o]
    else:
        t_gnss = fix_type = h_acc = hdop = sats = np.zeros(0)
        warn.append(f"{src}: no GPS_RAW_INT: GNSS quality unknown")

    t_gim, q_gim = _gimbal(rec, offsets_a, seg_of, lat_med)
    t_ev, kinds = _camera_events(rec, offsets_a, seg_of)

    latm = float(np.median(lat_med)) if lat_med else None
    latp = float(np.max(lat_p99)) if lat_p99 else None
    method = methods[0] if len(set(methods)) == 1 else "mixed"
    counts = {k: len(v) for k, v in scan.records.items() if v}
    skipped = {
        "bad_crc": scan.bad_crc,
        "skipped_bytes": scan.skipped_bytes,
        "resyncs": scan.resyncs,
        "truncated_tail": int(scan.truncated_tail),
    }
    if scan.bad_crc or scan.skipped_bytes:
        warn.append(
            f"{src}: {scan.bad_crc} corrupt packet(s), {scan.skipped_bytes} byte(s) skipped "
            f"({scan.resyncs} resync(s))"
        )
    for w in warn:
        if "receive times" in w:
            warnings.warn(w, stacklevel=3)
    return Trajectory(
        source=src,
        kind="tlog",
        frame=frame,
        t_pos=t_pos,
        lat_deg=lat,
        lon_deg=lon,
        alt_amsl_m=alt,
        height_m=rel,
        pos_enu=pos_enu,
        vel_enu=vel,
        t_att=t_att,
        quat_enu_body=quat,
        t_gnss=t_gnss,
        fix_type=fix_type,
        h_acc_m=h_acc,
        hdop=hdop,
        satellites=sats,
        clock=ClockReport(
            method,
            len(seg_starts),
            float(np.max(residuals)),
            latm,
            latp,
            tuple(w for w in warn if "receive" in w),
        ),
        t_gimbal=t_gim,
        quat_body_mount=q_gim,
        t_events=t_ev,
        event_kinds=kinds,
        message_counts=counts,
        skipped=skipped,
        warnings=tuple(warn),
        sysid=sid,
    )


def _gps_time(rows, offsets, seg_of) -> np.ndarray:
    """GPS_RAW_INT.time_usec is UTC epoch or boot time depending on the autopilot."""
    t_rx = np.array([r[0] for r in rows], float)
    tu = np.array([r[3]["time_usec"] for r in rows], float) / 1e6
    boot = tu < 946684800.0
    out = tu.copy()
    out[boot] = tu[boot] + offsets[np.clip(seg_of(t_rx[boot]), 0, None)]
    return out


def _gimbal(rec, offsets, seg_of, lat_med) -> tuple[np.ndarray, np.ndarray]:
    """Gimbal attitude relative to the body, as scipy quaternions of R_body_mount."""
    from scipy.spatial.transform import Rotation

    gd = rec.get("GIMBAL_DEVICE_ATTITUDE_STATUS", [])
    if gd:
        t_rx = np.array([r[0] for r in gd])
        t = np.array([r[3]["time_boot_ms"] for r in gd], float) / 1000.0
        t = t + offsets[np.clip(seg_of(t_rx), 0, None)]
        q = np.array([r[3]["q"] for r in gd], float)  # w, x, y, z
        ok = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
        # flag 32 (GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME) or older 'yaw lock off' frames:
        # treat as relative to the vehicle
        rot = Rotation.from_quat(q[ok][:, [1, 2, 3, 0]])
        o = np.argsort(t[ok])
        return t[ok][o], rot.as_quat()[o]
    ms = rec.get("MOUNT_STATUS", [])
    if ms:
        # no time field: receive time less the link's median latency
        t = np.array([r[0] for r in ms]) - (float(np.median(lat_med)) if lat_med else 0.0)
        pitch = np.array([r[3]["pointing_a"] for r in ms], float) / 100.0
        roll = np.array([r[3]["pointing_b"] for r in ms], float) / 100.0
        yaw = np.array([r[3]["pointing_c"] for r in ms], float) / 100.0
        rot = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]), degrees=True)
        o = np.argsort(t)
        return t[o], rot.as_quat()[o]
    return np.zeros(0), np.zeros((0, 4))


def _camera_events(rec, offsets, seg_of) -> tuple[np.ndarray, np.ndarray]:
    times, kinds = [], []
    for r in rec.get("CAMERA_FEEDBACK", []):
        times.append(r[3]["time_usec"] / 1e6)
        kinds.append("CAMERA_FEEDBACK")
    for r in rec.get("CAMERA_TRIGGER", []):
        t = r[3]["time_usec"] / 1e6
        if t < 946684800.0:
            t += offsets[max(int(seg_of(np.array([r[0]]))[0]), 0)]
        times.append(t)
        kinds.append("CAMERA_TRIGGER")
    for r in rec.get("CAMERA_IMAGE_CAPTURED", []):
        t = r[3]["time_utc"] / 1e6
        if t < 946684800.0:
            t = r[3]["time_boot_ms"] / 1000.0 + offsets[max(int(seg_of(np.array([r[0]]))[0]), 0)]
        times.append(t)
        kinds.append("CAMERA_IMAGE_CAPTURED")
    if not times:
        return np.zeros(0), np.zeros(0, dtype=object)
    t_a = np.array(times)
    o = np.argsort(t_a, kind="stable")
    return t_a[o], np.array(kinds, dtype=object)[o]

"""MAVLink telemetry logs (.tlog) to a Trajectory.

A .tlog is records of an 8-byte big-endian receive time (microseconds, UTC, ground station
clock) and one raw MAVLink 1 or 2 packet. The scanner walks the records itself: it frames every
packet, checks the CRC of the message types geotagging needs, and keeps their payloads; each
type is then decoded at once with numpy (a structured dtype built from pymavlink's wire format),
so a one-hour log loads in seconds. Damaged records are skipped and counted: the scanner
resyncs on the next plausible record.
"""

from __future__ import annotations

import re
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator import mavcrc
from scipy.spatial.transform import Rotation

from ..errors import TelemetryError
from ..geo.frames import LocalFrame
from ..inputs import read_input_bytes
from .clock import min_latency_offset, robust_offset, split_boots
from .trajectory import ClockReport, Trajectory, quat_enu_from_ned_euler, quat_enu_from_ned_quat

__all__ = [
    "MsgTable",
    "TlogScan",
    "scan_tlog",
    "scan_tlog_bytes",
    "read_tlog",
    "trajectory_from_scan",
    "WANTED",
]

WANTED = (
    "HEARTBEAT", "SYSTEM_TIME", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "ATTITUDE",
    "ATTITUDE_QUATERNION", "HOME_POSITION", "MOUNT_STATUS", "GIMBAL_DEVICE_ATTITUDE_STATUS",
    "CAMERA_FEEDBACK", "CAMERA_TRIGGER", "CAMERA_IMAGE_CAPTURED",
)  # fmt: skip

_CLASSES = {cls.id: cls for cls in mavlink.mavlink_map.values() if cls.msgname in WANTED}
_TS = struct.Struct(">Q")
_MAX_SKEW_US = 7 * 86400 * 1_000_000  # a plausible record time is within a week of the last
_UNIX_2000 = 946684800.0
_NP = {"B": "u1", "b": "i1", "H": "u2", "h": "i2", "I": "u4", "i": "i4", "Q": "u8", "q": "i8",
       "f": "f4", "d": "f8", "c": "S1"}  # fmt: skip


def _dtype(cls) -> np.dtype:
    """numpy structured dtype of a message's payload, in wire order."""
    tokens = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format[1:])
    if len(tokens) != len(cls.ordered_fieldnames):
        raise AssertionError(f"unexpected wire format for {cls.msgname}")
    fields: list[tuple] = []
    for name, (count, ch) in zip(cls.ordered_fieldnames, tokens, strict=True):
        n = int(count) if count else 1
        if ch == "s":
            fields.append((name, f"S{n}"))
        else:
            fields.append((name, "<" + _NP[ch], (n,)) if n > 1 else (name, "<" + _NP[ch]))
    dt = np.dtype(fields)
    assert dt.itemsize == cls.unpacker.size
    return dt


_DTYPES = {mid: _dtype(cls) for mid, cls in _CLASSES.items()}
_CRC_EXTRA = {mid: cls.crc_extra for mid, cls in _CLASSES.items()}
_ALL_CRC_EXTRA = {cls.id: cls.crc_extra for cls in mavlink.mavlink_map.values()}
_KNOWN = set(_ALL_CRC_EXTRA)


def _crc16(buf: bytes) -> int:
    if mavcrc.mcrf4xx is not None:
        return mavcrc.mcrf4xx(buf, 0xFFFF)
    return mavcrc.x25crc_slow(buf).crc  # pragma: no cover - fastcrc ships with pymavlink


@dataclass
class MsgTable:
    """One message type's records as columns: receive time (UTC s), system, component, file
    position (packet index), and the decoded fields (``cols``)."""

    name: str
    t_rx: np.ndarray
    sysid: np.ndarray
    compid: np.ndarray
    idx: np.ndarray
    cols: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.t_rx)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.cols[key]

    def where(self, mask: np.ndarray) -> MsgTable:
        """The rows where ``mask`` (N,) is true."""
        return MsgTable(
            self.name,
            self.t_rx[mask],
            self.sysid[mask],
            self.compid[mask],
            self.idx[mask],
            {k: v[mask] for k, v in self.cols.items()},
        )


@dataclass
class TlogScan:
    """Every message table of a .tlog (one ``MsgTable`` per type) and its packet counts."""

    path: str
    tables: dict[str, MsgTable] = field(default_factory=dict)
    packets: int = 0
    other: int = 0
    bad_crc: int = 0
    skipped_bytes: int = 0
    resyncs: int = 0
    truncated_tail: bool = False
    bad_timestamps: int = 0

    def table(self, name: str) -> MsgTable | None:
        """The table of one message type, or None."""
        t = self.tables.get(name)
        return t if t is not None and len(t) else None


def _resync(data: bytes, start: int, last_ts: int | None) -> int:
    """The next position where a plausible record starts (magic byte, sane time)."""
    n = len(data)
    nxt = start
    while nxt + 16 <= n:
        cands = [m for m in (data.find(b"\xfd", nxt + 8), data.find(b"\xfe", nxt + 8)) if m >= 0]
        if not cands:
            return n
        nxt = min(cands) - 8
        ts = _TS.unpack_from(data, nxt)[0]
        if last_ts is not None and abs(ts - last_ts) <= _MAX_SKEW_US:
            return nxt
        if last_ts is None and 9.46e14 < ts < 4.1e15:  # 2000 to 2099
            return nxt
        nxt += 1
    return n


def scan_tlog(path: str | Path) -> TlogScan:
    """Frame every record of a .tlog and decode the wanted messages (see module doc)."""
    p = Path(path)
    return scan_tlog_bytes(read_input_bytes(p, "a .tlog file"), str(p))


def scan_tlog_bytes(data: bytes, name: str) -> TlogScan:
    """As ``scan_tlog`` on the bytes of a .tlog (``name`` names it in messages): the live
    service scans the recent part of the log it records."""
    p = name
    if not data:
        raise TelemetryError(f"{p}: empty file, expected a MAVLink .tlog")
    scan = TlogScan(str(p))
    n = len(data)
    keep: dict[int, tuple[list, list, list, list, list]] = {}
    pos, last_ts, packets = 0, None, 0
    crc16, unpack_ts = _crc16, _TS.unpack_from
    while pos + 16 <= n:
        magic = data[pos + 8]
        if (magic == 0xFD and pos + 20 > n) or (magic == 0xFE and pos + 16 > n):
            scan.truncated_tail = True  # not even a whole header left
            break
        if magic == 0xFD:
            plen = data[pos + 9]
            hdr = 10
            total = 20 + plen + (13 if data[pos + 10] & 0x01 else 0)
            msgid = data[pos + 15] | (data[pos + 16] << 8) | (data[pos + 17] << 16)
        elif magic == 0xFE:
            plen = data[pos + 9]
            hdr = 6
            total = 16 + plen
            msgid = data[pos + 13]
        else:
            msgid = -1
        ok = msgid >= 0
        if ok and pos + total > n:
            scan.truncated_tail = True
            break
        if ok:
            ts = unpack_ts(data, pos)[0]
            ok = last_ts is None or abs(ts - last_ts) <= _MAX_SKEW_US
        extra = _CRC_EXTRA.get(msgid)
        if ok and (extra is not None or last_ts is None):
            if extra is None:  # the first record must be a known, valid message
                ok = msgid in _KNOWN
                extra = _ALL_CRC_EXTRA.get(msgid, 0)
            end = pos + 8 + hdr + plen
            if ok and crc16(data[pos + 9 : end] + bytes((extra,))) != (
                data[end] | (data[end + 1] << 8)
            ):
                scan.bad_crc += 1
                ok = False
        if not ok:
            scan.resyncs += 1
            nxt = _resync(data, pos + 1, last_ts)
            scan.skipped_bytes += nxt - pos
            pos = nxt
            continue
        last_ts = ts
        if msgid in _CLASSES:
            lists = keep.get(msgid)
            if lists is None:
                lists = keep[msgid] = ([], [], [], [], [])
            lists[0].append(ts)
            if magic == 0xFD:
                lists[1].append(data[pos + 13])
                lists[2].append(data[pos + 14])
            else:
                lists[1].append(data[pos + 11])
                lists[2].append(data[pos + 12])
            lists[3].append(packets)
            size = _DTYPES[msgid].itemsize
            payload = data[pos + 8 + hdr : pos + 8 + hdr + plen]
            # MAVLink 2 trims trailing zero bytes of the payload
            lists[4].append(payload if plen >= size else payload + bytes(size - plen))
        else:
            scan.other += 1
        packets += 1
        pos += total
    if pos < n:
        scan.truncated_tail = True
        scan.skipped_bytes += n - pos
    scan.packets = packets
    if packets == 0:
        raise TelemetryError(
            f"{p}: no MAVLink packets found (expected a .tlog: 8-byte time + MAVLink 1/2 packet)"
        )
    for msgid, (ts, sys_, comp, idx, payloads) in keep.items():
        dt = _DTYPES[msgid]
        size = dt.itemsize
        arr = np.frombuffer(b"".join(pl[:size] for pl in payloads), dtype=dt)
        cls = _CLASSES[msgid]
        scan.tables[cls.msgname] = MsgTable(
            cls.msgname,
            np.array(ts, np.float64) / 1e6,
            np.array(sys_, np.uint8),
            np.array(comp, np.uint8),
            np.array(idx, np.int64),
            {name: arr[name] for name in dt.names or ()},
        )
    _repair_receive_times(scan)
    return scan


def _repair_receive_times(scan: TlogScan, window: int = 9, tolerance_s: float = 5.0) -> None:
    """A record time is outside any CRC: a damaged one that jumps away from its neighbours in
    the file is replaced by their median (and counted)."""
    from scipy.ndimage import median_filter

    tables = [t for t in scan.tables.values() if len(t)]
    if not tables:
        return
    idx = np.concatenate([t.idx for t in tables])
    ts = np.concatenate([t.t_rx for t in tables])
    if len(ts) < window:
        return
    order = np.argsort(idx, kind="stable")
    med = np.empty_like(ts)
    med[order] = median_filter(ts[order], size=window, mode="nearest")
    bad = np.abs(ts - med) > tolerance_s
    if not bad.any():
        return
    scan.bad_timestamps = int(bad.sum())
    start = 0
    for t in tables:
        sl = slice(start, start + len(t))
        t.t_rx = np.where(bad[sl], med[sl], t.t_rx)
        start += len(t)


_NON_AUTOPILOT_TYPES = {
    mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_TYPE_CAMERA,
    mavlink.MAV_TYPE_ADSB, mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
}  # fmt: skip


def _pick_system(scan: TlogScan, sysid: int | None) -> int:
    by_sys: dict[int, int] = {}
    for name in ("GLOBAL_POSITION_INT", "ATTITUDE", "ATTITUDE_QUATERNION", "GPS_RAW_INT"):
        t = scan.table(name)
        if t is not None:
            s, c = np.unique(t.sysid, return_counts=True)
            for si, ci in zip(s.tolist(), c.tolist(), strict=True):
                by_sys[si] = by_sys.get(si, 0) + ci
    if sysid is not None:
        if sysid not in by_sys:
            have = ", ".join(str(s) for s in sorted(by_sys)) or "none"
            raise TelemetryError(
                f"{scan.path}: no position or attitude from system {sysid} (systems: {have})"
            )
        return sysid
    vehicles: set[int] = set()
    hb = scan.table("HEARTBEAT")
    if hb is not None:
        real = ~np.isin(hb["type"], list(_NON_AUTOPILOT_TYPES)) & (
            hb["autopilot"] != mavlink.MAV_AUTOPILOT_INVALID
        )
        vehicles = set(np.unique(hb.sysid[real]).tolist())
    cands = {s: c for s, c in by_sys.items() if not vehicles or s in vehicles}
    if not cands:
        raise TelemetryError(
            f"{scan.path}: no vehicle position or attitude messages "
            "(GLOBAL_POSITION_INT, GPS_RAW_INT, ATTITUDE)"
        )
    return max(cands, key=lambda s: cands[s])


def read_tlog(path: str | Path, sysid: int | None = None) -> Trajectory:
    """Read a .tlog into a Trajectory of one vehicle (the autopilot by default)."""
    return trajectory_from_scan(scan_tlog(path), sysid)


def _empty(name: str) -> MsgTable:
    z = np.zeros(0)
    return MsgTable(name, z, z.astype(np.uint8), z.astype(np.uint8), z.astype(np.int64), {})


def trajectory_from_scan(
    scan: TlogScan,
    sysid: int | None = None,
    home: tuple[float, float, float] | None = None,
) -> Trajectory:
    """The Trajectory of one system of a scan; ``home`` (lat, lon, alt AMSL) fixes the local
    frame's origin (a live session keeps one frame while its window of telemetry moves on)."""
    src = scan.path
    fixed_home = home
    sid = _pick_system(scan, sysid)
    rec: dict[str, MsgTable] = {}
    for name, t in scan.tables.items():
        rec[name] = t.where(t.sysid == sid)
    # the autopilot component of that system: the one sending attitude
    att_comp = np.concatenate(
        [rec[k].compid for k in ("ATTITUDE", "ATTITUDE_QUATERNION") if k in rec]
        or [np.zeros(0, np.uint8)]
    )
    if len(att_comp):
        vals, cnt = np.unique(att_comp, return_counts=True)
        comp = int(vals[np.argmax(cnt)])
        for k in ("ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "SYSTEM_TIME"):
            if k in rec:
                rec[k] = rec[k].where(rec[k].compid == comp)
    get = lambda name: rec.get(name) or _empty(name)  # noqa: E731
    warn: list[str] = []

    # boot segments over every message that carries time_boot_ms, in file order
    timed = [
        get(n) for n in ("SYSTEM_TIME", "GLOBAL_POSITION_INT", "ATTITUDE", "ATTITUDE_QUATERNION")
    ]
    timed = [t for t in timed if len(t)]
    if not timed:
        raise TelemetryError(f"{src}: no messages with time_boot_ms from system {sid}")
    idx_all = np.concatenate([t.idx for t in timed])
    order = np.argsort(idx_all, kind="stable")
    idx_all = idx_all[order]
    t_rx_all = np.concatenate([t.t_rx for t in timed])[order]
    t_boot_all = np.concatenate([t["time_boot_ms"] / 1000.0 for t in timed])[order]
    seg_all = split_boots(t_boot_all)
    seg_starts = idx_all[np.r_[0, np.flatnonzero(np.diff(seg_all)) + 1]]

    def seg_of(t: MsgTable) -> np.ndarray:
        return np.clip(np.searchsorted(seg_starts, t.idx, side="right") - 1, 0, None)

    offsets, methods, residuals, lat_med, lat_p99 = [], [], [], [], []
    st = get("SYSTEM_TIME")
    st_seg = seg_of(st)
    for seg in range(len(seg_starts)):
        in_k = st_seg == seg
        est = None
        if len(st):
            est = robust_offset(st["time_boot_ms"][in_k] / 1000.0, st["time_unix_usec"][in_k] / 1e6)
        sel = seg_all == seg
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
                f"{src}: boot segment {seg + 1} has no SYSTEM_TIME with UTC: times come from the "
                f"ground station's receive times (minimum-latency method; latency above the "
                f"minimum: median {med:.2f} s, 99 % {p99:.2f} s)"
            )
        offsets.append(off)
        residuals.append(spread)
    offsets_a = np.array(offsets)
    if len(seg_starts) > 1:
        warn.append(f"{src}: the autopilot rebooted {len(seg_starts) - 1} time(s) in the log")

    def utc_boot_ms(t: MsgTable) -> np.ndarray:
        return t["time_boot_ms"] / 1000.0 + offsets_a[seg_of(t)]

    def utc_usec(t: MsgTable, key: str) -> np.ndarray:
        """A time_usec field that is UTC epoch on some autopilots and boot time on others."""
        tu = t[key].astype(float) / 1e6
        return np.where(tu < _UNIX_2000, tu + offsets_a[seg_of(t)], tu)

    # home: the last one set (re-arming moves it); HOME_POSITION repeats while flying
    home = None
    hp = get("HOME_POSITION")
    if len(hp):
        good = (hp["latitude"] != 0) | (hp["longitude"] != 0)
        if good.any():
            j = np.flatnonzero(good)[-1]
            home = (hp["latitude"][j] / 1e7, hp["longitude"][j] / 1e7, hp["altitude"][j] / 1000.0)

    gpi = get("GLOBAL_POSITION_INT")
    if len(gpi):
        gpi = gpi.where((gpi["lat"] != 0) | (gpi["lon"] != 0))
    gps = get("GPS_RAW_INT")
    if len(gpi):
        t_pos = utc_boot_ms(gpi)
        lat, lon = gpi["lat"] / 1e7, gpi["lon"] / 1e7
        alt, rel = gpi["alt"] / 1000.0, gpi["relative_alt"] / 1000.0
        vel = np.column_stack([gpi["vy"], gpi["vx"], -gpi["vz"].astype(float)]) / 100.0
        if home is None:
            home = (float(lat[0]), float(lon[0]), float(alt[0] - rel[0]))
    else:
        fix = gps.where(gps["fix_type"] >= 3) if len(gps) else gps
        if not len(fix):
            raise TelemetryError(
                f"{src}: no position: no GLOBAL_POSITION_INT and no GPS_RAW_INT with a 3D fix"
            )
        t_pos = utc_usec(fix, "time_usec")
        lat, lon, alt = fix["lat"] / 1e7, fix["lon"] / 1e7, fix["alt"] / 1000.0
        vel = np.full((len(fix), 3), np.nan)
        if home is None:
            home = (float(lat[0]), float(lon[0]), float(alt[0]))
        rel = alt - home[2]
        warn.append(f"{src}: no GLOBAL_POSITION_INT: positions from GPS_RAW_INT (raw GNSS)")
    if fixed_home is not None:
        home = fixed_home
    frame = LocalFrame(float(home[0]), float(home[1]), float(home[2]))
    o = np.argsort(t_pos, kind="stable")
    t_pos, lat, lon, alt, rel, vel = t_pos[o], lat[o], lon[o], alt[o], rel[o], vel[o]
    pos_enu = frame.to_enu(lat, lon, alt)

    att, aq = get("ATTITUDE"), get("ATTITUDE_QUATERNION")
    if len(att):
        t_att = utc_boot_ms(att)
        quat = quat_enu_from_ned_euler(att["roll"], att["pitch"], att["yaw"])
    elif len(aq):
        t_att = utc_boot_ms(aq)
        quat = quat_enu_from_ned_quat(np.column_stack([aq["q1"], aq["q2"], aq["q3"], aq["q4"]]))
    else:
        raise TelemetryError(
            f"{src}: no attitude (no ATTITUDE or ATTITUDE_QUATERNION from system {sid})"
        )
    finite = np.isfinite(quat).all(axis=1)
    o = np.argsort(t_att[finite], kind="stable")
    t_att, quat = t_att[finite][o], quat[finite][o]

    if len(gps):
        t_gnss = utc_usec(gps, "time_usec")
        fix_type = gps["fix_type"].astype(float)
        h_acc = gps["h_acc"].astype(float) / 1000.0
        h_acc[h_acc <= 0] = np.nan
        hdop = gps["eph"].astype(float) / 100.0
        hdop[gps["eph"] == 65535] = np.nan
        sats = gps["satellites_visible"].astype(float)
        sats[sats == 255] = np.nan
        o = np.argsort(t_gnss, kind="stable")
        t_gnss, fix_type, h_acc, hdop, sats = t_gnss[o], fix_type[o], h_acc[o], hdop[o], sats[o]
    else:
        t_gnss = fix_type = h_acc = hdop = sats = np.zeros(0)
        warn.append(f"{src}: no GPS_RAW_INT: GNSS quality unknown")

    t_gim, q_gim, yaw_abs = _gimbal(get, utc_boot_ms, lat_med)
    t_ev, kinds = _camera_events(get, utc_usec, utc_boot_ms)

    counts = {k: len(v) for k, v in scan.tables.items() if len(v)}
    skipped = {
        "bad_crc": scan.bad_crc,
        "skipped_bytes": scan.skipped_bytes,
        "resyncs": scan.resyncs,
        "truncated_tail": int(scan.truncated_tail),
        "bad_timestamps": scan.bad_timestamps,
    }
    if scan.bad_crc or scan.skipped_bytes or scan.bad_timestamps:
        warn.append(
            f"{src}: {scan.bad_crc} corrupt packet(s), {scan.skipped_bytes} byte(s) skipped "
            f"({scan.resyncs} resync(s)), {scan.bad_timestamps} damaged record time(s) repaired"
        )
    clock_warn = tuple(w for w in warn if "receive times" in w)
    for w in clock_warn:
        warnings.warn(w, stacklevel=3)
    method = methods[0] if len(set(methods)) == 1 else "mixed"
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
            float(np.median(lat_med)),
            float(np.max(lat_p99)),
            clock_warn,
        ),
        t_gimbal=t_gim,
        quat_gimbal=q_gim,
        gimbal_yaw_absolute=yaw_abs,
        t_events=t_ev,
        event_kinds=kinds,
        message_counts=counts,
        skipped=skipped,
        warnings=tuple(warn),
        sysid=sid,
    )


_YAW_LOCK = mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK
_YAW_IN_EARTH = getattr(mavlink, "GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME", 64)


def _gimbal(get, utc_boot_ms, lat_med) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gimbal attitude samples: quaternions (scipy x, y, z, w) of the mount frame against NED
    (roll and pitch against the horizon), and whether the yaw is absolute (from north) rather
    than relative to the vehicle's heading (MAVLink gimbal protocol v2)."""
    gd = get("GIMBAL_DEVICE_ATTITUDE_STATUS")
    if len(gd):
        q = gd["q"].astype(float)  # w, x, y, z
        ok = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
        t = utc_boot_ms(gd)[ok]
        flags = gd["flags"][ok].astype(int)
        absolute = ((flags & _YAW_LOCK) != 0) | ((flags & _YAW_IN_EARTH) != 0)
        quat = Rotation.from_quat(q[ok][:, [1, 2, 3, 0]]).as_quat()
        o = np.argsort(t, kind="stable")
        return t[o], quat[o], absolute[o]
    ms = get("MOUNT_STATUS")
    if len(ms):
        # no time field: receive time less the link's median latency; ArduPilot reports roll
        # and pitch against the horizon and yaw relative to the vehicle
        t = ms.t_rx - (float(np.median(lat_med)) if lat_med else 0.0)
        pitch, roll, yaw = (
            ms[k].astype(float) / 100.0 for k in ("pointing_a", "pointing_b", "pointing_c")
        )
        quat = Rotation.from_euler(
            "ZYX", np.column_stack([yaw, pitch, roll]), degrees=True
        ).as_quat()
        o = np.argsort(t, kind="stable")
        return t[o], quat[o], np.zeros(len(t), bool)
    return np.zeros(0), np.zeros((0, 4)), np.zeros(0, bool)


def _camera_events(get, utc_usec, utc_boot_ms) -> tuple[np.ndarray, np.ndarray]:
    times, kinds = [], []
    fb = get("CAMERA_FEEDBACK")
    if len(fb):
        times.append(utc_usec(fb, "time_usec"))
        kinds += ["CAMERA_FEEDBACK"] * len(fb)
    tr = get("CAMERA_TRIGGER")
    if len(tr):
        times.append(utc_usec(tr, "time_usec"))
        kinds += ["CAMERA_TRIGGER"] * len(tr)
    ic = get("CAMERA_IMAGE_CAPTURED")
    if len(ic):
        tu = ic["time_utc"].astype(float) / 1e6
        times.append(np.where(tu > _UNIX_2000, tu, utc_boot_ms(ic)))
        kinds += ["CAMERA_IMAGE_CAPTURED"] * len(ic)
    if not times:
        return np.zeros(0), np.zeros(0, dtype=object)
    t_a = np.concatenate(times)
    o = np.argsort(t_a, kind="stable")
    return t_a[o], np.array(kinds, dtype=object)[o]

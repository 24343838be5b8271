"""ArduPilot DataFlash logs (.bin, and text .log) to a Trajectory, with pymavlink's DFReader.

Times: ``TimeUS`` is microseconds since boot; GPS records carry the GPS week and milliseconds
(GWk, GMS), which give UTC with the leap seconds in force, and so the boot-to-UTC offset.
Position from POS (EKF), else GPS; attitude from ATT (degrees); GNSS quality from GPS and GPA;
camera events from CAM and TRIG; home from ORGN (EKF origin) or the first fix.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputFileError, TelemetryError
from ..geo.frames import LocalFrame
from .clock import gps_to_utc, robust_offset
from .trajectory import ClockReport, Trajectory, quat_enu_from_ned_euler

__all__ = ["read_dataflash"]

_TYPES = ["GPS", "GPA", "POS", "ATT", "CAM", "TRIG", "ORGN", "MNT", "MSG"]


def _open(p: Path):
    from pymavlink import DFReader

    try:
        with open(p, "rb") as fh:
            head = fh.read(2)
    except FileNotFoundError:
        raise InputFileError(f"{p}: no such file") from None
    try:
        if head == b"\xa3\x95":
            return DFReader.DFReader_binary(str(p), zero_time_base=True)
        return DFReader.DFReader_text(str(p), zero_time_base=True)
    except Exception as exc:  # DFReader raises bare exceptions on damaged headers
        raise TelemetryError(
            f"{p}: not a readable DataFlash log ({type(exc).__name__}: {exc})"
        ) from None


def read_dataflash(path: str | Path) -> Trajectory:
    """An ArduPilot DataFlash log (``.bin``) to a ``Trajectory`` (GPS week/ms to UTC)."""
    p = Path(path)
    log = _open(p)
    rows: dict[str, list[dict]] = {t: [] for t in _TYPES}
    bad = 0
    while True:
        try:
            m = log.recv_match(type=_TYPES)
        except Exception:  # a damaged record in the middle: DFReader cannot skip it itself
            bad += 1
            if bad > 1000:
                break
            continue
        if m is None:
            break
        if m.get_type() == "BAD_DATA":
            bad += 1
            continue
        rows[m.get_type()].append(m.to_dict())
    warn: list[str] = []
    if bad:
        warn.append(f"{p}: {bad} damaged record(s) skipped")

    gps = [r for r in rows["GPS"] if r.get("Status", 0) >= 3 and r.get("GWk", 0) > 0]
    if not gps:
        raise TelemetryError(
            f"{p}: no GPS record with a 3D fix (Status >= 3): cannot place or time the flight"
        )
    g_boot = np.array([r["TimeUS"] for r in gps], float) / 1e6
    g_utc = gps_to_utc([r["GWk"] for r in gps], [r["GMS"] for r in gps])
    est = robust_offset(g_boot, g_utc)
    assert est is not None  # GWk > 0 gives real UTC
    offset, spread, _ = est
    # GPS records are stamped when the fix is read, a little after its epoch (GPA.Delta)
    t = lambda rs: np.array([r["TimeUS"] for r in rs], float) / 1e6 + offset  # noqa: E731

    if rows["ORGN"]:
        orgn = rows["ORGN"][0]
        home = (float(orgn["Lat"]), float(orgn["Lng"]), float(orgn["Alt"]))
    else:
        home = (float(gps[0]["Lat"]), float(gps[0]["Lng"]), float(gps[0]["Alt"]))
    frame = LocalFrame(*home)

    pos = [r for r in rows["POS"] if r.get("Lat", 0) != 0 or r.get("Lng", 0) != 0]
    if pos:
        t_pos = t(pos)
        lat = np.array([r["Lat"] for r in pos], float)
        lon = np.array([r["Lng"] for r in pos], float)
        alt = np.array([r["Alt"] for r in pos], float)
        height = np.array([r.get("RelHomeAlt", np.nan) for r in pos], float)
    else:
        t_pos = t(gps)
        lat = np.array([r["Lat"] for r in gps], float)
        lon = np.array([r["Lng"] for r in gps], float)
        alt = np.array([r["Alt"] for r in gps], float)
        height = alt - home[2]
        warn.append(f"{p}: no POS records: positions from raw GPS")
    height = np.where(np.isfinite(height), height, alt - home[2])
    o = np.argsort(t_pos, kind="stable")
    t_pos, lat, lon, alt, height = t_pos[o], lat[o], lon[o], alt[o], height[o]
    pos_enu = frame.to_enu(lat, lon, alt)
    vel = np.full((len(t_pos), 3), np.nan)
    if len(t_pos) > 2:
        vel = np.gradient(pos_enu, t_pos, axis=0) if np.all(np.diff(t_pos) > 0) else vel

    att = rows["ATT"]
    if not att:
        raise TelemetryError(f"{p}: no ATT records: the log has no attitude")
    t_att = t(att)
    quat = quat_enu_from_ned_euler(
        *(np.radians([r[k] for r in att]) for k in ("Roll", "Pitch", "Yaw"))
    )
    o = np.argsort(t_att, kind="stable")
    t_att, quat = t_att[o], quat[o]

    t_gnss = t(rows["GPS"])
    fix = np.array([r.get("Status", 0) for r in rows["GPS"]], float)
    hdop = np.array([r.get("HDop", np.nan) for r in rows["GPS"]], float)
    sats = np.array([r.get("NSats", np.nan) for r in rows["GPS"]], float)
    h_acc = np.full(len(t_gnss), np.nan)
    if rows["GPA"]:
        t_gpa = t(rows["GPA"])
        hacc_gpa = np.array([r.get("HAcc", np.nan) for r in rows["GPA"]], float)
        h_acc = np.interp(t_gnss, t_gpa, hacc_gpa)
    o = np.argsort(t_gnss, kind="stable")

    ev_t, ev_k = [], []
    for kind in ("CAM", "TRIG"):
        for r in rows[kind]:
            if r.get("GPSWeek", 0) > 0:
                ev_t.append(float(gps_to_utc(r["GPSWeek"], r["GPSTime"])))
            else:
                ev_t.append(r["TimeUS"] / 1e6 + offset)
            ev_k.append(kind)
    eo = np.argsort(ev_t, kind="stable")
    counts = {k: len(v) for k, v in rows.items() if v}
    return Trajectory(
        source=str(p),
        kind="dataflash",
        frame=frame,
        t_pos=t_pos,
        lat_deg=lat,
        lon_deg=lon,
        alt_amsl_m=alt,
        height_m=height,
        pos_enu=pos_enu,
        vel_enu=vel,
        t_att=t_att,
        quat_enu_body=quat,
        t_gnss=t_gnss[o],
        fix_type=fix[o],
        h_acc_m=h_acc[o],
        hdop=hdop[o],
        satellites=sats[o],
        clock=ClockReport("gps", 1, spread),
        t_events=np.array(ev_t, float)[eo],
        event_kinds=np.array(ev_k, dtype=object)[eo],
        message_counts=counts,
        skipped={"damaged_records": bad},
        warnings=tuple(warn),
    )

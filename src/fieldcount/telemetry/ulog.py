"""PX4 ULog (.ulg) to a Trajectory, with pyulog (the 'px4' extra).

Times: ``timestamp`` is microseconds since boot; vehicle_gps_position.time_utc_usec pairs it with
UTC. Position from vehicle_global_position (EKF) where logged, else vehicle_gps_position; height
from vehicle_local_position (z, NED, relative to its reference) or altitude above home;
attitude from vehicle_attitude.q (body FRD to NED, Hamilton w, x, y, z); home from
home_position, else the local position reference, else the first fix.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputFileError, TelemetryError
from ..geo.frames import LocalFrame
from .clock import robust_offset
from .trajectory import ClockReport, Trajectory, quat_enu_from_ned_quat

__all__ = ["read_ulog"]

_TOPICS = [
    "vehicle_gps_position", "sensor_gps", "vehicle_global_position", "vehicle_local_position",
    "vehicle_attitude", "home_position", "camera_capture", "camera_trigger",
    "gimbal_device_attitude_status",
]  # fmt: skip


def _parse_child(path: str, conn) -> None:
    try:
        from pyulog import ULog

        ulog = ULog(path, _TOPICS)
        topics: dict[str, dict[str, np.ndarray]] = {}
        for d in ulog.data_list:
            if d.name not in topics or d.multi_id == 0:
                topics[d.name] = d.data
        drop = (len(ulog.dropouts), sum(x.duration for x in ulog.dropouts))
        conn.send(("ok", topics, drop))
    except BaseException as exc:  # reported to the parent as a TelemetryError
        conn.send(("error", f"{type(exc).__name__}: {exc}", None))
    finally:
        conn.close()


def _parse(p: Path) -> tuple[dict[str, dict[str, np.ndarray]], tuple[int, int]]:
    """Parse with pyulog in a forked child under a time limit: on some damaged files pyulog's
    definition parser never returns, and a flight log must never hang processing."""
    import multiprocessing as mp

    limit_s = 20.0 + 2.0 * p.stat().st_size / 1e6
    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_parse_child, args=(str(p), send), daemon=True)
    proc.start()
    send.close()
    try:
        if not recv.poll(limit_s):
            raise TelemetryError(
                f"{p}: ULog parsing did not finish in {limit_s:.0f} s: the file's definitions "
                "section looks damaged"
            )
        try:
            status, payload, drop = recv.recv()
        except EOFError:
            raise TelemetryError(f"{p}: the ULog parser stopped on a damaged file") from None
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(1.0)
    if status != "ok":
        raise TelemetryError(f"{p}: not a readable ULog file ({payload})")
    return payload, drop


def read_ulog(path: str | Path) -> Trajectory:
    """A PX4 ULog (``.ulg``) to a ``Trajectory`` (needs pyulog: ``fieldcount[px4]``)."""
    p = Path(path)
    try:
        from pyulog import ULog
    except ImportError:
        raise TelemetryError(
            f"{p}: reading PX4 .ulg logs needs pyulog: pip install 'fieldcount[px4]'"
        ) from None
    if not p.exists():
        raise InputFileError(f"{p}: no such file")
    del ULog  # imported only to check that the extra is installed; parsed in a child
    topics, dropouts = _parse(p)
    warn: list[str] = []
    if dropouts[0]:
        warn.append(f"{p}: {dropouts[0]} logging dropout(s), {dropouts[1]} ms in all")

    gps = topics.get("vehicle_gps_position") or topics.get("sensor_gps")
    if gps is None:
        raise TelemetryError(f"{p}: no vehicle_gps_position topic: cannot place or time the flight")
    fix = gps["fix_type"].astype(float)
    ok = (fix >= 3) & (gps["time_utc_usec"] > 0)
    if not ok.any():
        raise TelemetryError(f"{p}: no GNSS fix with UTC time (vehicle_gps_position.fix_type >= 3)")
    est = robust_offset(gps["timestamp"][ok] / 1e6, gps["time_utc_usec"][ok] / 1e6)
    assert est is not None
    offset, spread, _ = est

    def gps_latlon(d: dict, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if "latitude_deg" in d:  # newer PX4: degrees and metres as floats
            return d["latitude_deg"][sel], d["longitude_deg"][sel], d["altitude_msl_m"][sel]
        return d["lat"][sel] / 1e7, d["lon"][sel] / 1e7, d["alt"][sel] / 1000.0

    glat, glon, galt = gps_latlon(gps, ok)
    hp = topics.get("home_position")
    lp = topics.get("vehicle_local_position")
    if hp is not None and len(hp["timestamp"]):
        home = (float(hp["lat"][-1]), float(hp["lon"][-1]), float(hp["alt"][-1]))
    elif lp is not None and "ref_lat" in lp and np.any(lp["xy_global"]):
        k = int(np.argmax(lp["xy_global"]))
        home = (float(lp["ref_lat"][k]), float(lp["ref_lon"][k]), float(lp["ref_alt"][k]))
    else:
        home = (float(glat[0]), float(glon[0]), float(galt[0]))
    frame = LocalFrame(*home)

    gp = topics.get("vehicle_global_position")
    if gp is not None and len(gp["timestamp"]):
        t_pos = gp["timestamp"] / 1e6 + offset
        lat, lon, alt = gp["lat"].astype(float), gp["lon"].astype(float), gp["alt"].astype(float)
    else:
        t_pos = gps["timestamp"][ok] / 1e6 + offset
        lat, lon, alt = glat.astype(float), glon.astype(float), galt.astype(float)
        warn.append(f"{p}: no vehicle_global_position: positions from raw GNSS")
    pos_enu = frame.to_enu(lat, lon, alt)
    vel = np.full((len(t_pos), 3), np.nan)
    if "vel_n_m_s" in gps and gp is None:
        vel = np.column_stack([gps["vel_e_m_s"][ok], gps["vel_n_m_s"][ok], -gps["vel_d_m_s"][ok]])

    att = topics.get("vehicle_attitude")
    if att is None or not len(att["timestamp"]):
        raise TelemetryError(f"{p}: no vehicle_attitude topic: the log has no attitude")
    t_att = att["timestamp"] / 1e6 + offset
    quat = quat_enu_from_ned_quat(np.column_stack([att[f"q[{i}]"] for i in range(4)]))

    t_gnss = gps["timestamp"] / 1e6 + offset
    eph = gps["eph"].astype(float) if "eph" in gps else np.full(len(t_gnss), np.nan)
    hdop = gps["hdop"].astype(float) if "hdop" in gps else np.full(len(t_gnss), np.nan)
    sats = gps["satellites_used"].astype(float)

    ev_t, ev_k = [], []
    for topic in ("camera_capture", "camera_trigger"):
        d = topics.get(topic)
        if d is not None:
            for i in range(len(d["timestamp"])):
                tu = d.get("timestamp_utc", np.zeros(len(d["timestamp"])))[i]
                ev_t.append(tu / 1e6 if tu > 0 else d["timestamp"][i] / 1e6 + offset)
                ev_k.append(topic)
    eo = np.argsort(ev_t, kind="stable")
    o_pos, o_att, o_g = (np.argsort(x, kind="stable") for x in (t_pos, t_att, t_gnss))
    return Trajectory(
        source=str(p),
        kind="ulog",
        frame=frame,
        t_pos=t_pos[o_pos],
        lat_deg=lat[o_pos],
        lon_deg=lon[o_pos],
        alt_amsl_m=alt[o_pos],
        height_m=(alt - home[2])[o_pos],
        pos_enu=pos_enu[o_pos],
        vel_enu=vel[o_pos],
        t_att=t_att[o_att],
        quat_enu_body=quat[o_att],
        t_gnss=t_gnss[o_g],
        fix_type=fix[o_g],
        h_acc_m=eph[o_g],
        hdop=hdop[o_g],
        satellites=sats[o_g],
        clock=ClockReport("gps", 1, spread),
        t_events=np.array(ev_t, float)[eo],
        event_kinds=np.array(ev_k, dtype=object)[eo],
        message_counts={k: len(v["timestamp"]) for k, v in topics.items()},
        skipped={"dropouts": dropouts[0]},
        warnings=tuple(warn),
    )

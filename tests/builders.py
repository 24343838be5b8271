"""Builders shared by the tests (importable: pytest puts tests/ on the path)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from fieldcount.sim import Scenario, load_scenario


def read_csv(path: str | Path) -> list[dict[str, str]]:
    """A CSV file as a list of rows (dicts of strings)."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def tiny_scenario(**changes) -> Scenario:
    """The demo scenario cut down to a few seconds of small video: fast, still every stage."""
    sc = load_scenario("demo")
    base = {
        "video": {"width": 480, "height": 270},
        "flight": {"max_video_s": 6.0, "video_lead_s": 0.0},
    }
    for key, value in changes.items():
        if isinstance(value, dict):
            base[key] = {**base.get(key, {}), **value}
        else:
            base[key] = value
    return sc.replace(**base)


def tlog_bytes(records) -> bytes:
    """A .tlog from (t_rx_utc_s, sysid, compid, encode) tuples, where ``encode(mav)`` returns a
    pymavlink message made with that MAVLink object (e.g. ``lambda m: m.attitude_encode(...)``)."""
    import struct

    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    senders: dict[tuple[int, int], mavlink.MAVLink] = {}
    out = bytearray()
    for t_rx, sysid, compid, encode in sorted(records, key=lambda r: r[0]):
        mav = senders.setdefault((sysid, compid), mavlink.MAVLink(None, sysid, compid))
        buf = encode(mav).pack(mav)
        mav.seq = (mav.seq + 1) % 256
        out += struct.pack(">Q", int(round(t_rx * 1e6))) + buf
    return bytes(out)


def vehicle_records(
    boot_utc: float,
    t0_boot_s: float,
    t1_boot_s: float,
    *,
    sysid: int = 1,
    lat0: float = 45.0,
    lon0: float = 7.0,
    latency_s: float = 0.3,
    system_time: bool = True,
    fix: bool = True,
    attitude: bool = True,
    speed_east_mps: float = 4.0,
):
    """Telemetry records of a vehicle flying east at 20 m, boot clock from t0 to t1."""
    import math

    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    recs = []
    m_per_deg_lon = 111320.0 * math.cos(math.radians(lat0))

    def lat_lon(t):
        return lat0, lon0 + speed_east_mps * (t - t0_boot_s) / m_per_deg_lon

    t = t0_boot_s
    k = 0
    while t < t1_boot_s:
        ms = int(round(t * 1000))
        rx = boot_utc + t + latency_s
        if k % 10 == 0:
            recs.append(
                (
                    rx,
                    sysid,
                    1,
                    lambda m: m.heartbeat_encode(
                        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4, 3
                    ),
                )
            )
            if system_time:
                recs.append(
                    (
                        rx,
                        sysid,
                        1,
                        lambda m, ms=ms, t=t: m.system_time_encode(
                            int(round((boot_utc + t) * 1e6)), ms
                        ),
                    )
                )
        la, lo = lat_lon(t)
        lat_e7, lon_e7 = (int(round(la * 1e7)), int(round(lo * 1e7))) if fix else (0, 0)
        recs.append(
            (
                rx,
                sysid,
                1,
                lambda m, ms=ms, a=lat_e7, b=lon_e7: m.global_position_int_encode(
                    ms, a, b, 220000, 20000, 0, int(speed_east_mps * 100), 0, 9000
                ),
            )
        )
        if k % 2 == 0:
            recs.append(
                (
                    rx,
                    sysid,
                    1,
                    lambda m, t=t, a=lat_e7, b=lon_e7: m.gps_raw_int_encode(
                        int(t * 1e6), 3 if fix else 1, a, b, 220000, 80, 120, 400, 9000, 12
                    ),
                )
            )
        if attitude:
            recs.append(
                (
                    rx,
                    sysid,
                    1,
                    lambda m, ms=ms: m.attitude_encode(
                        ms, 0.01, -0.02, math.radians(90.0), 0, 0, 0
                    ),
                )
            )
        t += 0.1
        k += 1
    return recs


def scene(crowns, size=(720, 1280), seed=0, weeds=()):
    """A test image: soil with lit, textured crowns and flat weeds, each (u, v, radius px)."""
    rng = np.random.default_rng(seed)
    img = np.full(size + (3,), (88, 118, 150), np.float32)
    img += rng.normal(0, 6, img.shape)
    yy, xx = np.mgrid[0 : size[0], 0 : size[1]]
    for u, v, r in weeds:
        m = (xx - u) ** 2 + (yy - v) ** 2 <= r * r
        img[m] = (55, 130, 95)
    for u, v, r in crowns:
        d2 = ((xx - u) ** 2 + (yy - v) ** 2) / (r * r)
        m = d2 <= 1.0
        shade = (0.5 + 0.6 * np.clip(1 - d2 - 0.6 * (yy - v) / r, 0, 1.2)) * (
            1 + 0.2 * rng.normal(0, 1, size)
        )
        for c, base in enumerate((52, 112, 60)):
            img[..., c][m] = (base * shade)[m]
    return np.clip(img, 0, 255).astype(np.uint8)


def tlog_records(data: bytes):
    """(receive time UTC s, start, end) of every record of a MAVLink 2 .tlog."""
    import struct

    pos = 0
    while pos < len(data):
        end = pos + 8 + 12 + data[pos + 9]  # record: time, 10-byte header, payload, CRC
        yield struct.unpack_from(">Q", data, pos)[0] / 1e6, pos, end
        pos = end


def tlog_without(data: bytes, t0_utc: float, t1_utc: float) -> bytes:
    """The .tlog with the records received in [t0, t1) removed (a telemetry gap)."""
    return b"".join(data[a:b] for t, a, b in tlog_records(data) if not t0_utc <= t < t1_utc)


def tlog_between(data: bytes, t0_utc: float, t1_utc: float) -> bytes:
    """The records of a .tlog received in [t0, t1)."""
    return b"".join(data[a:b] for t, a, b in tlog_records(data) if t0_utc <= t < t1_utc)


def tlog_until(data: bytes, t_utc: float) -> bytes:
    """The records of a MAVLink 2 .tlog received before ``t_utc`` (a log cut short)."""
    import struct

    pos = 0
    while pos < len(data) and struct.unpack_from(">Q", data, pos)[0] / 1e6 < t_utc:
        pos += 8 + 12 + data[pos + 9]  # record: time, 10-byte header, payload, CRC
    return data[:pos]


def replay_tlog(
    data: bytes,
    port: int,
    *,
    t_from_utc: float | None = None,
    t_to_utc: float | None = None,
    speed: float = 1.0,
    stop=None,
    edit=None,
    host: str = "127.0.0.1",
    sock=None,
) -> int:
    """Send the packets of a .tlog to ``host:port`` over UDP at their recorded pace (a MAVLink
    stream as a radio would deliver it). ``edit(t_rx, packet) -> list of datagrams`` may change,
    drop or add datagrams (fault injection). Returns the number of datagrams sent."""
    import socket
    import time

    own = sock is None
    sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    recs = [
        (t, a, b)
        for t, a, b in tlog_records(data)
        if (t_from_utc is None or t >= t_from_utc) and (t_to_utc is None or t < t_to_utc)
    ]
    if not recs:
        return 0
    t0_log, t0 = recs[0][0], time.time()
    sent = 0
    for t, a, b in recs:
        if stop is not None and stop.is_set():
            break
        delay = t0 + (t - t0_log) / speed - time.time()
        if delay > 0:
            time.sleep(delay)
        pkt = data[a + 8 : b]
        for d in edit(t, pkt) if edit is not None else [pkt]:
            sock.sendto(d, (host, port))
            sent += 1
    if own:
        sock.close()
    return sent


def process_args(flight_dir, meta: dict, out, *extra: str) -> list[str]:
    """`fieldcount process` arguments for a simulated flight with its true video start."""
    return [
        "process",
        "--video", str(flight_dir / "flight.mp4"),
        "--telemetry", str(flight_dir / "flight.tlog"),
        "--camera", str(flight_dir / "camera.toml"),
        "--video-start", meta["video"]["start_utc"],
        "--out", str(out),
        *extra,
    ]  # fmt: skip


def process_sim(flight_dir, meta: dict, out, **kw):
    """``process_flight`` on a simulated flight with its true video start."""
    from fieldcount.pipeline import process_flight

    return process_flight(
        flight_dir / "flight.mp4",
        flight_dir / "flight.tlog",
        flight_dir / "camera.toml",
        out,
        video_start=meta["video"]["start_utc"],
        **kw,
    )


def chromium_flags(tmp_path) -> list[str]:
    """Headless Chromium as root on a closed network, with a fresh profile."""
    return [
        "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}",
    ]  # fmt: skip


def sloped_ground_corners(slope: float, dH: float, seed: int, noise_m: float = 0.05):
    """Ground corners followed by a camera flying north at 30 m over ground rising ``slope``
    to the east, which reports ``dH`` m too little height, with ``noise_m`` of per-frame
    geotag noise: the points (3000, 2) ENU m and their ``GroundReference``."""
    from fieldcount.geo.parallax import GroundParallax

    rng = np.random.default_rng(seed)
    H = 30.0
    pts = np.column_stack([rng.uniform(-20, 20, 3000), rng.uniform(-20, 140, 3000)])
    z = slope * pts[:, 0]
    ground = GroundParallax(fps=25.0)
    for k in range(400):
        C = np.array([0.0, 0.25 * k])
        vis = np.flatnonzero((np.abs(pts[:, 1] - C[1]) < 10) & (np.abs(pts[:, 0]) < 16))
        # where each corner's ray meets the reference plane, with the height error
        q = (pts[vis] - C) / (H - z[vis])[:, None]
        g = pts[vis] + z[vis, None] * q
        g = C + (g - C) * (H + dH) / H + rng.normal(0, noise_m, 2)
        ground.add(k, vis, g, C, H + dH)
    return pts, ground.reference()


def track_trees(n: int, observations: int = 50, **columns):
    """``n`` tracks at the ENU origin (``TrackTrees``), each seen ``observations`` times in
    frames 0-2, with the optional ``columns`` given (``shading_enu``, ``relief_m``, ...)."""
    from fieldcount.survey import TrackTrees

    return TrackTrees(
        np.arange(n),
        np.zeros((n, 2)),
        np.zeros(n),
        np.ones(n),
        np.full(n, observations),
        [np.arange(3)] * n,
        **{k: np.asarray(v, float) for k, v in columns.items()},
    )

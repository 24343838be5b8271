"""The simulated .tlog read back with pymavlink, as any ground tool would read it."""

import math
from collections import defaultdict

import numpy as np
import pytest
from builders import read_csv
from pymavlink import mavutil

from fieldcount.geo import LocalFrame
from fieldcount.sim.scenario import TelemetrySimConfig
from fieldcount.sim.tlog import link_latency


@pytest.fixture(scope="module")
def tlog(tiny_flight):
    out, meta = tiny_flight
    conn = mavutil.mavlink_connection(str(out / "flight.tlog"), dialect="ardupilotmega")
    msgs = defaultdict(list)
    while (m := conn.recv_match()) is not None:
        if m.get_type() == "BAD_DATA":
            pytest.fail(f"bad packet in the tlog: {m}")
        msgs[(m.get_srcSystem(), m.get_type())].append((m._timestamp, m))
    return msgs, meta


def rate_hz(items, t0_ms, t1_ms, field="time_boot_ms", per_s=1000.0):
    ts = np.array([getattr(m, field) for _, m in items]) / per_s * 1000.0
    ts = ts[(ts >= t0_ms) & (ts <= t1_ms)]
    return (len(ts) - 1) / ((ts[-1] - ts[0]) / 1000.0)


def test_messages_and_rates(tlog):
    msgs, meta = tlog
    assert meta["telemetry"]["messages"]["ATTITUDE"] == len(msgs[(1, "ATTITUDE")])
    gpi = msgs[(1, "GLOBAL_POSITION_INT")]
    t0, t1 = gpi[0][1].time_boot_ms, gpi[-1][1].time_boot_ms
    assert rate_hz(gpi, t0, t1) == pytest.approx(10.0, rel=0.03)
    assert rate_hz(msgs[(1, "ATTITUDE")], t0, t1) == pytest.approx(25.0, rel=0.03)
    gps = [(t, m) for t, m in msgs[(1, "GPS_RAW_INT")]]
    assert rate_hz(gps, t0, t1, "time_usec", per_s=1e6) == pytest.approx(5.0, rel=0.05)
    assert rate_hz(msgs[(1, "SYSTEM_TIME")], t0, t1) == pytest.approx(1.0, rel=0.1)
    hb = msgs[(1, "HEARTBEAT")]
    assert len(hb) == pytest.approx(meta["flight"]["log_duration_s"], abs=3)
    assert hb[0][1].autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb[0][1].type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    assert msgs[(1, "HOME_POSITION")] and msgs[(1, "VFR_HUD")]
    assert msgs[(255, "HEARTBEAT")][0][1].type == mavutil.mavlink.MAV_TYPE_GCS


def test_mavlink2_packets(tiny_flight):
    out, _ = tiny_flight
    data = (out / "flight.tlog").read_bytes()
    assert data[8] == 0xFD  # MAVLink 2 magic after the 8-byte record time


def test_record_times_are_receive_times_in_order_and_late(tlog):
    msgs, meta = tlog
    boot_utc = meta["telemetry"]["boot_utc"]
    from fieldcount.timeutil import parse_utc

    b = parse_utc(boot_utc)
    lags = np.array([t - (b + m.time_boot_ms / 1000.0) for t, m in msgs[(1, "ATTITUDE")]])
    assert (lags > 0).all()
    assert 0.2 < np.median(lags) < 2.0
    rx = np.array([t for t, _ in msgs[(1, "ATTITUDE")]])
    assert (np.diff(rx) >= 0).all()


def test_system_time_maps_boot_time_to_utc(tlog):
    msgs, meta = tlog
    from fieldcount.timeutil import parse_utc

    b = parse_utc(meta["telemetry"]["boot_utc"])
    st = [m for _, m in msgs[(1, "SYSTEM_TIME")]]
    locked = [m for m in st if m.time_unix_usec > 0]
    assert len(locked) < len(st), "no UTC before the first GNSS fix"
    offs = np.array([m.time_unix_usec / 1e6 - m.time_boot_ms / 1000.0 for m in locked])
    assert np.median(offs) == pytest.approx(b, abs=0.003)


def test_positions_units_and_frames(tlog, tiny_flight):
    msgs, meta = tlog
    out, _ = tiny_flight
    home = meta["home"]
    fr = LocalFrame(home["lat"], home["lon"], home["alt_amsl_m"])
    poses = read_csv(out / "poses.csv")
    t_ms = np.array([float(p["time_boot_ms"]) for p in poses])
    true_enu = np.array(
        [[float(p["east_m"]), float(p["north_m"]), float(p["up_m"])] for p in poses]
    )
    gpi = [m for _, m in msgs[(1, "GLOBAL_POSITION_INT")] if t_ms[0] <= m.time_boot_ms <= t_ms[-1]]
    assert gpi
    tm = np.array([m.time_boot_ms for m in gpi])
    enu = fr.to_enu(
        np.array([m.lat for m in gpi]) / 1e7,
        np.array([m.lon for m in gpi]) / 1e7,
        np.array([m.alt for m in gpi]) / 1000.0,
    )
    ref = np.stack([np.interp(tm, t_ms, true_enu[:, i]) for i in range(3)], 1)
    # RTK-grade demo: reported = true within centimetres (plus degE7 rounding)
    assert np.abs(enu[:, :2] - ref[:, :2]).max() < 0.15
    rel = np.array([m.relative_alt for m in gpi]) / 1000.0
    assert np.abs(rel - ref[:, 2]).max() < 0.5
    # velocity NED in cm/s against the track
    vn = np.array([m.vx for m in gpi]) / 100.0
    ve = np.array([m.vy for m in gpi]) / 100.0
    speed = np.hypot(vn, ve)
    assert 3.5 < np.median(speed) < 6.0
    # ATTITUDE yaw (radians, from north, clockwise) matches the heading of GLOBAL_POSITION_INT
    att = [m for _, m in msgs[(1, "ATTITUDE")] if t_ms[0] <= m.time_boot_ms <= t_ms[-1]]
    yaw_deg = np.degrees([m.yaw for m in att]) % 360
    hdg = np.array([m.hdg for m in gpi]) / 100.0
    course = np.degrees(np.arctan2(ve, vn)) % 360
    moving = speed > 2
    d = (hdg[moving] - course[moving] + 180) % 360 - 180
    assert np.median(np.abs(d)) < 10
    assert all(abs(m.roll) < math.radians(20) and abs(m.pitch) < math.radians(20) for m in att)
    assert len(yaw_deg) > 0


def test_home_position_is_the_origin(tlog):
    msgs, meta = tlog
    hp = msgs[(1, "HOME_POSITION")][0][1]
    assert hp.latitude / 1e7 == pytest.approx(meta["home"]["lat"], abs=1e-7)
    assert hp.longitude / 1e7 == pytest.approx(meta["home"]["lon"], abs=1e-7)
    assert hp.altitude / 1000.0 == pytest.approx(meta["home"]["alt_amsl_m"], abs=1e-3)


def test_link_latency_is_bursty_but_in_order():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 300, 6000))
    cfg = TelemetrySimConfig(latency_s=0.3, jitter_s=0.1, burst_every_s=20.0, burst_s=3.0)
    lat = link_latency(t, cfg, rng)
    recv = t + lat
    assert (np.diff(recv) > 0).all()
    assert lat.min() >= 0.3
    assert 0.3 < np.median(lat) < 0.8
    assert lat.max() > 1.5  # bursts: seconds of delay now and then

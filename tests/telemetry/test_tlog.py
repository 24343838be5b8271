import math
import warnings

import numpy as np
import pytest
from builders import read_csv, tlog_bytes, vehicle_records
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from fieldcount.errors import FieldcountError, InputFileError, TelemetryError
from fieldcount.geo.rotation import body_to_enu
from fieldcount.telemetry import read_log
from fieldcount.telemetry.tlog import read_tlog, scan_tlog
from fieldcount.timeutil import parse_utc

BOOT = 1.75e9


def test_poses_match_the_true_poses(tiny_flight):
    out, meta = tiny_flight
    tr = read_log(out / "flight.tlog")
    assert tr.kind == "tlog" and tr.clock.method == "system_time" and tr.sysid == 1
    poses = read_csv(out / "poses.csv")
    t = np.array([float(p["time_utc"]) for p in poses])
    ps = tr.poses_at(t)
    assert ps.valid.all()
    true = np.array([[float(p[k]) for k in ("east_m", "north_m", "up_m")] for p in poses])
    err = np.linalg.norm(ps.pos_enu[:, :2] - true[:, :2], axis=1)
    assert err.max() < 0.1  # the demo's RTK-grade GNSS error, plus degE7 rounding
    assert np.abs(ps.height_m - true[:, 2]).max() < 0.3


def test_the_logs_facts_keep_its_ends_and_everything_but_its_samples(tiny_flight):
    out, _ = tiny_flight
    tr = read_log(out / "flight.tlog")
    facts = tr.facts_only()
    assert len(tr.t_pos) > 2 and len(tr.t_att) > 2
    for name in ("t_pos", "lat_deg", "pos_enu", "vel_enu", "t_att", "quat_enu_body"):
        a, b = getattr(tr, name), getattr(facts, name)
        assert len(b) == 2, name
        np.testing.assert_array_equal(b, a[[0, -1]])
    for name in ("t_gnss", "h_acc_m", "hdop", "satellites", "fix_type", "t_events"):
        np.testing.assert_array_equal(getattr(facts, name), getattr(tr, name))
    assert (facts.t_start, facts.t_end, facts.home) == (tr.t_start, tr.t_end, tr.home)
    assert (facts.source, facts.kind, facts.sysid, facts.clock) == (
        tr.source,
        tr.kind,
        tr.sysid,
        tr.clock,
    )
    assert (facts.skipped, facts.warnings, facts.message_counts) == (
        tr.skipped,
        tr.warnings,
        tr.message_counts,
    )
    # and no poses: its two samples lie further apart than the gap limit, so none is guessed
    t = np.linspace(tr.t_start, tr.t_end, 7)
    assert tr.poses_at(t).valid.all() and not facts.poses_at(t).valid.any()


def test_attitude_matches_within_005_deg_of_the_simulated_report(tiny_flight):
    """The reader and slerp reproduce what the simulated autopilot reported (true attitude with
    its bias and noise, without the airframe vibration no log carries) to within 0.05 deg."""
    from builders import tiny_scenario

    from fieldcount.sim import prepare

    out, _ = tiny_flight
    fl = prepare(tiny_scenario())
    tr = read_log(out / "flight.tlog")
    t_boot = fl.frame_t_boot_s
    ps = tr.poses_at(fl.boot_utc + t_boot)
    rep = fl.reported.at(t_boot)
    R_expect = body_to_enu(rep["roll_rad"], rep["pitch_rad"], rep["yaw_rad"])
    ang = (Rotation.from_matrix(R_expect).inv() * Rotation.from_matrix(ps.R_enu_body)).magnitude()
    assert math.degrees(np.sqrt(np.mean(ang**2))) < 0.05
    # and the report differs from the truth by the simulated bias, noise and vibration only
    st_ = fl.truth.at(t_boot)
    R_true = body_to_enu(st_["roll_rad"], st_["pitch_rad"], st_["yaw_rad"])
    err = (Rotation.from_matrix(R_true).inv() * Rotation.from_matrix(ps.R_enu_body)).magnitude()
    budget = np.radians(np.linalg.norm(fl.reported.attitude_bias_rad) * 180 / np.pi + 0.3)
    assert np.percentile(err, 95) < budget


def test_system_time_sync_is_precise_and_receive_time_is_not(tiny_flight, tmp_path):
    out, meta = tiny_flight
    boot_utc = parse_utc(meta["telemetry"]["boot_utc"])
    gpi = scan_tlog(out / "flight.tlog").tables["GLOBAL_POSITION_INT"]
    gpi = gpi.where(gpi["lat"] != 0)
    truth_t = boot_utc + gpi["time_boot_ms"] / 1000.0
    tr = read_tlog(out / "flight.tlog")
    assert np.abs(tr.t_pos - truth_t).max() < 0.005
    # the same log without SYSTEM_TIME: receive times only, with a warning
    data = (out / "flight.tlog").read_bytes()
    stripped = bytearray()
    pos = 0
    while pos < len(data):
        plen = data[pos + 9]
        total = 8 + 12 + plen
        msgid = data[pos + 15] | (data[pos + 16] << 8) | (data[pos + 17] << 16)
        if msgid != 2:  # SYSTEM_TIME
            stripped += data[pos : pos + total]
        pos += total
    p = tmp_path / "no_system_time.tlog"
    p.write_bytes(bytes(stripped))
    with pytest.warns(UserWarning, match="receive times"):
        naive = read_tlog(p)
    assert naive.clock.method == "receive_time"
    err = np.abs(naive.t_pos - truth_t)
    assert err.min() > 0.005 and np.median(err) > 0.1  # the link latency is in it


def write(tmp_path, name, records):
    p = tmp_path / name
    p.write_bytes(tlog_bytes(records))
    return p


def test_autopilot_reboot_starts_a_new_segment(tmp_path):
    recs = vehicle_records(BOOT, 10.0, 40.0) + vehicle_records(BOOT + 45.0, 5.0, 30.0)
    # the second boot's records arrive after the first's
    tr = read_tlog(write(tmp_path, "reboot.tlog", recs))
    assert tr.clock.segments == 2
    assert any("rebooted 1 time" in w for w in tr.warnings)
    # every position time is right on both sides of the reboot
    expect = np.concatenate(
        [BOOT + np.arange(10.0, 40.0, 0.1), BOOT + 45.0 + np.arange(5.0, 30.0, 0.1)]
    )
    assert len(tr.t_pos) == len(expect)
    np.testing.assert_allclose(tr.t_pos, np.sort(expect), atol=0.002)


def test_several_systems_and_sysid(tmp_path):
    recs = vehicle_records(BOOT, 10.0, 40.0, sysid=1) + vehicle_records(
        BOOT, 10.0, 20.0, sysid=7, lat0=-12.0
    )
    p = write(tmp_path, "two.tlog", recs)
    assert read_tlog(p).sysid == 1
    other = read_tlog(p, sysid=7)
    assert other.sysid == 7 and other.home[0] == pytest.approx(-12.0)
    with pytest.raises(TelemetryError, match="system 9"):
        read_tlog(p, sysid=9)


def test_no_fix_and_no_attitude_are_clear_errors(tmp_path):
    with pytest.raises(TelemetryError, match="no position"):
        read_tlog(write(tmp_path, "nofix.tlog", vehicle_records(BOOT, 10.0, 20.0, fix=False)))
    with pytest.raises(TelemetryError, match="no attitude"):
        read_tlog(write(tmp_path, "noatt.tlog", vehicle_records(BOOT, 10.0, 20.0, attitude=False)))


def test_attitude_quaternion_is_used_without_attitude(tmp_path):
    q = Rotation.from_euler("ZYX", [90, 0, 0], degrees=True).as_quat()  # x y z w, NED
    recs = vehicle_records(BOOT, 10.0, 20.0, attitude=False)
    recs += [
        (
            BOOT + t + 0.3,
            1,
            1,
            lambda m, t=t: m.attitude_quaternion_encode(
                int(t * 1000), q[3], q[0], q[1], q[2], 0, 0, 0
            ),
        )
        for t in np.arange(10.0, 20.0, 0.05)
    ]
    tr = read_tlog(write(tmp_path, "quat.tlog", recs))
    roll, pitch, yaw = tr.euler_deg()
    assert np.allclose(yaw, 90.0) and np.allclose(roll, 0.0, atol=1e-9)


def test_corrupt_packets_in_the_middle_are_skipped_and_counted(tiny_flight, tmp_path):
    out, _ = tiny_flight
    data = bytearray((out / "flight.tlog").read_bytes())
    rng = np.random.default_rng(5)
    for pos in rng.integers(len(data) // 4, 3 * len(data) // 4, 40):
        data[pos] ^= 0x5A
    p = tmp_path / "corrupt.tlog"
    p.write_bytes(bytes(data))
    good = read_tlog(out / "flight.tlog")
    tr = read_tlog(p)
    assert tr.skipped["bad_crc"] + tr.skipped["resyncs"] > 0
    assert any("corrupt" in w for w in tr.warnings)
    assert len(tr.t_att) > 0.95 * len(good.t_att)
    t = np.linspace(good.t_start + 1, good.t_end - 1, 200)
    a, b = good.poses_at(t), tr.poses_at(t)
    both = a.valid & b.valid
    assert both.mean() > 0.9
    assert tr.clock.segments == 1  # damaged record times must not look like reboots
    # the same poses, except that lost samples are interpolated over
    assert np.abs(a.pos_enu[both] - b.pos_enu[both]).max() < 0.05


def test_truncated_file_loads_what_is_there(tiny_flight, tmp_path):
    out, _ = tiny_flight
    data = (out / "flight.tlog").read_bytes()
    p = tmp_path / "cut.tlog"
    p.write_bytes(data[: len(data) // 2 + 7])
    tr = read_tlog(p)
    assert tr.skipped["truncated_tail"] == 1
    assert tr.t_end < read_tlog(out / "flight.tlog").t_end


@pytest.mark.parametrize(
    ("content", "exc", "fragment"),
    [
        (b"", TelemetryError, "empty file"),
        (
            bytes(np.random.default_rng(2).integers(0, 256, 5000, dtype=np.uint8)),
            TelemetryError,
            "not a flight log",
        ),
        (b"\xff\xd8\xff\xe0\x00\x10JFIF" + bytes(3000), TelemetryError, "not a flight log"),
    ],
)
def test_bad_files(tmp_path, content, exc, fragment):
    p = tmp_path / "bad.tlog"
    p.write_bytes(content)
    with pytest.raises(exc, match=fragment) as e:
        read_log(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        read_log(tmp_path / "none.tlog")


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    return tlog_bytes(vehicle_records(BOOT, 10.0, 14.0))


@given(st.data())
@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_fuzz_only_telemetry_errors_escape(small_log, tmp_path, data):
    buf = bytearray(small_log)
    for _ in range(data.draw(st.integers(1, 30))):
        i = data.draw(st.integers(0, len(buf) - 1))
        buf[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(len(buf) // 3, len(buf)))
    p = tmp_path / "fuzz.tlog"
    p.write_bytes(bytes(buf[:cut]))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            read_log(p)
    except FieldcountError:
        pass

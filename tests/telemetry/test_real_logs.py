"""The real logs in tests/data (see its README), cross-checked against pyulog and pymavlink."""

from pathlib import Path

import numpy as np
import pytest
from pymavlink import DFReader
from scipy.spatial.transform import Rotation

from fieldcount.geo.rotation import NED_TO_ENU
from fieldcount.telemetry import detect_log_kind, read_log
from fieldcount.telemetry.info import log_info

DATA = Path(__file__).resolve().parents[1] / "data"
ULG = DATA / "sample_log_small.ulg"
BIN = DATA / "test.BIN"


def test_kinds_are_sniffed_from_content(tmp_path):
    assert detect_log_kind(ULG) == "ulog" and detect_log_kind(BIN) == "dataflash"
    renamed = tmp_path / "flight.tlog"
    renamed.write_bytes(BIN.read_bytes())
    assert detect_log_kind(renamed) == "dataflash"


def test_ulog_against_pyulog():
    from pyulog import ULog

    u = ULog(str(ULG), ["vehicle_gps_position", "vehicle_attitude"])
    gps = next(d for d in u.data_list if d.name == "vehicle_gps_position").data
    att = next(d for d in u.data_list if d.name == "vehicle_attitude").data
    tr = read_log(ULG)
    assert tr.kind == "ulog"
    # UTC: the GNSS receiver's own time of each fix
    np.testing.assert_allclose(tr.t_pos, gps["time_utc_usec"] / 1e6, atol=0.01)
    np.testing.assert_allclose(tr.lat_deg, gps["lat"] / 1e7)
    np.testing.assert_allclose(tr.lon_deg, gps["lon"] / 1e7)
    assert tr.home[0] == pytest.approx(63.4170622, abs=1e-6)
    # attitude: the same rotations as PX4's body-to-NED quaternion
    q = np.column_stack([att[f"q[{i}]"] for i in range(4)])
    r_ned = Rotation.from_quat(q[:, [1, 2, 3, 0]])
    r_mine = Rotation.from_matrix(NED_TO_ENU) * Rotation.from_quat(tr.quat_enu_body)
    assert (r_ned.inv() * r_mine).magnitude().max() < 1e-6
    assert len(tr.t_att) == len(att["timestamp"])


def test_dataflash_against_pymavlink():
    log = DFReader.DFReader_binary(str(BIN), zero_time_base=False)
    att, pos, gps = [], [], []
    while (m := log.recv_match(type=["ATT", "POS", "GPS"])) is not None:
        {"ATT": att, "POS": pos, "GPS": gps}[m.get_type()].append(m)
    tr = read_log(BIN)
    assert tr.kind == "dataflash"
    roll, pitch, yaw = tr.euler_deg()
    np.testing.assert_allclose(roll, [m.Roll for m in att], atol=1e-4)
    np.testing.assert_allclose(pitch, [m.Pitch for m in att], atol=1e-4)
    np.testing.assert_allclose(yaw, [m.Yaw % 360 for m in att], atol=1e-4)
    np.testing.assert_allclose(tr.lat_deg, [m.Lat for m in pos])
    # pymavlink's own clock for DataFlash: GPS week/ms with its leap seconds
    np.testing.assert_allclose(tr.t_pos, [m._timestamp for m in pos], atol=0.05)
    assert len(gps) == len(tr.t_gnss)


@pytest.mark.parametrize("path", [ULG, BIN])
def test_info_on_real_logs(path):
    li = log_info(str(path))
    assert li.kind in ("ulog", "dataflash")
    assert li.start_utc.startswith(("2021-04-21", "2017-10-29"))
    assert li.rates_hz["attitude"] > 10 and li.gnss_fix.get("3D", 0) > 0
    assert li.ready_for_geotagging


def test_truncated_real_logs_still_load_or_fail_cleanly(tmp_path):
    from fieldcount.errors import FieldcountError

    for src in (ULG, BIN):
        data = src.read_bytes()
        for frac in (0.3, 0.7):
            p = tmp_path / f"cut_{frac}{src.suffix}"
            p.write_bytes(data[: int(len(data) * frac)])
            try:
                read_log(p)
            except FieldcountError as exc:
                assert str(p) in str(exc)

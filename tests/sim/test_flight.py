import math

import numpy as np
import pytest

from fieldcount.sim import load_scenario, prepare
from fieldcount.sim.render import TreeProjector


@pytest.fixture(scope="module")
def calm():
    return prepare(load_scenario("calm"))


def test_passes_run_along_the_rows(calm):
    st = calm.truth
    survey = (st.t_boot_s > st.survey_start_s + 3) & (st.t_boot_s < st.survey_end_s - 3)
    yaw = np.degrees(st.yaw_rad[survey]) % 360
    az = calm.scenario.orchard.row_azimuth_deg
    off = np.minimum(np.abs((yaw - az + 180) % 360 - 180), np.abs((yaw - az) % 360 - 180))
    straight = off < 10  # on the passes (the rest is the turns)
    assert straight.mean() > 0.6
    assert np.median(off[straight]) < 2.0
    h = st.pos_enu[survey, 2]
    assert np.median(h) == pytest.approx(calm.scenario.flight.altitude_m, abs=0.3)


def test_tilt_follows_acceleration_and_wind(calm):
    st = calm.truth
    g = 9.80665
    t = st.t_boot_s
    acc = np.gradient(st.vel_enu, t, axis=0)
    survey = (t > st.survey_start_s) & (t < st.survey_end_s)
    # in the turns the vehicle banks into the centripetal acceleration: roll ~ atan(a_lat / g)
    fwd = np.stack([np.sin(st.yaw_rad), np.cos(st.yaw_rad)], 1)
    right = np.stack([np.cos(st.yaw_rad), -np.sin(st.yaw_rad)], 1)
    a_lat = (acc[:, :2] * right).sum(1)
    turning = survey & (np.abs(a_lat) > 1.0)
    assert turning.any()
    corr = np.corrcoef(np.arctan(a_lat[turning] / g), st.roll_rad[turning])[0, 1]
    assert corr > 0.8
    assert (np.abs(np.degrees(st.roll_rad[survey])) < 25).all()
    assert fwd.shape == right.shape


def visits(frames: np.ndarray, fps: float) -> int:
    if len(frames) == 0:
        return 0
    return 1 + int((np.diff(np.sort(frames)) > 2.0 * fps).sum())


def test_most_trees_are_fully_seen_on_two_passes(calm):
    n = len(calm.frame_t_boot_s)
    C, R = calm.frame_pose(np.arange(n))
    project = TreeProjector(calm.orchard, calm.camera)
    full_frames = [[] for _ in range(calm.orchard.n_trees)]
    for k in range(n):
        ft = project(C[k], R[k])
        for i in ft.tree[ft.full]:
            full_frames[i].append(k)
    fps = calm.scenario.video.fps
    passes = np.array([visits(np.array(f), fps) for f in full_frames])
    assert (passes >= 1).all()
    assert (passes >= 2).mean() > 0.6


def test_gnss_error_grows_as_a_random_walk():
    calm = prepare(load_scenario("calm"))
    windy = prepare(load_scenario("windy"))

    def drift(fl):
        e = fl.reported.gnss_error_enu
        k = (fl.truth.t_boot_s >= fl.frame_t_boot_s[0]) & (
            fl.truth.t_boot_s <= fl.frame_t_boot_s[-1]
        )
        d = e[k, :2] - e[k][0, :2]
        return float(np.max(np.hypot(d[:, 0], d[:, 1])))

    assert drift(calm) < 0.1  # RTK: centimetres
    assert 0.4 < drift(windy) < 3.0  # consumer GNSS: about a metre over the flight
    bias = np.degrees(windy.reported.attitude_bias_rad)
    assert 0 < np.abs(bias).max() < 2.0
    assert math.isfinite(bias.sum())

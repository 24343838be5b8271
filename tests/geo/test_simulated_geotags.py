"""Geotags from the simulated .tlog against the simulator's truth."""

import numpy as np
import pytest
from builders import read_csv, tiny_scenario

from fieldcount.config import load_camera
from fieldcount.geo import Camera, camera_poses, pixel_to_ground
from fieldcount.sim import simulate
from fieldcount.telemetry import read_log


def geotag_errors(folder):
    """Each truth tree's per-frame pixel centroid, geotagged with the reported telemetry on the
    crown's own plane (its true crown height above the ground), minus the tree's true position
    (ENU metres, (N, 2))."""
    tr = read_log(folder / "flight.tlog")
    cam = Camera.from_config(load_camera(folder / "camera.toml"))
    rows_t = read_csv(folder / "truth.csv")
    truth = {r["id"]: np.array([float(r["east_m"]), float(r["north_m"])]) for r in rows_t}
    crown_h = {r["id"]: float(r["crown_height_m"]) for r in rows_t}
    rows = [r for r in read_csv(folder / "frames_truth.csv") if r["full"] == "1"]
    frames = sorted({int(r["frame"]) for r in rows})
    t = {int(p["frame"]): float(p["time_utc"]) for p in read_csv(folder / "poses.csv")}
    ps = tr.poses_at(np.array([t[k] for k in frames]))
    C, R = camera_poses(cam, ps.pos_enu, ps.R_enu_body)
    # the flight's ENU origin is the log's home; the truth is in the same frame (same home)
    by_frame = {}
    for r in rows:
        by_frame.setdefault(int(r["frame"]), []).append(r)
    errs = []
    for i, k in enumerate(frames):
        if not ps.valid[i]:
            continue
        ground_z = C[i][2] - ps.height_m[i]
        for r in by_frame[k]:
            uv = np.array([[float(r["u"]), float(r["v"])]])
            g, ok = pixel_to_ground(uv, C[i], R[i], cam, ground_z + crown_h[r["tree_id"]])
            if ok[0]:
                errs.append(g[0, :2] - truth[r["tree_id"]])
    return np.array(errs), tr


def test_tiny_flight_geotags_within_the_simulated_error(tiny_flight):
    out, meta = tiny_flight
    err, tr = geotag_errors(out)
    rmse = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    assert len(err) > 100
    assert rmse < 0.1  # RTK-grade demo telemetry (the calm budget)


@pytest.mark.slow
def test_calm_geotags_rmse_under_10_cm(scenario_flight):
    out, _ = scenario_flight("calm")
    err, _ = geotag_errors(out)
    assert float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) < 0.1


PLACES = [
    (-34.45, 150.88),
    (48.85, 2.35),
    (-22.9, -43.2),
    (40.7, -74.0),
    (-16.5, 179.99985),
    (65.0, -179.9999),
]


def test_same_flight_anywhere_on_earth_gives_the_same_local_result(tmp_path):
    results = []
    for lat, lon in PLACES:
        sc = tiny_scenario(home_lat_deg=lat, home_lon_deg=lon, flight={"max_video_s": 2.0})
        out = tmp_path / f"{lat}_{lon}"
        simulate(sc, out, render_video=False)
        err, tr = geotag_errors(out)
        assert tr.home[0] == pytest.approx(lat) and tr.home[1] == pytest.approx(lon)
        results.append(err)
    base = results[0]
    for lat_lon, err in zip(PLACES[1:], results[1:], strict=True):
        assert err.shape == base.shape, lat_lon
        # the only difference is the 1e-7 deg (~1 cm) rounding of MAVLink lat/lon
        assert np.abs(err - base).max() < 0.02, lat_lon

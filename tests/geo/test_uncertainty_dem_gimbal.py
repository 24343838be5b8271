import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.config import CameraConfig, MountConfig
from fieldcount.errors import GeometryError
from fieldcount.geo import (
    Camera,
    DemGround,
    ErrorBudget,
    LocalFrame,
    body_to_enu,
    camera_poses,
    ground_sigma_m,
    pixel_to_ground,
    pixel_to_terrain,
    world_to_pixel,
)
from fieldcount.geo.rotation import NED_TO_ENU, euler_zyx_to_matrix


def cam(mount="nadir"):
    m = MountConfig(kind=mount) if isinstance(mount, str) else mount
    return Camera.from_config(CameraConfig(width=1280, height=720, hfov_deg=70.0, mount=m))


def test_error_budget_figures():
    c = cam()
    C = np.array([0.0, 0.0, 50.0])
    nadir = np.array([[0.0, 0.0, 0.0]])
    only_att = ErrorBudget(math.radians(1.0), 0.0, 0.0, 0.0)
    s = ground_sigma_m(nadir, C, c, only_att, h_acc_m=0.0)
    assert s[0] == pytest.approx(0.873, abs=0.001)  # 1 deg at 50 m
    only_sync = ErrorBudget(0.0, 0.1, 0.0, 0.0)
    assert ground_sigma_m(nadir, C, c, only_sync, h_acc_m=0.0, speed_mps=8.0)[0] == pytest.approx(
        0.8
    )
    only_h = ErrorBudget(0.0, 0.0, 1.0, 0.0)
    assert ground_sigma_m(nadir, C, c, only_h, h_acc_m=0.0)[0] == pytest.approx(0.0, abs=1e-9)
    oblique = np.array([[50.0, 0.0, 0.0]])  # 45 deg off nadir
    assert ground_sigma_m(oblique, C, c, only_h, h_acc_m=0.0)[0] == pytest.approx(1.0)
    assert ground_sigma_m(oblique, C, c, only_att, h_acc_m=0.0)[0] == pytest.approx(
        2 * 0.873, abs=0.002
    )
    full = ErrorBudget(math.radians(1.0), 0.1, 1.0, 0.0)
    assert ground_sigma_m(nadir, C, c, full, h_acc_m=0.5, speed_mps=8.0)[0] == pytest.approx(
        math.sqrt(0.5**2 + 0.873**2 + 0.8**2), abs=0.002
    )


def write_dem(path, frame, fn, size_m=400.0, res=2.0):
    import rasterio
    from rasterio.transform import from_origin

    from fieldcount.geo import utm_crs_for

    crs = utm_crs_for(frame.lat0_deg, frame.lon0_deg)
    from pyproj import Transformer

    E0, N0 = Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(
        frame.lon0_deg, frame.lat0_deg
    )
    n = int(size_m / res)
    xs = E0 - size_m / 2 + (np.arange(n) + 0.5) * res
    ys = N0 + size_m / 2 - (np.arange(n) + 0.5) * res
    X, Y = np.meshgrid(xs - E0, ys - N0)
    z = fn(X, Y).astype("float32")
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=n,
        height=n,
        count=1,
        dtype="float32",
        crs=crs,
        transform=from_origin(E0 - size_m / 2, N0 + size_m / 2, res, res),
        nodata=-9999.0,
    ) as ds:
        ds.write(z, 1)


def test_dem_flat_equals_the_plane(tmp_path):
    fr = LocalFrame(45.0, 7.0, 300.0)
    p = tmp_path / "flat.tif"
    write_dem(p, fr, lambda x, y: np.full_like(x, 300.0))
    dem = DemGround.open(p, fr)
    c = cam()
    C, R = np.array([3.0, -4.0, 40.0]), body_to_enu(0.05, -0.08, 0.7) @ c.R_body_cam
    uv = np.array([[10.0, 10.0], [640.0, 360.0], [1200.0, 700.0]])
    a, ok = pixel_to_terrain(uv, C, R, c, dem)
    b, _ = pixel_to_ground(uv, C, R, c, 0.0)
    assert ok.all()
    np.testing.assert_allclose(a, b, atol=0.01)


def test_dem_slope_round_trip(tmp_path):
    fr = LocalFrame(-33.0, 151.0, 50.0)
    p = tmp_path / "slope.tif"
    write_dem(p, fr, lambda x, y: 50.0 + 0.15 * x + 0.05 * y)  # 15 % slope to the east
    dem = DemGround.open(p, fr)
    c = cam()
    C, R = np.array([0.0, 0.0, 60.0]), body_to_enu(0.03, 0.02, 1.1) @ c.R_body_cam
    uv = np.random.default_rng(0).uniform([0, 0], [1279, 719], (200, 2))
    g, ok = pixel_to_terrain(uv, C, R, c, dem)
    assert ok.all()
    # the points lie on the terrain and project back to their pixels
    np.testing.assert_allclose(g[:, 2], dem.height_enu(g[:, :2]), atol=0.01)
    back, _ = world_to_pixel(g, C, R, c)
    np.testing.assert_allclose(back, uv, atol=0.05)
    flat, _ = pixel_to_ground(uv, C, R, c, 0.0)
    assert np.abs(flat - g)[:, :2].max() > 1.0  # the slope matters


def test_missing_dem(tmp_path):
    with pytest.raises(Exception, match="no such file"):
        DemGround.open(tmp_path / "none.tif", LocalFrame(0.0, 0.0))


def test_gimbal_keeps_the_camera_level():
    c = cam("gimbal")
    assert c.gimbal
    R_body = body_to_enu(math.radians(10), math.radians(-5), math.radians(30))
    # gimbal pitch -90 against the horizon, yaw with the vehicle (30 deg)
    R_enu_mount = NED_TO_ENU @ euler_zyx_to_matrix(0.0, -math.pi / 2, math.radians(30))
    Cs, Rs = camera_poses(c, np.array([0.0, 0.0, 40.0]), R_body[None], R_enu_mount[None])
    g, ok = pixel_to_ground(np.array([[c.cx, c.cy]]), Cs[0], Rs[0], c)
    np.testing.assert_allclose(g[0, :2], [0.0, 0.0], atol=1e-9)  # straight down despite the roll
    fixed = cam()
    Cf, Rf = camera_poses(fixed, np.array([0.0, 0.0, 40.0]), R_body[None])
    gf, _ = pixel_to_ground(np.array([[fixed.cx, fixed.cy]]), Cf[0], Rf[0], fixed)
    assert np.linalg.norm(gf[0, :2]) > 5.0  # a body-fixed camera follows the roll
    with pytest.raises(GeometryError, match="no gimbal attitude"):
        camera_poses(c, np.zeros(3), R_body[None])


@given(st.floats(-20, 20), st.floats(-20, 20), st.floats(-180, 180), st.floats(-70, -30))
@settings(max_examples=50, deadline=None)
def test_fixed_mount_angles_round_trip(roll, pitch, yaw, mount_pitch):
    c = cam(MountConfig(kind="fixed", pitch_deg=mount_pitch, yaw_deg=10.0))
    R = body_to_enu(*np.radians([roll, pitch, yaw])) @ c.R_body_cam
    C = np.array([0.0, 0.0, 30.0])
    uv = np.array([[c.cx, c.cy + 200.0]])
    g, ok = pixel_to_ground(uv, C, R, c)
    if ok.all():
        np.testing.assert_allclose(world_to_pixel(g, C, R, c)[0], uv, atol=1e-6)


def test_the_ground_model_of_the_settings(tmp_path):
    """geolocation.ground: flat gives no model (the home altitude's plane, from each pose),
    constant a plane at that altitude in the local frame, dem the GeoTIFF (one-line error
    naming a missing one)."""
    from fieldcount.config import GeolocationConfig
    from fieldcount.errors import InputFileError
    from fieldcount.geo import FlatGround, LocalFrame, ground_model

    fr = LocalFrame(45.0, 7.0, 300.0)
    assert ground_model(GeolocationConfig(), fr) is None
    const = ground_model(GeolocationConfig(ground="constant", ground_alt_amsl_m=288.5), fr)
    assert isinstance(const, FlatGround) and const.z_m == pytest.approx(-11.5)
    p = tmp_path / "dem.tif"
    write_dem(p, fr, lambda x, y: 300.0 + 0.1 * x)
    dem = ground_model(GeolocationConfig(ground="dem", dem_path=str(p)), fr)
    assert dem is not None
    np.testing.assert_allclose(dem.height_enu(np.array([[20.0, 0.0]])), 2.0, atol=0.05)
    with pytest.raises(InputFileError, match="nowhere.tif"):
        ground_model(GeolocationConfig(ground="dem", dem_path=str(tmp_path / "nowhere.tif")), fr)

import math

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fieldcount.config import CameraConfig
from fieldcount.errors import GeometryError
from fieldcount.geo import (
    Camera,
    body_to_enu,
    euler_zyx_to_matrix,
    footprint_polygon,
    gsd_at_centre,
    matrix_to_euler_zyx,
    pixel_to_ground,
    world_to_pixel,
)
from fieldcount.geo.camera import ground_to_pixel_homography
from fieldcount.geo.rotation import mount_to_body

deg = math.radians


def nadir_camera(w=1280, h=720, hfov=70.0, dist=()):
    return Camera.from_config(CameraConfig(width=w, height=h, hfov_deg=hfov, distortion=dist))


def pose(roll=0.0, pitch=0.0, yaw=0.0, h=50.0, cam=None):
    cam = cam or nadir_camera()
    return np.array([0.0, 0.0, h]), body_to_enu(deg(roll), deg(pitch), deg(yaw)) @ cam.R_body_cam


def test_nadir_mount_axes():
    R = mount_to_body(0.0, -90.0, 0.0)
    # camera x = body right, camera y = body backward, camera z = body down
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    assert np.allclose(nadir_camera().R_body_cam, R)


@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_round_trip(r, p, y):
    back = matrix_to_euler_zyx(euler_zyx_to_matrix(r, p, y))
    np.testing.assert_allclose(euler_zyx_to_matrix(*back), euler_zyx_to_matrix(r, p, y), atol=1e-9)


def test_nadir_footprint_is_fov_times_height():
    cam = nadir_camera()
    C, R = pose(h=50.0, cam=cam)
    fp = footprint_polygon(C, R, cam)
    minx, miny, maxx, maxy = fp.bounds
    # pixel centres at the border span (W-1)/W of the full field of view
    w_exp = 2 * 50 * math.tan(cam.hfov_rad / 2) * (cam.width - 1) / cam.width
    h_exp = 2 * 50 * math.tan(cam.vfov_rad / 2) * (cam.height - 1) / cam.height
    assert maxx - minx == pytest.approx(w_exp, rel=1e-9)  # yaw 0: image x is east
    assert maxy - miny == pytest.approx(h_exp, rel=1e-9)
    assert gsd_at_centre(C, R, cam) == pytest.approx(50.0 / cam.fx, rel=1e-9)


def test_pitch_moves_centre_forward_by_h_tan_pitch():
    cam = nadir_camera()
    # nose up by 10 deg (pitch > 0) tilts the nadir camera's axis forward (north, yaw 0)
    C, R = pose(pitch=10.0, h=50.0, cam=cam)
    centre, ok = pixel_to_ground(np.array([[cam.cx, cam.cy]]), C, R, cam)
    assert ok.all()
    assert centre[0, 1] == pytest.approx(50 * math.tan(deg(10)), rel=1e-9)
    assert centre[0, 0] == pytest.approx(0.0, abs=1e-9)
    # right wing down (roll > 0) looks left (west)
    C, R = pose(roll=10.0, h=50.0, cam=cam)
    centre, _ = pixel_to_ground(np.array([[cam.cx, cam.cy]]), C, R, cam)
    assert centre[0, 0] == pytest.approx(-50 * math.tan(deg(10)), rel=1e-9)


def test_yaw_90_turns_the_footprint():
    cam = nadir_camera()
    C, R = pose(yaw=90.0, h=50.0, cam=cam)  # nose east: image top is east, image x is south
    top, _ = pixel_to_ground(np.array([[cam.cx, 0.0]]), C, R, cam)
    right, _ = pixel_to_ground(np.array([[cam.width - 1.0, cam.cy]]), C, R, cam)
    assert top[0, 0] > 15 and abs(top[0, 1]) < 1e-6
    assert right[0, 1] < -30 and abs(right[0, 0]) < 1e-6
    minx, miny, maxx, maxy = footprint_polygon(C, R, cam).bounds
    assert maxy - miny > maxx - minx  # the long image side now runs north-south


def valid_camera(w, h, hfov, k1, k2, p1, p2):
    try:
        return nadir_camera(w, h, hfov, (k1, k2, p1, p2, 0.0))
    except GeometryError:
        return None  # a lens model that folds back inside the image: no real camera


cams = st.builds(
    valid_camera,
    st.integers(320, 2000),
    st.integers(240, 1500),
    st.floats(40, 95),
    st.floats(-0.25, 0.1),
    st.floats(-0.05, 0.05),
    st.floats(-0.002, 0.002),
    st.floats(-0.002, 0.002),
).filter(lambda c: c is not None)


@given(
    cam=cams,
    roll=st.floats(-30, 30),
    pitch=st.floats(-30, 30),
    yaw=st.floats(-180, 180),
    h=st.floats(5, 200),
    fu=st.floats(0.05, 0.95),
    fv=st.floats(0.05, 0.95),
)
@settings(max_examples=150, deadline=None)
def test_pixel_ground_pixel_identity(cam, roll, pitch, yaw, h, fu, fv):
    C, R = pose(roll, pitch, yaw, h, cam)
    uv = np.array([[fu * (cam.width - 1), fv * (cam.height - 1)]])
    g, ok = pixel_to_ground(uv, C, R, cam)
    assume(ok.all())
    back, front = world_to_pixel(g, C, R, cam)
    assert front.all()
    np.testing.assert_allclose(back, uv, rtol=1e-6, atol=1e-6 * cam.width)
    # and ground -> pixel -> ground
    g2, ok2 = pixel_to_ground(back, C, R, cam)
    np.testing.assert_allclose(g2, g, rtol=1e-6, atol=1e-6 * h)


@given(
    cam=cams,
    roll=st.floats(-30, 30),
    pitch=st.floats(-30, 30),
    yaw=st.floats(-180, 180),
    pts=st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=1, max_size=20),
)
@settings(max_examples=60, deadline=None)
def test_projection_agrees_with_opencv(cam, roll, pitch, yaw, pts):
    C, R = pose(roll, pitch, yaw, 60.0, cam)
    P = np.array([[x, y, 0.0] for x, y in pts])
    uv, front = world_to_pixel(P, C, R, cam)
    assume(front.all())
    xy = (P - C) @ R
    assume((np.abs(xy[:, :2] / xy[:, 2:]) < 0.9).all())  # inside the distortion model's range
    # camera-frame points with zero rvec/tvec: a nadir camera is a ~180 deg rotation, where
    # OpenCV's Rodrigues round trip itself loses 1e-5 px; extrinsics are tested above
    ref, _ = cv2.projectPoints(xy, np.zeros(3), np.zeros(3), cam.K, np.asarray(cam.dist))
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), rtol=1e-7, atol=1e-6)


def test_homography_matches_projection_without_distortion():
    cam = nadir_camera()
    C, R = pose(5, -7, 33, 40.0, cam)
    H = ground_to_pixel_homography(C, R, cam)
    P = np.array([[1.0, 2.0, 0.0], [-10.0, 4.0, 0.0], [7.0, -9.0, 0.0]])
    q = (H @ np.column_stack([P[:, :2], np.ones(3)]).T).T
    np.testing.assert_allclose(q[:, :2] / q[:, 2:], world_to_pixel(P, C, R, cam)[0], atol=1e-9)


def test_scaled_camera_keeps_the_field_of_view():
    cam = nadir_camera(1280, 720, 68.9)
    small = cam.scaled(640, 360)
    assert small.hfov_rad == pytest.approx(cam.hfov_rad)
    assert small.cx == pytest.approx(319.5) and small.cy == pytest.approx(179.5)


def test_a_lens_model_that_folds_back_is_refused():
    with pytest.raises(GeometryError, match="folds back"):
        nadir_camera(320, 240, 86.0, (-0.25, 0.0, 0.0, 0.0, 0.0))


def test_undistortion_inverts_distortion():
    cam = nadir_camera(1280, 720, 70.0, (-0.12, 0.03, 0.001, -0.0005, 0.0))
    xy = np.random.default_rng(1).uniform(-0.6, 0.6, (500, 2)) * [1, 0.56]
    np.testing.assert_allclose(
        cam.normalise(cam.project(np.column_stack([xy, np.ones(500)]))), xy, atol=1e-11
    )

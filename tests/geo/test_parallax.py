"""The parallax fit: exact on noiseless rays, honest about its uncertainty, robust to outliers."""

import numpy as np
from builders import sloped_ground_corners
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from fieldcount.geo.parallax import GroundReference, fit_crown_heights, group_median


def _pass(X, h, H, cam_y, cam_x=0.0):
    """Flat geotags (on the plane 0) of a crown at X, h seen from cameras at (cam_x, y, H)."""
    cam = np.column_stack([np.full(len(cam_y), cam_x), cam_y])
    g = X + h * (X - cam) / (H - h)
    return g, cam


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-15, 15),
    y=st.floats(-15, 15),
    h=st.floats(0.0, 12.0),
    H=st.floats(20.0, 120.0),
    n=st.integers(5, 40),
)
def test_noiseless_rays_give_the_crown_exactly(x, y, h, H, n):
    X = np.array([x, y])
    g, cam = _pass(X, h, H, np.linspace(y - 0.4 * H, y + 0.4 * H, n))
    fit = fit_crown_heights(np.zeros(n, int), g, cam, np.full(n, H))
    assert abs(fit.height_m[0] - h) < 1e-6 * H
    np.testing.assert_allclose(fit.xy_enu[0], X, atol=1e-6 * H)
    assert fit.height_sd_m[0] < 1e-6


def test_many_tracks_at_once_and_the_sd_follows_the_noise():
    rng = np.random.default_rng(3)
    k, n, H = 200, 30, 35.0
    truth_h = rng.uniform(0, 5, k)
    group, gs, cams = [], [], []
    for i in range(k):
        X = rng.uniform(-20, 20, 2)
        g, cam = _pass(X, truth_h[i], H, np.linspace(X[1] - 12, X[1] + 12, n), cam_x=X[0] - 5)
        gs.append(g + rng.normal(0, 0.03, g.shape))
        cams.append(cam)
        group.append(np.full(n, i))
    fit = fit_crown_heights(
        np.concatenate(group), np.concatenate(gs), np.concatenate(cams), np.full(k * n, H), k
    )
    z = (fit.height_m - truth_h) / fit.height_sd_m
    # independent noise: the stated sd is the actual one (within sampling)
    assert 0.75 < np.std(z) < 1.3
    assert np.sqrt(np.mean((fit.height_m - truth_h) ** 2)) < 0.25


def test_the_residual_is_the_geotags_wander_about_one_rigid_point():
    rng = np.random.default_rng(5)
    X, h, H, n = np.array([1.0, 2.0]), 2.5, 30.0, 40
    g, cam = _pass(X, h, H, np.linspace(-10, 12, n))
    rigid = g + rng.normal(0, 0.03, g.shape)
    # a blob whose centre drifts about (a grass patch joined and cut differently each frame)
    wander = g + np.cumsum(rng.normal(0, 0.15, g.shape), axis=0)
    fit = fit_crown_heights(np.repeat([0, 1], n), np.concatenate([rigid, wander]),
                            np.concatenate([cam, cam]), np.full(2 * n, H))  # fmt: skip
    assert 0.02 < fit.residual_m[0] < 0.045  # the 3 cm noise, per axis
    assert fit.residual_m[1] > 4 * fit.residual_m[0]
    one = fit_crown_heights(np.zeros(n, int), *_pass(X, h, H, np.full(n, -1.0)), np.full(n, H))
    assert np.isnan(one.residual_m[0])  # no fit, no residual


def test_an_outlier_frame_does_not_move_the_height():
    X, h, H, n = np.array([2.0, 3.0]), 3.0, 30.0, 25
    g, cam = _pass(X, h, H, np.linspace(-10, 14, n))
    g = g + np.random.default_rng(0).normal(0, 0.01, g.shape)
    g[7] += [1.5, -2.0]  # a badly split crown in one frame
    fit = fit_crown_heights(np.zeros(n, int), g, cam, np.full(n, H))
    assert abs(fit.height_m[0] - h) < 0.1
    assert fit.used[0] == n - 1


def test_a_crown_seen_from_one_angle_has_no_height():
    X, H, n = np.array([0.0, 0.0]), 30.0, 10
    g, cam = _pass(X, 2.0, H, np.full(n, -1.0))  # hovering: every ray the same
    fit = fit_crown_heights(np.zeros(n, int), g, cam, np.full(n, H))
    assert np.isnan(fit.height_m[0]) and np.isnan(fit.height_sd_m[0])
    two = fit_crown_heights(np.zeros(2, int), g[:2], cam[:2], np.full(2, H))
    assert np.isnan(two.height_m[0])


def test_group_median():
    g = np.array([0, 0, 0, 1, 1, 2])
    x = np.array([3.0, 1.0, 2.0, 5.0, np.nan, 4.0])
    np.testing.assert_array_equal(group_median(g, x, 4)[:3], [2.0, 5.0, 4.0])
    assert np.isnan(group_median(g, x, 4)[3])


def test_ground_corner_fits_joined_in_blocks_are_the_same(monkeypatch):
    import fieldcount.geo.parallax as par

    def run() -> par.GroundReference:
        rng = np.random.default_rng(8)
        pts = np.column_stack([rng.uniform(-15, 15, 300), rng.uniform(-10, 60, 300)])
        ground = par.GroundParallax()
        for k in range(200):
            C = np.array([0.0, 0.25 * k])
            vis = np.flatnonzero(np.abs(pts[:, 1] - C[1]) < 8)
            ground.add(k, vis, C + (pts[vis] - C) * 1.05 + rng.normal(0, 0.02, 2), C, 30.0)
        return ground.reference()

    whole = run()
    monkeypatch.setattr(par, "JOIN_DONE", 3)
    joined = run()
    assert len(whole) > 50
    for a, b in zip(
        (whole.first_frame, whole.last_frame, whole.height_m),
        (joined.first_frame, joined.last_frame, joined.height_m),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)


def test_ground_corners_read_the_camera_height_error():
    """Corners on the ground, geotagged with a camera that reports 2 m less height than it has:
    each corner's fit reads -2 m, and the reference over a crown's frames says so, with a small
    deviation; noise in the frames' poses does not bias it (errors in variables)."""
    from fieldcount.geo.parallax import GroundParallax

    rng = np.random.default_rng(4)
    H, dH = 30.0, -2.0
    pts = np.column_stack([rng.uniform(-15, 15, 800), rng.uniform(-20, 120, 800)])
    ground = GroundParallax(fps=25.0)
    for k in range(400):
        C = np.array([0.0, 0.25 * k])
        vis = np.flatnonzero(np.abs(pts[:, 1] - C[1]) < 8)
        shift = rng.normal(0, 0.05, 2)  # this frame's attitude noise, common to its corners
        g = C + (pts[vis] - C) * (H + dH) / H + shift
        ground.add(k, vis, g, C, H + dH)
    ref = ground.reference()
    assert len(ref) > 200
    assert abs(np.median(ref.height_m) - dH) < 0.1
    h, sd = ref.at(np.array([100, 300]), np.array([160, 360]))
    np.testing.assert_allclose(h, dH, atol=0.15)
    assert (sd > 0).all() and (sd < 0.2).all()
    empty = GroundParallax().reference()
    assert len(empty) == 0 and np.isnan(empty.at(np.array([0]), np.array([5]))[0]).all()


def test_the_ground_beside_a_crown_on_a_slope():
    """Corners on ground rising 8 % to the east, a camera reporting 1 m too little height: each
    corner's fit reads its own ground (its height above the reference plane, less 1 m), and
    the reference beside a crown is that crown's ground within a few centimetres, where the
    whole view's median would be a metre off at the swath's edge."""
    slope, dH = 0.08, -1.0
    pts, ref = sloped_ground_corners(slope, dH, seed=11, noise_m=0.03)
    assert ref.xy_enu is not None and len(ref) > 500
    # each corner's position and height are its own point's (less the height error)
    near = cKDTree(pts).query(ref.xy_enu)[0]
    assert np.median(near) < 0.1
    crowns = np.array([[-12.0, 40.0], [0.0, 60.0], [12.0, 80.0]])
    first, last = np.array([140, 220, 300]), np.array([180, 260, 340])
    local, sd = ref.at(first, last, crowns)
    np.testing.assert_allclose(local, slope * crowns[:, 0] + dH, atol=0.08)
    assert (sd > 0).all() and (sd < 0.1).all()
    whole, _ = ref.at(first, last)
    assert abs(whole[0] - (slope * crowns[0, 0] + dH)) > 0.6
    # without positions (a reference of an earlier version) the whole view's median
    bare = GroundReference(ref.first_frame, ref.last_frame, ref.height_m, ref.fps)
    np.testing.assert_array_equal(bare.at(first, last, crowns)[0], whole)


def test_the_ground_in_each_frames_view_follows_a_slope_along_the_track():
    """Ground rising 6 % to the north under a flight north: the corners in each frame's view
    read the ground there (less the camera's height error), and frames with no corners in
    view read nothing."""
    from fieldcount.geo.parallax import GroundParallax

    rng = np.random.default_rng(5)
    H, dH, slope = 30.0, 0.5, 0.06
    pts = np.column_stack([rng.uniform(-15, 15, 2500), rng.uniform(-20, 120, 2500)])
    z = slope * pts[:, 1]
    ground = GroundParallax(fps=25.0)
    for k in range(400):
        C = np.array([0.0, 0.25 * k])
        vis = np.flatnonzero(np.abs(pts[:, 1] - C[1]) < 8)
        q = (pts[vis] - C) / (H - z[vis])[:, None]
        g = pts[vis] + z[vis, None] * q
        g = C + (g - C) * (H + dH) / H + rng.normal(0, 0.03, 2)
        ground.add(k, vis, g, C, H + dH)
    ref = ground.reference()
    frames = np.arange(40, 400, 7)
    seen = ref.in_view(frames)
    np.testing.assert_allclose(seen, slope * 0.25 * frames + dH, atol=0.12)
    far = ref.in_view(np.array([2000]))
    assert np.isnan(far).all()

"""The simulator's terrain: drawn per flight, the ground rendered on it, crowns standing on it."""

import json

import cv2
import numpy as np
import pytest
from builders import read_csv, tiny_scenario
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.geo.camera import Camera, world_to_pixel
from fieldcount.geo.rotation import body_to_enu
from fieldcount.sim import prepare, simulate
from fieldcount.sim.ground import GroundTexture
from fieldcount.sim.render import FrameRenderer
from fieldcount.sim.scenario import TerrainConfig, VideoSimConfig
from fieldcount.sim.terrain import FLAT, Terrain, draw_terrain


def test_flat_by_default():
    assert draw_terrain(TerrainConfig(), np.random.default_rng(0)) is FLAT
    assert FLAT.flat and (FLAT.height_enu(np.array([[10.0, -3.0], [0.0, 0.0]])) == 0).all()
    assert prepare(tiny_scenario()).terrain.flat


@settings(max_examples=40, deadline=None)
@given(
    st.floats(0.0, 20.0),
    st.floats(0.0, 20.0),
    st.floats(0.0, 3.0),
    st.integers(0, 2**32 - 1),
)
def test_a_drawn_terrain_is_within_its_ranges_and_zero_at_home(s0, s1, amp, seed):
    lo, hi = sorted((s0, s1))
    cfg = TerrainConfig(slope_percent=(lo, hi), undulation_m=(0.0, amp))
    t = draw_terrain(cfg, np.random.default_rng(seed))
    assert t.height_enu(np.zeros((1, 2)))[0] == pytest.approx(0.0, abs=1e-9)
    assert lo - 1e-9 <= 100.0 * np.hypot(*t.slope_enu) <= hi + 1e-9
    # the undulations stay within their amplitude of the mean slope
    xy = np.random.default_rng(seed).uniform(-300, 300, (200, 2))
    dev = t.height_enu(xy) - xy @ t.slope_enu
    assert np.ptp(dev) <= 2.0 * np.sqrt(3.0) * amp + 1e-6


def _camera() -> Camera:
    return Camera(640, 360, 400.0, 400.0, 319.5, 179.5)


def test_the_ground_is_drawn_where_the_terrain_is():
    """A marker on a steep terrain (15 %) is seen where its 3D point projects, not where the
    flat ground's would be (the test could fail: the two are pixels apart)."""
    res = 0.05
    tex_img = np.zeros((1200, 1200, 3), np.uint8)
    x0, y0 = -30.0, 30.0
    marker = np.array([-23.0, -2.5])  # near pixel (80, 300), 3.6 m below home
    j, i = (marker[0] - x0) / res, (y0 - marker[1]) / res
    cv2.circle(tex_img, (round(j), round(i)), 6, (255, 255, 255), -1)
    terrain = Terrain(slope_enu=np.array([0.15, 0.05]))
    cam = _camera()
    tex = GroundTexture((tex_img,), x0, y0, res, (), terrain)
    cfg = VideoSimConfig(noise_sigma=0.0, vignetting=0.0)
    renderer = FrameRenderer(cam, tex, cfg, np.random.default_rng(0))
    C = np.array([1.0, -2.0, 25.0])
    R = body_to_enu(np.radians(4.0), np.radians(-6.0), np.radians(30.0)) @ cam.R_body_cam
    frame = renderer.render(C, R, 0.06)
    v, u = np.nonzero(frame[..., 1] > 128)
    seen = np.array([u.mean(), v.mean()])
    z = terrain.height_enu(marker[None])[0]
    on_terrain, _ = world_to_pixel(np.array([[*marker, z]]), C, R, cam)
    on_flat, _ = world_to_pixel(np.array([[*marker, 0.0]]), C, R, cam)
    assert np.hypot(*(seen - on_terrain[0])) < 0.5
    assert np.hypot(*(on_flat[0] - on_terrain[0])) > 5.0


def test_a_flight_over_a_slope(tmp_path):
    """The crowns stand on the terrain: the truth's pixels are where each crown's plane (the
    terrain under it plus its crown height) projects and are green there; truth.csv gives the
    terrain under each tree; dem.tif reads back as the terrain."""
    pytest.importorskip("rasterio")
    from fieldcount.geo.frames import LocalFrame
    from fieldcount.geo.ground import DemGround

    sc = tiny_scenario(terrain={"slope_percent": [12.0, 12.0], "undulation_m": [1.0, 1.0]})
    out = tmp_path / "sim"
    meta = simulate(sc, out)
    fl = prepare(sc)
    o, terrain = fl.orchard, fl.terrain
    assert not terrain.flat and meta["terrain"]["slope_percent"] == pytest.approx(12.0)
    ground_z = terrain.height_enu(o.xy_enu)
    assert np.ptp(ground_z) > 1.0
    truth = read_csv(out / "truth.csv")
    np.testing.assert_allclose([float(r["ground_z_m"]) for r in truth], ground_z, atol=1e-3)
    rows = [r for r in read_csv(out / "frames_truth.csv") if r["full"] == "1"]
    assert len(rows) > 20
    cap = cv2.VideoCapture(str(out / "flight.mp4"))
    frames = []
    while (f := cap.read())[0]:
        frames.append(f[1])
    green = 0
    for r in rows:
        k, i = int(r["frame"]), int(r["tree_id"]) - 1
        C, R = fl.frame_pose(k)
        top, _ = world_to_pixel(
            np.array([[*o.xy_enu[i], ground_z[i] + o.crown_z_m[i]]]), C[0], R[0], fl.camera
        )
        assert np.hypot(*(top[0] - [float(r["u"]), float(r["v"])])) < 1e-3
        u, v = round(float(r["u"])), round(float(r["v"]))
        px = frames[k][max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2].astype(float)
        green += (2 * px[..., 1] - px[..., 0] - px[..., 2]).mean() > 20
    assert green == len(rows)
    dem = DemGround.open(
        out / "dem.tif", LocalFrame(sc.home_lat_deg, sc.home_lon_deg, sc.home_alt_amsl_m)
    )
    np.testing.assert_allclose(dem.height_enu(o.xy_enu), ground_z, atol=0.03)
    assert json.loads((out / "scenario.json").read_text())["terrain"]["dem"] == "dem.tif"


def _one_crown(dome: bool):
    """A texture of bare black ground with one green crown, 3 m across, its middle 2 m up and
    1 m deep either side (a solid one with ``dome``)."""
    from fieldcount.sim.ground import CrownDome, CrownSprite

    res, r = 0.02, 1.5
    n = int(2 * r / res) + 5
    yy, xx = np.mgrid[0:n, 0:n]
    c = (n - 1) / 2.0
    alpha = ((xx - c) ** 2 + (yy - c) ** 2 <= (r / res) ** 2).astype(np.float32)
    bgra = np.zeros((n, n, 4), np.uint8)
    bgra[..., 1] = (200 * alpha).astype(np.uint8)
    bgra[..., 3] = (255 * alpha).astype(np.uint8)
    x0, y0 = -c * res, c * res
    shape = None
    if dome:
        th = np.linspace(-np.pi, np.pi, 72, endpoint=False)
        shape = CrownDome(np.zeros(2), 1.0, th, np.full(72, r))
    sprite = CrownSprite((bgra,), x0, y0, res, 2.0, shape)
    ground = np.zeros((1000, 1000, 3), np.uint8)
    return GroundTexture((ground,), -20.0, 20.0, 0.04, (sprite,))


@pytest.mark.parametrize("off_nadir_deg", [0.0, 25.0])
def test_a_solid_crown_shows_its_side_off_nadir(off_nadir_deg):
    """From overhead a dome's outline is its plan (as the flat sprite's); seen 25 degrees off
    nadir its side shows: an ellipsoid 3 m across and 2 m deep then reaches 1.57 m from its
    axis along the view's tilt on the image's plane, not 1.5 (4.7 % more area), as the flat
    sprite at its middle height cannot."""
    cam = _camera()
    cfg = VideoSimConfig(noise_sigma=0.0, vignetting=0.0)
    # the camera 20 m up, moved so the crown is seen off_nadir_deg off the vertical
    off = 18.0 * np.tan(np.radians(off_nadir_deg))
    C = np.array([-off, 0.0, 20.0])
    R = body_to_enu(0.0, 0.0, 0.0) @ cam.R_body_cam  # nose north: image u runs east
    seen = {}
    for dome in (False, True):
        r = FrameRenderer(cam, _one_crown(dome), cfg, np.random.default_rng(0))
        f = r.render(C, R, 0.03)
        seen[dome] = f[..., 1] > 60
    flat, solid = seen[False].sum(), seen[True].sum()
    if off_nadir_deg == 0.0:
        assert solid == pytest.approx(flat, rel=0.03)
    else:
        assert 1.03 * flat < solid < 1.07 * flat
        # wider along the tilt (image u, east), not across it (v)
        (vs, us), (vf, uf) = np.nonzero(seen[True]), np.nonzero(seen[False])
        assert np.ptp(us) >= np.ptp(uf) + 2 and abs(np.ptp(vs) - np.ptp(vf)) <= 2

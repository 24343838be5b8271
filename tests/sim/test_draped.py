"""Flights over a draped photo: its mapped trees are the truth, seen where the frames show
their crowns, on flat ground; a photo smaller than what the frames see is refused."""

import cv2
import numpy as np
import pytest
from builders import read_csv, tiny_scenario

from fieldcount.errors import ScenarioError
from fieldcount.sim import DrapedGround, simulate
from fieldcount.sim.draped import draped_orchard, draped_texture

RES_M = 0.1
CROWNS_XY = np.array([[x, y] for x in (-6.0, 0.0, 6.0) for y in (-12.0, -6.0, 0.0, 6.0, 12.0)])


def _ground(side_m: float = 160.0) -> DrapedGround:
    """Soil with 3 m green discs at ``CROWNS_XY``, ``side_m`` across, centred on home."""
    n = int(side_m / RES_M)
    bgr = np.empty((n, n, 3), np.uint8)
    bgr[:] = (70, 100, 130)  # soil, BGR
    x0, y0 = -side_m / 2 + RES_M / 2, side_m / 2 - RES_M / 2
    for x, y in CROWNS_XY:
        j, i = (x - x0) / RES_M, (y0 - y) / RES_M
        cv2.circle(bgr, (round(j), round(i)), round(1.5 / RES_M), (40, 150, 60), -1)
    return DrapedGround(
        bgr, x0, y0, RES_M, CROWNS_XY, np.full(len(CROWNS_XY), 3.0), np.array([[-8, -14], [8, 14]])
    )


def test_the_orchard_and_texture_of_a_photo():
    g = _ground()
    o = draped_orchard(g)
    assert o.n_trees == len(CROWNS_XY) and (o.height_m == 0).all() and (o.crown_z_m == 0).all()
    r = np.linalg.norm(o.outlines - o.xy_enu[:, None], axis=2)
    np.testing.assert_allclose(r, 1.5)
    assert o.width_m == 16 and o.length_m == 28
    np.testing.assert_allclose(o.from_field(np.array([[14.0, 8.0]])), [[8.0, 14.0]])  # NE
    tex = draped_texture(g)
    assert tex.levels[0] is g.bgr and len(tex.levels) > 3 and not tex.crowns
    # the texture's pixel (j, i) is where the photo's is
    np.testing.assert_allclose(tex.texture_to_enu(0) @ [0, 0, 1], [g.x0_m, g.y0_m, 1])


def test_a_flight_over_a_photo_sees_its_trees(tmp_path):
    meta = simulate(tiny_scenario(), tmp_path, ground=_ground())
    truth = read_csv(tmp_path / "truth.csv")
    assert len(truth) == len(CROWNS_XY) and meta["truth"]["trees"] == len(CROWNS_XY)
    assert all(float(t["height_m"]) == 0.0 for t in truth)
    rows = read_csv(tmp_path / "frames_truth.csv")
    assert rows, "the frames see the photo's trees"
    cap = cv2.VideoCapture(str(tmp_path / "flight.mp4"))
    frames = []
    while (got := cap.read())[0]:
        frames.append(got[1])
    for r in rows:
        f = frames[int(r["frame"])].astype(int)
        u, v = round(float(r["u"])), round(float(r["v"]))
        b, g, red = f[v, u]
        assert g > red + 30 and g > b + 30, "a tree's pixel is its green crown's"


def test_a_photo_smaller_than_the_frames_ground_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="beyond the draped photo"):
        simulate(tiny_scenario(), tmp_path, ground=_ground(side_m=40.0))
    assert not (tmp_path / "flight.mp4").exists()

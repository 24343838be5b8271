import hashlib
import json

import cv2
import numpy as np
import pytest
from builders import read_csv, tiny_scenario

from fieldcount.sim import prepare, simulate
from fieldcount.sim.orchard import polygon_area_centroid


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def decode(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            return frames
        frames.append(f)


def test_outputs_exist_and_agree(tiny_flight):
    out, meta = tiny_flight
    for name in [
        "flight.mp4",
        "flight.tlog",
        "truth.csv",
        "truth.geojson",
        "gaps.csv",
        "gaps.geojson",
        "frames_truth.csv",
        "poses.csv",
        "camera.toml",
        "scenario.json",
        "scenario.toml",
    ]:
        assert (out / name).exists(), name
    assert not list(out.glob(".*.part*")), "temporary files left behind"
    assert json.loads((out / "scenario.json").read_text()) == json.loads(json.dumps(meta))
    frames = decode(out / "flight.mp4")
    assert len(frames) == meta["video"]["frames"] == len(read_csv(out / "poses.csv"))
    assert frames[0].shape == (270, 480, 3)
    truth = read_csv(out / "truth.csv")
    assert len(truth) == meta["truth"]["trees"]
    gj = json.loads((out / "truth.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and "crs" not in gj
    lon, lat = gj["features"][0]["geometry"]["coordinates"]
    assert (lat, lon) == pytest.approx((float(truth[0]["lat"]), float(truth[0]["lon"])))
    assert meta["video"]["start_utc"].endswith("Z")


def test_same_seed_same_flight(tiny_flight, tmp_path):
    out, _ = tiny_flight
    again = tmp_path / "again"
    simulate(tiny_scenario(), again)
    for name in ["flight.tlog", "truth.csv", "frames_truth.csv", "poses.csv", "gaps.csv"]:
        assert digest(again / name) == digest(out / name), name
    a, b = decode(out / "flight.mp4"), decode(again / "flight.mp4")
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_another_seed_another_flight(tiny_flight, tmp_path):
    out, _ = tiny_flight
    other = tmp_path / "other"
    simulate(tiny_scenario(seed=8), other, render_video=False)
    assert digest(other / "truth.csv") != digest(out / "truth.csv")


def exg(frame):
    f = frame.astype(np.float64)
    s = f.sum(axis=2) + 1e-9
    b, g, r = f[..., 0] / s, f[..., 1] / s, f[..., 2] / s
    return 2 * g - r - b


def test_truth_trees_land_on_canopy_pixels(tiny_flight):
    out, _ = tiny_flight
    frames = decode(out / "flight.mp4")
    rows = read_csv(out / "frames_truth.csv")
    assert rows, "the tiny flight sees trees"
    hits = 0
    for r in rows:
        f = frames[int(r["frame"])]
        u, v = round(float(r["u"])), round(float(r["v"]))
        patch = exg(f[max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2])
        soil = exg(f).mean()
        hits += patch.mean() > soil + 0.12
    assert hits == len(rows)


def test_canopy_edge_follows_the_projected_radius(tiny_flight):
    out, _ = tiny_flight
    frames = decode(out / "flight.mp4")
    rows = [r for r in read_csv(out / "frames_truth.csv") if r["full"] == "1"]
    ratios = []
    for r in rows[:: max(1, len(rows) // 40)]:
        f = frames[int(r["frame"])]
        u, v, rad = float(r["u"]), float(r["v"]), float(r["radius_px"])
        g = exg(f) > 0.12
        yy, xx = np.mgrid[0 : f.shape[0], 0 : f.shape[1]]
        disc = (xx - u) ** 2 + (yy - v) ** 2 <= (1.5 * rad) ** 2
        ratios.append(g[disc].sum() / (np.pi * rad**2))
    # green area within 1.5 radii ~ the canopy's area (neighbours and weeds add a little)
    assert 0.85 < np.median(ratios) < 1.3


def test_partial_trees_at_the_edge_are_not_full(tiny_flight):
    out, meta = tiny_flight
    w, h = meta["video"]["width"], meta["video"]["height"]
    rows = read_csv(out / "frames_truth.csv")
    edge = [
        r
        for r in rows
        if min(float(r["u"]), w - 1 - float(r["u"]), float(r["v"]), h - 1 - float(r["v"]))
        < float(r["radius_px"]) * 0.9
    ]
    assert edge, "some trees are cut by the frame edge"
    assert all(r["full"] == "0" for r in edge)
    inner = [
        r
        for r in rows
        if min(float(r["u"]), w - 1 - float(r["u"]), float(r["v"]), h - 1 - float(r["v"]))
        > float(r["radius_px"]) * 1.7
    ]
    assert inner and all(r["full"] == "1" for r in inner)
    truth = {r["id"]: r for r in read_csv(out / "truth.csv")}
    full_counts = {}
    for r in rows:
        full_counts[r["tree_id"]] = full_counts.get(r["tree_id"], 0) + int(r["full"])
    for tid, n in full_counts.items():
        assert int(truth[tid]["frames_full"]) == n


def test_truth_diameter_is_the_outline_area(tiny_flight):
    fl = prepare(tiny_scenario())
    area, centre = polygon_area_centroid(fl.orchard.outlines)
    np.testing.assert_allclose(2 * np.sqrt(area / np.pi), fl.orchard.diameter_m)
    np.testing.assert_allclose(centre, fl.orchard.xy_enu)
    edges = fl.scenario.orchard.class_edges_m
    expect = np.where(
        fl.orchard.diameter_m < edges[0],
        "small",
        np.where(fl.orchard.diameter_m < edges[1], "young", "large"),
    )
    assert (expect == fl.orchard.size_class).all()


def test_crowns_stand_at_their_height(tiny_flight):
    """Each crown is drawn on its own plane: its green sits where the crown's centre projects,
    not where its ground point does (true parallax), and the truth says so."""
    from fieldcount.geo.camera import world_to_pixel

    out, _ = tiny_flight
    fl = prepare(tiny_scenario())
    o = fl.orchard
    assert (o.crown_z_m > 0).all() and (o.crown_z_m < o.height_m).all()
    frames = decode(out / "flight.mp4")
    rows = [r for r in read_csv(out / "frames_truth.csv") if r["full"] == "1"]
    closer, checked = 0, 0
    for r in rows:
        k, i = int(r["frame"]), int(r["tree_id"]) - 1
        C, R = fl.frame_pose(k)
        top, _ = world_to_pixel(np.array([[*o.xy_enu[i], o.crown_z_m[i]]]), C[0], R[0], fl.camera)
        foot, _ = world_to_pixel(np.array([[*o.xy_enu[i], 0.0]]), C[0], R[0], fl.camera)
        assert np.hypot(*(top[0] - [float(r["u"]), float(r["v"])])) < 1e-3
        if np.hypot(*(top[0] - foot[0])) < 3.0:
            continue
        rad = float(r["radius_px"])
        f = frames[k]
        yy, xx = np.mgrid[0 : f.shape[0], 0 : f.shape[1]]
        near = (xx - top[0, 0]) ** 2 + (yy - top[0, 1]) ** 2 <= (0.8 * rad) ** 2
        near_foot = (xx - foot[0, 0]) ** 2 + (yy - foot[0, 1]) ** 2 <= (0.8 * rad) ** 2
        g = exg(f) > 0.12
        closer += g[near & ~near_foot].mean() > g[near_foot & ~near].mean()
        checked += 1
    assert checked >= 10
    assert closer >= 0.9 * checked


def test_heights_follow_the_size_classes():
    fl = prepare(tiny_scenario())
    o, mix = fl.orchard, fl.scenario.orchard.sizes
    for cls, (lo, hi) in (
        ("small", mix.small_height_m),
        ("young", mix.young_height_m),
        ("large", mix.large_height_m),
    ):
        m = o.size_class == cls
        if m.any():
            assert (o.height_m[m] >= lo - 1e-9).all() and (o.height_m[m] <= hi + 1e-9).all()


def test_crowns_stand_at_their_height_through_a_distorting_lens(tmp_path):
    """The crowns' own warp follows the lens (the remap path): each truth centroid of a barrel-
    distorted flight lands on green."""
    cam = tmp_path / "cam.toml"
    cam.write_text(
        '[camera]\nname = "barrel"\nwidth = 1280\nheight = 720\nhfov_deg = 68.9\n'
        'mount = "nadir"\ndistortion = [-0.12, 0.03, 0.0, 0.0]\n'
    )
    out = tmp_path / "sim"
    simulate(tiny_scenario(camera=str(cam), flight={"max_video_s": 3.0}), out)
    frames = decode(out / "flight.mp4")
    rows = read_csv(out / "frames_truth.csv")
    assert len(rows) > 50
    soil = np.mean([exg(f).mean() for f in frames[::10]])
    hits = sum(
        exg(
            frames[int(r["frame"])][
                max(round(float(r["v"])) - 1, 0) : round(float(r["v"])) + 2,
                max(round(float(r["u"])) - 1, 0) : round(float(r["u"])) + 2,
            ]
        ).mean()
        > soil + 0.12
        for r in rows
    )
    assert hits == len(rows)

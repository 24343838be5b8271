import math

import cv2
import numpy as np
import pytest
from builders import read_csv, scene
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.config import DetectionConfig
from fieldcount.detect import detect_canopies
from fieldcount.detect.canopy import POWER_BLOCK, _cover_in_relief, power_owner, relief_at
from fieldcount.detect.score import score_frame
from fieldcount.sizes import size_classes
from fieldcount.video.relief import Relief

GSD = 0.025
# the classical chain's own tests; properties every backend must have are parametrised
CLASSICAL = DetectionConfig(backend="classical")
BACKENDS = ["classical", "learned"]


def test_single_crowns_sizes_and_centres():
    crowns = [(300, 300, 40), (700, 360, 60), (1000, 200, 25)]
    det = detect_canopies(scene(crowns), GSD, CLASSICAL)
    assert len(det) == 3 and not det.partial.any()
    order = np.argsort(det.uv[:, 0])
    for (u, v, r), i in zip(crowns, order, strict=True):
        assert det.uv[i] == pytest.approx((u, v), abs=1.0)
        assert det.diameter_m[i] == pytest.approx(2 * r * GSD, rel=0.06)


def test_touching_crowns_are_separated():
    crowns = [(400, 360, 60), (505, 360, 60), (610, 360, 60)]  # overlapping by 15 px
    det = detect_canopies(scene(crowns), GSD, CLASSICAL)
    assert len(det) == 3
    np.testing.assert_allclose(np.sort(det.uv[:, 0]), [400, 505, 610], atol=6)
    none = detect_canopies(
        scene(crowns), GSD, DetectionConfig(backend="classical", separation="none")
    )
    assert len(none) <= 1  # one green band without separation


def mottled_on_cover(crowns, seed=0, size=(720, 1280), leaf_share=0.65):
    """Crowns (u, v, radius px) whose canopy is a speckle of leaves (``leaf_share`` of its
    pixels, blotches about a pixel across) over a green cover crop of the same hue as the
    gaps between them: the crown's index straddles the cover's upper edge."""
    rng = np.random.default_rng(seed)
    img = np.empty((*size, 3), np.float32)
    img[:] = (70, 140, 105)  # the cover, BGR
    img += rng.normal(0, 5, img.shape)
    yy, xx = np.mgrid[0 : size[0], 0 : size[1]]
    blot = cv2.GaussianBlur(rng.normal(0, 1, size).astype(np.float32), (0, 0), 1.0)
    leaf = blot > np.quantile(blot, 1.0 - leaf_share)
    for u, v, r in crowns:
        img[((xx - u) ** 2 + (yy - v) ** 2 <= r * r) & leaf] = (40, 150, 50)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_a_mottled_crown_on_green_cover_is_one_crown():
    """The mask of a mottled crown is a speckle; it is one canopy, not a dozen 0.8 m pieces."""
    crowns = [(250, 250, 50), (640, 360, 45), (1000, 250, 55), (400, 560, 40), (900, 560, 50)]
    det = detect_canopies(mottled_on_cover(crowns), GSD, CLASSICAL)
    assert len(det) == len(crowns)
    # the leaves' gaps at the crown's rim are lost to the cover: a little under the truth
    truth = np.sort([2 * r * GSD for *_, r in crowns])
    np.testing.assert_allclose(np.sort(det.diameter_m), truth, rtol=0.12)


def test_crowns_no_greener_than_the_cover_are_found_by_their_height():
    """On a green cover, a crown of the cover's own colour is lost to colour alone; the relief
    (heights above the ground) finds it, and a patch of cover greener than the rest, flat on
    the ground, gains nothing from it."""
    rng = np.random.default_rng(3)
    h, w = 720, 1280
    img = np.empty((h, w, 3), np.float32)
    img[:] = (70, 140, 105)  # the cover, BGR
    yy, xx = np.mgrid[0:h, 0:w]
    patches = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 25)
    img[patches > np.quantile(patches, 0.8)] = (60, 90, 120)  # bare soil, a fifth
    green = [(250, 250, 50), (1000, 250, 55)]  # greener than the cover
    plain = [(640, 360, 45), (400, 560, 40), (900, 560, 50)]  # the cover's colour, standing
    relief = np.zeros((h // 2, w // 2), np.float32)
    for crowns, colour in ((green, (40, 150, 50)), (plain, (70, 140, 105))):
        for u, v, r in crowns:
            img[(xx - u) ** 2 + (yy - v) ** 2 <= r * r] = colour
            cv2.circle(relief, (u // 2, v // 2), r // 2, 2.5, -1)
    img += rng.normal(0, 4, img.shape)
    frame = np.clip(img, 0, 255).astype(np.uint8)
    colour_only = detect_canopies(frame, GSD, CLASSICAL)
    assert len(colour_only) == len(green)
    det = detect_canopies(frame, GSD, CLASSICAL, relief=lambda: relief, standing_m=0.4)
    truth = np.array([(u, v) for u, v, _ in green + plain], float)
    assert len(det) == len(truth)
    assert np.linalg.norm(det.uv[:, None] - truth[None], axis=2).min(axis=0).max() < 6.0
    # each canopy carries its height in the relief, the green ones too
    assert det.relief_m is not None and np.allclose(det.relief_m, 2.5)
    assert colour_only.relief_m is None  # no relief asked for: no heights
    # nothing stands there: the relief adds no crown (and an unknown relief is no relief)
    flat = detect_canopies(frame, GSD, CLASSICAL, relief=lambda: np.zeros_like(relief))
    assert len(flat) == len(green)
    assert len(detect_canopies(frame, GSD, CLASSICAL, relief=lambda: None)) == len(green)


def cover_of_the_crowns_green(crowns, seed=3, size=(720, 1280)):
    """A frame (H, W, 3) uint8 of crowns no greener than the cover they stand on (a little
    darker), a quarter of it bare soil, and its relief (H/2, W/2) m: the crowns 2.5 m, the
    ground 0 (the development flight dark 501's look)."""
    rng = np.random.default_rng(seed)
    h, w = size
    img = np.empty((h, w, 3), np.float32)
    img[:] = (70, 140, 105)  # the cover, BGR
    yy, xx = np.mgrid[0:h, 0:w]
    patches = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 25)
    img[patches > np.quantile(patches, 0.75)] = (60, 90, 120)  # bare soil
    relief = np.zeros((h // 2, w // 2), np.float32)
    for u, v, r in crowns:
        img[(xx - u) ** 2 + (yy - v) ** 2 <= r * r] = (65, 125, 95)
        cv2.circle(relief, (u // 2, v // 2), r // 2, 2.5, -1)
    img += rng.normal(0, 4, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), relief


def test_a_cover_colour_cannot_find_is_found_by_the_relief():
    """Crowns of the cover's own green: the index's three classes see one vegetation class
    (no cover), and colour alone cuts the cover into dozens of canopies. The relief reads most
    of that vegetation on the ground, so canopy is what stands: the crowns, each once."""
    crowns = [(250, 250, 50), (1000, 250, 55), (640, 360, 45), (400, 560, 40), (900, 560, 50)]
    frame, relief = cover_of_the_crowns_green(crowns)
    assert len(detect_canopies(frame, GSD, CLASSICAL)) > 3 * len(crowns)  # colour alone
    det = detect_canopies(frame, GSD, CLASSICAL, relief=lambda: relief, standing_m=0.4)
    truth = np.array([(u, v) for u, v, _ in crowns], float)
    assert len(det) == len(truth)
    assert np.linalg.norm(det.uv[:, None] - truth[None], axis=2).min(axis=0).max() < 6.0
    assert det.relief_m is not None and np.allclose(det.relief_m, 2.5)
    # the height filter off: colour as before; and a relief where nothing stands (crowns
    # painted on the ground, a relief gone wrong) takes nothing away either
    for rel, standing_m in ((relief, 0.0), (np.zeros_like(relief), 0.4)):
        kept = detect_canopies(frame, GSD, CLASSICAL, relief=lambda r=rel: r, standing_m=standing_m)
        assert len(kept) == len(detect_canopies(frame, GSD, CLASSICAL))


def test_a_cover_is_read_in_the_relief_only_where_much_of_the_ground_is_green():
    veg = np.zeros((720, 1280), bool)
    veg[:, :800] = True  # vegetation on 400 of the relief's 640 columns (half its resolution)
    relief = np.zeros((360, 640), np.float32)
    relief[:, :40] = 2.5  # crowns stand on a tenth of it, the rest on the ground: a cover
    assert _cover_in_relief(veg, relief, 0.4)
    assert not _cover_in_relief(veg, np.zeros_like(relief), 0.4)  # nothing stands: no say
    relief[:, :360] = 2.5  # all stands but 40 columns, a sixteenth of the frame: crowns
    assert not _cover_in_relief(veg, relief, 0.4)
    relief[:, 40:360] = 0.1  # low (under half the threshold): a cover again
    assert _cover_in_relief(veg, relief, 0.4)
    relief[:, 40:300] = 0.3  # between half the threshold and it: neither ground nor standing
    assert not _cover_in_relief(veg, relief, 0.4)  # 100 columns on the ground: too few
    relief[:, 40:300] = 0.0
    relief[:, 400:] = np.nan  # bare soil the flow could not follow: the cover is still there
    assert _cover_in_relief(veg, relief, 0.4)
    # a Relief is read as its map
    measured = Relief(relief, np.array([0.5, 0.5]), 20.0, 5, 0.9)
    assert _cover_in_relief(veg, measured, 0.4) and not _cover_in_relief(veg, measured, 0.0)
    relief[:, 40:340] = np.nan  # a quarter of the vegetation with a height: too little to say
    assert not _cover_in_relief(veg, relief, 0.4)
    relief[:, 40:] = 0.0
    assert _cover_in_relief(veg, relief, 0.4)
    assert not _cover_in_relief(veg, relief, 0.0)  # the height filter off
    few = np.zeros_like(veg)
    few[:, :300] = True  # green on the ground over 110 columns of 640: patches, not a cover
    assert not _cover_in_relief(few, relief, 0.4)
    # too little vegetation for a cover: the map is never asked for
    unread = Relief(relief, np.array([0.5, 0.5]), 20.0, 5, 0.9, carry=np.eye(3))
    few[:, 200:] = False  # a sixth of the frame
    assert not _cover_in_relief(few, unread, 0.4) and "height_m" not in vars(unread)
    assert _cover_in_relief(veg, unread, 0.4) and "height_m" in vars(unread)
    # touching crowns on bare soil, most of the frame: they stand but for the rims, where the
    # flow mixes them with the ground
    crowns = np.zeros((720, 1280), np.uint8)
    heights = np.zeros((360, 640), np.float32)
    for v in range(60, 720, 120):
        for u in range(60, 1280, 120):
            cv2.circle(crowns, (u, v), 60, 1, -1)
            cv2.circle(heights, (u // 2, v // 2), 28, 3.0, -1)
    assert crowns.mean() > 0.7 and not _cover_in_relief(crowns > 0, heights, 0.4)


def test_a_canopy_s_relief_height_is_its_core_s_median():
    """The height read at a canopy is the relief over its core, not its rim (where the flow
    mixes it with the ground), on the relief's own grid; unknown where most of it is NaN."""
    relief = np.zeros((180, 320), np.float32)  # a quarter of a 1280x720 frame's resolution
    cv2.circle(relief, (80, 90), 12, 3.0, -1)  # a 3 m crown, radius 48 full-res px
    relief[40:60, 200:240] = np.nan  # unknown there
    uv = np.array([[321.5, 361.5], [900.0, 500.0], [881.5, 201.5], [321.5, 361.5]])
    radius = np.array([48.0, 40.0, 30.0, 90.0])
    got = relief_at(relief, uv, radius, (1280, 720))
    assert got[0] == pytest.approx(3.0) and got[1] == pytest.approx(0.0)
    assert np.isnan(got[2])
    # a disc twice the crown's: its core is the crown's whole disc, its median still 3 m
    assert got[3] == pytest.approx(3.0)
    # a canopy narrower than the flow's patches (radius 3 relief px here) is not read: the
    # flow averages it with the ground around it
    assert np.isnan(relief_at(relief, uv[:1], np.array([12.0]), (1280, 720))[0])
    assert relief_at(relief, uv[:1], np.array([16.0]), (1280, 720))[0] == pytest.approx(3.0)
    # a relief carried from an earlier frame (here: 10 full-resolution pixels along x, 2.5 of
    # its own) is read where the crown now is, as its warped map reads it
    carry = np.array([[1.0, 0.0, 2.5], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    carried = Relief(relief, np.array([0.25, 0.25]), 20.0, 5, 0.9, age_frames=3, carry=carry)
    moved = uv + [10.0, 0.0]
    got_carried = relief_at(carried, moved, radius, (1280, 720))
    assert np.array_equal(np.isnan(got_carried), np.isnan(got))
    assert np.allclose(
        got_carried, relief_at(carried.height_m, moved, radius, (1280, 720)), equal_nan=True
    )
    assert got_carried[0] == pytest.approx(3.0) and got_carried[1] == pytest.approx(0.0)


def test_the_learned_backend_keeps_a_weak_peak_where_the_relief_shows_it_standing(monkeypatch):
    """With a relief, the network is asked for peaks down to WEAK_PEAK_SHARE of its threshold:
    a weak one counts where its core stands the height filter's threshold up, not where it
    reads on the ground or is unknown; a strong one counts wherever it is, and every one
    carries its relief height. Without a relief only the threshold's peaks are asked for."""
    import fieldcount.detect.learned as learned
    from fieldcount.detect import Detections
    from fieldcount.detect.canopy import WEAK_PEAK_SHARE

    uv = np.array([[200.0, 200.0], [600.0, 200.0], [1000.0, 200.0], [600.0, 520.0]])
    score = np.array([0.9, 0.15, 0.15, 0.15])  # strong on flat ground; three weak
    asked: list[float | None] = []

    def fake(frame, gsd_m, cfg, gsd_at=None, reduced_by=1, lowest=None):
        asked.append(lowest)
        n = len(uv)
        r = np.full(n, 40.0)
        ones = np.ones(n)
        return Detections(
            uv,
            np.pi * r**2,
            r,
            2 * r * gsd_m,
            np.zeros((n, 4), int),
            np.zeros(n, bool),
            score,
            ones,
            ones,
            cfg.learned_threshold,
        )

    monkeypatch.setattr(learned, "detect_learned", fake)
    relief = np.zeros((180, 320), np.float32)
    cv2.circle(relief, (150, 50), 12, 1.0, -1)  # the second stands 1 m up
    relief[120:140, 140:160] = np.nan  # the fourth is not seen
    frame = np.zeros((720, 1280, 3), np.uint8)
    cfg = DetectionConfig(backend="learned")
    det = detect_canopies(frame, GSD, cfg, relief=lambda: relief, standing_m=0.4)
    assert asked[-1] == pytest.approx(WEAK_PEAK_SHARE * cfg.learned_threshold)
    assert det.uv.tolist() == uv[:2].tolist()
    assert det.relief_m is not None and det.relief_m.tolist() == pytest.approx([0.0, 1.0])
    plain = detect_canopies(frame, GSD, cfg, relief=lambda: None)
    assert asked[-1] is None and len(plain) == 4 and plain.relief_m is None


def test_weeds_rejected_by_size_and_flatness_when_asked():
    weeds = [(200, 200, 8), (250, 500, 10), (900, 600, 16)]  # 0.4 m, 0.5 m, 0.8 m, flat
    det = detect_canopies(scene([(640, 360, 50)], weeds=weeds), GSD, CLASSICAL)
    assert len(det) == 2  # by default the 0.8 m flat patch passes on size alone
    on = detect_canopies(
        scene([(640, 360, 50)], weeds=weeds),
        GSD,
        DetectionConfig(backend="classical", min_texture=0.15),
    )
    assert len(on) == 1  # the opt-in texture rule drops it


@pytest.mark.parametrize("backend", BACKENDS)
def test_evenly_lit_untextured_crowns_on_soil_are_found(backend):
    """No lit side, no leaf texture (overcast, 10 cm/px, a low bitrate): still crowns."""
    frame = np.full((720, 1280, 3), (70, 105, 140), np.uint8)  # soil, BGR
    centres = [(200, 200), (500, 360), (900, 300), (1100, 600)]
    for u, v in centres:
        cv2.circle(frame, (u, v), 45, (45, 120, 60), -1, cv2.LINE_AA)
    det = detect_canopies(frame, GSD, DetectionConfig(backend=backend))
    assert len(det) == len(centres)
    rtol = 0.05 if backend == "classical" else 0.25  # the network's diameters are coarser
    assert np.allclose(np.sort(det.diameter_m), 90 * GSD, rtol=rtol)


@pytest.mark.parametrize("backend", BACKENDS)
def test_crown_at_the_frame_edge_is_partial(backend):
    det = detect_canopies(
        scene([(30, 360, 60), (640, 360, 50)]), GSD, DetectionConfig(backend=backend)
    )
    assert len(det) == 2
    edge = det.uv[:, 0] < 100
    assert det.partial[edge].all() and not det.partial[~edge].any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_one_setting_works_at_any_height(backend):
    cfg = DetectionConfig(backend=backend)
    a = detect_canopies(scene([(640, 360, 60)]), 0.025, cfg)
    b = detect_canopies(cv2.resize(scene([(640, 360, 60)]), (640, 360)), 0.05, cfg)  # 2x height
    assert a.diameter_m[0] == pytest.approx(b.diameter_m[0], rel=0.05)


@pytest.mark.parametrize(
    "name,frame",
    [
        ("black", np.zeros((720, 1280, 3), np.uint8)),
        ("overexposed", np.full((720, 1280, 3), 255, np.uint8)),
        ("uniform green", np.full((720, 1280, 3), (40, 140, 50), np.uint8)),
        ("bare soil", scene([])),
    ],
)
@pytest.mark.parametrize("backend", BACKENDS)
def test_frames_without_trees_give_no_phantoms(name, frame, backend):
    assert len(detect_canopies(frame, GSD, DetectionConfig(backend=backend))) == 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_input(backend):
    cfg = DetectionConfig(backend=backend)
    with pytest.raises(ValueError):
        detect_canopies(np.zeros((100, 100), np.uint8), GSD, cfg)
    with pytest.raises(ValueError):
        detect_canopies(np.zeros((100, 100, 3), np.uint8), 0.0, cfg)


def test_size_classes():
    assert size_classes(np.array([0.9, 1.5, 2.0, 2.5, 3.1]), 1.5, 2.5).tolist() == [
        "small",
        "young",
        "young",
        "large",
        "large",
    ]


@pytest.mark.parametrize("backend", BACKENDS)
def test_simulated_frames_against_truth(demo_flight, backend):
    from fieldcount.config import load_camera
    from fieldcount.geo import Camera, body_to_enu, gsd_at_pixels

    out, meta = demo_flight
    cam = Camera.from_config(load_camera(out / "camera.toml"))
    poses = {int(p["frame"]): p for p in read_csv(out / "poses.csv")}
    truth_rows = read_csv(out / "truth.csv")
    truth_d = {r["id"]: float(r["diameter_m"]) for r in truth_rows}
    # the crowns stand above the ground: read at the ground's GSD (as the pipeline's detector
    # does, before the survey puts each crown on its own plane) a crown h up measures
    # H / (H - h) times its size
    crown_h = {r["id"]: float(r["crown_height_m"]) for r in truth_rows}
    rows: dict[int, list] = {}
    for r in read_csv(out / "frames_truth.csv"):
        rows.setdefault(int(r["frame"]), []).append(r)
    cap = cv2.VideoCapture(str(out / "flight.mp4"))
    tp = fp = fn = 0
    errs = []
    k = 0
    while True:
        ok, f = cap.read()
        if not ok:
            break
        if k % 15 == 0:
            p = poses[k]
            C = np.array([float(p[c]) for c in ("east_m", "north_m", "up_m")])
            R = (
                body_to_enu(
                    *np.radians([float(p[c]) for c in ("roll_deg", "pitch_deg", "yaw_deg")])
                )
                @ cam.R_body_cam
            )
            det = detect_canopies(
                f,
                float(p["gsd_m"]),
                DetectionConfig(backend=backend),
                gsd_at=lambda uv, C=C, R=R: gsd_at_pixels(uv, C, R, cam),
            )
            tr = rows.get(k, [])
            s = score_frame(
                det,
                np.array([[float(r["u"]), float(r["v"])] for r in tr]).reshape(-1, 2),
                np.array([float(r["radius_px"]) for r in tr]),
                np.array([r["full"] == "1" for r in tr]),
                np.array(
                    [
                        truth_d[r["tree_id"]] * H / (H - crown_h[r["tree_id"]])
                        for r in tr
                        for H in (float(p["height_m"]),)
                    ]
                ),
                image_size=(f.shape[1], f.shape[0]),
            )
            tp, fp, fn = tp + s.tp, fp + s.fp, fn + s.fn
            errs.append(s.diameter_errors_m)
        k += 1
    assert tp > 100
    # without the texture rule the classical chain takes the flight's flat 0.7 m+ weed clumps
    # for crowns in single frames (the tracker's in-view rate drops most of them): 18 of them
    # in this flight's frames (all 0.7-0.85 m, over bare ground before and after the field;
    # how many there are is the weeds' random draw: 0.94 held on the flight before the crowns
    # stood up, which drew other weeds)
    min_precision = 0.99 if backend == "learned" else 0.92
    assert tp / (tp + fp) >= min_precision and tp / (tp + fn) >= 0.99
    assert float(np.mean(np.abs(np.concatenate(errs)))) <= 0.1
    assert math.isfinite(tp)


# the power diagram that splits touching canopies: the same cells as the squared differences


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 3 * POWER_BLOCK),
    k=st.integers(1, 40),
    seed=st.integers(0, 2**31),
)
def test_cells_are_the_discs_of_least_power(n, k, seed):
    rng = np.random.default_rng(seed)
    x, y = rng.integers(0, 640, n), rng.integers(0, 360, n)
    cx, cy, r = rng.uniform(0, 640, k), rng.uniform(0, 360, k), rng.uniform(0.5, 60, k)
    got = power_owner(x, y, cx, cy, r)
    power = (x[:, None] - cx) ** 2 + (y[:, None] - cy) ** 2 - r**2
    best = power.min(axis=1)
    # the cell's power is the least one (an exact tie may go to either disc)
    assert got.shape == (n,)
    assert np.allclose(power[np.arange(n), got], best, rtol=0, atol=1e-6)


def test_a_big_disc_takes_the_pixels_between_it_and_a_small_one():
    x, y = np.arange(0, 21), np.zeros(21, int)
    # discs at 0 (r 8) and 20 (r 2): the radical axis is at x = (400 + 64 - 4) / 40 = 11.5
    owner = power_owner(x, y, np.array([0.0, 20.0]), np.array([0.0, 0.0]), np.array([8.0, 2.0]))
    assert (owner[:12] == 0).all() and (owner[12:] == 1).all()

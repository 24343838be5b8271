"""Crown heights in the survey: per track from its parallax, the ground-level filter, trees."""

import dataclasses

import numpy as np
import pytest
from builders import sloped_ground_corners, track_trees

import fieldcount.frames.processor as proc
import fieldcount.survey.trees as trees
from fieldcount.config import SurveyConfig
from fieldcount.frames.processor import FramePose, PoseLog, TrackedVideo
from fieldcount.geo.camera import Camera
from fieldcount.geo.frames import LocalFrame
from fieldcount.geo.parallax import GroundParallax
from fieldcount.survey.trees import build_inventory, combined_height, low_crowns, tracks_to_points
from fieldcount.track.tracker import summarise

H = 30.0
R_DOWN = np.diag([1.0, -1.0, -1.0])  # camera x east, y south, looking down


def _flight(objects, frames=120, speed_m=0.25, noise_m=0.01, seed=0, relief=None):
    """A camera flying north at H over ``objects`` ((x, y, crown height, diameter), and
    optionally its own geotag noise, m, and that it is detected only every so many frames);
    each is a track seen in every frame while within 9 m along track. Observations are flat
    geotags on the ground plane (what the processor writes), with noise; ``relief``: each
    object's height in its frames' relief (m, NaN or None: none, the default)."""
    rng = np.random.default_rng(seed)
    tv = TrackedVideo(frame_of_reference=LocalFrame(45.0, 7.0, 100.0))
    for k in range(frames):
        C = np.array([0.0, -15.0 + speed_m * k, H])
        tv.frame_poses.append(FramePose(k, float(k), C, R_DOWN, 0.0))
        rows = []
        for t, (x, y, h, d, *own) in enumerate(objects):
            X = np.array([x, y])
            if abs(y - C[1]) > 9.0 or (len(own) > 1 and k % own[1]):
                continue
            g = C[:2] + (X - C[:2]) * H / (H - h) + rng.normal(0, own[0] if own else noise_m, 2)
            rows.append((t, g, d * H / (H - h)))
        n = len(rows)
        rel = [np.nan if relief is None or relief[r[0]] is None else relief[r[0]] for r in rows]
        tv.add(
            frame=np.full(n, k),
            t_utc=np.full(n, float(k)),
            track_id=np.array([r[0] for r in rows]),
            uv=np.zeros((n, 2)),
            partial=np.zeros(n, bool),
            diameter_m=np.array([r[2] for r in rows]),
            score=np.ones(n),
            ground_enu=np.array([[*r[1], 0.0] for r in rows]).reshape(-1, 3),
            shading_enu=np.zeros((n, 2)),
            relief_m=np.array(rel, float),
        )
    tv.tracks = summarise(tv.frame, tv.track_id, tv.partial, tv.diameter_m, tv.score)
    tv.confirmed = list(tv.tracks.values())
    return tv


def _orchard(rng, gaps=()):
    """Standing crowns (2.5-3.5 m tall, 2.5 m across) on a grid of 5 rows 6 m apart (east) and
    6 places 4 m apart (north), less the places in ``gaps``."""
    return [
        (x, y, float(rng.uniform(2.5, 3.5)), 2.5)
        for x in (-12.0, -6.0, 0.0, 6.0, 12.0)
        for y in (-9.0, -5.0, -1.0, 3.0, 7.0, 11.0)
        if (x, y) not in gaps
    ]


TREES = [
    (-6.0, 5.0, 3.0, 3.0),
    (-2.0, 9.0, 2.5, 2.6),
    (4.0, 4.0, 3.5, 3.2),
    (7.0, 12.0, 2.0, 2.0),
    (2.0, 16.0, 4.0, 3.4),
    (-7.0, 18.0, 2.8, 2.8),
]
GRASS = [(5.0, 9.0, 0.0, 1.2), (-4.0, 14.0, 0.05, 1.0)]


def test_each_track_on_its_own_plane():
    tv = _flight(TREES + GRASS)
    tt = tracks_to_points(tv, SurveyConfig())
    h, sd = tt.heights()
    truth = np.array([o[2] for o in TREES + GRASS])
    np.testing.assert_allclose(h, truth, atol=0.15)
    assert (sd < 0.2).all()
    xy = np.array([o[:2] for o in TREES + GRASS])
    np.testing.assert_allclose(tt.xy_enu, xy, atol=0.06)
    np.testing.assert_allclose(tt.diameter_m, [o[3] for o in TREES + GRASS], atol=0.02)
    # the flat model puts a 3 m crown outward and makes it larger
    flat = tracks_to_points(tv, SurveyConfig(parallax_height=False))
    assert np.isnan(flat.heights()[0]).all()
    assert np.abs(flat.xy_enu - xy).max() > 0.3


def test_ground_level_green_is_dropped_and_counted():
    tv = _flight(TREES + GRASS)
    inv = build_inventory(tv, SurveyConfig(min_observations=3))
    assert inv.count == len(TREES) and inv.low_rejected == len(GRASS)
    np.testing.assert_allclose(np.sort(inv.height_m), np.sort([t[2] for t in TREES]), atol=0.15)
    kept = build_inventory(tv, SurveyConfig(min_observations=3, min_height_m=None))
    assert kept.count == len(TREES) + len(GRASS) and kept.low_rejected == 0


def test_a_flight_without_relief_keeps_every_crown():
    """Every crown at ground level (painted on flat ground): nothing stands, so the filter
    stands aside and every track counts, as with it off; one flight with crowns standing
    among them is judged as ever."""
    painted = [(x, y, 0.0, d) for x, y, _, d in TREES + GRASS]
    inv = build_inventory(_flight(painted), SurveyConfig(min_observations=3))
    assert inv.height_filter_stood_aside and inv.low_rejected == 0
    assert inv.count == len(painted)
    np.testing.assert_allclose(inv.height_m, 0.0, atol=0.15)  # still measured and reported
    judged = build_inventory(_flight(TREES + GRASS), SurveyConfig(min_observations=3))
    assert not judged.height_filter_stood_aside and judged.count == len(TREES)


def test_crowns_stand_where_enough_of_those_whose_heights_tell_do():
    stands, low = np.zeros(100, bool), np.zeros(100, bool)
    stands[:5], low[5:50] = True, True
    assert trees._crowns_stand(stands, low)  # 5 of 50 that tell
    low[50:] = True
    assert not trees._crowns_stand(stands, low)  # 5 of 100: under the share
    assert not trees._crowns_stand(stands[1:], np.zeros(99, bool))  # 4: too few
    # a height too uncertain to tell either way counts on neither side
    h, sd = np.array([0.0, 0.0, 1.0, np.nan]), np.array([0.1, 0.5, 0.1, 0.1])
    assert trees._surely_low(h, sd, 0.4).tolist() == [True, False, False, False]


def test_an_uncertain_height_is_not_dropped():
    tt = tracks_to_points(_flight(TREES + GRASS, noise_m=0.01), SurveyConfig())
    assert low_crowns(tt, SurveyConfig()).sum() == len(GRASS)
    # a camera height that may be 1 m off: alone, nothing is surely below 0.4 m any more
    alone = tracks_to_points(_flight(GRASS, noise_m=0.01), SurveyConfig(), systematic_sd_m=1.0)
    assert not low_crowns(alone, SurveyConfig(), systematic_sd_m=1.0).any()
    # nor among trees of 2-4 m: 1 m patches 2 m below the smallest crown, +-1 m, are not 20
    # times likelier the ground's
    among = tracks_to_points(_flight(TREES + GRASS), SurveyConfig(), systematic_sd_m=1.0)
    assert not low_crowns(among, SurveyConfig(), systematic_sd_m=1.0).any()


def test_a_wide_green_patch_on_the_ground_is_no_tree_even_when_its_fit_is_weak():
    """A 3 m patch seen briefly (a weak fit, sd ~0.5 m) at ground level among 2-4 m crowns: far
    likelier the ground than a crown of its size; a small young tree at 0.6 m is kept."""
    patch = (3.0, 8.0, 0.0, 3.0)
    young = (-3.0, 11.0, 0.6, 0.9)
    tv = _flight(TREES + [patch, young], noise_m=0.12, seed=3)
    tt = tracks_to_points(tv, SurveyConfig())
    h, sd = tt.heights()
    assert np.isnan(h[len(TREES)]) or sd[len(TREES)] > 0.2  # not sure on its own
    low = low_crowns(tt, SurveyConfig())
    assert low[len(TREES)] and not low[len(TREES) + 1] and not low[: len(TREES)].any()


MORE_TREES = [
    (-5.0, 0.0, 3.0, 2.8),
    (5.0, -2.0, 2.6, 2.7),
    (0.0, 2.0, 3.2, 3.0),
    (-1.0, -5.0, 2.2, 2.4),
]


def test_a_candidate_never_shown_to_stand_up_is_dropped_where_nearly_every_tree_is():
    """Ten crowns seen over 9 m of flight each, and a candidate past the flight's end, 13 m
    from any tree, seen in its last four frames only (too few angles for a height; whatever
    its true height): dropped where the flight's trees have heights; kept where the rule is
    off or where heights mostly fail; and such a candidate next to the trees (5 m: a tree at
    the coverage's edge) is kept."""
    far = (14.0, 23.0, 2.5, 2.5)
    near = (-4.0, 22.0, 2.5, 2.5)
    tv = _flight(TREES + MORE_TREES + [far])
    h = tracks_to_points(tv, SurveyConfig()).heights()[0]
    assert np.isfinite(h[:-1]).all() and np.isnan(h[-1])
    n = len(TREES) + len(MORE_TREES)
    inv = build_inventory(tv, SurveyConfig(min_observations=3, heightless_share=0.9))
    assert inv.count == n and inv.heightless_dropped == 1
    kept = build_inventory(tv, SurveyConfig(min_observations=3, heightless_share=1.0))
    assert kept.count == n + 1 and kept.heightless_dropped == 0
    flat = build_inventory(tv, SurveyConfig(min_observations=3, parallax_height=False))
    assert flat.count == n + 1
    beside = _flight(TREES + MORE_TREES + [near])
    assert np.isnan(tracks_to_points(beside, SurveyConfig()).heights()[0][-1])
    inv2 = build_inventory(beside, SurveyConfig(min_observations=3, heightless_share=0.9))
    assert inv2.count == n + 1 and inv2.heightless_dropped == 0
    # an edge row the coverage cuts through: none has a height, each a tree's spacing from
    # the next: kept
    row = [(10.0, 23.0, 2.5, 2.5), (14.0, 23.0, 2.5, 2.5), (18.0, 23.0, 2.5, 2.5)]
    edge = build_inventory(
        _flight(TREES + MORE_TREES + row), SurveyConfig(min_observations=3, heightless_share=0.7)
    )
    assert edge.count == n + 3 and edge.heightless_dropped == 0
    # three of seven without a height: the flight's heights are not good enough to judge by
    few = _flight(TREES[:4] + [far, (-3.0, 23.0, 3.0, 3.0), (20.0, 23.0, 2.5, 2.5)])
    inv_few = build_inventory(few, SurveyConfig(min_observations=3, heightless_share=0.9))
    assert inv_few.count == 7 and inv_few.heightless_dropped == 0


def test_green_away_from_every_standing_tree_is_dropped_unless_it_stands():
    """A cover crop beside the orchard, seen at the flight's end from too few angles for a
    height (four patches 3 m apart, 28-38 m from the trees: the heightless rule keeps them,
    each is beside another): dropped where the orchard's trees stand; a tree out there that is
    shown standing is kept; with the height filter off, or where few trees stand, all are
    kept."""
    cover = [(x, 23.0, 0.1, 1.5) for x in (34.0, 37.0, 40.0, 43.0)]
    lone_tree = (64.0, -5.0, 3.0, 3.0)
    tv = _flight(TREES + MORE_TREES + cover + [lone_tree])
    n = len(TREES) + len(MORE_TREES)
    cfg = SurveyConfig(min_observations=3)
    h = tracks_to_points(tv, cfg).heights()[0]
    assert np.isnan(h[n : n + len(cover)]).all() and abs(h[-1] - 3.0) < 0.2
    inv = build_inventory(tv, cfg)
    assert inv.count == n + 1 and inv.outside_dropped == len(cover)
    assert inv.heightless_dropped == 0 and inv.low_rejected == 0
    for off_m in (None, 0.0):  # the filter off, or a threshold of 0: every track counts
        off = build_inventory(tv, SurveyConfig(min_observations=3, min_height_m=off_m))
        assert off.count == n + len(cover) + 1 and off.outside_dropped == 0
    # four standing trees (fewer than the flight's height prior needs): nothing judged so
    few = build_inventory(_flight(TREES[:4] + cover), cfg)
    assert few.count == 4 + len(cover) and few.outside_dropped == 0
    # the best-seen crowns without a height (geotags too noisy for one: poor poses), only the
    # six shorter-seen ones standing: the flight's heights do not work, nothing judged so
    poor = [(x, y, hh, d, 2.0) for x, y, hh, d in MORE_TREES] + [
        (x + 20.0, y, hh, d, 2.0) for x, y, hh, d in TREES + MORE_TREES
    ]
    blurred = build_inventory(_flight(TREES + poor + cover), cfg)
    assert blurred.outside_dropped == 0
    # the same patches beside the orchard's edge (a row spacing out) are kept: they may be
    # an edge row the coverage cuts through
    beside = [(x, 23.0, 0.1, 1.5) for x in (-6.0, -3.0, 0.0, 3.0)]
    edge = build_inventory(_flight(TREES + MORE_TREES + beside), cfg)
    assert edge.count == n + len(beside) and edge.outside_dropped == 0
    # a block of young trees as far out, at 0.5 m +- 0.3 (a camera height error of 0.3 m):
    # not shown standing, but above the threshold: kept, while the cover still goes
    young = [(x, 5.0, 0.5, 0.9) for x in (34.0, 37.0, 40.0)]
    inv_y = build_inventory(
        _flight(TREES + MORE_TREES + cover + young), cfg, height_systematic_sd_m=0.3
    )
    assert inv_y.count == n + len(young) and inv_y.outside_dropped == len(cover)


def test_green_off_the_standing_trees_grid_is_dropped_unless_it_stands():
    """An orchard on a grid (rows 6 m apart, trees 4 m) with two green patches between the rows
    and a tree at the place of a missing one, geotagged so noisily (2 m, 0.5 m) that none gets
    a height and the patches' weak fits cannot call them ground-level: the patches are
    dropped, the tree at its grid place is kept; trees moved at random make no grid to judge
    by, and everything is kept."""
    rng = np.random.default_rng(1)
    missing = (6.0, 3.0)
    grid = _orchard(rng, [missing])
    patches = [(-3.0, 0.0, 0.1, 1.5, 2.0), (9.0, 5.0, 0.1, 1.5, 2.0)]
    at_place = (*missing, 3.0, 2.5, 0.5)
    tv = _flight(grid + patches + [at_place])
    cfg = SurveyConfig(min_observations=3)
    h = tracks_to_points(tv, cfg).heights()[0]
    assert np.isfinite(h[: len(grid)]).all() and np.isnan(h[len(grid) :]).all()
    inv = build_inventory(tv, cfg)
    assert inv.count == len(grid) + 1 and inv.outside_dropped == len(patches)
    assert inv.heightless_dropped == 0 and inv.low_rejected == 0
    # the trees moved at random by up to a third of the spacing: no grid, nothing dropped
    moved = [(x + rng.uniform(-2, 2), y + rng.uniform(-1.3, 1.3), hh, d) for x, y, hh, d in grid]
    inv2 = build_inventory(_flight(moved + patches + [at_place]), cfg)
    assert inv2.outside_dropped == 0 and inv2.count == len(grid) + len(patches) + 1


def test_green_at_a_grid_place_beyond_the_orchard_is_dropped_but_an_edge_row_is_not():
    """The lattice of the standing trees goes on past the orchard: a weed clump two places past
    a row's last tree, or one in a phantom row beside the orchard, falls on one of its places
    (noisy geotags, no height). Both are dropped (the one past the row's end by this rule:
    it stands at a place of the grid and kept before it; the other by whichever rule comes
    first); a row of four trees beside the orchard that got no height (an edge row the coverage
    cut) stands in a line and is kept, and so is a tree without a height one place past a row's
    end (a row's last tree seen badly)."""
    rng = np.random.default_rng(2)
    grid = _orchard(rng)
    weeds = [(0.0, 19.0, 0.1, 1.2, 0.3), (18.0, 3.0, 0.1, 1.2, 0.3)]
    edge_row = [(-18.0, y, 3.0, 2.5, 0.5) for y in (-9.0, -5.0, -1.0, 3.0)]
    row_end = (6.0, 15.0, 3.0, 2.5, 0.5)
    tv = _flight(grid + weeds + edge_row + [row_end])
    cfg = SurveyConfig(min_observations=3)
    h = tracks_to_points(tv, cfg).heights()[0]
    assert np.isfinite(h[: len(grid)]).all() and np.isnan(h[len(grid) :]).all()
    inv = build_inventory(tv, cfg)
    assert inv.outside_dropped >= 1
    assert inv.count == len(grid) + len(edge_row) + 1
    kept = inv.xy_enu
    for x, y, *_ in weeds:
        assert np.linalg.norm(kept - [x, y], axis=1).min() > 2.0
    for x, y, *_ in [*edge_row, row_end]:
        assert np.linalg.norm(kept - [x, y], axis=1).min() < 1.5


def test_a_line_beyond_the_rows_counts_only_where_it_is_seen_as_often_as_trees():
    """Beside the orchard on either side, a line of four things without a height at places of
    its grid: on one side trees (an edge row the coverage cut), detected in every frame that
    shows them, kept; on the other, patches of cover the detector finds in one frame in six,
    dropped (placed on the crowns' plane, as a track without a height is, they fall on the
    places 6 m out). Past a row's last tree, such a patch is dropped too, and a tree detected
    in every frame is kept, and so is a small tree there that the detector finds as seldom as
    the patches but that its frames' relief reads standing. Without the camera to tell which
    frames showed them, the patches are kept as before."""
    rng = np.random.default_rng(2)
    grid = _orchard(rng)
    edge_row = [(-18.0, y, 3.0, 2.5, 0.5) for y in (-9.0, -5.0, -1.0, 3.0)]
    patches = [(19.8, y, 0.1, 1.2, 0.5, 6) for y in (-9.0, -5.0, -1.0, 3.0)]
    row_end = (6.0, 15.0, 3.0, 2.5, 0.5)
    patch_end = (0.0, 15.0, 0.1, 1.2, 0.5, 6)
    small = (-6.0, 15.0, 1.0, 0.9, 0.5, 6)
    objects = grid + edge_row + patches + [row_end, patch_end, small]
    relief = [None] * (len(objects) - 1) + [0.8]
    cfg = SurveyConfig(min_observations=3)
    tv = _flight(objects, relief=relief)
    assert np.isnan(tracks_to_points(tv, cfg).heights()[0][len(grid) :]).all()
    blind = build_inventory(tv, cfg).count
    tv.camera = Camera(1280, 720, 900.0, 900.0, 639.5, 359.5)
    inv = build_inventory(tv, cfg)
    assert inv.count == len(grid) + len(edge_row) + 2 == blind - len(patches) - 1
    for x, y, *_ in [*edge_row, row_end, small]:
        assert np.linalg.norm(inv.xy_enu - [x, y], axis=1).min() < 1.5
    for x, y in [(18.0, p[1]) for p in patches] + [patch_end[:2]]:  # their places
        assert np.linalg.norm(inv.xy_enu - [x, y], axis=1).min() > 2.0


def test_off_the_grid_a_height_above_the_threshold_is_not_enough():
    """Between the rows of a grid of standing trees, a clump fitted at 0.6 +- 0.3 m (above the
    0.4 m threshold, not shown standing) is dropped; the same fit at a place of the grid (a young
    replant where a tree is missing) is kept, and so is a crown shown standing between the
    rows (1.5 +- 0.2 m)."""
    rng = np.random.default_rng(6)
    missing = (6.0, 3.0)
    grid = _orchard(rng, [missing])
    between = (-3.0, 1.0, 0.7, 1.0, 0.15)
    replant = (*missing, 0.7, 1.0, 0.15)
    standing_between = (3.0, -3.0, 1.5, 1.5, 0.05)
    tv = _flight(grid + [between, replant, standing_between])
    cfg = SurveyConfig(min_observations=3)
    h, sd = tracks_to_points(tv, cfg).heights()
    n = len(grid)
    assert h[n] > 0.4 and h[n] - 2 * sd[n] < 0.4  # above the threshold, not shown standing
    assert h[n + 2] - 2 * sd[n + 2] > 0.4
    inv = build_inventory(tv, cfg)
    assert inv.count == n + 2 and inv.outside_dropped == 1
    assert np.linalg.norm(inv.xy_enu - between[:2], axis=1).min() > 1.5
    for x, y, *_ in (replant, standing_between):
        assert np.linalg.norm(inv.xy_enu - [x, y], axis=1).min() < 0.5


def test_a_piece_of_a_standing_crown_is_not_a_tree():
    """The detector cut a crown in two for the whole pass (the crown and green ground beside
    it): a second track 1.1 m from a 2.5 m crown's centre, seen in the same frames (so the merge
    keeps it apart) and never shown standing, is dropped as a piece of that crown; one 1.1 m
    from another crown's centre that measures a height above the threshold is kept."""
    rng = np.random.default_rng(4)
    grid = _orchard(rng)
    piece = (1.1, 3.0, 0.1, 1.0, 0.5)
    standing = (-6.0 + 1.1, -5.0, 0.8, 1.0)
    tv = _flight(grid + [piece, standing])
    cfg = SurveyConfig(min_observations=3)
    h = tracks_to_points(tv, cfg).heights()[0]
    assert np.isnan(h[len(grid)]) and h[len(grid) + 1] > 0.6
    inv = build_inventory(tv, cfg)
    assert inv.pieces_dropped == 1 and inv.count == len(grid) + 1
    assert np.linalg.norm(inv.xy_enu - standing[:2], axis=1).min() < 0.3
    # with the height filter off every track counts
    assert (
        build_inventory(tv, SurveyConfig(min_observations=3, min_height_m=0.0)).count
        == len(grid) + 2
    )


def test_relief_heights_are_the_readings_scaled_to_the_sure_fits():
    """The relief reads the sure crowns at 0.7 of their fitted heights: every reading is
    divided by that, with the scaled readings' spread about the fits as the deviation (at
    least RELIEF_MIN_SD_M); too few readings of a track, or too few sure crowns to scale by,
    give none."""
    rng = np.random.default_rng(2)
    fit = rng.uniform(2.0, 4.0, 40)
    relief = 0.7 * fit + rng.normal(0.0, 0.1, 40)
    frames = np.full(40, 10)
    frames[-1] = trees.RELIEF_MIN_OBSERVATIONS - 1
    sure = np.ones(40, bool)
    sure[-5:] = False
    h, sd = trees.relief_heights(relief, frames, np.where(sure, fit, np.nan), sure)
    assert np.isnan(h[-1]) and np.isfinite(h[:-1]).all()
    assert abs(np.median(h[:-5] / fit[:-5]) - 1.0) < 0.01
    assert abs(h[-3] - relief[-3] / 0.7) < 0.05
    assert trees.RELIEF_MIN_SD_M <= sd < 0.3
    few = np.zeros(40, bool)
    few[: trees.MIN_HEIGHT_POPULATION - 1] = True
    assert np.isnan(trees.relief_heights(relief, frames, fit, few)[0]).all()


def test_a_crown_without_a_sure_fit_is_placed_at_the_height_its_relief_reads():
    """A 6 m tree among 3 m ones, its geotags too noisy for a sure fit of its own: the
    flight's crowns would put it on a 3 m plane, about a metre inward of where it stands
    (it is 12 m off the track); its frames' relief reads it (at the 0.7 of their heights that
    the relief reads the others at) and places it on its own."""
    rng = np.random.default_rng(5)
    grid = _orchard(rng)
    tall = (12.0, 3.0, 6.0, 2.5, 0.6)
    objects = grid + [tall]
    relief = [0.7 * o[2] for o in objects]
    cfg = SurveyConfig(min_observations=3)
    tt = tracks_to_points(_flight(objects, relief=relief), cfg)
    assert np.isnan(tt.heights()[0][-1])  # no sure fit of its own
    assert np.linalg.norm(tt.xy_enu[-1] - tall[:2]) < 0.45
    without = tracks_to_points(_flight(objects), cfg)
    assert np.linalg.norm(without.xy_enu[-1] - tall[:2]) > 1.0


def test_a_standing_piece_of_a_crown_at_its_place_and_height_is_not_a_tree():
    """The detector cut a crown in two for the whole pass and both pieces read its height: a
    second track 1.1 m from a 2.5 m, 3 m tall crown's centre, seen in the same frames (so
    neither the merge nor the lattice pass joins them), shown standing at 3 m, is dropped as a
    piece; one at the same place and distance shown standing at 0.8 m is another thing, kept."""
    rng = np.random.default_rng(4)
    grid = [(x, y, 3.0, d) for x, y, _, d in _orchard(rng)]
    piece = (0.0, -1.0 + 1.1, 3.0, 1.0)
    lower = (-6.0 + 1.1, -5.0, 0.8, 1.0)
    cfg = SurveyConfig(min_observations=3)
    tv = _flight(grid + [piece, lower])
    h, sd = tracks_to_points(tv, cfg).heights()
    assert (h[len(grid) :] - 2.0 * sd[len(grid) :] > cfg.min_height_m).all()
    inv = build_inventory(tv, cfg)
    assert inv.pieces_dropped == 1 and inv.count == len(grid) + 1
    assert np.linalg.norm(inv.xy_enu - piece[:2], axis=1).min() > 1.0
    assert np.linalg.norm(inv.xy_enu - lower[:2], axis=1).min() < 0.3


def test_a_standing_piece_between_two_crowns_of_a_row_is_not_a_tree():
    """The relief shows the cover between two crowns of a row standing at their height (the
    flow follows the crowns over the gap): a track 1.6 m from one 2.5 m crown's centre, off
    the planting grid, shown standing, overlapping that crown's disc, is dropped as a piece of
    it; a crown shown standing off the grid that overlaps none is kept; without a grid to judge
    by nothing is dropped."""
    rng = np.random.default_rng(8)
    grid = _orchard(rng)
    bridge = (0.0, 0.6, 2.8, 1.5)  # between (0, -1) and (0, 3)
    apart = (3.0, -3.0, 1.5, 1.5)  # between the rows, 3.6 m from the nearest crown
    tv = _flight(grid + [bridge, apart])
    cfg = SurveyConfig(min_observations=3)
    h, sd = tracks_to_points(tv, cfg).heights()
    assert (h[len(grid) :] - 2 * sd[len(grid) :] > 0.4).all()  # both shown standing
    inv = build_inventory(tv, cfg)
    assert inv.pieces_dropped == 1 and inv.count == len(grid) + 1
    assert np.linalg.norm(inv.xy_enu - bridge[:2], axis=1).min() > 1.0
    assert np.linalg.norm(inv.xy_enu - apart[:2], axis=1).min() < 0.3
    # trees at random places make no grid: the bridge is kept
    moved = [(x + rng.uniform(-2, 2), y + rng.uniform(-1.3, 1.3), hh, d) for x, y, hh, d in grid]
    loose = build_inventory(_flight(moved + [bridge, apart]), cfg)
    assert loose.pieces_dropped == 0


def test_green_that_the_relief_reads_on_the_ground_is_dropped_whatever_its_fit():
    """A cover blob at the place of a missing tree, geotagged so noisily that it gets no height
    (kept by every other rule: it stands at a place of the grid), and one whose wandering
    outline fits a false 1.7 m: where their frames' relief reads them at 0.0 m they are
    dropped as ground-level green; a tree that the relief reads standing is kept, and so is
    everything where there is no relief."""
    rng = np.random.default_rng(9)
    missing = [(6.0, 3.0), (-6.0, -5.0)]
    grid = _orchard(rng, missing)
    blob = (*missing[0], 0.1, 1.5, 0.5)
    false_fit = (*missing[1], 1.7, 1.5)
    n = len(grid)
    relief = [0.6 * h for _, _, h, _ in grid] + [0.0, 0.0]
    cfg = SurveyConfig(min_observations=3)
    without = build_inventory(_flight(grid + [blob, false_fit]), cfg)
    assert without.count == n + 2
    inv = build_inventory(_flight(grid + [blob, false_fit], relief=relief), cfg)
    assert inv.count == n and inv.ground_level_dropped == 2
    assert np.sort(inv.height_m) == pytest.approx(np.sort([g[2] for g in grid]), abs=0.15)
    # every tree's relief reads it at ground level on a flight whose crowns fit standing: the
    # relief, not the fit, decides (a relief that read real crowns flat would drop them too)
    assert build_inventory(_flight(grid, relief=[0.0] * n), cfg).count == 0


def _relief_tracks(relief_m: list[float], relief_frames: list[int]) -> trees.TrackTrees:
    """Tracks at the origin, 50 observations each, with these relief medians and counts."""
    return track_trees(len(relief_m), relief_m=relief_m, relief_frames=relief_frames)


def test_a_tree_s_group_is_flat_only_where_every_track_that_tells_is():
    """One pass of a tree read standing in the relief and another read flat (the cover beside
    it, merged with it): the tree stands; a track with too few relief readings does not tell."""
    tt = _relief_tracks(
        [1.2, 0.1, 0.0, 0.05, 1.5], [40, 60, 50, 30, trees.RELIEF_MIN_OBSERVATIONS - 1]
    )
    members = [np.array([0, 1]), np.array([2, 3]), np.array([2, 4]), np.array([4])]
    cfg = SurveyConfig()
    flat = trees._flat_in_relief(tt, members, np.ones(4, bool), cfg)
    assert flat.tolist() == [False, True, True, False]
    off = trees._flat_in_relief(tt, members, np.ones(4, bool), SurveyConfig(min_height_m=None))
    assert not off.any()


def test_a_place_of_the_grid_holds_one_tree_however_many_pieces_the_detector_made():
    """Two missing places of a standing grid: at one, a small crown (0.8 m tall) cut into two
    blobs a metre apart for the whole pass (seen in the same frames, so neither the merge nor
    the lattice pass joins them; neither gets a height) counts once; at the other, a single
    tree without a height is kept."""
    rng = np.random.default_rng(7)
    gaps = [(6.0, 3.0), (-6.0, -5.0)]
    grid = _orchard(rng, gaps)
    halves = [(6.0, 2.5, 0.8, 0.8, 0.5), (6.0, 3.5, 0.8, 0.8, 0.5)]
    single = (-6.0, -5.0, 0.8, 0.8, 0.5)
    tv = _flight(grid + halves + [single])
    cfg = SurveyConfig(min_observations=3)
    h = tracks_to_points(tv, cfg).heights()[0]
    assert np.isnan(h[len(grid) :]).all()
    inv = build_inventory(tv, cfg)
    assert inv.pieces_dropped == 1 and inv.count == len(grid) + 2
    for x, y in gaps:
        assert (np.linalg.norm(inv.xy_enu - [x, y], axis=1) < 1.2).sum() == 1


def test_what_is_not_shown_standing_at_a_standing_crown_s_place_is_a_piece_of_it():
    """A small piece (0.8 m, no height) 1.2 m from a 1.8 m crown's centre, beyond half its
    diameter but at its place of the grid, for the whole pass: a piece of that crown, dropped;
    the same piece at an empty place of the grid is kept."""
    rng = np.random.default_rng(11)
    gap = (6.0, 3.0)
    grid = [(x, y, h, 1.8) for x, y, h, _ in _orchard(rng, [gap])]
    beside = (0.0, -1.0 + 1.2, 1.5, 0.8, 0.6)  # 1.2 m north of the crown at (0, -1)
    at_gap = (gap[0], gap[1] + 0.2, 1.5, 0.8, 0.6)
    cfg = SurveyConfig(min_observations=3)
    h = tracks_to_points(_flight(grid + [beside, at_gap]), cfg).heights()[0]
    assert np.isnan(h[len(grid) :]).all()
    inv = build_inventory(_flight(grid + [beside, at_gap]), cfg)
    assert inv.pieces_dropped == 1 and inv.count == len(grid) + 1
    assert np.linalg.norm(inv.xy_enu - beside[:2], axis=1).min() > 1.0
    assert np.linalg.norm(inv.xy_enu - at_gap[:2], axis=1).min() < 0.3


def test_an_intermittent_track_counts_where_its_relief_reads_it_standing():
    """Two intermittent tracks without a parallax fit (geotagged too noisily): one at an empty
    place that its frames' relief reads 0.8 m up counts; one read at 0.1 m, or with fewer
    than RELIEF_MIN_OBSERVATIONS readings, does not; without a relief neither does."""
    rng = np.random.default_rng(12)
    gaps = [(6.0, 3.0), (-6.0, -5.0)]
    grid = _orchard(rng, gaps)
    n = len(grid)
    small = (*gaps[0], 1.3, 0.9, 0.6)
    weed = (*gaps[1], 0.1, 0.9, 0.6)

    def flight(relief):
        tv = _flight(grid + [small, weed], relief=relief)
        tv.intermittent = [tv.confirmed[n], tv.confirmed[n + 1]]
        tv.confirmed = tv.confirmed[:n]
        return tv

    cfg = SurveyConfig(min_observations=3)
    crowns = [0.6 * h for _, _, h, _ in grid]
    tv = flight(crowns + [0.8, 0.1])
    h = tracks_to_points(tv, cfg, tracks=tv.confirmed + tv.intermittent).heights()[0]
    assert np.isnan(h[n:]).all()  # neither has a height of its own
    inv = build_inventory(tv, cfg)
    assert inv.count == n + 1 and tv.intermittent[0].track_id in inv.tree_of_track
    assert build_inventory(flight(crowns + [None, None]), cfg).count == n
    tt = _relief_tracks([0.8, 0.8, 0.1], [40, trees.RELIEF_MIN_OBSERVATIONS - 1, 40])
    assert trees._stand_in_relief(tt, 0.4).tolist() == [True, False, False]


def test_a_candidate_without_a_height_is_judged_on_its_loose_fits():
    """Among 30 trees of 2-3 m, candidates with no determined height are judged on their
    tracks' loose fits: a patch fitted at 0.1 +- 0.9 m (a green patch seen in 60 frames) is
    likelier the ground's and is dropped; one at 1.6 +- 0.9 m, and one too loose to tell
    (0.2 +- 2.5 m), are kept; without the fits (``fit_m`` None) none of them is judged."""
    rng = np.random.default_rng(4)
    d_old = rng.uniform(2.0, 3.4, 30)
    h = np.r_[0.9 * d_old + rng.normal(0, 0.2, 30), np.nan, np.nan, np.nan]
    sd = np.r_[np.full(30, 0.1), np.nan, np.nan, np.nan]
    fit = np.column_stack([np.r_[h[:30], 0.1, 1.6, 0.2], np.r_[sd[:30], 0.9, 0.9, 2.5]])
    diameter = np.r_[d_old, 2.5, 2.5, 2.5]
    candidate = np.ones(len(h), bool)
    height = np.column_stack([h, sd])
    got = trees._ground_level_trees(height, diameter, candidate, SurveyConfig(), fit)
    assert got.tolist() == [False] * 30 + [True, False, False]
    assert not trees._ground_level_trees(height, diameter, candidate, SurveyConfig()).any()


def test_intermittent_tracks_of_one_crown_stand_together():
    """A 2 m crown at a missing place of the grid seen only as two intermittent tracks, each
    too uncertain alone to show it standing (fit minus two deviations below 0.4 m), is kept
    on their fits combined; a ground-level patch seen the same way is not."""
    rng = np.random.default_rng(7)
    gaps = [(6.0, 3.0), (-6.0, -5.0)]
    grid = _orchard(rng, gaps)
    small = [(6.0, 3.0, 2.0, 1.0, 0.5), (6.2, 3.1, 2.0, 1.0, 0.5)]
    weed = [(-6.0, -5.0, 0.0, 1.0, 0.5), (-5.8, -5.1, 0.0, 1.0, 0.5)]
    tv = _flight(grid + small + weed)
    n = len(grid)
    tv.intermittent, tv.confirmed = tv.confirmed[n:], tv.confirmed[:n]
    cfg = SurveyConfig(min_observations=3)
    tt = tracks_to_points(tv, cfg, tracks=tv.confirmed + tv.intermittent)
    alone = tt.fit_height_m[n:] - 2.0 * tt.fit_height_sd_m[n:]
    assert (alone < cfg.min_height_m).all()
    inv = build_inventory(tv, cfg)
    assert inv.count == n + 1
    kept = [s.track_id in inv.tree_of_track for s in tv.intermittent]
    assert kept == [True, True, False, False]


def test_beyond_rows_keeps_lines_and_the_places_next_to_a_row():
    # rows 1-2 of standing points at places 1-5; a row 3 outside with a line at 2, 3, 5 and a
    # lone point at 9; row 1's place 6 (one past its end) and 8 (three past, 7 empty); row 2's
    # places 6 and 7 (a row thinning out at the coverage's edge: 7 joined to it through 6)
    row = np.array([1] * 5 + [2] * 5 + [3, 3, 3, 3, 1, 1, 2, 2])
    pos = np.array([1, 2, 3, 4, 5] * 2 + [2, 3, 5, 9, 6, 8, 6, 7])
    stands = np.array([True] * 10 + [False] * 8)
    out = trees._beyond_rows(row, pos, stands, np.ones(18, bool), rows=2)
    assert not out[:10].any()  # the orchard itself
    assert list(out[10:]) == [False, False, False, True, False, True, False, False]
    # the same line and chain, off the grid (their points not on_grid): nothing keeps them
    on = np.ones(18, bool)
    on[[10, 11, 12, 16]] = False
    off = trees._beyond_rows(row, pos, stands, on, rows=2)
    assert off[10:13].all() and off[17] and not off[16]


def test_an_intermittent_track_counts_where_its_parallax_shows_it_standing():
    """The seen-rate rule's dropped tracks: a 3 m crown among them is counted, a patch of
    grass is not, and with the height filter off neither is."""
    tv = _flight(TREES + GRASS)
    crown, grass = tv.confirmed[0], tv.confirmed[len(TREES)]
    tv.intermittent = [crown, grass]
    tv.confirmed = [s for s in tv.confirmed if s not in tv.intermittent]
    inv = build_inventory(tv, SurveyConfig(min_observations=3))
    assert inv.count == len(TREES) and crown.track_id in inv.tree_of_track
    assert grass.track_id not in inv.tree_of_track
    off = build_inventory(tv, SurveyConfig(min_observations=3, min_height_m=None))
    assert crown.track_id not in off.tree_of_track and off.count == len(TREES) + len(GRASS) - 2


def test_a_tree_its_passes_together_put_on_the_ground_is_dropped():
    """Combined over its passes, a weed clump at 0.1 +- 0.2 m is likelier the ground's than a
    1 m crown's among 30 trees of 2.5-4 m and young ones at 0.8 m; a young tree measured at
    0.5 +- 0.15 m and a height too uncertain to tell (0.2 +- 0.8 m) are kept; off with the
    filter."""
    rng = np.random.default_rng(4)
    d_old = rng.uniform(2.0, 3.4, 30)
    h = np.r_[0.9 * d_old + rng.normal(0, 0.2, 30), np.full(6, 0.8), 0.1, 0.5, 0.2, np.nan]
    sd = np.r_[np.full(36, 0.1), 0.2, 0.15, 0.8, np.nan]
    diameter = np.r_[d_old, np.full(6, 0.9), 1.0, 0.9, 1.0, 1.0]
    candidate = np.ones(len(h), bool)
    height = np.column_stack([h, sd])
    got = trees._ground_level_trees(height, diameter, candidate, SurveyConfig())
    assert got.tolist() == [False] * 36 + [True, False, False, False]
    not_candidate = candidate.copy()
    not_candidate[36] = False
    assert not trees._ground_level_trees(height, diameter, not_candidate, SurveyConfig()).any()
    for off in (SurveyConfig(min_height_m=None), SurveyConfig(parallax_height=False)):
        assert not trees._ground_level_trees(height, diameter, candidate, off).any()


def test_combined_height():
    h, sd = combined_height(np.array([2.0, 3.0, np.nan]), np.array([0.1, 0.1, np.nan]))
    assert h == 2.5 and 0.05 <= sd <= 0.1
    assert np.isnan(combined_height(np.array([np.nan]), np.array([np.nan]))[0])


def test_ground_reference_cancels_a_camera_height_error():
    """The camera reports 1.5 m less height than it has: every crown reads 1.5 m low, and so do
    the ground's corners; against them the crowns come out right."""
    dH = -1.5
    tv = _flight(TREES, seed=2)
    # the same flight as its processor would geotag it with the wrong height
    rng = np.random.default_rng(5)
    ground = GroundParallax()
    corners = np.column_stack([rng.uniform(-12, 12, 400), rng.uniform(-25, 35, 400)])
    for p in tv.frame_poses:
        C = p.C_enu
        vis = np.abs(corners[:, 1] - C[1]) < 6
        g = C[:2] + (corners[vis] - C[:2]) * (H + dH) / H
        ground.add(p.frame, np.flatnonzero(vis), g, C[:2], H + dH)
    t = tv.table()
    C = np.array([tv.frame_poses[f].C_enu for f in t.frame])
    g = t.ground_enu.copy()
    g[:, :2] = C[:, :2] + (g[:, :2] - C[:, :2]) * (H + dH) / H
    tv._chunks = [type(t)(**{**t.__dict__, "ground_enu": g})]
    tv.frame_poses = PoseLog(
        FramePose(p.frame, p.t_utc, p.C_enu + [0, 0, dH], R_DOWN, 0.0) for p in tv.frame_poses
    )
    off = tracks_to_points(tv, SurveyConfig()).heights()[0]
    np.testing.assert_allclose(off, np.array([o[2] for o in TREES]) + dH, atol=0.2)
    tv.ground_reference = ground.reference()
    assert len(tv.ground_reference) > 100
    on = tracks_to_points(tv, SurveyConfig()).heights()[0]
    np.testing.assert_allclose(on, [o[2] for o in TREES], atol=0.2)


def test_read_a_window_at_a_time_gives_the_same_trees(monkeypatch):
    """A long flight's tracks are read a window of frames at a time, twice: the same points,
    heights and planes as all at once (an undetermined track still borrows a determined
    crown's height from another window)."""
    tv = _flight(TREES + GRASS, frames=160)
    whole = tracks_to_points(tv, SurveyConfig())
    monkeypatch.setattr(proc, "WINDOW_FRAMES", 3)  # tracks start on nearly every frame here
    monkeypatch.setattr(trees, "KEEP_WINDOWS_ROWS", 0)
    parts = tracks_to_points(tv, SurveyConfig())
    assert len(list(tv.track_windows(*proc.track_spans(tv)))) > 1
    for f in dataclasses.fields(whole):
        a, b = getattr(whole, f.name), getattr(parts, f.name)
        if isinstance(a, list):
            assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True)), f.name
        else:
            np.testing.assert_array_equal(a, b, err_msg=f.name)


def test_a_flight_without_tracks_has_no_trees():
    inv = build_inventory(
        TrackedVideo(frame_of_reference=LocalFrame(45.0, 7.0, 100.0)), SurveyConfig()
    )
    assert inv.count == 0 and inv.heightless_dropped == 0 and inv.tree_of_track == {}


def _corner_reference(slope: float, dH: float, seed: int):
    return sloped_ground_corners(slope, dH, seed)[1]


def test_the_ground_beside_each_crown_follows_a_slope_and_not_the_noise():
    """On a slope the ground beside each crown is its own (the local planes, where the whole
    view's ground is up to a metre off); on flat ground the whole view's level, within a few
    centimetres."""
    rng = np.random.default_rng(2)
    xy = np.column_stack([rng.uniform(-12, 12, 60), rng.uniform(20, 80, 60)])
    first = (xy[:, 1] / 0.25 - 20).astype(int)
    last = first + 40
    slope_ref = _corner_reference(0.08, -1.0, 3)
    g, sd = trees._ground_beside(slope_ref, first, last, xy)
    np.testing.assert_allclose(g, 0.08 * xy[:, 0] - 1.0, atol=0.1)
    assert np.isfinite(sd).all() and (sd < 0.1).all()
    whole, _ = slope_ref.at(first, last)
    assert np.abs(whole - (0.08 * xy[:, 0] - 1.0)).max() > 0.6
    flat_ref = _corner_reference(0.0, -1.0, 4)
    g, _ = trees._ground_beside(flat_ref, first, last, xy)
    assert np.abs(g + 1.0).max() < 0.05

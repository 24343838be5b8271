import numpy as np

from fieldcount.config import SurveyConfig
from fieldcount.survey import TrackTrees, merge_tracks


def tracks(xy, frames):
    n = len(xy)
    return TrackTrees(
        np.arange(1, n + 1),
        np.asarray(xy, float),
        np.zeros(n),
        np.full(n, 2.0),
        np.full(n, 10),
        [np.asarray(f) for f in frames],
    )


def groups(labels):
    return len(set(labels.tolist()))


def test_two_passes_of_one_tree_merge_and_neighbours_do_not():
    # a row at 4 m spacing seen on two passes with a 0.6 m GNSS shift between them
    row = [[4.0 * i, 0.0] for i in range(10)]
    second = [[x + 0.6, y - 0.2] for x, y in row]
    t = tracks(row + second, [range(0, 50)] * 10 + [range(200, 250)] * 10)
    labels, radius = merge_tracks(t, SurveyConfig())
    assert groups(labels) == 10
    assert 1.0 <= radius <= 2.0
    for i in range(10):
        assert labels[i] == labels[10 + i]


def test_co_visible_tracks_are_different_trees_unless_one_crown():
    cfg = SurveyConfig(merge_radius_m=1.5)
    apart = tracks([[0.0, 0.0], [1.2, 0.0]], [range(0, 10), range(5, 15)])
    assert groups(merge_tracks(apart, cfg)[0]) == 2  # seen together, 1.2 m apart: two trees
    split = tracks([[0.0, 0.0], [0.3, 0.0]], [range(0, 10), range(5, 15)])
    assert groups(merge_tracks(split, cfg)[0]) == 1  # one crown detected twice for a while
    later = tracks([[0.0, 0.0], [1.2, 0.0]], [range(0, 10), range(100, 110)])
    assert groups(merge_tracks(later, cfg)[0]) == 1  # not co-visible, within the radius


def _orchard_tracks(shift=(1.3, 0.0), overlap=3, extra=()):
    """Four rows of 8 trees (4 m x 6 m) seen on pass A; the first row again on pass B, moved by
    a GNSS jump larger than the merge radius; ``extra`` tracks appended as (xy, frames)."""
    xy, frames = [], []
    for r in range(4):
        for p in range(8):
            xy.append([4.0 * p, 6.0 * r])
            frames.append(range(100 * r, 100 * r + 60))
    for p in range(8):
        xy.append([4.0 * p + shift[0], shift[1]])
        frames.append(range(57 - overlap + 3, 900))  # a few frames shared with pass A's row
    for e_xy, e_frames in extra:
        xy.append(e_xy)
        frames.append(e_frames)
    return tracks(xy, frames)


def test_lattice_pass_joins_drifted_passes_and_drops_fragments():
    from fieldcount.survey.trees import _lattice_pass

    cfg = SurveyConfig(merge_radius_m=1.0)
    t = _orchard_tracks(overlap=3)
    labels, _ = merge_tracks(t, cfg)
    assert groups(labels) == 40  # 1.3 m apart: beyond the merge radius
    new, joined, fragments = _lattice_pass(t, labels)
    assert joined == 8 and groups(new) == 32 and not fragments
    # two real trees at one place would be seen together nearly always: not joined
    t2 = _orchard_tracks(overlap=60)
    new2, joined2, _ = _lattice_pass(t2, merge_tracks(t2, cfg)[0])
    assert joined2 == 0 and groups(new2) == 40
    # a short track off the grid is a fragment; a long one off the grid is kept
    t3 = _orchard_tracks(extra=[([2.0, 3.0], range(0, 3)), ([2.0, 9.0], range(0, 80))])
    t3 = TrackTrees(
        t3.track_id, t3.xy_enu, t3.spread_m, t3.diameter_m, np.r_[np.full(40, 10), 0, 10], t3.frames
    )
    new3, _, frag3 = _lattice_pass(t3, merge_tracks(t3, cfg)[0])
    assert len(frag3) == 1 and new3[40] in frag3 and new3[41] not in frag3


def test_flat_crown_at_an_empty_grid_place_is_kept():
    from fieldcount.survey.trees import _merge, _shaded_by_neighbours

    cfg = SurveyConfig()
    xy, frames = [], []
    for r in range(4):
        for p in range(8):
            if (r, p) != (1, 3):  # the place of the shaded tree
                xy.append([4.0 * p, 6.0 * r])
                frames.append(range(100 * r, 100 * r + 60))
    n = len(xy)
    extra = [([12.1, 6.1], 2.2), ([12.3, 6.0 + 2.9], 2.2), ([20.2, 12.1], 0.8)]
    for e, _ in extra:  # at the empty place; off the grid; a small patch at a taken place
        xy.append(e)
        frames.append(range(0, 50))
    t = tracks(xy, frames)
    t = TrackTrees(
        t.track_id,
        t.xy_enu,
        t.spread_m,
        np.r_[np.full(n, 3.0), [d for _, d in extra]],
        t.observations,
        t.frames,
    )
    flat = np.r_[np.zeros(n, bool), True, True, True]
    kept, labels, _, _ = _merge(t, flat, cfg)
    shaded = _shaded_by_neighbours(t, flat, kept, labels, cfg)
    assert shaded.tolist() == [False] * n + [True, False, False]


def test_the_grid_that_joins_passes_is_the_standing_tracks_one_among_green_patches():
    """The drifted second pass of a row (see above) among 300 patches of green cover scattered
    over the field (short tracks, no height): among all the groups no grid is found, and the
    passes stay apart; the grid the tracks shown standing draw joins them as without the
    patches."""
    from fieldcount.survey.trees import _lattice_pass

    rng = np.random.default_rng(3)
    patches = [(rng.uniform(-6.0, 34.0, 2), range(k, k + 4)) for k in range(0, 900, 3)]
    t = _orchard_tracks(overlap=3, extra=patches)
    labels, _ = merge_tracks(t, SurveyConfig(merge_radius_m=1.0))
    standing = np.arange(len(t.track_id)) < 40
    assert _lattice_pass(t, labels)[1] == 0
    new, joined, _ = _lattice_pass(t, labels, standing)
    assert joined >= 8
    for p in range(8):  # each tree of the first row with its second pass
        assert new[p] == new[32 + p]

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

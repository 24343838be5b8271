import numpy as np
from builders import track_trees

from fieldcount.survey.trees import flat_patches


def tracks(shading):
    return track_trees(len(shading), observations=10, shading_enu=shading)


def test_flat_patches_on_a_sunny_flight():
    rng = np.random.default_rng(0)
    sun = np.array([0.6, 0.8])
    crowns = sun * rng.uniform(0.4, 0.6, (40, 1)) + rng.normal(0, 0.03, (40, 2))
    weeds = rng.normal(0, 0.06, (5, 2))
    flat = flat_patches(tracks(np.vstack([crowns, weeds])))
    assert not flat[:40].any() and flat[40:].all()


def test_nothing_rejected_when_overcast_or_few():
    rng = np.random.default_rng(1)
    overcast = rng.normal(0, 0.05, (40, 2))  # no consistent sunlit side
    assert not flat_patches(tracks(overcast)).any()
    few = np.vstack([np.tile([0.5, 0.0], (5, 1)), [[0.0, 0.0]]])
    assert not flat_patches(tracks(few)).any()

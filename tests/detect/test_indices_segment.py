import numpy as np
import pytest

from fieldcount.detect import vegetation_index, vegetation_threshold
from fieldcount.detect.segment import otsu, otsu3


def px(bgr):
    return np.array(bgr, np.uint8).reshape(1, 1, 3)


@pytest.mark.parametrize("kind", ["exg", "exgr", "cive", "vari"])
def test_indices_rank_green_above_soil_and_grey(kind):
    green = vegetation_index(px((50, 120, 55)), kind)[0, 0]
    soil = vegetation_index(px((88, 118, 150)), kind)[0, 0]
    grey = vegetation_index(px((128, 128, 128)), kind)[0, 0]
    assert green > soil and green > grey


def test_exg_is_brightness_invariant():
    a = vegetation_index(px((50, 120, 55)))[0, 0]
    b = vegetation_index(px((25, 60, 27)))[0, 0]
    assert a == pytest.approx(2 * 120 / 225 - 55 / 225 - 50 / 225, abs=1e-4)
    assert a == pytest.approx(b, abs=0.01)
    with pytest.raises(ValueError):
        vegetation_index(px((1, 2, 3)), "ndvi")


def test_otsu_on_two_populations():
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.normal(0.0, 0.02, 5000), rng.normal(0.45, 0.05, 1000)])
    t, eta = otsu(v, v.min(), v.max())
    assert 0.05 < t < 0.35 and eta > 0.85  # anywhere in the empty gap is Otsu-optimal
    ta, tb, frac, means = otsu3(np.concatenate([v, rng.normal(0.1, 0.02, 3000)]), -0.1, 0.7)
    assert ta < 0.07 < tb < 0.35


def field(soil=0.6, grass=0.0, trees=0.05, seed=1):
    rng = np.random.default_rng(seed)
    n = 200_000
    parts = [
        rng.normal(0.0, 0.02, int(n * soil)),
        rng.normal(0.1, 0.025, int(n * grass)),
        rng.normal(0.45, 0.07, int(n * trees)),
    ]
    return np.concatenate(parts).astype(np.float32).reshape(-1, 100)


def test_threshold_soil_and_trees():
    t = vegetation_threshold(field(soil=0.9, trees=0.1), 0.06)
    assert 0.1 < t < 0.35


def test_threshold_above_a_grass_cover():
    t = vegetation_threshold(field(soil=0.5, grass=0.4, trees=0.06), 0.06)
    assert t > 0.18  # between the grass and the crowns


def test_threshold_without_vegetation_is_high():
    assert vegetation_threshold(field(soil=1.0, trees=0.0), 0.06) >= 0.06
    flat = np.full((100, 100), 0.3, np.float32)
    assert vegetation_threshold(flat, 0.06) > 0.3  # uniform green: nothing stands out


def test_cover_margin_reaches_toward_the_cover_only_over_a_cover():
    covered = field(soil=0.5, grass=0.4, trees=0.06)
    upper = vegetation_threshold(covered, 0.06)
    half = vegetation_threshold(covered, 0.06, cover_margin=0.5)
    cover_mean = 0.1
    assert cover_mean < half < upper
    assert half == pytest.approx(upper - 0.5 * (upper - cover_mean), abs=0.02)
    # a bare-soil frame has no cover to reach toward: its threshold does not move
    bare = field(soil=0.9, trees=0.1)
    assert vegetation_threshold(bare, 0.06, cover_margin=0.5) == vegetation_threshold(bare, 0.06)

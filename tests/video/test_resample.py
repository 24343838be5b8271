"""Shrinking frames: the fast chain (halvings, a whole-block mean, a fractional rest) is the
area average of one ``INTER_AREA`` resize up to rounding."""

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.video.resample import axis_scales, block_factor, shrink, to_full_res


def _area(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


@settings(max_examples=60, deadline=None)
@given(
    n=st.sampled_from([2, 3, 4, 6, 8]),
    w0=st.integers(4, 40),
    h0=st.integers(4, 30),
    channels=st.sampled_from([1, 3]),
    seed=st.integers(0, 2**31),
)
def test_whole_factors_are_the_block_mean(n, w0, h0, channels, seed):
    rng = np.random.default_rng(seed)
    shape = (h0 * n, w0 * n) + ((channels,) if channels > 1 else ())
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    got = shrink(img, (w0, h0))
    mean = img.reshape(h0, n, w0, n, -1).mean(axis=(1, 3)).reshape(got.shape)
    assert got.shape == mean.shape
    assert np.abs(got.astype(float) - mean).max() <= 1.5  # a half per rounding, <= 3 of them


@settings(max_examples=25, deadline=None)
@given(
    size=st.sampled_from([(1920, 1080), (3840, 2160), (1280, 720), (1000, 562)]),
    share=st.floats(0.125, 0.7),
    seed=st.integers(0, 2**31),
)
def test_any_factor_is_one_area_resize_up_to_rounding(size, share, seed):
    """Down to an eighth of the size (the pipeline's reductions: 4 at 1080p, 8 at 4K)."""
    w, h = size
    target_w = round(share * w)
    rng = np.random.default_rng(seed)
    # a smooth picture with fine texture on it, like a frame of fields
    base = cv2.resize(rng.integers(0, 256, (h // 40, w // 40, 3), dtype=np.uint8), (w, h))
    img = np.clip(base + rng.normal(0, 8, base.shape), 0, 255).astype(np.uint8)
    target = (target_w, max(1, round(target_w * h / w)))
    got, ref = shrink(img, target), _area(img, target)
    diff = np.abs(got.astype(int) - ref.astype(int))
    assert got.shape == ref.shape
    # the fractional rest meets the pixel grid a little differently after a whole-block
    # step: a fraction of a grey level on average, never a visible difference
    assert diff.mean() < 2.5 and np.percentile(diff, 99) <= 10


def test_the_same_size_is_the_same_array_and_block_factor_divides():
    img = np.zeros((90, 160, 3), np.uint8)
    assert shrink(img, (160, 90)) is img
    assert block_factor(1920, 1080, 4.0) == 4
    assert block_factor(1920, 1080, 3.99) == 3
    assert block_factor(1001, 563, 5.0) == 1


@settings(max_examples=40, deadline=None)
@given(
    size=st.sampled_from([(1280, 720), (1920, 1080), (2704, 1520), (1000, 562)]),
    share=st.floats(0.1, 0.6),
    at=st.tuples(st.floats(0.1, 0.9), st.floats(0.1, 0.9)),
)
def test_a_point_of_a_shrunk_image_maps_back_to_where_it_was(size, share, at):
    # a bright square's centroid in the shrunk image, taken back to full resolution by each
    # axis's own scale (the sides are rounded apart: one scale would be off by up to half a
    # small pixel at the far side)
    W, H = size
    small = (max(8, round(W * share)), max(8, round(H * share)))
    img = np.zeros((H, W), np.float32)
    u0, v0 = int(at[0] * (W - 40)), int(at[1] * (H - 40))
    img[v0 : v0 + 32, u0 : u0 + 32] = 1.0
    got = cv2.resize(img, small, interpolation=cv2.INTER_AREA)
    yy, xx = np.mgrid[: small[1], : small[0]]
    m = got.sum()
    centroid = np.array([[(xx * got).sum() / m, (yy * got).sum() / m]])
    back = to_full_res(centroid, axis_scales(size, small))[0]
    np.testing.assert_allclose(back, [u0 + 15.5, v0 + 15.5], atol=0.05 / share)

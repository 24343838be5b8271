"""Image motion between frames: the corners' similarity, and the corners carried between steps."""

import cv2
import numpy as np

from fieldcount.video.motion import PointTracker, image_similarity, image_warp

W, H = 480, 270
CORNERS = np.array([[0, 0, 1], [W, 0, 1], [0, H, 1], [W, H, 1]], float).T


def _texture(seed: int = 0) -> np.ndarray:
    """Ground-like grey texture (H, W) uint8: smooth blobs at a few scales."""
    rng = np.random.default_rng(seed)
    img = np.zeros((H, W), np.float32)
    for scale in (4, 12, 40):
        small = rng.standard_normal((H // scale + 2, W // scale + 2)).astype(np.float32)
        img += cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC) * scale**0.5
    img = (img - img.min()) / (img.max() - img.min()) * 200 + 25
    return img.astype(np.uint8)


def _similarity(angle_deg: float, scale: float, shift: tuple[float, float]) -> np.ndarray:
    M = cv2.getRotationMatrix2D((W / 2, H / 2), angle_deg, scale)
    M[:, 2] += shift
    return M


def _moved(img: np.ndarray, M: np.ndarray) -> np.ndarray:
    return cv2.warpAffine(img, M, (W, H), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def _off_px(A: np.ndarray, B: np.ndarray) -> float:
    """How far two similarities put the image's corners apart (px)."""
    return float(np.abs(A @ CORNERS - B @ CORNERS).max())


def test_the_motion_of_a_moved_image_is_found():
    img = _texture()
    M = _similarity(0.6, 1.003, (2.4, -1.7))
    got = image_similarity(img, _moved(img, M))
    assert got is not None and _off_px(got, M) < 0.1


def test_corners_are_carried_with_their_ids():
    a = _texture(1)
    M = _similarity(0.3, 1.001, (3.1, 1.2))
    b, c = _moved(a, M), _moved(_moved(a, M), M)
    tr = PointTracker()
    assert image_similarity(a, b, tracker=tr) is not None
    assert tr.points is not None and tr.ids is not None and len(tr.points) == len(tr.ids) >= 80
    first = set(tr.ids.tolist())
    assert image_similarity(b, c, tracker=tr) is not None
    assert set(tr.ids.tolist()) <= first  # followed on, not found afresh


def test_no_motion_from_a_blank_frame_resets_the_tracker():
    a = _texture(3)
    tr = PointTracker()
    assert image_similarity(a, _moved(a, _similarity(0.0, 1.0, (1.0, 1.0))), tracker=tr) is not None
    blank = np.full((H, W), 128, np.uint8)
    assert image_similarity(blank, blank, tracker=tr) is None
    assert tr.points is None and tr.ids is None


def test_the_warp_of_a_reduced_copy_is_in_full_resolution_pixels():
    """The similarity measured on a copy a quarter the size, as a full-resolution homography
    (pixel centres: x_small = s (x + 0.5) - 0.5)."""
    a = _texture(4)
    M = _similarity(0.0, 1.0, (2.0, -1.0))
    Wf = image_warp(a, _moved(a, M), 0.25)
    assert Wf is not None
    np.testing.assert_allclose(Wf[:2, 2], [8.0, -4.0], atol=0.4)
    np.testing.assert_allclose(Wf[:2, :2], np.eye(2), atol=2e-3)


def test_corners_found_after_a_reset_get_ids_never_given_before():
    a = _texture(5)
    b = _moved(a, _similarity(0.2, 1.0, (1.5, -0.5)))
    tr = PointTracker()
    assert image_similarity(a, b, tracker=tr) is not None and tr.ids is not None
    before = set(tr.ids.tolist())
    tr.reset()
    assert tr.points is None and tr.ids is None
    assert image_similarity(a, b, tracker=tr) is not None and tr.ids is not None
    assert not before & set(tr.ids.tolist())  # the ground parallax keys its fits on them

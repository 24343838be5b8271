"""The relief: heights above the ground from the parallax between two frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fieldcount.video.relief import (
    MAX_CARRY_FRAMES,
    MAX_CARRY_PX,
    Relief,
    ReliefTracker,
    relief_between,
)

H_M = 30.0  # the camera's height above the ground
SIZE = (480, 270)


def _texture(shape: tuple[int, int], seed: int, sigma: float = 1.5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), sigma)
    return cv2.normalize(t, None, 30, 220, cv2.NORM_MINMAX)


def _pair(ground_px: float, crowns: list[tuple[float, float, float, float]], seed: int = 0):
    """Two grey frames (earlier, current) of a textured ground that moves ``ground_px`` down
    the image, with crowns (u, v, radius px, height m) at (u, v) in the current frame, each
    moving ground_px H / (H - h) (its parallax) with its own texture."""
    w, h = SIZE
    big = _texture((h + 200, w + 200), seed)
    yy, xx = np.mgrid[0:h, 0:w]
    frames = []
    for shift in (0.0, ground_px):
        M = np.float32([[1, 0, -100], [0, 1, -100 + shift]])
        frames.append(cv2.warpAffine(big, M, (w, h), flags=cv2.INTER_LINEAR))
    for i, (u, v, r, hm) in enumerate(crowns):
        moved = ground_px * H_M / (H_M - hm)
        leaf = _texture((h, w), seed + 1 + i, sigma=1.0) * 0.6
        for f, cv in ((frames[0], v - moved), (frames[1], v)):
            M = np.float32([[1, 0, 0], [0, 1, cv - v]])  # the leaves move with the crown
            tex = cv2.warpAffine(leaf, M, (w, h), flags=cv2.INTER_LINEAR)
            inside = (xx - u) ** 2 + (yy - cv) ** 2 <= r * r
            f[inside] = tex[inside]
    return [np.clip(f, 0, 255).astype(np.uint8) for f in frames]


def _shift(dv: float) -> np.ndarray:
    W = np.eye(3)
    W[1, 2] = dv
    return W


def test_a_crown_reads_its_height_and_the_ground_reads_zero():
    crowns = [(150.0, 150.0, 25.0, 3.0), (330.0, 140.0, 18.0, 1.2)]
    earlier, current = _pair(36.0, crowns)
    got = relief_between(earlier, current, _shift(36.0), H_M)
    assert got is not None
    height, baseline, share = got
    assert baseline == pytest.approx(36.0, abs=0.5)
    yy, xx = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]
    ground = np.ones(height.shape, bool)
    for u, v, r, hm in crowns:
        d2 = (xx - u) ** 2 + (yy - v) ** 2
        core = d2 <= (0.5 * r) ** 2
        assert np.nanmedian(height[core]) == pytest.approx(hm, rel=0.15)
        ground &= d2 > (2.0 * r) ** 2
    g = height[ground & np.isfinite(height)]
    assert np.percentile(np.abs(g), 95) < 0.2
    # the band the earlier frame did not see has no height
    assert np.isnan(height[:30]).all()
    assert np.isfinite(height[60:]).mean() > 0.95


def test_a_wrong_ground_motion_from_the_poses_is_corrected():
    """The poses' ground motion off by 1.5 px (attitude noise, sync error): the fitted ground
    plane takes it out and the crown still reads its height."""
    crowns = [(200.0, 160.0, 28.0, 2.5)]
    earlier, current = _pair(36.0, crowns, seed=5)
    wrong = _shift(36.0)
    wrong[0, 2] = 1.5
    got = relief_between(earlier, current, wrong, H_M)
    assert got is not None
    height = got[0]
    yy, xx = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]
    core = (xx - 200) ** 2 + (yy - 160) ** 2 <= 14**2
    assert np.nanmedian(height[core]) == pytest.approx(2.5, rel=0.15)
    far = ((xx - 200) ** 2 + (yy - 160) ** 2 > 60**2) & np.isfinite(height)
    assert np.percentile(np.abs(height[far]), 95) < 0.2


def test_a_turn_of_the_camera_adds_no_parallax():
    """Between the two frames the camera also turned (a gust): the ground moved 36 px for the
    move and 30 px more for the turn, which moves the crowns alike. Given the move's own
    homography the crowns read their heights; taking the whole motion for the move reads them
    at about 36 / 66 of that."""
    crowns = [(150.0, 170.0, 25.0, 3.0), (330.0, 160.0, 18.0, 1.2)]
    earlier, current = _pair(36.0, crowns, seed=2)
    turned = np.float32([[1, 0, 0], [0, 1, 30.0]])  # the turn: every point 30 px further
    current = cv2.warpAffine(current, turned, SIZE, flags=cv2.INTER_LINEAR)
    yy, xx = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]

    def cores(height: np.ndarray) -> list[float]:
        out = []
        for u, v, r, _ in crowns:
            core = (xx - u) ** 2 + (yy - v - 30.0) ** 2 <= (0.5 * r) ** 2
            out.append(float(np.nanmedian(height[core])))
        return out

    got = relief_between(earlier, current, _shift(66.0), H_M, translation_warp=_shift(36.0))
    assert got is not None and got[1] == pytest.approx(36.0, abs=0.5)
    for read, (_, _, _, hm) in zip(cores(got[0]), crowns, strict=True):
        assert read == pytest.approx(hm, rel=0.15)
    whole = relief_between(earlier, current, _shift(66.0), H_M)
    assert whole is not None
    for read, (_, _, _, hm) in zip(cores(whole[0]), crowns, strict=True):
        assert read < 0.7 * hm


# a nadir camera flying north over flat ground, level (body FRD in ENU: north, east, down)
FRD_NORTH = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
GROUND_M_PER_PX = 0.02  # the ground's texture


def _flight(n: int, step_m: float, roll_deg_per_frame: float = 0.0):
    """Grey frames (n) of a flat textured ground seen from 30 m, the camera moving
    ``step_m`` north a frame and rolling ``roll_deg_per_frame``, with its poses (C, R)."""
    from fieldcount.geo.camera import Camera, camera_poses, ground_to_pixel_homography

    cam = Camera(SIZE[0], SIZE[1], 400.0, 400.0, 239.5, 134.5)
    ortho = _texture((1400, 1400), 11, sigma=2.0).astype(np.uint8)
    s, x0, y0 = GROUND_M_PER_PX, -14.0, 14.0
    A = np.array([[s, 0.0, x0], [0.0, -s, y0], [0.0, 0.0, 1.0]])  # ortho pixel -> ENU
    pos = np.array([[0.0, -6.0 + i * step_m, H_M] for i in range(n)])
    roll = np.radians(roll_deg_per_frame) * np.arange(n)
    Rx = np.zeros((n, 3, 3))  # about the body's forward axis
    Rx[:, 0, 0] = 1.0
    Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = (
        np.cos(roll),
        -np.sin(roll),
        np.sin(roll),
        np.cos(roll),
    )
    C, R = camera_poses(cam, pos, FRD_NORTH[None] @ Rx)
    frames = [
        cv2.warpPerspective(ortho, ground_to_pixel_homography(C[i], R[i], cam) @ A, SIZE)
        for i in range(n)
    ]
    return cam, frames, C, R


def _reliefs(cam, frames, C, R) -> tuple[ReliefTracker, list]:
    """Each frame's relief from a fresh tracker (threshold 0.4 m, 25 frames a second)."""
    rt = ReliefTracker(cam, SIZE, 25.0, 0.4)
    got = []
    for k in range(len(frames)):
        rt.add(k, frames[k], C[k], R[k], 0.0)
        got.append(rt.relief())
    return rt, got


def test_the_tracker_waits_for_a_baseline_then_measures_and_carries_the_relief():
    cam, frames, C, R = _flight(40, 0.1)  # 1.33 px of ground a frame
    rt, got = _reliefs(cam, frames, C, R)
    target = rt.target_px(H_M)
    first = next(k for k, r in enumerate(got) if r is not None)
    # nothing until the ground has moved half the target
    assert 0.5 * target / 1.34 <= first <= 0.5 * target / 1.33 + 2
    last = got[-1]
    assert last is not None and last.baseline_px >= 0.9 * target
    flat = last.height_m[np.isfinite(last.height_m)]
    assert last.measured_share > 0.8 and np.percentile(np.abs(flat), 95) < 0.15
    # 1.33 px a frame: carried MAX_CARRY_FRAMES frames (16 px) before the ground has moved
    # MAX_CARRY_PX, then measured again
    assert 1.34 * MAX_CARRY_FRAMES < MAX_CARRY_PX
    ages = [r.age_frames for r in got[first:]]
    assert set(ages) == set(range(MAX_CARRY_FRAMES)) and rt.measured == ages.count(0)
    rt.reset()
    rt.add(40, frames[-1], C[-1], R[-1], 0.0)
    assert rt.relief() is None


def test_a_relief_is_carried_until_the_ground_has_moved_its_reach():
    cam, frames, C, R = _flight(60, 0.4)  # 5.33 px of ground a frame
    rt, got = _reliefs(cam, frames, C, R)
    first = next(k for k, r in enumerate(got) if r is not None)
    ages = [r.age_frames for r in got[first:] if r is not None]
    # carried while under MAX_CARRY_PX: 4 frames of 5.33 px (21 px), not the fifth (27 px)
    assert max(ages) == int(MAX_CARRY_PX // 5.33) and ages.count(0) >= 5
    assert rt.measured == ages.count(0)
    # the carried ground reads as flat as where it was measured
    i = next(i for i in range(first, 60) if got[i] is not None and got[i].age_frames == max(ages))
    fresh, carried = got[i - max(ages)], got[i]
    assert fresh is not None and carried is not None and carried.measured_share > 0.6

    def p95(r) -> float:
        return float(np.percentile(np.abs(r.height_m[np.isfinite(r.height_m)]), 95))

    assert p95(carried) <= p95(fresh) + 0.02


def test_the_baseline_is_the_camera_s_move_not_its_turn():
    """A camera that rolls 0.2 degrees a frame (1.4 px of ground) while it moves 1.33 px: the
    earlier frame is chosen by the move alone, and the carry too."""
    cam, frames, C, R = _flight(60, 0.1, roll_deg_per_frame=0.2)
    rt, got = _reliefs(cam, frames, C, R)
    target = rt.target_px(H_M)
    fresh = [r for r in got if r is not None and r.age_frames == 0]
    assert fresh
    last = fresh[-1]
    assert last.gap_frames >= 0.95 * target / 1.34 and last.baseline_px >= 0.9 * target
    flat = last.height_m[np.isfinite(last.height_m)]
    # flat ground reads flat (the warp of a view 6 degrees turned resamples it more: 0.2 m)
    assert last.measured_share > 0.7 and np.percentile(np.abs(flat), 95) < 0.2
    assert max(r.age_frames for r in got if r is not None) == MAX_CARRY_FRAMES - 1


def test_a_hovering_drone_has_no_relief():
    cam, frames, C, R = _flight(1, 0.0)
    rt = ReliefTracker(cam, SIZE, 25.0, 0.4)
    for k in range(30):
        rt.add(k, frames[0], C[0], R[0], 0.0)
        assert rt.relief() is None


def test_a_carried_relief_is_read_through_its_carry_as_its_warped_map_holds():
    """A carried relief reads single pixels through the ground's homography: the values and
    the unknown pixels its warped whole map holds there, without warping the map."""
    rng = np.random.default_rng(3)
    w, h = SIZE
    measured = cv2.GaussianBlur(rng.uniform(-0.5, 4.0, (h, w)).astype(np.float32), (0, 0), 3)
    measured[100:140, 200:260] = np.nan  # not seen where it was measured
    carry = np.array([[1.0, 0.01, 3.3], [-0.004, 0.99, 17.6], [2e-6, 1e-6, 1.0]])
    rel = Relief(measured, np.array([0.375, 0.375]), 30.0, 8, 0.9, age_frames=5, carry=carry)
    x = rng.integers(-5, w + 5, 30000)  # more than remap takes along one side
    y = rng.integers(-5, h + 5, 30000)
    got = rel.sample(x, y)
    assert "height_m" not in rel.__dict__  # the whole map was not warped for it
    whole = rel.height_m
    inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    want = np.full(len(x), np.nan, np.float32)
    want[inside] = whole[y[inside], x[inside]]
    assert np.array_equal(np.isnan(got), np.isnan(want))
    assert np.isnan(got[~inside]).all() and np.isnan(want).sum() > 100
    ok = np.isfinite(want)
    assert np.abs(got[ok] - want[ok]).max() < 1e-3
    # measured on this frame: its own map, as it was
    fresh = Relief(measured, np.array([0.375, 0.375]), 30.0, 8, 0.9)
    assert fresh.height_m is measured
    assert np.array_equal(
        fresh.sample(x[inside], y[inside]), measured[y[inside], x[inside]], equal_nan=True
    )

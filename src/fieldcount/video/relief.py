"""Relief: each pixel's height above the ground plane, from the motion parallax between this
frame and an earlier one of the same video (plane plus parallax).

The earlier frame's grey copy is warped onto this one by the ground plane's homography from
the two poses (:func:`~fieldcount.video.motion.telemetry_warp`); the ground then lies still and
whatever stands up from it is left displaced against the camera's motion. A dense optical flow
(DIS) between the two measures that displacement; a RANSAC homography fitted to it takes out
what the poses got wrong (attitude noise, sync error: the ground is the one plane in view). For
a camera H metres above the ground moving parallel to it, a point h above the ground on the
ray of a pixel whose ground moved d pixels is displaced by r = d h / (H - h) toward where it
came from, so

    h = H r / (d + r)

on any pixel of the frame, nadir or tilted, with d the ground's motion due to the camera's
move alone (the homography from the earlier position turned as this frame is: a turn moves a
standing point as it moves the ground, and makes no parallax). The baseline is chosen on that
move so that a crown at the height filter's threshold shows ``TARGET_PARALLAX_PX`` of
parallax; where the drone hovers or turns on the spot there is none and the relief is not
measured (None). A relief, once measured, is carried to the next frames by the ground's
homography until the camera's move has moved the ground ``MAX_CARRY_PX`` since (a crown a
tenth of the camera's height tall lags by a ninth of that), at most ``MAX_CARRY_FRAMES``
frames.

Pure numpy and OpenCV; the state is the ring of earlier grey copies and their poses.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from ..geo.camera import Camera
from .motion import telemetry_warp
from .resample import scale_matrix

__all__ = ["Relief", "ReliefTracker", "dense_flow", "relief_between", "translation_homography"]

# a crown at the threshold height shows this much parallax (pixels of the grey copy) against
# the ground at the chosen baseline: DIS measures a shift to about a tenth of a pixel on
# textured ground, so a threshold crown stands five of its errors above the ground
TARGET_PARALLAX_PX = 0.5
# the ground may move no more than this share of the grey copy's shorter side between the two
# frames: both must see most of the same ground
MAX_BASELINE_SHARE = 0.3
# and the baseline frame is at most this many seconds back (a ring of grey copies that long)
MAX_BASELINE_S = 2.5
# with less ground motion than this share of the target the relief is not measured (hover)
MIN_BASELINE_SHARE = 0.5
# a relief is carried to the next frames while the camera's move has moved the ground less
# than this many pixels of the grey copy since it was measured: a crown of height h, H below
# the camera, moves against the ground by h / (H - h) of that motion, so one a tenth of H
# tall lags by under 3 px, a third of the flow's patches. The dense flow is the relief's cost;
# with this carry it is measured on 8-14 of 100-150 frames of the development flights grass
# 102 and 104 and windy 101 (30 m up, 25 frames a second). Against the truth's crowns there
# (each crown's relief over its core as the detector reads it) the reliefs read a median
# 0.67-0.69 of the trees' heights, a tenth of the readings under 0.61-0.63
MAX_CARRY_PX = 24.0
# ... and at most this many frames (a slow pass)
MAX_CARRY_FRAMES = 12
# the RANSAC homography that corrects the poses' ground motion: sample spacing (pixels of the
# grey copy), inlier distance (pixels), the share of samples that must agree (the ground), and
# the largest correction (share of the shorter side) that is an error of the poses rather than
# a wrong match
FIT_STEP_PX = 8
FIT_INLIER_PX = 0.4
MIN_GROUND_SHARE = 0.25
MAX_CORRECTION_SHARE = 0.1
# the dense flow (DIS) on the grey copy's own pixels: at half resolution its 8-pixel patches
# span 16 pixels, a crown's edge blurs over the cover beside it, and a piece of that cover
# becomes a second crown (the development flight grass 102, classical: 8 false trees, against
# none at full resolution); patches every 5 pixels: every 4 cost 1.3-1.4 times as much and
# read the truth's crowns and the ground between them no better (on 100 frames each of the
# development flights grass 102 and 104: crowns a median 0.628 and 0.465 of their heights
# against 0.636 and 0.468; 1.04 % and 0 % of the ground above 0.2 m against 1.07 % and
# 0.04 %); no variational refinement (it smooths the flow over the crown's edge again, at
# twice the cost)
FLOW_FINEST_SCALE = 0
FLOW_PATCH_PX = 8
FLOW_STRIDE_PX = 5
FLOW_REFINE_ITERATIONS = 0
# pixels of the warped earlier frame closer than this to its border are not compared
BORDER_PX = 3
# a carried relief's pixels are looked up in rows this long (``cv2.remap``'s maps stay under
# 32767 a side however many canopies a frame has)
REMAP_ROW_PX = 1024


@dataclass(frozen=True)
class Relief:
    """Heights above the ground plane over a grey copy of one frame.

    ``measured_m``: (h, w) float32, metres above the ground plane, NaN where not measured (the
    part of the frame the earlier one did not see), on the grey copy of the frame it was
    measured on. ``scale``: the copy's pixels per full-resolution pixel along x and y (2,).
    ``baseline_px``: the ground's median motion between the two frames in the copy's pixels;
    ``gap_frames``: how many frames back the earlier one is; ``ground_share``: the share of
    samples on the fitted ground plane; ``age_frames``: how many frames ago it was measured (0:
    on this frame); ``carry``: (3, 3) the ground's homography from the copy it was measured on
    to this frame's (None: measured on this frame).

    A carried relief is warped onto this frame only when its whole map is asked for
    (``height_m``); ``sample`` reads single pixels through ``carry`` instead (the same bilinear
    values ``height_m`` holds there), so a frame whose canopies alone are looked up pays no
    warp of the whole map (1.0 ms a 480x270 copy on one core)."""

    measured_m: np.ndarray
    scale: np.ndarray
    baseline_px: float
    gap_frames: int
    ground_share: float
    age_frames: int = 0
    carry: np.ndarray | None = None

    @functools.cached_property
    def height_m(self) -> np.ndarray:
        """(h, w) float32 m on this frame's grey copy, NaN where unknown."""
        if self.carry is None:
            return self.measured_m
        h, w = self.measured_m.shape
        return cv2.warpPerspective(
            self.measured_m,
            self.carry,
            (w, h),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float("nan"),
        )

    def sample(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The heights (float32 m, the shape of ``x``) at whole pixels ``x``, ``y`` of this
        frame's grey copy (ints of one shape); NaN outside the copy or where unknown."""
        x = np.asarray(x)
        y = np.asarray(y)
        h, w = self.measured_m.shape
        inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        if self.carry is None or "height_m" in self.__dict__:  # the map is at hand
            out = self.height_m[np.clip(y, 0, h - 1), np.clip(x, 0, w - 1)]
        else:
            n = x.size
            # remap takes maps under 32767 a side: the points as rows of REMAP_ROW_PX
            rows = max(1, -(-n // REMAP_ROW_PX))
            xy = np.zeros((rows * REMAP_ROW_PX, 2), np.float32)
            xy[:n, 0], xy[:n, 1] = x.ravel(), y.ravel()
            src = _apply(np.linalg.inv(self.carry), xy)  # where each pixel was measured
            out = (
                cv2.remap(
                    self.measured_m,
                    np.ascontiguousarray(src[:, 0].reshape(rows, REMAP_ROW_PX)),
                    np.ascontiguousarray(src[:, 1].reshape(rows, REMAP_ROW_PX)),
                    cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=float("nan"),
                )
                .ravel()[:n]
                .reshape(x.shape)
            )
        return np.where(inside, out, np.float32(np.nan))

    @property
    def measured_share(self) -> float:
        """The share of the frame whose height is measured."""
        return float(np.isfinite(self.height_m).mean())


def _scaled(W: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """A full-resolution 3x3 image map in the pixels of a copy scaled by ``scale`` (2,)."""
    S = scale_matrix(scale)
    M = S @ W @ np.linalg.inv(S)
    return M / M[2, 2]


def _apply(M: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points (..., 2) through the homography M (3, 3)."""
    shape = xy.shape
    out = cv2.perspectiveTransform(np.ascontiguousarray(xy.reshape(-1, 1, 2)), M)
    return out.reshape(shape)


def _centre_motion(W: np.ndarray, w: int, h: int) -> float:
    """How far (pixels) the homography W (3, 3) moves the centre of a w x h image."""
    centre = np.array([[[0.5 * (w - 1), 0.5 * (h - 1)]]], np.float32)
    return float(np.linalg.norm(_apply(W, centre) - centre))


def translation_homography(
    C0: np.ndarray, C1: np.ndarray, R1: np.ndarray, camera: Camera, ground_z: float
) -> np.ndarray:
    """The ground plane's image motion (3, 3) for the camera's move alone, from ``C0`` to
    ``C1`` (ENU m (3,)) with the attitude ``R1`` (camera-to-ENU (3, 3)) at both: the part of
    the motion that makes parallax (a turn moves near and far points alike)."""
    return telemetry_warp(C0, R1, C1, R1, camera, ground_z)


def dense_flow() -> cv2.DISOpticalFlow:
    """The DIS optical flow the relief is measured with (its settings above)."""
    dis = cv2.DISOpticalFlow.create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
    dis.setFinestScale(FLOW_FINEST_SCALE)
    dis.setPatchSize(FLOW_PATCH_PX)
    dis.setPatchStride(FLOW_STRIDE_PX)
    dis.setVariationalRefinementIterations(FLOW_REFINE_ITERATIONS)
    return dis


@functools.lru_cache(maxsize=4)
def _pixel_grid(w: int, h: int) -> np.ndarray:
    """Each pixel's (x, y) (h, w, 2) float32 of a w x h image (read only: shared)."""
    xy = np.stack(np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)), -1)
    xy.flags.writeable = False
    return xy


def _inside(xy: np.ndarray, w: int, h: int) -> np.ndarray:
    """Points (..., 2) at least ``BORDER_PX`` inside a w x h image."""
    return (
        (xy[..., 0] >= BORDER_PX)
        & (xy[..., 0] <= w - 1 - BORDER_PX)
        & (xy[..., 1] >= BORDER_PX)
        & (xy[..., 1] <= h - 1 - BORDER_PX)
    )


def relief_between(
    earlier: np.ndarray,
    current: np.ndarray,
    ground_warp: np.ndarray,
    camera_height_m: float,
    flow: cv2.DISOpticalFlow | None = None,
    translation_warp: np.ndarray | None = None,
) -> tuple[np.ndarray, float, float] | None:
    """Heights above the ground (h, w) float32 m (NaN: not seen in ``earlier``) of the grey
    image ``current`` (h, w) uint8, from ``earlier`` (the same size) and the ground plane's
    homography ``ground_warp`` (3, 3) from ``earlier``'s pixels to ``current``'s, for a camera
    ``camera_height_m`` above that plane; with the ground's median motion (pixels) due to the
    camera's translation and the share of samples on the ground plane. None where the ground
    plane is not found (too few samples agree, or the correction it needs is not an error of
    the poses).

    ``translation_warp`` (3, 3): the ground's homography for the camera's move alone (from the
    earlier position with this frame's attitude: ``translation_homography``). Only the move
    makes parallax: a turn moves a standing point exactly as it moves the ground behind it.
    Without it the whole ``ground_warp`` is taken for the move (a camera that did not turn)."""
    h, w = current.shape
    xy = _pixel_grid(w, h)
    inv = np.linalg.inv(ground_warp)
    back = _apply(inv, xy)  # where each pixel's ground was in the earlier frame
    seen = _inside(back, w, h)
    warped = cv2.warpPerspective(earlier, ground_warp, (w, h), flags=cv2.INTER_LINEAR)
    # what the earlier frame did not see is this frame's own: still, like the ground (a
    # border smeared into it would pull the flow of the seen part beside it off, over the
    # span of the flow's coarsest patches)
    warped[~seen] = current[~seen]
    dis = flow or dense_flow()
    # current(x) ~ warped(x + f(x)); the array is the output only (no initial flow is used)
    f: np.ndarray = dis.calc(current, warped, np.zeros((h, w, 2), np.float32))
    half = FIT_STEP_PX // 2
    p = xy[half::FIT_STEP_PX, half::FIT_STEP_PX][seen[half::FIT_STEP_PX, half::FIT_STEP_PX]]
    if len(p) < 16:
        return None
    q = p + f[p[:, 1].astype(int), p[:, 0].astype(int)]
    fit, inl = cv2.findHomography(p, q, cv2.RANSAC, FIT_INLIER_PX)
    if fit is None or inl is None:
        return None
    ground_share = float(inl.mean())
    if ground_share < MIN_GROUND_SHARE:
        return None
    corner = np.array([[[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]]], np.float32)
    if np.abs(_apply(fit, corner) - corner).max() > MAX_CORRECTION_SHARE * min(w, h):
        return None
    # the parallax: the flow left over once the ground's own (the fitted plane) is taken out
    res = xy + f - _apply(fit, xy)
    # the ground's motion at each pixel due to the camera's move: from where the earlier
    # position, turned as this frame is, saw it to here (a turn adds none of the parallax)
    g = xy - (back if translation_warp is None else _apply(np.linalg.inv(translation_warp), xy))
    d = np.sqrt(g[..., 0] ** 2 + g[..., 1] ** 2)
    # a standing point is displaced against the ground's motion: r = -res . g / |g|
    r = -(res[..., 0] * g[..., 0] + res[..., 1] * g[..., 1]) / np.maximum(d, 1e-6)
    ok = seen & (d + r > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        height = np.where(ok, camera_height_m * r / (d + r), np.nan).astype(np.float32)
    return height, float(np.median(d[ok])) if ok.any() else 0.0, ground_share


class ReliefTracker:
    """The relief of the frames of a video, each against the earlier frame at the right
    baseline.

    ``camera``: full-resolution intrinsics; ``size``: the grey copies' (width, height);
    ``fps``: the frames' rate (the ring of earlier copies spans ``MAX_BASELINE_S``);
    ``threshold_m``: the smallest height worth telling from the ground (it sets the baseline).
    Each frame is added (``add``); its relief is measured only when asked for (``relief``).
    """

    def __init__(self, camera: Camera, size: tuple[int, int], fps: float, threshold_m: float):
        self.camera = camera
        self.size = size
        self.scale = np.array([size[0] / camera.width, size[1] / camera.height], float)
        self.threshold_m = threshold_m
        self.ring: deque[tuple[int, np.ndarray, np.ndarray, np.ndarray, float]] = deque(
            maxlen=max(2, int(math.ceil(MAX_BASELINE_S * fps)))
        )
        self.flow = dense_flow()
        # the last relief measured, with its frame's pose: carried to the next frames
        self.last: tuple[Relief, int, np.ndarray, np.ndarray] | None = None
        self.measured = 0  # reliefs measured (not carried)

    def reset(self) -> None:
        """Forget the earlier frames (a frame without a pose broke the sequence)."""
        self.ring.clear()
        self.last = None

    def target_px(self, camera_height_m: float) -> float:
        """The ground motion (pixels of the copy) at which a crown ``threshold_m`` high shows
        ``TARGET_PARALLAX_PX`` of parallax, capped at ``MAX_BASELINE_SHARE`` of the copy."""
        h0 = self.threshold_m
        want = TARGET_PARALLAX_PX * max(camera_height_m - h0, h0) / h0
        return min(want, MAX_BASELINE_SHARE * min(self.size))

    def add(self, k: int, grey: np.ndarray, C: np.ndarray, R: np.ndarray, ground_z: float) -> None:
        """Frame ``k``: ``grey`` (height, width) uint8 of ``size``; ``C``, ``R``: the camera's
        ENU position (3,) m and camera-to-ENU rotation (3, 3); ``ground_z``: the ground
        plane's ENU height (m)."""
        self.ring.append((k, grey, C, R, ground_z))

    def relief(self) -> Relief | None:
        """The relief of the frame added last: carried from the last one measured, while the
        ground has moved less than ``MAX_CARRY_PX`` since (and it is less than
        ``MAX_CARRY_FRAMES`` back); else measured against the most recent earlier
        frame whose ground motion reaches the target (or, short of it, the one that moves
        most, from half the target on). None: no such frame (hover, a turn, the start)."""
        if not self.ring:
            return None
        k, grey, C, R, ground_z = self.ring[-1]
        w, h = self.size
        if self.last is not None and 0 <= k - self.last[1] < MAX_CARRY_FRAMES:
            rel, k0, C0, R0 = self.last
            # a crown lags the carried ground by its parallax: of the camera's move alone
            Wt = _scaled(translation_homography(C0, C, R, self.camera, ground_z), self.scale)
            if _centre_motion(Wt, w, h) < MAX_CARRY_PX:
                W = _scaled(telemetry_warp(C0, R0, C, R, self.camera, ground_z), self.scale)
                return dataclasses.replace(rel, age_frames=k - k0, carry=W)
        H = float(C[2] - ground_z)
        got = self._measure(k, grey, C, R, ground_z, H) if self.threshold_m < H else None
        self.last = (got, k, C, R) if got is not None else None
        return got

    def _measure(
        self, k: int, grey: np.ndarray, C: np.ndarray, R: np.ndarray, ground_z: float, H: float
    ) -> Relief | None:
        target = self.target_px(H)
        w, h = self.size
        best = None
        for kp, gp, Cp, Rp, _ in list(self.ring)[-2::-1]:  # the most recent earlier first
            # the baseline is the camera's move: under a gust the ground's whole motion is
            # mostly the turn, which shows no parallax (the development flight windy 101: a
            # baseline chosen on the whole motion was 6-11 frames back where 17-22 were
            # needed, and the crowns read a median 0.25 of their heights)
            Wt = _scaled(translation_homography(Cp, C, R, self.camera, ground_z), self.scale)
            moved = _centre_motion(Wt, w, h)
            if best is None or moved > best[0]:
                best = (moved, kp, gp, Cp, Rp, Wt)
            if moved >= target:
                break
        if best is None or best[0] < MIN_BASELINE_SHARE * target:
            return None
        _, kp, gp, Cp, Rp, Wt = best
        W = _scaled(telemetry_warp(Cp, Rp, C, R, self.camera, ground_z), self.scale)
        got = relief_between(gp, grey, W, H, self.flow, translation_warp=Wt)
        if got is None:
            return None
        self.measured += 1
        height, baseline, share = got
        return Relief(height, self.scale, baseline, k - kp, share)

"""Tree canopies in one frame: index, threshold, morphology, components, canopy separation.

Pure function of a BGR frame and its ground sampling distance. The heavy steps run at
``work_scale``; everything returned is in full-resolution pixels and metres. Two ways to
separate touching canopies:

- ``distance`` (orchards): peaks of the distance transform of the vegetation mask are crown
  centres; a component with several well-separated peaks is split by the power diagram of the
  peak discs (each pixel to the disc minimising |p - c|^2 - r^2), whose boundaries are the
  radical axes of overlapping circles: exact for overlapping round crowns, and cheaper than a
  watershed.
- ``blob`` (closed canopy, e.g. palms): multi-scale Laplacian-of-Gaussian peaks of the index
  image at the expected crown sizes (the role of the seed paper's CSDD blob detector).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import cv2
import numpy as np

from ..config import DetectionConfig
from ..video.relief import FLOW_PATCH_PX, Relief
from ..video.resample import to_full_res
from .detections import Detections
from .indices import vegetation_index
from .segment import Thresholds, vegetation_thresholds

__all__ = ["Detections", "detect_canopies", "max_reduction", "INDEX_FLOOR"]

# below this an index value is not vegetation, whatever Otsu says (index units)
INDEX_FLOOR = {"exg": 0.06, "exgr": -0.15, "cive": -0.02, "vari": 0.02}


def work_scale(gsd_m: float, cfg: DetectionConfig) -> float:
    """The resolution of the heavy steps: the smallest crown spans ``min_crown_px`` pixels,
    so one setting costs and performs the same at 20 m and at 80 m, at 720p and at 4K."""
    s = min(cfg.work_scale, max(0.05, cfg.min_crown_px * gsd_m / cfg.min_diameter_m))
    # 1/n: area averaging over whole pixel blocks is several times faster than a fraction
    return 1.0 / math.ceil(1.0 / s - 1e-9)


def _prepare(
    frame: np.ndarray, cfg: DetectionConfig, s: float
) -> tuple[np.ndarray, np.ndarray, float]:
    if frame.ndim == 2 or frame.shape[2] != 3:
        raise ValueError("expected a 3-channel BGR frame")
    small = cv2.resize(frame, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) if s < 1.0 else frame
    if cfg.clahe:
        lab = cv2.cvtColor(small, cv2.COLOR_BGR2LAB)
        clahe = cv2.createCLAHE(clipLimit=cfg.clahe_clip, tileGridSize=(8, 8))
        lab[..., 0] = clahe.apply(lab[..., 0])
        small = cv2.cvtColor(lab, cv2.COLOR_LAB2BGR)
    idx = vegetation_index(small, cfg.index)
    grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    k = cfg.denoise_ksize
    if k >= 3:
        k |= 1
        idx = cv2.medianBlur(idx, k) if k <= 5 else cv2.GaussianBlur(idx, (k, k), 0)
    return idx, grey, s


def max_reduction(gsd_m: float, cfg: DetectionConfig) -> int:
    """The largest whole factor a frame of ``gsd_m`` m per pixel may be averaged by before
    ``detect_canopies`` (``reduced_by``) with ``cfg.backend``: the learned backend's input is
    coarser than the frame; the classical chain takes the full-resolution frame (1)."""
    if cfg.backend == "learned":
        from .learned import max_reduction as learned_max

        return learned_max(gsd_m)
    return 1


def detect_canopies(
    frame: np.ndarray,
    gsd_m: float,
    cfg: DetectionConfig | None = None,
    gsd_at: Callable[[np.ndarray], np.ndarray] | None = None,
    reduced_by: int = 1,
    relief: Callable[[], Relief | np.ndarray | None] | None = None,
    standing_m: float = 0.4,
) -> Detections:
    """Detect canopies in a BGR uint8 frame whose ground sampling distance is ``gsd_m`` metres
    per (full-resolution) pixel at its centre, with the backend ``cfg.backend`` names
    (``classical``: this module's chain; ``learned``: :mod:`fieldcount.detect.learned`).
    ``gsd_at(uv) -> (N,)`` gives the GSD at any pixels (a tilted frame: far crowns have a
    larger GSD); without it ``gsd_m`` holds for all. ``reduced_by`` (learned backend only): the
    frame is the full-resolution one area-averaged by this whole factor (see ``detect_learned``).
    ``relief`` (a video's frame): gives the frame's heights above the ground, a ``Relief``
    (:mod:`fieldcount.video.relief`) or a map (h, w) float32 m on any grid over the frame, NaN
    where unknown; or None.
    Each canopy found carries its height there (``Detections.relief_m``, for the survey to
    judge a track without a parallax height by). Classical: on a frame with a green ground
    cover, where the height is known, vegetation of any green that stands ``standing_m`` above
    the ground is canopy too (a crown no greener than the cover is kept, which colour alone
    cannot tell from it); on a frame where colour finds no cover and the relief reads one (see
    ``RELIEF_COVER_GROUND``: crowns no greener than the cover, which colour alone takes with the
    cover as one canopy), canopy is the vegetation that stands. Learned: a peak down to
    ``WEAK_PEAK_SHARE`` of the threshold is a crown where its core stands ``standing_m`` above
    the ground.

    Example:
        >>> import numpy as np
        >>> frame = np.full((360, 640, 3), (60, 90, 120), np.uint8)  # bare soil, BGR
        >>> _ = cv2.circle(frame, (320, 180), 40, (40, 140, 60), -1)  # one 2 m crown
        >>> det = detect_canopies(frame, gsd_m=0.025)  # the default (learned) backend
        >>> len(det), bool(abs(det.diameter_m[0] - 2.0) < 0.15)  # its sizes: within ~0.1 m
        (1, True)
    """
    cfg = cfg or DetectionConfig()
    if cfg.backend == "learned":
        from .learned import detect_learned  # the network's module needs this one's Detections

        relief_m = relief() if relief is not None else None
        if relief_m is None:
            return detect_learned(frame, gsd_m, cfg, gsd_at, reduced_by)
        threshold = cfg.learned_threshold
        det = detect_learned(
            frame, gsd_m, cfg, gsd_at, reduced_by, lowest=WEAK_PEAK_SHARE * threshold
        )
        size = (frame.shape[1] * reduced_by, frame.shape[0] * reduced_by)
        heights = relief_at(relief_m, det.uv, det.radius_px, size)
        # a weak peak is a crown where the relief shows it standing (NaN: unknown, dropped)
        with np.errstate(invalid="ignore"):
            keep = (det.score >= threshold) | (heights >= standing_m)
        return dataclasses.replace(det, relief_m=heights).take(keep)
    if reduced_by != 1:
        raise ValueError("the classical backend takes the full-resolution frame")
    if not (gsd_m > 0 and math.isfinite(gsd_m)):
        raise ValueError(f"gsd_m must be a positive number of metres per pixel, got {gsd_m!r}")
    H, W = frame.shape[:2]
    idx, grey, s = _prepare(frame, cfg, work_scale(gsd_m, cfg))
    floor = INDEX_FLOOR[cfg.index]
    th = (
        Thresholds(cfg.threshold_value, cfg.threshold_value, False)
        if cfg.threshold == "fixed"
        else vegetation_thresholds(idx, floor, cover_margin=cfg.cover_margin or 0.0)
    )
    thr = th.value
    mask: np.ndarray = (idx > thr).astype(np.uint8)
    relief_m = relief() if relief is not None else None
    if relief_m is not None and th.cover:
        mask = _standing(mask, idx, th.lower, _relief_map(relief_m), standing_m)
    elif relief_m is not None and _cover_in_relief(idx > th.lower, relief_m, standing_m):
        # colour found no cover and the heights do: the crowns are no greener than the cover,
        # and every green is vegetation. Canopy is what stands
        zeros = np.zeros_like(mask)
        mask = _standing(zeros, idx, th.lower, _relief_map(relief_m), standing_m)
        thr = th.lower
    gsd_w = gsd_m / s  # metres per work pixel
    r_min = cfg.min_diameter_m / 2.0 / gsd_w
    r_max = cfg.max_diameter_m / 2.0 / gsd_w
    mask = _majority(mask, min(MAJORITY_SIGMA_M / gsd_w, MAJORITY_SHARE * r_min))
    k = max(3, 2 * int(round(0.15 * r_min)) + 1)
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, ker)
    mask = cv2.morphologyEx(
        mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    )
    if cfg.separation == "blob":
        det = _blobs(idx, mask, thr, s, gsd_m, r_min, r_max, cfg, (W, H), gsd_at)
    else:
        det = _components(idx, grey, mask, thr, s, gsd_m, r_min, cfg, gsd_at)
    if relief_m is not None:
        det = dataclasses.replace(det, relief_m=relief_at(relief_m, det.uv, det.radius_px, (W, H)))
    return det


# the learned backend with a relief: heatmap peaks down to this share of its threshold are
# crowns where the relief at their core stands ``standing_m`` (the height filter's threshold)
# above the ground. The network's peaks at a small crown on green cover hover around the
# threshold (the development flight grass 103 missed nine crowns of the cover's colour), and
# it answers as weakly at a planting gap (young 101), which the relief reads on the ground
WEAK_PEAK_SHARE = 0.4

# a canopy's height is the relief's median over its core: this share of its radius about the
# centre (the rim is where the flow's patches mix the crown with the ground beside it)
RELIEF_CORE_SHARE = 0.5
# ... read where at least this share of the core has a height (else NaN: unknown)
RELIEF_KNOWN_SHARE = 0.5
# ... and only for a canopy whose radius spans half the flow's patches (relief pixels): a
# narrower one is averaged with the ground around it and reads low (on the development flight
# high 101, 100 m above the ground, five 0.8-1.1 m crowns 1.5-2 relief pixels across were
# read on the ground and dropped)
RELIEF_MIN_RADIUS_PX = FLOW_PATCH_PX / 2


# the core is read at a fixed pattern of points, the nodes of a square grid this many a side
# that fall inside it, each at its nearest relief pixel: one lookup for all the canopies of a
# frame (a loop over them cost 6 ms a frame on the development flight grass 101 at 720p; the
# pattern's medians differ from the whole core's by under 0.03 m on 95 % of random discs
# over the reliefs of the development flight grass 102)
RELIEF_SAMPLES_SIDE = 9
_SIDE = np.linspace(-1.0, 1.0, RELIEF_SAMPLES_SIDE)
_GRID = np.stack(np.meshgrid(_SIDE, _SIDE), -1).reshape(-1, 2)
RELIEF_PATTERN = _GRID[(_GRID**2).sum(1) <= 1.0]  # (K, 2) offsets in units of the core's radius


def relief_at(
    relief_m: Relief | np.ndarray, uv: np.ndarray, radius_px: np.ndarray, size: tuple[int, int]
) -> np.ndarray:
    """The height above the ground (N,) m of canopies centred at full-resolution pixels ``uv``
    (N, 2) with radii ``radius_px`` (N,) in a frame of ``size`` (W, H) px: the median of the
    relief ``relief_m`` (a ``Relief``, or a map (h, w) float m on any grid over the frame, NaN
    unknown) over each one's
    core (``RELIEF_CORE_SHARE`` of its radius, at least the relief's own pixel), read at
    ``RELIEF_PATTERN``; NaN where under ``RELIEF_KNOWN_SHARE`` of the core's points inside the
    relief are known, or where the radius is under ``RELIEF_MIN_RADIUS_PX`` relief pixels."""
    rh, rw = (relief_m.measured_m if isinstance(relief_m, Relief) else relief_m).shape
    sx, sy = rw / size[0], rh / size[1]
    s = min(sx, sy)
    uv = np.asarray(uv, float).reshape(-1, 2)
    radius = np.asarray(radius_px, float).reshape(-1)
    out = np.full(len(uv), np.nan)
    if not len(uv):
        return out
    # pixel centres: full-resolution (u + 0.5) is the relief's (x + 0.5) / s
    rr = np.maximum(RELIEF_CORE_SHARE * radius * s, 1.0)[:, None]
    x = np.rint((uv[:, :1] + 0.5) * sx - 0.5 + rr * RELIEF_PATTERN[:, 0]).astype(int)
    y = np.rint((uv[:, 1:] + 0.5) * sy - 0.5 + rr * RELIEF_PATTERN[:, 1]).astype(int)
    inside = (x >= 0) & (x < rw) & (y >= 0) & (y < rh)
    if isinstance(relief_m, Relief):  # a carried one is read through its carry, not warped
        values = relief_m.sample(x, y).astype(float)
    else:
        values = relief_m[np.clip(y, 0, rh - 1), np.clip(x, 0, rw - 1)].astype(float)
        values[~inside] = np.nan
    known = np.isfinite(values).sum(1)
    ok = (
        (radius * s >= RELIEF_MIN_RADIUS_PX)
        & (known > 0)
        & (known >= RELIEF_KNOWN_SHARE * inside.sum(1))
    )
    if ok.any():
        ranked = np.sort(values[ok], axis=1)  # NaN sorts last
        n = known[ok]
        rows = np.arange(len(n))
        out[ok] = 0.5 * (ranked[rows, (n - 1) // 2] + ranked[rows, n // 2])
    return out


# a crown's edge in the relief: half way up (``CROWN_EDGE_SHARE``) from the ground to the
# highest point within this many pixels of the relief (twice the flow's patches: they spread a
# crown's height over the cover beside it, and the half height of a spread step is the step);
# then this many pixels of the rim off, what the patches spread beyond the half height (on
# the development flight grass 102, frames 560-700: the masks' radius 1.22 of the truth's
# without, 1.01 with 2 pixels, 0.86 with 4)
CROWN_EDGE_PX = 16
CROWN_EDGE_SHARE = 0.5
CROWN_SPREAD_PX = 2

# a crown's leaves, the gaps and shade between them are one canopy: where a crown's index
# straddles the threshold (a mottled crown on green cover, whose threshold is the cover's
# upper edge) the mask is a speckle of its sunlit leaves, and the distance peaks cut it into
# a dozen 0.8 m pieces. Each pixel takes the majority of the mask around it, weighted by a
# Gaussian of the gaps' own scale (those between leaves and branches, a property of the
# foliage, not of the crown's size: at the palms' scale the real sets' palms were lost),
# and never more than this share of the smallest crown's radius: the speckle closes into the
# crown, an isolated speck of cover goes, and a solid crown's straight edge stays where it is
# (the half level of a blurred edge is the edge; a 0.7 m crown's radius shrinks by
# sigma^2 / 2R, about 0.04 m). 0.175 m: half the default smallest crown's radius, chosen
# against 0.12 m on the development flights grass 101 and 102
MAJORITY_SIGMA_M = 0.175
MAJORITY_SHARE = 0.5


# a frame has a ground cover, whatever the colours say, where its vegetation (above the
# threshold between bare ground and any vegetation) has a height in the relief over
# RELIEF_COVER_KNOWN at least of it, reads at ground level (under half the height filter's
# threshold) over RELIEF_COVER_GROUND at least of the frame (a cover is much of the ground, a
# crown's rim is not) and stands (the threshold or more) over RELIEF_COVER_STANDING at least
# of its known part. The index's three classes find a cover only where the crowns are greener
# than it: on the development flight dark 501 (sun, crowns of the cover's green and darker)
# colour took 71-83 % of each frame with crowns as canopy, and the relief read 47-95 % of that
# vegetation at ground level, 23-57 % of the frame (the first try of this rule asked for half
# the vegetation and missed 98 frames at 47-50 %, where half of it stood: many crowns in
# view). Crowns on bare soil read standing but for their rims; where nothing stands (crowns
# painted flat on the ground, a relief gone wrong) the colours are kept
RELIEF_COVER_KNOWN = 0.3
RELIEF_COVER_GROUND = 0.2
RELIEF_COVER_STANDING = 0.05


def _relief_map(relief: Relief | np.ndarray) -> np.ndarray:
    """The whole map (h, w) float32 m, NaN unknown, of a ``Relief`` (a carried one warped onto
    this frame, once: ``height_m`` keeps it) or of a map."""
    return relief.height_m if isinstance(relief, Relief) else relief


def _cover_in_relief(
    vegetation: np.ndarray, relief: Relief | np.ndarray, standing_m: float
) -> bool:
    """Whether the relief (a ``Relief``, or its map (h, w) m, NaN unknown) reads the
    ``vegetation`` (H, W) bool (any grid over the same frame) as a ground cover with crowns
    standing on it (see ``RELIEF_COVER_GROUND``); False with no threshold (``standing_m`` 0:
    the height filter off). A frame with too little vegetation for a cover is answered
    without the relief's map (a carried relief's map is warped when first asked for)."""
    if standing_m <= 0 or np.count_nonzero(vegetation) < RELIEF_COVER_GROUND * vegetation.size:
        return False
    relief_m = _relief_map(relief)
    h, w = relief_m.shape
    veg = cv2.resize(vegetation.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
    n_known = int(np.count_nonzero(veg & np.isfinite(relief_m)))
    if n_known == 0 or n_known < RELIEF_COVER_KNOWN * np.count_nonzero(veg):
        return False
    # NaN compares False: unknown is neither on the ground nor standing
    ground = int(np.count_nonzero(veg & (relief_m < 0.5 * standing_m)))
    standing = int(np.count_nonzero(veg & (relief_m >= standing_m)))
    return ground >= RELIEF_COVER_GROUND * veg.size and standing >= RELIEF_COVER_STANDING * n_known


def _standing(
    mask: np.ndarray, idx: np.ndarray, lower: float, relief_m: np.ndarray, standing_m: float
) -> np.ndarray:
    """The canopy mask (H, W) uint8 of a frame with a ground cover: ``mask`` (the colour
    threshold's), and any vegetation (index above ``lower``) whose height in ``relief_m`` is
    ``standing_m`` or more and at least ``CROWN_EDGE_SHARE`` of the highest point within
    ``CROWN_EDGE_PX`` pixels of the relief, less ``CROWN_SPREAD_PX`` of its rim."""
    h, w = idx.shape
    rel = np.nan_to_num(relief_m, nan=0.0)  # unknown: as the ground, which adds nothing
    top = cv2.dilate(
        rel, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * CROWN_EDGE_PX + 1,) * 2)
    )
    tall = ((rel >= standing_m) & (rel >= CROWN_EDGE_SHARE * top)).astype(np.uint8)
    tall = cv2.erode(
        tall, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * CROWN_SPREAD_PX + 1,) * 2)
    )
    if tall.shape != (h, w):
        tall = cv2.resize(tall, (w, h), interpolation=cv2.INTER_NEAREST)
    return (mask.astype(bool) | ((idx > lower) & (tall > 0))).astype(np.uint8)


def _majority(mask: np.ndarray, sigma_px: float) -> np.ndarray:
    """A 0/1 uint8 mask (H, W) where the Gaussian-weighted (``sigma_px`` work pixels) share of
    ``mask`` around each pixel is at least a half."""
    if sigma_px < 0.5:  # under a pixel: nothing to smooth
        return mask
    share = cv2.GaussianBlur(mask * np.uint8(255), (0, 0), sigma_px)
    return (share >= 128).astype(np.uint8)


def _components(idx, grey, mask, thr, s, gsd_m, r_min, cfg, gsd_at=None) -> Detections:
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return Detections.empty(thr)
    st = stats[1:]
    area = st[:, cv2.CC_STAT_AREA].astype(float)
    hw, ww = mask.shape
    m = cfg.edge_margin_px * s + 1
    at_edge = (
        (st[:, 0] <= m)
        | (st[:, 1] <= m)
        | (st[:, 0] + st[:, 2] >= ww - m)
        | (st[:, 1] + st[:, 3] >= hw - m)
    )
    # weeds and specks out before any per-component work; a canopy cut by the edge may be small
    need = np.where(at_edge, 0.25, 0.8) * math.pi * r_min**2
    cand = np.flatnonzero(area >= need) + 1
    if len(cand) == 0:
        return Detections.empty(thr)
    # mean index and brightness texture of every component at once, on a 2x2 subsample (a
    # statistic: every other pixel is plenty); flat patches (weeds, strips) leave here, with a
    # margin since a split part may differ a little from its component
    lab_s = labels[::2, ::2].ravel()
    on = np.flatnonzero(lab_s)  # vegetation pixels only: the background's statistics go unused
    lab_s = lab_s[on]
    g = grey[::2, ::2].ravel()[on].astype(np.float64)
    cnt = np.maximum(np.bincount(lab_s, minlength=n), 1)
    mean_idx = np.bincount(lab_s, weights=idx[::2, ::2].ravel()[on], minlength=n) / cnt
    mean_g = np.bincount(lab_s, weights=g, minlength=n) / cnt
    var_g = np.bincount(lab_s, weights=g * g, minlength=n) / cnt - mean_g**2
    texture = np.sqrt(np.maximum(var_g, 0.0)) / np.maximum(mean_g, 1.0)
    # shading: the brightness-weighted centroid's offset from the plain one, over the radius,
    # times 4 (a brightness plane I = a (1 + k x / r) over a disc gives k): a sunlit dome is
    # bright on one side, a flat patch is not (used per flight, see survey)
    xs, ys = _subsample_grid(labels.shape)
    xs, ys = xs[on], ys[on]
    sg = np.maximum(np.bincount(lab_s, weights=g, minlength=n), 1e-9)
    # against the component's own centroid (from connectedComponentsWithStats)
    off_x = np.bincount(lab_s, weights=g * xs, minlength=n) / sg - cents[:, 0]
    off_y = np.bincount(lab_s, weights=g * ys, minlength=n) / sg - cents[:, 1]
    r_l = np.sqrt(np.maximum(stats[:, cv2.CC_STAT_AREA], 1) / math.pi)
    shade_x, shade_y = 4.0 * off_x / r_l, 4.0 * off_y / r_l
    cand = cand[texture[cand] >= 0.8 * cfg.min_texture]
    if len(cand) == 0:
        return Detections.empty(thr)
    dist = None
    if cfg.separation == "distance":
        dist = cv2.distanceTransform(mask, cv2.DIST_L2, 3)
        kk = max(3, 2 * int(round(0.5 * r_min)) + 1)
        dil = cv2.dilate(dist, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kk, kk)))
        py, px = np.nonzero((dist >= dil) & (dist >= 0.6 * r_min))
        plab = labels[py, px]
        peaks_of = np.bincount(plab, minlength=n)
    rows = []
    for lab in cand:
        x, y, w, h, a = stats[lab]
        sub = labels[y : y + h, x : x + w] == lab
        centres = None
        if dist is not None and peaks_of[lab] > 1:
            sel = plab == lab
            centres = _suppress(px[sel], py[sel], dist[py[sel], px[sel]])
        if centres is None or len(centres) < 2:
            circ, sol = _shape(sub)
            rows.append(
                (
                    cents[lab, 0],
                    cents[lab, 1],
                    a,
                    x,
                    y,
                    w,
                    h,
                    circ,
                    sol,
                    mean_idx[lab],
                    texture[lab],
                    shade_x[lab],
                    shade_y[lab],
                )
            )
            continue
        yy, xx = np.nonzero(sub)
        owner = power_owner(xx, yy, centres[:, 0] - x, centres[:, 1] - y, centres[:, 2])
        while True:
            parts = np.bincount(owner, minlength=len(centres))
            small = parts < 0.12 * parts.max()  # a sliver at a neck: not a crown
            if not small.any() or len(centres) - small.sum() < 1:
                break
            # only the slivers' pixels change hands: every other pixel's disc of least power
            # is kept, and stays the least among those kept
            moved = small[owner]
            owner = (np.cumsum(~small) - 1)[owner]
            centres = centres[~small]
            owner[moved] = power_owner(
                xx[moved], yy[moved], centres[:, 0] - x, centres[:, 1] - y, centres[:, 2]
            )
        # each part's pixels once, in the order np.nonzero gave them (a mask per part would
        # read the whole component once per part: a grass blob of a frame's size and its
        # hundred peaks cost 50 ms a frame that way)
        by_owner = np.argsort(owner, kind="stable")
        ends = np.searchsorted(owner[by_owner], np.arange(len(centres) + 1))
        for j in range(len(centres)):
            mj = by_owner[ends[j] : ends[j + 1]]
            if len(mj) < 0.25 * math.pi * r_min**2:
                continue
            qx, qy = xx[mj], yy[mj]
            x0, y0 = int(qx.min()), int(qy.min())
            part = np.zeros((int(qy.max()) - y0 + 1, int(qx.max()) - x0 + 1), bool)
            part[qy - y0, qx - x0] = True
            circ, sol = _shape(part)
            circ = max(circ, 0.5)  # the cut between crowns is straight: judge the shape less
            gv = grey[y + qy, x + qx].astype(np.float32)
            rq = math.sqrt(len(qx) / math.pi)
            wsum = max(float(gv.sum()), 1e-9)
            sx_ = 4.0 * (float((gv * qx).sum()) / wsum - float(qx.mean())) / rq
            sy_ = 4.0 * (float((gv * qy).sum()) / wsum - float(qy.mean())) / rq
            rows.append(
                (
                    float(qx.mean() + x),
                    float(qy.mean() + y),
                    float(len(qx)),
                    x + qx.min(),
                    y + qy.min(),
                    qx.max() - qx.min() + 1,
                    qy.max() - qy.min() + 1,
                    circ,
                    sol,
                    float(idx[y + qy, x + qx].mean()),
                    float(gv.std() / max(float(gv.mean()), 1.0)),
                    sx_,
                    sy_,
                )
            )
    if not rows:
        return Detections.empty(thr)
    arr = np.array(rows, float)
    cx, cy, a, bx, by, bw, bh, circ, sol, mean_idx, texture, shx, shy = arr.T
    inv = 1.0 / s
    uv = to_full_res(np.column_stack([cx, cy]), s)
    area_full = a * inv * inv
    radius_px = np.sqrt(area_full / math.pi)
    diam = 2.0 * radius_px * (gsd_m if gsd_at is None else np.asarray(gsd_at(uv), float))
    bbox = np.column_stack([bx * inv, by * inv, bw * inv, bh * inv]).round().astype(int)
    Ww, Hw = idx.shape[1], idx.shape[0]
    mw = cfg.edge_margin_px * s
    partial = (bx <= mw) | (by <= mw) | (bx + bw >= Ww - mw) | (by + bh >= Hw - mw)
    score = np.clip(mean_idx, 0, 1) * np.clip(sol, 0, 1)
    ok = diam <= cfg.max_diameter_m
    ok &= np.where(partial, diam >= 0.5 * cfg.min_diameter_m, diam >= cfg.min_diameter_m)
    # weeds (ragged, thin) and strips (long) out by shape; cut canopies keep a pass
    shape_ok = (circ >= cfg.min_circularity) & (sol >= cfg.min_solidity)
    ok &= shape_ok | partial
    # a crown is a lit, leafy dome; a weed or a strip of cover crop is a flat green patch
    ok &= texture >= cfg.min_texture
    d = Detections(
        uv,
        area_full,
        radius_px,
        diam,
        bbox,
        partial.astype(bool),
        score,
        circ,
        sol,
        thr,
        np.column_stack([shx, shy]),
    )
    return d.take(ok)


_GRIDS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _subsample_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """x and y of every other pixel of an image of ``shape``, flattened (cached per shape)."""
    grid = _GRIDS.get(shape)
    if grid is None:
        ys, xs = np.mgrid[0 : shape[0] : 2, 0 : shape[1] : 2]
        grid = (xs.ravel().astype(np.float64), ys.ravel().astype(np.float64))
        if len(_GRIDS) > 16:
            _GRIDS.clear()
        _GRIDS[shape] = grid
    return grid


def _suppress(px: np.ndarray, py: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Distance peaks of one component, strongest first, dropping any closer than 0.75 of the
    larger radius to a kept one: one peak per crown. Returns (K, 3) of x, y, radius."""
    order = np.argsort(-r, kind="stable")
    kept: list[tuple[float, float, float]] = []
    r_top = float(r[order[0]])
    for i in order:
        x, y, ri = float(px[i]), float(py[i]), float(r[i])
        if ri < 0.35 * r_top:  # a bump on the outline or a neck, not a crown of its own
            break
        if all((x - kx) ** 2 + (y - ky) ** 2 > (0.75 * max(ri, kr)) ** 2 for kx, ky, kr in kept):
            kept.append((x, y, ri))
    return np.array(kept)


# points per block of the power diagram's product: a block's K scores stay in the cache (a
# frame-sized blob of green ground and its hundred peaks is 15 M scores, 120 MB at once)
POWER_BLOCK = 8192


def power_owner(
    x: np.ndarray, y: np.ndarray, cx: np.ndarray, cy: np.ndarray, r: np.ndarray
) -> np.ndarray:
    """For each point (``x``, ``y``: (N,)) the index of the disc (centres ``cx``, ``cy``,
    radii ``r``: (K,)) minimising the power |p - c|^2 - r^2: the power diagram's cell (N,) int.
    |p|^2 is the same for every disc, so the cell minimises -2 p.c + |c|^2 - r^2, one matrix
    product per block of points (8 times faster than the squared differences for 150,000
    points and 100 discs, the same cells)."""
    P = np.column_stack([x, y, np.ones(len(x))]).astype(np.float64)
    M = np.vstack([-2.0 * cx, -2.0 * cy, cx * cx + cy * cy - r * r]).astype(np.float64)
    owner = np.empty(len(x), np.int64)
    for a in range(0, len(x), POWER_BLOCK):
        owner[a : a + POWER_BLOCK] = np.argmin(P[a : a + POWER_BLOCK] @ M, axis=1)
    return owner


def _shape(sub: np.ndarray) -> tuple[float, float]:
    """Circularity (4 pi A / P^2) and solidity (A / convex hull area) of a region mask."""
    m8 = sub.astype(np.uint8)
    contours, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    c = max(contours, key=cv2.contourArea)
    a = float(sub.sum())
    per = cv2.arcLength(c, True)
    hull = cv2.contourArea(cv2.convexHull(c))
    circ = min(1.0, 4 * math.pi * a / (per * per)) if per > 0 else 0.0
    sol = min(1.0, a / hull) if hull > 0 else 0.0
    return circ, sol


def _blobs(idx, mask, thr, s, gsd_m, r_min, r_max, cfg, size, gsd_at=None) -> Detections:
    """Multi-scale LoG peaks of the index image inside the vegetation mask."""
    W, H = size
    # work at a resolution where the smallest crown is ~4 px in radius
    f = min(1.0, 4.0 / max(r_min, 1e-6)) if r_min > 4.0 else 1.0
    img = cv2.resize(idx, None, fx=f, fy=f, interpolation=cv2.INTER_AREA) if f < 1.0 else idx
    m = (
        cv2.resize(mask, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_NEAREST)
        if f < 1.0
        else mask
    )
    rmin, rmax = r_min * f, r_max * f
    sig = np.geomspace(max(rmin / math.sqrt(2), 1.0), max(rmax / math.sqrt(2), 1.5), 8)
    stack = []
    for sg in sig:
        g = cv2.GaussianBlur(img, (0, 0), sg)
        stack.append(-(sg * sg) * cv2.Laplacian(g, cv2.CV_32F))
    resp = np.stack(stack)  # (S, h, w), high at bright blobs of radius ~ sqrt(2) sigma
    mx = resp.copy()
    for i in range(len(sig)):
        mx[i] = cv2.dilate(resp[i], np.ones((3, 3), np.uint8))
    mx = np.maximum(mx, np.roll(mx, 1, axis=0))
    mx = np.maximum(mx, np.roll(mx, -1, axis=0))
    strength = 0.15 * float(np.percentile(resp.max(axis=0), 99)) if resp.size else 0.0
    si, yy, xx = np.nonzero((resp >= mx) & (resp > max(strength, 1e-4)))
    keep = m[yy, xx] > 0
    si, yy, xx = si[keep], yy[keep], xx[keep]
    if len(si) == 0:
        return Detections.empty(thr)
    r = math.sqrt(2) * sig[si]
    val = resp[si, yy, xx]
    # overlapping blobs: keep the stronger (a blob inside a crown is a frond, not a crown)
    order = np.argsort(-val)
    kept: list[int] = []
    for i in order:
        if all(
            (xx[i] - xx[j]) ** 2 + (yy[i] - yy[j]) ** 2
            > (cfg.blob_min_spacing * max(r[i], r[j])) ** 2
            for j in kept
        ):
            kept.append(i)
    k = np.array(kept)
    scale = 1.0 / (s * f)
    uv = to_full_res(np.column_stack([xx[k], yy[k]]), s * f)
    radius_px = r[k] * scale
    diam = 2 * radius_px * (gsd_m if gsd_at is None else np.asarray(gsd_at(uv), float))
    area = math.pi * radius_px**2
    bbox = np.column_stack(
        [uv[:, 0] - radius_px, uv[:, 1] - radius_px, 2 * radius_px, 2 * radius_px]
    )
    margin = cfg.edge_margin_px
    partial = (
        (bbox[:, 0] < -margin)
        | (bbox[:, 1] < -margin)
        | (bbox[:, 0] + bbox[:, 2] > W + margin)
        | (bbox[:, 1] + bbox[:, 3] > H + margin)
    )
    score = np.clip(val[k] / (val.max() + 1e-9), 0, 1)
    ones = np.ones(len(k))
    d = Detections(
        uv, area, radius_px, diam, bbox.round().astype(int), partial, score, ones, ones, thr
    )
    return d.take((diam >= cfg.min_diameter_m) & (diam <= cfg.max_diameter_m))

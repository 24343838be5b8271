"""A crown's height and ground position from its motion parallax in frames with known poses.

Each observation of a crown is a ray from the camera centre ``C`` through the crown's pixel,
geotagged where it meets a horizontal reference plane ``z0`` (the flat geotag ``g``). A crown
whose centre stands ``h`` above that plane, at ``X`` (ENU, horizontal), is on the ray at height
``h`` above the plane, so (similar triangles, ``H = C_z - z0``)::

    g = X + h * q,    q = (g - C_xy) / H

``q`` is the ray's horizontal run per metre of drop (0 at nadir, tan of the off-nadir angle at
the edge). As the drone flies over a crown, ``q`` sweeps from one side to the other and the flat
geotags slide with it: a straight line in ``q`` whose slope is the height and whose intercept is
the position. Over a track's frames this is a linear least-squares fit in three unknowns (the
residual motion of the crown against the ground-plane motion the poses predict, in ground
units), solved for all tracks at once from per-track sums.

Error budget (see docs/geometry.md): a pose error that is the same over a pass (GNSS offset,
attitude bias, a sync offset at constant speed) moves ``g`` by the same vector in every frame
and goes into ``X``, not ``h``; a yaw error moves ``g`` across ``q``, which the fit does not
see (first order). What reaches ``h`` is what varies with ``q``: attitude noise (per frame,
correlated over about ``FRAMES_PER_INDEPENDENT_SAMPLE`` frames), the detector's centroid noise,
and a focal length error ``e`` (relative), which scales ``g - C`` and reads as a height of
``-e * H``. An error ``dH`` of the camera's reported height above the ground reads as a height
of ``+dH`` exactly (a consumer GNSS or barometer drifts by metres): so the ground itself is
fitted too. :class:`GroundParallax` follows the image corners that the camera-motion step
tracks from frame to frame (off the detected crowns: mostly the ground), fits each corner's
track the same way, and the crowns' heights are taken against the median of the ground
corners seen over the same frames near the crown (:class:`GroundReference`): on a slope the
ground beside a crown, not the ground of the whole frame. Every error common to a frame
(height, attitude, sync) then cancels; the positions keep the fitted height, which is what puts
the crown where its rays meet under the reported poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "FIT_PLANE_Z",
    "CrownHeights",
    "GroundParallax",
    "GroundReference",
    "fit_crown_heights",
    "group_median",
    "onto_plane",
]

# every parallax fit of a flight, the crowns' and the ground corners', is on this one plane
# (ENU z, m: the home altitude's), whatever plane each frame's geotags are on (a DEM's height
# under the view changes from frame to frame): heights come out above it, and a crown's
# height above the ground is its own less the ground corners' beside it
FIT_PLANE_Z = 0.0

# observations further than this many robust sigmas from their track's line are outliers (a
# blurred frame, a crown split badly for a frame)
OUTLIER_SIGMAS = 3.0
# never call a residual an outlier below this (m): the detector's own centroid noise
MIN_OUTLIER_M = 0.05
ROBUST_PASSES = 2
# then passes with each ray's run taken from the fitted crown (see fit_crown_heights)
RAY_PASSES = 2
# the fit needs the crown seen from different angles: below this spread of q (the ray's
# horizontal run per metre of drop) the height is not determined
MIN_Q_SPREAD = 0.03


@dataclass(frozen=True)
class CrownHeights:
    """Per group (K): position on the crown's own plane (K, 2) ENU m, height above the reference
    plane (K,) m and its standard deviation (K,) m (NaN where not determined), the observations
    used (K,), the spread of their viewing angles (K,) (std of ``q``) and the inliers' residual
    about the fitted line (K,) m (RMS per axis; NaN where not determined): how far the crown's
    geotags wander from those of one rigid point."""

    xy_enu: np.ndarray
    height_m: np.ndarray
    height_sd_m: np.ndarray
    used: np.ndarray
    q_spread: np.ndarray
    residual_m: np.ndarray


def _sums(group: np.ndarray, k: int, w: np.ndarray, q: np.ndarray, g: np.ndarray):
    def s(x: np.ndarray) -> np.ndarray:
        return np.bincount(group, weights=w * x, minlength=k)

    W = np.bincount(group, weights=w, minlength=k)
    Wd = np.maximum(W, 1e-12)
    qm = np.stack([s(q[:, 0]), s(q[:, 1])], 1) / Wd[:, None]
    gm = np.stack([s(g[:, 0]), s(g[:, 1])], 1) / Wd[:, None]
    dq = q - qm[group]
    dg = g - gm[group]
    sqq = s((dq * dq).sum(1))
    sqg = s((dq * dg).sum(1))
    return W, qm, gm, sqq, sqg


def fit_crown_heights(
    group: np.ndarray,
    flat_xy: np.ndarray,
    camera_xy: np.ndarray,
    camera_height_m: np.ndarray,
    n_groups: int | None = None,
    correlated_frames: float = 1.0,
) -> CrownHeights:
    """Fit ``g = X + h q`` per group (a track) by robust least squares.

    ``group`` (N,) int in [0, K): which track each observation is of; ``flat_xy`` (N, 2) its
    geotag on the reference plane (ENU m); ``camera_xy`` (N, 2) the camera centre's horizontal
    position and ``camera_height_m`` (N,) its height above the reference plane (m).
    ``correlated_frames``: consecutive observations share their pose errors, so about one in
    this many is independent; the standard deviation is inflated to match.

    >>> import numpy as np
    >>> cam = np.array([[0.0, y] for y in (-8.0, -4.0, 0.0, 4.0, 8.0)])
    >>> X, h, H = np.array([3.0, 1.0]), 2.5, 30.0  # a crown 2.5 m up, 3 m beside the track
    >>> g = X + h * (X - cam) / (H - h)  # where its rays meet the plane
    >>> fit = fit_crown_heights(np.zeros(5, int), g, cam, np.full(5, H))
    >>> round(float(fit.height_m[0]), 6), np.round(fit.xy_enu[0], 6).tolist()
    (2.5, [3.0, 1.0])
    """
    group = np.asarray(group, np.int64)
    g = np.asarray(flat_xy, float).reshape(-1, 2)
    k = int(n_groups if n_groups is not None else (group.max() + 1 if len(group) else 0))
    H = np.asarray(camera_height_m, float)
    cam = np.asarray(camera_xy, float).reshape(-1, 2)
    q = (g - cam) / np.maximum(H, 1e-6)[:, None]
    ok = np.isfinite(g).all(1) & np.isfinite(q).all(1) & (H > 0)
    w = ok.astype(float)
    g = np.where(ok[:, None], g, 0.0)
    q = np.where(ok[:, None], q, 0.0)
    cam = np.where(ok[:, None], cam, 0.0)
    Hs = np.where(ok, H, 1.0)
    h = np.zeros(k)
    X = np.zeros((k, 2))
    for i in range(ROBUST_PASSES + 1 + RAY_PASSES):
        if i > ROBUST_PASSES:
            # q from the fitted crown, not from the noisy geotag: a frame's pose error moves g
            # and a q computed from g together, which reads as height (errors in variables)
            hh = np.nan_to_num(h)[group]
            q_fit = (X[group] - cam) / np.maximum(Hs - hh, 1e-6)[:, None]
            q = np.where(np.isfinite(h)[group][:, None] & ok[:, None], q_fit, q)
        W, qm, gm, sqq, sqg = _sums(group, k, w, q, g)
        determined = (W >= 3) & (sqq > 0)
        h = np.where(determined, sqg / np.where(determined, sqq, 1.0), np.nan)
        X = gm - np.nan_to_num(h)[:, None] * qm
        r = np.linalg.norm(g - X[group] - np.nan_to_num(h)[group, None] * q, axis=1)
        # the robust scale of each group's residuals: the median of its inliers' residuals
        med = group_median(group, np.where(w > 0, r, np.nan), k)
        limit = np.maximum(OUTLIER_SIGMAS * 1.4826 * np.nan_to_num(med), MIN_OUTLIER_M)
        w = (ok & (r <= limit[group])).astype(float)
    W, qm, gm, sqq, sqg = _sums(group, k, w, q, g)
    r = g - X[group] - np.nan_to_num(h)[group, None] * q
    rss = np.bincount(group, weights=w * (r * r).sum(1), minlength=k)
    dof = np.maximum(2 * W - 3, 1.0)
    spread = np.sqrt(sqq / np.maximum(W, 1e-12))
    determined = (W >= 3) & (spread >= MIN_Q_SPREAD)
    var = rss / dof / np.where(sqq > 0, sqq, np.inf) * max(correlated_frames, 1.0)
    sd = np.where(determined, np.sqrt(var), np.nan)
    h = np.where(determined, h, np.nan)
    resid = np.where(determined, np.sqrt(rss / dof), np.nan)
    return CrownHeights(X, h, sd, W.astype(int), spread, resid)


def onto_plane(
    flat_xy: np.ndarray, camera_xy: np.ndarray, camera_height_m: np.ndarray, plane_m: np.ndarray
) -> np.ndarray:
    """Flat geotags (N, 2) moved along their rays onto a plane ``plane_m`` (N,) m above the
    reference plane: ``g - h q`` with ``q = (g - C_xy) / H`` (the camera ``H`` (N,) m above
    the reference plane)."""
    g = np.asarray(flat_xy, float).reshape(-1, 2)
    q = (g - np.asarray(camera_xy, float).reshape(-1, 2)) / np.maximum(
        np.asarray(camera_height_m, float), 1e-6
    )[:, None]
    return g - np.asarray(plane_m, float)[:, None] * q


def group_median(group: np.ndarray, x: np.ndarray, k: int) -> np.ndarray:
    """Median of ``x`` (N,) per group (K,), ignoring NaN (NaN for a group with none)."""
    out = np.full(k, np.nan)
    keep = np.isfinite(x)
    if not keep.any():
        return out
    gk, xk = group[keep], x[keep]
    order = np.lexsort((xk, gk))
    gs, xs = gk[order], xk[order]
    starts = np.r_[0, np.flatnonzero(np.diff(gs)) + 1]
    counts = np.diff(np.r_[starts, len(gs)])
    lo = starts + (counts - 1) // 2
    hi = starts + counts // 2
    out[gs[starts]] = 0.5 * (xs[lo] + xs[hi])
    return out


# a ground corner's track is used when followed over this many frames
MIN_CORNER_FRAMES = 8
# the ground beside a crown: a plane fitted (robustly) to the corners within this radius (m)
# of it over its frames, the radius doubled (up to LOCAL_MAX_RADIUS_M) until LOCAL_MIN_CORNERS
# are in it; otherwise the median of the corners over its frames wherever they are. A plane,
# not a median: a crown at the edge of a pass has corners on one side only, and on a slope
# their median is the ground beside it, not under it. Two or three planting distances: enough
# corners that their noise averages out, near enough that a hill (1 m over 100 m) is a plane
LOCAL_RADIUS_M = 12.0
LOCAL_MAX_RADIUS_M = 48.0
LOCAL_MIN_CORNERS = 30
# the ground reference needs this many corner tracks over a crown's frames; otherwise wider
MIN_REFERENCE_CORNERS = 5
# corners followed over the same frames share those frames' pose errors: about one in this
# many is an independent sample of the ground's height
CORNERS_PER_INDEPENDENT = 10
# and looks at least this long either side of a crown's middle frame (s): a single corner's fit
# is noisy (a second of track, the frames' attitude noise), the median of a few hundred is
# not, and the camera's height error drifts slowly (a barometer's or GNSS altitude's random
# walk: tens of centimetres a minute). Chosen on the simulated calm and windy flights (height
# RMSE, windy: 0.51 m at +-4 s, 0.39 at +-8 s, 0.34 at +-16 s, 0.36 at +-32 s)
MIN_REFERENCE_HALF_S = 15.0


@dataclass(frozen=True)
class GroundReference:
    """Fitted heights of the ground corners' tracks (C): first and last frame (C,) int, height
    above the reference plane (C,) m and the fitted position (C, 2) ENU m (None: not kept). A
    crown's height above the ground is its own fitted height less :meth:`at` over its frames
    and beside it."""

    first_frame: np.ndarray
    last_frame: np.ndarray
    height_m: np.ndarray
    fps: float = 25.0  # the video's frame rate (frames per second), for the window
    xy_enu: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.height_m)

    def take(self, which: np.ndarray) -> GroundReference:
        """The corners ``which`` (a mask or indices)."""
        return GroundReference(
            self.first_frame[which],
            self.last_frame[which],
            self.height_m[which],
            self.fps,
            None if self.xy_enu is None else self.xy_enu[which],
        )

    @staticmethod
    def concat(refs: list[GroundReference]) -> GroundReference:
        """One reference of several (a batch's segments), positions kept where all have them."""
        xy = [r.xy_enu for r in refs]
        return GroundReference(
            np.concatenate([r.first_frame for r in refs]),
            np.concatenate([r.last_frame for r in refs]),
            np.concatenate([r.height_m for r in refs]),
            refs[0].fps,
            None if any(x is None for x in xy) else np.concatenate(xy),  # type: ignore[arg-type]
        )

    def in_view(self, frames: np.ndarray) -> np.ndarray:
        """The ground's apparent height (F,) m in the view of each of ``frames`` (F,) int: the
        median of the corner tracks followed through that frame (at least
        ``MIN_REFERENCE_CORNERS``), taken every ``IN_VIEW_STRIDE`` frames and interpolated
        between; NaN more than two strides from a frame with enough. On a slope, where each
        frame's footprint lies; elsewhere the camera's height error."""
        return _in_view(self, frames)

    def at(
        self, first: np.ndarray, last: np.ndarray, xy_enu: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The ground's apparent height (K,) m over each span of frames [first, last] (K,) and
        its standard deviation (K,) m: the median over the corner tracks overlapping it (at
        least ``MIN_REFERENCE_HALF_S`` either side of its middle), the span widened (x2, up
        to 8 times) until ``MIN_REFERENCE_CORNERS`` overlap; the deviation from their robust
        spread over the independent ones (corners seen together share their frames' errors:
        one in ``CORNERS_PER_INDEPENDENT``); NaN where none overlap. With ``xy_enu`` (K, 2),
        where each crown stands, a plane through the overlapping corners beside it instead
        (see :func:`_plane_beside`), where there are enough: the ground under a crown on a
        slope is not the ground of the whole view."""
        first = np.asarray(first, float)
        last = np.asarray(last, float)
        out = np.full(len(first), np.nan)
        sd = np.full(len(first), np.nan)
        if not len(self):
            return out, sd
        order = np.argsort(self.first_frame, kind="stable")
        f0, f1, h = self.first_frame[order], self.last_frame[order], self.height_m[order]
        pos = None
        if xy_enu is not None and self.xy_enu is not None:
            pos = self.xy_enu[order]
            where = np.asarray(xy_enu, float).reshape(-1, 2)
        longest = float((f1 - f0).max())
        for i in range(len(first)):
            half = max(0.5 * (last[i] - first[i]), MIN_REFERENCE_HALF_S * self.fps)
            mid = 0.5 * (first[i] + last[i])
            for _ in range(4):
                a, b = mid - half, mid + half
                # candidates start before b and at most `longest` before a
                j0 = np.searchsorted(f0, a - longest, "left")
                j1 = np.searchsorted(f0, b, "right")
                sel = np.flatnonzero(f1[j0:j1] >= a) + j0
                if len(sel) >= MIN_REFERENCE_CORNERS:
                    local = None
                    if pos is not None and np.isfinite(where[i]).all():
                        local = _plane_beside(sel, pos, h, where[i])
                    if local is not None:
                        out[i], spread, m = local
                    else:
                        hs = h[sel]
                        out[i] = float(np.median(hs))
                        spread = 1.4826 * float(np.median(np.abs(hs - out[i])))
                        m = len(hs)
                    sd[i] = spread / np.sqrt(max(m / CORNERS_PER_INDEPENDENT, 1.0))
                    break
                half *= 2.0
        return out, sd


# the local plane's fit: passes, each dropping corners this many robust sigmas off the last
LOCAL_PASSES = 3
LOCAL_OUTLIER_SIGMAS = 3.0


# the ground in each frame's view is taken every this many frames and interpolated between
IN_VIEW_STRIDE = 5


def _in_view(ref: GroundReference, frames: np.ndarray) -> np.ndarray:
    """See :meth:`GroundReference.in_view`."""
    frames = np.asarray(frames, np.int64)
    out = np.full(len(frames), np.nan)
    if not len(ref) or not len(frames):
        return out
    order = np.argsort(ref.first_frame, kind="stable")
    f0, f1, h = ref.first_frame[order], ref.last_frame[order], ref.height_m[order]
    longest = int((f1 - f0).max())
    lo, hi = int(frames.min()), int(frames.max())
    at = np.arange(lo, hi + 1, IN_VIEW_STRIDE)
    if at[-1] != hi:
        at = np.r_[at, hi]
    val = np.full(len(at), np.nan)
    for i, k in enumerate(at.tolist()):
        j0 = np.searchsorted(f0, k - longest, "left")
        j1 = np.searchsorted(f0, k, "right")
        alive = np.flatnonzero(f1[j0:j1] >= k) + j0
        if len(alive) >= MIN_REFERENCE_CORNERS:
            val[i] = float(np.median(h[alive]))
    ok = np.isfinite(val)
    if ok.any():
        # between the sampled frames (and across a stretch without corners) interpolated
        good = at[ok]
        out = np.interp(frames.astype(float), good.astype(float), val[ok])
        # no corners for a while: the ground there is not known
        j = np.searchsorted(good, frames)
        before, after = good[np.maximum(j - 1, 0)], good[np.minimum(j, len(good) - 1)]
        near = np.minimum(np.abs(frames - before), np.abs(after - frames))
        out[near > 2 * IN_VIEW_STRIDE] = np.nan
    return out


def _plane_beside(
    sel: np.ndarray, pos: np.ndarray, h: np.ndarray, xy: np.ndarray
) -> tuple[float, float, int] | None:
    """The ground's height at ``xy`` (2,) from the corners ``sel`` (positions ``pos`` (C, 2),
    heights ``h`` (C,)) within the smallest local radius holding ``LOCAL_MIN_CORNERS``: a
    least-squares plane, corners off it by ``LOCAL_OUTLIER_SIGMAS`` dropped and refitted.
    Returns (height m, robust spread of the corners about the plane m, corners used), or None
    where no radius up to ``LOCAL_MAX_RADIUS_M`` holds enough."""
    d = pos[sel] - xy
    d2 = (d * d).sum(1)
    r = LOCAL_RADIUS_M
    while r <= LOCAL_MAX_RADIUS_M:
        near = d2 <= r * r
        if near.sum() >= LOCAL_MIN_CORNERS:
            break
        r *= 2.0
    else:
        return None
    A = np.column_stack([np.ones(int(near.sum())), d[near]])
    z = h[sel[near]]
    # started from their median: a least-squares plane through every corner would lean
    # toward a few far off it (on a crown) and then keep them
    med = float(np.median(z))
    spread = 1.4826 * float(np.median(np.abs(z - med)))
    keep = np.abs(z - med) <= max(LOCAL_OUTLIER_SIGMAS * spread, MIN_OUTLIER_M)
    coef = np.array([med, 0.0, 0.0])
    for _ in range(LOCAL_PASSES):
        if keep.sum() < LOCAL_MIN_CORNERS // 2:
            return None
        coef = np.linalg.lstsq(A[keep], z[keep], rcond=None)[0]
        res = z - A @ coef
        spread = 1.4826 * float(np.median(np.abs(res[keep])))
        keep = np.abs(res) <= max(LOCAL_OUTLIER_SIGMAS * spread, MIN_OUTLIER_M)
    return float(coef[0]), spread, int(keep.sum())


# the finished corner fits are joined this many frames' at a time (an hour's frames would
# otherwise keep three small arrays each)
JOIN_DONE = 256


class GroundParallax:
    """Running least-squares sums of ``g = X + h q`` per tracked image corner (see the module
    doc); a corner's fit is kept when its track ends. Memory: the corners in view, and three
    numbers per finished corner track."""

    # sums per corner: n, qx, qy, gx, gy, q.q, q.g, H
    _NS = 8

    def __init__(self, fps: float = 25.0) -> None:
        self.fps = fps
        self._ids = np.zeros(0, np.int64)
        self._sums = np.zeros((0, self._NS))
        self._first = np.zeros(0, np.int64)
        self._last = np.zeros(0, np.int64)
        # each corner's first geotag: its rays' runs are taken to it, not to each frame's own
        # noisy geotag (which would read a frame's pose error as height: errors in variables)
        self._anchor = np.zeros((0, 2))
        self._done: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def add(
        self,
        frame: int,
        ids: np.ndarray,
        flat_xy: np.ndarray,
        camera_xy: np.ndarray,
        camera_height_m: float,
    ) -> None:
        """One frame's corners: ids (P,) int (the same id for the same corner in every frame),
        their geotags on the reference plane (P, 2) m, the camera's position (2,) and height
        above the plane. Corners not given again have ended."""
        ids = np.asarray(ids, np.int64)
        g = np.asarray(flat_xy, float).reshape(-1, 2)
        ok = np.isfinite(g).all(1)
        ids, g = ids[ok], g[ok]
        order = np.argsort(ids)
        ids, g = ids[order], g[order]
        keep = np.isin(self._ids, ids, assume_unique=True)
        if not keep.all():
            if (done := self._fit(~keep)) is not None:
                self._done.append(done)
                if len(self._done) >= JOIN_DONE:  # a frame's four small arrays cost more
                    first, last, h, xy = (np.concatenate(c) for c in zip(*self._done, strict=True))
                    self._done = [(first, last, h, xy)]
            self._ids, self._sums = self._ids[keep], self._sums[keep]
            self._first, self._last = self._first[keep], self._last[keep]
            self._anchor = self._anchor[keep]
        new = ~np.isin(ids, self._ids, assume_unique=True)
        if new.any():
            m = int(new.sum())
            self._ids = np.concatenate([self._ids, ids[new]])
            self._sums = np.vstack([self._sums, np.zeros((m, self._NS))])
            self._first = np.concatenate([self._first, np.full(m, frame)])
            self._last = np.concatenate([self._last, np.full(m, frame)])
            self._anchor = np.vstack([self._anchor, g[new]])
            o = np.argsort(self._ids)
            self._ids, self._sums = self._ids[o], self._sums[o]
            self._first, self._last = self._first[o], self._last[o]
            self._anchor = self._anchor[o]
        if not len(ids):
            return
        at = np.searchsorted(self._ids, ids)
        q = (self._anchor[at] - np.asarray(camera_xy, float)) / max(float(camera_height_m), 1e-6)
        self._sums[at] += np.column_stack(
            [
                np.ones(len(g)),
                q,
                g,
                (q * q).sum(1),
                (q * g).sum(1),
                np.full(len(g), float(camera_height_m)),
            ]
        )
        self._last[at] = frame

    def _fit(
        self, which: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """(first frame, last frame, height, position (., 2)) of the corners ``which`` long and
        wide enough."""
        s = self._sums[which]
        n = s[:, 0]
        long_enough = (self._last[which] - self._first[which] + 1 >= MIN_CORNER_FRAMES) & (
            n >= MIN_CORNER_FRAMES
        )
        s, n = s[long_enough], n[long_enough]
        sq, sg = s[:, 1:3], s[:, 3:5]
        sqq = s[:, 5] - (sq * sq).sum(1) / np.maximum(n, 1)
        sqg = s[:, 6] - (sq * sg).sum(1) / np.maximum(n, 1)
        good = np.sqrt(np.maximum(sqq, 0) / np.maximum(n, 1)) >= MIN_Q_SPREAD
        if not good.any():
            return None
        h_anchor = sqg[good] / sqq[good]
        # runs to the first geotag, which stands on the reference plane, not on the corner's
        # own: the slope is h H / (H - h); undone here (H the mean camera height)
        H = s[good, 7] / n[good]
        h = h_anchor * H / (H + h_anchor)
        # and the intercept is X - c (a - X) with c = h / (H - h) = h_anchor / H (a: the anchor)
        nn = n[good][:, None]
        icpt = sg[good] / nn - h_anchor[:, None] * sq[good] / nn
        c = (h_anchor / H)[:, None]
        xy = (icpt + c * self._anchor[which][long_enough][good]) / (1.0 + c)
        return (
            self._first[which][long_enough][good],
            self._last[which][long_enough][good],
            h,
            xy,
        )

    def reference(self) -> GroundReference:
        """The fitted corner tracks so far, the running ones included (as if they ended here)."""
        done = list(self._done)
        if len(self._ids) and (running := self._fit(np.ones(len(self._ids), bool))) is not None:
            done.append(running)
        if not done:
            z = np.zeros(0)
            return GroundReference(
                z.astype(np.int64), z.astype(np.int64), z, self.fps, np.zeros((0, 2))
            )
        return GroundReference(
            np.concatenate([d[0] for d in done]),
            np.concatenate([d[1] for d in done]),
            np.concatenate([d[2] for d in done]),
            self.fps,
            np.concatenate([d[3] for d in done]),
        )

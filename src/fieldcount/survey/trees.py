"""From tracks to trees: one tree per track, then trees seen on several passes merged.

A track's tree position is the median of its full-canopy ground points (robust to a blurred or
badly split frame); its diameter the median of its full-canopy diameters. Tracks of one tree on
different passes (or fragments within a pass) are merged by a geographic merge: candidate
pairs within the merge radius, closest first, joined unless the two groups were ever visible in
the same frame (then they are two trees) and are more than half the radius apart (closer, they
are two detections of one crown that was split for a few frames).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..config import SurveyConfig
from ..frames.processor import Observations, TrackedVideo, surely_below, views_of
from ..geo.parallax import (
    FIT_PLANE_Z,
    GroundReference,
    fit_crown_heights,
    group_median,
    onto_plane,
)
from ..sizes import size_classes
from ..track.tracker import TrackSummary
from .grid import OFF_GRID, Lattice, fit_lattice, nearest_places, planting_distance

# CE90 of a circular 2D normal error of per-axis sigma s: sqrt(2 ln 10) s
CE90_PER_SIGMA = 2.1460
# consecutive frames' geotags share their attitude and GNSS errors: observations of one track
# count as about one independent sample per this many frames
FRAMES_PER_INDEPENDENT_SAMPLE = 10

__all__ = [
    "TrackTrees",
    "Inventory",
    "tracks_to_points",
    "merge_closest_first",
    "merge_tracks",
    "build_inventory",
]


@dataclass(frozen=True)
class TrackTrees:
    """Per confirmed track (K): id, ENU position (K, 2), spread of its ground points, diameter,
    observations, and the frames it was seen in (for the co-visibility rule); the crown's
    height above the ground from its parallax and that height's standard deviation (K,) m
    (NaN where not determined)."""

    track_id: np.ndarray
    xy_enu: np.ndarray
    spread_m: np.ndarray
    diameter_m: np.ndarray
    observations: np.ndarray
    frames: list[np.ndarray]
    shading_enu: np.ndarray | None = None  # (K, 2): mean sunlit-side vector on the ground
    height_m: np.ndarray | None = None
    height_sd_m: np.ndarray | None = None
    plane_m: np.ndarray | None = None  # (K,) the plane it is placed on, ENU height m
    # (K,) bool: the height is against the ground's own corners (its sd includes theirs), not
    # against the camera's reported height
    ground_referenced: np.ndarray | None = None
    # (K,) bool: its parallax is far likelier that of the ground than that of a tree of its size
    # in this flight (see _ground_like)
    ground_like: np.ndarray | None = None
    # (K,) the parallax fit's height above the ground and its standard deviation, m, however
    # uncertain, in the form of height_m and height_sd_m (which hold the determined ones only;
    # see fits()); NaN: no fit
    fit_height_m: np.ndarray | None = None
    fit_height_sd_m: np.ndarray | None = None
    # (K,) the median of its observations' heights in their frames' relief (m, NaN: none;
    # see fieldcount.video.relief) and how many observations had one
    relief_m: np.ndarray | None = None
    relief_frames: np.ndarray | None = None

    def take(self, keep: np.ndarray) -> TrackTrees:
        """The tracks where ``keep`` (K,) bool is true, every field alike."""
        cols: dict = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, list):
                v = [x for x, k in zip(v, keep, strict=True) if k]
            elif v is not None:
                v = v[keep]
            cols[f.name] = v
        return TrackTrees(**cols)

    def heights(self, systematic_sd_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(height_m, height_sd_m), each (K,), NaN where not estimated; ``systematic_sd_m`` (the
        camera height's error) added in quadrature to the heights not against the ground."""
        return self._with_systematic(self.height_m, self.height_sd_m, systematic_sd_m)

    def fits(self, systematic_sd_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`heights`, for every track's fit however uncertain (``fit_height_m``)."""
        return self._with_systematic(self.fit_height_m, self.fit_height_sd_m, systematic_sd_m)

    def _with_systematic(
        self, h: np.ndarray | None, sd: np.ndarray | None, systematic_sd_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        nan = np.full(len(self.track_id), np.nan)
        h = h if h is not None else nan
        sd = sd if sd is not None else nan
        ref = (
            self.ground_referenced if self.ground_referenced is not None else np.zeros(len(h), bool)
        )
        return h, np.where(ref, sd, np.hypot(sd, systematic_sd_m))


@dataclass(frozen=True)
class Inventory:
    """The deduplicated trees (T): ENU position (T, 2), lat/lon, diameter, class, observations,
    the tracks merged into each, and which tree each track became; crown heights above the
    ground (T,) m with their standard deviations (NaN: not determined)."""

    xy_enu: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    diameter_m: np.ndarray
    size_class: np.ndarray
    observations: np.ndarray
    tracks_per_tree: np.ndarray
    tree_of_track: dict[int, int]
    merge_radius_m: float
    flat_rejected: int = 0
    lattice_joined: int = 0  # pairs joined at one planting-grid place (see _lattice_pass)
    fragments_dropped: int = 0
    ce90_m: np.ndarray | None = None  # (T,) horizontal 90 % error radius, metres
    height_m: np.ndarray | None = None
    height_sd_m: np.ndarray | None = None
    low_rejected: int = 0  # tracks dropped as ground-level green (below min_height_m)
    heightless_dropped: int = 0  # trees dropped without a crown height (see heightless_share)
    # trees without a height or below min_height_m dropped away from the standing trees or off
    # their planting grid (see _away_from_standing)
    outside_dropped: int = 0
    # each kept track's crown plane, ENU height m (None: none; NaN: its geotags' own)
    plane_of_track: dict[int, float] | None = None
    # trees whose tracks together put them at ground level (see _ground_level_trees)
    ground_level_dropped: int = 0
    # trees never shown standing that are pieces of one crown: inside a standing crown, or one
    # of several at one place of the planting grid (see _pieces_of_crowns)
    pieces_dropped: int = 0
    # the ground-level filter was on but stood aside: no crowns of the flight were seen to
    # stand (see build_inventory), so every candidate counted whatever its height
    height_filter_stood_aside: bool = False

    @property
    def count(self) -> int:
        return len(self.xy_enu)


def tracks_to_points(
    tv: TrackedVideo,
    cfg: SurveyConfig | None = None,
    systematic_sd_m: float = 0.0,
    tracks: Sequence[TrackSummary] | None = None,
) -> TrackTrees:
    """One ground point per confirmed track, with its spread, diameter, observations, shading
    and (``cfg.parallax_height``) crown height.

    The point is the crown's position on its own plane from the parallax fit
    (:func:`fieldcount.geo.parallax.fit_crown_heights`) where its height is determined to
    ``cfg.max_height_sd_m``, the diameter then scaled from the reference plane to the crown's;
    otherwise the median of its full-canopy geotags and the track's diameter as measured.
    ``systematic_sd_m``: the camera height's error, for heights not against the ground's
    corners (see :func:`low_crowns`). ``tracks``: the tracks to place (default the flight's
    confirmed ones)."""
    cfg = cfg or SurveyConfig()
    conf = sorted(tv.confirmed if tracks is None else tracks, key=lambda s: s.track_id)
    n = len(conf)
    ids = np.array([s.track_id for s in conf], np.int64)
    first = np.array([s.first_frame for s in conf], np.int64)
    last = np.array([s.last_frame for s in conf], np.int64)
    has = np.zeros(n, bool)  # a track with no full-canopy geotag gives no point
    xy_a, spread_a = np.full((n, 2), np.nan), np.full(n, np.nan)
    nobs, shading = np.zeros(n, int), np.zeros((n, 2))
    frames: list[np.ndarray] = [np.zeros(0, np.int64)] * n
    fit_xy, fit_h, fit_sd = np.full((n, 2), np.nan), np.full(n, np.nan), np.full(n, np.nan)
    geo_plane = np.zeros(n)  # each track's geotag plane above the fit plane (median), m
    relief_a, relief_n = np.full(n, np.nan), np.zeros(n, np.int64)

    def read_windows() -> Iterator[_Window]:  # a window of frames at a time, with their rows
        for pick, obs in tv.track_windows(ids, first, last):
            yield _window_rows(tv, obs, ids, np.sort(pick))

    # a short flight's windows are kept for the second pass, a long one's read again
    kept = list(read_windows()) if len(tv) <= KEEP_WINDOWS_ROWS else None

    def each_window() -> Iterable[_Window]:
        return kept if kept is not None else read_windows()

    # pass 1: each track's median geotag, spread, frames, shading and its own parallax fit
    for w in each_window():
        j = w.tracks
        has[j] = True
        xy_a[j], spread_a[j], nobs[j], shading[j] = w.median_xy, w.spread_m, w.n_obs, w.shading
        relief_a[j], relief_n[j] = w.relief_m, w.relief_frames
        for i, f in zip(j, w.frames, strict=True):
            frames[i] = f
        geo_plane[j] = group_median(w.group, w.plane_z - FIT_PLANE_Z, len(j))
        if cfg.parallax_height and len(j):
            fit = fit_crown_heights(
                w.group, w.flat_xy, w.camera_xy, w.H, len(j),
                correlated_frames=FRAMES_PER_INDEPENDENT_SAMPLE,
            )  # fmt: skip
            fit_xy[j], fit_h[j], fit_sd[j] = fit.xy_enu, fit.height_m, fit.height_sd_m
    diam_a = np.array([s.diameter_m for s in conf], float)
    height = np.full(n, np.nan)
    height_sd = np.full(n, np.nan)
    plane = np.zeros(n)
    referenced = np.zeros(n, bool)
    ground_like = np.zeros(n, bool)
    fit_above, fit_above_sd = np.full(n, np.nan), np.full(n, np.nan)
    if cfg.parallax_height and has.any():
        sure = has & np.isfinite(fit_h) & (fit_sd <= cfg.max_height_sd_m)
        # the ground beside each crown over its frames, against its own parallax (which cancels
        # the camera's height error; on a slope, the ground under the crown, not the home
        # altitude's plane); NaN without a reference
        ref = tv.ground_reference
        ground_h, ref_sd = np.full(n, np.nan), np.full(n, np.nan)
        if ref is not None and len(ref):
            where = np.where(np.isfinite(fit_xy), fit_xy, xy_a)
            ground_h, ref_sd = _ground_beside(ref, first, last, where)
        # without a reference, the plane its frames were geotagged on (the ground, or the
        # crown_height_m guess above it)
        under = np.where(np.isfinite(ground_h), ground_h, np.nan_to_num(geo_plane))
        # every track is placed on a crown plane: its own fit, shrunk toward the flight's crowns
        # (as heights above the ground beside each) where the fit is weak (a crown seen in a
        # few frames, or at the image's edge)
        h_use = np.zeros(n)
        # a crown without a sure fit of its own is placed by its frames' relief too, where
        # that reads it (as a height, scaled to the flight's sure fits)
        rel_h, rel_sd = relief_heights(relief_a, relief_n, fit_h - under, sure)
        # ... where it reads it standing: a relief that reads a crown on the ground failed on
        # it (an untextured crown under an overcast sky moves with the flow of the ground
        # around it), and green that is on the ground is not counted whatever its plane
        rel_h[~(rel_h >= (cfg.min_height_m or 0.0))] = np.nan
        h_use[has] = under[has] + _shrunk_heights(
            fit_h[has] - under[has], fit_sd[has], sure[has], diam_a[has], rel_h[has], rel_sd
        )
        borrow = _Determined(fit_xy, fit_h, sure)
        above, scale = np.full(n, np.nan), np.full(n, np.nan)
        # pass 2: the placing heights (an undetermined track may take a determined crown's,
        # from any pass of the flight), each track moved onto its plane
        for w in each_window():
            j = w.tracks
            h_use[j] = borrow.heights(w, h_use)
            on_plane = onto_plane(w.flat_xy, w.camera_xy, w.H, h_use[j][w.group])
            k = len(j)
            placed = np.stack(
                [
                    group_median(w.group, on_plane[:, 0], k),
                    group_median(w.group, on_plane[:, 1], k),
                ],
                1,
            )
            xy_a[j] = np.where(np.isfinite(placed), placed, xy_a[j])
            sp = group_median(w.group, np.linalg.norm(on_plane - xy_a[j][w.group], axis=1), k)
            spread_a[j] = np.where(np.isfinite(sp), sp, spread_a[j])
            above[j] = group_median(w.group, np.nan_to_num(FIT_PLANE_Z - w.ground_z), k)
            # the diameter was measured on its frame's plane: a crown nearer the camera is
            # smaller
            scale[j] = group_median(
                w.group, (w.H - h_use[j][w.group]) / np.maximum(w.H_geotag, 1e-6), k
            )
        plane = FIT_PLANE_Z + h_use
        # above the ground: against the ground beside it (above), else the reference plane's
        # height above the ground (the global crown_height_m guess)
        above = np.where(np.isfinite(ground_h), -ground_h, above)
        referenced = np.isfinite(ref_sd)
        fit_above = fit_h + above
        fit_above_sd = np.hypot(fit_sd, np.nan_to_num(ref_sd))
        height = np.where(sure, fit_above, np.nan)
        height_sd = np.where(sure, fit_above_sd, np.nan)
        if cfg.min_height_m is not None:
            fit_sd_all = np.hypot(fit_above_sd, np.where(referenced, 0.0, systematic_sd_m))
            ground_like = _ground_like(
                fit_above, fit_sd_all, height, sure, diam_a, cfg.min_height_m
            )
        diam_a = diam_a * np.where(np.isfinite(scale), scale, 1.0)
    return TrackTrees(
        ids[has],
        xy_a[has],
        spread_a[has],
        diam_a[has],
        nobs[has],
        [f for f, h in zip(frames, has, strict=True) if h],
        shading[has],
        height[has],
        height_sd[has],
        plane[has],
        referenced[has],
        ground_like[has],
        fit_above[has],
        fit_above_sd[has],
        relief_a[has],
        relief_n[has],
    )


def _ground_beside(
    ref: GroundReference, first: np.ndarray, last: np.ndarray, xy_enu: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The ground's height (K,) m beside each track (its frames [first, last] (K,), its place
    (K, 2) ENU m) and its deviation (K,): the whole view's ground over its frames (precise,
    but on a slope not the ground under it) plus the local plane's departure from it (see
    ``GroundReference.at``), shrunk toward none by how much this flight's departures vary
    beyond the local planes' own noise (empirical Bayes: tau^2 / (tau^2 + sd^2), tau^2 the
    departures' robust variance less their noise's). Flat ground: the whole view's precision;
    a hillside: the local planes. The departures' flight-wide median is not taken for ground:
    on flat ground it is what the corners beside the crowns read differently from the rest
    (+0.04 m on the simulated calm flight at 30 m; 0.00 m on the high flights at 100 m,
    where it was +0.08-0.18 m before the corners' windows were kept off small crowns), not
    the ground."""
    whole, whole_sd = ref.at(first, last)
    if ref.xy_enu is None:
        return whole, whole_sd
    local, local_sd = ref.at(first, last, xy_enu)
    dep = local - whole
    ok = np.isfinite(dep) & np.isfinite(local_sd)
    if ok.sum() < MIN_HEIGHT_POPULATION:
        return whole, whole_sd
    level = float(np.median(dep[ok]))
    spread2 = (1.4826 * float(np.median(np.abs(dep[ok] - level)))) ** 2 + level**2
    tau2 = max(spread2 - float(np.median(local_sd[ok] ** 2)), 0.0)
    w = np.where(ok, tau2 / np.maximum(tau2 + np.nan_to_num(local_sd) ** 2, 1e-12), 0.0)
    out = whole + np.where(ok, w * dep, 0.0)
    sd = np.where(ok, np.hypot(w * np.nan_to_num(local_sd), (1.0 - w) * whole_sd), whole_sd)
    return out, sd


# a flight with fewer observations than this is read into its windows once and kept (both
# passes use them); a longer one reads them again for the second pass
KEEP_WINDOWS_ROWS = 100_000


@dataclass(frozen=True)
class _Window:
    """One window's tracks (K,) (indices into the confirmed tracks, ascending) and their
    full-canopy geotag rows (N,), grouped by track in that order (``group`` (N,) in [0, K))."""

    tracks: np.ndarray
    median_xy: np.ndarray  # (K, 2) median geotag on the reference plane, ENU m
    spread_m: np.ndarray  # (K,) median distance of the geotags from it
    n_obs: np.ndarray  # (K,) observations, partial ones included
    shading: np.ndarray  # (K, 2) mean sunlit-side direction
    frames: list[np.ndarray]  # (K) each track's frames, ascending
    group: np.ndarray
    flat_xy: np.ndarray  # (N, 2) geotags moved along their rays onto the fit plane
    camera_xy: np.ndarray  # (N, 2) camera centre
    H: np.ndarray  # (N,) camera height above the fit plane (FIT_PLANE_Z)
    H_geotag: np.ndarray  # (N,) camera height above the geotag's own plane (its frame's)
    plane_z: np.ndarray  # (N,) the geotag's plane, ENU height
    ground_z: np.ndarray  # (N,) the ground's ENU height its frame was geotagged on
    relief_m: np.ndarray  # (K,) median height in its frames' relief, m (NaN: none)
    relief_frames: np.ndarray  # (K,) its observations with a height in the relief


def _window_rows(tv: TrackedVideo, obs: Observations, ids: np.ndarray, pick: np.ndarray) -> _Window:
    """The rows of tracks ``ids[pick]`` among ``obs`` (every observation of them)."""
    tid, g, fr = obs.track_id, obs.ground_enu, obs.frame
    ok = ~obs.partial & np.isfinite(g[:, 0])
    order = np.argsort(tid, kind="stable")
    st = tid[order]
    lo = np.searchsorted(st, ids[pick], "left")
    hi = np.searchsorted(st, ids[pick], "right")
    keep, used, med, spread, nobs, shade, frames = [], [], [], [], [], [], []
    rel_med, rel_n = [], []
    relief = obs.relief_m
    for i, a, b in zip(pick, lo, hi, strict=True):
        rows = order[a:b]
        m = rows[ok[rows]]
        if not len(m):
            continue
        pts = g[m, :2]
        c = np.median(pts, axis=0)
        keep.append(i)
        used.append(m)
        med.append(c)
        spread.append(float(np.median(np.linalg.norm(pts - c, axis=1))))
        nobs.append(int(b - a))
        shade.append(obs.shading_enu[m].mean(axis=0))
        frames.append(np.unique(fr[rows]))
        r = relief[rows]
        r = r[np.isfinite(r)]
        rel_med.append(float(np.median(r)) if len(r) else np.nan)
        rel_n.append(len(r))
    rows = np.concatenate(used) if used else np.zeros(0, int)
    group = np.repeat(np.arange(len(keep)), [len(m) for m in used]).astype(np.int64)
    C, ground_z = tv.cameras_at(fr[rows])
    plane_z = g[rows, 2]
    H_geotag = C[:, 2] - plane_z
    # every fit on one plane: a frame's plane may differ from the next's (a DEM under the view)
    with np.errstate(invalid="ignore", divide="ignore"):
        flat = onto_plane(g[rows, :2], C[:, :2], H_geotag, FIT_PLANE_Z - plane_z)
    return _Window(
        np.array(keep, np.int64),
        np.array(med).reshape(-1, 2),
        np.array(spread, float),
        np.array(nobs, int),
        np.array(shade).reshape(-1, 2),
        frames,
        group,
        flat,
        C[:, :2],
        C[:, 2] - FIT_PLANE_Z,
        H_geotag,
        plane_z,
        ground_z,
        np.array(rel_med, float),
        np.array(rel_n, np.int64),
    )


# the prior of the flight's crown heights needs this many determined tracks
MIN_HEIGHT_POPULATION = 5
# the prior's spread is never taken narrower than this (m): crowns of one orchard differ
MIN_POPULATION_SD_M = 0.3
# the spread of the prior taken from uncertain fits only (m)
WEAK_PRIOR_SD_M = 1.0


def _height_prior(
    h: np.ndarray, members: np.ndarray, diameter_m: np.ndarray
) -> tuple[np.ndarray, float]:
    """The flight's crown-height prior for every track (K,) m and its spread (m), from the
    heights ``h`` of the ``members`` (K,) bool (at least ``MIN_HEIGHT_POPULATION``): a
    least-squares line in the diameter where the wider crowns stand taller (the allometry of
    one orchard; its predictions kept within the members' range), else their median; the
    spread is the residuals' robust one, at least ``MIN_POPULATION_SD_M``."""
    d = np.asarray(diameter_m, float)
    hp = np.full(len(h), float(np.median(h[members])))
    ref = members & np.isfinite(d)
    if ref.sum() >= MIN_HEIGHT_POPULATION and np.ptp(d[ref]) > 0:
        slope, icpt = np.polyfit(d[ref], h[ref], 1)
        if slope > 0:  # only the allometry trees have: a wider crown, a taller tree
            pred = np.clip(icpt + slope * d, h[members].min(), h[members].max())
            hp = np.where(np.isfinite(d), pred, hp)
    resid = h[members] - hp[members]
    sp = max(1.4826 * float(np.median(np.abs(resid - np.median(resid)))), MIN_POPULATION_SD_M)
    return hp, sp


# the relief's readings are scaled to heights on the sure fits of at least this height (m): on
# lower crowns a ratio is mostly the two readings' noise
RELIEF_SCALE_MIN_M = 1.0
# a relief's height is never taken surer than this (m): its readings of one crown come from a
# few carried maps, and the frames' reliefs share the poses' errors
RELIEF_MIN_SD_M = 0.15


def relief_heights(
    relief_m: np.ndarray, relief_frames: np.ndarray, fit_m: np.ndarray, sure: np.ndarray
) -> tuple[np.ndarray, float]:
    """Each track's height (K,) m above the ground from its frames' relief (the median of its
    observations' readings ``relief_m`` (K,) m, over ``relief_frames`` (K,) of them; NaN where
    fewer than ``RELIEF_MIN_OBSERVATIONS``), and that height's standard deviation (m).

    A relief reads a crown at a share of its height that depends on the flight (the dense
    flow's patches blur a crown's edge into the ground beside it; a small crown reads lower):
    the readings are divided by their median ratio to the parallax fits ``fit_m`` (K,) m of
    the ``sure`` (K,) bool tracks at least ``RELIEF_SCALE_MIN_M`` high, and the deviation is
    the robust spread of the scaled readings about those fits (at least ``RELIEF_MIN_SD_M``).
    Fewer than ``MIN_HEIGHT_POPULATION`` such tracks: no heights (all NaN), the spread NaN."""
    n = len(relief_m)
    with np.errstate(invalid="ignore"):
        tells = (relief_frames >= RELIEF_MIN_OBSERVATIONS) & np.isfinite(relief_m)
        ref = tells & sure & np.isfinite(fit_m) & (fit_m >= RELIEF_SCALE_MIN_M)
    if ref.sum() < MIN_HEIGHT_POPULATION:
        return np.full(n, np.nan), float("nan")
    ratio = float(np.median(relief_m[ref] / fit_m[ref]))
    if not ratio > 0:  # a relief that reads the crowns at or below the ground tells nothing
        return np.full(n, np.nan), float("nan")
    resid = relief_m[ref] / ratio - fit_m[ref]
    sd = max(1.4826 * float(np.median(np.abs(resid - np.median(resid)))), RELIEF_MIN_SD_M)
    return np.where(tells, relief_m / ratio, np.nan), sd


def _shrunk_heights(
    h: np.ndarray,
    sd: np.ndarray,
    sure: np.ndarray,
    diameter_m: np.ndarray,
    relief_m: np.ndarray | None = None,
    relief_sd_m: float = float("nan"),
) -> np.ndarray:
    """Each track's height (K,) for placing it: its own fit combined (inverse variance) with a
    prior from the flight's determined crowns, and for a track not ``sure`` with its relief's
    height ``relief_m`` (K,) m (NaN: none) at ``relief_sd_m`` (see :func:`relief_heights`);
    a track with neither gets the prior. The prior
    follows the crown's diameter where the flight's crowns show that a wider crown stands
    taller (a least-squares line through the determined tracks, its predictions kept within
    their range), with the robust spread of the residuals (at least ``MIN_POPULATION_SD_M``).
    Fewer than ``MIN_HEIGHT_POPULATION`` determined crowns: the median of the fitted ones, with
    a spread of ``WEAK_PRIOR_SD_M``; fewer fitted ones than that: no prior (0 where no fit,
    the reference plane)."""
    fitted = np.isfinite(h) & np.isfinite(sd) & (sd > 0)
    if sure.sum() < MIN_HEIGHT_POPULATION:
        # too few sure crowns for a prior (a short flight): the uncertain fits' median, taken
        # loosely, is still nearer the crowns than the reference plane is
        if fitted.sum() < MIN_HEIGHT_POPULATION:
            return np.where(sure, h, 0.0)
        hp0 = float(np.median(h[fitted]))
        w_own = np.where(fitted, 1.0 / np.where(fitted, sd, 1.0) ** 2, 0.0)
        w0 = 1.0 / WEAK_PRIOR_SD_M**2
        return (np.where(fitted, h, 0.0) * w_own + hp0 * w0) / (w_own + w0)
    hp, sp = _height_prior(h, sure, diameter_m)
    w_own = np.where(fitted, 1.0 / np.where(fitted, sd, 1.0) ** 2, 0.0)
    w_pop = 1.0 / sp**2
    rel = np.zeros(len(h)) if relief_m is None else relief_m
    read = ~sure & np.isfinite(rel) & np.isfinite(relief_sd_m)
    w_rel = np.where(read, 1.0 / relief_sd_m**2, 0.0)
    num = np.where(fitted, h, 0.0) * w_own + hp * w_pop + np.where(read, rel, 0.0) * w_rel
    return num / (w_own + w_pop + w_rel)


# ground-level green stands 0 to min_height_m: its heights spread about this much (m)
GROUND_SPREAD_M = 0.15
# a track is ground-level when its parallax is this many times likelier the ground's than a
# tree's of its size (strong evidence: a young tree among tall ones is kept)
GROUND_ODDS = 20.0
# ... and a tree (all its tracks' heights combined, see _ground_level_trees) when its parallax is
# likelier the ground's than a tree's of its size: the passes together are the whole evidence
GROUND_ODDS_TREE = 1.0


def _ground_like(
    h: np.ndarray,
    sd: np.ndarray,
    tree_h: np.ndarray,
    sure: np.ndarray,
    diameter_m: np.ndarray,
    min_height_m: float,
    odds: float = GROUND_ODDS,
) -> np.ndarray:
    """Tracks (K,) whose fitted height ``h`` +- ``sd`` (above the ground, NaN: none) below
    ``min_height_m`` is ``odds`` times likelier for ground-level green (normal about 0,
    ``GROUND_SPREAD_M``) than for a tree of its diameter in this flight: the prior of the sure
    crowns that stand above ``min_height_m`` (their heights ``tree_h`` against their diameters,
    a line where the wider stand taller, with its robust spread). A green patch three metres
    wide that stays on the ground is no tree, even where its own fit alone cannot say it."""
    prior = _tree_prior(tree_h, sure, diameter_m, min_height_m)
    if prior is None:
        return np.zeros(len(h), bool)
    return _likelier_ground(h, sd, prior[0], prior[1], min_height_m, odds)


def _tree_prior(
    tree_h: np.ndarray, sure: np.ndarray, diameter_m: np.ndarray, min_height_m: float
) -> tuple[np.ndarray, float] | None:
    """The height a tree of each diameter has in this flight ((K,) m) and its spread (m),
    from the sure crowns standing above ``min_height_m``; None with too few of them."""
    trees = sure & np.isfinite(tree_h) & (tree_h >= min_height_m)
    if trees.sum() < MIN_HEIGHT_POPULATION:
        return None
    return _height_prior(tree_h, trees, diameter_m)


def _likelier_ground(
    h: np.ndarray,
    sd: np.ndarray,
    hp: np.ndarray,
    sp: float,
    min_height_m: float,
    odds: float,
) -> np.ndarray:
    """Where the fit ``h`` +- ``sd`` below ``min_height_m`` is ``odds`` times likelier ground's
    than that of a tree of height ``hp`` (K,) +- ``sp``: (K,) bool (see :func:`_ground_like`)."""
    fitted = np.isfinite(h) & np.isfinite(sd) & (sd > 0)

    def log_normal(x: np.ndarray, mu: np.ndarray | float, s: np.ndarray) -> np.ndarray:
        return -0.5 * ((x - mu) / s) ** 2 - np.log(s)

    hh, ss = np.where(fitted, h, 0.0), np.where(fitted, sd, 1.0)
    lg = log_normal(hh, 0.0, np.hypot(ss, GROUND_SPREAD_M))
    lt = log_normal(hh, hp, np.hypot(ss, sp))
    return fitted & (hh < min_height_m) & (lg - lt > np.log(odds))


# a track without a height of its own looks for a determined crown this close (m) to where the
# flight's prior puts it, and takes that crown's height when its rays pass within RAY_MATCH_M
BORROW_RADIUS_M = 3.0
RAY_MATCH_M = 0.4


class _Determined:
    """The flight's determined crowns (positions on their planes (K, 2) ENU m, heights (K,)
    m, ``sure`` (K,)), for each undetermined track to take the height of the one its rays
    agree with best (another pass of that crown, a fragment of it), if any does within
    ``RAY_MATCH_M``: the flight's prior would put a small tree's second track where the
    typical crown would stand."""

    def __init__(self, xy_enu: np.ndarray, height_m: np.ndarray, sure: np.ndarray):
        self.xy, self.h, self.sure = xy_enu, height_m, sure
        self.idx = np.flatnonzero(sure)
        self.kd = cKDTree(xy_enu[self.idx]) if len(self.idx) else None

    def heights(self, w: _Window, h_use: np.ndarray) -> np.ndarray:
        """Placing heights (K_w,) of a window's tracks, from their own ``h_use`` (K,)."""
        j = w.tracks
        out = h_use[j].copy()
        if self.kd is None:
            return out
        starts = np.searchsorted(w.group, np.arange(len(j) + 1))
        for i in np.flatnonzero(~self.sure[j]):
            a, b = starts[i], starts[i + 1]
            if b <= a:
                continue
            g, c, H = w.flat_xy[a:b], w.camera_xy[a:b], w.H[a:b]
            placed = np.median(onto_plane(g, c, H, np.full(b - a, out[i])), axis=0)
            best, best_res = None, RAY_MATCH_M
            for q in self.kd.query_ball_point(placed, BORROW_RADIUS_M):
                t = self.idx[q]
                on = onto_plane(g, c, H, np.full(b - a, self.h[t]))
                res = float(np.median(np.linalg.norm(on - self.xy[t], axis=1)))
                if res < best_res:
                    best, best_res = t, res
            if best is not None:
                out[i] = self.h[best]
        return out


# intermittent tracks of one crown (its passes, or the pieces of one pass the detector lost and
# found again) land this close to each other (m): under half the closest planting distance
TOGETHER_M = 1.0


def _stand_together(
    xy_enu: np.ndarray, h: np.ndarray, sd: np.ndarray, which: np.ndarray, min_height_m: float
) -> np.ndarray:
    """Tracks (K,) bool among ``which`` (K,) bool whose fits (``h`` +- ``sd`` (K,) m, at
    ``xy_enu`` (K, 2) ENU m), combined with those of the other such tracks within
    ``TOGETHER_M`` of them, stand two deviations above ``min_height_m``: a small crown on green
    cover that the detector sees near its threshold gives short tracks whose fits alone are
    too uncertain (1.9 +- 0.6 m and 2.2 +- 1.6 m), but together they show it standing; a weed
    clump's together stay on the ground."""
    out = np.zeros(len(which), bool)
    idx = np.flatnonzero(which & np.isfinite(h) & np.isfinite(sd) & (sd > 0))
    if len(idx) < 2:
        return out
    nears = cKDTree(xy_enu[idx]).query_ball_point(xy_enu[idx], TOGETHER_M)
    for i, near in zip(idx, nears, strict=True):
        if len(near) < 2:
            continue
        hc, sc = combined_height(h[idx[near]], sd[idx[near]])
        out[i] = hc - 2.0 * sc >= min_height_m  # as ``tall`` in build_inventory
    return out


# of the tracks whose heights tell (shown standing, or surely below the ground-level threshold),
# at least this share must stand for the filter to judge green by its height: in a flight
# without relief a track stands only by chance (its height two deviations above the
# threshold: under 2.5 % of them with honest deviations; 0 of 310 on a simulated calm flight
# with every crown painted on the ground, where 297 were surely low); on the simulated
# development flights 70-100 % stand, with classical detection on a green cover crop too
MIN_STANDING_SHARE = 0.1


def _crowns_stand(stands: np.ndarray, low: np.ndarray) -> bool:
    """Whether a flight's crowns are seen to stand: of its tracks, at least
    ``MIN_HEIGHT_POPULATION`` shown standing (``stands`` (K,) bool) and at least
    ``MIN_STANDING_SHARE`` of those whose heights tell (standing, or surely low: ``low``
    (K,) bool)."""
    n = int(stands.sum())
    return n >= MIN_HEIGHT_POPULATION and n >= MIN_STANDING_SHARE * (n + int(low.sum()))


def _surely_low(h: np.ndarray, sd: np.ndarray, min_height_m: float) -> np.ndarray:
    """Heights ``h`` +- ``sd`` (K,) m (NaN: none) that two deviations up are still below
    ``min_height_m`` (K,) bool."""
    sure = np.isfinite(h) & np.isfinite(sd)
    return sure & (np.where(sure, h + 2.0 * np.nan_to_num(sd), np.inf) < min_height_m)


def _shown_standing(h: np.ndarray, sd: np.ndarray, min_height_m: float) -> np.ndarray:
    """Heights ``h`` +- ``sd`` (K,) m (NaN: none) that two deviations down still reach
    ``min_height_m`` (K,) bool (a NaN deviation counts as 0)."""
    return np.isfinite(h) & (h - 2.0 * np.nan_to_num(sd) >= min_height_m)


def low_crowns(tt: TrackTrees, cfg: SurveyConfig, systematic_sd_m: float = 0.0) -> np.ndarray:
    """Tracks that are surely ground-level green (K,) bool: a crown height determined and, two
    standard deviations up (its fit's and, for a height not against the ground's corners,
    ``systematic_sd_m``, the camera height's error that no fit sees, in quadrature), still
    below ``cfg.min_height_m`` (grass, weeds, a cover crop); or a track whose parallax, however
    uncertain, is far likelier the ground's than a tree's of its size (``ground_like``)."""
    h, sd = tt.heights(systematic_sd_m)
    if cfg.min_height_m is None:
        return np.zeros(len(h), bool)
    low = _surely_low(h, sd, cfg.min_height_m)
    if tt.ground_like is not None:
        low |= tt.ground_like
    return low


def flat_patches(tt: TrackTrees, min_population: int = 10) -> np.ndarray:
    """Tracks that are flat green patches, not crowns (K,) bool.

    The sun stands still in the world during a flight, so on a sunny day every crown is bright
    on the same side. That side is learnt from the tracks themselves (the mean of their shading
    vectors); when the population is clearly sun-shaded, a track shaded less than 0.4 times the
    population's median along that direction is a flat patch (a weed clump, a strip of cover
    crop). On an overcast day (no consistent shading) nothing is rejected.
    """
    s = tt.shading_enu
    if s is None or len(s) < min_population:
        return np.zeros(len(tt.track_id), bool)
    mean = s.mean(axis=0)
    norm = float(np.linalg.norm(mean))
    if norm < 1e-9:
        return np.zeros(len(s), bool)
    proj = s @ (mean / norm)
    med = float(np.median(proj))
    if med < 0.2:  # not a sunny, consistently shaded population
        return np.zeros(len(s), bool)
    return proj < 0.4 * med


def _merge(
    everything: TrackTrees, flat: np.ndarray, cfg: SurveyConfig, standing: np.ndarray | None = None
):
    """The tracks that are not flat patches, merged: (tracks, labels, joins, fragments);
    ``standing`` (K,) bool: the tracks shown standing (see :func:`_lattice_pass`)."""
    tt = everything.take(~flat) if flat.any() else everything
    labels, _ = merge_tracks(tt, cfg)
    labels, joined, fragments = _lattice_pass(
        tt, labels, None if standing is None else standing[~flat]
    )
    return tt, labels, joined, fragments


def _shaded_by_neighbours(
    everything: TrackTrees,
    flat: np.ndarray,
    kept: TrackTrees,
    labels: np.ndarray,
    cfg: SurveyConfig,
) -> np.ndarray:
    """Flat tracks that are trees all the same (K,) bool: a crown in a taller neighbour's shadow
    has no sunlit side either. Kept when it stands at an empty place of the planting grid that
    the merged trees draw, and is at least as large as the small class's edge; a weed clump is
    off the grid or small."""
    out = np.zeros(len(flat), bool)
    if not flat.any():
        return out
    _, gxy = _group_positions(kept, labels)
    if len(gxy) < 8:
        return out
    lat = fit_lattice(gxy)
    if not lat.found:
        return out
    spacing = min(lat.tree_spacing_m, lat.row_spacing_m)
    idx = np.flatnonzero(flat)
    row, pos, dist = nearest_places(lat, everything.xy_enu[idx])
    inside = (row >= 1) & (row <= lat.rows)
    places = lat.place_xy(np.clip(row, 1, lat.rows), pos)
    d_tree, _ = cKDTree(gxy).query(places)
    keep = inside & (dist < 0.3 * spacing) & (d_tree > 0.35 * spacing)
    keep &= np.nan_to_num(everything.diameter_m[idx], nan=0.0) >= cfg.small_max_m
    out[idx[keep]] = True
    return out


def _auto_radius(xy: np.ndarray, cfg: SurveyConfig) -> float:
    """Half the typical distance to the nearest other track, capped: passes of one tree land
    within the GNSS drift, neighbouring trees a planting distance away."""
    if cfg.merge_radius_m is not None:
        return cfg.merge_radius_m
    if len(xy) < 3:
        return 1.0
    d, _ = cKDTree(xy).query(xy, k=min(6, len(xy)))
    # the nearest neighbour of a tree seen twice is its own other track: take the largest of
    # the near distances as the planting distance
    spacing = float(np.median(d[:, -1]))
    return float(np.clip(0.4 * spacing, 0.3, 2.0))


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two sorted arrays of unique ints share a value."""
    if not len(a) or not len(b) or a[-1] < b[0] or b[-1] < a[0]:
        return False
    return bool(np.intersect1d(a, b, assume_unique=True).size)


def merge_closest_first(
    xy: np.ndarray,
    radius: float,
    tags: Sequence[np.ndarray],
    may_share: Callable[[float], bool] = lambda _d: False,
) -> np.ndarray:
    """Group label per point (N,): pairs within ``radius`` joined closest first (union-find),
    except two groups whose ``tags`` (per point a sorted array of unique ints: the frames it
    was seen in, its flight) overlap, unless ``may_share(distance)``. Labels are the groups'
    root indices. The tags stay numpy arrays: as Python sets an hour's frames took hundreds of
    megabytes."""
    n = len(xy)
    parent = np.arange(n)
    groups = {i: np.asarray(tags[i]) for i in range(n)}

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if n > 1:
        pairs = np.array(sorted(cKDTree(xy).query_pairs(radius)), int).reshape(-1, 2)
        if len(pairs):
            d = np.linalg.norm(xy[pairs[:, 0]] - xy[pairs[:, 1]], axis=1)
            for (a, b), dist in zip(pairs[np.argsort(d)], np.sort(d), strict=True):
                ra, rb = find(int(a)), find(int(b))
                if ra == rb or (_overlap(groups[ra], groups[rb]) and not may_share(float(dist))):
                    continue
                parent[rb] = ra
                groups[ra] = np.union1d(groups[ra], groups.pop(rb))
    return np.array([find(i) for i in range(n)])


def merge_tracks(tt: TrackTrees, cfg: SurveyConfig) -> tuple[np.ndarray, float]:
    """Group label per track (K,) and the merge radius used: tracks seen together in one frame
    are two trees, unless so close that they are two detections of one crown (a crown split
    for a few frames)."""
    radius = _auto_radius(tt.xy_enu, cfg)
    labels = merge_closest_first(tt.xy_enu, radius, tt.frames, lambda d: d <= 0.5 * radius)
    return labels, radius


def _group_positions(tt: TrackTrees, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    groups = np.unique(labels)
    w = np.maximum(tt.observations.astype(float), 1e-9)
    xy = np.array(
        [
            (tt.xy_enu[labels == g] * w[labels == g, None]).sum(0) / w[labels == g].sum()
            for g in groups
        ]
    ).reshape(-1, 2)
    return groups, xy


def _by_place(row: np.ndarray, pos: np.ndarray, which: np.ndarray) -> Iterable[list[int]]:
    """The indices ``which`` grouped by their lattice place (``row``, ``pos``, indexed by
    them): one list per place, in the order first met."""
    places: dict[tuple[int, int], list[int]] = {}
    for i in np.asarray(which, int).tolist():
        places.setdefault((int(row[i]), int(pos[i])), []).append(i)
    return places.values()


def _lattice_pass(
    tt: TrackTrees, labels: np.ndarray, standing: np.ndarray | None = None
) -> tuple[np.ndarray, int, set]:
    """Where the trees stand on a planting grid, two groups at one lattice place (within half a
    spacing) are one tree seen on two passes that the GNSS drift put too far apart for the merge
    radius, or split for a few frames: joined unless they were seen together in more than a
    quarter of the smaller one's frames; and a group off the grid with fewer
    than a tenth of the median group's observations is a fragment (a crown cut at the frame's
    edge, a weed clump seen in passing), dropped. Returns the new labels, how many groups were
    joined, and the fragments' labels.

    The grid is the one the groups with a track shown standing (``standing`` (K,) bool per
    track) draw, where at least ``GRID_MIN_STANDING`` do with ``GRID_ON_SHARE`` of them on it:
    on green ground the detector's patches of cover can outnumber the trees many times, and
    among them no grid is found; else (no heights, too few standing) all the groups'."""
    groups, gxy = _group_positions(tt, labels)
    if len(groups) < 8:
        return labels, 0, set()
    lat = None
    if standing is not None:
        of_group = np.searchsorted(groups, labels)
        stands = np.bincount(of_group, weights=standing, minlength=len(groups)) > 0
        if stands.sum() >= GRID_MIN_STANDING:
            lat = fit_lattice(gxy[stands], min_trees=GRID_MIN_STANDING, min_on_grid=GRID_ON_SHARE)
    if lat is None or not lat.found:
        lat = fit_lattice(gxy)
    if not lat.found:
        return labels, 0, set()
    spacing = min(lat.tree_spacing_m, lat.row_spacing_m)
    row, pos, dist = nearest_places(lat, gxy)
    frames = {  # sorted unique frame arrays, not Python sets (an hour's frames: see above)
        g: np.unique(np.concatenate([tt.frames[i] for i in np.flatnonzero(labels == g)]))
        for g in groups
    }
    new = labels.copy()
    joined = 0
    for members in _by_place(row, pos, np.arange(len(row))):
        if len(members) < 2:
            continue
        members.sort(key=lambda i: dist[i])
        keep = members[0]
        for j in members[1:]:
            a, b = groups[keep], groups[j]
            close = np.linalg.norm(gxy[keep] - gxy[j]) < 0.5 * spacing
            # a few frames together (a crown split once, two tracks overlapping at an edge)
            # do not make two trees of one place: two real trees would share nearly all
            shared = len(np.intersect1d(frames[a], frames[b], assume_unique=True))
            if close and shared <= max(5, 0.25 * min(len(frames[a]), len(frames[b]))):
                new[new == b] = a
                frames[a] = np.union1d(frames[a], frames[b])
                joined += 1
    groups, gxy = _group_positions(tt, new)
    obs = np.array([tt.observations[new == g].sum() for g in groups])
    _, _, dist = nearest_places(lat, gxy)
    off = dist > OFF_GRID * spacing
    fragments = (
        set(groups[off & (obs < 0.1 * np.median(obs[~off]))].tolist()) if (~off).any() else set()
    )
    return new, joined, fragments


def position_ce90_m(
    track_xy: np.ndarray, spread_m: np.ndarray, observations: np.ndarray, systematic_sigma_m: float
) -> float:
    """CE90 (m) of a tree's position from its tracks: the random part from how far the tracks
    (passes) disagree, or within one track from its observations' spread over the independent
    samples it holds; the systematic part (GNSS, attitude bias: the same for every pass) from
    the error budget. Added in quadrature, per axis."""
    n_tr = len(track_xy)
    if n_tr >= 2:
        c = track_xy.mean(axis=0)
        per_axis = float(np.sqrt(((track_xy - c) ** 2).sum(axis=1).sum() / (2 * (n_tr - 1))))
        rand = per_axis / np.sqrt(n_tr)
    else:
        n_ind = max(1.0, float(observations.sum()) / FRAMES_PER_INDEPENDENT_SAMPLE)
        rand = float(np.median(spread_m)) / np.sqrt(n_ind)
    return float(CE90_PER_SIGMA * np.hypot(rand, systematic_sigma_m))


def build_inventory(
    tv: TrackedVideo,
    cfg: SurveyConfig,
    min_observations: int | None = None,
    systematic_sigma_m: float = 0.0,
    height_systematic_sd_m: float = 0.0,
) -> Inventory:
    """The deduplicated trees of a tracked flight; ``systematic_sigma_m`` (per axis, m) is the
    part of every geotag's error that no number of passes averages out (see
    :func:`position_ce90_m`); ``height_systematic_sd_m`` (m) the camera height's error, the
    part of every crown height's error that no fit sees (in the reported deviations and the
    ground-level filter)."""
    heights_on = cfg.parallax_height and cfg.min_height_m is not None
    pool = list(tv.confirmed) + (list(tv.intermittent) if heights_on else [])
    everything = tracks_to_points(tv, cfg, height_systematic_sd_m, tracks=pool)
    h_all, sd_all = everything.heights(height_systematic_sd_m)
    min_h = cfg.min_height_m or 0.0
    # a crown whose parallax says it stands up is no flat patch, whatever its shading
    tall = _shown_standing(h_all, sd_all, min_h)
    intermittent = np.isin(everything.track_id, [s.track_id for s in tv.intermittent])
    # the filter judges green by height only where the flight's crowns are seen to stand: in
    # one whose crowns all read as ground (imagery without relief) it would drop every tree,
    # so it stands aside there
    stood_aside = cfg.height_filter_m is not None and not _crowns_stand(
        tall[~intermittent], _surely_low(h_all, sd_all, min_h)[~intermittent]
    )
    if stood_aside:
        cfg = dataclasses.replace(cfg, min_height_m=None)
        heights_on = False
        kept = ~intermittent  # as with the filter off: the confirmed tracks only
        everything, h_all, sd_all = everything.take(kept), h_all[kept], sd_all[kept]
        min_h = 0.0
        tall = _shown_standing(h_all, sd_all, min_h)
    if tv.intermittent and heights_on:
        # an intermittent track (the detector's response near its threshold: a small crown
        # on green cover as often as a weed clump) counts where its parallax shows it standing
        f_h, f_sd = everything.fits(height_systematic_sd_m)
        together = _stand_together(everything.xy_enu, f_h, f_sd, intermittent, min_h)
        standing = ~intermittent | tall | together | _stand_in_relief(everything, min_h)
        everything, h_all, sd_all, tall = (
            everything.take(standing),
            h_all[standing],
            sd_all[standing],
            tall[standing],
        )
    low = low_crowns(everything, cfg, height_systematic_sd_m)
    flat = flat_patches(everything) & ~low & ~tall
    tt, labels, lattice_merged, fragments = _merge(everything, flat | low, cfg, tall)
    # a flat track at an empty place of the grid the other trees draw may be a crown in a
    # neighbour's shadow: merged again with those kept
    shaded = _shaded_by_neighbours(everything, flat, tt, labels, cfg)
    if shaded.any():
        flat &= ~shaded
        tt, labels, lattice_merged, fragments = _merge(everything, flat | low, cfg, tall)
    radius = _auto_radius(tt.xy_enu, cfg)
    groups = np.unique(labels)
    t_h, t_sd = tt.heights(height_systematic_sd_m)
    xy, diam, nobs, ntr, ce90, height, height_sd = [], [], [], [], [], [], []
    tree_of_track: dict[int, int] = {}
    min_obs = cfg.min_observations if min_observations is None else min_observations
    # each group's tracks as indices (not a mask per group: that would be groups x tracks)
    order = np.argsort(labels, kind="stable")
    members = np.split(order, np.searchsorted(labels[order], groups[1:])) if len(groups) else []
    group_obs = np.array([tt.observations[m].sum() for m in members], int)
    group_h = np.array([combined_height(t_h[m], t_sd[m]) for m in members], float).reshape(-1, 2)
    candidate = np.array(
        [n >= min_obs and g not in fragments for g, n in zip(groups, group_obs, strict=True)],
        bool,
    )
    # each group's position: its tracks' weighted by their observations
    gxy = np.array(
        [
            (tt.xy_enu[m] * tt.observations[m, None]).sum(axis=0) / tt.observations[m].sum()
            for m in members
        ]
    ).reshape(-1, 2)
    group_d = np.array(
        [
            float(np.median(d[np.isfinite(d)])) if np.isfinite(d).any() else np.nan
            for d in (tt.diameter_m[m] for m in members)
        ],
        float,
    )
    f_h, f_sd = tt.fits(height_systematic_sd_m)
    fits = [combined_height(f_h[m], f_sd[m]) for m in members]
    group_fit = np.array(fits, float).reshape(-1, 2)
    on_ground = _ground_level_trees(group_h, group_d, candidate, cfg, group_fit)
    on_ground |= _flat_in_relief(tt, members, candidate, cfg)
    heightless = _heightless(t_h, t_sd, members, candidate & ~on_ground, gxy, cfg)
    judged = candidate & ~heightless & ~on_ground
    standing = _standing(group_h, judged, gxy, group_obs, cfg)

    def rarely(which: np.ndarray) -> np.ndarray:
        assert standing is not None  # only called with the standing trees' grid
        # a candidate its frames' relief reads standing is judged by that, not by its rate
        # (a small crown on green cover that the detector finds in a fifth of its frames)
        read_up = _stand_in_relief(tt, cfg.height_filter_m or 0.0)
        up = np.array([bool(read_up[m].any()) for m in members], bool).reshape(-1)
        return _rarely_seen(tv, tt, members, gxy, standing.stands, which & ~up)

    outside = _away_from_standing(standing, judged, gxy, rarely)
    pieces = _pieces_of_crowns(standing, group_d, judged & ~outside, gxy, group_obs, group_h)
    tree_id = 0
    for g, m in enumerate(members):
        if not candidate[g] or on_ground[g] or heightless[g] or outside[g] or pieces[g]:
            continue
        tree_id += 1
        xy.append(gxy[g])
        diam.append(float(group_d[g]))
        nobs.append(int(group_obs[g]))
        ntr.append(len(m))
        ce90.append(
            position_ce90_m(tt.xy_enu[m], tt.spread_m[m], tt.observations[m], systematic_sigma_m)
        )
        height.append(float(group_h[g, 0]))
        height_sd.append(float(group_h[g, 1]))
        for t in tt.track_id[m]:
            tree_of_track[int(t)] = tree_id
    xy_a = np.array(xy).reshape(-1, 2)
    planes = tt.plane_m if tt.plane_m is not None else np.full(len(tt.track_id), np.nan)
    lat, lon, _ = tv.local_frame.to_geodetic(np.column_stack([xy_a, np.zeros(len(xy_a))]))
    diam_a = np.array(diam)
    return Inventory(
        xy_a,
        np.asarray(lat).reshape(-1),
        np.asarray(lon).reshape(-1),
        diam_a,
        size_classes(diam_a, cfg.small_max_m, cfg.young_max_m),
        np.array(nobs, int),
        np.array(ntr, int),
        tree_of_track,
        radius,
        int(flat.sum()),
        lattice_merged,
        len(fragments),
        np.array(ce90, float),
        np.array(height, float),
        np.array(height_sd, float),
        int(low.sum()),
        int(heightless.sum()),
        int(outside.sum()),
        {
            int(t): float(p)
            for t, p in zip(tt.track_id, planes, strict=True)
            if int(t) in tree_of_track
        },
        int(on_ground.sum()),
        int(pieces.sum()),
        stood_aside,
    )


def _ground_level_trees(
    height_m: np.ndarray,
    diameter_m: np.ndarray,
    candidate: np.ndarray,
    cfg: SurveyConfig,
    fit_m: np.ndarray | None = None,
) -> np.ndarray:
    """Candidate trees (G,) bool whose combined crown height (``height_m`` (G, 2): height and
    deviation, m, NaN: none; see :func:`combined_height`) is ``GROUND_ODDS_TREE`` times
    likelier ground-level green's than a tree's of its diameter (``diameter_m`` (G,), m) in
    this flight (the prior from the candidates shown standing). Each pass of a weed clump alone
    may be too uncertain to say so (0.1 +- 0.3 m), the passes together are not. A candidate
    without a determined height is judged on its tracks' fits however uncertain (``fit_m``
    (G, 2), the same form): a green patch seen in 60 frames whose fit says 0.1 +- 0.6 m is no
    evidence of a tree, and one that says 1.8 +- 0.6 m keeps its place. Off where the
    ground-level filter is (``cfg.min_height_m`` None or 0, no parallax heights)."""
    min_h = cfg.height_filter_m
    if min_h is None or not candidate.any():
        return np.zeros(len(candidate), bool)
    h, sd = height_m[:, 0], height_m[:, 1]
    sure = candidate & np.isfinite(h) & np.isfinite(sd)
    prior = _tree_prior(h, sure, diameter_m, min_h)
    if prior is None:
        return np.zeros(len(candidate), bool)
    hp, sp = prior
    if fit_m is not None:  # the determined height where there is one, else the loose fits
        h, sd = np.where(sure, h, fit_m[:, 0]), np.where(sure, sd, fit_m[:, 1])
    like = _likelier_ground(h, sd, hp, sp, min_h, GROUND_ODDS_TREE)
    # and its own fit, two deviations up, still below where a tree of its size stands: a
    # height too uncertain to tell (0.2 +- 0.8 m) is no evidence either way, and keeps it
    return candidate & like & (h + 2.0 * sd < hp)


# a candidate whose every track's frames' relief reads it this share of the ground-level
# threshold or less is green on the ground, whatever the tracks' parallax fits say (a cover
# blob whose outline changes from frame to frame wanders, and its fit with it: 1.73 m for one
# that the relief read at 0.00 m in 218 frames on the development flight grass 104,
# classical). On the development flights grass 101 and 104 the false trees' tracks read -0.05
# to 0.04 m; a real tree's group may hold a track of the cover beside it that reads 0.1 m,
# but one of its tracks reads 0.46 m or more (the relief reads a crown lower than its top:
# about 0.6 of the tree's height)
RELIEF_FLAT_SHARE = 0.5
# ... each track over at least this many observations (a relief is measured about every 9th
# frame on the grass flights and carried between, so these may come from one measurement); a
# track with fewer does not tell
RELIEF_MIN_OBSERVATIONS = 4


def _stand_in_relief(tt: TrackTrees, min_height_m: float) -> np.ndarray:
    """Tracks (T,) bool that their frames' relief reads at ``min_height_m`` or more (the
    median of their observations', ``tt.relief_m``, over at least ``RELIEF_MIN_OBSERVATIONS``
    of them): an intermittent track there is a crown, whatever its parallax fit (a small crown
    on green cover, seen in a few frames, has too few for one). The relief reads a crown at
    about 0.6 of its height, so one it reads at the threshold stands well above it. All False
    without a relief."""
    if tt.relief_m is None or tt.relief_frames is None:
        return np.zeros(len(tt.track_id), bool)
    with np.errstate(invalid="ignore"):
        return (tt.relief_frames >= RELIEF_MIN_OBSERVATIONS) & (tt.relief_m >= min_height_m)


def _flat_in_relief(
    tt: TrackTrees, members: Sequence[np.ndarray], candidate: np.ndarray, cfg: SurveyConfig
) -> np.ndarray:
    """Candidate trees (G,) bool (each group's indices into ``tt``'s tracks in ``members``)
    every track of which that tells (``RELIEF_MIN_OBSERVATIONS`` with a height in their
    frames' relief, ``tt.relief_frames``) reads at most ``RELIEF_FLAT_SHARE`` of
    ``cfg.height_filter_m`` (its observations' median, ``tt.relief_m``), and that has one
    such track at least. Off where the filter is, and for tracks without a relief (a still,
    a hover, ``detection.relief`` off)."""
    out = np.zeros(len(members), bool)
    min_h = cfg.height_filter_m
    if min_h is None or tt.relief_m is None or tt.relief_frames is None:
        return out
    tells = tt.relief_frames >= RELIEF_MIN_OBSERVATIONS
    flat = tells & (tt.relief_m <= RELIEF_FLAT_SHARE * min_h)
    for g in np.flatnonzero(candidate):
        m = members[int(g)]
        out[g] = bool(tells[m].any() and (flat[m] == tells[m]).all())
    return out


# a candidate without a height is dropped only this many planting distances (the median
# distance from each tree with a height to the nearest other) from every other candidate: next
# to the orchard's trees it is one of them (a tree at the coverage's edge, seen in one pass)
HEIGHTLESS_APART = 1.5


def _heightless(
    h: np.ndarray,
    sd: np.ndarray,
    members: Sequence[np.ndarray],
    candidate: np.ndarray,
    xy_enu: np.ndarray,
    cfg: SurveyConfig,
) -> np.ndarray:
    """Candidate trees (G,) bool (at ``xy_enu`` (G, 2) ENU m) whose tracks (``members``: each
    group's indices into the tracks' heights ``h`` +- ``sd`` (K,)) gave no crown height at
    all, stand apart from every other candidate (``HEIGHTLESS_APART`` planting distances), in a
    flight where at least ``cfg.heightless_share`` of the candidates have a height. There the
    poses and viewing angles were good enough to show nearly every tree standing up, so a
    candidate never shown to, away from the trees, was seen from too few angles to be counted
    (on the simulated flights: green patches outside the orchard at the coverage's edge, seen
    in one pass near the image border). A flight whose heights mostly fail (hovering, poor
    poses, flat-model settings) keeps them all."""
    out = np.zeros(len(members), bool)
    if cfg.heightless_share >= 1.0 or not cfg.parallax_height or not candidate.any():
        return out  # 1: only where every candidate has a height, so never one without
    has = np.array([bool((np.isfinite(h[m]) & np.isfinite(sd[m])).any()) for m in members], bool)
    with_h = candidate & has
    if has[candidate].mean() < cfg.heightless_share or with_h.sum() < MIN_HEIGHT_POPULATION:
        return out
    spacing = planting_distance(xy_enu[with_h])
    # apart from every other candidate, with a height or not: the trees of an edge row the
    # coverage cuts through all lack one, but stand a planting distance from each other
    near = cKDTree(xy_enu[candidate]).query(xy_enu, k=2)[0]
    others = np.where(candidate, near[:, 1], near[:, 0])  # a candidate's nearest is itself
    return candidate & ~has & (others > HEIGHTLESS_APART * spacing)


# a candidate without a height, or below the ground-level threshold, counts only within this
# many planting distances (the median distance between neighbouring standing trees) of a tree
# shown standing; farther out it is
# green beyond the orchard: a cover crop seen while the drone turns, from too few angles for a
# height, or at a height its fit cannot tell from the ground. An edge row the coverage cuts
# through stands one row spacing (1-2.5 planting distances) from the next row in; on the
# 10-minute memory flight a real tree of such a stretch stood 3.3 planting distances out
ORCHARD_MARGIN = 4.0
# ... and only where at least this share of the best-seen candidates (the tenth with the most
# observations) stand: the crowns seen longest get a height wherever the flight's heights work,
# whatever the detector adds on green ground; a flight whose heights mostly fail (hovering,
# poor poses) keeps every candidate
STANDING_SHARE = 0.5
BEST_SEEN = 0.1
# ... and inside that margin, off the planting grid the standing trees make, where at least this
# many of them make one with at least this share of them on it (a handful of trees, or trees
# planted at random, make no grid to judge by)
GRID_MIN_STANDING = 20
GRID_ON_SHARE = 0.8
# ... and at a place of that grid within the orchard the standing trees draw: in one of their
# rows, at most this many places past the row's first or last standing tree, or farther through
# candidates at every place between (the row thinning out where the coverage ends); the lattice
# goes on for ever, so a weed clump beyond a row's end or in a phantom row outside falls on a
# place of it by chance. Outside that, only one of a line of at least LINE_MIN candidates on
# the grid within LINE_REACH places of each other in one row counts (an edge row the coverage
# cut, whose trees got no height; weeds do not stand in lines)
ROW_END_SLACK = 1
LINE_MIN = 3
LINE_REACH = 2


@dataclass(frozen=True)
class _Standing:
    """The candidates (G,) a flight's rules about green ground judge by: those shown standing
    (height two deviations down at least ``min_height_m``), those with a height at or above it,
    the standing trees' planting distance (m), and where they make a planting grid, its
    lattice and each candidate's nearest place of it (row, position, distance m)."""

    stands: np.ndarray
    above: np.ndarray
    spacing_m: float
    lattice: Lattice | None = None
    row: np.ndarray | None = None
    pos: np.ndarray | None = None
    dist_m: np.ndarray | None = None


def _standing(
    height_m: np.ndarray,
    candidate: np.ndarray,
    xy_enu: np.ndarray,
    observations: np.ndarray,
    cfg: SurveyConfig,
) -> _Standing | None:
    """The standing trees of a flight (see :class:`_Standing`), or None where the rules stand
    aside: the ground-level filter off (``cfg.min_height_m`` None or 0, no parallax heights),
    fewer than ``MIN_HEIGHT_POPULATION`` candidates standing, or fewer than ``STANDING_SHARE``
    of the best-seen ones (``observations`` (G,) in the top ``BEST_SEEN`` share). The
    candidates' combined heights ``height_m`` (G, 2) (height and deviation, m, NaN: none),
    positions ``xy_enu`` (G, 2) ENU m."""
    # a threshold of 0 counts every track whatever its height (the user guide's way off)
    min_h = cfg.height_filter_m
    if min_h is None or not candidate.any():
        return None
    with np.errstate(invalid="ignore"):
        stands = candidate & (height_m[:, 0] - 2.0 * height_m[:, 1] >= min_h)
        above = height_m[:, 0] >= min_h  # NaN: no height
    if stands.sum() < MIN_HEIGHT_POPULATION:
        return None
    best = candidate & (observations >= np.quantile(observations[candidate], 1.0 - BEST_SEEN))
    if stands[best].mean() < STANDING_SHARE:
        return None
    spacing = planting_distance(xy_enu[stands])
    lat = fit_lattice(xy_enu[stands], min_trees=GRID_MIN_STANDING, min_on_grid=GRID_ON_SHARE)
    if not lat.found:
        return _Standing(stands, above, spacing)
    row, pos, dist = nearest_places(lat, xy_enu)
    return _Standing(stands, above, spacing, lat, row, pos, dist)


def _away_from_standing(
    st: _Standing | None,
    candidate: np.ndarray,
    xy_enu: np.ndarray,
    rarely_seen: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """Candidate trees (G,) bool (at ``xy_enu`` (G, 2) ENU m) without a combined crown height
    or with one below ``cfg.min_height_m`` that lie farther than ``ORCHARD_MARGIN`` planting
    distances from every candidate shown standing; and where the standing trees make a
    planting grid, those not shown standing off it (more than ``OFF_GRID`` of a spacing from
    its places, or past the orchard's rows: :func:`_beyond_rows`, with ``rarely_seen``). A
    block of young trees away from the old ones, at heights above the threshold however
    uncertain, is kept."""
    out = np.zeros(len(candidate), bool)
    if st is None:
        return out
    near = cKDTree(xy_enu[st.stands]).query(xy_enu)[0] <= ORCHARD_MARGIN * st.spacing_m
    off_grid = np.zeros(len(candidate), bool)
    if st.lattice is not None and st.row is not None and st.pos is not None:
        # one row: its row spacing is NaN, and min() keeps the tree spacing
        cell = min(st.lattice.tree_spacing_m, st.lattice.row_spacing_m)
        off_grid = np.asarray(st.dist_m) > OFF_GRID * cell
        off_grid |= _beyond_rows(
            st.row, st.pos, st.stands, candidate & ~off_grid, st.lattice.rows, rarely_seen
        )
    # off the grid, a height above the threshold is not enough, only one shown standing: a
    # young tree is planted at its place of the grid, and a fit of 0.5 +- 0.3 m there is as
    # likely a weed clump's (a line of them beyond the rows is kept, see _beyond_rows)
    return candidate & ((~st.above & ~near) | (~st.stands & off_grid))


# a candidate not shown standing whose centre lies within this share of a standing crown's
# diameter from that crown's centre (inside the inner half of its disc) is a piece of it: the
# detector cut the crown, or the crown and green ground beside it, in two, and both pieces were
# seen in the same frames, so the merge kept them apart. Two trees' crowns never overlap that
# far (a hedgerow's touching crowns stand a diameter apart)
PIECE_OF_CROWN = 0.5


def _pieces_of_crowns(
    st: _Standing | None,
    diameter_m: np.ndarray,
    candidate: np.ndarray,
    xy_enu: np.ndarray,
    observations: np.ndarray,
    height_m: np.ndarray,
) -> np.ndarray:
    """Candidate trees (G,) bool that are pieces of one crown: without a height or below the
    threshold, with the centre (``xy_enu`` (G, 2) ENU m) within ``PIECE_OF_CROWN`` of the
    diameter (``diameter_m`` (G,), m) of a candidate shown standing; and where the standing
    trees make a planting grid, at a place of it (within ``OFF_GRID`` of a spacing) shared
    with a candidate shown standing, all those not shown standing; shared only with other
    candidates not shown standing, all but the best seen of them (``observations`` (G,)): a
    place holds one tree, and the detector cut a small crown on green ground into two or
    three blobs seen in the same frames (learned, with weak peaks judged by the relief, on the
    development flights grass 102 and 103: six 0.75-1.15 m "trees" without a height, 1.0-1.5
    m from a standing crown of their place, beyond half its diameter). And where they make a grid,
    a candidate off it whose disc overlaps that of a standing crown at a place of it (their
    centres closer than their radii together), standing or not: two crowns do not fill one
    space, and what the relief shows standing between two crowns of a row, or beside one, is
    at their height (on the development flights grass 101, 104-106, classical: 12 such pieces
    0.43-0.56 of a spacing off the grid, midway between two trees of a row, every tree
    within 0.21 of one). And two candidates shown standing at one place at one height (their
    combined heights ``height_m`` (G, 2), m, within two deviations), the one seen less with
    its centre inside the inner half of the other's disc (on the development flight
    grass_dark 501, classical: three 1.0-1.4 m pieces of 1.5-2.6 m crowns, 0.3-1.2 m from
    their centres, two of them at their crown's height)."""
    out = np.zeros(len(candidate), bool)
    if st is None:
        return out
    d = np.nan_to_num(diameter_m, nan=0.0)
    out = _within_reach(st.stands, PIECE_OF_CROWN * d, candidate & ~st.above, xy_enu)
    if st.lattice is None or st.row is None or st.pos is None or st.dist_m is None:
        return out
    cell = min(st.lattice.tree_spacing_m, st.lattice.row_spacing_m)
    on_grid = np.asarray(st.dist_m) <= OFF_GRID * cell
    # discs that overlap: centres closer than the two radii together
    out |= _within_reach(st.stands & on_grid, 0.5 * d, candidate & ~on_grid, xy_enu, 0.5 * d)
    at_place = candidate & ~out & on_grid
    for members in _by_place(st.row, st.pos, np.flatnonzero(at_place)):
        if len(members) < 2:
            continue
        if st.stands[members].any():
            out[[i for i in members if not st.stands[i]]] = True
            # two crowns shown standing at one place at one height (within two deviations),
            # the one inside the inner half of the other's disc: the detector cut one crown
            # in two in the same frames (so the merge kept them apart), and both pieces read
            # its height
            up = sorted((i for i in members if st.stands[i]), key=lambda i: (-observations[i], i))
            for i in up[1:]:
                j = up[0]
                inside = np.linalg.norm(xy_enu[i] - xy_enu[j]) < PIECE_OF_CROWN * d[j]
                gap = abs(height_m[i, 0] - height_m[j, 0])
                out[i] |= bool(inside and gap <= 2.0 * np.hypot(height_m[i, 1], height_m[j, 1]))
            continue
        keep = max(members, key=lambda i: (observations[i], -i))
        out[[i for i in members if i != keep]] = True
    return out


# beyond the places the standing trees hold, a candidate not shown standing counts only where
# its detection rate over the frames that showed its place is not surely below this share of
# the standing trees' median rate: a tree in plain view is found in most of the frames that
# show it, a patch of cover at the detector's threshold in a few (on the development flight
# grass_dark 501, classical: five such "trees", four in a line 6 m outside the outer row and
# one past a row's end, found in 1-11 % of their frames; its real trees without a height in
# 27-89 %, those with one in a median 81 %). Loose, as a line of real trees beyond the rows
# (an edge row the coverage cuts) is found in its frames as often as any other tree
BEYOND_SEEN_SHARE = 0.25
# a rate needs at least this many frames that showed the place (fewer: not judged)
MIN_VIEW_FRAMES = 10
# the standing trees' median rate is taken over at most this many of them (spread evenly)
RATE_SAMPLE = 200


def _rarely_seen(
    tv: TrackedVideo,
    tt: TrackTrees,
    members: Sequence[np.ndarray],
    xy_enu: np.ndarray,
    stands: np.ndarray,
    which: np.ndarray,
) -> np.ndarray:
    """Of the candidate trees ``which`` (G,) bool (their tracks ``members``, indices into
    ``tt``; at ``xy_enu`` (G, 2) ENU m), those detected surely (:func:`surely_below`) less
    often than ``BEYOND_SEEN_SHARE`` of the median rate of the trees shown standing
    (``stands`` (G,) bool) in the frames whose image held their place well inside
    (:func:`views_of`) (G,) bool; none where fewer than ``MIN_HEIGHT_POPULATION`` standing
    trees had ``MIN_VIEW_FRAMES`` such frames."""
    out = np.zeros(len(which), bool)
    ref = np.flatnonzero(stands)
    if len(ref) > RATE_SAMPLE:
        ref = ref[np.linspace(0, len(ref) - 1, RATE_SAMPLE).astype(int)]
    idx = np.concatenate([ref, np.flatnonzero(which)])
    views = views_of(tv, xy_enu[idx])
    hits = np.zeros(len(idx), int)
    shown = np.array([len(v) for v in views], int)
    for q, (g, v) in enumerate(zip(idx, views, strict=True)):
        seen = np.unique(np.concatenate([tt.frames[i] for i in members[int(g)]]))
        hits[q] = int(np.isin(v, seen, assume_unique=True).sum())
    judged = shown >= MIN_VIEW_FRAMES
    rate = hits / np.maximum(shown, 1)
    r_ok = judged[: len(ref)]
    if r_ok.sum() < MIN_HEIGHT_POPULATION:
        return out
    normal = float(np.median(rate[: len(ref)][r_ok]))
    w = slice(len(ref), None)
    out[idx[w]] = judged[w] & surely_below(hits[w], shown[w], BEYOND_SEEN_SHARE * normal)
    return out


def _within_reach(
    crowns: np.ndarray,
    reach_m: np.ndarray,
    which: np.ndarray,
    xy_enu: np.ndarray,
    own_m: np.ndarray | None = None,
) -> np.ndarray:
    """Of ``which`` (G,) bool, those whose centre (``xy_enu`` (G, 2) ENU m) is closer to that
    of one of ``crowns`` (G,) bool than that crown's ``reach_m`` (G,) m plus its own
    ``own_m`` (G,) m (default 0) (G,) bool."""
    out = np.zeros(len(which), bool)
    idx, pts = np.flatnonzero(crowns), np.flatnonzero(which)
    if not len(idx) or not len(pts):
        return out
    own = np.zeros(len(which)) if own_m is None else own_m
    # the crowns within the largest reach of each point, in one query
    nears = cKDTree(xy_enu[idx]).query_ball_point(
        xy_enu[pts], float(reach_m[idx].max() + own[pts].max())
    )
    for i, near in zip(pts, nears, strict=True):
        if near:
            gap = np.linalg.norm(xy_enu[idx[near]] - xy_enu[i], axis=1)
            out[i] = bool((gap < reach_m[idx[near]] + own[i]).any())
    return out


def _beyond_rows(
    row: np.ndarray,
    pos: np.ndarray,
    stands: np.ndarray,
    on_grid: np.ndarray,
    rows: int,
    rarely_seen: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """Points (N,) bool at lattice places (``row``, ``pos`` (N,) from :func:`nearest_places`)
    outside the orchard the standing points (``stands`` (N,) bool) draw: outside rows
    1..``rows``, or more than ``ROW_END_SLACK`` places past the first or last standing point of
    their row and not joined to it by ``on_grid`` points not standing at the places between;
    not those in a line of at least ``LINE_MIN`` such points within ``LINE_REACH`` places of
    one another in one row. And of the points kept beyond the standing points' rows or past
    the first or last standing point of their row, those that ``rarely_seen`` (N,) bool ->
    (N,) bool finds detected too seldom in the frames that showed their place (see
    :func:`_rarely_seen`)."""
    row = np.asarray(row, int)
    pos = np.asarray(pos, int)
    loose = on_grid & ~stands
    taken: dict[int, set[int]] = {}  # the places of each row that hold a loose point
    for r, q in zip(row[loose].tolist(), pos[loose].tolist(), strict=True):
        taken.setdefault(r, set()).add(q)
    ends: dict[int, tuple[int, int]] = {}
    spans: dict[int, tuple[int, int]] = {}  # the standing points' own
    for r in np.unique(row[stands]).tolist():
        q = pos[stands & (row == r)]
        # a row goes on through loose points at places next to each other (its last trees
        # where the coverage thins out and their heights fail), not across an empty place
        lo, hi = int(q.min()), int(q.max())
        got = taken.get(r, set())
        while lo - 1 in got:
            lo -= 1
        while hi + 1 in got:
            hi += 1
        ends[r] = (min(lo, int(q.min()) - ROW_END_SLACK), max(hi, int(q.max()) + ROW_END_SLACK))
        spans[r] = (int(q.min()), int(q.max()))

    def within(limits: dict[int, tuple[int, int]]) -> np.ndarray:
        lo_a = np.array([limits.get(int(r), (1, 0))[0] for r in row], int)
        hi_a = np.array([limits.get(int(r), (1, 0))[1] for r in row], int)
        return (row >= 1) & (row <= rows) & (pos >= lo_a) & (pos <= hi_a) & (hi_a >= lo_a)

    inside, core = within(ends), within(spans)
    out = ~inside
    # a line: the on-grid points of one row not shown standing (the standing trees next to a
    # weed clump make no line with it), sorted by place; a point is in one when its row has
    # LINE_MIN of them in a window of 2 * LINE_REACH + 1 places that holds it
    places = {r: np.sort(np.fromiter(q, int)) for r, q in taken.items()}
    for i in np.flatnonzero(out & loose):
        p = places[int(row[i])]
        for a in range(pos[i] - 2 * LINE_REACH, pos[i] + 1):
            n = np.searchsorted(p, a + 2 * LINE_REACH, "right") - np.searchsorted(p, a, "left")
            if n >= LINE_MIN:
                out[i] = False
                break
    kept_beyond = loose & ~out & ~core
    if rarely_seen is not None and kept_beyond.any():
        out |= rarely_seen(kept_beyond)
    return out


def combined_height(height_m: np.ndarray, sd_m: np.ndarray) -> tuple[float, float]:
    """One tree's crown height from its tracks' (inverse-variance mean) and its standard
    deviation; (NaN, NaN) when no track determined one. Passes share the camera's systematic
    errors, so the combined deviation is kept no smaller than half the best track's."""
    ok = np.isfinite(height_m) & np.isfinite(sd_m) & (sd_m > 0)
    if not ok.any():
        return float("nan"), float("nan")
    w = 1.0 / sd_m[ok] ** 2
    h = float((height_m[ok] * w).sum() / w.sum())
    sd = max(float(1.0 / np.sqrt(w.sum())), 0.5 * float(sd_m[ok].min()))
    return h, sd

"""From tracks to trees: one tree per track, then trees seen on several passes merged.

A track's tree position is the median of its full-canopy ground points (robust to a blurred or
badly split frame); its diameter the median of its full-canopy diameters. Tracks of one tree on
different passes (or fragments within a pass) are merged by a geographic merge: candidate
pairs within the merge radius, closest first, joined unless the two groups were ever visible in
the same frame (then they are two trees) and are more than half the radius apart (closer, they
are two detections of one crown that was split for a few frames).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..config import SurveyConfig
from ..frames.processor import TrackedVideo
from ..sizes import size_classes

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
    observations, and the frames it was seen in (for the co-visibility rule)."""

    track_id: np.ndarray
    xy_enu: np.ndarray
    spread_m: np.ndarray
    diameter_m: np.ndarray
    observations: np.ndarray
    frames: list[np.ndarray]
    shading_enu: np.ndarray | None = None  # (K, 2): mean sunlit-side vector on the ground


@dataclass(frozen=True)
class Inventory:
    """The deduplicated trees (T): ENU position (T, 2), lat/lon, diameter, class, observations,
    the tracks merged into each, and which tree each track became."""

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

    @property
    def count(self) -> int:
        return len(self.xy_enu)


def tracks_to_points(tv: TrackedVideo) -> TrackTrees:
    """One ground point per confirmed track (the median of its full-canopy geotags), with its
    spread, diameter, observations and shading."""
    conf = {s.track_id: s for s in tv.confirmed}
    tid = tv.track_id
    g = tv.ground_enu
    full = ~tv.partial
    fr = tv.frame
    shd = tv.shading_enu
    ids, xy, spread, diam, nobs, frames, shading = [], [], [], [], [], [], []
    # group observations by track once (sorting), not one full mask per track
    order = np.argsort(tid, kind="stable")
    st_tid = tid[order]
    starts = np.r_[0, np.flatnonzero(np.diff(st_tid)) + 1] if len(st_tid) else np.zeros(0, int)
    ends = np.r_[starts[1:], len(st_tid)] if len(st_tid) else np.zeros(0, int)
    for a, b in zip(starts, ends, strict=True):
        t = int(st_tid[a])
        s = conf.get(t)
        if s is None:
            continue
        rows = order[a:b]
        m = rows[full[rows] & np.isfinite(g[rows, 0])]
        if not len(m):
            continue
        pts = g[m, :2]
        c = np.median(pts, axis=0)
        ids.append(t)
        xy.append(c)
        spread.append(float(np.median(np.linalg.norm(pts - c, axis=1))))
        diam.append(s.diameter_m)
        nobs.append(int(b - a))
        frames.append(np.unique(fr[rows]))
        shading.append(shd[m].mean(axis=0))
    return TrackTrees(
        np.array(ids, int),
        np.array(xy).reshape(-1, 2),
        np.array(spread),
        np.array(diam),
        np.array(nobs, int),
        frames,
        np.array(shading).reshape(-1, 2),
    )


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


def _subset(tt: TrackTrees, keep: np.ndarray) -> TrackTrees:
    return TrackTrees(
        tt.track_id[keep],
        tt.xy_enu[keep],
        tt.spread_m[keep],
        tt.diameter_m[keep],
        tt.observations[keep],
        [f for f, k in zip(tt.frames, keep, strict=True) if k],
        tt.shading_enu[keep] if tt.shading_enu is not None else None,
    )


def _merge(everything: TrackTrees, flat: np.ndarray, cfg: SurveyConfig):
    """The tracks that are not flat patches, merged: (tracks, labels, joins, fragments)."""
    tt = _subset(everything, ~flat) if flat.any() else everything
    labels, _ = merge_tracks(tt, cfg)
    labels, joined, fragments = _lattice_pass(tt, labels)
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
    from .grid import fit_lattice, nearest_places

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


def merge_closest_first(
    xy: np.ndarray,
    radius: float,
    tags: list[set],
    may_share: Callable[[float], bool] = lambda _d: False,
) -> np.ndarray:
    """Group label per point (N,): pairs within ``radius`` joined closest first (union-find),
    except two groups whose ``tags`` overlap (seen in one frame, from one flight), unless
    ``may_share(distance)``. Labels are the groups' root indices."""
    n = len(xy)
    parent = np.arange(n)
    groups = {i: set(tags[i]) for i in range(n)}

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
                if ra == rb or (groups[ra] & groups[rb] and not may_share(float(dist))):
                    continue
                parent[rb] = ra
                groups[ra] |= groups.pop(rb)
    return np.array([find(i) for i in range(n)])


def merge_tracks(tt: TrackTrees, cfg: SurveyConfig) -> tuple[np.ndarray, float]:
    """Group label per track (K,) and the merge radius used: tracks seen together in one frame
    are two trees, unless so close that they are two detections of one crown (a crown split
    for a few frames)."""
    radius = _auto_radius(tt.xy_enu, cfg)
    labels = merge_closest_first(
        tt.xy_enu, radius, [set(f.tolist()) for f in tt.frames], lambda d: d <= 0.5 * radius
    )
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


def _lattice_pass(tt: TrackTrees, labels: np.ndarray) -> tuple[np.ndarray, int, set]:
    """Where the trees stand on a planting grid, two groups at one lattice place (within half a
    spacing) are one tree seen on two passes that the GNSS drift put too far apart for the merge
    radius, or split for a few frames: joined unless they were seen together in more than a
    quarter of the smaller one's frames; and a group off the grid with fewer
    than a tenth of the median group's observations is a fragment (a crown cut at the frame's
    edge, a weed clump seen in passing), dropped. Returns the new labels, how many groups were
    joined, and the fragments' labels."""
    from .grid import fit_lattice, nearest_places

    groups, gxy = _group_positions(tt, labels)
    if len(groups) < 8:
        return labels, 0, set()
    lat = fit_lattice(gxy)
    if not lat.found:
        return labels, 0, set()
    spacing = min(lat.tree_spacing_m, lat.row_spacing_m)
    row, pos, dist = nearest_places(lat, gxy)
    frames = {
        g: set(np.concatenate([tt.frames[i] for i in np.flatnonzero(labels == g)]).tolist())
        for g in groups
    }
    new = labels.copy()
    joined = 0
    by_place: dict[tuple[int, int], list[int]] = {}
    for i, key in enumerate(zip(row.tolist(), pos.tolist(), strict=True)):
        by_place.setdefault(key, []).append(i)
    for members in by_place.values():
        if len(members) < 2:
            continue
        members.sort(key=lambda i: dist[i])
        keep = members[0]
        for j in members[1:]:
            a, b = groups[keep], groups[j]
            close = np.linalg.norm(gxy[keep] - gxy[j]) < 0.5 * spacing
            # a few frames together (a crown split once, two tracks overlapping at an edge)
            # do not make two trees of one place: two real trees would share nearly all
            shared = len(frames[a] & frames[b])
            if close and shared <= max(5, 0.25 * min(len(frames[a]), len(frames[b]))):
                new[new == b] = a
                frames[a] |= frames[b]
                joined += 1
    groups, gxy = _group_positions(tt, new)
    obs = np.array([tt.observations[new == g].sum() for g in groups])
    _, _, dist = nearest_places(lat, gxy)
    off = dist > 0.3 * spacing
    fragments = (
        set(groups[off & (obs < 0.1 * np.median(obs[~off]))].tolist()) if (~off).any() else set()
    )
    return new, joined, fragments


# CE90 of a circular 2D normal error of per-axis sigma s: sqrt(2 ln 10) s
CE90_PER_SIGMA = 2.1460
# consecutive frames' geotags share their attitude and GNSS errors: observations of one track
# count as about one independent sample per this many frames
FRAMES_PER_INDEPENDENT_SAMPLE = 10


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
) -> Inventory:
    """The deduplicated trees of a tracked flight; ``systematic_sigma_m`` (per axis, m) is the
    part of every geotag's error that no number of passes averages out (see
    :func:`position_ce90_m`)."""
    everything = tracks_to_points(tv)
    flat = flat_patches(everything)
    tt, labels, lattice_merged, fragments = _merge(everything, flat, cfg)
    # a flat track at an empty place of the grid the other trees draw may be a crown in a
    # neighbour's shadow: merged again with those kept
    shaded = _shaded_by_neighbours(everything, flat, tt, labels, cfg)
    if shaded.any():
        flat &= ~shaded
        tt, labels, lattice_merged, fragments = _merge(everything, flat, cfg)
    radius = _auto_radius(tt.xy_enu, cfg)
    groups = np.unique(labels)
    xy, diam, nobs, ntr, ce90 = [], [], [], [], []
    tree_of_track: dict[int, int] = {}
    min_obs = cfg.min_observations if min_observations is None else min_observations
    tree_id = 0
    for g in groups:
        m = labels == g
        if tt.observations[m].sum() < min_obs or g in fragments:
            continue
        tree_id += 1
        w = tt.observations[m].astype(float)
        xy.append((tt.xy_enu[m] * w[:, None]).sum(axis=0) / w.sum())
        d = tt.diameter_m[m]
        d = d[np.isfinite(d)]
        diam.append(float(np.median(d)) if len(d) else float("nan"))
        nobs.append(int(tt.observations[m].sum()))
        ntr.append(int(m.sum()))
        ce90.append(
            position_ce90_m(tt.xy_enu[m], tt.spread_m[m], tt.observations[m], systematic_sigma_m)
        )
        for t in tt.track_id[m]:
            tree_of_track[int(t)] = tree_id
    xy_a = np.array(xy).reshape(-1, 2)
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
    )

"""Multi-tree tracking across frames: Kalman bank, gated Hungarian assignment, life cycle.

Per frame: predict every track (carried by the camera's motion when known), gate candidate
pairs (Mahalanobis distance from the innovation covariance, or a metric radius), assign with
``scipy.optimize.linear_sum_assignment`` on the gated pairs only (sparse), update the matched
tracks, start tentative tracks from unmatched detections, and age the rest. A track whose
predicted position is outside the image coasts without spending its skipped-frame budget, for up
to ``max_out_of_view`` frames: a tree that leaves the view and comes back within a pass keeps its
id. A track counts once it has ``min_hits`` detections and at least one full (not partial)
canopy: a crown only ever seen cut by the frame edge never becomes a tree of its own.

With the detections' ground positions (their geotags), the tracker also uses what the image
cannot tell it: trees stand still on the ground.

- A track that has missed frames is matched again only by a detection on its own crown (ground
  gate), so a track coasting along the image border cannot collect stray detections.
- Before a detection starts a new track, it is compared with the tracks that lost their
  detection (still coasting, or removed within ``reid_s``): on the same crown, it continues that
  track (re-identification), and the track's image state starts again at the detection.
- A second detection inside a crown whose track was matched this frame, where the two together
  are about the crown's size, is a piece of that crown split by the detector: it starts no
  track (``track_id`` -1).

The ground gate is half the track's crown diameter, at least ``reid_gate_m``: a detection that
close to a crown's centre lies inside that crown, and a neighbouring tree's centre is at least a
planting distance away.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..config import TrackingConfig
from ..geo.matching import pairs_within, solve_pairs
from .ground import PIECE, GroundRules
from .kalman import KalmanBank
from .state import TrackTable

__all__ = [
    "PIECE",
    "FrameAssignment",
    "Tracker",
    "TrackSummary",
    "confirmed_tracks",
    "in_view",
    "summarise",
]

VIEW_MARGIN = 0.025  # of the image width: nearer the border a crown is cut and may be lost
# without re-identification, a track out of view coasts this many skip budgets plus frames
OUT_OF_VIEW_SKIPS, OUT_OF_VIEW_EXTRA = 6, 10
# gates up to this many times the median share one vectorised search; wider ones are apart
WIDE_GATE = 2.0
_EMA = 0.3  # weight of a new observation in a track's ground and diameter estimates


@dataclass(frozen=True)
class FrameAssignment:
    """Which track each detection of a frame went to (``track_id`` (N,), -1 for none)."""

    frame: int
    track_id: np.ndarray


@dataclass(slots=True)
class TrackSummary:
    """Per-track record: its frames, hits, the median diameter of its full-canopy
    observations (m) and the detector's mean score (NaN: none); numbers only, so that a long
    flight's thousands of tracks cost no memory per observation."""

    track_id: int
    first_frame: int
    last_frame: int
    hits: int = 0
    full_hits: int = 0
    diameter_m: float = float("nan")
    score_mean: float = float("nan")


def in_view(p: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixels (N, 2) well inside a width x height image (N,) bool: ``VIEW_MARGIN`` of the width
    from the border, where a crown is cut and its detection may be lost."""
    m = VIEW_MARGIN * width
    return (p[:, 0] >= m) & (p[:, 0] < width - m) & (p[:, 1] >= m) & (p[:, 1] < height - m)


class Tracker:
    """The multi-tree tracker of one video (see module doc): ``step`` once per frame with its
    detections; the tracks' summaries and the observations' final ids come from its log.

    ``rules`` is the ground-rule policy (``track/ground.py``), by default from ``cfg``.
    """

    def __init__(
        self,
        cfg: TrackingConfig,
        image_size: tuple[int, int],
        fps: float,
        max_out_of_view: int | None = None,
        rules: GroundRules | None = None,
        keep_log: bool = True,
    ):
        self.cfg = cfg
        # the observation log behind ``summaries``; a caller that keeps the observations
        # itself (the frame processor) turns it off rather than hold every one twice
        self.keep_log = keep_log
        self.W, self.H = image_size
        self.dt = 1.0 / fps
        self.kf = KalmanBank(q=cfg.process_noise_px**2, r=cfg.measurement_sigma_px**2)
        self.rules = rules or GroundRules(cfg, fps)
        self.s = TrackTable.empty()  # live tracks
        self.lost = TrackTable.empty()  # removed tracks, re-identifiable for reid_s after "last"
        # out of view a track coasts as long as a lost one can be re-identified
        reid = self.rules.reid_frames
        default_out = reid if reid > 0 else OUT_OF_VIEW_SKIPS * cfg.max_skipped + OUT_OF_VIEW_EXTRA
        self.max_out = max_out_of_view if max_out_of_view is not None else default_out
        self.next_id = 1
        self.reidentified = 0  # detections that continued a lost track
        self.pieces = 0  # detections taken for pieces of a crown tracked in the same frame
        self.alias: dict[int, int] = {}  # a new track found to continue a lost one: new -> old
        self._log: list[tuple[np.ndarray, ...]] = []
        self.frame = -1

    @property
    def ids(self) -> np.ndarray:
        return self.s.ids

    @property
    def hits(self) -> np.ndarray:
        return self.s.hits

    @property
    def n_live(self) -> int:
        return len(self.s.ids)

    def step(
        self,
        frame: int,
        uv: np.ndarray,
        *,
        partial: np.ndarray | None = None,
        diameter_m: np.ndarray | None = None,
        score: np.ndarray | None = None,
        warp: np.ndarray | None = None,
        ground_xy: np.ndarray | None = None,
    ) -> FrameAssignment:
        """Advance to ``frame`` with its detections (pixel centroids (N, 2)). ``warp`` is the
        homography from the previous frame's image to this one (camera motion), or None;
        ``ground_xy`` (N, 2) the detections' ground positions (local ENU, m; nan where
        unknown), or None to track in the image alone. Returns each detection's track id
        (-1: a piece of a crown tracked in the same frame).

        Example:
            >>> import numpy as np
            >>> from fieldcount.config import TrackingConfig
            >>> trk = Tracker(TrackingConfig(min_hits=2), (640, 480), fps=25.0)
            >>> for k in range(3):  # one crown moving 5 px a frame
            ...     fa = trk.step(k, np.array([[100.0 + 5 * k, 200.0]]))
            >>> fa.track_id.tolist(), [t.track_id for t in trk.confirmed()]
            ([1], [1])
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        n = len(uv)
        partial = np.zeros(n, bool) if partial is None else np.asarray(partial, bool)
        diam = np.full(n, np.nan) if diameter_m is None else np.asarray(diameter_m, float)
        rules = self.rules
        g_raw = rules.ground(ground_xy, n)
        self._predict(frame, warp)
        assign = np.full(n, -1, int)
        # 1. assignment in the image (the drift, zero unless remove_drift, is last frame's)
        g = g_raw - rules.drift_xy
        ti, di = self._associate(uv, g)
        if self.cfg.remove_drift and len(ti):
            rules.update_drift(self, ti, g_raw[di], partial[di])
            g = g_raw - rules.drift_xy
        self.kf.update(ti, uv[di])
        self._matched(ti, di, assign, g, diam, partial)
        matched_t = np.zeros(self.n_live, bool)
        matched_t[ti] = True
        # 2. the ground: lost tracks found again, pieces of crowns, young tracks stitched
        if rules.remembers:
            ri, _ = rules.reidentify(self, uv, g, diam, partial, assign, matched_t)
            matched_t = np.zeros(self.n_live, bool)  # revived tracks were appended
            matched_t[ti] = True
            matched_t[ri] = True
        piece = rules.pieces(self, g, diam, assign, ti, di)
        if rules.remembers:
            matched_t = rules.stitch(self, matched_t, assign)
        # 3. the life cycle: unmatched tracks age, the other detections start tracks
        self._age(matched_t)
        self._start(np.flatnonzero((assign < 0) & ~piece), uv, g, diam, partial, assign)
        self._log_frame(assign, partial, diam, score)
        return FrameAssignment(frame, assign)

    def _predict(self, frame: int, warp: np.ndarray | None) -> None:
        """Every track to ``frame``, carried by the camera's motion when it is used."""
        gap = 1 if self.frame < 0 else max(1, frame - self.frame)
        self.frame = frame
        use_warp = warp if self.cfg.motion != "none" else None
        self.kf.predict(self.dt * gap, use_warp, self.cfg.motion_sigma_px)

    def _start(
        self,
        new: np.ndarray,
        uv: np.ndarray,
        g: np.ndarray,
        diam: np.ndarray,
        partial: np.ndarray,
        assign: np.ndarray,
    ) -> None:
        """New tentative tracks from detections ``new``."""
        if not len(new):
            return
        self.kf.add(uv[new])
        ids = np.arange(self.next_id, self.next_id + len(new))
        self.next_id += len(new)
        fr = np.full(len(new), self.frame)
        born = TrackTable.new(
            len(new), ids=ids, hits=np.ones(len(new), int), first_frame=fr, last_frame=fr
        )
        self.s = TrackTable.concat([self.s, born])
        assign[new] = ids
        self._observe(
            np.arange(self.n_live - len(new), self.n_live), g[new], diam[new], partial[new]
        )

    def _log_frame(
        self,
        assign: np.ndarray,
        partial: np.ndarray,
        diam: np.ndarray,
        score: np.ndarray | None,
    ) -> None:
        """One log row per detection; summaries are built from it when asked for."""
        if not self.keep_log:
            return
        n = len(assign)
        self._log.append(
            (
                np.full(n, self.frame),
                assign.copy(),
                partial.copy(),
                diam.copy(),
                np.full(n, np.nan) if score is None else np.asarray(score, float),
            )
        )

    # --- per-track state -------------------------------------------------------------------

    def _keep(self, mask: np.ndarray) -> None:
        self.kf.keep(mask)
        self.s = self.s.take(mask)

    def _observe(self, ti: np.ndarray, g: np.ndarray, diam: np.ndarray, part: np.ndarray) -> None:
        """Fold observations into tracks ``ti``' ground and diameter estimates. A partial
        crown's centroid is pulled towards the image centre, so it never moves an estimate
        made from full canopies; the first full canopy replaces a partial one."""
        if not len(ti):
            return
        s = self.s
        cur, cfull = s.ground_xy[ti], s.ground_full[ti]
        ok = np.isfinite(g[:, 0])
        full = ok & ~part
        use = ok & (full | ~cfull)
        fresh = use & (~np.isfinite(cur[:, 0]) | (full & ~cfull))
        est = np.where(fresh[:, None], g, cur + _EMA * (g - cur))
        s.ground_xy[ti[use]] = est[use]
        s.recheck[ti[use & full & ~cfull]] = True
        s.ground_full[ti[use]] |= full[use]
        dok = ~part & np.isfinite(diam)
        cd = s.diameter_m[ti]
        d_est = np.where(np.isfinite(cd), cd + _EMA * (diam - cd), diam)
        s.diameter_m[ti[dok]] = d_est[dok]

    def _matched(self, ti, di, assign, g, diam, partial) -> None:
        if not len(ti):
            return
        s = self.s
        assign[di] = s.ids[ti]
        s.hits[ti] += 1
        s.skipped[ti] = 0
        s.out_of_view[ti] = 0
        s.last_frame[ti] = self.frame
        self._observe(ti, g[di], diam[di], partial[di])

    def _age(self, matched_t: np.ndarray) -> None:
        """Unmatched tracks coast: in view they spend the skipped budget, out of view another;
        removed ones are kept for re-identification for ``reid_s``."""
        s = self.s
        self.rules.forget(self)
        if not len(s.ids):
            return
        # near the border a track coasts like one outside the view
        inview = in_view(self.kf.x[:, :2], self.W, self.H)
        s.skipped[~matched_t & inview] += 1
        s.out_of_view[~matched_t & ~inview] += 1
        tentative = s.hits < self.cfg.min_hits
        alive = (s.skipped <= self.cfg.max_skipped) & (s.out_of_view <= self.max_out)
        # a tentative track may miss once, in view or out of it
        alive &= ~(tentative & (s.skipped + s.out_of_view > 1))
        self.rules.remember(self, ~alive)
        self._keep(alive)

    # --- association -----------------------------------------------------------------------

    def _associate(self, uv: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gated, sparse Hungarian assignment: (track indices, detection indices)."""
        empty = np.zeros(0, int), np.zeros(0, int)
        if not self.n_live or not len(uv):
            return empty
        pred = self.kf.x[:, :2]
        S = self.kf.innovation_cov()
        if self.cfg.gate == "mahalanobis":
            # search radius from the largest innovation std (2x2 eigenvalue), then the exact test
            a_, b_, d_ = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
            lam = 0.5 * (a_ + d_) + np.sqrt(0.25 * (a_ - d_) ** 2 + b_ * b_)
            radius = np.sqrt(self.cfg.gate_chi2 * lam)
        else:
            radius = np.full(len(pred), self.cfg.gate_px)
        # candidates: most tracks share one search radius (one vectorised KD-tree query); the
        # few whose gate has grown while coasting are searched on their own
        r_cap = WIDE_GATE * float(np.median(radius))
        wide = radius > r_cap
        tight = np.flatnonzero(~wide)
        r, c, _ = pairs_within(pred[tight], uv, r_cap)
        r = tight[r]
        if wide.any():
            wi = np.flatnonzero(wide)
            lists = cKDTree(uv).query_ball_point(pred[wi], radius[wi], return_sorted=False)
            lens = np.fromiter((len(x) for x in lists), int, len(lists))
            r = np.r_[r, np.repeat(wi, lens)]
            c = np.r_[c, np.fromiter((j for x in lists for j in x), int, int(lens.sum()))]
        if not len(r):
            return empty
        y = uv[c] - pred[r]
        if self.cfg.gate == "mahalanobis":
            Sr = S[r]
            det = Sr[:, 0, 0] * Sr[:, 1, 1] - Sr[:, 0, 1] * Sr[:, 1, 0]
            d2 = (
                Sr[:, 1, 1] * y[:, 0] ** 2
                - 2 * Sr[:, 0, 1] * y[:, 0] * y[:, 1]
                + Sr[:, 0, 0] * y[:, 1] ** 2
            ) / det
            ok = d2 <= self.cfg.gate_chi2
        else:
            ok = np.hypot(y[:, 0], y[:, 1]) <= self.cfg.gate_px
        ok &= self.rules.coasted_gate(self, r, c, g)
        r, c, y = r[ok], c[ok], y[ok]
        if not len(r):
            return empty
        # Euclidean centroid distance (the paper's cost)
        return solve_pairs(r, c, np.hypot(y[:, 0], y[:, 1]))

    def relabel(
        self, frame: np.ndarray, track_id: np.ndarray, diameter_m: np.ndarray
    ) -> np.ndarray:
        """Observations' track ids (N,) as they ended up: aliases resolved, and where one track
        then has several observations in a frame (pieces of one crown), the largest keeps the
        id and the others become pieces (-1)."""
        tid = self.resolve(track_id)
        if not self.alias or not len(tid):
            return tid
        tid = tid.copy()
        size = np.where(np.isfinite(diameter_m), diameter_m, -np.inf)
        order = np.lexsort((np.arange(len(tid)), -size, tid, frame))
        f, t = frame[order], tid[order]
        dup = np.r_[False, (f[1:] == f[:-1]) & (t[1:] == t[:-1])] & (t >= 0)
        tid[order[dup]] = PIECE
        return tid

    def resolve(self, track_id: np.ndarray) -> np.ndarray:
        """Track ids as logged -> the ids they ended up with (see ``alias``)."""
        track_id = np.asarray(track_id)
        if not self.alias:
            return track_id
        root = {}
        for t in self.alias:
            r = t
            while r in self.alias:
                r = self.alias[r]
            root[t] = r
        keys = np.fromiter(root, int, len(root))
        vals = np.fromiter(root.values(), int, len(root))
        order = np.argsort(keys)
        keys, vals = keys[order], vals[order]
        pos = np.clip(np.searchsorted(keys, track_id), 0, len(keys) - 1)
        hit = keys[pos] == track_id
        return np.where(hit, vals[pos], track_id)

    @property
    def summaries(self) -> dict[int, TrackSummary]:
        """Every track ever started, summarised from the observation log (empty when the
        tracker keeps none)."""
        if not self._log:
            return {}
        fr, tid, part, diam, score = (np.concatenate(c) for c in zip(*self._log, strict=True))
        return summarise(fr, self.relabel(fr, tid, diam), part, diam, score)

    def confirmed(self) -> list[TrackSummary]:
        """Tracks that count: enough hits and at least one full-canopy observation."""
        return confirmed_tracks(self.summaries, self.cfg.min_hits)


def summarise(
    frame: np.ndarray,
    track_id: np.ndarray,
    partial: np.ndarray,
    diameter_m: np.ndarray,
    score: np.ndarray,
) -> dict[int, TrackSummary]:
    """Per-track summaries from observation columns (N,) (any order)."""
    tracked = np.asarray(track_id) >= 0  # pieces of crowns (-1) belong to no track
    if not tracked.all():
        frame, track_id, partial = frame[tracked], track_id[tracked], partial[tracked]
        diameter_m, score = diameter_m[tracked], score[tracked]
    if not len(track_id):
        return {}
    order = np.argsort(track_id, kind="stable")
    fr, tid, part = frame[order], track_id[order], np.asarray(partial, bool)[order]
    diam, score = diameter_m[order], score[order]
    starts = np.r_[0, np.flatnonzero(np.diff(tid)) + 1]
    out = {}
    for a, b in zip(starts, np.r_[starts[1:], len(tid)], strict=True):
        full = ~part[a:b]
        d = diam[a:b][full]
        d = d[np.isfinite(d)]
        sc = score[a:b][np.isfinite(score[a:b])]
        out[int(tid[a])] = TrackSummary(
            int(tid[a]),
            int(fr[a:b].min()),
            int(fr[a:b].max()),
            hits=b - a,
            full_hits=int(full.sum()),
            diameter_m=float(np.median(d)) if len(d) else float("nan"),
            score_mean=float(sc.mean()) if len(sc) else float("nan"),
        )
    return out


def confirmed_tracks(summaries: dict[int, TrackSummary], min_hits: int) -> list[TrackSummary]:
    """The tracks that count: ``min_hits`` or more and at least one full-canopy observation."""
    return [s for s in summaries.values() if s.hits >= min_hits and s.full_hits >= 1]

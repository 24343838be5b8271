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

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..config import TrackingConfig
from ..geo.matching import pairs_within, solve_pairs
from .kalman import KalmanBank

__all__ = ["Tracker", "TrackSummary", "FrameAssignment", "summarise", "confirmed_tracks"]

PIECE = -1  # track_id of a detection that is a piece of a crown tracked in the same frame
VIEW_MARGIN = 0.025  # of the image width: nearer the border a crown is cut and may be lost
_EMA = 0.3  # weight of a new observation in a track's ground and diameter estimates


@dataclass(frozen=True)
class FrameAssignment:
    """Which track each detection of a frame went to (``track_id`` (N,), -1 for none)."""

    frame: int
    track_id: np.ndarray


@dataclass
class TrackSummary:
    """Per-track record kept by the tracker (plain Python: a few hundred live tracks)."""

    track_id: int
    first_frame: int
    last_frame: int
    hits: int = 0
    full_hits: int = 0
    diameters_m: list[float] = field(default_factory=list)  # full-canopy observations only
    scores: list[float] = field(default_factory=list)

    @property
    def diameter_m(self) -> float:
        return float(np.median(self.diameters_m)) if self.diameters_m else float("nan")


# per-track state kept beside the Kalman bank, in the bank's order
_STATE: dict[str, tuple[tuple[int, ...], type, float]] = {
    "ids": ((), int, 0),
    "hits": ((), int, 0),
    "skipped": ((), int, 0),  # frames missed while predicted in view
    "out": ((), int, 0),  # frames missed while predicted out of view
    "gxy": ((2,), float, np.nan),  # ground position estimate, local ENU m (nan: unknown)
    "gfull": ((), bool, False),  # that estimate comes from full-canopy observations
    "recheck": ((), bool, False),  # the estimate just became a full-canopy one
    "dia": ((), float, np.nan),  # crown diameter estimate from full canopies, m
    "first": ((), int, 0),  # frame of the first detection
    "last": ((), int, 0),  # frame of the latest detection
}


def in_view(p: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixels (N, 2) well inside a width x height image (N,) bool: ``VIEW_MARGIN`` of the width
    from the border, where a crown is cut and its detection may be lost."""
    m = VIEW_MARGIN * width
    return (p[:, 0] >= m) & (p[:, 0] < width - m) & (p[:, 1] >= m) & (p[:, 1] < height - m)


def _empty_state() -> dict[str, np.ndarray]:
    return {k: np.full((0, *shape), fill, dtype) for k, (shape, dtype, fill) in _STATE.items()}


class Tracker:
    def __init__(
        self,
        cfg: TrackingConfig,
        image_size: tuple[int, int],
        fps: float,
        max_out_of_view: int | None = None,
    ):
        self.cfg = cfg
        self.W, self.H = image_size
        self.dt = 1.0 / fps
        self.kf = KalmanBank(q=cfg.process_noise_px**2, r=cfg.measurement_sigma_px**2)
        self.s = _empty_state()  # live tracks
        self.lost = _empty_state()  # removed tracks, re-identifiable for reid_s after "last"
        self.reid_frames = int(round(cfg.reid_s * fps)) if cfg.ground_rules else 0
        # out of view a track coasts as long as a lost one can be re-identified
        default_out = self.reid_frames if self.reid_frames > 0 else 6 * cfg.max_skipped + 10
        self.max_out = max_out_of_view if max_out_of_view is not None else default_out
        # a new track is compared with the lost ones until it has been tracked this long
        self.young_frames = 4 * self.reid_frames
        self.next_id = 1
        self.reidentified = 0  # detections that continued a lost track
        self.pieces = 0  # detections taken for pieces of a crown tracked in the same frame
        self.alias: dict[int, int] = {}  # a new track found to continue a lost one: new -> old
        # the geotags' error common to a frame (GNSS walk), against the tracks' settled ground
        # positions: removed before any ground comparison when ``remove_drift`` is on
        self.drift_xy = np.zeros(2)
        self._log: list[tuple[np.ndarray, ...]] = []
        self.frame = -1

    @property
    def ids(self) -> np.ndarray:
        return self.s["ids"]

    @property
    def hits(self) -> np.ndarray:
        return self.s["hits"]

    @property
    def n_live(self) -> int:
        return len(self.s["ids"])

    def _gate_m(self, dia: np.ndarray) -> np.ndarray:
        """Ground gate per track (m): half its crown diameter, at least ``reid_gate_m``."""
        return np.fmax(self.cfg.reid_gate_m, 0.5 * dia)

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
        unknown), or None to track in the image alone."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        n_det = len(uv)
        partial = np.zeros(n_det, bool) if partial is None else np.asarray(partial, bool)
        diam = np.full(n_det, np.nan) if diameter_m is None else np.asarray(diameter_m, float)
        g = (
            np.full((n_det, 2), np.nan)
            if ground_xy is None or not self.cfg.ground_rules
            else np.asarray(ground_xy, float).reshape(-1, 2)[:, :2]
        )
        gap = 1 if self.frame < 0 else max(1, frame - self.frame)
        self.frame = frame
        use_warp = warp if self.cfg.motion != "none" else None
        self.kf.predict(self.dt * gap, use_warp, self.cfg.motion_sigma_px)
        assign = np.full(n_det, -1, int)
        g_raw = g
        g = g_raw - self.drift_xy  # (drift zero unless remove_drift; then last frame's)
        ti, di = self._associate(uv, g)
        if self.cfg.remove_drift and len(ti):
            self._update_drift(ti, g_raw[di], partial[di])
            g = g_raw - self.drift_xy
        self.kf.update(ti, uv[di])
        self._matched(ti, di, assign, g, diam, partial)
        matched_t = np.zeros(self.n_live, bool)
        matched_t[ti] = True
        if self.reid_frames > 0:
            ri, _ = self._reidentify(uv, g, diam, partial, assign, matched_t)
            matched_t = np.zeros(self.n_live, bool)  # revived tracks were appended
            matched_t[ti] = True
            matched_t[ri] = True
        piece = self._pieces(g, diam, assign, ti, di)
        if self.reid_frames > 0:
            matched_t = self._stitch(matched_t, assign)
        self._age(matched_t)
        new = np.flatnonzero((assign < 0) & ~piece)
        if len(new):
            self.kf.add(uv[new])
            ids = np.arange(self.next_id, self.next_id + len(new))
            self.next_id += len(new)
            fr = np.full(len(new), frame)
            self._append(self.s, ids=ids, hits=np.ones(len(new), int), first=fr, last=fr)
            assign[new] = ids
            self._observe(
                np.arange(self.n_live - len(new), self.n_live), g[new], diam[new], partial[new]
            )
        # one log row per detection; summaries are built from it when asked for
        self._log.append(
            (
                np.full(n_det, frame),
                assign.copy(),
                partial.copy(),
                diam.copy(),
                np.full(n_det, np.nan) if score is None else np.asarray(score, float),
            )
        )
        return FrameAssignment(frame, assign)

    # --- per-track state -------------------------------------------------------------------

    @staticmethod
    def _append(state: dict[str, np.ndarray], **cols: np.ndarray) -> None:
        n = len(cols["ids"])
        for k in state:
            shape, dtype, fill = _STATE[k]
            v = cols.get(k)
            v = np.full((n, *shape), fill, dtype) if v is None else np.asarray(v, dtype)
            state[k] = np.concatenate([state[k], v.reshape(n, *shape)])

    def _keep(self, mask: np.ndarray) -> None:
        self.kf.keep(mask)
        self.s = {k: v[mask] for k, v in self.s.items()}

    def _observe(self, ti: np.ndarray, g: np.ndarray, diam: np.ndarray, part: np.ndarray) -> None:
        """Fold observations into tracks ``ti``' ground and diameter estimates. A partial
        crown's centroid is pulled towards the image centre, so it never moves an estimate
        made from full canopies; the first full canopy replaces a partial one."""
        if not len(ti):
            return
        s = self.s
        cur, cfull = s["gxy"][ti], s["gfull"][ti]
        ok = np.isfinite(g[:, 0])
        full = ok & ~part
        use = ok & (full | ~cfull)
        fresh = use & (~np.isfinite(cur[:, 0]) | (full & ~cfull))
        est = np.where(fresh[:, None], g, cur + _EMA * (g - cur))
        s["gxy"][ti[use]] = est[use]
        s["recheck"][ti[use & full & ~cfull]] = True
        s["gfull"][ti[use]] |= full[use]
        dok = ~part & np.isfinite(diam)
        cd = s["dia"][ti]
        d_est = np.where(np.isfinite(cd), cd + _EMA * (diam - cd), diam)
        s["dia"][ti[dok]] = d_est[dok]

    def _update_drift(self, ti: np.ndarray, g_raw: np.ndarray, part: np.ndarray) -> None:
        """The geotags' error common to every crown in a frame (a GNSS walk, a slow attitude
        bias), against the ground positions the tracks have settled on: the median offset of
        this frame's full-canopy geotags from their tracks' full-canopy estimates (at least 5
        tracks followed for 5 frames or more). Static crowns do not move, so that is the drift
        to remove before any ground comparison."""
        s = self.s
        ok = ~part & np.isfinite(g_raw[:, 0]) & s["gfull"][ti] & (s["hits"][ti] >= 5)
        if ok.sum() >= 5:
            self.drift_xy = np.median(g_raw[ok] - s["gxy"][ti[ok]], axis=0)

    def _matched(self, ti, di, assign, g, diam, partial) -> None:
        if not len(ti):
            return
        s = self.s
        assign[di] = s["ids"][ti]
        s["hits"][ti] += 1
        s["skipped"][ti] = 0
        s["out"][ti] = 0
        s["last"][ti] = self.frame
        self._observe(ti, g[di], diam[di], partial[di])

    def _age(self, matched_t: np.ndarray) -> None:
        """Unmatched tracks coast: in view they spend the skipped budget, out of view another;
        removed ones are kept for re-identification for ``reid_s``."""
        s = self.s
        if self.reid_frames > 0 and len(self.lost["ids"]):
            young = self.frame - self.lost["last"] <= self.reid_frames + self.young_frames
            self.lost = {k: v[young] for k, v in self.lost.items()}
        if not len(s["ids"]):
            return
        # near the border a track coasts like one outside the view
        inview = in_view(self.kf.x[:, :2], self.W, self.H)
        s["skipped"][~matched_t & inview] += 1
        s["out"][~matched_t & ~inview] += 1
        tentative = s["hits"] < self.cfg.min_hits
        alive = (s["skipped"] <= self.cfg.max_skipped) & (s["out"] <= self.max_out)
        # a tentative track may miss once, in view or out of it
        alive &= ~(tentative & (s["skipped"] + s["out"] > 1))
        dead = ~alive & np.isfinite(s["gxy"][:, 0])
        if self.reid_frames > 0 and dead.any():
            cols = {k: v[dead] for k, v in s.items()}
            self._append(self.lost, **cols)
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
        r_cap = 2.0 * float(np.median(radius))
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
        # a track that has missed frames takes only a detection on its own crown (its image
        # gate has grown while it coasted; the ground has not moved)
        s = self.s
        coasted = (s["skipped"][r] + s["out"][r]) >= 2
        gd = np.hypot(*(g[c] - s["gxy"][r]).T)
        ok &= ~(coasted & np.isfinite(gd) & (gd > self._gate_m(s["dia"][r])))
        r, c, y = r[ok], c[ok], y[ok]
        if not len(r):
            return empty
        # Euclidean centroid distance (the paper's cost)
        return solve_pairs(r, c, np.hypot(y[:, 0], y[:, 1]))

    def _candidates(self, live: np.ndarray, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        """State ``keys`` of live tracks ``live`` followed by every lost track's."""
        return {k: np.concatenate([self.s[k][live], self.lost[k]]) for k in keys}

    def _reidentify(self, uv, g, diam, partial, assign, matched_t):
        """Unmatched detections on the crown of a track that lost its detection (live and
        unmatched, or removed within ``reid_s``) continue it. Returns the continued live
        tracks' indices and their detections."""
        none = np.zeros(0, int), np.zeros(0, int)
        free = np.flatnonzero((assign < 0) & np.isfinite(g[:, 0]))
        if not len(free):
            return none
        s, lost = self.s, self.lost
        # within reid_s of their last detection: later, a tree is seen again on another pass
        live = np.flatnonzero(
            ~matched_t & np.isfinite(s["gxy"][:, 0]) & (self.frame - s["last"] <= self.reid_frames)
        )
        c = self._candidates(live, ("gxy", "dia"))
        if not len(c["gxy"]):
            return none
        cd = c["dia"]
        recent = np.r_[np.ones(len(live), bool), self.frame - lost["last"] <= self.reid_frames]
        gate = self._gate_m(cd)
        i, j, dist = pairs_within(g[free], c["gxy"], float(np.max(gate)))
        ok = (dist <= gate[j]) & recent[j]
        # the same crown has about the same size (a cut one is smaller)
        ratio = diam[free][i] / cd[j]
        known = np.isfinite(ratio)
        ok &= ~known | (ratio <= 2.0)
        ok &= ~(known & ~partial[free][i] & (ratio < 0.5))
        a, cand = solve_pairs(i[ok], j[ok], dist[ok])
        if not len(a):
            return none
        det = free[a]
        is_live = cand < len(live)
        # live tracks: the image state starts again at the detection
        li, ld = live[cand[is_live]], det[is_live]
        self.kf.reset(li, uv[ld])
        s["skipped"][li] = 0
        s["out"][li] = 0
        # removed tracks come back with their id and history
        lj, lsel = det[~is_live], cand[~is_live] - len(live)
        if len(lj):
            self.kf.add(uv[lj])
            self._append(s, **{k: lost[k][lsel] for k in _STATE})
            back = np.ones(len(lost["ids"]), bool)
            back[lsel] = False
            self.lost = {k: v[back] for k, v in lost.items()}
        idx = np.concatenate([li, np.arange(self.n_live - len(lj), self.n_live)])
        dets = np.concatenate([ld, lj])
        self._matched(idx, dets, assign, g, diam, partial)
        self.reidentified += len(dets)
        return idx, dets

    def _stitch(self, matched_t: np.ndarray, assign: np.ndarray) -> np.ndarray:
        """A young track (born within 4 ``reid_s``) with a full-canopy ground position on the
        crown of an older track is that crown: it continues a track last detected at most
        ``reid_s`` before it was born (a crown that came back as a sliver at the border, too far
        from its centre to be re-identified at once), and a track it was seen together with
        when both centres, from full canopies, are within half the larger crown (a crown the
        detector split, both pieces tracked). It takes the older track's id (``alias`` maps
        its own id to it); observations of one id in one frame are resolved afterwards (see
        ``relabel``). Returns ``matched_t`` for the tracks left."""
        s, lost = self.s, self.lost
        # checked when the first full canopy comes in, then every 5th frame (staggered)
        age = self.frame - s["first"]
        due = s["recheck"] | (age % 5 == 0)
        young = np.flatnonzero(matched_t & s["gfull"] & (age <= self.young_frames) & due)
        s["recheck"][young] = False
        if not len(young):
            return matched_t
        live = np.flatnonzero(np.isfinite(s["gxy"][:, 0]))
        nl = len(live)
        c = self._candidates(live, ("gxy", "dia", "last", "first", "gfull", "ids"))
        yd, yf = s["dia"][young], s["first"][young]
        gate = self._gate_m(c["dia"])
        r_max = max(
            float(np.max(gate, initial=0.0)), 0.5 * float(np.nanmax(np.r_[yd, c["dia"], 0.0]))
        )
        i, j, dist = pairs_within(s["gxy"][young], c["gxy"], r_max)
        i_t = young[i]
        gap = yf[i] - c["last"][j]
        older = (c["first"][j] < yf[i]) | ((c["first"][j] == yf[i]) & (c["ids"][j] < s["ids"][i_t]))
        # not seen together: within reid_s (later, a tree is seen again on another pass)
        ratio = yd[i] / c["dia"][j]
        apart = (gap > 0) & (gap <= self.reid_frames) & (dist <= gate[j])
        apart &= ~np.isfinite(ratio) | ((ratio >= 0.5) & (ratio <= 2.0))
        # seen together: two pieces of one crown
        together = (gap <= 0) & c["gfull"][j] & older
        together &= dist <= 0.5 * np.fmax(yd[i], c["dia"][j])
        not_self = np.r_[live, np.full(len(lost["ids"]), -1)][j] != i_t
        ok = (apart | together) & not_self
        a, b = solve_pairs(i[ok], j[ok], dist[ok])
        if not len(a):
            return matched_t
        a = young[a]
        # a track absorbed here cannot also absorb another (no chains within one frame)
        is_a = np.zeros(self.n_live, bool)
        is_a[a] = True
        absorber = np.full(len(b), -1)
        in_live = b < nl
        absorber[in_live] = live[b[in_live]]
        keep_pair = (absorber < 0) | ~is_a[np.maximum(absorber, 0)]
        a, b = a[keep_pair], b[keep_pair]
        drop = np.zeros(self.n_live, bool)
        gone = np.zeros(len(lost["ids"]), bool)
        for t, j in zip(a.tolist(), b.tolist(), strict=True):
            new_id = int(s["ids"][t])
            if j < nl:  # an older live track absorbs the young one, and its image state
                o = int(live[j])
                old_id = int(s["ids"][o])
                if not matched_t[o]:
                    self.kf.x[o], self.kf.P[o] = self.kf.x[t], self.kf.P[t]
                    s["skipped"][o] = s["out"][o] = 0
                    matched_t[o] = True
                s["hits"][o] += s["hits"][t]
                s["first"][o] = min(s["first"][o], s["first"][t])
                s["last"][o] = self.frame
                drop[t] = True
            else:  # the young track takes a lost track's id and history
                k = j - nl
                old_id = int(lost["ids"][k])
                s["ids"][t] = old_id
                s["hits"][t] += lost["hits"][k]
                s["first"][t] = lost["first"][k]
                if not np.isfinite(s["dia"][t]):
                    s["dia"][t] = lost["dia"][k]
                gone[k] = True
            self.alias[new_id] = old_id
            assign[assign == new_id] = old_id
        self.reidentified += len(a)
        self.lost = {k: v[~gone] for k, v in lost.items()}
        self._keep(~drop)
        return matched_t[~drop]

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

    def _pieces(self, g, diam, assign, ti, di) -> np.ndarray:
        """Unmatched detections that are pieces of a crown matched this frame (N,) bool: within
        half its diameter of its centre, while the matched detection is smaller than the crown
        and the two together are not larger."""
        piece = np.zeros(len(assign), bool)
        free = np.flatnonzero((assign < 0) & np.isfinite(g[:, 0]) & np.isfinite(diam))
        if not len(free) or not len(ti):
            return piece
        s = self.s
        D = s["dia"][ti]
        ok_t = s["gfull"][ti] & np.isfinite(D) & np.isfinite(diam[di]) & (diam[di] < 0.85 * D)
        if not ok_t.any():
            return piece
        ti, di, D = ti[ok_t], di[ok_t], D[ok_t]
        tg = s["gxy"][ti]
        dist = np.hypot(g[free, None, 0] - tg[None, :, 0], g[free, None, 1] - tg[None, :, 1])
        together = np.hypot(diam[free, None], diam[di][None, :]) <= 1.3 * D[None, :]
        ok = (dist <= 0.5 * D[None, :]) & together
        hit = ok.any(axis=1)
        piece[free[hit]] = True
        assign[free[hit]] = PIECE
        self.pieces += int(hit.sum())
        return piece

    @property
    def summaries(self) -> dict[int, TrackSummary]:
        """Every track ever started, summarised from the observation log."""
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
        out[int(tid[a])] = TrackSummary(
            int(tid[a]),
            int(fr[a:b].min()),
            int(fr[a:b].max()),
            hits=b - a,
            full_hits=int(full.sum()),
            diameters_m=d[np.isfinite(d)].tolist(),
            scores=score[a:b][np.isfinite(score[a:b])].tolist(),
        )
    return out


def confirmed_tracks(summaries: dict[int, TrackSummary], min_hits: int) -> list[TrackSummary]:
    """The tracks that count: ``min_hits`` or more and at least one full-canopy observation."""
    return [s for s in summaries.values() if s.hits >= min_hits and s.full_hits >= 1]

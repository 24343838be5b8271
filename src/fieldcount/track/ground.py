"""The tracker's ground rules: what the detections' ground positions (their geotags) tell the
tracker that the image cannot. Trees stand still on the ground, so

- a track that has missed frames is matched again only by a detection on its own crown (its
  image gate has grown while it coasted; the ground has not moved): ``coasted_gate``;
- before a detection starts a new track, it is compared with the tracks that lost their
  detection (still coasting, or removed within ``reid_s``): on the same crown, it continues
  that track (re-identification): ``reidentify``;
- a young track on the crown of an older one is that crown (a sliver at the border that came
  back, or a crown split by the detector and both pieces tracked): ``stitch``;
- a second detection inside a crown matched this frame, where the two together are about the
  crown's size, is a piece of that crown and starts no track: ``pieces``;
- with ``remove_drift``, the geotags' error common to a frame (a GNSS walk) is measured against
  the settled tracks and removed before any ground comparison: ``update_drift``.

The ground gate is half the track's crown diameter, at least ``reid_gate_m``: a detection that
close to a crown's centre lies inside that crown, and a neighbouring tree's centre is at least a
planting distance away. ``GroundRules.off()`` is the image-only tracker of the seed paper.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..config import TrackingConfig
from ..geo.matching import pairs_within, solve_pairs
from .state import TrackTable

if TYPE_CHECKING:
    from .tracker import Tracker

__all__ = ["GroundRules", "PIECE"]

PIECE = -1  # track_id of a detection that is a piece of a crown tracked in the same frame

# the ground gate: a detection within this fraction of a crown's diameter of its centre lies
# inside it (and two crowns' centres this close are one crown)
GATE_CROWN_FRACTION = 0.5
# a detection more than twice a crown's diameter is not that crown; a full canopy under half
# of it is not either (a canopy cut by the frame edge may be smaller)
SAME_CROWN_MAX_RATIO = 2.0
SAME_CROWN_MIN_RATIO = 0.5
# a track that has missed this many frames takes only a detection on its own crown
COASTED_MISSES = 2
# a track detected this often has settled its ground position: the drift's reference
SETTLED_HITS = 5
# the drift of a frame from at least this many settled tracks
MIN_DRIFT_TRACKS = 5
# a young track is compared with the older ones when its first full canopy comes in, then
# every this many frames (staggered by its age)
RECHECK_EVERY = 5
# tracks are young (may be stitched to an older one) for this many re-identification spans
YOUNG_SPANS = 4
# a crown may have a piece beside its matched detection when that detection is smaller than
# this share of the crown, and the two together (root sum of squares) are no larger than this
# many crowns
PIECE_MAX_SHARE = 0.85
PIECES_MAX_TOGETHER = 1.3


class GroundRules:
    """The ground rules of one tracker (see module doc), built from its settings; the tracker
    calls each rule at its phase of ``Tracker.step``."""

    def __init__(self, cfg: TrackingConfig, fps: float) -> None:
        self.cfg = cfg
        self.reid_frames = int(round(cfg.reid_s * fps)) if cfg.ground_rules else 0
        # a new track is compared with the lost ones until it has been tracked this long
        self.young_frames = YOUNG_SPANS * self.reid_frames
        # the geotags' error common to a frame (GNSS walk), against the tracks' settled ground
        # positions: removed before any ground comparison when ``remove_drift`` is on
        self.drift_xy = np.zeros(2)

    @property
    def on(self) -> bool:
        """The geotags are used (``ground_rules``)."""
        return self.cfg.ground_rules

    @property
    def remembers(self) -> bool:
        """Removed tracks are kept for re-identification and stitching (``reid_s`` > 0)."""
        return self.reid_frames > 0

    def ground(self, ground_xy: np.ndarray | None, n_det: int) -> np.ndarray:
        """The detections' ground positions (N, 2) the rules use: NaN when there are none or
        the rules are off."""
        if ground_xy is None or not self.on:
            return np.full((n_det, 2), np.nan)
        return np.asarray(ground_xy, float).reshape(-1, 2)[:, :2]

    def coasted_gate(self, trk: Tracker, r: np.ndarray, c: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Candidate pairs (track r, detection c) (P,) allowed by the ground: a track that has
        missed frames takes only a detection on its own crown."""
        s = trk.s
        coasted = (s.skipped[r] + s.out_of_view[r]) >= COASTED_MISSES
        gd = np.hypot(*(g[c] - s.ground_xy[r]).T)
        return ~(coasted & np.isfinite(gd) & (gd > self.gate_m(s.diameter_m[r])))

    def forget(self, trk: Tracker) -> None:
        """Lost tracks too old to be re-identified or stitched to are dropped."""
        if self.remembers and len(trk.lost):
            young = trk.frame - trk.lost.last_frame <= self.reid_frames + self.young_frames
            trk.lost = trk.lost.take(young)

    def remember(self, trk: Tracker, dead: np.ndarray) -> None:
        """Tracks about to be removed (K,) bool, those with a ground position, are kept lost."""
        dead = dead & np.isfinite(trk.s.ground_xy[:, 0])
        if self.remembers and dead.any():
            trk.lost = TrackTable.concat([trk.lost, trk.s.take(dead)])

    def gate_m(self, dia: np.ndarray) -> np.ndarray:
        """Ground gate per track (m): half its crown diameter, at least ``reid_gate_m``."""
        return np.fmax(self.cfg.reid_gate_m, GATE_CROWN_FRACTION * dia)

    def update_drift(
        self, trk: Tracker, ti: np.ndarray, g_raw: np.ndarray, part: np.ndarray
    ) -> None:
        """The geotags' error common to every crown in a frame (a GNSS walk, a slow attitude
        bias), against the ground positions the tracks have settled on: the median offset of
        this frame's full-canopy geotags from their tracks' full-canopy estimates (at least 5
        tracks followed for 5 frames or more). Static crowns do not move, so that is the drift
        to remove before any ground comparison."""
        s = trk.s
        ok = ~part & np.isfinite(g_raw[:, 0]) & s.ground_full[ti] & (s.hits[ti] >= SETTLED_HITS)
        if ok.sum() >= MIN_DRIFT_TRACKS:
            self.drift_xy = np.median(g_raw[ok] - s.ground_xy[ti[ok]], axis=0)

    def _candidates(self, trk: Tracker, live: np.ndarray) -> TrackTable:
        """The live tracks ``live`` followed by every lost track."""
        return TrackTable.concat([trk.s.take(live), trk.lost])

    def reidentify(
        self,
        trk: Tracker,
        uv: np.ndarray,
        g: np.ndarray,
        diam: np.ndarray,
        partial: np.ndarray,
        assign: np.ndarray,
        matched_t: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Unmatched detections on the crown of a track that lost its detection (live and
        unmatched, or removed within ``reid_s``) continue it. Returns the continued live
        tracks' indices and their detections."""
        none = np.zeros(0, int), np.zeros(0, int)
        free = np.flatnonzero((assign < 0) & np.isfinite(g[:, 0]))
        if not len(free):
            return none
        s, lost = trk.s, trk.lost
        # within reid_s of their last detection: later, a tree is seen again on another pass
        live = np.flatnonzero(
            ~matched_t
            & np.isfinite(s.ground_xy[:, 0])
            & (trk.frame - s.last_frame <= self.reid_frames)
        )
        c = self._candidates(trk, live)
        if not len(c.ground_xy):
            return none
        cd = c.diameter_m
        recent = np.r_[np.ones(len(live), bool), trk.frame - lost.last_frame <= self.reid_frames]
        gate = self.gate_m(cd)
        i, j, dist = pairs_within(g[free], c.ground_xy, float(np.max(gate)))
        ok = (dist <= gate[j]) & recent[j]
        # the same crown has about the same size (a cut one is smaller)
        ratio = diam[free][i] / cd[j]
        known = np.isfinite(ratio)
        ok &= ~known | (ratio <= SAME_CROWN_MAX_RATIO)
        ok &= ~(known & ~partial[free][i] & (ratio < SAME_CROWN_MIN_RATIO))
        a, cand = solve_pairs(i[ok], j[ok], dist[ok])
        if not len(a):
            return none
        det = free[a]
        is_live = cand < len(live)
        # live tracks: the image state starts again at the detection
        li, ld = live[cand[is_live]], det[is_live]
        trk.kf.reset(li, uv[ld])
        s.skipped[li] = 0
        s.out_of_view[li] = 0
        # removed tracks come back with their id and history
        lj, lsel = det[~is_live], cand[~is_live] - len(live)
        if len(lj):
            trk.kf.add(uv[lj])
            trk.s = TrackTable.concat([trk.s, lost.take(lsel)])
            back = np.ones(len(lost.ids), bool)
            back[lsel] = False
            trk.lost = lost.take(back)
        idx = np.concatenate([li, np.arange(trk.n_live - len(lj), trk.n_live)])
        dets = np.concatenate([ld, lj])
        trk._matched(idx, dets, assign, g, diam, partial)
        trk.reidentified += len(dets)
        return idx, dets

    def stitch(self, trk: Tracker, matched_t: np.ndarray, assign: np.ndarray) -> np.ndarray:
        """A young track (born within 4 ``reid_s``) with a full-canopy ground position on the
        crown of an older track is that crown: it continues a track last detected at most
        ``reid_s`` before it was born (a crown that came back as a sliver at the border, too far
        from its centre to be re-identified at once), and a track it was seen together with
        when both centres, from full canopies, are within half the larger crown (a crown the
        detector split, both pieces tracked). It takes the older track's id (``alias`` maps
        its own id to it); observations of one id in one frame are resolved afterwards (see
        ``relabel``). Returns ``matched_t`` for the tracks left."""
        s, lost = trk.s, trk.lost
        # checked when the first full canopy comes in, then every 5th frame (staggered)
        age = trk.frame - s.first_frame
        due = s.recheck | (age % RECHECK_EVERY == 0)
        young = np.flatnonzero(matched_t & s.ground_full & (age <= self.young_frames) & due)
        s.recheck[young] = False
        if not len(young):
            return matched_t
        live = np.flatnonzero(np.isfinite(s.ground_xy[:, 0]))
        nl = len(live)
        c = self._candidates(trk, live)
        yd, yf = s.diameter_m[young], s.first_frame[young]
        gate = self.gate_m(c.diameter_m)
        r_max = max(
            float(np.max(gate, initial=0.0)),
            GATE_CROWN_FRACTION * float(np.nanmax(np.r_[yd, c.diameter_m, 0.0])),
        )
        i, j, dist = pairs_within(s.ground_xy[young], c.ground_xy, r_max)
        i_t = young[i]
        gap = yf[i] - c.last_frame[j]
        older = (c.first_frame[j] < yf[i]) | ((c.first_frame[j] == yf[i]) & (c.ids[j] < s.ids[i_t]))
        # not seen together: within reid_s (later, a tree is seen again on another pass)
        ratio = yd[i] / c.diameter_m[j]
        apart = (gap > 0) & (gap <= self.reid_frames) & (dist <= gate[j])
        apart &= ~np.isfinite(ratio) | (
            (ratio >= SAME_CROWN_MIN_RATIO) & (ratio <= SAME_CROWN_MAX_RATIO)
        )
        # seen together: two pieces of one crown
        together = (gap <= 0) & c.ground_full[j] & older
        together &= dist <= GATE_CROWN_FRACTION * np.fmax(yd[i], c.diameter_m[j])
        not_self = np.r_[live, np.full(len(lost.ids), -1)][j] != i_t
        ok = (apart | together) & not_self
        a, b = solve_pairs(i[ok], j[ok], dist[ok])
        if not len(a):
            return matched_t
        a = young[a]
        # a track absorbed here cannot also absorb another (no chains within one frame)
        is_a = np.zeros(trk.n_live, bool)
        is_a[a] = True
        absorber = np.full(len(b), -1)
        in_live = b < nl
        absorber[in_live] = live[b[in_live]]
        keep_pair = (absorber < 0) | ~is_a[np.maximum(absorber, 0)]
        a, b = a[keep_pair], b[keep_pair]
        drop = np.zeros(trk.n_live, bool)
        gone = np.zeros(len(lost.ids), bool)
        for t, j in zip(a.tolist(), b.tolist(), strict=True):
            new_id = int(s.ids[t])
            if j < nl:  # an older live track absorbs the young one, and its image state
                o = int(live[j])
                old_id = int(s.ids[o])
                if not matched_t[o]:
                    trk.kf.x[o], trk.kf.P[o] = trk.kf.x[t], trk.kf.P[t]
                    s.skipped[o] = s.out_of_view[o] = 0
                    matched_t[o] = True
                s.hits[o] += s.hits[t]
                s.first_frame[o] = min(s.first_frame[o], s.first_frame[t])
                s.last_frame[o] = trk.frame
                drop[t] = True
            else:  # the young track takes a lost track's id and history
                k = j - nl
                old_id = int(lost.ids[k])
                s.ids[t] = old_id
                s.hits[t] += lost.hits[k]
                s.first_frame[t] = lost.first_frame[k]
                if not np.isfinite(s.diameter_m[t]):
                    s.diameter_m[t] = lost.diameter_m[k]
                gone[k] = True
            trk.alias[new_id] = old_id
            assign[assign == new_id] = old_id
        trk.reidentified += len(a)
        trk.lost = lost.take(~gone)
        trk._keep(~drop)
        return matched_t[~drop]

    def pieces(
        self,
        trk: Tracker,
        g: np.ndarray,
        diam: np.ndarray,
        assign: np.ndarray,
        ti: np.ndarray,
        di: np.ndarray,
    ) -> np.ndarray:
        """Unmatched detections that are pieces of a crown matched this frame (N,) bool: within
        half its diameter of its centre, while the matched detection is smaller than the crown
        and the two together are not larger."""
        piece = np.zeros(len(assign), bool)
        free = np.flatnonzero((assign < 0) & np.isfinite(g[:, 0]) & np.isfinite(diam))
        if not len(free) or not len(ti):
            return piece
        s = trk.s
        D = s.diameter_m[ti]
        ok_t = (
            s.ground_full[ti]
            & np.isfinite(D)
            & np.isfinite(diam[di])
            & (diam[di] < PIECE_MAX_SHARE * D)
        )
        if not ok_t.any():
            return piece
        ti, di, D = ti[ok_t], di[ok_t], D[ok_t]
        tg = s.ground_xy[ti]
        dist = np.hypot(g[free, None, 0] - tg[None, :, 0], g[free, None, 1] - tg[None, :, 1])
        together = np.hypot(diam[free, None], diam[di][None, :]) <= PIECES_MAX_TOGETHER * D[None, :]
        ok = (dist <= GATE_CROWN_FRACTION * D[None, :]) & together
        hit = ok.any(axis=1)
        piece[free[hit]] = True
        assign[free[hit]] = PIECE
        trk.pieces += int(hit.sum())
        return piece

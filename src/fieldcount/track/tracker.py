"""Multi-tree tracking across frames: Kalman bank, gated Hungarian assignment, life cycle.

Per frame: predict every track (carried by the camera's motion when known), gate candidate
pairs (Mahalanobis distance from the innovation covariance, or a metric radius), assign with
``scipy.optimize.linear_sum_assignment`` on the gated pairs only (sparse), update the matched
tracks, start tentative tracks from unmatched detections, and age the rest. A track whose
predicted position is outside the image coasts without spending its skipped-frame budget, for up
to ``max_out_of_view`` frames: a tree that leaves the view and comes back within a pass keeps its
id. A track counts once it has ``min_hits`` detections and at least one full (not partial)
canopy: a crown only ever seen cut by the frame edge never becomes a tree of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from ..config import TrackingConfig
from .kalman import KalmanBank

__all__ = ["Tracker", "TrackSummary", "FrameAssignment", "summarise", "confirmed_tracks"]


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
        self.ids = np.zeros(0, int)
        self.hits = np.zeros(0, int)
        self.skipped = np.zeros(0, int)
        self.out = np.zeros(0, int)
        self.max_out = max_out_of_view if max_out_of_view is not None else 6 * cfg.max_skipped + 10
        self.next_id = 1
        self._log: list[tuple[np.ndarray, ...]] = []
        self.frame = -1

    @property
    def n_live(self) -> int:
        return len(self.ids)

    def _in_view(self, p: np.ndarray) -> np.ndarray:
        """Predicted well inside the image: near the border a crown is cut and its detection
        may be lost, so a track there coasts like one outside the view (2.5 % of the width)."""
        m = 0.025 * self.W
        return (p[:, 0] >= m) & (p[:, 0] < self.W - m) & (p[:, 1] >= m) & (p[:, 1] < self.H - m)

    def step(
        self,
        frame: int,
        uv: np.ndarray,
        *,
        partial: np.ndarray | None = None,
        diameter_m: np.ndarray | None = None,
        score: np.ndarray | None = None,
        warp: np.ndarray | None = None,
    ) -> FrameAssignment:
        """Advance to ``frame`` with its detections (pixel centroids (N, 2)). ``warp`` is the
        homography from the previous frame's image to this one (camera motion), or None."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        n_det = len(uv)
        partial = np.zeros(n_det, bool) if partial is None else np.asarray(partial, bool)
        gap = 1 if self.frame < 0 else max(1, frame - self.frame)
        self.frame = frame
        use_warp = warp if self.cfg.motion != "none" else None
        self.kf.predict(self.dt * gap, use_warp, self.cfg.motion_sigma_px)
        assign = np.full(n_det, -1, int)
        ti, di = self._associate(uv)
        if len(ti):
            self.kf.update(ti, uv[di])
            assign[di] = self.ids[ti]
            self.hits[ti] += 1
            self.skipped[ti] = 0
            self.out[ti] = 0
        matched_t = np.zeros(len(self.ids), bool)
        matched_t[ti] = True
        # unmatched tracks coast: in view they spend the skipped budget, out of view another
        if len(self.ids):
            inview = self._in_view(self.kf.x[:, :2])
            self.skipped[~matched_t & inview] += 1
            self.out[~matched_t & ~inview] += 1
            tentative = self.hits < self.cfg.min_hits
            alive = (self.skipped <= self.cfg.max_skipped) & (self.out <= self.max_out)
            alive &= ~(tentative & (self.skipped > 1))  # a tentative track may miss once
            self._keep(alive)
        new = np.flatnonzero(assign < 0)
        if len(new):
            self.kf.add(uv[new])
            ids = np.arange(self.next_id, self.next_id + len(new))
            self.next_id += len(new)
            self.ids = np.concatenate([self.ids, ids])
            self.hits = np.concatenate([self.hits, np.ones(len(new), int)])
            self.skipped = np.concatenate([self.skipped, np.zeros(len(new), int)])
            self.out = np.concatenate([self.out, np.zeros(len(new), int)])
            assign[new] = ids
        # one log row per detection; summaries are built from it when asked for
        self._log.append(
            (
                np.full(n_det, frame),
                assign.copy(),
                partial.copy(),
                np.full(n_det, np.nan) if diameter_m is None else np.asarray(diameter_m, float),
                np.full(n_det, np.nan) if score is None else np.asarray(score, float),
            )
        )
        return FrameAssignment(frame, assign)

    def _keep(self, mask: np.ndarray) -> None:
        self.kf.keep(mask)
        self.ids, self.hits = self.ids[mask], self.hits[mask]
        self.skipped, self.out = self.skipped[mask], self.out[mask]

    def _associate(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gated, sparse Hungarian assignment: (track indices, detection indices)."""
        if not len(self.ids) or not len(uv):
            return np.zeros(0, int), np.zeros(0, int)
        pred = self.kf.x[:, :2]
        S = self.kf.innovation_cov()
        if self.cfg.gate == "mahalanobis":
            # search radius from the largest innovation std (2x2 eigenvalue), then the exact test
            a_, b_, d_ = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
            lam = 0.5 * (a_ + d_) + np.sqrt(0.25 * (a_ - d_) ** 2 + b_ * b_)
            radius = np.sqrt(self.cfg.gate_chi2 * lam)
        else:
            radius = np.full(len(pred), self.cfg.gate_px)
        cands = cKDTree(uv).query_ball_point(pred, radius, return_sorted=False)
        lens = np.fromiter((len(x) for x in cands), int, len(cands))
        if not lens.sum():
            return np.zeros(0, int), np.zeros(0, int)
        r = np.repeat(np.arange(len(pred)), lens)
        c = np.fromiter((j for x in cands for j in x), int, int(lens.sum()))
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
        r, c, y = r[ok], c[ok], y[ok]
        if not len(r):
            return np.zeros(0, int), np.zeros(0, int)
        # pairs whose track and detection have no other candidate cannot conflict: taken as
        # they are; the Hungarian method only sees the rest (sparse, and far smaller)
        nr = np.bincount(r, minlength=len(pred))
        nc = np.bincount(c, minlength=len(uv))
        lone = (nr[r] == 1) & (nc[c] == 1)
        tr_, dt_ = [r[lone]], [c[lone]]
        r, c, y = r[~lone], c[~lone], y[~lone]
        if len(r):
            ur, ri = np.unique(r, return_inverse=True)
            uc, ci = np.unique(c, return_inverse=True)
            big = 1e9
            cost = np.full((len(ur), len(uc)), big)
            cost[ri, ci] = np.hypot(y[:, 0], y[:, 1])  # Euclidean centroid distance (the paper's)
            a, b = linear_sum_assignment(cost)
            good = cost[a, b] < big
            tr_.append(ur[a[good]])
            dt_.append(uc[b[good]])
        return np.concatenate(tr_), np.concatenate(dt_)

    @property
    def summaries(self) -> dict[int, TrackSummary]:
        """Every track ever started, summarised from the observation log."""
        if not self._log:
            return {}
        return summarise(*(np.concatenate(c) for c in zip(*self._log, strict=True)))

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

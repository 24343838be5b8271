"""A long flight as time segments: the plan, and the stitching of the segments' tracks.

Each segment is tracked from a little before its own first frame (the *run* starts
``overlap`` frames early, so its tracker has settled by the time its *core* begins) to its core's
end. Stitching keeps every frame's observations from the one segment whose core holds it, and
gives a segment's track the identity of the previous segment's track that made the same
detections in the overlap (same frame, same pixel: the detector is deterministic), so a tree
that crosses a boundary stays one track. The stitched result then goes through the same
inventory (geographic merge of passes) as a serial run.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..config import TrackingConfig
from ..frames.processor import TrackedVideo, counted_tracks
from ..geo.parallax import GroundReference
from ..track.tracker import confirmed_tracks, summarise

__all__ = ["Segment", "plan_segments", "stitch"]


@dataclass(frozen=True)
class Segment:
    """Frames ``run_start:core_stop:stride`` are tracked; ``core_start:core_stop`` are kept."""

    index: int
    core_start: int
    core_stop: int
    run_start: int

    @property
    def core_frames(self) -> int:
        return self.core_stop - self.core_start


def plan_segments(
    n_frames: int,
    fps: float,
    *,
    segment_s: float = 60.0,
    overlap_s: float = 4.0,
    start: int = 0,
    stop: int | None = None,
    stride: int = 1,
) -> list[Segment]:
    """Cut frames ``start:stop`` into segments of about ``segment_s`` seconds, each run from
    ``overlap_s`` seconds before its core; boundaries fall on the stride's frames."""
    if segment_s <= 0 or overlap_s < 0 or fps <= 0 or stride < 1:
        raise ValueError("segment_s and fps must be > 0, overlap_s >= 0, stride >= 1")
    stop = n_frames if stop is None else min(stop, n_frames)
    if stop <= start:
        return []
    step = max(stride, int(round(segment_s * fps / stride)) * stride)
    over = int(np.ceil(overlap_s * fps / stride)) * stride
    cores = list(range(start, stop, step))
    # a last sliver shorter than the overlap joins the segment before it
    if len(cores) > 1 and stop - cores[-1] < max(over, stride):
        cores.pop()
    segs = []
    for i, c0 in enumerate(cores):
        c1 = cores[i + 1] if i + 1 < len(cores) else stop
        segs.append(Segment(i, c0, c1, max(start, c0 - over)))
    return segs


def _identity(
    prev: TrackedVideo, prev_gid: np.ndarray, cur: TrackedVideo, seg: Segment
) -> dict[int, int]:
    """This segment's track -> the previous segment's global id, from shared detections."""
    pf = prev.frame
    pm = (pf >= seg.run_start) & (pf < seg.core_start)
    key = {
        (int(f), round(float(u), 2), round(float(v), 2)): int(g)
        for f, (u, v), g in zip(pf[pm], prev.uv[pm], prev_gid[pm], strict=True)
    }
    cf = cur.frame
    cm = (cf >= seg.run_start) & (cf < seg.core_start)
    votes: Counter[tuple[int, int]] = Counter()
    for f, (u, v), t in zip(cf[cm], cur.uv[cm], cur.track_id[cm], strict=True):
        g = key.get((int(f), round(float(u), 2), round(float(v), 2)))
        if g is not None and t >= 0 and g >= 0:
            votes[(int(t), g)] += 1
    best: dict[int, tuple[int, int]] = {}
    for (t, g), n in votes.items():
        if n > best.get(t, (0, -1))[0]:
            best[t] = (n, g)
    return {t: g for t, (_, g) in best.items()}


def stitch(
    segments: list[Segment], tracked: list[TrackedVideo], cfg: TrackingConfig
) -> TrackedVideo:
    """One TrackedVideo from the segments' (in order), as if tracked in one go (``cfg``: the
    tracking settings they were tracked with, for the counting rules)."""
    if not tracked:
        raise ValueError("no segments to stitch")
    first = tracked[0]
    out = TrackedVideo(
        frame_of_reference=first.frame_of_reference,
        camera=first.camera,
        frames_total=first.frames_total,
    )
    next_id = 1
    prev: tuple[TrackedVideo, np.ndarray] | None = None
    weights: dict[str, float] = {}
    frames = 0
    refs: list[GroundReference] = []
    for seg, tv in zip(segments, tracked, strict=True):
        tid = tv.track_id
        ident = _identity(prev[0], prev[1], tv, seg) if prev is not None else {}
        gid_of: dict[int, int] = {}
        for t in np.unique(tid).tolist():
            if t < 0:  # a piece of a crown: no track in any segment
                gid_of[t] = t
            elif t in ident:
                gid_of[t] = ident[t]
            else:
                gid_of[t] = next_id
                next_id += 1
        gid = np.array([gid_of[t] for t in tid.tolist()], np.int64)
        fr = tv.frame
        keep = (fr >= seg.core_start) & (fr < seg.core_stop)
        out.add_table(dataclasses.replace(tv.table().take(keep), track_id=gid[keep]))
        in_core = [p for p in tv.frame_poses if seg.core_start <= p.frame < seg.core_stop]
        out.frame_poses.extend(in_core)
        out.skipped_frames.extend(
            s for s in tv.skipped_frames if seg.core_start <= s[0] < seg.core_stop
        )
        n = len(in_core)
        frames += n
        out.off_ground_model += tv.off_ground_model  # overlap frames too: an upper bound
        for k, v in tv.timings_ms.items():
            weights[k] = weights.get(k, 0.0) + v * n
        if tv.ground_reference is not None:  # the ground's corners that start in the core
            r = tv.ground_reference
            m = (r.first_frame >= seg.core_start) & (r.first_frame < seg.core_stop)
            refs.append(r.take(m))
        prev = (tv, gid)
    if refs:
        out.ground_reference = GroundReference.concat(refs)
    out.compact_poses()  # every segment's poses are in
    out.frames_processed = len(out.frame_poses)
    reasons = Counter(r for _, r in out.skipped_frames)
    out.skipped = {k: int(reasons.get(k, 0)) for k in ("no_pose", "no_ground")} | {
        k: int(v) for k, v in reasons.items()
    }
    out.timings_ms = {k: v / max(frames, 1) for k, v in weights.items()}
    out.tracks = summarise(out.frame, out.track_id, out.partial, out.diameter_m, out.score)
    out.confirmed, out.intermittent = counted_tracks(
        out, confirmed_tracks(out.tracks, cfg.min_hits), cfg.min_seen_rate
    )
    stats: Counter[str] = Counter()
    for tv in tracked:
        stats.update(tv.track_stats)
    out.track_stats = dict(stats) | {"intermittent": len(out.intermittent)}
    return out

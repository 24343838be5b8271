"""Detections of one frame against its truth (the simulator's frames_truth rows)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geo.matching import match_points
from .canopy import Detections

__all__ = ["FrameScore", "score_frame"]


@dataclass(frozen=True)
class FrameScore:
    """One frame's detections against its truth: true and false positives, misses, and the
    diameter errors (m) of the matched full canopies."""

    tp: int
    fp: int
    fn: int
    diameter_errors_m: np.ndarray  # matched full detections: detected - true


def score_frame(
    det: Detections,
    truth_uv: np.ndarray,
    truth_radius_px: np.ndarray,
    truth_full: np.ndarray,
    truth_diameter_m: np.ndarray,
    gate_fraction: float = 0.5,
    image_size: tuple[int, int] | None = None,
    edge_px: float = 8.0,
) -> FrameScore:
    """Match detections to truth trees within ``gate_fraction`` of the canopy radius.

    Required truth: trees fully inside the frame, with their crown more than ``edge_px`` from
    the border when ``image_size`` (W, H) is given (closer, the detector flags them partial by
    design). Detections flagged partial, and detections matched to a tree that is not
    required, are neither rewarded nor counted as false."""
    truth_full = np.asarray(truth_full, bool)
    if image_size is not None and len(truth_uv):
        W, H = image_size
        u, v = truth_uv[:, 0], truth_uv[:, 1]
        clearance = np.minimum.reduce([u, W - 1 - u, v, H - 1 - v]) - truth_radius_px
        truth_full = truth_full & (clearance >= edge_px)
    if len(det) == 0 or len(truth_uv) == 0:
        return FrameScore(0, int((~det.partial).sum()), int(np.sum(truth_full)), np.zeros(0))
    d = np.linalg.norm(det.uv[:, None, :] - truth_uv[None, :, :], axis=2)
    gate = np.maximum(gate_fraction * truth_radius_px, 2.0)
    # scale by each truth's gate so one radius works for all trees
    ip, it = match_points(det.uv / 1.0, truth_uv, float(gate.max()))
    ok = d[ip, it] <= gate[it]
    ip, it = ip[ok], it[ok]
    full_t = truth_full[it]
    tp = int((full_t & ~det.partial[ip]).sum())
    counted = ~det.partial
    matched_ignored = np.zeros(len(det), bool)
    matched_ignored[ip[~full_t]] = True
    fp = int((counted & ~matched_ignored).sum()) - tp
    fn = int(np.sum(truth_full)) - tp
    m = full_t & ~det.partial[ip]
    errs = det.diameter_m[ip[m]] - truth_diameter_m[it[m]]
    return FrameScore(tp, max(fp, 0), fn, errs)

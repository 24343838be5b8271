"""Matching points one to one: candidate pairs within a radius from a KD-tree, and a sparse
Hungarian assignment over them. Used alike by the tracker (detections to tracks), the survey
(trees of two flights) and the evaluation (results to truth).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

__all__ = ["match_points", "pairs_within", "solve_pairs"]

# the cost of a pair that is not a candidate: above any real cost, so never chosen
_BIG = 1e9


def match_points(
    pred_xy: np.ndarray, truth_xy: np.ndarray, radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matching minimising total distance, pairs only within ``radius_m``.

    Returns index arrays (i_pred, i_truth) of the matched pairs. Sparse: only pairs within
    the radius enter the assignment, so it scales to large orchards.
    """
    pred_xy, truth_xy = (
        np.asarray(pred_xy, float).reshape(-1, 2),
        np.asarray(truth_xy, float).reshape(-1, 2),
    )
    if len(pred_xy) == 0 or len(truth_xy) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    pairs = cKDTree(pred_xy).query_ball_tree(cKDTree(truth_xy), radius_m)
    rows, cols = [], []
    for i, js in enumerate(pairs):
        rows.extend([i] * len(js))
        cols.extend(js)
    if not rows:
        return np.zeros(0, int), np.zeros(0, int)
    rows_a, cols_a = np.asarray(rows), np.asarray(cols)
    # solve on the connected sub-problem only (pred and truth involved in some pair)
    up, ri = np.unique(rows_a, return_inverse=True)
    ut, ci = np.unique(cols_a, return_inverse=True)
    big = 1e6 * (1.0 + radius_m)
    cost = np.full((len(up), len(ut)), big)
    cost[ri, ci] = np.linalg.norm(pred_xy[rows_a] - truth_xy[cols_a], axis=1)
    r, c = linear_sum_assignment(cost)
    ok = cost[r, c] < big
    return up[r[ok]], ut[c[ok]]


def solve_pairs(r: np.ndarray, c: np.ndarray, cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one assignment over candidate pairs (row r, column c, cost) (P,): pairs whose row
    and column have no other candidate cannot conflict and are taken as they are; the Hungarian
    method (``linear_sum_assignment``) only sees the rest (sparse, and far smaller). Returns
    the chosen (rows, columns)."""
    if not len(r):
        return np.zeros(0, int), np.zeros(0, int)
    nr = np.bincount(r)
    nc = np.bincount(c)
    lone = (nr[r] == 1) & (nc[c] == 1)
    rows, cols = [r[lone]], [c[lone]]
    r, c, cost = r[~lone], c[~lone], cost[~lone]
    if len(r):
        ur, ri = np.unique(r, return_inverse=True)
        uc, ci = np.unique(c, return_inverse=True)
        m = np.full((len(ur), len(uc)), _BIG)
        m[ri, ci] = cost
        a, b = linear_sum_assignment(m)
        good = m[a, b] < _BIG
        rows.append(ur[a[good]])
        cols.append(uc[b[good]])
    return np.concatenate(rows), np.concatenate(cols)


def pairs_within(
    a_xy: np.ndarray, b_xy: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index pairs (i, j) of points a (N, 2) and b (M, 2) at most ``radius`` apart (finite
    points only), with their distances: a KD-tree, not an N x M matrix."""
    none = np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    fa, fb = np.flatnonzero(np.isfinite(a_xy[:, 0])), np.flatnonzero(np.isfinite(b_xy[:, 0]))
    if not len(fa) or not len(fb) or not np.isfinite(radius):
        return none
    m = cKDTree(a_xy[fa]).sparse_distance_matrix(cKDTree(b_xy[fb]), radius, output_type="ndarray")
    return fa[m["i"]], fb[m["j"]], m["v"]

"""Several flights of one field: one inventory; two surveys of a field: the change.

Flights of one survey overlap at their edges. Their trees are merged like passes within a
flight (closest pairs first, within a radius from the planting distance), except that two trees
of the same flight are never merged: that flight already told them apart. Between two surveys,
trees are matched one to one (Hungarian, within a radius) inside the area both surveys saw:
unmatched trees of the later survey are *new*, of the earlier one *gone*; matched trees whose
canopy grew or shrank by more than ``min_change_m`` (and 10 %) are *grown* or *shrunk*.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ..geo.matching import match_points
from .grid import planting_distance
from .trees import merge_closest_first

__all__ = ["merge_flights", "Change", "survey_change", "planting_distance"]


def merge_flights(
    xy: np.ndarray, flight: np.ndarray, weight: np.ndarray, radius_m: float | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """Group label per tree (N,), the merged positions (G, 2) (``weight``-weighted means) and the
    radius used. ``flight`` (N,) says which flight each tree came from."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    n = len(xy)
    if radius_m is None:
        d = planting_distance(xy)
        radius_m = float(np.clip(0.4 * d, 0.3, 2.0)) if np.isfinite(d) else 1.0
    roots = merge_closest_first(xy, radius_m, [np.array([int(f)]) for f in flight])
    _, labels = np.unique(roots, return_inverse=True)
    w = np.asarray(weight, float).reshape(-1)
    g = labels.max() + 1 if n else 0
    pos = np.zeros((g, 2))
    wsum = np.zeros(g)
    np.add.at(pos, labels, xy * w[:, None])
    np.add.at(wsum, labels, w)
    return labels, pos / np.maximum(wsum, 1e-12)[:, None], float(radius_m)


@dataclass(frozen=True)
class Change:
    """Trees of two surveys: ``status`` per row ('new', 'gone', 'grown', 'shrunk', 'same'),
    positions (K, 2) (the later survey's where it has the tree), diameters before and after."""

    status: np.ndarray
    xy: np.ndarray
    diameter_before_m: np.ndarray
    diameter_after_m: np.ndarray

    def counts(self) -> dict[str, int]:
        """The numbers of the change: kept, new, gone."""
        return {
            s: int((self.status == s).sum()) for s in ("new", "gone", "grown", "shrunk", "same")
        }


def survey_change(
    before_xy: np.ndarray,
    before_d: np.ndarray,
    after_xy: np.ndarray,
    after_d: np.ndarray,
    seen_by_both: shapely.Geometry | None = None,
    *,
    radius_m: float | None = None,
    min_change_m: float = 0.2,
) -> Change:
    """The change from one survey to the next (see module doc); trees outside ``seen_by_both``
    are left out (a tree outside the earlier survey's area is not new)."""
    bxy = np.asarray(before_xy, float).reshape(-1, 2)
    axy = np.asarray(after_xy, float).reshape(-1, 2)
    bd, ad = np.asarray(before_d, float), np.asarray(after_d, float)
    if seen_by_both is not None:
        kb = shapely.contains_xy(seen_by_both, bxy[:, 0], bxy[:, 1])
        ka = shapely.contains_xy(seen_by_both, axy[:, 0], axy[:, 1])
        bxy, bd, axy, ad = bxy[kb], bd[kb], axy[ka], ad[ka]
    if radius_m is None:
        d = planting_distance(np.vstack([bxy, axy]) if len(bxy) + len(axy) else bxy)
        radius_m = float(np.clip(0.4 * d, 0.3, 2.0)) if np.isfinite(d) else 1.0
    ia, ib = match_points(axy, bxy, radius_m)
    status, xy, d0, d1 = [], [], [], []
    for a, b in zip(ia, ib, strict=True):
        grow = ad[a] - bd[b]
        big = np.isfinite(grow) and abs(grow) > max(min_change_m, 0.1 * bd[b])
        status.append(("grown" if grow > 0 else "shrunk") if big else "same")
        xy.append(axy[a])
        d0.append(bd[b])
        d1.append(ad[a])
    for a in sorted(set(range(len(axy))) - set(ia.tolist())):
        status.append("new")
        xy.append(axy[a])
        d0.append(np.nan)
        d1.append(ad[a])
    for b in sorted(set(range(len(bxy))) - set(ib.tolist())):
        status.append("gone")
        xy.append(bxy[b])
        d0.append(bd[b])
        d1.append(np.nan)
    return Change(
        np.array(status, dtype=object),
        np.array(xy, float).reshape(-1, 2),
        np.array(d0, float),
        np.array(d1, float),
    )

"""Vegetation masks from an index image: a threshold robust to frames with no vegetation, only
vegetation, or a green grass background under the trees."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Thresholds", "otsu", "otsu3", "vegetation_threshold", "vegetation_thresholds"]


@dataclass(frozen=True)
class Thresholds:
    """A frame's vegetation thresholds (index units): ``value`` the one the mask takes;
    ``lower`` the threshold between bare ground and any vegetation (cover included), which a
    filter by height may take instead; ``cover``: the frame has a green ground cover."""

    value: float
    lower: float
    cover: bool


def otsu(values: np.ndarray, lo: float, hi: float, bins: int = 256) -> tuple[float, float]:
    """Otsu's threshold of ``values`` over [lo, hi] and its separability eta = between-class
    variance / total variance (1 = two spikes; 0.75 for a uniform spread)."""
    h, edges = np.histogram(values, bins=bins, range=(lo, hi))
    h = h.astype(np.float64)
    total = h.sum()
    if total < 2:
        return hi, 0.0
    centres = 0.5 * (edges[:-1] + edges[1:])
    p = h / total
    w0 = np.cumsum(p)
    mu = np.cumsum(p * centres)
    mu_t = mu[-1]
    var_t = float((p * (centres - mu_t) ** 2).sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mu_t * w0 - mu) ** 2 / (w0 * (1.0 - w0))
    between[~np.isfinite(between)] = 0.0
    k = int(np.argmax(between))
    eta = float(between[k] / var_t) if var_t > 0 else 0.0
    return float(edges[k + 1]), eta


def otsu3(
    values: np.ndarray, lo: float, hi: float, bins: int = 128
) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Three-class Otsu: thresholds t_a < t_b maximising the between-class variance, with the
    classes' pixel fractions (3,) and means (3,)."""
    v = np.ascontiguousarray(values, dtype=np.float32)
    h = cv2.calcHist([v], [0], None, [bins], [lo, hi]).ravel().astype(np.float64)
    edges = np.linspace(lo, hi, bins + 1)
    p = h / max(h.sum(), 1)
    c = 0.5 * (edges[:-1] + edges[1:])
    P = np.concatenate([[0.0], np.cumsum(p)])
    M = np.concatenate([[0.0], np.cumsum(p * c)])
    i = np.arange(1, bins - 1)[:, None]  # first class: bins [0, i)
    j = np.arange(2, bins)[None, :]  # second: [i, j); third: [j, bins)
    w0, w1, w2 = P[i], P[j] - P[i], 1.0 - P[j]
    m0, m1, m2 = M[i], M[j] - M[i], M[-1] - M[j]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = m0**2 / w0 + m1**2 / w1 + m2**2 / w2
    between[~np.isfinite(between) | (j <= i)] = -np.inf
    a, b = np.unravel_index(int(np.argmax(between)), between.shape)
    ia, jb = int(i[a, 0]), int(j[0, b])
    frac = np.array([P[ia], P[jb] - P[ia], 1.0 - P[jb]])
    with np.errstate(divide="ignore", invalid="ignore"):
        means = np.array(
            [M[ia] / P[ia], (M[jb] - M[ia]) / (P[jb] - P[ia]), (M[-1] - M[jb]) / (1 - P[jb])]
        )
    return float(edges[ia]), float(edges[jb]), frac, means


def vegetation_thresholds(
    index: np.ndarray,
    floor: float,
    *,
    min_fraction: float = 0.002,
    cover_ratio: float = 2.5,
    cover_margin: float = 0.0,
) -> Thresholds:
    """Threshold of an index image (higher = vegetation), never below ``floor``.

    A three-class Otsu splits the frame into soil, a middle class and the greenest class. When
    the middle class is much larger than the top one (``cover_ratio``) and green itself, it is a
    ground cover (grass, a cover crop) under the crowns, or with no crowns at all, and the upper
    threshold is used, moved ``cover_margin`` of the way down to the cover's mean index (0: the
    upper threshold; a crown not much greener than the cover is then lost, which only a filter
    by height can afford to keep); otherwise the middle class is the shaded side of the crowns
    and the lower threshold keeps it. A frame where almost nothing is above the floor (bare
    soil, black, saturated, uniform) yields the floor or above: nothing stands out.
    """
    v = index[::2, ::2] if index.size > 200_000 else index
    v = np.ascontiguousarray(v, dtype=np.float32)
    # one histogram over the index's whole range gives the percentiles and the floor test
    h = cv2.calcHist([v], [0], None, [1024], [-2.0, 2.0]).ravel()
    cdf = np.cumsum(h) / max(h.sum(), 1.0)
    edges = np.linspace(-2.0, 2.0, 1025)
    lo = float(edges[np.searchsorted(cdf, 0.005)])
    hi = float(edges[min(int(np.searchsorted(cdf, 0.999)) + 1, 1024)])
    above_floor = 1.0 - float(cdf[min(max(int(np.searchsorted(edges, floor)) - 1, 0), 1023)])
    if hi - lo < 0.01 or above_floor < min_fraction:  # < 2.5 bins: a flat frame
        top = max(floor, float(v.max()) + 1e-6)  # above everything: nothing stands out
        return Thresholds(top, top, False)
    ta, tb, frac, means = otsu3(v, lo, hi)
    lower = max(ta, floor)
    if means[1] > floor and frac[1] > cover_ratio * frac[2]:
        return Thresholds(max(tb - cover_margin * (tb - means[1]), floor), lower, True)
    return Thresholds(lower, lower, False)


def vegetation_threshold(
    index: np.ndarray,
    floor: float,
    *,
    min_fraction: float = 0.002,
    cover_ratio: float = 2.5,
    cover_margin: float = 0.0,
) -> float:
    """The threshold the mask takes (``vegetation_thresholds(...).value``)."""
    return vegetation_thresholds(
        index, floor, min_fraction=min_fraction, cover_ratio=cover_ratio, cover_margin=cover_margin
    ).value

"""The planting lattice: row direction, row spacing, tree spacing, tree numbering, missing trees.

Orchards are planted on a lattice: straight rows ``row_spacing_m`` apart, trees every
``tree_spacing_m`` along a row, each row possibly shifted along itself (staggered plantings).
``fit_lattice`` estimates it from tree positions in a metric frame (UTM or ENU, metres) so that
missing trees and a few false trees do not bend it:

1. the row direction is the mode of the nearest-neighbour directions (the trees of one row are
   each other's nearest neighbours), refined by levelling the rows;
2. the row spacing is the period of the across-row coordinates: a rough value from neighbour
   offsets, then the peak of the periodogram (robust to outliers, which only lower it), then a
   least-squares fit over the trees on a row;
3. the tree spacing is the period along the rows, fitted jointly over all rows with one shift
   per row.

Lattice places between each row's ends, out to the field's straight headlands, and inside the
surveyed area, that have no tree near them are the missing trees. Where no
lattice explains most trees the planting is reported irregular and no gap is invented.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.spatial import cKDTree

__all__ = [
    "OFF_GRID",
    "Lattice",
    "fit_lattice",
    "lattice_places",
    "nearest_places",
    "planting_distance",
]

# a tree farther than this fraction of a spacing from its lattice place is off the grid
OFF_GRID = 0.3


@dataclass(frozen=True)
class Lattice:
    """A fitted planting lattice (metres in the frame of the input points).

    ``found`` is False for an irregular planting (``reason`` says why); then only ``row`` and
    ``position`` (all -1) and ``reason`` mean anything. ``row``/``position`` (N,) are 1-based
    lattice indices per tree (-1: off the grid); positions count the lattice places from the
    field's outline, so a gap keeps its number. ``row_azimuth_deg`` is the row direction
    clockwise from the frame's y axis (grid north), in [0, 180); ``fieldcount.analysis.analyse``
    turns it into a bearing from true north.
    """

    found: bool
    reason: str
    row_azimuth_deg: float = float("nan")
    row_spacing_m: float = float("nan")
    tree_spacing_m: float = float("nan")
    rows: int = 0
    # (2,) the place of row 0, position 0 (NaN when no grid was found)
    origin_xy: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    along: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))  # (2,) along the rows
    # (2,) unit vector across the rows, to increasing row numbers
    across: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    row_shift_m: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (rows,) along itself
    row: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # (N,) 1-based, -1 off
    position: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # (N,) 1-based, -1
    on_grid_fraction: float = 0.0

    def place_xy(self, row: np.ndarray, position: np.ndarray) -> np.ndarray:
        """Metric positions (K, 2) of lattice places given 1-based row and position."""
        r = np.asarray(row, float) - 1.0
        p = np.asarray(position, float) - 1.0
        shift = self.row_shift_m[np.asarray(row, int) - 1]
        along = p * self.tree_spacing_m + shift
        across = r * self.row_spacing_m
        return self.origin_xy + along[:, None] * self.along + across[:, None] * self.across

    def to_dict(self) -> dict:
        """The ``planting_grid`` of the analytics section."""
        if not self.found:
            return {"found": False, "reason": self.reason}
        return {
            "found": True,
            "rows": self.rows,
            "row_azimuth_deg": round(self.row_azimuth_deg, 3),
            "row_spacing_m": round(self.row_spacing_m, 4),
            "tree_spacing_m": round(self.tree_spacing_m, 4),
            "on_grid_fraction": round(self.on_grid_fraction, 4),
        }


def _irregular(n: int, reason: str) -> Lattice:
    return Lattice(False, reason, row=np.full(n, -1), position=np.full(n, -1))


def _direction(xy: np.ndarray, tree: cKDTree) -> tuple[float, float]:
    """Row direction (radians, from grid x) and the typical nearest-neighbour distance."""
    d, j = tree.query(xy, k=2)
    d1 = d[:, 1]
    a0 = float(np.median(d1))
    v = xy[j[:, 1]] - xy
    ok = d1 <= 1.3 * a0
    ang2 = 2.0 * np.arctan2(v[ok, 1], v[ok, 0])  # doubled: a direction, not a heading
    bins = 180
    hist, edges = np.histogram(np.mod(ang2, 2 * np.pi), bins=bins, range=(0, 2 * np.pi))
    smooth = np.convolve(np.r_[hist[-3:], hist, hist[:3]], np.ones(7), "valid")
    peak = (edges[np.argmax(smooth)] + np.pi / bins) % (2 * np.pi)
    near = np.abs(np.angle(np.exp(1j * (ang2 - peak)))) < np.radians(20.0)
    mean2 = np.angle(np.exp(1j * ang2[near]).mean()) if near.any() else peak
    return float(mean2 / 2.0), a0


PERIOD_BLOCK = 16  # candidate periods scored at once (bounded memory for any number of trees)


def _period(w: np.ndarray, lo: float, hi: float, steps: int = 400) -> tuple[float, float]:
    """The period in [lo, hi] whose comb fits the coordinates best (period, score in [0, 1])."""
    s = np.linspace(lo, hi, steps)
    # a block of periods at a time: periods x trees at once was a flight's largest array
    # (400 x 7,000 complex numbers and their temporaries on an hour's flight)
    score = np.concatenate(
        [
            np.abs(np.exp(2j * np.pi * w[None, :] / s[i : i + PERIOD_BLOCK, None]).mean(axis=1))
            for i in range(0, len(s), PERIOD_BLOCK)
        ]
    )
    k = int(np.argmax(score))
    return float(s[k]), float(score[k])


def _fit_rows(w: np.ndarray, b: float) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Least-squares row spacing and offset over the trees near a row; row index per tree."""
    phase = np.angle(np.exp(2j * np.pi * w / b).mean())
    w0 = phase / (2 * np.pi) * b
    for _ in range(3):
        r = np.round((w - w0) / b)
        res = w - w0 - r * b
        ok = np.abs(res) < OFF_GRID * b
        if ok.sum() < 2 or np.ptp(r[ok]) == 0:
            break
        A = np.column_stack([np.ones(ok.sum()), r[ok]])
        w0, b = np.linalg.lstsq(A, w[ok], rcond=None)[0]
    r = np.round((w - w0) / b)
    ok = np.abs(w - w0 - r * b) < OFF_GRID * b
    return float(b), float(w0), r.astype(int), ok


def _fit_along(
    u: np.ndarray, r: np.ndarray, ok: np.ndarray, a: float
) -> tuple[float, dict[int, float], np.ndarray, np.ndarray]:
    """Tree spacing shared by all rows, one shift per row; position index and fit per tree."""
    # the period first, from the per-row comb fits (each row's phase free): a rough spacing
    # alone would put trees far along the rows a whole place off
    rows = np.unique(r[ok])
    cand = np.linspace(0.85 * a, 1.15 * a, 301)
    score = np.zeros(len(cand))
    for rr in rows:
        m = ok & (r == rr)
        uu = u[m] - u[m].mean()
        score += np.abs(np.exp(2j * np.pi * uu[None, :] / cand[:, None]).sum(axis=1))
    a = float(cand[int(np.argmax(score))])
    shifts: dict[int, float] = {}
    for _ in range(3):
        rows = np.unique(r[ok])
        for rr in rows:
            m = ok & (r == rr)
            shifts[int(rr)] = float(
                np.angle(np.exp(2j * np.pi * u[m] / a).mean()) / (2 * np.pi) * a
            )
        sh = np.array([shifts.get(int(x), 0.0) for x in r])
        p = np.round((u - sh) / a)
        good = ok & (np.abs(u - sh - p * a) < OFF_GRID * a)
        if good.sum() < 3:
            break
        # unknowns: a, then one shift per row (design matrix [p, onehot(row)])
        rows = np.unique(r[good])
        col = {int(x): i for i, x in enumerate(rows)}
        A = np.zeros((good.sum(), 1 + len(rows)))
        A[:, 0] = p[good]
        A[np.arange(good.sum()), 1 + np.array([col[int(x)] for x in r[good]])] = 1.0
        sol = np.linalg.lstsq(A, u[good], rcond=None)[0]
        a = float(sol[0])
        shifts = {int(x): float(sol[1 + i]) for i, x in enumerate(rows)}
    sh = np.array([shifts.get(int(x), 0.0) for x in r])
    p = np.round((u - sh) / a)
    good = ok & (np.abs(u - sh - p * a) < OFF_GRID * a)
    return a, shifts, p.astype(int), good


def _prune(r: np.ndarray, p: np.ndarray, good: np.ndarray, max_run: int = 3) -> np.ndarray:
    """Drop stray trees from the grid: rows with few trees (a weed beyond the outer row) and
    trees beyond a run of more than ``max_run`` empty places at a row's end."""
    good = good.copy()
    rows, counts = np.unique(r[good], return_counts=True)
    if len(rows) == 0:
        return good
    need = max(3, int(0.2 * np.median(counts)))
    for rr, c in zip(rows, counts, strict=True):
        m = good & (r == rr)
        if c < need:
            good &= ~m
            continue
        idx = np.nonzero(m)[0][np.argsort(p[m])]
        pos = p[idx]
        # trim isolated trees off both ends
        while len(pos) > 1 and pos[1] - pos[0] > max_run + 1:
            good[idx[0]] = False
            idx, pos = idx[1:], pos[1:]
        while len(pos) > 1 and pos[-1] - pos[-2] > max_run + 1:
            good[idx[-1]] = False
            idx, pos = idx[:-1], pos[:-1]
    return good


def planting_distance(xy: np.ndarray) -> float:
    """The typical distance to the nearest tree (m) of points ``xy`` (N, 2) m, NaN for fewer
    than two."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(xy) < 2:
        return float("nan")
    return float(np.median(cKDTree(xy).query(xy, k=2)[0][:, 1]))


def fit_lattice(
    xy: np.ndarray,
    *,
    min_trees: int = 8,
    min_on_grid: float = 0.6,
    min_score: float = 0.5,
    max_spacing_m: float = 30.0,
) -> Lattice:
    """Fit the planting lattice to tree positions ``xy`` (N, 2) in metres (see module doc)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    n = len(xy)
    if n < min_trees:
        return _irregular(n, f"too few trees for a planting grid ({n} < {min_trees})")
    tree = cKDTree(xy)
    theta, a0 = _direction(xy, tree)
    theta = (theta + np.pi / 2) % np.pi - np.pi / 2  # along points east-ish: one numbering
    if not np.isfinite(a0) or a0 <= 0 or a0 > max_spacing_m:
        return _irregular(n, "no consistent spacing between neighbouring trees")
    result: Lattice | None = None
    for _ in range(2):  # the second round starts from the levelled direction
        along = np.array([np.cos(theta), np.sin(theta)])
        across = np.array([-np.sin(theta), np.cos(theta)])
        u, w = xy @ along, xy @ across
        # rough row spacing: across-row offsets to neighbours that are not in the same row
        d, j = tree.query(xy, k=min(9, n))
        off = np.abs((xy[j[:, 1:]] - xy[:, None, :]) @ across).ravel()
        side = off[(off > 0.5 * a0) & (off < max_spacing_m)]
        if len(side) == 0:
            rows_n = 1
            b, w0, r, ok = float("nan"), float(np.median(w)), np.zeros(n, int), np.ones(n, bool)
            ok = np.abs(w - w0) < OFF_GRID * a0
            score = 1.0
        else:
            b0 = float(np.median(side[side < 1.5 * np.quantile(side, 0.1)]))
            b, score = _period(w, 0.8 * b0, 1.25 * b0)
            # a comb of half the spacing fits every row too: stray trees between the rows can
            # make it the rough pick; the true spacing is the largest that fits about as well
            for _ in range(3):
                b2, s2 = _period(w, 1.9 * b, 2.1 * b)
                if s2 < 0.8 * score or 2 * b > max_spacing_m:
                    break
                b, score = b2, s2
            b, w0, r, ok = _fit_rows(w, b)
        if score < min_score:
            return _irregular(n, f"rows are not evenly spaced (comb fit {score:.2f})")
        if ok.any():  # rows numbered from 0 at the first row with trees
            rmin = int(r[ok].min())
            r = r - rmin
            w0 += rmin * (b if np.isfinite(b) else 0.0)
        a, shifts, p, good = _fit_along(u, r, ok, a0)
        # level the rows: residual across-row offset that grows along the rows is a rotation
        res_w = w - w0 - (r * b if np.isfinite(b) else 0.0)
        if good.sum() >= 3 and np.ptp(u[good]) > 0:
            slope = np.polyfit(u[good] - u[good].mean(), res_w[good], 1)[0]
            theta += float(np.arctan(slope))
        frac = float(_prune(r, p, good).mean())
        if frac < min_on_grid:
            return _irregular(
                n, f"only {frac:.0%} of the trees lie on one planting grid (< {min_on_grid:.0%})"
            )
        good = _prune(r, p, good)
        if not good.any():
            return _irregular(n, "no row holds enough trees")
        rmin = int(r[good].min())  # rows renumbered from the first row that stayed
        r = r - rmin
        w0 += rmin * (b if np.isfinite(b) else 0.0)
        shifts = {k - rmin: v for k, v in shifts.items()}
        rows_n = int(r[good].max()) + 1
        row_shift = np.array([shifts.get(k, 0.0) for k in range(rows_n)])
        # number positions from the field's outline: the lowest place of any row is position 1
        pmin = int(p[good].min())
        row_shift = row_shift + pmin * a
        p = p - pmin
        origin = w0 * across
        result = Lattice(
            True,
            "",
            row_azimuth_deg=float(np.degrees(np.pi / 2 - theta)) % 180.0,
            row_spacing_m=float(b) if np.isfinite(b) else float("nan"),
            tree_spacing_m=float(a),
            rows=rows_n,
            origin_xy=origin,
            along=along,
            across=across,
            row_shift_m=row_shift,
            row=np.where(good, r + 1, -1),
            position=np.where(good, p + 1, -1),
            on_grid_fraction=frac,
        )
    assert result is not None
    return result


def nearest_places(lat: Lattice, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nearest lattice place of each point (N, 2): 1-based row, position (any integer,
    also beyond the fitted rows) and the distance to it (m)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    d = xy - lat.origin_xy
    b = lat.row_spacing_m if np.isfinite(lat.row_spacing_m) else np.inf
    r = np.round((d @ lat.across) / b) if np.isfinite(b) else np.zeros(len(xy))
    rows = np.clip(r.astype(int), 0, lat.rows - 1)
    shift = lat.row_shift_m[rows]
    p = np.round((d @ lat.along - shift) / lat.tree_spacing_m).astype(int)
    across = r * (b if np.isfinite(b) else 0.0)
    place = (
        lat.origin_xy
        + (p * lat.tree_spacing_m + shift)[:, None] * lat.along
        + across[:, None] * lat.across
    )
    return r.astype(int) + 1, p + 1, np.linalg.norm(xy - place, axis=1)


def _row_ends(lat: Lattice) -> dict[int, tuple[int, int]]:
    """First and last lattice position of every row with trees, out to the field's headlands.

    A row whose ends are short of both its neighbours' (a dent in a straight headland) is
    extended to the nearer of them; an outer row, to its neighbour's end when the next two rows
    end at the same place (a straight headland, not a slanted field edge). A slanted or ragged
    edge is left as the trees draw it, so no gap is invented there.
    """
    ends: dict[int, tuple[int, int]] = {}
    for r in range(1, lat.rows + 1):
        p = lat.position[lat.row == r]
        if len(p):
            ends[r] = (int(p.min()), int(p.max()))
    out = dict(ends)
    for r, (lo, hi) in ends.items():
        a, b = ends.get(r - 1), ends.get(r + 1)
        if a and b:
            lo, hi = min(lo, max(a[0], b[0])), max(hi, min(a[1], b[1]))
        else:
            n1, n2 = (ends.get(r + 1), ends.get(r + 2)) if b else (ends.get(r - 1), ends.get(r - 2))
            if n1 and n2:
                if n1[0] == n2[0]:
                    lo = min(lo, n1[0])
                if n1[1] == n2[1]:
                    hi = max(hi, n1[1])
        out[r] = (lo, hi)
    return out


def lattice_places(
    lat: Lattice,
    xy: np.ndarray,
    surveyed: shapely.Geometry | None = None,
    *,
    margin_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The empty lattice places: (K, 2) positions, 1-based rows, positions.

    Candidates are the places of every row between its ends (see ``_row_ends``: the outline
    of the field drawn by its trees) and, where ``surveyed`` is given, at least ``margin_m``
    (default half a tree spacing) inside it, so that the edge of the imagery is not taken for a
    gap. A place with a tree (any tree, on the grid or not) within 0.35 spacings is not empty.
    """
    if not lat.found:
        return np.zeros((0, 2)), np.zeros(0, int), np.zeros(0, int)
    xy = np.asarray(xy, float).reshape(-1, 2)
    a = lat.tree_spacing_m
    spacing = min(a, lat.row_spacing_m) if np.isfinite(lat.row_spacing_m) else a
    ends = _row_ends(lat)
    if not ends:
        return np.zeros((0, 2)), np.zeros(0, int), np.zeros(0, int)
    R = np.concatenate([np.full(hi - lo + 1, r) for r, (lo, hi) in ends.items()])
    P = np.concatenate([np.arange(lo, hi + 1) for lo, hi in ends.values()])
    places = lat.place_xy(R, P)
    if surveyed is not None:
        region = surveyed.buffer(-(0.5 * a if margin_m is None else margin_m))
        inside = shapely.contains_xy(region, places[:, 0], places[:, 1])
        R, P, places = R[inside], P[inside], places[inside]
    if len(places):
        d, _ = cKDTree(xy).query(places)
        empty = d > 0.35 * spacing
        R, P, places = R[empty], P[empty], places[empty]
    return places, R, P

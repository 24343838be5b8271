"""The simulated orchard: planting lattice, trees with irregular canopies, gaps.

Everything is in the flight's ENU frame (metres; the ground is the plane z = 0, each crown is
drawn on a plane at its own height). A tree's true
position is the area centroid of its canopy outline and its true diameter the diameter of the
circle of the same area: what a perfect detector measures from above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenario import OrchardConfig

__all__ = ["Orchard", "make_orchard", "outline_polygon", "polygon_area_centroid"]

from ..sizes import SIZE_CLASSES

OUTLINE_VERTICES = 72


@dataclass(frozen=True)
class Orchard:
    """Trees (N) and gaps (G) of one field.

    ``outlines`` has shape (N, V, 2): each canopy's outline in ENU metres, on the crown's own
    plane ``crown_z_m`` above the ground (the centre of a crown of depth ``height_m - crown_z_m``
    times two: what the centroid of the crown seen from above sits on). ``row``/``pos`` are
    lattice indices (0-based). ``along``/``across`` are the unit row direction and its right
    normal in ENU; ``centre`` the field centre.
    """

    xy_enu: np.ndarray
    diameter_m: np.ndarray
    size_class: np.ndarray
    height_m: np.ndarray  # (N,) total tree height above the ground, m
    crown_z_m: np.ndarray  # (N,) height of the crown's centre (its drawn plane) above ground, m
    row: np.ndarray
    pos: np.ndarray
    outlines: np.ndarray
    tone_bgr: np.ndarray
    gap_xy_enu: np.ndarray
    gap_row: np.ndarray
    gap_pos: np.ndarray
    centre: np.ndarray
    along: np.ndarray
    across: np.ndarray
    length_m: float
    width_m: float

    @property
    def n_trees(self) -> int:
        return len(self.xy_enu)

    def to_field(self, xy_enu: np.ndarray) -> np.ndarray:
        """ENU (N, 2) to field coordinates (along-row, across-row) about the centre."""
        rel = np.asarray(xy_enu, float) - self.centre
        return np.stack([rel @ self.along, rel @ self.across], axis=-1)

    def from_field(self, ac: np.ndarray) -> np.ndarray:
        """ENU points (N, 2) of field-frame points (N, 2) (along, across the rows)."""
        ac = np.asarray(ac, float)
        return self.centre + ac[..., :1] * self.along + ac[..., 1:2] * self.across


def polygon_area_centroid(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shoelace area and centroid of polygons, shape (..., V, 2) -> (...,), (..., 2)."""
    x, y = poly[..., 0], poly[..., 1]
    xn, yn = np.roll(x, -1, axis=-1), np.roll(y, -1, axis=-1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum(axis=-1)
    cx = ((x + xn) * cross).sum(axis=-1) / (6.0 * area)
    cy = ((y + yn) * cross).sum(axis=-1) / (6.0 * area)
    return np.abs(area), np.stack([cx, cy], axis=-1)


def outline_polygon(
    rng: np.random.Generator, radius_m: float, irregularity: float, n: int = OUTLINE_VERTICES
) -> np.ndarray:
    """An irregular, leafy canopy outline around the origin, shape (n, 2), counter-clockwise.

    Low harmonics make lobes, high ones a ragged leafy edge; the first harmonic is left out so
    the outline stays centred on its drawn position.
    """
    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    r = np.ones(n)
    for k in range(2, 7):
        r += (
            irregularity
            * rng.normal(0.0, 1.0)
            / k**0.9
            * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
        )
    for k in range(9, 24, 3):
        r += (
            0.25
            * irregularity
            * rng.normal(0.0, 1.0)
            / k**0.5
            * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
        )
    r = np.clip(r, 0.55, 1.6) * radius_m
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)


def _tone(rng: np.random.Generator, size_class: str, variation: float) -> np.ndarray:
    # BGR of sunlit foliage: mature trees darker and bluer, young ones lighter and yellower
    base = {"large": (52, 112, 60), "young": (58, 128, 78), "small": (62, 138, 92)}[size_class]
    tint = 1.0 + variation * rng.normal(0.0, 0.5, 3)
    bright = 1.0 + variation * rng.normal(0.0, 0.6)
    return np.clip(np.asarray(base) * tint * bright, 15, 235)


def make_orchard(cfg: OrchardConfig, rng: np.random.Generator) -> Orchard:
    """The trees of a simulated orchard: the planting grid of ``cfg`` with its gaps, jitter,
    crown sizes and colours, drawn from ``rng``."""
    az = np.radians(cfg.row_azimuth_deg)
    along = np.array([np.sin(az), np.cos(az)])
    across = np.array([np.cos(az), -np.sin(az)])
    centre = np.asarray(cfg.field_offset_m, float)
    R, K = cfg.rows, cfg.trees_per_row
    rows_rk, poss_rk = np.meshgrid(np.arange(R), np.arange(K), indexing="ij")
    rows, poss = rows_rk.ravel(), poss_rk.ravel()
    a = (poss - (K - 1) / 2.0) * cfg.tree_spacing_m
    c = (rows - (R - 1) / 2.0) * cfg.row_spacing_m
    lattice = centre + a[:, None] * along + c[:, None] * across

    n_places = R * K
    n_missing = int(round(cfg.missing_fraction * n_places))
    missing = np.zeros(n_places, bool)
    missing[rng.choice(n_places, size=n_missing, replace=False)] = True

    mix = cfg.sizes
    probs = np.array([mix.small, mix.young, mix.large])
    ranges = [mix.small_range_m, mix.young_range_m, mix.large_range_m]
    mix_heights = [mix.small_height_m, mix.young_height_m, mix.large_height_m]
    keep = np.flatnonzero(~missing)
    n = len(keep)
    cls_idx = rng.choice(3, size=n, p=probs)
    lo = np.array([ranges[i][0] for i in cls_idx])
    hi = np.array([ranges[i][1] for i in cls_idx])
    nominal_d = rng.uniform(lo, hi)
    jitter = rng.normal(0.0, cfg.position_jitter_m, (n, 2))
    drawn_xy = lattice[keep] + jitter

    outlines = np.empty((n, OUTLINE_VERTICES, 2))
    tones = np.empty((n, 3))
    for i in range(n):
        outlines[i] = (
            outline_polygon(rng, nominal_d[i] / 2.0, cfg.outline_irregularity) + drawn_xy[i]
        )
        tones[i] = _tone(rng, SIZE_CLASSES[cls_idx[i]], cfg.colour_variation)
    area, centroid = polygon_area_centroid(outlines)
    diameter = 2.0 * np.sqrt(area / np.pi)
    e0, e1 = cfg.class_edges_m
    size_class = np.where(diameter < e0, "small", np.where(diameter < e1, "young", "large"))
    # a bigger crown within its class stands taller, with scatter
    hlo = np.array([mix_heights[i][0] for i in cls_idx])
    hhi = np.array([mix_heights[i][1] for i in cls_idx])
    frac = np.clip((nominal_d - lo) / np.maximum(hi - lo, 1e-9) + rng.normal(0, 0.25, n), 0, 1)
    height = hlo + (hhi - hlo) * frac
    dlo, dhi = cfg.crown_depth_fraction
    depth = height * rng.uniform(dlo, dhi, n)
    crown_z = height - depth / 2.0

    return Orchard(
        xy_enu=centroid,
        diameter_m=diameter,
        size_class=size_class.astype(object),
        height_m=height,
        crown_z_m=crown_z,
        row=rows[keep],
        pos=poss[keep],
        outlines=outlines,
        tone_bgr=tones,
        gap_xy_enu=lattice[missing],
        gap_row=rows[missing],
        gap_pos=poss[missing],
        centre=centre,
        along=along,
        across=across,
        length_m=(K - 1) * cfg.tree_spacing_m,
        width_m=(R - 1) * cfg.row_spacing_m,
    )

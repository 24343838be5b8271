"""The ground texture: an orthophoto of the simulated field at a few centimetres per pixel.

Texture pixel (i, j) is centred at ENU (x0 + j * res, y0 - i * res) on the ground plane: rows
run north to south. Frames are rendered from it by a perspective warp (see render.py), so a
tree drawn here appears in each frame exactly where its position projects with the true pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ScenarioError
from .orchard import Orchard, outline_polygon
from .scenario import Look, OrchardConfig, SunConfig
from .terrain import FLAT, Terrain

__all__ = ["CrownDome", "CrownSprite", "GroundTexture", "render_ground", "MAX_TEXTURE_PIXELS"]

MAX_TEXTURE_PIXELS = 160e6
_SHIFT = 4  # fixed-point bits for sub-pixel polygon filling


@dataclass(frozen=True, eq=False)
class CrownDome:
    """A crown as a solid: the ellipsoid of revolution (stretched to its outline) whose middle
    is the sprite's plane: at a point ``rho`` of the way from the centre to the outline it
    reaches ``half_depth_m * sqrt(1 - rho^2)`` above and below that plane."""

    centre_xy: np.ndarray  # (2,) ENU m
    half_depth_m: float
    theta_rad: np.ndarray  # (V,) ascending in [-pi, pi)
    radius_m: np.ndarray  # (V,)

    def rho(self, xy: np.ndarray) -> np.ndarray:
        """How far points (N, 2) ENU are from the centre toward the outline (N,): 1 on it."""
        rel = xy - self.centre_xy
        th = np.arctan2(rel[:, 1], rel[:, 0])
        r = np.interp(th, self.theta_rad, self.radius_m, period=2.0 * np.pi)
        return np.hypot(rel[:, 0], rel[:, 1]) / np.maximum(r, 1e-6)


@dataclass(frozen=True)
class CrownSprite:
    """One crown as a picture on its own horizontal plane at ENU height ``z_m``: BGRA uint8
    levels (colour premultiplied by alpha; level n is 2^n texels per pixel), the ENU point of
    level 0's first texel centre, and the texel size."""

    levels: tuple[np.ndarray, ...]
    x0: float
    y0: float
    res_m: float
    z_m: float
    # a solid crown (``crown_shape = "dome"``): its centre (2,) ENU m, half its depth (m) and
    # its outline's radius (m) at each of V angles (V,) about the centre, counter-clockwise
    # from east; None: drawn flat on its plane
    dome: CrownDome | None = None

    def sprite_to_enu(self, level: int) -> np.ndarray:
        """3x3 matrix from level-``level`` pixel (j, i, 1) to ENU (x, y, 1) on the crown plane."""
        level = min(level, len(self.levels) - 1)
        return GroundTexture((), self.x0, self.y0, self.res_m).texture_to_enu(level)


@dataclass(frozen=True)
class GroundTexture:
    """BGR uint8 image pyramid (level 0 full resolution) and its placement in ENU, draped over
    the terrain, and the crowns, which stand above it (a frame sees the ground behind a crown
    move against it)."""

    levels: tuple[np.ndarray, ...]
    x0: float
    y0: float
    res_m: float
    crowns: tuple[CrownSprite, ...] = ()  # drawn above the ground, each on its own plane
    terrain: Terrain = FLAT  # the texture's pixel (i, j) lies at this height

    def texture_to_enu(self, level: int = 0) -> np.ndarray:
        """3x3 matrix from level-``level`` pixel (j, i, 1) to ground ENU (x, y, 1)."""
        f = float(2**level)
        off = (f - 1.0) / 2.0  # pyrDown pixel j covers level-0 pixels f*j .. f*j + f - 1
        r = self.res_m
        return np.array(
            [[r * f, 0.0, self.x0 + r * off], [0.0, -r * f, self.y0 - r * off], [0, 0, 1]]
        )

    def to_px(self, xy_enu: np.ndarray) -> np.ndarray:
        """Texture pixel coordinates (N, 2) of ENU points (N, 2)."""
        xy = np.asarray(xy_enu, float)
        return np.stack(
            [(xy[..., 0] - self.x0) / self.res_m, (self.y0 - xy[..., 1]) / self.res_m], -1
        )


def _noise(rng: np.random.Generator, shape: tuple[int, int], scale_px: float) -> np.ndarray:
    """Smooth unit-variance noise with features of about ``scale_px`` pixels (float32)."""
    h, w = shape
    sh, sw = max(2, int(h / scale_px) + 2), max(2, int(w / scale_px) + 2)
    small = rng.standard_normal((sh, sw), dtype=np.float32)
    big = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return big / max(float(big.std()), 1e-6)


class _NoiseField:
    """Smooth unit-variance noise over an (h, w) image with features of ``scale_px`` pixels,
    drawn as a small grid and upsampled one block of rows at a time (bicubic), so a texture of
    any size never holds a full-size float field (see :func:`_noise` for the whole-image form).
    """

    def __init__(self, rng: np.random.Generator, shape: tuple[int, int], scale_px: float):
        h, w = shape
        self.h, self.w = h, w
        sh, sw = max(2, int(h / scale_px) + 2), max(2, int(w / scale_px) + 2)
        self.small = rng.standard_normal((sh, sw), dtype=np.float32)
        # resize's pixel-centre mapping: output (x + 0.5) * sw / w - 0.5 in the small grid
        self.fx, self.fy = sw / w, sh / h
        self.map_x = ((np.arange(w, dtype=np.float32) + 0.5) * self.fx - 0.5).astype(np.float32)
        # the upsampled field's std, measured on a coarser upsampling (the same bicubic)
        probe = cv2.resize(
            self.small, (min(w, 8 * sw), min(h, 8 * sh)), interpolation=cv2.INTER_CUBIC
        )
        self.std = max(float(probe.std()), 1e-6)

    def rows(self, i0: int, i1: int) -> np.ndarray:
        """Rows i0..i1 of the field, (i1 - i0, w) float32."""
        y = ((np.arange(i0, i1, dtype=np.float32) + 0.5) * self.fy - 0.5).astype(np.float32)
        mx = np.broadcast_to(self.map_x, (i1 - i0, self.w))
        my = np.broadcast_to(y[:, None], (i1 - i0, self.w))
        out = cv2.remap(
            self.small, mx, my, interpolation=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE
        )
        np.divide(out, self.std, out=out)
        return out


def _fill(img: np.ndarray, poly_px: np.ndarray, colour, aa: bool = True) -> None:
    pts = np.round(poly_px * (1 << _SHIFT)).astype(np.int32).reshape(1, -1, 2)
    cv2.fillPoly(img, [pts[0]], colour, cv2.LINE_AA if aa else cv2.LINE_8, _SHIFT)


def _cover_crop_rows(
    img: np.ndarray,
    i0: int,
    orchard: Orchard,
    ocfg: OrchardConfig,
    x0: float,
    y0: float,
    res_m: float,
    rng: np.random.Generator,
) -> None:
    """Grass strips midway between rows, ragged at the edges, on the rows ``i0 ..`` of the
    texture held in the float block ``img`` (in place)."""
    bh, w = img.shape[:2]
    px_per_m = 1.0 / res_m
    s = ocfg.row_spacing_m
    grass_bgr = np.array([70.0, 142.0, 118.0], np.float32)
    jj = np.arange(w, dtype=np.float32)
    ii = np.arange(i0, i0 + bh, dtype=np.float32)[:, None]
    x = x0 + jj[None, :] * res_m - orchard.centre[0]
    y = y0 - ii * res_m - orchard.centre[1]
    c = x * orchard.across[0] + y * orchard.across[1]
    rel = (c / s + (ocfg.rows - 1) / 2.0) % 1.0 - 0.5  # 0 midway between rows
    shape = (bh, w)
    edge = np.abs(rel) * s - ocfg.cover_crop_width_m / 2.0
    edge += 0.15 * _noise(rng, shape, 0.4 * px_per_m)
    grass = np.clip(0.5 - edge / 0.08, 0.0, 1.0)
    grass *= np.clip(0.75 + 0.35 * _noise(rng, shape, 0.3 * px_per_m), 0.0, 1.0)
    blades = 1.0 + 0.18 * _noise(rng, shape, max(1.5, 0.04 * px_per_m))
    g = (ocfg.cover_crop_greenness * grass)[..., None]
    img[:] = img * (1.0 - g) + g * grass_bgr * blades[..., None]


# rows of ground texture rendered at a time (a few tens of MB of float temporaries)
GROUND_BLOCK_ROWS = 512
# the leaf texture amplitude the first renderer used (the default look)
DEFAULT_CROWN_TEXTURE = 0.22
# an overcast sky: shadows this much fainter, and soft (skylight from every side)
OVERCAST_SHADOW = 0.3


class _GroundCover:
    """Patchy green cover (grass, weeds, a cover crop) over ``look.ground_cover`` of the
    ground, everywhere (under the trees too), applied block by block."""

    def __init__(self, look: Look, shape: tuple[int, int], res_m: float, rng: np.random.Generator):
        px_per_m = 1.0 / res_m
        self.look = look
        self.px_per_m = px_per_m
        self.big = _NoiseField(rng, shape, 2.5 * px_per_m)
        self.fine = _NoiseField(rng, shape, 0.6 * px_per_m)
        self.tone = _NoiseField(rng, shape, 1.0 * px_per_m)
        # the threshold that leaves the asked share green, from a coarse sample of the field
        h = shape[0]
        step = max(1, h // 256)
        sample = np.concatenate(
            [
                self.big.rows(i, i + 1)[:, ::step] + 0.5 * self.fine.rows(i, i + 1)[:, ::step]
                for i in range(0, h, step)
            ]
        )
        self.cut = float(np.quantile(sample, 1 - look.ground_cover))
        self.base = np.array([60.0, 135.0, 105.0], np.float32) * rng.uniform(0.8, 1.15, 3).astype(
            np.float32
        )

    def apply(self, img: np.ndarray, i0: int, rng: np.random.Generator) -> None:
        i1 = i0 + img.shape[0]
        patches = self.big.rows(i0, i1) + 0.5 * self.fine.rows(i0, i1)
        edge = np.clip((patches - self.cut) / 0.15 + 0.5, 0.0, 1.0)
        blades = 1.0 + 0.2 * _noise(rng, patches.shape, max(1.2, 0.03 * self.px_per_m))
        tone = 1.0 + 0.12 * self.tone.rows(i0, i1)
        g = (self.look.cover_greenness * edge)[..., None]
        img[:] = img * (1.0 - g) + g * self.base * (tone * blades)[..., None]


def render_ground(
    orchard: Orchard,
    ocfg: OrchardConfig,
    sun: SunConfig,
    extent: tuple[float, float, float, float],
    res_m: float,
    rng: np.random.Generator,
    look: Look | None = None,
    terrain: Terrain = FLAT,
) -> GroundTexture:
    """Render the field over ``extent`` = (xmin, xmax, ymin, ymax) ENU metres at ``res_m``,
    with the flight's drawn ``look`` (None: the default look), on ``terrain``."""
    xmin, xmax, ymin, ymax = extent
    w = int(math.ceil((xmax - xmin) / res_m)) + 1
    h = int(math.ceil((ymax - ymin) / res_m)) + 1
    if w * h > MAX_TEXTURE_PIXELS:
        raise ScenarioError(
            f"scenario: the surveyed area ({xmax - xmin:.0f} x {ymax - ymin:.0f} m) at "
            f"{res_m * 100:.1f} cm per texel needs {w * h / 1e6:.0f} MP of ground texture "
            f"(at most {MAX_TEXTURE_PIXELS / 1e6:.0f}): fly higher or shrink the field"
        )
    tex = GroundTexture((), xmin, ymax, res_m)
    px_per_m = 1.0 / res_m

    overcast = look is not None and look.overcast
    # soil: tone variation at several scales, and grain
    soil = np.asarray(ocfg.soil_rgb[::-1], np.float32)  # RGB setting, BGR image
    if look is not None:
        soil = np.clip(soil * np.asarray(look.soil_gain_rgb[::-1], np.float32), 0, 255)
    tones = [
        (0.05, _NoiseField(rng, (h, w), 8.0 * px_per_m)),
        (0.04, _NoiseField(rng, (h, w), 1.5 * px_per_m)),
        (0.06, _NoiseField(rng, (h, w), max(2.0, 0.25 * px_per_m))),  # clods
    ]
    redness = _NoiseField(rng, (h, w), 10.0 * px_per_m)
    cover = (
        _GroundCover(look, (h, w), res_m, rng)
        if look is not None and look.ground_cover > 0
        else None
    )

    # shadows of the canopies (and trunks), away from the sun, soft-edged
    az, el = math.radians(sun.azimuth_deg), math.radians(sun.elevation_deg)
    to_sun = np.array([math.sin(az), math.cos(az)])
    mask: np.ndarray = np.zeros((h, w), np.uint8)
    for k in range(orchard.n_trees):
        # the crown's shadow lands where the sun ray through its centre meets the ground
        off = -to_sun * orchard.crown_z_m[k] / math.tan(el)
        for f in (0.35, 0.6, 0.8, 1.0):
            _fill(mask, tex.to_px(orchard.outlines[k] + f * off), 255, aa=False)
        a, b = tex.to_px(orchard.xy_enu[k]), tex.to_px(orchard.xy_enu[k] + 0.35 * off)
        cv2.line(
            mask,
            tuple(int(v) for v in a),
            tuple(int(v) for v in b),
            255,
            max(1, int(0.15 * px_per_m)),
        )
    blur_m = 0.5 if overcast else 0.04  # skylight from every side: a soft, faint shadow
    mask = cv2.GaussianBlur(mask, (0, 0), max(0.5, blur_m * px_per_m))
    strength = sun.shadow_strength * (OVERCAST_SHADOW if overcast else 1.0)

    # the ground in blocks of rows: no full-size float image (a large field stays in memory)
    out = np.empty((h, w, 3), np.uint8)
    grain_scale = max(1.5, 0.06 * px_per_m)
    for i0 in range(0, h, GROUND_BLOCK_ROWS):
        i1 = min(h, i0 + GROUND_BLOCK_ROWS)
        shade = np.ones((i1 - i0, w), np.float32)
        for amp, field_ in tones:
            shade += amp * field_.rows(i0, i1)
        shade += 0.07 * _noise(rng, (i1 - i0, w), grain_scale)  # grain: fine, per block
        img = shade[..., None] * soil
        red = 0.04 * redness.rows(i0, i1)
        img[..., 2] *= 1.0 + red
        img[..., 0] *= 1.0 - red
        img += rng.normal(0.0, 4.0, (i1 - i0, w, 1)).astype(np.float32)
        if ocfg.cover_crop:
            _cover_crop_rows(img, i0, orchard, ocfg, xmin, ymax, res_m, rng)
        if cover is not None:
            cover.apply(img, i0, rng)
        img *= 1.0 - strength * (mask[i0:i1].astype(np.float32) / 255.0)[..., None]
        out[i0:i1] = np.clip(img, 0, 255).astype(np.uint8)
    del mask

    # weeds: small irregular green patches, half of them in clumps
    area_ha = (xmax - xmin) * (ymax - ymin) / 1e4
    n_weeds = int(rng.poisson(ocfg.weeds_per_ha * area_ha))
    n_clumped = n_weeds // 2
    centres = rng.uniform([xmin, ymin], [xmax, ymax], (max(1, n_clumped // 5), 2))
    pos = np.concatenate(
        [
            rng.uniform([xmin, ymin], [xmax, ymax], (n_weeds - n_clumped, 2)),
            centres[rng.integers(0, len(centres), n_clumped)] + rng.normal(0, 0.6, (n_clumped, 2)),
        ]
    )
    dmin, dmax = ocfg.weed_diameter_m
    for p in pos:
        poly = outline_polygon(rng, rng.uniform(dmin, dmax) / 2.0, 0.3, n=24) + p
        g = rng.uniform(0.8, 1.25)
        colour = (
            float(np.clip(55 * rng.uniform(0.7, 1.3), 0, 255)),
            float(np.clip(130 * g, 0, 255)),
            float(np.clip(95 * rng.uniform(0.8, 1.4), 0, 255)),
        )
        _fill(out, tex.to_px(poly), colour)

    gain = np.ones(3, np.float32)
    if look is not None and (look.exposure != 1.0 or any(g != 1.0 for g in look.wb_gain_bgr)):
        gain = look.exposure * np.asarray(look.wb_gain_bgr, np.float32)
        for i0 in range(0, h, 512):  # in row blocks: no full-size float copy
            blk = out[i0 : i0 + 512].astype(np.float32) * gain
            out[i0 : i0 + 512] = np.clip(blk, 0, 255).astype(np.uint8)
    levels: list[np.ndarray] = [out]
    while min(levels[-1].shape[:2]) > 512 and len(levels) < 6:
        levels.append(cv2.pyrDown(levels[-1]))
    crowns = _crown_sprites(
        orchard, tex, sun, look, rng, gain, len(levels), terrain, ocfg.crown_shape
    )
    return GroundTexture(tuple(levels), xmin, ymax, res_m, crowns, terrain)


def _crown_sprites(
    orchard: Orchard,
    tex: GroundTexture,
    sun: SunConfig,
    look: Look | None,
    rng: np.random.Generator,
    gain_bgr: np.ndarray,
    n_levels: int,
    terrain: Terrain = FLAT,
    crown_shape: str = "plane",
) -> tuple[CrownSprite, ...]:
    """Each crown as a sprite on its own plane (its height above the terrain under it): dome
    shading toward the sun, leafy texture, soft anti-aliased edge, the look's exposure and
    white balance."""
    ground_z = terrain.height_enu(orchard.xy_enu)
    solid = crown_shape == "dome"
    az, el = math.radians(sun.azimuth_deg), math.radians(sun.elevation_deg)
    to_sun = np.array([math.sin(az), math.cos(az)])
    overcast = look is not None and look.overcast
    px_per_m = 1.0 / tex.res_m
    light = np.array([math.cos(el) * to_sun[0], math.cos(el) * to_sun[1], math.sin(el)])
    if overcast:
        light = np.array([0.0, 0.0, 1.0])  # no lit side: the dome is lit from above
    leaf_amp = DEFAULT_CROWN_TEXTURE if look is None else look.crown_texture
    leaf_k = leaf_amp / DEFAULT_CROWN_TEXTURE
    sprites = []
    for k in range(orchard.n_trees):
        poly = tex.to_px(orchard.outlines[k])
        j0, i0 = np.floor(poly.min(axis=0)).astype(int) - 2
        j1, i1 = np.ceil(poly.max(axis=0)).astype(int) + 3
        bh, bw = i1 - i0, j1 - j0
        alpha = np.zeros((bh, bw), np.uint8)
        _fill(alpha, poly - [j0, i0], 255)
        r_px = orchard.diameter_m[k] / 2.0 * px_per_m
        cj, ci = tex.to_px(orchard.xy_enu[k]) - [j0, i0]
        jj, ii = np.meshgrid(np.arange(bw, dtype=np.float32), np.arange(bh, dtype=np.float32))
        ox, oy = (jj - cj) / r_px, -(ii - ci) / r_px
        oz = np.sqrt(np.clip(1.0 - ox * ox - oy * oy, 0.04, 1.0))
        lam = np.clip(
            (ox * light[0] + oy * light[1] + oz * light[2]) / np.sqrt(ox * ox + oy * oy + oz * oz),
            0,
            1,
        )
        leaf = (
            1.0
            + leaf_amp * _noise(rng, (bh, bw), max(1.5, 0.07 * px_per_m))
            + 0.08 * leaf_k * rng.standard_normal((bh, bw), dtype=np.float32)
        )
        shading = ((0.75 + 0.3 * lam) if overcast else (0.45 + 0.7 * lam)) * leaf
        colour = shading[..., None] * orchard.tone_bgr[k].astype(np.float32) * gain_bgr
        a = (alpha.astype(np.float32) / 255.0)[..., None]
        bgra = np.concatenate([np.clip(colour, 0, 255) * a, 255.0 * a], axis=2)
        levels: list[np.ndarray] = [np.clip(bgra + 0.5, 0, 255).astype(np.uint8)]
        while len(levels) < n_levels and min(levels[-1].shape[:2]) > 4:
            levels.append(cv2.pyrDown(levels[-1]))
        x0 = tex.x0 + j0 * tex.res_m
        y0 = tex.y0 - i0 * tex.res_m
        z = float(ground_z[k] + orchard.crown_z_m[k])
        dome = None
        if solid:
            rel = orchard.outlines[k] - orchard.xy_enu[k]
            th = np.arctan2(rel[:, 1], rel[:, 0])
            o = np.argsort(th)
            dome = CrownDome(
                orchard.xy_enu[k].copy(),
                float(orchard.height_m[k] - orchard.crown_z_m[k]),
                th[o],
                np.hypot(rel[o, 0], rel[o, 1]),
            )
        sprites.append(CrownSprite(tuple(levels), x0, y0, tex.res_m, z, dome))
    return tuple(sprites)

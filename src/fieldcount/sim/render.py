"""Frames from the ground texture with the TRUE pose, and each frame's tree truth.

A frame is the perspective warp of the ground texture through the ground-to-image homography
of the true pose (with the camera's distortion applied by remapping when it has any; over a
sloping terrain, a remap from where each pixel's ray meets the terrain), then each
crown in view warped from its own plane at its height (lowest first, so a taller crown hides
a lower one and every crown hides the ground behind it: true parallax), then the camera's own
faults: motion blur, exposure drift, vignetting and sensor noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..geo.camera import (
    Camera,
    ground_to_pixel_homography,
    pixel_to_ground,
    pixel_to_ray_enu,
    world_to_pixel,
)
from ..geo.ground import ray_to_ground
from .ground import CrownSprite, GroundTexture
from .orchard import Orchard, polygon_area_centroid
from .scenario import VideoSimConfig
from .terrain import FLAT, Terrain

__all__ = ["FrameRenderer", "FrameTruth", "TreeProjector"]

# over a terrain, each pixel's ray is intersected with it on a grid this many pixels apart and
# the texture coordinates interpolated between (the terrain is smooth over a few pixels)
TERRAIN_GRID_PX = 8


@dataclass
class FrameRenderer:
    """Renders frames of the simulated ground texture through the camera at true poses, with the
    scenario's appearance (light, blur, noise), and the per-frame truth of the crowns in view."""

    camera: Camera
    texture: GroundTexture
    cfg: VideoSimConfig
    rng: np.random.Generator
    _vignette: np.ndarray = field(init=False, repr=False)
    _noise: list[tuple[np.ndarray, np.ndarray]] = field(init=False, repr=False)
    _ideal: np.ndarray | None = field(init=False, repr=False)
    _crown_kd: cKDTree | None = field(init=False, repr=False)
    _crown_reach_m: float = field(init=False, repr=False)
    _low_z: float = field(init=False, repr=False)
    # the terrain grid's pixels (G, 2), its shape, and each output pixel's place on it (H, W) x2
    _grid: tuple[np.ndarray, tuple[int, int], np.ndarray, np.ndarray] | None = field(
        init=False, repr=False
    )

    def __post_init__(self) -> None:
        cam = self.camera
        h, w = cam.height, cam.width
        tex = self.texture
        th, tw = tex.levels[0].shape[:2]
        # the lowest ground in the texture: the widest footprint a frame can have
        self._low_z = tex.terrain.range_m(
            (tex.x0, tex.x0 + tw * tex.res_m, tex.y0 - th * tex.res_m, tex.y0)
        )[0]
        self._grid = None
        if not tex.terrain.flat:
            gu = np.linspace(0.0, w - 1.0, int(math.ceil((w - 1) / TERRAIN_GRID_PX)) + 1)
            gv = np.linspace(0.0, h - 1.0, int(math.ceil((h - 1) / TERRAIN_GRID_PX)) + 1)
            GU, GV = np.meshgrid(gu, gv)
            # every output pixel's place on the grid, for cv2.remap of the grid's maps
            fu = (np.arange(w, dtype=np.float32) * ((len(gu) - 1) / max(w - 1.0, 1.0)))[None, :]
            fv = (np.arange(h, dtype=np.float32) * ((len(gv) - 1) / max(h - 1.0, 1.0)))[:, None]
            self._grid = (
                np.column_stack([GU.ravel(), GV.ravel()]),
                GU.shape,
                np.ascontiguousarray(np.broadcast_to(fu, (h, w))),
                np.ascontiguousarray(np.broadcast_to(fv, (h, w))),
            )
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - cam.cx) ** 2 + (yy - cam.cy) ** 2) / float(cam.cx**2 + cam.cy**2)
        vig = np.clip(255.0 * (1.0 - self.cfg.vignetting * r2), 0, 255).astype(np.uint8)
        self._vignette = cv2.merge([vig, vig, vig])
        self._noise = []
        if self.cfg.noise_sigma > 0:
            for _ in range(6):
                n = self.rng.normal(0.0, self.cfg.noise_sigma, (h, w, 3)).astype(np.float32)
                self._noise.append(
                    (np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8))
                )
        self._ideal = None
        if cam.dist:
            # each distorted output pixel looks along the ray of this undistorted pixel
            pix = np.stack([xx.ravel(), yy.ravel()], axis=1)
            xy = cam.normalise(pix)
            self._ideal = np.stack(
                [cam.fx * xy[:, 0] + cam.cx, cam.fy * xy[:, 1] + cam.cy, np.ones(len(xy))], axis=0
            )
        crowns = self.texture.crowns
        self._crown_kd, self._crown_reach_m = None, 0.0
        if crowns:
            centres = np.array([_sprite_centre(c) for c in crowns])
            self._crown_kd = cKDTree(centres)
            self._crown_reach_m = max(
                0.5 * c.res_m * float(np.hypot(*c.levels[0].shape[:2])) for c in crowns
            )

    def _level(self, gsd_m: float) -> int:
        ratio = gsd_m / self.texture.res_m
        return int(np.clip(math.floor(math.log2(max(ratio, 1.0))), 0, len(self.texture.levels) - 1))

    def render(
        self,
        C_enu: np.ndarray,
        R_enu_cam: np.ndarray,
        gsd_m: float,
        gain: float = 1.0,
        blur_px: np.ndarray | None = None,
    ) -> np.ndarray:
        """One BGR uint8 frame (H, W, 3). ``blur_px`` is the image motion during the exposure."""
        cam = self.camera
        level = self._level(gsd_m)
        M = ground_to_pixel_homography(C_enu, R_enu_cam, cam) @ self.texture.texture_to_enu(level)
        src = self.texture.levels[level]
        if self._grid is not None:
            mx, my = self._terrain_maps(C_enu, R_enu_cam, level)
            frame = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        elif self._ideal is None:
            frame = cv2.warpPerspective(
                src,
                M,
                (cam.width, cam.height),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
        else:
            t = np.linalg.inv(M) @ self._ideal
            mx = (t[0] / t[2]).astype(np.float32).reshape(cam.height, cam.width)
            my = (t[1] / t[2]).astype(np.float32).reshape(cam.height, cam.width)
            frame = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        self._draw_crowns(frame, C_enu, R_enu_cam, level)
        if blur_px is not None:
            length = float(np.hypot(*blur_px))
            if length >= 1.0:
                k = int(math.ceil(length)) | 1
                kernel = np.zeros((k, k), np.float32)
                c = (k - 1) / 2.0
                d = np.asarray(blur_px, float) / 2.0
                cv2.line(
                    kernel,
                    (round(c - d[0]), round(c - d[1])),
                    (round(c + d[0]), round(c + d[1])),
                    1.0,
                    1,
                    cv2.LINE_AA,
                )
                frame = cv2.filter2D(frame, -1, kernel / kernel.sum())
        frame = cv2.multiply(frame, self._vignette, scale=gain / 255.0)
        if self._noise:
            pos, neg = self._noise[int(self.rng.integers(len(self._noise)))]
            frame = cv2.subtract(cv2.add(frame, pos), neg)
        return frame

    def _terrain_maps(
        self, C_enu: np.ndarray, R_enu_cam: np.ndarray, level: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Texture coordinates (H, W) float32 x and y at ``level`` of the terrain point each
        (distorted) pixel sees: exact on the grid, bilinear between."""
        assert self._grid is not None
        grid_uv, (gh, gw), fu, fv = self._grid
        cam = self.camera
        pts, ok = ray_to_ground(
            C_enu, pixel_to_ray_enu(grid_uv, R_enu_cam, cam), self.texture.terrain
        )
        inv = np.linalg.inv(self.texture.texture_to_enu(level))
        t = np.column_stack([pts[:, :2], np.ones(len(pts))]) @ inv.T
        far = -1e6  # a ray that misses the terrain: outside the texture (its border colour)
        tx = np.where(ok, t[:, 0] / t[:, 2], far).astype(np.float32).reshape(gh, gw)
        ty = np.where(ok, t[:, 1] / t[:, 2], far).astype(np.float32).reshape(gh, gw)
        mx = cv2.remap(tx, fu, fv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        my = cv2.remap(ty, fu, fv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return mx, my

    def _draw_crowns(
        self, frame: np.ndarray, C_enu: np.ndarray, R_enu_cam: np.ndarray, level: int
    ) -> None:
        """Composite the crowns near the view onto ``frame`` (in place), lowest plane first."""
        if self._crown_kd is None:
            return
        cam = self.camera
        disc = footprint_disc(C_enu, R_enu_cam, cam, self._low_z)
        if disc is None:
            return
        centre, radius = disc
        near = self._crown_kd.query_ball_point(centre, radius + self._crown_reach_m)
        crowns = self.texture.crowns
        for k in sorted(near, key=lambda i: crowns[i].z_m):
            if crowns[k].dome is not None:
                _composite_dome(frame, crowns[k], C_enu, R_enu_cam, cam, level)
            else:
                _composite(frame, crowns[k], C_enu, R_enu_cam, cam, level, self._ideal)


def footprint_disc(
    C_enu: np.ndarray, R_enu_cam: np.ndarray, cam: Camera, ground_z: float = 0.0
) -> tuple[np.ndarray, float] | None:
    """A disc (centre (2,) ENU m, radius m) holding what the frame sees of the plane
    ``ground_z`` (its corners' footprint; the lowest ground gives the widest), or None when a
    corner's ray misses it."""
    w, h = cam.width - 1.0, cam.height - 1.0
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    ground, ok = pixel_to_ground(corners, C_enu, R_enu_cam, cam, ground_z)
    if not ok.all():
        return None
    centre = ground[:, :2].mean(axis=0)
    return centre, float(np.max(np.linalg.norm(ground[:, :2] - centre, axis=1)))


def _sprite_centre(c: CrownSprite) -> np.ndarray:
    h, w = c.levels[0].shape[:2]
    return np.array([c.x0 + (w - 1) / 2.0 * c.res_m, c.y0 - (h - 1) / 2.0 * c.res_m])


def _composite(
    frame: np.ndarray,
    crown: CrownSprite,
    C_enu: np.ndarray,
    R_enu_cam: np.ndarray,
    cam: Camera,
    level: int,
    ideal: np.ndarray | None,
) -> None:
    """Warp one crown from its plane into ``frame`` and blend it over (premultiplied alpha)."""
    lv = min(level, len(crown.levels) - 1)
    src = crown.levels[lv]
    S = crown.sprite_to_enu(lv)
    M = ground_to_pixel_homography(C_enu, R_enu_cam, cam, crown.z_m) @ S
    sh, sw = src.shape[:2]
    box = np.array([[0, 0, 1], [sw, 0, 1], [sw, sh, 1], [0, sh, 1]], float) - [0.5, 0.5, 0]
    # the sprite's corners in the image (the distorted image where the lens has distortion)
    enu = box @ S.T
    pts = np.column_stack([enu[:, :2], np.full(4, crown.z_m)])
    uv, front = world_to_pixel(pts, C_enu, R_enu_cam, cam)
    if not front.all():
        return
    pad = 2 if ideal is None else 4 + int(0.02 * cam.width)  # distortion bends the box edges
    u0 = max(0, int(math.floor(uv[:, 0].min())) - pad)
    v0 = max(0, int(math.floor(uv[:, 1].min())) - pad)
    u1 = min(cam.width, int(math.ceil(uv[:, 0].max())) + pad + 1)
    v1 = min(cam.height, int(math.ceil(uv[:, 1].max())) + pad + 1)
    if u1 <= u0 or v1 <= v0:
        return
    bw, bh = u1 - u0, v1 - v0
    if ideal is None:
        T = np.array([[1.0, 0.0, -u0], [0.0, 1.0, -v0], [0.0, 0.0, 1.0]])
        patch = cv2.warpPerspective(
            src, T @ M, (bw, bh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
    else:
        grid = ideal.reshape(3, cam.height, cam.width)[:, v0:v1, u0:u1].reshape(3, -1)
        t = np.linalg.inv(M) @ grid
        mx = (t[0] / t[2]).astype(np.float32).reshape(bh, bw)
        my = (t[1] / t[2]).astype(np.float32).reshape(bh, bw)
        patch = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    a = patch[..., 3:4].astype(np.float32) * (1.0 / 255.0)
    roi = frame[v0:v1, u0:u1]
    blended = roi.astype(np.float32) * (1.0 - a) + patch[..., :3].astype(np.float32)
    roi[:] = np.clip(blended, 0, 255).astype(np.uint8)


# a dome is found along each pixel's ray in this many steps from its top to its bottom, then
# refined by bisection this many times (a 2 m deep crown: to about 1 cm)
DOME_STEPS = 16
DOME_BISECTIONS = 5
# its side and underside are darker than its top (skylight from above), down to this share
DOME_UNDERSIDE = 0.6
# its colour is read this far inside its outline (the sprite's edge is anti-aliased to clear)
DOME_INSET = 0.94


def _composite_dome(
    frame: np.ndarray,
    crown: CrownSprite,
    C_enu: np.ndarray,
    R_enu_cam: np.ndarray,
    cam: Camera,
    level: int,
) -> None:
    """Draw one crown as a solid (see ``CrownDome``) into ``frame`` (in place): where each
    pixel's ray first meets it, coloured from the sprite at that point's place on the ground
    plan, darker down its side. Its outline then changes with the view angle and its side is
    seen off nadir."""
    dome = crown.dome
    assert dome is not None
    hd, zc = dome.half_depth_m, crown.z_m
    ring = (
        np.column_stack([np.cos(dome.theta_rad), np.sin(dome.theta_rad)]) * dome.radius_m[:, None]
        + dome.centre_xy
    )
    pts = np.vstack(
        [np.column_stack([ring, np.full(len(ring), z)]) for z in (zc - hd, zc, zc + hd)]
    )
    uv, front = world_to_pixel(pts, C_enu, R_enu_cam, cam)
    if not front.all():
        return
    u0 = max(0, int(math.floor(uv[:, 0].min())) - 2)
    v0 = max(0, int(math.floor(uv[:, 1].min())) - 2)
    u1 = min(cam.width, int(math.ceil(uv[:, 0].max())) + 3)
    v1 = min(cam.height, int(math.ceil(uv[:, 1].max())) + 3)
    if u1 <= u0 or v1 <= v0:
        return
    bw, bh = u1 - u0, v1 - v0
    vv, uu = np.mgrid[v0:v1, u0:u1]
    d = pixel_to_ray_enu(np.column_stack([uu.ravel(), vv.ravel()]).astype(float), R_enu_cam, cam)
    C = np.asarray(C_enu, float)

    def inside(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """At heights z (P,) along each ray: inside the crown (P,), and where (P, 2)."""
        xy = C[:2] + ((z - C[2]) / d[:, 2])[:, None] * d[:, :2]
        rho = dome.rho(xy)
        reach = hd * np.sqrt(np.clip(1.0 - rho * rho, 0.0, 1.0))
        return (rho < 1.0) & (np.abs(z - zc) <= reach), xy

    # march down each ray from the top of the crown to its bottom: the first step inside
    steps = np.linspace(zc + hd, zc - hd, DOME_STEPS + 1)
    hit_step = np.full(len(d), -1)
    for i, z in enumerate(steps):
        ins, _ = inside(np.full(len(d), z))
        new = ins & (hit_step < 0)
        hit_step[new] = i
    hit = np.flatnonzero(hit_step >= 0)
    if not len(hit):
        return
    d = d[hit]
    hi = np.where(hit_step[hit] > 0, steps[np.maximum(hit_step[hit] - 1, 0)], steps[0])
    lo = steps[hit_step[hit]]
    for _ in range(DOME_BISECTIONS):  # hi outside (or the top), lo inside
        mid = 0.5 * (hi + lo)
        ins, _ = inside(mid)
        lo, hi = np.where(ins, mid, lo), np.where(ins, hi, mid)
    _, xy = inside(lo)
    # the colour at that point's place on the plan, pulled inside the anti-aliased edge
    rel = xy - dome.centre_xy
    rho = np.maximum(dome.rho(xy), 1e-9)
    xy = dome.centre_xy + rel * np.minimum(1.0, DOME_INSET / rho)[:, None]
    lv = min(level, len(crown.levels) - 1)
    src = crown.levels[lv]
    t = np.column_stack([xy, np.ones(len(xy))]) @ np.linalg.inv(crown.sprite_to_enu(lv)).T
    mx = (t[:, 0] / t[:, 2]).astype(np.float32).reshape(1, -1)
    my = (t[:, 1] / t[:, 2]).astype(np.float32).reshape(1, -1)
    px = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
    a = np.maximum(px[:, 3:4].astype(np.float32), 1.0) / 255.0
    colour = px[:, :3].astype(np.float32) / a  # the sprite is premultiplied
    shade = DOME_UNDERSIDE + (1.0 - DOME_UNDERSIDE) * np.clip((lo - (zc - hd)) / (2 * hd), 0, 1)
    roi = frame[v0:v1, u0:u1].reshape(-1, 3)
    roi[hit] = np.clip(colour * shade[:, None], 0, 255).astype(np.uint8)
    frame[v0:v1, u0:u1] = roi.reshape(bh, bw, 3)


@dataclass(frozen=True)
class FrameTruth:
    """Trees whose crown centroid (on the crown's own plane) is inside one frame: index into
    the orchard, pixel centroid, equivalent radius in pixels, and whether the whole canopy is
    inside the image."""

    tree: np.ndarray
    uv: np.ndarray
    radius_px: np.ndarray
    full: np.ndarray


class TreeProjector:
    """Projects the orchard's true canopies into frames, quickly (KD-tree preselection)."""

    def __init__(self, orchard: Orchard, camera: Camera, terrain: Terrain = FLAT):
        self.orchard = orchard
        self.camera = camera
        # each crown's plane in ENU: its height above the terrain under it
        ground_z = terrain.height_enu(orchard.xy_enu)
        self._crown_z = ground_z + orchard.crown_z_m
        # the lowest ground under a tree: the widest footprint that holds one
        self._low_z = float(ground_z.min()) if orchard.n_trees else 0.0
        self._kd = cKDTree(orchard.xy_enu) if orchard.n_trees else None
        self._rmax = (
            float(np.max(np.linalg.norm(orchard.outlines - orchard.xy_enu[:, None], axis=2)))
            if orchard.n_trees
            else 0.0
        )

    def __call__(self, C_enu: np.ndarray, R_enu_cam: np.ndarray) -> FrameTruth:
        """The crowns in view of a camera at ``C_enu`` with axes ``R_enu_cam``."""
        empty = FrameTruth(np.zeros(0, int), np.zeros((0, 2)), np.zeros(0), np.zeros(0, bool))
        if self._kd is None:
            return empty
        cam = self.camera
        disc = footprint_disc(C_enu, R_enu_cam, cam, self._low_z)
        if disc is None:
            return empty
        centre, radius = disc
        idx = np.asarray(self._kd.query_ball_point(centre, radius + self._rmax + 0.5), dtype=int)
        if idx.size == 0:
            return empty
        o = self.orchard
        # each crown is seen on its own plane (parallax: not where its ground point projects)
        pts = np.column_stack([o.xy_enu[idx], self._crown_z[idx]])
        uv, front = world_to_pixel(pts, C_enu, R_enu_cam, cam)
        inside = (
            front
            & (uv[:, 0] >= -0.5)
            & (uv[:, 0] < cam.width - 0.5)
            & (uv[:, 1] >= -0.5)
            & (uv[:, 1] < cam.height - 0.5)
        )
        idx, uv = idx[inside], uv[inside]
        if idx.size == 0:
            return empty
        V = o.outlines.shape[1]
        ring = o.outlines[idx].reshape(-1, 2)
        ring_uv, ring_front = world_to_pixel(
            np.column_stack([ring, np.repeat(self._crown_z[idx], V)]), C_enu, R_enu_cam, cam
        )
        ring_uv = ring_uv.reshape(len(idx), V, 2)
        ring_ok = ring_front.reshape(len(idx), V).all(axis=1)
        full = (
            ring_ok
            & (ring_uv[..., 0] >= 0).all(1)
            & (ring_uv[..., 0] <= cam.width - 1).all(1)
            & (ring_uv[..., 1] >= 0).all(1)
            & (ring_uv[..., 1] <= cam.height - 1).all(1)
        )
        area_px, _ = polygon_area_centroid(np.nan_to_num(ring_uv))
        return FrameTruth(idx, uv, np.sqrt(area_px / np.pi), np.asarray(full))

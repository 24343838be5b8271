"""Geometry speed: pixels to ground (flat, with and without distortion) and back, for 100 000
points in one call; median of repeated runs.

    python bench/bench_geo.py
"""

from __future__ import annotations

import time

import numpy as np

from fieldcount.config import CameraConfig
from fieldcount.geo import Camera, body_to_enu, pixel_to_ground, world_to_pixel


def median_ms(fn, repeat: int = 15) -> float:
    fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1000 * float(np.median(ts))


def main() -> None:
    rng = np.random.default_rng(0)
    uv = rng.uniform([0, 0], [1919, 1079], (100_000, 2))
    for name, dist in [
        ("no distortion", ()),
        ("k1,k2,p1,p2,k3", (-0.12, 0.03, 0.001, -0.0005, 0.0)),
    ]:
        cam = Camera.from_config(
            CameraConfig(width=1920, height=1080, hfov_deg=81.0, distortion=dist)
        )
        C = np.array([1.0, 2.0, 40.0])
        R = body_to_enu(0.05, -0.03, 0.8) @ cam.R_body_cam
        g, _ = pixel_to_ground(uv, C, R, cam)
        t_fwd = median_ms(lambda cam=cam, C=C, R=R: pixel_to_ground(uv, C, R, cam))
        t_back = median_ms(lambda cam=cam, C=C, R=R, g=g: world_to_pixel(g, C, R, cam))
        print(
            f"100 000 pixels, {name:<15}: pixel->ground {t_fwd:6.1f} ms, "
            f"ground->pixel {t_back:6.1f} ms"
        )


if __name__ == "__main__":
    main()

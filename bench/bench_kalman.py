"""Tracker speed: milliseconds per frame with N live tracks (median), against one filterpy
KalmanFilter per track doing the same predict and update in the same run.

    python bench/bench_kalman.py [--tracks 300] [--frames 400]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from fieldcount.config import TrackingConfig
from fieldcount.track import KalmanBank, Tracker


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tracks", type=int, default=300)
    ap.add_argument("--frames", type=int, default=400)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    n = a.tracks
    # a field of n trees 4 m apart in rows 6 m apart (3 cm a pixel), all in view, a camera
    # drifting 3 px per frame
    cols = int(np.ceil(np.sqrt(n)))
    grid = np.array([(i % cols, i // cols) for i in range(n)], float)
    world = grid * [133.0, 200.0] + rng.normal(0, 5.0, (n, 2))
    W = np.array([[1.0, 0, -3.0], [0, 1.0, 0.5], [0, 0, 1.0]])
    # image only, then with the detections' geotags (3 cm a pixel, 5 cm of noise) and crown
    # diameters, which turn on the ground rules (re-identification, crown pieces)
    for with_ground in (False, True):
        tr = Tracker(TrackingConfig(motion="telemetry"), (100000, 100000), 25.0)
        times = []
        M = np.eye(3)
        for k in range(a.frames):
            M = W @ M
            uv = world @ M[:2, :2].T + M[:2, 2] + rng.normal(0, 0.5, (n, 2))
            kw = {}
            if with_ground:
                kw = dict(
                    ground_xy=0.03 * world + rng.normal(0, 0.05, (n, 2)),
                    diameter_m=np.full(n, 3.0) + rng.normal(0, 0.1, n),
                )
            t = time.perf_counter()
            tr.step(k, uv, warp=W if k else None, **kw)
            times.append(time.perf_counter() - t)
        ms = 1000 * float(np.median(times[20:]))
        what = "with geotags" if with_ground else "image only"
        print(f"Tracker.step with {tr.n_live} live tracks, {what}: {ms:.3f} ms per frame (median)")

    # the Kalman part alone, bank against one filterpy filter per track
    dt = 0.04
    bank = KalmanBank(4.0, 2.25)
    bank.add(world)
    kfs = []
    for i in range(n):
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], float)
        kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], float)
        kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=4.0, block_size=2, order_by_dim=False)
        kf.R = 2.25 * np.eye(2)
        kf.x = np.array([*world[i], 0, 0])
        kfs.append(kf)
    z = world + rng.normal(0, 0.5, (50, n, 2))
    idx = np.arange(n)
    t = time.perf_counter()
    for k in range(50):
        bank.predict(dt)
        bank.update(idx, z[k])
    t_bank = (time.perf_counter() - t) / 50
    t = time.perf_counter()
    for k in range(50):
        for i, kf in enumerate(kfs):
            kf.predict()
            kf.update(z[k, i])
    t_fp = (time.perf_counter() - t) / 50
    print(
        f"predict + update of {n} tracks: bank {1000 * t_bank:.3f} ms, filterpy per track "
        f"{1000 * t_fp:.2f} ms: {t_fp / t_bank:.0f}x faster"
    )


if __name__ == "__main__":
    main()

"""Simulator speed: render a scenario and print milliseconds per stage and frames per second,
against decoding the same video in the same run (the floor any frame pipeline pays).

    python bench/bench_sim.py [SCENARIO ...]     (default: calm)
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import cv2

from fieldcount.sim import simulate


def decode_fps(path: Path) -> tuple[int, float]:
    cap = cv2.VideoCapture(str(path))
    n, t = 0, time.perf_counter()
    while cap.read()[0]:
        n += 1
    return n, n / (time.perf_counter() - t)


def main(names: list[str]) -> None:
    print(
        f"{'scenario':<8} {'frames':>6} {'size':>9} {'video s':>7} {'total s':>7} "
        f"{'ground s':>8} {'render ms/frame':>15} {'render fps':>10} {'decode fps':>10}"
    )
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            meta = simulate(name, tmp)
            total = time.perf_counter() - t
            v, ts = meta["video"], meta["timings_s"]
            n, dfps = decode_fps(Path(tmp) / "flight.mp4")
            print(
                f"{name:<8} {v['frames']:>6} {v['width']:>4}x{v['height']:<4} "
                f"{v['duration_s']:>7.1f} {total:>7.1f} {ts['ground_s']:>8.1f} "
                f"{1000 * ts['render_s'] / v['frames']:>15.1f} "
                f"{v['frames'] / ts['render_s']:>10.0f} "
                f"{dfps:>10.0f}"
            )


if __name__ == "__main__":
    main(sys.argv[1:] or ["calm"])

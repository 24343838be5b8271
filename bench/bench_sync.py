"""Automatic video sync on a simulated flight: the start recovered from guesses off by 0 s,
+17.3 s and -29 s, and with no guess at all, against the simulator's true start.

    python bench/bench_sync.py SIM_DIR [SIM_DIR ...]
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

from fieldcount.config import load_camera
from fieldcount.geo import Camera
from fieldcount.sync import measure_image_motion, sync_auto
from fieldcount.telemetry import read_log


def main(folders: list[str]) -> None:
    for d in map(Path, folders):
        meta = json.loads((d / "scenario.json").read_text())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tr = read_log(d / "flight.tlog")
        cam = Camera.from_config(load_camera(d / "camera.toml"))
        t = time.perf_counter()
        motion = measure_image_motion(str(d / "flight.mp4"))
        n = len(motion.t_video_s)
        print(f"{d.name}: image motion of {n} frame pairs in {time.perf_counter() - t:.1f} s")
        true = meta["video"]["start_unix_s"]
        for off in (0.0, 17.3, -29.0, None):
            guess = None if off is None else true + off
            r = sync_auto(tr, str(d / "flight.mp4"), cam, guess_utc=guess, motion=motion)
            label = "no guess" if off is None else f"guess {off:+.1f} s"
            print(
                f"  {label:<12} error {1000 * (r.video_start_utc - true):+7.1f} ms, "
                f"confidence {r.confidence:.2f}{r.detail}"
            )


if __name__ == "__main__":
    main(sys.argv[1:])

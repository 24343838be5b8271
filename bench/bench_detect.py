"""Detection accuracy on simulated frames against the per-frame truth, and the detector's own
time per frame (one core), median.

    python bench/bench_detect.py SIM_DIR [SIM_DIR ...] [--every N] [--config PRESET]
        [--detector classical --detector learned]

Every flight with each backend given (default: the preset's), the backends in the same run
(one core each, so their times compare).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np

from fieldcount.config import load_camera, load_settings
from fieldcount.detect import detect_canopies
from fieldcount.detect.score import score_frame
from fieldcount.geo import Camera, body_to_enu, gsd_at_pixels


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def run(folder: Path, every: int, cfg) -> dict:
    truth_d = {r["id"]: float(r["diameter_m"]) for r in rows(folder / "truth.csv")}
    by_frame: dict[int, list[dict]] = {}
    for r in rows(folder / "frames_truth.csv"):
        by_frame.setdefault(int(r["frame"]), []).append(r)
    poses = rows(folder / "poses.csv")
    gsd = {int(p["frame"]): float(p["gsd_m"]) for p in poses}
    cam = Camera.from_config(load_camera(folder / "camera.toml"))
    pose = {}
    for p in poses:
        C = np.array([float(p[c]) for c in ("east_m", "north_m", "up_m")])
        R = body_to_enu(*np.radians([float(p[c]) for c in ("roll_deg", "pitch_deg", "yaw_deg")]))
        pose[int(p["frame"])] = (C, R @ cam.R_body_cam)
    blurred = {int(p["frame"]): p["blurred"] == "1" for p in poses}
    blur_errs: list[np.ndarray] = []
    sharp_errs: list[np.ndarray] = []
    cap = cv2.VideoCapture(str(folder / "flight.mp4"))
    tp = fp = fn = 0
    errs, times = [], []
    k = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if k % every == 0:
            t = time.perf_counter()
            C, R = pose[k]
            det = detect_canopies(
                frame, gsd[k], cfg, gsd_at=lambda uv, C=C, R=R: gsd_at_pixels(uv, C, R, cam)
            )
            times.append(time.perf_counter() - t)
            tr = by_frame.get(k, [])
            uv = np.array([[float(r["u"]), float(r["v"])] for r in tr]).reshape(-1, 2)
            s = score_frame(
                det,
                uv,
                np.array([float(r["radius_px"]) for r in tr]),
                np.array([r["full"] == "1" for r in tr], bool),
                np.array([truth_d[r["tree_id"]] for r in tr]),
                image_size=(frame.shape[1], frame.shape[0]),
            )
            tp, fp, fn = tp + s.tp, fp + s.fp, fn + s.fn
            errs.append(s.diameter_errors_m)
            (blur_errs if blurred[k] else sharp_errs).append(s.diameter_errors_m)
        k += 1
    e = np.concatenate(errs) if errs else np.zeros(0)
    es = np.concatenate(sharp_errs) if sharp_errs else np.zeros(0)
    return {
        "frames": len(times),
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "precision": tp / max(tp + fp, 1),
        "recall": tp / max(tp + fn, 1),
        "diameter_mae_m": float(np.mean(np.abs(e))) if len(e) else float("nan"),
        "diameter_bias_m": float(np.mean(e)) if len(e) else float("nan"),
        "diameter_mae_sharp_m": float(np.mean(np.abs(es))) if len(es) else float("nan"),
        "ms_median": 1000 * float(np.median(times)),
        "size": frame_size(folder),
    }


def frame_size(folder: Path) -> str:
    cap = cv2.VideoCapture(str(folder / "flight.mp4"))
    return f"{int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))}x{int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--config", default=None)
    ap.add_argument("--detector", action="append", default=None, choices=["classical", "learned"])
    a = ap.parse_args()
    cv2.setNumThreads(1)  # the detector's own time on one core (OpenCV's DNN included)
    base = load_settings(a.config).detection
    backends = a.detector or [base.backend]
    print(
        f"{'flight':<10} {'backend':<9} {'size':>9} {'frames':>6} {'TP':>6} {'FP':>5} {'FN':>5} "
        f"{'prec':>6} {'recall':>6} {'diam MAE':>8} {'bias':>6} {'sharp':>6} {'ms/frame':>8}"
    )
    for f in a.folders:
        for backend in backends:
            r = run(f, a.every, dataclasses.replace(base, backend=backend))
            print(
                f"{f.name:<10} {backend:<9} {r['size']:>9} {r['frames']:>6} {r['tp']:>6} "
                f"{r['fp']:>5} {r['fn']:>5} {r['precision']:>6.3f} {r['recall']:>6.3f} "
                f"{r['diameter_mae_m']:>8.3f} {r['diameter_bias_m']:>+6.3f} "
                f"{r['diameter_mae_sharp_m']:>6.3f} {r['ms_median']:>8.2f}"
            )


if __name__ == "__main__":
    main()

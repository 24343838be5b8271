"""Tracking on simulated flights: MOTA, IDF1, ID switches (motmetrics, Euclidean gate at half
the canopy radius) and the count of confirmed tracks against the truth's tree-pass visits, for
each motion model on the same flight in one run, with milliseconds per frame. Identity is scored
within one pass (a tree seen again on the next pass is a new object: merging passes is the
survey's job), on full canopies (partial crowns at the frame edge have offset centroids).

    python bench/bench_track.py SIM_DIR [SIM_DIR ...] [--motion none,telemetry,image,both]
        [--frames N]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time
import warnings
from pathlib import Path

import numpy as np

from fieldcount.config import Settings, load_camera
from fieldcount.evaluate import score_tracks
from fieldcount.geo import Camera
from fieldcount.telemetry import read_log
from fieldcount.track.video import track_video


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def truth_visits(folder: Path, fps: float, stop: int | None) -> int:
    """Trees fully seen, counted once per pass (runs of frames more than 2 s apart)."""
    by_tree: dict[str, list[int]] = {}
    for r in rows(folder / "frames_truth.csv"):
        if r["full"] == "1" and (stop is None or int(r["frame"]) < stop):
            by_tree.setdefault(r["tree_id"], []).append(int(r["frame"]))
    n = 0
    for fr in by_tree.values():
        f = np.sort(fr)
        n += 1 + int((np.diff(f) > 2 * fps).sum())
    return n


def run(folder: Path, motion: str, stop: int | None) -> dict:
    meta = json.loads((folder / "scenario.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traj = read_log(folder / "flight.tlog")
    cam = Camera.from_config(load_camera(folder / "camera.toml"))
    st = Settings()
    st = dataclasses.replace(st, tracking=dataclasses.replace(st.tracking, motion=motion))
    t = time.perf_counter()
    res = track_video(
        str(folder / "flight.mp4"), traj, cam, meta["video"]["start_unix_s"], st, stop=stop
    )
    wall = time.perf_counter() - t
    fps = meta["video"]["fps"]
    ft = [r for r in rows(folder / "frames_truth.csv") if stop is None or int(r["frame"]) < stop]
    # identity within one pass: a tree is a new object on each pass (the survey merges passes)
    visit_of: dict[tuple[str, int], int] = {}
    frames_of: dict[str, list[int]] = {}
    for r in ft:
        frames_of.setdefault(r["tree_id"], []).append(int(r["frame"]))
    for tree, fr in frames_of.items():
        f = np.sort(np.unique(fr))
        v = np.concatenate([[0], np.cumsum(np.diff(f) > 2 * fps)])
        for fi, vi in zip(f.tolist(), v.tolist(), strict=True):
            visit_of[(tree, fi)] = vi
    ft = [r for r in ft if r["full"] == "1"]  # partial crowns: centroids not comparable
    confirmed = {s.track_id for s in res.confirmed}
    ok = np.array([tid in confirmed for tid in res.track_id]) & ~np.array(res.partial, bool)
    hf = np.array(res.frame)[ok]
    hid = np.array(res.track_id)[ok]
    huv = np.array(res.uv).reshape(-1, 2)[ok]
    tid = np.array(
        [int(r["tree_id"]) * 1000 + visit_of[(r["tree_id"], int(r["frame"]))] for r in ft]
    )
    sc = score_tracks(
        np.array([int(r["frame"]) for r in ft]),
        tid,
        np.array([[float(r["u"]), float(r["v"])] for r in ft]),
        np.array([float(r["radius_px"]) for r in ft]),
        hf,
        hid,
        huv,
    )
    visits = truth_visits(folder, fps, stop)
    return {
        "mota": sc.mota,
        "idf1": sc.idf1,
        "switches": sc.id_switches,
        "fp": sc.false_positives,
        "misses": sc.misses,
        "count": len(res.confirmed),
        "visits": visits,
        "count_err_pct": 100.0 * (len(res.confirmed) - visits) / max(visits, 1),
        "track_ms": res.timings_ms["track"],
        "motion_ms": res.timings_ms["motion"],
        "frames": res.frames_processed,
        "wall_s": wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--motion", default="none,telemetry,image,both")
    ap.add_argument("--frames", type=int, default=None)
    a = ap.parse_args()
    print(
        f"{'flight':<11} {'motion':<10} {'MOTA':>6} {'IDF1':>6} {'IDsw':>5} {'FP':>5} {'miss':>5} "
        f"{'tracks':>6} {'visits':>6} {'count err':>9} {'track ms':>8} {'motion ms':>9}"
    )
    for f in a.folders:
        for m in a.motion.split(","):
            r = run(f, m, a.frames)
            print(
                f"{f.name:<11} {m:<10} {r['mota']:>6.3f} {r['idf1']:>6.3f} {r['switches']:>5} "
                f"{r['fp']:>5} {r['misses']:>5} {r['count']:>6} {r['visits']:>6} "
                f"{r['count_err_pct']:>+8.2f}% {r['track_ms']:>8.3f} {r['motion_ms']:>9.2f}"
            )


if __name__ == "__main__":
    main()

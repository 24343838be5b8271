"""Tracking on simulated flights: MOTA, IDF1, ID switches (motmetrics, Euclidean gate at half
the canopy radius) and the count within each pass, for each motion model on the same flight in
one run, with milliseconds per frame. Identity is scored within one visit (a tree seen again
more than 2 s later, on the next pass, is a new object: merging passes is the survey's job), on
full canopies (partial crowns at the frame edge have offset centroids). The count: the flight
is cut into passes (straight flight lines by the course over ground; turns belong to none), and
in each pass the confirmed tracks with a full-canopy detection in it are counted against the
trees fully seen in it; ``count err`` is the sum over passes, ``worst`` the largest error of one
pass.

    python bench/bench_track.py SIM_DIR [SIM_DIR ...] [--motion none,telemetry,image,both]
        [--frames N] [--tracking ground_rules=false,min_seen_rate=0]

``--tracking`` overrides tracking settings (comma-separated KEY=VALUE), to compare the rules.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

from fieldcount.config import Settings, load_camera
from fieldcount.evaluate import score_tracks
from fieldcount.frames.processor import track_video
from fieldcount.geo import Camera
from fieldcount.telemetry import read_log


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def flight_segments(folder: Path, fps: float, min_s: float = 3.0, tol_deg: float = 20.0):
    """Frame -> (segment, pass) from the simulated vehicle's true course over ground
    (poses.csv). A pass is a run of at least ``min_s`` flown along the survey lines' axis (the
    dominant course, within ``tol_deg``) in one direction, gaps under 1 s bridged (gusts); a new
    pass starts where the direction flips. Segments are the passes and the stretches between
    them (turns, transits); ``pass`` is -1 outside the passes."""
    ps = rows(folder / "poses.csv")
    fr = np.array([int(r["frame"]) for r in ps])
    en = np.array([[float(r["east_m"]), float(r["north_m"])] for r in ps])
    k = max(1, int(round(fps)))  # course over +-1 s
    i = np.arange(len(en))
    d = en[np.minimum(i + k, len(en) - 1)] - en[np.maximum(i - k, 0)]
    speed = np.hypot(d[:, 0], d[:, 1]) / (2 * k / fps)
    theta = np.arctan2(d[:, 0], d[:, 1])
    w = speed > 1.0
    axis = 0.5 * np.arctan2((np.sin(2 * theta) * w).sum(), (np.cos(2 * theta) * w).sum())
    along = np.cos(theta - axis)
    sign = np.where(w & (np.abs(along) >= np.cos(np.radians(tol_deg))), np.sign(along), 0)
    edges = np.flatnonzero(np.diff(sign)) + 1
    merged: list[list] = []
    for a_, b_ in zip(np.r_[0, edges], np.r_[edges, len(sign)], strict=True):
        sg = sign[a_]
        if merged and merged[-1][2] == sg:
            merged[-1][1] = b_
        elif (
            len(merged) >= 2
            and sg != 0
            and merged[-2][2] == sg
            and merged[-1][1] - merged[-1][0] < fps
        ):  # a short interruption (a gust) between two runs of one direction
            merged.pop()
            merged[-1][1] = b_
        else:
            merged.append([a_, b_, sg])
    seg_of: dict[int, tuple[int, int]] = {}
    seg, n_pass = -1, 0
    for a_, b_, sg in merged:
        is_pass = sg != 0 and b_ - a_ >= min_s * fps
        seg += 1
        pas = n_pass if is_pass else -1
        n_pass += int(is_pass)
        seg_of.update({int(f): (seg, pas) for f in fr[a_:b_]})
    return seg_of


def run(folder: Path, motion: str, stop: int | None, overrides: dict | None = None) -> dict:
    meta = json.loads((folder / "scenario.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traj = read_log(folder / "flight.tlog")
    cam = Camera.from_config(load_camera(folder / "camera.toml"))
    st = Settings()
    trk = dataclasses.replace(st.tracking, motion=motion, **(overrides or {}))
    st = dataclasses.replace(st, tracking=trk)
    t = time.perf_counter()
    res = track_video(
        str(folder / "flight.mp4"), traj, cam, meta["video"]["start_unix_s"], st, stop=stop
    )
    wall = time.perf_counter() - t
    fps = meta["video"]["fps"]
    ft = [r for r in rows(folder / "frames_truth.csv") if stop is None or int(r["frame"]) < stop]
    seg_of = flight_segments(folder, fps)
    ft = [r for r in ft if r["full"] == "1"]  # partial crowns: centroids not comparable
    confirmed = {s.track_id for s in res.confirmed}
    ok = np.isin(res.track_id, list(confirmed)) & ~res.partial
    hf, hid, huv = res.frame[ok], res.track_id[ok], res.uv[ok]
    t_frame = np.array([int(r["frame"]) for r in ft])
    t_seg = np.array([seg_of.get(int(f), (-1, -1))[0] for f in t_frame])
    h_seg = np.array([seg_of.get(int(f), (-1, -1))[0] for f in hf])
    # identity within one segment (a pass, or a turn): a tree is a new object in each, and so
    # is a track (merging passes is the survey's job; keeping an id through a turn is no fault)
    sc = score_tracks(
        t_frame,
        np.array([int(r["tree_id"]) for r in ft]) * 1000 + t_seg,
        np.array([[float(r["u"]), float(r["v"])] for r in ft]),
        np.array([float(r["radius_px"]) for r in ft]),
        hf,
        hid * 1000 + h_seg,
        huv,
    )
    # the count within each pass: trees fully seen in it against confirmed tracks with a
    # full-canopy detection in it
    t_pass = np.array([seg_of.get(int(f), (-1, -1))[1] for f in t_frame])
    h_pass = np.array([seg_of.get(int(f), (-1, -1))[1] for f in hf])
    # (both need ``min_hits`` full views in the pass: a crown fully inside the frame for one
    # or two frames at the swath's edge is counted on the neighbouring pass, by either side)
    k_min = st.tracking.min_hits
    t_n = Counter((p_, r["tree_id"]) for p_, r in zip(t_pass.tolist(), ft, strict=True) if p_ >= 0)
    h_n = Counter((p_, t) for p_, t in zip(h_pass.tolist(), hid.tolist(), strict=True) if p_ >= 0)
    trees_in = {k for k, n in t_n.items() if n >= k_min}
    tracks_in = {k for k, n in h_n.items() if n >= k_min}
    n_pass = int(max(t_pass.max(initial=-1), h_pass.max(initial=-1))) + 1
    per_pass = [
        (sum(1 for q, _ in tracks_in if q == p_), sum(1 for q, _ in trees_in if q == p_))
        for p_ in range(n_pass)
    ]
    worst = max((abs(a - b) / max(b, 1) for a, b in per_pass), default=0.0)
    visits = len(trees_in)
    return {
        "mota": sc.mota,
        "idf1": sc.idf1,
        "switches": sc.id_switches,
        "fp": sc.false_positives,
        "misses": sc.misses,
        "count": len(tracks_in),
        "visits": visits,
        "count_err_pct": 100.0 * (len(tracks_in) - visits) / max(visits, 1),
        "worst_pass_pct": 100.0 * worst,
        "per_pass": per_pass,
        "passes": n_pass,
        "track_ms": res.timings_ms["track"],
        "motion_ms": res.timings_ms["motion"],
        "frames": res.frames_processed,
        "stats": res.track_stats,
        "wall_s": wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--motion", default="none,telemetry,image,both")
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--tracking", default="", help="KEY=VALUE,... tracking overrides")
    a = ap.parse_args()
    base = Settings().tracking
    overrides = {}
    for kv in filter(None, a.tracking.split(",")):
        k, v = kv.split("=")
        kind = type(getattr(base, k))
        overrides[k] = v.lower() in ("1", "true", "yes") if kind is bool else kind(v)
    print(
        f"{'flight':<11} {'motion':<10} {'MOTA':>6} {'IDF1':>6} {'IDsw':>5} {'FP':>5} {'miss':>5} "
        f"{'passes':>6} {'tracks':>6} {'trees':>6} {'count err':>9} {'worst':>7} "
        f"{'track ms':>8} {'motion ms':>9}  tracks/trees per pass"
    )
    for f in a.folders:
        for m in a.motion.split(","):
            r = run(f, m, a.frames, overrides)
            print(
                f"{f.name:<11} {m:<10} {r['mota']:>6.3f} {r['idf1']:>6.3f} {r['switches']:>5} "
                f"{r['fp']:>5} {r['misses']:>5} {r['passes']:>6} {r['count']:>6} "
                f"{r['visits']:>6} {r['count_err_pct']:>+8.2f}% {r['worst_pass_pct']:>6.2f}% "
                f"{r['track_ms']:>8.3f} {r['motion_ms']:>9.2f}  "
                + " ".join(f"{a_}/{b_}" for a_, b_ in r["per_pass"])
            )


if __name__ == "__main__":
    main()

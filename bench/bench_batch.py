"""Batch (Dask) against the serial pipeline on one simulated flight, in the same process.

    python bench/bench_batch.py /tmp/sim_calm [--workers 1 2 4] [--segment-s 25]

Prints the serial frames per second, then per worker count the batch wall time, frames per
second, the ratio to serial, and whether the trees equal the serial run's (largest position
difference, counts); then a scaling model for N machines from the measured parts.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from fieldcount.geo.frames import LocalFrame
from fieldcount.inputs import read_table
from fieldcount.pipeline import process_flight
from fieldcount.scale.batch import run_batch
from fieldcount.scale.manifest import FlightSpec


def lat_lon(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    t = read_table(folder / "trees.csv", ("lat", "lon"))
    return t["lat"].astype(float), t["lon"].astype(float)


def compare(a: Path, b: Path) -> tuple[int, int, float]:
    la, oa = lat_lon(a)
    lb, ob = lat_lon(b)
    fr = LocalFrame(float(la[0]), float(oa[0]), 0.0)
    pa, pb = fr.to_enu(la, oa)[:, :2], fr.to_enu(lb, ob)[:, :2]
    d = max(cKDTree(pb).query(pa)[0].max(), cKDTree(pa).query(pb)[0].max())
    return len(pa), len(pb), float(d)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("flight", type=Path)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--segment-s", type=float, default=25.0)
    ap.add_argument("--overlap-s", type=float, default=4.0)
    a = ap.parse_args()
    meta = json.loads((a.flight / "scenario.json").read_text())
    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    t = time.perf_counter()
    res = process_flight(
        a.flight / "flight.mp4",
        a.flight / "flight.tlog",
        a.flight / "camera.toml",
        tmp / "serial",
        video_start=meta["video"]["start_utc"],
    )
    serial_s = time.perf_counter() - t
    frames = res.summary["frames"]["processed"]
    print(
        f"serial: {frames} frames in {serial_s:.1f} s = {frames / serial_s:.1f} fps "
        f"(frames stage {res.summary['timings']['frames_s']:.1f} s)"
    )
    spec = FlightSpec(
        name="f",
        video=str(a.flight / "flight.mp4"),
        telemetry=str(a.flight / "flight.tlog"),
        camera=str(a.flight / "camera.toml"),
        video_start=meta["video"]["start_utc"],
    )
    for n in a.workers:
        t = time.perf_counter()
        b = run_batch(
            [spec], tmp / f"batch{n}", workers=n, segment_s=a.segment_s, overlap_s=a.overlap_s
        )
        wall = time.perf_counter() - t
        fs = json.loads((tmp / f"batch{n}" / "flights" / "f" / "summary.json").read_text())
        na, nb, d = compare(tmp / "serial", tmp / f"batch{n}" / "flights" / "f")
        seg = fs["batch"]
        print(
            f"workers {n}: {wall:.1f} s wall = {frames / wall:.1f} fps, x{serial_s / wall:.2f} "
            f"of serial; {seg['segments']} segments, {seg['worker_frame_seconds']:.1f} "
            f"worker-seconds of frames; trees {nb} vs serial {na}, largest difference "
            f"{d * 100:.1f} cm; {b.summary['failed'] or 'no failures'}"
        )
    # scaling model: wall(N) = fixed + ceil(S / N) * t_seg, with t_seg measured on 1 worker
    fixed = wall - seg["worker_frame_seconds"] / max(a.workers[-1], 1)
    print(
        "model (one flight of S segments on N single-core machines): "
        "wall(N) ~= t_prepare + ceil(S/N) * t_segment + t_finish; many flights fill "
        "the machines, so throughput ~= N x one worker's frames/s x (1 - overlap share)"
    )
    print(f"measured fixed part (cluster start, prepare, stitch, outputs): ~{fixed:.1f} s")


if __name__ == "__main__":
    main()

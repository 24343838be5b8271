"""The whole pipeline against decode-only reading of the same file, and its peak memory.

    python bench/bench_pipeline.py speed [--seconds 60]    # 1080p H.264 at ~40 Mbit/s
    python bench/bench_pipeline.py memory                  # peak RSS, 1-minute vs 10-minute flight
    python bench/bench_pipeline.py heights [--seconds 200]  # the crown-height estimate's cost, 720p

speed: simulates the calm orchard at 1920x1080 (``--seconds`` of video), re-encodes it with
Debian's ffmpeg (libx264, 40 Mbit/s, 1 s GOP, like a drone's recorder), then in one process
times (1) decoding every frame with OpenCV and nothing else, (2) ``process_flight`` on every
frame, (3) ``process_flight --stride 2``; prints frames per second and the ratios to decode-only.

heights: processes the calm orchard at its own 1280x720 and prints what the parallax heights
cost a frame: the ground corners' sums in the frame loop (``parallax`` in ``summary.json``), and
the per-track fit in the survey, timed in the same process with ``survey.parallax_height`` on
and off; then the heights' scores against the truth.

memory: simulates a 1-minute and a 10-minute flight (640x360, to keep the render short) and
runs ``fieldcount process`` on each in a child process; prints the child's peak RSS (VmHWM).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fieldcount.pipeline import process_flight
from fieldcount.sim import load_scenario, simulate
from fieldcount.video.source import VideoFile


def h264(src: Path, dst: Path, mbit: float = 40.0) -> None:
    if shutil.which("ffmpeg") is None:
        sys.exit("needs ffmpeg (apt-get install ffmpeg)")
    subprocess.run(
        [
            "ffmpeg",
            "-v",
            "error",
            "-y",
            "-i",
            str(src),
            "-c:v",
            "libx264",
            "-preset",
            "veryfast",
            "-b:v",
            f"{mbit}M",
            "-maxrate",
            f"{mbit}M",
            "-bufsize",
            f"{2 * mbit}M",
            "-g",
            "25",
            "-pix_fmt",
            "yuv420p",
            str(dst),
        ],
        check=True,
    )


def speed(seconds: float) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench_pipeline_"))
    sc = load_scenario("calm").replace(
        video={"width": 1920, "height": 1080}, flight={"max_video_s": seconds}
    )
    t = time.perf_counter()
    meta = simulate(sc, tmp / "sim")
    print(
        f"simulated {meta['video']['frames']} frames 1920x1080 in {time.perf_counter() - t:.0f} s"
    )
    video = tmp / "sim" / "flight_h264.mp4"
    h264(tmp / "sim" / "flight.mp4", video)
    mbps = video.stat().st_size * 8 / meta["video"]["duration_s"] / 1e6
    print(f"H.264 {mbps:.1f} Mbit/s, {video.stat().st_size / 1e6:.0f} MB")
    t = time.perf_counter()
    n = sum(1 for _ in VideoFile(video).frames())
    dec = n / (time.perf_counter() - t)
    print(f"decode only: {n} frames, {dec:.1f} fps")
    for stride in (1, 2):
        t = time.perf_counter()
        r = process_flight(
            video,
            tmp / "sim" / "flight.tlog",
            tmp / "sim" / "camera.toml",
            tmp / f"out{stride}",
            video_start=meta["video"]["start_utc"],
            stride=stride,
        )
        wall = time.perf_counter() - t
        fps = n / wall  # video frames covered per second of wall time
        ms = r.summary["timings"]["ms_per_frame"]
        print(
            f"process --stride {stride}: {r.summary['frames']['processed']} frames processed, "
            f"{n} covered in {wall:.1f} s = {fps:.1f} video fps, x{fps / dec:.2f} of decode-only"
            f"; ms/frame detect {ms['detect']:.1f} track {ms['track']:.2f} motion "
            f"{ms['motion']:.1f} parallax {ms['parallax']:.2f}; "
            f"{r.summary['counts']['trees']} trees"
        )


def memory() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench_memory_"))
    small = {"video": {"width": 640, "height": 360}}
    flights = {
        "1 min": load_scenario("calm").replace(**small, flight={"max_video_s": 60.0}),
        "10 min": load_scenario("calm").replace(
            **small, orchard={"rows": 48, "trees_per_row": 40}, flight={"max_video_s": 600.0}
        ),
    }
    for name, sc in flights.items():
        out = tmp / name.replace(" ", "")
        t = time.perf_counter()
        meta = simulate(sc, out)
        sim_s = time.perf_counter() - t
        args = [
            "process",
            "--video",
            str(out / "flight.mp4"),
            "--telemetry",
            str(out / "flight.tlog"),
            "--camera",
            str(out / "camera.toml"),
            "--video-start",
            meta["video"]["start_utc"],
            "--out",
            str(out / "res"),
            "--quiet",
        ]
        # the child reports its own peak, VmHWM: getrusage's ru_maxrss survives exec and would
        # carry this process's size at the fork (the simulated 10-minute flight)
        code = (
            "import sys\nfrom fieldcount.cli import cli\n"
            "try:\n    cli.main(args=sys.argv[1:], standalone_mode=False)\n"
            "finally:\n    print(next(int(x.split()[1]) for x in open('/proc/self/status')"
            " if x.startswith('VmHWM')))"
        )
        t = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-c", code, *args], check=True, capture_output=True, text=True
        )
        wall = time.perf_counter() - t
        peak = int(r.stdout.strip().splitlines()[-1])
        s = json.loads((out / "res" / "summary.json").read_text())
        print(
            f"{name}: {meta['video']['duration_s']:.0f} s of video ({meta['video']['frames']} "
            f"frames, simulated in {sim_s:.0f} s), {s['counts']['trees']} trees, processed in "
            f"{wall:.0f} s; peak RSS {peak / 1024:.0f} MB"
        )


def heights(seconds: float) -> None:
    import dataclasses

    from fieldcount.config import Settings
    from fieldcount.evaluate import evaluate
    from fieldcount.survey.trees import tracks_to_points

    tmp = Path(tempfile.mkdtemp(prefix="bench_heights_"))
    sc = load_scenario("calm").replace(flight={"max_video_s": seconds})
    meta = simulate(sc, tmp / "sim")
    r = process_flight(
        tmp / "sim" / "flight.mp4",
        tmp / "sim" / "flight.tlog",
        tmp / "sim" / "camera.toml",
        tmp / "out",
        video_start=meta["video"]["start_utc"],
    )
    tv, st = r.tracked, Settings()
    n = tv.frames_processed
    ms = r.summary["timings"]["ms_per_frame"]
    flat = dataclasses.replace(st.survey, parallax_height=False)
    times = {}
    for name, cfg in (("with heights", st.survey), ("flat", flat)):
        best = float("inf")
        for _ in range(5):
            t = time.perf_counter()
            tracks_to_points(tv, cfg)
            best = min(best, time.perf_counter() - t)
        times[name] = best
    fit_ms = 1000 * (times["with heights"] - times["flat"]) / max(n, 1)
    print(
        f"{n} frames 1280x720, {len(tv.confirmed)} tracks, "
        f"{len(tv.ground_reference or [])} ground corner tracks"
    )
    print(
        f"per frame: ground corners {ms['parallax']:.3f} ms (frame loop), per-track fit "
        f"{fit_ms:.3f} ms (survey: {1000 * times['with heights']:.0f} ms with heights, "
        f"{1000 * times['flat']:.0f} ms flat, best of 5): {ms['parallax'] + fit_ms:.3f} ms a frame"
    )
    t = evaluate(tmp / "out", tmp / "sim").trees
    print(
        f"trees {t.n_pred} of {t.n_truth}, F1 {t.f1:.3f}, position RMSE {t.rmse_m:.3f} m; crown "
        f"height RMSE {t.height_rmse_m:.3f} m (>= 2 m tall: {t.height_rmse_tall_m:.3f} m), "
        f"bias {t.height_bias_m:+.3f} m over {t.heights_scored} trees"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["speed", "memory", "heights"])
    ap.add_argument("--seconds", type=float, default=None)
    a = ap.parse_args()
    if a.what == "speed":
        speed(a.seconds or 60.0)
    elif a.what == "heights":
        heights(a.seconds or 200.0)
    else:
        memory()


if __name__ == "__main__":
    main()

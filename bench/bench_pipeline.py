"""The whole pipeline against decode-only reading of the same file, and its peak memory.

    python bench/bench_pipeline.py speed [--seconds 40] [--scenario calm] [--size 1080p|4k]
    python bench/bench_pipeline.py memory [--minutes 10] [--keep DIR]  # peak RSS, 1, 10, 60 minutes
    python bench/bench_pipeline.py heights [--seconds 200]  # the crown-height estimate's cost, 720p
    python bench/bench_pipeline.py frames [--scenario calm] [--size 1080p] [--seconds 8]
        [--detector learned|classical]

speed: simulates the calm and dense orchards at 1920x1080 and 3840x2160, and the grass one (most
of every frame green) at 1920x1080 (``--seconds`` of video each),
re-encodes each with Debian's ffmpeg (libx264, 40 and 100 Mbit/s, 1 s GOP, like a drone's
recorder), then in one child process per flight times (1) decoding every frame with the
pipeline's reader and nothing else (PyAV where installed, default threads, no colour
conversion: the decoder alone), (2) ``process_flight`` on every frame; prints frames per
second, the ratio to (1), decode-only with PyAV making every frame a whole BGR image and with
OpenCV's reader beside it, the frame loop's cost a frame by stage (``decode_wait``: the frame
loop waiting for the decoder thread) and the child's peak RSS (VmHWM).

heights: processes the calm orchard at its own 1280x720 and prints what the parallax heights
cost a frame: the ground corners' sums in the frame loop (``parallax`` in ``summary.json``), and
the per-track fit in the survey, timed in the same process with ``survey.parallax_height`` on
and off; then the heights' scores against the truth.

frames: the frame work alone, without the decoder beside it: simulates one flight (``--size``,
``--seconds``), decodes up to 150 frames (40 at 4K) into memory as the pipeline's reader gives
them (PyAV: the decoder's planes, made into BGR by the frame work), then runs
``FrameProcessor.process`` on them with one OpenCV thread, three passes, and prints the best
pass's ms a frame by stage (the pose included), for the ``--detector`` (learned, the
default, or classical) with the relief (``detection.relief``, the heights that tell a cover
crop from crowns, ``relief`` in the stages) and without it, on the same frames in the same
process.

memory: simulates 1-, 10- and 60-minute flights (640x360, to keep the render short; 10 minutes
over 48 rows of 40 trees, 60 minutes over the same orchard flown at a sixth of the speed) and
runs ``process_flight`` on each in a child process; prints the child's peak RSS (VmHWM) and
the peak while each stage ran (a sampler of its VmRSS every 50 ms). ``--keep DIR`` simulates
into DIR and reuses a flight already there.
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
from fieldcount.video.source import Decoder, VideoFile, pyav_available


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


def _process_sim(sim: Path, out: Path, video: Path | None = None):
    """``process_flight`` on a simulated flight's folder (its own video unless ``video``)."""
    meta = json.loads((sim / "scenario.json").read_text())
    return process_flight(
        video or sim / "flight.mp4",
        sim / "flight.tlog",
        sim / "camera.toml",
        out,
        video_start=meta["video"]["start_utc"],
        overwrite=True,
    )


# width, height, Mbit/s
SIZES = {"720p": (1280, 720, 20.0), "1080p": (1920, 1080, 40.0), "4k": (3840, 2160, 100.0)}


# calm and dense at both sizes; grass (most of the frame green) against calm at 1080p
RUNS = [("calm", "1080p"), ("dense", "1080p"), ("grass", "1080p"), ("calm", "4k"), ("dense", "4k")]


def _simulate_h264(name: str, size: str, seconds: float, sim: Path) -> tuple[dict, Path]:
    """Scenario ``name`` simulated at ``size`` for ``seconds`` into ``sim`` and re-encoded as a
    drone's recorder would (``SIZES``' bitrate); the simulator's own file (several GB at 4K)
    removed. Returns the flight's metadata and the H.264 file."""
    w, h, mbit = SIZES[size]
    sc = load_scenario(name).replace(
        video={"width": w, "height": h}, flight={"max_video_s": seconds}
    )
    meta = simulate(sc, sim)
    video = sim / "flight_h264.mp4"
    h264(sim / "flight.mp4", video, mbit)
    (sim / "flight.mp4").unlink()
    return meta, video


def speed(seconds: float, runs: list[tuple[str, str]]) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench_pipeline_"))
    for name, size in runs:
        w, h, _ = SIZES[size]
        sim = tmp / f"{name}_{size}"
        t = time.perf_counter()
        meta, video = _simulate_h264(name, size, seconds, sim)
        sim_s = time.perf_counter() - t
        mbps = video.stat().st_size * 8 / meta["video"]["duration_s"] / 1e6
        # decode-only and process in one child process, its peak memory its own
        r = subprocess.run(
            [sys.executable, __file__, "_one", str(sim)],
            check=True,
            capture_output=True,
            text=True,
        )
        f = json.loads(r.stdout.strip().splitlines()[-1])
        ms = f["ms_per_frame"]
        print(
            f"{name} {w}x{h} H.264 {mbps:.0f} Mbit/s, {f['frames']} frames (simulated in "
            f"{sim_s:.0f} s): decode only ({f['decoder']}) {f['decode_fps']:.1f} fps, process "
            f"{f['process_fps']:.1f} fps = x{f['process_fps'] / f['decode_fps']:.2f}; "
            f"{f['trees']} trees; peak RSS {f['peak_mb']:.0f} MB"
        )
        beside = [f"OpenCV's reader {f['opencv_fps']:.1f} fps"]
        if f["decode_bgr_fps"]:
            beside.insert(0, f"PyAV to whole BGR frames {f['decode_bgr_fps']:.1f} fps")
        print("   decode only, beside it: " + ", ".join(beside))
        print(
            "   ms a frame: "
            + ", ".join(f"{k} {v:.2f}" for k, v in ms.items())
            + f"; outside the frame loop {f['rest_s']:.1f} s (the frame loop alone: "
            + f"x{f['loop_fps'] / f['decode_fps']:.2f} of decode-only)"
        )
        shutil.rmtree(sim)


def _decode_fps(video: Path, decoder: Decoder, whole: bool) -> tuple[int, float]:
    """Frames and frames a second of reading every frame of ``video`` with ``decoder``;
    ``whole``: each made into a whole BGR image (OpenCV's reader always does)."""
    t = time.perf_counter()
    n = 0
    for _, _, frame in VideoFile(video, decoder=decoder).decoded():
        if whole:
            frame.bgr()
        n += 1
    return n, n / (time.perf_counter() - t)


def _one(sim: Path) -> None:
    """Child of ``speed``: decode-only, then ``process_flight``, on one flight; one JSON line."""
    video = sim / "flight_h264.mp4"
    # the pipeline's reader decoding every frame and nothing else (PyAV: no colour conversion)
    n, dec = _decode_fps(video, "auto", whole=False)
    # beside it: every frame made whole in BGR by PyAV, and OpenCV's reader (its BGR frames)
    _, dec_bgr = _decode_fps(video, "pyav", whole=True) if pyav_available() else (n, 0.0)
    _, dec_cv = _decode_fps(video, "opencv", whole=True)
    t = time.perf_counter()
    r = _process_sim(sim, sim / "out", video)
    wall = time.perf_counter() - t
    status = Path("/proc/self/status").read_text().splitlines()
    peak = next(int(x.split()[1]) for x in status if x.startswith("VmHWM"))
    tm = r.summary["timings"]
    print(
        json.dumps(
            {
                "frames": n,
                "decoder": "pyav" if pyav_available() else "opencv",
                "decode_fps": dec,
                "decode_bgr_fps": dec_bgr,
                "opencv_fps": dec_cv,
                "process_fps": n / wall,
                "ms_per_frame": tm["ms_per_frame"],
                "rest_s": wall - tm["frames_s"],
                "loop_fps": n / tm["frames_s"],
                "trees": r.summary["counts"]["trees"],
                "peak_mb": peak / 1024,
            }
        )
    )


def memory(minutes: list[float], keep: Path | None = None) -> None:
    tmp = keep or Path(tempfile.mkdtemp(prefix="bench_memory_"))
    small = {"video": {"width": 640, "height": 360}}
    flights = {}
    for m in minutes:
        # 10 minutes: 48 rows of 40 trees; longer: the same orchard flown slower (the
        # simulator's ground texture caps the area at this height), so frames and
        # observations grow with the flight, trees and area do not
        sc = load_scenario("calm").replace(**small, flight={"max_video_s": 60.0 * m})
        if m > 1:
            speed = sc.flight.speed_mps * min(1.0, 10.0 / m)
            sc = sc.replace(orchard={"rows": 48, "trees_per_row": 40}, flight={"speed_mps": speed})
        flights[f"{m:g}min"] = sc
    for name, sc in flights.items():
        out = tmp / name
        t = time.perf_counter()
        if not (out / "scenario.json").exists():  # --keep: a flight simulated before is reused
            simulate(sc, out)
        sim_s = time.perf_counter() - t
        meta = json.loads((out / "scenario.json").read_text())
        # in a child process: its peak is its own (this one holds the simulated flight)
        r = subprocess.run(
            [sys.executable, __file__, "_stages", str(out)],
            check=True,
            capture_output=True,
            text=True,
        )
        f = json.loads(r.stdout.strip().splitlines()[-1])
        print(
            f"{name}: {meta['video']['duration_s']:.0f} s of video ({meta['video']['frames']} "
            f"frames, simulated in {sim_s:.0f} s), {f['detections']} observations, "
            f"{f['trees']} trees, processed in {f['wall_s']:.0f} s; peak RSS {f['peak_mb']} MB"
        )
        print("   peak by stage (MB): " + ", ".join(f"{k} {v}" for k, v in f["stages_mb"].items()))


# the stages of process_flight the memory bench tells apart (pipeline's own names)
STAGES = [
    ("prepare_flight", "log"),
    ("track_flight", "frame loop"),
    ("build_inventory", "survey"),
    ("write_tracks_csv", "tracks.csv"),
    ("write_coverage", "coverage"),
    ("write_results", "analytics"),
]


def _stages(sim: Path) -> None:
    """Child of ``memory``: ``process_flight`` on one flight with a sampler of this process's
    VmRSS every 50 ms; the peak while each stage ran; the VmHWM; one JSON line."""
    import threading

    import fieldcount.pipeline as pipeline

    def rss_kb(key: str = "VmRSS") -> int:
        status = Path("/proc/self/status").read_text().splitlines()
        return next(int(x.split()[1]) for x in status if x.startswith(key))

    stage, peaks = ["start"], {}

    def sample() -> None:
        while True:
            s, v = stage[0], rss_kb()
            peaks[s] = max(peaks.get(s, 0), v)
            time.sleep(0.05)

    threading.Thread(target=sample, daemon=True).start()
    for fn, label in STAGES:
        original = getattr(pipeline, fn)

        def timed(*a, _f=original, _label=label, **k):
            stage[0] = _label
            try:
                return _f(*a, **k)
            finally:
                peaks[_label] = max(peaks.get(_label, 0), rss_kb())
                stage[0] = "between"

        setattr(pipeline, fn, timed)
    t = time.perf_counter()
    r = _process_sim(sim, sim / "res")  # process_flight finds the wrapped stages in pipeline
    wall = time.perf_counter() - t
    order = ["start"] + [label for _, label in STAGES]
    print(
        json.dumps(
            {
                "wall_s": wall,
                "trees": r.summary["counts"]["trees"],
                "detections": r.summary["frames"]["detections"],
                "peak_mb": round(rss_kb("VmHWM") / 1024),
                "stages_mb": {k: round(peaks[k] / 1024) for k in order if k in peaks},
            }
        )
    )


def heights(seconds: float) -> None:
    import dataclasses

    from fieldcount.config import Settings
    from fieldcount.evaluate import evaluate
    from fieldcount.survey.trees import tracks_to_points

    tmp = Path(tempfile.mkdtemp(prefix="bench_heights_"))
    sc = load_scenario("calm").replace(flight={"max_video_s": seconds})
    simulate(sc, tmp / "sim")
    r = _process_sim(tmp / "sim", tmp / "out")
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


def frames(name: str, size: str, seconds: float, detector: str = "learned") -> None:
    import dataclasses

    import cv2

    from fieldcount.config import Settings
    from fieldcount.pipeline import prepare_flight

    w, h, _ = SIZES[size]
    tmp = Path(tempfile.mkdtemp(prefix="bench_frames_"))
    sim = tmp / "sim"
    meta, video = _simulate_h264(name, size, seconds, sim)
    prep = prepare_flight(
        video, sim / "flight.tlog", sim / "camera.toml", video_start=meta["video"]["start_utc"]
    )
    n_max = 40 if size == "4k" else 150
    first = min(100, max(prep.info.frame_count - n_max, 0))
    # the frames as the pipeline's reader gives them (PyAV: not yet made into BGR); the
    # first ones read and dropped, so that the reading starts at frame 0 as the pipeline's does
    decoded = [f for f in VideoFile(video).decoded(stop=first + n_max) if f[0] >= first]
    cv2.setNumThreads(1)
    st = Settings()
    on = dataclasses.replace(st.detection, backend=detector, relief=True)
    variants = [
        (f"{detector}, relief on", dataclasses.replace(st, detection=on)),
        (
            f"{detector}, relief off",
            dataclasses.replace(st, detection=dataclasses.replace(on, relief=False)),
        ),
    ]
    print(f"{name} {w}x{h}, {len(decoded)} frames decoded first, one OpenCV thread, best of 3:")
    for label, settings in variants:
        best = _frame_loop(prep, decoded, settings)
        print(
            f"   {label}, ms a frame: " + ", ".join(f"{k} {1000 * v:.2f}" for k, v in best.items())
        )
    shutil.rmtree(tmp)


def _frame_loop(prep, decoded, st) -> dict[str, float]:
    """The best of three passes of ``FrameProcessor.process`` over ``decoded``: seconds a
    frame, in all and by stage."""
    import numpy as np

    from fieldcount.frames.processor import FrameProcessor

    best: dict[str, float] = {}
    for _ in range(3):
        fp = FrameProcessor(
            prep.camera, prep.info.fps, prep.trajectory.frame, st, prep.info.frame_count
        )
        t_pose = 0.0
        t0 = time.perf_counter()
        for k, t_s, frame in decoded:
            t_utc = prep.sync.video_start_utc + t_s
            t = time.perf_counter()
            poses = prep.trajectory.poses_at(np.array([t_utc]), st.geolocation.max_pose_gap_s)
            t_pose += time.perf_counter() - t
            fp.process(k, t_utc, frame.uncached(), poses)
        n = len(decoded)
        run = {
            "total": (time.perf_counter() - t0) / n,
            "pose": t_pose / n,
            "motion": fp.t_mot / n,
            "detect": fp.t_det / n,
            "geotag": fp.t_geo / n,
            "track": fp.t_trk / n,
            "parallax": fp.t_par / n,
            "relief": fp.t_rel / n,
        }
        if not best or run["total"] < best["total"]:
            best = run
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["speed", "memory", "heights", "frames", "_one", "_stages"])
    ap.add_argument("sim", nargs="?", type=Path, help="(_one: the flight's folder)")
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--scenario", action="append", default=None, help="speed: calm, dense")
    ap.add_argument("--minutes", type=float, action="append", default=None, help="memory")
    ap.add_argument("--size", action="append", default=None, choices=sorted(SIZES))
    ap.add_argument("--keep", type=Path, default=None, help="memory: simulate into (and reuse)")
    ap.add_argument("--detector", default="learned", choices=["learned", "classical"])
    a = ap.parse_args()
    if a.what == "speed":
        if a.scenario or a.size:
            runs = [(n, z) for n in a.scenario or ["calm"] for z in a.size or ["1080p"]]
        else:
            runs = RUNS
        speed(a.seconds or 40.0, runs)
    elif a.what == "_one":
        _one(a.sim)
    elif a.what == "_stages":
        _stages(a.sim)
    elif a.what == "frames":
        frames((a.scenario or ["calm"])[0], (a.size or ["1080p"])[0], a.seconds or 8.0, a.detector)
    elif a.what == "heights":
        heights(a.seconds or 200.0)
    else:
        memory(a.minutes or [1.0, 10.0, 60.0], a.keep)


if __name__ == "__main__":
    main()

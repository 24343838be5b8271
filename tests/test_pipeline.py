"""Post-flight processing end to end on simulated flights, scored with evaluate."""

import dataclasses
import json

import numpy as np
import pytest
from builders import process_args, read_csv, tlog_until, tlog_without
from click.testing import CliRunner

from fieldcount import pipeline
from fieldcount.cli import cli
from fieldcount.evaluate import evaluate
from fieldcount.pipeline import process_flight
from fieldcount.video import source


def test_tiny_flight_end_to_end(tiny_flight, tmp_path, monkeypatch):
    out, meta = tiny_flight
    probes, real = [], source.probe_video

    def probe(path):
        probes.append(path)
        return real(path)

    # the video is probed once (a 4K probe decodes a frame: 0.7 s), not again by the reader
    monkeypatch.setattr(pipeline, "probe_video", probe)
    monkeypatch.setattr(source, "probe_video", probe)
    res = process_flight(
        out / "flight.mp4",
        out / "flight.tlog",
        out / "camera.toml",
        tmp_path,
        video_start=meta["video"]["start_utc"],
    )
    for name in [
        "trees.csv",
        "trees.geojson",
        "tracks.csv",
        "track_summary.csv",
        "footprints.geojson",
        "flight_path.geojson",
        "summary.json",
    ]:
        assert (tmp_path / name).exists(), name
    assert not list(tmp_path.glob(".*.part"))
    assert len(probes) == 1
    gj = json.loads((tmp_path / "trees.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and "crs" not in gj
    assert len(gj["features"]) == res.inventory.count
    props = gj["features"][0]["properties"]
    assert {"id", "diameter_m", "size_class", "observations"} <= set(props)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["counts"]["trees"] == res.inventory.count
    assert s["frames"]["processed"] == meta["video"]["frames"]
    assert s["area_covered_ha"] > 0
    assert set(s["tracking"]) == {"reidentified", "crown_pieces", "intermittent"}
    assert all(isinstance(v, int) and v >= 0 for v in s["tracking"].values())
    ev = evaluate(tmp_path, out)
    # a few seconds of one pass: every tree fully seen is found, in its place (the crowns
    # stand 1-4 m up and a crown seen over part of one pass has a weak parallax: some are
    # placed on the height the flight's other crowns of their size have)
    assert ev.trees.recall >= 0.95 and ev.trees.precision >= 0.95
    assert ev.trees.rmse_m < 0.25
    rows = read_csv(tmp_path / "tracks.csv")
    assert {"frame", "time_utc", "track_id", "tree_id", "u", "v", "lat", "lon"} <= set(rows[0])
    # the GeoPackage and the KML read back with pyogrio, the same trees as the GeoJSON
    import pyogrio
    from pyogrio.raw import read

    layers = dict(pyogrio.list_layers(tmp_path / "results.gpkg").tolist())
    assert {"trees", "footprints", "flight_path"} <= set(layers)
    meta, _, geom, fields = read(tmp_path / "results.gpkg", layer="trees")
    assert len(geom) == res.inventory.count and meta["crs"] == "EPSG:4326"
    assert list(meta["fields"])[:4] == ["id", "diameter_m", "size_class", "observations"]
    kml = dict(pyogrio.list_layers(tmp_path / "results.kml").tolist())
    assert "trees" in kml
    assert len(read(tmp_path / "results.kml", layer="trees")[2]) == res.inventory.count
    assert "results.gpkg" in s["outputs"] and not s["output_notes"]


def test_demo_flight_scores(demo_results):
    res, out, _ = demo_results
    ev = evaluate(res, out)
    assert ev.trees.f1 >= 0.99
    assert abs(ev.trees.count_error_pct) <= 4.0  # one tree of 28 at most
    assert ev.trees.rmse_m <= 0.12 and ev.trees.diameter_mae_m <= 0.1
    assert ev.tracks.mota >= 0.95 and ev.tracks.idf1 >= 0.95
    # crowns stand at 1-4 m: each tree's crown height from its parallax
    assert ev.trees.heights_scored >= 0.9 * ev.trees.tp
    assert ev.trees.height_rmse_m <= 0.3


def test_demo_flight_heights_and_height_map(demo_results):
    import rasterio

    res, out, _ = demo_results
    trees = read_csv(res / "trees.csv")
    h = np.array([float(t["crown_height_m"]) for t in trees if t["crown_height_m"]])
    sd = np.array([float(t["crown_height_sd_m"]) for t in trees if t["crown_height_sd_m"]])
    assert len(h) == len(sd) >= 0.9 * len(trees)
    assert (sd > 0).all() and (h > 0.4).all()
    gj = json.loads((res / "trees.geojson").read_text())
    assert all("crown_height_m" in f["properties"] for f in gj["features"])
    with rasterio.open(res / "canopy_height.tif") as src:
        band = src.read(1)
        assert src.nodata == -9999 and src.descriptions[0] == "crown_height_m"
        seen = band[band != src.nodata]
    # the surveyed ground is 0, the crowns at their heights, nothing above the tallest tree
    assert (seen == 0).mean() > 0.5 and seen.max() == pytest.approx(h.max(), abs=0.01)


def test_process_command_contract(tiny_flight, tmp_path):
    out, meta = tiny_flight
    r = CliRunner().invoke(
        cli,
        process_args(out, meta, tmp_path / "r", "--quiet", "--frames", "0:50"),
    )
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["frames"]["processed"] == 50


def test_process_without_sync_is_one_line(tiny_flight, tmp_path):
    out, _ = tiny_flight
    r = CliRunner().invoke(
        cli,
        [
            "process",
            "--video",
            str(out / "flight.mp4"),
            "--telemetry",
            str(out / "flight.tlog"),
            "--camera",
            str(out / "camera.toml"),
            "--out",
            str(tmp_path / "r"),
        ],
    )
    assert r.exit_code == 1 and "no video sync" in r.output and r.output.count("\n") == 1


def _scored_scenario(scenario_flight, name: str, results):
    """A shipped scenario's flight processed into ``results`` and scored: its tree scores."""
    out, meta = scenario_flight(name)
    process_flight(
        out / "flight.mp4",
        out / "flight.tlog",
        out / "camera.toml",
        results,
        video_start=meta["video"]["start_utc"],
    )
    return evaluate(results, out).trees


@pytest.mark.slow
def test_calm_scenario_scores(scenario_flight, tmp_path):
    ev = _scored_scenario(scenario_flight, "calm", tmp_path)
    assert ev.f1 >= 0.99 and ev.rmse_m <= 0.12


@pytest.mark.slow
def test_high_scenario_heights(scenario_flight, tmp_path):
    """At 100 m above ground the corners' tracking window is 6 m of ground: the corners whose
    window held a small crown read the ground 0.4 m high beside every crown (crown heights
    0.40 m RMSE on this flight, bias -0.39 m, before the window was kept off them; 0.09 m
    after)."""
    ev = _scored_scenario(scenario_flight, "high", tmp_path)
    assert ev.f1 >= 0.98 and ev.height_rmse_tall_m <= 0.3 and abs(ev.height_bias_m) <= 0.2


def test_video_longer_than_the_log_skips_and_counts(tiny_flight, tmp_path):
    out, meta = tiny_flight
    cut = tmp_path / "short.tlog"
    # keep the records received before the middle of the video: later frames have no pose
    video_mid = meta["video"]["start_unix_s"] + meta["video"]["duration_s"] / 2
    cut.write_bytes(tlog_until((out / "flight.tlog").read_bytes(), video_mid))
    res = process_flight(
        out / "flight.mp4",
        cut,
        out / "camera.toml",
        tmp_path / "r",
        video_start=meta["video"]["start_utc"],
        allow_partial=True,  # under half the frames have a pose: refused without it
    )
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    skipped = s["frames"]["skipped"]["no_pose"]
    assert skipped > 0.2 * meta["video"]["frames"]
    assert s["frames"]["processed"] + skipped == meta["video"]["frames"]
    assert res.inventory.count > 0  # what was covered is still counted
    assert s["time_overlap"]["share"] < 0.5
    assert s["health"]["verdict"] == "needs_look" and "had a pose" in s["health"]["problems"][0]


def test_video_and_log_without_overlap_is_refused(tiny_flight, tmp_path):
    """A start an hour off: one line naming both time ranges, nothing written."""
    out, meta = tiny_flight
    from fieldcount.errors import SyncError
    from fieldcount.timeutil import format_utc

    wrong = format_utc(meta["video"]["start_unix_s"] + 3600.0)
    with pytest.raises(SyncError) as e:
        process_flight(
            out / "flight.mp4",
            out / "flight.tlog",
            out / "camera.toml",
            tmp_path / "r",
            video_start=wrong,
        )
    msg = str(e.value)
    assert "0 of" in msg and "log 2026" in msg and "no overlap at all" in msg
    assert "\n" not in msg and not (tmp_path / "r").exists()
    assert not any(p.name.startswith(".r.") for p in tmp_path.iterdir())  # no staging left


def test_log_ending_before_the_video_gives_an_empty_result(tiny_flight, tmp_path):
    out, meta = tiny_flight
    early = tlog_until((out / "flight.tlog").read_bytes(), meta["video"]["start_unix_s"] - 5)
    (tmp_path / "early.tlog").write_bytes(early)
    res = process_flight(
        out / "flight.mp4",
        tmp_path / "early.tlog",
        out / "camera.toml",
        tmp_path / "r",
        video_start=meta["video"]["start_utc"],
        allow_partial=True,
    )
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert res.inventory.count == 0 and s["counts"]["trees"] == 0
    assert s["frames"]["skipped"]["no_pose"] == meta["video"]["frames"]
    assert s["output_notes"] and (tmp_path / "r" / "trees.geojson").exists()
    assert not s["analytics"]["planting_grid"]["found"] and s["analytics"]["missing_trees"] == 0


def test_telemetry_gap_in_the_middle_skips_and_counts(demo_flight, demo_results, tmp_path):
    out, meta = demo_flight
    t_mid = meta["video"]["start_unix_s"] + meta["video"]["duration_s"] / 2
    gap = tlog_without((out / "flight.tlog").read_bytes(), t_mid - 5.0, t_mid + 5.0)
    (tmp_path / "gap.tlog").write_bytes(gap)
    res = process_flight(
        out / "flight.mp4",
        tmp_path / "gap.tlog",
        out / "camera.toml",
        tmp_path / "r",
        video_start=meta["video"]["start_utc"],
    )
    s = res.summary
    fps = meta["video"]["fps"]
    # the frames of the 10 s gap (less the interpolation allowed at its edges) have no pose
    assert 8.0 * fps <= s["frames"]["skipped"]["no_pose"] <= 10.5 * fps
    assert s["frames"]["processed"] + s["frames"]["skipped"]["no_pose"] == meta["video"]["frames"]
    full = json.loads((demo_results[0] / "summary.json").read_text())
    assert 0 < s["counts"]["trees"] <= full["counts"]["trees"]
    ev = evaluate(tmp_path / "r", out)
    assert ev.trees.precision >= 0.95  # what it did geotag is right


def test_annotated_video(tiny_flight, tmp_path):
    import cv2

    out, meta = tiny_flight
    av = tmp_path / "annotated.mp4"
    r = CliRunner().invoke(
        cli,
        process_args(
            out, meta, tmp_path / "r", "--quiet", "--annotated-video", str(av), "--stride", "2"
        ),
    )
    assert r.exit_code == 0, r.output
    cap = cv2.VideoCapture(str(av))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    assert n == len(range(0, meta["video"]["frames"], 2))
    cap.set(cv2.CAP_PROP_POS_FRAMES, n - 1)
    ok, last = cap.read()
    assert ok and last.shape[:2] == (meta["video"]["height"], meta["video"]["width"])
    src = cv2.VideoCapture(str(out / "flight.mp4"))
    src.set(cv2.CAP_PROP_POS_FRAMES, 2 * (n - 1))
    ok, orig = src.read()
    diff = cv2.absdiff(last, orig).max(axis=2)
    assert (diff > 60).mean() > 0.005  # circles, labels, the map inset were drawn
    assert not list(tmp_path.glob(".*part*"))


def test_interrupted_run_leaves_the_old_outputs_whole(demo_flight, demo_results, tmp_path):
    import shutil
    import signal
    import subprocess
    import sys
    import time

    out, meta = demo_flight
    res = tmp_path / "r"
    shutil.copytree(demo_results[0], res)
    before = {p.name: p.read_bytes() for p in res.iterdir()}
    cmd = [
        sys.executable,
        "-m",
        "fieldcount",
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
        str(res),
        "--overwrite",
        "--quiet",
        "--annotated-video",
        str(res / "annotated.mp4"),
    ]

    def sigint_default() -> None:
        # a runner started in the background by a non-interactive shell (``.ci/run &``) hands
        # its children SIGINT ignored, and Python then never raises KeyboardInterrupt
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    p = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=sigint_default,
    )
    # into the frames: the staging folder is made once the inputs passed their checks, and
    # the annotated video is written there frame by frame (a fixed wait was too short or too
    # long on a loaded machine)
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and p.poll() is None:
        if any(q.stat().st_size > 0 for q in tmp_path.glob(".r.staging-*/**/*annotated*")):
            break
        time.sleep(0.05)
    assert p.poll() is None, "the run ended before it could be interrupted"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err
    after = {q.name: q.read_bytes() for q in res.iterdir()}
    assert after == before  # nothing half-written, nothing lost


def test_corrupted_stretch_of_video_is_skipped_and_counted(tiny_flight, tmp_path):
    import numpy as np

    out, meta = tiny_flight
    data = bytearray((out / "flight.mp4").read_bytes())
    start = data.find(b"mdat") + int(0.45 * (len(data) - data.find(b"mdat")))
    n = len(data) // 12
    data[start : start + n] = np.random.default_rng(0).integers(0, 256, n, np.uint8).tobytes()
    (tmp_path / "damaged.mp4").write_bytes(bytes(data))
    res = process_flight(
        tmp_path / "damaged.mp4",
        out / "flight.tlog",
        out / "camera.toml",
        tmp_path / "r",
        video_start=meta["video"]["start_utc"],
    )
    s = res.summary
    bad = s["frames"]["skipped"].get("undecodable", 0)
    assert bad > 0
    assert s["frames"]["processed"] + bad == meta["video"]["frames"]
    assert s["counts"]["trees"] > 0  # the frames on either side were used


def test_freed_memory_goes_back_to_the_system():
    """Many small objects made and freed (a stage's transient peak): on glibc the resident size
    comes back down once the stage's memory is released."""
    import sys

    from fieldcount.pipeline import release_freed_memory

    if not sys.platform.startswith("linux") or not release_freed_memory():
        pytest.skip("malloc_trim is glibc's")

    def rss_kb() -> int:
        return next(int(x.split()[1]) for x in open("/proc/self/status") if x.startswith("VmRSS"))

    release_freed_memory()
    before = rss_kb()
    # ~100 MB of 1 kB blocks (malloc's heap, not Python's own arenas, which are unmapped)
    junk = [bytes(1000) + bytes([i % 256]) for i in range(100_000)]
    keep = junk[-1]  # the last block stays live: the heap's top cannot simply shrink
    del junk
    held = rss_kb()
    assert held - before > 50_000  # freed, but still the process's
    release_freed_memory()
    assert rss_kb() - before < 0.2 * (held - before)
    assert keep


def test_the_outputs_need_only_the_logs_facts(tiny_flight, tmp_path):
    # process_flight lets the log's samples go once the frames have their poses: every file
    # finish_flight writes is the same without them
    out, meta = tiny_flight
    prep = pipeline.prepare_flight(
        out / "flight.mp4",
        out / "flight.tlog",
        out / "camera.toml",
        video_start=meta["video"]["start_utc"],
    )
    lean = prep.for_outputs()
    traj, facts = prep.trajectory, lean.trajectory
    assert len(traj.t_att) > 2 and len(facts.t_att) == len(facts.pos_enu) == 2
    assert (facts.t_start, facts.t_end, facts.home) == (traj.t_start, traj.t_end, traj.home)
    np.testing.assert_array_equal(facts.h_acc_m, traj.h_acc_m)
    tv = pipeline.track_flight(prep)
    sums = []
    for name, p in (("full", prep), ("facts", lean)):
        pipeline.finish_flight(p, tv, tmp_path / name)
        s = json.loads((tmp_path / name / "summary.json").read_text())
        s.pop("timings")
        sums.append(s)
    assert sums[0] == sums[1]
    for f in ("trees.csv", "tracks.csv", "flight_path.geojson", "coverage.geojson"):
        assert (tmp_path / "full" / f).read_bytes() == (tmp_path / "facts" / f).read_bytes(), f


@pytest.fixture(scope="module")
def slope_flight(tmp_path_factory):
    """The demo orchard on ground rising 10 % with hills a metre high (a DEM beside it)."""
    from fieldcount.sim import load_scenario, simulate

    sc = load_scenario("demo").replace(
        terrain={"slope_percent": [10.0, 10.0], "undulation_m": [1.0, 1.0]},
        video={"width": 640, "height": 360},
    )
    out = tmp_path_factory.mktemp("slope_flight")
    return out, simulate(sc, out)


def test_a_flight_over_a_slope(slope_flight, tmp_path, monkeypatch):
    """The ground under the trees is metres off the home altitude's plane: each crown's height
    is measured against the ground beside it, so the trees stand at their heights; against
    the whole view's ground (as before) a slope reads as height (the test can fail)."""
    from builders import process_sim

    import fieldcount.geo.parallax as par

    out, meta = slope_flight
    assert meta["terrain"]["highest_m"] - meta["terrain"]["lowest_m"] > 5.0
    process_sim(out, meta, tmp_path / "local")
    ev = evaluate(tmp_path / "local", out).trees
    assert ev.f1 >= 0.98 and abs(ev.count_error_pct) <= 4.0 and ev.rmse_m <= 0.12
    assert ev.heights_scored >= 0.9 * ev.tp and ev.height_rmse_m <= 0.3
    whole = par.GroundReference.at
    monkeypatch.setattr(par.GroundReference, "at", lambda self, f, la, xy=None: whole(self, f, la))
    process_sim(out, meta, tmp_path / "whole")
    assert evaluate(tmp_path / "whole", out).trees.height_rmse_m > ev.height_rmse_m + 0.1


def test_a_dem_is_the_ground_the_frames_are_geotagged_on(slope_flight, tmp_path):
    out, meta = slope_flight
    r = CliRunner().invoke(
        cli, process_args(out, meta, tmp_path / "r", "--quiet", "--dem", str(out / "dem.tif"))
    )
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["settings"]["geolocation"]["ground"] == "dem"
    assert s["frames"]["off_ground_model"] == 0
    ev = evaluate(tmp_path / "r", out).trees
    assert ev.f1 >= 0.98 and ev.rmse_m <= 0.12 and ev.height_rmse_m <= 0.3
    missing = tmp_path / "nowhere.tif"
    r = CliRunner().invoke(
        cli, process_args(out, meta, tmp_path / "m", "--quiet", "--dem", str(missing))
    )
    assert r.exit_code == 1 and str(missing) in r.output and r.output.count("\n") == 1


def test_a_flight_without_relief_counts_its_crowns(tmp_path):
    """Crowns painted on the ground (as a renderer that drapes an orthomosaic over flat
    ground draws them): no crown stands up, so the ground-level filter stands aside, counts
    every crown and says why, rather than dropping them all as ground-level green (it kept 23
    of 142 on such a calm flight before)."""
    from builders import process_sim

    from fieldcount.sim import load_scenario, simulate

    sc = load_scenario("demo")
    flat = {f"{c}_height_m": [0.0, 0.0] for c in ("small", "young", "large")}
    sc = sc.replace(
        orchard={"sizes": {**dataclasses.asdict(sc.orchard.sizes), **flat}},
        video={"width": 640, "height": 360},
        flight={"max_video_s": 24.0},  # the first pass: enough trees to judge by
    )
    out = tmp_path / "flight"
    meta = simulate(sc, out)
    res = process_sim(out, meta, tmp_path / "r")
    ev = evaluate(tmp_path / "r", out).trees
    assert ev.f1 >= 0.95 and abs(ev.count_error_pct) <= 4.0
    s = res.summary
    assert s["survey"]["ground_level_filter"] == "stood_aside"
    assert s["survey"]["low_green_dropped"] == 0
    assert s["health"]["verdict"] == "needs_look"

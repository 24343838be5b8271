"""``simulate(scenario, out_dir)``: a whole synthetic flight with its ground truth.

Writes into ``out_dir``: ``flight.mp4`` (frames from the true pose), ``flight.tlog`` (reported
states on the vehicle clock, receive times with link latency), ``camera.toml``,
``scenario.toml`` and ``scenario.json`` (video start in UTC and boot ms, seed, parameters,
figures), and the truth: ``truth.csv``/``truth.geojson`` (trees), ``gaps.csv``/``gaps.geojson``
(missing trees at their lattice places), ``frames_truth.csv`` (every visible tree per frame),
``poses.csv`` (true pose per frame), and over a sloping terrain ``dem.tif`` (its heights AMSL,
UTM, 1 m cells; needs rasterio). Files are written under temporary names and renamed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .._version import __version__
from ..config import CameraConfig, load_camera, looks_like_path, to_toml
from ..errors import InputFileError, ScenarioError, VideoError
from ..geo.camera import Camera, gsd_at_centre, pixel_to_ground, world_to_pixel
from ..geo.frames import LocalFrame
from ..geo.rotation import body_to_enu
from ..outputs import atomic_output, points_feature_collection, write_csv_atomic, write_text_atomic
from ..timeutil import format_utc, parse_utc
from .draped import DrapedGround, draped_orchard, draped_texture
from .flight import ReportedStates, TrueStates, fly, plan_passes, report
from .ground import GroundTexture, render_ground
from .orchard import Orchard, make_orchard
from .render import FrameRenderer, TreeProjector
from .scenario import AppearanceConfig, Scenario, draw_look, load_scenario, scenario_path
from .terrain import FLAT, Terrain, draw_terrain
from .tlog import TlogStats, write_tlog

__all__ = ["SimulatedFlight", "simulate", "prepare", "resolve_camera"]

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class SimulatedFlight:
    """Everything about one simulated flight except the rendered pixels."""

    scenario: Scenario
    camera_config: CameraConfig
    camera: Camera
    frame: LocalFrame
    orchard: Orchard
    truth: TrueStates
    reported: ReportedStates
    boot_utc: float
    frame_t_boot_s: np.ndarray
    passes: int
    terrain: Terrain = FLAT

    @property
    def video_start_utc(self) -> float:
        return self.boot_utc + float(self.frame_t_boot_s[0])

    def frame_pose(self, k: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True camera centre(s) (…, 3) and camera-to-ENU rotation(s) (…, 3, 3) at frame k."""
        s = self.truth.at(self.frame_t_boot_s[np.atleast_1d(k)])
        R = body_to_enu(s["roll_rad"], s["pitch_rad"], s["yaw_rad"]) @ self.camera.R_body_cam
        return s["pos_enu"], R


def resolve_camera(sc: Scenario, base_dir: Path | None) -> CameraConfig:
    """The scenario's camera profile (a shipped name, or a path relative to the scenario)."""
    ref: str | Path = sc.camera
    if looks_like_path(sc.camera):
        ref = Path(sc.camera)
        if base_dir is not None and not ref.is_absolute() and (base_dir / ref).exists():
            ref = base_dir / ref
    cfg = load_camera(ref)
    v = sc.video
    if (
        v.width is not None
        and v.height is not None
        and (v.width, v.height) != (cfg.width, cfg.height)
    ):
        cam = Camera.from_config(cfg).scaled(v.width, v.height)
        cfg = dataclasses.replace(
            cfg,
            width=v.width,
            height=v.height,
            hfov_deg=None,
            fx=cam.fx,
            fy=cam.fy,
            cx=cam.cx,
            cy=cam.cy,
            name=f"{cfg.name} (resized to {v.width}x{v.height})",
        )
    return cfg


def prepare(
    sc: Scenario, base_dir: Path | None = None, ground: DrapedGround | None = None
) -> SimulatedFlight:
    """Plan the orchard, the flight and the telemetry errors of a scenario (no rendering);
    over a real photo (``ground``), its mapped trees are the orchard and the flat ground the
    terrain."""
    seeds = np.random.SeedSequence(sc.seed).spawn(8)
    rngs = [np.random.default_rng(s) for s in seeds]
    # the tenth stream draws the terrain (the ninth the look): every earlier flight unchanged
    terrain_rng = np.random.default_rng(np.random.SeedSequence(sc.seed).spawn(10)[9])
    # a photo has no relief to drape it over
    terrain = draw_terrain(sc.terrain, terrain_rng) if ground is None else FLAT
    cam_cfg = resolve_camera(sc, base_dir)
    camera = Camera.from_config(cam_cfg)
    frame = LocalFrame(sc.home_lat_deg, sc.home_lon_deg, sc.home_alt_amsl_m)
    orchard = make_orchard(sc.orchard, rngs[0]) if ground is None else draped_orchard(ground)
    across = 2.0 * sc.flight.altitude_m * math.tan(camera.hfov_rad / 2.0)
    truth = fly(
        orchard, sc.flight, across, sc.telemetry.takeoff_s, sc.telemetry.log_start_s, rngs[3]
    )
    reported = report(truth, sc.gnss, rngs[4])
    t0 = truth.survey_start_s - sc.flight.video_lead_s
    t1 = truth.survey_end_s + sc.flight.video_tail_s
    if sc.flight.max_video_s is not None:
        t1 = min(t1, t0 + sc.flight.max_video_s)
    n_frames = max(1, int(math.floor((t1 - t0) * sc.video.fps)) + 1)
    frame_t = t0 + np.arange(n_frames) / sc.video.fps
    passes = len(plan_passes(orchard, sc.flight, across))
    return SimulatedFlight(
        sc,
        cam_cfg,
        camera,
        frame,
        orchard,
        truth,
        reported,
        parse_utc(sc.telemetry.boot_utc),
        frame_t,
        passes,
        terrain,
    )


def _texture_extent(
    flight: SimulatedFlight, C: np.ndarray, R: np.ndarray
) -> tuple[float, float, float, float]:
    """The ground every frame sees (ENU m: xmin, xmax, ymin, ymax), with a margin; over a
    terrain, what the frames see of its lowest ground near them (the widest footprints)."""
    extent = _extent_on(flight, C, R, 0.0)
    if flight.terrain.flat:
        return extent
    # the lowest ground a little beyond what the frames see of the plane z = 0
    xmin, xmax, ymin, ymax = extent
    pad = 0.5 * max(xmax - xmin, ymax - ymin)
    low, _ = flight.terrain.range_m((xmin - pad, xmax + pad, ymin - pad, ymax + pad))
    return _extent_on(flight, C, R, min(low, 0.0))


def _extent_on(
    flight: SimulatedFlight, C: np.ndarray, R: np.ndarray, ground_z: float
) -> tuple[float, float, float, float]:
    cam = flight.camera
    w, h = cam.width - 1.0, cam.height - 1.0
    border = np.array(
        [[0, 0], [w / 2, 0], [w, 0], [w, h / 2], [w, h], [w / 2, h], [0, h], [0, h / 2]]
    )
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for k in range(len(C)):
        pts, ok = pixel_to_ground(border, C[k], R[k], cam, ground_z)
        if not ok.all():
            raise ScenarioError(
                f"scenario {flight.scenario.name}: frame {k} sees the horizon; lower the gusts or "
                "the mount angles"
            )
        lo = np.minimum(lo, pts[:, :2].min(axis=0))
        hi = np.maximum(hi, pts[:, :2].max(axis=0))
    margin = 2.0
    return (lo[0] - margin, hi[0] + margin, lo[1] - margin, hi[1] + margin)


def simulate(
    scenario: Scenario | str | Path,
    out_dir: str | Path,
    *,
    progress: Progress | None = None,
    render_video: bool = True,
    base_dir: Path | None = None,
    ground: DrapedGround | None = None,
) -> dict:
    """Simulate a scenario into ``out_dir``; returns the ``scenario.json`` content as a dict.

    ``base_dir`` is where a relative camera profile path of the scenario is looked up (the
    scenario file's folder when a path is given). ``ground``: fly over a real photo and its
    mapped trees instead of the scenario's orchard (see :mod:`fieldcount.sim.draped`; the
    scenario's flight, camera, telemetry and video settings hold, its orchard and look do
    not, but for the video's bitrate).

    Example:
        >>> from fieldcount.sim import load_scenario
        >>> meta = simulate(load_scenario("demo"), "demo/flight")  # doctest: +SKIP
        >>> meta["video"]["start_utc"], meta["orchard"]["trees"]  # doctest: +SKIP
        ('2026-05-01T10:00:40.000Z', 28)
    """
    if not isinstance(scenario, Scenario):
        base_dir = scenario_path(scenario).parent
        scenario = load_scenario(scenario)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputFileError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    flight = prepare(scenario, base_dir, ground)
    sc, cam = flight.scenario, flight.camera
    # the ninth stream draws the look: the first eight, and so every earlier scenario, unchanged
    seeds = np.random.SeedSequence(sc.seed).spawn(9)
    rngs = [np.random.default_rng(s) for s in seeds]
    look = draw_look(sc.appearance, rngs[8])
    n_frames = len(flight.frame_t_boot_s)
    C, R = flight.frame_pose(np.arange(n_frames))
    timings["plan_s"] = time.perf_counter() - t_start

    t = time.perf_counter()
    extent = _texture_extent(flight, C, R)
    gsd_nominal = sc.flight.altitude_m * 2.0 * math.tan(cam.hfov_rad / 2.0) / cam.width
    if ground is not None:
        _check_inside(ground, extent, sc.name)
        texture = draped_texture(ground)
    else:
        texture = render_ground(
            flight.orchard,
            sc.orchard,
            sc.sun,
            extent,
            gsd_nominal / sc.video.texture_oversample,
            rngs[2],
            look if sc.appearance != AppearanceConfig() else None,
            flight.terrain,
        )
    timings["ground_s"] = time.perf_counter() - t

    t = time.perf_counter()
    tstats = write_tlog(
        out / "flight.tlog",
        flight.reported,
        flight.truth,
        flight.frame,
        sc.home_alt_amsl_m,
        sc.telemetry,
        sc.gnss,
        sc.flight,
        flight.boot_utc,
        rngs[5],
    )
    timings["tlog_s"] = time.perf_counter() - t

    t = time.perf_counter()
    frames_rows, pose_rows, tree_frames = _render_frames(
        flight, texture, C, R, out, rngs[6], progress, render_video
    )
    codec = "mp4v"
    if render_video and look.bitrate_mbps is not None:
        codec = _reencode_h264(out / "flight.mp4", look.bitrate_mbps, sc.video.fps)
    timings["render_s"] = time.perf_counter() - t

    meta = _write_truth(flight, out, frames_rows, pose_rows, tree_frames, tstats, texture, timings)
    meta["appearance"] = look.as_dict()
    meta["terrain"] = _terrain_meta(flight, out, extent)
    meta["video"]["codec"] = codec
    write_text_atomic(out / "scenario.json", json.dumps(meta, indent=2))
    return meta


def _check_inside(
    ground: DrapedGround, extent: tuple[float, float, float, float], name: str
) -> None:
    """A ``ScenarioError`` where the frames see ground beyond the photo (its edge pixels would
    be smeared over it)."""
    west, east, south, north = ground.extent_m()
    x0, x1, y0, y1 = extent
    over = max(west - x0, x1 - east, south - y0, y1 - north)
    if over > 0:
        raise ScenarioError(
            f"scenario {name}: the frames see up to {over:.1f} m beyond the draped photo "
            f"(ENU west {west:.1f}, east {east:.1f}, south {south:.1f}, north {north:.1f} m "
            f"against the frames' {x0:.1f}, {x1:.1f}, {y0:.1f}, {y1:.1f} m): a smaller field "
            "or a lower flight"
        )


def _reencode_h264(path: Path, bitrate_mbps: float, fps: float) -> str:
    """Re-encode the video as H.264 at ``bitrate_mbps`` (a drone's own encoder and its
    blocking), where ffmpeg is installed; the frames keep their count and timing. Returns the
    codec the file has."""
    import shutil
    import subprocess

    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        return "mp4v"
    tmp = path.with_name(f".{path.stem}.h264.mp4")
    rate = f"{bitrate_mbps:.2f}M"
    cmd = [ffmpeg, "-v", "error", "-y", "-i", str(path), "-c:v", "libx264", "-preset", "veryfast"]
    cmd += ["-b:v", rate, "-maxrate", rate, "-bufsize", rate, "-r", f"{fps:g}", "-an", str(tmp)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise VideoError(
            f"{path}: ffmpeg could not re-encode it as H.264 ({p.stderr.strip()[:200]})"
        )
    tmp.replace(path)
    return "h264"


def _render_frames(
    flight: SimulatedFlight,
    texture: GroundTexture,
    C: np.ndarray,
    R: np.ndarray,
    out: Path,
    rng: np.random.Generator,
    progress: Progress | None,
    render_video: bool,
):
    sc, cam = flight.scenario, flight.camera
    vcfg = sc.video
    n = len(C)
    renderer = FrameRenderer(cam, texture, vcfg, rng) if render_video else None
    project = TreeProjector(flight.orchard, cam, flight.terrain)
    # exposure: slow log-gain drift (OU, 4 s), blurred frames at random
    a = math.exp(-1.0 / (4.0 * vcfg.fps))
    gain = np.empty(n)
    g = rng.normal(0.0, vcfg.exposure_drift)
    for k in range(n):
        g = a * g + rng.normal(0.0, vcfg.exposure_drift * math.sqrt(1 - a * a))
        gain[k] = math.exp(g)
    blurred = rng.random(n) < vcfg.blur_fraction

    with contextlib.ExitStack() as stack:
        tmp_video = stack.enter_context(atomic_output(out / "flight.mp4")) if render_video else None
        writer_q: queue.Queue = queue.Queue(maxsize=8)
        errors: list[BaseException] = []

        def writer_loop(vw: cv2.VideoWriter) -> None:
            try:
                while (item := writer_q.get()) is not None:
                    vw.write(item)
            except BaseException as exc:  # surfaced in the main thread
                errors.append(exc)
            finally:
                vw.release()

        thread = None
        if render_video:
            vw = cv2.VideoWriter(
                str(tmp_video), cv2.VideoWriter.fourcc(*"mp4v"), vcfg.fps, (cam.width, cam.height)
            )
            if not vw.isOpened():
                raise VideoError(
                    f"{out / 'flight.mp4'}: OpenCV cannot open an MP4 (mp4v) writer here"
                )
            thread = threading.Thread(target=writer_loop, args=(vw,), daemon=True)
            thread.start()

        frames_rows: list[tuple] = []
        pose_rows: list[tuple] = []
        tree_frames = np.zeros(
            (flight.orchard.n_trees, 4), dtype=np.int64
        )  # full, visible, first, last
        tree_frames[:, 2] = -1
        lat, lon, alt = flight.frame.to_geodetic(C)
        st = flight.truth.at(flight.frame_t_boot_s)
        half_exp = vcfg.blur_exposure_s / 2.0
        try:
            for k in range(n):
                t_utc = flight.boot_utc + flight.frame_t_boot_s[k]
                ft = project(C[k], R[k])
                for j in range(len(ft.tree)):
                    tid = int(ft.tree[j])
                    frames_rows.append(
                        (
                            k,
                            f"{t_utc:.6f}",
                            tid + 1,
                            round(float(ft.uv[j, 0]), 3),
                            round(float(ft.uv[j, 1]), 3),
                            round(float(ft.radius_px[j]), 2),
                            int(ft.full[j]),
                        )
                    )
                    rec = tree_frames[tid]
                    rec[0] += int(ft.full[j])
                    rec[1] += 1
                    if rec[2] < 0:
                        rec[2] = k
                    rec[3] = k
                gsd = gsd_at_centre(C[k], R[k], cam)
                pose_rows.append(
                    (
                        k,
                        f"{t_utc:.6f}",
                        round(flight.frame_t_boot_s[k] * 1000.0, 3),
                        *(round(float(v), 4) for v in C[k]),
                        f"{lat[k]:.9f}",
                        f"{lon[k]:.9f}",
                        round(float(alt[k]), 4),
                        round(float(C[k][2]), 4),
                        *(
                            round(math.degrees(float(v)), 5)
                            for v in (st["roll_rad"][k], st["pitch_rad"][k])
                        ),
                        round(math.degrees(float(st["yaw_rad"][k])) % 360.0, 5),
                        round(gsd, 5),
                        int(blurred[k]),
                        round(float(gain[k]), 4),
                    )
                )
                if renderer is not None:
                    blur = None
                    if blurred[k]:
                        blur = _image_motion(flight, C[k], R[k], flight.frame_t_boot_s[k], half_exp)
                    writer_q.put(renderer.render(C[k], R[k], gsd, float(gain[k]), blur))
                    if errors:
                        raise errors[0]
                if progress is not None:
                    progress(k + 1, n)
        finally:
            if thread is not None:
                writer_q.put(None)
                thread.join()
        if errors:
            raise VideoError(f"{out / 'flight.mp4'}: writing frames failed ({errors[0]})")
    return frames_rows, pose_rows, tree_frames


def _image_motion(
    flight: SimulatedFlight, C: np.ndarray, R: np.ndarray, t_boot: float, half: float
) -> np.ndarray:
    """Pixel motion of the image centre during an exposure of 2 * ``half`` seconds."""
    cam = flight.camera
    centre = np.array([[cam.cx, cam.cy]])
    ground, ok = pixel_to_ground(centre, C, R, cam)
    if not ok.all():
        return np.zeros(2)
    uv = []
    for dt in (-half, half):
        s = flight.truth.at([t_boot + dt])
        Rk = body_to_enu(s["roll_rad"], s["pitch_rad"], s["yaw_rad"])[0] @ cam.R_body_cam
        uv.append(world_to_pixel(ground, s["pos_enu"][0], Rk, cam)[0][0])
    return uv[1] - uv[0]


def _write_truth(
    flight: SimulatedFlight,
    out: Path,
    frames_rows: list[tuple],
    pose_rows: list[tuple],
    tree_frames: np.ndarray,
    tstats: TlogStats,
    texture: GroundTexture,
    timings: dict[str, float],
) -> dict:
    sc, o, fr = flight.scenario, flight.orchard, flight.frame
    lat, lon, _ = fr.to_geodetic(np.column_stack([o.xy_enu, np.zeros(o.n_trees)]))
    ids = np.arange(1, o.n_trees + 1)
    ground_z = flight.terrain.height_enu(o.xy_enu)  # the terrain under each tree, above home
    header = [
        "id",
        "lat",
        "lon",
        "east_m",
        "north_m",
        "diameter_m",
        "size_class",
        "row",
        "pos",
        "height_m",
        "crown_height_m",
        "ground_z_m",
        "frames_full",
        "frames_visible",
        "first_frame",
        "last_frame",
    ]
    rows = [
        (
            int(ids[i]),
            f"{lat[i]:.9f}",
            f"{lon[i]:.9f}",
            round(float(o.xy_enu[i, 0]), 4),
            round(float(o.xy_enu[i, 1]), 4),
            round(float(o.diameter_m[i]), 4),
            o.size_class[i],
            int(o.row[i]) + 1,
            int(o.pos[i]) + 1,
            round(float(o.height_m[i]), 3),
            round(float(o.crown_z_m[i]), 3),
            round(float(ground_z[i]), 3),
            *map(int, tree_frames[i]),
        )
        for i in range(o.n_trees)
    ]
    write_csv_atomic(out / "truth.csv", header, rows)
    props = [dict(zip(header[:1] + header[3:], (r[0], *r[3:]), strict=True)) for r in rows]
    write_text_atomic(
        out / "truth.geojson", json.dumps(points_feature_collection(lat, lon, props), indent=1)
    )

    glat, glon, _ = fr.to_geodetic(np.column_stack([o.gap_xy_enu, np.zeros(len(o.gap_xy_enu))]))
    gheader = ["row", "pos", "lat", "lon", "east_m", "north_m"]
    grows = [
        (
            int(o.gap_row[i]) + 1,
            int(o.gap_pos[i]) + 1,
            f"{glat[i]:.9f}",
            f"{glon[i]:.9f}",
            round(float(o.gap_xy_enu[i, 0]), 4),
            round(float(o.gap_xy_enu[i, 1]), 4),
        )
        for i in range(len(o.gap_xy_enu))
    ]
    write_csv_atomic(out / "gaps.csv", gheader, grows)
    write_text_atomic(
        out / "gaps.geojson",
        json.dumps(
            points_feature_collection(glat, glon, [{"row": r[0], "pos": r[1]} for r in grows]),
            indent=1,
        ),
    )

    write_csv_atomic(
        out / "frames_truth.csv",
        ["frame", "time_utc", "tree_id", "u", "v", "radius_px", "full"],
        frames_rows,
    )
    write_csv_atomic(
        out / "poses.csv",
        [
            "frame",
            "time_utc",
            "time_boot_ms",
            "east_m",
            "north_m",
            "up_m",
            "lat",
            "lon",
            "alt_m",
            "height_m",
            "roll_deg",
            "pitch_deg",
            "yaw_deg",
            "gsd_m",
            "blurred",
            "gain",
        ],
        pose_rows,
    )
    write_text_atomic(out / "camera.toml", to_toml_camera(flight.camera_config))
    write_text_atomic(out / "scenario.toml", sc.to_toml())

    classes = {c: int((o.size_class == c).sum()) for c in ("small", "young", "large")}
    err = flight.reported.gnss_error_enu
    in_video = (flight.truth.t_boot_s >= flight.frame_t_boot_s[0]) & (
        flight.truth.t_boot_s <= flight.frame_t_boot_s[-1]
    )
    meta = {
        "fieldcount_version": __version__,
        "scenario": sc.name,
        "seed": sc.seed,
        "home": {"lat": sc.home_lat_deg, "lon": sc.home_lon_deg, "alt_amsl_m": sc.home_alt_amsl_m},
        "video": {
            "file": "flight.mp4",
            "start_utc": format_utc(flight.video_start_utc),
            "start_unix_s": flight.video_start_utc,
            "start_boot_ms": float(flight.frame_t_boot_s[0] * 1000.0),
            "fps": sc.video.fps,
            "frames": int(len(flight.frame_t_boot_s)),
            "duration_s": float(len(flight.frame_t_boot_s) / sc.video.fps),
            "width": flight.camera.width,
            "height": flight.camera.height,
            "codec": "mp4v",
        },
        "telemetry": {
            "file": "flight.tlog",
            "boot_utc": format_utc(flight.boot_utc),
            "messages": tstats.messages,
            "lost_packets": tstats.lost,
            "link_latency_s": {
                "median": tstats.latency_median_s,
                "p99": tstats.latency_p99_s,
                "max": tstats.latency_max_s,
            },
            "gnss_error_in_video_m": {
                "max_horizontal": float(np.max(np.hypot(err[in_video, 0], err[in_video, 1]))),
                "end_horizontal": float(np.hypot(*err[in_video][-1, :2])),
                "drift_horizontal": float(
                    np.max(np.hypot(*(err[in_video, :2] - err[in_video][0, :2]).T))
                ),
            },
            "attitude_bias_deg": [
                math.degrees(float(b)) for b in flight.reported.attitude_bias_rad
            ],
        },
        "flight": {
            "passes": flight.passes,
            "survey_start_boot_s": flight.truth.survey_start_s,
            "survey_end_boot_s": flight.truth.survey_end_s,
            "log_duration_s": float(flight.truth.t_boot_s[-1] - flight.truth.t_boot_s[0]),
        },
        "truth": {
            "trees": int(o.n_trees),
            "trees_fully_seen": int((tree_frames[:, 0] > 0).sum()),
            "gaps": int(len(o.gap_xy_enu)),
            "size_classes": classes,
        },
        "texture": {
            "res_m": texture.res_m,
            "width": int(texture.levels[0].shape[1]),
            "height": int(texture.levels[0].shape[0]),
        },
        "timings_s": timings,
        "parameters": dataclasses.asdict(sc),
    }
    write_text_atomic(out / "scenario.json", json.dumps(meta, indent=2))
    return meta


# the simulated DEM's cell (m), and how far it reaches beyond the orchard (m)
DEM_CELL_M = 1.0
DEM_MARGIN_M = 20.0


def _terrain_meta(
    flight: SimulatedFlight, out: Path, extent: tuple[float, float, float, float]
) -> dict:
    """The drawn terrain for ``scenario.json``; over a sloping one, ``dem.tif`` written too
    (heights AMSL in the home's UTM zone, where rasterio is installed: ``dem`` says which),
    over what the frames see and the whole orchard."""
    terrain = flight.terrain
    low, high = terrain.range_m(extent)
    meta = {**terrain.as_dict(), "lowest_m": low, "highest_m": high, "dem": None}
    if terrain.flat:
        return meta
    try:
        import rasterio
        from rasterio.transform import Affine
    except ImportError:
        meta["dem_missing"] = "rasterio is not installed: pip install 'fieldcount[gis]'"
        return meta
    from pyproj import Transformer

    from ..geo.frames import utm_crs_for

    fr = flight.frame
    crs = utm_crs_for(fr.lat0_deg, fr.lon0_deg)
    to_utm = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    from_utm = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    xmin, xmax, ymin, ymax = extent
    o = flight.orchard
    if o.n_trees:
        lo_xy = o.outlines.reshape(-1, 2).min(axis=0) - DEM_MARGIN_M
        hi_xy = o.outlines.reshape(-1, 2).max(axis=0) + DEM_MARGIN_M
        xmin, ymin = min(xmin, lo_xy[0]), min(ymin, lo_xy[1])
        xmax, ymax = max(xmax, hi_xy[0]), max(ymax, hi_xy[1])
    lat, lon, _ = fr.to_geodetic(
        np.array([[xmin, ymin, 0.0], [xmax, ymin, 0.0], [xmax, ymax, 0.0], [xmin, ymax, 0.0]])
    )
    E, N = (np.asarray(v) for v in to_utm.transform(lon, lat))
    e0, n1 = math.floor(E.min()) - DEM_CELL_M, math.ceil(N.max()) + DEM_CELL_M
    w = int(math.ceil((E.max() + DEM_CELL_M - e0) / DEM_CELL_M)) + 1
    h = int(math.ceil((n1 - N.min() + DEM_CELL_M) / DEM_CELL_M)) + 1
    ee = e0 + (np.arange(w) + 0.5) * DEM_CELL_M
    nn = n1 - (np.arange(h) + 0.5) * DEM_CELL_M
    EE, NN = np.meshgrid(ee, nn)
    glon, glat = from_utm.transform(EE.ravel(), NN.ravel())
    xy = fr.to_enu(np.asarray(glat), np.asarray(glon))[:, :2]
    # AMSL: home's altitude plus the terrain's height above it (the local frame's curvature is
    # a millimetre over a field)
    z = (flight.scenario.home_alt_amsl_m + terrain.height_enu(xy)).reshape(h, w)
    with (
        atomic_output(out / "dem.tif") as tmp,
        rasterio.open(
            tmp,
            "w",
            driver="GTiff",
            width=w,
            height=h,
            count=1,
            dtype="float32",
            crs=crs.to_wkt(),
            transform=Affine(DEM_CELL_M, 0.0, e0, 0.0, -DEM_CELL_M, n1),
            nodata=np.nan,
        ) as ds,
    ):
        ds.write(z.astype(np.float32), 1)
    meta["dem"] = "dem.tif"
    return meta


def to_toml_camera(cfg: CameraConfig) -> str:
    """The camera profile as a ``[camera]`` table."""
    return to_toml(cfg, "camera") + "\n"

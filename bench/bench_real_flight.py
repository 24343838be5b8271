"""The whole chain on real pixels: a flight over the tonga orthophoto (palms and other trees on
grass, UAV, 0.28 m per pixel), its OpenStreetMap tree points the truth.

    python bench/bench_real_flight.py [--parts dev,score] [--preset NAME|PATH ...]
        [--altitude 100] [--size 1280x720] [--seed 1] [--keep DIR [--reuse]]

For each part of the set's split (``realdata.py``: dev = the west half, score = the east
half), a field rectangle of ``FIELD_M`` is placed inside the part where the points are
densest, with the frames' footprint and the turns clear of the other half and of the photo's
edge. ``fieldcount.sim`` flies the shipped ``high`` scenario's drone over it (its telemetry
errors, wind and video bitrate; ``--altitude`` and ``--size`` change the flight), the photo
draped over flat ground (see ``fieldcount.sim.draped``). Then ``process_flight`` with each
preset (default settings first) and ``evaluate`` at the set's 2.5 m radius. The truth is
every mapped point wholly in at least one frame. The labels miss trees in scrub and hedges,
so precision is a lower bound, as on the photo itself (``bench_real.py``).

Prints one line per part and preset: truth, trees reported, TP FP FN, precision, recall, F1,
count error, and the ground-level filter's state.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from realdata import SHARED, TONGA_RADIUS_M  # noqa: E402
from simflight import process_simulated  # noqa: E402

from fieldcount.config import Settings, load_preset  # noqa: E402
from fieldcount.evaluate import evaluate  # noqa: E402
from fieldcount.geo.camera import Camera  # noqa: E402
from fieldcount.geo.frames import LocalFrame  # noqa: E402
from fieldcount.sim import DrapedGround, load_scenario, simulate  # noqa: E402
from fieldcount.sim.simulate import resolve_camera  # noqa: E402

TONGA = SHARED / "real" / "tonga_dev"
FIELD_M = (100.0, 200.0)  # the passes' rectangle, across (east) x along (north), metres
# the mapped trees' crowns (coconut palms mostly: 6-10 m); decides only when a tree is wholly
# in a frame, so when it is required in the truth
NOMINAL_CROWN_M = 7.0
# the frames' ground beyond the field and the footprint's half sides (m, across and along):
# the wind's tilt across; along, the lead-in, the turns and the video's lead and tail (the
# `high` drone at 8 m/s and 100 m saw 32 m across and 101 m along beyond them)
TURN_MARGIN_M = (40.0, 115.0)
SEARCH_STEP_M = 10.0


def read_tonga() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The photo (H, W, 3) BGR, its pixel centres' lat/lon at (0, 0) and (W-1, H-1) (2, 2),
    and the mapped points' lat, lon (N,)."""
    import rasterio
    from pyproj import Transformer

    with rasterio.open(TONGA / "image.tif") as ds:
        rgb = ds.read([1, 2, 3])
        t, crs, W, H = ds.transform, ds.crs, ds.width, ds.height
    bgr = np.ascontiguousarray(np.transpose(rgb[::-1], (1, 2, 0)))
    to_ll = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    corners = [t * (0.5, 0.5), t * (W - 0.5, H - 0.5)]
    lon, lat = to_ll.transform([c[0] for c in corners], [c[1] for c in corners])
    rows = list(csv.DictReader((TONGA / "points.csv").open()))
    plat = np.array([float(r["lat"]) for r in rows])
    plon = np.array([float(r["lon"]) for r in rows])
    return bgr, np.column_stack([lat, lon]), plat, plon


def footprint_m(sc_name: str, altitude_m: float, size: tuple[int, int]) -> tuple[float, float]:
    """The nadir footprint's sides (across, along) at ``altitude_m`` for the scenario's camera."""
    sc = load_scenario(sc_name).replace(video={"width": size[0], "height": size[1]})
    cam = Camera.from_config(resolve_camera(sc, None))
    return (altitude_m * cam.width / cam.fx, altitude_m * cam.height / cam.fy)


def place_field(
    xy_enu: np.ndarray, bounds: tuple[float, float, float, float], seen_half: np.ndarray
) -> np.ndarray:
    """The field's centre (2,) ENU m inside ``bounds`` (west, east, south, north) where the
    ground it lets the frames see (the field widened by ``seen_half`` (2,) m) holds the most
    points ``xy_enu`` (N, 2), the frames' ground kept inside the bounds."""
    half = np.array(FIELD_M) / 2.0 + seen_half
    w, e, s, n = bounds
    xs = np.arange(w + half[0], e - half[0] + 1e-9, SEARCH_STEP_M)
    ys = np.arange(s + half[1], n - half[1] + 1e-9, SEARCH_STEP_M)
    if not len(xs) or not len(ys):
        raise SystemExit("bench_real_flight: the field and its frames do not fit in the part")
    best, where = -1, np.zeros(2)
    for x in xs:
        for y in ys:
            inside = (np.abs(xy_enu[:, 0] - x) <= half[0]) & (np.abs(xy_enu[:, 1] - y) <= half[1])
            if int(inside.sum()) > best:
                best, where = int(inside.sum()), np.array([x, y])
    return where


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", default="dev,score")
    ap.add_argument("--preset", action="append", default=None)
    ap.add_argument("--altitude", type=float, default=100.0)
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--keep", type=Path, default=None, help="keep the flights and results here")
    ap.add_argument(
        "--reuse", action="store_true", help="with --keep: fly again only where no flight is kept"
    )
    a = ap.parse_args()
    size = tuple(int(v) for v in a.size.lower().split("x"))
    presets = a.preset or ["default"]
    bgr, corner_ll, plat, plon = read_tonga()
    H, W = bgr.shape[:2]
    across, along = footprint_m("high", a.altitude, (size[0], size[1]))
    seen_half = np.array([across / 2, along / 2]) + TURN_MARGIN_M
    work = a.keep or Path(tempfile.mkdtemp(prefix="fc_real_flight_"))
    print(
        f"tonga: {W}x{H} px, {len(plat)} points; flight at {a.altitude:.0f} m, {a.size}, "
        f"footprint {across:.0f} x {along:.0f} m, field {FIELD_M[0]:.0f} x {FIELD_M[1]:.0f} m"
    )
    # a local frame at the photo's centre first, to place each field; then the field's own
    ll0 = corner_ll.mean(axis=0)
    f0 = LocalFrame(float(ll0[0]), float(ll0[1]), 0.0)
    c = f0.to_enu(corner_ll[:, 0], corner_ll[:, 1])[:, :2]
    res_m = float(np.mean([(c[1, 0] - c[0, 0]) / (W - 1), (c[0, 1] - c[1, 1]) / (H - 1)]))
    split = c[0, 0] + (W / 2 - 0.5) * res_m  # the parts' boundary, x = W / 2 px
    west, east = c[0, 0] - res_m / 2, c[1, 0] + res_m / 2
    south, north = c[1, 1] - res_m / 2, c[0, 1] + res_m / 2
    pts0 = f0.to_enu(plat, plon)[:, :2]
    for part in a.parts.split(","):
        bounds = (west, split, south, north) if part == "dev" else (split, east, south, north)
        centre = place_field(pts0, bounds, seen_half)
        lat_c, lon_c, _ = f0.to_geodetic(np.array([[centre[0], centre[1], 0.0]]))
        home = LocalFrame(
            float(np.asarray(lat_c).ravel()[0]), float(np.asarray(lon_c).ravel()[0]), 5.0
        )
        c1 = home.to_enu(corner_ll[:, 0], corner_ll[:, 1])[:, :2]
        pts = home.to_enu(plat, plon)[:, :2]
        half = np.array(FIELD_M) / 2.0
        ground = DrapedGround(
            bgr,
            float(c1[0, 0]),
            float(c1[0, 1]),
            res_m,
            pts,
            np.full(len(pts), NOMINAL_CROWN_M),
            np.array([-half, half]),
        )
        sc = load_scenario("high").replace(
            name=f"tonga_{part}",
            seed=a.seed,
            home_lat_deg=home.lat0_deg,
            home_lon_deg=home.lon0_deg,
            home_alt_amsl_m=home.alt0_m,
            flight={"altitude_m": a.altitude, "speed_mps": 8.0},
            video={"width": size[0], "height": size[1]},
        )
        flight = work / f"flight_{part}"
        t = time.perf_counter()
        if a.reuse and (flight / "scenario.json").is_file():  # the same flight, made before
            meta = json.loads((flight / "scenario.json").read_text())
        else:
            meta = simulate(sc, flight, ground=ground)
        t_sim = time.perf_counter() - t
        for preset in presets:
            st = Settings() if preset == "default" else load_preset(preset)
            out = work / f"result_{part}_{Path(preset).stem}"
            t = time.perf_counter()
            res = process_simulated(flight, out, st)
            t_proc = time.perf_counter() - t
            ev = evaluate(out, flight, radius_m=TONGA_RADIUS_M).trees
            filt = res.summary["survey"].get("ground_level_filter")
            print(
                f"{part} {preset}: truth {ev.n_truth} trees {ev.n_pred} TP {ev.tp} FP {ev.fp} "
                f"FN {ev.fn} P {ev.precision:.3f} R {ev.recall:.3f} F1 {ev.f1:.3f} count "
                f"{ev.count_error_pct:+.1f} % filter {filt} | {meta['video']['frames']} frames, "
                f"simulated {t_sim:.0f} s, processed {t_proc:.0f} s"
            )
            sys.stdout.flush()
    if a.keep is None:
        print(f"(flights in {work}; pass --keep DIR to choose where)")


if __name__ == "__main__":
    main()

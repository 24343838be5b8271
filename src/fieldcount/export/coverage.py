"""Where the frames looked: the footprints, the covered area and the flight path, as GeoJSON."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from ..errors import GeometryError
from ..frames.processor import TrackedVideo
from ..geo.camera import footprint_polygon
from ..geo.parallax import FIT_PLANE_Z
from ..outputs import feature_collection_writer, write_json_atomic
from ..timeutil import format_utc

__all__ = ["simplified_path", "write_coverage"]


def _feature_collection(features: list[dict]) -> dict:
    return {"type": "FeatureCollection", "features": features}


# footprints joined into the covered area this many at a time
UNION_BATCH = 2000

# the flight path is kept within this distance (3D, m) of every frame's camera position: as
# fine as the coverage's outline, and an hour's path is 2,929 positions instead of 90,001
# (measured), which every GIS copy and the report read again
PATH_TOLERANCE_M = 0.05


def simplified_path(points: np.ndarray, tolerance_m: float) -> np.ndarray:
    """Which of a polyline's points (N, 3) metres to keep (Douglas-Peucker in 3D): (N,) bool,
    the ends always kept, every dropped point within ``tolerance_m`` of the kept polyline's
    segment between its neighbours kept."""
    pts = np.asarray(points, float)
    keep = np.zeros(len(pts), bool)
    if len(pts) == 0:
        return keep
    keep[[0, -1]] = True
    spans = [(0, len(pts) - 1)]
    while spans:
        a, b = spans.pop()
        if b - a < 2:
            continue
        seg = pts[b] - pts[a]
        rel = pts[a + 1 : b] - pts[a]
        length2 = float(seg @ seg)
        t = np.clip(rel @ seg / length2, 0.0, 1.0) if length2 > 0 else np.zeros(len(rel))
        dist = np.linalg.norm(rel - t[:, None] * seg, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tolerance_m:
            m = a + 1 + k
            keep[m] = True
            spans += [(a, m), (m, b)]
    return keep


def write_coverage(tv: TrackedVideo, out: Path, every: int) -> tuple[float, dict]:
    """``footprints.geojson`` (every ``every``-th processed frame), ``coverage.geojson`` and
    ``flight_path.geojson``; returns the area covered (m^2, the union of all processed frames'
    footprints) and the coverage as written (a GeoJSON FeatureCollection, lon/lat). Each
    footprint lies on the ground its frame's corners measured (where they did; else the
    home altitude's plane)."""

    fr = tv.local_frame
    polys: list = []
    merged, n_polys = shapely.Polygon(), 0
    frames, t_utc, centres, axes, ground_z = tv.frame_poses.arrays()
    ref = tv.ground_reference
    if ref is not None and len(ref) and len(frames):
        # the ground each frame saw, from its corners' parallax (heights above the fit plane):
        # on a slope not the home altitude's plane (a frame over ground 10 m higher sees a
        # smaller patch of it)
        seen = ref.in_view(frames)
        ground_z = np.where(np.isfinite(seen), FIT_PLANE_Z + seen, ground_z)
    # the footprints go to their file as they come (an hour's 18,000 were held to the end)
    with feature_collection_writer(out / "footprints.geojson") as add_footprint:
        for i, (k, t, C, R, gz) in enumerate(
            zip(frames, t_utc, centres, axes, ground_z, strict=True)
        ):
            try:
                poly = footprint_polygon(C, R, tv.frame_camera, gz, per_side=4)
            except GeometryError:
                continue
            polys.append(poly)
            n_polys += 1
            if len(polys) >= UNION_BATCH:  # an hour's footprints are not held all at once
                merged, polys = shapely.union_all([merged, *polys]), []
            if i % every == 0:
                ring = np.asarray(poly.exterior.coords)
                lat, lon, _ = fr.to_geodetic(np.column_stack([ring, np.zeros(len(ring))]))
                add_footprint(
                    {
                        "type": "Feature",
                        "geometry": {
                            "type": "Polygon",
                            "coordinates": [
                                [
                                    [round(float(a), 9), round(float(b), 9)]
                                    for a, b in zip(lon, lat, strict=True)
                                ]
                            ],
                        },
                        "properties": {"frame": int(k), "time_utc": format_utc(t)},
                    }
                )
    union = shapely.union_all([merged, *polys]) if n_polys else shapely.Polygon()
    # the surveyed area for the analytics (density cells, missing trees, zones)

    def to_lonlat(x, y):
        lat, lon, _ = fr.to_geodetic(np.column_stack([x, y, np.zeros(len(x))]))
        return lon, lat

    cov = (
        shapely.transform(shapely.simplify(union, 0.05), to_lonlat, interleaved=False)
        if n_polys
        else union
    )
    coverage = _feature_collection(
        [
            {
                "type": "Feature",
                "geometry": shapely.geometry.mapping(shapely.set_precision(cov, 1e-9)),
                "properties": {"frames": n_polys, "area_m2": round(float(union.area), 2)},
            }
        ]
        if n_polys
        else []
    )
    write_json_atomic(out / "coverage.geojson", coverage)
    if len(centres):
        lat, lon, alt_all = fr.to_geodetic(centres)
        kept = simplified_path(centres, PATH_TOLERANCE_M)
        lat, lon, alt = lat[kept], lon[kept], alt_all[kept]
        # 2D: a GeoJSON height is read as ellipsoidal (EPSG:4979), and the log's is above
        # mean sea level; the heights are a property instead, named for their datum
        line = {
            "type": "Feature",
            "geometry": {
                "type": "LineString",
                "coordinates": [
                    [round(float(a), 9), round(float(b), 9)] for a, b in zip(lon, lat, strict=True)
                ],
            },
            "properties": {
                "frames": len(centres),
                "alt_amsl_min_m": round(float(np.min(alt_all)), 2),
                "alt_amsl_max_m": round(float(np.max(alt_all)), 2),
                "alt_amsl_m": [round(float(h), 2) for h in alt],
            },
        }
        write_json_atomic(out / "flight_path.geojson", _feature_collection([line]))
    return float(union.area), coverage

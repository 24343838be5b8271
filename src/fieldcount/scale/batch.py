"""``run_batch``: many flights, each cut into time segments, on a Dask distributed cluster.

Per flight, one task reads the log and syncs the video (``prepare_flight``); then one task per
segment opens the video itself, seeks to its run start and tracks it (no frames cross the
network: only the observations come back); one task stitches the segments and writes the
flight's outputs exactly as ``fieldcount process`` does. A failed task is retried; a flight
whose task still fails is reported with its error, and the other flights go on. When the
flights are done, the flights of each field and survey are merged into one inventory with its
analytics, and consecutive surveys of a field are compared (``change_A_to_B.geojson``).

Layout of ``OUT``: ``flights/NAME/`` (a flight's results), ``fields/FIELD/SURVEY/`` (the
merged inventory, density, missing trees, report), ``fields/FIELD/change_A_to_B.geojson``,
``batch_summary.json``. Workers must see the input and output paths (a shared filesystem).
"""

from __future__ import annotations

import dataclasses
import os
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from ..config import Settings, load_settings
from ..errors import FieldcountError, InputFileError
from ..export.summary import RunSummary
from ..frames.processor import TrackedVideo
from ..outputs import points_feature_collection, write_csv_atomic, write_json_atomic
from ..pipeline import PreparedFlight, finish_flight, prepare_flight, track_flight
from .manifest import FlightSpec, read_manifest
from .segments import Segment, plan_segments, stitch

__all__ = ["BatchResult", "run_batch", "merge_field"]


@dataclass(frozen=True)
class BatchResult:
    """A batch's results folder with each flight's and each field's summary."""

    out_dir: str
    flights: dict[str, dict]
    fields: dict[str, dict]
    summary: dict


def _settings_for(spec: FlightSpec, base: Settings | None) -> Settings:
    return load_settings(spec.preset) if spec.preset else (base or Settings())


@dataclass(frozen=True)
class _Refused:
    """A task's bad-input error, returned instead of raised: retrying cannot mend a bad file
    (Dask retries what raises: a lost worker, a full disk, a flaky mount)."""

    error: str


def _prepare_task(spec: FlightSpec) -> PreparedFlight | _Refused:
    try:
        return prepare_flight(
            spec.video,
            spec.telemetry,
            spec.camera,
            video_start=spec.video_start,
            time_offset_s=spec.time_offset_s,
            sync=spec.sync,
            sysid=spec.sysid,
        )
    except FieldcountError as exc:
        return _Refused(str(exc))


def _segment_task(
    prep: PreparedFlight, seg: Segment, st: Settings, stride: int
) -> TrackedVideo | _Refused:
    try:
        return _track_segment(prep, seg, st, stride)
    except FieldcountError as exc:
        return _Refused(str(exc))


def _track_segment(prep: PreparedFlight, seg: Segment, st: Settings, stride: int) -> TrackedVideo:
    t = time.perf_counter()
    tv = track_flight(prep, st, start=seg.run_start, stop=seg.core_stop, stride=stride)
    tv.camera = None  # the caller has it; no need to ship its undistortion tables back
    tv.timings_ms["segment_wall_s"] = time.perf_counter() - t
    return tv


def _finish_task(
    prep: PreparedFlight,
    segs: list[Segment],
    st: Settings,
    out: str,
    spec: FlightSpec,
    *tvs: TrackedVideo | _Refused,
) -> dict | _Refused:
    refused = next((x for x in tvs if isinstance(x, _Refused)), None)
    if refused is not None:
        return refused
    try:
        return _finish(prep, segs, st, out, spec, [x for x in tvs if not isinstance(x, _Refused)])
    except FieldcountError as exc:
        return _Refused(str(exc))


def _finish(
    prep: PreparedFlight,
    segs: list[Segment],
    st: Settings,
    out: str,
    spec: FlightSpec,
    tvs: list[TrackedVideo],
) -> dict:
    """One flight's segments stitched and its outputs written; its line of the batch."""
    t = time.perf_counter()
    tv = stitch(segs, list(tvs), st.tracking)
    tv.camera = prep.camera
    wall = sum(x.timings_ms.pop("segment_wall_s", 0.0) for x in tvs)
    tv.timings_ms.pop("segment_wall_s", None)

    def batch_section(summary: RunSummary) -> None:
        summary.extra["batch"] = {
            "segments": len(segs),
            "segment_frames": [g.core_frames for g in segs],
            "stitch_and_write_s": time.perf_counter() - t,
            "worker_frame_seconds": wall,
        }

    res = finish_flight(
        prep,
        tv,
        out,
        st,
        start=spec.start,
        stop=spec.stop,
        stride=spec.stride,
        frames_s=wall,
        amend=batch_section,
    )
    s = res.summary
    return {"trees": s["counts"]["trees"], "frames": s["frames"]["processed"], "out": out}


def _client(scheduler: str | None, workers: int | None, cluster=None, timeout_s: float = 10.0):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise FieldcountError(
            "fieldcount batch needs dask.distributed: pip install 'fieldcount[scale]'"
        ) from None
    if cluster is not None:
        return Client(cluster), None
    if scheduler:
        try:
            return Client(scheduler, timeout=f"{timeout_s}s"), None
        except (OSError, TimeoutError) as exc:
            raise InputFileError(f"{scheduler}: cannot reach the Dask scheduler ({exc})") from None
    n = workers or os.cpu_count() or 1
    local = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
    return Client(local), local


def _error_line(exc: BaseException) -> str:
    if isinstance(exc, FieldcountError):
        return str(exc)
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


def run_batch(
    manifest: str | Path | list[FlightSpec],
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    settings: Settings | None = None,
    segment_s: float = 60.0,
    overlap_s: float = 4.0,
    retries: int = 2,
    progress: Callable[[str], None] | None = None,
    cluster: Any = None,
    connect_timeout_s: float = 10.0,
) -> BatchResult:
    """Process every flight of ``manifest`` on a cluster (see module doc)."""
    from dask.distributed import as_completed

    specs = manifest if isinstance(manifest, list) else read_manifest(manifest)
    out = Path(out_dir)
    try:
        (out / "flights").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputFileError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    say = progress or (lambda _m: None)
    t0 = time.perf_counter()
    client, local = _client(scheduler, workers, cluster, connect_timeout_s)
    flights: dict[str, dict] = {
        s.name: {"status": "running", "field": s.field, "survey": s.survey} for s in specs
    }
    try:
        n_workers = len(client.scheduler_info().get("workers", {}))
        say(f"batch: {len(specs)} flights on {n_workers} workers")
        by_name = {s.name: s for s in specs}
        kind: dict = {}  # future -> (stage, flight name, detail)
        pending = as_completed()
        for s in specs:
            f = client.submit(
                _prepare_task, s, retries=retries, pure=False, key=f"prepare-{s.name}"
            )
            kind[f] = ("prepare", s.name, None)
            pending.add(f)
        seg_left: dict[str, int] = {}
        for fut in pending:
            stage, name, detail = kind.pop(fut)
            spec = by_name[name]
            if flights[name]["status"] == "failed":  # a dependent of a failed task
                continue
            if fut.status != "finished" or isinstance(fut.result(), _Refused):
                err = (
                    fut.result().error if fut.status == "finished" else _error_line(fut.exception())
                )
                flights[name].update(status="failed", stage=stage, error=err)
                say(f"{name}: FAILED in {stage}: {err}")
                continue
            if stage == "prepare":
                prep: PreparedFlight = fut.result()
                st = _settings_for(spec, settings)
                segs = plan_segments(
                    prep.info.frame_count,
                    prep.info.fps,
                    segment_s=segment_s,
                    overlap_s=overlap_s,
                    start=spec.start,
                    stop=spec.stop,
                    stride=spec.stride,
                )
                if not segs:
                    flights[name].update(
                        status="failed",
                        stage="plan",
                        error=f"{spec.video}: no frames in the range asked for",
                    )
                    continue
                seg_futs = [
                    client.submit(
                        _segment_task,
                        fut,
                        g,
                        st,
                        spec.stride,
                        retries=retries,
                        pure=False,
                        key=f"segment-{name}-{g.index}",
                    )
                    for g in segs
                ]
                for g, sf in zip(segs, seg_futs, strict=True):
                    kind[sf] = ("segment", name, g.index)
                    pending.add(sf)
                seg_left[name] = len(segs)
                flight_out = str(out / "flights" / name)
                ff = client.submit(
                    _finish_task,
                    fut,
                    segs,
                    st,
                    flight_out,
                    spec,
                    *seg_futs,
                    retries=retries,
                    pure=False,
                    key=f"finish-{name}",
                )
                kind[ff] = ("finish", name, None)
                pending.add(ff)
                flights[name]["segments"] = len(segs)
                say(f"{name}: synced ({prep.sync.method}), {len(segs)} segments")
            elif stage == "segment":
                seg_left[name] -= 1
                done = flights[name]["segments"] - seg_left[name]
                say(f"{name}: segment {detail + 1} done ({done}/{flights[name]['segments']})")
            else:
                r = fut.result()
                flights[name].update(status="done", **r)
                say(f"{name}: {r['trees']} trees from {r['frames']} frames -> {r['out']}")
    finally:
        client.close()
        if local is not None:
            local.close()
    wall = time.perf_counter() - t0
    fields = _merge_fields(specs, flights, out, settings, say)
    frames = sum(f.get("frames", 0) for f in flights.values())
    summary = {
        "flights": flights,
        "fields": fields,
        "workers": n_workers,
        "segment_s": segment_s,
        "overlap_s": overlap_s,
        "wall_s": wall,
        "frames": frames,
        "fps": frames / wall if wall > 0 else None,
        "failed": sorted(n for n, f in flights.items() if f["status"] != "done"),
    }
    write_json_atomic(out / "batch_summary.json", summary, indent=2, default=str)
    return BatchResult(str(out), flights, fields, summary)


# ---------------------------------------------------------------------------------------------
# Fields: flights merged, surveys compared


def merge_field(flight_dirs: list[Path], out: Path, settings: Settings | None = None) -> dict:
    """One inventory from the results of several flights of one field and survey, with its
    analytics; returns the analytics section."""
    from ..export.results import build_report, read_surveyed_area, read_trees_table
    from ..geo.frames import utm_crs_for
    from ..survey.fields import merge_flights

    st = settings or Settings()
    tables = [read_trees_table(d / "trees.csv") for d in flight_dirs]
    areas = [read_surveyed_area(d) for d in flight_dirs]
    lat = np.concatenate([t["lat"] for t in tables]) if tables else np.zeros(0)
    lon = np.concatenate([t["lon"] for t in tables]) if tables else np.zeros(0)
    diam = np.concatenate([t["diameter_m"] for t in tables]) if tables else np.zeros(0)
    obs = (
        np.concatenate([t["observations"].astype(float) for t in tables]) if tables else np.zeros(0)
    )
    which = (
        np.concatenate([np.full(len(t["lat"]), i) for i, t in enumerate(tables)])
        if tables
        else np.zeros(0, int)
    )
    out.mkdir(parents=True, exist_ok=True)
    from pyproj import Transformer

    ref = (float(np.median(lat)), float(np.median(lon))) if len(lat) else (0.0, 0.0)
    crs = utm_crs_for(*ref)
    fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x, y = fwd.transform(lon, lat)
    labels, pos, radius = merge_flights(np.column_stack([x, y]), which, np.asarray(obs, float))
    mlon, mlat = fwd.transform(pos[:, 0], pos[:, 1], direction="INVERSE")
    rows, props = [], []
    for g in range(len(pos)):
        m = labels == g
        d = diam[m][np.isfinite(diam[m])]
        dm = round(float(np.median(d)), 3) if len(d) else None
        n_obs = int(np.sum(np.asarray(obs)[m]))
        rows.append(
            [
                g + 1,
                f"{mlat[g]:.9f}",
                f"{mlon[g]:.9f}",
                "" if dm is None else dm,
                "",
                n_obs,
                int(m.sum()),
            ]
        )
        props.append({"id": g + 1, "diameter_m": dm, "size_class": "", "observations": n_obs})
    write_csv_atomic(
        out / "trees.csv",
        ["id", "lat", "lon", "diameter_m", "size_class", "observations", "flights"],
        rows,
    )
    write_json_atomic(out / "trees.geojson", points_feature_collection(mlat, mlon, props))
    union = shapely.union_all(areas) if areas else shapely.Polygon()
    write_json_atomic(
        out / "coverage.geojson",
        {
            "type": "FeatureCollection",
            "features": [
                {"type": "Feature", "geometry": shapely.geometry.mapping(union), "properties": {}}
            ]
            if not union.is_empty
            else [],
        },
    )
    counts = {"trees": len(pos), "trees_before_merge": int(len(lat))}
    write_json_atomic(
        out / "summary.json",
        {
            "counts": counts,
            "inputs": {
                "video": ", ".join(str(d) for d in flight_dirs),
                "flights": len(flight_dirs),
            },
            "merge_radius_m": radius,
            "settings": dataclasses.asdict(st),
        },
        indent=2,
        default=str,
    )
    # the grouping kept only the flights' column 'tracks'; build_report adds size classes
    section = build_report(out, st)
    return {
        "trees": len(pos),
        "trees_before_merge": int(len(lat)),
        "merge_radius_m": radius,
        "missing": section["missing_trees"],
        "out": str(out),
    }


def _change_layer(field_dir: Path, a: str, b: str, settings: Settings) -> dict:
    from pyproj import Transformer

    from ..export.results import read_surveyed_area, read_trees_table
    from ..geo.frames import utm_crs_for
    from ..survey.fields import survey_change

    ta, tb = (read_trees_table(field_dir / s / "trees.csv") for s in (a, b))
    lat_all = np.concatenate([ta["lat"], tb["lat"]])
    lon_all = np.concatenate([ta["lon"], tb["lon"]])
    crs = utm_crs_for(float(np.median(lat_all)), float(np.median(lon_all)))
    fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    from ..analysis.analyse import reproject

    both = reproject(read_surveyed_area(field_dir / a), fwd).intersection(
        reproject(read_surveyed_area(field_dir / b), fwd)
    )
    xa, ya = fwd.transform(ta["lon"], ta["lat"])
    xb, yb = fwd.transform(tb["lon"], tb["lat"])
    ch = survey_change(
        np.column_stack([xa, ya]),
        ta["diameter_m"],
        np.column_stack([xb, yb]),
        tb["diameter_m"],
        both,
    )
    lon, lat = fwd.transform(ch.xy[:, 0], ch.xy[:, 1], direction="INVERSE")

    def num(v: float) -> float | None:
        return round(float(v), 3) if np.isfinite(v) else None

    props = [
        {
            "status": str(s),
            "diameter_before_m": num(d0),
            "diameter_after_m": num(d1),
            "growth_m": num(d1 - d0),
        }
        for s, d0, d1 in zip(ch.status, ch.diameter_before_m, ch.diameter_after_m, strict=True)
    ]
    path = field_dir / f"change_{a}_to_{b}.geojson"
    write_json_atomic(path, points_feature_collection(np.asarray(lat), np.asarray(lon), props))
    return {"from": a, "to": b, "file": str(path), **ch.counts()}


def _merge_fields(specs, flights, out: Path, settings, say) -> dict:
    fields: dict[str, dict] = {}
    groups: dict[tuple[str, str], list[Path]] = {}
    for s in specs:
        if flights[s.name]["status"] == "done":
            groups.setdefault((s.field, s.survey), []).append(out / "flights" / s.name)
    for (fld, survey), dirs in sorted(groups.items()):
        st = settings or Settings()
        try:
            r = merge_field(dirs, out / "fields" / fld / survey, st)
        except FieldcountError as exc:
            say(f"field {fld} {survey}: merge failed: {exc}")
            fields.setdefault(fld, {"surveys": {}})["surveys"][survey] = {"error": str(exc)}
            continue
        fields.setdefault(fld, {"surveys": {}})["surveys"][survey] = r
        say(f"field {fld} {survey}: {r['trees']} trees from {len(dirs)} flights")
    for fld, info in fields.items():
        done = sorted(k for k, v in info["surveys"].items() if "error" not in v)
        info["changes"] = []
        for a, b in zip(done, done[1:], strict=False):
            c = _change_layer(out / "fields" / fld, a, b, settings or Settings())
            info["changes"].append(c)
            say(f"field {fld}: {a} -> {b}: {c['new']} new, {c['gone']} gone, {c['grown']} grown")
    return fields

"""The tables of a run: the trees (``trees.csv`` rows, and the live snapshot with
``trees.geojson``), ``tracks.csv`` (one row per observation, streamed) and
``track_summary.csv`` (one row per track)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..frames.processor import TrackedVideo, seen_in_view
from ..outputs import points_feature_collection, write_csv_atomic, write_json_atomic
from ..survey.trees import Inventory
from ..timeutil import format_utc

__all__ = [
    "TRACK_COLUMNS",
    "TREE_COLUMNS",
    "track_row",
    "tree_rows",
    "write_track_summary_csv",
    "write_tracks_csv",
    "write_trees",
]


def write_tracks_csv(
    tv: TrackedVideo,
    path: str | Path,
    tree_of_track: dict[int, int] | None = None,
    confirmed_only: bool = True,
    plane_of_track: dict[int, float] | None = None,
) -> int:
    """``tracks.csv`` (DESIGN): ``frame,time_utc,track_id,tree_id,u,v,lat,lon`` plus
    ``partial,diameter_m``; one row per observation of a (confirmed) track. ``tree_of_track``
    maps tracks to surveyed trees (passes merged); without it a track is its own tree.
    ``plane_of_track`` (each track's crown plane, ENU height m, from the survey's parallax)
    puts each observation's lat/lon on its crown's own plane."""
    ok = np.array(sorted(s.track_id for s in tv.confirmed)) if confirmed_only else None
    times: dict[float, str] = {}  # one string per frame time, not per observation
    count = [0]

    def rows():  # streamed a stored chunk at a time: a long flight's rows never sit in memory
        for c in tv.chunks():
            obs = c.take(np.isin(c.track_id, ok)) if ok is not None else c
            if not len(obs):
                continue
            fr, tt, tids = obs.frame, obs.t_utc, obs.track_id
            g = obs.ground_enu
            if plane_of_track:
                planes = [plane_of_track.get(int(t), np.nan) for t in tids]
                g = tv.on_planes(obs, np.array(planes, float))
            lat, lon, _ = tv.local_frame.to_geodetic(g)
            uv, part, diam = obs.uv, obs.partial, obs.diameter_m
            for j in range(len(obs)):
                t = float(tt[j])
                ts = times.get(t)
                if ts is None:
                    ts = times[t] = format_utc(t)
                tid = int(tids[j])
                tree = tid if tree_of_track is None else tree_of_track.get(tid, -1)
                yield track_row(int(fr[j]), ts, tid, tree, uv[j], lat[j], lon[j], part[j], diam[j])
                count[0] += 1

    write_csv_atomic(path, TRACK_COLUMNS, rows())
    return count[0]


TRACK_COLUMNS = [
    "frame",
    "time_utc",
    "track_id",
    "tree_id",
    "u",
    "v",
    "lat",
    "lon",
    "partial",
    "diameter_m",
]


def track_row(
    frame: int,
    time_utc: str,
    track_id: int,
    tree_id: int,
    uv: np.ndarray,
    lat: float,
    lon: float,
    partial: bool,
    diameter_m: float,
) -> list:
    """One observation as a row of ``tracks.csv`` (``TRACK_COLUMNS``; ``uv`` (2,) px), the
    same in the live journal."""
    return [
        frame,
        time_utc,
        track_id,
        tree_id,
        round(float(uv[0]), 2),
        round(float(uv[1]), 2),
        f"{lat:.9f}",
        f"{lon:.9f}",
        int(partial),
        round(float(diameter_m), 3),
    ]


def write_track_summary_csv(tv: TrackedVideo, path: str | Path) -> int:
    """One row per track: frames seen, full-canopy frames, diameter (median of full-canopy
    observations), mean detection score, the frames its crown was well in view and the share of
    them it was detected in (see ``counted_tracks``), counted or not, first and last frame."""
    conf = {s.track_id for s in tv.confirmed}
    tracks = [s for _, s in sorted(tv.tracks.items())]
    hits_in, frames_in = seen_in_view(tv, tracks)
    rows = []
    for s, h, f in zip(tracks, hits_in.tolist(), frames_in.tolist(), strict=True):
        rows.append(
            [
                s.track_id,
                s.first_frame,
                s.last_frame,
                s.hits,
                s.full_hits,
                round(s.diameter_m, 3) if np.isfinite(s.diameter_m) else "",
                round(s.score_mean, 3) if np.isfinite(s.score_mean) else "",
                f,
                round(min(h / f, 1.0), 3) if f else "",
                int(s.track_id in conf),
            ]
        )
    write_csv_atomic(
        path,
        [
            "track_id",
            "first_frame",
            "last_frame",
            "frames_seen",
            "full_frames",
            "diameter_m",
            "score",
            "frames_in_view",
            "seen_rate",
            "confirmed",
        ],
        rows,
    )
    return len(rows)


TREE_COLUMNS = [
    "id",
    "lat",
    "lon",
    "diameter_m",
    "size_class",
    "observations",
    "tracks",
    "ce90_m",
    "crown_height_m",
    "crown_height_sd_m",
]


def _cell(values: np.ndarray | None, i: int) -> float | str:
    c = None if values is None else values[i]
    return round(float(c), 3) if c is not None and np.isfinite(c) else ""


def _ce90_cell(inv: Inventory, i: int) -> float | str:
    return _cell(inv.ce90_m, i)


def _diameter_cell(inv: Inventory, i: int) -> float | None:
    d = inv.diameter_m[i]
    return round(float(d), 3) if np.isfinite(d) else None


def _or_empty(v: float | None) -> float | str:
    return "" if v is None else v


def tree_rows(inv: Inventory) -> list[list]:
    """The rows of ``trees.csv`` (``TREE_COLUMNS``) of an inventory, as they are written."""

    return [
        [
            i + 1,
            f"{inv.lat[i]:.9f}",
            f"{inv.lon[i]:.9f}",
            _or_empty(_diameter_cell(inv, i)),
            inv.size_class[i],
            int(inv.observations[i]),
            int(inv.tracks_per_tree[i]),
            _ce90_cell(inv, i),
            _cell(inv.height_m, i),
            _cell(inv.height_sd_m, i),
        ]
        for i in range(inv.count)
    ]


def write_trees(inv: Inventory, out: Path) -> None:
    """``trees.csv`` and ``trees.geojson`` of an inventory, without the analytics' row and
    position (the live snapshot while flying; rewritten atomically)."""

    write_csv_atomic(out / "trees.csv", TREE_COLUMNS, tree_rows(inv))
    props = [
        {
            "id": i + 1,
            "diameter_m": _diameter_cell(inv, i),
            "size_class": inv.size_class[i],
            "observations": int(inv.observations[i]),
            "ce90_m": _ce90_cell(inv, i) if _ce90_cell(inv, i) != "" else None,
            "crown_height_m": _cell(inv.height_m, i) if _cell(inv.height_m, i) != "" else None,
        }
        for i in range(inv.count)
    ]
    write_json_atomic(out / "trees.geojson", points_feature_collection(inv.lat, inv.lon, props))

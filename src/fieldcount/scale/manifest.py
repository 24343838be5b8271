"""The batch manifest: which flights, of which fields and surveys, with what sync.

TOML::

    [defaults]                     # optional: any flight key
    camera = "sony_dsc_h90"
    sync = "auto"

    [[flight]]
    name = "block-a-north"         # unique; its results go to OUT/flights/NAME
    field = "block-a"              # flights of one field and survey make one inventory
    survey = "2026-05"             # surveys of one field are compared in order (change layer)
    video = "a_north.mp4"          # relative paths are relative to the manifest
    telemetry = "a_north.tlog"
    video_start = "2026-05-01T10:00:40.000Z"   # or time_offset_s, or sync = "auto" | ...
    frames = "0:3000"              # optional, as `process --frames`
    stride = 1

CSV: the same keys as columns (``name,field,survey,video,telemetry,camera,video_start,...``),
one flight per row; empty cells are unset.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

from ..config import read_toml
from ..errors import ConfigError
from ..inputs import read_input_bytes

__all__ = ["FlightSpec", "read_manifest"]

KEYS = (
    "name",
    "field",
    "survey",
    "video",
    "telemetry",
    "camera",
    "video_start",
    "time_offset_s",
    "sync",
    "sysid",
    "frames",
    "stride",
    "preset",
)


@dataclass(frozen=True)
class FlightSpec:
    """One flight of a batch manifest: its files, camera, sync and field (validated paths)."""

    name: str
    video: str
    telemetry: str
    camera: str
    field: str = "field"
    survey: str = "survey"
    video_start: str | None = None
    time_offset_s: float | None = None
    sync: str | None = None
    sysid: int | None = None
    start: int = 0
    stop: int | None = None
    stride: int = 1
    preset: str | None = None


def _frames(text: str, where: str) -> tuple[int, int | None]:
    a, _, b = str(text).partition(":")
    try:
        return int(a or 0), (int(b) if b else None)
    except ValueError:
        raise ConfigError(
            f"{where}: key 'frames': expected A:B frame numbers, got {text!r}"
        ) from None


def _spec(row: dict, base: Path, where: str) -> FlightSpec:
    unknown = sorted(set(row) - set(KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key '{unknown[0]}' (allowed: {', '.join(KEYS)})")
    for k in ("name", "video", "telemetry", "camera"):
        if not row.get(k):
            raise ConfigError(f"{where}: missing key '{k}'")
    name = str(row["name"])
    if any(c in name for c in "/\\\0") or name in (".", ".."):
        raise ConfigError(
            f"{where}: key 'name': expected a plain name (it names a folder), got {name!r}"
        )

    def path(key: str) -> str:
        p = Path(str(row[key]))
        return str(p if p.is_absolute() else base / p)

    def num(key: str, kind: type):
        v = row.get(key)
        if v in (None, ""):
            return None
        try:
            return kind(v)
        except (TypeError, ValueError):
            raise ConfigError(
                f"{where}: key '{key}': expected {kind.__name__}, got {v!r}"
            ) from None

    camera = str(row["camera"])
    if "/" in camera or camera.endswith(".toml"):
        camera = path("camera")
    start, stop = _frames(row["frames"], where) if row.get("frames") else (0, None)
    stride = num("stride", int) or 1
    if stride < 1:
        raise ConfigError(f"{where}: key 'stride': expected an integer >= 1, got {stride}")
    return FlightSpec(
        name=name,
        video=path("video"),
        telemetry=path("telemetry"),
        camera=camera,
        field=str(row.get("field") or "field"),
        survey=str(row.get("survey") or "survey"),
        video_start=str(row["video_start"]) if row.get("video_start") else None,
        time_offset_s=num("time_offset_s", float),
        sync=str(row["sync"]) if row.get("sync") else None,
        sysid=num("sysid", int),
        start=start,
        stop=stop,
        stride=stride,
        preset=path("preset") if row.get("preset") else None,
    )


def read_manifest(path: str | Path) -> list[FlightSpec]:
    """Flights of a TOML or CSV manifest; every problem is one line naming the file and place."""
    p = Path(path)
    base = p.parent
    if p.suffix.lower() == ".csv":
        text = read_input_bytes(p, "a CSV manifest").decode("utf-8", "replace")
        reader = csv.DictReader(io.StringIO(text))
        if not reader.fieldnames or "name" not in reader.fieldnames:
            raise ConfigError(f"{p}: line 1: expected a header with name,video,telemetry,camera")
        rows = [
            ({k: v for k, v in r.items() if v not in (None, "")}, f"{p}: line {i + 2}")
            for i, r in enumerate(reader)
        ]
    else:
        data = read_toml(p)
        unknown = sorted(set(data) - {"flight", "defaults"})
        if unknown:
            raise ConfigError(
                f"{p}: unknown table '{unknown[0]}' (expected [[flight]], [defaults])"
            )
        defaults = data.get("defaults", {})
        flights = data.get("flight", [])
        if not isinstance(flights, list) or not isinstance(defaults, dict):
            raise ConfigError(f"{p}: expected [[flight]] tables and an optional [defaults] table")
        rows = [({**defaults, **f}, f"{p}: flight[{i}]") for i, f in enumerate(flights)]
    if not rows:
        raise ConfigError(f"{p}: no flights")
    specs = [_spec(r, base, where) for r, where in rows]
    names = [s.name for s in specs]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise ConfigError(f"{p}: flight name {dup!r} is used twice (names must be unique)")
    return specs

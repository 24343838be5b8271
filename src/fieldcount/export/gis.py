"""GeoPackage and KML copies of the GeoJSON layers (pyogrio, the ``gis`` extra).

The GeoJSON files are the source of truth; each becomes one layer (same geometry, same
properties) of ``results.gpkg`` (GIS software, variable-rate controllers) and of a KML (Google
Earth). Files are written under a temporary name and renamed.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

import numpy as np
import shapely

from ..errors import InputFileError
from ..outputs import atomic_output

__all__ = [
    "LAYER_PART_FEATURES",
    "READ_CHARS",
    "Layer",
    "geojson_layers",
    "iter_features",
    "iter_geojson_layers",
    "read_feature_collection",
    "typed_column",
    "write_layers",
    "write_shapefile",
]

SHAPEFILE_PARTS = (".shp", ".shx", ".dbf", ".prj", ".cpg")

# one GIS layer (or a part of one): its name, shapely geometries (N,), property columns (N,)
# each, geometry type ("... Z" where the geometries have heights)
Layer = tuple[str, np.ndarray, dict[str, np.ndarray], str]

# features a part of a GIS layer holds when the GeoPackage and KML copies are written: an
# hour's footprints (18,000 polygons) go 2,000 at a time, so what a copy holds does not grow
# with the flight (the hour's GeoPackage copy rose 35 MB above where it began, its footprints
# made into one layer at once and its flight path a line through every frame: measured)
LAYER_PART_FEATURES = 2000


GEOJSON_GEOMETRIES = frozenset(
    ("Point", "MultiPoint", "LineString", "MultiLineString", "Polygon", "MultiPolygon")
)


def _geometry_hook(obj: dict) -> object:
    """A GeoJSON geometry object as a shapely geometry the moment the parser has read it, so
    that its coordinates' Python lists are freed feature by feature (every other object as
    it is)."""
    if "coordinates" in obj and obj.get("type") in GEOJSON_GEOMETRIES:
        return shapely.geometry.shape(obj)
    if obj.get("type") == "GeometryCollection" and "geometries" in obj:
        return shapely.GeometryCollection(list(obj["geometries"]))
    return obj


def read_feature_collection(path: str | Path) -> dict:
    """A GeoJSON file parsed with every geometry object already a shapely geometry.

    An hour's ``footprints.geojson`` (18,000 polygons) and ``flight_path.geojson`` (90,000
    positions) parsed whole into Python lists peaked at 103 MB above what the process held;
    here only one feature's lists live at a time. Raises ``ValueError``
    (``json.JSONDecodeError``) on text that is not JSON and ``shapely.errors.GEOSException``
    or ``ValueError`` on a geometry shapely cannot make."""
    return json.loads(Path(path).read_text(), object_hook=_geometry_hook)


_BLANK = re.compile(r"[ \t\n\r]*")  # JSON's whitespace


# characters of a GeoJSON file read at a time by iter_features: read whole, an hour's
# footprints.geojson (12 MB) is held as bytes and then as text, for every copy that reads it
READ_CHARS = 1 << 20


class _Text:
    """A text file's characters, read ``read_chars`` at a time as the parser asks; what it
    has passed is let go of (``drop``)."""

    def __init__(self, fh: IO[str], read_chars: int) -> None:
        self.fh, self.read_chars = fh, max(1, read_chars)
        self.text, self.eof = "", False

    def more(self) -> bool:
        """Read on (at least as much again as is held, so one long value costs reads in
        proportion to its length); False at the end of the file."""
        if self.eof:
            return False
        got = self.fh.read(max(self.read_chars, len(self.text)))
        self.eof = not got
        self.text += got
        return bool(got)

    def drop(self, i: int) -> int:
        """Let go of the characters before ``i``; returns ``i`` in the text that is left."""
        if i >= self.read_chars:
            self.text = self.text[i:]
            return 0
        return i


def _features_of(src: _Text) -> Iterator[dict]:
    """The parser of :func:`iter_features` over ``src``; a JSON error's place is in
    ``src``'s current text."""
    with_geoms = json.JSONDecoder(object_hook=_geometry_hook)
    plain = json.JSONDecoder()

    def blank(i: int) -> int:
        while True:
            m = _BLANK.match(src.text, i)
            j = m.end() if m else i
            if j < len(src.text) or not src.more():
                return j

    def expect(i: int, chars: str) -> int:
        i = blank(i)
        if i >= len(src.text) or src.text[i] not in chars:
            raise json.JSONDecodeError(f"expected one of {chars!r}", src.text, i)
        return i

    def decode(decoder: json.JSONDecoder, i: int) -> tuple[object, int]:
        # a value is taken only where it ends before the text read so far does (a number
        # cut at the end of a read would parse) or the file has ended
        while True:
            try:
                value, j = decoder.raw_decode(src.text, i)
            except json.JSONDecodeError:
                if src.more():
                    continue
                raise
            if j < len(src.text) or not src.more():
                return value, j

    i = expect(0, "{") + 1
    i = expect(i, '}"')  # (the text may grow in expect: the index first)
    if src.text[i] == "}":
        return
    while True:
        key, i = decode(plain, expect(i, '"'))
        i = blank(expect(i, ":") + 1)
        if key == "features" and src.text.startswith("[", i):
            i = expect(i + 1, "]{")
            if src.text[i] == "]":
                i += 1
            else:
                while True:
                    feature, i = decode(with_geoms, expect(i, "{"))
                    yield feature  # type: ignore[misc]
                    del feature  # before the next one is made
                    i = src.drop(expect(i, ",]")) + 1
                    if src.text[i - 1] == "]":
                        break
        else:
            _, i = decode(plain, i)
        i = expect(i, ",}") + 1
        if src.text[i - 1] == "}":
            break
    if blank(i) != len(src.text):
        raise json.JSONDecodeError("extra data", src.text, i)


def iter_features(path: str | Path, read_chars: int = READ_CHARS) -> Iterator[dict]:
    """The features of a GeoJSON FeatureCollection file one at a time, each geometry already
    a shapely geometry (as :func:`read_feature_collection`), so only one feature's objects
    and about ``read_chars`` of the file's text live at a time: the collection's other
    members are read and passed over. Raises ``json.JSONDecodeError`` (a ``ValueError``)
    where the text is not a JSON object, naming the character in the file."""
    with open(path, encoding="utf-8") as fh:
        try:
            yield from _features_of(_Text(fh, read_chars))
            return
        except json.JSONDecodeError:
            pass
    # a broken file: parsed again whole, so that the error names its place in the file
    text = Path(path).read_text(encoding="utf-8")
    whole = _Text(io.StringIO(text), len(text) + 1)  # read at once, never let go of
    for _ in _features_of(whole):
        pass
    raise json.JSONDecodeError("not a GeoJSON FeatureCollection", whole.text, 0)


def _scalar_columns(values: dict[str, list]) -> dict[str, np.ndarray]:
    """The typed columns of a layer's property values (see :func:`typed_column`)."""
    return {
        k: typed_column(k, vals)
        for k, vals in values.items()
        # per-vertex values (the flight's heights) stay in the GeoJSON only
        if not any(isinstance(v, list | dict) for v in vals)
    }


def _geojson_layer_parts(name: str, path: Path, part_features: int | None) -> Iterator[Layer]:
    """The layer of one GeoJSON file in parts of at most ``part_features`` features (None: one
    part), nothing where it has no feature; read a feature at a time.

    A layer that fits one part is read once. A longer one is read twice: first its
    properties, so that every part's columns have the whole layer's types and its geometry
    type the whole layer's dimension, then its geometries a part at a time."""
    geoms: list[shapely.Geometry] = []
    values: dict[str, list] = {}  # per property, in the order first met; None where absent
    gtype, has_z, n = "", False, 0  # n: the features read so far
    for f in iter_features(path):
        g = f["geometry"]
        gtype = gtype or g.geom_type
        has_z = has_z or bool(shapely.has_z(g))
        if part_features is None or n < part_features:
            geoms.append(g)
        else:
            geoms.clear()  # too long for one part: its geometries are read again in parts
        for k, v in (f.get("properties") or {}).items():
            values.setdefault(k, [None] * n).append(v)
        n += 1
        for col in values.values():
            if len(col) < n:
                col.append(None)
    if n == 0:
        return
    cols = _scalar_columns(values)
    del values
    gtype = f"{gtype} Z" if has_z else gtype
    if geoms:
        yield (name, np.array(geoms, dtype=object), cols, gtype)
        return
    assert part_features is not None
    start = 0
    for f in iter_features(path):
        geoms.append(f["geometry"])
        if len(geoms) == part_features or start + len(geoms) == n:
            stop = start + len(geoms)
            part = np.array(geoms, dtype=object)
            geoms.clear()
            yield (name, part, {k: c[start:stop] for k, c in cols.items()}, gtype)
            del part  # before the next part is made
            start = stop


def iter_geojson_layers(
    paths: dict[str, Path], part_features: int | None = None
) -> Iterator[Layer]:
    """(layer name, shapely geometries, property columns, geometry type) per GeoJSON file
    with a feature, made one at a time as the consumer asks: a consumer that lets go of each
    layer before the next holds one layer's worth, not a flight's.

    With ``part_features`` a layer comes in consecutive parts of at most that many features,
    each named as its layer, with the whole layer's column types and geometry type (" Z"
    where any geometry has a height): :func:`write_layers` and ``write_kml`` join them, so
    the copy holds a part's worth however long the flight (an hour's footprints are 18,000
    polygons)."""
    for name, path in paths.items():
        yield from _geojson_layer_parts(name, path, part_features)


def geojson_layers(paths: dict[str, Path]) -> list[Layer]:
    """Every layer of :func:`iter_geojson_layers` at once."""
    return list(iter_geojson_layers(paths))


def _is_int(v: object) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def typed_column(name: str, vals: list) -> np.ndarray:
    """A property column as GIS readers mean it: integers as int64 (a masked array where some
    are null), times (``*_utc`` ISO 8601 text) as datetime64[ms], other numbers as float64
    (null: NaN), anything else as text."""
    present = [v for v in vals if v is not None]
    if present and all(_is_int(v) for v in present):
        data = np.array([0 if v is None else int(v) for v in vals], np.int64)
        mask = np.array([v is None for v in vals])
        return np.ma.masked_array(data, mask) if mask.any() else data
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return np.array([np.nan if v is None else v for v in vals], float)
    if name.endswith("utc") and present and all(isinstance(v, str) for v in present):
        try:
            return np.array(
                [np.datetime64("NaT") if v is None else np.datetime64(v.rstrip("Z")) for v in vals],
                "datetime64[ms]",
            )
        except ValueError:
            pass
    return np.array(["" if v is None else str(v) for v in vals], dtype=object)


def _fields(cols: dict[str, np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray | None]]:
    """Field arrays and their null masks for pyogrio's raw writer."""
    data: list[np.ndarray] = []
    masks: list[np.ndarray | None] = []
    for c in cols.values():
        if isinstance(c, np.ma.MaskedArray):
            data.append(c.filled(0))
            masks.append(np.ma.getmaskarray(c))
        else:
            data.append(np.asarray(c))
            masks.append(None)
    return data, masks


def _raw_write(path: Path, driver: str):
    try:
        from pyogrio.raw import write
    except ImportError:
        raise InputFileError(
            f"{path}: writing {driver} needs pyogrio: pip install 'fieldcount[gis]'"
        ) from None
    return write


def write_shapefile(
    path: Path, geoms: np.ndarray, cols: dict[str, np.ndarray], gtype: str, crs: str
) -> Path:
    """One ESRI Shapefile (its .shp, .shx, .dbf, .prj, .cpg), written in a temporary folder and
    moved into place part by part, the .shp last, so a reader never finds a half-written one.
    Field names longer than 10 characters are cut (the format's limit)."""
    write = _raw_write(path, "ESRI Shapefile")
    path = Path(path)
    tmp_dir = path.with_name(f".{path.stem}.part")
    shutil.rmtree(tmp_dir, ignore_errors=True)
    tmp_dir.mkdir()
    try:
        tmp = tmp_dir / path.name
        data, masks = _fields(cols)
        write(
            str(tmp),
            shapely.to_wkb(geoms),
            data,
            [k[:10] for k in cols],
            field_mask=masks if any(m is not None for m in masks) else None,
            crs=crs,
            driver="ESRI Shapefile",
            geometry_type=gtype,
            encoding="UTF-8",
        )
        for ext in sorted(SHAPEFILE_PARTS, key=lambda e: e == ".shp"):
            part = tmp.with_suffix(ext)
            if part.exists():
                os.replace(part, path.with_suffix(ext))
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
    return path


def write_layers(path: Path, layers: Iterable[Layer], driver: str) -> int:
    """All layers into one file (``driver`` 'GPKG' or 'KML'), atomically, taking them one at a
    time (a generator keeps one in memory); a part that follows a part of the same name is
    appended to its layer (:func:`iter_geojson_layers`). Returns how many layers. No layer: no
    file."""
    write = _raw_write(path, driver)
    it = iter(layers)
    layer = next(it, None)
    if layer is None:
        return 0
    n, previous = 0, None
    with atomic_output(path) as tmp:
        while layer is not None:
            name, geoms, cols, gtype = layer
            layer = None  # each part is let go of before the next is made
            if not gtype.endswith(" Z") and shapely.has_z(geoms).any():
                gtype = f"{gtype} Z"
            data, masks = _fields(cols)
            # a GeoPackage takes each new layer as it is; KML layers are appended to the
            # document, and a layer's later parts to the layer
            write(
                str(tmp),
                shapely.to_wkb(geoms),
                data,
                list(cols.keys()),
                field_mask=masks if any(m is not None for m in masks) else None,
                crs="EPSG:4326",
                driver=driver,
                layer=name,
                geometry_type=gtype,
                append=name == previous or (driver == "KML" and tmp.exists()),
                # GeoPackage 1.2: read by every GDAL since 2.2 (1.4 makes GDAL 3.6 warn)
                dataset_options={"VERSION": "1.2"}
                if driver == "GPKG" and not tmp.exists()
                else None,
            )
            n += name != previous
            previous = name
            del geoms, cols, data, masks
            layer = next(it, None)
    return n

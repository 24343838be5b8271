"""GeoPackage and KML copies of the GeoJSON layers (pyogrio, the ``gis`` extra).

The GeoJSON files are the source of truth; each becomes one layer (same geometry, same
properties) of ``results.gpkg`` (GIS software, variable-rate controllers) and of a KML (Google
Earth). Files are written under a temporary name and renamed.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import shapely

from ..errors import InputFileError
from ..outputs import atomic_output

__all__ = [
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

# one GIS layer: its name, shapely geometries (N,), property columns (N,) each, geometry type
Layer = tuple[str, np.ndarray, dict[str, np.ndarray], str]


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


def _after_blank(text: str, i: int) -> int:
    m = _BLANK.match(text, i)
    return m.end() if m else i


def iter_features(path: str | Path) -> Iterator[dict]:
    """The features of a GeoJSON FeatureCollection file one at a time, each geometry already
    a shapely geometry (as :func:`read_feature_collection`), so only one feature's objects
    live at a time besides the file's text: the collection's other members are read and
    passed over. Raises ``json.JSONDecodeError`` (a ``ValueError``) where the text is not a
    JSON object, naming the character."""
    text = Path(path).read_text()
    with_geoms = json.JSONDecoder(object_hook=_geometry_hook)
    plain = json.JSONDecoder()

    def expect(i: int, chars: str) -> int:
        i = _after_blank(text, i)
        if i >= len(text) or text[i] not in chars:
            raise json.JSONDecodeError(f"expected one of {chars!r}", text, i)
        return i

    i = expect(0, "{") + 1
    if text[expect(i, '}"')] == "}":
        return
    while True:
        key, i = plain.raw_decode(text, expect(i, '"'))
        i = _after_blank(text, expect(i, ":") + 1)
        if key == "features" and text.startswith("[", i):
            i = expect(i + 1, "]{")
            if text[i] == "]":
                i += 1
            else:
                while True:
                    feature, i = with_geoms.raw_decode(text, expect(i, "{"))
                    yield feature
                    del feature  # before the next one is made
                    i = expect(i, ",]")
                    i += 1
                    if text[i - 1] == "]":
                        break
        else:
            _, i = plain.raw_decode(text, i)
        i = expect(i, ",}") + 1
        if text[i - 1] == "}":
            break
    if _after_blank(text, i) != len(text):
        raise json.JSONDecodeError("extra data", text, i)


def _geojson_layer(name: str, path: Path) -> Layer | None:
    """The layer of one GeoJSON file (None: it has no feature), read a feature at a time."""
    geoms: list[shapely.Geometry] = []
    values: dict[str, list] = {}  # per property, in the order first met; None where absent
    for n, f in enumerate(iter_features(path)):
        geoms.append(f["geometry"])
        for k, v in (f.get("properties") or {}).items():
            values.setdefault(k, [None] * n).append(v)
        for col in values.values():
            if len(col) == n:
                col.append(None)
    if not geoms:
        return None
    cols = {
        k: typed_column(k, vals)
        for k, vals in values.items()
        # per-vertex values (the flight's heights) stay in the GeoJSON only
        if not any(isinstance(v, list | dict) for v in vals)
    }
    return (name, np.array(geoms, dtype=object), cols, geoms[0].geom_type)


def iter_geojson_layers(paths: dict[str, Path]) -> Iterator[Layer]:
    """(layer name, shapely geometries, property columns, geometry type) per GeoJSON file
    with a feature, made one at a time as the consumer asks: a consumer that lets go of each
    layer before the next holds one layer's worth, not a flight's (an hour's footprints are
    18,000 polygons)."""
    for name, path in paths.items():
        layer = _geojson_layer(name, path)
        if layer is not None:
            yield layer
        del layer  # before the next file is parsed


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
    time (a generator keeps one in memory); returns how many. No layer: no file."""
    write = _raw_write(path, driver)
    it = iter(layers)
    layer = next(it, None)
    if layer is None:
        return 0
    n = 0
    with atomic_output(path) as tmp:
        while layer is not None:
            name, geoms, cols, gtype = layer
            layer = None  # each layer is let go of before the next is made
            if shapely.has_z(geoms).any():
                gtype = f"{gtype} Z"
            data, masks = _fields(cols)
            # a GeoPackage takes each new layer as it is; KML layers are appended to the document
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
                append=driver == "KML" and tmp.exists(),
                # GeoPackage 1.2: read by every GDAL since 2.2 (1.4 makes GDAL 3.6 warn)
                dataset_options={"VERSION": "1.2"}
                if driver == "GPKG" and not tmp.exists()
                else None,
            )
            n += 1
            del geoms, cols, data, masks
            layer = next(it, None)
    return n

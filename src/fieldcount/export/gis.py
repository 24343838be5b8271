"""GeoPackage and KML copies of the GeoJSON layers (pyogrio, the ``gis`` extra).

The GeoJSON files are the source of truth; each becomes one layer (same geometry, same
properties) of ``results.gpkg`` (GIS software, variable-rate controllers) and of a KML (Google
Earth). Files are written under a temporary name and renamed.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import shapely

from ..errors import InputFileError
from ..outputs import atomic_output

__all__ = ["geojson_layers", "write_layers", "write_shapefile"]

SHAPEFILE_PARTS = (".shp", ".shx", ".dbf", ".prj", ".cpg")


def geojson_layers(
    paths: dict[str, Path],
) -> list[tuple[str, np.ndarray, dict[str, np.ndarray], str]]:
    """(layer name, shapely geometries, property columns, geometry type) per GeoJSON file."""
    layers = []
    for name, path in paths.items():
        fc = json.loads(Path(path).read_text())
        feats = fc.get("features", [])
        if not feats:
            continue
        geoms = np.array([shapely.geometry.shape(f["geometry"]) for f in feats], dtype=object)
        keys: list[str] = []
        for f in feats:
            for k in f.get("properties", {}):
                if k not in keys:
                    keys.append(k)
        cols = {}
        for k in keys:
            vals = [f.get("properties", {}).get(k) for f in feats]
            if all(
                isinstance(v, int | float) and not isinstance(v, bool) or v is None for v in vals
            ):
                cols[k] = np.array([np.nan if v is None else v for v in vals], float)
            else:
                cols[k] = np.array(["" if v is None else str(v) for v in vals], dtype=object)
        layers.append((name, geoms, cols, feats[0]["geometry"]["type"]))
    return layers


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
        write(
            str(tmp),
            shapely.to_wkb(geoms),
            list(cols.values()),
            [k[:10] for k in cols],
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


def write_layers(path: Path, layers, driver: str) -> Path:
    """All layers into one file (``driver`` 'GPKG' or 'KML'), atomically."""
    write = _raw_write(path, driver)
    with atomic_output(path) as tmp:
        for name, geoms, cols, gtype in layers:
            if shapely.has_z(geoms).any():
                gtype = f"{gtype} Z"
            # a GeoPackage takes each new layer as it is; KML layers are appended to the document
            write(
                str(tmp),
                shapely.to_wkb(geoms),
                list(cols.values()),
                list(cols.keys()),
                crs="EPSG:4326",
                driver=driver,
                layer=name,
                geometry_type=gtype,
                append=driver == "KML" and tmp.exists(),
            )
    return path

"""A results folder's analytics files: reading back ``trees.csv`` and the coverage, writing
``missing.geojson``, ``density.tif``, ``density.geojson``, ``zones.shp``/``zones.gpkg``,
``report.html``, the trees with their row and position, and the analytics section of
``summary.json``. ``fieldcount process`` calls ``build_report`` on its own outputs,
``fieldcount report`` on a finished run, so both give the same files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely
import shapely.errors
from pyproj import CRS, Transformer

from ..analysis.analyse import Analytics, analyse, reproject
from ..analysis.health import assess_health
from ..config import Settings
from ..errors import InputFileError
from ..inputs import read_result_json, read_table
from ..memory import release_freed_memory
from ..outputs import points_feature_collection, write_csv_atomic, write_json_atomic
from ..sizes import SIZE_CLASSES
from .report import write_report
from .summary import RunSummary, read_summary

if TYPE_CHECKING:
    from .gis import Layer

__all__ = [
    "build_report",
    "read_surveyed_area",
    "read_trees_table",
    "surveyed_area",
    "trees_columns",
    "write_analytics",
    "write_results",
]


# --------------------------------------------------------------------------------------------
# Reading a results folder


TREE_TABLE_REQUIRED = ("id", "lat", "lon", "diameter_m", "size_class", "observations")


def read_trees_table(path: Path) -> dict[str, np.ndarray]:
    """``trees.csv`` as columns: id, lat, lon, diameter_m (NaN where unknown), observations."""
    return _tree_columns(read_table(path, TREE_TABLE_REQUIRED), path)


def trees_columns(header: list[str], rows: list[list]) -> dict[str, np.ndarray]:
    """Rows of ``trees.csv`` in memory as ``read_trees_table`` gives them back from the file
    (the cells' text, the numbers as written), so that a run's analytics and a later
    ``fieldcount report`` work on the same values."""
    cols = {
        c: np.asarray(["" if r[j] is None else str(r[j]).strip() for r in rows], dtype=object)
        for j, c in enumerate(header)
    }
    return _tree_columns(cols, Path("trees.csv"))


def _tree_columns(cols: dict[str, np.ndarray], path: Path) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {k: v for k, v in cols.items()}
    for name in ("lat", "lon", "diameter_m"):
        vals = []
        for i, v in enumerate(cols[name]):
            try:
                vals.append(float(v) if v != "" else np.nan)
            except ValueError:
                raise InputFileError(
                    f"{path}: line {i + 2}: column '{name}': expected a number, got {v!r}"
                ) from None
        out[name] = np.array(vals, float)
    bad = ~(np.abs(out["lat"]) <= 90) | ~(np.abs(out["lon"]) <= 180)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputFileError(f"{path}: line {i + 2}: expected a latitude and longitude in range")
    return out


def _read_geojson(path: Path) -> dict:
    fc = read_result_json(path, "GeoJSON")
    if not isinstance(fc, dict) or fc.get("type") != "FeatureCollection":
        raise InputFileError(f"{path}: expected a GeoJSON FeatureCollection")
    return fc


def read_surveyed_area(results: Path) -> shapely.Geometry:
    """The area the frames saw (lon/lat): ``coverage.geojson``, else the union of the footprints
    that ``footprints.geojson`` kept (a results folder from an older version)."""
    path = results / "coverage.geojson"
    if not path.exists():
        path = results / "footprints.geojson"
    return surveyed_area(_read_geojson(path), path)


def surveyed_area(fc: dict, path: Path) -> shapely.Geometry:
    """The union of a FeatureCollection's geometries (lon/lat); ``path`` names it in errors."""
    try:
        geoms = [shapely.geometry.shape(f["geometry"]) for f in fc["features"]]
    except (KeyError, TypeError, ValueError, shapely.errors.GEOSException) as exc:
        raise InputFileError(f"{path}: a feature without a valid geometry ({exc})") from None
    return shapely.union_all(geoms) if geoms else shapely.Polygon()


# --------------------------------------------------------------------------------------------
# Writing


@functools.lru_cache(maxsize=8)
def _to_wgs84(crs: CRS) -> Transformer:
    return Transformer.from_crs(crs, "EPSG:4326", always_xy=True)


def _lonlat(an: Analytics, geom):
    """Grid metres to lon/lat: one geometry, or an array of them in one call."""
    return reproject(geom, _to_wgs84(an.crs))


def _rounded(geom: shapely.Geometry) -> dict:
    """A GeoJSON geometry with coordinates rounded to 1e-9 degrees (0.1 mm)."""
    return shapely.geometry.mapping(shapely.set_precision(geom, 1e-9))


def _number(v: object) -> int | float | str | None:
    """A CSV cell as the number it holds (int, float), None when empty, else the text."""
    if v is None or v == "":
        return None
    if isinstance(v, int | float | np.integer | np.floating):
        return v.item() if isinstance(v, np.generic) else v
    text = str(v)
    try:
        return int(text)
    except ValueError:
        try:
            f = float(text)
            return f if np.isfinite(f) else None
        except ValueError:
            return text


def _write_trees(out: Path, trees: dict[str, np.ndarray], an: Analytics) -> None:
    n = len(trees["lat"])
    lat_row, lat_pos = an.lattice.row, an.lattice.position
    base = ("id", "lat", "lon", "diameter_m", "size_class", "observations")
    extra = [k for k in trees if k not in (*base, "row", "position")]  # e.g. tracks, flights
    header = [*base, *extra, "row", "position"]

    def num(v: float) -> float | str:
        return round(float(v), 3) if np.isfinite(v) else ""

    rows = []
    props = []
    for i in range(n):
        r = int(lat_row[i]) if lat_row[i] > 0 else ""
        p = int(lat_pos[i]) if lat_pos[i] > 0 else ""
        row = [
            trees["id"][i],
            f"{trees['lat'][i]:.9f}",
            f"{trees['lon'][i]:.9f}",
            num(trees["diameter_m"][i]),
            an.size_class[i],
            trees["observations"][i],
        ]
        row += [trees[k][i] for k in extra]
        rows.append([*row, r, p])
        props.append(
            {
                "id": int(trees["id"][i]),
                "diameter_m": num(trees["diameter_m"][i])
                if np.isfinite(trees["diameter_m"][i])
                else None,
                "size_class": str(an.size_class[i]),
                "observations": int(trees["observations"][i]),
                "row": r if r != "" else None,
                "position": p if p != "" else None,
                **{k: _number(trees[k][i]) for k in extra},  # tracks, ce90_m, flights...
            }
        )
    write_csv_atomic(out / "trees.csv", header, rows)
    write_json_atomic(
        out / "trees.geojson", points_feature_collection(trees["lat"], trees["lon"], props)
    )


def _density_features(an: Analytics) -> list[dict]:
    g = an.grid
    ii, jj = np.nonzero(g.covered)
    cells = _lonlat(an, g.cell_boxes()[ii, jj]) if len(ii) else []
    feats = []
    for i, j, cell in zip(ii, jj, cells, strict=True):
        props = {
            "row": int(i),
            "col": int(j),
            "trees": int(g.count[i, j]),
            "trees_per_ha": round(float(g.count[i, j] / g.cell_ha), 3),
            "coverage": round(float(g.coverage[i, j]), 4),
        }
        for c in SIZE_CLASSES:
            props[f"trees_{c}"] = int(g.class_count[c][i, j])
        feats.append({"type": "Feature", "geometry": _rounded(cell), "properties": props})
    return feats


def _zone_layer(an: Analytics) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    geoms = np.array([_lonlat(an, z.geometry) for z in an.zones], dtype=object)
    cols = {
        "zone": np.array([z.name for z in an.zones], dtype=object),
        "rate": np.array([z.rate for z in an.zones], float),
        "unit": np.array([z.unit for z in an.zones], dtype=object),
        "area_ha": np.array([z.area_m2 / 1e4 for z in an.zones], float),
        "trees": np.array([z.trees for z in an.zones], float),
    }
    return geoms, cols


def _floats_or_nan(cells: np.ndarray) -> np.ndarray:
    """A column of text cells as numbers, NaN for an empty or non-numeric one."""
    out = np.full(len(cells), np.nan)
    for i, v in enumerate(cells):
        with contextlib.suppress(TypeError, ValueError):
            out[i] = float(v)
    return out


def write_analytics(out: Path, trees: dict[str, np.ndarray], an: Analytics, st: Settings) -> list:
    """The analytics files of ``an`` into ``out``; returns notes on what was not written."""
    from .gis import LAYER_PART_FEATURES, iter_geojson_layers, write_layers, write_shapefile
    from .kml import write_kml

    notes: list[str] = []
    _write_trees(out, trees, an)
    missing_props = [
        {"row": int(r), "position": int(p)}
        for r, p in zip(an.missing_row, an.missing_position, strict=True)
    ]
    write_json_atomic(
        out / "missing.geojson",
        points_feature_collection(an.missing_lat, an.missing_lon, missing_props),
    )
    write_json_atomic(
        out / "density.geojson", {"type": "FeatureCollection", "features": _density_features(an)}
    )
    if "geotiff" in st.output.formats:
        try:
            from .raster import write_density_tif

            write_density_tif(out / "density.tif", an.grid, an.crs.to_wkt())
        except InputFileError as exc:
            notes.append(f"density.tif skipped: {exc}")
        if an.crown_height_m is not None:
            try:
                from .raster import write_height_tif

                write_height_tif(
                    out / "canopy_height.tif",
                    an.tree_xy_m,
                    trees["diameter_m"],
                    an.crown_height_m,
                    an.surveyed_m,
                    an.crs.to_wkt(),
                )
            except InputFileError as exc:
                notes.append(f"canopy_height.tif skipped: {exc}")
    try:
        import pyogrio  # noqa: F401

        have_ogr = True
    except ImportError:
        have_ogr = False
        notes.append("GIS layers skipped: pyogrio is not installed (pip install 'fieldcount[gis]')")
    zone_layer = _zone_layer(an) if have_ogr and an.zones else None
    if zone_layer is not None:
        geoms, cols = zone_layer
        write_shapefile(out / "zones.shp", geoms, cols, "MultiPolygon", "EPSG:4326")
        write_layers(out / "zones.gpkg", [("zones", geoms, cols, "MultiPolygon")], "GPKG")
    if have_ogr:
        names = ("trees", "missing", "density", "footprints", "flight_path", "coverage")
        paths = {n: out / f"{n}.geojson" for n in names if (out / f"{n}.geojson").exists()}
        extra = [("zones", *zone_layer, "MultiPolygon")] if zone_layer is not None else []

        def layers() -> Iterator[Layer]:
            # made afresh for each file, one part of a layer at a time: an hour's flight does
            # not hold its footprints (parsed, and as the GeoPackage's or KML's text)
            return itertools.chain(iter_geojson_layers(paths, LAYER_PART_FEATURES), extra)

        for fmt, driver in (("gpkg", "GPKG"), ("kml", "KML")):
            if fmt not in st.output.formats:
                continue
            if fmt == "kml":
                written = write_kml(out / "results.kml", layers())
            else:
                written = write_layers(out / f"results.{fmt}", layers(), driver)
            release_freed_memory()  # the layers' parse, before the next copy and the report
            if not written:
                (out / f"results.{fmt}").unlink(missing_ok=True)
                notes.append(f"results.{fmt} not written: no layer has a feature")
    return notes


def _health(summary: RunSummary, trees: int, section: dict) -> dict[str, Any]:
    """The run's health verdict from its summary and these analytics (see health.py)."""
    given = summary.frames if isinstance(summary.frames, dict) else {}
    frames = given if "processed" in given else None
    overlap = summary.time_overlap if isinstance(summary.time_overlap, dict) else {}
    survey = summary.survey if isinstance(summary.survey, dict) else {}
    return assess_health(
        trees,
        None if frames is None else int(frames["processed"] or 0),
        0 if frames is None else int(frames.get("detections", 0) or 0),
        overlap.get("share"),
        str(overlap.get("likely_cause", "")),
        section.get("missing_trees") if section.get("planting_grid", {}).get("found") else None,
        survey.get("ground_level_filter") == "stood_aside",
        _trees_with_height(survey),
    )


def _trees_with_height(survey: dict) -> int | None:
    """How many trees have a crown height, where the ground-level filter judged them
    (``survey.ground_level_filter`` "on"); None otherwise or where not recorded."""
    heights = survey.get("crown_heights")
    if survey.get("ground_level_filter") != "on" or not isinstance(heights, dict):
        return None
    n = heights.get("trees_with_height")
    return int(n) if isinstance(n, int | float) else None


def build_report(
    results: str | Path,
    settings: Settings | None = None,
    *,
    html: bool | None = None,
) -> dict:
    """Rebuild the analytics and the report of a results folder (see module doc); returns the
    analytics section written into ``summary.json``."""
    out = Path(results)
    if not out.is_dir():
        raise InputFileError(f"{out}: not a folder (expected a fieldcount results folder)")
    summary_path = out / "summary.json"
    summary = read_summary(summary_path)
    trees = read_trees_table(out / "trees.csv")
    section = write_results(out, summary, trees, read_surveyed_area(out), settings, html=html)
    summary.write(summary_path)
    return section


def write_results(
    out: Path,
    summary: RunSummary,
    trees: dict[str, np.ndarray],
    surveyed_lonlat: shapely.Geometry,
    settings: Settings | None = None,
    *,
    html: bool | None = None,
) -> dict:
    """The analytics of ``trees`` (columns as ``read_trees_table`` gives them) over the surveyed
    area, their files and the report into ``out``, and their sections into ``summary`` (which
    the caller writes, once); returns the analytics section."""
    st = settings or Settings()
    heights = _floats_or_nan(trees["crown_height_m"]) if "crown_height_m" in trees else None
    an = analyse(
        trees["lat"],
        trees["lon"],
        trees["diameter_m"],
        surveyed_lonlat,
        st.survey,
        st.zones,
        crown_height_m=heights,
    )
    release_freed_memory()  # the analyses' grids and distance tables
    notes = write_analytics(out, trees, an, st)
    section = an.to_dict()
    section["notes"] = notes
    classes = {c: int((an.size_class == c).sum()) for c in SIZE_CLASSES}
    summary.counts["size_classes"] = classes
    summary.analytics = section
    summary.output_notes = notes
    # one area figure: the surveyed area these analytics use (the simplified coverage)
    summary.area_covered_ha = section["surveyed_area_ha"]
    summary.health = _health(summary, len(trees["lat"]), section)
    summary.settings_report = {
        "survey": dataclasses.asdict(st.survey),
        "zones": dataclasses.asdict(st.zones),
    }
    if html if html is not None else "html" in st.output.formats:
        write_report(out / "report.html", summary.to_dict(), an, out)
    names = {p.name for p in out.iterdir() if not p.name.startswith(".")}
    summary.outputs = sorted(names | {"summary.json"})
    return section

"""The GIS files read back as meant: typed fields (pyogrio, and GDAL's ogrinfo where Debian's
gdal-bin is installed), the coverage layer, named and styled KML placemarks, a 2D flight path
with its AMSL heights as a property, one area figure, file names instead of paths."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pyogrio = pytest.importorskip("pyogrio")

KML = "{http://www.opengis.net/kml/2.2}"


def test_geopackage_fields_are_typed(demo_results):
    res = demo_results[0] / "results.gpkg"
    layers = {name for name, _ in pyogrio.list_layers(res)}
    assert {"trees", "missing", "density", "footprints", "flight_path", "coverage"} <= layers
    trees = pyogrio.read_info(res, layer="trees")
    types = dict(zip(trees["fields"], trees["dtypes"], strict=True))
    assert types["id"] == "int64" and types["observations"] == "int64"
    assert types["row"] == "int64" and types["diameter_m"] == "float64"
    assert types["ce90_m"] == "float64" and types["tracks"] == "int64"
    fp = pyogrio.read_info(res, layer="footprints")
    assert dict(zip(fp["fields"], fp["dtypes"], strict=True))["time_utc"].startswith("datetime64")


@pytest.mark.skipif(shutil.which("ogrinfo") is None, reason="needs Debian's gdal-bin")
def test_ogrinfo_reads_the_types(demo_results):
    res = demo_results[0]
    out = subprocess.run(
        ["ogrinfo", "-so", str(res / "results.gpkg"), "trees"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert "id: Integer" in out.stdout and "row: Integer" in out.stdout
    assert "diameter_m: Real" in out.stdout
    assert "1.4" not in out.stderr  # no version warning on older GDAL
    fp = subprocess.run(
        ["ogrinfo", "-so", str(res / "results.gpkg"), "footprints"], capture_output=True, text=True
    )
    assert "time_utc: DateTime" in fp.stdout
    kml = subprocess.run(
        ["ogrinfo", "-so", str(res / "results.kml"), "trees"], capture_output=True, text=True
    )
    assert kml.returncode == 0, kml.stderr
    # GDAL's LIBKML driver may show the schema's tree_id as its feature id field
    assert re.search(r"\b(tree_)?id: Integer", kml.stdout) and "observations: Integer" in kml.stdout
    assert "ce90_m: Real" in kml.stdout and "timestamp: DateTime" in kml.stdout


def test_kml_placemarks_named_and_styled(demo_results):
    root = ET.parse(demo_results[0] / "results.kml").getroot()
    doc = root.find(f"{KML}Document")
    styles = {s.get("id") for s in doc.findall(f"{KML}Style")}
    assert {"tree_small", "tree_young", "tree_large", "missing"} <= styles
    folders = {f.findtext(f"{KML}name"): f for f in doc.findall(f"{KML}Folder")}
    trees = folders["trees"].findall(f"{KML}Placemark")
    assert trees and all(p.findtext(f"{KML}name").startswith("tree ") for p in trees)
    classes = {p.findtext(f"{KML}styleUrl") for p in trees}
    assert classes <= {"#tree_small", "#tree_young", "#tree_large"}
    foot = folders["footprints"].find(f"{KML}Placemark")
    assert foot.find(f"{KML}TimeStamp/{KML}when").text.endswith("Z")


def test_flight_path_heights_and_summary(demo_results):
    res = demo_results[0]
    line = json.loads((res / "flight_path.geojson").read_text())["features"][0]
    coords = line["geometry"]["coordinates"]
    assert all(len(c) == 2 for c in coords)  # no ellipsoidal-looking AMSL heights
    assert len(line["properties"]["alt_amsl_m"]) == len(coords)
    s = json.loads((res / "summary.json").read_text())
    assert s["area_covered_ha"] == s["analytics"]["surveyed_area_ha"]
    assert "/" not in s["inputs"]["video"] and "/" not in s["inputs"]["telemetry"]


def test_every_tree_has_a_position_uncertainty(demo_results):
    import csv

    res, flight, _ = demo_results
    rows = list(csv.DictReader((res / "trees.csv").open()))
    ce90 = [float(r["ce90_m"]) for r in rows]
    assert rows and all(0.0 < c < 2.0 for c in ce90)
    feats = json.loads((res / "trees.geojson").read_text())["features"]
    assert all(f["properties"]["ce90_m"] > 0 for f in feats)
    # honest: the true errors of the demo flight mostly fall inside the stated CE90
    from fieldcount.evaluate import evaluate

    ev = evaluate(res, flight)
    assert ev.trees.ce90_m <= 1.5 * float(np.median(ce90))


def test_layers_read_feature_by_feature_equal_a_whole_parse(demo_results, tmp_path):
    """read_feature_collection makes each geometry as the parser meets it: the same shapely
    geometries and properties as parsing the whole file first, for every layer of a run and
    for the geometry kinds a run does not write."""
    import shapely
    from shapely.geometry import shape

    from fieldcount.export.gis import geojson_layers, read_feature_collection

    odd = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {
                    "type": "GeometryCollection",
                    "geometries": [
                        {"type": "Point", "coordinates": [150.0, -34.0]},
                        {"type": "LineString", "coordinates": [[150.0, -34.0], [150.1, -34.1]]},
                    ],
                },
                # a property that looks like a geometry but is not one of GeoJSON's kinds
                "properties": {"note": {"type": "survey", "coordinates": [1, 2]}},
            },
            {
                "type": "Feature",
                "geometry": {"type": "MultiPoint", "coordinates": [[150.0, -34.0], [151, -35]]},
                "properties": {"note": None},
            },
        ],
    }
    (tmp_path / "odd.geojson").write_text(json.dumps(odd))
    paths = sorted(demo_results[0].glob("*.geojson")) + [tmp_path / "odd.geojson"]
    assert len(paths) >= 6
    for path in paths:
        whole = json.loads(path.read_text())
        streamed = read_feature_collection(path)
        assert len(streamed["features"]) == len(whole["features"]), path.name
        for a, b in zip(streamed["features"], whole["features"], strict=True):
            assert shapely.equals_exact(a["geometry"], shape(b["geometry"]), 0.0), path.name
            assert a["properties"] == b["properties"]
    (name, geoms, cols, kind), *_ = geojson_layers(
        {"footprints": paths[0].parent / "footprints.geojson"}
    )
    assert name == "footprints" and kind == "Polygon" and len(geoms) == len(cols["frame"])

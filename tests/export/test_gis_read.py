"""Reading GeoJSON a feature at a time (export.gis.iter_features, the GIS copy's layers): the
same features as a whole parse, however the file is laid out, and a clear error on a broken
one. Needs no pyogrio."""

from __future__ import annotations

import json

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import shape

from fieldcount.export.gis import geojson_layers, iter_features, iter_geojson_layers

coord = st.floats(-180, 180, allow_nan=False, width=32).map(float)
point = st.lists(coord, min_size=2, max_size=2)  # shapely wants one dimension per geometry
geometry = st.one_of(
    st.builds(lambda c: {"type": "Point", "coordinates": c}, point),
    st.builds(lambda c: {"type": "LineString", "coordinates": c}, st.lists(point, min_size=2)),
    st.builds(
        lambda c: {"type": "Polygon", "coordinates": [[c[0], c[1], c[2], c[0]]]},
        st.lists(point, min_size=3, max_size=3),
    ),
)
value = st.one_of(
    st.none(), st.integers(-(2**40), 2**40), st.floats(allow_nan=False), st.text(max_size=8)
)
properties = st.one_of(st.none(), st.dictionaries(st.sampled_from("abc"), value, max_size=3))
feature = st.fixed_dictionaries(
    {"type": st.just("Feature"), "geometry": geometry, "properties": properties}
)


@settings(max_examples=60, deadline=None)
@given(
    feats=st.lists(feature, max_size=6),
    before=st.booleans(),
    indent=st.sampled_from([None, 0, 2]),
    sep=st.sampled_from([(", ", ": "), (",", ":")]),
    read_chars=st.sampled_from([1, 3, 17, 1 << 20]),
)
def test_features_one_at_a_time_equal_a_whole_parse(
    tmp_path_factory, feats, before, indent, sep, read_chars
):
    """Any layout json.dumps makes (indented or not, other members before or after the
    features), read a few characters at a time or at once: the same features, geometries as
    shapely."""
    # a number member: a read that ends inside it must not cut it
    extra = {
        "name": "x",
        "n": 123456789,
        "crs": {"type": "name", "properties": {"name": "EPSG:4326"}},
    }
    doc = {**extra, "type": "FeatureCollection", "features": feats}
    if not before:
        doc = {"type": "FeatureCollection", "features": feats, **extra}
    path = tmp_path_factory.mktemp("fc") / "a.geojson"
    path.write_text(json.dumps(doc, indent=indent, separators=sep))
    got = list(iter_features(path, read_chars))
    assert len(got) == len(feats)
    for a, b in zip(got, feats, strict=True):
        assert shapely.equals_exact(a["geometry"], shape(b["geometry"]), 0.0)
        assert a["properties"] == b["properties"]


@pytest.mark.parametrize(
    "text",
    [
        '{"type": "FeatureCollection", "features": [{"type": "Feature"',  # cut short
        '{"type": "FeatureCollection", "features": [] } x',  # trailing text
        '{"type": "FeatureCollection" "features": []}',  # a comma missing
        "[]",  # not an object
    ],
)
def test_a_broken_file_is_a_json_error_naming_the_place(tmp_path, text):
    """The error names the character in the file, however much of it was read at a time."""
    path = tmp_path / "bad.geojson"
    path.write_text(text)
    places = set()
    for read_chars in (1, 5, 1 << 20):
        with pytest.raises(json.JSONDecodeError) as e:
            list(iter_features(path, read_chars))
        assert e.value.pos > 0 or text == "[]"
        assert e.value.doc == text
        places.add(e.value.pos)
    assert len(places) == 1


def test_a_layer_pads_absent_properties_and_drops_per_vertex_ones(tmp_path):
    feats = [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [1, 2]},
         "properties": {"frame": 3, "h": [1.0, 2.0]}},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [3, 4]},
         "properties": None},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [5, 6]},
         "properties": {"t_utc": "2026-05-01T10:00:00Z", "frame": 7}},
    ]  # fmt: skip
    (tmp_path / "p.geojson").write_text(
        json.dumps({"type": "FeatureCollection", "features": feats})
    )
    (tmp_path / "e.geojson").write_text('{"type": "FeatureCollection", "features": []}')
    layers = geojson_layers({"p": tmp_path / "p.geojson", "e": tmp_path / "e.geojson"})
    assert len(layers) == 1  # no layer for a file without a feature
    name, geoms, cols, gtype = layers[0]
    assert name == "p" and gtype == "Point" and len(geoms) == 3
    assert list(cols) == ["frame", "t_utc"]  # first-met order; "h" is per vertex
    assert list(np.ma.getmaskarray(cols["frame"])) == [False, True, False]
    assert list(cols["frame"].filled(0)) == [3, 0, 7]
    assert cols["t_utc"].dtype == np.dtype("datetime64[ms]") and np.isnat(cols["t_utc"][0])


def test_a_long_layer_comes_in_parts_with_the_whole_layers_types(tmp_path):
    """Parts of at most N features, in order, named as the layer, whose columns are the whole
    layer's sliced: a property first met in the last part, or integers in one part and null in
    another, keep the whole layer's type; a height anywhere makes the layer "... Z"."""
    feats = [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [k, 2.0]},
         "properties": {"frame": None if k == 1 else k, "t_utc": f"2026-05-01T10:00:0{k}Z"}}
        for k in range(5)
    ] + [{"type": "Feature", "geometry": {"type": "Point", "coordinates": [9.0, 9.0, 1.0]},
          "properties": {"late": 0.5}}]  # fmt: skip
    path = tmp_path / "p.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    (whole,) = iter_geojson_layers({"p": path})
    for size in (1, 2, 4, 6, 100):
        parts = list(iter_geojson_layers({"p": path}, size))
        assert [len(g) for _, g, _, _ in parts] == [min(size, 6 - a) for a in range(0, 6, size)]
        assert {n for n, _, _, _ in parts} == {"p"}
        assert {t for _, _, _, t in parts} == {whole[3]} == {"Point Z"}
        got = np.concatenate([g for _, g, _, _ in parts])
        assert all(shapely.equals_exact(a, b, 0.0) for a, b in zip(got, whole[1], strict=True))
        for k, col in whole[2].items():
            joined = np.ma.concatenate([c[k] for _, _, c, _ in parts])
            assert all(c[k].dtype == col.dtype for _, _, c, _ in parts)
            assert list(np.ma.getmaskarray(joined)) == list(np.ma.getmaskarray(col))
            assert np.array_equal(np.ma.filled(joined, 0), np.ma.filled(col, 0), equal_nan=True)


def _parts(layer: tuple, size: int):
    name, geoms, cols, gtype = layer
    for a in range(0, len(geoms), size):
        yield (name, geoms[a : a + size], {k: c[a : a + size] for k, c in cols.items()}, gtype)


def _two_layers() -> list:
    trees = np.array([shapely.Point(150.0 + k / 100, -34.0) for k in range(7)], dtype=object)
    frames = np.ma.masked_array(np.arange(7), [k == 3 for k in range(7)])
    line = np.array([shapely.LineString([(150.0, -34.0), (150.1, -34.1)])], dtype=object)
    return [
        ("trees", trees, {"id": np.arange(7), "frame": frames}, "Point"),
        ("flight_path", line, {"frames": np.array([7])}, "LineString"),
    ]


def test_the_kml_of_parts_is_the_kml_of_the_whole_layers(tmp_path):
    from fieldcount.export.kml import write_kml

    assert write_kml(tmp_path / "whole.kml", _two_layers()) == 2
    parts = [p for layer in _two_layers() for p in _parts(layer, 3)]
    assert write_kml(tmp_path / "parts.kml", parts) == 2
    text = (tmp_path / "parts.kml").read_text()
    assert text == (tmp_path / "whole.kml").read_text()
    assert text.count("<Folder>") == 2 == text.count("</Folder>")


def test_the_geopackage_of_parts_holds_the_whole_layers(tmp_path):
    pyogrio = pytest.importorskip("pyogrio")
    from pyogrio.raw import read

    from fieldcount.export.gis import write_layers

    parts = [p for layer in _two_layers() for p in _parts(layer, 3)]
    assert write_layers(tmp_path / "parts.gpkg", parts, "GPKG") == 2
    assert write_layers(tmp_path / "whole.gpkg", _two_layers(), "GPKG") == 2
    assert [n for n, _ in pyogrio.list_layers(tmp_path / "parts.gpkg")] == ["trees", "flight_path"]
    for name in ("trees", "flight_path"):
        a, b = read(tmp_path / "parts.gpkg", layer=name), read(tmp_path / "whole.gpkg", layer=name)
        assert list(a[2]) == list(b[2])  # the geometries' WKB, in order
        assert a[0]["fields"].tolist() == b[0]["fields"].tolist()
        for x, y in zip(a[3], b[3], strict=True):
            assert np.array_equal(np.asarray(x, float), np.asarray(y, float), equal_nan=True)


def _watched_layers(n: int, alive: list, seen: list):
    """``n`` point layers made on demand; each records, as it is made, which earlier layers'
    geometry arrays are still alive (weak references in ``alive``)."""
    import weakref

    for k in range(n):
        seen.append([i for i, r in enumerate(alive) if r() is not None])
        geoms = np.array([shapely.Point(150.0 + k, -34.0)], dtype=object)
        alive.append(weakref.ref(geoms))
        yield (f"layer{k}", geoms, {"frame": np.array([k])}, "Point")
        del geoms


def test_the_kml_holds_one_layer_at_a_time(tmp_path):
    from fieldcount.export.kml import write_kml

    alive: list = []
    seen: list = []
    assert write_kml(tmp_path / "r.kml", _watched_layers(3, alive, seen)) == 3
    assert seen == [[], [], []]  # no earlier layer alive when the next one is made
    text = (tmp_path / "r.kml").read_text()
    assert text.count("<Folder>") == 3 and text.endswith("</Document></kml>")


def test_the_geopackage_holds_one_layer_at_a_time(tmp_path):
    pyogrio = pytest.importorskip("pyogrio")
    from fieldcount.export.gis import write_layers

    alive: list = []
    seen: list = []
    assert write_layers(tmp_path / "r.gpkg", _watched_layers(3, alive, seen), "GPKG") == 3
    assert seen == [[], [], []]
    assert [n for n, _ in pyogrio.list_layers(tmp_path / "r.gpkg")] == [
        "layer0",
        "layer1",
        "layer2",
    ]
    # no layer: no file (the caller notes why)
    assert write_layers(tmp_path / "none.gpkg", iter(()), "GPKG") == 0
    assert not (tmp_path / "none.gpkg").exists()


def test_a_long_file_is_read_a_bounded_piece_at_a_time(tmp_path, monkeypatch):
    """Only about ``read_chars`` of the text is held while the features go by (an hour's
    footprints file is 12 MB)."""
    import fieldcount.export.gis as gis

    feats = [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [k, 1.0]},
         "properties": {"frame": k}}
        for k in range(3000)
    ]  # fmt: skip
    path = tmp_path / "long.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    held: list[int] = []
    more = gis._Text.more

    def watched(self):
        got = more(self)
        held.append(len(self.text))
        return got

    monkeypatch.setattr(gis._Text, "more", watched)
    assert sum(1 for _ in iter_features(path, 4096)) == 3000
    assert path.stat().st_size > 100_000 and max(held) <= 3 * 4096

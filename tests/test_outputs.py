import json

import pytest

from fieldcount.outputs import atomic_output, points_feature_collection, write_csv_atomic


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "trees.csv"
    write_csv_atomic(p, ["id"], [[1], [2]])
    with pytest.raises(KeyboardInterrupt), atomic_output(p) as tmp:
        tmp.write_text("half")
        raise KeyboardInterrupt  # Ctrl-C in the middle of writing
    assert p.read_text().splitlines() == ["id", "1", "2"]
    assert list(tmp_path.iterdir()) == [p]


def test_temporary_name_keeps_the_extension(tmp_path):
    with atomic_output(tmp_path / "overlay.png") as tmp:
        assert tmp.suffix == ".png" and tmp.name.startswith(".")
        tmp.write_bytes(b"x")
    assert (tmp_path / "overlay.png").read_bytes() == b"x"


def test_points_are_lon_lat():
    fc = points_feature_collection([45.0], [7.0], [{"id": 1}])
    assert fc["features"][0]["geometry"]["coordinates"] == [7.0, 45.0] and "crs" not in fc
    json.dumps(fc)


def test_a_streamed_feature_collection_is_the_whole_one_and_atomic(tmp_path):
    from fieldcount.outputs import feature_collection_writer

    feats = [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [i, -i]}, "properties": {}}
        for i in range(3)
    ]
    for some in ([], feats[:1], feats):
        path = tmp_path / "f.geojson"
        with feature_collection_writer(path) as add:
            for f in some:
                add(f)
        assert path.read_text() == json.dumps({"type": "FeatureCollection", "features": some})
    # interrupted half way: the earlier file stays as it was, no part file is left
    before = path.read_text()
    with pytest.raises(RuntimeError), feature_collection_writer(path) as add:
        add(feats[0])
        raise RuntimeError("disk gone")
    assert path.read_text() == before and list(tmp_path.iterdir()) == [path]

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from builders import read_csv, scene
from click.testing import CliRunner

from fieldcount.cli import cli
from fieldcount.config import load_settings, resource_path
from fieldcount.detect.ortho import detect_image
from fieldcount.errors import InputFileError, VideoError

DATA = Path(__file__).resolve().parents[1] / "data" / "oil_palm"


def orchard_image(n_rows=6, n_per_row=14, spacing=90, r=32, seed=0):
    crowns = [
        (60 + j * spacing, 60 + i * spacing, r) for i in range(n_rows) for j in range(n_per_row)
    ]
    h = 60 * 2 + (n_rows - 1) * spacing
    w = 60 * 2 + (n_per_row - 1) * spacing
    return scene(crowns, size=(h, w), seed=seed), crowns


def write_geotiff(path, img, epsg=32633, origin=(500000.0, 5000000.0), gsd=0.05):
    import rasterio
    from rasterio.transform import from_origin

    rgb = img[..., ::-1].transpose(2, 0, 1)
    kw = {}
    if epsg is not None:
        kw = {"crs": f"EPSG:{epsg}", "transform": from_origin(origin[0], origin[1], gsd, gsd)}
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=img.shape[1],
        height=img.shape[0],
        count=3,
        dtype="uint8",
        **kw,
    ) as ds:
        ds.write(rgb)


def test_geotiff_gives_wgs84_trees_and_tiles_add_no_doubles(tmp_path):
    img, crowns = orchard_image()
    p = tmp_path / "ortho.tif"
    write_geotiff(p, img, gsd=0.05)
    whole = detect_image(p, tile_px=4096)
    tiled = detect_image(p, tile_px=300)  # seams through many crowns
    assert whole.georeferenced and whole.count == len(crowns)
    assert tiled.count == len(crowns)
    # a UTM metre on the central meridian is 0.9996 ground metres (the zone's scale factor)
    assert whole.gsd_m == pytest.approx(0.05 / 0.9996, rel=1e-4)
    # within a heatmap cell of the learned backend (0.3 m = 6 px here, plus resampling): a
    # tile's cells fall
    # on another grid than the whole image's
    np.testing.assert_allclose(np.sort(tiled.uv[:, 0]), np.sort(whole.uv[:, 0]), atol=7.5)
    assert np.all((whole.lat > 45.0) & (whole.lat < 45.2)) and np.all(
        np.abs(whole.lon - 15.0) < 0.01
    )
    r = CliRunner().invoke(cli, ["detect", str(p), "--out", str(tmp_path / "out"), "--tile", "300"])
    assert r.exit_code == 0, r.output
    gj = json.loads((tmp_path / "out" / "trees.geojson").read_text())
    assert len(gj["features"]) == len(crowns) and "crs" not in gj
    assert (tmp_path / "out" / "overlay.png").exists()
    assert len(read_csv(tmp_path / "out" / "trees.csv")) == len(crowns)


def test_tiles_smaller_than_the_largest_crown_still_find_every_crown(tmp_path):
    """A tile asked for smaller than the overlap a crown of ``max_diameter_m`` needs grows to
    hold it: the cores then still cover the image (they were empty, and 1 crown of 84 came)."""
    img, crowns = orchard_image()
    p = tmp_path / "ortho.tif"
    write_geotiff(p, img, gsd=0.05)
    res = detect_image(p, tile_px=100)
    assert res.count == len(crowns) and res.tiles > 1


def test_plain_image_needs_gsd_and_gives_pixels(tmp_path):
    img, crowns = orchard_image(2, 4)
    p = tmp_path / "plain.png"
    cv2.imwrite(str(p), img)
    with pytest.raises(VideoError, match="--gsd"):
        detect_image(p)
    res = detect_image(p, gsd_m=0.05)
    assert res.count == len(crowns) and res.lat is None
    assert np.median(res.diameter_m) == pytest.approx(2 * 32 * 0.05, rel=0.08)


def test_geotiff_without_crs(tmp_path):
    img, _ = orchard_image(2, 3)
    p = tmp_path / "nocrs.tif"
    write_geotiff(p, img, epsg=None)
    with pytest.raises(VideoError, match="no CRS"):
        detect_image(p)
    assert detect_image(p, gsd_m=0.05).count == 6


def test_bad_images(tmp_path):
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.zeros((50, 50), np.uint8))
    with pytest.raises(VideoError, match="one-channel"):
        detect_image(grey, gsd_m=0.05)
    junk = tmp_path / "junk.jpg"
    junk.write_bytes(b"not an image at all")
    with pytest.raises(VideoError, match="not an image"):
        detect_image(junk, gsd_m=0.05)
    with pytest.raises(InputFileError):
        detect_image(tmp_path / "none.png", gsd_m=0.05)
    r = CliRunner().invoke(cli, ["detect", str(junk), "--out", str(tmp_path / "o"), "--gsd", "0.1"])
    assert r.exit_code == 1 and r.output.count("\n") == 1


def _oil_palm_tiles(settings=None) -> tuple[float, np.ndarray]:
    """F1 of ``detect_image`` on the two real oil palm tiles (boxes matched as in
    ``bench/bench_real.py``) and every detection's diameter (m)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from realdata import match_boxes

    coco = json.loads((DATA / "_annotations.coco.json").read_text())
    TP = FP = FN = 0
    sizes = []
    for im in coco["images"]:
        res = detect_image(DATA / im["file_name"], settings=settings, gsd_m=0.2)
        boxes = np.array([a["bbox"] for a in coco["annotations"] if a["image_id"] == im["id"]])
        tp = len(match_boxes(res.uv, boxes)[0])
        TP, FP, FN = TP + tp, FP + len(res.uv) - tp, FN + len(boxes) - tp
        sizes.append(res.diameter_m)
    p, r = TP / max(TP + FP, 1), TP / (TP + FN)
    return 2 * p * r / max(p + r, 1e-9), np.concatenate(sizes)


def test_real_oil_palm_tiles():
    """Closed canopy, false colour: blob mode finds most palms (regression guard; the full
    51-tile figure is in docs/detection.md)."""
    f1, _ = _oil_palm_tiles(load_settings(resource_path("configs", "oil_palm.toml")))
    assert f1 >= 0.8


def test_default_settings_keep_crowns_of_palm_size():
    """No preset: the default crown sizes reach the 8-13 m oil palms of the real tiles (an 8 m
    limit dropped nearly all of them: F1 0.05 on the set's development part)."""
    f1, diameter_m = _oil_palm_tiles()
    assert f1 >= 0.8
    assert np.median(diameter_m) > 8.0


def test_web_mercator_pixels_are_measured_on_the_ground(tmp_path):
    """EPSG:3857 (web map tiles) pixels are 1/cos(lat) larger than the ground they cover."""
    img, _ = orchard_image(2, 3)
    p = tmp_path / "merc.tif"
    from pyproj import Transformer

    x, y = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True).transform(15.0, 45.0)
    write_geotiff(p, img, epsg=3857, origin=(x, y), gsd=0.05)
    res = detect_image(p)
    lat = 45.0 - img.shape[0] / 2 * 0.05 / 111_320 * np.cos(np.radians(45.0))
    assert res.gsd_m == pytest.approx(0.05 * np.cos(np.radians(lat)), rel=2e-3)

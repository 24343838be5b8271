"""Analytics of a processed flight: the files read back with rasterio and pyogrio, the report
renders in headless Chromium, and `fieldcount report` rebuilds them without the video."""

import json
import shutil
import subprocess

import numpy as np
import pytest
from builders import chromium_flags, read_csv
from click.testing import CliRunner

from fieldcount.cli import cli
from fieldcount.config import Settings, load_zones, resource_path
from fieldcount.errors import InputFileError
from fieldcount.evaluate import evaluate
from fieldcount.export.results import build_report

ZONES = resource_path("configs", "zones", "spray_by_size.toml")


@pytest.fixture
def results(demo_results, tmp_path):
    """A private copy of the demo results (tests rewrite it)."""
    res = tmp_path / "res"
    shutil.copytree(demo_results[0], res)
    return res, demo_results[1]


def test_process_writes_the_analytics(demo_results):
    res, flight, _ = demo_results
    for name in (
        "missing.geojson",
        "density.tif",
        "density.geojson",
        "coverage.geojson",
        "report.html",
    ):
        assert (res / name).exists(), name
    s = json.loads((res / "summary.json").read_text())
    a = s["analytics"]
    assert a["planting_grid"]["found"]
    orch = json.loads((flight / "scenario.json").read_text())["parameters"]["orchard"]
    assert a["planting_grid"]["rows"] == orch["rows"]
    assert a["planting_grid"]["row_spacing_m"] == pytest.approx(orch["row_spacing_m"], rel=0.02)
    assert a["planting_grid"]["tree_spacing_m"] == pytest.approx(orch["tree_spacing_m"], rel=0.02)
    assert a["planting_grid"]["row_azimuth_deg"] == pytest.approx(orch["row_azimuth_deg"], abs=1.0)
    ev = evaluate(res, flight)
    assert ev.grid is not None and ev.grid.gap_recall >= 0.9 and ev.grid.false_gap_rate <= 0.05
    trees = read_csv(res / "trees.csv")
    assert {"row", "position"} <= set(trees[0])
    assert a["density"]["trees_in_cells"] == len(trees)


def test_density_tif_reads_back(demo_results):
    import rasterio

    res = demo_results[0]
    s = json.loads((res / "summary.json").read_text())
    with rasterio.open(res / "density.tif") as ds:
        assert ds.crs.to_epsg() == int(s["analytics"]["utm_crs"].split(":")[1])
        assert ds.nodata == -9999.0
        assert ds.descriptions[:2] == ("trees_per_ha", "coverage")
        assert ds.descriptions[2:] == tuple(
            f"trees_per_ha_{c}" for c in ("small", "young", "large")
        )
        cell = s["analytics"]["density"]["cell_m"]
        assert ds.transform.a == cell and ds.transform.e == -cell
        assert ds.transform.c % cell == 0 and ds.transform.f % cell == 0
        dens = ds.read(1, masked=True)
        cov = ds.read(2, masked=True)
        assert dens.mask.any() and not dens.mask.all()
        n_trees = s["counts"]["trees"]
        assert float(dens.sum()) * cell * cell / 1e4 == pytest.approx(n_trees, abs=1e-3)
        assert 0 < float(cov.max()) <= 1.0
        by_class = sum(float(ds.read(b, masked=True).sum()) for b in (3, 4, 5))
        assert by_class == pytest.approx(float(dens.sum()), rel=1e-6)
    cells = json.loads((res / "density.geojson").read_text())["features"]
    assert sum(f["properties"]["trees"] for f in cells) == n_trees
    assert len(cells) == int((~dens.mask).sum())


def test_zones_shapefile_and_report_rebuild(results):
    import pyogrio
    from pyogrio.raw import read

    res, _ = results
    before = json.loads((res / "summary.json").read_text())
    r = CliRunner().invoke(cli, ["report", str(res), "--zones", str(ZONES), "--cell-m", "8"])
    assert r.exit_code == 0, r.output
    s = json.loads((res / "summary.json").read_text())
    assert s["analytics"]["density"]["cell_m"] == 8.0
    assert s["counts"]["trees"] == before["counts"]["trees"]  # the inventory is untouched
    info = pyogrio.read_info(res / "zones.shp")
    assert info["crs"] == "EPSG:4326"
    assert {"zone", "rate", "area_ha", "trees"} <= set(info["fields"])
    meta, _, geom, fields = read(res / "zones.shp")
    rate = dict(zip(meta["fields"], fields, strict=True))["rate"]
    rules = {z.name: z.rate for z in load_zones(ZONES).rules}
    zone = dict(zip(meta["fields"], fields, strict=True))["zone"]
    assert all(rules[z] == r for z, r in zip(zone, rate, strict=True))
    trees_in = dict(zip(meta["fields"], fields, strict=True))["trees"]
    assert int(np.sum(trees_in)) == s["counts"]["trees"]
    area = sum(z["area_ha"] for z in s["analytics"]["zones"])
    assert area == pytest.approx(s["analytics"]["surveyed_area_ha"], rel=1e-3)
    assert "zones" in dict(pyogrio.list_layers(res / "results.gpkg").tolist())
    assert not list(res.glob(".*part*"))


def test_reclassify_without_the_video(results):
    res, _ = results
    r = CliRunner().invoke(
        cli, ["report", str(res), "--small-max-m", "2.6", "--young-max-m", "2.9", "--no-html"]
    )
    assert r.exit_code == 0, r.output
    trees = read_csv(res / "trees.csv")
    d = np.array([float(t["diameter_m"]) for t in trees])
    cls = np.array([t["size_class"] for t in trees])
    assert (cls[d < 2.6] == "small").all() and (cls[d >= 2.9] == "large").all()
    s = json.loads((res / "summary.json").read_text())
    assert s["counts"]["size_classes"]["small"] == int((d < 2.6).sum())


def test_report_on_bad_folders_is_one_line(tmp_path):
    with pytest.raises(InputFileError, match="summary.json"):
        build_report(tmp_path)
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / "trees.csv").write_text(
        "id,lat,lon,diameter_m,size_class,observations\n1,91.5,10,2.0,large,5\n"
    )
    with pytest.raises(InputFileError, match=r"trees.csv: line 2"):
        build_report(tmp_path)
    (tmp_path / "trees.csv").write_text("id,lat,lon\n")
    r = CliRunner().invoke(cli, ["report", str(tmp_path)])
    assert r.exit_code == 1 and "missing column 'diameter_m'" in r.output
    assert len(r.output.strip().splitlines()) == 1
    (tmp_path / "trees.csv").write_text("id,lat,lon,diameter_m,size_class,observations\n")
    (tmp_path / "coverage.geojson").write_text("not json")
    r = CliRunner().invoke(cli, ["report", str(tmp_path)])
    assert r.exit_code == 1 and "coverage.geojson: not valid GeoJSON" in r.output


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(_chromium() is None, reason="needs Debian's chromium (.ci/run installs it)")
def test_report_renders_in_headless_chromium(results, tmp_path):
    res, _ = results
    build_report(res, Settings(zones=load_zones(ZONES)))
    page = res / "report.html"
    html = page.read_text()
    body = html.split("<body>")[1]
    # self-contained: no script, nothing fetched (a base64 image may spell "http" by chance)
    assert "<script" not in html and "http://" not in body and "https://" not in body
    flags = chromium_flags(tmp_path)
    dom = subprocess.run(
        [_chromium(), *flags, "--dump-dom", page.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    n = json.loads((res / "summary.json").read_text())["counts"]["trees"]
    assert f'id="tree-count">{n}<' in dom.stdout
    assert dom.stdout.count('<svg role="img"') == 2 and "large canopies" in dom.stdout
    shot = tmp_path / "report.png"
    r = subprocess.run(
        [_chromium(), *flags, "--window-size=1000,2600", f"--screenshot={shot}", page.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and shot.stat().st_size > 50_000
    import cv2

    img = cv2.imread(str(shot))
    assert img is not None and img.std() > 10  # not a blank page
    # a grower's first screen: date, place, thresholds; no tracker jargon, no raw dicts
    body = dom.stdout.split("<body>")[1]
    assert 'id="flight">Flight of 20' in body and "\u00b0 S" in body
    assert "crown under 1.5 m" in body and "Tracks confirmed" not in body
    assert "{" not in body.split("<style>")[-1] and ">None<" not in body


@pytest.mark.skipif(_chromium() is None, reason="needs Debian's chromium (.ci/run installs it)")
def test_report_shows_the_health_problems_on_the_first_screen(results, tmp_path):
    import cv2

    res, _ = results
    s = json.loads((res / "summary.json").read_text())
    # a log that covered 40 % of the video: the verdict made with the report says so
    s["time_overlap"] = {"share": 0.4, "likely_cause": "a cut log"}
    (res / "summary.json").write_text(json.dumps(s))
    build_report(res)
    shot = tmp_path / "top.png"
    r = subprocess.run(
        [
            _chromium(),
            *chromium_flags(tmp_path),
            "--window-size=1000,700",
            f"--screenshot={shot}",
            (res / "report.html").as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    top = cv2.imread(str(shot))
    banner = np.all(np.abs(top.astype(int) - (229, 244, 255)) <= 3, axis=2)  # #fff4e5, BGR
    assert banner.sum() > 5000  # the orange banner is drawn above the fold


def test_report_reads_a_spreadsheet_saved_trees_csv(results):
    """A UTF-8 BOM and ';' separators with decimal commas (a spreadsheet's save) still read."""
    res, _ = results
    rows = (res / "trees.csv").read_text().splitlines()
    sheet = [r.replace(",", ";") for r in rows]
    sheet = [sheet[0]] + [
        ";".join(
            f.replace(".", ",") if f.replace(".", "").lstrip("-").isdigit() else f
            for f in r.split(";")
        )
        for r in sheet[1:]
    ]
    (res / "trees.csv").write_bytes(("\ufeff" + "\r\n".join(sheet) + "\r\n").encode("utf-8"))
    section = build_report(res)
    assert section["density"]["trees_in_cells"] == len(rows) - 1


def test_report_on_a_short_row_is_one_line(results):
    res, _ = results
    rows = (res / "trees.csv").read_text().splitlines()
    rows[3] = ",".join(rows[3].split(",")[:3])
    (res / "trees.csv").write_text("\n".join(rows) + "\n")
    r = CliRunner().invoke(cli, ["report", str(res)])
    assert r.exit_code == 1 and "trees.csv: line 4: 3 fields, expected" in r.output
    assert len(r.output.strip().splitlines()) == 1


def test_health_follows_the_planting_grid_into_the_report(results, monkeypatch):
    """The verdict is made with the analytics (the planting grid), so the report built with
    them shows it: with the implausibility share lowered, the demo's 2 missing of 30 places
    are reported."""
    import fieldcount.analysis.health as health

    res, _ = results
    monkeypatch.setattr(health, "MAX_MISSING_SHARE", 0.05)
    section = build_report(res)
    s = json.loads((res / "summary.json").read_text())
    assert section["planting_grid"]["found"] and section["missing_trees"] >= 2
    assert s["health"]["verdict"] == "needs_look"
    assert any("planting grid" in p for p in s["health"]["problems"])
    assert "far fewer trees than the planting grid implies" in (res / "report.html").read_text()
    assert s["area_covered_ha"] == section["surveyed_area_ha"]


def test_health_says_when_few_trees_had_a_height_for_the_filter(results):
    """With the ground-level filter on, a run where few of the trees have a crown height
    needs a look (the filter judged too few); the demo's own run has every tree's height."""
    res, _ = results
    build_report(res)
    s = json.loads((res / "summary.json").read_text())
    assert s["survey"]["ground_level_filter"] == "on" and s["health"]["verdict"] == "ok"
    trees = s["counts"]["trees"]
    s["survey"]["crown_heights"]["trees_with_height"] = 2
    (res / "summary.json").write_text(json.dumps(s))
    build_report(res)
    s = json.loads((res / "summary.json").read_text())
    assert s["health"]["verdict"] == "needs_look"
    assert any(f"only 2 of the {trees} trees" in p for p in s["health"]["problems"])
    s["survey"]["ground_level_filter"] = "off"  # not judged by height at all: nothing to say
    (res / "summary.json").write_text(json.dumps(s))
    build_report(res)
    assert json.loads((res / "summary.json").read_text())["health"]["verdict"] == "ok"


def test_zones_by_crown_height_from_the_report_command(results):
    import csv

    res, _ = results
    zones = resource_path("configs", "zones", "spray_by_height.toml")
    r = CliRunner().invoke(cli, ["report", str(res), "--zones", str(zones)])
    assert r.exit_code == 0, r.output
    s = json.loads((res / "summary.json").read_text())
    names = {z["zone"] if "zone" in z else z["name"] for z in s["analytics"]["zones"]}
    rules = {z.name for z in load_zones(zones).rules}
    assert names & rules  # the demo's 1-3 m crowns fall in at least one height class
    with open(res / "trees.csv", newline="") as fh:
        trees = list(csv.DictReader(fh))
    assert all(t["crown_height_m"] != "" for t in trees)  # the report keeps the heights
    assert sum(z["trees"] for z in s["analytics"]["zones"]) == s["counts"]["trees"]
    assert "crown-heights" in (res / "report.html").read_text()

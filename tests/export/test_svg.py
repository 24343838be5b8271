"""The report's SVG maps: equal scale with north up, one mark per tree, the density grid as one
pixel a cell, and well-formed markup whatever the data."""

import base64
import re
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.export.svg import (
    DENSITY_RAMP,
    canvas_for,
    density_png,
    density_svg,
    map_svg,
    nice_step,
    ramp_colours,
)

COLOURS = {"small": "#f2c14e", "young": "#7fb800", "large": "#0b6e4f", "": "#999999"}
coord = st.floats(-1e6, 1e6, allow_nan=False)
span = st.floats(0.0, 5e3, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(coord, coord, span, span, st.floats(0, 1), st.floats(0, 1))
def test_the_canvas_keeps_scale_and_north_up(x, y, w, h, u, v):
    cv = canvas_for((x, y, x + w, y + h))
    # the data's box lies inside the plot, which lies inside the figure
    p = cv.px(np.array([[x + u * w, y + v * h], [x, y], [x + w, y + h]]))
    assert np.all(p[:, 0] >= cv.left_px - 1e-6) and np.all(
        p[:, 0] <= cv.left_px + cv.plot_w_px + 1e-6
    )
    assert np.all(p[:, 1] >= cv.top_px - 1e-6) and np.all(
        p[:, 1] <= cv.top_px + cv.plot_h_px + 1e-6
    )
    assert cv.left_px + cv.plot_w_px <= cv.width_px + 1e-6
    assert cv.top_px + cv.plot_h_px <= cv.height_px
    # north is up and east is right, one metre the same pixels either way
    d = cv.px(np.array([[x, y], [x + 1.0, y], [x, y + 1.0]]))
    assert d[1, 0] - d[0, 0] > 0 and d[2, 1] - d[0, 1] < 0
    assert np.isclose(d[1, 0] - d[0, 0], d[0, 1] - d[2, 1])


@given(st.floats(1e-2, 1e6))
def test_nice_steps_are_round(s):
    step = nice_step(s)
    mantissa = step / 10 ** np.floor(np.log10(step) + 1e-9)
    assert any(np.isclose(mantissa, m) for m in (1, 2, 5, 10))
    assert s / 12 <= step <= s / 2


def test_the_ramp_runs_light_to_dark_and_ends_on_its_stops():
    v = np.linspace(0, 10, 50)
    rgb = ramp_colours(v, 10.0).astype(int)
    lum = rgb.sum(axis=1)
    assert np.all(np.diff(lum) <= 0)  # more trees: darker
    first, last = DENSITY_RAMP[0], DENSITY_RAMP[-1]
    assert tuple(rgb[0]) == tuple(int(first[i : i + 2], 16) for i in (1, 3, 5))
    assert tuple(rgb[-1]) == tuple(int(last[i : i + 2], 16) for i in (1, 3, 5))


def test_the_density_png_is_one_pixel_a_cell_and_clear_where_unseen():
    g = np.array([[0.0, 100.0, np.nan], [np.nan, 50.0, 200.0]])
    img = cv2.imdecode(np.frombuffer(density_png(g, 200.0), np.uint8), cv2.IMREAD_UNCHANGED)
    assert img.shape == (2, 3, 4)
    assert img[0, 2, 3] == 0 and img[1, 0, 3] == 0 and img[0, 0, 3] == 255
    # the densest cell is the darkest
    lum = img[..., :3].astype(int).sum(axis=2)
    assert lum[1, 2] < lum[0, 1] < lum[1, 1] < lum[0, 0]


def _parse(svg: str) -> ET.Element:
    return ET.fromstring(svg)  # well-formed: a browser and an XML parser both read it


def test_the_map_has_one_dot_a_tree_in_its_class_colour_and_a_cross_a_gap():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 80, (57, 2)) + [305000.0, 6185000.0]
    cls = rng.choice(["small", "young", "large"], 57)
    gaps = xy[:4] + 1.0
    area = shapely.box(305000, 6185000, 305080, 6185080)
    path = [shapely.LineString([(305000, 6185000), (305080, 6185080)])]
    svg = map_svg(
        tree_xy_m=xy,
        tree_class=cls,
        class_colours=COLOURS,
        missing_xy_m=gaps,
        surveyed_m=area,
        path_lines_m=path,
        origin_m=(305000.0, 6185000.0),
        crs_name="WGS 84 / UTM zone 56S",
    )
    root = _parse(svg)
    groups = [g for g in root.iter("g") if g.get("class") == "trees"]
    assert sum(len(g.findall("circle")) for g in groups) == 57
    for g in groups:
        name = g.get("data-class")
        assert g.get("fill") == COLOURS[name]
        assert len(g.findall("circle")) == int((cls == name).sum())
    cross = next(p for p in root.iter("path") if p.get("class") == "missing")
    assert cross.get("d").count("M") == 2 * len(gaps)
    text = "".join(root.itertext())
    assert "missing (4)" in text and "20 m" in text and "metres east of E 305000" in text


def test_a_map_with_nothing_on_it_is_still_a_figure():
    svg = map_svg(
        tree_xy_m=np.zeros((0, 2)),
        tree_class=np.zeros(0, dtype=str),
        class_colours=COLOURS,
        missing_xy_m=np.zeros((0, 2)),
        surveyed_m=shapely.Polygon(),
        path_lines_m=[],
        origin_m=(0.0, 0.0),
        crs_name="x",
    )
    root = _parse(svg)
    assert root.get("role") == "img" and not list(root.iter("circle"))


def test_the_density_map_places_its_grid_and_names_its_zones():
    g = np.array([[10.0, 20.0], [np.nan, 40.0], [30.0, 0.0]])  # 3 rows north to south
    zone = shapely.box(305000, 6184970, 305010, 6185000)
    svg = density_svg(
        per_ha=g,
        x0_m=305000.0,
        y0_m=6185000.0,
        cell_m=10.0,
        zones=[("Zone <A>", "2.5 L/ha", zone)],
        origin_m=(305000.0, 6184970.0),
        crs_name="WGS 84 / UTM zone 56S",
    )
    root = _parse(svg)
    image = next(root.iter("image"))
    w, h = float(image.get("width")), float(image.get("height"))
    assert np.isclose(w / h, 2 / 3, rtol=1e-3)  # equal scale: 2 cells across, 3 down
    png = base64.b64decode(image.get("href").split(",", 1)[1])
    assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED).shape == (3, 2, 4)
    text = "".join(root.itertext())
    assert "Zone <A>" in text and "2.5 L/ha" in text  # escaped in the markup, read back whole
    assert "&lt;A&gt;" in svg
    assert re.search(r"trees per ha \(10 m cells\)", text)
    # the colour bar (right of the map) runs from 0 to the densest cell in round steps
    right = float(image.get("x")) + w
    bar = [
        float(t.text)
        for t in root.iter("text")
        if t.get("x") and float(t.get("x")) > right + 20 and re.fullmatch(r"\d+", t.text or "")
    ]
    assert bar == [0.0, 10.0, 20.0, 30.0, 40.0]

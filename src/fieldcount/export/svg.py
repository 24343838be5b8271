"""The report's two maps as inline SVG, drawn straight from arrays in metres.

No plotting library: the page is written in tens of milliseconds (matplotlib took 1.5-2 s of
every run, most of it importing), needs nothing beyond the core install, and stays sharp when a
grower zooms in. The one raster, the density grid, is a PNG of one pixel a cell inside the SVG
(any grid size costs the same few kilobytes).

Coordinates: metres east and north in the report's UTM zone; SVG pixels have y down, so north
is up on the page and one metre is the same number of pixels either way (equal scale).
"""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import shapely

__all__ = [
    "Canvas",
    "DENSITY_RAMP",
    "canvas_for",
    "density_png",
    "density_svg",
    "map_svg",
    "nice_step",
    "ramp_colours",
]

FIG_WIDTH_PX = 860
MARGIN_LEFT_PX = 64  # tick labels and the axis title
MARGIN_RIGHT_PX = 16
MARGIN_TOP_PX = 34  # the title
MARGIN_BOTTOM_PX = 52
MAX_PLOT_HEIGHT_PX = 720  # a field long north-south is drawn narrower, not taller
COLOURBAR_PX = 90  # room right of the density map for its colour bar and labels
VIEW_PAD = 0.03  # share of the data's span left blank around it
MARKER_R_PX = 2.6  # a tree's dot
MISSING_HALF_PX = 3.6  # half the arms of a missing tree's cross
# outlines simplified to this many pixels: invisible, and an hour's coverage polygon or
# flight path (90,000 positions) is not written vertex by vertex
SIMPLIFY_PX = 0.4
FONT = "font-family:system-ui,sans-serif"

# ColorBrewer's YlGn, 9 classes (light yellow = few trees per hectare, dark green = many)
DENSITY_RAMP = (
    "#ffffe5",
    "#f7fcb9",
    "#d9f0a3",
    "#addd8e",
    "#78c679",
    "#41ab5d",
    "#238443",
    "#006837",
    "#004529",
)


@dataclass(frozen=True)
class Canvas:
    """A view of [x0_m, x1_m] x [y0_m, y1_m] drawn at ``scale_px_per_m`` with its south-west
    corner ``left_px`` from the left and its north edge ``top_px`` from the top."""

    x0_m: float
    y0_m: float
    x1_m: float
    y1_m: float
    scale_px_per_m: float
    left_px: float
    top_px: float
    width_px: int  # the whole figure
    height_px: int

    @property
    def plot_w_px(self) -> float:
        return (self.x1_m - self.x0_m) * self.scale_px_per_m

    @property
    def plot_h_px(self) -> float:
        return (self.y1_m - self.y0_m) * self.scale_px_per_m

    def px(self, xy_m: np.ndarray) -> np.ndarray:
        """(N, 2) metres east, north -> (N, 2) SVG pixels (x right, y down)."""
        xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        s = self.scale_px_per_m
        return np.column_stack(
            [self.left_px + (xy[:, 0] - self.x0_m) * s, self.top_px + (self.y1_m - xy[:, 1]) * s]
        )


def canvas_for(bounds_m: Sequence[float], right_extra_px: float = 0.0) -> Canvas:
    """The equal-scale canvas for (minx, miny, maxx, maxy) in metres, padded by ``VIEW_PAD``;
    as wide as the figure allows, unless that would make it taller than ``MAX_PLOT_HEIGHT_PX``."""
    minx, miny, maxx, maxy = (float(v) for v in bounds_m)
    span = max(maxx - minx, maxy - miny, 1.0)
    pad = VIEW_PAD * span
    cx, cy = 0.5 * (minx + maxx), 0.5 * (miny + maxy)
    half_w = max(0.5 * (maxx - minx) + pad, 0.5)
    half_h = max(0.5 * (maxy - miny) + pad, 0.5)
    avail_w = FIG_WIDTH_PX - MARGIN_LEFT_PX - MARGIN_RIGHT_PX - right_extra_px
    s = min(avail_w / (2 * half_w), MAX_PLOT_HEIGHT_PX / (2 * half_h))
    plot_h = 2 * half_h * s
    return Canvas(
        x0_m=cx - half_w,
        y0_m=cy - half_h,
        x1_m=cx + half_w,
        y1_m=cy + half_h,
        scale_px_per_m=s,
        left_px=float(MARGIN_LEFT_PX),
        top_px=float(MARGIN_TOP_PX),
        width_px=FIG_WIDTH_PX,
        height_px=int(np.ceil(MARGIN_TOP_PX + plot_h + MARGIN_BOTTOM_PX)),
    )


def nice_step(span: float, parts: float = 5.0) -> float:
    """A round step near ``span / parts``: 1, 2 or 5 x 10^k (ticks, the scale bar)."""
    target = max(span / parts, 1e-3)
    k = 10 ** np.floor(np.log10(target))
    return float(min((m * k for m in (1, 2, 5, 10)), key=lambda v: abs(v - target)))


def _f(v: float) -> str:
    return f"{v:.1f}"


def _esc(s: object) -> str:
    return html.escape(str(s), quote=True)


def _path_d(geom: shapely.Geometry, cv: Canvas) -> str:
    """Polygons (and their holes) as one SVG path (even-odd fill); other parts ignored."""
    g = shapely.simplify(geom, SIMPLIFY_PX / cv.scale_px_per_m)
    out = []
    for p in shapely.get_parts(g):
        if p.geom_type != "Polygon" or p.is_empty:
            continue
        for ring in [p.exterior, *p.interiors]:
            xy = cv.px(np.asarray(ring.coords)[:, :2])
            out.append("M" + "L".join(f"{_f(x)},{_f(y)}" for x, y in xy) + "Z")
    return "".join(out)


def _axes(cv: Canvas, origin_m: tuple[float, float], crs_name: str) -> list[str]:
    """The frame, ticks every round number of metres from ``origin_m`` (UTM numbers of seven
    digits do not fit under a map), and the axis titles."""
    ox, oy = origin_m
    left, top = cv.left_px, cv.top_px
    right, bottom = left + cv.plot_w_px, top + cv.plot_h_px
    step = nice_step(max(cv.x1_m - cv.x0_m, cv.y1_m - cv.y0_m))
    out = [
        f'<rect x="{_f(left)}" y="{_f(top)}" width="{_f(cv.plot_w_px)}" '
        f'height="{_f(cv.plot_h_px)}" fill="none" stroke="#444" stroke-width="0.8"/>'
    ]
    tick = []
    for v in np.arange(np.ceil((cv.x0_m - ox) / step), np.floor((cv.x1_m - ox) / step) + 1):
        x = cv.px(np.array([[ox + v * step, cv.y0_m]]))[0, 0]
        tick.append(f"M{_f(x)},{_f(bottom)}v5")
        out.append(
            f'<text x="{_f(x)}" y="{_f(bottom + 17)}" text-anchor="middle">'
            f"{v * step + 0.0:g}</text>"
        )
    for v in np.arange(np.ceil((cv.y0_m - oy) / step), np.floor((cv.y1_m - oy) / step) + 1):
        y = cv.px(np.array([[cv.x0_m, oy + v * step]]))[0, 1]
        tick.append(f"M{_f(left)},{_f(y)}h-5")
        out.append(
            f'<text x="{_f(left - 8)}" y="{_f(y + 4)}" text-anchor="end">{v * step + 0.0:g}</text>'
        )
    out.append(f'<path d="{"".join(tick)}" stroke="#444" stroke-width="0.8"/>')
    out.append(
        f'<text x="{_f(0.5 * (left + right))}" y="{_f(bottom + 38)}" text-anchor="middle">'
        f"metres east of E {ox:.0f} ({_esc(crs_name)})</text>"
    )
    cy = 0.5 * (top + bottom)
    out.append(
        f'<text transform="translate(14,{_f(cy)}) rotate(-90)" text-anchor="middle">'
        f"metres north of N {oy:.0f}</text>"
    )
    return out


def _scale_and_north(cv: Canvas) -> list[str]:
    """A scale bar (bottom left) and a north arrow (top right). UTM grid north is within a
    degree or two of true north over a field."""
    length_m = nice_step(cv.x1_m - cv.x0_m)
    label = f"{length_m:g} m" if length_m < 1000 else f"{length_m / 1000:g} km"
    w = length_m * cv.scale_px_per_m
    x, y = cv.left_px + 12, cv.top_px + cv.plot_h_px - 14
    right = cv.left_px + cv.plot_w_px
    return [
        f'<rect x="{_f(x - 6)}" y="{_f(y - 20)}" width="{_f(w + 12)}" height="28" '
        'fill="white" fill-opacity="0.8" stroke="#999" stroke-width="0.5"/>',
        f'<path d="M{_f(x)},{_f(y - 4)}v4h{_f(w)}v-4" fill="none" stroke="black" '
        'stroke-width="1.4"/>',
        f'<text x="{_f(x + w / 2)}" y="{_f(y - 8)}" text-anchor="middle">{label}</text>',
        f'<path d="M{_f(right - 24)},{_f(cv.top_px + 40)}l6,-22l6,22l-6,-6z" fill="black"/>',
        f'<text x="{_f(right - 18)}" y="{_f(cv.top_px + 56)}" text-anchor="middle" '
        'font-weight="bold" font-size="13">N</text>',
    ]


def _figure(cv: Canvas, label: str, title: str, body: list[str]) -> str:
    return (
        f'<svg role="img" aria-label="{_esc(label)}" viewBox="0 0 {cv.width_px} {cv.height_px}" '
        f'width="{cv.width_px}" height="{cv.height_px}" '
        f'style="max-width:100%;height:auto;{FONT};font-size:11px">'
        f'<rect width="{cv.width_px}" height="{cv.height_px}" fill="white"/>'
        f'<text x="{_f(cv.left_px + cv.plot_w_px / 2)}" y="22" text-anchor="middle" '
        f'font-size="14">{_esc(title)}</text>' + "".join(body) + "</svg>"
    )


def _legend(cv: Canvas, entries: list[tuple[str, str]]) -> list[str]:
    """Entries (SVG of a marker drawn at 0, 0; label) in a box at the map's top left."""
    if not entries:
        return []
    x, y = cv.left_px + 8, cv.top_px + 8
    w = 24 + 7 * max(len(t) for _, t in entries)
    out = [
        f'<rect x="{_f(x)}" y="{_f(y)}" width="{w}" height="{8 + 16 * len(entries)}" '
        'fill="white" fill-opacity="0.85" stroke="#999" stroke-width="0.5"/>'
    ]
    for i, (marker, text) in enumerate(entries):
        yy = y + 12 + 16 * i
        out.append(f'<g transform="translate({_f(x + 11)},{_f(yy)})">{marker}</g>')
        out.append(f'<text x="{_f(x + 22)}" y="{_f(yy + 4)}">{_esc(text)}</text>')
    return out


def _dot(colour: str) -> str:
    return f'<circle r="{MARKER_R_PX + 0.6}" fill="{colour}" stroke="black" stroke-width="0.3"/>'


def _cross_d(xy_px: np.ndarray) -> str:
    a = MISSING_HALF_PX
    return "".join(
        f"M{_f(x - a)},{_f(y - a)}l{2 * a},{2 * a}M{_f(x - a)},{_f(y + a)}l{2 * a},{-2 * a}"
        for x, y in xy_px
    )


def map_svg(
    *,
    tree_xy_m: np.ndarray,
    tree_class: np.ndarray,
    class_colours: dict[str, str],
    missing_xy_m: np.ndarray,
    surveyed_m: shapely.Geometry,
    path_lines_m: Sequence[shapely.Geometry],
    origin_m: tuple[float, float],
    crs_name: str,
    title: str = "Trees by size class over the frame footprints",
) -> str:
    """The trees (N, 2) m coloured by class, the missing trees (G, 2) m as red crosses, over
    the surveyed area and the flight path; ticks in metres from ``origin_m``."""
    tree_xy_m = np.asarray(tree_xy_m, dtype=np.float64).reshape(-1, 2)
    missing_xy_m = np.asarray(missing_xy_m, dtype=np.float64).reshape(-1, 2)
    parts = [g for g in (surveyed_m, *path_lines_m) if g is not None and not g.is_empty]
    pts = np.vstack([tree_xy_m, missing_xy_m])
    boxes = [shapely.total_bounds(parts)] if parts else []
    if len(pts):
        boxes.append(np.r_[pts.min(axis=0), pts.max(axis=0)])
    if not boxes:
        boxes.append(np.array([origin_m[0], origin_m[1], origin_m[0] + 1, origin_m[1] + 1]))
    b = np.array(boxes, dtype=np.float64)
    cv = canvas_for((b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()))
    body = [
        f'<clipPath id="map-clip"><rect x="{_f(cv.left_px)}" y="{_f(cv.top_px)}" '
        f'width="{_f(cv.plot_w_px)}" height="{_f(cv.plot_h_px)}"/></clipPath>',
        '<g clip-path="url(#map-clip)">',
    ]
    if surveyed_m is not None and not surveyed_m.is_empty:
        body.append(
            f'<path d="{_path_d(surveyed_m, cv)}" fill="#e8eef3" stroke="#9fb3c8" '
            'stroke-width="0.6" fill-rule="evenodd"/>'
        )
    legend: list[tuple[str, str]] = []
    lines = [g for g in path_lines_m if g is not None and not g.is_empty]
    if lines:
        d = []
        for line in shapely.simplify(lines, SIMPLIFY_PX / cv.scale_px_per_m):
            for part in shapely.get_parts(line):
                xy = cv.px(np.asarray(part.coords)[:, :2])
                if len(xy) >= 2:
                    d.append("M" + "L".join(f"{_f(x)},{_f(y)}" for x, y in xy))
        body.append(
            f'<path d="{"".join(d)}" fill="none" stroke="#5c7cfa" stroke-width="0.9" '
            'stroke-opacity="0.7"/>'
        )
        legend.append(('<path d="M-8,0h16" stroke="#5c7cfa" stroke-width="1.5"/>', "flight path"))
    cls = np.asarray(tree_class).astype(str).reshape(-1)
    for name, colour in class_colours.items():
        m = cls == name
        if not m.any():
            continue
        xy = cv.px(tree_xy_m[m])
        body.append(
            f'<g class="trees" data-class="{_esc(name)}" fill="{colour}" stroke="black" '
            'stroke-width="0.3">'
            + "".join(f'<circle cx="{_f(x)}" cy="{_f(y)}" r="{MARKER_R_PX}"/>' for x, y in xy)
            + "</g>"
        )
        legend.append((_dot(colour), f"{name or 'unclassed'} ({int(m.sum())})"))
    if len(missing_xy_m):
        body.append(
            f'<path class="missing" d="{_cross_d(cv.px(missing_xy_m))}" stroke="#d62828" '
            'stroke-width="1.3"/>'
        )
        legend.append(
            (
                f'<path d="{_cross_d(np.zeros((1, 2)))}" stroke="#d62828" stroke-width="1.3"/>',
                f"missing ({len(missing_xy_m)})",
            )
        )
    body.append("</g>")
    body += _axes(cv, origin_m, crs_name) + _scale_and_north(cv) + _legend(cv, legend)
    return _figure(cv, "map of the trees", title, body)


def ramp_colours(values: np.ndarray, vmax: float) -> np.ndarray:
    """Values in [0, vmax] -> (..., 3) uint8 RGB along ``DENSITY_RAMP`` (linear between its
    stops); NaN -> 0 (the caller masks it)."""
    stops = np.array(
        [[int(c[i : i + 2], 16) for i in (1, 3, 5)] for c in DENSITY_RAMP], dtype=np.float64
    )
    t = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64)) / max(vmax, 1e-9), 0, 1)
    pos = t * (len(stops) - 1)
    i = np.minimum(pos.astype(int), len(stops) - 2)
    w = (pos - i)[..., None]
    return np.round(stops[i] * (1 - w) + stops[i + 1] * w).astype(np.uint8)


def density_png(per_ha: np.ndarray, vmax: float) -> bytes:
    """(ny, nx) trees per hectare, NaN where not observed -> a PNG of one pixel a cell, north
    row first; unobserved cells transparent."""
    g = np.asarray(per_ha, dtype=np.float64)
    rgb = ramp_colours(g, vmax)
    alpha = np.where(np.isfinite(g), 255, 0).astype(np.uint8)
    bgra = np.dstack([rgb[..., ::-1], alpha])
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(bgra))
    if not ok:  # pragma: no cover - cv2 encodes any uint8 BGRA image
        raise ValueError("the density grid could not be encoded as PNG")
    return buf.tobytes()


def density_svg(
    *,
    per_ha: np.ndarray,
    x0_m: float,
    y0_m: float,
    cell_m: float,
    zones: Sequence[tuple[str, str, shapely.Geometry]],
    origin_m: tuple[float, float],
    crs_name: str,
    title: str = "Density",
) -> str:
    """The density grid (ny, nx) trees per hectare, north-west corner ``(x0_m, y0_m)``, with a
    colour bar and the zones (label, rate text, polygon in metres) outlined and named."""
    g = np.asarray(per_ha, dtype=np.float64)
    ny, nx = g.shape
    finite = g[np.isfinite(g)]
    vmax = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    extent = (x0_m, y0_m - ny * cell_m, x0_m + nx * cell_m, y0_m)
    cv = canvas_for(extent, right_extra_px=COLOURBAR_PX)
    tl = cv.px(np.array([[extent[0], extent[3]]]))[0]
    uri = "data:image/png;base64," + base64.b64encode(density_png(g, vmax)).decode("ascii")
    body = [
        f'<image href="{uri}" x="{_f(tl[0])}" y="{_f(tl[1])}" '
        f'width="{_f(nx * cell_m * cv.scale_px_per_m)}" '
        f'height="{_f(ny * cell_m * cv.scale_px_per_m)}" preserveAspectRatio="none" '
        'style="image-rendering:pixelated"/>'
    ]
    for name, rate, geom in zones:
        if geom is None or geom.is_empty:
            continue
        body.append(
            f'<path class="zone" d="{_path_d(geom, cv)}" fill="none" stroke="#3d405b" '
            'stroke-width="1.1" fill-rule="evenodd"/>'
        )
        c = cv.px(np.array(geom.representative_point().coords)[:, :2])[0]
        body.append(
            # a white halo: the label stays readable over the darkest cells
            f'<text x="{_f(c[0])}" y="{_f(c[1])}" text-anchor="middle" font-size="10" '
            'fill="#3d405b" stroke="white" stroke-width="3" stroke-opacity="0.85" '
            f'paint-order="stroke">{_esc(name)}<tspan x="{_f(c[0])}" dy="12">{_esc(rate)}'
            "</tspan></text>"
        )
    body += _axes(cv, origin_m, crs_name) + _scale_and_north(cv)
    body += _colourbar(cv, vmax, f"trees per ha ({cell_m:g} m cells)")
    return _figure(cv, "density map", title, body)


def _colourbar(cv: Canvas, vmax: float, label: str) -> list[str]:
    x = cv.left_px + cv.plot_w_px + 18
    top, h, w = cv.top_px + 0.1 * cv.plot_h_px, 0.8 * cv.plot_h_px, 14.0
    stops = "".join(
        f'<stop offset="{i / (len(DENSITY_RAMP) - 1):.3f}" stop-color="{c}"/>'
        for i, c in enumerate(DENSITY_RAMP)
    )
    out = [
        f'<linearGradient id="density-ramp" x1="0" y1="1" x2="0" y2="0">{stops}</linearGradient>',
        f'<rect x="{_f(x)}" y="{_f(top)}" width="{w}" height="{_f(h)}" '
        'fill="url(#density-ramp)" stroke="#444" stroke-width="0.6"/>',
    ]
    step = nice_step(vmax, 4)
    for v in np.arange(0.0, vmax + 1e-9, step):
        y = top + h * (1 - v / vmax)
        out.append(f'<path d="M{_f(x + w)},{_f(y)}h4" stroke="#444" stroke-width="0.8"/>')
        out.append(f'<text x="{_f(x + w + 7)}" y="{_f(y + 4)}">{v:g}</text>')
    cx = x + w + 52
    out.append(
        f'<text transform="translate({_f(cx)},{_f(top + h / 2)}) rotate(-90)" '
        f'text-anchor="middle">{_esc(label)}</text>'
    )
    return out

"""``report.html``: one self-contained page for the grower.

Counts per size class and per row, a map of the trees coloured by size over the frame
footprints with the missing trees and the flight path, the density map with the management
zones, the zones' rates, areas and tree counts, and a summary of the inputs and settings. The
figures are inline SVG (``export.svg``), so the file can be mailed or opened offline and needs
no plotting library to write.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import TYPE_CHECKING, Any

import shapely
from pyproj import Transformer

from ..outputs import write_text_atomic
from ..sizes import SIZE_CLASSES
from .svg import density_svg, map_svg

if TYPE_CHECKING:
    from ..analysis.analyse import Analytics

__all__ = ["write_report"]

CLASS_COLOURS = {"small": "#f2c14e", "young": "#7fb800", "large": "#0b6e4f", "": "#999999"}


def _geoms_m(path: Path, to_m: Transformer) -> list:
    from ..analysis.analyse import reproject
    from .gis import read_feature_collection

    if not path.exists():
        return []
    try:
        fc = read_feature_collection(path)
        return [reproject(f["geometry"], to_m) for f in fc.get("features", [])]
    except (ValueError, KeyError, TypeError, shapely.errors.GEOSException):
        return []  # a damaged side layer costs the report its outline, not the whole page


def _origin_m(an: Analytics) -> tuple[float, float]:
    """The grid's south-west corner: the maps' ticks count metres from it."""
    g = an.grid
    return g.x0_m, g.y0_m - g.shape[0] * g.cell_m


def _map_figure(an: Analytics, results: Path, to_m: Transformer) -> str:
    return map_svg(
        tree_xy_m=an.tree_xy_m,
        tree_class=an.size_class,
        class_colours={c: CLASS_COLOURS[c] for c in SIZE_CLASSES},
        missing_xy_m=an.missing_xy_m,
        surveyed_m=an.surveyed_m,
        path_lines_m=_geoms_m(results / "flight_path.geojson", to_m),
        origin_m=_origin_m(an),
        crs_name=an.crs.name,
    )


def _density_figure(an: Analytics) -> str:
    g = an.grid
    return density_svg(
        per_ha=g.trees_per_ha,
        x0_m=g.x0_m,
        y0_m=g.y0_m,
        cell_m=g.cell_m,
        zones=[(z.name, f"{z.rate:g} {z.unit}", z.geometry) for z in an.zones],
        origin_m=_origin_m(an),
        crs_name=an.crs.name,
        title="Density" + (" and management zones" if an.zones else ""),
    )


def _text(v: object) -> str:
    """A value for a grower's table: nothing for None, never a Python repr of a dict."""
    if v is None:
        return ""
    if isinstance(v, dict):
        return ", ".join(f"{_words(k)} {_text(x)}" for k, x in v.items())
    if isinstance(v, list | tuple):
        return ", ".join(_text(x) for x in v)
    if isinstance(v, bool):
        return "yes" if v else "no"
    return str(v)


def _words(key: object) -> str:
    """A settings key in words: ``small_max_m`` -> ``small max (m)``."""
    k = "" if key is None else str(key)
    for unit in ("_m", "_s", "_ha", "_deg"):
        if k.endswith(unit):
            return k[: -len(unit)].replace("_", " ") + f" ({unit[1:]})"
    return k.replace("_", " ")


def _flight_line(summary: dict) -> str:
    """'Flight of 2026-05-01 at 10:00 UTC, 34.4521° S 150.8803° E, video flight.mp4'."""
    start = str((summary.get("sync") or {}).get("video_start_utc") or "")
    home = (summary.get("inputs") or {}).get("home") or []
    parts = []
    if len(start) >= 16:
        parts.append(f"Flight of {start[:10]} at {start[11:16]} UTC")
    if len(home) >= 2 and home[0] is not None and home[1] is not None:
        lat, lon = float(home[0]), float(home[1])
        parts.append(
            f"{abs(lat):.4f}\u00b0 {'S' if lat < 0 else 'N'} "
            f"{abs(lon):.4f}\u00b0 {'W' if lon < 0 else 'E'}"
        )
    video = (summary.get("inputs") or {}).get("video")
    if video:
        parts.append(f"video {video}")
    return ", ".join(parts)


def _table(head: list[str], rows: list[list[Any]]) -> str:
    th = "".join(f"<th>{html.escape(str(h))}</th>" for h in head)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows
    )
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:980px;
color:#222;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid
#ddd}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:3px 9px;
text-align:right}th{background:#f3f5f7}td:first-child,th:first-child{text-align:left}
.big{font-size:2.2em;font-weight:600}.muted{color:#666;font-size:.9em}figure{margin:0}svg{max-width:100%}
.warn{background:#fff4e5;border-left:4px solid #f0a030;padding:.4em .8em}
"""


def write_report(path: Path, summary: dict, an: Analytics, results: Path) -> Path:
    """Write ``report.html`` from the summary and the analytics of a results folder."""
    to_m = Transformer.from_crs("EPSG:4326", an.crs, always_xy=True)
    a = an.to_dict()
    counts = summary.get("counts", {})
    total = len(an.size_class)
    cls_rows = [[c, int((an.size_class == c).sum())] for c in SIZE_CLASSES]
    cls_rows.append(["total", total])
    lat = an.lattice
    if lat.found:
        miss: dict[int, int] = {}
        for r in an.missing_row:
            miss[int(r)] = miss.get(int(r), 0) + 1
        row_rows = [
            [r, a["trees_per_row"].get(str(r), 0), miss.get(r, 0)] for r in range(1, lat.rows + 1)
        ]
        grid_html = (
            f"<p>{lat.rows} rows at {lat.row_azimuth_deg:.1f}&deg; from north, "
            f"{lat.row_spacing_m:.2f} m apart; trees every {lat.tree_spacing_m:.2f} m; "
            f"{lat.on_grid_fraction:.0%} of the trees on the grid, "
            f"{a['trees_off_grid']} off it.</p>" + _table(["row", "trees", "missing"], row_rows)
        )
    else:
        grid_html = (
            f"<p class='warn'>No planting grid: {html.escape(lat.reason)}. No missing "
            "trees are reported.</p>"
        )
    zone_html = (
        _table(
            ["zone", "rate", "unit", "area (ha)", "trees"],
            [[z.name, f"{z.rate:g}", z.unit, f"{z.area_m2 / 1e4:.3f}", z.trees] for z in an.zones],
        )
        if an.zones
        else "<p class='muted'>No zone rule table was given ([zones] in the preset, or "
        "<code>fieldcount report --zones RULES.toml</code>).</p>"
    )
    inputs = summary.get("inputs", {})
    frames = summary.get("frames", {})
    sync = summary.get("sync", {})
    timings = summary.get("timings", {})
    given = summary.get("health")
    health: dict = given if isinstance(given, dict) else {}
    warnings = list(summary.get("telemetry", {}).get("warnings", [])) + list(
        summary.get("output_notes", []) or []
    )
    skipped = frames.get("skipped") or {}
    skipped_text = (
        ", ".join(f"{_words(k)} {v}" for k, v in skipped.items() if v) or "none"
        if isinstance(skipped, dict)
        else _text(skipped)
    )
    overlap = summary.get("time_overlap") or {}
    inp_rows = [
        ["video", _text(inputs.get("video"))],
        ["frames", f"{_text(frames.get('processed'))} processed of {_text(inputs.get('frames'))}"],
        ["frames skipped", skipped_text],
        ["telemetry", f"{_text(inputs.get('telemetry'))} ({_text(inputs.get('log_kind'))})"],
        ["video start", f"{_text(sync.get('video_start_utc'))} ({_words(sync.get('method'))})"],
    ]
    if overlap:
        inp_rows.append(["frames with a pose", f"{overlap.get('share', 0):.0%}"])
    inp_rows += [
        ["area covered", f"{a['surveyed_area_ha']:.3f} ha"],
        [
            "processing",
            f"{timings.get('fps') or 0:.1f} frames/s, {timings.get('total_s') or 0:.0f} s",
        ],
        ["fieldcount", _text(summary.get("fieldcount_version"))],
    ]
    survey = summary.get("settings_report", {}).get("survey", {})
    survey = survey if isinstance(survey, dict) else {}
    set_rows = [[_words(k), _text(v)] for k, v in survey.items()]
    small_max, young_max = survey.get("small_max_m"), survey.get("young_max_m")
    meaning = {
        "small": f"crown under {small_max:g} m" if small_max else "",
        "young": f"crown {small_max:g} to {young_max:g} m" if small_max and young_max else "",
        "large": f"crown {young_max:g} m or more" if young_max else "",
    }
    cls_rows = [[c, meaning.get(str(c), ""), n] for c, n in cls_rows[:-1]] + [["total", "", total]]
    look = health.get("problems") or []
    warn_html = "".join(f"<p class='warn'>{html.escape(str(w))}</p>" for w in warnings)
    health_html = (
        "<div class='warn' id='health'><b>This result needs a look:</b><ul>"
        + "".join(f"<li>{html.escape(str(p))}</li>" for p in look)
        + "</ul></div>"
        if look
        else ""
    )
    dens = a["density"]
    tracks = counts.get("tracks_confirmed")
    detail_rows = []
    if tracks is not None:
        detail_rows.append(["crowns followed across frames (before passes were merged)", tracks])
    surv = summary.get("survey") or {}
    got = surv.get("crown_heights")
    heights: dict = got if isinstance(got, dict) else {}
    height_html = ""
    if heights.get("trees_with_height"):
        q = heights.get("quartiles_m") or [None, None]
        height_html = (
            "<h2>Crown heights</h2><p id='crown-heights'>From each crown's parallax in the video: "
            f"median {_text(heights.get('median_m'))} m above the ground (half the trees between "
            f"{_text(q[0])} and {_text(q[1])} m), for {heights['trees_with_height']} of {total} "
            "trees; the height of the crown's centre, not the treetop. Ground-level green "
            f"left out: {_text(surv.get('low_green_dropped', 0))}; candidates never shown to "
            f"stand up left out: {_text(surv.get('heightless_dropped', 0))}; green without a "
            "height or below the threshold, away from every standing tree or off their "
            "planting grid, left out: "
            f"{_text(surv.get('away_from_standing_dropped', 0))}; candidates whose passes "
            "together put them at ground level left out: "
            f"{_text(surv.get('ground_level_trees_dropped', 0))}; candidates never shown to "
            "stand up that are pieces of one crown (inside a standing crown, or several at one "
            "place of the planting grid) left out: "
            f"{_text(surv.get('pieces_of_standing_crowns_dropped', 0))}.</p>"
        )
    for k, v in surv.items():
        if isinstance(v, int | float) and not isinstance(v, bool):
            detail_rows.append([_words(k), v])
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>fieldcount report</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>{CSS}</style></head><body>
<h1>Tree inventory</h1>
<p class="muted" id="flight">{html.escape(_flight_line(summary))}</p>
{health_html}
<p><span class="big" id="tree-count">{total}</span> trees,
<span id="missing-count">{len(an.missing_xy_m)}</span> missing,
{a["surveyed_area_ha"]:.2f} ha surveyed, {dens["mean_trees_per_ha"]:.0f} trees/ha.</p>
{warn_html}
<h2>Size classes</h2>{_table(["class", "meaning", "trees"], cls_rows)}
{height_html}
<h2>Map</h2><figure>{_map_figure(an, results, to_m)}</figure>
<h2>Planting grid and missing trees</h2>{grid_html}
<h2>Density</h2><figure>{_density_figure(an)}</figure>
<p class="muted">{dens["cells_covered"]} cells of {dens["cell_m"]:g} m observed,
{dens["trees_in_cells"]} trees in them.</p>
<h2>Management zones</h2>{zone_html}
<h2>Inputs</h2>{_table(["", ""], inp_rows)}
<h2>Settings</h2>{_table(["setting", "value"], set_rows)}
<h2>Processing details</h2>{_table(["", ""], detail_rows)}
</body></html>
"""
    write_text_atomic(path, page)
    return path

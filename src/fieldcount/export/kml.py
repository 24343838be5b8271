"""``results.kml``: the GIS layers for Google Earth, written directly (not through OGR's KML
driver, which can neither name placemarks from a field of our choice nor style them).

Each layer is a ``<Folder>``; every placemark has a ``<name>`` (a tree: ``tree 12 (large)``),
a style (trees coloured by size class, missing trees red, polygons outlined and see-through)
and its properties in typed ``<SchemaData>`` (a ``<Schema>`` per layer with ``int``,
``double`` and ``string`` fields, which GDAL and Google Earth read back with their types);
a ``*_utc`` time becomes the placemark's ``<TimeStamp>``.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np
import shapely

from ..outputs import atomic_output
from .gis import Layer

__all__ = ["write_kml", "SIZE_CLASS_COLOURS"]

# KML colours are aabbggrr
SIZE_CLASS_COLOURS = {"small": "ff00ffff", "young": "ff0099ff", "large": "ff00cc00"}
_STYLES = {
    **{f"tree_{k}": ("icon", v, 0.7) for k, v in SIZE_CLASS_COLOURS.items()},
    "tree": ("icon", "ffffffff", 0.7),
    "missing": ("icon", "ff0000ff", 0.9),
    "line": ("line", "ffff8800", 2.0),
    "area": ("poly", "ff00aaff", 1.5),
}
_ICON = "http://maps.google.com/mapfiles/kml/shapes/placemark_circle.png"


def _style_xml(sid: str, kind: str, colour: str, size: float) -> str:
    if kind == "icon":
        return (
            f'<Style id="{sid}"><IconStyle><color>{colour}</color><scale>{size}</scale>'
            f"<Icon><href>{_ICON}</href></Icon></IconStyle></Style>"
        )
    if kind == "line":
        return (
            f'<Style id="{sid}"><LineStyle><color>{colour}</color><width>{size}</width>'
            "</LineStyle></Style>"
        )
    fill = "40" + colour[2:]  # a quarter opaque: the trees below stay visible
    return (
        f'<Style id="{sid}"><LineStyle><color>{colour}</color><width>{size}</width></LineStyle>'
        f"<PolyStyle><color>{fill}</color></PolyStyle></Style>"
    )


def _coords(a: np.ndarray) -> str:
    return " ".join(
        ",".join(f"{v:.9f}" if i < 2 else f"{v:.2f}" for i, v in enumerate(p)) for p in a
    )


def _geometry_xml(g: shapely.Geometry) -> str:
    t = g.geom_type
    if t == "Point":
        return f"<Point><coordinates>{_coords(np.asarray(g.coords))}</coordinates></Point>"
    if t == "LineString":
        return (
            f"<LineString><coordinates>{_coords(np.asarray(g.coords))}</coordinates></LineString>"
        )
    if t == "Polygon":
        inner = "".join(
            f"<innerBoundaryIs><LinearRing><coordinates>{_coords(np.asarray(r.coords))}"
            "</coordinates></LinearRing></innerBoundaryIs>"
            for r in g.interiors
        )
        return (
            "<Polygon><outerBoundaryIs><LinearRing><coordinates>"
            f"{_coords(np.asarray(g.exterior.coords))}</coordinates></LinearRing>"
            f"</outerBoundaryIs>{inner}</Polygon>"
        )
    return "<MultiGeometry>" + "".join(_geometry_xml(p) for p in g.geoms) + "</MultiGeometry>"


def _field(layer: str, key: str) -> str:
    """A property's KML field name: ``id`` is the KML element id to readers (GDAL renames it),
    so a tree's id is ``tree_id``."""
    return f"{layer.rstrip('s')}_id" if key == "id" else key


def _kml_type(col: np.ndarray) -> str:
    if col.dtype.kind in "iu":
        return "int"
    if col.dtype.kind == "f":
        return "double"
    return "string"


def _name(layer: str, props: dict[str, object], i: int) -> str:
    pid = props.get("id")
    if layer == "trees":
        cls = props.get("size_class")
        return f"tree {pid} ({cls})" if cls else f"tree {pid}"
    if layer == "missing":
        return f"missing tree, row {props.get('row')} position {props.get('position')}"
    if layer == "zones":
        return str(props.get("name") or f"zone {i + 1}")
    if layer == "density":
        return f"{props.get('trees')} trees ({props.get('trees_per_ha')}/ha)"
    if layer == "footprints":
        return f"frame {props.get('frame')}"
    return layer.replace("_", " ")


def _style(layer: str, props: dict[str, object], gtype: str) -> str:
    if layer == "trees":
        cls = props.get("size_class")
        return f"tree_{cls}" if cls in SIZE_CLASS_COLOURS else "tree"
    if layer == "missing":
        return "missing"
    return "line" if "LineString" in gtype else "area"


def _layer_xml(
    name: str,
    geoms: np.ndarray,
    cols: dict[str, np.ndarray],
    gtype: str,
    *,
    first: int = 0,
) -> Iterator[str]:
    """One layer's placemarks, a placemark at a time; the first part (``first`` 0: the index
    of its first feature in the layer) opens the layer with its ``<Schema>`` and ``<Folder>``,
    which the caller closes."""
    keys = [k for k in cols if not k.endswith("utc")]
    if first == 0:
        yield f'<Schema name="{name}" id="{name}">'
        for k in keys:
            yield f'<SimpleField type="{_kml_type(np.asarray(cols[k]))}" name="{k}"/>'
        yield f"</Schema><Folder><name>{escape(name)}</name>"
    for i, g in enumerate(geoms):
        props = {}
        for k, c in cols.items():
            masked = isinstance(c, np.ma.MaskedArray) and bool(np.ma.getmaskarray(c)[i])
            v = None if masked else np.asarray(c)[i]
            if isinstance(v, float) and not np.isfinite(v):
                v = None
            props[k] = v.item() if isinstance(v, np.generic) else v
        data = "".join(
            f'<SimpleData name="{_field(name, k)}">{escape(str(props[k]))}</SimpleData>'
            for k in keys
            if props[k] is not None and props[k] != ""
        )
        when = next(
            (str(props[k]) for k in cols if k.endswith("utc") and props[k] is not None), None
        )
        ts = f"<TimeStamp><when>{when.replace(' ', 'T')}Z</when></TimeStamp>" if when else ""
        yield (
            f"<Placemark><name>{escape(_name(name, props, first + i))}</name>{ts}"
            f"<styleUrl>#{_style(name, props, gtype)}</styleUrl>"
            f'<ExtendedData><SchemaData schemaUrl="#{name}">{data}</SchemaData></ExtendedData>'
            f"{_geometry_xml(g)}</Placemark>"
        )


def write_kml(path: Path, layers: Iterable[Layer]) -> int:
    """Layers of (name, shapely geometries, property columns, geometry type) as one KML;
    returns how many layers it holds. A part that follows a part of the same name continues
    its layer (``gis.iter_geojson_layers``).

    The text goes to the file a placemark at a time and ``layers`` is taken one part at a
    time, so a generator keeps one part in memory: an hour's KML (19 MB, 18,000 footprints)
    held as one string and its parts took 58 MB above the layers themselves (measured)."""
    n, previous, first = 0, None, 0
    with atomic_output(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write('<?xml version="1.0" encoding="UTF-8"?>\n')
        fh.write(
            '<kml xmlns="http://www.opengis.net/kml/2.2"><Document><name>fieldcount results</name>'
        )
        for sid, spec in _STYLES.items():
            fh.write("\n" + _style_xml(sid, *spec))
        for layer in layers:
            name = layer[0]
            if name != previous:
                if previous is not None:
                    fh.write("\n</Folder>")
                n, previous, first = n + 1, name, 0
            for part in _layer_xml(*layer, first=first):
                fh.write("\n" + part)
            first += len(layer[1])
            del layer  # before the next part is made
        if previous is not None:
            fh.write("\n</Folder>")
        fh.write("\n</Document></kml>")
    return n

"""Trees in still images and orthomosaics (``fieldcount detect IMAGE --out DIR``).

A GeoTIFF is read in overlapping windows (bounded memory for any size, rasterio); each tile's
detections are kept only when their centre lies in the tile's core (the tile less half the
overlap on every inner side), so a crown on a seam is found whole in one tile and never twice.
A georeferenced image gives trees in WGS84; a plain image with ``gsd_m`` gives pixel positions
with metric sizes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..config import Settings
from ..errors import InputFileError, VideoError
from ..outputs import atomic_output, points_feature_collection, write_csv_atomic, write_json_atomic
from ..sizes import size_classes
from .canopy import detect_canopies
from .detections import Detections

__all__ = ["OrthoResult", "detect_image", "overview", "write_outputs"]


@dataclass(frozen=True)
class OrthoResult:
    """The crowns found in one orthomosaic or image: its size and geo-reference, the detections
    in full-resolution pixels and their positions and sizes on the ground."""

    path: str
    width: int
    height: int
    gsd_m: float
    georeferenced: bool
    crs: str | None
    uv: np.ndarray  # (N, 2) full-image pixel centres
    diameter_m: np.ndarray
    size_class: np.ndarray
    score: np.ndarray
    lat: np.ndarray | None
    lon: np.ndarray | None
    tiles: int

    @property
    def count(self) -> int:
        return len(self.uv)


# a plain image (PNG, JPEG) is decoded whole: at most this many pixels (~1 GB as BGR)
MAX_DECODED_PIXELS = 300e6


def image_header_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG or JPEG header without decoding it; None for other kinds
    (or a header too damaged to say)."""
    import struct

    with open(path, "rb") as fh:
        head = fh.read(32)
        if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
            w, h = struct.unpack(">II", head[16:24])
            return int(w), int(h)
        if head[:2] != b"\xff\xd8":
            return None
        fh.seek(2)
        while True:  # JPEG markers up to the frame header (SOF0-SOF15 less DHT/JPG/DAC)
            b = fh.read(1)
            while b and b != b"\xff":
                b = fh.read(1)
            while b == b"\xff":
                b = fh.read(1)
            if not b:
                return None
            marker = b[0]
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                seg = fh.read(7)
                if len(seg) < 7:
                    return None
                h, w = struct.unpack(">HH", seg[3:7])
                return int(w), int(h)
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                continue
            size = fh.read(2)
            if len(size) < 2:
                return None
            fh.seek(struct.unpack(">H", size)[0] - 2, 1)


def _to_bgr8(bands: np.ndarray, path: Path) -> np.ndarray:
    """(C, H, W) raster bands to BGR uint8 (RGB order assumed; 16-bit stretched)."""
    if bands.shape[0] < 3:
        raise VideoError(
            f"{path}: {bands.shape[0]}-band image: expected an RGB image (3 or 4 bands)"
        )
    rgb: np.ndarray = bands[:3].astype(np.float32)
    if bands.dtype != np.uint8:
        lo, hi = np.percentile(rgb, 0.5), np.percentile(rgb, 99.5)
        rgb = (rgb - lo) / np.float64(max(float(hi - lo), 1e-6)) * 255.0
    rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(np.transpose(rgb[::-1], (1, 2, 0)))


def _gsd_from_transform(transform, crs, height: int, width: int = 0) -> float:
    """Metres on the ground per pixel at the image centre. A projected CRS's unit is not a
    ground metre away from its true scale: Web Mercator (the tiles of every web map) is
    1 / cos(latitude) too large, 7 % at 21 degrees; the projection's own scale factor there
    corrects it."""
    a, b, d, e = transform.a, transform.b, transform.d, transform.e
    px = math.sqrt(abs(a * e - b * d))
    if crs is not None and crs.is_geographic:
        lat = transform.f + e * height / 2.0
        return px * 111_320.0 * math.sqrt(abs(math.cos(math.radians(lat))))  # metres per degree
    if crs is not None and crs.is_projected:
        try:
            from pyproj import CRS, Proj, Transformer

            pcrs = CRS.from_user_input(crs.to_wkt())
            # the image centre, written out: affine's `*` on points is deprecated, `@` new
            xc = transform.c + transform.a * width / 2.0 + transform.b * height / 2.0
            yc = transform.f + transform.d * width / 2.0 + transform.e * height / 2.0
            lon, lat = Transformer.from_crs(pcrs, "EPSG:4326", always_xy=True).transform(xc, yc)
            f = Proj(pcrs).get_factors(lon, lat)
            unit = pcrs.axis_info[0].unit_conversion_factor if pcrs.axis_info else 1.0
            scale = math.sqrt(f.areal_scale)
            if math.isfinite(scale) and scale > 0:
                return px * unit / scale
        except Exception:  # an exotic CRS pyproj cannot take apart: its unit as metres
            return px
    return px


def _open_raster(path: Path):
    try:
        import rasterio
    except ImportError:
        return None
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            ds = rasterio.open(path)
    except Exception:  # not a format GDAL reads: fall back to OpenCV
        return None
    if ds.driver not in ("GTiff", "COG", "VRT", "JP2OpenJPEG"):
        ds.close()
        return None
    return ds


def detect_image(
    path: str | Path,
    *,
    settings: Settings | None = None,
    gsd_m: float | None = None,
    tile_px: int = 2048,
    progress: Callable[[int, int], None] | None = None,
) -> OrthoResult:
    """Detect the trees of one image or orthomosaic (see module doc); ``progress(done,
    total)`` is called after every tile. A GeoTIFF runs in tiles of ``tile_px`` pixels,
    grown where needed to hold the largest crown's overlap (``max_diameter_m``) and a core."""
    p = Path(path)
    if not p.exists():
        raise InputFileError(f"{p}: no such file")
    if p.is_dir():
        raise InputFileError(f"{p}: is a directory, expected an image")
    st = settings or Settings()
    ds = _open_raster(p)
    if ds is not None:
        try:
            return _detect_raster(ds, p, st, gsd_m, tile_px, progress)
        finally:
            ds.close()
    dims = image_header_size(p)
    if dims is not None and dims[0] * dims[1] > MAX_DECODED_PIXELS:
        raise VideoError(
            f"{p}: header says {dims[0]} x {dims[1]} px ({dims[0] * dims[1] / 1e6:.0f} MP), more "
            f"than the {MAX_DECODED_PIXELS / 1e6:.0f} MP decoded whole here: save it as a tiled "
            "GeoTIFF (read in windows, any size)"
        )
    try:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is None:
        raise VideoError(f"{p}: not an image OpenCV or GDAL can read")
    if img.ndim == 2 or img.shape[2] < 3:
        raise VideoError(f"{p}: one-channel image: expected an RGB image")
    if img.shape[2] == 4:
        img = img[..., :3]
    if img.dtype != np.uint8:
        img = _to_bgr8(np.transpose(img[..., ::-1], (2, 0, 1)), p)
    if gsd_m is None:
        raise VideoError(f"{p}: not georeferenced: give --gsd METRES (ground size of a pixel)")
    det = _tiled(
        lambda x, y, w, h: img[y : y + h, x : x + w],
        img.shape[1],
        img.shape[0],
        gsd_m,
        st,
        tile_px,
        progress,
    )
    return _result(p, img.shape[1], img.shape[0], gsd_m, det, st, None, None)


def _detect_raster(
    ds,
    p: Path,
    st: Settings,
    gsd_m: float | None,
    tile_px: int,
    progress: Callable[[int, int], None] | None = None,
) -> OrthoResult:
    from rasterio.windows import Window

    if ds.count < 3:
        raise VideoError(f"{p}: {ds.count}-band image: expected an RGB image (3 or 4 bands)")
    georef = ds.crs is not None and not ds.transform.is_identity
    if gsd_m is None:
        if not georef:
            raise VideoError(
                f"{p}: the GeoTIFF has no CRS or geotransform: give --gsd METRES to detect in "
                "pixel coordinates"
            )
        gsd_m = _gsd_from_transform(ds.transform, ds.crs, ds.height, ds.width)

    def read(x: int, y: int, w: int, h: int) -> np.ndarray:
        return _to_bgr8(ds.read([1, 2, 3], window=Window(x, y, w, h)), p)

    uv, det_all, n_tiles = _tiled(read, ds.width, ds.height, gsd_m, st, tile_px, progress)
    lat = lon = None
    if georef and len(uv):
        from pyproj import Transformer

        t = ds.transform
        # pixel centres: rasterio's transform maps pixel corners
        X = t.a * (uv[:, 0] + 0.5) + t.b * (uv[:, 1] + 0.5) + t.c
        Y = t.d * (uv[:, 0] + 0.5) + t.e * (uv[:, 1] + 0.5) + t.f
        lon, lat = Transformer.from_crs(ds.crs, "EPSG:4326", always_xy=True).transform(X, Y)
        lat, lon = np.asarray(lat), np.asarray(lon)
    return _result(
        p,
        ds.width,
        ds.height,
        gsd_m,
        (uv, det_all, n_tiles),
        st,
        lat,
        lon,
        str(ds.crs) if ds.crs else None,
    )


# the least core a tile keeps (pixels)
MIN_TILE_CORE_PX = 64


def _tiled(
    read,
    width: int,
    height: int,
    gsd_m: float,
    st: Settings,
    tile_px: int,
    progress: Callable[[int, int], None] | None = None,
):
    """Detections over overlapping tiles, each kept by the tile whose core holds its centre:
    (uv (N, 2) full-image pixels, the detections, the number of tiles read)."""
    cfg = st.detection
    overlap = int(math.ceil(1.2 * cfg.max_diameter_m / gsd_m)) + 2
    # a tile keeps its core, the tile less the overlap: a tile asked for smaller than the
    # largest crown's reach would keep nothing (84 crowns gave 1), so it grows to fit
    tile_px = max(tile_px, overlap + MIN_TILE_CORE_PX)
    step = tile_px - overlap
    uv_all, keep_rows = [], []
    ys = range(0, max(height - overlap, 1), step)
    xs = range(0, max(width - overlap, 1), step)
    n_tiles = 0
    for y0 in ys:
        for x0 in xs:
            w, h = min(tile_px, width - x0), min(tile_px, height - y0)
            tile = read(x0, y0, w, h)
            n_tiles += 1
            # an empty (nodata) tile of a sparse mosaic has no tree: no detection run
            det = detect_canopies(tile, gsd_m, cfg) if tile.any() else Detections.empty()
            if progress is not None:
                progress(n_tiles, len(ys) * len(xs))
            if not len(det):
                continue
            u, v = det.uv[:, 0] + x0, det.uv[:, 1] + y0
            half = overlap / 2.0
            lo_x = x0 + (half if x0 > 0 else -np.inf)
            lo_y = y0 + (half if y0 > 0 else -np.inf)
            hi_x = x0 + w - (half if x0 + w < width else -np.inf)
            hi_y = y0 + h - (half if y0 + h < height else -np.inf)
            core = (u >= lo_x) & (u < hi_x) & (v >= lo_y) & (v < hi_y)
            # a crown cut by a tile edge that is not the image edge is found whole next door
            inner_cut = det.partial & ~_touches_image_edge(det, x0, y0, width, height, cfg)
            sel = core & ~inner_cut
            uv_all.append(np.column_stack([u[sel], v[sel]]))
            keep_rows.append(det.take(sel))
    if not keep_rows:
        return np.zeros((0, 2)), Detections.empty(), n_tiles
    d = keep_rows[0] if len(keep_rows) == 1 else Detections.concat(keep_rows)
    uv = np.concatenate(uv_all)
    keep = _one_per_crown(uv, d.radius_px, d.score)
    return uv[keep], d.take(keep), n_tiles


# two detections of neighbouring tiles closer than this share of the larger radius are one
# crown found on both sides of the core boundary (their centres differ by a fraction of a pixel)
SEAM_DUPLICATE = 0.25


def _one_per_crown(uv: np.ndarray, radius_px: np.ndarray, score: np.ndarray) -> np.ndarray:
    """Mask (N,) keeping the better-scored of any two detections within ``SEAM_DUPLICATE`` of
    the larger radius of each other."""
    from scipy.spatial import cKDTree

    keep = np.ones(len(uv), bool)
    if len(uv) < 2:
        return keep
    r_max = float(np.max(radius_px)) if len(radius_px) else 0.0
    for a, b in cKDTree(uv).query_pairs(SEAM_DUPLICATE * max(r_max, 1.0)):
        if np.hypot(*(uv[a] - uv[b])) > SEAM_DUPLICATE * max(radius_px[a], radius_px[b]):
            continue
        keep[b if score[a] >= score[b] else a] = False
    return keep


def _touches_image_edge(
    det: Detections, x0: int, y0: int, width: int, height: int, cfg
) -> np.ndarray:
    m = cfg.edge_margin_px + 1
    bx, by = det.bbox[:, 0] + x0, det.bbox[:, 1] + y0
    return (
        (bx <= m)
        | (by <= m)
        | (bx + det.bbox[:, 2] >= width - m)
        | (by + det.bbox[:, 3] >= height - m)
    )


def _result(p, width, height, gsd_m, det, st, lat, lon, crs=None) -> OrthoResult:
    uv, d, n_tiles = det
    cls = size_classes(d.diameter_m, st.survey.small_max_m, st.survey.young_max_m)
    return OrthoResult(
        str(p),
        width,
        height,
        gsd_m,
        lat is not None,
        crs,
        uv,
        d.diameter_m,
        cls,
        d.score,
        lat,
        lon,
        n_tiles,
    )


def overview(path: str | Path, max_px: int = 2048) -> tuple[np.ndarray, float]:
    """A decimated BGR copy of an image (read decimated for GeoTIFFs: bounded memory) and its
    scale relative to the full image."""
    p = Path(path)
    ds = _open_raster(p)
    if ds is not None:
        with ds:
            scale = min(1.0, max_px / max(ds.width, ds.height))
            shape = (3, max(1, int(ds.height * scale)), max(1, int(ds.width * scale)))
            return _to_bgr8(ds.read([1, 2, 3], out_shape=shape), p), scale
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise InputFileError(f"{p}: cannot decode the image (expected a PNG, JPEG or GeoTIFF)")
    scale = min(1.0, max_px / max(img.shape[:2]))
    if scale < 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return img, scale


def write_outputs(
    res: OrthoResult, out_dir: str | Path, overlay: tuple[np.ndarray, float] | None = None
) -> list[Path]:
    """trees.csv (and trees.geojson when georeferenced), written atomically; overlay.png from
    an ``overview`` image."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    rows = []
    for i in range(res.count):
        lat = f"{res.lat[i]:.9f}" if res.lat is not None else ""
        lon = f"{res.lon[i]:.9f}" if res.lon is not None else ""
        rows.append(
            [
                i + 1,
                lat,
                lon,
                round(float(res.diameter_m[i]), 3),
                res.size_class[i],
                1,
                round(float(res.uv[i, 0]), 2),
                round(float(res.uv[i, 1]), 2),
                round(float(res.score[i]), 3),
            ]
        )
    write_csv_atomic(
        out / "trees.csv",
        ["id", "lat", "lon", "diameter_m", "size_class", "observations", "u", "v", "score"],
        rows,
    )
    written.append(out / "trees.csv")
    if res.georeferenced and res.lat is not None and res.lon is not None:
        props = [
            {
                "id": i + 1,
                "diameter_m": round(float(res.diameter_m[i]), 3),
                "size_class": res.size_class[i],
                "observations": 1,
            }
            for i in range(res.count)
        ]
        write_json_atomic(out / "trees.geojson", points_feature_collection(res.lat, res.lon, props))
        written.append(out / "trees.geojson")
    if overlay is not None:
        g, scale = overlay[0].copy(), overlay[1]
        r = res.diameter_m / 2.0 / res.gsd_m * scale
        for (u, v), ri in zip(res.uv * scale, r, strict=True):
            cv2.circle(g, (int(round(u)), int(round(v))), max(2, int(round(ri))), (0, 0, 255), 2)
        with atomic_output(out / "overlay.png") as tmp:
            cv2.imwrite(str(tmp), g)
        written.append(out / "overlay.png")
    return written

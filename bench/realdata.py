"""The real labelled imagery in ``../shared/data`` (see its READMEs), split by area.

Each set is split by area, never at random, into a development part (``dev``: look at it,
tune on it, train on it) and a scoring part (``score``: only ever scored):

- ``tonga``: the GeoTIFF's west half (pixel x < width / 2) is dev, the east half is score;
- ``neon``: in each of the three images the left half (x < width / 2) is dev, the right score;
- ``oil_palm``: tiles whose offset in the source orthomosaic is x < 4608 px are dev (25
  tiles), the others score (26 tiles).

A truth item belongs to the part holding its centre; an unmatched detection to the part
holding its own centre. Used by ``bench_real.py`` (scores) and ``train_detector.py`` (dev
parts only).
"""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from fieldcount.geo.matching import match_points

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
PARTS = ("dev", "score")
TONGA_RADIUS_M = 2.5  # the set's README: a detection within 2.5 m of a mapped point
OIL_PALM_SPLIT_X = 4608  # source-ortho pixel offset: tiles left of it are the dev part
OIL_PALM_GSD_M = 0.2  # ~0.17 m/px native, tiles stretched from 512-640 px to 512
NEON_GSD_M = 0.1


@dataclass(frozen=True)
class Sample:
    """One labelled image: truth as points (N, 2) px with a match radius in px, or boxes
    (N, 4) x, y, w, h px (plus boxes to ignore: a detection there is neither hit nor miss).
    ``part_of(uv) -> (N,) str`` says which part each pixel position belongs to."""

    set_name: str
    path: Path
    gsd_m: float
    points_uv: np.ndarray | None = None
    radius_px: float = 0.0
    boxes: np.ndarray | None = None
    ignore_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    split_x: float | None = None  # x < split_x is dev; None: the whole image is one part
    whole_part: str = "dev"

    def part_of(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, float).reshape(-1, 2)
        if self.split_x is None:
            return np.full(len(uv), self.whole_part, dtype=object)
        return np.where(uv[:, 0] < self.split_x, "dev", "score").astype(object)

    def truth_centres(self) -> np.ndarray:
        if self.points_uv is not None:
            return self.points_uv
        b = self.boxes
        assert b is not None
        return np.column_stack([b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2])


@dataclass
class Tally:
    tp: int = 0
    fp: int = 0
    fn: int = 0

    def add(self, other: Tally) -> None:
        self.tp, self.fp, self.fn = self.tp + other.tp, self.fp + other.fp, self.fn + other.fn

    @property
    def precision(self) -> float:
        return self.tp / max(self.tp + self.fp, 1)

    @property
    def recall(self) -> float:
        return self.tp / max(self.tp + self.fn, 1)

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / max(p + r, 1e-9)


def _inside(uv: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    x0, y0 = boxes[:, 0], boxes[:, 1]
    x1, y1 = x0 + boxes[:, 2], y0 + boxes[:, 3]
    return (
        (uv[:, None, 0] >= x0)
        & (uv[:, None, 0] <= x1)
        & (uv[:, None, 1] >= y0)
        & (uv[:, None, 1] <= y1)
    )


def match_boxes(uv: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matches (detection index, box index): a detection matches a box (x, y, w,
    h) when its centre lies inside it, nearest box centre first (assignment)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    if len(uv) == 0 or len(boxes) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    inside = _inside(uv, boxes)
    cx, cy = boxes[:, 0] + boxes[:, 2] / 2, boxes[:, 1] + boxes[:, 3] / 2
    d = np.hypot(uv[:, None, 0] - cx, uv[:, None, 1] - cy)
    cost = np.where(inside, d, 1e6)
    r, k = linear_sum_assignment(cost)
    ok = cost[r, k] < 1e6
    return r[ok], k[ok]


def match(sample: Sample, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(matched detection index, matched truth index, ignored detections mask)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    ignored = np.zeros(len(uv), bool)
    if sample.points_uv is not None:
        ip, it = match_points(uv, sample.points_uv, sample.radius_px)
        return ip, it, ignored
    boxes = sample.boxes
    assert boxes is not None
    ip, it = match_boxes(uv, boxes)
    if len(sample.ignore_boxes):
        ignored = _inside(uv, sample.ignore_boxes).any(axis=1)
        ignored[ip] = False
    return ip, it, ignored


def score(sample: Sample, uv: np.ndarray) -> dict[str, Tally]:
    """TP, FP, FN per part for detections at pixel centres ``uv`` (N, 2)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    ip, it, ignored = match(sample, uv)
    truth_part = sample.part_of(sample.truth_centres())
    det_part = sample.part_of(uv)
    matched = np.zeros(len(uv), bool)
    matched[ip] = True
    out = {}
    for part in PARTS:
        tp = int((truth_part[it] == part).sum())
        fn = int((truth_part == part).sum()) - tp
        fp = int(((det_part == part) & ~matched & ~ignored).sum())
        out[part] = Tally(tp, fp, fn)
    return out


def tonga(root: Path = SHARED / "real" / "tonga_dev") -> Iterator[Sample]:
    import rasterio
    from pyproj import Transformer

    path = root / "image.tif"
    with rasterio.open(path) as ds:
        t, crs, W, H = ds.transform, ds.crs, ds.width, ds.height
    rows = list(csv.DictReader((root / "points.csv").open()))
    lat = np.array([float(r["lat"]) for r in rows])
    lon = np.array([float(r["lon"]) for r in rows])
    X, Y = Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(lon, lat)
    inv = ~t
    u, v = inv * (np.asarray(X), np.asarray(Y))
    uv = np.column_stack([np.asarray(u) - 0.5, np.asarray(v) - 0.5])
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    # Web Mercator pixels are 1/cos(lat) larger than the ground they cover
    gsd_ground = abs(t.a) * float(np.cos(np.radians(np.median(lat))))
    yield Sample(
        "tonga",
        path,
        gsd_ground,
        points_uv=uv[ok],
        radius_px=TONGA_RADIUS_M / gsd_ground,
        split_x=W / 2,
    )


def _voc(path: Path) -> tuple[np.ndarray, np.ndarray, int]:
    root = ET.parse(path).getroot()
    keep, ignore = [], []
    for obj in root.iter("object"):
        name = (obj.findtext("name") or "").strip()
        bb = obj.find("bndbox")
        assert bb is not None
        x0, y0, x1, y1 = (float(bb.findtext(k) or 0) for k in ("xmin", "ymin", "xmax", "ymax"))
        (ignore if name == "Dead" else keep).append([x0, y0, x1 - x0, y1 - y0])
    width = int(root.findtext("size/width") or 0)
    return np.array(keep, float).reshape(-1, 4), np.array(ignore, float).reshape(-1, 4), width


def neon(root: Path = SHARED / "real" / "neon") -> Iterator[Sample]:
    for png in sorted(root.glob("*.png")):
        boxes, dead, width = _voc(png.with_suffix(".xml"))
        yield Sample("neon", png, NEON_GSD_M, boxes=boxes, ignore_boxes=dead, split_x=width / 2)


def oil_palm(root: Path = SHARED / "oil_palm" / "test") -> Iterator[Sample]:
    coco = json.loads((root / "_annotations.coco.json").read_text())
    boxes: dict[int, list] = {}
    for ann in coco["annotations"]:
        boxes.setdefault(ann["image_id"], []).append(ann["bbox"])
    for im in sorted(coco["images"], key=lambda x: x["file_name"]):
        x_off = int(im["file_name"].split("_")[1])
        yield Sample(
            "oil_palm",
            root / im["file_name"],
            OIL_PALM_GSD_M,
            boxes=np.array(boxes.get(im["id"], []), float).reshape(-1, 4),
            whole_part="dev" if x_off < OIL_PALM_SPLIT_X else "score",
        )


SETS = {"tonga": tonga, "neon": neon, "oil_palm": oil_palm}

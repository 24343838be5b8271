"""The ``learned`` detection backend: a small fully convolutional network, run through
OpenCV's DNN module from an ONNX file (no torch at run time).

The network sees the image resampled to ``NET_GSD_M`` metres per pixel (the crowns' own scale:
a 0.7 m young tree spans ~5 px, a 13 m palm ~90 px, whatever the camera, height or frame size)
and predicts, on a grid of stride ``OUTPUT_STRIDE``, a crown-centre heatmap (CenterNet
manner: a Gaussian peak at every crown centre) and the crown diameter at each centre
(log of net pixels). Crowns are the heatmap's local maxima above ``learned_threshold``,
closer ones than half the larger crown's radius suppressed. Large images run in overlapping
tiles, each keeping the peaks of its core, so a crown on a seam is found once.

Trained by ``bench/train_detector.py`` (``pip install fieldcount[train]``); the shipped model
and its card are in ``detect/models/``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..config import DetectionConfig
from ..errors import ModelError
from ..video.resample import axis_scales, shrink, to_full_res
from .detections import Detections

__all__ = [
    "NET_GSD_M",
    "OUTPUT_STRIDE",
    "default_weights",
    "detect_learned",
    "load_model",
    "max_reduction",
    "run_heatmap",
    "run_heatmap_flipped",
]

NET_GSD_M = 0.15  # metres per network input pixel
OUTPUT_STRIDE = 2  # heatmap cell = 2 input pixels (0.3 m)
NET_MULTIPLE = 16  # the network downsamples 4 times: inputs padded to a multiple of this
TILE_PX = 768  # network-input tile side for large images (bounded memory)
TILE_OVERLAP_PX = 128  # > the largest crown (13 m = 87 px) plus context
MAX_UPSAMPLE = 4.0  # a coarser image than 0.6 m/px has crowns too small to find
PEAK_SPACING = 0.5  # peaks closer than this share of the larger crown's radius: one crown


_SHIPPED = Path(__file__).resolve().parent / "models" / "crowns.onnx"


def default_weights() -> Path:
    """The model shipped with fieldcount."""
    return _SHIPPED


# one network per thread: an OpenCV Net keeps its layer buffers between calls and is not safe
# to run from two threads at once (a Dask worker's threads, the live and batch frame loops)
_PER_THREAD = threading.local()


def _load(path: str, mtime_ns: int) -> cv2.dnn.Net:
    nets = getattr(_PER_THREAD, "nets", None)
    if nets is None:
        nets = _PER_THREAD.nets = {}
    key = (path, mtime_ns)
    if key not in nets:
        if len(nets) >= 4:
            nets.clear()
        nets[key] = _read(path)
    return nets[key]


def _read(path: str) -> cv2.dnn.Net:
    try:
        net = cv2.dnn.readNetFromONNX(path)
    except cv2.error:
        raise ModelError(f"{path}: not a readable ONNX model (damaged or another format)") from None
    if net.empty():
        raise ModelError(f"{path}: not a readable ONNX model (empty network)")
    net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
    # the CPU is every OpenCV's default target; asking for it anyway makes OpenCV 5's graph
    # engine warn on stderr in every run ("Targets are not supported")
    return net


def load_model(weights: str | Path = "") -> cv2.dnn.Net:
    """The crown network from ``weights`` (an ONNX file; empty: the shipped model)."""
    p = Path(weights) if weights else default_weights()
    if not p.is_file():
        raise ModelError(f"{p}: no such model file (detection.weights; expected an ONNX file)")
    return _load(str(p), p.stat().st_mtime_ns)


def run_heatmap(net: cv2.dnn.Net, img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heatmap (h, w) in [0, 1] and log-diameter (h, w) in net pixels for a BGR uint8 image
    already at ``NET_GSD_M``; h, w = ceil(H / OUTPUT_STRIDE), ceil(W / OUTPUT_STRIDE)."""
    H, W = img.shape[:2]
    Hp = -(-H // NET_MULTIPLE) * NET_MULTIPLE
    Wp = -(-W // NET_MULTIPLE) * NET_MULTIPLE
    if (Hp, Wp) != (H, W):  # reflect: a crown cut by the border keeps its shape
        img = cv2.copyMakeBorder(img, 0, Hp - H, 0, Wp - W, cv2.BORDER_REFLECT_101)
    blob = cv2.dnn.blobFromImage(img, 1.0 / 255.0, swapRB=True)
    net.setInput(blob)
    try:
        out = net.forward()[0]  # (2, Hp/s, Wp/s)
    except cv2.error:
        raise ModelError(
            f"the detection model cannot run on a {Wp}x{Hp} input: not a fieldcount crown "
            "model (detection.weights)"
        ) from None
    if out.ndim != 3 or out.shape[0] != 2:
        raise ModelError(
            f"the detection model gives {out.shape[0]} output maps, expected 2 (a heatmap and a "
            "diameter): not a fieldcount crown model (detection.weights)"
        )
    h, w = -(-H // OUTPUT_STRIDE), -(-W // OUTPUT_STRIDE)
    heat = 1.0 / (1.0 + np.exp(-out[0, :h, :w]))
    return heat.astype(np.float32), out[1, :h, :w].astype(np.float32)


# mirror images averaged by ``learned_flips``: cv2.flip codes (None: the image itself)
FLIP_CODES: tuple[int | None, ...] = (None, 0, 1, -1)


def run_heatmap_flipped(net: cv2.dnn.Net, img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`run_heatmap` averaged over ``img`` and its vertical, horizontal and double
    mirror images (each map mirrored back): the network's errors differ between them, its
    crowns do not. Same shapes and units as :func:`run_heatmap`."""
    H, W = img.shape[:2]
    # padded to the network's multiple first, so that each mirror image maps cell for cell
    padded = cv2.copyMakeBorder(
        img, 0, -H % NET_MULTIPLE, 0, -W % NET_MULTIPLE, cv2.BORDER_REFLECT_101
    )
    heat_sum, logd_sum = None, None
    for code in FLIP_CODES:
        heat, logd = run_heatmap(net, padded if code is None else cv2.flip(padded, code))
        if code is not None:
            heat, logd = cv2.flip(heat, code), cv2.flip(logd, code)
        heat_sum = heat if heat_sum is None else heat_sum + heat
        logd_sum = logd if logd_sum is None else logd_sum + logd
    assert heat_sum is not None and logd_sum is not None
    h, w = -(-H // OUTPUT_STRIDE), -(-W // OUTPUT_STRIDE)
    n = float(len(FLIP_CODES))
    return heat_sum[:h, :w] / n, logd_sum[:h, :w] / n


def _peaks(heat: np.ndarray, logd: np.ndarray, thr: float) -> tuple[np.ndarray, ...]:
    """Local maxima above ``thr``: (x, y) in heat cells, score, diameter in net pixels."""
    mx = cv2.dilate(heat, np.ones((3, 3), np.uint8))
    ys, xs = np.nonzero((heat >= mx) & (heat >= thr))
    score = heat[ys, xs]
    diam = np.exp(np.clip(logd[ys, xs], 0.0, 7.0))
    # no sub-cell refinement: a parabola through the peak's neighbours was tried and lowered
    # the development parts' F1 (oil palm 0.906 -> 0.891), for 3 mm less RMSE on calm
    return xs.astype(float), ys.astype(float), score, diam


def _suppress(xy: np.ndarray, score: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Indices of the peaks kept, strongest first, dropping one within PEAK_SPACING of a
    stronger peak's or its own radius (two maxima on one crown)."""
    if len(xy) < 2:
        return np.arange(len(xy))
    order = np.argsort(-score, kind="stable")
    tree = cKDTree(xy)
    dead = np.zeros(len(xy), bool)
    keep = []
    for i in order:
        if dead[i]:
            continue
        keep.append(i)
        for j in tree.query_ball_point(xy[i], PEAK_SPACING * float(r[i])):
            if j != i and PEAK_SPACING * max(r[i], r[j]) >= np.hypot(*(xy[i] - xy[j])):
                dead[j] = True
    return np.array(keep, int)


def _net_scale(gsd_m: float) -> float:
    """The network's input pixels per full-resolution pixel at ``gsd_m`` m per pixel."""
    return min(gsd_m / NET_GSD_M, MAX_UPSAMPLE)


def max_reduction(gsd_m: float) -> int:
    """The largest whole factor a frame of ``gsd_m`` m per pixel may be averaged by before
    ``detect_learned`` (``reduced_by``): the result stays at least as fine as its input."""
    return max(1, math.floor(1.0 / _net_scale(gsd_m) + 1e-9))


def detect_learned(
    frame: np.ndarray,
    gsd_m: float,
    cfg: DetectionConfig | None = None,
    gsd_at: Callable[[np.ndarray], np.ndarray] | None = None,
    reduced_by: int = 1,
    lowest: float | None = None,
) -> Detections:
    """Crowns in a BGR uint8 ``frame`` of ``gsd_m`` metres per pixel (see module doc), as the
    same :class:`Detections` the classical backend returns (full-resolution pixels, metres).

    ``reduced_by`` > 1: ``frame`` is the full-resolution frame already area-averaged by this
    whole factor (a copy the caller made for other work, at least as fine as the network's
    input); ``gsd_m``, ``gsd_at`` and the results stay in full-resolution pixels. ``lowest``:
    the lowest heatmap peak returned (default ``cfg.learned_threshold``; a caller that judges
    the weaker ones by other evidence asks for them, their ``score`` tells them apart)."""
    cfg = cfg or DetectionConfig()
    if not (gsd_m > 0 and math.isfinite(gsd_m)):
        raise ValueError(f"gsd_m must be a positive number of metres per pixel, got {gsd_m!r}")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError("expected a 3-channel BGR frame")
    net = load_model(cfg.weights)
    H, W = frame.shape[0] * reduced_by, frame.shape[1] * reduced_by
    s = _net_scale(gsd_m)
    Wn, Hn = max(1, round(W * s)), max(1, round(H * s))
    if reduced_by > max_reduction(gsd_m):
        raise ValueError(f"a frame reduced by {reduced_by} is coarser than the network's input")
    if reduced_by > 1 or s < 1.0:
        img = shrink(frame, (Wn, Hn))
    elif (Wn, Hn) != (W, H):
        img = cv2.resize(frame, (Wn, Hn), interpolation=cv2.INTER_LINEAR)
    else:
        img = frame
    peak_floor = cfg.learned_threshold if lowest is None else lowest
    xs_l, ys_l, sc_l, d_l = [], [], [], []
    heatmap = run_heatmap_flipped if cfg.learned_flips else run_heatmap
    step = TILE_PX - TILE_OVERLAP_PX
    half = TILE_OVERLAP_PX / 2
    for y0 in range(0, max(Hn - TILE_OVERLAP_PX, 1), step):
        for x0 in range(0, max(Wn - TILE_OVERLAP_PX, 1), step):
            tile = img[y0 : y0 + TILE_PX, x0 : x0 + TILE_PX]
            th, tw = tile.shape[:2]
            heat, logd = heatmap(net, tile)
            x, y, sc, d = _peaks(heat, logd, peak_floor)
            u = (x + 0.5) * OUTPUT_STRIDE - 0.5 + x0  # net pixels, whole image
            v = (y + 0.5) * OUTPUT_STRIDE - 0.5 + y0
            core = (
                (u >= (x0 + half if x0 > 0 else -np.inf))
                & (u < (x0 + tw - half if x0 + tw < Wn else np.inf))
                & (v >= (y0 + half if y0 > 0 else -np.inf))
                & (v < (y0 + th - half if y0 + th < Hn else np.inf))
            )
            xs_l.append(u[core])
            ys_l.append(v[core])
            sc_l.append(sc[core])
            d_l.append(d[core])
    u = np.concatenate(xs_l)
    v = np.concatenate(ys_l)
    score = np.concatenate(sc_l)
    d_net = np.concatenate(d_l)
    keep = _suppress(np.column_stack([u, v]), score, d_net / 2.0)
    u, v, score, d_net = u[keep], v[keep], score[keep], d_net[keep]
    # the input's own scale per axis: its sides were rounded each on its own
    sxy = axis_scales((W, H), (Wn, Hn))
    uv = to_full_res(np.column_stack([u, v]), sxy)
    radius_px = d_net / 2.0 / math.sqrt(float(sxy[0] * sxy[1]))
    gsd = gsd_m if gsd_at is None else np.asarray(gsd_at(uv), float)
    diam = 2.0 * radius_px * gsd
    bbox = np.column_stack(
        [uv[:, 0] - radius_px, uv[:, 1] - radius_px, 2 * radius_px, 2 * radius_px]
    )
    m = cfg.edge_margin_px
    partial = (
        (bbox[:, 0] < m)
        | (bbox[:, 1] < m)
        | (bbox[:, 0] + bbox[:, 2] > W - m)
        | (bbox[:, 1] + bbox[:, 3] > H - m)
    )
    ok = (diam <= cfg.max_diameter_m) & np.where(
        partial, diam >= 0.5 * cfg.min_diameter_m, diam >= cfg.min_diameter_m
    )
    ones = np.ones(len(uv))
    det = Detections(
        uv,
        math.pi * radius_px**2,
        radius_px,
        diam,
        bbox.round().astype(int),
        partial,
        score,
        ones,
        ones,
        cfg.learned_threshold,
    )
    return det.take(ok)

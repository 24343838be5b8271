"""Train the ``learned`` crown detector and export it to ONNX for OpenCV's DNN module.

    pip install -e '.[train]'          # CPU torch and onnx: for training only
    python bench/train_detector.py [--minutes 40] [--arch base|lite|slim] [--sim DIR ...]
        [--init MODEL] [--teacher MODEL] [--out PATH]

Data (see ``realdata.py`` for the split by area): only the **dev** parts of the real sets
(tonga west half, the left half of each NEON image, the oil palm tiles left of x = 4608)
and simulated frames (``fieldcount simulate NAME --out DIR``; every frame of a flight has
its truth in ``frames_truth.csv``). Everything is resampled to ``NET_GSD_M`` and augmented
hard for what the simulator and three real sets cannot cover: white balance, exposure,
contrast, gamma, saturation, blur, sensor noise, JPEG, scale, flips and quarter turns.

Targets on the stride-2 grid: a Gaussian at every crown centre (sigma from the crown size)
with the CenterNet focal loss, and log diameter (net pixels) at the centres with an L1 loss
where the size is known (the tonga points have none). Dead crowns (NEON SOAP) weigh nothing.

``--teacher MODEL`` adds a distillation loss: the network also learns the teacher's heatmap and
sizes on every crop, and a network with the teacher's encoder starts from it.

Runs on the CPU within the time given (default 40 minutes on 2 cores) and writes
``src/fieldcount/detect/models/crowns.onnx``; the export is checked against OpenCV's DNN.
"""

from __future__ import annotations

import argparse
import copy
import csv
import math
import sys
import time
import types
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

try:
    import torch
    from torch import nn
except ImportError:  # pragma: no cover - the message is the point
    sys.exit("train_detector: needs torch (pip install -e '.[train]')")

from realdata import SETS, Sample  # noqa: E402

from fieldcount.detect.learned import NET_GSD_M, OUTPUT_STRIDE  # noqa: E402

CROP = 192  # training crop, net pixels (29 m)
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "src/fieldcount/detect/models/crowns.onnx"
TONGA_DIAMETER_M = 7.0  # heatmap sigma only, for points without a size (mostly coconut palms)
SIM_FRAME_STEP = 10  # every 10th simulated frame (consecutive ones are near duplicates)
# sampling share of each source per crop: NEON's touching conifers are where the network is
# weakest (docs/detection.md), so they get a larger share than their crown count would give
DEFAULT_MIX = "tonga=0.3,neon=0.25,oil_palm=0.2,sim=0.25"
PEAK_LR = 2e-3  # AdamW, from random weights
EMA_DECAY = 0.998  # the exported weights are this running average (~500 steps' horizon)


@dataclass
class Item:
    """One training image at NET_GSD_M with crown centres (K, 2), diameters (K,) in net px
    (NaN: unknown) and ignore discs (J, 3) x, y, r."""

    img: np.ndarray
    xy: np.ndarray
    diam: np.ndarray
    ignore: np.ndarray
    source: str


def _resample(img: np.ndarray, f: float) -> np.ndarray:
    interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
    return cv2.resize(img, None, fx=f, fy=f, interpolation=interp)


def real_items(set_name: str) -> list[Item]:
    items = []
    for s in SETS[set_name]():
        if s.split_x is None and s.whole_part != "dev":
            continue
        img = _read(s)
        c = s.truth_centres()
        dev = s.part_of(c) == "dev"
        if s.split_x is not None:  # only the dev part's pixels are ever seen
            img = img[:, : int(s.split_x)]
        f = s.gsd_m / NET_GSD_M
        xy = (c[dev] + 0.5) * f - 0.5
        if s.boxes is not None:
            b = s.boxes[dev]
            diam = (b[:, 2] + b[:, 3]) / 2 * f
            ig = s.ignore_boxes
            ignore = np.column_stack(
                [
                    (ig[:, 0] + ig[:, 2] / 2 + 0.5) * f - 0.5,
                    (ig[:, 1] + ig[:, 3] / 2 + 0.5) * f - 0.5,
                    (ig[:, 2] + ig[:, 3]) / 4 * f,
                ]
            )
        else:
            diam = np.full(len(xy), np.nan)
            ignore = np.zeros((0, 3))
        items.append(Item(_resample(img, f), xy, diam, ignore, set_name))
    return items


def _read(s: Sample) -> np.ndarray:
    if s.path.suffix.lower() in (".tif", ".tiff"):
        import rasterio

        with rasterio.open(s.path) as ds:
            return np.ascontiguousarray(ds.read([1, 2, 3]).transpose(1, 2, 0)[..., ::-1])
    img = cv2.imread(str(s.path), cv2.IMREAD_COLOR)
    assert img is not None, s.path
    return img


def sim_items(folder: Path) -> list[Item]:
    """Every SIM_FRAME_STEP-th frame of a simulated flight with its visible crowns."""
    diam_m = {}
    with (folder / "truth.csv").open() as fh:
        for r in csv.DictReader(fh):
            diam_m[r["id"]] = float(r["diameter_m"])
    per_frame: dict[int, list[tuple[float, float, float, float]]] = {}
    with (folder / "frames_truth.csv").open() as fh:
        for r in csv.DictReader(fh):
            k = int(r["frame"])
            if k % SIM_FRAME_STEP:
                continue
            per_frame.setdefault(k, []).append(
                (float(r["u"]), float(r["v"]), float(r["radius_px"]), diam_m[r["tree_id"]])
            )
    cap = cv2.VideoCapture(str(folder / "flight.mp4"))
    items, k = [], 0
    while True:
        ok = cap.grab()
        if not ok:
            break
        if k % SIM_FRAME_STEP == 0 and k in per_frame:
            _, frame = cap.retrieve()
            t = np.array(per_frame[k])
            gsd = float(np.median(t[:, 3] / (2 * t[:, 2])))
            f = gsd / NET_GSD_M
            xy = (t[:, :2] + 0.5) * f - 0.5
            items.append(
                Item(_resample(frame, f), xy, t[:, 3] / NET_GSD_M, np.zeros((0, 3)), "sim")
            )
        k += 1
    cap.release()
    return items


SYNTH_PX = 256  # side of a drawn bare-soil image, net pixels (38 m)
SYNTH_IMAGES = 400


def synthetic_items(n: int = SYNTH_IMAGES, seed: int = 1) -> list[Item]:
    """Bare-soil orchards drawn from nothing: what neither the simulator nor the real sets
    show often enough. Soil of any brown or grey, smooth or grainy; crowns 0.7-8 m across,
    round to slightly elliptic, of any green, flat or shaded (a lit side, a darker rim),
    smooth or textured, hard-edged or soft, some with a shadow: a clearly visible crown on
    bare soil is a crown however plainly it is painted (an evenly lit, flat crown is what an
    overcast day or another renderer gives)."""
    rng = np.random.default_rng(seed)
    items = []
    yy, xx = np.mgrid[0:SYNTH_PX, 0:SYNTH_PX].astype(np.float32)
    for _ in range(n):
        r = rng.uniform(90, 200)
        g = r * rng.uniform(0.7, 0.97)
        soil = np.array([g * rng.uniform(0.6, 0.97), g, r], np.float32)  # BGR: browns, greys
        img = np.broadcast_to(soil, (SYNTH_PX, SYNTH_PX, 3)).copy()
        low = cv2.GaussianBlur(rng.normal(0, 1, (SYNTH_PX, SYNTH_PX)).astype(np.float32), (0, 0), 8)
        img += (low / (low.std() + 1e-6) * rng.uniform(0, 15))[..., None]
        img += rng.normal(0, rng.uniform(0, 10), img.shape).astype(np.float32)
        sun = rng.uniform(0, 2 * np.pi)
        shadows = rng.random() < 0.5
        xy, diam = [], []
        for _ in range(int(rng.integers(3, 25))):
            d = float(np.exp(rng.uniform(np.log(0.7), np.log(8.0)))) / NET_GSD_M
            c = rng.uniform(0, SYNTH_PX, 2)
            if any(np.hypot(*(c - p)) < 0.5 * (d + q) for p, q in zip(xy, diam, strict=True)):
                continue  # touching is fine, one crown over another is not
            ax = d / 2 * np.array([1.0, rng.uniform(0.8, 1.0)])
            ang = rng.uniform(0, np.pi)
            dx, dy = xx - c[0], yy - c[1]
            u = (dx * np.cos(ang) + dy * np.sin(ang)) / ax[0]
            v = (-dx * np.sin(ang) + dy * np.cos(ang)) / ax[1]
            rr = np.sqrt(u * u + v * v)
            if shadows:  # on the soil, away from the sun, before the crown is drawn
                off = 0.35 * d * np.array([-np.cos(sun), -np.sin(sun)])
                sr = np.hypot(xx - c[0] - off[0], yy - c[1] - off[1]) / (d / 2)
                img *= np.where(sr < 1.0, rng.uniform(0.55, 0.85), 1.0)[..., None]
            g = rng.uniform(70, 200)
            green = np.array([g * rng.uniform(0.25, 0.8), g, g * rng.uniform(0.35, 0.9)])
            shade = 1.0 + rng.uniform(0, 0.35) * (u * np.cos(sun) + v * np.sin(sun)) / 2
            shade *= 1.0 - rng.uniform(0, 0.3) * np.clip(rr, 0, 1) ** 2  # a darker rim
            tex = 1.0 + rng.uniform(0, 0.15) * cv2.GaussianBlur(
                rng.normal(0, 1, (SYNTH_PX, SYNTH_PX)).astype(np.float32), (0, 0), 1.0
            )
            edge = max(rng.uniform(0.02, 0.15), 1.0 / (d / 2))
            alpha = np.clip((1.0 - rr) / edge, 0.0, 1.0)[..., None]
            img = img * (1 - alpha) + (green * (shade * tex)[..., None]) * alpha
            xy.append(c)
            diam.append(d)
        img = cv2.GaussianBlur(np.clip(img, 0, 255), (0, 0), rng.uniform(0.3, 1.0))
        items.append(
            Item(
                img.astype(np.uint8),
                np.array(xy).reshape(-1, 2),
                np.array(diam),
                np.zeros((0, 3)),
                "disks",
            )
        )
    return items


# ---------------------------------------------------------------- augmentation and targets


def _photometric(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    x = img.astype(np.float32) / 255.0
    x *= rng.normal(1.0, 0.08, 3).astype(np.float32)  # white balance
    grey = x.mean(axis=2, keepdims=True)
    x = grey + (x - grey) * rng.uniform(0.5, 1.5)  # saturation
    x = (x - 0.5) * rng.uniform(0.7, 1.3) + 0.5  # contrast
    x *= rng.uniform(0.6, 1.4)  # exposure
    x = np.clip(x, 0, 1) ** rng.uniform(0.7, 1.4)  # gamma
    if rng.random() < 0.3:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.3, 1.2))
    if rng.random() < 0.3:
        x = x + rng.normal(0, rng.uniform(0.005, 0.03), x.shape).astype(np.float32)
    out = np.clip(x * 255, 0, 255).astype(np.uint8)
    if rng.random() < 0.3:
        q = int(rng.integers(30, 90))
        out = cv2.imdecode(cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, q])[1], 1)
    return out


def sample_crop(item: Item, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A CROP x CROP augmented crop: image (3, C, C) float, heatmap (C/s, C/s), size target,
    size mask, loss weight."""
    z = float(np.exp(rng.uniform(np.log(0.8), np.log(1.25))))
    need = int(math.ceil(CROP / z)) + 1
    H, W = item.img.shape[:2]
    pad_y, pad_x = max(0, need - H), max(0, need - W)
    img = item.img
    if pad_y or pad_x:
        img = cv2.copyMakeBorder(img, 0, pad_y, 0, pad_x, cv2.BORDER_REFLECT_101)
        H, W = img.shape[:2]
    if len(item.xy) and rng.random() < 0.7:  # mostly crops with crowns in them
        cx, cy = item.xy[rng.integers(len(item.xy))]
        x0 = int(np.clip(cx - rng.uniform(0.1, 0.9) * need, 0, W - need))
        y0 = int(np.clip(cy - rng.uniform(0.1, 0.9) * need, 0, H - need))
    else:
        x0, y0 = int(rng.integers(0, W - need + 1)), int(rng.integers(0, H - need + 1))
    crop = cv2.resize(img[y0 : y0 + need, x0 : x0 + need], None, fx=z, fy=z)[:CROP, :CROP]
    xy = (item.xy - [x0, y0] + 0.5) * z - 0.5
    diam = item.diam * z
    ign = item.ignore.copy()
    if len(ign):
        ign[:, :2] = (ign[:, :2] - [x0, y0] + 0.5) * z - 0.5
        ign[:, 2] *= z
    crop = _photometric(crop, rng)
    # flips and quarter turns, applied to the points too
    k = int(rng.integers(4))
    flip = rng.random() < 0.5
    crop, xy, ign = _turn(crop, xy, ign, k, flip)
    g = CROP // OUTPUT_STRIDE
    heat = np.zeros((g, g), np.float32)
    size = np.zeros((g, g), np.float32)
    smask = np.zeros((g, g), np.float32)
    weight = np.ones((g, g), np.float32)
    yy, xx = np.mgrid[0:g, 0:g].astype(np.float32)
    for (x, y), d in zip(xy, diam, strict=True):
        gx, gy = (x + 0.5) / OUTPUT_STRIDE - 0.5, (y + 0.5) / OUTPUT_STRIDE - 0.5
        if not (-2 <= gx < g + 2 and -2 <= gy < g + 2):
            continue
        d_net = d if np.isfinite(d) else TONGA_DIAMETER_M / NET_GSD_M
        sig = max(0.8, 0.1 * d_net / OUTPUT_STRIDE)
        heat = np.maximum(heat, np.exp(-((xx - gx) ** 2 + (yy - gy) ** 2) / (2 * sig * sig)))
        ix, iy = int(round(gx)), int(round(gy))
        if 0 <= ix < g and 0 <= iy < g:
            heat[iy, ix] = 1.0
            if np.isfinite(d):
                size[iy, ix] = math.log(max(d, 1.0))
                smask[iy, ix] = 1.0
    for x, y, r in ign:
        gx, gy, gr = x / OUTPUT_STRIDE, y / OUTPUT_STRIDE, r / OUTPUT_STRIDE
        weight[(xx - gx) ** 2 + (yy - gy) ** 2 <= gr * gr] = 0.0
    chw = crop[..., ::-1].transpose(2, 0, 1).astype(np.float32) / 255.0  # RGB, as blobFromImage
    return chw, heat, size, smask, weight


def _turn(img, xy, ign, k, flip):
    n = img.shape[0]
    pts = [xy.reshape(-1, 2).copy(), ign[:, :2].reshape(-1, 2).copy()]
    if flip:
        img = img[:, ::-1]
        for p in pts:
            p[:, 0] = n - 1 - p[:, 0]
    for _ in range(k):  # 90 degrees counter-clockwise: (x, y) -> (y, n - 1 - x)
        img = np.rot90(img)
        for p in pts:
            p[:, 0], p[:, 1] = p[:, 1].copy(), n - 1 - p[:, 0]
    ign = ign.copy()
    if len(ign):
        ign[:, :2] = pts[1]
    return np.ascontiguousarray(img), pts[0], ign


# ---------------------------------------------------------------- network


def cbr(i: int, o: int, s: int = 1, d: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(i, o, 3, s, padding=d, dilation=d, bias=False), nn.BatchNorm2d(o), nn.ReLU()
    )


# encoder widths at 1/2, 1/4, 1/8, 1/16, decoder widths at 1/8, 1/4, 1/2, and whether the 1/2
# level has a second convolution. "base" is the model shipped first (430 k weights, 13.7 ms
# for a 288x160 input on one core through OpenCV's DNN); "lite", shipped since, has 232 k and
# runs in 7.9 ms (the throughput issue: the network is the pipeline's largest cost)
_LITE = ((16, 32, 48, 64), (48, 32, 16), False)
ARCHS: dict[str, tuple[tuple[int, int, int, int], tuple[int, int, int], bool]] = {
    "base": ((16, 32, 64, 96), (64, 32, 24), True),
    "lite": _LITE,
    "slim": _LITE,  # lite's widths, its decoder built otherwise (ADDED_SKIPS)
}
# "slim": lite's encoder with a decoder of added skips (a 1x1 convolution takes the coarser
# level to the finer one's width at the coarse resolution, upsampled and added, then one 3x3
# convolution) and a 1x1 head: at a 336x192 input 223 M multiply-adds against lite's 414 M
# (70 % of those are lite's decoder and head), 16.7 against 28.4-29.0 ms on one core (both
# with random weights, docs/detection.md). Trained from
# the shipped model as teacher it lost small crowns on green cover (docs/detection.md,
# twenty-fourth session), so it is not shipped
ADDED_SKIPS = {"slim"}


class CrownNet(nn.Module):
    """A small U-Net: input (B, 3, H, W) RGB in [0, 1] at NET_GSD_M (H, W multiples of 16);
    output (B, 2, H/2, W/2): centre logit, log diameter in net pixels."""

    def __init__(self, arch: str = "lite") -> None:
        super().__init__()
        (c1, c2, c3, c4), (u3, u2, u1), double = ARCHS[arch]
        self.e1 = nn.Sequential(cbr(3, c1, 2), *([cbr(c1, c1)] if double else []))  # 1/2
        self.e2 = nn.Sequential(cbr(c1, c2, 2), cbr(c2, c2))  # 1/4
        self.e3 = nn.Sequential(cbr(c2, c3, 2), cbr(c3, c3))  # 1/8
        self.e4 = nn.Sequential(cbr(c3, c4, 2), cbr(c4, c4, d=2), cbr(c4, c4, d=4))  # 1/16
        self.added = arch in ADDED_SKIPS
        if self.added:
            # registered in the order they run: load_exported pairs them with the graph's
            self.l4, self.d3 = nn.Conv2d(c4, c3, 1), cbr(c3, u3)
            self.l3, self.d2 = nn.Conv2d(u3, c2, 1), cbr(c2, u2)
            self.l2, self.d1 = nn.Conv2d(u2, c1, 1), cbr(c1, u1)
            self.head = nn.Sequential(nn.Conv2d(u1, 2, 1))
        else:
            self.d3 = cbr(c4 + c3, u3)
            self.d2 = cbr(u3 + c2, u2)
            self.d1 = cbr(u2 + c1, u1)
            self.head = nn.Sequential(
                nn.Conv2d(u1, u1, 3, padding=1), nn.ReLU(), nn.Conv2d(u1, 2, 1)
            )
        nn.init.constant_(self.head[-1].bias, 0.0)
        with torch.no_grad():
            self.head[-1].bias[0] = -2.2  # a prior of ~0.1 on the heatmap: stable focal loss
            self.head[-1].bias[1] = 3.0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e1 = self.e1(x)
        e2 = self.e2(e1)
        e3 = self.e3(e2)
        e4 = self.e4(e3)
        up = nn.functional.interpolate
        if self.added:
            d3 = self.d3(up(self.l4(e4), scale_factor=2.0, mode="nearest") + e3)
            d2 = self.d2(up(self.l3(d3), scale_factor=2.0, mode="nearest") + e2)
            d1 = self.d1(up(self.l2(d2), scale_factor=2.0, mode="nearest") + e1)
            return self.head(d1)
        d3 = self.d3(torch.cat([up(e4, scale_factor=2.0, mode="nearest"), e3], 1))
        d2 = self.d2(torch.cat([up(d3, scale_factor=2.0, mode="nearest"), e2], 1))
        d1 = self.d1(torch.cat([up(d2, scale_factor=2.0, mode="nearest"), e1], 1))
        return self.head(d1)


@torch.no_grad()
def load_exported(model: CrownNet, path: Path) -> None:
    """Start ``model`` from an exported ONNX model of the same architecture. The export folds
    each batch norm into the convolution before it, so the convolutions (in the order they
    run, which is the order the graph lists them) take the folded weights and biases, and each
    batch norm becomes the identity plus that bias with its statistics frozen in eval mode:
    the network computes exactly the exported function, and fine-tuning cannot re-learn
    statistics the file no longer has."""
    try:
        import onnx
    except ImportError:  # pragma: no cover
        sys.exit("train_detector: --init needs onnx (pip install -e '.[train]')")
    graph = onnx.load(str(path)).graph
    init = _initializers(graph)
    nodes = [n for n in graph.node if n.op_type == "Conv"]
    mods = list(model.modules())
    convs = [
        (m, mods[i + 1] if i + 1 < len(mods) and isinstance(mods[i + 1], nn.BatchNorm2d) else None)
        for i, m in enumerate(mods)
        if isinstance(m, nn.Conv2d)
    ]
    if len(nodes) != len(convs):
        sys.exit(f"train_detector: {path}: {len(nodes)} convolutions, the network has {len(convs)}")
    for node, (conv, bn) in zip(nodes, convs, strict=True):
        w = np.array(init[node.input[1]])
        b = (
            np.array(init[node.input[2]])
            if len(node.input) > 2
            else np.zeros(w.shape[0], np.float32)
        )
        if tuple(w.shape) != tuple(conv.weight.shape):
            sys.exit(
                f"train_detector: {path}: {node.name} is {w.shape}, expected a "
                f"{tuple(conv.weight.shape)} convolution (another --arch?)"
            )
        conv.weight.copy_(torch.from_numpy(w))
        if bn is None:
            conv.bias.copy_(torch.from_numpy(b))
            continue
        bn.weight.fill_(1.0)
        bn.bias.copy_(torch.from_numpy(b))
        bn.running_mean.zero_()
        bn.running_var.fill_(1.0 - bn.eps)  # (x - 0) / sqrt(var + eps) = x
        bn.eval()  # normalise with these statistics, not the batch's ...
        bn.train = types.MethodType(_stay_in_eval, bn)  # ... even under model.train()


def _initializers(graph) -> dict[str, np.ndarray]:
    """An exported model's (``graph``: an ONNX GraphProto) constant tensors by name, also under
    the names of the Identity nodes that pass them on (the exporter shares equal tensors, such
    as the zero biases of an untrained network's folded batch norms, that way)."""
    from onnx import numpy_helper

    init = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    for n in graph.node:
        if n.op_type == "Identity" and n.input[0] in init:
            init[n.output[0]] = init[n.input[0]]
    return init


def arch_of(path: Path) -> str:
    """The name in ARCHS of the exported model at ``path`` (its convolutions' shapes)."""
    import onnx

    graph = onnx.load(str(path)).graph
    init = _initializers(graph)
    shapes = [tuple(init[n.input[1]].shape) for n in graph.node if n.op_type == "Conv"]
    for name in ARCHS:
        if shapes == [
            tuple(m.weight.shape) for m in CrownNet(name).modules() if isinstance(m, nn.Conv2d)
        ]:
            return name
    sys.exit(f"train_detector: {path}: no architecture of this script has its convolutions")


def take_encoder(model: CrownNet, teacher: CrownNet) -> bool:
    """Start ``model``'s encoder from ``teacher``'s where they have the same layers (the
    teacher's folded batch norms stay frozen); whether it did."""
    names = ("e1", "e2", "e3", "e4")
    shapes = [
        [tuple(p.shape) for p in getattr(m, n).parameters()]
        for m in (model, teacher)
        for n in names
    ]
    if shapes[:4] != shapes[4:]:
        return False
    for name in names:
        setattr(model, name, copy.deepcopy(getattr(teacher, name)))
    return True


def _stay_in_eval(self: nn.Module, mode: bool = True) -> nn.Module:
    return self


def focal_loss(logit, heat, weight):
    p = torch.sigmoid(logit).clamp(1e-4, 1 - 1e-4)
    pos = (heat >= 0.999).float()
    neg_w = (1 - heat) ** 4
    lp = -((1 - p) ** 2) * torch.log(p) * pos
    ln = -(p**2) * torch.log(1 - p) * neg_w * (1 - pos)
    n = pos.sum().clamp(min=1.0)
    return ((lp + ln) * weight).sum() / n


def distill_loss(out, teacher, x, weight):
    """How far the heatmap and sizes ``out`` are from the teacher's on the same crops ``x``:
    binary cross-entropy against its heatmap and L1 on its log diameters weighted by its heat,
    each summed and divided by the teacher's heat summed (the crowns' share of the crops, as
    the focal loss divides by the number of crown centres)."""
    with torch.no_grad():
        t = teacher(x)
    tp = torch.sigmoid(t[:, 0])
    n = tp.sum().clamp(min=1.0)
    bce = nn.functional.binary_cross_entropy_with_logits(out[:, 0], tp, reduction="none")
    ld = (bce * weight).sum() / n
    lsd = (torch.abs(out[:, 1] - t[:, 1]) * tp).sum() / n
    return ld + 0.2 * lsd


# ---------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=40.0)
    ap.add_argument("--sim", type=Path, action="append", default=[])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--batch", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--arch", choices=sorted(ARCHS), default="lite")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--mix", default=DEFAULT_MIX, help="sampling share per source, name=share,...")
    ap.add_argument(
        "--init",
        type=Path,
        help="start from this exported ONNX model (fine-tuning) instead of"
        " random weights; its batch-norm statistics stay frozen",
    )
    ap.add_argument("--lr", type=float, default=PEAK_LR, help="peak learning rate (cosine to 1 %%)")
    ap.add_argument(
        "--teacher",
        type=Path,
        help="an exported model (any --arch) the network also learns to copy (its heatmap and"
        " sizes on every crop); where --arch shares its encoder, the encoder starts from the"
        " teacher's",
    )
    a = ap.parse_args()
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    t0 = time.perf_counter()
    pools: dict[str, list[Item]] = {n: real_items(n) for n in SETS}
    pools["sim"] = [it for f in a.sim for it in sim_items(f)]
    pools["disks"] = synthetic_items()
    mix = {k: float(v) for k, v in (kv.split("=") for kv in a.mix.split(","))}
    mix = {k: v for k, v in mix.items() if pools.get(k)}
    names = list(mix)
    probs = np.array([mix[n] for n in names]) / sum(mix.values())
    for n in names:
        print(f"{n}: {len(pools[n])} images, {sum(len(i.xy) for i in pools[n])} crowns")
    print(f"data ready in {time.perf_counter() - t0:.0f} s", flush=True)
    model = CrownNet(a.arch)
    if a.init:
        load_exported(model, a.init)
    teacher = None
    if a.teacher:
        teacher = CrownNet(arch_of(a.teacher))
        load_exported(teacher, a.teacher)
        teacher.eval()
        if not a.init:
            take_encoder(model, teacher)
    ema = copy.deepcopy(model)  # weights averaged over the last steps: a steadier heatmap
    opt = torch.optim.AdamW(model.parameters(), lr=a.lr, weight_decay=1e-4)
    budget = a.minutes * 60.0
    t_train = time.perf_counter()
    step, avg = 0, None
    while True:
        el = time.perf_counter() - t_train
        if el > budget:
            break
        lr = a.lr * 0.5 * (1 + math.cos(math.pi * min(el / budget, 1.0)))  # cosine on time
        for gparam in opt.param_groups:
            gparam["lr"] = max(lr, a.lr / 100)
        batch = [sample_crop(_pick(pools, names, probs, rng), rng) for _ in range(a.batch)]
        x, heat, size, smask, weight = (
            torch.from_numpy(np.stack(c)) for c in zip(*batch, strict=True)
        )
        out = model(x)
        lf = focal_loss(out[:, 0], heat, weight)
        l1 = nn.functional.l1_loss(out[:, 1], size, reduction="none")
        ls = (l1 * smask).sum() / smask.sum().clamp(min=1.0)
        loss = lf + 0.2 * ls
        if teacher is not None:
            loss = loss + distill_loss(out, teacher, x, weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        _ema_update(ema, model, min(EMA_DECAY, (1 + step) / (10 + step)))
        avg = loss.item() if avg is None else 0.98 * avg + 0.02 * loss.item()
        if step % 50 == 0:
            print(
                f"step {step} {el / 60:.1f} min loss {avg:.3f} (focal {lf.item():.3f} "
                f"size {ls.item():.3f}) lr {lr:.2e}",
                flush=True,
            )
    export(ema, a.out)
    print(f"{step} steps in {(time.perf_counter() - t_train) / 60:.1f} min -> {a.out}")


@torch.no_grad()
def _ema_update(ema: CrownNet, model: CrownNet, decay: float) -> None:
    for pe, p in zip(ema.parameters(), model.parameters(), strict=True):
        pe.mul_(decay).add_(p, alpha=1.0 - decay)
    for be, b in zip(ema.buffers(), model.buffers(), strict=True):
        if be.dtype.is_floating_point:  # batch-norm statistics, averaged the same way
            be.mul_(decay).add_(b, alpha=1.0 - decay)
        else:
            be.copy_(b)


def _pick(pools, names, probs, rng) -> Item:
    pool = pools[names[rng.choice(len(names), p=probs)]]
    return pool[int(rng.integers(len(pool)))]


def export(model: CrownNet, out: Path) -> None:
    """ONNX (opset 13, dynamic height and width) and a check that OpenCV's DNN agrees."""
    model.eval()
    out.parent.mkdir(parents=True, exist_ok=True)
    x = torch.rand(1, 3, 160, 224)
    torch.onnx.export(
        model,
        (x,),
        str(out),
        input_names=["image"],
        output_names=["heat_size"],
        opset_version=13,
        dynamic_axes={"image": {2: "h", 3: "w"}, "heat_size": {2: "h2", 3: "w2"}},
        dynamo=False,
    )
    net = cv2.dnn.readNetFromONNX(str(out))
    for shape in ((1, 3, 160, 224), (1, 3, 320, 256)):
        x = torch.rand(*shape)
        with torch.no_grad():
            ref = model(x).numpy()
        net.setInput(x.numpy())
        got = net.forward()
        err = float(np.abs(got - ref).max())
        print(f"ONNX through OpenCV DNN {shape}: max |diff| {err:.2e}")
        assert err < 1e-3, err


if __name__ == "__main__":
    main()

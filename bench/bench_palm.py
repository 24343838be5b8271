"""Detection on real imagery: the oil palm orthomosaic tiles (COCO boxes), see the shared data
README. A detection inside a box counts once for that box (one-to-one, nearest box centre).

    python bench/bench_palm.py [DATA_DIR] [--gsd 0.2] [--config configs/oil_palm.toml]
        [--overlays DIR]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from fieldcount.config import load_settings, resource_path
from fieldcount.detect import detect_canopies

DEFAULT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "oil_palm" / "test"


def match_boxes(uv: np.ndarray, boxes: np.ndarray) -> tuple[int, int, int]:
    """(TP, FP, FN): each box takes at most one detection whose centre lies inside it."""
    if len(uv) == 0 or len(boxes) == 0:
        return 0, len(uv), len(boxes)
    x0, y0 = boxes[:, 0], boxes[:, 1]
    x1, y1 = x0 + boxes[:, 2], y0 + boxes[:, 3]
    inside = (
        (uv[:, None, 0] >= x0)
        & (uv[:, None, 0] <= x1)
        & (uv[:, None, 1] >= y0)
        & (uv[:, None, 1] <= y1)
    )
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    d = np.hypot(uv[:, None, 0] - cx, uv[:, None, 1] - cy)
    cost = np.where(inside, d, 1e6)
    r, c = linear_sum_assignment(cost)
    tp = int((cost[r, c] < 1e6).sum())
    return tp, len(uv) - tp, len(boxes) - tp


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", nargs="?", type=Path, default=DEFAULT)
    ap.add_argument("--gsd", type=float, default=0.2)
    ap.add_argument("--config", default=str(resource_path("configs", "oil_palm.toml")))
    ap.add_argument("--overlays", type=Path, default=None)
    a = ap.parse_args()
    coco = json.loads((a.data / "_annotations.coco.json").read_text())
    boxes: dict[int, list] = {}
    for ann in coco["annotations"]:
        boxes.setdefault(ann["image_id"], []).append(ann["bbox"])
    cfg = load_settings(a.config).detection
    TP = FP = FN = 0
    for i, im in enumerate(sorted(coco["images"], key=lambda x: x["file_name"])):
        img = cv2.imread(str(a.data / im["file_name"]))
        det = detect_canopies(img, a.gsd, cfg)
        b = np.array(boxes.get(im["id"], []), float).reshape(-1, 4)
        tp, fp, fn = match_boxes(det.uv, b)
        TP, FP, FN = TP + tp, FP + fp, FN + fn
        if a.overlays is not None and i < 3:
            a.overlays.mkdir(parents=True, exist_ok=True)
            g = img.copy()
            for x, y, w, h in b:
                cv2.rectangle(g, (int(x), int(y)), (int(x + w), int(y + h)), (0, 255, 255), 1)
            for (u, v), r in zip(det.uv, det.radius_px, strict=True):
                cv2.circle(g, (int(u), int(v)), int(r), (0, 0, 255), 1)
                cv2.drawMarker(g, (int(u), int(v)), (0, 0, 255), cv2.MARKER_CROSS, 6)
            cv2.imwrite(str(a.overlays / f"palm_{i}.png"), g)
    p, r = TP / max(TP + FP, 1), TP / max(TP + FN, 1)
    f1 = 2 * p * r / max(p + r, 1e-9)
    print(
        f"oil palm: {len(coco['images'])} tiles, {TP + FN} palms: TP {TP} FP {FP} FN {FN}  "
        f"precision {p:.3f} recall {r:.3f} F1 {f1:.3f}"
    )


if __name__ == "__main__":
    main()

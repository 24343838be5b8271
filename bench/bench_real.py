"""Detection on real imagery: ``fieldcount detect`` (``detect_image``) scored on the shared
real sets, per part (dev: developed on; score: only scored), see ``realdata.py``.

    python bench/bench_real.py [--sets tonga,neon,oil_palm] [--backend classical]
        [--preset default|oil_palm|cover_crop|PATH ...] [--threshold T ...] [--flips on|off]
        [--weights MODEL.onnx] [--parts dev,score] [--overlays DIR]

``--threshold`` (repeatable) and ``--flips`` override the presets' ``learned_threshold`` and
``learned_flips``: a sweep to choose them on the development parts (``--parts dev``);
``--weights`` runs another network than the shipped one (a candidate from
``train_detector.py``).

Prints one line per set, backend, preset and part: TP FP FN precision recall F1.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from realdata import PARTS, SETS, Sample, Tally, score  # noqa: E402

from fieldcount.config import Settings, load_preset  # noqa: E402
from fieldcount.detect.ortho import detect_image  # noqa: E402


def overlay(sample: Sample, uv: np.ndarray, r_px: np.ndarray, out: Path) -> None:
    img = cv2.imread(str(sample.path))
    if img is None:
        return
    for x, y in sample.truth_centres():
        cv2.drawMarker(img, (int(x), int(y)), (0, 255, 255), cv2.MARKER_TILTED_CROSS, 8, 1)
    for (u, v), r in zip(uv, r_px, strict=True):
        cv2.circle(img, (int(u), int(v)), max(2, int(r)), (0, 0, 255), 1)
    if sample.split_x is not None:
        x = int(sample.split_x)
        cv2.line(img, (x, 0), (x, img.shape[0]), (255, 255, 255), 1)
    out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out / f"{sample.set_name}_{sample.path.stem[:40]}.png"), img)


def run(set_name: str, st: Settings, overlays: Path | None) -> tuple[dict[str, Tally], float]:
    total = {p: Tally() for p in PARTS}
    t0 = time.perf_counter()
    for i, sample in enumerate(SETS[set_name]()):
        res = detect_image(sample.path, settings=st, gsd_m=sample.gsd_m)
        for part, t in score(sample, res.uv).items():
            total[part].add(t)
        if overlays is not None and i < 3:
            overlay(sample, res.uv, res.diameter_m / 2 / sample.gsd_m, overlays)
    return total, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", default="tonga,neon,oil_palm")
    ap.add_argument("--backend", action="append", default=None, help="classical | learned")
    ap.add_argument("--preset", action="append", default=None)
    ap.add_argument("--threshold", type=float, action="append", default=None)
    ap.add_argument("--flips", choices=("on", "off"), default=None)
    ap.add_argument("--weights", default=None, help="an ONNX model instead of the shipped one")
    ap.add_argument("--parts", default=",".join(PARTS), help="dev, score or both")
    ap.add_argument("--overlays", type=Path, default=None)
    a = ap.parse_args()
    backends = a.backend or [None]
    presets = a.preset or ["default"]
    parts = [p for p in a.parts.split(",") if p in PARTS]
    print(
        f"{'set':9} {'backend':9} {'preset':11} {'thr':5} {'flips':5} {'part':5}   TP    FP    FN"
        "  prec  rec   F1"
    )
    for set_name in a.sets.split(","):
        for backend in backends:
            for preset in presets:
                for thr in a.threshold or [None]:
                    st = _with(load_preset(preset, backend), thr, a.flips, a.weights)
                    tallies, dt = run(set_name, st, a.overlays)
                    d = st.detection
                    learned = d.backend == "learned"  # the classical chain has neither setting
                    thr_txt = f"{d.learned_threshold:<5.3g}" if learned else f"{'-':5}"
                    flips_txt = ("on" if d.learned_flips else "off") if learned else "-"
                    for part in parts:
                        t = tallies[part]
                        print(
                            f"{set_name:9} {d.backend:9} {Path(preset).stem:11} "
                            f"{thr_txt} {flips_txt:5} "
                            f"{part:5} {t.tp:5} {t.fp:5} {t.fn:5} {t.precision:.3f} "
                            f"{t.recall:.3f} {t.f1:.3f}"
                            + (f"   ({dt:.1f} s)" if part == parts[-1] else ""),
                            flush=True,
                        )


def _with(
    st: Settings, threshold: float | None, flips: str | None, weights: str | None = None
) -> Settings:
    """``st`` with the learned threshold, mirror images and network given on the command line."""
    det = st.detection
    if weights is not None:
        det = dataclasses.replace(det, weights=weights)
    if threshold is not None:
        det = dataclasses.replace(det, learned_threshold=threshold)
    if flips is not None:
        det = dataclasses.replace(det, learned_flips=flips == "on")
    return dataclasses.replace(st, detection=det)


if __name__ == "__main__":
    main()

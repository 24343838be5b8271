"""Scores of `fieldcount process` + `fieldcount evaluate` on simulated flights, per backend.

    python bench/bench_scenarios.py SIM_DIR [SIM_DIR ...] [--detector classical --detector learned]
        [--preset P] [--out /tmp/bench_scenarios]

Each SIM_DIR is a `fieldcount simulate NAME --out SIM_DIR` folder. Prints one line per flight and
backend: trees (truth, output), precision, recall, F1, count error, position RMSE, CE90, mean
stated CE90, diameter MAE, processing frames/s and detect ms/frame.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from simflight import process_simulated  # noqa: E402

from fieldcount.config import load_preset  # noqa: E402
from fieldcount.evaluate import evaluate  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("flights", nargs="+", type=Path)
    ap.add_argument("--detector", action="append", default=None)
    ap.add_argument("--preset", default=None)
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_scenarios"))
    a = ap.parse_args()
    print(
        f"{'flight':9} {'detector':9} truth  out   prec   rec    F1   count  RMSE   CE90  "
        "stated  dMAE   fps  det_ms"
    )
    for folder in a.flights:
        for det in a.detector or [None]:
            st = load_preset(a.preset, det)
            res = a.out / f"{folder.name}_{st.detection.backend}"
            r = process_simulated(folder, res, st)
            ev = evaluate(res, folder)
            t = ev.trees
            stated = [float(x["ce90_m"]) for x in csv.DictReader((res / "trees.csv").open())]
            tim = r.summary["timings"]
            det_ms = tim["ms_per_frame"].get("detect", 0.0)
            print(
                f"{folder.name:9} {st.detection.backend:9} {t.n_truth:5} {t.n_pred:4} "
                f"{t.precision:.3f} {t.recall:.3f} {t.f1:.3f} {t.count_error_pct:+6.2f}% "
                f"{t.rmse_m:.3f} {t.ce90_m:.3f} {np.median(stated) if stated else np.nan:.3f} "
                f"{t.diameter_mae_m:.3f} {tim['fps']:5.1f} {det_ms:6.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()

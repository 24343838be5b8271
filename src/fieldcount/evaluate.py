"""Scores of a result against the simulator's truth (or any truth in the same format).

Trees: one-to-one matching of output trees to truth trees within a radius (Hungarian on the
horizontal distance in the flight's ENU frame), then precision, recall, F1, count error,
geolocation RMSE and CE90, mean bias east and north, diameter MAE and the size-class
confusion. A truth tree that was never fully inside a frame is *optional*: finding it is not
rewarded and an output tree matched to it is not a false positive.

Tracks: MOTA, IDF1 and ID switches from ``tracks.csv`` against ``frames_truth.csv`` with
motmetrics, a hypothesis matching a truth tree within ``gate_fraction`` of its canopy radius.
The hypothesis identity is ``tree_id`` (the surveyed tree, passes merged) when the file has it;
with ``full``/``partial`` columns only full canopies are scored (cut crowns have offset
centroids).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .errors import EvaluationError, InputFileError
from .geo.frames import LocalFrame
from .geo.matching import match_points
from .inputs import read_table
from .sizes import SIZE_CLASSES

__all__ = [
    "TreeScores",
    "TrackScores",
    "GridScores",
    "Evaluation",
    "score_gaps",
    "score_trees",
    "score_tracks",
    "evaluate",
]


def _floats(
    path: Path, table: dict[str, np.ndarray], col: str, allow_empty: bool = False
) -> np.ndarray:
    out = np.empty(len(table[col]))
    for i, text in enumerate(table[col]):
        if allow_empty and (text is None or text == ""):
            out[i] = np.nan
            continue
        try:
            out[i] = float(text)
        except (TypeError, ValueError):
            raise EvaluationError(
                f"{path}: line {i + 2}: column '{col}': expected a number, got {text!r}"
            ) from None
    return out


@dataclass(frozen=True)
class TreeScores:
    """The inventory against the true trees: matches within ``radius_m``, precision, recall,
    F1, count error, position RMSE / CE90 / bias (m), diameter MAE (m) and the size classes."""

    radius_m: float
    n_truth: int
    n_optional: int
    n_pred: int
    tp: int
    fp: int
    fn: int
    precision: float
    recall: float
    f1: float
    count_error_pct: float
    rmse_m: float
    ce90_m: float
    bias_east_m: float
    bias_north_m: float
    diameter_mae_m: float
    class_accuracy: float
    class_confusion: dict[str, dict[str, int]] = field(default_factory=dict)
    # crown height (the output's crown_height_m against the truth's) over the matched trees
    # that have one: RMSE, bias, how many; and the RMSE over trees at least TALL_TREE_M tall
    height_rmse_m: float = math.nan
    height_bias_m: float = math.nan
    heights_scored: int = 0
    height_rmse_tall_m: float = math.nan


def score_trees(
    pred_xy: np.ndarray,
    truth_xy: np.ndarray,
    *,
    radius_m: float,
    required: np.ndarray | None = None,
    pred_diameter_m: np.ndarray | None = None,
    truth_diameter_m: np.ndarray | None = None,
    pred_class: np.ndarray | None = None,
    truth_class: np.ndarray | None = None,
    pred_height_m: np.ndarray | None = None,
    truth_height_m: np.ndarray | None = None,
    truth_tree_height_m: np.ndarray | None = None,
) -> TreeScores:
    """Score output trees against truth (ENU metres, (N, 2) and (M, 2)); heights are crown
    heights (m), ``truth_tree_height_m`` the total heights that pick the tall trees."""
    pred_xy = np.asarray(pred_xy, float).reshape(-1, 2)
    truth_xy = np.asarray(truth_xy, float).reshape(-1, 2)
    req = np.ones(len(truth_xy), bool) if required is None else np.asarray(required, bool)
    ip, it = match_points(pred_xy, truth_xy, radius_m)
    on_req = req[it]
    ip_r, it_r = ip[on_req], it[on_req]
    ignored = len(ip) - len(ip_r)  # matched to optional truth trees
    tp = len(ip_r)
    n_counted = len(pred_xy) - ignored
    fp = n_counted - tp
    n_truth = int(req.sum())
    fn = n_truth - tp
    precision = tp / n_counted if n_counted else (1.0 if n_truth == 0 else 0.0)
    recall = tp / n_truth if n_truth else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    count_err = 100.0 * (n_counted - n_truth) / n_truth if n_truth else math.nan
    d = pred_xy[ip_r] - truth_xy[it_r]
    dist = np.hypot(d[:, 0], d[:, 1])
    nan = math.nan
    rmse = float(np.sqrt(np.mean(dist**2))) if tp else nan
    ce90 = float(np.percentile(dist, 90)) if tp else nan
    bias = d.mean(axis=0) if tp else np.array([nan, nan])
    dmae = nan
    if pred_diameter_m is not None and truth_diameter_m is not None and tp:
        dd = np.asarray(pred_diameter_m, float)[ip_r] - np.asarray(truth_diameter_m, float)[it_r]
        dd = dd[np.isfinite(dd)]
        dmae = float(np.mean(np.abs(dd))) if len(dd) else nan
    confusion: dict[str, dict[str, int]] = {}
    acc = nan
    if pred_class is not None and truth_class is not None and tp:
        pc, tc = np.asarray(pred_class, object)[ip_r], np.asarray(truth_class, object)[it_r]
        labels = sorted(
            set(SIZE_CLASSES) | set(pc) | set(tc), key=lambda s: (s not in SIZE_CLASSES, s)
        )
        confusion = {t: {p: int(np.sum((tc == t) & (pc == p))) for p in labels} for t in labels}
        acc = float(np.mean(pc == tc))
    heights = _height_scores(ip_r, it_r, pred_height_m, truth_height_m, truth_tree_height_m)
    return TreeScores(
        radius_m=radius_m,
        n_truth=n_truth,
        n_optional=int((~req).sum()),
        n_pred=int(n_counted),
        tp=tp,
        fp=int(fp),
        fn=int(fn),
        precision=precision,
        recall=recall,
        f1=f1,
        count_error_pct=count_err,
        rmse_m=rmse,
        ce90_m=ce90,
        bias_east_m=float(bias[0]),
        bias_north_m=float(bias[1]),
        diameter_mae_m=dmae,
        class_accuracy=acc,
        class_confusion=confusion,
        **heights,
    )


# the "tall" trees for the height RMSE: total height at least this (m)
TALL_TREE_M = 2.0


def _height_scores(
    ip: np.ndarray,
    it: np.ndarray,
    pred_h: np.ndarray | None,
    truth_h: np.ndarray | None,
    truth_total: np.ndarray | None,
) -> dict:
    if pred_h is None or truth_h is None or not len(ip):
        return {}
    e = np.asarray(pred_h, float)[ip] - np.asarray(truth_h, float)[it]
    ok = np.isfinite(e)
    if not ok.any():
        return {}
    out = {
        "height_rmse_m": float(np.sqrt(np.mean(e[ok] ** 2))),
        "height_bias_m": float(np.mean(e[ok])),
        "heights_scored": int(ok.sum()),
    }
    if truth_total is not None:
        tall = ok & (np.asarray(truth_total, float)[it] >= TALL_TREE_M)
        if tall.any():
            out["height_rmse_tall_m"] = float(np.sqrt(np.mean(e[tall] ** 2)))
    return out


@dataclass(frozen=True)
class TrackScores:
    """The tracks against the true per-frame crowns (CLEAR MOT and identity scores through
    motmetrics): MOTA, MOTP, IDF1, ID switches, fragmentations."""

    gate_fraction: float
    frames: int
    truth_observations: int
    mota: float
    motp_px: float
    idf1: float
    id_switches: int
    fragmentations: int
    false_positives: int
    misses: int
    mostly_tracked: int
    num_unique_objects: int


def score_tracks(
    truth_frame: np.ndarray,
    truth_id: np.ndarray,
    truth_uv: np.ndarray,
    truth_radius_px: np.ndarray,
    hyp_frame: np.ndarray,
    hyp_id: np.ndarray,
    hyp_uv: np.ndarray,
    *,
    gate_fraction: float = 0.5,
    min_gate_px: float = 2.0,
) -> TrackScores:
    """CLEAR-MOT and identity scores with motmetrics; Euclidean distance in pixels, each truth
    tree gated at ``gate_fraction`` of its canopy radius (at least ``min_gate_px``)."""
    try:
        import motmetrics as mm
    except ImportError:  # pragma: no cover - depends on the installed extras
        raise EvaluationError(
            "tracking scores need motmetrics: pip install 'fieldcount[test]'"
        ) from None
    acc = mm.MOTAccumulator(auto_id=False)
    t_order, h_order = np.argsort(truth_frame, kind="stable"), np.argsort(hyp_frame, kind="stable")
    tf, hf = truth_frame[t_order], hyp_frame[h_order]
    frames = np.union1d(np.unique(tf), np.unique(hf))
    t_start = np.searchsorted(tf, frames, "left")
    t_end = np.searchsorted(tf, frames, "right")
    h_start = np.searchsorted(hf, frames, "left")
    h_end = np.searchsorted(hf, frames, "right")
    for k, fr in enumerate(frames):
        ti = t_order[t_start[k] : t_end[k]]
        hi = h_order[h_start[k] : h_end[k]]
        if len(ti) and len(hi):
            d = np.linalg.norm(truth_uv[ti, None, :] - hyp_uv[None, hi, :], axis=2)
            gate = np.maximum(gate_fraction * truth_radius_px[ti], min_gate_px)
            d = np.where(d <= gate[:, None], d, np.nan)
        else:
            d = np.empty((len(ti), len(hi)))
        acc.update(truth_id[ti].tolist(), hyp_id[hi].tolist(), d, frameid=int(fr))
    mh = mm.metrics.create()
    names = [
        "mota",
        "motp",
        "idf1",
        "num_switches",
        "num_fragmentations",
        "num_false_positives",
        "num_misses",
        "mostly_tracked",
        "num_unique_objects",
    ]
    summary = mh.compute(acc, metrics=names, name="all")
    row = summary.loc["all"]

    def num(x: Any) -> float:
        return float(x) if x is not None and np.isfinite(float(x)) else math.nan

    return TrackScores(
        gate_fraction=gate_fraction,
        frames=len(frames),
        truth_observations=int(len(truth_frame)),
        mota=num(row["mota"]),
        motp_px=num(row["motp"]),
        idf1=num(row["idf1"]),
        id_switches=int(row["num_switches"]),
        fragmentations=int(row["num_fragmentations"]),
        false_positives=int(row["num_false_positives"]),
        misses=int(row["num_misses"]),
        mostly_tracked=int(row["mostly_tracked"]),
        num_unique_objects=int(row["num_unique_objects"]),
    )


@dataclass(frozen=True)
class GridScores:
    """Missing trees and the planting grid against the truth's gaps and lattice.

    A reported gap is found when it lies within ``radius_m`` of a true gap (one-to-one); the
    false-gap rate is the share of reported gaps that match none. Rows and spacings are compared
    with the scenario's lattice where the truth folder has one (else NaN).
    """

    n_true_gaps: int
    n_reported: int
    found: int
    false_gaps: int
    gap_recall: float
    false_gap_rate: float
    radius_m: float
    rows_true: int
    rows_found: int
    row_spacing_error_pct: float
    tree_spacing_error_pct: float
    grid_found: bool


def score_gaps(
    reported_xy: np.ndarray,
    true_xy: np.ndarray,
    radius_m: float,
    lattice: dict | None = None,
    truth_lattice: dict | None = None,
) -> GridScores:
    """Score reported gap positions (P, 2) against true gaps (G, 2), ENU metres."""
    m = match_points(reported_xy, true_xy, radius_m)
    found = int(len(m[0]))
    nrep, ntrue = len(reported_xy), len(true_xy)
    lat = lattice or {}
    tl = truth_lattice or {}

    def err(key: str) -> float:
        if key in lat and key in tl and tl[key]:
            return 100.0 * (float(lat[key]) - float(tl[key])) / float(tl[key])
        return float("nan")

    return GridScores(
        ntrue,
        nrep,
        found,
        nrep - found,
        found / ntrue if ntrue else float("nan"),
        (nrep - found) / nrep if nrep else 0.0,
        radius_m,
        int(tl.get("rows", 0)),
        int(lat.get("rows", 0)),
        err("row_spacing_m"),
        err("tree_spacing_m"),
        bool(lat.get("found", False)),
    )


@dataclass(frozen=True)
class Evaluation:
    """Every score of one results folder against one simulated flight's truth
    (``evaluation.json``)."""

    results: str
    truth: str
    trees: TreeScores
    tracks: TrackScores | None
    notes: tuple[str, ...] = ()
    grid: GridScores | None = None

    def to_dict(self) -> dict[str, Any]:
        """Every score as JSON-ready dicts (``evaluation.json``)."""
        return asdict(self)

    def table(self) -> str:
        """The scores as the text table ``fieldcount evaluate`` prints."""
        t = self.trees

        def f(x: float, nd: int = 3) -> str:
            return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"

        lines = [
            f"trees        truth {t.n_truth} (+{t.n_optional} optional)   output {t.n_pred}   "
            f"matched within {t.radius_m:.2f} m",
            f"  TP {t.tp}  FP {t.fp}  FN {t.fn}   precision {f(t.precision)}  "
            f"recall {f(t.recall)}  F1 {f(t.f1)}",
            f"  count error {f(t.count_error_pct, 2)} %",
            f"  position RMSE {f(t.rmse_m)} m  CE90 {f(t.ce90_m)} m  bias E {f(t.bias_east_m)} m  "
            f"N {f(t.bias_north_m)} m",
            f"  diameter MAE {f(t.diameter_mae_m)} m   size class accuracy {f(t.class_accuracy)}",
        ]
        if t.heights_scored:
            lines.append(
                f"  crown height RMSE {f(t.height_rmse_m)} m (trees >= {TALL_TREE_M:g} m tall: "
                f"{f(t.height_rmse_tall_m)} m)  bias {f(t.height_bias_m)} m  "
                f"over {t.heights_scored} trees"
            )
        if t.class_confusion:
            labels = list(t.class_confusion)
            lines.append(
                "  size classes (rows truth, columns output): "
                + " ".join(f"{c:>6}" for c in labels)
            )
            for tr in labels:
                lines.append(
                    f"    {tr:>8} " + " ".join(f"{t.class_confusion[tr][p]:>6}" for p in labels)
                )
        if self.tracks is not None:
            k = self.tracks
            lines.append(
                f"tracks       MOTA {f(k.mota)}  IDF1 {f(k.idf1)}  ID switches {k.id_switches}  "
                f"FP {k.false_positives}  misses {k.misses}  over {k.frames} frames"
            )
        if self.grid is not None:
            g = self.grid
            lines.append(
                f"missing      truth {g.n_true_gaps}  reported {g.n_reported}  found {g.found} "
                f"({f(g.gap_recall)})  false {g.false_gaps} ({f(g.false_gap_rate)})  "
                f"within {g.radius_m:.2f} m"
            )
            lines.append(
                f"grid         rows {g.rows_found} (truth {g.rows_true})  row spacing error "
                f"{f(g.row_spacing_error_pct, 2)} %  tree spacing error "
                f"{f(g.tree_spacing_error_pct, 2)} %"
            )
        lines.extend(f"note: {n}" for n in self.notes)
        return "\n".join(lines)


def _truth_frame(truth_dir: Path, lat: np.ndarray, lon: np.ndarray) -> LocalFrame:
    meta = truth_dir / "scenario.json"
    if meta.exists():
        try:
            home = json.loads(meta.read_text())["home"]
            return LocalFrame(float(home["lat"]), float(home["lon"]), float(home["alt_amsl_m"]))
        except (ValueError, KeyError, TypeError):
            raise EvaluationError(
                f"{meta}: expected a JSON object with home.lat/lon/alt_amsl_m"
            ) from None
    return LocalFrame(float(np.mean(lat)), float(np.mean(lon)), 0.0)


def evaluate(
    results_dir: str | Path,
    truth_dir: str | Path,
    *,
    radius_m: float | None = None,
    gate_fraction: float = 0.5,
) -> Evaluation:
    """Score ``RESULTS/trees.csv`` (and ``tracks.csv`` when present) against a truth folder
    (a simulated flight's: ``truth.csv``, ``frames_truth.csv``, ``scenario.json``).

    Example:
        >>> ev = evaluate("demo/results", "demo/flight")  # doctest: +SKIP
        >>> ev.trees.f1, ev.trees.count_error_pct  # doctest: +SKIP
        (1.0, 0.0)
    """
    res, tru = Path(results_dir), Path(truth_dir)
    for d in (res, tru):
        if not d.is_dir():
            raise InputFileError(f"{d}: no such folder")
    tpath, ppath = tru / "truth.csv", res / "trees.csv"
    truth = read_table(tpath, ("id", "lat", "lon", "diameter_m", "size_class"))
    pred = read_table(ppath, ("id", "lat", "lon", "diameter_m", "size_class"))
    tlat, tlon = _floats(tpath, truth, "lat"), _floats(tpath, truth, "lon")
    frame = _truth_frame(tru, tlat, tlon)
    txy = frame.to_enu(tlat, tlon)[:, :2] if len(tlat) else np.zeros((0, 2))
    plat, plon = _floats(ppath, pred, "lat"), _floats(ppath, pred, "lon")
    pxy = frame.to_enu(plat, plon)[:, :2] if len(plat) else np.zeros((0, 2))
    required = None
    if "frames_full" in truth:
        required = _floats(tpath, truth, "frames_full") > 0
    if radius_m is None:
        radius_m = 1.0
        if len(txy) > 1:
            nn = cKDTree(txy).query(txy, k=2)[0][:, 1]
            radius_m = float(min(1.0, 0.4 * np.median(nn)))
    notes: list[str] = []
    trees = score_trees(
        pxy,
        txy,
        radius_m=radius_m,
        required=required,
        pred_diameter_m=_floats(ppath, pred, "diameter_m", allow_empty=True),
        truth_diameter_m=_floats(tpath, truth, "diameter_m"),
        pred_class=pred["size_class"],
        truth_class=truth["size_class"],
        **_height_columns(ppath, pred, tpath, truth),
    )
    tracks = None
    tr_path, ft_path = res / "tracks.csv", tru / "frames_truth.csv"
    if tr_path.exists() and ft_path.exists():
        th = read_table(tr_path, ("frame", "track_id", "u", "v"))
        ft = read_table(ft_path, ("frame", "tree_id", "u", "v", "radius_px"))
        # identity over the whole flight is the surveyed tree (passes merged) where given
        hyp_col = "tree_id" if "tree_id" in th else "track_id"
        t_keep = np.ones(len(ft["frame"]), bool)
        h_keep = np.ones(len(th["frame"]), bool)
        if "full" in ft and "partial" in th:  # crowns cut by the frame edge: offset centroids
            t_keep = _floats(ft_path, ft, "full") > 0
            h_keep = _floats(tr_path, th, "partial") == 0
        tracks = score_tracks(
            _floats(ft_path, ft, "frame").astype(int)[t_keep],
            _floats(ft_path, ft, "tree_id").astype(int)[t_keep],
            np.column_stack([_floats(ft_path, ft, "u"), _floats(ft_path, ft, "v")])[t_keep],
            _floats(ft_path, ft, "radius_px")[t_keep],
            _floats(tr_path, th, "frame").astype(int)[h_keep],
            _floats(tr_path, th, hyp_col).astype(int)[h_keep],
            np.column_stack([_floats(tr_path, th, "u"), _floats(tr_path, th, "v")])[h_keep],
            gate_fraction=gate_fraction,
        )
    elif not tr_path.exists():
        notes.append(f"{tr_path} not found: no tracking scores")
    else:
        notes.append(f"{ft_path} not found: no tracking scores")
    grid = _score_grid(res, tru, frame, notes)
    return Evaluation(str(res), str(tru), trees, tracks, tuple(notes), grid)


def _height_columns(ppath: Path, pred: dict, tpath: Path, truth: dict) -> dict:
    """The crown heights to score, where both files have them."""
    if "crown_height_m" not in pred or "crown_height_m" not in truth:
        return {}
    out = {
        "pred_height_m": _floats(ppath, pred, "crown_height_m", allow_empty=True),
        "truth_height_m": _floats(tpath, truth, "crown_height_m"),
    }
    if "height_m" in truth:
        out["truth_tree_height_m"] = _floats(tpath, truth, "height_m")
    return out


def _score_grid(res: Path, tru: Path, frame: LocalFrame, notes: list[str]) -> GridScores | None:
    miss_path, gaps_path = res / "missing.geojson", tru / "gaps.csv"
    if not (miss_path.exists() and gaps_path.exists()):
        return None
    try:
        feats = json.loads(miss_path.read_text())["features"]
        coords = np.array([f["geometry"]["coordinates"][:2] for f in feats], float).reshape(-1, 2)
    except (ValueError, KeyError, TypeError, IndexError):
        raise EvaluationError(
            f"{miss_path}: expected a GeoJSON FeatureCollection of points"
        ) from None
    gaps = read_table(gaps_path, ("lat", "lon"))
    glat, glon = _floats(gaps_path, gaps, "lat"), _floats(gaps_path, gaps, "lon")
    gxy = frame.to_enu(glat, glon)[:, :2] if len(glat) else np.zeros((0, 2))
    pxy = frame.to_enu(coords[:, 1], coords[:, 0])[:, :2] if len(coords) else np.zeros((0, 2))
    lattice, truth_lattice = None, None
    try:
        lattice = json.loads((res / "summary.json").read_text())["analytics"]["planting_grid"]
    except (OSError, ValueError, KeyError, TypeError):
        notes.append(f"{res / 'summary.json'}: no planting grid to score")
    try:
        orch = json.loads((tru / "scenario.json").read_text())["parameters"]["orchard"]
        truth_lattice = {k: orch[k] for k in ("rows", "row_spacing_m", "tree_spacing_m")}
    except (OSError, ValueError, KeyError, TypeError):
        pass
    spacing = (truth_lattice or {}).get("tree_spacing_m", 4.0)
    return score_gaps(pxy, gxy, 0.4 * float(spacing), lattice, truth_lattice)

import csv
import json

import numpy as np
import pytest
from builders import read_csv

from fieldcount.errors import EvaluationError, InputFileError
from fieldcount.evaluate import evaluate, score_tracks, score_trees
from fieldcount.geo.matching import match_points

rng = np.random.default_rng(0)
TRUTH = np.array([[x * 4.0, y * 6.0] for y in range(5) for x in range(20)])


def test_perfect():
    s = score_trees(TRUTH, TRUTH, radius_m=1.0)
    assert (s.tp, s.fp, s.fn) == (100, 0, 0)
    assert s.precision == s.recall == s.f1 == 1.0
    assert s.count_error_pct == 0.0 and s.rmse_m == 0.0 and s.ce90_m == 0.0


def test_shifted_gives_bias_and_rmse():
    s = score_trees(TRUTH + [0.3, -0.4], TRUTH, radius_m=1.0)
    assert s.f1 == 1.0
    assert s.rmse_m == pytest.approx(0.5)
    assert s.bias_east_m == pytest.approx(0.3) and s.bias_north_m == pytest.approx(-0.4)
    far = score_trees(TRUTH + [1.5, 0.0], TRUTH, radius_m=1.0)
    assert far.tp == 0 and far.fp == 100 and far.fn == 100


def test_missing_and_extra():
    s = score_trees(TRUTH[:90], TRUTH, radius_m=1.0)
    assert (s.tp, s.fp, s.fn) == (90, 0, 10)
    assert s.recall == 0.9 and s.precision == 1.0
    assert s.count_error_pct == pytest.approx(-10.0)
    extra = np.vstack([TRUTH, TRUTH[:5] + [2.0, 3.0]])  # between the trees
    s = score_trees(extra, TRUTH, radius_m=1.0)
    assert (s.tp, s.fp, s.fn) == (100, 5, 0)
    assert s.count_error_pct == pytest.approx(5.0)


def test_duplicates_are_false_positives_not_double_matches():
    dup = np.vstack([TRUTH, TRUTH[:3] + [0.2, 0.0]])
    s = score_trees(dup, TRUTH, radius_m=1.0)
    assert s.tp == 100 and s.fp == 3
    ip, it = match_points(dup, TRUTH, 1.0)
    assert len(set(it.tolist())) == len(it)


def test_hungarian_beats_greedy():
    truth = np.array([[0.0, 0.0], [1.0, 0.0]])
    pred = np.array([[0.55, 0.0], [1.6, 0.0]])  # greedy would pair pred 0 with truth 1
    ip, it = match_points(pred, truth, 0.7)
    assert sorted(zip(ip.tolist(), it.tolist(), strict=True)) == [(0, 0), (1, 1)]


def test_optional_truth_is_neither_reward_nor_penalty():
    req = np.ones(len(TRUTH), bool)
    req[:10] = False
    s = score_trees(TRUTH, TRUTH, radius_m=1.0, required=req)
    assert (s.tp, s.fp, s.fn, s.n_truth, s.n_optional) == (90, 0, 0, 90, 10)
    s = score_trees(TRUTH[10:], TRUTH, radius_m=1.0, required=req)
    assert s.recall == 1.0


def test_diameter_and_classes():
    d = np.full(len(TRUTH), 2.0)
    cls = np.array(["young"] * 100, object)
    pcls = cls.copy()
    pcls[:4] = "large"
    s = score_trees(
        TRUTH,
        TRUTH,
        radius_m=1.0,
        pred_diameter_m=d + 0.1,
        truth_diameter_m=d,
        pred_class=pcls,
        truth_class=cls,
    )
    assert s.diameter_mae_m == pytest.approx(0.1)
    assert s.class_accuracy == pytest.approx(0.96)
    assert s.class_confusion["young"]["large"] == 4 and s.class_confusion["young"]["young"] == 96


def track_case(swap_at=None):
    frames, ids, uv, rad = [], [], [], []
    hf, hid, huv = [], [], []
    for k in range(30):
        for obj in (1, 2):
            p = np.array([100.0 + 5 * k, 100.0 + 80 * obj])
            frames.append(k)
            ids.append(obj)
            uv.append(p)
            rad.append(20.0)
            h = obj if swap_at is None or k < swap_at else 3 - obj
            hf.append(k)
            hid.append(10 + h)
            huv.append(p + 1.0)
    a = np.asarray
    return a(frames), a(ids), a(uv), a(rad), a(hf), a(hid), a(huv)


def test_tracks_perfect_and_with_a_switch():
    s = score_tracks(*track_case())
    assert s.mota == pytest.approx(1.0) and s.idf1 == pytest.approx(1.0) and s.id_switches == 0
    s = score_tracks(*track_case(swap_at=15))
    assert s.id_switches == 2 and s.idf1 < 0.6


def test_tracks_out_of_gate_are_misses_and_false_positives():
    f, i, uv, r, hf, hid, huv = track_case()
    s = score_tracks(f, i, uv, r, hf, hid, huv + 15.0, gate_fraction=0.5)  # 21 px > 10 px gate
    assert s.mota < 0 and s.misses == len(f) and s.false_positives == len(f)


def write_trees(path, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "lat", "lon", "diameter_m", "size_class", "observations"])
        w.writerows(rows)


def test_evaluate_folders_end_to_end(tiny_flight, tmp_path):
    truth_dir, meta = tiny_flight
    truth = read_csv(truth_dir / "truth.csv")
    res = tmp_path / "res"
    res.mkdir()
    write_trees(
        res / "trees.csv",
        [(t["id"], t["lat"], t["lon"], t["diameter_m"], t["size_class"], 5) for t in truth[:-1]],
    )
    ft = read_csv(truth_dir / "frames_truth.csv")
    with open(res / "tracks.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_utc", "track_id", "tree_id", "u", "v", "lat", "lon"])
        for r in ft:
            w.writerow(
                [
                    r["frame"],
                    r["time_utc"],
                    int(r["tree_id"]) + 100,
                    r["tree_id"],
                    r["u"],
                    r["v"],
                    0,
                    0,
                ]
            )
    ev = evaluate(res, truth_dir)
    required = sum(int(t["frames_full"]) > 0 for t in truth)
    assert ev.trees.n_truth == required
    assert ev.trees.fn == (1 if int(truth[-1]["frames_full"]) > 0 else 0) and ev.trees.fp == 0
    assert ev.trees.rmse_m < 1e-6 and ev.trees.diameter_mae_m < 1e-3
    assert ev.tracks is not None and ev.tracks.mota == pytest.approx(1.0) and ev.tracks.idf1 == 1.0
    json.dumps(ev.to_dict(), default=float)
    assert "MOTA 1.000" in ev.table()


def test_evaluate_bad_inputs_name_the_file(tiny_flight, tmp_path):
    truth_dir, _ = tiny_flight
    with pytest.raises(InputFileError, match="no such folder"):
        evaluate(tmp_path / "none", truth_dir)
    res = tmp_path / "r"
    res.mkdir()
    with pytest.raises(InputFileError, match="trees.csv: no such file"):
        evaluate(res, truth_dir)
    (res / "trees.csv").write_text("id,lat\n1,2\n")
    with pytest.raises(EvaluationError, match=r"trees.csv: line 1: missing column 'lon'"):
        evaluate(res, truth_dir)
    write_trees(res / "trees.csv", [(1, "north", 150.0, 1.0, "large", 3)])
    with pytest.raises(
        EvaluationError, match=r"trees.csv: line 2: column 'lat': expected a number"
    ):
        evaluate(res, truth_dir)

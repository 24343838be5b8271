"""The learned backend: the shipped ONNX model through OpenCV's DNN, on a real crop of the
tonga development half, seamless tiles, and one-line errors for a missing or damaged model."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from fieldcount.cli import cli
from fieldcount.config import DetectionConfig
from fieldcount.detect import detect_canopies, learned
from fieldcount.errors import ModelError
from fieldcount.geo.matching import match_points

DATA = Path(__file__).resolve().parents[1] / "data"
TONGA_GSD_M = 0.2786  # ground metres per pixel of the crop (Web Mercator 0.30 x cos 21.1 deg)
LEARNED = DetectionConfig(backend="learned", min_diameter_m=0.7, max_diameter_m=14.0)


def _crop():
    img = cv2.imread(str(DATA / "tonga_dev_crop.png"))
    pts = np.loadtxt(DATA / "tonga_dev_crop_points.csv", delimiter=",", skiprows=1)
    return img, pts


def test_shipped_model_finds_the_palms_of_a_real_crop():
    img, pts = _crop()
    det = detect_canopies(img, TONGA_GSD_M, LEARNED)
    ip, it = match_points(det.uv, pts, 2.5 / TONGA_GSD_M)
    recall = len(it) / len(pts)
    assert recall >= 0.8, recall
    # full-resolution pixels and metres: palms of 4-12 m, centres inside the image
    d = det.diameter_m[ip]
    assert np.median(d) > 3.0 and d.max() < 14.0
    assert (det.uv >= 0).all() and (det.uv[:, 0] < img.shape[1]).all()


def test_tiles_are_seamless(monkeypatch):
    img, _ = _crop()
    big = cv2.resize(img, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
    whole = detect_canopies(big, TONGA_GSD_M / 2, LEARNED)
    monkeypatch.setattr(learned, "TILE_PX", 256)
    tiled = detect_canopies(big, TONGA_GSD_M / 2, LEARNED)
    ip, it = match_points(tiled.uv, whole.uv, 3.0)
    assert len(ip) >= 0.95 * len(whole)  # no crown lost on a seam
    # what small tiles add is no second copy of a crown on a seam (each lies more than the
    # crown's radius from every crown of the whole image) and only near the threshold: with
    # 64 px of context (production tiles have 768 px) a weak peak that the whole image's
    # context puts down can stay up
    extra = np.setdiff1d(np.arange(len(tiled)), ip)
    radius_px = whole.diameter_m / 2 / (TONGA_GSD_M / 2)
    gap = np.linalg.norm(tiled.uv[extra, None] - whole.uv[None], axis=2)
    assert (gap > radius_px[None]).all()
    assert (tiled.score[extra] < LEARNED.learned_threshold + 0.1).all()


def test_missing_or_damaged_model_is_one_line(tmp_path):
    img, _ = _crop()
    with pytest.raises(ModelError) as e:
        detect_canopies(
            img, TONGA_GSD_M, DetectionConfig(backend="learned", weights=str(tmp_path / "no.onnx"))
        )
    assert "no.onnx: no such model file" in str(e.value)
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(np.random.default_rng(0).integers(0, 256, 4000, np.uint8).tobytes())
    with pytest.raises(ModelError) as e:
        detect_canopies(img, TONGA_GSD_M, DetectionConfig(backend="learned", weights=str(bad)))
    assert "bad.onnx: not a readable ONNX model" in str(e.value)
    preset = tmp_path / "p.toml"
    preset.write_text(f'[detection]\nweights = "{bad}"\n')
    r = CliRunner().invoke(
        cli,
        [
            "detect",
            str(DATA / "tonga_dev_crop.png"),
            "--gsd",
            "0.28",
            "--out",
            str(tmp_path / "o"),
            "--detector",
            "learned",
            "--preset",
            str(preset),
        ],
    )
    assert r.exit_code == 1 and r.output.count("\n") == 1 and "bad.onnx" in r.output


def test_threads_each_get_their_own_network():
    """A Dask worker runs segments on several threads: one OpenCV Net shared between them
    fails on concurrent inputs of different sizes."""
    from concurrent.futures import ThreadPoolExecutor

    img, _ = _crop()
    sizes = [img, cv2.resize(img, (300, 250)), cv2.resize(img, (520, 410))]
    ref = [len(detect_canopies(im, TONGA_GSD_M, LEARNED)) for im in sizes]
    with ThreadPoolExecutor(4) as pool:
        got = list(
            pool.map(lambda i: len(detect_canopies(sizes[i % 3], TONGA_GSD_M, LEARNED)), range(24))
        )
    assert got == [ref[i % 3] for i in range(24)]


def test_flipped_heatmap_is_mirror_symmetric_and_keeps_the_palms():
    img, pts = _crop()
    net = learned.load_model()
    s = TONGA_GSD_M / learned.NET_GSD_M
    small = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR)
    tile = small[:160, :224]  # multiples of 16: each mirror image maps cell for cell
    heat, logd = learned.run_heatmap_flipped(net, tile)
    plain, _ = learned.run_heatmap(net, tile)
    assert heat.shape == logd.shape == plain.shape == (80, 112)
    # the average over the four mirror images is itself mirror-symmetric...
    mirrored, _ = learned.run_heatmap_flipped(net, np.ascontiguousarray(tile[:, ::-1]))
    np.testing.assert_allclose(mirrored[:, ::-1], heat, atol=1e-5)
    # ...differs from the plain map (or the test would not see the averaging)...
    assert np.abs(heat - plain).max() > 1e-3
    # ...and an odd-sized input keeps its own map's shape
    odd = learned.run_heatmap_flipped(net, small[:151, :203])[0]
    assert odd.shape == (76, 102)
    # on the real crop the palms are found with flips as without
    cfg = DetectionConfig(
        backend="learned", min_diameter_m=0.7, max_diameter_m=14.0, learned_flips=True
    )
    det = detect_canopies(img, TONGA_GSD_M, cfg)
    _, it = match_points(det.uv, pts, 2.5 / TONGA_GSD_M)
    assert len(it) / len(pts) >= 0.8


def _train_detector():
    """``bench/train_detector.py`` as a module (skips without torch and onnx)."""
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    import importlib.util
    import sys

    bench = Path(__file__).resolve().parents[2] / "bench"
    sys.path.insert(0, str(bench))
    try:
        spec = importlib.util.spec_from_file_location("train_detector", bench / "train_detector.py")
        assert spec and spec.loader
        td = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = td  # its dataclasses look their module up there
        spec.loader.exec_module(td)
    finally:
        sys.path.remove(str(bench))
        sys.modules.pop("train_detector", None)
    return td


def test_training_starts_from_the_shipped_model_exactly():
    """``bench/train_detector.py --init``: the exported model (batch norms folded into the
    convolutions) loaded back into the training network computes the same heatmap as OpenCV
    runs it, and its batch norms stay frozen when the network is put in training mode."""
    td = _train_detector()  # skips without torch, so torch is imported after it
    import torch

    model = td.CrownNet(td.arch_of(learned.default_weights()))
    before = model.e1[0][0].weight.detach().clone()
    td.load_exported(model, learned.default_weights())
    assert not torch.equal(before, model.e1[0][0].weight)
    x = np.random.default_rng(0).random((1, 3, 96, 128), dtype=np.float32)
    net = cv2.dnn.readNetFromONNX(str(learned.default_weights()))
    net.setInput(x)
    want = net.forward()
    model.train()  # the convolutions learn; the folded statistics must not move
    with torch.no_grad():
        got = model(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(got, want, atol=1e-4)
    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert bns and not any(m.training for m in bns)


def test_every_architecture_exports_and_is_recognised(tmp_path):
    """Each ``--arch`` exports to ONNX that OpenCV runs as torch does (``export`` checks it),
    ``arch_of`` names it from the file, and it loads back exactly (``--init``, ``--teacher``)."""
    td = _train_detector()  # skips without torch, so torch is imported after it
    import torch

    x = torch.from_numpy(np.random.default_rng(1).random((1, 3, 64, 96), dtype=np.float32))
    for name in td.ARCHS:
        torch.manual_seed(0)
        model = td.CrownNet(name)
        path = tmp_path / f"{name}.onnx"
        td.export(model, path)
        assert td.arch_of(path) == name
        back = td.CrownNet(name)
        td.load_exported(back, path)
        with torch.no_grad():
            np.testing.assert_allclose(back(x).numpy(), model.eval()(x).numpy(), atol=1e-4)


def test_a_student_learns_the_teachers_maps():
    """``--teacher``: the slim network starts from the teacher's encoder, and the distillation
    loss pulls it to the teacher's heatmap and sizes: no gradient where it already gives them
    (a lite student with the teacher's weights), some where it does not."""
    td = _train_detector()  # skips without torch, so torch is imported after it
    import torch

    teacher = td.CrownNet("lite")
    td.load_exported(teacher, learned.default_weights())
    teacher.eval()
    x = torch.from_numpy(np.random.default_rng(2).random((2, 3, 64, 64), dtype=np.float32))
    weight = torch.ones(2, 32, 32)
    twin = td.CrownNet("lite")
    td.load_exported(twin, learned.default_weights())
    loss = td.distill_loss(twin(x), teacher, x, weight)
    loss.backward()
    grads = [p.grad.abs().max().item() for p in twin.parameters() if p.grad is not None]
    assert max(grads) < 1e-5
    student = td.CrownNet("slim")
    assert td.take_encoder(student, teacher)
    with torch.no_grad():
        assert torch.equal(
            student.e3(student.e2(student.e1(x))), teacher.e3(teacher.e2(teacher.e1(x)))
        )
    far = td.distill_loss(student(x), teacher, x, weight)
    far.backward()
    assert far.item() > loss.item() + 0.01
    assert max(p.grad.abs().max().item() for p in student.d1.parameters()) > 1e-4
    assert not td.take_encoder(td.CrownNet("base"), teacher)  # other widths: nothing taken


def test_the_model_loads_and_runs_without_a_word_on_stderr():
    """OpenCV writes its warnings straight to the process's stderr (not Python's), so a run of
    ``fieldcount process`` would print them; OpenCV 5 warned on every load when asked for the
    CPU target. Loaded and run in a child process, whose stderr is all there is."""
    import subprocess
    import sys

    code = (
        "import numpy as np; from fieldcount.detect.learned import load_model, run_heatmap; "
        "run_heatmap(load_model(), np.zeros((64, 64, 3), np.uint8))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stderr == ""


def test_crowns_are_where_they_are_when_the_input_rounds_off_its_scale():
    # the network's input is resized with each side rounded apart: here 720 rows at
    # 0.0322 m become 154.0 where the scale says 154.49 (0.3 % fewer), 1280 columns 275
    # where it says 274.65. One scale for both axes puts the crowns 2 px high at the
    # bottom of the frame: a scale error the parallax reads as crown height
    rng = np.random.default_rng(0)
    W, H = 1280, 720
    gsd = learned.NET_GSD_M * 154.49 / H
    img = np.empty((H, W, 3), np.uint8)
    img[:] = (60, 90, 130)
    img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
    pts = []
    for v in np.arange(70, H - 60, 140.0):
        for u in np.arange(70, W - 60, 150.0):
            u1, v1 = u + rng.uniform(-10, 10), v + rng.uniform(-10, 10)
            pts.append((u1, v1))
            centre = (round(u1 * 16), round(v1 * 16))  # 4 fractional bits
            cv2.circle(img, centre, round(1.2 / gsd * 16), (40, 150, 60), -1, cv2.LINE_AA, 4)
    truth = np.array(pts)
    det = detect_canopies(img, gsd, DetectionConfig(backend="learned"))
    ip, it = match_points(det.uv, truth, 10.0)
    assert len(ip) >= 0.85 * len(truth)
    err = det.uv[ip] - truth[it]
    for axis in (0, 1):
        slope = np.polyfit(truth[it, axis], err[:, axis], 1)[0]
        assert abs(slope) < 1.5e-3, (axis, slope)  # one scale: -2.8e-3 along v
    assert np.abs(err.mean(axis=0)).max() < 0.6  # one scale: 1.1 px

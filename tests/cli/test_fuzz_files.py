"""Every file argument of the CLI, given a broken file: one line on stderr, never a traceback.

The kinds: empty, truncated (the first bytes of a real file of the kind), random bytes, the
wrong kind of file (a PNG where a log is expected and so on), and a folder.
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from fieldcount.cli import cli
from fieldcount.sim import Scenario, load_scenario

DATA = Path(__file__).resolve().parents[1] / "data"


def _kinds(tmp: Path, real: Path | None, suffix: str) -> dict[str, Path]:
    rng = np.random.default_rng(0)
    out = {}
    (tmp / f"empty{suffix}").write_bytes(b"")
    out["empty"] = tmp / f"empty{suffix}"
    (tmp / f"random{suffix}").write_bytes(rng.integers(0, 256, 5000, np.uint8).tobytes())
    out["random"] = tmp / f"random{suffix}"
    if real is not None:
        data = real.read_bytes()
        (tmp / f"cut{suffix}").write_bytes(data[: max(1, len(data) // 7)])
        out["truncated"] = tmp / f"cut{suffix}"
    png = tmp / f"wrong{suffix}"
    png.write_bytes(cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    out["wrong kind"] = png
    (tmp / f"folder{suffix}").mkdir()
    out["folder"] = tmp / f"folder{suffix}"
    return out


def _no_traceback(args: list[str], may_succeed: bool = False) -> None:
    """No traceback; an error of one line, unless ``may_succeed`` (the file is usable after
    all: a truncated log still has its first minutes, a PNG named .jpg is still an image)."""
    r = CliRunner().invoke(cli, args)
    text = r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), (args, r.exception)
    assert "Traceback" not in text, (args, text)
    if may_succeed and r.exit_code == 0:
        return
    assert r.exit_code != 0, (args, text)
    errors = [ln for ln in text.splitlines() if ln.startswith(("fieldcount: error:", "Error:"))]
    assert len(errors) == 1, (args, text)


@pytest.mark.parametrize("kind", ["empty", "random", "truncated", "wrong kind", "folder"])
def test_info_log(tmp_path, kind):
    for real, suffix in ((DATA / "test.BIN", ".BIN"), (DATA / "sample_log_small.ulg", ".ulg")):
        files = _kinds(tmp_path, real, suffix)
        _no_traceback(["info", str(files[kind])], may_succeed=kind == "truncated")
    files = _kinds(tmp_path, None, ".tlog")
    if kind in files:
        _no_traceback(["info", str(files[kind])])


@pytest.mark.parametrize("kind", ["empty", "random", "truncated", "wrong kind", "folder"])
def test_detect_image(tmp_path, kind):
    real = next((DATA / "oil_palm").glob("*.jpg"))
    for suffix in (".jpg", ".png", ".tif"):
        files = _kinds(tmp_path, real, suffix)
        if kind in files and not (kind == "wrong kind" and suffix == ".png"):
            _no_traceback(
                ["detect", str(files[kind]), "--out", str(tmp_path / "o"), "--gsd", "0.1"],
                may_succeed=kind in ("truncated", "wrong kind"),  # OpenCV shows what is there
            )


def test_detect_image_whose_header_claims_a_huge_size(tmp_path):
    p = tmp_path / "huge.png"
    data = bytearray(cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    data[16:24] = struct.pack(">II", 100000, 100000)
    p.write_bytes(bytes(data))
    r = CliRunner().invoke(cli, ["detect", str(p), "--out", str(tmp_path / "o"), "--gsd", "0.1"])
    assert r.exit_code == 1 and "100000 x 100000 px" in r.output and "Traceback" not in r.output


@pytest.mark.parametrize("kind", ["empty", "random", "wrong kind", "folder"])
def test_process_inputs(tiny_flight, tmp_path, kind):
    out, meta = tiny_flight
    good = {
        "--video": out / "flight.mp4",
        "--telemetry": out / "flight.tlog",
        "--camera": out / "camera.toml",
    }
    for arg, suffix in (("--video", ".mp4"), ("--telemetry", ".tlog"), ("--camera", ".toml")):
        files = (
            _kinds(tmp_path / arg.strip("-"), None, suffix)
            if (tmp_path / arg.strip("-")).mkdir() is None
            else {}
        )
        paths = {**good, arg: files[kind]}
        args = ["process"]
        for k, v in paths.items():
            args += [k, str(v)]
        args += ["--video-start", meta["video"]["start_utc"], "--out", str(tmp_path / "r")]
        _no_traceback(args)
        assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("kind", ["empty", "random", "wrong kind", "folder"])
def test_report_and_evaluate_files(demo_results, tmp_path, kind):
    import shutil

    for name in ("trees.csv", "summary.json", "coverage.geojson"):
        res = tmp_path / f"res_{name}"
        shutil.copytree(demo_results[0], res)
        target = res / name
        files = (
            _kinds(tmp_path / name, None, Path(name).suffix)
            if (tmp_path / name).mkdir() is None
            else {}
        )
        if target.is_dir():
            shutil.rmtree(target)
        else:
            target.unlink()
        src = files[kind]
        if src.is_dir():
            target.mkdir()
        else:
            shutil.copy(src, target)
        _no_traceback(["report", str(res)])
        if name == "trees.csv":
            _no_traceback(["evaluate", str(res), "--truth", str(demo_results[1])])


@pytest.mark.parametrize("kind", ["empty", "random", "wrong kind", "folder"])
def test_scenario_and_manifest_files(tmp_path, kind):
    files = _kinds(tmp_path, None, ".toml")
    if kind == "empty":
        # an empty scenario file is every default: a valid scenario (its flight is simulated
        # by the simulator's own tests; here an --out that is a file fails it in one line)
        assert load_scenario(files[kind]) == Scenario()
        (tmp_path / "s").write_text("")
    _no_traceback(["simulate", "--scenario-file", str(files[kind]), "--out", str(tmp_path / "s")])
    _no_traceback(["batch", str(files[kind]), "--out", str(tmp_path / "b")])

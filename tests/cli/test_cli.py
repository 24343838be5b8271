import json
import subprocess
import sys

from builders import tiny_scenario
from click.testing import CliRunner

from fieldcount import __version__
from fieldcount.cli import cli


def run(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_version_and_module_entry_point():
    assert __version__ in run("--version").output
    p = subprocess.run(
        [sys.executable, "-m", "fieldcount", "--version"], capture_output=True, text=True
    )
    assert p.returncode == 0 and __version__ in p.stdout


def test_simulate_missing_file_is_one_line(tmp_path):
    r = run("simulate", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"))
    assert r.exit_code == 1
    lines = r.output.strip().splitlines()
    assert lines == [f"fieldcount: error: {tmp_path / 'nope.toml'}: no such file"]
    assert "Traceback" not in r.output


def test_simulate_bad_scenario_is_one_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[flight]\nspeed_mps = 99.0\n")
    r = run("simulate", str(p), "--out", str(tmp_path / "o"))
    assert r.exit_code == 1
    assert len(r.output.strip().splitlines()) == 1
    assert "flight.speed_mps" in r.output and str(p) in r.output
    assert not (tmp_path / "o").exists()


def test_simulate_and_evaluate_commands(tmp_path):
    scen = tmp_path / "tiny.toml"
    scen.write_text(tiny_scenario(flight={"max_video_s": 2.0}).to_toml())
    out = tmp_path / "flight"
    r = run("simulate", str(scen), "--out", str(out), "--quiet")
    assert r.exit_code == 0, r.output
    assert (out / "flight.mp4").exists() and (out / "flight.tlog").exists()
    # a result that is the truth itself, less one tree
    rows = (out / "truth.csv").read_text().splitlines()
    res = tmp_path / "res"
    res.mkdir()
    header = rows[0].split(",")
    keep = [header.index(c) for c in ("id", "lat", "lon", "diameter_m", "size_class")]
    lines = ["id,lat,lon,diameter_m,size_class,observations"]
    lines += [",".join([r.split(",")[i] for i in keep] + ["4"]) for r in rows[1:-1]]
    (res / "trees.csv").write_text("\n".join(lines) + "\n")
    r = run("evaluate", str(res), "--truth", str(out))
    assert r.exit_code == 0, r.output
    assert "precision 1.000" in r.output
    data = json.loads((res / "evaluation.json").read_text())
    assert data["trees"]["fp"] == 0 and data["tracks"] is None


def test_evaluate_bad_folder(tmp_path):
    r = run("evaluate", str(tmp_path / "x"), "--truth", str(tmp_path))
    assert r.exit_code == 1 and r.output.startswith("fieldcount: error:")

import json
from pathlib import Path

from click.testing import CliRunner

from fieldcount.cli import cli

DATA = Path(__file__).resolve().parents[1] / "data"


def test_info_text_and_json(tiny_flight):
    out, _ = tiny_flight
    r = CliRunner().invoke(cli, ["info", str(out / "flight.tlog")])
    assert r.exit_code == 0, r.output
    assert "tlog log, vehicle system 1" in r.output and "system_time" in r.output
    assert "ready for geotagging: yes" in r.output
    r = CliRunner().invoke(cli, ["info", str(DATA / "test.BIN"), "--json"])
    d = json.loads(r.output)
    assert d["kind"] == "dataflash" and d["home"]["lat"] < -35


def test_info_bad_file_is_one_line(tmp_path):
    p = tmp_path / "x.tlog"
    p.write_bytes(b"\x00" * 100)
    r = CliRunner().invoke(cli, ["info", str(p)])
    assert r.exit_code == 1
    assert r.output.count("\n") == 1 and r.output.startswith("fieldcount: error:")

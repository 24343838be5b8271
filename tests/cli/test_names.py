"""Shipped names and local paths never collide (the README's two commands in one clone)."""

from __future__ import annotations

import io

import pytest
from click.testing import CliRunner

from fieldcount.cli import cli
from fieldcount.cli._progress import frame_progress
from fieldcount.config import load_camera, looks_like_path, resource_path
from fieldcount.errors import ConfigError, ScenarioError
from fieldcount.sim import load_scenario, scenario_path


def test_a_folder_named_like_a_scenario_does_not_hide_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in ("demo", "calm", "sony_dsc_h90"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results").mkdir()
    assert scenario_path("demo") == resource_path("sim_logs", "demo.toml")
    assert load_scenario("calm").name == "calm"
    assert load_camera("sony_dsc_h90").width > 0


def test_a_file_named_like_a_scenario_is_ambiguous(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "calm").write_text(resource_path("sim_logs", "calm.toml").read_text())
    with pytest.raises(ScenarioError) as e:
        load_scenario("calm")
    assert "ambiguous" in str(e.value) and "./calm" in str(e.value)
    # the file is still reachable as a path
    assert load_scenario("./calm").name == "calm"


def test_paths_and_names_told_apart(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert looks_like_path("x.toml") and looks_like_path("a/b") and looks_like_path("./x")
    assert not looks_like_path("calm")
    with pytest.raises(ConfigError) as e:
        load_camera("no_such_camera")
    assert "sony_dsc_h90" in str(e.value)  # the shipped names are listed


def test_scenario_file_option(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, ["simulate", "calm", "--scenario-file", "x.toml", "--out", "o"])
    assert r.exit_code != 0 and "exactly one" in r.output
    r = CliRunner().invoke(cli, ["simulate", "--scenario-file", "missing", "--out", "o"])
    assert r.exit_code == 1 and "missing: no such file" in r.output


def test_readme_demo_twice_in_one_folder(tmp_path, monkeypatch):
    """`fieldcount demo` leaves ./demo; a second run, and the shipped scenario, still work."""
    monkeypatch.chdir(tmp_path)
    first = CliRunner().invoke(cli, ["demo", "--quiet"], catch_exceptions=False)
    assert first.exit_code == 0, first.output
    assert "counted" in first.output  # --quiet keeps the result lines
    second = CliRunner().invoke(cli, ["demo", "--quiet"], catch_exceptions=False)
    assert second.exit_code == 0, second.output
    assert "already simulated" in second.output
    assert load_scenario("demo").name == "demo"


def test_progress_lines_off_a_terminal():
    buf = io.StringIO()
    with frame_progress("process", False, stream=buf) as progress:
        assert progress is not None
        for k in range(1, 1001):
            progress(k, 1000)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 10 and lines[-1].startswith("process: 1000/1000 frames (100%)")
    with frame_progress("process", True) as progress:
        assert progress is None

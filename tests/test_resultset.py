"""The result-set contract and the health verdict of `fieldcount process`."""

from __future__ import annotations

import json

import pytest
from builders import process_args
from click.testing import CliRunner

from fieldcount.analysis.health import assess_health
from fieldcount.cli import cli
from fieldcount.errors import InputFileError
from fieldcount.pipeline import process_flight


def _args(out, meta, res, *extra):
    return process_args(out, meta, res, "--quiet", *extra)


def _sync_args(out, start: str) -> list[str]:
    """`fieldcount sync` on a simulated flight with the given video start."""
    args = process_args(out, {"video": {"start_utc": start}}, "unused")
    return ["sync", *args[1 : args.index("--out")]]


def test_existing_out_refused_then_replaced_whole(tiny_flight, tmp_path):
    out, meta = tiny_flight
    res = tmp_path / "r"
    res.mkdir()
    (res / "stale.gpkg").write_text("from an earlier run")
    r = CliRunner().invoke(cli, _args(out, meta, res))
    assert r.exit_code == 1 and "--overwrite" in r.output and r.output.count("\n") == 1
    assert (res / "stale.gpkg").exists()  # nothing touched
    r = CliRunner().invoke(cli, _args(out, meta, res, "--overwrite"))
    assert r.exit_code == 0, r.output
    assert not (res / "stale.gpkg").exists()  # nothing of the earlier run stays beside it
    s = json.loads((res / "summary.json").read_text())
    assert "stale.gpkg" not in s["outputs"] and s["health"]["verdict"] == "ok"
    assert s["time_overlap"]["share"] == 1.0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".r.")]


def test_failed_inputs_create_nothing(tiny_flight, tmp_path):
    out, meta = tiny_flight
    res = tmp_path / "new"
    r = CliRunner().invoke(
        cli, _args(out, meta, res)[:4] + [str(tmp_path / "none.tlog")] + _args(out, meta, res)[5:]
    )
    assert r.exit_code == 1 and not res.exists()


def test_unwritable_out_found_before_the_first_frame(tiny_flight, tmp_path):
    out, meta = tiny_flight
    (tmp_path / "file").write_text("x")
    seen = []
    with pytest.raises(InputFileError) as e:
        process_flight(
            out / "flight.mp4",
            out / "flight.tlog",
            out / "camera.toml",
            tmp_path / "file" / "r",
            video_start=meta["video"]["start_utc"],
            progress=lambda done, total: seen.append(done),
        )
    assert "cannot write" in str(e.value) and not seen


def test_health_verdicts():
    assert assess_health(10, 100, 500)["verdict"] == "ok"
    h = assess_health(0, 100, 0)
    assert h["verdict"] == "needs_look" and "the detector found nothing" in h["problems"][0]
    h = assess_health(10, 100, 500, missing_trees=40)
    assert "planting grid" in h["problems"][0]
    h = assess_health(10, 100, 500, height_filter_stood_aside=True)
    assert h["verdict"] == "needs_look" and "stand above the ground" in h["problems"][0]
    # the filter on, and a tenth of the trees with a height: most were never judged
    h = assess_health(264, 2428, 80000, trees_with_height=26)
    assert h["verdict"] == "needs_look" and "26 of the 264 trees" in h["problems"][0]
    for fine in (
        assess_health(153, 2428, 80000, trees_with_height=108),
        assess_health(846, 3861, 9000, trees_with_height=469),
        assess_health(12, 100, 500, trees_with_height=0),  # too few trees to judge the share
        assess_health(264, 2428, 80000),  # the filter off: nothing to say
    ):
        assert fine["verdict"] == "ok"
    (only,) = assess_health(0, 100, 0, height_filter_stood_aside=True)["problems"]
    assert only.startswith("no tree in")  # nothing counted: the filter's note would mislead


def test_strict_exit_status_on_an_empty_result(tiny_flight, tmp_path):
    """A run whose detector keeps nothing: exit 0 with a warning, 3 with --strict."""
    out, meta = tiny_flight
    preset = tmp_path / "nothing.toml"
    preset.write_text("[detection]\nmin_diameter_m = 40.0\nmax_diameter_m = 50.0\n")
    r = CliRunner().invoke(cli, _args(out, meta, tmp_path / "a", "--preset", str(preset)))
    assert r.exit_code == 0 and "0 trees" in r.output
    assert "warning: no tree in" in r.output
    r = CliRunner().invoke(
        cli, _args(out, meta, tmp_path / "b", "--preset", str(preset), "--strict")
    )
    assert r.exit_code == 3
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert s["health"]["verdict"] == "needs_look"


def test_sync_reports_the_overlap_and_refuses_none(tiny_flight):
    out, meta = tiny_flight
    r = CliRunner().invoke(cli, _sync_args(out, meta["video"]["start_utc"]))
    n = meta["video"]["frames"]
    assert r.exit_code == 0 and f"overlap: {n} of {n} frames have a pose (100%)" in r.output
    from fieldcount.timeutil import format_utc

    r = CliRunner().invoke(cli, _sync_args(out, format_utc(meta["video"]["start_unix_s"] - 3600)))
    assert r.exit_code == 1 and "no overlap at all" in r.output


def test_video_start_without_time_zone_is_said(tiny_flight):
    out, meta = tiny_flight
    r = CliRunner().invoke(cli, _sync_args(out, meta["video"]["start_utc"].rstrip("Z")))
    assert r.exit_code == 0 and "no time zone" in r.output and "taken as UTC" in r.output

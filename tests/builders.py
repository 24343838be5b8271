"""Builders shared by the tests (importable: pytest puts tests/ on the path)."""

from __future__ import annotations

import csv
from pathlib import Path

from fieldcount.sim import Scenario, load_scenario


def read_csv(path: str | Path) -> list[dict[str, str]]:
    """A CSV file as a list of rows (dicts of strings)."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def tiny_scenario(**changes) -> Scenario:
    """The demo scenario cut down to a few seconds of small video: fast, still every stage."""
    sc = load_scenario("demo")
    base = {
        "video": {"width": 480, "height": 270},
        "flight": {"max_video_s": 6.0, "video_lead_s": 0.0},
    }
    for key, value in changes.items():
        if isinstance(value, dict):
            base[key] = {**base.get(key, {}), **value}
        else:
            base[key] = value
    return sc.replace(**base)

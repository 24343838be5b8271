"""The benches' one way to process a simulated flight folder (``fieldcount simulate``'s output)."""

from __future__ import annotations

import json
from pathlib import Path

from fieldcount.config import Settings
from fieldcount.pipeline import FlightResult, process_flight


def process_simulated(folder: Path, out: Path, settings: Settings | None = None) -> FlightResult:
    """``process_flight`` on ``folder``'s video, log and camera at its true video start,
    into ``out`` (replaced)."""
    meta = json.loads((folder / "scenario.json").read_text())
    return process_flight(
        folder / "flight.mp4",
        folder / "flight.tlog",
        folder / "camera.toml",
        out,
        settings=settings,
        video_start=meta["video"]["start_utc"],
        overwrite=True,
    )

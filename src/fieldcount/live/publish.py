"""The live publisher: while flying, every ``publish_s``, the trees so far as ``trees.csv`` /
``trees.geojson`` and a ``summary.json`` with the count and the live status, and the count
(and the missing trees, once a planting grid is found) sent to the ground station."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from ..config import SurveyConfig
from ..export.tables import write_trees
from ..frames.processor import TrackedVideo
from ..outputs import write_json_atomic
from ..survey.grid import fit_lattice, lattice_places
from ..survey.trees import build_inventory

__all__ = ["MIN_TREES_FOR_GRID", "Count", "Publisher"]

# the live count of missing trees needs this many trees to fit a planting grid to
MIN_TREES_FOR_GRID = 8


class CountLink(Protocol):
    """Where the count goes: the ground station's link."""

    def send_named_int(self, name: str, value: int) -> None:
        """Send a NAMED_VALUE_INT to the ground station."""
        ...


@dataclass(frozen=True)
class Count:
    """What one publication found: the trees so far and, with a planting grid, the missing."""

    trees: int
    missing: int | None


class Publisher:
    """Publishes a live run's trees into ``out`` and its count on ``link`` (see module doc)."""

    def __init__(self, out: Path, link: CountLink, survey: SurveyConfig) -> None:
        self.out, self.link, self.survey = out, link, survey
        self.missing: int | None = None  # the latest count of missing trees, once known

    def status_only(self, status: dict) -> None:
        """Before the first geotagged frame: the live status alone."""
        write_json_atomic(self.out / "summary.json", {"live": status}, indent=2, default=str)

    def publish(
        self, tv: TrackedVideo, status: Callable[[Count], dict], grid: bool = True
    ) -> Count:
        """The trees of ``tv`` now; ``status(count)`` gives the live status to write beside
        them; ``grid``: look for the missing trees too (not at the very end, where the
        post-flight analytics do)."""
        inv = build_inventory(tv, self.survey)
        write_trees(inv, self.out)
        if grid and inv.count >= MIN_TREES_FOR_GRID:
            lat = fit_lattice(inv.xy_enu)
            if lat.found:
                self.missing = len(lattice_places(lat, inv.xy_enu)[0])
        count = Count(inv.count, self.missing)
        self.link.send_named_int("TREES", inv.count)
        if self.missing is not None:
            self.link.send_named_int("MISSING", self.missing)
        write_json_atomic(
            self.out / "summary.json",
            {"counts": {"trees": inv.count}, "live": status(count)},
            indent=2,
            default=str,
        )
        return count

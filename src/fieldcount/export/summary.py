"""``summary.json``: a run's sections as one typed record, filled stage by stage (the run's
facts by ``pipeline.finish_flight``, the analytics and the health verdict by
``export.results.write_results``, the callers' own sections by live and batch) and written
once. The sections themselves are JSON objects (their keys: docs/processing.md)."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputFileError
from ..inputs import read_result_json
from ..outputs import write_json_atomic

__all__ = ["RunSummary", "read_summary"]


@dataclass
class RunSummary:
    """The sections of ``summary.json`` in the order they are written; ``extra`` holds the
    callers' sections (``live``, ``batch``) and any section this version does not know (a
    folder from another version keeps it)."""

    fieldcount_version: str = ""
    counts: dict[str, Any] = field(default_factory=dict)
    tracking: dict[str, Any] = field(default_factory=dict)
    area_covered_ha: float = 0.0
    inputs: dict[str, Any] = field(default_factory=dict)
    sync: dict[str, Any] = field(default_factory=dict)
    frames: dict[str, Any] = field(default_factory=dict)
    telemetry: dict[str, Any] = field(default_factory=dict)
    outputs: list[str] = field(default_factory=list)
    output_notes: list[str] = field(default_factory=list)
    survey: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    camera: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, Any] = field(default_factory=dict)
    time_overlap: dict[str, Any] | None = None
    analytics: dict[str, Any] | None = None
    health: dict[str, Any] | None = None
    settings_report: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object (sections in order, absent ones left out, ``extra`` last)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name == "extra":
                continue
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = v
        out.update(self.extra)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSummary:
        """A summary from its JSON object (sections it lacks keep their defaults)."""
        names = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        known = {k: v for k, v in data.items() if k in names}
        return cls(**known, extra={k: v for k, v in data.items() if k not in names})

    def normalised(self) -> RunSummary:
        """The summary as it reads back from its file (tuples as lists, numpy numbers as
        numbers or text): what a later ``fieldcount report`` sees, so both agree."""
        return RunSummary.from_dict(json.loads(json.dumps(self.to_dict(), default=str)))

    def write(self, path: Path) -> None:
        """``summary.json`` at ``path`` (atomically)."""
        write_json_atomic(path, self.to_dict(), indent=2, default=str)


def read_summary(path: Path) -> RunSummary:
    """A results folder's ``summary.json``; a one-line error names a missing or broken file."""
    data = read_result_json(path, "JSON")
    if not isinstance(data, dict):
        raise InputFileError(f"{path}: expected a JSON object")
    return RunSummary.from_dict(data)

"""The live journal: ``observations.csv`` (one row per tracked detection, the rows of the
post-flight ``tracks.csv``) and ``frames.csv`` (one row per frame received: its host time, its
vehicle time, what became of it), append-only and flushed as they grow, so a crash loses
nothing written."""

from __future__ import annotations

import csv
from pathlib import Path
from types import TracebackType
from typing import IO

from ..export.tables import TRACK_COLUMNS, track_row
from ..frames.processor import FrameResult
from ..geo.frames import LocalFrame
from ..timeutil import format_utc

__all__ = ["FRAME_COLUMNS", "Journal"]

FRAME_COLUMNS = ["frame", "t_host", "time_utc", "status", "detections"]


class Journal:
    """The two append-only tables of a live run in ``out`` (a context manager: opened on
    entry, closed on exit). A folder that holds them from an interrupted run is continued."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self._obs: IO[str] | None = None
        self._frm: IO[str] | None = None
        self.local_frame: LocalFrame | None = None  # the geotags' frame, from the first pose

    def __enter__(self) -> Journal:
        self._obs = open(self.out / "observations.csv", "a", newline="")  # noqa: SIM115
        self._frm = open(self.out / "frames.csv", "a", newline="")  # noqa: SIM115
        self._obs_w, self._frm_w = csv.writer(self._obs), csv.writer(self._frm)
        if self._obs.tell() == 0:
            self._obs_w.writerow(TRACK_COLUMNS)
        if self._frm.tell() == 0:
            self._frm_w.writerow(FRAME_COLUMNS)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for f in (self._obs, self._frm):
            if f is not None:
                f.close()
        self._obs = self._frm = None

    def frame_done(self, result: FrameResult) -> None:
        """A ``FrameObserver``: the frame's observations, as the processor made them (a track
        is its own tree until the survey); needs ``local_frame``."""
        n = len(result.track_id)
        if n == 0 or self.local_frame is None:
            return
        p, d = result.pose, result.detections
        lat, lon, _ = self.local_frame.to_geodetic(result.ground_enu)
        ts = format_utc(p.t_utc)
        for i in range(n):
            tid = int(result.track_id[i])
            self._obs_w.writerow(
                track_row(
                    p.frame, ts, tid, tid, d.uv[i], lat[i], lon[i], d.partial[i], d.diameter_m[i]
                )
            )

    def frame(self, k: int, t_host: float, t_vehicle: float | None, status: str, n: int) -> None:
        """Frame ``k``: received at ``t_host`` (host clock), ``t_vehicle`` UTC (None: unknown),
        ``status`` ('ok' or why it was skipped) and its ``n`` detections."""
        self._frm_w.writerow(
            [k, f"{t_host:.3f}", format_utc(t_vehicle) if t_vehicle else "", status, n]
        )

    def flush(self) -> None:
        """Flush both tables to the disk."""
        for f in (self._obs, self._frm):
            if f is not None:
                f.flush()

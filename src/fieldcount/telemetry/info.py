"""What a pilot checks in a log before processing it (``fieldcount info LOG``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..timeutil import format_utc
from .reader import read_log
from .trajectory import Trajectory

__all__ = ["LogInfo", "log_info", "summarise"]

FIX_NAMES = {
    0: "no GPS",
    1: "no fix",
    2: "2D",
    3: "3D",
    4: "DGPS",
    5: "RTK float",
    6: "RTK fixed",
    7: "static",
    8: "PPP",
}


@dataclass(frozen=True)
class LogInfo:
    """What ``fieldcount info`` says of a log: kind, system, time span, rates and problems."""

    path: str
    kind: str
    sysid: int | None
    start_utc: str
    end_utc: str
    duration_s: float
    home: dict[str, float]
    height_range_m: tuple[float, float]
    rates_hz: dict[str, float]
    messages: dict[str, int]
    clock_method: str
    boot_segments: int
    link_latency_median_s: float | None
    gnss_fix: dict[str, int]
    h_acc_median_m: float | None
    satellites_median: float | None
    camera_events: int
    gimbal: bool
    ready_for_geotagging: bool
    problems: tuple[str, ...]
    warnings: tuple[str, ...]
    skipped: dict[str, int]

    def to_dict(self) -> dict:
        """The facts as JSON-ready values (``fieldcount info --json``)."""
        return asdict(self)


def _rate(t: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float((len(t) - 1) / (t[-1] - t[0])) if t[-1] > t[0] else 0.0


def summarise(tr: Trajectory) -> LogInfo:
    """The facts and problems of a trajectory (rates too low, gaps, no GNSS fix, no events)."""
    problems = []
    rates = {"position": _rate(tr.t_pos), "attitude": _rate(tr.t_att), "gnss": _rate(tr.t_gnss)}
    if rates["position"] < 4:
        problems.append(f"position at {rates['position']:.1f} Hz (want >= 5 Hz for video)")
    if rates["attitude"] < 10:
        problems.append(f"attitude at {rates['attitude']:.1f} Hz (want >= 10 Hz for video)")
    if tr.clock.method == "receive_time":
        problems.append("no SYSTEM_TIME with UTC: the sync has the radio link's latency in it")
    fix = {}
    for f in np.unique(tr.fix_type):
        fix[FIX_NAMES.get(int(f), str(int(f)))] = int((tr.fix_type == f).sum())
    if len(tr.fix_type) and np.all(tr.fix_type < 3):
        problems.append("no 3D GNSS fix")
    h_acc = float(np.nanmedian(tr.h_acc_m)) if np.isfinite(tr.h_acc_m).any() else None
    sats = float(np.nanmedian(tr.satellites)) if np.isfinite(tr.satellites).any() else None
    t0 = float(min(tr.t_pos[0], tr.t_att[0]))
    t1 = float(max(tr.t_pos[-1], tr.t_att[-1]))
    lat, lon, alt = tr.home
    return LogInfo(
        path=tr.source,
        kind=tr.kind,
        sysid=tr.sysid,
        start_utc=format_utc(t0),
        end_utc=format_utc(t1),
        duration_s=t1 - t0,
        home={"lat": lat, "lon": lon, "alt_amsl_m": alt},
        height_range_m=(float(np.min(tr.height_m)), float(np.max(tr.height_m))),
        rates_hz=rates,
        messages=dict(tr.message_counts),
        clock_method=tr.clock.method,
        boot_segments=tr.clock.segments,
        link_latency_median_s=tr.clock.latency_median_s,
        gnss_fix=fix,
        h_acc_median_m=h_acc,
        satellites_median=sats,
        camera_events=int(len(tr.t_events)),
        gimbal=bool(len(tr.t_gimbal)),
        ready_for_geotagging=not problems,
        problems=tuple(problems),
        warnings=tr.warnings,
        skipped=dict(tr.skipped),
    )


def log_info(path: str, sysid: int | None = None) -> LogInfo:
    """``summarise`` of the log at ``path``."""
    return summarise(read_log(path, sysid=sysid))

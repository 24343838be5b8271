"""One entry point for every log format: sniff the file, call the right reader."""

from __future__ import annotations

from pathlib import Path

from ..errors import TelemetryError
from ..inputs import read_input_bytes
from .trajectory import Trajectory

__all__ = ["detect_log_kind", "read_log"]

_ULOG_MAGIC = b"ULog\x01\x12\x35"


def detect_log_kind(path: str | Path) -> str:
    """'tlog', 'dataflash' or 'ulog' from the first bytes (the extension is only a hint)."""
    p = Path(path)
    head = read_input_bytes(p, "a flight log", limit=64)
    if not head:
        raise TelemetryError(f"{p}: empty file, expected a flight log (.tlog, .bin, .ulg)")
    if head.startswith(_ULOG_MAGIC):
        return "ulog"
    if head[:2] == b"\xa3\x95":  # DataFlash binary record header
        return "dataflash"
    if len(head) >= 9 and head[8] in (0xFD, 0xFE):
        return "tlog"
    if head.lstrip().startswith((b"FMT,", b"PARM,")):
        return "dataflash"  # DataFlash text (.log)
    raise TelemetryError(
        f"{p}: not a flight log: expected a MAVLink .tlog, an ArduPilot DataFlash .bin/.log or a "
        f"PX4 .ulg (first bytes {head[:8].hex()})"
    )


def read_log(path: str | Path, *, sysid: int | None = None) -> Trajectory:
    """Read any supported flight log (.tlog, DataFlash .bin, ULog .ulg: told by its content)
    into a Trajectory on the vehicle's UTC clock; ``sysid`` picks the vehicle of a log with
    several.

    Example:
        >>> traj = read_log("flight.tlog")  # doctest: +SKIP
        >>> traj.kind, traj.poses_at(traj.t_pos[:1]).valid  # doctest: +SKIP
        ('tlog', array([ True]))
    """
    kind = detect_log_kind(path)
    if kind == "tlog":
        from .tlog import read_tlog

        return read_tlog(path, sysid=sysid)
    if kind == "dataflash":
        from .dataflash import read_dataflash

        return read_dataflash(path)
    from .ulog import read_ulog

    return read_ulog(path)

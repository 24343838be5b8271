"""Vehicle boot time to UTC (DESIGN: Time).

The vehicle clock runs from boot; SYSTEM_TIME pairs it with UTC (``time_unix_usec`` is 0 until
the first GNSS fix). Each boot segment gets one offset ``utc = boot + offset``, the robust median
of the pairs. DataFlash logs carry GPS week and milliseconds, turned into UTC with the leap
seconds in force at that date. Without either, the receive times of a .tlog give an offset by
the minimum-latency method (the fastest packet bounds the latency), with a warning.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "BootClock",
    "robust_offset",
    "split_boots",
    "gps_to_utc",
    "leap_seconds_at",
    "min_latency_offset",
    "GPS_EPOCH_UNIX_S",
]

GPS_EPOCH_UNIX_S = 315964800.0  # 1980-01-06T00:00:00Z
# the UTC dates from which GPS - UTC grew by one second (IERS Bulletin C); 18 s since 2017
_LEAP_DATES = [
    (1981, 7), (1982, 7), (1983, 7), (1985, 7), (1988, 1), (1990, 1), (1991, 1), (1992, 7),
    (1993, 7), (1994, 7), (1996, 1), (1997, 7), (1999, 1), (2006, 1), (2009, 1), (2012, 7),
    (2015, 7), (2017, 1),
]  # fmt: skip
_LEAPS = [(datetime(y, m, 1, tzinfo=UTC).timestamp(), n) for n, (y, m) in enumerate(_LEAP_DATES, 1)]


def leap_seconds_at(gps_seconds_since_epoch: float) -> int:
    """GPS - UTC in seconds at a GPS time (seconds since the GPS epoch)."""
    unix_gps = GPS_EPOCH_UNIX_S + gps_seconds_since_epoch
    n = 0
    for start, leaps in _LEAPS:
        if unix_gps - leaps >= start:
            n = leaps
    return n


def gps_to_utc(week: ArrayLike, ms: ArrayLike) -> np.ndarray:
    """GPS week and milliseconds of week to Unix seconds UTC (vectorised)."""
    gps_s = np.asarray(week, float) * 604800.0 + np.asarray(ms, float) / 1000.0
    leaps = np.array([leap_seconds_at(g) for g in np.atleast_1d(gps_s)], float)
    return GPS_EPOCH_UNIX_S + gps_s - leaps.reshape(np.shape(gps_s))


@dataclass(frozen=True)
class BootClock:
    """One boot segment's mapping ``t_utc = t_boot_s + offset_s``.

    ``method`` is 'system_time', 'gps' or 'receive_time'; ``residual_s`` the robust spread of
    the pairs; ``pairs`` how many were used (after outliers).
    """

    offset_s: float
    method: str
    residual_s: float
    pairs: int

    def to_utc(self, t_boot_s: ArrayLike) -> np.ndarray:
        """Boot seconds (M,) to UTC seconds, by the fitted offset of their boot segment."""
        return np.asarray(t_boot_s, float) + self.offset_s


def robust_offset(t_boot_s: np.ndarray, t_utc_s: np.ndarray) -> tuple[float, float, int] | None:
    """Median of ``utc - boot`` over valid pairs, after rejecting outliers (5 MAD, at least
    50 ms from the median). None when no pair is valid (UTC 0 before GNSS lock)."""
    t_boot_s, t_utc_s = np.asarray(t_boot_s, float), np.asarray(t_utc_s, float)
    ok = (t_utc_s > 946684800.0) & np.isfinite(t_boot_s)  # after 2000-01-01: a real UTC
    if not ok.any():
        return None
    d = t_utc_s[ok] - t_boot_s[ok]
    med = float(np.median(d))
    mad = float(np.median(np.abs(d - med)))
    keep = np.abs(d - med) <= max(5.0 * 1.4826 * mad, 0.05)
    d = d[keep]
    med = float(np.median(d))
    spread = float(1.4826 * np.median(np.abs(d - med))) if len(d) > 1 else 0.0
    return med, spread, int(len(d))


def split_boots(t_boot_s: np.ndarray, min_back_s: float = 1.0) -> np.ndarray:
    """Boot segment index per sample (in arrival order): a clock that goes back by more than
    ``min_back_s`` is an autopilot reboot and starts a new segment."""
    t = np.asarray(t_boot_s, float)
    if len(t) == 0:
        return np.zeros(0, int)
    seg = np.empty(len(t), int)
    current, peak = 0, t[0]
    for i, v in enumerate(t.tolist()):
        if v < peak - min_back_s:  # the clock went back: a new boot
            current += 1
            peak = v
        peak = max(peak, v)
        seg[i] = current
    return seg


def min_latency_offset(t_boot_s: np.ndarray, t_rx_utc_s: np.ndarray) -> tuple[float, float, float]:
    """Offset from receive times: the packets that arrived fastest bound the latency.

    Returns (offset_s, median_latency_s, p99_latency_s), latencies above that minimum. The
    offset is the 1st percentile of ``rx - boot`` (robust to a single timestamp glitch), so it
    still contains the link's minimum latency: that part cannot be known from the log.
    """
    d = np.asarray(t_rx_utc_s, float) - np.asarray(t_boot_s, float)
    off = float(np.percentile(d, 1.0))
    lag = d - off
    return off, float(np.median(lag)), float(np.percentile(lag, 99))

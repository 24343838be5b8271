from datetime import UTC, datetime

import numpy as np
import pytest

from fieldcount.telemetry.clock import (
    gps_to_utc,
    leap_seconds_at,
    min_latency_offset,
    robust_offset,
    split_boots,
)


def test_robust_offset_ignores_zeros_and_outliers():
    boot = np.arange(100.0)
    utc = boot + 1.7e9 + np.random.default_rng(0).normal(0, 0.002, 100)
    utc[:10] = 0.0  # before GNSS lock
    utc[50] += 30.0  # a glitch
    off, spread, n = robust_offset(boot, utc)
    assert off == pytest.approx(1.7e9, abs=0.002)
    assert n == 89 and spread < 0.005
    assert robust_offset(boot, np.zeros(100)) is None


def test_split_boots_on_a_clock_going_back():
    t = np.array([5.0, 6.0, 7.0, 6.99, 8.0, 0.1, 0.2, 1.0, 0.5, 2.5, 0.05])
    # a small step back (scheduler jitter) is not a reboot; a second reboot is
    assert split_boots(t).tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 2]


def test_gps_time_with_leap_seconds():
    # GPS week 1973, 6448000 ms: 2017-10-29T01:47:28 GPS = 01:47:10 UTC (18 leap seconds)
    t = float(gps_to_utc(1973, 6448000))
    assert datetime.fromtimestamp(t, UTC) == datetime(2017, 10, 29, 1, 47, 10, tzinfo=UTC)
    assert leap_seconds_at(0) == 0
    # 2016-06-01 (GPS week 1899): 17 leap seconds
    assert leap_seconds_at(1899 * 604800.0) == 17
    assert leap_seconds_at(2400 * 604800.0) == 18


def test_min_latency_offset():
    rng = np.random.default_rng(1)
    boot = np.sort(rng.uniform(0, 100, 2000))
    rx = boot + 1e9 + 0.25 + rng.exponential(0.2, 2000)
    off, med, p99 = min_latency_offset(boot, rx)
    assert 1e9 + 0.25 <= off < 1e9 + 0.26
    assert 0.1 < med < 0.2 and p99 > med

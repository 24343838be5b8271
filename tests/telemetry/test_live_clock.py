"""The host-vehicle clock estimate of live mode."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fieldcount.telemetry.live import LiveClock

UTC0 = 1_777_600_000.0  # the vehicle's UTC at boot


@given(offset=st.floats(-1e6, 1e6), lat_min=st.floats(0.0, 0.5), seed=st.integers(0, 1000))
def test_min_latency_recovers_offset_plus_link_latency(offset, lat_min, seed):
    import numpy as np

    rng = np.random.default_rng(seed)
    c = LiveClock(window_s=30.0)
    c.add_system_time(1000, int((UTC0 + 1.0) * 1e6))
    for i in range(200):
        boot_ms = 1000 + i * 100
        lat = lat_min + rng.exponential(0.3)
        c.add_message(UTC0 + boot_ms / 1000 + offset + lat, boot_ms)
    est = c.host_minus_vehicle_s
    assert est == pytest.approx(offset + lat_min, abs=0.05 + 1e-9 * abs(offset))
    assert c.method == "min_latency"


def test_timesync_wins_and_reboot_resets():
    c = LiveClock()
    assert c.host_minus_vehicle_s is None and c.vehicle_now() is None
    c.add_system_time(10_000, int((UTC0 + 10.0) * 1e6))
    c.add_message(UTC0 + 12.0 + 5.0 + 0.4, 12_000)  # host = vehicle + 5 s, 0.4 s late
    assert c.host_minus_vehicle_s == pytest.approx(5.4)
    # a round trip of 20 ms around the vehicle's boot time 12.5 s
    c.add_timesync(UTC0 + 12.5 + 5.0 - 0.01, UTC0 + 12.5 + 5.0 + 0.01, 12.5)
    assert c.method == "timesync" and c.host_minus_vehicle_s == pytest.approx(5.0, abs=1e-3)
    assert c.vehicle_now(UTC0 + 18.0) == pytest.approx(UTC0 + 12.0 + 0.6)
    c.reset_boot()
    assert c.host_minus_vehicle_s is None and c.vehicle_utc(1000) is None

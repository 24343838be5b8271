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


def test_boot_tracker_reboot_after_silence_and_twin_vehicles():
    from fieldcount.telemetry.live import BootTracker

    b = BootTracker()
    # our vehicle, booted 100 s before t = 1000
    assert all(
        b.classify(1000 + k * 0.1, int((100 + k * 0.1) * 1000)) == "current" for k in range(50)
    )
    # a second vehicle with our system id, booted 20 s ago, speaking at the same time: other
    for k in range(20):
        t = 1005 + k * 0.1
        assert b.classify(t, int((20 + k * 0.1) * 1000)) == "other"
        assert b.classify(t + 0.05, int((105 + k * 0.1 + 0.05) * 1000)) == "current"
    # a real reboot: our clock goes silent, the new one speaks on
    verdicts = [b.classify(1010 + k * 0.1, int((1 + k * 0.1) * 1000)) for k in range(30)]
    assert "reboot" in verdicts and verdicts.count("reboot") == 1
    assert verdicts[-1] == "current"


def test_udp_port_in_use_is_said():
    import socket

    from fieldcount.telemetry.live import udp_port_in_use

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink binds
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    try:
        msg = udp_port_in_use(f"udpin:127.0.0.1:{port}")
        assert msg is not None and f"UDP port {port} is in use" in msg
    finally:
        s.close()
    assert udp_port_in_use(f"udpin:127.0.0.1:{port}") is None
    assert udp_port_in_use("tcp:127.0.0.1:5760") is None


def test_the_port_probe_left_in_a_forked_child_does_not_refuse_the_link(monkeypatch):
    """A subprocess forked by another thread while the probe is open keeps a copy of it until
    it execs (seen in CI: the live link's bind refused, "address in use"). The copy, made here
    with os.dup, must not stop the listener from binding as pymavlink does."""
    import os
    import socket

    from fieldcount.telemetry.live import udp_port_in_use

    real = socket.socket
    copies: list[int] = []

    class ForkedCopy(real):
        def close(self):
            if self.fileno() >= 0:
                copies.append(os.dup(self.fileno()))
            super().close()

    with real(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(socket, "socket", ForkedCopy)
    assert udp_port_in_use(f"udpin:127.0.0.1:{port}") is None
    monkeypatch.setattr(socket, "socket", real)
    assert copies, "the probe was not made through socket.socket"
    listener = real(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink binds
        listener.bind(("127.0.0.1", port))
    finally:
        listener.close()
        for fd in copies:
            os.close(fd)

"""Free loopback ports for the tests that talk over UDP or TCP (importable: tests/ is on the path).

A port that the system hands out for ``bind(0)`` comes from its ephemeral range, and so can be
handed out again, after it is closed, to any socket that sends without binding (a test's replay,
ffmpeg's UDP output): the receiver that binds it next then fails with "address in use" (seen in
CI). These ports are drawn below the ephemeral range instead, where no such socket is put.
"""

from __future__ import annotations

import random
import socket
from pathlib import Path

EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
# Linux's default first ephemeral port, for systems without the file above.
DEFAULT_EPHEMERAL_LOW = 32768
# Well above the registered services most often installed (databases, web servers).
LOWEST_PORT = 20000
# Enough tries to find a free port in a range of thousands of mostly free ones.
MAX_TRIES = 200


def _ephemeral_low() -> int:
    try:
        return int(EPHEMERAL_RANGE_FILE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return DEFAULT_EPHEMERAL_LOW


def free_ports(n: int, kind: int = socket.SOCK_DGRAM) -> list[int]:
    """``n`` different free loopback ports of socket type ``kind``, below the ephemeral range.

    They are held open together while they are chosen, so the ``n`` differ."""
    high = _ephemeral_low() - 1
    if high <= LOWEST_PORT:
        raise RuntimeError(f"the ephemeral range starts at {high + 1}: no room below it")
    rng = random.Random()
    held: list[socket.socket] = []
    try:
        for _ in range(MAX_TRIES):
            if len(held) == n:
                break
            s = socket.socket(socket.AF_INET, kind)
            try:
                s.bind(("127.0.0.1", rng.randint(LOWEST_PORT, high)))
            except OSError:
                s.close()
                continue
            held.append(s)
        if len(held) < n:
            raise RuntimeError(f"no {n} free ports in {LOWEST_PORT}-{high} after {MAX_TRIES} tries")
        return [s.getsockname()[1] for s in held]
    finally:
        for s in held:
            s.close()


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """One free loopback port of socket type ``kind``, below the ephemeral range."""
    return free_ports(1, kind)[0]

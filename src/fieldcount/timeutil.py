"""UTC times at the edges: ISO 8601 text to and from Unix seconds (DESIGN: Time); the host
clock of the live parts, real or manual."""

from __future__ import annotations

import queue
import time
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Protocol, TypeVar

from .errors import ConfigError

__all__ = [
    "SYSTEM_CLOCK",
    "Clock",
    "ManualClock",
    "SystemClock",
    "format_utc",
    "has_time_zone",
    "parse_utc",
]

T = TypeVar("T")


def parse_utc(text: str, *, what: str = "time") -> float:
    """ISO 8601 UTC ('2026-05-01T10:00:40.000Z') to Unix seconds; naive times are UTC."""
    try:
        t = datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    except (ValueError, AttributeError):
        raise ConfigError(
            f"{what}: expected an ISO 8601 UTC time like 2026-05-01T10:00:40.000Z, got {text!r}"
        ) from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    return t.timestamp()


def has_time_zone(text: str) -> bool:
    """True when an ISO 8601 time names its zone (``Z`` or an offset such as ``+02:00``)."""
    try:
        return datetime.fromisoformat(text.strip().replace("Z", "+00:00")).tzinfo is not None
    except (ValueError, AttributeError):
        return False


def format_utc(t_utc: float) -> str:
    """Unix seconds to ISO 8601 UTC with microseconds and a Z."""
    return datetime.fromtimestamp(t_utc, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class Clock(Protocol):
    """The host's clock as the live parts see it (Unix seconds): the system clock in service,
    a ``ManualClock`` in tests, so that live runs can be replayed without waiting."""

    def now(self) -> float:
        """Host time, Unix seconds."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass."""
        ...

    def get(self, q: queue.Queue[T], timeout_s: float) -> T:
        """The next item of ``q``, waiting up to ``timeout_s``; ``queue.Empty`` after that."""
        ...


class SystemClock:
    """The real clock: ``time.time``, ``time.sleep`` and a blocking ``Queue.get``."""

    def now(self) -> float:
        """The time (Unix s)."""
        return time.time()

    def sleep(self, seconds: float) -> None:
        """Sleep."""
        time.sleep(max(seconds, 0.0))

    def get(self, q: queue.Queue[T], timeout_s: float) -> T:
        """The next item of ``q``, waiting up to ``timeout_s``."""
        return q.get(timeout=timeout_s)


SYSTEM_CLOCK = SystemClock()


class ManualClock:
    """A clock that moves only when slept on, calling each ``on_advance`` callback with the new
    time: a whole live run in one thread, as fast as the work allows and the same every time
    (the callbacks deliver the telemetry and the frames that are due).

    Example:
        >>> c = ManualClock(100.0)
        >>> seen = []
        >>> c.on_advance(seen.append)
        >>> c.sleep(0.5); c.now(), seen
        (100.5, [100.5])
    """

    # the step a blocked ``get`` advances by while it waits for an item
    GET_STEP_S = 0.01

    def __init__(self, t0: float = 0.0) -> None:
        self.t = float(t0)
        self._callbacks: list[Callable[[float], None]] = []

    def on_advance(self, callback: Callable[[float], None]) -> None:
        """Call ``callback(now)`` whenever the clock moves."""
        self._callbacks.append(callback)

    def now(self) -> float:
        """The clock's time (Unix s)."""
        return self.t

    def sleep(self, seconds: float) -> None:
        """Move the clock on and call the callbacks."""
        self.t += max(seconds, 0.0)
        for cb in self._callbacks:
            cb(self.t)

    def get(self, q: queue.Queue[T], timeout_s: float) -> T:
        """The next item of ``q``, moving the clock on in small steps while it waits."""
        end = self.t + timeout_s
        while True:
            try:
                return q.get_nowait()
            except queue.Empty:
                if self.t >= end:
                    raise
                self.sleep(min(self.GET_STEP_S, end - self.t))

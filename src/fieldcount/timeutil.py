"""UTC times at the edges: ISO 8601 text to and from Unix seconds (DESIGN: Time)."""

from __future__ import annotations

from datetime import UTC, datetime

from .errors import ConfigError

__all__ = ["parse_utc", "format_utc", "has_time_zone"]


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

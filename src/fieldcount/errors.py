"""The one exception tree of fieldcount.

Every error that bad input can cause is a :class:`FieldcountError` and also the builtin that
fits (``ValueError`` for bad content, ``OSError`` for files that cannot be opened), so callers
can catch either. Messages are one line that names the file, the place in it and what was
expected; the CLI prints them as they are. Never match on the text: match on the class.
"""

from __future__ import annotations

__all__ = [
    "FieldcountError",
    "ConfigError",
    "ScenarioError",
    "InputFileError",
    "TelemetryError",
    "VideoError",
    "SyncError",
    "GeometryError",
    "EvaluationError",
    "ModelError",
    "ServiceError",
]


class FieldcountError(Exception):
    """Root of every error fieldcount raises on purpose."""


class ConfigError(FieldcountError, ValueError):
    """A settings file or value is wrong: unknown key, wrong type, out of range."""


class ScenarioError(ConfigError):
    """A simulator scenario is wrong (a ConfigError about a scenario file)."""


class InputFileError(FieldcountError, OSError):
    """An input file is missing, unreadable, or of the wrong kind."""


class TelemetryError(FieldcountError, ValueError):
    """A telemetry log or stream is unusable: corrupt, truncated, missing messages."""


class VideoError(FieldcountError, ValueError):
    """A video cannot be decoded or has no usable frames."""


class SyncError(FieldcountError, ValueError):
    """Video and telemetry cannot be put on one clock with enough confidence."""


class GeometryError(FieldcountError, ValueError):
    """A geometric request has no answer (a ray that never meets the ground, say)."""


class EvaluationError(FieldcountError, ValueError):
    """Results or truth for scoring are missing or malformed."""


class ModelError(InputFileError):
    """A detector model file is missing, damaged or of another format."""


class ServiceError(FieldcountError, OSError):
    """A service cannot start: a port in use, an address that cannot be bound."""

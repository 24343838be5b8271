"""Live: a session that processes MAVLink telemetry and a camera stream as they arrive, with a
journal, a status page and the post-flight outputs at the end."""

from .session import LiveOptions, LiveSession, run_live
from .status import StatusServer

__all__ = ["LiveOptions", "LiveSession", "StatusServer", "run_live"]

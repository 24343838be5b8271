"""Opening input files with one-line errors that name the file (DESIGN: Errors)."""

from __future__ import annotations

from pathlib import Path

from .errors import InputFileError

__all__ = ["read_input_bytes"]


def read_input_bytes(path: str | Path, expected: str, limit: int | None = None) -> bytes:
    """The file's bytes (the first ``limit`` only, if given); a missing file, a folder or an
    unreadable file is an InputFileError naming the file and what was ``expected``."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            return fh.read() if limit is None else fh.read(limit)
    except FileNotFoundError:
        raise InputFileError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise InputFileError(f"{p}: is a directory, expected {expected}") from None
    except OSError as exc:
        raise InputFileError(f"{p}: cannot read ({exc.strerror})") from None

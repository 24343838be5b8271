"""Opening input files with one-line errors that name the file (DESIGN: Errors)."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np

from .errors import EvaluationError, InputFileError

__all__ = ["read_input_bytes", "read_result_json", "read_table"]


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


_DECIMAL_COMMA = re.compile(r"[-+]?\d+,\d+")
CSV_DELIMITERS = ",;\t"  # what a spreadsheet saves a CSV with (";" where "," is the decimal)


def read_table(path: Path, required: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Read a CSV file into columns (as strings); names the file and a missing column.

    A UTF-8 byte-order mark is dropped and the delimiter (comma, semicolon, tab) is sniffed
    from the header, so a ``trees.csv`` saved again by a spreadsheet still reads; a row with
    fewer or more fields than the header is an error naming its line."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            head = fh.readline()
            delim = max(CSV_DELIMITERS, key=head.count) if head else ","
            fh.seek(0)
            reader = csv.reader(fh, delimiter=delim)
            header = [h.strip() for h in next(reader, [])]
            missing = [c for c in required if c not in header]
            if missing:
                raise EvaluationError(
                    f"{path}: line 1: missing column '{missing[0]}' "
                    f"(expected {', '.join(required)})"
                )
            cols: dict[str, list[str]] = {c: [] for c in header}
            for row in reader:
                if not row:  # a blank line
                    continue
                if len(row) != len(header):
                    raise EvaluationError(
                        f"{path}: line {reader.line_num}: {len(row)} fields, expected "
                        f"{len(header)} ({delim!r}-separated like the header)"
                    )
                for c, v in zip(header, row, strict=True):
                    v = v.strip()
                    if delim == ";" and _DECIMAL_COMMA.fullmatch(v):
                        v = v.replace(",", ".")  # a spreadsheet's decimal comma
                    cols[c].append(v)
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a folder, expected a CSV file") from None
    except (UnicodeDecodeError, csv.Error):
        raise EvaluationError(f"{path}: not a text CSV file") from None
    return {c: np.asarray(v, dtype=object) for c, v in cols.items()}


def read_result_json(path: Path, what: str = "JSON") -> object:
    """A JSON file of a results folder (``what``: the kind, for the error); a missing, folder
    or broken file is one ``InputFileError`` line naming it."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputFileError(f"{path}: not found (is this a fieldcount results folder?)") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a folder, expected a {what} file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: not valid {what} ({exc})") from None

"""Column tables: a frozen dataclass whose array fields are the columns of one table, all of
the same length along their first axis (rows), with ``take`` and ``concat`` instead of
hand-written slicing. The joints between stages that carry one row per thing (a frame's
detections, a run's observations) are column tables.

Example:
    >>> from dataclasses import dataclass
    >>> import numpy as np
    >>> @dataclass(frozen=True)
    ... class Points(ColumnTable):
    ...     xy: np.ndarray  # (N, 2) m
    ...     label: float = 0.0  # not an array: carried along, not sliced
    >>> p = Points(np.array([[0.0, 1.0], [2.0, 3.0]]), 7.0)
    >>> len(p.take(np.array([True, False]))), Points.concat([p, p]).xy.shape
    (1, (4, 2))
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, Self

import numpy as np

__all__ = ["ColumnTable"]


class ColumnTable:
    """Base of the column tables (see module doc). Fields holding an ``np.ndarray`` are columns;
    ``None`` is an absent optional column (it stays absent, also in a ``concat`` with tables
    that have it); anything else is a table-wide value
    (a threshold, a name) taken from the first table in ``concat``."""

    def _columns(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore[arg-type]

    def __len__(self) -> int:
        for v in self._columns().values():
            if isinstance(v, np.ndarray):
                return int(v.shape[0])
        return 0

    def take(self, rows: np.ndarray) -> Self:
        """The rows picked by a boolean mask (N,) or an index array (K,), in that order."""
        cols = {k: v[rows] if isinstance(v, np.ndarray) else v for k, v in self._columns().items()}
        return type(self)(**cols)

    @classmethod
    def concat(cls, tables: Sequence[Self]) -> Self:
        """The rows of ``tables`` one after the other (at least one table)."""
        if not tables:
            raise ValueError("concat needs at least one table")
        cols: dict[str, Any] = {}
        for k, v in tables[0]._columns().items():
            parts = [getattr(t, k) for t in tables]
            if all(isinstance(x, np.ndarray) for x in parts):
                cols[k] = np.concatenate(parts)
            elif isinstance(v, np.ndarray) or v is None:
                cols[k] = None  # an optional column some of the tables lack
            else:
                cols[k] = v
        return cls(**cols)

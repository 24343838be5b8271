"""Writing output files so that nothing written earlier is lost (DESIGN: Errors).

Every output is written under a temporary name beside its final one (``.NAME.part.EXT``: the
extension stays, so OpenCV and GDAL still pick the format from it) and renamed into place when
complete; if writing fails or is interrupted, the temporary file is removed and the previous
output, if any, is untouched.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "atomic_output",
    "write_text_atomic",
    "write_csv_atomic",
    "write_json_atomic",
    "feature_collection_writer",
    "points_feature_collection",
]


@contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """``with atomic_output(final) as tmp:`` write to ``tmp``; renamed to ``final`` on success."""
    p = Path(path)
    tmp = p.with_name(f".{p.stem}.part{p.suffix}")
    try:
        yield tmp
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """``text`` into ``path`` under a temporary name, then renamed: never half a file."""
    with atomic_output(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: str | Path, obj: Any, **kwargs: Any) -> None:
    """``obj`` as JSON into ``path`` atomically (``kwargs`` to ``json.dumps``)."""
    write_text_atomic(path, json.dumps(obj, **kwargs))


@contextmanager
def feature_collection_writer(path: str | Path) -> Iterator[Callable[[dict], None]]:
    """``with feature_collection_writer(final) as add:`` ``add(feature)`` each GeoJSON feature;
    the FeatureCollection goes to the file as it comes (an hour's footprints are not held),
    renamed into place when complete. The bytes are ``json.dumps`` of the whole collection."""
    with atomic_output(path) as tmp, open(tmp, "w") as fh:
        fh.write('{"type": "FeatureCollection", "features": [')
        sep = ""

        def add(feature: dict) -> None:
            nonlocal sep
            fh.write(sep + json.dumps(feature))
            sep = ", "

        yield add
        fh.write("]}")


def write_csv_atomic(
    path: str | Path, header: Sequence[str], rows: Iterable[Sequence[Any]]
) -> None:
    """A CSV file (``header``, then ``rows``, which may be a generator) written atomically."""
    with atomic_output(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def points_feature_collection(lat: ArrayLike, lon: ArrayLike, props: Iterable[dict]) -> dict:
    """An RFC 7946 FeatureCollection of points (N,) degrees (lon, lat order; no crs member)."""
    lat, lon = np.asarray(lat, float).reshape(-1), np.asarray(lon, float).reshape(-1)
    feats = [
        {
            "type": "Feature",
            "geometry": {
                "type": "Point",
                "coordinates": [round(float(lo), 9), round(float(la), 9)],
            },
            "properties": p,
        }
        for la, lo, p in zip(lat, lon, props, strict=True)
    ]
    return {"type": "FeatureCollection", "features": feats}

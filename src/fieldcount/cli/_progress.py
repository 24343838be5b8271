"""Progress of long commands: a tqdm bar on a terminal, a line every 10 % otherwise (a CI log
or a file gets ten lines, not a bar redrawn per frame), nothing with --quiet."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO

from tqdm import tqdm

__all__ = ["frame_progress"]

# a non-terminal stream gets a line each time this share of the frames is done
LINE_STEP = 0.1


@contextmanager
def frame_progress(
    desc: str, quiet: bool, stream: TextIO | None = None, unit: str = "frame"
) -> Iterator[Callable[[int, int], None] | None]:
    """A ``progress(done, total)`` callback drawing frames per second and time left on
    ``stream`` (stderr by default)."""
    if quiet:
        yield None
        return
    out = sys.stderr if stream is None else stream
    if not _is_terminal(out):
        yield _lines(desc, out, unit)
        return
    bar: tqdm | None = None

    def update(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit=unit, dynamic_ncols=True, leave=True, file=out)
        bar.update(done - bar.n)

    try:
        yield update
    finally:
        if bar is not None:
            bar.close()


def _is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or a stand-in without isatty
        return False


def _lines(desc: str, out: TextIO, unit: str) -> Callable[[int, int], None]:
    t0 = time.monotonic()
    next_share = LINE_STEP

    def update(done: int, total: int) -> None:
        nonlocal next_share
        if total <= 0:
            return
        share = done / total
        if share + 1e-9 < next_share:
            return
        while next_share <= share + 1e-9:
            next_share += LINE_STEP
        dt = time.monotonic() - t0
        rate = done / dt if dt > 0 else 0.0
        out.write(f"{desc}: {done}/{total} {unit}s ({share:.0%}), {rate:.1f} {unit}s/s\n")
        out.flush()

    return update

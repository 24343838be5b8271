"""The process's memory: giving what a finished stage freed back to the system."""

from __future__ import annotations

import ctypes
import functools

__all__ = ["release_freed_memory"]


@functools.lru_cache(maxsize=1)
def _libc() -> ctypes.CDLL | None:
    try:
        return ctypes.CDLL("libc.so.6")
    except OSError:  # not glibc (macOS, Windows, musl): nothing to give back this way
        return None


def release_freed_memory() -> bool:
    """Give the memory a finished stage freed back to the system; True where it could.

    glibc keeps freed heap pages for reuse, so the transient peak of a stage (reading an
    hour's log: 44 MB, measured) would stay in the process's size through every later stage;
    ``malloc_trim`` returns them."""
    libc = _libc()
    if libc is None or not hasattr(libc, "malloc_trim"):
        return False
    libc.malloc_trim(0)
    return True

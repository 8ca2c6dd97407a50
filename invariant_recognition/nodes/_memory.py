"""The process's resident memory, and giving freed heap memory back to the system.

A node allocates and frees image-sized arrays on every frame.  glibc's
malloc keeps freed memory at the top of its heaps (and raises its mmap
threshold after the first large free, so later large arrays come from the
heaps too), so a node's resident set swings with the frames' content
although nothing leaks.  ``malloc_trim(0)`` returns the free pages; called
once per diagnostics period it keeps the resident set near the live data
(its cost is on /diagnostics as the stage ``trim_heap``).

Linux with glibc only: elsewhere :func:`trim_heap` does nothing and
:func:`resident_mib` reads nothing (both say so by their return values).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading
import time

__all__ = ["resident_mib", "trim_heap"]

_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def _malloc_trim():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


_TRIM = _malloc_trim()
_lock = threading.Lock()
_last = -float("inf")


def trim_heap(min_interval_s: float = 0.0) -> float | None:
    """Return freed heap memory to the system; the milliseconds it took, or None.

    None: no glibc, or the process trimmed less than ``min_interval_s``
    seconds ago (several nodes in one process share its heap, and one
    trim serves them all).
    """
    global _last
    if _TRIM is None:
        return None
    with _lock:
        now = time.monotonic()
        if now - _last < min_interval_s:
            return None
        _last = now
        _TRIM(0)
        return (time.monotonic() - now) * 1e3


def resident_mib() -> float | None:
    """The process's resident set (``/proc/self/statm``), MiB; None where there is no procfs."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * _PAGE / 2**20
    except (OSError, IndexError, ValueError):
        return None

"""Resident memory and heap trimming (``invariant_recognition.nodes._memory``), on Linux with glibc."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from invariant_recognition.nodes import _memory

glibc = pytest.mark.skipif(_memory._TRIM is None or not sys.platform.startswith("linux"),
                           reason="malloc_trim is glibc's (Linux)")


def _status_rss_mib() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024


@glibc
def test_resident_mib_is_the_process_resident_set():
    assert _memory.resident_mib() == pytest.approx(_status_rss_mib(), abs=2.0)


@glibc
def test_trimming_gives_freed_heap_memory_back():
    # 80 MB in 100 KB blocks (below glibc's mmap threshold: they come from the
    # heap), all freed but the last, which keeps the freed ones below the top.
    blocks = [np.ones(100_000, np.uint8) for _ in range(800)]
    last = blocks[-1]
    del blocks
    before = _memory.resident_mib()
    took = _memory.trim_heap()
    after = _memory.resident_mib()
    assert took is not None and took >= 0
    assert before - after > 50, (before, after)
    assert last.sum() == 100_000


@glibc
def test_trims_at_most_once_per_interval():
    assert _memory.trim_heap() is not None
    assert _memory.trim_heap(min_interval_s=60.0) is None
    assert _memory.trim_heap() is not None


def test_without_glibc_nothing_is_trimmed(monkeypatch):
    monkeypatch.setattr(_memory, "_TRIM", None)
    assert _memory.trim_heap() is None

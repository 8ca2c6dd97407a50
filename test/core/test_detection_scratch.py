"""Per-thread scratch arrays of the detector stages (invariant_recognition.detection._scratch).

Reuse must never leak between threads or between frames: the same name,
shape and dtype give the same array within a thread, another thread gets
its own, and detections computed in two threads at once equal those
computed one after another.
"""

from __future__ import annotations

import threading

import numpy as np

from invariant_recognition.detection._scratch import MAX_BYTES, scratch
from invariant_recognition.conic import Ellipse
from invariant_recognition.detection.detector import detect_conics
from _drawn_ellipses import draw_filled_ellipses


def test_same_request_reuses_the_array_and_a_new_shape_replaces_it() -> None:
    a = scratch("test.a", (4, 5), np.float32)
    assert scratch("test.a", (4, 5), np.float32) is a
    b = scratch("test.a", (4, 6), np.float32)
    assert b is not a and b.shape == (4, 6) and b.dtype == np.float32
    assert scratch("test.a", (4, 6), np.int16).dtype == np.int16


def test_arrays_over_the_size_cap_are_not_kept() -> None:
    n = MAX_BYTES // 8 + 1
    big = scratch("test.big", (n,), np.float64)
    assert big.nbytes > MAX_BYTES and scratch("test.big", (n,), np.float64) is not big
    small = scratch("test.big", (4,), np.float64)
    assert scratch("test.big", (4,), np.float64) is small


def test_threads_get_their_own_arrays() -> None:
    mine = scratch("test.b", (8,), np.int32)
    theirs: list[np.ndarray] = []
    t = threading.Thread(target=lambda: theirs.append(scratch("test.b", (8,), np.int32)))
    t.start()
    t.join()
    assert theirs[0] is not mine


def _summary(image: np.ndarray) -> list[tuple[str, int, np.ndarray]]:
    det = detect_conics(image)
    return [(c.kind, c.support, c.matrix) for c in det.conics]


def test_concurrent_detection_equals_serial() -> None:
    images = [
        draw_filled_ellipses((240, 320), [Ellipse(160.0 + 7 * k, 120.0, 60.0 - 5 * k, 30.0, 0.2 * k)], noise=2.0, seed=k)
        for k in range(4)
    ]
    serial = [_summary(img) for img in images]
    assert all(len(s) >= 1 for s in serial)
    results: dict[int, list] = {}

    def run(k: int) -> None:
        for _ in range(5):  # interleave with the other threads
            results[k] = _summary(images[k])

    threads = [threading.Thread(target=run, args=(k,)) for k in range(len(images))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k, ref in enumerate(serial):
        got = results[k]
        assert [(kind, n) for kind, n, _ in got] == [(kind, n) for kind, n, _ in ref]
        for (_, _, m_got), (_, _, m_ref) in zip(got, ref):
            np.testing.assert_array_equal(m_got, m_ref)

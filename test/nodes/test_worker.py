"""Worker: an item processed is let go at once, not kept until the next one arrives."""

from __future__ import annotations

import gc
import threading
import time
import weakref

from invariant_recognition.nodes._worker import Worker


class _Kit:
    """What Worker asks of a NodeKit: depths and rejections (recorded)."""

    def __init__(self) -> None:
        self.rejected: list[tuple[str, str]] = []

    def depth(self, name: str, value: int) -> None:
        pass

    def reject(self, reason: str, text: str) -> None:
        self.rejected.append((reason, text))


class _Frame:
    """Stands for a large frame: only its lifetime matters."""


def _wait_idle(worker: Worker, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not worker.idle():
        assert time.monotonic() < deadline, "the worker did not finish"
        time.sleep(0.005)


def test_a_processed_frame_is_released_before_the_next_arrives() -> None:
    done = threading.Event()
    worker: Worker[_Frame] = Worker(_Kit(), "test", lambda frame: done.set(), capacity=2)
    try:
        frame = _Frame()
        alive = weakref.ref(frame)
        worker.submit(frame)
        del frame
        assert done.wait(5.0)
        _wait_idle(worker)
        gc.collect()
        assert alive() is None
    finally:
        worker.stop()


def test_a_frame_that_failed_is_released_too() -> None:
    def fail(frame: _Frame) -> None:
        raise ValueError("a bug")

    kit = _Kit()
    worker: Worker[_Frame] = Worker(kit, "test", fail, capacity=2)
    try:
        frame = _Frame()
        alive = weakref.ref(frame)
        worker.submit(frame)
        del frame
        _wait_idle(worker)
        gc.collect()
        assert alive() is None and kit.rejected[0][0] == "test.internal_error"
    finally:
        worker.stop()

"""The BLAS and OpenCV thread limits of the package's executables (invariant_recognition.threads)."""

from __future__ import annotations

import ctypes
import os

import cv2
import numpy as np
import pytest

from invariant_recognition.threads import _loaded_openblas, limit_blas_threads, limit_opencv_threads

_GETTERS = ("openblas_get_num_threads", "openblas_get_num_threads64_", "scipy_openblas_get_num_threads64_",
            "scipy_openblas_get_num_threads")


def _threads_of(path: str) -> int:
    library = ctypes.CDLL(path)
    for name in _GETTERS:
        getter = getattr(library, name, None)
        if getter is not None:
            getter.restype = ctypes.c_int
            return int(getter())
    raise AssertionError(f"{path} exports no openblas_get_num_threads")


# OpenBLAS sizes its pool when it loads: from this variable if set, else from the CPUs.
_LIMITED_AT_LOAD = bool(os.environ.get("OPENBLAS_NUM_THREADS", "").strip())


@pytest.fixture
def openblas() -> list[str]:
    np.linalg.inv(np.eye(3))  # numpy's BLAS is loaded with numpy
    paths = _loaded_openblas()
    if not paths:
        pytest.skip("numpy here is not linked against OpenBLAS")
    return paths


def test_every_loaded_openblas_gets_one_thread(openblas, monkeypatch) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    assert limit_blas_threads(2) == len(openblas)
    # numpy's copy sizes its pool from the CPUs (others, e.g. OpenCV's own OpenBLAS 0.3.3, may stay at 1).
    numpy_copies = [p for p in openblas if "numpy" in p]
    if numpy_copies and not _LIMITED_AT_LOAD and (os.cpu_count() or 1) >= 2:
        assert [_threads_of(p) for p in numpy_copies] == [2] * len(numpy_copies)
    assert limit_blas_threads(1) == len(openblas)
    assert [_threads_of(p) for p in openblas] == [1] * len(openblas)


def test_the_environment_variable_wins(openblas, monkeypatch) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    limit_blas_threads(1)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    assert limit_blas_threads(1) == 0  # nothing changed
    assert [_threads_of(p) for p in openblas] == [1] * len(openblas)


@pytest.mark.parametrize("threads", [0, -1])
def test_fewer_than_one_thread_is_refused(threads: int) -> None:
    with pytest.raises(ValueError, match="at least 1"):
        limit_blas_threads(threads)


@pytest.fixture
def opencv_threads():
    before = cv2.getNumThreads()
    yield
    cv2.setNumThreads(before)


def test_opencv_gets_the_threads_asked_for(opencv_threads, monkeypatch) -> None:
    monkeypatch.delenv("OPENCV_FOR_THREADS_NUM", raising=False)
    assert limit_opencv_threads(2) is True
    assert cv2.getNumThreads() == 2
    assert limit_opencv_threads() is True
    assert cv2.getNumThreads() == 1


def test_opencv_environment_variable_wins(opencv_threads, monkeypatch) -> None:
    monkeypatch.delenv("OPENCV_FOR_THREADS_NUM", raising=False)
    limit_opencv_threads(2)
    monkeypatch.setenv("OPENCV_FOR_THREADS_NUM", "3")
    assert limit_opencv_threads(1) is False  # nothing changed
    assert cv2.getNumThreads() == 2


@pytest.mark.parametrize("threads", [0, -1])
def test_opencv_with_fewer_than_one_thread_is_refused(threads: int) -> None:
    with pytest.raises(ValueError, match="at least 1"):
        limit_opencv_threads(threads)

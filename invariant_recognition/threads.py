"""The thread count of the BLAS library numpy calls, for processes whose work is many small matrices.

Detection, description and recognition make thousands of LAPACK calls a
frame on 3x3 and 6x6 matrices (``inv``, ``solve``, ``eig``).  OpenBLAS runs
each of them on its whole thread pool by default, and synchronising the
pool costs far more than the arithmetic (docs/runtime.md gives the
measurements).

:func:`limit_blas_threads` sets the pool of every OpenBLAS loaded in the
process (numpy's own wheel copy, opencv-python's, or a system one) through OpenBLAS's
``openblas_set_num_threads``, so it works whenever it is called, also
after numpy is imported; an ``OPENBLAS_NUM_THREADS`` set in the
environment wins.  The package's executables call it at start-up; a
program using the core library in a process of its own can call it too
(the library itself leaves the process's BLAS alone).  Linux only (the
loaded libraries are read from ``/proc/self/maps``); elsewhere, or without
OpenBLAS, it does nothing.

:func:`limit_opencv_threads` does the same for OpenCV's own thread pool
(``cv2.setNumThreads``), which splits each blur, Sobel and Canny of an
image over the cores, for less than it costs where the node processes
share the cores.  An ``OPENCV_FOR_THREADS_NUM``
set in the environment (which OpenCV reads itself) wins.
"""

from __future__ import annotations

import ctypes
import os

__all__ = ["limit_blas_threads", "limit_opencv_threads"]

#: ``openblas_set_num_threads`` under the names OpenBLAS builds export it: plain (system
#: packages), with the 64-bit-integer suffix of numpy 1.x wheels, and scipy-openblas' (numpy 2.x).
_SETTERS = ("openblas_set_num_threads", "openblas_set_num_threads64_", "scipy_openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads")


def limit_blas_threads(threads: int = 1) -> int:
    """Give every loaded OpenBLAS ``threads`` threads; returns how many libraries were set.

    Nothing is changed (0 is returned) when ``OPENBLAS_NUM_THREADS`` is set
    in the environment: the user's choice stands.
    """
    if threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads}")
    if os.environ.get("OPENBLAS_NUM_THREADS", "").strip():
        return 0
    done = 0
    for path in _loaded_openblas():
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _SETTERS:
            setter = getattr(library, name, None)
            if setter is not None:
                setter.argtypes = [ctypes.c_int]
                setter.restype = None
                setter(threads)
                done += 1
                break
    return done


def limit_opencv_threads(threads: int = 1) -> bool:
    """Give OpenCV's parallel loops ``threads`` threads; returns whether the count was set.

    Nothing is changed (False is returned) when ``OPENCV_FOR_THREADS_NUM`` is
    set in the environment: the user's choice stands.
    """
    if threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads}")
    if os.environ.get("OPENCV_FOR_THREADS_NUM", "").strip():
        return False
    import cv2

    cv2.setNumThreads(threads)
    return True


def _loaded_openblas() -> list[str]:
    """Paths of the shared libraries with ``openblas`` in their name mapped into this process."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            fields = [line.split(maxsplit=5) for line in maps]
    except OSError:
        return []
    paths = {f[5].strip() for f in fields if len(f) == 6}
    return sorted(p for p in paths if "openblas" in os.path.basename(p).lower() and ".so" in os.path.basename(p))

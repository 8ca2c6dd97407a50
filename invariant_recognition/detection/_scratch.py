"""Per-thread scratch arrays reused from frame to frame by the detector's stages.

A fresh image-sized array costs a page fault per 4 KiB page on first touch
when the allocator hands back memory it returned to the kernel after the
previous frame, for each of the edge and curve stages' temporaries (the
smoothed image, the gradients, the Canny map, the padded link map).  Arrays from
:func:`scratch` are reused instead.  Their contents are undefined on
return, and a caller must not hand one out of the stage that asked for it
(the next call of the same thread overwrites it).  Arrays larger than
:data:`MAX_BYTES` are not kept (a 4096x4096 image would otherwise pin
hundreds of MB per thread).
"""

from __future__ import annotations

import threading

import numpy as np

__all__ = ["MAX_BYTES", "scratch"]

#: Largest scratch array kept for reuse, bytes (a 2048x2048 float32 image).
MAX_BYTES = 16 * 1024 * 1024

_LOCAL = threading.local()


def scratch(name: str, shape: tuple[int, ...], dtype: type | np.dtype) -> np.ndarray:
    """This thread's scratch array ``name`` of ``shape`` and ``dtype`` (contents undefined).

    One array is kept per name: asking for another shape or dtype replaces it;
    one of more than :data:`MAX_BYTES` is made fresh and not kept.
    """
    arrays: dict[str, np.ndarray] | None = getattr(_LOCAL, "arrays", None)
    if arrays is None:
        arrays = _LOCAL.arrays = {}
    arr = arrays.get(name)
    if arr is None or arr.shape != tuple(shape) or arr.dtype != np.dtype(dtype):
        arr = np.empty(shape, dtype=dtype)
        if arr.nbytes <= MAX_BYTES:
            arrays[name] = arr
        else:
            arrays.pop(name, None)
    return arr

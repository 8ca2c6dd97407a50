"""Argument checks shared across the core (private to the package)."""

from __future__ import annotations

import numpy as np

from .errors import GeometryError, InvariantRecognitionError

__all__ = ["finite_array"]


def finite_array(value: object, shape: tuple[int, ...], what: str,
                 error: type[InvariantRecognitionError] = GeometryError, shown: str | None = None) -> np.ndarray:
    """``value`` as a float array of ``shape`` with finite entries, or ``error``.

    The message reads ``"<what> must be a finite 3x3 matrix, got <shown>"``
    (``"3-vector"`` for shape ``(3,)``); ``shown`` defaults to ``repr(value)``.
    """
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        kind = f"{shape[0]}-vector" if len(shape) == 1 else "x".join(map(str, shape)) + " matrix"
        raise error(f"{what} must be a finite {kind}, got {repr(value) if shown is None else shown}")
    return arr

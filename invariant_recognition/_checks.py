"""Argument checks shared across the core (private to the package)."""

from __future__ import annotations

import math

import numpy as np

from .errors import GeometryError, InputError, InvariantRecognitionError

__all__ = ["finite_array", "positive"]


def positive(value: object, what: str, kind: str = "number") -> None:
    """:class:`InputError` unless ``value`` is a finite int or float above 0.

    The message reads ``"<what> must be a positive <kind>, got <value!r>"``.
    """
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise InputError(f"{what} must be a positive {kind}, got {value!r}")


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

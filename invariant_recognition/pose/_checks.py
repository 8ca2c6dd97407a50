"""Argument checks shared by the pose solvers (private to :mod:`pose`).

Bad calibration raises :class:`CalibrationError`; bad geometry (a conic that
is not a 3x3 finite matrix, a singular conic, a conic that is not a real
ellipse) raises :class:`GeometryError`.  Messages name the offending value.
"""

from __future__ import annotations

import numpy as np

from ..conic import is_ellipse, unit_conic
from ..errors import CalibrationError, GeometryError, InputError

__all__ = ["as_camera_matrix", "as_ellipse_conic", "as_positive"]

# |det| of the equilibrated, unit-norm conic below this: numerically singular.
# A circle of radius 2 px centred at (1900, 1000) px still has ~5e-13.
_SINGULAR_TOLERANCE = 1e-14


def as_camera_matrix(K: np.ndarray) -> np.ndarray:
    """``K`` as a float 3x3 pinhole camera matrix, or :class:`CalibrationError`.

    ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels with ``fx, fy > 0``.
    """
    k = np.asarray(K, dtype=float)
    if k.shape != (3, 3):
        raise CalibrationError(f"K must be 3x3, got shape {k.shape}")
    if not np.all(np.isfinite(k)):
        raise CalibrationError(f"K has NaN or infinite entries: {k.tolist()}")
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise CalibrationError(f"K needs positive focal lengths, got fx={k[0, 0]}, fy={k[1, 1]}")
    if k[1, 0] != 0 or k[2, 0] != 0 or k[2, 1] != 0 or k[2, 2] != 1.0:
        raise CalibrationError(f"K is not an upper-triangular camera matrix with K[2,2]=1: {k.tolist()}")
    return k


def as_ellipse_conic(conic: np.ndarray, name: str) -> np.ndarray:
    """``conic`` symmetrised and scaled to unit Frobenius norm; must be a real ellipse."""
    mat = unit_conic(conic, name)
    det = _equilibrated_det(mat)
    if abs(det) < _SINGULAR_TOLERANCE:
        raise GeometryError(f"{name} is singular (det of the unit-norm matrix is {det:.3g}): a degenerate conic")
    if not is_ellipse(mat):
        raise GeometryError(f"{name} is not a real ellipse (coefficients {mat.ravel().round(6).tolist()})")
    return mat


def as_positive(value: float, name: str) -> float:
    """``value`` as a finite float > 0, or :class:`InputError`."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not (np.isfinite(out) and out > 0):
        raise InputError(f"{name} must be finite and positive, got {value!r}")
    return out


def _equilibrated_det(mat: np.ndarray) -> float:
    """``det(D C D) / ||D C D||^3`` with ``D`` scaling every row's largest entry to about 1.

    ``D`` is a change of coordinates, so rank is unchanged, but pixel-sized
    and unit-sized entries no longer differ by ten orders of magnitude.
    """
    rows = np.abs(mat).max(axis=1)
    if np.any(rows == 0):
        return 0.0
    d = 1.0 / np.sqrt(rows)
    eq = mat * np.outer(d, d)
    return float(np.linalg.det(eq) / np.linalg.norm(eq) ** 3)
